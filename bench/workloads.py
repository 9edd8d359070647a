"""The ray workloads every engine gets (the same arrays, in the same run).

* ``primary``: one ray per pixel of the scene's pinhole camera, closest hit, t in [0, inf).
* ``shadow``: from every primary hit to the scene's point light, occlusion, t_max = distance.
* ``ao``: 8 (``ao_per_hit``) cosine-weighted hemisphere rays per primary hit, occlusion,
  t_max = 0.1 x scene size (the diagonal of its bounds).

Secondary rays start at the hit point pushed off the surface by 1e-4 x scene size along the
normal facing the camera ray, so no engine re-hits the surface it starts on. The primary hits
that seed them come from a reference engine (Open3D when it imports, else vlfgl's CPU backend);
every engine then answers exactly these rays.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OFFSET = 1e-4     # x scene size
AO_RANGE = 0.1    # x scene size


@dataclass
class Workload:
    name: str              # primary / shadow / ao
    kind: str              # "closest" or "occlusion"
    o: np.ndarray
    d: np.ndarray
    t_max: np.ndarray      # (N,) float64

    def __len__(self):
        return len(self.o)

    def subset(self, k: int, seed: int = 0) -> "Workload":
        """k rays picked evenly (deterministically) from the workload."""
        if k is None or k >= len(self):
            return self
        idx = np.linspace(0, len(self) - 1, k).astype(np.int64)
        return Workload(self.name, self.kind, self.o[idx], self.d[idx], self.t_max[idx])


def primary(camera) -> Workload:
    o, d = camera.rays()
    return Workload("primary", "closest", o, d, np.full(len(o), np.inf))


def _facing_normals(tris, tri_idx, d):
    p = tris[tri_idx]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    flip = np.einsum("ij,ij->i", n, d) > 0
    n[flip] *= -1
    return n


def secondary(prim: Workload, t: np.ndarray, tri_idx: np.ndarray, tris: np.ndarray,
              light: np.ndarray, size: float, ao_per_hit: int = 8, seed: int = 1):
    """(shadow, ao) workloads from the primary hits (t, global triangle index into ``tris``)."""
    hit = np.isfinite(t) & (tri_idx >= 0)
    o, d = prim.o[hit], prim.d[hit]
    p = o + t[hit, None] * d
    n = _facing_normals(tris, tri_idx[hit], d)
    start = p + n * (OFFSET * size)
    to_light = np.asarray(light, float) - start
    dist = np.linalg.norm(to_light, axis=1)
    shadow = Workload("shadow", "occlusion", start, to_light / dist[:, None], dist)

    rng = np.random.default_rng(seed)
    m = len(start)
    k = ao_per_hit
    # cosine-weighted hemisphere about n: a disc sample lifted onto the hemisphere
    r1, r2 = rng.random((m, k)), rng.random((m, k))
    phi = 2 * np.pi * r1
    sr = np.sqrt(r2)
    local = np.stack([sr * np.cos(phi), sr * np.sin(phi), np.sqrt(np.maximum(0.0, 1 - r2))], -1)
    a = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    tx = np.cross(n, a)
    tx /= np.linalg.norm(tx, axis=1, keepdims=True)
    ty = np.cross(n, tx)
    dirs = (local[..., :1] * tx[:, None] + local[..., 1:2] * ty[:, None] + local[..., 2:] * n[:, None])
    dirs = dirs.reshape(-1, 3)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    ao = Workload("ao", "occlusion", np.repeat(start, k, axis=0), dirs,
                  np.full(m * k, AO_RANGE * size))
    return shadow, ao
