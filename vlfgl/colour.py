"""sRGB and linear colour: the conversions, and the 8-bit encoding of a picture."""
from __future__ import annotations

import numba as nb
import numpy as np


def srgb_to_linear(c):
    c = np.asarray(c, dtype=np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(c):
    c = np.clip(np.asarray(c, dtype=np.float32), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * np.power(c, 1.0 / 2.4) - 0.055).astype(np.float32)


_SRGB8_TO_LINEAR = srgb_to_linear(np.arange(256) / 255.0)
_LUT_SIZE = 1 << 16
_SRGB8_LUT = np.round(linear_to_srgb(np.arange(_LUT_SIZE, dtype=np.float64) / (_LUT_SIZE - 1)) * 255.0).astype(np.uint8)


def encode_srgb8(linear) -> np.ndarray:
    """Linear RGB floats (clipped to [0, 1]; NaN as 0) to sRGB-encoded uint8, what a PNG viewer
    expects.

    Through a 65536-entry table: exact to the uint8 step (the table's linear spacing is far
    finer than one sRGB step even at the dark end) and several times faster than the power."""
    x = np.asarray(linear)
    if x.dtype not in (np.float32, np.float64):
        x = x.astype(np.float32)
    flat = np.ascontiguousarray(x).reshape(-1)
    out = np.empty(flat.shape, np.uint8)
    _encode(flat, _SRGB8_LUT, out)
    return out.reshape(x.shape)


@nb.njit(parallel=True, cache=True)
def _encode(x, lut, out):
    """out[i] = lut[round(clip(x[i], 0, 1) (len(lut) - 1))], NaN as 0: one pass (the numpy
    chain of clip, scale, round, cast and gather made five temporaries of the image)."""
    top = lut.shape[0] - 1
    for i in nb.prange(x.shape[0]):
        v = np.float32(x[i])
        if not v > 0.0:          # NaN and negatives
            v = np.float32(0.0)
        elif v > 1.0:
            v = np.float32(1.0)
        out[i] = lut[int(np.rint(v * np.float32(top)))]
