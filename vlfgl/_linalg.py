"""Small dense helpers shared by the scene, frames and cameras."""
from __future__ import annotations

import numpy as np


def transform_rows(v: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``v @ m.T`` for (N, 3) rows and a 3x3 matrix.

    einsum, because numpy's matmul with an inner dimension of 3 ran about 6x slower on these
    machines (0.17 s for 307k rows: the OpenBLAS core type forced here).
    """
    return np.einsum("ij,kj->ik", v, m)
