"""Brute force: every ray against every triangle, float64. The yardstick of every test.

A scene's geometry is taken as a field holds it (``scene_geometry``): static meshes and re-tiled
movers as world triangles; a rigid mover held as an instance as its own triangles, met by the
ray mapped into its frame (``geometry.map_ray_into``, the arithmetic the traversal uses), as in
Embree's and every two-level ray tracer's instances.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ._linalg import world_to_local
from ._validate import as_rays
from .geometry import barycentric, intersect_sheared, map_ray_into, normal_to_world, ray_shear, unit_normal
from .hits import Intersections, RayHits
from .scene import MOVERS


@dataclass
class SceneGeometry:
    """Triangles as a field with ``movers`` holds them."""

    tris: np.ndarray          # (T, 3, 3) world triangles (static meshes, re-tiled movers)
    mesh_of: np.ndarray       # (T,) mesh id
    prim_of: np.ndarray       # (T,) face index
    inst_mesh: np.ndarray     # (M,) mesh id of each instance
    inst_tris: np.ndarray     # (K, 3, 3) the instances' own triangles, instance after instance
    inst_prim: np.ndarray     # (K,) face index
    inst_start: np.ndarray    # (M + 1,) where each instance's triangles begin in inst_tris
    inst_inv: np.ndarray      # (M, 3, 4) world-to-local map of each instance
    inst_sign: np.ndarray     # (M,) sign of each pose's determinant


def scene_geometry(scene, movers: str = "instanced") -> SceneGeometry:
    if movers not in MOVERS:
        raise ValueError(f"movers: expected one of {MOVERS}, got {movers!r}")
    meshes = scene.meshes
    inst = [i for i, m in enumerate(meshes) if movers == "instanced" and m.rigid_mover]
    world = [i for i, m in enumerate(meshes) if i not in set(inst)]
    tris, mesh_of, prim_of = scene.triangles_of(world)
    poses = np.stack([meshes[i].pose for i in inst]) if inst else np.zeros((0, 4, 4))
    local = [np.ascontiguousarray(meshes[i].vertices[meshes[i].faces], np.float64) for i in inst]
    return SceneGeometry(
        tris=tris, mesh_of=mesh_of, prim_of=prim_of, inst_mesh=np.array(inst, np.int64),
        inst_tris=np.ascontiguousarray(np.concatenate(local)) if inst else np.zeros((0, 3, 3)),
        inst_prim=np.concatenate([np.arange(len(x)) for x in local]).astype(np.int64) if inst else np.zeros(0, np.int64),
        inst_start=np.concatenate([[0], np.cumsum([len(x) for x in local])]).astype(np.int64),
        inst_inv=world_to_local(poses) if inst else np.zeros((0, 3, 4)),
        inst_sign=np.sign(np.linalg.det(poses[:, :3, :3])) if inst else np.zeros(0))


def _geometry(scene_or_tris, movers: str) -> SceneGeometry:
    """scene_geometry of a Scene, or a (T, 3, 3) array of triangles as mesh 0."""
    if hasattr(scene_or_tris, "meshes"):
        return scene_geometry(scene_or_tris, movers)
    tris = np.ascontiguousarray(scene_or_tris, dtype=np.float64).reshape(-1, 3, 3)
    return SceneGeometry(tris, np.zeros(len(tris), np.int64), np.arange(len(tris), dtype=np.int64),
                         np.zeros(0, np.int64), np.zeros((0, 3, 3)), np.zeros(0, np.int64), np.zeros(1, np.int64),
                         np.zeros((0, 3, 4)), np.zeros(0))


@nb.njit(parallel=True, cache=True)
def _closest_all(tris, inst_tris, inst_start, inst_inv, origins, dirs, t_lo, t_hi, out_t, out_tri, out_inst,
                 out_uv):
    """Closest hit of every ray over the world triangles, then every instance's own triangles
    with the ray in its frame; out_tri indexes tris (out_inst = -1) or inst_tris."""
    for r in nb.prange(origins.shape[0]):
        o = origins[r].copy()
        d = dirs[r].copy()
        lo_o = np.empty(3)
        lo_d = np.empty(3)
        kx, ky, kz, sx, sy, sz = ray_shear(d[0], d[1], d[2])
        best = np.inf
        best_i = -1
        best_m = -1
        hi = t_hi[r]
        for i in range(tris.shape[0]):
            t, u, v = intersect_sheared(o, kx, ky, kz, sx, sy, sz, tris, i, t_lo[r], hi)
            if t < best:
                best, best_i = t, i
                hi = t
        for m in range(inst_start.shape[0] - 1):
            map_ray_into(inst_inv, m, o[0], o[1], o[2], d[0], d[1], d[2], lo_o, lo_d)
            kx, ky, kz, sx, sy, sz = ray_shear(lo_d[0], lo_d[1], lo_d[2])
            for i in range(inst_start[m], inst_start[m + 1]):
                t, u, v = intersect_sheared(lo_o, kx, ky, kz, sx, sy, sz, inst_tris, i, t_lo[r], hi)
                if t < best:
                    best, best_i, best_m = t, i, m
                    hi = t
        bu = 0.0
        bv = 0.0
        if best_m >= 0:
            map_ray_into(inst_inv, best_m, o[0], o[1], o[2], d[0], d[1], d[2], lo_o, lo_d)
            bu, bv = barycentric(inst_tris, best_i, lo_o, lo_d, best)
        elif best_i >= 0:
            bu, bv = barycentric(tris, best_i, o, d, best)
        out_t[r] = best
        out_tri[r] = best_i
        out_inst[r] = best_m
        out_uv[r, 0] = bu
        out_uv[r, 1] = bv


@nb.njit(cache=True)
def _normals(tris, inst_tris, inst_inv, inst_sign, tri_idx, inst_idx, out):
    for r in range(tri_idx.shape[0]):
        k = tri_idx[r]
        m = inst_idx[r]
        if k >= 0 and m >= 0:
            nx, ny, nz = unit_normal(inst_tris, k)
            out[r, 0], out[r, 1], out[r, 2] = normal_to_world(inst_inv, m, inst_sign[m], nx, ny, nz)
        elif k >= 0:
            out[r, 0], out[r, 1], out[r, 2] = unit_normal(tris, k)


def cast_rays_bruteforce(scene_or_tris, origins, directions, t_min=0.0, t_max=np.inf,
                         movers: str = "instanced") -> RayHits:
    """Closest hit of each ray against every triangle of a Scene (current poses; rigid movers
    as instances with ``movers="instanced"``, as a field holds them) or a (T,3,3) array."""
    o, d, lo, hi = as_rays(origins, directions, t_min, t_max)
    g = _geometry(scene_or_tris, movers)
    n = len(o)
    t = np.full(n, np.inf)
    tri_idx = np.full(n, -1, np.int64)
    inst_idx = np.full(n, -1, np.int64)
    uv = np.zeros((n, 2))
    if (len(g.tris) or len(g.inst_tris)) and n:
        _closest_all(g.tris, g.inst_tris, g.inst_start, g.inst_inv, o, d, lo, hi, t, tri_idx, inst_idx, uv)
    normal = np.zeros((n, 3))
    _normals(g.tris, g.inst_tris, g.inst_inv, g.inst_sign, tri_idx, inst_idx, normal)
    hit = tri_idx >= 0
    in_inst = inst_idx >= 0
    k = np.maximum(tri_idx, 0)
    mesh_id = np.full(n, -1, np.int64)
    prim_id = np.full(n, -1, np.int64)
    w = hit & ~in_inst
    mesh_id[w], prim_id[w] = g.mesh_of[k[w]], g.prim_of[k[w]]
    mesh_id[in_inst] = g.inst_mesh[inst_idx[in_inst]]
    prim_id[in_inst] = g.inst_prim[k[in_inst]]
    uv = np.where(hit[:, None], uv, 0.0)
    return RayHits(t=t, mesh_id=mesh_id, prim_id=prim_id, uv=uv, normal=normal)


@nb.njit(parallel=True, cache=True)
def _every_hit(tris, mesh_of, prim_of, inst_tris, inst_prim, inst_start, inst_inv, inst_mesh, origins, dirs, t_lo,
               t_hi, write, counts, starts, out_t, out_mesh, out_prim, out_uv):
    """Every hit in [t_lo[r], t_hi[r]] of every ray r over the world triangles and every
    instance's own: counts[r] (write=False), or the hits at rows starts[r].. (write=True), in
    the order tested."""
    for r in nb.prange(origins.shape[0]):
        o = origins[r].copy()
        d = dirs[r].copy()
        lo_o = np.empty(3)
        lo_d = np.empty(3)
        k = starts[r]
        c = 0
        # the world triangles (m = -1, the ray as it is), then each instance's own (the ray
        # mapped into its frame)
        for m in range(-1, inst_start.shape[0] - 1):
            if m < 0:
                src, a, b = tris, 0, tris.shape[0]
                lo_o[:] = o
                lo_d[:] = d
            else:
                src, a, b = inst_tris, inst_start[m], inst_start[m + 1]
                map_ray_into(inst_inv, m, o[0], o[1], o[2], d[0], d[1], d[2], lo_o, lo_d)
            kx, ky, kz, sx, sy, sz = ray_shear(lo_d[0], lo_d[1], lo_d[2])
            for i in range(a, b):
                t, u, v = intersect_sheared(lo_o, kx, ky, kz, sx, sy, sz, src, i, t_lo[r], t_hi[r])
                if t < np.inf:
                    if write:
                        out_t[k + c] = t
                        out_mesh[k + c] = mesh_of[i] if m < 0 else inst_mesh[m]
                        out_prim[k + c] = prim_of[i] if m < 0 else inst_prim[i]
                        out_uv[k + c, 0], out_uv[k + c, 1] = barycentric(src, i, lo_o, lo_d, t)
                    c += 1
        if not write:
            counts[r] = c


def list_intersections_bruteforce(scene_or_tris, origins, directions, t_min=0.0, t_max=np.inf,
                                  movers: str = "instanced") -> Intersections:
    """Every hit in [t_min, t_max] of each ray against every triangle (as cast_rays_bruteforce
    takes the scene), sorted along each ray by (t, mesh_id, prim_id): what a field's
    list_intersections must answer."""
    o, d, lo, hi = as_rays(origins, directions, t_min, t_max)
    g = _geometry(scene_or_tris, movers)
    n = len(o)
    counts = np.zeros(n, np.int64)
    args = (g.tris, g.mesh_of, g.prim_of, g.inst_tris, g.inst_prim, g.inst_start, g.inst_inv, g.inst_mesh, o, d, lo, hi)
    _every_hit(*args, False, counts, counts, np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))
    splits = np.zeros(n + 1, np.int64)
    np.cumsum(counts, out=splits[1:])
    h = int(splits[-1])
    t, mesh, prim, uv = np.empty(h), np.empty(h, np.int64), np.empty(h, np.int64), np.empty((h, 2))
    _every_hit(*args, True, counts, splits[:-1].copy(), t, mesh, prim, uv)
    ray_ids = np.repeat(np.arange(n, dtype=np.int64), counts)
    order = np.lexsort((prim, mesh, t, ray_ids))
    return Intersections(ray_splits=splits, ray_ids=ray_ids, t=t[order], mesh_id=mesh[order], prim_id=prim[order],
                         uv=uv[order], shape=(n,))


def count_intersections_bruteforce(scene_or_tris, origins, directions, t_min=0.0, t_max=np.inf,
                                   movers: str = "instanced") -> np.ndarray:
    """How many triangles each ray hits in [t_min, t_max], testing every one."""
    o, d, lo, hi = as_rays(origins, directions, t_min, t_max)
    g = _geometry(scene_or_tris, movers)
    counts = np.zeros(len(o), np.int64)
    _every_hit(g.tris, g.mesh_of, g.prim_of, g.inst_tris, g.inst_prim, g.inst_start, g.inst_inv, g.inst_mesh, o, d,
               lo, hi, False, counts, counts, np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64),
               np.zeros((0, 2)))
    return counts
