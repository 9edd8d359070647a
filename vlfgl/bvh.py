"""A bounding-volume hierarchy over the static triangles, for batches of rays in directions of
their own from points scattered over the scene (ambient occlusion, diffuse bounces).

The visibility field serves rays that share their directions or their origins: a ray along a
stored direction searches one tile, and a camera's rays read each tile for many rays running.
A ray from a point of its own in a direction of its own reads a new direction's lists at its
origin, cold, nearly every ray; a BVH's upper nodes are shared by every ray, and rays sorted by
their origins share its lower ones too (bench/README.md, "A plain BVH on the same rays"). So,
while it holds static triangles alone, the field takes such batches (ray_order.incoherent_sampled),
and batches from scattered origins along directions it does not store, through this hierarchy,
sorted by the Morton cells of their origins (ray_order.origin_morton_keys).

Built as a binary tree by the binned surface area heuristic, then collapsed to WIDTH children a
node (as Embree's BVH8 is): a ray tests a node's children's boxes in one loop that LLVM's loop
vectorizer turns into vector instructions, and visits fewer nodes (bench/README.md, "The
hierarchy, eight children a node").

Exact as the walk is: the same watertight test (geometry.intersect_sheared_at) on every
triangle whose node boxes the ray meets; every box holds its triangles' corners exactly and is
padded by the field's own box margin (traversal.BOX_PAD), and a box test that rounds in doubt
(a NaN from a zero or subnormal direction component) keeps the box, as traversal._box_window
does. A tie in t goes to the lowest triangle index, as in brute force, whatever order the
children are visited in. This module knows nothing of OpenGL.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .geometry import intersect_sheared_at, ray_shear
from .pencil_cells import world_surface
from .traversal import BOX_PAD, RAY_BLOCK, T_SLACK, _write_answer, block_order

LEAF_SIZE = 8          # at most this many triangles a leaf
LEAF_BITS = 4          # a leaf's link holds its count in this many low bits (LEAF_SIZE < 2**LEAF_BITS)
LEAF_MASK = (1 << LEAF_BITS) - 1
WIDTH = 8              # children a node of the collapsed tree
SAH_BINS = 12          # candidate split planes an axis, binned by the triangles' box centres
# Below this depth a node of the binary tree is split by the surface area heuristic; from it
# on, at the median of its triangles: each of those halves them, so no path is longer than
# SAH_DEPTH + log2(n) < STACK_DEPTH. A node of the collapsed tree stands for one or more binary
# levels and a ray keeps at most WIDTH - 1 of its children for later, so the traversal's stack
# never holds more than (WIDTH - 1) STACK_DEPTH nodes.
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


@nb.njit(cache=True)
def _half_area_of(box, k):
    return _half_area(box[k, 0, 0], box[k, 0, 1], box[k, 0, 2], box[k, 1, 0], box[k, 1, 1], box[k, 1, 2])


@nb.njit(cache=True)
def _collapse(box, child, start, count):
    """The binary tree of _build as one of WIDTH children a node: (boxes (m, 2, 3, WIDTH), lo /
    hi, axis, child: each child's box a row of WIDTH numbers, the layout the vectorized test
    reads; links (m, WIDTH): a child node's index, or for a leaf -1 - (start << LEAF_BITS | count)).
    A node takes its binary node's two children and opens the largest of its inner children
    until it has WIDTH or only leaves; unused slots hold an empty box (lo inf, hi -inf), which
    every ray misses, and the link of a leaf of no triangles."""
    m2 = child.shape[0]
    wide_box = np.empty((m2, 2, 3, WIDTH))
    link = np.full((m2, WIDTH), -1, np.int64)
    todo = np.empty((m2, 2), np.int64)              # (binary node, its wide node)
    kids = np.empty(WIDTH, np.int64)
    todo[0, 0], todo[0, 1] = 0, 0
    n_todo, n_wide = 1, 1
    while n_todo > 0:
        n_todo -= 1
        node2, node = todo[n_todo, 0], todo[n_todo, 1]
        if child[node2] < 0:                        # a root that is a leaf
            kids[0], n_kids = node2, 1
        else:
            kids[0], kids[1], n_kids = child[node2], child[node2] + 1, 2
        while n_kids < WIDTH:
            pick, largest = -1, -1.0
            for j in range(n_kids):
                if child[kids[j]] >= 0:
                    area = _half_area_of(box, kids[j])
                    if area > largest:
                        pick, largest = j, area
            if pick < 0:
                break
            opened = kids[pick]
            kids[pick], kids[n_kids] = child[opened], child[opened] + 1
            n_kids += 1
        for c in range(WIDTH):
            if c >= n_kids:
                wide_box[node, 0, :, c] = np.inf
                wide_box[node, 1, :, c] = -np.inf
                continue
            k = kids[c]
            for a in range(3):
                wide_box[node, 0, a, c] = box[k, 0, a]
                wide_box[node, 1, a, c] = box[k, 1, a]
            if child[k] < 0:
                link[node, c] = -1 - ((start[k] << LEAF_BITS) | count[k])
            else:
                link[node, c] = n_wide
                todo[n_todo, 0], todo[n_todo, 1] = k, n_wide
                n_todo += 1
                n_wide += 1
    return wide_box[:n_wide].copy(), link[:n_wide].copy()


class StaticBVH:
    """The hierarchy over triangles ``tris`` (n, 3, 3); ``arrays``: what trace_bvh takes (the
    collapsed tree's boxes and links, as _collapse makes them, the triangles in leaf order and
    their indices in ``tris``)."""

    def __init__(self, tris: np.ndarray):
        tris = np.ascontiguousarray(tris, dtype=np.float64)
        pts = tris.reshape(-1, 3)
        pad = (BOX_PAD * (float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) + float(np.abs(pts).max()))
               + 1e-300) if len(tris) else 0.0
        box, child, start, count, order = _build(tris, pad)
        wide_box, link = _collapse(box, child, start, count)
        self.arrays = (wide_box, link, np.ascontiguousarray(tris[order]), order)
        self.nbytes = int(sum(a.nbytes for a in self.arrays))


@nb.njit(cache=True, inline="always")
def _reciprocal(dk):
    """1 / dk, and +-inf (the zero's sign) for a zero component: the slab test below then finds
    the far side's bound at -inf or +inf (origin outside or inside the slab), or a NaN for an
    origin on its plane, dropped."""
    return 1.0 / dk if dk != 0.0 else np.copysign(np.inf, dk)


@nb.njit(cache=True, inline="always")
def _slab(near, far, p, inv, ta, tb):
    """[ta, tb] clipped to one axis's slab, its side met first at ``near`` and the other at
    ``far``; a NaN bound (0 times an infinite reciprocal) fails both comparisons and is dropped."""
    tn = (near - p) * inv
    tf = (far - p) * inv
    if tn > ta:
        ta = tn
    if tf < tb:
        tb = tf
    return ta, tb


@nb.njit(parallel=True, cache=True)
def trace_bvh(origins, dirs, t_min, t_max, any_hit, bvh, out, n_threads):
    """Closest hit (any_hit=False) or occlusion for rays origins[r] + t dirs[r], t in [t_min[r],
    t_max[r]], through StaticBVH ``bvh``'s arrays (its hits named by their indices in the
    triangles it was made from; uv and normal from the leaf's copy, the same numbers);
    ``out``: traversal.Answers.

    At a node every child's box is tested, as traversal._box_window tests the field's: the
    slabs' near and far sides picked by the signs of the direction's reciprocals, a NaN bound
    (0 times an infinite reciprocal) dropped, and the box missed only when its window is empty
    by more than T_SLACK of its size or it is entered at +inf (the unused slots). A closest-hit
    ray enters the nearest child it meets and keeps the others, farthest deepest, for later; an
    occlusion ray takes the leaves among them first, then the inner nodes in slot order (it
    stops at any hit, and ordering them by distance costs more than it finds sooner). A kept child is entered later without testing its box again (the
    window may have shortened since: a ray may read a little more than it must, never less)."""
    wide_box, link, leaf_tris, leaf_ids = bvh
    out_t, out_tri, out_inst, out_uv, out_normal, out_occluded = out
    n_rays = origins.shape[0]
    n_blocks = (n_rays + RAY_BLOCK - 1) // RAY_BLOCK
    order = block_order(n_blocks, n_threads)
    # The children's loop runs to a bound read at run time: with the constant WIDTH LLVM unrolls
    # it, and numba leaves the SLP vectorizer off, so it would stay scalar; a counted loop is
    # one the loop vectorizer takes.
    width = wide_box.shape[3]
    for slot in nb.prange(n_blocks):
        blk = order[slot]
        stack = np.empty((WIDTH - 1) * STACK_DEPTH, np.int64)
        entry = np.empty(WIDTH)
        met = np.empty(WIDTH, np.int64)
        for r in range(blk * RAY_BLOCK, min(n_rays, (blk + 1) * RAY_BLOCK)):
            o0, o1, o2 = origins[r, 0], origins[r, 1], origins[r, 2]
            d0, d1, d2 = dirs[r, 0], dirs[r, 1], dirs[r, 2]
            kx, ky, kz, sx, sy, sz = ray_shear(d0, d1, d2)
            okx, oky, okz = origins[r, kx], origins[r, ky], origins[r, kz]
            inv0, inv1, inv2 = _reciprocal(d0), _reciprocal(d1), _reciprocal(d2)
            near0 = 1 if inv0 < 0.0 else 0          # the slab's side a ray meets first: lo (0) or hi (1)
            near1 = 1 if inv1 < 0.0 else 0
            near2 = 1 if inv2 < 0.0 else 0
            t_lo = t_min[r]
            from_zero = t_lo >= 0.0
            best_t = t_max[r]
            best_i = -1
            best_e = -1             # its slot in leaf order: the copy just tested, in cache
            best_u = 0.0
            best_v = 0.0
            sp = 0
            node = 0 if leaf_ids.shape[0] > 0 else -1
            while True:
                if node >= 0:
                    for c in range(width):
                        ta, tb = _slab(wide_box[node, near0, 0, c], wide_box[node, 1 - near0, 0, c], o0, inv0,
                                       t_lo, best_t)
                        ta, tb = _slab(wide_box[node, near1, 1, c], wide_box[node, 1 - near1, 1, c], o1, inv1, ta, tb)
                        ta, tb = _slab(wide_box[node, near2, 2, c], wide_box[node, 1 - near2, 2, c], o2, inv2, ta, tb)
                        # the margin T_SLACK max(|ta|, |tb|), as T_SLACK ta when ta >= 0 (where |tb|
                        # is the larger, tb < -ta and the window is empty either way); a box
                        # entered at +inf (an unused slot's) gets entry inf, a miss, either way
                        entry[c] = np.inf if ta > tb + T_SLACK * (ta if from_zero else max(abs(ta), abs(tb))) else ta
                    n_met = 0
                    if any_hit:
                        # leaves first (each swapped in front of the inner nodes met so far): an
                        # occluder within reach is found before the ray descends any further
                        n_leaf = 0
                        for c in range(WIDTH):
                            if entry[c] < np.inf:
                                if link[node, c] < 0:
                                    met[n_met] = met[n_leaf]
                                    met[n_leaf] = c
                                    n_leaf += 1
                                else:
                                    met[n_met] = c
                                n_met += 1
                    else:
                        for c in range(WIDTH):
                            if entry[c] < np.inf:
                                j = n_met
                                while j > 0 and entry[met[j - 1]] > entry[c]:
                                    met[j] = met[j - 1]
                                    j -= 1
                                met[j] = c
                                n_met += 1
                    if n_met > 0:
                        for j in range(n_met - 1, 0, -1):
                            stack[sp] = link[node, met[j]]
                            sp += 1
                        node = link[node, met[0]]
                        continue
                else:
                    code = -1 - node
                    first = code >> LEAF_BITS
                    for e in range(first, first + (code & LEAF_MASK)):
                        t, u, v = intersect_sheared_at(okx, oky, okz, kx, ky, kz, sx, sy, sz, leaf_tris, e, t_lo,
                                                       best_t)
                        # (a hit has t <= best_t, the window's end: a tie goes to the lower index)
                        if t < np.inf and (t < best_t or best_i < 0 or leaf_ids[e] < best_i):
                            best_t, best_i, best_e, best_u, best_v = t, leaf_ids[e], e, u, v
                            if any_hit:
                                break
                    if any_hit and best_i >= 0:
                        break
                if sp == 0:
                    break
                sp -= 1
                node = stack[sp]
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
