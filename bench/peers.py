"""Ray engines behind one small interface, so every engine gets the same rays.

An engine is built from a list of world-space ``(vertices, faces)`` meshes (``build``), then
answers ``cast(o, d)`` -> dict(t=..., tri=...) (closest hit; ``t`` may be None where the engine
gives only the triangle) and ``occluded(o, d, t_max)`` -> bool per ray, with ``t_max`` per ray
(``d`` is unit length; t is in units of d). ``max_rays`` says how many rays it is given per
workload (None: all; the slow engines get a fixed subset and their rays/s is per ray measured).

Engines: vlfgl (backend gl / cpu), Open3D RaycastingScene, trimesh + embreex, trimesh's own
ray_triangle intersector, a numpy brute force (float64 Moller-Trumbore, tiny scenes only).
"""
from __future__ import annotations

import abc

import gc
import time

import numpy as np

from .common import jsonable as _jsonable
from .scenes import merged


class Engine(abc.ABC):
    """One ray caster behind the interface every workload calls."""

    name = "engine"
    max_rays: int | None = None
    max_triangles: int | None = None      # larger scenes are skipped
    available = True

    @abc.abstractmethod
    def build(self, meshes, bench_scene=None) -> float:
        """Build the acceleration structure; return the seconds it took."""

    @abc.abstractmethod
    def cast(self, o, d) -> dict:
        """Closest hits: a dict with at least 't' (inf on a miss)."""

    @abc.abstractmethod
    def occluded(self, o, d, t_max) -> np.ndarray:
        """(N,) bool: any hit with t in [0, t_max]."""

    def close(self) -> None:
        pass


# -- vlfgl --------------------------------------------------------------------------------------------


_compiled = set()


def _compile_once(backend: str, scene) -> None:
    """Build (and drop) a tiny field of the same kind first, once per backend and process, so
    that no timed build includes numba's compilation or GL program linking (with cold numba
    caches that took seconds: a room build measured 8.8 s instead of 0.7)."""
    import vlfgl

    key = (backend, any(m.dynamic for m in scene.meshes))
    if key in _compiled:
        return
    tiny = vlfgl.Scene()
    tiny.add((np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]), np.array([[0, 1, 2], [0, 1, 3]])))
    if key[1]:
        tiny.add((np.array([[0.0, 0, 0], [0.5, 0, 0], [0, 0.5, 0]]), np.array([[0, 1, 2]])), dynamic=True)
    with vlfgl.VisibilityField(tiny, level=1, resolution=4, backend=backend) as f:
        f.update()
        f.cast_rays(np.array([[0.2, 0.2, -1.0]]), np.array([[0.0, 0.0, 1.0]]))
        f.occluded(np.array([[0.2, 0.2, -1.0]]), np.array([[0.0, 0.0, 1.0]]))
    _compiled.add(key)


class VlfglEngine(Engine):
    def __init__(self, backend="gl", level=3, resolution="auto"):
        self.backend, self.level, self.resolution = backend, level, resolution
        self.name = f"vlfgl-{backend}"
        self.field = None
        self.build_stats = {}

    def build(self, meshes, bench_scene=None) -> float:
        import vlfgl

        if bench_scene is None:           # peers-style input: one static mesh
            scene = vlfgl.Scene()
            scene.add(merged(meshes))
        else:
            scene = bench_scene.scene
        _compile_once(self.backend, scene)
        t0 = time.perf_counter()
        self.field = vlfgl.VisibilityField(scene, level=self.level, resolution=self.resolution,
                                           backend=self.backend)
        dt = time.perf_counter() - t0
        # stats()["gl_last_pass"] is the static pass only until the first update(): keep it now
        self.build_stats = _jsonable(self.field.stats())
        return dt

    def warm_up(self, o, d):
        k = min(len(o), 2048)
        self.field.cast_rays(o[:k], d[:k])
        self.field.occluded(o[:k], d[:k], t_max=np.full(k, 1.0))

    def cast(self, o, d) -> dict:
        h = self.field.cast_rays(o, d)
        return {"t": h.t, "tri": h.prim_id, "mesh": h.mesh_id}

    def occluded(self, o, d, t_max) -> np.ndarray:
        return self.field.occluded(o, d, t_max=t_max)

    def close(self):
        if self.field is not None:
            self.field.close()
        self.field = None
        gc.collect()


# -- Open3D ---------------------------------------------------------------------------------------------


class Open3DEngine(Engine):
    name = "open3d"

    def __init__(self):
        try:
            import open3d  # noqa: F401
        except Exception as e:     # missing libusb and the like
            self.available = False
            self.why = f"open3d does not import: {e}"
        self.scene = None

    def build(self, meshes, bench_scene=None) -> float:
        import open3d as o3d

        v, f = merged(meshes)
        v32, f32 = v.astype(np.float32), f.astype(np.uint32)
        t0 = time.perf_counter()
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(v32), o3d.core.Tensor(f32))
        # the BVH is committed lazily at the first query: include it in the build
        self.scene.cast_rays(o3d.core.Tensor(np.array([[0, 0, 0, 0, 0, 1]], np.float32)))
        return time.perf_counter() - t0

    def cast(self, o, d) -> dict:
        import open3d as o3d

        rays = o3d.core.Tensor(np.hstack([o, d]).astype(np.float32))
        r = self.scene.cast_rays(rays)
        t = r["t_hit"].numpy().astype(np.float64)
        tri = r["primitive_ids"].numpy().astype(np.int64)
        tri[~np.isfinite(t)] = -1
        return {"t": t, "tri": tri, "normal": r["primitive_normals"].numpy(), "uv": r["primitive_uvs"].numpy()}

    def occluded(self, o, d, t_max) -> np.ndarray:
        import open3d as o3d

        t_max = np.broadcast_to(np.asarray(t_max, np.float64), (len(o),))
        if np.all(np.isinf(t_max)):
            rays = np.hstack([o, d]).astype(np.float32)
            return self.scene.test_occlusions(o3d.core.Tensor(rays)).numpy()
        # per-ray t_max: scale each direction by it and ask for t in [0, 1]
        rays = np.hstack([o, d * t_max[:, None]]).astype(np.float32)
        return self.scene.test_occlusions(o3d.core.Tensor(rays), tnear=0.0, tfar=1.0).numpy()

    def close(self):
        self.scene = None
        gc.collect()


# -- trimesh + embreex ---------------------------------------------------------------------------------


class EmbreexEngine(Engine):
    """trimesh.ray.ray_pyembree.RayMeshIntersector: intersects_first for closest hits; for
    occlusion with a per-ray t_max the Embree scene trimesh built is asked directly
    (query='OCCLUDED', dists=t_max), since intersects_any has no t_max."""

    name = "trimesh+embreex"

    def __init__(self):
        try:
            import embreex  # noqa: F401
            from trimesh.ray import ray_pyembree  # noqa: F401
        except Exception as e:
            self.available = False
            self.why = f"embreex does not import: {e}"
        self.inter = None

    def build(self, meshes, bench_scene=None) -> float:
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        v, f = merged(meshes)
        mesh = trimesh.Trimesh(v, f, process=False)
        t0 = time.perf_counter()
        self.inter = RayMeshIntersector(mesh)
        self.inter._scene                       # the cached Embree scene: built here
        self.inter.intersects_first(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))
        return time.perf_counter() - t0

    def cast(self, o, d) -> dict:
        return {"t": None, "tri": self.inter.intersects_first(o, d).astype(np.int64)}

    def occluded(self, o, d, t_max) -> np.ndarray:
        w = self.inter._scene
        dists = np.broadcast_to(np.asarray(t_max, np.float64), (len(o),)) * w.scale
        dists = np.minimum(dists, 1e37).astype(np.float32)
        res = w.run(o, d.astype(np.float32), dists=dists, query="OCCLUDED")
        return np.asarray(res) != -1

    def close(self):
        self.inter = None
        gc.collect()


# -- trimesh's own intersector -----------------------------------------------------------------------


class TrimeshTriangleEngine(Engine):
    """trimesh.ray.ray_triangle.RayMeshIntersector (rtree candidates + numpy tests): very slow,
    so it gets a fixed subset of every workload."""

    name = "trimesh-ray_triangle"

    def __init__(self, max_rays=1000):
        self.max_rays = max_rays
        try:
            import rtree  # noqa: F401
        except Exception as e:
            self.available = False
            self.why = f"rtree does not import: {e}"
        self.inter = None

    def build(self, meshes, bench_scene=None) -> float:
        import trimesh
        from trimesh.ray.ray_triangle import RayMeshIntersector

        v, f = merged(meshes)
        self.mesh = trimesh.Trimesh(v, f, process=False)
        t0 = time.perf_counter()
        self.inter = RayMeshIntersector(self.mesh)
        self.mesh.triangles_tree                 # the rtree: built here
        return time.perf_counter() - t0

    def _first(self, o, d):
        tri, ray, loc = self.inter.intersects_id(o, d, multiple_hits=False, return_locations=True)
        t = np.full(len(o), np.inf)
        best = np.full(len(o), -1, np.int64)
        if len(ray):
            t[ray] = np.linalg.norm(loc - o[ray], axis=1) / np.linalg.norm(d[ray], axis=1)
            best[ray] = tri
        return t, best

    def cast(self, o, d) -> dict:
        t, tri = self._first(o, d)
        return {"t": t, "tri": tri}

    def occluded(self, o, d, t_max) -> np.ndarray:
        t, _ = self._first(o, d)
        return t <= np.broadcast_to(t_max, t.shape)

    def close(self):
        self.inter = None
        self.mesh = None
        gc.collect()


# -- numpy brute force ----------------------------------------------------------------------------------


def bruteforce_numpy(tris: np.ndarray, o: np.ndarray, d: np.ndarray, t_max=np.inf,
                     work: int = 1 << 21):
    """Closest hit of every ray against every triangle (float64 Moller-Trumbore, numpy).

    Returns (t, tri) with t = inf, tri = -1 on a miss. ``work`` bounds rays x triangles per chunk.
    """
    n = len(o)
    t_max = np.broadcast_to(np.asarray(t_max, np.float64), (n,))
    p0 = tris[:, 0]
    e1 = tris[:, 1] - p0
    e2 = tris[:, 2] - p0
    out_t = np.full(n, np.inf)
    out_i = np.full(n, -1, np.int64)
    step = max(1, work // max(1, len(tris)))
    for a in range(0, n, step):
        b = min(n, a + step)
        dd = d[a:b, None, :]
        pv = np.cross(dd, e2[None])                              # (R, T, 3)
        det = np.einsum("rtk,tk->rt", pv, e1)
        ok = np.abs(det) > 1e-300
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = o[a:b, None, :] - p0[None]
        u = np.einsum("rtk,rtk->rt", tv, pv) * inv
        qv = np.cross(tv, e1[None])
        v = np.einsum("rk,rtk->rt", d[a:b], qv) * inv
        t = np.einsum("rtk,tk->rt", qv, e2) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= t_max[a:b, None])
        t = np.where(hit, t, np.inf)
        i = np.argmin(t, axis=1)
        out_t[a:b] = t[np.arange(b - a), i]
        out_i[a:b] = np.where(np.isfinite(out_t[a:b]), i, -1)
    return out_t, out_i


class NumpyBruteForce(Engine):
    name = "numpy-bruteforce"

    def __init__(self, max_rays=128, max_triangles=30_000):
        self.max_rays, self.max_triangles = max_rays, max_triangles

    def build(self, meshes, bench_scene=None) -> float:
        v, f = merged(meshes)
        t0 = time.perf_counter()
        self.tris = np.ascontiguousarray(v[f])
        return time.perf_counter() - t0

    def cast(self, o, d) -> dict:
        t, tri = bruteforce_numpy(self.tris, o, d)
        return {"t": t, "tri": tri}

    def occluded(self, o, d, t_max) -> np.ndarray:
        t, _ = bruteforce_numpy(self.tris, o, d, t_max)
        return np.isfinite(t)

    def close(self):
        self.tris = None
