"""Boxes for the instance grid: a posed box as 12 triangles, and their CSR lists folded into one
entry per box and tile (both tilers' ``tile_boxes``)."""
from __future__ import annotations

import numba as nb
import numpy as np

from ..geometry import BOX_EDGES, BOX_FACES  # noqa: F401  (both tilers take them from here)


@nb.njit(cache=True)
def _boxes_per_tile(offsets, tri_ids, per_box, n_boxes, out_offsets, out_ids):
    # seen[m] == tile: box m is listed in this tile already (any order of its triangles)
    seen = np.full(n_boxes, -1, np.int64)
    w = 0
    for tile in range(offsets.shape[0] - 1):
        out_offsets[tile] = w
        first = w
        for e in range(offsets[tile], offsets[tile + 1]):
            m = tri_ids[e] // per_box
            if seen[m] != tile:
                seen[m] = tile
                # insertion into the tile's ascending ids (a tile lists few boxes)
                x = w
                while x > first and out_ids[x - 1] > m:
                    out_ids[x] = out_ids[x - 1]
                    x -= 1
                out_ids[x] = m
                w += 1
    out_offsets[offsets.shape[0] - 1] = w
    return w


def boxes_per_tile(offsets: np.ndarray, tri_ids: np.ndarray, per_box: int = len(BOX_FACES)):
    """CSR of box ids from CSR of their triangles' ids (in any order within a tile, box k's
    triangles numbered k * per_box ...): each box once per tile, ascending."""
    out_offsets = np.empty(len(offsets), np.int64)
    out_ids = np.empty(len(tri_ids), np.int64)
    n_boxes = int(tri_ids.max()) // per_box + 1 if len(tri_ids) else 0
    w = _boxes_per_tile(offsets, tri_ids, per_box, n_boxes, out_offsets, out_ids)
    return out_offsets, out_ids[:w].copy()
