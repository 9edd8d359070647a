"""The order an incoherent batch of rays is traced in: by stored direction, then by the cell of
its origin in that direction's grid (numba).

Each direction's lists are a region of memory of their own, and each tile's a part of it: rays
that hop between directions, or across a direction's grid, miss the caches on every ray (AO
rays do, and so do shadow rays from points scattered over the surfaces, whose origins fall in a
new tile nearly every ray; camera rays change direction at a few rays in a hundred, and rays
from the hits of an image, in its order, step from tile to tile). The field sorts such a batch
by counting, gathers it block by block into reused buffers (the columns every ray shares, such as
a sun's direction, filled once instead), traces it and puts the answers back.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .directions import nearest_many
from .frames import project_point_in
from .traversal import copy_answer

# a batch in which more than this fraction of consecutive rays change stored direction (AO rays:
# nearly all; camera and shadow rays: a few in a hundred), or whose origins jump between cells
# as often (rays from points scattered over the surfaces), is traced sorted; coherent batches
# gain too little from the order to pay for the gather (bench/README.md has the times)
INCOHERENT_FRACTION = 0.25
ORDER_CELL = 2      # tiles a side of an origin cell
ORDER_CELLS_MAX = 56      # cells a side at most (see key_cells)
FINE_CELLS_MAX = 256      # the same on an extra direction's own finer grid
SCATTER_SAMPLES = 1024    # pairs of consecutive rays scattered() looks at


@nb.njit(cache=True)
def incoherent(ray_dir):
    """Do more than INCOHERENT_FRACTION of consecutive rays change stored direction?"""
    changes = 0
    for r in range(1, ray_dir.shape[0]):
        changes += ray_dir[r] != ray_dir[r - 1]
    return changes > INCOHERENT_FRACTION * ray_dir.shape[0]


def sampled_pairs(n: int) -> np.ndarray:
    """Rows (r - 1, r) of up to SCATTER_SAMPLES pairs of consecutive rays spread over a batch of
    n, flattened (the pairs scattered() samples too)."""
    pairs = min(SCATTER_SAMPLES, n - 1)
    if pairs <= 0:
        return np.zeros(0, np.int64)
    r = 1 + (np.arange(pairs, dtype=np.int64) * (n - 1)) // pairs
    return np.stack([r - 1, r], axis=1).ravel()


def incoherent_sampled(d, lookup) -> bool:
    """incoherent() of a batch judged from the stored directions of sampled_pairs' rays alone
    (directions.nearest_many over ``lookup``): the hierarchy's batches need no ray's stored
    direction, and looking every one up costs more than the choice is worth."""
    rows = sampled_pairs(len(d))
    if len(rows) == 0:
        return False
    found = np.empty(len(rows), np.int64)
    nearest_many(np.ascontiguousarray(d[rows]), *lookup, found)
    return bool(np.count_nonzero(found[0::2] != found[1::2]) > INCOHERENT_FRACTION * (len(rows) // 2))


@nb.njit(cache=True, inline="always")
def _cell_of(x, m, cell):
    """Cell 0..m-1 of grid coordinate x (cell 1 starts at 0) in cells of ``cell`` tiles, clamped
    as a float first: a huge coordinate, or a NaN one (inf - inf from an origin near 1e308),
    must not reach int()."""
    f = x / cell + 1.0
    if not f > 0.0:
        return 0
    if not f < m - 1.0:
        return m - 1
    return int(f)


def key_cells(n, fine) -> tuple:
    """The cells origin_cells keys rays by, for grids of n[l] tiles a side (one a direction;
    (L,) int64; fine[l]: direction l's is an extra direction's own): (tiles a side of a cell,
    cells a side (the grid's, rounded up, and one border each side), the direction's first key),
    each (L,) int64, and the number of keys.

    ORDER_CELL tiles a side, or more on a grid of over ORDER_CELLS_MAX cells a side (of
    FINE_CELLS_MAX for an extra direction's own finer grid: few, and walked by rays that stay
    in one tile), so that the keys (and the count the sort clears and sums) stay bounded."""
    n = np.asarray(n, np.int64)
    most = np.where(np.asarray(fine, bool), FINE_CELLS_MAX, ORDER_CELLS_MAX)
    cell = np.maximum(ORDER_CELL, n // most)
    m = n // cell + 3
    size = m * m
    base = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
    return (cell, m, base), int(size.sum())


@nb.njit(cache=True, inline="always")
def _ray_key(p, l, basis, centre, walk, cells):
    """origin_cells' key of a ray from p whose stored direction is l."""
    w_origin, w_inv, _, _, _ = walk
    cell, m, base = cells
    x, y, _ = project_point_in(basis, centre[0], centre[1], centre[2], w_origin[l, 0], w_origin[l, 1],
                               w_inv[l, 0], w_inv[l, 1], l, p)
    return base[l] + _cell_of(y, m[l], cell[l]) * m[l] + _cell_of(x, m[l], cell[l])


@nb.njit(parallel=True, cache=True)
def origin_cells(origins, ray_dir, basis, centre, walk, cells, out_key):
    """Sort key of every ray: its stored direction, then the cell (``cells``: key_cells') of the
    grid its direction's rays walk (``walk``: traversal.StaticWalk) that its origin projects
    into, row by row (origins off the grid fall into a border cell)."""
    for r in nb.prange(origins.shape[0]):
        out_key[r] = _ray_key(origins[r], ray_dir[r], basis, centre, walk, cells)


# bits an axis of origin_morton_keys: 2^18 cells over the batch's origins, few enough for one
# counting pass, and cells small enough that a cell's rays share the hierarchy's lower nodes
MORTON_BITS = 6
MORTON_KEYS = 1 << (3 * MORTON_BITS)


@nb.njit(parallel=True, cache=True)
def origin_morton_keys(origins, out_key):
    """Sort key of every ray for a trace through a hierarchy of boxes (bvh.py): the Morton code
    of the cell (MORTON_BITS an axis, over the box of the batch's origins) its origin lies in,
    so that rays whose origins lie near one another are traced together."""
    side = (1 << MORTON_BITS) - 1
    n = origins.shape[0]
    lo = np.empty(3)
    scale = np.empty(3)
    for k in range(3):
        a = origins[:, k].min() if n else 0.0
        b = origins[:, k].max() if n else 0.0
        lo[k] = a
        # (a huge extent, b - a = inf, scales by 0: every ray in one cell, an order like any)
        scale[k] = side / (b - a) if 0.0 < b - a < np.inf else 0.0
    for r in nb.prange(n):
        key = 0
        for k in range(3):
            f = (origins[r, k] - lo[k]) * scale[k]
            q = min(side, int(f)) if f > 0.0 else 0
            for bit in range(MORTON_BITS):
                key |= ((q >> bit) & 1) << (3 * bit + k)
        out_key[r] = key


@nb.njit(cache=True)
def scattered(origins, ray_dir, basis, centre, walk, cells):
    """Do the origins of a batch jump between cells: does more than INCOHERENT_FRACTION of
    SCATTER_SAMPLES pairs of consecutive rays, spread over the batch, have keys (origin_cells')
    that cannot be the same or neighbouring cells of a grid? (Rays from one point, or from the
    hits of an image in its order, step to neighbouring cells; rays from points sampled over
    the surfaces land anywhere.)"""
    reach = cells[1].max() + 1       # row-major cells: a neighbour's key differs by at most this
    n_rays = origins.shape[0]
    pairs = min(SCATTER_SAMPLES, n_rays - 1)
    jumps = 0
    for k in range(pairs):
        r = 1 + (k * (n_rays - 1)) // pairs
        a = _ray_key(origins[r - 1], ray_dir[r - 1], basis, centre, walk, cells)
        b = _ray_key(origins[r], ray_dir[r], basis, centre, walk, cells)
        jumps += abs(b - a) > reach
    return pairs > 0 and jumps > INCOHERENT_FRACTION * pairs


def origins_scattered(origins) -> bool:
    """scattered() without stored directions, for a trace through a hierarchy of boxes: does
    more than INCOHERENT_FRACTION of sampled_pairs' pairs of consecutive rays have origins
    farther apart along some axis than a cell of origin_morton_keys' grid over the sampled
    origins' box? (An extent of 0 or inf: no jump along that axis; a NaN origin is refused
    before.)"""
    rows = sampled_pairs(len(origins))
    if len(rows) == 0:
        return False
    p = origins[rows]
    # (origins near +-1e308: an extent or a gap that overflows compares as no jump)
    with np.errstate(over="ignore", invalid="ignore"):
        cell = (p.max(axis=0) - p.min(axis=0)) / (1 << MORTON_BITS)
        jumps = np.count_nonzero((np.abs(p[1::2] - p[0::2]) > cell).any(axis=1))
    return bool(jumps > INCOHERENT_FRACTION * (len(rows) // 2))


# rays a thread of counting_order takes at least (fewer are counted by one thread)
COUNT_MIN_RAYS = 1 << 14


def count_scratch(n_keys: int, n_threads: int, kept=None) -> np.ndarray:
    """The counts counting_order needs for keys below n_keys sorted by up to n_threads threads:
    ``kept`` itself when it holds enough (a caller keeps them from call to call: fresh pages
    cost more to fault in than the count)."""
    need = max(1, n_threads) * (n_keys + 1)
    return kept if kept is not None and len(kept) >= need else np.empty(need, np.int64)


@nb.njit(parallel=True, cache=True)
def counting_order(keys, order, counts, n_threads):
    """order = the rays sorted by key (stable), by counting: the keys' own span [lo, hi]
    counted (a batch along one direction holds that direction's keys alone), the rays in one
    contiguous share a thread (of up to n_threads), so that at every key a thread's rays
    follow those of the threads before it, as a serial count would place them. ``counts``:
    count_scratch's, for keys of the range it was made for."""
    n = keys.shape[0]
    if n == 0:
        return
    n_parts = max(1, min(n_threads, n // COUNT_MIN_RAYS))
    share = (n + n_parts - 1) // n_parts
    part_lo = np.empty(n_parts, np.int64)
    part_hi = np.empty(n_parts, np.int64)
    for p in nb.prange(n_parts):
        lo = hi = keys[p * share]
        for r in range(p * share, min(n, (p + 1) * share)):
            lo = min(lo, keys[r])
            hi = max(hi, keys[r])
        part_lo[p], part_hi[p] = lo, hi
    lo = part_lo.min()
    span = part_hi.max() - lo + 1
    start = counts[:n_parts * span].reshape((n_parts, span))
    for p in nb.prange(n_parts):
        start[p, :] = 0
        for r in range(p * share, min(n, (p + 1) * share)):
            start[p, keys[r] - lo] += 1
    # each part's first slot at every key: the keys in ranges (one a part), a range's total
    # summed first, then each range's running sum from the totals before it
    width = (span + n_parts - 1) // n_parts
    before = np.zeros(n_parts + 1, np.int64)
    for q in nb.prange(n_parts):
        total = 0
        for k in range(q * width, min(span, (q + 1) * width)):
            for p in range(n_parts):
                total += start[p, k]
        before[q + 1] = total
    for q in range(n_parts):
        before[q + 1] += before[q]
    for q in nb.prange(n_parts):
        total = before[q]
        for k in range(q * width, min(span, (q + 1) * width)):
            for p in range(n_parts):
                c = start[p, k]
                start[p, k] = total
                total += c
    for p in nb.prange(n_parts):
        for r in range(p * share, min(n, (p + 1) * share)):
            k = keys[r] - lo
            order[start[p, k]] = r
            start[p, k] += 1


def fill_shared(shared, d, lo, hi, ray_dir, d_out, lo_out, hi_out, ray_dir_out) -> None:
    """The gather's buffers of the columns ``shared`` says every ray has in common, filled with
    that row (the gather leaves them alone)."""
    same_d, same_lo, same_hi = shared     # all False for no rays (RayBatch.chunk_with_shared)
    if same_d:
        # column by column: numpy broadcasts a 3-value row over the rows several times slower
        for c in range(d_out.shape[1]):
            d_out[:, c] = d[0, c]
        if len(ray_dir):
            ray_dir_out[:] = ray_dir[0]
    if same_lo:
        lo_out[:] = lo[0]
    if same_hi:
        hi_out[:] = hi[0]


@nb.njit(parallel=True, cache=True)
def gather_rays(order, o, d, lo, hi, ray_dir, o_out, d_out, lo_out, hi_out, ray_dir_out, shared):
    """Row k of each output = row order[k] of its input: the rays laid out in the order they
    are traced (reading them through ``order`` inside the trace, one cache miss per array per
    ray, cost as much as the order saved). The columns ``shared`` (RayBatch.chunk_with_shared) names are
    skipped, their buffers filled beforehand (fill_shared): each array read through the order
    costs a cache miss a ray, which a column every ray shares need not. An empty ``ray_dir``:
    the trace needs no stored directions (the static triangles' hierarchy), none gathered."""
    same_d, same_lo, same_hi = shared
    with_dir = ray_dir.shape[0] > 0
    for k in nb.prange(order.shape[0]):
        r = order[k]
        for c in range(3):
            o_out[k, c] = o[r, c]
        if not same_d:
            for c in range(3):
                d_out[k, c] = d[r, c]
            if with_dir:
                ray_dir_out[k] = ray_dir[r]
        if not same_lo:
            lo_out[k] = lo[r]
        if not same_hi:
            hi_out[k] = hi[r]


@nb.njit(parallel=True, cache=True)
def scatter_answers(order, a, any_hit, block, out):
    """Row a + order[k] of each answer in ``out`` = row k of its twin in ``block`` (both as
    field._answers holds them: t, tri, inst, uv, normal, occluded): the answers of a block traced
    in sorted order put back in the rays' order, the occlusion flags alone when any_hit (in
    parallel: numpy's fancy-index assignment of the (k, 2) and (k, 3) rows runs on one thread,
    element by element)."""
    t, tri, inst, uv, normal, occluded = block
    out_t, out_tri, out_inst, out_uv, out_normal, out_occluded = out
    for k in nb.prange(order.shape[0]):
        r = a + order[k]
        if any_hit:
            out_occluded[r] = occluded[k]
            continue
        copy_answer(t, tri, inst, uv, normal, k, out_t, out_tri, out_inst, out_uv, out_normal, r)
