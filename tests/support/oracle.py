"""The yardstick of the correctness suite and the compare against it.

The yardstick everywhere is ``vlfgl.bruteforce.cast_rays_bruteforce`` (every triangle, float64,
the same watertight test as the traversal; a rigid mover held as an instance is tested as its
own triangles against the ray mapped into its frame, as the field does). ``assert_exact``
checks a field against it:

* hit/miss agree ray by ray, and ``t`` agrees to float precision (1e-9 relative);
* the triangle the field names (mesh_id, prim_id), intersected alone with the same test and
  window, gives the field's t and uv (so ids may differ from brute force only on exact ties);
* the normal is the unit geometric normal of that triangle, uv its barycentrics;
* misses carry mesh_id = prim_id = -1 and a zero normal;
* ``occluded`` equals ``cast_rays(...).t < inf`` and the brute-force answer, ray by ray.
"""
from __future__ import annotations

import numba as nb
import numpy as np

import vlfgl
from vlfgl.bruteforce import MOVERS, _closest_all, scene_geometry
from vlfgl.geometry import barycentric, intersect_sheared, map_ray_into, ray_shear

from .rays import scene_extent

RTOL = 1e-9


@nb.njit(cache=True)
def _own_triangle(tris, inst, inv, origins, dirs, t_lo, t_hi, out_t, out_uv):
    """Intersect ray r with tris[r] alone (the same watertight test, in instance inst[r]'s
    frame when inst[r] >= 0; uv of the hit point from the triangle's 3D geometry, as the field
    reports it)."""
    o = np.empty(3)
    d = np.empty(3)
    for r in range(origins.shape[0]):
        if inst[r] >= 0:
            map_ray_into(inv, inst[r], origins[r, 0], origins[r, 1], origins[r, 2], dirs[r, 0], dirs[r, 1],
                         dirs[r, 2], o, d)
        else:
            o[:] = origins[r]
            d[:] = dirs[r]
        kx, ky, kz, sx, sy, sz = ray_shear(d[0], d[1], d[2])
        t, u, v = intersect_sheared(o, kx, ky, kz, sx, sy, sz, tris, r, t_lo[r], t_hi[r])
        if t < np.inf:
            u, v = barycentric(tris, r, o, d, t)
        out_t[r] = t
        out_uv[r, 0] = u
        out_uv[r, 1] = v


class _Holding:
    """The triangles of a scene as a field with one ``movers`` mode holds them."""

    def __init__(self, scene, movers):
        g = scene_geometry(scene, movers)
        self.geometry = g
        m = len(g.inst_mesh)
        per_inst = np.diff(g.inst_start)
        inst_of = np.repeat(np.arange(m), per_inst)
        # what is tested: world triangles, then the instances' own
        self.tested = np.ascontiguousarray(np.concatenate([g.tris, g.inst_tris]))
        self.inst = np.concatenate([np.full(len(g.tris), -1, np.int64), inst_of]).astype(np.int64)
        poses = np.stack([scene.mesh(int(i)).pose for i in g.inst_mesh]) if m else np.zeros((0, 4, 4))
        posed = (np.einsum("kij,kcj->kci", poses[inst_of, :3, :3], g.inst_tris) + poses[inst_of, None, :3, 3]
                 if len(g.inst_tris) else np.zeros((0, 3, 3)))
        # the same triangles in the world (instances posed): the geometric checks' yardstick
        self.world = np.ascontiguousarray(np.concatenate([g.tris, posed]))
        # their unit geometric normals; an instance's from its edges posed by the linear part
        # alone (a posed corner rounds with the translation, which a far pose makes large
        # against the edges, and the edges' differences would keep that rounding)
        edges = np.stack([g.tris[:, 1] - g.tris[:, 0], g.tris[:, 2] - g.tris[:, 0]], axis=1)
        if len(g.inst_tris):
            local = np.stack([g.inst_tris[:, 1] - g.inst_tris[:, 0], g.inst_tris[:, 2] - g.inst_tris[:, 0]], axis=1)
            edges = np.concatenate([edges, np.einsum("kij,kcj->kci", poses[inst_of, :3, :3], local)])
        nrm = np.cross(edges[:, 0], edges[:, 1]) if len(edges) else np.zeros((0, 3))
        self.world_cross = np.linalg.norm(nrm, axis=1)       # twice the area; 0: no normal
        self.world_normal = nrm / np.where(self.world_cross > 0, self.world_cross, 1.0)[:, None]
        self.mesh_of = np.concatenate([g.mesh_of, g.inst_mesh[inst_of]]).astype(np.int64)
        self.prim_of = np.concatenate([g.prim_of, g.inst_prim]).astype(np.int64)
        self.index = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(self.mesh_of, self.prim_of))}

    def lookup(self, mesh_id, prim_id):
        return np.array([self.index.get((int(m), int(p)), -1) for m, p in zip(mesh_id, prim_id)], np.int64)


class Snapshot:
    """All triangles of a scene as a field should see them, with (mesh, prim) lookup: taken
    when made, for both ways a field may hold rigid movers (``holding(movers)``)."""

    def __init__(self, scene_or_tris):
        scene = scene_or_tris
        if not hasattr(scene_or_tris, "all_triangles"):
            tris = np.ascontiguousarray(np.array(scene_or_tris, dtype=np.float64).reshape(-1, 3, 3))
            scene = vlfgl.Scene()
            if len(tris):
                scene.add((tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3)))
        self._holding = {}
        for mode in MOVERS:
            try:
                self._holding[mode] = _Holding(scene, mode)
            except np.linalg.LinAlgError as exc:     # a singular pose: no field holds it so
                self._holding[mode] = exc
        # the world triangles of everything (the extent of the scene, for tolerances)
        self.tris = self._holding["retile"].world

    def holding(self, movers="instanced") -> _Holding:
        held = self._holding[movers]
        if isinstance(held, Exception):
            raise held
        return held


def _segment_distance(a, b, p):
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    w = np.where(den > 0, np.einsum("ij,ij->i", p - a, ab) / np.where(den > 0, den, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)
    return np.linalg.norm(a + w[:, None] * ab - p, axis=1)


def triangle_gap(tris, pts):
    """Distance of each point from its triangle, robust for slivers and degenerate triangles.

    Well-shaped triangles: the exact closest point (trimesh). Slivers (whose width is far below
    the tolerances used): the distance to the nearest edge, which differs from the true distance
    by at most the sliver's width. Never less than the distance to the triangle's bounding box.
    """
    from trimesh.triangles import closest_point

    lo, hi = tris.min(axis=1), tris.max(axis=1)
    box = np.linalg.norm(np.maximum(0.0, np.maximum(lo - pts, pts - hi)), axis=1)
    edges = np.stack([_segment_distance(tris[:, k], tris[:, (k + 1) % 3], pts) for k in range(3)], 1)
    seg = edges.min(axis=1)
    longest = np.max([np.linalg.norm(tris[:, k] - tris[:, (k + 1) % 3], axis=1) for k in range(3)], axis=0)
    area2 = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    good = area2 > 1e-6 * longest ** 2
    gap = seg.copy()
    if good.any():
        gap[good] = np.linalg.norm(closest_point(tris[good], pts[good]) - pts[good], axis=1)
    return np.maximum(gap, box)


def _windows(n, t_min, t_max):
    lo = np.broadcast_to(np.asarray(t_min, float), (n,)).astype(float)
    hi = np.broadcast_to(np.asarray(t_max, float), (n,)).astype(float)
    return lo, hi


def compare(field, reference, origins, directions, t_min=0.0, t_max=np.inf, check_occluded=True,
            check_geometry=True):
    """Field vs brute force on the same rays; returns a list of human-readable problems."""
    snap = reference if isinstance(reference, Snapshot) else Snapshot(reference)
    held = snap.holding(getattr(field, "movers", "instanced"))
    o = np.ascontiguousarray(origins, float)
    d = np.ascontiguousarray(directions, float)
    n = len(o)
    lo, hi = _windows(n, t_min, t_max)
    hits = field.cast_rays(origins, directions, t_min=t_min, t_max=t_max)
    bf_t = _brute_raw(held, o, d, lo, hi)[0]
    problems = []

    def report(what, mask):
        idx = np.flatnonzero(mask)
        if len(idx):
            r = idx[0]
            problems.append(
                f"{what}: {len(idx)}/{n} rays, first row {r}: origin={o[r].tolist()} dir={d[r].tolist()} "
                f"t_min={lo[r]!r} t_max={hi[r]!r} field t={hits.t[r]!r} mesh={hits.mesh_id[r]} "
                f"prim={hits.prim_id[r]} brute t={bf_t[r]!r}")

    # shapes and dtypes
    if hits.t.shape != (n,) or hits.mesh_id.shape != (n,) or hits.prim_id.shape != (n,) \
            or hits.uv.shape != (n, 2) or hits.normal.shape != (n, 3):
        problems.append(f"shapes: t{hits.t.shape} mesh{hits.mesh_id.shape} prim{hits.prim_id.shape} "
                        f"uv{hits.uv.shape} normal{hits.normal.shape} for {n} rays")
        return problems
    if hits.mesh_id.dtype != np.int64 or hits.prim_id.dtype != np.int64:
        problems.append(f"id dtypes {hits.mesh_id.dtype}/{hits.prim_id.dtype}, expected int64")

    f_hit = np.isfinite(hits.t)
    b_hit = np.isfinite(bf_t)
    report("field misses where brute force hits", b_hit & ~f_hit)
    report("field hits where brute force misses", f_hit & ~b_hit)
    report("field t is NaN or -inf", np.isnan(hits.t) | (hits.t == -np.inf))
    both = f_hit & b_hit
    dn = np.linalg.norm(d, axis=1)
    _, _, diag = scene_extent(snap.tris) if len(snap.tris) else (0, 0, 1.0)
    atol = 1e-12 * diag / dn
    with np.errstate(invalid="ignore"):
        close = np.abs(hits.t - bf_t) <= RTOL * np.abs(bf_t) + atol
    report("t differs from brute force", both & ~close)
    report("t outside the window", f_hit & ((hits.t < lo) | (hits.t > hi)))

    # misses
    miss = ~f_hit
    report("miss with mesh_id/prim_id != -1", miss & ((hits.mesh_id != -1) | (hits.prim_id != -1)))
    report("miss with a non-zero normal", miss & np.any(hits.normal != 0.0, axis=1))

    # the named triangle, alone, must give the field's t and uv
    hi_idx = np.flatnonzero(f_hit)
    if len(hi_idx):
        k = held.lookup(hits.mesh_id[hi_idx], hits.prim_id[hi_idx])
        report("hit names an unknown (mesh_id, prim_id)", np.isin(np.arange(n), hi_idx[k < 0]))
        ok = k >= 0
        hi_idx, k = hi_idx[ok], k[ok]
        if len(hi_idx):
            tested = np.ascontiguousarray(held.tested[k])
            own = np.ascontiguousarray(held.world[k])       # the named triangle in the world
            own_t = np.empty(len(hi_idx))
            own_uv = np.empty((len(hi_idx), 2))
            _own_triangle(tested, held.inst[k], held.geometry.inst_inv, o[hi_idx], d[hi_idx], lo[hi_idx],
                          hi[hi_idx], own_t, own_uv)
            ft = hits.t[hi_idx]
            bad_t = ~(np.abs(own_t - ft) <= 1e-12 * np.abs(ft) + 1e-15 * atol[hi_idx])
            mask = np.zeros(n, bool)
            mask[hi_idx[bad_t]] = True
            report("the named triangle alone does not give the field's t (wrong id)", mask)
            bad_uv = ~np.all(np.abs(own_uv - hits.uv[hi_idx]) <= 1e-9, axis=1)
            mask = np.zeros(n, bool)
            mask[hi_idx[bad_uv & ~bad_t]] = True
            report("uv is not the barycentric (u, v) of the named triangle", mask)
            nrm, ln = held.world_normal[k], held.world_cross[k]
            bad_n = ~np.all(np.abs(nrm - hits.normal[hi_idx]) <= 1e-9, axis=1)
            mask = np.zeros(n, bool)
            mask[hi_idx[bad_n]] = True
            report("normal is not the unit geometric normal of the named triangle", mask)
            # the hit point o + t d lies on the named triangle, and is its barycentric point
            # (1-u-v) p0 + u p1 + v p2
            if check_geometry:
                uv = hits.uv[hi_idx]
                bary = (1.0 - uv[:, :1] - uv[:, 1:]) * own[:, 0] + uv[:, :1] * own[:, 1] + uv[:, 1:] * own[:, 2]
                along = o[hi_idx] + ft[:, None] * d[hi_idx]
                size = diag + np.abs(o[hi_idx]).max(1) + np.abs(along).max(1)
                gap = triangle_gap(own, along)
                mask = np.zeros(n, bool)
                mask[hi_idx[~(gap <= 1e-6 * size)]] = True
                report("phantom hit: the point o + t d is not on the named triangle", mask)
                off = np.linalg.norm(along - bary, axis=1)
                mask = np.zeros(n, bool)
                mask[hi_idx[~(off <= 1e-6 * size) & (gap <= 1e-6 * size)]] = True
                report("uv is not the barycentric coordinate of the hit point o + t d", mask)
            bad_len = np.abs(np.linalg.norm(hits.normal[hi_idx], axis=1) - 1.0) > 1e-9
            mask = np.zeros(n, bool)
            mask[hi_idx[bad_len & (ln > 0)]] = True
            report("normal of a hit is not unit length", mask)
            mask = np.zeros(n, bool)
            mask[hi_idx[ln == 0]] = True
            report("hit on a zero-area triangle (it has no normal; such triangles are never hit)", mask)

    if check_occluded:
        occ = field.occluded(origins, directions, t_max=t_max, t_min=t_min)
        if occ.shape != (n,) or occ.dtype != np.bool_:
            problems.append(f"occluded: shape {occ.shape} dtype {occ.dtype}, expected ({n},) bool")
        else:
            report("occluded != (cast_rays t < inf)", occ != f_hit)
            report("occluded != brute force", occ != b_hit)
    return problems


def assert_exact(field, reference, origins, directions, t_min=0.0, t_max=np.inf, label="",
                 check_occluded=True, check_geometry=True):
    problems = compare(field, reference, origins, directions, t_min, t_max, check_occluded,
                       check_geometry)
    if problems:
        raise AssertionError(f"[{label}] backend={field.backend} level={field.directions.level} "
                             f"n={field.resolution}: " + "\n  ".join(problems))


def _brute_raw(held, o, d, lo, hi):
    """Brute force over the triangles as ``held``: (t, index into held's arrays or -1)."""
    n = len(o)
    g = held.geometry
    t = np.full(n, np.inf)
    tri = np.full(n, -1, np.int64)
    inst = np.full(n, -1, np.int64)
    if len(g.tris) or len(g.inst_tris):
        _closest_all(g.tris, g.inst_tris, g.inst_start, g.inst_inv, np.ascontiguousarray(o, float),
                     np.ascontiguousarray(d, float), lo, hi, t, tri, inst, np.zeros((n, 2)))
    return t, np.where(inst >= 0, len(g.tris) + tri, tri)


def brute(reference, origins, directions, t_min=0.0, t_max=np.inf, movers="instanced"):
    """(t, mesh_id, prim_id) of brute force over the scene (or snapshot) as a field with
    ``movers`` holds it."""
    snap = reference if isinstance(reference, Snapshot) else Snapshot(reference)
    held = snap.holding(movers)
    lo, hi = _windows(len(origins), t_min, t_max)
    t, k = _brute_raw(held, origins, directions, lo, hi)
    hit = k >= 0
    k = np.maximum(k, 0)
    if not len(held.mesh_of):
        return t, np.full(len(t), -1), np.full(len(t), -1)
    return t, np.where(hit, held.mesh_of[k], -1), np.where(hit, held.prim_of[k], -1)
