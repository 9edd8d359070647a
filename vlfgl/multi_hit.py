"""Every hit along a ray: the traversal behind count_intersections and list_intersections.

The grids are traversal.trace's (the static ordered lists, the movers' own fields reached through
the instance grid, the stamped dynamic lists), walked over the ray's whole window [t_min, t_max]:
no hit shrinks it. A triangle is listed in every tile its image meets, so a ray may meet it in
several tiles; each (mesh, face) is kept once, and a ray's hits are kept sorted by (t, mesh,
face) as they are found (insertion: a ray has few hits). A hit is what the watertight test says
(geometry.py): a ray through an edge two faces share hits both, at a vertex every face around
it, each once. Brute force (bruteforce.list_intersections_bruteforce) runs the same test over
every triangle and lists the same hits, bit for bit.

One kernel serves both queries: a counting pass, and (for lists) a second pass that writes each
ray's hits at its offset of the CSR arrays, copied from where the counting pass kept them (up to
KEPT_HITS a ray) or found again. Per ray the hits go to a scratch list of its block;
a ray with more hits than the scratch holds is walked again with a scratch twice the size.
_walk_all repeats the tile loop of traversal._walk instead of sharing it: _walk is the closest
hit's innermost loop, inlined into trace, with a window that shrinks at every hit and an early
exit; folding the collecting walk into it would put this module's branches there too.
This module knows nothing of OpenGL.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .directions import nearest_direction
from .frames import project_point_in
from .geometry import intersect_sheared_at, map_point, map_vector, ray_shear
from .lists import COVER_SHIFT, ENTRY_FAR_SHIFT, ENTRY_Q_MAX, Q_MAX
from .pencil_cells import world_surface
from .traversal import (RAY_BLOCK, WALK_EPS, block_order, _border_t, _box_window, _dda_start, _instance_candidates,
                        _mover_surface, _next_tile, _slab, _tile_candidates)

# hits a ray's scratch list holds before it is walked again with a larger one
FIRST_CAPACITY = 64
# hits of a ray the counting pass keeps for list_intersections' write pass (a ray with more is
# walked again there): most rays through a scene hit a few faces
KEPT_HITS = 4


@nb.njit(cache=True, inline="always")
def _add_hit(h_t, h_mesh, h_prim, h_tri, h_inst, n_hits, t, mesh, prim, tri, inst):
    """The hit (t, mesh, prim) of stored triangle ``tri`` (instance ``inst``, or -1) into the
    n_hits sorted by (t, mesh, prim), unless that face is there already (a triangle met in
    another tile: the same test, the same t). Returns the new count, or -1 when the list is
    full."""
    c = n_hits
    while c > 0 and (h_t[c - 1] > t or (h_t[c - 1] == t and (h_mesh[c - 1] > mesh or
                                                               (h_mesh[c - 1] == mesh and h_prim[c - 1] > prim)))):
        c -= 1
    # a face met again comes back at the same t (the same test of the same numbers), and so
    # lands next to itself
    if c > 0 and h_t[c - 1] == t and h_mesh[c - 1] == mesh and h_prim[c - 1] == prim:
        return n_hits
    if n_hits == h_t.shape[0]:
        return -1
    for k in range(n_hits, c, -1):
        h_t[k] = h_t[k - 1]
        h_mesh[k] = h_mesh[k - 1]
        h_prim[k] = h_prim[k - 1]
        h_tri[k] = h_tri[k - 1]
        h_inst[k] = h_inst[k - 1]
    h_t[c] = t
    h_mesh[c] = mesh
    h_prim[c] = prim
    h_tri[c] = tri
    h_inst[c] = inst
    return n_hits + 1


@nb.njit(cache=True, inline="always")
def _walk_all(o, d, l, basis, frame, ordered, tiles, words, s_ids, s_tris, offsets, counts, stamps, d_ids, d_tris,
              generation, names, inst, t_lo, t_hi, h_t, h_mesh, h_prim, h_tri, h_inst, n_hits):
    """Every hit in [t_lo, t_hi] of one grid into the ray's sorted hits: an ordered grid (the
    static one, or instance ``inst``'s own field with the ray in its frame: the store's arrays
    s_*) or the dynamic one (stamped lists d_*; a tile of an older generation is stale).
    ``frame`` is _walk's (traversal.py); the tiles' windows, the depth search and the sub-cell
    filter of crowded tiles are _walk's, with the window's far end fixed. Both grids' arrays
    come in and each branch reads its own (as in _walk: handing one grid's arrays to shared
    variables would update their reference counts, shared by the threads, once a ray).
    A hit names stored triangle id (ordered) or n_store + id (dynamic), the mesh of instance
    ``inst`` (else of the triangle) and the triangle's face. Returns the new count, or -1 once
    the hits are full."""
    store_mesh, store_prim, d_mesh, d_prim, inst_mesh = names
    kx, ky, kz, sx, sy, sz = ray_shear(d[0], d[1], d[2])
    okx, oky, okz = o[kx], o[ky], o[kz]
    u0, w0, inv_du, inv_dw, s_lo, s_hi, n, _, tile_base, cx, cy, cz = frame
    n_store = s_tris.shape[0]
    x0, y0, s0 = project_point_in(basis, cx, cy, cz, u0, w0, inv_du, inv_dw, l, o)
    dx = (basis[l, 0, 0] * d[0] + basis[l, 0, 1] * d[1] + basis[l, 0, 2] * d[2]) * inv_du
    dy = (basis[l, 1, 0] * d[0] + basis[l, 1, 1] * d[1] + basis[l, 1, 2] * d[2]) * inv_dw
    dsd = basis[l, 2, 0] * d[0] + basis[l, 2, 1] * d[1] + basis[l, 2, 2] * d[2]
    eps = WALK_EPS
    span = s_hi - s_lo
    pad_s = 1e-9 * span + 1e-300
    ta, tb = _slab(x0, dx, -eps, n + eps, t_lo, t_hi)
    ta, tb = _slab(y0, dy, -eps, n + eps, ta, tb)
    ta, tb = _slab(s0, dsd, s_lo - pad_s, s_hi + pad_s, ta, tb)
    if not ta <= tb:
        return n_hits
    qscale = Q_MAX / span if span > 0.0 else 0.0
    q_origin = (s0 - s_lo) * qscale
    q_slope = dsd * qscale
    inv_dx, inv_dy, pad_t, i, j, step_i, step_j = _dda_start(x0, y0, dx, dy, ta, n)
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
        c0 = max(ta, t_cur - pad_t)
        c1 = min(tb, min(t_x, t_y) + pad_t)
        if not c0 <= c1:
            continue
        tile = tile_base + (l * n + j) * n + i
        if ordered:
            # the entries whose depth range can meet the window, as _walk finds them
            # (_tile_candidates), all of them up to the window's end
            lo, a, b, _, _, e_exit, ray_cover = _tile_candidates(tiles, words, tile, i, j, x0, y0, dx, dy, dsd,
                                                                 q_origin, q_slope, c0, c1)
            if dsd > 0.0:
                k0, k1 = lo, b
                for k in range(lo, b):
                    if words[k] & ENTRY_Q_MAX > e_exit:
                        k1 = k
                        break
            else:
                k0, k1 = a, lo
                for k in range(lo - 1, a - 1, -1):
                    if (words[k] >> ENTRY_FAR_SHIFT) & ENTRY_Q_MAX < e_exit:
                        k0 = k + 1
                        break
            for k in range(k0, k1):
                if (words[k] >> COVER_SHIFT) & ray_cover == 0:
                    continue
                e = s_ids[k]
                t, u, v = intersect_sheared_at(okx, oky, okz, kx, ky, kz, sx, sy, sz, s_tris, e, t_lo, t_hi)
                if t < np.inf:
                    mesh = inst_mesh[inst] if inst >= 0 else store_mesh[e]
                    n_hits = _add_hit(h_t, h_mesh, h_prim, h_tri, h_inst, n_hits, t, mesh, store_prim[e], e, inst)
                    if n_hits < 0:
                        return -1
        else:
            if stamps[tile] != generation:
                continue
            for k in range(offsets[tile], offsets[tile] + counts[tile]):
                e = d_ids[k]
                t, u, v = intersect_sheared_at(okx, oky, okz, kx, ky, kz, sx, sy, sz, d_tris, e, t_lo, t_hi)
                if t < np.inf:
                    n_hits = _add_hit(h_t, h_mesh, h_prim, h_tri, h_inst, n_hits, t, d_mesh[e], d_prim[e],
                                      n_store + e, -1)
                    if n_hits < 0:
                        return -1
    return n_hits


@nb.njit(cache=True, inline="always")
def _ray_hits(o, d, l, t_lo, t_hi, basis, centre, n, lookup, static, dynamic, instances, names, mark, seen,
              cand_t, cand_m, h_t, h_mesh, h_prim, h_tri, h_inst):
    """Every hit of the ray (o, d: tuples; stored direction l) into the scratch h_*, sorted:
    the static grid, the dynamic one, then every mover whose box the ray meets, each through
    one call site of the (inlined) walk. Returns the count, or -1 when the scratch is too small.
    ``mark`` tells this walk's movers from earlier ones in ``seen`` (_instance_candidates)."""
    s_box, s_origin, s_inv, s_depth, s_tiles, s_ids, s_words, s_tris = static
    d_box, d_n, d_origin, d_inv, d_depth, d_offsets, d_counts, d_ids, d_stamps, generation, d_tris = dynamic
    (i_box, i_n, i_origin, i_inv, i_depth, i_offsets, i_counts, i_ids, i_stamps, inst_depth,
     inst_inv, inst_sign, inst_proto, p_frame, p_n, p_tile_base, p_centre, p_box) = instances
    grid, cell_offsets, cell_items, vectors = lookup
    cx, cy, cz = centre[0], centre[1], centre[2]
    L = basis.shape[0]
    inv_d = (1.0 / d[0] if d[0] != 0.0 else 0.0, 1.0 / d[1] if d[1] != 0.0 else 0.0,
             1.0 / d[2] if d[2] != 0.0 else 0.0)
    n_cand = 0
    if inst_sign.shape[0] > 0 and _box_window(o, d, inv_d, i_box, t_lo, t_hi):
        i_frame = (i_origin[l, 0], i_origin[l, 1], i_inv[l, 0], i_inv[l, 1], i_depth[l, 0], i_depth[l, 1],
                   i_n, 0, 0, cx, cy, cz)
        n_cand = _instance_candidates(o, d, l, basis, i_frame, i_offsets, i_counts, i_ids, i_stamps, generation,
                                      inst_depth, inst_inv, inst_proto, p_box, t_lo, t_hi, mark, seen, cand_t, cand_m)
    n_hits = 0
    # the grids in turn: 0 the static one, 1 the dynamic one, 2 + k the k-th mover's own field
    for job in range(2 + n_cand):
        wo, wd, lw, inst = o, d, l, -1
        if job == 0:
            if s_tris.shape[0] == 0 or not _box_window(o, d, inv_d, s_box, t_lo, t_hi):
                continue
            frame = (s_origin[l, 0], s_origin[l, 1], s_inv[l, 0], s_inv[l, 1], s_depth[l, 0], s_depth[l, 1],
                     n, 0, 0, cx, cy, cz)
        elif job == 1:
            if d_tris.shape[0] == 0 or not _box_window(o, d, inv_d, d_box, t_lo, t_hi):
                continue
            frame = (d_origin[l, 0], d_origin[l, 1], d_inv[l, 0], d_inv[l, 1], d_depth[l, 0], d_depth[l, 1],
                     d_n, 0, 0, cx, cy, cz)
        else:
            inst = cand_m[job - 2]
            wo = map_point(inst_inv, inst, o[0], o[1], o[2])
            wd = map_vector(inst_inv, inst, d[0], d[1], d[2])
            p = inst_proto[inst]
            lw = nearest_direction(wd[0], wd[1], wd[2], grid, cell_offsets, cell_items, vectors)
            row = p * L + lw
            frame = (p_frame[row, 0], p_frame[row, 1], p_frame[row, 2], p_frame[row, 3], p_frame[row, 4],
                     p_frame[row, 5], p_n[p], 0, p_tile_base[p], p_centre[p, 0], p_centre[p, 1], p_centre[p, 2])
        n_hits = _walk_all(wo, wd, lw, basis, frame, job != 1, s_tiles, s_words, s_ids, s_tris, d_offsets, d_counts,
                           d_stamps, d_ids, d_tris, generation, names, inst, t_lo, t_hi,
                           h_t, h_mesh, h_prim, h_tri, h_inst, n_hits)
        if n_hits < 0:
            return -1
    return n_hits


@nb.njit(parallel=True, cache=True)
def trace_all(origins, dirs, t_min, t_max, ray_dir, basis, centre, n, lookup, static, dynamic, instances, names,
              write, counts, starts, out_t, out_mesh, out_prim, out_uv, kept, n_threads):
    """Every hit in [t_min[r], t_max[r]] of every ray r.

    write=False: their number into counts[r]; a ray with at most K hits (K: the second
    dimension of ``kept``'s arrays, 0 for none) also keeps them there, as the write pass
    would write them. write=True: ray r's hits, sorted by (t, mesh, face), into rows starts[r]
    .. starts[r] + counts[r] - 1 of out_t, out_mesh, out_prim, out_uv (uv as cast_rays gives
    it): copied from ``kept`` where they were kept, else walked again. ``names``: (stored
    triangles' mesh and face, dynamic ones', instances' mesh); ``kept``: (t, mesh, face, uv)
    of shapes (N, K), (N, K), (N, K), (N, K, 2).

    The parallel loop runs over blocks of RAY_BLOCK rays, each a plain call: its arguments'
    reference counts, which the threads share, change once a block, not once a ray (and numba's
    parallel array analysis need not see the inlined walk), dealt to n_threads threads by
    traversal.block_order."""
    n_rays = origins.shape[0]
    n_blocks = (n_rays + RAY_BLOCK - 1) // RAY_BLOCK
    order = block_order(n_blocks, n_threads)
    for slot in nb.prange(n_blocks):
        blk = order[slot]
        _trace_block(blk * RAY_BLOCK, min(n_rays, (blk + 1) * RAY_BLOCK), origins, dirs, t_min, t_max, ray_dir,
                     basis, centre, n, lookup, static, dynamic, instances, names, write, counts, starts, out_t,
                     out_mesh, out_prim, out_uv, kept)


@nb.njit(cache=True)
def _trace_block(r0, r1, origins, dirs, t_min, t_max, ray_dir, basis, centre, n, lookup, static, dynamic, instances,
                 names, write, counts, starts, out_t, out_mesh, out_prim, out_uv, kept):
    """trace_all for rays r0 .. r1 - 1, with a scratch of their own."""
    s_tris = static[7]
    d_tris = dynamic[10]
    inst_inv = instances[10]
    inst_sign = instances[11]
    k_t, k_mesh, k_prim, k_uv = kept
    n_kept = k_t.shape[1]
    n_store = s_tris.shape[0]
    n_inst = inst_sign.shape[0]
    seen = np.full(max(n_inst, 1), -1, np.int64)
    cand_t = np.empty(max(n_inst, 1))
    cand_m = np.empty(max(n_inst, 1), np.int64)
    cap = FIRST_CAPACITY
    h_t = np.empty(cap)
    h_mesh = np.empty(cap, np.int64)
    h_prim = np.empty(cap, np.int64)
    h_tri = np.empty(cap, np.int64)
    h_inst = np.empty(cap, np.int64)
    mark = 0
    for r in range(r0, r1):
        if write and counts[r] <= n_kept:
            at = starts[r]
            for k in range(counts[r]):
                out_t[at + k] = k_t[r, k]
                out_mesh[at + k] = k_mesh[r, k]
                out_prim[at + k] = k_prim[r, k]
                out_uv[at + k, 0] = k_uv[r, k, 0]
                out_uv[at + k, 1] = k_uv[r, k, 1]
            continue
        o = (origins[r, 0], origins[r, 1], origins[r, 2])
        d = (dirs[r, 0], dirs[r, 1], dirs[r, 2])
        while True:
            mark += 1
            n_hits = _ray_hits(o, d, ray_dir[r], t_min[r], t_max[r], basis, centre, n, lookup, static, dynamic,
                               instances, names, mark, seen, cand_t, cand_m, h_t, h_mesh, h_prim, h_tri, h_inst)
            if n_hits >= 0:
                break
            cap *= 2
            h_t = np.empty(cap)
            h_mesh = np.empty(cap, np.int64)
            h_prim = np.empty(cap, np.int64)
            h_tri = np.empty(cap, np.int64)
            h_inst = np.empty(cap, np.int64)
        if not write:
            counts[r] = n_hits
            if n_hits > n_kept:
                continue
        for k in range(n_hits):
            i = h_tri[k]
            m = h_inst[k]
            if m >= 0:
                u, v, _, _, _ = _mover_surface(s_tris, inst_inv, inst_sign, m, i, o, d, h_t[k])
            else:
                u, v, _, _, _ = world_surface(s_tris, d_tris, n_store, i, o, d, h_t[k])
            if write:
                at = starts[r] + k
                out_t[at] = h_t[k]
                out_mesh[at] = h_mesh[k]
                out_prim[at] = h_prim[k]
                out_uv[at, 0] = u
                out_uv[at, 1] = v
            else:
                k_t[r, k] = h_t[k]
                k_mesh[r, k] = h_mesh[k]
                k_prim[r, k] = h_prim[k]
                k_uv[r, k, 0] = u
                k_uv[r, k, 1] = v
