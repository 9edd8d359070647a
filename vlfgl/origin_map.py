"""The movers seen from one point: a cube map of directions around a batch's common origin.

A camera's rays all leave one point. For such a batch the instance grid's walk (a DDA per ray,
a box test per mover listed along the path) is replaced by one lookup: the directions around
the origin are binned on the six faces of a cube (face by the largest |component| of the
direction and its sign, cell by the other two components over it), and each cell lists the
movers whose posed box can be seen through it. A ray reads the list of its direction's cell
and clips itself to each listed mover's box in the mover's frame, as after the walk.

Exactness. A ray hits a mover only at a point p of its padded posed box (instances.py: the
padding covers the rounding of the ray mapped into the mover's frame), and p - o is the ray's
direction times t. So the ray's cell must list every mover whose padded box holds a point
in the direction of that cell. For each face (axis a, sign), the part of the box at depth z =
sign (p - o)_a >= delta is a convex polytope (the box's corners there and the crossings of its
edges with the plane z = delta); its perspective image on the face is the hull of its
vertices' images, whose bounding rectangle, widened by a rounding margin, is the box's
rectangle of cells. No point of the box nearer than delta in depth lies in the face's pyramid
(|other components| <= z) as long as delta < dist / sqrt(3), dist being a lower bound of the
box's distance from the origin; delta = dist / 2. A box that holds the origin (or nearly:
dist too small to bound a projection) is listed in every cell.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .geometry import map_point
from .tiling.boxes import BOX_EDGES

# cells a side of each cube face: a cell subtends ~1.8 degrees, so that a mover's box is listed
# in few cells outside its own image
RESOLUTION = 64
# the cells a ray's direction falls in are worked out in float64 to an ulp or so of u and v;
# every rectangle is widened by this much (in u, v, which span [-1, 1]), plus the rounding of its
# corners' own projection
UV_MARGIN = 1e-9
# a box nearer the origin than this x (the origin's and the box's coordinates' size) counts as
# holding it, and is listed everywhere: the distance bound comes from the origin mapped into the
# box's frame, which rounds by up to the pose's condition number (_linalg.MAX_POSE_CONDITION)
# times an ulp of that size, and must stay far below the distance it bounds
NEAR = 1e-6


@nb.njit(parallel=True, cache=True)
def shared_origin(o) -> bool:
    """Do all rows of o (N, 3) equal the first, to the bit?"""
    n = o.shape[0]
    if n == 0:
        return False
    x, y, z = o[0, 0], o[0, 1], o[0, 2]
    differ = 0
    for r in nb.prange(n):
        if o[r, 0] != x or o[r, 1] != y or o[r, 2] != z:
            differ += 1
    return differ == 0


@nb.njit(cache=True, inline="always")
def ray_cell(d0, d1, d2, res):
    """The cube-map cell of direction (d0, d1, d2) (not zero): face 2a (+) or 2a + 1 (-) of the
    axis a of the largest |component| (the lowest axis on a tie), then u, v = the other two
    components (in axis order) over |d_a|, cells of [-1, 1] numbered row (v) by row."""
    a0, a1, a2 = abs(d0), abs(d1), abs(d2)
    if a0 >= a1 and a0 >= a2:
        face = 0 if d0 > 0.0 else 1
        u = d1 / a0
        v = d2 / a0
    elif a1 >= a2:
        face = 2 if d1 > 0.0 else 3
        u = d0 / a1
        v = d2 / a1
    else:
        face = 4 if d2 > 0.0 else 5
        u = d0 / a2
        v = d1 / a2
    i = min(max(int(np.floor((u + 1.0) * 0.5 * res)), 0), res - 1)
    j = min(max(int(np.floor((v + 1.0) * 0.5 * res)), 0), res - 1)
    return (face * res + j) * res + i


@nb.njit(cache=True)
def _face_rects(o, corners, local_lo, local_hi, inv, edges, res, rects):
    """rects[m, f] = (i_lo, i_hi, j_lo, j_hi) of the cells of face f that may see box m
    (i_lo > i_hi: none)."""
    M = corners.shape[0]
    o_size = max(abs(o[0]), max(abs(o[1]), abs(o[2])))
    for m in range(M):
        # a lower bound of the box's distance from o: its distance in the box's own frame over
        # the largest stretch of the inverse pose (the Frobenius norm bounds the spectral one)
        lo_o = map_point(inv, m, o[0], o[1], o[2])
        gap2 = 0.0
        for k in range(3):
            g = max(local_lo[m, k] - lo_o[k], lo_o[k] - local_hi[m, k], 0.0)
            gap2 += g * g
        fro2 = 0.0
        for i in range(3):
            for k in range(3):
                fro2 += inv[m, i, k] * inv[m, i, k]
        dist = np.sqrt(gap2 / fro2)
        size = o_size
        for c in range(8):
            for k in range(3):
                size = max(size, abs(corners[m, c, k]))
        if dist <= NEAR * size:
            for f in range(6):
                rects[m, f, 0] = 0
                rects[m, f, 1] = res - 1
                rects[m, f, 2] = 0
                rects[m, f, 3] = res - 1
            continue
        delta = 0.5 * dist
        margin = UV_MARGIN + 1e-13 * size / delta
        for f in range(6):
            a = f >> 1
            sign = 1.0 if f & 1 == 0 else -1.0
            b = 1 if a == 0 else 0
            c2 = 1 if a == 2 else 2
            u_lo = np.inf
            u_hi = -np.inf
            v_lo = np.inf
            v_hi = -np.inf
            for c in range(8):
                z = sign * (corners[m, c, a] - o[a])
                if z >= delta:
                    u = (corners[m, c, b] - o[b]) / z
                    v = (corners[m, c, c2] - o[c2]) / z
                    u_lo = min(u_lo, u)
                    u_hi = max(u_hi, u)
                    v_lo = min(v_lo, v)
                    v_hi = max(v_hi, v)
            for e in range(edges.shape[0]):
                p, q = edges[e, 0], edges[e, 1]
                zp = sign * (corners[m, p, a] - o[a])
                zq = sign * (corners[m, q, a] - o[a])
                if (zp < delta) != (zq < delta):
                    w = (delta - zp) / (zq - zp)
                    pb = corners[m, p, b] + w * (corners[m, q, b] - corners[m, p, b]) - o[b]
                    pc = corners[m, p, c2] + w * (corners[m, q, c2] - corners[m, p, c2]) - o[c2]
                    u_lo = min(u_lo, pb / delta)
                    u_hi = max(u_hi, pb / delta)
                    v_lo = min(v_lo, pc / delta)
                    v_hi = max(v_hi, pc / delta)
            if not (u_lo <= u_hi and u_lo <= 1.0 + margin and u_hi >= -1.0 - margin
                    and v_lo <= 1.0 + margin and v_hi >= -1.0 - margin):
                rects[m, f, 0] = 1      # empty in both axes
                rects[m, f, 1] = 0
                rects[m, f, 2] = 1
                rects[m, f, 3] = 0
                continue
            rects[m, f, 0] = min(max(int(np.floor((max(u_lo - margin, -1.0) + 1.0) * 0.5 * res)), 0), res - 1)
            rects[m, f, 1] = min(max(int(np.floor((min(u_hi + margin, 1.0) + 1.0) * 0.5 * res)), 0), res - 1)
            rects[m, f, 2] = min(max(int(np.floor((max(v_lo - margin, -1.0) + 1.0) * 0.5 * res)), 0), res - 1)
            rects[m, f, 3] = min(max(int(np.floor((min(v_hi + margin, 1.0) + 1.0) * 0.5 * res)), 0), res - 1)


@nb.njit(cache=True)
def _fill(rects, res, start, items, fill):
    """CSR of the movers of each cell (ascending ids): a count pass (fill False), then a fill."""
    for m in range(rects.shape[0]):
        for f in range(6):
            for j in range(rects[m, f, 2], rects[m, f, 3] + 1):
                for i in range(rects[m, f, 0], rects[m, f, 1] + 1):
                    cell = (f * res + j) * res + i
                    if fill:
                        items[start[cell]] = m
                    start[cell] += 1


class OriginMap:
    """Cells of directions around ``origin`` and the movers each may see (``cells``: the bundle
    traversal.trace_movers_from takes: resolution, cell starts, counts, mover ids)."""

    def __init__(self, origin, corners, local_lo, local_hi, inv, resolution: int = RESOLUTION):
        o = np.ascontiguousarray(origin, np.float64).reshape(3)
        M = len(corners)
        rects = np.empty((M, 6, 4), np.int64)
        _face_rects(o, corners, local_lo, local_hi, inv, BOX_EDGES, resolution, rects)
        n_cells = 6 * resolution * resolution
        counts = np.zeros(n_cells, np.int64)
        _fill(rects, resolution, counts, counts, False)
        start = np.zeros(n_cells + 1, np.int64)
        np.cumsum(counts, out=start[1:])
        items = np.empty(int(start[-1]), np.int64)
        cursor = start[:-1].copy()
        _fill(rects, resolution, cursor, items, True)
        self.resolution = resolution
        self.origin = o
        self.start, self.items = start, items       # CSR: cell k's movers are items[start[k]:start[k + 1]]
        self.cells = (resolution, start[:-1], counts, items)
