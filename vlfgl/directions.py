"""Directions: recursive subdivision of a regular tetrahedron, one per antipodal pair.

Beams are undirected, so a direction and its opposite share one stored vector: the subdivided
tetrahedron's vertices (and, implicitly, their antipodes) are folded onto one hemisphere and
merged. The nearest stored direction (the argmax of |dot|) is found in constant time through a
lookup grid over the octahedral parameterisation of the hemisphere [Slater 2002's precomputed
index image]: every cell lists the few directions that can be nearest somewhere inside it, so a
query tests only those.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from ._validate import as_float_rows, as_int_in_range

MAX_LEVEL = 5   # 1957 directions; level 6 (8005) would need L x n^2 tiles no field can hold
MAX_EXTRA = 1024    # directions of the caller's own, on top of the subdivision's
PARALLEL_TOL = 1e-12    # |cos| >= 1 - this: two directions are one (their angle below about sqrt(2 PARALLEL_TOL))
SOLID_ANGLE_SAMPLES = 1 << 20   # directions behind solid_angles(), in batches of SOLID_ANGLE_BATCH
SOLID_ANGLE_BATCH = 1 << 18
SOLID_ANGLE_SEED = 20260101
NEAREST_BLOCK = 1024    # rays a parallel task of nearest_many takes in turn


def _tetrahedron_points(level: int) -> np.ndarray:
    verts = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / np.sqrt(3.0)
    faces = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    for _ in range(level):
        # Split every face into four through its (re-normalised) edge midpoints.
        a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
        ab, bc, ca = (a + b), (b + c), (c + a)
        mids = np.concatenate([ab, bc, ca])
        mids /= np.linalg.norm(mids, axis=1)[:, None]
        base = len(verts)
        nf = len(faces)
        verts = np.concatenate([verts, mids])
        iab = base + np.arange(nf)
        ibc = base + nf + np.arange(nf)
        ica = base + 2 * nf + np.arange(nf)
        faces = np.concatenate([
            np.stack([faces[:, 0], iab, ica], 1), np.stack([iab, faces[:, 1], ibc], 1),
            np.stack([ica, ibc, faces[:, 2]], 1), np.stack([iab, ibc, ica], 1)])
        verts, faces = _merge(verts, faces)
    return verts


def check_extra(extra, name: str = "extra") -> np.ndarray:
    """``extra`` as unit rows folded onto the hemisphere ((0, 3) for None); zero rows, rows
    parallel to each other and more than MAX_EXTRA rows are a ValueError naming ``name``."""
    if extra is None:
        return np.zeros((0, 3))
    try:
        e = np.asarray(extra, dtype=np.float64) if not isinstance(extra, (str, bytes)) else None
    except (TypeError, ValueError):
        e = None
    if e is None or e.ndim not in (1, 2) or e.shape[-1] != 3:
        raise ValueError(f"{name}: expected a 3-vector or an (k, 3) array of directions, got {extra!r:.80}")
    e = as_float_rows(name, e.reshape(-1, 3))
    if len(e) > MAX_EXTRA:
        raise ValueError(f"{name}: at most {MAX_EXTRA} directions, got {len(e)}")
    zero = ~np.any(e != 0.0, axis=1)
    if zero.any():
        raise ValueError(f"{name}: row {int(np.flatnonzero(zero)[0])} has zero length")
    e = e / np.abs(e).max(axis=1, keepdims=True)      # no overflow or underflow in the norm
    unit = _fold(e / np.linalg.norm(e, axis=1)[:, None])
    cos = np.abs(unit @ unit.T)
    np.fill_diagonal(cos, 0.0)
    if len(e) > 1 and cos.max() >= 1.0 - PARALLEL_TOL:
        i, j = np.unravel_index(int(np.argmax(cos)), cos.shape)
        raise ValueError(f"{name}: rows {min(i, j)} and {max(i, j)} are parallel (one beam direction)")
    return np.ascontiguousarray(unit)


def _merge(verts: np.ndarray, faces: np.ndarray):
    keys = np.round(verts * 1e9).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return verts[first], inverse.reshape(-1)[faces]


def _fold(v: np.ndarray) -> np.ndarray:
    """Flip each vector onto the canonical hemisphere (z > 0, ties broken by y then x)."""
    eps = 1e-12
    flip = (v[:, 2] < -eps) | ((np.abs(v[:, 2]) <= eps) & ((v[:, 1] < -eps) |
                                                           ((np.abs(v[:, 1]) <= eps) & (v[:, 0] < 0))))
    return np.where(flip[:, None], -v, v)


def _octa_ab(v: np.ndarray) -> np.ndarray:
    """Hemisphere point -> rotated octahedral coordinates (a, b) in [-1, 1]^2."""
    v = np.where((v[:, 2] < 0)[:, None], -v, v)
    p = v / np.abs(v).sum(axis=1)[:, None]
    return np.stack([p[:, 0] + p[:, 1], p[:, 0] - p[:, 1]], axis=1)


def _ab_to_dir(ab: np.ndarray) -> np.ndarray:
    px = 0.5 * (ab[..., 0] + ab[..., 1])
    py = 0.5 * (ab[..., 0] - ab[..., 1])
    pz = 1.0 - np.abs(px) - np.abs(py)
    d = np.stack([px, py, np.maximum(pz, 0.0)], axis=-1)
    return d / np.linalg.norm(d, axis=-1)[..., None]


class DirectionSet:
    """L unit directions on a hemisphere from a subdivided tetrahedron, with O(1) nearest().

    ``extra``: directions of the caller's choosing ((k, 3) or one 3-vector, any length but
    zero), each stored exactly as given up to its length and sign: a ray along one (a sun's
    shadow ray, an orthographic view's) is parallel to its beams. One parallel to a subdivision
    direction (to PARALLEL_TOL) takes that direction's place; two parallel extras are an error.
    ``extra_ids[k]``: the index of extra k among ``vectors``."""

    def __init__(self, level: int = 3, extra=None):
        self.level = as_int_in_range("level", level, 0, MAX_LEVEL)
        pts = _fold(_tetrahedron_points(self.level))
        keys = np.round(pts * 1e9).astype(np.int64)
        _, first = np.unique(keys, axis=0, return_index=True)
        vectors = pts[np.sort(first)]
        extra = check_extra(extra)
        ids = np.empty(len(extra), np.int64)
        n_subdivision = len(vectors)
        for k, e in enumerate(extra):
            cos = np.abs(vectors[:n_subdivision] @ e)
            near = int(np.argmax(cos))
            if cos[near] >= 1.0 - PARALLEL_TOL and near not in ids[:k]:
                vectors[near] = e           # in place of a subdivision direction
                ids[k] = near
            else:
                vectors = np.concatenate([vectors, e[None]])
                ids[k] = len(vectors) - 1
        self.vectors = np.ascontiguousarray(vectors)
        self.extra = extra
        self.extra_ids = ids
        self.max_angle = self._covering_radius()
        self._build_lookup()
        self._solid_angles = None

    def __len__(self) -> int:
        return len(self.vectors)

    def __repr__(self) -> str:
        more = f", extra={len(self.extra)}" if len(self.extra) else ""
        return (f"DirectionSet(level={self.level}{more}, L={len(self)}, "
                f"max_angle={np.degrees(self.max_angle):.2f} deg)")

    # -- the honest bound ------------------------------------------------------------------------
    def _covering_radius(self) -> float:
        """Largest angle from any unit vector to its nearest stored direction (or its opposite).

        The stored vectors and their antipodes form a centrally symmetric point set; the largest
        empty cap of a spherical point set is centred on a vertex of its spherical Voronoi diagram,
        i.e. on the normal of a facet of its convex hull, so the bound is exact up to rounding.
        """
        from scipy.spatial import ConvexHull

        both = np.concatenate([self.vectors, -self.vectors])
        hull = ConvexHull(both)
        normals = hull.equations[:, :3]
        offsets = -hull.equations[:, 3]            # plane distance from the origin
        cosines = np.clip(offsets / np.linalg.norm(normals, axis=1), -1.0, 1.0)
        return float(np.arccos(cosines.min())) + 1e-12

    # -- constant-time lookup --------------------------------------------------------------------
    def _build_lookup(self) -> None:
        L = len(self.vectors)
        grid = int(max(8, 4 * np.ceil(np.sqrt(L))))
        edges = np.linspace(-1.0, 1.0, grid + 1)
        a0, b0 = np.meshgrid(edges[:-1], edges[:-1], indexing="ij")
        a1, b1 = a0 + 2.0 / grid, b0 + 2.0 / grid
        centre = _ab_to_dir(np.stack([(a0 + a1) / 2, (b0 + b1) / 2], -1))
        # A cell's image on the sphere is bounded by great-circle arcs whose ends are the square's
        # corners and the points where its sides cross the octahedron's folds (a = b, a = -b), so
        # the farthest point of the cell from its centre direction is one of those.
        ring = [np.stack([a0, b0], -1), np.stack([a1, b0], -1), np.stack([a1, b1], -1),
                np.stack([a0, b1], -1)]
        for lo, hi, fixed, horizontal in ((a0, a1, b0, True), (a0, a1, b1, True),
                                           (b0, b1, a0, False), (b0, b1, a1, False)):
            for sign in (1.0, -1.0):           # fold lines a = b and a = -b
                cross = np.clip(sign * fixed, lo, hi)
                ring.append(np.stack([cross, fixed], -1) if horizontal else np.stack([fixed, cross], -1))
        radius = np.zeros(centre.shape[:2])
        for pt in ring:
            cosang = np.clip(np.einsum("ijk,ijk->ij", centre, _ab_to_dir(pt)), -1.0, 1.0)
            radius = np.maximum(radius, np.arccos(cosang))
        radius = radius * (1.0 + 1e-9) + 1e-9

        centres = centre.reshape(-1, 3)
        radius = radius.reshape(-1)
        counts = []
        items = []
        # cells in batches, so that a cells x L angle table never takes more than ~64 MiB
        batch = max(1, (1 << 23) // L)
        for a in range(0, len(centres), batch):
            ang = np.arccos(np.clip(np.abs(centres[a:a + batch] @ self.vectors.T), 0.0, 1.0))
            limit = ang.min(axis=1) + 2.0 * radius[a:a + batch]
            cand = ang <= limit[:, None]
            # candidates of a cell, nearest-to-centre first so that typical queries settle early
            order = np.argsort(np.where(cand, ang, np.inf), axis=1, kind="stable")
            for i, c in enumerate(cand.sum(axis=1)):
                counts.append(c)
                items.append(order[i, :c])
        counts = np.array(counts)
        self._grid = grid
        self._cell_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._cell_items = np.concatenate(items).astype(np.int64)
        self.max_candidates = int(counts.max())

    def solid_angles(self) -> np.ndarray:
        """(L,) the solid angle (steradians) of the directions nearer to each stored vector v than
        to any other (v's cell; -v has a cell of the same size): sum 2 pi. Estimated once from
        SOLID_ANGLE_SAMPLES directions of a fixed random sequence (relative error ~ 1 / sqrt of
        a cell's share of them), then kept."""
        if self._solid_angles is None:
            rng = np.random.default_rng(SOLID_ANGLE_SEED)
            counts = np.zeros(len(self), np.int64)
            for _ in range(SOLID_ANGLE_SAMPLES // SOLID_ANGLE_BATCH):
                counts += np.bincount(self.nearest(rng.normal(size=(SOLID_ANGLE_BATCH, 3))), minlength=len(self))
            self._solid_angles = 2.0 * np.pi * counts / counts.sum()
        return self._solid_angles

    @property
    def lookup(self):
        """(grid, cell_offsets, cell_items, vectors): the arrays numba kernels take."""
        return self._grid, self._cell_offsets, self._cell_items, self.vectors

    def nearest(self, d) -> np.ndarray:
        d = as_float_rows("d", d, allow_empty=False)
        zero = ~np.any(d != 0.0, axis=1)
        if zero.any():
            raise ValueError(f"d: row {int(np.flatnonzero(zero)[0])} has zero length")
        out = np.empty(len(d), np.int64)
        nearest_many(d, self._grid, self._cell_offsets, self._cell_items, self.vectors, out)
        return out


@nb.njit(cache=True, inline="always")
def nearest_direction(dx, dy, dz, grid, cell_offsets, cell_items, vectors):
    """Index of the stored direction maximising |dot(d, v)|, testing only its cell's candidates."""
    if dz < 0.0:
        dx, dy, dz = -dx, -dy, -dz
    # scale by the largest component first: |dx| + |dy| + dz would overflow near 1e308
    m = max(abs(dx), max(abs(dy), dz))
    dx /= m
    dy /= m
    dz /= m
    s = abs(dx) + abs(dy) + dz
    px = dx / s
    py = dy / s
    ia = int((px + py + 1.0) * 0.5 * grid)
    ib = int((px - py + 1.0) * 0.5 * grid)
    ia = min(max(ia, 0), grid - 1)
    ib = min(max(ib, 0), grid - 1)
    cell = ia * grid + ib
    best = -1.0
    best_i = 0
    for k in range(cell_offsets[cell], cell_offsets[cell + 1]):
        i = cell_items[k]
        c = abs(dx * vectors[i, 0] + dy * vectors[i, 1] + dz * vectors[i, 2])
        if c > best:
            best = c
            best_i = i
    return best_i


@nb.njit(parallel=True, cache=True)
def nearest_many(d, grid, cell_offsets, cell_items, vectors, out):
    """out[r] = nearest_direction of row r of d, for every row (in parallel, NEAREST_BLOCK rows a
    task). A row equal to the one before it in its block takes that row's answer: the rays of
    a sun or of an orthographic camera share one direction, and the comparison costs less
    than the look-up (the same direction, the same answer)."""
    n = d.shape[0]
    for blk in nb.prange((n + NEAREST_BLOCK - 1) // NEAREST_BLOCK):
        a = blk * NEAREST_BLOCK
        for r in range(a, min(n, a + NEAREST_BLOCK)):
            if r > a and d[r, 0] == d[r - 1, 0] and d[r, 1] == d[r - 1, 1] and d[r, 2] == d[r - 1, 2]:
                out[r] = out[r - 1]
            else:
                out[r] = nearest_direction(d[r, 0], d[r, 1], d[r, 2], grid, cell_offsets, cell_items, vectors)
