"""Boxes for the instance grid: a posed box as 12 triangles, and their CSR lists folded into one
entry per box and tile (both tilers' ``tile_boxes``)."""
from __future__ import annotations

import numba as nb
import numpy as np

# the 12 triangles of a box from its 8 corners (corner c has x = c & 1, y = c >> 1 & 1, z = c >> 2)
BOX_FACES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int64)
# its 12 edges by their corners
BOX_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7],
                      [0, 4], [1, 5], [2, 6], [3, 7]], np.int64)


@nb.njit(cache=True)
def _boxes_per_tile(offsets, tri_ids, per_box, out_offsets, out_ids):
    w = 0
    for tile in range(offsets.shape[0] - 1):
        out_offsets[tile] = w
        last = -1
        for e in range(offsets[tile], offsets[tile + 1]):
            m = tri_ids[e] // per_box
            if m != last:
                out_ids[w] = m
                w += 1
                last = m
    out_offsets[offsets.shape[0] - 1] = w
    return w


def boxes_per_tile(offsets: np.ndarray, tri_ids: np.ndarray, per_box: int = len(BOX_FACES)):
    """CSR of box ids from CSR of their triangles' ids (ascending in each tile, box k's
    triangles numbered k * per_box ...): each box once per tile, ascending."""
    out_offsets = np.empty(len(offsets), np.int64)
    out_ids = np.empty(len(tri_ids), np.int64)
    w = _boxes_per_tile(offsets, tri_ids, per_box, out_offsets, out_ids)
    return out_offsets, out_ids[:w].copy()
