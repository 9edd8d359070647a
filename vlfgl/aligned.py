"""The aligned path: a batch of rays along one stored direction, each searched in its one tile.

A ray parallel to its stored direction v projects onto v's grid as a point: it stays in the tile
its origin projects into. A batch whose rays all share one direction (a sun's shadow rays, an
orthographic view's), stored by the field to rounding, is traced here: the direction's numbers
(the watertight test's shear, the ray's course in the grid's frame and along the beam, the
slabs' reciprocals) are worked out once for the batch, and each ray goes from its projected
origin to its tile's ordered list (traversal._ordered_tile, the walk's own search: binary search
to the origin's depth, then the entries in depth order with early exit). No DDA, no movers, no
dynamic grid: the field sends such batches here only while it holds static triangles alone.

Exact as the walk is, by being the walk's first step to the bit: the same projection, slabs and
tile, the same window in it. A ray whose window would reach past its tile's borders (an origin
within rounding of one, or a direction whose rounding drifts it across over a long window) is
flagged and left for the walk (the field traces the flagged rays through traversal.trace). This
module knows nothing of OpenGL.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .frames import project_point_in
from .geometry import ray_shear
from .lists import Q_MAX
from .pencil_cells import world_surface
from .traversal import RAY_BLOCK, WALK_EPS, _box_window, _border_t, _dda_start, _ordered_tile, _slab, _write_answer

# A direction counts as aligned with its stored one when its course across the grid's tiles is
# below this fraction of its course along the beam (a stored direction given back, or scaled,
# has rounding's share there and no more). Anything larger still traces exactly here, but its
# rays cross tile borders over long windows and go to the walk.
ALIGNED_SLOPE = 1e-12


def is_aligned(d, l: int, basis: np.ndarray) -> bool:
    """Is direction d (3,) parallel to stored direction l, to rounding (ALIGNED_SLOPE)?"""
    across = np.abs(basis[l, :2] @ d)
    along = abs(float(basis[l, 2] @ d))
    return bool(along > 0.0 and across.max() <= ALIGNED_SLOPE * along)


@nb.njit(parallel=True, cache=True)
def trace_aligned(origins, d, t_min, t_max, any_hit, l, basis, centre, static, walk, out, left):
    """Closest hit (any_hit=False) or occlusion for rays origins[r] + t d, d along stored
    direction l, through the static triangles alone, walked in ``walk``'s grid of l (a
    traversal.StaticWalk); ``static``: traversal.StaticGrid, ``out``: traversal.Answers.
    left[r] = True for a ray whose window reaches past its tile (its answers not written:
    the walk's to give)."""
    s_box, _, _, _, s_tiles, s_ids, s_words, s_tris = static
    w_origin, w_inv, w_depth, w_n, w_base = walk
    out_t, out_tri, out_inst, out_uv, out_normal, out_occluded = out
    shear = ray_shear(d[0], d[1], d[2])
    kx, ky, kz = shear[0], shear[1], shear[2]
    inv_d = (1.0 / d[0] if d[0] != 0.0 else 0.0, 1.0 / d[1] if d[1] != 0.0 else 0.0,
             1.0 / d[2] if d[2] != 0.0 else 0.0)
    cx, cy, cz = centre[0], centre[1], centre[2]
    u0, w0, inv_du, inv_dw, s_lo, s_hi = w_origin[l, 0], w_origin[l, 1], w_inv[l, 0], w_inv[l, 1], w_depth[l, 0], w_depth[l, 1]
    n = w_n[l]
    tile_base = w_base[l]
    n_static = s_tris.shape[0]
    # the direction's numbers, as _walk works them out for each ray
    dx = (basis[l, 0, 0] * d[0] + basis[l, 0, 1] * d[1] + basis[l, 0, 2] * d[2]) * inv_du
    dy = (basis[l, 1, 0] * d[0] + basis[l, 1, 1] * d[1] + basis[l, 1, 2] * d[2]) * inv_dw
    dsd = basis[l, 2, 0] * d[0] + basis[l, 2, 1] * d[1] + basis[l, 2, 2] * d[2]
    span = s_hi - s_lo
    pad_s = 1e-9 * span + 1e-300
    qscale = Q_MAX / span if span > 0.0 else 0.0
    q_slope = dsd * qscale
    inv_dx, inv_dy, pad_t, _, _, _, _ = _dda_start(0.0, 0.0, dx, dy, 0.0, n)
    n_rays = origins.shape[0]
    # blocks of rays, as trace takes them: a prange straight over the rays, with the inlined
    # search inside it, lost the stores of the occlusion flags under numba 0.68
    for blk in nb.prange((n_rays + RAY_BLOCK - 1) // RAY_BLOCK):
        for r in range(blk * RAY_BLOCK, min(n_rays, (blk + 1) * RAY_BLOCK)):
            o = origins[r]
            t_lo = t_min[r]
            best_t = t_max[r]
            best_i = -1
            best_u = 0.0
            best_v = 0.0
            hit = False
            leaves = False
            if n_static > 0 and _box_window(o, d, inv_d, s_box, t_lo, best_t):
                x0, y0, s0 = project_point_in(basis, cx, cy, cz, u0, w0, inv_du, inv_dw, l, o)
                ta, tb = _slab(x0, dx, -WALK_EPS, n + WALK_EPS, t_lo, best_t)
                ta, tb = _slab(y0, dy, -WALK_EPS, n + WALK_EPS, ta, tb)
                ta, tb = _slab(s0, dsd, s_lo - pad_s, s_hi + pad_s, ta, tb)
                if ta <= tb:
                    # the walk's first tile and its window there (t_cur = ta); the walk would step
                    # on only if the ray left that tile before tb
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
                            best_t, best_i, best_u, best_v, found = _ordered_tile(
                                s_tiles, s_words, s_ids, s_tris, tile_base + (l * n + j) * n + i, i, j, x0, y0, dx, dy,
                                dsd, (s0 - s_lo) * qscale, q_slope, c0, c1, o[kx], o[ky], o[kz], shear, 0, t_lo,
                                best_t, best_i, best_u, best_v, any_hit)
                            hit = hit or found
            left[r] = leaves
            if leaves:
                pass
            elif any_hit:
                out_occluded[r] = hit
            else:
                nx = ny = nz = 0.0
                if hit:
                    best_u, best_v, nx, ny, nz = world_surface(s_tris, s_tris, n_static, best_i, o, d, best_t)
                _write_answer(out_t, out_tri, out_inst, out_uv, out_normal, r, hit, best_t, best_i, -1, best_u,
                              best_v, nx, ny, nz)
