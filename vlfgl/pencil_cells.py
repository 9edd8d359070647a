"""The query side of a pencil field (pencil.py): which cell of the pencil a ray from its centre
reads, and the search of that cell's ordered entries. The traversal (traversal.trace_movers_from)
runs these after the movers; this module knows nothing of how the lists were built.
"""
from __future__ import annotations

from collections import namedtuple

import numba as nb
import numpy as np

from .geometry import barycentric, intersect_sheared_rel, ray_shear, unit_normal

# The bundles trace_movers_from takes for a pencil (unpacked before its parallel loop).
# Its static lists: the faces (rows e1, e2, e3), windows (u0, v0, cells per unit of u and of v),
# cells a side, whether a cube map, and the CSR (start, triangle of the store, depth bound, and
# the triangle's corners less the centre, in entry order: what the ray's test reads).
PencilLists = namedtuple("PencilLists", "faces win nx ny cube start tri depth q")
# Its dynamic lists: the stamped cells (start, count, stamp) of generation ``generation``, their
# entries (triangle of ``tris``, the field's re-tiled triangles, reported as n_store + index).
PencilDynamic = namedtuple("PencilDynamic", "start count stamp generation tri depth q tris n_store")
@nb.njit(cache=True, inline="always")
def pencil_cell(d0, d1, d2, faces, win, nx, ny, cube):
    """(cell, the ray's depth rate e3.d) of direction d, or (-1, 0) outside the pencil (a camera
    pencil's window; a cube map holds every direction)."""
    if cube:
        a0, a1, a2 = abs(d0), abs(d1), abs(d2)
        if a0 >= a1 and a0 >= a2:
            f = 0 if d0 > 0.0 else 1
            z, x, y = a0, d1, d2
        elif a1 >= a2:
            f = 2 if d1 > 0.0 else 3
            z, x, y = a1, d0, d2
        else:
            f = 4 if d2 > 0.0 else 5
            z, x, y = a2, d0, d1
    else:
        f = 0
        x = faces[0, 0, 0] * d0 + faces[0, 0, 1] * d1 + faces[0, 0, 2] * d2
        y = faces[0, 1, 0] * d0 + faces[0, 1, 1] * d1 + faces[0, 1, 2] * d2
        z = faces[0, 2, 0] * d0 + faces[0, 2, 1] * d1 + faces[0, 2, 2] * d2
        if not z > 0.0:
            return -1, 0.0
    fi = (x / z - win[f, 0]) * win[f, 2]
    fj = (y / z - win[f, 1]) * win[f, 3]
    if cube:
        i = min(max(int(np.floor(fi)), 0), nx - 1)
        j = min(max(int(np.floor(fj)), 0), ny - 1)
    else:
        if not (fi >= 0.0 and fj >= 0.0 and fi < nx and fj < ny):
            return -1, 0.0
        i, j = int(fi), int(fj)
    return (f * ny + j) * nx + i, z


@nb.njit(cache=True, inline="always")
def _search_cell(start_a, start_b, e_tri, e_depth, e_q, kx, ky, kz, sx, sy, sz, rate, t_lo, best_t, any_hit):
    """The nearest hit in [t_lo, best_t] among entries [start_a, start_b) of a cell, nearest
    bound first: (t, triangle or -1, u, v)."""
    best_i = -1
    best_u = 0.0
    best_v = 0.0
    for e in range(start_a, start_b):
        if e_depth[e] > best_t * rate:
            break           # this and every later entry begin deeper than the best hit
        t, u, v = intersect_sheared_rel(e_q, e, kx, ky, kz, sx, sy, sz, t_lo, best_t)
        if t < np.inf:
            best_t, best_i, best_u, best_v = t, e_tri[e], u, v
            if any_hit:
                break
    return best_t, best_i, best_u, best_v


@nb.njit(cache=True, inline="always")
def search_pencil(d, cell, rate, t_lo, best_t, any_hit, s_start, s_tri, s_depth, s_q, d_start, d_count, d_stamp,
                  generation, d_tri, d_depth, d_q, n_store):
    """The nearest hit in [t_lo, best_t] of the ray (direction d, a tuple) in its cell of the
    pencil: the static lists, then the dynamic ones when the cell's stamp is GV (their
    triangles reported as n_store + index; a tie stays with the static one). Returns (t,
    triangle or -1, u, v)."""
    kx, ky, kz, sx, sy, sz = ray_shear(d[0], d[1], d[2])
    best_t, best_i, best_u, best_v = _search_cell(s_start[cell], s_start[cell + 1], s_tri, s_depth, s_q, kx, ky, kz,
                                                  sx, sy, sz, rate, t_lo, best_t, any_hit)
    if not (any_hit and best_i >= 0) and d_stamp.shape[0] > 0 and d_stamp[cell] == generation:
        t, i, u, v = _search_cell(d_start[cell], d_start[cell] + d_count[cell], d_tri, d_depth, d_q, kx, ky, kz, sx,
                                  sy, sz, rate, t_lo, best_t, any_hit)
        if i >= 0 and not (best_i >= 0 and t == best_t):
            best_t, best_i, best_u, best_v = t, n_store + i, u, v
    return best_t, best_i, best_u, best_v


@nb.njit(cache=True, inline="always")
def world_surface(tris, d_tris, n_store, i, o, d, t):
    """(u, v, nx, ny, nz) of the ray (o, d) hitting triangle i (of the store, or n_store + k
    of d_tris) at t."""
    if i < n_store:
        nx, ny, nz = unit_normal(tris, i)
        u, v = barycentric(tris, i, o, d, t)
    else:
        nx, ny, nz = unit_normal(d_tris, i - n_store)
        u, v = barycentric(d_tris, i - n_store, o, d, t)
    return u, v, nx, ny, nz
