"""Shared helpers of the correctness suite: scene builders, ray generators, the brute-force compare.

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

import functools
import os
from pathlib import Path

import numba as nb
import numpy as np

import vlfgl
from vlfgl.bruteforce import MOVERS, _closest_all, scene_geometry
from vlfgl.geometry import barycentric, intersect_sheared, map_ray_into, ray_shear

RTOL = 1e-9


# -- environment -----------------------------------------------------------------------------------
@functools.lru_cache(maxsize=None)
def gl_unavailable_reason(path=None):
    """None when a GL 4.5 context can be created, else the GLUnavailable message."""
    from vlfgl.glcontext import GLUnavailable, get_context

    try:
        get_context(path)
    except GLUnavailable as exc:
        return str(exc)
    return None


def skip_unless_gl(backend="gl", path=None):
    import pytest

    if backend == "gl":
        reason = gl_unavailable_reason(path)
        if reason is not None:
            pytest.skip(f"GLUnavailable: {reason}")


def scenes_dir() -> Path:
    env = os.environ.get("VLFGL_SCENES")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "shared" / "scenes"


def shared_scene(name: str) -> Path:
    """The path of a file of the shared scenes folder, or pytest.skip with the reason."""
    import pytest

    path = scenes_dir() / name
    if not path.is_file():
        pytest.skip(f"{path} is absent (the shared test scenes are not checked out; set VLFGL_SCENES)")
    return path


def load_real_mesh(name: str):
    """A trimesh.Trimesh from the shared scenes folder, or pytest.skip with the reason."""
    import trimesh

    return trimesh.load(shared_scene(name), force="mesh")


def repo_root() -> Path:
    return Path(__file__).resolve().parents[1]


# -- geometry builders -----------------------------------------------------------------------------
def translate(offset):
    p = np.eye(4)
    p[:3, 3] = offset
    return p


def rotation(axis, angle):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    C = 1 - c
    R = np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                  [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                  [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])
    p = np.eye(4)
    p[:3, :3] = R
    return p


def pose(rot_axis=(0, 0, 1), angle=0.0, offset=(0, 0, 0), scale=1.0):
    p = rotation(rot_axis, angle)
    p[:3, :3] = p[:3, :3] @ (np.diag(np.broadcast_to(np.asarray(scale, float), 3)))
    p[:3, 3] = offset
    return p


def soup(n, seed, size=0.25, scale=1.0, offset=(0.0, 0.0, 0.0)):
    """(vertices, faces) of n random triangles in the unit cube (times scale, plus offset)."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.0, 1.0, (n, 1, 3))
    tris = centres + rng.normal(0.0, size, (n, 3, 3))
    v = tris.reshape(-1, 3) * scale + np.asarray(offset, float)
    f = np.arange(3 * n).reshape(-1, 3)
    return v, f


def tris_mesh(tris):
    tris = np.asarray(tris, float).reshape(-1, 3, 3)
    return tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3)


def needles_and_specks(seed, n_needles=40, n_specks=40, extent=1.0):
    """Needle triangles (long, hair-thin) and specks (far smaller than any tile), mixed."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_needles):
        a = rng.uniform(0, extent, 3)
        b = rng.uniform(0, extent, 3)
        w = rng.normal(0, 1, 3)
        w *= 10.0 ** rng.uniform(-9, -4) * extent / np.linalg.norm(w)
        out.append([a, b, a + w] if rng.random() < 0.5 else [a, b, 0.5 * (a + b) + w])
    for _ in range(n_specks):
        c = rng.uniform(0, extent, 3)
        out.append(c + rng.normal(0, 10.0 ** rng.uniform(-8, -4) * extent, (3, 3)))
    return tris_mesh(np.array(out))


def degenerate_triangles(seed, n=10):
    """Exactly zero-area triangles: collinear corners, two equal corners, all three equal.

    Coordinates are multiples of 1/64, so the collinear third corner a + 3/8 (b - a) is exact."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        a = rng.integers(0, 65, 3) / 64.0
        b = rng.integers(0, 65, 3) / 64.0
        kind = k % 3
        if kind == 0:
            out.append([a, b, a + 0.375 * (b - a)])     # collinear, exactly
        elif kind == 1:
            out.append([a, b, a])
        else:
            out.append([a, a, a])
    return np.array(out)


def plane_grid(k=8, size=1.0, z=0.0):
    """A flat k x k grid of 2 k^2 coplanar triangles in the plane z = z."""
    xs = np.linspace(0, size, k + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1)
    idx = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f


def procedural_meshes():
    """The built-in trimesh.creation meshes, named."""
    import trimesh.creation as tc

    return {
        "icosphere": tc.icosphere(subdivisions=2),
        "box": tc.box(extents=(1.0, 2.0, 0.5)),
        "torus": tc.torus(major_radius=1.0, minor_radius=0.3, major_sections=24, minor_sections=12),
        "capsule": tc.capsule(height=1.0, radius=0.4, count=(12, 12)),
        "cylinder": tc.cylinder(radius=0.5, height=1.5, sections=24),
        "annulus": tc.annulus(r_min=0.3, r_max=0.8, height=0.4, sections=24),
    }


def room_scene(dynamic_objects=False):
    """A closed room (an inward-facing box, 10 x 6 x 8) with a few objects inside."""
    import trimesh.creation as tc

    scene = vlfgl.Scene()
    walls = tc.box(extents=(10.0, 6.0, 8.0))
    walls.invert()
    scene.add(walls, name="walls")
    scene.add(tc.icosphere(subdivisions=2, radius=1.0), pose=translate((-2.0, -1.5, 0.5)),
              dynamic=dynamic_objects, name="ball")
    scene.add(tc.box(extents=(1.5, 1.0, 2.0)), pose=pose((0, 1, 0), 0.6, (2.5, -2.0, -1.0)),
              dynamic=dynamic_objects, name="crate")
    scene.add(tc.capsule(height=1.5, radius=0.4, count=(10, 10)), pose=translate((0.5, 1.0, 2.0)),
              dynamic=dynamic_objects, name="pill")
    return scene


def scene_of(*meshes, dynamic=False):
    scene = vlfgl.Scene()
    for m in meshes:
        scene.add(m, dynamic=dynamic)
    return scene


def scaled_copy(mesh, scale=1.0, offset=0.0):
    """(vertices, faces) of a trimesh or (V, F) pair, scaled then offset."""
    if hasattr(mesh, "vertices"):
        v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    else:
        v, f = mesh
    return np.asarray(v, float) * scale + offset, np.asarray(f)


# -- rays ------------------------------------------------------------------------------------------
def scene_extent(tris):
    pts = tris.reshape(-1, 3)
    lo, hi = pts.min(0), pts.max(0)
    return lo, hi, float(np.linalg.norm(hi - lo)) or 1.0


def random_directions(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1)[:, None]


def random_rays(tris, n, rng, outside=0.5):
    """Origins inside the bounds and (a part ``outside``) around them, random directions."""
    lo, hi, diag = scene_extent(tris)
    centre = 0.5 * (lo + hi)
    o = rng.uniform(lo, hi, (n, 3))
    m = int(n * outside)
    o[:m] = centre + random_directions(rng, m) * diag * rng.uniform(0.6, 3.0, (m, 1))
    d = random_directions(rng, n)
    # aim half of the outside origins towards the scene so they see something
    k = m // 2
    target = rng.uniform(lo, hi, (k, 3))
    d[:k] = target - o[:k]
    return o, d


def edge_points(tris, rng, k_random=1):
    """Edge midpoints and random points on every edge."""
    a = tris
    b = np.roll(tris, -1, axis=1)
    pts = [0.5 * (a + b)]
    for _ in range(k_random):
        w = rng.uniform(0, 1, (len(tris), 3, 1))
        pts.append(a + w * (b - a))
    return np.concatenate([p.reshape(-1, 3) for p in pts])


def aimed_rays(targets, tris, rng, n=None, dist=(0.3, 2.0)):
    """Rays from random origins around the scene towards ``targets`` (vertices, edges, ...)."""
    targets = np.asarray(targets, float)
    if n is not None and len(targets) > n:
        targets = targets[rng.choice(len(targets), n, replace=False)]
    _, _, diag = scene_extent(tris)
    d = random_directions(rng, len(targets)) * diag * rng.uniform(*dist, (len(targets), 1))
    return targets - d, d


def aimed_targets(tris, rng, n):
    """Vertices, edge midpoints, random edge points and centroids (n of each at most)."""
    out = {}
    verts = tris.reshape(-1, 3)
    out["vertices"] = verts[rng.choice(len(verts), min(n, len(verts)), replace=False)]
    e = edge_points(tris, rng)
    out["edges"] = e[rng.choice(len(e), min(n, len(e)), replace=False)]
    c = tris.mean(axis=1)
    out["centroids"] = c[rng.choice(len(c), min(n, len(c)), replace=False)]
    return out


def axis_rays(tris, rng, n):
    """Exactly axis-parallel rays (+-x, +-y, +-z), some through vertices and edge midpoints."""
    lo, hi, diag = scene_extent(tris)
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    d = axes[rng.integers(0, 6, n)]
    o = rng.uniform(lo, hi, (n, 3))
    k = n // 2
    verts = np.concatenate([tris.reshape(-1, 3), edge_points(tris, rng, 0)])
    t = verts[rng.integers(0, len(verts), k)]
    o[:k] = t - d[:k] * diag * 2.0
    return o, d


def stored_direction_rays(tris, ds, rng, n):
    """Directions exactly equal to stored directions and their negatives, aimed at the scene."""
    lo, hi, diag = scene_extent(tris)
    v = np.concatenate([ds.vectors, -ds.vectors])
    d = v[rng.integers(0, len(v), n)]
    targets = np.concatenate([rng.uniform(lo, hi, (n // 2, 3)),
                              tris.reshape(-1, 3)[rng.integers(0, tris.size // 3, n - n // 2)]])
    o = targets - d * diag * rng.uniform(0.0, 2.0, (n, 1))
    return o, d


def between_direction_rays(tris, ds, rng, n):
    """Directions exactly half-way between two neighbouring stored directions (or antipodes)."""
    lo, hi, diag = scene_extent(tris)
    v = ds.vectors
    if len(v) < 2:
        return stored_direction_rays(tris, ds, rng, n)
    dots = v @ v.T
    np.fill_diagonal(dots, 0.0)
    nb_idx = np.argmax(np.abs(dots), axis=1)
    i = rng.integers(0, len(v), n)
    j = nb_idx[i]
    sign = np.sign(dots[i, j])[:, None]
    d = v[i] + sign * v[j]
    d /= np.linalg.norm(d, axis=1)[:, None]
    d *= rng.choice([-1.0, 1.0], (n, 1))
    targets = rng.uniform(lo, hi, (n, 3))
    o = targets - d * diag * rng.uniform(0.0, 2.0, (n, 1))
    return o, d


def grazing_rays(tris, rng, n):
    """Rays lying in a triangle's plane: along its edges and across its interior."""
    nz = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1) > 0
    cand = np.flatnonzero(nz)
    if len(cand) == 0:
        cand = np.arange(len(tris))
    pick = tris[cand[rng.integers(0, len(cand), n)]]
    _, _, diag = scene_extent(tris)
    e = pick[:, 1] - pick[:, 0]
    nrm = np.cross(e, pick[:, 2] - pick[:, 0])
    half = n // 2
    d = np.empty((n, 3))
    o = np.empty((n, 3))
    # along an edge, starting before it
    d[:half] = e[:half]
    o[:half] = pick[:half, 0] - e[:half] * rng.uniform(0.1, 3.0, (half, 1))
    # in the plane through the centroid
    inplane = np.cross(nrm[half:], rng.normal(size=(n - half, 3)))
    inplane[np.linalg.norm(inplane, axis=1) == 0] = e[half:][np.linalg.norm(inplane, axis=1) == 0]
    d[half:] = inplane
    c = pick[half:].mean(axis=1)
    o[half:] = c - inplane / np.linalg.norm(inplane, axis=1)[:, None] * diag * rng.uniform(0.1, 2.0, (n - half, 1))
    bad = np.linalg.norm(d, axis=1) == 0
    d[bad] = [1.0, 0.0, 0.0]
    return o, d


def on_triangle_rays(tris, rng, n):
    """Origins exactly on a triangle (barycentric points, corners, edge midpoints)."""
    pick = tris[rng.integers(0, len(tris), n)]
    w = rng.dirichlet([1.0, 1.0, 1.0], n)
    k = n // 4
    w[:k] = np.eye(3)[rng.integers(0, 3, k)]
    w[k:2 * k] = np.array([0.5, 0.5, 0.0])[np.argsort(rng.random((k, 3)), axis=1)]
    o = np.einsum("nk,nkj->nj", w, pick)
    d = random_directions(rng, n)
    return o, d


def standard_ray_cases(tris, ds, rng, n=2000):
    """The ray families every static test runs, as a dict name -> (origins, directions)."""
    cases = {"random": random_rays(tris, n, rng)}
    for name, tgt in aimed_targets(tris, rng, n // 4).items():
        cases[f"aimed_{name}"] = aimed_rays(tgt, tris, rng)
    cases["axis"] = axis_rays(tris, rng, n // 2)
    cases["stored_dirs"] = stored_direction_rays(tris, ds, rng, n // 2)
    cases["between_dirs"] = between_direction_rays(tris, ds, rng, n // 2)
    cases["grazing"] = grazing_rays(tris, rng, n // 4)
    cases["on_triangle"] = on_triangle_rays(tris, rng, n // 4)
    return cases


# -- the comparison --------------------------------------------------------------------------------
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
            nrm = np.cross(own[:, 1] - own[:, 0], own[:, 2] - own[:, 0])
            ln = np.linalg.norm(nrm, axis=1)
            nrm = nrm / np.where(ln > 0, ln, 1.0)[:, None]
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


# -- tile-list checks --------------------------------------------------------------------------------
def csr_keys(offsets, ids, n_tris):
    """Sorted int64 keys tile * n_tris + id of a CSR list (ids are ascending within a tile)."""
    tiles = np.repeat(np.arange(len(offsets) - 1, dtype=np.int64), np.diff(offsets))
    keys = tiles * n_tris + np.asarray(ids, np.int64)
    if len(keys) > 1 and not np.all(keys[1:] > keys[:-1]):
        keys = np.unique(keys)
    return keys


def not_in(a, b):
    """Elements of sorted a that are not in sorted b."""
    if len(b) == 0:
        return a
    pos = np.searchsorted(b, a).clip(max=len(b) - 1)
    return a[b[pos] != a]


def strictly_ascending_per_tile(offsets, ids):
    """True when every tile's ids are strictly ascending (sorted, no duplicates)."""
    ids = np.asarray(ids, np.int64)
    if len(ids) < 2:
        return True
    step_ok = ids[1:] > ids[:-1]
    starts = np.zeros(len(ids), bool)
    starts[offsets[:-1][np.diff(offsets) > 0]] = True
    return bool(np.all(step_ok | starts[1:]))


def project_all(frames, tris):
    """(L, T, 3, 2) float64 tile coordinates of every corner in every direction."""
    rel = tris.reshape(-1, 3) - frames.centre
    e = frames.basis[:, :2, :]                                   # (L, 2, 3)
    q = np.einsum("lij,pj->lpi", e, rel)                          # (L, P, 2)
    q = (q - frames.origin[:, None, :]) * frames.inv_size[:, None, :]
    return q.reshape(len(frames.basis), len(tris), 3, 2)


def sat_overlap(P, n, eps):
    """(L, T, n*n) bool: projected triangle P (L, T, 3, 2) overlaps tile square widened by eps.

    Separating axes: x, y and the three edge normals (complete for triangles, segments and points
    alike: a zero edge gives a zero axis, which never separates).
    """
    L, T = P.shape[:2]
    jj, ii = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    tile_i = ii.ravel().astype(float)                                # tile = j * n + i
    tile_j = jj.ravel().astype(float)
    lo_x, hi_x = tile_i - eps, tile_i + 1.0 + eps
    lo_y, hi_y = tile_j - eps, tile_j + 1.0 + eps
    xmin, xmax = P[..., 0].min(-1), P[..., 0].max(-1)
    ymin, ymax = P[..., 1].min(-1), P[..., 1].max(-1)
    ok = (xmin[..., None] <= hi_x) & (xmax[..., None] >= lo_x) & \
         (ymin[..., None] <= hi_y) & (ymax[..., None] >= lo_y)
    cx = 0.5 * (lo_x + hi_x)
    cy = 0.5 * (lo_y + hi_y)
    hw = 0.5 + eps
    for k in range(3):
        a = P[:, :, k]
        b = P[:, :, (k + 1) % 3]
        ax = -(b[..., 1] - a[..., 1])
        ay = b[..., 0] - a[..., 0]
        proj = ax[..., None] * P[..., 0] + ay[..., None] * P[..., 1]     # (L, T, 3)
        pmin, pmax = proj.min(-1), proj.max(-1)
        sc = ax[..., None] * cx + ay[..., None] * cy
        sr = (np.abs(ax) + np.abs(ay))[..., None] * hw
        ok &= ~((pmin[..., None] > sc + sr) | (pmax[..., None] < sc - sr))
    return ok


def sat_keys(frames, tris, eps):
    P = project_all(frames, tris)
    L, T = P.shape[:2]
    n = frames.n
    ok = sat_overlap(P, n, eps)                                  # (L, T, n*n)
    l, t, tile = np.nonzero(ok)
    return np.unique((l * n * n + tile).astype(np.int64) * T + t)


def direction_field_arrays(field):
    """Everything of a field's static lists that must agree between backends."""
    return {"_s_offsets": field._s_offsets, "_s_ids": field._s_ids,
            "_s_words": field._s_words}


def sat_entries(frames, tris, keys, eps):
    """bool per key (tile * T + t): does triangle t overlap its tile widened by eps (float64 SAT)?"""
    T = len(tris)
    n = frames.n
    keys = np.asarray(keys, np.int64)
    tile = keys // T
    t = keys % T
    l = tile // (n * n)
    rest = tile % (n * n)
    j = rest // n
    i = rest % n
    rel = tris[t] - frames.centre                                 # (K, 3, 3)
    e = frames.basis[l][:, :2, :]                                 # (K, 2, 3)
    q = np.einsum("kij,kcj->kci", e, rel)                         # (K, 3, 2)
    P = (q - frames.origin[l][:, None, :]) * frames.inv_size[l][:, None, :]
    lo_x, hi_x = i - eps, i + 1.0 + eps
    lo_y, hi_y = j - eps, j + 1.0 + eps
    ok = (P[:, :, 0].min(1) <= hi_x) & (P[:, :, 0].max(1) >= lo_x) & \
         (P[:, :, 1].min(1) <= hi_y) & (P[:, :, 1].max(1) >= lo_y)
    cx, cy, hw = i + 0.5, j + 0.5, 0.5 + eps
    for k in range(3):
        a, b = P[:, k], P[:, (k + 1) % 3]
        ax, ay = -(b[:, 1] - a[:, 1]), b[:, 0] - a[:, 0]
        proj = ax[:, None] * P[:, :, 0] + ay[:, None] * P[:, :, 1]
        sc = ax * cx + ay * cy
        sr = (np.abs(ax) + np.abs(ay)) * hw
        ok &= ~((proj.min(1) > sc + sr) | (proj.max(1) < sc - sr))
    return ok


def frames_for(ds, points, n, centre=None):
    """GridFrames of every direction of ds over ``points`` (as the field fits them)."""
    from vlfgl.frames import GridFrames, direction_bases

    pts = np.asarray(points, float).reshape(-1, 3)
    lo, hi = pts.min(0), pts.max(0)
    c = 0.5 * (lo + hi) if centre is None else np.asarray(centre, float)
    scale = float(np.linalg.norm(hi - lo)) or 1.0
    return GridFrames.fit(direction_bases(ds.vectors), c, pts, n, scale)


def world_from_tile(frames, l, xys):
    """World points whose tile coordinates in direction l are (x, y) and depth s: (P, 3)."""
    xys = np.asarray(xys, float)
    u = xys[:, 0] / frames.inv_size[l, 0] + frames.origin[l, 0]
    w = xys[:, 1] / frames.inv_size[l, 1] + frames.origin[l, 1]
    b = frames.basis[l]
    return frames.centre + u[:, None] * b[0] + w[:, None] * b[1] + xys[:, 2:3] * b[2]
