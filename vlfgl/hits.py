"""Named result arrays of a ray query (in the manner of Open3D's RaycastingScene)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(repr=False)
class RayHits:
    # (N,) for a flat batch; for rays given as (..., 3) arrays, shaped (...) (uv (..., 2),
    # normal (..., 3)): an image of rays gives an image of hits
    t: np.ndarray          # (N,) float64, np.inf on a miss
    mesh_id: np.ndarray    # (N,) int64, -1 on a miss
    prim_id: np.ndarray    # (N,) int64, -1 on a miss
    uv: np.ndarray         # (N, 2) float64 barycentric (u, v): hit = (1-u-v) p0 + u p1 + v p2
    normal: np.ndarray     # (N, 3) float64 unit geometric normal (zeros on a miss)

    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        n = int(np.size(self.t))
        hits = int(np.count_nonzero(np.isfinite(self.t)))
        shape = "" if np.ndim(self.t) == 1 else f", shape {tuple(np.shape(self.t))}"
        return f"RayHits({n} rays{shape}, {hits} hit)"

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.t)

    def __getitem__(self, key):
        return {"t": self.t, "mesh_id": self.mesh_id, "prim_id": self.prim_id,
                "uv": self.uv, "normal": self.normal}[key]


@dataclass(repr=False)
class Intersections:
    """Every hit of a batch of rays (list_intersections), as CSR: ray r's hits are rows
    ray_splits[r] .. ray_splits[r + 1] - 1 of the hit arrays, sorted by (t, mesh_id, prim_id).
    For rays given as (..., 3) arrays the rays are numbered in C order of that shape
    (``shape``), as Open3D's list_intersections numbers them."""

    ray_splits: np.ndarray   # (N + 1,) int64
    ray_ids: np.ndarray      # (H,) int64: the ray of each hit
    t: np.ndarray            # (H,) float64
    mesh_id: np.ndarray      # (H,) int64
    prim_id: np.ndarray      # (H,) int64
    uv: np.ndarray           # (H, 2) float64 barycentric (u, v), as RayHits.uv
    shape: tuple = ()        # the rays' batch shape: (N,) for a flat batch

    def __len__(self) -> int:
        return len(self.t)

    @property
    def counts(self) -> np.ndarray:
        """The number of hits of each ray, in the rays' shape."""
        return np.diff(self.ray_splits).reshape(self.shape)

    def of_ray(self, r: int) -> dict:
        """Ray r's hits (r: its flat index), as a dict of arrays."""
        a, b = int(self.ray_splits[r]), int(self.ray_splits[r + 1])
        return {"t": self.t[a:b], "mesh_id": self.mesh_id[a:b], "prim_id": self.prim_id[a:b], "uv": self.uv[a:b]}

    def __getitem__(self, key):
        return {"ray_splits": self.ray_splits, "ray_ids": self.ray_ids, "t": self.t, "mesh_id": self.mesh_id,
                "prim_id": self.prim_id, "uv": self.uv}[key]

    def merge_coincident(self, t_tolerance) -> "Intersections":
        """The same hits less those of a ray that lie within ``t_tolerance`` (in t: a scalar or
        one per ray) of its previous hit on the same mesh: where a ray passes through an edge or
        a vertex, the faces of a mesh that share it are one crossing of its surface (as
        trimesh's and Open3D's multi-hit queries count them). Hits of different meshes are never
        merged (a box resting on a floor has two surfaces there). Of each run the first stays
        (the lowest t, then face)."""
        n_rays = len(self.ray_splits) - 1
        tol = np.asarray(t_tolerance, np.float64).reshape(-1)
        if len(tol) not in (1, n_rays) or not np.all(tol >= 0):
            raise ValueError(f"t_tolerance: expected a scalar or one per ray ({n_rays}), >= 0, "
                             f"got shape {np.shape(t_tolerance)}")
        tol = np.broadcast_to(tol, (n_rays,))
        keep = np.ones(len(self.t), bool)
        if len(self.t) > 1:
            # each ray's hits mesh by mesh, in t order (a stable sort keeps (t, face) within one)
            by_mesh = np.lexsort((self.t, self.mesh_id, self.ray_ids))
            r, m, t = self.ray_ids[by_mesh], self.mesh_id[by_mesh], self.t[by_mesh]
            run = (r[1:] == r[:-1]) & (m[1:] == m[:-1]) & (t[1:] - t[:-1] <= tol[r[1:]])
            keep[by_mesh[1:][run]] = False
        ray_ids = self.ray_ids[keep]
        splits = np.zeros(n_rays + 1, np.int64)
        np.cumsum(np.bincount(ray_ids, minlength=n_rays), out=splits[1:])
        return Intersections(ray_splits=splits, ray_ids=ray_ids, t=self.t[keep], mesh_id=self.mesh_id[keep],
                             prim_id=self.prim_id[keep], uv=self.uv[keep], shape=self.shape)

    def __repr__(self) -> str:
        return f"Intersections({len(self.ray_splits) - 1} rays, {len(self.t)} hits)"
