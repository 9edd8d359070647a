"""Static tile lists ordered along the beam: the 1D BSP of each tile.

Every entry (tile, triangle) gets the depth interval [near, far] of the part of the triangle
inside the tile's beam (the triangle clipped to the beam's four side planes, in float64). A
tile's entries are sorted by near depth, and each stores the running maximum of far depth, so:

* a ray moving along +v that enters the tile at depth s0 skips, by binary search on the running
  maximum, every entry lying wholly before s0, and stops at the first entry whose near depth lies
  beyond its best hit or its exit depth;
* a ray moving along -v binary-searches the near depths for its entry depth and walks backwards,
  stopping once the running maximum falls below its best hit or exit depth.

Depths are stored as uint16 quantised against the direction's depth range, rounded outwards
(near down, far up, one extra step each way), so the search is conservative: 8 bytes an entry
(int32 id, uint16 near, uint16 running-max far). Entries whose clipped piece is empty (a GPU
entry that only touched the widened tile) are dropped here: the same float64 predicate decides
for both backends.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .frames import GridFrames
from .tiling.cpu import CPU_EPS

Q_MAX = 65535


@nb.njit(cache=True, inline="always")
def _clip_axis(px, py, ps, m, qx, qy, qs, axis, bound, keep_above):
    """Sutherland-Hodgman: clip polygon p (m vertices) by x|y >= bound (or <=) into q."""
    k = 0
    for a in range(m):
        b = (a + 1) % m
        va = px[a] if axis == 0 else py[a]
        vb = px[b] if axis == 0 else py[b]
        da = va - bound if keep_above else bound - va
        db = vb - bound if keep_above else bound - vb
        if da >= 0.0:
            qx[k] = px[a]
            qy[k] = py[a]
            qs[k] = ps[a]
            k += 1
        if (da >= 0.0) != (db >= 0.0):
            f = da / (da - db)
            qx[k] = px[a] + f * (px[b] - px[a])
            qy[k] = py[a] + f * (py[b] - py[a])
            qs[k] = ps[a] + f * (ps[b] - ps[a])
            k += 1
    return k


@nb.njit(cache=True, inline="always")
def _tile_depth(tri_xys, i, j, eps, bx, by, bs, cx, cy, cs):
    """(near, far) depth of triangle tri_xys (3x3: x, y, s) inside tile (i, j); near > far if empty."""
    xmin = min(tri_xys[0, 0], min(tri_xys[1, 0], tri_xys[2, 0]))
    xmax = max(tri_xys[0, 0], max(tri_xys[1, 0], tri_xys[2, 0]))
    ymin = min(tri_xys[0, 1], min(tri_xys[1, 1], tri_xys[2, 1]))
    ymax = max(tri_xys[0, 1], max(tri_xys[1, 1], tri_xys[2, 1]))
    if xmin >= i - eps and xmax <= i + 1.0 + eps and ymin >= j - eps and ymax <= j + 1.0 + eps:
        # the whole triangle lies in the widened tile: no clipping needed (the common case)
        return (min(tri_xys[0, 2], min(tri_xys[1, 2], tri_xys[2, 2])),
                max(tri_xys[0, 2], max(tri_xys[1, 2], tri_xys[2, 2])))
    for k in range(3):
        bx[k] = tri_xys[k, 0]
        by[k] = tri_xys[k, 1]
        bs[k] = tri_xys[k, 2]
    m = _clip_axis(bx, by, bs, 3, cx, cy, cs, 0, i - eps, True)
    m = _clip_axis(cx, cy, cs, m, bx, by, bs, 0, i + 1.0 + eps, False)
    m = _clip_axis(bx, by, bs, m, cx, cy, cs, 1, j - eps, True)
    m = _clip_axis(cx, cy, cs, m, bx, by, bs, 1, j + 1.0 + eps, False)
    near = np.inf
    far = -np.inf
    for k in range(m):
        near = min(near, bs[k])
        far = max(far, bs[k])
    return near, far


@nb.njit(parallel=True, cache=True)
def _clip_depths(tris, basis, centre, origin, inv_size, n, offsets, ids, eps, near, far):
    L = basis.shape[0]
    for l in nb.prange(L):
        xys = np.empty((3, 3))
        bx = np.empty(8); by = np.empty(8); bs = np.empty(8)
        cx = np.empty(8); cy = np.empty(8); cs = np.empty(8)
        for tile_in in range(n * n):
            tile = l * n * n + tile_in
            j = tile_in // n
            i = tile_in - j * n
            for e in range(offsets[tile], offsets[tile + 1]):
                t = ids[e]
                for k in range(3):
                    rx = tris[t, k, 0] - centre[0]
                    ry = tris[t, k, 1] - centre[1]
                    rz = tris[t, k, 2] - centre[2]
                    xys[k, 0] = (basis[l, 0, 0] * rx + basis[l, 0, 1] * ry + basis[l, 0, 2] * rz
                                 - origin[l, 0]) * inv_size[l, 0]
                    xys[k, 1] = (basis[l, 1, 0] * rx + basis[l, 1, 1] * ry + basis[l, 1, 2] * rz
                                 - origin[l, 1]) * inv_size[l, 1]
                    xys[k, 2] = basis[l, 2, 0] * rx + basis[l, 2, 1] * ry + basis[l, 2, 2] * rz
                near[e], far[e] = _tile_depth(xys, i, j, eps, bx, by, bs, cx, cy, cs)


@nb.njit(parallel=True, cache=True)
def _order(offsets, ids, near, far, depth, n, new_offsets, out_ids, out_near, out_maxfar):
    L = depth.shape[0]
    for l in nb.prange(L):
        span = depth[l, 1] - depth[l, 0]
        qscale = Q_MAX / span if span > 0.0 else 0.0
        order = np.empty(64, np.int64)
        for tile in range(l * n * n, (l + 1) * n * n):
            a = offsets[tile]
            b = offsets[tile + 1]
            w = new_offsets[tile]
            if b == a:
                continue
            # sort by (near, id): deterministic whatever order the entries arrived in (GPU
            # atomics). Segments are short, so an in-place insertion sort of indices is fastest.
            m = b - a
            if m > len(order):
                order = np.empty(2 * m, np.int64)
            if m > 128:
                # crowded tile: O(m log m) sort of (near, id)
                by_id = a + np.argsort(ids[a:b], kind="mergesort")
                keys = near[by_id]
                order[:m] = by_id[np.argsort(keys, kind="mergesort")]
            else:
                for k in range(m):
                    e = a + k
                    y = k
                    while y > 0:
                        p = order[y - 1]
                        if near[p] > near[e] or (near[p] == near[e] and ids[p] > ids[e]):
                            order[y] = p
                            y -= 1
                        else:
                            break
                    order[y] = e
            running = 0
            for k in range(m):
                e = order[k]
                if near[e] > far[e]:
                    continue          # empty piece: the triangle misses this beam
                qn = np.floor((near[e] - depth[l, 0]) * qscale) - 1.0
                qf = np.ceil((far[e] - depth[l, 0]) * qscale) + 1.0
                qn = min(max(qn, 0.0), Q_MAX)
                qf = min(max(qf, 0.0), Q_MAX)
                if int(qf) > running:
                    running = int(qf)
                out_ids[w] = ids[e]
                out_near[w] = np.uint16(qn)
                out_maxfar[w] = np.uint16(running)
                w += 1


@nb.njit(parallel=True, cache=True)
def _count_kept(offsets, near, far, counts):
    for tile in nb.prange(counts.shape[0]):
        c = 0
        for e in range(offsets[tile], offsets[tile + 1]):
            if near[e] <= far[e]:
                c += 1
        counts[tile] = c


@nb.njit(parallel=True, cache=True)
def _pack_tiles(offsets, qnear, qmaxfar, tiles):
    for t in nb.prange(offsets.shape[0] - 1):
        a = offsets[t]
        b = offsets[t + 1]
        rec = np.uint64(a)
        if b > a:
            rec |= np.uint64(qnear[a]) << np.uint64(32)
            rec |= np.uint64(qmaxfar[b - 1]) << np.uint64(48)
        tiles[t] = rec
    tiles[offsets.shape[0] - 1] = np.uint64(offsets[offsets.shape[0] - 1])


def pack_tiles(offsets, qnear, qmaxfar) -> np.ndarray:
    """One uint64 per tile: start (32 bits) | nearest near (16) | farthest far (16).

    A ray can reject a tile from this one word (its depth window misses the tile's whole depth
    range) without touching the entries; the next tile's word gives the end.
    """
    if offsets[-1] >= 2 ** 32:
        raise MemoryError(f"{offsets[-1]} static entries exceed the 2^32 a field can index; "
                          "lower level or resolution")
    tiles = np.empty(len(offsets), np.uint64)
    _pack_tiles(offsets, qnear, qmaxfar, tiles)
    return tiles


TILE_START_MASK = np.uint64(0xFFFFFFFF)


def order_static_lists(tris: np.ndarray, frames: GridFrames, offsets: np.ndarray, ids: np.ndarray):
    """Raw CSR lists -> (tiles uint64, ids int32, qnear uint16, qmaxfar uint16), ordered per tile."""
    E = len(ids)
    near = np.empty(E)
    far = np.empty(E)
    if E:
        _clip_depths(tris, frames.basis, frames.centre, frames.origin, frames.inv_size, frames.n,
                     offsets, ids, CPU_EPS, near, far)
    counts = np.zeros(frames.n_tiles, np.int64)
    _count_kept(offsets, near, far, counts)
    new_offsets = np.zeros(frames.n_tiles + 1, np.int64)
    np.cumsum(counts, out=new_offsets[1:])
    K = int(new_offsets[-1])
    out_ids = np.empty(K, np.int32)
    out_near = np.empty(K, np.uint16)
    out_maxfar = np.empty(K, np.uint16)
    if E:
        _order(offsets, ids, near, far, frames.depth, frames.n, new_offsets, out_ids, out_near, out_maxfar)
    return pack_tiles(new_offsets, out_near, out_maxfar), out_ids, out_near, out_maxfar
