"""The aligned path: a batch of rays along one stored direction, each searched in its one tile.

A ray parallel to its stored direction v projects onto v's grid as a point: it stays in the tile
its origin projects into. A batch whose rays all share one direction (a sun's shadow rays, an
orthographic view's), stored by the field to rounding (is_aligned), is traced here while the
field holds static triangles alone: the direction's numbers (the watertight test's shear, the
ray's course in the grid's frame and along the beam, the slabs' reciprocals) are worked out once,
and each ray goes from its projected origin to its tile's ordered list (_aligned_tile: the
walk's own search, binary search to the origin's depth, then the candidates in depth order with
early exit, gathered a chunk of entries at a time). No DDA, no movers, no dynamic grid.

Exact as the walk is, by being the walk's first step: the same projection and tile, the same
window in it (or a longer one, where the ray lies off the grid and no triangle does: an origin
over the grid skips the lateral slabs), the same triangles tested in the same order. A ray
whose window would reach past its tile's borders (an origin within rounding of one) is flagged
and left to the walk (the field traces the flagged rays through traversal.trace). AO rays
drawn among the stored directions are aligned too, one direction a ray; they go through the
static triangles' hierarchy, as they wait on memory rather than on the walk's setup
(bench/README.md, "The aligned path"). This module knows nothing of OpenGL.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .frames import project_point_in
from .geometry import ray_shear
from .lists import COVER_SHIFT, ENTRY_FAR_SHIFT, ENTRY_Q_MAX, Q_MAX
from .pencil_cells import world_surface
from .traversal import (RAY_BLOCK, WALK_EPS, block_order, _border_t, _dda_start, _slab, _test_entry,
                        _tile_candidates, _write_answer)

# A direction counts as aligned with its stored one when its course across the grid's tiles is
# below this fraction of its course along the beam (a stored direction given back, or scaled,
# has rounding's share there and no more); the walk takes any other, whose rays would cross
# tile borders over long windows.
ALIGNED_SLOPE = 1e-12
# A ray's candidates are gathered this many entries at a time (the entries whose cover meets
# the ray's, found without a branch an entry: whether a cover meets is a coin toss a branch
# mispredicts), then tested in order (bench/README.md, "The aligned path's entries").
ENTRY_CHUNK = 16
# _depth_slab takes the reciprocal of a ray's course along the beam for origins within this
# many depth spans of the grid: there a t rounded twice (the reciprocal, the product) errs by
# less than the 1e-9 of the span the slab is padded by
DEPTH_NEAR = 1e6


def is_aligned(d, l: int, basis: np.ndarray) -> bool:
    """Is direction d (3,) parallel to stored direction l, to rounding (ALIGNED_SLOPE)? (The
    field's choice of batch; trace_aligned is exact along any direction, leaving the walk every
    ray that crosses a tile border.)"""
    across = float(np.abs(basis[l, :2] @ d).max())
    along = abs(float(basis[l, 2] @ d))
    return along > 0.0 and across <= ALIGNED_SLOPE * along


@nb.njit(cache=True)
def _direction_numbers(d0, d1, d2, l, basis, w_origin, w_inv, w_depth, w_n, w_base):
    """What every ray along (d0, d1, d2), stored direction l, shares on its way to its tile (each
    as _walk works it out for a ray): the watertight test's shear, l's grid in ``walk``'s
    arrays (u0, w0, tiles per unit, depth range, tiles a side, first tile), the course across
    the grid and along the beam, the depth's padding, scale and slope, the DDA's reciprocals
    and padding, and the reciprocal of the course along the beam."""
    kx, ky, kz, sx, sy, sz = ray_shear(d0, d1, d2)
    u0, w0, inv_du, inv_dw = w_origin[l, 0], w_origin[l, 1], w_inv[l, 0], w_inv[l, 1]
    s_lo, s_hi, n, tile_base = w_depth[l, 0], w_depth[l, 1], w_n[l], w_base[l]
    dx = (basis[l, 0, 0] * d0 + basis[l, 0, 1] * d1 + basis[l, 0, 2] * d2) * inv_du
    dy = (basis[l, 1, 0] * d0 + basis[l, 1, 1] * d1 + basis[l, 1, 2] * d2) * inv_dw
    dsd = basis[l, 2, 0] * d0 + basis[l, 2, 1] * d1 + basis[l, 2, 2] * d2
    span = s_hi - s_lo
    pad_s = 1e-9 * span + 1e-300
    qscale = Q_MAX / span if span > 0.0 else 0.0
    inv_dx, inv_dy, pad_t, _, _, _, _ = _dda_start(0.0, 0.0, dx, dy, 0.0, n)
    # _depth_slab's reciprocal (0: none, where dsd is 0 or so small that 1 / dsd overflows)
    inv_dsd = 1.0 / dsd if dsd != 0.0 else 0.0
    if not abs(inv_dsd) < np.inf:
        inv_dsd = 0.0
    return ((kx, ky, kz, sx, sy, sz),
            (u0, w0, inv_du, inv_dw, s_lo, s_hi, n, tile_base),
            (dx, dy, dsd, pad_s, qscale, dsd * qscale, inv_dx, inv_dy, pad_t, inv_dsd))


@nb.njit(cache=True, inline="always")
def _gather_candidates(words, k0, k1, step, ray_cover, cand):
    """Entries k0, k0 + step, .. (k1 excluded) whose cover meets ray_cover, in that order, into
    cand: how many (a store an entry and no branch)."""
    n_cand = 0
    for k in range(k0, k1, step):
        cand[n_cand] = k
        n_cand += (words[k] >> COVER_SHIFT) & ray_cover != 0
    return n_cand


@nb.njit(cache=True, inline="always")
def _beyond(word, e_exit, forward):
    """Does entry ``word`` meet _ordered_tile's stop rule: moving along v (forward), no entry
    from here on starts before e_exit; against it, none reaches back to it (the running
    maximum of far)?"""
    if forward:
        return word & ENTRY_Q_MAX > e_exit
    return (word >> ENTRY_FAR_SHIFT) & ENTRY_Q_MAX < e_exit


@nb.njit(cache=True, inline="always")
def _search_chunks(forward, lo, a, b, words, s_ids, s_tris, ray_cover, tile_near, e_scale, e_exit, q_origin, q_slope,
                   okx, oky, okz, shear, t_lo, best_t, any_hit, cand):
    """_aligned_tile's search along one course (``forward``: along v, entries lo.. b - 1;
    otherwise lo - 1 down to a). Each caller passes ``forward`` as a constant, so that each
    inlined copy is a loop of its own course (one loop testing the course at every entry
    measured slower)."""
    best_i = -1
    best_u = best_v = 0.0
    found = False
    step = 1 if forward else -1
    k0 = lo if forward else lo - 1
    end = b if forward else a - 1
    while k0 != end:
        k1 = min(b, k0 + ENTRY_CHUNK) if forward else max(a - 1, k0 - ENTRY_CHUNK)
        stop = False
        for c in range(_gather_candidates(words, k0, k1, step, ray_cover, cand)):
            k = cand[c]
            if _beyond(words[k], e_exit, forward):
                stop = True
                break
            best_t, best_i, best_u, best_v, better = _test_entry(k, s_ids, s_tris, okx, oky, okz, shear, 0, t_lo,
                                                                 best_t, best_i, best_u, best_v)
            if better:
                found = True
                if any_hit:
                    stop = True
                    break
                e_hit = (q_origin + best_t * q_slope - tile_near) * e_scale
                e_exit = min(e_exit, e_hit) if forward else max(e_exit, e_hit)
        # every entry beyond the chunk's last meets the stop rule when that one does
        if stop or _beyond(words[k1 - step], e_exit, forward):
            break
        k0 = k1
    return best_t, best_i, best_u, best_v, found


@nb.njit(cache=True, inline="always")
def _aligned_tile(tiles, words, s_ids, s_tris, tile, i, j, x0, y0, dx, dy, dsd, q_origin, q_slope, c0, c1,
                  okx, oky, okz, shear, t_lo, best_t, any_hit, cand):
    """traversal._ordered_tile for a ray along the beam (no hit before it): the same candidates
    tested in the same order (so the same answers), ray_cover the path's over the whole window
    (a point), and the entries read ENTRY_CHUNK at a time, their candidates gathered into
    ``cand`` (ENTRY_CHUNK slots). A chunk is read whole, but its candidates are tested only
    until one meets _ordered_tile's stop rule: every entry beyond it meets it too, the depths
    being in order. Returns (best_t, best_i, best_u, best_v, found)."""
    lo, a, b, tile_near, e_scale, e_exit, ray_cover = _tile_candidates(tiles, words, tile, i, j, x0, y0, dx, dy, dsd,
                                                                       q_origin, q_slope, c0, c1, True)
    if dsd > 0.0:
        return _search_chunks(True, lo, a, b, words, s_ids, s_tris, ray_cover, tile_near, e_scale, e_exit, q_origin,
                              q_slope, okx, oky, okz, shear, t_lo, best_t, any_hit, cand)
    return _search_chunks(False, lo, a, b, words, s_ids, s_tris, ray_cover, tile_near, e_scale, e_exit, q_origin,
                          q_slope, okx, oky, okz, shear, t_lo, best_t, any_hit, cand)


@nb.njit(cache=True, inline="always")
def _depth_slab(s0, dsd, inv_dsd, lo, hi, ta, tb):
    """_slab's [ta, tb] clipped to lo <= s0 + t dsd <= hi, by the reciprocal inv_dsd (0 where
    it would not serve: _slab's division then). Within DEPTH_NEAR spans of the slab the
    product's rounding stays below the pad the bounds carry (_direction_numbers' pad_s), so
    the window is never cut short of a triangle; beyond, the division. (A gap of 0 gives t = 0
    either way: inv_dsd is finite.)"""
    g0 = lo - s0
    g1 = hi - s0
    near = DEPTH_NEAR * (hi - lo)
    if inv_dsd == 0.0 or not (abs(g0) <= near and abs(g1) <= near):
        return _slab(s0, dsd, lo, hi, ta, tb)
    t0 = g0 * inv_dsd
    t1 = g1 * inv_dsd
    if dsd < 0.0:
        t0, t1 = t1, t0
    return max(ta, t0), min(tb, t1)


@nb.njit(cache=True, inline="always")
def _aligned_ray(o, t_lo, best_t, any_hit, l, basis, cx, cy, cz, s_tiles, s_words, s_ids, s_tris,
                 numbers, cand):
    """One ray o + t d, t in [t_lo, best_t], along stored direction l, whose direction's numbers
    are ``numbers`` (_direction_numbers'), ``cand`` _aligned_tile's scratch: (leaves: for the
    walk; hit, t, triangle, u, v)."""
    shear, grid, course = numbers
    u0, w0, inv_du, inv_dw, s_lo, s_hi, n, tile_base = grid
    dx, dy, dsd, pad_s, qscale, q_slope, inv_dx, inv_dy, pad_t, inv_dsd = course
    best_i = -1
    best_u = 0.0
    best_v = 0.0
    hit = False
    leaves = False
    # (no test against the scene's box: the grid's slabs reject the rays it would, and they
    # are worked out anyway)
    if s_tris.shape[0] > 0:
        x0, y0, s0 = project_point_in(basis, cx, cy, cz, u0, w0, inv_du, inv_dw, l, o)
        if -WALK_EPS <= x0 <= n + WALK_EPS and -WALK_EPS <= y0 <= n + WALK_EPS:
            # an origin over the grid: the lateral slabs could cut the window only where the
            # ray is off the grid, ahead of its origin (past its tile's borders: the ray is left
            # to the walk) or behind it (where no triangle lies; a tile the window's start
            # finds there is another than the walk's only if the ray crosses its borders on
            # its way to the walk's, and is left to the walk too). The depth's slab alone
            # bounds it
            ta, tb = _depth_slab(s0, dsd, inv_dsd, s_lo - pad_s, s_hi + pad_s, t_lo, best_t)
        else:
            ta, tb = _slab(x0, dx, -WALK_EPS, n + WALK_EPS, t_lo, best_t)
            ta, tb = _slab(y0, dy, -WALK_EPS, n + WALK_EPS, ta, tb)
            ta, tb = _slab(s0, dsd, s_lo - pad_s, s_hi + pad_s, ta, tb)
        if ta <= tb:
            # the walk's first tile and its window there (t_cur = ta); the walk would step on
            # only if the ray left that tile before tb
            i = min(max(int(np.floor(x0 + ta * dx)), 0), n - 1)
            j = min(max(int(np.floor(y0 + ta * dy)), 0), n - 1)
            t_x = _border_t(i + (dx > 0.0), x0, dx, inv_dx)
            t_y = _border_t(j + (dy > 0.0), y0, dy, inv_dy)
            if min(t_x, t_y) < tb:
                leaves = True
            else:
                c0 = ta
                c1 = min(min(tb, best_t), min(t_x, t_y) + pad_t)
                if c0 <= c1:
                    kx, ky, kz = shear[0], shear[1], shear[2]
                    best_t, best_i, best_u, best_v, hit = _aligned_tile(
                        s_tiles, s_words, s_ids, s_tris, tile_base + (l * n + j) * n + i, i, j, x0, y0, dx, dy, dsd,
                        (s0 - s_lo) * qscale, q_slope, c0, c1, o[kx], o[ky], o[kz], shear, t_lo, best_t, any_hit,
                        cand)
    return leaves, hit, best_t, best_i, best_u, best_v


@nb.njit(cache=True, inline="always")
def _aligned_answer(out_t, out_tri, out_inst, out_uv, out_normal, out_occluded, left, r, any_hit, s_tris, mesh_of,
                    prim_of, o, d, leaves, hit, t, i, u, v):
    """Row r of the answers (nothing but its flag for a ray left to the walk); a hit named by
    mesh_of and prim_of when they are given (see trace_aligned)."""
    left[r] = leaves
    if leaves:
        pass
    elif any_hit:
        out_occluded[r] = hit
    else:
        nx = ny = nz = 0.0
        tri, inst = i, -1
        if hit:
            u, v, nx, ny, nz = world_surface(s_tris, s_tris, s_tris.shape[0], i, o, d, t)
            if mesh_of.shape[0] > 0:
                tri, inst = prim_of[i], mesh_of[i]
        _write_answer(out_t, out_tri, out_inst, out_uv, out_normal, r, hit, t, tri, inst, u, v, nx, ny, nz)


# The kernel takes its rays in blocks of RAY_BLOCK and unpacks its tuples of arrays before the
# parallel loop, as trace does: a prange straight over the rays lost the stores of the occlusion
# flags under numba 0.68, and answers written through a tuple unpacked inside the loop came back
# unwritten.
@nb.njit(parallel=True, cache=True)
def trace_aligned(origins, d, t_min, t_max, any_hit, l, basis, centre, static, walk, names, out, left, n_threads):
    """Closest hit (any_hit=False) or occlusion for rays origins[r] + t d, d (3,) along stored
    direction l, through the static triangles alone, walked in ``walk``'s grid of l (a
    traversal.StaticWalk); ``static``: traversal.StaticGrid, ``out``: traversal.Answers.
    ``names``: (mesh_of, prim_of), the scene's mesh and face of every static triangle, and a
    hit is written as its mesh (in out's instance column) and face (in its triangle column),
    as traversal.hit_ids would name it after; two empty arrays: the static triangle's index
    and instance -1. left[r] = True for a ray whose window reaches past its tile (its answers
    not written: the walk's to give). The direction's numbers are worked out once a block (a
    tuple of them made outside the parallel loop cannot be handed into it); the blocks are
    dealt to n_threads threads by traversal.block_order."""
    _, _, _, _, s_tiles, s_ids, s_words, s_tris = static
    w_origin, w_inv, w_depth, w_n, w_base = walk
    out_t, out_tri, out_inst, out_uv, out_normal, out_occluded = out
    mesh_of, prim_of = names
    cx, cy, cz = centre[0], centre[1], centre[2]
    n_rays = origins.shape[0]
    n_blocks = (n_rays + RAY_BLOCK - 1) // RAY_BLOCK
    order = block_order(n_blocks, n_threads)
    for slot in nb.prange(n_blocks):
        blk = order[slot]
        numbers = _direction_numbers(d[0], d[1], d[2], l, basis, w_origin, w_inv, w_depth, w_n, w_base)
        cand = np.empty(ENTRY_CHUNK, np.int64)
        for r in range(blk * RAY_BLOCK, min(n_rays, (blk + 1) * RAY_BLOCK)):
            o = origins[r]
            leaves, hit, t, i, u, v = _aligned_ray(o, t_min[r], t_max[r], any_hit, l, basis, cx, cy, cz,
                                                   s_tiles, s_words, s_ids, s_tris, numbers, cand)
            _aligned_answer(out_t, out_tri, out_inst, out_uv, out_normal, out_occluded, left, r, any_hit, s_tris,
                            mesh_of, prim_of, o, d, leaves, hit, t, i, u, v)
