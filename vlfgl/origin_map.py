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

The same cells also carry the static scene seen from that point (static_near): a lower bound of
how near a static triangle can be through each cell. A ray whose hit on a mover is nearer than
its cell's bound has found its answer, and skips the scene's grids.
"""
from __future__ import annotations

import functools

import numba as nb
import numpy as np

from .geometry import BOX_EDGES, bounding_sphere, edges_and_normal, map_point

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
# a triangle's three edges by their corners
TRI_EDGES = np.array([[0, 1], [1, 2], [2, 0]], np.int64)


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
def _convex_rects(o, pts, edges, dist, size, res, rects):
    """rects[f] = (i_lo, i_hi, j_lo, j_hi) of the cells of face f through which a point of the
    convex hull of pts (k, 3; its edges by their corners) may be seen from o (i_lo > i_hi: none).
    dist: a lower bound of the hull's distance from o, > NEAR * size; size: the largest
    |coordinate| of o and pts (the module's docstring has the argument)."""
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
        for c in range(pts.shape[0]):
            z = sign * (pts[c, a] - o[a])
            if z >= delta:
                u = (pts[c, b] - o[b]) / z
                v = (pts[c, c2] - o[c2]) / z
                u_lo = min(u_lo, u)
                u_hi = max(u_hi, u)
                v_lo = min(v_lo, v)
                v_hi = max(v_hi, v)
        for e in range(edges.shape[0]):
            p, q = edges[e, 0], edges[e, 1]
            zp = sign * (pts[p, a] - o[a])
            zq = sign * (pts[q, a] - o[a])
            if (zp < delta) != (zq < delta):
                w = (delta - zp) / (zq - zp)
                pb = pts[p, b] + w * (pts[q, b] - pts[p, b]) - o[b]
                pc = pts[p, c2] + w * (pts[q, c2] - pts[p, c2]) - o[c2]
                u_lo = min(u_lo, pb / delta)
                u_hi = max(u_hi, pb / delta)
                v_lo = min(v_lo, pc / delta)
                v_hi = max(v_hi, pc / delta)
        if not (u_lo <= u_hi and u_lo <= 1.0 + margin and u_hi >= -1.0 - margin
                and v_lo <= 1.0 + margin and v_hi >= -1.0 - margin):
            rects[f, 0] = 1      # empty in both axes
            rects[f, 1] = 0
            rects[f, 2] = 1
            rects[f, 3] = 0
            continue
        rects[f, 0] = min(max(int(np.floor((max(u_lo - margin, -1.0) + 1.0) * 0.5 * res)), 0), res - 1)
        rects[f, 1] = min(max(int(np.floor((min(u_hi + margin, 1.0) + 1.0) * 0.5 * res)), 0), res - 1)
        rects[f, 2] = min(max(int(np.floor((max(v_lo - margin, -1.0) + 1.0) * 0.5 * res)), 0), res - 1)
        rects[f, 3] = min(max(int(np.floor((min(v_hi + margin, 1.0) + 1.0) * 0.5 * res)), 0), res - 1)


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
        _convex_rects(o, corners[m], edges, dist, size, res, rects[m])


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


@functools.lru_cache(maxsize=4)
def _cell_cones(res: int):
    """Per cell of the cube map: its centre direction (unit) and the cosine and sine of an
    angular radius that holds every direction ray_cell puts in it (the widest corner's angle
    from the centre, widened for the rounding of ray_cell's u and v and of this computation)."""
    g = np.arange(res + 1) / res * 2.0 - 1.0
    uc = 0.5 * (g[:-1] + g[1:])
    centre = np.empty((6, res, res, 3))
    rho = np.zeros((6, res, res))
    for f in range(6):
        a, sign = f >> 1, 1.0 if f & 1 == 0 else -1.0
        b, c = (1 if a == 0 else 0), (1 if a == 2 else 2)

        def unit(u, v):
            d = np.zeros(np.broadcast(u, v).shape + (3,))
            d[..., a], d[..., b], d[..., c] = sign, u, v
            return d / np.linalg.norm(d, axis=-1, keepdims=True)

        cen = unit(uc[None, :], uc[:, None])          # [j, i]: row v, column u
        centre[f] = cen
        for dj in (0, 1):
            for di in (0, 1):
                corner = unit(g[None, di:res + di], g[dj:res + dj, None])
                angle = np.arctan2(np.linalg.norm(np.cross(cen, corner), axis=-1), np.sum(cen * corner, axis=-1))
                rho[f] = np.maximum(rho[f], angle)
    rho = rho * (1.0 + 1e-6) + 1e-9
    return centre.reshape(-1, 3), np.cos(rho).reshape(-1), np.sin(rho).reshape(-1)


@nb.njit(cache=True)
def _static_near(o, tris, edges, res, centre, cos_r, sin_r, near):
    """near[cell] = a lower bound of the distance from o of every triangle point seen through
    the cell (inf: none), or 0 everywhere when a triangle lies within NEAR of o."""
    near[:] = np.inf
    rects = np.empty((6, 4), np.int64)
    for t in range(tris.shape[0]):
        # scalars throughout: an array made per triangle would cost an allocation each
        size, c0, c1, c2, r2 = bounding_sphere(tris, t, o[0], o[1], o[2])
        oc2 = (c0 - o[0]) ** 2 + (c1 - o[1]) ** 2 + (c2 - o[2]) ** 2
        edge = 2.0 * np.sqrt(r2)
        # lower bounds of the distance: the bounding sphere about the centroid's, and (for a
        # triangle whose normal is well defined) its plane's h and the origin's distance from
        # the triangle within that plane, less their rounding
        dist = np.sqrt(oc2) - np.sqrt(r2) - 4e-12 * size
        u0, u1, u2, v0, v1, v2, nx, ny, nz = edges_and_normal(tris, t)
        nn = np.sqrt(nx * nx + ny * ny + nz * nz)
        plane = nn > 1e-6 * max(u0 ** 2 + u1 ** 2 + u2 ** 2, v0 ** 2 + v1 ** 2 + v2 ** 2)
        h = 0.0
        if plane:
            nx, ny, nz = nx / nn, ny / nn, nz / nn
            # the unit normal's direction rounds by far less than 1e-8 at this condition: each
            # projection below is deflated by 1e-8 of the lengths it multiplies
            reach = np.sqrt(oc2) + edge
            h = abs(nx * (tris[t, 0, 0] - o[0]) + ny * (tris[t, 0, 1] - o[1]) + nz * (tris[t, 0, 2] - o[2]))
            h = max(h - 1e-8 * reach - 4e-12 * size, 0.0)
            # in the plane: the origin's distance beyond the edge lines (the triangle lies within
            # each edge's inner half-plane; e x n points out of it for the corners' order)
            q = 0.0
            for k in range(3):
                k1 = (k + 1) % 3
                ex, ey, ez = tris[t, k1, 0] - tris[t, k, 0], tris[t, k1, 1] - tris[t, k, 1], tris[t, k1, 2] - tris[t, k, 2]
                px, py, pz = ey * nz - ez * ny, ez * nx - ex * nz, ex * ny - ey * nx
                el = np.sqrt(px * px + py * py + pz * pz)
                if el > 0.0:
                    q = max(q, (px * (o[0] - tris[t, k, 0]) + py * (o[1] - tris[t, k, 1])
                                + pz * (o[2] - tris[t, k, 2])) / el)
            q = max(q - 1e-8 * reach - 4e-12 * size, 0.0)
            dist = max(dist, np.sqrt(h * h + q * q))
        if dist <= NEAR * size:
            near[:] = 0.0
            return
        _convex_rects(o, tris[t], edges, dist, size, res, rects)
        for f in range(6):
            for j in range(rects[f, 2], rects[f, 3] + 1):
                for i in range(rects[f, 0], rects[f, 1] + 1):
                    cell = (f * res + j) * res + i
                    bound = dist
                    if plane:
                        # along a direction within the cell's cone (angle rho of its centre)
                        # the plane lies at least h / cos(angle to the normal - rho) away
                        cth = abs(nx * centre[cell, 0] + ny * centre[cell, 1] + nz * centre[cell, 2])
                        if cth < cos_r[cell]:
                            cmax = cth * cos_r[cell] + np.sqrt(max(1.0 - cth * cth, 0.0)) * sin_r[cell]
                            bound = max(bound, h / cmax)
                    bound *= 1.0 - 1e-9
                    if bound < near[cell]:
                        near[cell] = bound


def static_near(origin, tris, resolution: int = RESOLUTION) -> np.ndarray:
    """The static scene seen from ``origin``: per cell of the cube map (ray_cell's numbering), a
    lower bound of the distance from the origin of every point of ``tris`` (T, 3, 3) seen
    through that cell. A ray of that cell whose hit on a mover lies nearer (t |d| below the
    bound) meets no static triangle before it: the field then skips the scene's grids for it.

    Exactness. A ray's hit p on triangle T has |p - o| >= dist(o, T), bounded below by T's
    bounding sphere and by sqrt(h^2 + q^2), h the plane's distance and q how far beyond the
    nearest of its edge lines the origin lies within the plane; and along any direction within angle rho of
    the cell's centre c, the plane lies at least h / cos(max(angle(c, +-n) - rho, 0)) away.
    The cells that can see T are those of its rectangles (as a mover's box's, _convex_rects),
    so each cell's minimum over the triangles that it may see bounds every hit through it.
    """
    o = np.ascontiguousarray(origin, np.float64).reshape(3)
    centre, cos_r, sin_r = _cell_cones(resolution)
    near = np.empty(6 * resolution * resolution)
    _static_near(o, np.ascontiguousarray(tris, np.float64), TRI_EDGES, resolution, centre, cos_r, sin_r, near)
    return near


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
        self.pencils = None     # the movers' pencils around the origin (field._pencils_for)
