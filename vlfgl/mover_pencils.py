"""The movers seen from one point, triangle by triangle: a pencil of cells per mover.

A batch of rays from one origin finds the movers it may meet in the origin map
(origin_map.py). Each such mover was then searched by a walk through its own ordered field,
along the stored direction nearest the ray's. For rays that all leave one point there is a
grid that needs no walk: seen from the origin, in the mover's own frame, its triangles project
onto a plane, and a ray through the origin meets only the triangles whose images hold its
direction's image. So each mover whose box lies wholly in front of the origin gets a pencil:
a frame (e1, e2, c) at the origin mapped into the mover's frame (c towards its box's centre),
the image of its box on the plane z = 1 (x = q.e1 / q.c, y = q.e2 / q.c for q = p - origin),
divided into G x G cells, and in each cell the triangles whose images' rectangles meet it,
in order of their nearest corner's depth z = q.c. A ray maps itself into the mover's frame (the
same mapped ray the walk takes, so the same tests give the same t), finds its cell from its
direction's image and tests the cell's triangles nearest first, until the next one begins
deeper than its best hit: z = t (d.c) along the ray.

Exactness. A hit p = o + t d of the mapped ray on triangle T has the image of d, which lies in
T's image (the hull of its corners' images: a projection keeps triangles whose points all
lie in front, z > 0) and so in T's rectangle; rectangles and the ray's image are widened by
more than the rounding of the divisions (MARGIN, over the image's size and over the coordinates
q was formed from), and cells are found by the same monotone rounding for both. p's depth
t (d.c) is at least T's nearest corner's; an entry holds a lower bound of that (the least
nearest depth of its depth bucket and the deeper ones, deflated by DEPTH_SLACK of itself and of
the coordinates), and the bounds never decrease along a cell, so the search stops at the first
entry beyond the best hit. A mover whose box is not wholly in front (its nearest corner
shallower than FRONT of its farthest's distance: the origin inside it or beside it) gets no
pencil and is walked as before.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .geometry import intersect_sheared_at, map_point, ray_shear

MAX_CELLS = 32          # cells a side of a pencil (fewer for a geometry of few triangles)
FRONT = 1e-3            # a box is in front when every corner's depth is >= FRONT x its distance
MARGIN = 1e-12          # the images' rounding, relative to (1 + their largest |x|, |y|)
DEPTH_SLACK = 1e-9      # entries' depths deflated by this much of themselves and of the coordinates
DEPTH_BUCKETS = 256     # a pencil's entries are ordered by depth to this resolution
# columns of a pencil's frame (frames[m]): c, e1, e2 (3 each), the image's corner x0, y0, cells
# per unit of x and of y, G (0: no pencil), the origin in the mover's frame (3), the images'
# margin, the depths' absolute slack, the pencil's first cell
F_C, F_E1, F_E2, F_X0, F_Y0, F_SX, F_SY, F_G, F_LO, F_MARGIN, F_SLACK, F_BASE = 0, 3, 6, 9, 10, 11, 12, 13, 14, 17, 18, 19
N_FRAME = 20


def cells_per_side(n_triangles) -> np.ndarray:
    """G for a geometry of n triangles: about sqrt(n) cells a side (a few triangles a cell),
    at most MAX_CELLS."""
    n = np.asarray(n_triangles, np.int64)
    return np.clip(np.ceil(np.sqrt(np.maximum(n, 1))), 2, MAX_CELLS).astype(np.int64)


@nb.njit(parallel=True, cache=True)
def _frames(o, inst_inv, inst_proto, p_box, proto_cells, frames):
    """Each mover's pencil frame (frames[m, F_G] = 0: its box is not wholly in front)."""
    for m in nb.prange(inst_inv.shape[0]):
        lo = map_point(inst_inv, m, o[0], o[1], o[2])
        p = inst_proto[m]
        c0 = 0.5 * (p_box[p, 0, 0] + p_box[p, 1, 0]) - lo[0]
        c1 = 0.5 * (p_box[p, 0, 1] + p_box[p, 1, 1]) - lo[1]
        c2 = 0.5 * (p_box[p, 0, 2] + p_box[p, 1, 2]) - lo[2]
        cn = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        frames[m, F_G] = 0.0
        frames[m, F_LO], frames[m, F_LO + 1], frames[m, F_LO + 2] = lo[0], lo[1], lo[2]
        if not cn > 0.0:
            continue
        c0, c1, c2 = c0 / cn, c1 / cn, c2 / cn
        # e1 perpendicular to c (from the axis least along it), e2 = c x e1
        if abs(c0) <= abs(c1) and abs(c0) <= abs(c2):
            a0, a1, a2 = 0.0, -c2, c1
        elif abs(c1) <= abs(c2):
            a0, a1, a2 = c2, 0.0, -c0
        else:
            a0, a1, a2 = -c1, c0, 0.0
        an = np.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        e10, e11, e12 = a0 / an, a1 / an, a2 / an
        e20, e21, e22 = c1 * e12 - c2 * e11, c2 * e10 - c0 * e12, c0 * e11 - c1 * e10
        x_lo = np.inf
        x_hi = -np.inf
        y_lo = np.inf
        y_hi = -np.inf
        z_min = np.inf
        q_max = 0.0
        for corner in range(8):
            q0 = (p_box[p, 1, 0] if corner & 1 else p_box[p, 0, 0]) - lo[0]
            q1 = (p_box[p, 1, 1] if corner & 2 else p_box[p, 0, 1]) - lo[1]
            q2 = (p_box[p, 1, 2] if corner & 4 else p_box[p, 0, 2]) - lo[2]
            z = q0 * c0 + q1 * c1 + q2 * c2
            q_max = max(q_max, np.sqrt(q0 * q0 + q1 * q1 + q2 * q2))
            z_min = min(z_min, z)
            if z > 0.0:
                x = (q0 * e10 + q1 * e11 + q2 * e12) / z
                y = (q0 * e20 + q1 * e21 + q2 * e22) / z
                x_lo, x_hi = min(x_lo, x), max(x_hi, x)
                y_lo, y_hi = min(y_lo, y), max(y_hi, y)
        if not z_min >= FRONT * q_max:
            continue
        g = proto_cells[p]
        # the images' rounding: relative to their size, and to the coordinates that q = p - o
        # was formed from, over the depth that divides them (the watertight test's own
        # rounding is of that order too)
        size = max(max(abs(lo[0]), abs(lo[1])), abs(lo[2]))
        for k in range(3):
            size = max(size, max(abs(p_box[p, 0, k]), abs(p_box[p, 1, k])))
        margin = (MARGIN * (1.0 + max(max(abs(x_lo), abs(x_hi)), max(abs(y_lo), abs(y_hi))))
                  + MARGIN * size / z_min)
        x_lo -= margin
        y_lo -= margin
        x_hi += margin
        y_hi += margin
        frames[m, F_C], frames[m, F_C + 1], frames[m, F_C + 2] = c0, c1, c2
        frames[m, F_E1], frames[m, F_E1 + 1], frames[m, F_E1 + 2] = e10, e11, e12
        frames[m, F_E2], frames[m, F_E2 + 1], frames[m, F_E2 + 2] = e20, e21, e22
        frames[m, F_X0], frames[m, F_Y0] = x_lo, y_lo
        frames[m, F_SX] = g / (x_hi - x_lo)
        frames[m, F_SY] = g / (y_hi - y_lo)
        frames[m, F_MARGIN] = margin
        frames[m, F_SLACK] = DEPTH_SLACK * size
        frames[m, F_G] = g


@nb.njit(cache=True, inline="always")
def image(frames, m, q0, q1, q2):
    """The image (x, y) on pencil m's plane z = 1 of q (in the mover's frame, from the origin:
    a point less the origin, or a ray's direction), and its depth z. A point and a ray both
    take it, so that the same rounding places both."""
    z = q0 * frames[m, F_C] + q1 * frames[m, F_C + 1] + q2 * frames[m, F_C + 2]
    inv_z = 1.0 / z
    x = (q0 * frames[m, F_E1] + q1 * frames[m, F_E1 + 1] + q2 * frames[m, F_E1 + 2]) * inv_z
    y = (q0 * frames[m, F_E2] + q1 * frames[m, F_E2 + 1] + q2 * frames[m, F_E2 + 2]) * inv_z
    return x, y, z


@nb.njit(parallel=True, cache=True)
def _rects(frames, inst_proto, tri_start, tri_count, tris, first, rects, depth, counts, cell_base):
    """Each pencil triangle's rectangle of cells (rects[k] = i0, i1, j0, j1) and nearest depth,
    k = first[m] + its index in the mover's geometry; counts[cell] += 1 over each rectangle."""
    for m in nb.prange(inst_proto.shape[0]):
        g = int(frames[m, F_G])
        if g == 0:
            continue
        p = inst_proto[m]
        lo0, lo1, lo2 = frames[m, F_LO], frames[m, F_LO + 1], frames[m, F_LO + 2]
        x0, y0, sx, sy, margin = frames[m, F_X0], frames[m, F_Y0], frames[m, F_SX], frames[m, F_SY], frames[m, F_MARGIN]
        slack = frames[m, F_SLACK]
        base = cell_base[m]
        for t in range(tri_count[p]):
            s = tri_start[p] + t
            x_lo = np.inf
            x_hi = -np.inf
            y_lo = np.inf
            y_hi = -np.inf
            z_lo = np.inf
            for v in range(3):
                x, y, z = image(frames, m, tris[s, v, 0] - lo0, tris[s, v, 1] - lo1, tris[s, v, 2] - lo2)
                x_lo, x_hi = min(x_lo, x), max(x_hi, x)
                y_lo, y_hi = min(y_lo, y), max(y_hi, y)
                z_lo = min(z_lo, z)
            k = first[m] + t
            rects[k, 0] = min(max(int(np.floor((x_lo - margin - x0) * sx)), 0), g - 1)
            rects[k, 1] = min(max(int(np.floor((x_hi + margin - x0) * sx)), 0), g - 1)
            rects[k, 2] = min(max(int(np.floor((y_lo - margin - y0) * sy)), 0), g - 1)
            rects[k, 3] = min(max(int(np.floor((y_hi + margin - y0) * sy)), 0), g - 1)
            depth[k] = z_lo * (1.0 - DEPTH_SLACK) - slack
            for j in range(rects[k, 2], rects[k, 3] + 1):
                for i in range(rects[k, 0], rects[k, 1] + 1):
                    counts[base + j * g + i] += 1


@nb.njit(parallel=True, cache=True)
def _fill(frames, inst_proto, tri_count, tri_start, first, rects, depth, cell_base, start, cursor, order,
          e_tri, e_depth):
    """Entries (store triangle, depth) of every cell, in order of depth within each cell: each
    mover's triangles are bucketed by depth (DEPTH_BUCKETS over its triangles' range) and
    placed bucket by bucket, each entry holding the least depth of its bucket and the ones
    after it: a lower bound of its triangle's depth that never decreases along a cell."""
    for m in nb.prange(inst_proto.shape[0]):
        g = int(frames[m, F_G])
        if g == 0:
            continue
        p = inst_proto[m]
        base = cell_base[m]
        k0 = first[m]
        n = tri_count[p]
        z_lo = np.inf
        z_hi = -np.inf
        for t in range(n):
            z_lo = min(z_lo, depth[k0 + t])
            z_hi = max(z_hi, depth[k0 + t])
        width = (z_hi - z_lo) / DEPTH_BUCKETS
        scale = 1.0 / width if width > 0.0 else 0.0
        hist = np.zeros(DEPTH_BUCKETS + 1, np.int64)
        edge = np.full(DEPTH_BUCKETS, np.inf)
        for t in range(n):
            b = min(int((depth[k0 + t] - z_lo) * scale), DEPTH_BUCKETS - 1)
            hist[b + 1] += 1
            edge[b] = min(edge[b], depth[k0 + t])
        for b in range(DEPTH_BUCKETS - 2, -1, -1):
            edge[b] = min(edge[b], edge[b + 1])     # never decreasing with the bucket
        for b in range(DEPTH_BUCKETS):
            hist[b + 1] += hist[b]
        for t in range(n):
            b = min(int((depth[k0 + t] - z_lo) * scale), DEPTH_BUCKETS - 1)
            order[k0 + hist[b]] = t
            hist[b] += 1
        for r in range(n):
            t = order[k0 + r]
            k = k0 + t
            b = min(int((depth[k] - z_lo) * scale), DEPTH_BUCKETS - 1)
            for j in range(rects[k, 2], rects[k, 3] + 1):
                for i in range(rects[k, 0], rects[k, 1] + 1):
                    e = cursor[base + j * g + i]
                    e_tri[e] = tri_start[p] + t
                    e_depth[e] = edge[b]
                    cursor[base + j * g + i] = e + 1

@nb.njit(cache=True, inline="always")
def pencil_search(frames, start, e_tri, e_depth, m, lo_o, lo_d, tris, t_lo, best_t, any_hit):
    """The nearest hit in [t_lo, best_t] of the ray (lo_o, lo_d), mapped into mover m's frame,
    on the triangles of its pencil's cell: (t, store triangle or -1, u, v). With any_hit,
    the first hit found."""
    best_i = -1
    best_u = 0.0
    best_v = 0.0
    x, y, zc = image(frames, m, lo_d[0], lo_d[1], lo_d[2])
    if not zc > 0.0:
        return best_t, best_i, best_u, best_v      # away from a box wholly in front
    g = frames[m, F_G]
    fi = (x - frames[m, F_X0]) * frames[m, F_SX]
    fj = (y - frames[m, F_Y0]) * frames[m, F_SY]
    if not (fi >= 0.0 and fj >= 0.0 and fi < g and fj < g):
        return best_t, best_i, best_u, best_v      # outside the box's image
    cell = int(frames[m, F_BASE]) + int(fj) * int(g) + int(fi)
    if start[cell] == start[cell + 1]:
        return best_t, best_i, best_u, best_v      # a cell of the image that no triangle meets
    kx, ky, kz, sx, sy, sz = ray_shear(lo_d[0], lo_d[1], lo_d[2])
    okx = lo_o[0] if kx == 0 else (lo_o[1] if kx == 1 else lo_o[2])
    oky = lo_o[0] if ky == 0 else (lo_o[1] if ky == 1 else lo_o[2])
    okz = lo_o[0] if kz == 0 else (lo_o[1] if kz == 1 else lo_o[2])
    for e in range(start[cell], start[cell + 1]):
        if e_depth[e] > best_t * zc:
            break           # this and every later entry begin deeper than the best hit
        t, u, v = intersect_sheared_at(okx, oky, okz, kx, ky, kz, sx, sy, sz, tris, e_tri[e], t_lo, best_t)
        if t < np.inf:
            best_t, best_i, best_u, best_v = t, e_tri[e], u, v
            if any_hit:
                break
    return best_t, best_i, best_u, best_v


class MoverPencils:
    """The pencils of the movers around ``origin`` (instances.InstanceGrid's inv and proto, the
    prototypes' boxes, first triangles in the store, counts, and the store's triangles).
    ``arrays``: the bundle traversal.trace_movers_from takes (frames, cell starts, entries'
    triangles, entries' depths). ``scratch``: a PencilScratch whose buffers it fills (fresh
    pages cost more to fault in than filling them takes), so that the pencils made before
    from the same scratch are spent."""

    def __init__(self, origin, inst_inv, inst_proto, p_box, tri_start, tri_count, tris, scratch=None):
        o = np.ascontiguousarray(origin, np.float64).reshape(3)
        scratch = scratch if scratch is not None else PencilScratch()
        M = len(inst_proto)
        proto_cells = cells_per_side(tri_count)
        frames = np.zeros((M, N_FRAME))
        _frames(o, inst_inv, inst_proto, p_box, proto_cells, frames)
        g = frames[:, F_G].astype(np.int64)
        cell_base = np.zeros(M + 1, np.int64)
        np.cumsum(g * g, out=cell_base[1:])
        first = np.zeros(M + 1, np.int64)
        np.cumsum(np.where(g > 0, tri_count[inst_proto], 0), out=first[1:])
        n_tris, n_cells = int(first[-1]), int(cell_base[-1])
        rects = scratch.get("rects", (n_tris, 4), np.int32)
        depth = scratch.get("depth", n_tris, np.float64)
        order = scratch.get("order", n_tris, np.int64)
        counts = scratch.get("counts", n_cells, np.int64)
        counts[:] = 0
        _rects(frames, inst_proto, tri_start, tri_count, tris, first, rects, depth, counts, cell_base)
        start = np.zeros(n_cells + 1, np.int64)
        np.cumsum(counts, out=start[1:])
        n_entries = int(start[-1])
        e_tri = scratch.get("e_tri", n_entries, np.int32)
        e_depth = scratch.get("e_depth", n_entries, np.float64)
        counts[:] = start[:-1]
        _fill(frames, inst_proto, tri_count, tri_start, first, rects, depth, cell_base, start, counts, order,
              e_tri, e_depth)
        frames[:, F_BASE] = cell_base[:-1]
        self.n_pencils = int(np.count_nonzero(g))
        self.n_entries = n_entries
        self.arrays = (frames, start, e_tri, e_depth)


class PencilScratch:
    """Buffers kept from one set of pencils to the next: the movers' pencils are made anew
    after every update, and a field holds one set at a time."""

    def __init__(self):
        self._buffers = {}

    def get(self, name, shape, dtype):
        shape = (shape,) if np.isscalar(shape) else tuple(shape)
        n = int(np.prod(shape))
        buf = self._buffers.get(name)
        if buf is None or buf.size < n or buf.dtype != dtype:
            buf = np.empty(max(n, 1) + n // 4, dtype)       # room to grow into
            self._buffers[name] = buf
        return buf[:n].reshape(shape)
