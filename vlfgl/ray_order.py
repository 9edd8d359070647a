"""The order an incoherent batch of rays is traced in: by stored direction, then by the cell of
its origin in that direction's grid (numba).

Each direction's lists are a region of memory of their own: rays that hop between directions,
or across a direction's grid, miss the caches on every ray (AO rays do; camera and shadow rays
change direction at a few rays in a hundred). The field sorts such a batch by counting, gathers
it block by block into reused buffers, traces it and puts the answers back.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .frames import project_point_in

# a batch in which more than this fraction of consecutive rays change stored direction (AO rays:
# nearly all; camera and shadow rays: a few in a hundred) is traced sorted; coherent batches
# gain too little from the order to pay for the gather (bench/README.md has the times)
INCOHERENT_FRACTION = 0.25
ORDER_CELL = 2      # tiles a side of an origin cell


@nb.njit(cache=True)
def incoherent(ray_dir):
    """Do more than INCOHERENT_FRACTION of consecutive rays change stored direction?"""
    changes = 0
    for r in range(1, ray_dir.shape[0]):
        changes += ray_dir[r] != ray_dir[r - 1]
    return changes > INCOHERENT_FRACTION * ray_dir.shape[0]


@nb.njit(cache=True, inline="always")
def _cell_of(x, m):
    """Cell 0..m-1 of grid coordinate x (cell 1 starts at 0), clamped as a float first: a huge
    coordinate, or a NaN one (inf - inf from an origin near 1e308), must not reach int()."""
    f = x / ORDER_CELL + 1.0
    if not f > 0.0:
        return 0
    if not f < m - 1.0:
        return m - 1
    return int(f)


@nb.njit(parallel=True, cache=True)
def origin_cells(origins, ray_dir, basis, centre, grid_origin, inv_size, n, out_key):
    """Sort key of every ray: its stored direction, then the cell of ORDER_CELL x ORDER_CELL
    tiles of that direction's grid its origin projects into (row by row; origins off the grid
    fall into a border cell). Returns the number of keys."""
    m = n // ORDER_CELL + 3           # cells a side: the grid's, rounded up, and one border each side
    for r in nb.prange(origins.shape[0]):
        l = ray_dir[r]
        x, y, _ = project_point_in(basis, centre[0], centre[1], centre[2], grid_origin[l, 0], grid_origin[l, 1],
                                   inv_size[l, 0], inv_size[l, 1], l, origins[r])
        out_key[r] = (l * m + _cell_of(y, m)) * m + _cell_of(x, m)
    return basis.shape[0] * m * m


@nb.njit(cache=True)
def counting_order(keys, n_keys, order):
    """order = the rays sorted by key (stable), by counting."""
    start = np.zeros(n_keys + 1, np.int64)
    for r in range(keys.shape[0]):
        start[keys[r] + 1] += 1
    for k in range(n_keys):
        start[k + 1] += start[k]
    for r in range(keys.shape[0]):
        order[start[keys[r]]] = r
        start[keys[r]] += 1


@nb.njit(parallel=True, cache=True)
def gather_rays(order, o, d, lo, hi, ray_dir, o_out, d_out, lo_out, hi_out, ray_dir_out):
    """Row k of each output = row order[k] of its input: the rays laid out in the order they
    are traced (reading them through ``order`` inside the trace, one cache miss per array per
    ray, cost as much as the order saved)."""
    for k in nb.prange(order.shape[0]):
        r = order[k]
        for c in range(3):
            o_out[k, c] = o[r, c]
            d_out[k, c] = d[r, c]
        lo_out[k] = lo[r]
        hi_out[k] = hi[r]
        ray_dir_out[k] = ray_dir[r]
