"""Static tile lists ordered along the beam: the 1D BSP of each tile.

Every entry (tile, triangle) gets a depth interval [near, far] that holds the part of the
triangle inside the tile's beam (float64; see _tile_depth). A
tile's entries are sorted by near depth, and each stores the running maximum of far depth, so:

* a ray moving along +v that enters the tile at depth s0 skips, by binary search on the running
  maximum, every entry lying wholly before s0, and stops at the first entry whose near depth lies
  beyond its best hit or its exit depth;
* a ray moving along -v binary-searches the near depths for its entry depth and walks backwards,
  stopping once the running maximum falls below its best hit or exit depth.

Depths are quantised twice, rounded outwards each time (near down, far up), so the search is
conservative. Against the direction's depth range to 16 bits: a tile's word keeps the nearest
near and farthest far of its entries, and beside it an occupancy word marks which of 64 depth
bins of that range its entries' intervals touch (a ray whose window in the tile meets no marked
bin skips the tile on that word alone: in a room most tiles a ray crosses hold walls at both
ends and air between). Against that tile range to 8 bits: each entry's word.
Besides its depths, an entry's word holds the triangle's *cover*: which of the tile's 4 x 4
sub-cells its bounding box touches. A ray tests an entry only where its own path through the
tile touches one of those sub-cells: in a crowded tile (a dense mesh, many small triangles) a ray
nearly parallel to the beam passes through one or two sub-cells and skips most of the tile's
triangles at the cost of an AND. The extra directions' own grids (few, and small beside the
static one) trim each cover to the sub-cells the triangle itself meets. 8 bytes an entry: an
int32 id and a uint32 word (near 8 bits, running-max far 8, cover 16).

Entries whose triangle misses the widened tile (a GPU entry that only touched it within float32
slack) are dropped here: the same float64 separating-axis test decides for both backends, so
both produce the same lists.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .frames import LIST_EPS, GridFrames, project_point

Q_MAX = 65535          # tile words: depth quantised to 16 bits over the direction's range
ENTRY_Q_MAX = 255      # entry words: depth quantised to 8 bits over the tile's own range
COVER_EPS = 1e-6       # tile units (>> LIST_EPS): a box within this of a sub-cell covers it
# entry word (uint32): near | running-max far << ENTRY_FAR_SHIFT | cover << COVER_SHIFT
ENTRY_FAR_SHIFT = 8
COVER_SHIFT = 16
# tile word (uint64): start of its entries | nearest near << TILE_NEAR_SHIFT | farthest far << TILE_FAR_SHIFT
TILE_START_MASK = np.uint64(0xFFFFFFFF)
TILE_NEAR_SHIFT = np.uint64(32)
TILE_FAR_SHIFT = np.uint64(48)
# tile occupancy (uint64, beside the tile word): bit b set when some entry's own 16-bit
# [near, far] meets [b << OCC_SHIFT, (b + 1) << OCC_SHIFT), i.e. 64 depth bins over the
# direction's range: a ray rejects a tile whose bins its depth window misses from this word
# alone, with no per-tile scale to work out
OCC_SHIFT = 10
OCC_FULL = np.uint64(0xFFFFFFFFFFFFFFFF)


@nb.njit(cache=True, inline="always")
def occupancy_bins(lo, hi):
    """uint64 with the bins of 16-bit depths lo..hi (clamped to [0, Q_MAX]) set. For a ray's
    window the bounds are floats: an entry with near <= hi and far >= lo has a bin in this
    mask, since the entry's bounds are integers and floor keeps the comparisons."""
    b0 = int(min(max(lo, 0.0), float(Q_MAX))) >> OCC_SHIFT
    b1 = int(min(max(hi, 0.0), float(Q_MAX))) >> OCC_SHIFT
    return (OCC_FULL >> np.uint64(63 - b1)) & (OCC_FULL << np.uint64(b0))


@nb.njit(cache=True, inline="always")
def _quarter(x, k):
    """Which quarter (0..3) of cell [k, k+1] holds x (clamped: beyond the cell is its end)."""
    return int(min(max((x - k) * 4.0, 0.0), 3.0))


@nb.njit(cache=True, inline="always")
def sub_cover(xlo, xhi, ylo, yhi, i, j):
    """16-bit mask of the 4 x 4 sub-cells of tile (i, j) (bit 4 row + column) that the box
    [xlo, xhi] x [ylo, yhi], widened by COVER_EPS, touches. The build takes a triangle's box,
    the traversal its ray's path through the tile: if the two masks share no bit, the ray
    cannot hit the triangle inside this tile."""
    c0 = _quarter(xlo - COVER_EPS, i)
    c1 = _quarter(xhi + COVER_EPS, i)
    r0 = _quarter(ylo - COVER_EPS, j)
    r1 = _quarter(yhi + COVER_EPS, j)
    cols = (1 << (c1 + 1)) - (1 << c0)                     # one row's bits c0..c1
    rows = (1 << (4 * r1 + 4)) - (1 << (4 * r0))           # the rows r0..r1, every bit
    return (cols * 0x1111) & rows


@nb.njit(cache=True, inline="always")
def _separated(ex, ey, xs, ys, cx, cy, hx, hy):
    """Is the triangle (xs, ys) apart from the square (centre cx, cy; half sizes hx, hy) along
    the normal of edge (ex, ey)? (Orientation-free, so degenerate triangles work too.)"""
    nx = -ey
    ny = ex
    t0 = nx * xs[0] + ny * ys[0]
    t1 = nx * xs[1] + ny * ys[1]
    t2 = nx * xs[2] + ny * ys[2]
    sc = nx * cx + ny * cy
    sr = abs(nx) * hx + abs(ny) * hy
    return min(t0, min(t1, t2)) > sc + sr or max(t0, max(t1, t2)) < sc - sr


@nb.njit(cache=True, inline="always")
def _edges_apart(xs, ys, cx, cy, hx, hy):
    """Does one of the triangle's edges hold it apart from the square (centre cx, cy; half sizes
    hx, hy)? (With the square's own axes, the whole separating-axis test.)"""
    return (_separated(xs[1] - xs[0], ys[1] - ys[0], xs, ys, cx, cy, hx, hy)
            or _separated(xs[2] - xs[1], ys[2] - ys[1], xs, ys, cx, cy, hx, hy)
            or _separated(xs[0] - xs[2], ys[0] - ys[2], xs, ys, cx, cy, hx, hy))


@nb.njit(cache=True, inline="always")
def _trimmed_cover(cover, xs, ys, i, j):
    """``cover`` less each sub-cell that one of the triangle's edges holds apart from it (the
    sub-cell widened by COVER_EPS, those on the tile's border reaching a quarter tile beyond
    it, where _quarter clamps a ray's path): a ray's point in a dropped sub-cell lies outside
    the triangle."""
    out = cover
    for r in range(4):
        for c in range(4):
            bit = 1 << (4 * r + c)
            if cover & bit == 0:
                continue
            x0 = i + 0.25 * c - (0.25 if c == 0 else COVER_EPS)
            x1 = i + 0.25 * (c + 1) + (0.25 if c == 3 else COVER_EPS)
            y0 = j + 0.25 * r - (0.25 if r == 0 else COVER_EPS)
            y1 = j + 0.25 * (r + 1) + (0.25 if r == 3 else COVER_EPS)
            if _edges_apart(xs, ys, 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (x1 - x0), 0.5 * (y1 - y0)):
                out &= ~bit
    return out


@nb.njit(cache=True, inline="always")
def _tile_depth(xs, ys, ss, i, j, eps, steep):
    """(near, far) bounds of the depth of triangle (xs, ys, ss) inside tile (i, j) widened by
    eps; near > far when the triangle misses that square.

    A triangle inside the square spans its corners' depths. Otherwise, after an exact
    separating-axis test, the depth plane's range over the square's corners, cut to the
    triangle's own range, bounds the piece (a superset of it, which is all the search needs).
    A triangle seen nearly edge-on (depth plane steeper than ``steep`` per tile) keeps its
    whole depth range: a plane that steep is not worth the rounding it would bring.
    """
    tri_near = min(ss[0], min(ss[1], ss[2]))
    tri_far = max(ss[0], max(ss[1], ss[2]))
    x0 = i - eps
    x1 = i + 1.0 + eps
    y0 = j - eps
    y1 = j + 1.0 + eps
    xmin = min(xs[0], min(xs[1], xs[2]))
    xmax = max(xs[0], max(xs[1], xs[2]))
    ymin = min(ys[0], min(ys[1], ys[2]))
    ymax = max(ys[0], max(ys[1], ys[2]))
    if xmin >= x0 and xmax <= x1 and ymin >= y0 and ymax <= y1:
        return tri_near, tri_far
    if xmin > x1 or xmax < x0 or ymin > y1 or ymax < y0:
        return np.inf, -np.inf
    cx = 0.5 * (x0 + x1)
    cy = 0.5 * (y0 + y1)
    hx = 0.5 * (x1 - x0)
    hy = 0.5 * (y1 - y0)
    if _edges_apart(xs, ys, cx, cy, hx, hy):
        return np.inf, -np.inf
    ax = xs[1] - xs[0]
    ay = ys[1] - ys[0]
    bx = xs[2] - xs[0]
    by = ys[2] - ys[0]
    det = ax * by - ay * bx
    if det == 0.0:
        return tri_near, tri_far
    sa = ss[1] - ss[0]
    sb = ss[2] - ss[0]
    gx = (sa * by - sb * ay) / det
    gy = (ax * sb - bx * sa) / det
    if abs(gx) + abs(gy) > steep:
        return tri_near, tri_far
    # plane over the square: s0 + gx (x - x0') + gy (y - y0'), extreme at opposite corners
    base = ss[0] + gx * (cx - xs[0]) + gy * (cy - ys[0])
    reach = abs(gx) * hx + abs(gy) * hy
    return max(tri_near, base - reach), min(tri_far, base + reach)


@nb.njit(parallel=True, cache=True)
def _clip_depths(tris, basis, centre, origin, inv_size, depth, n, offsets, ids, eps, near, far, cover, trim_covers):
    L = basis.shape[0]
    for l in nb.prange(L):
        xs = np.empty(3)
        ys = np.empty(3)
        ss = np.empty(3)
        # depth slope (per tile) above which a plane is not evaluated; see _tile_depth
        steep = 1e6 * (depth[l, 1] - depth[l, 0]) + 1e-300
        for tile_in in range(n * n):
            tile = l * n * n + tile_in
            j = tile_in // n
            i = tile_in - j * n
            for e in range(offsets[tile], offsets[tile + 1]):
                t = ids[e]
                for k in range(3):
                    xs[k], ys[k], ss[k] = project_point(basis, centre, origin, inv_size, l, tris[t, k])
                near[e], far[e] = _tile_depth(xs, ys, ss, i, j, eps, steep)
                box = sub_cover(min(xs[0], min(xs[1], xs[2])), max(xs[0], max(xs[1], xs[2])),
                                min(ys[0], min(ys[1], ys[2])), max(ys[0], max(ys[1], ys[2])), i, j)
                cover[e] = _trimmed_cover(box, xs, ys, i, j) if trim_covers else box


@nb.njit(parallel=True, cache=True)
def _order(offsets, ids, near, far, cover, depth, n, new_offsets, out_ids, out_words, tile_near, tile_far,
           occupancy):
    L = depth.shape[0]
    for l in nb.prange(L):
        span = depth[l, 1] - depth[l, 0]
        qscale = Q_MAX / span if span > 0.0 else 0.0
        order = np.empty(64, np.int64)
        qn16 = np.empty(64, np.int64)
        qf16 = np.empty(64, np.int64)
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
                qn16 = np.empty(2 * m, np.int64)
                qf16 = np.empty(2 * m, np.int64)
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
            # 16-bit depths against the direction's range (near down, running-max far up)
            kept = 0
            running = 0
            occ = np.uint64(0)       # bins of the entries' own intervals (not the running max)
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
                order[kept] = e
                qn16[kept] = int(qn)
                qf16[kept] = running
                occ |= occupancy_bins(qn, qf)
                kept += 1
            if kept == 0:
                continue          # the tile's word keeps near = far = 0, as allocated
            # 8-bit depths against the tile's own range [t_near, t_far], again rounded outwards
            t_near = qn16[0]
            t_far = qf16[kept - 1]
            tile_near[tile] = t_near
            tile_far[tile] = t_far
            scale = ENTRY_Q_MAX / max(t_far - t_near, 1)
            for k in range(kept):
                e = order[k]
                q_near = min(int(np.floor((qn16[k] - t_near) * scale)), ENTRY_Q_MAX)
                q_far = min(int(np.ceil((qf16[k] - t_near) * scale)), ENTRY_Q_MAX)
                out_ids[w] = ids[e]
                out_words[w] = np.uint32(q_near | (q_far << ENTRY_FAR_SHIFT) | (np.int64(cover[e]) << COVER_SHIFT))
                w += 1
            occupancy[tile] = occ


@nb.njit(parallel=True, cache=True)
def _count_kept(offsets, near, far, counts):
    for tile in nb.prange(counts.shape[0]):
        c = 0
        for e in range(offsets[tile], offsets[tile + 1]):
            if near[e] <= far[e]:
                c += 1
        counts[tile] = c


@nb.njit(parallel=True, cache=True)
def _pack_tiles(offsets, tile_near, tile_far, occupancy, tiles):
    for t in nb.prange(offsets.shape[0] - 1):
        rec = np.uint64(offsets[t])
        rec |= np.uint64(tile_near[t]) << TILE_NEAR_SHIFT
        rec |= np.uint64(tile_far[t]) << TILE_FAR_SHIFT
        tiles[t, 0] = rec
        tiles[t, 1] = occupancy[t]
    tiles[offsets.shape[0] - 1, 0] = np.uint64(offsets[offsets.shape[0] - 1])
    tiles[offsets.shape[0] - 1, 1] = np.uint64(0)


def pack_tiles(offsets, tile_near, tile_far, occupancy) -> np.ndarray:
    """(tiles + 1, 2) uint64: per tile its word, start (32 bits) | nearest near (16) |
    farthest far (16), and its depth occupancy; the last row holds the end of the entries.

    A ray rejects most tiles from the occupancy word alone (its depth window misses every
    occupied bin) without touching the tile word or the entries; the next row's word gives
    the end. Word and occupancy share a record, hence mostly a cache line.
    """
    if offsets[-1] >= 2 ** 32:
        raise MemoryError(f"{offsets[-1]} static entries exceed the 2^32 a field can index; "
                          "lower level or resolution")
    tiles = np.empty((len(offsets), 2), np.uint64)
    _pack_tiles(offsets, tile_near, tile_far, occupancy, tiles)
    return tiles


def order_static_lists(tris: np.ndarray, frames: GridFrames, offsets: np.ndarray, ids: np.ndarray,
                       trim_covers: bool = False):
    """Raw CSR lists -> (tiles (T + 1, 2) uint64, ids int32, words uint32), ordered per tile.
    trim_covers: each entry's cover is its triangle's own sub-cells (_trimmed_cover), not its
    box's: fewer tests for rays in the tile, at a separating-axis test a sub-cell in the build."""
    E = len(ids)
    near = np.empty(E)
    far = np.empty(E)
    cover = np.empty(E, np.uint16)
    if E:
        _clip_depths(tris, frames.basis, frames.centre, frames.origin, frames.inv_size, frames.depth,
                     frames.n, offsets, ids, LIST_EPS, near, far, cover, trim_covers)
    counts = np.zeros(frames.n_tiles, np.int64)
    _count_kept(offsets, near, far, counts)
    new_offsets = np.zeros(frames.n_tiles + 1, np.int64)
    np.cumsum(counts, out=new_offsets[1:])
    K = int(new_offsets[-1])
    out_ids = np.empty(K, np.int32)
    out_words = np.empty(K, np.uint32)
    tile_near = np.zeros(frames.n_tiles, np.uint16)
    tile_far = np.zeros(frames.n_tiles, np.uint16)
    occupancy = np.zeros(frames.n_tiles, np.uint64)
    if E:
        _order(offsets, ids, near, far, cover, frames.depth, frames.n, new_offsets, out_ids, out_words,
               tile_near, tile_far, occupancy)
    return pack_tiles(new_offsets, tile_near, tile_far, occupancy), out_ids, out_words


def stamp_lists(stamps, starts, counts, offsets, generation) -> None:
    """Point every tile that CSR ``offsets`` gives entries to at them, stamped ``generation``.
    Only those tiles are visited: the others keep an older stamp, and the traversal takes a
    tile's list only when its stamp is the field's generation."""
    per_tile = np.diff(offsets)
    touched = np.flatnonzero(per_tile)
    stamps[touched] = generation
    starts[touched] = offsets[touched]
    counts[touched] = per_tile[touched]


def _spread_bits(x: np.ndarray) -> np.ndarray:
    """The 10 low bits of x moved to every third bit (bit k -> bit 3k)."""
    x = x & np.uint64(0x3FF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x30000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x300F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x9249249)
    return x


def morton_order(tris: np.ndarray) -> np.ndarray:
    """Permutation that sorts triangles by the 30-bit Morton code of their centroids (stable)."""
    if len(tris) < 2:
        return np.arange(len(tris))
    c = tris.mean(axis=1)
    lo, hi = c.min(axis=0), c.max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):     # coordinates near 1e308: any key will do
        q = np.nan_to_num(np.clip((c - lo) * (1023.0 / np.maximum(hi - lo, 1e-300)), 0, 1023)).astype(np.uint64)
    key = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) | (_spread_bits(q[:, 2]) << np.uint64(2))
    return np.argsort(key, kind="stable")


