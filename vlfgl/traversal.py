"""CPU traversal of the visibility field: numba, parallel over rays, float64 throughout.

Per ray: the nearest stored direction v (O(1) lookup), the ray in that direction's tile frame, the
window [t_min, t_max] clipped to the cuboid, and a 2D DDA over every tile the projected segment
crosses, in ray order, each tile's window widened by WALK_EPS tile units (the windows chain over
the whole segment, and every point of a window lies within WALK_EPS of its tile, far inside the
LIST_EPS the lists were built with: rounding cannot lose a hit while the projected origin's own
rounding, about |x0| 2^-52 tile units, stays below that margin, i.e. for origins within some
4e8 tile units of the grid). A static tile whose occupancy bins miss the ray's depth window
there is passed over on that word alone; in the others the static entries are searched through
their depth order (see lists.py). The dynamic entries are searched, when their stamp equals the
field's generation, linearly (in any order: a tie goes to the lower triangle index); in a
crowded tile a static entry is tested only if the ray's path through the tile touches a sub-cell
its triangle covers (the path from the depth where the first candidate begins: before it the ray
meets no entry, and its sub-cells there would only let more candidates through). The walk stops
once the next tile starts beyond the best hit. Before either grid is walked, the ray's window is
clipped to that grid's world-space bounding box (padded): most rays miss a small dynamic object,
and rays from outside miss most of a scene, at the cost of three slabs instead of a grid walk.
This module knows nothing of OpenGL.
"""
from __future__ import annotations

from collections import namedtuple

import numba as nb
import numpy as np

from .frames import project_point_in
from .directions import nearest_direction
from .geometry import barycentric, intersect_sheared_at, map_point, map_vector, normal_to_world, ray_shear, unit_normal
from .lists import (COVER_SHIFT, ENTRY_FAR_SHIFT, ENTRY_Q_MAX, Q_MAX, TILE_FAR_SHIFT, TILE_NEAR_SHIFT,
                    TILE_START_MASK, occupancy_bins, sub_cover)
from .mover_pencils import F_G as PEN_G, F_LO as PEN_LO, pencil_search
from .origin_map import ray_cell
from .pencil_cells import pencil_cell, search_pencil, world_surface

WALK_EPS = 1e-9   # tile units; << frames.LIST_EPS, the widening every stored list already has
BOX_PAD = 1e-9    # x (diagonal + largest |coordinate|): how far every corner lies inside its box
T_SLACK = 1e-12   # relative: the box slabs' t rounds by a few ulps; accept within this margin
# a tile with more entries than this filters them by sub-cell cover (lists.py); in sparser tiles
# working out the ray's own cover costs more than the few tests it would save
COVER_MIN_ENTRIES = 8
# rays a parallel iteration of trace takes in turn, sharing the scratch of the movers' part
# (allocated once a block, not once a ray)
RAY_BLOCK = 256

# A parallel loop over a batch's blocks of rays gives each thread a contiguous share of its
# iterations (numba's static schedule), and a batch in image or key order puts its costly rays
# together: the rows of an image that see the model, the cells of a dense mesh. So the loops
# take their blocks through block_order: the batch cut into SEGMENTS_PER_THREAD runs of
# neighbouring blocks a thread (a run's rays share the tiles they read), dealt to the threads
# back and forth (0, 1, .., T - 1, T - 1, .., 0, 0, 1, ..), each thread's runs listed together
# where its share of the iterations falls. Every block is taken once whatever the schedule: the
# order is a permutation, only the balance depends on the schedule being static.
SEGMENTS_PER_THREAD = 8


@nb.njit(cache=True)
def block_order(n_blocks, n_threads):
    """int64 permutation of range(n_blocks): iteration k of a parallel loop run by n_threads
    threads (numba.get_num_threads() at the call: read inside a kernel, it would keep numba from
    caching it) takes block order[k] (see SEGMENTS_PER_THREAD)."""
    n_threads = max(n_threads, 1)
    order = np.empty(n_blocks, np.int64)
    n_seg = min(SEGMENTS_PER_THREAD * n_threads, max(n_blocks, 1))
    k = 0
    for t in range(n_threads):
        for s in range(n_seg):
            lap, seat = divmod(s, n_threads)
            if (seat if lap % 2 == 0 else n_threads - 1 - seat) != t:
                continue
            for blk in range(s * n_blocks // n_seg, (s + 1) * n_blocks // n_seg):
                order[k] = blk
                k += 1
    return order


# The bundles trace and trace_movers_from take (numba reads them as typed tuples, unpacked before
# the parallel loop: an array read out of a tuple inside it would update its reference count,
# shared by the threads, once a ray).
# The static grid's frames and box, and the ordered lists' store: the static field's, then every
# mover's own field (instances.Prototypes).
StaticGrid = namedtuple("StaticGrid", "box origin inv_size depth tiles ids words tris")
# The grid trace walks for each direction's rays, static triangles, one row a direction: the
# static grid's frame, or, for an extra direction with a finer grid of its own (the field's
# extra_resolution), that grid's; n[l] tiles a side, and tile_base[l] such that the walk's tile
# tile_base + (l n + j) n + i lands on its tiles in the store (after the static field's).
StaticWalk = namedtuple("StaticWalk", "origin inv_size depth n tile_base")
# The grid of the triangles re-tiled at every update: stamped linear lists (generation: GV).
DynamicGrid = namedtuple("DynamicGrid", "box n origin inv_size depth offsets counts ids stamps generation tris")
# What a trace writes: the hit arrays (t, tri, inst, uv, normal) or the occlusion flags; the
# others may be empty.
Answers = namedtuple("Answers", "t tri inst uv normal occluded")


def world_box(tris: np.ndarray) -> np.ndarray:
    """(2, 3) float64 [lo, hi] of the triangles' corners, padded by BOX_PAD of the diagonal;
    an empty box (lo > hi) for no triangles."""
    if len(tris) == 0:
        return np.array([[np.inf] * 3, [-np.inf] * 3])
    pts = tris.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = BOX_PAD * (float(np.linalg.norm(hi - lo)) + float(np.abs(pts).max())) + 1e-300
    return np.stack([lo - pad, hi + pad])


# The walk's helpers that take and return scalars only are plain numba calls, not inlined: such
# a call costs the walk nothing, and each inlined call site would cost trace, which inlines the
# walk, a pass of type inference (bench/README.md has both measurements). Helpers that read a
# shared array stay inlined: a call would update its reference count, shared by the threads.
@nb.njit(cache=True)
def _slab(p0, dp, lo, hi, ta, tb):
    """Clip [ta, tb] to lo <= p0 + t dp <= hi."""
    if dp == 0.0:
        if p0 < lo or p0 > hi:
            return 1.0, 0.0
        return ta, tb
    t0 = (lo - p0) / dp
    t1 = (hi - p0) / dp
    if t0 > t1:
        t0, t1 = t1, t0
    return max(ta, t0), min(tb, t1)


@nb.njit(cache=True)
def _border_t(border, p0, dp, inv_dp):
    """The t at which p0 + t dp reaches ``border``: inf when dp is 0, and 0 when p0 is on it
    already (not 0 x inf = NaN, for a subnormal dp whose reciprocal overflows)."""
    if dp == 0.0:
        return np.inf
    gap = border - p0
    return gap * inv_dp if gap != 0.0 else 0.0


@nb.njit(cache=True)
def _next_tile(t_x, t_y, i, j, step_i, step_j, n, tb, best_t, pad_t):
    """The DDA's step on from tile (i, j): across the column border if the ray reaches it first
    (t_x), else across the row border. Returns (on, i, j, t_next), t_next where it crosses; on is
    False where the walk ends there instead: at or past the window's end tb, more than pad_t
    past the best hit so far best_t (inf for a walk that keeps none), or off the n x n grid."""
    t_next = min(t_x, t_y)
    if t_next >= tb or t_next - pad_t > best_t:
        return False, i, j, t_next
    if t_x <= t_y:
        i += step_i
    else:
        j += step_j
    return i >= 0 and i < n and j >= 0 and j < n, i, j, t_next


@nb.njit(cache=True, inline="always")
def _box_window(o, d, inv_d, box, ta, tb):
    """Does o + t d, t in [ta, tb], meet the box? (Slabs with 1/d; a zero component tests the
    origin against that slab; t may round by an ulp or so, hence the T_SLACK margin.)

    Written so that doubt answers yes: a NaN (0 x inf, for a denormal component of d and an
    origin exactly on a face) only drops a bound or fails the final comparison, which accepts.
    The walk that follows is exact on its own; this test may only skip it when it is sure."""
    for k in range(3):
        if d[k] == 0.0:
            if o[k] < box[0, k] or o[k] > box[1, k]:
                return False
        else:
            t0 = (box[0, k] - o[k]) * inv_d[k]
            t1 = (box[1, k] - o[k]) * inv_d[k]
            if t0 > t1:
                t0, t1 = t1, t0
            ta = max(ta, t0)
            tb = min(tb, t1)
    return not ta > tb + T_SLACK * max(abs(ta), abs(tb))


@nb.njit(cache=True)
def _dda_start(x0, y0, dx, dy, ta, n):
    """The 2D DDA's start for a ray at (x0, y0) + t (dx, dy) in tile units entering the n x n
    grid at ta: (1/dx, 1/dy (0 for 0), pad_t: WALK_EPS tile units in t, the tile (i, j) it
    enters, its steps)."""
    inv_dx = 1.0 / dx if dx != 0.0 else 0.0
    inv_dy = 1.0 / dy if dy != 0.0 else 0.0
    pad_t = WALK_EPS / max(abs(dx), abs(dy)) if (dx != 0.0 or dy != 0.0) else 0.0
    i = min(max(int(np.floor(x0 + ta * dx)), 0), n - 1)
    j = min(max(int(np.floor(y0 + ta * dy)), 0), n - 1)
    return inv_dx, inv_dy, pad_t, i, j, 1 if dx > 0.0 else -1, 1 if dy > 0.0 else -1


@nb.njit(cache=True)
def _path_cover(x0, y0, dx, dy, c0, c1, i, j):
    """Sub-cells of tile (i, j) that the ray's path over [c0, c1] (its window there) touches."""
    xa = x0 + c0 * dx
    xb = x0 + c1 * dx
    ya = y0 + c0 * dy
    yb = y0 + c1 * dy
    return sub_cover(min(xa, xb), max(xa, xb), min(ya, yb), max(ya, yb), i, j)


@nb.njit(cache=True)
def _t_at_entry_depth(e, tile_near, e_scale, q_origin, q_slope, c0, c1):
    """The ray's t at depth e on a tile's entry scale, kept inside [c0, c1] (c0 if the slope is
    0: then every depth of the window is the same)."""
    if q_slope == 0.0:
        return c0
    return min(max(c0, (tile_near + e / e_scale - q_origin) / q_slope), c1)


@nb.njit(cache=True, inline="always")
def _tile_candidates(tiles, words, tile, i, j, x0, y0, dx, dy, dsd, q_origin, q_slope, c0, c1, whole_window=False):
    """Where the ray's candidates lie among static tile ``tile``'s entries ((i, j) of its grid,
    the ray's window there [c0, c1]; (x0, y0) + t (dx, dy) the ray in tile units, q_origin +
    t q_slope its quantised depth, dsd the sign of its course along the beam): (lo, a, b,
    tile_near, e_scale, e_exit, ray_cover). Moving along v (dsd > 0) the candidates are entries
    lo.. b - 1 in order, moving against it lo - 1 down to a, each while its depth can still
    meet the window (e_exit, on the entries' scale: tile_near + e / e_scale), and only those
    whose cover meets ray_cover. A tile its occupancy word rejects has none (a = b = lo).
    whole_window: ray_cover is the path's over the whole window, not from the first
    candidate's depth on (a ray along the beam, whose path is a point either way, is spared
    working that depth out)."""
    # the ray's depth window in the tile, as quantised depth (s rises with t when dsd > 0,
    # falls when dsd < 0)
    q_enter = q_origin + c0 * q_slope
    q_exit = q_origin + c1 * q_slope
    ray_cover = 0xFFFF     # every sub-cell: test every candidate
    # no entry's depth interval meets the window: skip the tile from its occupancy word alone (a
    # room's beams hold walls at both ends and air between; an empty tile has no bit set)
    if tiles[tile, 1] & occupancy_bins(min(q_enter, q_exit), max(q_enter, q_exit)) == 0:
        return np.int64(0), np.int64(0), np.int64(0), 0.0, 0.0, 0.0, ray_cover
    rec = tiles[tile, 0]
    a = np.int64(rec & TILE_START_MASK)
    b = np.int64(tiles[tile + 1, 0] & TILE_START_MASK)
    tile_near = np.float64(np.uint16(rec >> TILE_NEAR_SHIFT))
    tile_far = np.float64(np.uint16(rec >> TILE_FAR_SHIFT))
    # the same window on the entries' 8-bit scale over the tile's own depth range
    e_scale = ENTRY_Q_MAX / max(tile_far - tile_near, 1.0)
    e_enter = (q_enter - tile_near) * e_scale
    e_exit = (q_exit - tile_near) * e_scale
    crowded = b - a > COVER_MIN_ENTRIES
    lo = a
    hi = b
    if dsd > 0.0:
        # skip entries wholly before the entry depth: running max far < e_enter (none, when the
        # first entry reaches it: a ray from outside the tile's depth range, the common case,
        # is spared the search's unpredictable branches)
        if lo < hi and (words[lo] >> ENTRY_FAR_SHIFT) & ENTRY_Q_MAX >= e_enter:
            hi = lo
        while lo < hi:
            mid = (lo + hi) >> 1
            if (words[mid] >> ENTRY_FAR_SHIFT) & ENTRY_Q_MAX < e_enter:
                lo = mid + 1
            else:
                hi = mid
        if crowded and lo < b:
            # sorted by near: no candidate starts nearer than entry lo, so the path before that
            # depth (one entry unit earlier) meets none and stays out of the ray's cover
            ca = c0 if whole_window else _t_at_entry_depth(np.float64(words[lo] & ENTRY_Q_MAX) - 1.0, tile_near,
                                                           e_scale, q_origin, q_slope, c0, c1)
            ray_cover = _path_cover(x0, y0, dx, dy, ca, c1, i, j)
    else:
        # moving against v: skip entries starting beyond the entry depth, walk back (none, when
        # the last entry starts within it)
        if lo < hi and words[hi - 1] & ENTRY_Q_MAX <= e_enter:
            lo = hi
        while lo < hi:
            mid = (lo + hi) >> 1
            if words[mid] & ENTRY_Q_MAX <= e_enter:
                lo = mid + 1
            else:
                hi = mid
        if crowded and lo > a:
            # no candidate reaches farther than the running maximum at lo - 1: the path before
            # (above) that depth meets none
            ca = c0 if whole_window else _t_at_entry_depth(
                np.float64((words[lo - 1] >> ENTRY_FAR_SHIFT) & ENTRY_Q_MAX) + 1.0, tile_near, e_scale, q_origin,
                q_slope, c0, c1)
            ray_cover = _path_cover(x0, y0, dx, dy, ca, c1, i, j)
    return lo, a, b, tile_near, e_scale, e_exit, ray_cover


@nb.njit(cache=True, inline="always")
def _test_entry(k, s_ids, s_tris, okx, oky, okz, shear, tri_base, t_lo, best_t, best_i, best_u, best_v):
    """Entry k's triangle tested for a hit closer than best_t: the updated (best_t, best_i,
    best_u, best_v) and whether it is this one. A hit at the best t so far (a hit has t <=
    best_t, the window's end) wins only with a lower triangle index: a tie goes to the lowest
    index, as in brute force and bvh.trace_bvh, whatever path a ray takes."""
    kx, ky, kz, sx, sy, sz = shear
    t, u, v = intersect_sheared_at(okx, oky, okz, kx, ky, kz, sx, sy, sz, s_tris, s_ids[k], t_lo, best_t)
    if t < np.inf and (t < best_t or best_i < 0 or tri_base + s_ids[k] < best_i):
        return t, tri_base + s_ids[k], u, v, True
    return best_t, best_i, best_u, best_v, False


@nb.njit(cache=True, inline="always")
def _ordered_tile(tiles, words, s_ids, s_tris, tile, i, j, x0, y0, dx, dy, dsd, q_origin, q_slope, c0, c1,
                  okx, oky, okz, shear, tri_base, t_lo, best_t, best_i, best_u, best_v, any_hit):
    """Search static tile ``tile`` over the ray's window [c0, c1] there for hits closer than
    best_t (the candidates as _tile_candidates finds them, in depth order): the walk's step in
    an ordered grid (aligned.py's _aligned_tile takes the same candidates a chunk at a time).
    Returns the updated (best_t, best_i, best_u, best_v, found); with any_hit, stops at the
    first hit in [t_lo, best_t]. (It returns once, at the end, its loops ending on break: the
    callers inline it.)"""
    found = False
    lo, a, b, tile_near, e_scale, e_exit, ray_cover = _tile_candidates(tiles, words, tile, i, j, x0, y0, dx, dy,
                                                                       dsd, q_origin, q_slope, c0, c1)
    # e_exit shrinks to the best hit as hits are found. One loop for each course along the
    # beam: a single loop would test the course at every entry
    if dsd > 0.0:
        for k in range(lo, b):
            word = words[k]
            if word & ENTRY_Q_MAX > e_exit:
                break
            if (word >> COVER_SHIFT) & ray_cover == 0:
                continue
            best_t, best_i, best_u, best_v, better = _test_entry(k, s_ids, s_tris, okx, oky, okz, shear, tri_base,
                                                                 t_lo, best_t, best_i, best_u, best_v)
            if better:
                found = True
                if any_hit:
                    break
                e_exit = min(e_exit, (q_origin + best_t * q_slope - tile_near) * e_scale)
    else:
        for k in range(lo - 1, a - 1, -1):
            word = words[k]
            if (word >> ENTRY_FAR_SHIFT) & ENTRY_Q_MAX < e_exit:
                break
            if (word >> COVER_SHIFT) & ray_cover == 0:
                continue
            best_t, best_i, best_u, best_v, better = _test_entry(k, s_ids, s_tris, okx, oky, okz, shear, tri_base,
                                                                 t_lo, best_t, best_i, best_u, best_v)
            if better:
                found = True
                if any_hit:
                    break
                e_exit = max(e_exit, (q_origin + best_t * q_slope - tile_near) * e_scale)
    return best_t, best_i, best_u, best_v, found


@nb.njit(cache=True, inline="always")
def _walk(o, d, shear, l, basis, frame, ordered,
          tiles, words, s_ids, s_tris, offsets, counts, stamps, d_ids, d_tris, generation,
          t_lo, best_t, best_i, best_u, best_v, any_hit):
    """Search one grid for hits closer than best_t: the static one (ordered) through its ordered
    lists, the dynamic one through its stamped linear lists. ``frame`` holds the grid's numbers
    for direction l: (u0, w0, inv_du, inv_dw, s_lo, s_hi, n, index of its first triangle,
    index of its first tile, centre x, y, z). A mover's own field is an ordered grid like the
    static one, stored after it in the same arrays (its first tile says where), and walked with
    the ray in the mover's frame.

    Both grids' arrays come in and each branch reads its own: handing one grid's arrays to a
    shared set of variables per ray costs a reference-count update of each, a sizeable part of
    a shadow ray, and every inlined copy of this function costs
    numba a full pass of type inference over its caller (trace holds two: the scene's grids and
    the movers' visit).

    Returns the updated (best_t, best_i, best_u, best_v, found). With any_hit, returns at the
    first hit in [t_lo, best_t].
    """
    # (at most 30 arguments: more would make CPython pass them as *args, which numba cannot inline)
    kx, ky, kz, sx, sy, sz = shear
    okx, oky, okz = o[kx], o[ky], o[kz]      # the origin as the sheared test takes it
    u0, w0, inv_du, inv_dw, s_lo, s_hi, n, tri_base, tile_base, cx, cy, cz = frame
    found = False
    x0, y0, s0 = project_point_in(basis, cx, cy, cz, u0, w0, inv_du, inv_dw, l, o)   # as the lists were built
    dx = (basis[l, 0, 0] * d[0] + basis[l, 0, 1] * d[1] + basis[l, 0, 2] * d[2]) * inv_du
    dy = (basis[l, 1, 0] * d[0] + basis[l, 1, 1] * d[1] + basis[l, 1, 2] * d[2]) * inv_dw
    dsd = basis[l, 2, 0] * d[0] + basis[l, 2, 1] * d[1] + basis[l, 2, 2] * d[2]
    eps = WALK_EPS
    span = s_hi - s_lo
    pad_s = 1e-9 * span + 1e-300
    ta, tb = _slab(x0, dx, -eps, n + eps, t_lo, best_t)
    ta, tb = _slab(y0, dy, -eps, n + eps, ta, tb)
    ta, tb = _slab(s0, dsd, s_lo - pad_s, s_hi + pad_s, ta, tb)
    if not ta <= tb:
        return best_t, best_i, best_u, best_v, found
    qscale = Q_MAX / span if span > 0.0 else 0.0
    q_origin = (s0 - s_lo) * qscale     # quantised depth along the ray: q_origin + t q_slope
    q_slope = dsd * qscale
    # a 2D DDA over the tiles in the order the ray crosses them. Each tile's window runs from
    # where the ray enters it to where it leaves, widened by eps tile units (pad_t in t): the
    # windows chain over [ta, tb], and the points of each lie within eps of its tile, far inside
    # the LIST_EPS every list was built with, so a hit is found in whichever tile holds it even
    # where rounding steps a corner the other way
    inv_dx, inv_dy, pad_t, i, j, step_i, step_j = _dda_start(x0, y0, dx, dy, ta, n)
    t_cur = ta
    t_x = np.inf
    t_y = np.inf
    for step in range(2 * n + 2):
        if step > 0:
            # on to the next tile: across the nearer of the column and row borders
            on, i, j, t_cur = _next_tile(t_x, t_y, i, j, step_i, step_j, n, tb, best_t, pad_t)
            if not on:
                break
        # where the ray leaves column i and row j (never, moving parallel to them)
        t_x = _border_t(i + (dx > 0.0), x0, dx, inv_dx)
        t_y = _border_t(j + (dy > 0.0), y0, dy, inv_dy)
        c0 = max(ta, t_cur - pad_t)
        c1 = min(min(tb, best_t), min(t_x, t_y) + pad_t)
        if not c0 <= c1:
            continue
        tile = tile_base + (l * n + j) * n + i
        if ordered:
            best_t, best_i, best_u, best_v, hit = _ordered_tile(
                tiles, words, s_ids, s_tris, tile, i, j, x0, y0, dx, dy, dsd, q_origin, q_slope, c0, c1,
                okx, oky, okz, shear, tri_base, t_lo, best_t, best_i, best_u, best_v, any_hit)
            if hit:
                found = True
                if any_hit:
                    return best_t, best_i, best_u, best_v, found
        else:
            if stamps[tile] != generation:
                continue          # written by an older generation: stale, never visited again
            a = offsets[tile]
            for k in range(a, a + counts[tile]):
                t, u, v = intersect_sheared_at(okx, oky, okz, kx, ky, kz, sx, sy, sz, d_tris, d_ids[k], t_lo, best_t)
                # a tie goes to the lowest triangle index, as in brute force: the GPU appends a
                # tile's ids in any order, and the answer must not depend on it
                # (a hit has t <= best_t, the window's end)
                if t < np.inf and (t < best_t or best_i < 0 or tri_base + d_ids[k] < best_i):
                    best_t, best_i, best_u, best_v, found = t, tri_base + d_ids[k], u, v, True
                    if any_hit:
                        return best_t, best_i, best_u, best_v, found
    return best_t, best_i, best_u, best_v, found


@nb.njit(cache=True, inline="always")
def _box_entry(o, d, b, boxes, ta, tb):
    """Where o + t d (tuples), t in [ta, tb], enters box ``boxes[b]`` (inf if it misses):
    _box_window's slabs and T_SLACK margin, with the entry t kept for sorting."""
    ta, tb = _slab(o[0], d[0], boxes[b, 0, 0], boxes[b, 1, 0], ta, tb)
    ta, tb = _slab(o[1], d[1], boxes[b, 0, 1], boxes[b, 1, 1], ta, tb)
    ta, tb = _slab(o[2], d[2], boxes[b, 0, 2], boxes[b, 1, 2], ta, tb)
    if ta > tb + T_SLACK * max(abs(ta), abs(tb)):
        return np.inf
    return ta



# The two helpers trace and trace_movers_from share are plain calls, not inlined: each inlined
# call site costs numba a pass of type inference over trace. They run at most once a candidate
# and once a ray, and take the ray as tuples, so their reference counting touches only the
# calling thread's scratch and arrays read once a hit.
@nb.njit(cache=True)
def _insert_candidate(cand_t, cand_m, n_cand, te, m):
    """Mover m, whose box the ray enters at te, into the n_cand candidates sorted by entry
    (insertion: a ray meets few movers). Returns the new count."""
    c = n_cand
    while c > 0 and cand_t[c - 1] > te:
        cand_t[c] = cand_t[c - 1]
        cand_m[c] = cand_m[c - 1]
        c -= 1
    cand_t[c] = te
    cand_m[c] = m
    return n_cand + 1


@nb.njit(cache=True)
def _mover_surface(s_tris, inst_inv, inst_sign, m, i, o, d, t):
    """(u, v, nx, ny, nz) of the world ray (o, d) hitting mover m's own triangle i at t: uv from
    the ray mapped into the mover's frame (affine maps keep barycentric coordinates), the normal
    mapped back to the world (inverse transpose, flipped with a mirroring pose)."""
    lo_o = map_point(inst_inv, m, o[0], o[1], o[2])
    lo_d = map_vector(inst_inv, m, d[0], d[1], d[2])
    nx, ny, nz = unit_normal(s_tris, i)
    nx, ny, nz = normal_to_world(inst_inv, m, inst_sign[m], nx, ny, nz)
    u, v = barycentric(s_tris, i, lo_o, lo_d, t)
    return u, v, nx, ny, nz


@nb.njit(cache=True, inline="always")
def _instance_candidates(o, d, l, basis, frame, offsets, counts, ids, stamps, generation, inst_depth,
                         inst_inv, inst_proto, p_box, t_lo, t_hi, r, seen, cand_t, cand_m):
    """The movers whose boxes the ray (o, d: tuples) meets in [t_lo, t_hi], sorted by where it
    enters them, into cand_t / cand_m; returns how many.

    A 2D DDA over the instance grid (the movers' boxes tiled at their poses, lists stamped
    like the dynamic ones) in the frame of ``frame`` (as in _walk). Each mover listed in a tile
    of the ray's path is looked at once (``seen[m] == r`` once it was): the ray mapped into
    its frame, clipped to its box there; before that, a mover whose depth range along the
    grid's direction (inst_depth[l, m]: its posed box's) misses the ray's depth window in the
    tile is passed over, and looked at again in the next tile that lists it. (The tile that
    holds a point of the ray in the mover's box lists it, and that point's depth lies in both
    ranges; the ray's window there is padded as the walk's is, the depths by pad_s.)"""
    u0, w0, inv_du, inv_dw, s_lo, s_hi, n, _, _, cx, cy, cz = frame
    x0, y0, s0 = project_point_in(basis, cx, cy, cz, u0, w0, inv_du, inv_dw, l, o)
    dx = (basis[l, 0, 0] * d[0] + basis[l, 0, 1] * d[1] + basis[l, 0, 2] * d[2]) * inv_du
    dy = (basis[l, 1, 0] * d[0] + basis[l, 1, 1] * d[1] + basis[l, 1, 2] * d[2]) * inv_dw
    dsd = basis[l, 2, 0] * d[0] + basis[l, 2, 1] * d[1] + basis[l, 2, 2] * d[2]
    eps = WALK_EPS
    pad_s = 1e-9 * (s_hi - s_lo) + 1e-300
    ta, tb = _slab(x0, dx, -eps, n + eps, t_lo, t_hi)
    ta, tb = _slab(y0, dy, -eps, n + eps, ta, tb)
    ta, tb = _slab(s0, dsd, s_lo - pad_s, s_hi + pad_s, ta, tb)
    n_cand = 0
    if not ta <= tb:
        return n_cand
    inv_dx, inv_dy, pad_t, i, j, step_i, step_j = _dda_start(x0, y0, dx, dy, ta, n)
    pad_s += 1e-15 * abs(s0)    # the ray's depth rounds with its origin's
    t_cur = ta
    t_x = np.inf
    t_y = np.inf
    for step in range(2 * n + 2):
        if step > 0:
            on, i, j, t_cur = _next_tile(t_x, t_y, i, j, step_i, step_j, n, tb, np.inf, pad_t)
            if not on:
                break
        t_x = _border_t(i + (dx > 0.0), x0, dx, inv_dx)
        t_y = _border_t(j + (dy > 0.0), y0, dy, inv_dy)
        tile = (l * n + j) * n + i
        if stamps[tile] != generation:
            continue
        # the ray's depth window in the tile (as _walk's t window, widened by pad_t)
        c0 = max(ta, t_cur - pad_t)
        c1 = min(tb, min(t_x, t_y) + pad_t)
        s_a = s0 + c0 * dsd
        s_b = s0 + c1 * dsd
        s_min = min(s_a, s_b) - pad_s
        s_max = max(s_a, s_b) + pad_s
        a = offsets[tile]
        for k in range(a, a + counts[tile]):
            m = ids[k]
            if seen[m] == r or inst_depth[l, m, 1] < s_min or inst_depth[l, m, 0] > s_max:
                continue
            seen[m] = r
            lo_o = map_point(inst_inv, m, o[0], o[1], o[2])
            lo_d = map_vector(inst_inv, m, d[0], d[1], d[2])
            te = _box_entry(lo_o, lo_d, inst_proto[m], p_box, t_lo, t_hi)
            if te != np.inf:
                n_cand = _insert_candidate(cand_t, cand_m, n_cand, te, m)
    return n_cand


@nb.njit(cache=True, inline="always")
def _visit_instances(o, d, k0, k1, basis, grid, cell_offsets, cell_items, vectors, inst_inv, inst_proto,
                     p_frame, p_n, p_tile_base, p_centre, s_tiles, s_words, s_ids, s_tris,
                     t_lo, best_t, best_i, best_u, best_v, best_inst, any_hit, cand_t, cand_m):
    """Candidates k0 .. k1 - 1 of the ray (o, d: tuples; candidates sorted by where it enters
    their boxes, in cand_t / cand_m), each searched through its own ordered
    field with the ray mapped into its frame; stops at the first whose box begins beyond the
    best hit.

    Inlined, with the ray as tuples and every array unpacked by the caller before its
    parallel loop: a call, a view of a shared array or a tuple unpacked here would update
    reference counts that every thread shares, once a ray. p_frame[p * L + l] holds prototype
    p's grid of direction l: u0, w0, 1/du, 1/dw, s_lo, s_hi. Returns (best_t, best_i, best_u,
    best_v, instance hit or -1, found)."""
    L = basis.shape[0]
    hit = False
    for k in range(k0, k1):
        if cand_t[k] > best_t or (any_hit and hit):
            break
        m = cand_m[k]
        lo_o = map_point(inst_inv, m, o[0], o[1], o[2])
        lo_d = map_vector(inst_inv, m, d[0], d[1], d[2])
        p = inst_proto[m]
        lw = nearest_direction(lo_d[0], lo_d[1], lo_d[2], grid, cell_offsets, cell_items, vectors)
        row = p * L + lw
        frame = (p_frame[row, 0], p_frame[row, 1], p_frame[row, 2], p_frame[row, 3], p_frame[row, 4],
                 p_frame[row, 5], p_n[p], 0, p_tile_base[p], p_centre[p, 0], p_centre[p, 1], p_centre[p, 2])
        prev_t, prev_i, prev_u, prev_v = best_t, best_i, best_u, best_v
        # an ordered walk reads no dynamic list: the static arrays stand in for them. It starts
        # from no triangle (best_i -1), so that a hit at the best t so far counts as found
        # whatever its index: a tie across grids and instances goes by the rule below, not by
        # the triangle indices the walk compares within one field
        best_t, best_i, best_u, best_v, found = _walk(
            lo_o, lo_d, ray_shear(lo_d[0], lo_d[1], lo_d[2]), lw, basis, frame, True,
            s_tiles, s_words, s_ids, s_tris, cand_m, s_ids, cand_m, s_ids, s_tris, 0,
            t_lo, best_t, -1, best_u, best_v, any_hit)
        if not found:
            best_i = prev_i
        else:
            hit = True
            if best_t == prev_t and prev_i >= 0 and (best_inst < 0 or best_inst < m):
                # a tie with what an earlier grid or a lower instance found: theirs stands, as
                # in brute force (world triangles first, then instances in order), whatever
                # order the instance lists met them in
                best_t, best_i, best_u, best_v = prev_t, prev_i, prev_u, prev_v
            else:
                best_inst = m
    return best_t, best_i, best_u, best_v, best_inst, hit


@nb.njit(cache=True, inline="always")
def _candidates_from_point(d, t_lo, best_t, cell, c_start, c_count, c_ids, pen_frames, inst_inv, inst_proto, p_box,
                           cand_t, cand_m, stop_without_pencil):
    """The movers of origin-map cell ``cell`` whose boxes the ray (direction d, a tuple, from the
    map's origin) enters in [t_lo, best_t], into cand_t / cand_m sorted by entry: their count,
    or -1 at the first such mover with no pencil around the origin when stop_without_pencil."""
    n_cand = 0
    for k in range(c_start[cell], c_start[cell] + c_count[cell]):
        m = c_ids[k]
        # the origin in the mover's frame: the pencils hold it for every mover
        lo_o = (pen_frames[m, PEN_LO], pen_frames[m, PEN_LO + 1], pen_frames[m, PEN_LO + 2])
        lo_d = map_vector(inst_inv, m, d[0], d[1], d[2])
        te = _box_entry(lo_o, lo_d, inst_proto[m], p_box, t_lo, best_t)
        if te != np.inf:
            if stop_without_pencil and pen_frames[m, PEN_G] == 0.0:
                return -1
            n_cand = _insert_candidate(cand_t, cand_m, n_cand, te, m)
    return n_cand


@nb.njit(cache=True, inline="always")
def _mover_pencil_hit(d, m, pen_frames, pen_start, pen_tri, pen_depth, inst_inv, s_tris, t_lo, best_t, best_i,
                      best_u, best_v, best_inst, any_hit):
    """Mover m searched through its cell of the movers' pencils (mover_pencils.pencil_search)
    with the ray mapped as the walk maps it (the pencil's origin is map_point's, to the bit):
    the best hit so far updated (a tie with a lower instance: theirs stands, as in
    _visit_instances), and whether m was hit."""
    lo_o = (pen_frames[m, PEN_LO], pen_frames[m, PEN_LO + 1], pen_frames[m, PEN_LO + 2])
    lo_d = map_vector(inst_inv, m, d[0], d[1], d[2])
    t, i, u, v = pencil_search(pen_frames, pen_start, pen_tri, pen_depth, m, lo_o, lo_d, s_tris, t_lo, best_t,
                               any_hit)
    if i >= 0 and not (t == best_t and best_i >= 0 and best_inst < m):
        return t, i, u, v, m, True
    return best_t, best_i, best_u, best_v, best_inst, i >= 0


@nb.njit(cache=True, inline="always")
def _write_answer(out_t, out_tri, out_inst, out_uv, out_normal, r, hit, t, i, inst, u, v, nx, ny, nz):
    """Row r of a trace's hit answers: the hit, or a miss (inf, -1, -1, zeros)."""
    if hit:
        out_t[r] = t
        out_tri[r] = i
        out_inst[r] = inst
        out_uv[r, 0] = u
        out_uv[r, 1] = v
        out_normal[r, 0] = nx
        out_normal[r, 1] = ny
        out_normal[r, 2] = nz
    else:
        out_t[r] = np.inf
        out_tri[r] = -1
        out_inst[r] = -1
        out_uv[r, 0] = 0.0
        out_uv[r, 1] = 0.0
        out_normal[r, 0] = 0.0
        out_normal[r, 1] = 0.0
        out_normal[r, 2] = 0.0


@nb.njit(parallel=True, cache=True)
def trace(origins, dirs, t_min, t_max, any_hit, ray_dir, basis, centre, lookup, static, walk, dynamic, instances,
          with_static, out, n_threads):
    """Closest hit (any_hit=False) or occlusion (any_hit=True) for every ray; ray_dir[r] is ray
    r's stored direction (nearest_many), or ray_dir is empty and each ray's is looked up where
    it is needed (a pass over the movers alone, which most rays skip at their grid's box).

    Per ray: the nearest of the movers held as instances whose boxes it meets, the static grid,
    the dynamic grid (triangles re-tiled at every update), then the other movers
    (_visit_instances; their own fields are stored after the static one in s_tiles, s_ids,
    s_words, s_tris). out_inst[r] is the instance hit (-1: a triangle of the
    static or dynamic grid); out_tri[r] indexes the stored triangles (static and the movers'
    own, then the dynamic ones). ``static``: a StaticGrid, ``dynamic``: a DynamicGrid,
    ``instances``: instances.InstanceGrid.trace_arrays, ``out``: Answers. The static
    triangles are walked through ``walk`` (StaticWalk): an extra direction's rays through its
    own finer grid, the same triangles ordered the same way in smaller tiles; with_static=False
    leaves the static grid out (a pass over the movers alone, the static triangles' hierarchy
    answering the rest). n_threads: the threads the loop runs on (numba.get_num_threads()),
    dealt its blocks by block_order."""
    s_box, _, _, _, s_tiles, s_ids, s_words, s_tris = static
    w_origin, w_inv, w_depth, w_n, w_base = walk
    d_box, d_n, d_origin, d_inv, d_depth, d_offsets, d_counts, d_ids, d_stamps, generation, d_tris = dynamic
    out_t, out_tri, out_inst, out_uv, out_normal, out_occluded = out
    (i_box, i_n, i_origin, i_inv, i_depth, i_offsets, i_counts, i_ids, i_stamps, inst_depth,
     inst_inv, inst_sign, inst_proto, p_frame, p_n, p_tile_base, p_centre, p_box) = instances
    grid, cell_offsets, cell_items, vectors = lookup
    n_inst = inst_sign.shape[0]
    n_static = s_tris.shape[0]
    n_dir = ray_dir.shape[0]
    cx, cy, cz = centre[0], centre[1], centre[2]
    n_rays = origins.shape[0]
    n_blocks = (n_rays + RAY_BLOCK - 1) // RAY_BLOCK
    order = block_order(n_blocks, n_threads)
    for slot in nb.prange(n_blocks):
        blk = order[slot]
        # scratch of the movers' part, a block's rays in turn: which movers ray r has looked at
        # (seen[m] == r) and its candidates
        seen = np.full(max(n_inst, 1), -1, np.int64)
        cand_t = np.empty(max(n_inst, 1))
        cand_m = np.empty(max(n_inst, 1), np.int64)
        for r in range(blk * RAY_BLOCK, min(n_rays, (blk + 1) * RAY_BLOCK)):
            o = origins[r]
            d = dirs[r]
            # (no stored directions given: each ray's looked up where it is needed)
            l = ray_dir[r] if n_dir > 0 else -1
            shear = ray_shear(d[0], d[1], d[2])
            inv_d = (1.0 / d[0] if d[0] != 0.0 else 0.0, 1.0 / d[1] if d[1] != 0.0 else 0.0,
                     1.0 / d[2] if d[2] != 0.0 else 0.0)
            t_lo = t_min[r]
            best_t = t_max[r]
            best_i = -1
            best_u = 0.0
            best_v = 0.0
            best_inst = -1
            hit = False
            # the movers whose boxes the ray meets, sorted by where they enter them
            n_cand = 0
            ot = (o[0], o[1], o[2])
            dt = (d[0], d[1], d[2])
            if n_inst > 0 and _box_window(o, d, inv_d, i_box, t_lo, best_t):
                if l < 0:
                    l = nearest_direction(d[0], d[1], d[2], grid, cell_offsets, cell_items, vectors)
                i_frame = (i_origin[l, 0], i_origin[l, 1], i_inv[l, 0], i_inv[l, 1], i_depth[l, 0], i_depth[l, 1],
                           i_n, 0, 0, cx, cy, cz)
                n_cand = _instance_candidates(ot, dt, l, basis, i_frame, i_offsets, i_counts, i_ids, i_stamps,
                                              generation, inst_depth, inst_inv, inst_proto, p_box, t_lo, best_t, r, seen,
                                              cand_t, cand_m)
            # Two phases: the nearest mover, then the static grid and the dynamic one; then the
            # other movers. A mover in front of the scene cuts the static walk short (seen from
            # inside a room full of movers, most rays that meet one hit it), and one behind a
            # wall costs one search at most. The movers' visit has one call site, and so does the
            # scene's walk: each inlined copy of the walk costs numba a full pass of type
            # inference over trace.
            for phase in range(2):
                k0 = 0 if phase == 0 else 1
                k1 = min(n_cand, 1) if phase == 0 else n_cand
                if k1 > k0 and not (any_hit and hit):
                    best_t, best_i, best_u, best_v, best_inst, found = _visit_instances(
                        ot, dt, k0, k1, basis, grid, cell_offsets, cell_items, vectors, inst_inv, inst_proto,
                        p_frame, p_n, p_tile_base, p_centre, s_tiles, s_words, s_ids, s_tris,
                        t_lo, best_t, best_i, best_u, best_v, best_inst, any_hit, cand_t, cand_m)
                    hit = hit or found
                if phase == 1:
                    break
                for g in range(2):
                    if any_hit and hit:
                        break
                    if g == 0:
                        if not with_static or n_static == 0 or not _box_window(o, d, inv_d, s_box, t_lo, best_t):
                            continue
                        if l < 0:
                            l = nearest_direction(d[0], d[1], d[2], grid, cell_offsets, cell_items, vectors)
                        frame = (w_origin[l, 0], w_origin[l, 1], w_inv[l, 0], w_inv[l, 1], w_depth[l, 0],
                                 w_depth[l, 1], w_n[l], 0, w_base[l], cx, cy, cz)
                    else:
                        if d_tris.shape[0] == 0 or not _box_window(o, d, inv_d, d_box, t_lo, best_t):
                            break
                        frame = (d_origin[l, 0], d_origin[l, 1], d_inv[l, 0], d_inv[l, 1], d_depth[l, 0], d_depth[l, 1],
                                 d_n, n_static, 0, cx, cy, cz)
                    best_t, best_i, best_u, best_v, found = _walk(
                        o, d, shear, l, basis, frame, g == 0,
                        s_tiles, s_words, s_ids, s_tris, d_offsets, d_counts, d_stamps, d_ids, d_tris, generation,
                        t_lo, best_t, best_i, best_u, best_v, any_hit)
                    if found:
                        hit = True
                        best_inst = -1
            if any_hit:
                out_occluded[r] = hit
                continue
            nx = ny = nz = 0.0
            if hit:
                if best_inst >= 0:
                    best_u, best_v, nx, ny, nz = _mover_surface(s_tris, inst_inv, inst_sign, best_inst, best_i,
                                                                ot, dt, best_t)
                else:
                    best_u, best_v, nx, ny, nz = world_surface(s_tris, d_tris, n_static, best_i, o, d, best_t)
            _write_answer(out_t, out_tri, out_inst, out_uv, out_normal, r, hit, best_t, best_i, best_inst, best_u,
                          best_v, nx, ny, nz)


@nb.njit(parallel=True, cache=True)
def hit_ids(tri, inst, store_mesh, store_prim, d_mesh, d_prim, inst_mesh, out_mesh, out_prim):
    """Scene mesh id and face index of each hit (-1, -1 where tri < 0). ``tri`` indexes the
    stored triangles (static and the movers' own geometries: store_*), then the dynamic ones
    (d_*); a mover's hit names its instance's mesh and the face of its geometry. out_mesh and
    out_prim may be inst and tri themselves: each ray's are read before its own are written."""
    n_store = store_mesh.shape[0]
    for r in nb.prange(tri.shape[0]):
        k = tri[r]
        if k < 0:
            out_mesh[r] = -1
            out_prim[r] = -1
        elif k >= n_store:
            out_mesh[r] = d_mesh[k - n_store]
            out_prim[r] = d_prim[k - n_store]
        else:
            out_mesh[r] = inst_mesh[inst[r]] if inst[r] >= 0 else store_mesh[k]
            out_prim[r] = store_prim[k]


@nb.njit(parallel=True, cache=True)
def trace_movers_from(origin, dirs, t_min, t_max, any_hit, basis, lookup, cells, near, pencils, instances, static,
                      out, windows, n_threads):
    """The movers' part of trace for rays that all leave ``origin``, their movers read from the
    origin map's ``cells`` (origin_map.py: resolution, cell starts, counts, mover ids) instead of
    the instance grid's walk: the nearest hit on a mover (or occlusion by one) of every ray,
    answers as trace writes them. The field then traces the scene's grids over ``windows``'
    ends: each ray's t_max cut at its mover hit, -inf where nothing is left to search (occluded
    already, or the mover hit nearer than ``near``, origin_map.static_near's bound of the
    scene's grids in the ray's cell; an empty ``near``: no bound), and keeps the mover's hit
    where they find nothing (a world triangle at the same t wins, as in trace).

    A mover with a pencil around the origin (``pencils``: mover_pencils.MoverPencils.arrays) is
    searched through its cell of the pencil, the others by the walk of their own field.
    n_threads: as trace takes it."""
    _, _, _, _, s_tiles, s_ids, s_words, s_tris = static
    out_t, out_tri, out_inst, out_uv, out_normal, out_occluded = out
    (_, _, _, _, _, _, _, _, _, _, inst_inv, inst_sign, inst_proto, p_frame, p_n, p_tile_base, p_centre,
     p_box) = instances
    grid, cell_offsets, cell_items, vectors = lookup
    res, c_start, c_count, c_ids = cells
    pen_frames, pen_start, pen_tri, pen_depth = pencils
    n_inst = inst_sign.shape[0]
    n_rays = dirs.shape[0]
    n_near = near.shape[0]
    o = (origin[0], origin[1], origin[2])
    n_blocks = (n_rays + RAY_BLOCK - 1) // RAY_BLOCK
    order = block_order(n_blocks, n_threads)
    for slot in nb.prange(n_blocks):
        blk = order[slot]
        cand_t = np.empty(max(n_inst, 1))
        cand_m = np.empty(max(n_inst, 1), np.int64)
        for r in range(blk * RAY_BLOCK, min(n_rays, (blk + 1) * RAY_BLOCK)):
            d = (dirs[r, 0], dirs[r, 1], dirs[r, 2])
            t_lo = t_min[r]
            best_t = t_max[r]
            cell = ray_cell(d[0], d[1], d[2], res)
            n_cand = _candidates_from_point(d, t_lo, best_t, cell, c_start, c_count, c_ids, pen_frames, inst_inv,
                                            inst_proto, p_box, cand_t, cand_m, False)
            best_i = -1
            best_u = 0.0
            best_v = 0.0
            best_inst = -1
            hit = False
            for c in range(n_cand):
                if cand_t[c] > best_t or (any_hit and hit):
                    break
                m = cand_m[c]
                if pen_frames[m, PEN_G] > 0.0:
                    best_t, best_i, best_u, best_v, best_inst, found = _mover_pencil_hit(
                        d, m, pen_frames, pen_start, pen_tri, pen_depth, inst_inv, s_tris, t_lo, best_t, best_i,
                        best_u, best_v, best_inst, any_hit)
                    hit = hit or found
                else:
                    best_t, best_i, best_u, best_v, best_inst, found = _visit_instances(
                        o, d, c, c + 1, basis, grid, cell_offsets, cell_items, vectors, inst_inv, inst_proto,
                        p_frame, p_n, p_tile_base, p_centre, s_tiles, s_words, s_ids, s_tris,
                        t_lo, best_t, best_i, best_u, best_v, best_inst, any_hit, cand_t, cand_m)
                    hit = hit or found
            if any_hit:
                out_occluded[r] = hit
                windows[r] = -np.inf if hit else t_max[r]
                continue
            out_inst[r] = best_inst
            windows[r] = best_t
            if hit:
                if n_near > 0 and best_t * np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) < near[cell]:
                    windows[r] = -np.inf
                best_u, best_v, nx, ny, nz = _mover_surface(s_tris, inst_inv, inst_sign, best_inst, best_i,
                                                            o, d, best_t)
                _write_answer(out_t, out_tri, out_inst, out_uv, out_normal, r, True, best_t, best_i, best_inst,
                              best_u, best_v, nx, ny, nz)
            else:
                out_t[r] = np.inf
                out_tri[r] = -1


@nb.njit(cache=True, inline="always")
def copy_answer(t, tri, inst, uv, normal, k, out_t, out_tri, out_inst, out_uv, out_normal, r):
    """Row r of the hit answers out_* = row k of t, tri, inst, uv, normal."""
    out_t[r] = t[k]
    out_tri[r] = tri[k]
    out_inst[r] = inst[k]
    out_uv[r, 0] = uv[k, 0]
    out_uv[r, 1] = uv[k, 1]
    for c in range(3):
        out_normal[r, c] = normal[k, c]


@nb.njit(parallel=True, cache=True)
def keep_mover_hits(m_t, m_tri, m_inst, m_uv, m_normal, out_t, out_tri, out_inst, out_uv, out_normal):
    """Where the scene's grids found nothing (out_tri < 0), the mover's hit (if any) stands."""
    for r in nb.prange(out_t.shape[0]):
        if out_tri[r] < 0 and m_tri[r] >= 0:
            copy_answer(m_t, m_tri, m_inst, m_uv, m_normal, r, out_t, out_tri, out_inst, out_uv, out_normal, r)


@nb.njit(parallel=True, cache=True)
def window_ends(any_hit, m_t, m_occluded, t_max, out):
    """The ends of the windows a scene's grids are searched over once a batch's movers were
    traced apart (m_t, m_occluded: their answers, as trace writes them): each ray's t_max cut at
    its mover hit (a world triangle at the same t still wins, as in trace), -inf where a mover
    occludes it (nothing left to search)."""
    for r in nb.prange(out.shape[0]):
        if any_hit:
            out[r] = -np.inf if m_occluded[r] else t_max[r]
        else:
            out[r] = min(t_max[r], m_t[r])


@nb.njit(parallel=True, cache=True)
def trace_pencil(c, dirs, t_min, t_max, any_hit, lists, dynamic, cells, pencils, instances, s_tris, out, inside,
                 to_points):
    """Closest hit (or occlusion) of every ray from c through a pencil field (pencil.py): the
    movers its origin-map cell lists (``cells``, as trace_movers_from reads them), each through
    its cell of the movers' pencils (``pencils``), then the pencil's static lists and its
    dynamic ones stamped GV over the window they left (``lists``, ``dynamic``: pencil_cells'
    bundles); answers as trace writes them (``out``: Answers). inside[r] = False leaves ray r to
    the field's walk: outside a camera pencil's window, or meeting the box of a mover that has
    no pencil around c (c inside or beside its box). to_points: ``dirs`` holds points, and ray r
    runs from c towards dirs[r], its direction dirs[r] - c (the subtraction a caller would make,
    made here: a fresh array of directions costs more than the search). Its blocks go to the
    threads in contiguous shares, not by block_order: a pencil's rays cost about the same each
    wherever they look, and the deal measured slower here (bench/README.md, "The threads'
    shares")."""
    faces, win, nx, ny, cube, s_start, s_tri, s_depth, s_q = lists
    d_start, d_count, d_stamp, generation, d_tri, d_depth, d_q, d_tris, n_store = dynamic
    res, c_start, c_count, c_ids = cells
    pen_frames, pen_start, pen_tri, pen_depth = pencils
    (_, _, _, _, _, _, _, _, _, _, inst_inv, inst_sign, inst_proto, _, _, _, _, p_box) = instances
    out_t, out_tri, out_inst, out_uv, out_normal, out_occluded = out
    n_inst = inst_sign.shape[0]
    o = (c[0], c[1], c[2])
    n = dirs.shape[0]
    for blk in nb.prange((n + RAY_BLOCK - 1) // RAY_BLOCK):
        cand_t = np.empty(max(n_inst, 1))
        cand_m = np.empty(max(n_inst, 1), np.int64)
        for r in range(blk * RAY_BLOCK, min(n, (blk + 1) * RAY_BLOCK)):
            if to_points:
                d = (dirs[r, 0] - c[0], dirs[r, 1] - c[1], dirs[r, 2] - c[2])
            else:
                d = (dirs[r, 0], dirs[r, 1], dirs[r, 2])
            cell, rate = pencil_cell(d[0], d[1], d[2], faces, win, nx, ny, cube)
            inside[r] = cell >= 0
            if cell < 0:
                continue
            t_lo = t_min[r]
            best_t = t_max[r]
            best_i = -1
            best_u = 0.0
            best_v = 0.0
            best_inst = -1
            hit = False
            if n_inst > 0:
                n_cand = _candidates_from_point(d, t_lo, best_t, ray_cell(d[0], d[1], d[2], res), c_start, c_count,
                                                c_ids, pen_frames, inst_inv, inst_proto, p_box, cand_t, cand_m, True)
                if n_cand < 0:
                    inside[r] = False       # a mover only its own field's walk can search
                    continue
                for k in range(n_cand):
                    if cand_t[k] > best_t or (any_hit and hit):
                        break
                    best_t, best_i, best_u, best_v, best_inst, found = _mover_pencil_hit(
                        d, cand_m[k], pen_frames, pen_start, pen_tri, pen_depth, inst_inv, s_tris, t_lo, best_t,
                        best_i, best_u, best_v, best_inst, any_hit)
                    hit = hit or found
            if not (any_hit and hit):
                # a world triangle at the mover's t wins (the search takes t <= best_t), as in trace
                t, i, u, v = search_pencil(d, cell, rate, t_lo, best_t, any_hit, s_start, s_tri, s_depth, s_q,
                                           d_start, d_count, d_stamp, generation, d_tri, d_depth, d_q, n_store)
                if i >= 0:
                    best_t, best_i, best_u, best_v, best_inst, hit = t, i, u, v, -1, True
            if any_hit:
                out_occluded[r] = hit
                continue
            nx_ = ny_ = nz_ = 0.0
            if hit:
                if best_inst >= 0:
                    best_u, best_v, nx_, ny_, nz_ = _mover_surface(s_tris, inst_inv, inst_sign, best_inst, best_i, o, d,
                                                                   best_t)
                else:
                    best_u, best_v, nx_, ny_, nz_ = world_surface(s_tris, d_tris, n_store, best_i, o, d, best_t)
            _write_answer(out_t, out_tri, out_inst, out_uv, out_normal, r, hit, best_t, best_i, best_inst, best_u,
                          best_v, nx_, ny_, nz_)
