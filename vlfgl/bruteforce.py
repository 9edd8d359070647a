"""Brute force: every ray against every triangle, float64. The yardstick of every test."""
from __future__ import annotations

import numba as nb
import numpy as np

from ._validate import as_rays
from .geometry import barycentric, intersect_sheared, ray_shear, unit_normal
from .hits import RayHits


@nb.njit(parallel=True, cache=True)
def _closest_all(tris, origins, dirs, t_lo, t_hi, out_t, out_tri, out_uv):
    for r in nb.prange(origins.shape[0]):
        o = origins[r]
        kx, ky, kz, sx, sy, sz = ray_shear(dirs[r, 0], dirs[r, 1], dirs[r, 2])
        best = np.inf
        best_i = -1
        bu = 0.0
        bv = 0.0
        hi = t_hi[r]
        for i in range(tris.shape[0]):
            t, u, v = intersect_sheared(o, kx, ky, kz, sx, sy, sz, tris, i, t_lo[r], hi)
            if t < best:
                best, best_i, bu, bv = t, i, u, v
                hi = t
        if best_i >= 0:
            bu, bv = barycentric(tris, best_i, o, dirs[r], best)
        out_t[r] = best
        out_tri[r] = best_i
        out_uv[r, 0] = bu
        out_uv[r, 1] = bv


@nb.njit(cache=True)
def _normals(tris, tri_idx, out):
    for r in range(tri_idx.shape[0]):
        if tri_idx[r] >= 0:
            out[r, 0], out[r, 1], out[r, 2] = unit_normal(tris, tri_idx[r])


def hits_from_triangle_index(tris, mesh_of, prim_of, t, tri_idx, uv) -> RayHits:
    """Turn per-ray (t, global triangle index, uv) into the contract's named arrays."""
    normal = np.zeros((len(t), 3))
    if len(tris):
        _normals(tris, tri_idx, normal)
    hit = tri_idx >= 0
    mesh_id = np.where(hit, mesh_of[np.maximum(tri_idx, 0)] if len(mesh_of) else -1, -1)
    prim_id = np.where(hit, prim_of[np.maximum(tri_idx, 0)] if len(prim_of) else -1, -1)
    uv = np.where(hit[:, None], uv, 0.0)
    return RayHits(t=t, mesh_id=mesh_id.astype(np.int64), prim_id=prim_id.astype(np.int64),
                   uv=uv, normal=normal)


def cast_rays_bruteforce(scene_or_tris, origins, directions, t_min=0.0, t_max=np.inf) -> RayHits:
    """Closest hit of each ray against every triangle of a Scene (current poses) or a (T,3,3) array."""
    o, d, lo, hi = as_rays(origins, directions, t_min, t_max)
    if hasattr(scene_or_tris, "all_triangles"):
        tris, mesh_of, prim_of = scene_or_tris.all_triangles()
    else:
        tris = np.ascontiguousarray(scene_or_tris, dtype=np.float64).reshape(-1, 3, 3)
        mesh_of = np.zeros(len(tris), np.int64)
        prim_of = np.arange(len(tris), dtype=np.int64)
    n = len(o)
    t = np.full(n, np.inf)
    tri_idx = np.full(n, -1, np.int64)
    uv = np.zeros((n, 2))
    if len(tris) and n:
        _closest_all(tris, o, d, lo, hi, t, tri_idx, uv)
    return hits_from_triangle_index(tris, mesh_of, prim_of, t, tri_idx, uv)
