"""Per-direction tile grids: the rotated cuboid of each stored direction.

For direction l with unit vector v, the basis (e1, e2, v) rotates v onto the canonical z axis.
A point p projects to tile coordinates x = (e1.(p - c) - u0) / du and y = (e2.(p - c) - w0) / dw,
with depth s = v.(p - c), where c is a fixed world centre (kept so that float32 GPU arithmetic
works on small numbers whatever the scene's offset). Tile (i, j) is the beam over the square
[i, i+1] x [j, j+1]; the cuboid is that n x n base times the depth range [s_lo, s_hi].
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ._linalg import transform_rows

# tile units: every stored list holds each triangle in every tile it comes within this margin of
# (the CPU fill exactly this, the GL tiler's float32 slack more), far above float64 projection
# error (~1e-13 tile units); the ordered lists' depth and sub-cell ranges are widened by it too,
# and the traversal's own margins (traversal.WALK_EPS) stay far inside it
LIST_EPS = 1e-7
MAX_RESOLUTION = 4096   # tiles a side of any grid a field builds or loads


@nb.njit(cache=True, inline="always")
def project_point(basis, centre, origin, inv_size, l, p):
    """(x, y, s) of world point p in direction l's grid: tile coordinates and depth (float64; the
    one projection every numba kernel uses, so the tilers and the lists agree to the bit)."""
    return project_point_in(basis, centre[0], centre[1], centre[2], origin[l, 0], origin[l, 1],
                            inv_size[l, 0], inv_size[l, 1], l, p)


@nb.njit(cache=True, inline="always")
def project_point_in(basis, cx, cy, cz, u0, w0, inv_du, inv_dw, l, p):
    """project_point with the centre (cx, cy, cz), direction l's grid corner (u0, w0) and tiles
    per unit (inv_du, inv_dw) given as numbers: the traversal picks them per grid (the static
    one, the dynamic one, a mover's own) without handing arrays around."""
    rx = p[0] - cx
    ry = p[1] - cy
    rz = p[2] - cz
    x = (basis[l, 0, 0] * rx + basis[l, 0, 1] * ry + basis[l, 0, 2] * rz - u0) * inv_du
    y = (basis[l, 1, 0] * rx + basis[l, 1, 1] * ry + basis[l, 1, 2] * rz - w0) * inv_dw
    s = basis[l, 2, 0] * rx + basis[l, 2, 1] * ry + basis[l, 2, 2] * rz
    return x, y, s


def direction_bases(vectors: np.ndarray) -> np.ndarray:
    """(L, 3, 3) orthonormal rows (e1, e2, v) for every direction v."""
    v = np.asarray(vectors, dtype=np.float64)
    helper = np.where((np.abs(v[:, 0]) < 0.9)[:, None], [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(v, helper)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(v, e1)
    return np.ascontiguousarray(np.stack([e1, e2, v], axis=1))


def extreme_points(points: np.ndarray, indices: bool = False) -> np.ndarray:
    """The points that can be extreme along some axis: the convex hull's vertices (or, with
    ``indices``, their row numbers).

    Every direction's cuboid is the extent of the points along its three axes, which only hull
    vertices can attain; projecting those alone makes fitting cheap enough to redo at every
    dynamic update. Flat or tiny sets (no 3D hull) are used whole.
    """
    pts = np.asarray(points, dtype=np.float64)
    rows = np.arange(len(pts))
    if len(pts) > 64:
        from scipy.spatial import ConvexHull, QhullError

        try:
            rows = ConvexHull(pts).vertices
        except (QhullError, ValueError):
            pass
    return rows if indices else pts[rows]


FIT_CHUNK = 4096   # points projected at a time by GridFrames.fit


@dataclass
class GridFrames:
    """The n x n tile grids of all L directions over one set of triangles."""

    basis: np.ndarray      # (L, 3, 3) rows e1, e2, v
    centre: np.ndarray     # (3,) world point the projections are taken about
    origin: np.ndarray     # (L, 2) u0, w0 of tile (0, 0)'s corner
    inv_size: np.ndarray   # (L, 2) 1/du, 1/dw: tiles per world unit
    depth: np.ndarray      # (L, 2) s_lo, s_hi of the cuboid along v
    n: int

    @classmethod
    def fit(cls, basis: np.ndarray, centre: np.ndarray, points: np.ndarray, n: int,
            scale: float, hull_points: bool = False) -> "GridFrames":
        """Grids whose cuboids hold ``points`` (world, (P, 3)) for every direction.

        ``scale`` is a length of the scene (its diagonal); the cuboid is padded by a tiny part
        of it so that no vertex lies on the outer boundary, and a flat extent (a planar scene
        seen edge-on) still gets tiles of a positive size. ``hull_points``: the points are
        already hull vertices (Scene.dynamic_hull_points), so no hull is taken again.
        """
        L = len(basis)
        if len(points) == 0:
            origin = np.zeros((L, 2))
            return cls(basis, centre, origin, np.ones((L, 2)), np.zeros((L, 2)), n)
        rel = (np.asarray(points, np.float64) if hull_points else extreme_points(points)) - centre
        # (P, L, 3) per chunk of points: one BLAS product with the L bases stacked (3 L columns
        # wide, where BLAS is much faster than einsum; refitted at every dynamic update), in
        # chunks so that the
        # hulls of many movers never make a temporary of hundreds of MiB
        stacked = basis.reshape(-1, 3).T
        lo = np.full((L, 3), np.inf)
        hi = np.full((L, 3), -np.inf)
        for a in range(0, len(rel), FIT_CHUNK):
            proj = (rel[a:a + FIT_CHUNK] @ stacked).reshape(-1, L, 3)
            np.minimum(lo, proj.min(axis=0), out=lo)
            np.maximum(hi, proj.max(axis=0), out=hi)
        pad = 1e-7 * scale + 1e-300
        lo -= pad
        hi += pad
        size = (hi[:, :2] - lo[:, :2]) / n
        return cls(basis=basis, centre=np.asarray(centre, np.float64), origin=lo[:, :2].copy(),
                   inv_size=1.0 / size, depth=np.stack([lo[:, 2], hi[:, 2]], axis=1), n=n)

    @property
    def n_tiles(self) -> int:
        return len(self.basis) * self.n * self.n

    def project(self, l: int, points: np.ndarray) -> np.ndarray:
        """(P, 3) tile coordinates x, y and depth s of world points in direction l (for tests)."""
        q = transform_rows(points - self.centre, self.basis[l])
        q[:, 0] = (q[:, 0] - self.origin[l, 0]) * self.inv_size[l, 0]
        q[:, 1] = (q[:, 1] - self.origin[l, 1]) * self.inv_size[l, 1]
        return q
