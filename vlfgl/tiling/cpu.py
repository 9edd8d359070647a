"""The paper's CPU tiler: orthographic projection plus a 2D scan-line fill, per direction.

For every direction and triangle, each tile row the projected triangle reaches is cut out of the
triangle (a convex polygon), and the x-range of that piece gives the run of tiles in the row.
This is exact; tiles are widened by ``eps`` (in tile units) so that float64 rounding can only
add an entry that touches a tile border, never lose one. Directions run in parallel, each
writing only its own tiles, so no atomics are needed: a count pass, a prefix sum, a fill pass.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from ..frames import LIST_EPS, GridFrames, project_point
from .boxes import BOX_EDGES

CPU_EPS = LIST_EPS   # the scan-line fill widens each triangle by exactly the lists' margin


# the edges of a triangle by its corners
TRIANGLE_EDGES = np.array([[0, 1], [1, 2], [2, 0]], np.int64)


@nb.njit(cache=True, inline="always")
def _row_span(xs, ys, edges, ylo, yhi):
    """x-range of a projected triangle or box (corners (xs, ys), edges ``edges``) cut to the
    strip ylo <= y <= yhi (empty: lo > hi): the corners inside the strip and the crossings of
    the strip's borders by the edges. The outline of a projected convex polytope is made of
    projected edges, so these reach its extremes; an inner edge's crossings lie inside and
    never widen the range."""
    lo = np.inf
    hi = -np.inf
    for a in range(xs.shape[0]):
        if ys[a] >= ylo and ys[a] <= yhi:
            lo = min(lo, xs[a])
            hi = max(hi, xs[a])
    for e in range(edges.shape[0]):
        a = edges[e, 0]
        b = edges[e, 1]
        ya, yb = ys[a], ys[b]
        if ya != yb:
            for yc in (ylo, yhi):
                if (ya - yc) * (yb - yc) <= 0.0:
                    x = xs[a] + (yc - ya) / (yb - ya) * (xs[b] - xs[a])
                    lo = min(lo, x)
                    hi = max(hi, x)
    return lo, hi


@nb.njit(cache=True, inline="always")
def _row_range(ymin, ymax, eps, n):
    """Tile rows j0..j1 that [ymin, ymax], widened by eps, reaches."""
    return max(int(np.floor(ymin - eps)), 0), min(int(np.floor(ymax + eps)), n - 1)


@nb.njit(cache=True, inline="always")
def _emit_row(lo, hi, j, n, eps, base, item, counts, offsets, ids, fill):
    """Count (fill=False) or write ``item`` in every tile of row j that [lo, hi], widened by
    eps, reaches (none when lo > hi)."""
    if lo > hi:
        return
    i0 = max(int(np.floor(lo - eps)), 0)
    i1 = min(int(np.floor(hi + eps)), n - 1)
    for i in range(i0, i1 + 1):
        tile = base + j * n + i
        if fill:
            ids[offsets[tile] + counts[tile]] = item
        counts[tile] += 1


@nb.njit(cache=True)
def _scan(tris, basis, centre, origin, inv_size, n, l, eps, counts, offsets, ids, fill):
    """Count (fill=False) or write (fill=True) every (tile, triangle) entry of direction l."""
    xs = np.empty(3)
    ys = np.empty(3)
    base = l * n * n
    for t in range(tris.shape[0]):
        for k in range(3):
            xs[k], ys[k], _ = project_point(basis, centre, origin, inv_size, l, tris[t, k])
        j0, j1 = _row_range(min(ys[0], min(ys[1], ys[2])), max(ys[0], max(ys[1], ys[2])), eps, n)
        for j in range(j0, j1 + 1):
            lo, hi = _row_span(xs, ys, TRIANGLE_EDGES, j - eps, j + 1.0 + eps)
            _emit_row(lo, hi, j, n, eps, base, t, counts, offsets, ids, fill)


@nb.njit(parallel=True, cache=True)
def _count_all(tris, basis, centre, origin, inv_size, n, eps, counts):
    dummy = np.empty(0, np.int64)
    dummy_ids = np.empty(0, np.int32)
    for l in nb.prange(basis.shape[0]):
        _scan(tris, basis, centre, origin, inv_size, n, l, eps, counts, dummy, dummy_ids, False)


@nb.njit(parallel=True, cache=True)
def _fill_all(tris, basis, centre, origin, inv_size, n, eps, counts, offsets, ids):
    for l in nb.prange(basis.shape[0]):
        _scan(tris, basis, centre, origin, inv_size, n, l, eps, counts, offsets, ids, True)


def tile_cpu(tris: np.ndarray, frames: GridFrames, eps: float = CPU_EPS):
    """CSR tile lists: (offsets (L*n*n + 1,) int64, ids (E,) int32), ids ascending per tile."""
    n_tiles = frames.n_tiles
    counts = np.zeros(n_tiles, np.int64)
    if len(tris) == 0:
        return np.zeros(n_tiles + 1, np.int64), np.zeros(0, np.int32)
    args = (np.ascontiguousarray(tris, np.float64), frames.basis, frames.centre, frames.origin,
            frames.inv_size, frames.n, eps)
    _count_all(*args, counts)
    offsets = np.zeros(n_tiles + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    ids = np.empty(int(offsets[-1]), np.int32)
    counts[:] = 0
    _fill_all(*args, counts, offsets, ids)
    return offsets, ids


def dynamic_records(meshes) -> list:
    """(mesh id, MeshRecord) of the meshes a tiler's tile_dynamic is given: a Scene's dynamic
    meshes, or the list itself."""
    if hasattr(meshes, "meshes"):
        return [(i, m) for i, m in enumerate(meshes.meshes) if m.dynamic]
    return list(meshes)


@nb.njit(cache=True)
def _scan_boxes(corners, edges, basis, centre, origin, inv_size, n, l, eps, counts, offsets, ids, fill):
    """Count or write every (tile, box) entry of direction l: box k (its 8 posed corners
    corners[k], edges ``edges``) listed once in each tile its projection overlaps."""
    m = corners.shape[1]
    xs = np.empty(m)
    ys = np.empty(m)
    base = l * n * n
    for k in range(corners.shape[0]):
        for c in range(m):
            xs[c], ys[c], _ = project_point(basis, centre, origin, inv_size, l, corners[k, c])
        j0, j1 = _row_range(ys.min(), ys.max(), eps, n)
        for j in range(j0, j1 + 1):
            lo, hi = _row_span(xs, ys, edges, j - eps, j + 1.0 + eps)
            _emit_row(lo, hi, j, n, eps, base, k, counts, offsets, ids, fill)


@nb.njit(parallel=True, cache=True)
def _boxes_all(corners, edges, basis, centre, origin, inv_size, n, eps, counts, offsets, ids, fill):
    for l in nb.prange(basis.shape[0]):
        _scan_boxes(corners, edges, basis, centre, origin, inv_size, n, l, eps, counts, offsets, ids, fill)


@nb.njit(cache=True)
def _boxes_all_serial(corners, edges, basis, centre, origin, inv_size, n, eps, counts, offsets, ids, fill):
    for l in range(basis.shape[0]):
        _scan_boxes(corners, edges, basis, centre, origin, inv_size, n, l, eps, counts, offsets, ids, fill)


# below this many (box, direction) pairs the boxes are tiled on one thread: a parallel region
# waits for every thread, and one whose core another process holds stalls it for longer than
# the whole job takes
SERIAL_BOX_DIRECTIONS = 1 << 12


def tile_boxes_cpu(corners: np.ndarray, frames: GridFrames, eps: float = CPU_EPS):
    """CSR lists of boxes (corners (K, 8, 3), world, numbered as BOX_EDGES has them): (offsets
    (L*n*n + 1,), ids (E,) int64), each box listed once, ascending, in every tile its projection
    overlaps (widened by eps tile units, as tile_cpu's triangles)."""
    n_tiles = frames.n_tiles
    counts = np.zeros(n_tiles, np.int64)
    if len(corners) == 0:
        return np.zeros(n_tiles + 1, np.int64), np.zeros(0, np.int64)
    args = (np.ascontiguousarray(corners, np.float64), BOX_EDGES, frames.basis, frames.centre, frames.origin,
            frames.inv_size, frames.n, eps)
    run = _boxes_all_serial if len(corners) * len(frames.basis) < SERIAL_BOX_DIRECTIONS else _boxes_all
    run(*args, counts, np.zeros(0, np.int64), np.zeros(0, np.int64), False)
    offsets = np.zeros(n_tiles + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    ids = np.empty(int(offsets[-1]), np.int64)
    counts[:] = 0
    run(*args, counts, offsets, ids, True)
    return offsets, ids


class CpuTiler:
    """Backend "cpu": the scan-line tiler behind the Tiler protocol (tiling/__init__.py)."""

    def tile(self, tris, frames, what="static", progress=False, ascending=True):
        return tile_cpu(tris, frames)       # ascending by construction, whatever is asked

    def tile_dynamic(self, meshes, frames, world=None, ascending=True):
        """``meshes``: a Scene (its dynamic meshes) or a list of (mesh id, MeshRecord);
        ``world``: their world triangles, if the caller has them already (ascending by
        construction, whatever is asked)."""
        if world is None:
            world = np.concatenate([m.world_triangles() for _, m in dynamic_records(meshes)] or [np.zeros((0, 3, 3))])
        return tile_cpu(world, frames)

    def tile_boxes(self, corners, frames):
        """CSR lists of posed boxes (corners (K, 8, 3)): each box once, ascending, in every
        tile its outline overlaps (the scan-line fill of the projected box)."""
        return tile_boxes_cpu(corners, frames)

    def release_dynamic(self) -> None:
        pass        # nothing is kept between updates

    def close(self) -> None:
        pass

    def stats(self) -> dict:
        return {}
