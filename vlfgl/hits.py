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
