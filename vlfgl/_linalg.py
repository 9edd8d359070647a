"""Small dense helpers shared by the scene, frames and cameras."""
from __future__ import annotations

import numpy as np


def transform_rows(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``v @ m.T`` for (N, 3) rows and a 3x3 matrix.

    einsum, because numpy's matmul hands (N, 3) @ (3, 3) to BLAS, whose kernels are slow for an
    output 3 columns wide (GridFrames.fit's product is 3 L columns wide, where BLAS wins;
    bench/README.md has the times of both).
    """
    return np.einsum("ij,kj->ik", v, m)


def box_corners(bounds) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box ``bounds`` ((2, 3): min, max), corner c at
    x = c & 1, y = c >> 1 & 1, z = c >> 2 (as geometry.BOX_FACES and BOX_EDGES number them)."""
    b = np.asarray(bounds, dtype=np.float64)
    c = np.arange(8)
    return np.stack([b[c & 1, 0], b[c >> 1 & 1, 1], b[c >> 2 & 1, 2]], axis=1)


# an instance pose whose linear part has a condition number above this is refused: the ray
# mapped into its frame would carry more rounding than the margins that keep the search exact
MAX_POSE_CONDITION = 1e6


def world_to_local(poses: np.ndarray) -> np.ndarray:
    """(K, 3, 4) row-major inverses of (K, 4, 4) affine mesh-to-world poses."""
    inv = np.linalg.inv(np.asarray(poses, np.float64).reshape(-1, 4, 4))
    return np.ascontiguousarray(inv[:, :3, :])
