"""sRGB and linear colour: the conversions, and the 8-bit encoding of a picture."""
from __future__ import annotations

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
    """Linear RGB floats (clipped to [0, 1]) to sRGB-encoded uint8, what a PNG viewer expects.

    Through a 65536-entry table: exact to the uint8 step (the table's linear spacing is far
    finer than one sRGB step even at the dark end) and several times faster than the power."""
    x = np.clip(np.nan_to_num(np.asarray(linear, dtype=np.float32), nan=0.0), 0.0, 1.0)
    return _SRGB8_LUT[np.rint(x * (_LUT_SIZE - 1)).astype(np.int64)]
