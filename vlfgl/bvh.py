"""A bounding-volume hierarchy over the static triangles, for batches of rays in directions of
their own from points scattered over the scene (ambient occlusion, diffuse bounces).

The visibility field serves rays that share their directions or their origins: a ray along a
stored direction searches one tile, and a camera's rays read each tile for many rays running.
A ray from a point of its own in a direction of its own reads a new direction's lists at its
origin, cold, nearly every ray; a BVH's upper nodes are shared by every ray, and rays sorted by
their origins share its lower ones too (bench/README.md, "A plain BVH on the same rays"). So the
field takes such batches (ray_order.incoherent) through this hierarchy while it holds static
triangles alone, sorted by the Morton cells of their origins (ray_order.origin_morton_keys).

Exact as the walk is: the same watertight test (geometry.intersect_sheared_at) on every
triangle whose node boxes the ray meets; every box holds its triangles' corners exactly and is
padded by the field's own box margin (traversal.BOX_PAD), and a box test that rounds in doubt
(a NaN from a subnormal direction) keeps the box, as traversal._box_window does. A tie in t goes
to the lowest triangle index, as in brute force. This module knows nothing of OpenGL.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .geometry import intersect_sheared_at, ray_shear
from .pencil_cells import world_surface
from .traversal import BOX_PAD, RAY_BLOCK, T_SLACK, _write_answer, block_order

LEAF_SIZE = 4          # at most this many triangles a leaf
SAH_BINS = 12          # candidate split planes an axis, binned by the triangles' box centres
# Below this depth a node is split by the surface area heuristic; from it on, at the median of
# its triangles: each of those halves them, so no path is longer than SAH_DEPTH + log2(n) and
# the traversal's stack (one sibling a level) always fits in STACK_DEPTH.
SAH_DEPTH = 48
STACK_DEPTH = 96


@nb.njit(cache=True)
def _triangle_boxes(tris):
    n = tris.shape[0]
    lo, hi, centre = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        for k in range(3):
            lo[i, k] = min(tris[i, 0, k], min(tris[i, 1, k], tris[i, 2, k]))
            hi[i, k] = max(tris[i, 0, k], max(tris[i, 1, k], tris[i, 2, k]))
            centre[i, k] = 0.5 * lo[i, k] + 0.5 * hi[i, k]
    return lo, hi, centre


@nb.njit(cache=True)
def _half_area(lo0, lo1, lo2, hi0, hi1, hi2):
    d0, d1, d2 = hi0 - lo0, hi1 - lo1, hi2 - lo2
    return d0 * d1 + d1 * d2 + d2 * d0


@nb.njit(cache=True)
def _bin_of(c, c_lo, extent):
    return min(SAH_BINS - 1, max(0, int((c - c_lo) / extent * SAH_BINS)))


@nb.njit(cache=True)
def _sah_split(idx, a, b, lo, hi, centre, c_lo, c_hi):
    """(axis, first bin of the right side) of the cheapest binned SAH split of idx[a:b]; axis
    -1 when no plane separates the triangles' centres."""
    best_cost, best_axis, best_bin = np.inf, -1, 0
    box_lo, box_hi = np.empty((SAH_BINS, 3)), np.empty((SAH_BINS, 3))
    count = np.empty(SAH_BINS, np.int64)
    for k in range(3):
        extent = c_hi[k] - c_lo[k]
        if not extent > 0.0:
            continue
        box_lo[:] = np.inf
        box_hi[:] = -np.inf
        count[:] = 0
        for t in range(a, b):
            i = idx[t]
            q = _bin_of(centre[i, k], c_lo[k], extent)
            count[q] += 1
            for m in range(3):
                box_lo[q, m] = min(box_lo[q, m], lo[i, m])
                box_hi[q, m] = max(box_hi[q, m], hi[i, m])
        for s in range(1, SAH_BINS):
            n_left, n_right = count[:s].sum(), count[s:].sum()
            if n_left == 0 or n_right == 0:
                continue
            l_lo, l_hi = np.full(3, np.inf), np.full(3, -np.inf)
            r_lo, r_hi = np.full(3, np.inf), np.full(3, -np.inf)
            for q in range(SAH_BINS):
                if count[q] == 0:
                    continue
                for m in range(3):
                    if q < s:
                        l_lo[m], l_hi[m] = min(l_lo[m], box_lo[q, m]), max(l_hi[m], box_hi[q, m])
                    else:
                        r_lo[m], r_hi[m] = min(r_lo[m], box_lo[q, m]), max(r_hi[m], box_hi[q, m])
            cost = (n_left * _half_area(l_lo[0], l_lo[1], l_lo[2], l_hi[0], l_hi[1], l_hi[2])
                    + n_right * _half_area(r_lo[0], r_lo[1], r_lo[2], r_hi[0], r_hi[1], r_hi[2]))
            if cost < best_cost:
                best_cost, best_axis, best_bin = cost, k, s
    return best_axis, best_bin


@nb.njit(cache=True)
def _build(tris, pad):
    """(node boxes (m, 2, 3), first child (-1: a leaf; its sibling follows it), leaf start and
    count in ``order``, order: the triangles in leaf order). Boxes: their triangles' corners'
    bounds, each side moved out by ``pad``."""
    n = tris.shape[0]
    lo, hi, centre = _triangle_boxes(tris)
    order = np.arange(n)
    m_max = max(1, 2 * n)
    box = np.empty((m_max, 2, 3))
    child = np.full(m_max, -1)
    start = np.zeros(m_max, np.int64)
    count = np.zeros(m_max, np.int64)
    todo = np.empty((STACK_DEPTH + 4, 4), np.int64)        # (node, a, b, depth), depth first
    todo[0, 0], todo[0, 1], todo[0, 2], todo[0, 3] = 0, 0, n, 0
    n_todo, n_nodes = 1, 1
    b_lo, b_hi, c_lo, c_hi = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    while n_todo > 0:
        n_todo -= 1
        node, a, b, depth = todo[n_todo, 0], todo[n_todo, 1], todo[n_todo, 2], todo[n_todo, 3]
        b_lo[:] = np.inf
        b_hi[:] = -np.inf
        c_lo[:] = np.inf
        c_hi[:] = -np.inf
        for t in range(a, b):
            i = order[t]
            for k in range(3):
                b_lo[k], b_hi[k] = min(b_lo[k], lo[i, k]), max(b_hi[k], hi[i, k])
                c_lo[k], c_hi[k] = min(c_lo[k], centre[i, k]), max(c_hi[k], centre[i, k])
        for k in range(3):
            box[node, 0, k] = b_lo[k] - pad
            box[node, 1, k] = b_hi[k] + pad
        if b - a <= LEAF_SIZE:
            start[node], count[node] = a, b - a
            continue
        mid = (a + b) // 2
        axis, split = (-1, 0) if depth >= SAH_DEPTH else _sah_split(order, a, b, lo, hi, centre, c_lo, c_hi)
        if axis >= 0:
            extent = c_hi[axis] - c_lo[axis]
            i0, i1 = a, b - 1
            while i0 <= i1:
                if _bin_of(centre[order[i0], axis], c_lo[axis], extent) < split:
                    i0 += 1
                else:
                    order[i0], order[i1] = order[i1], order[i0]
                    i1 -= 1
            if a < i0 < b:
                mid = i0
        child[node] = n_nodes
        todo[n_todo, 0], todo[n_todo, 1], todo[n_todo, 2], todo[n_todo, 3] = n_nodes, a, mid, depth + 1
        todo[n_todo + 1, 0], todo[n_todo + 1, 1], todo[n_todo + 1, 2] = n_nodes + 1, mid, b
        todo[n_todo + 1, 3] = depth + 1
        n_todo += 2
        n_nodes += 2
    return box[:n_nodes].copy(), child[:n_nodes].copy(), start[:n_nodes].copy(), count[:n_nodes].copy(), order


class StaticBVH:
    """The hierarchy over triangles ``tris`` (n, 3, 3); ``arrays``: what trace_bvh takes (node
    boxes, first children, leaf starts and counts, the triangles in leaf order and their
    indices in ``tris``)."""

    def __init__(self, tris: np.ndarray):
        tris = np.ascontiguousarray(tris, dtype=np.float64)
        pts = tris.reshape(-1, 3)
        pad = (BOX_PAD * (float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) + float(np.abs(pts).max()))
               + 1e-300) if len(tris) else 0.0
        box, child, start, count, order = _build(tris, pad)
        self.arrays = (box, child, start, count, np.ascontiguousarray(tris[order]), order)
        self.nbytes = int(sum(a.nbytes for a in self.arrays))


@nb.njit(cache=True, inline="always")
def _axis_clip(p, dk, inv, lo, hi, ta, tb):
    """[ta, tb] clipped to the slab lo <= p + t dk <= hi (empty, as (1, 0), when dk is 0 and p
    lies outside it). A NaN (0 times the infinite reciprocal of a subnormal dk) fails both
    comparisons and drops its bound: in doubt, the slab is kept."""
    if dk == 0.0:
        if p < lo or p > hi:
            return 1.0, 0.0
        return ta, tb
    t0 = (lo - p) * inv
    t1 = (hi - p) * inv
    if t0 > t1:
        t0, t1 = t1, t0
    if t0 > ta:
        ta = t0
    if t1 < tb:
        tb = t1
    return ta, tb


@nb.njit(cache=True, inline="always")
def _node_entry(box, node, o0, o1, o2, d0, d1, d2, inv0, inv1, inv2, ta, tb, from_zero):
    """Where the ray enters node's box over [ta, tb] (inf: it misses it), by the direction's
    reciprocals, with traversal._box_window's T_SLACK margin. from_zero: ta >= 0, so that the
    margin's T_SLACK max(|ta|, |tb|) may be T_SLACK ta (where |tb| is the larger, tb < -ta and
    both reject)."""
    ta, tb = _axis_clip(o0, d0, inv0, box[node, 0, 0], box[node, 1, 0], ta, tb)
    ta, tb = _axis_clip(o1, d1, inv1, box[node, 0, 1], box[node, 1, 1], ta, tb)
    ta, tb = _axis_clip(o2, d2, inv2, box[node, 0, 2], box[node, 1, 2], ta, tb)
    if ta > tb + T_SLACK * (ta if from_zero else max(abs(ta), abs(tb))):
        return np.inf
    return ta


@nb.njit(parallel=True, cache=True)
def trace_bvh(origins, dirs, t_min, t_max, any_hit, bvh, out, n_threads):
    """Closest hit (any_hit=False) or occlusion for rays origins[r] + t dirs[r], t in [t_min[r],
    t_max[r]], through StaticBVH ``bvh``'s arrays (its hits named by their indices in the
    triangles it was made from; uv and normal from the leaf's copy, the same numbers);
    ``out``: traversal.Answers. At an inner node both children's boxes are tested, the nearer
    one met is entered and the other kept; a kept node is entered later without testing its
    box again (the window may have shortened since: a ray may read a little more than it must,
    never less)."""
    box, child, start, count, leaf_tris, leaf_ids = bvh
    out_t, out_tri, out_inst, out_uv, out_normal, out_occluded = out
    n_rays = origins.shape[0]
    n_blocks = (n_rays + RAY_BLOCK - 1) // RAY_BLOCK
    order = block_order(n_blocks, n_threads)
    for slot in nb.prange(n_blocks):
        blk = order[slot]
        stack = np.empty(STACK_DEPTH, np.int64)
        for r in range(blk * RAY_BLOCK, min(n_rays, (blk + 1) * RAY_BLOCK)):
            o0, o1, o2 = origins[r, 0], origins[r, 1], origins[r, 2]
            d0, d1, d2 = dirs[r, 0], dirs[r, 1], dirs[r, 2]
            kx, ky, kz, sx, sy, sz = ray_shear(d0, d1, d2)
            okx, oky, okz = origins[r, kx], origins[r, ky], origins[r, kz]
            inv0 = 1.0 / d0 if d0 != 0.0 else 0.0
            inv1 = 1.0 / d1 if d1 != 0.0 else 0.0
            inv2 = 1.0 / d2 if d2 != 0.0 else 0.0
            t_lo = t_min[r]
            from_zero = t_lo >= 0.0
            best_t = t_max[r]
            best_i = -1
            best_e = -1             # its slot in leaf order: the copy just tested, in cache
            best_u = 0.0
            best_v = 0.0
            sp = 0
            node = 0
            if leaf_ids.shape[0] == 0 or _node_entry(box, 0, o0, o1, o2, d0, d1, d2, inv0, inv1, inv2, t_lo,
                                                     best_t, from_zero) == np.inf:
                node = -1
            while node >= 0:
                first = child[node]
                if first < 0:
                    for e in range(start[node], start[node] + count[node]):
                        t, u, v = intersect_sheared_at(okx, oky, okz, kx, ky, kz, sx, sy, sz, leaf_tris, e, t_lo,
                                                       best_t)
                        # (a hit has t <= best_t, the window's end: a tie goes to the lower index)
                        if t < np.inf and (t < best_t or best_i < 0 or leaf_ids[e] < best_i):
                            best_t, best_i, best_e, best_u, best_v = t, leaf_ids[e], e, u, v
                            if any_hit:
                                break
                    if any_hit and best_i >= 0:
                        break
                    sp -= 1
                    node = stack[sp] if sp >= 0 else -1
                    continue
                e1 = _node_entry(box, first, o0, o1, o2, d0, d1, d2, inv0, inv1, inv2, t_lo, best_t, from_zero)
                e2 = _node_entry(box, first + 1, o0, o1, o2, d0, d1, d2, inv0, inv1, inv2, t_lo, best_t, from_zero)
                if e1 < np.inf and e2 < np.inf:
                    near, far = (first, first + 1) if e1 <= e2 else (first + 1, first)
                    stack[sp] = far
                    sp += 1
                    node = near
                elif e1 < np.inf:
                    node = first
                elif e2 < np.inf:
                    node = first + 1
                else:
                    sp -= 1
                    node = stack[sp] if sp >= 0 else -1
            hit = best_i >= 0
            if any_hit:
                out_occluded[r] = hit
            else:
                nx = ny = nz = 0.0
                if hit:
                    o = origins[r]
                    d = dirs[r]
                    best_u, best_v, nx, ny, nz = world_surface(leaf_tris, leaf_tris, leaf_tris.shape[0], best_e, o, d,
                                                               best_t)
                _write_answer(out_t, out_tri, out_inst, out_uv, out_normal, r, hit, best_t, best_i, -1, best_u,
                              best_v, nx, ny, nz)
