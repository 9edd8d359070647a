"""Textures: decoding to linear, bilinear / nearest sampling with repeat wrap, mipmaps and
trilinear sampling, texel density."""
from __future__ import annotations

import numpy as np

from .colour import _SRGB8_TO_LINEAR, srgb_to_linear


def texture_to_linear(image) -> np.ndarray:
    """A PIL image or (h, w[, c]) uint8 array (sRGB) -> (h, w, 3) float32 linear RGB."""
    if hasattr(image, "convert"):
        image = np.asarray(image.convert("RGB"))
    arr = np.asarray(image)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] < 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"image: expected (h, w, 3) pixels, got shape {arr.shape}")
    arr = arr[:, :, :3]
    if arr.dtype == np.uint8:
        return _SRGB8_TO_LINEAR[arr]            # a table lookup: 2048^2 textures are common
    if np.issubdtype(arr.dtype, np.integer):
        arr = arr.astype(np.float32) / 255.0
    return srgb_to_linear(arr)


def sample_texture(texture, uv, filter: str = "bilinear") -> np.ndarray:
    """Sample a (h, w, C) texture at (N, 2) texture coordinates, wrap mode repeat.

    uv follows OpenGL: u to the right, v upwards, (0, 0) at the bottom-left corner of the image
    (whose row 0 is its top).  Texel (row r, column c) has its centre at
    ((c + 0.5) / w, 1 - (r + 0.5) / h).  "bilinear" blends the four nearest texel centres,
    "nearest" takes the texel the coordinate falls in.
    """
    tex = np.asarray(texture)
    if tex.ndim != 3:
        raise ValueError(f"texture: expected (h, w, C), got shape {tex.shape}")
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv: expected shape (N, 2), got {uv.shape}")
    h, w = tex.shape[:2]
    uv = np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0)
    if filter == "nearest":
        col = np.floor(uv[:, 0] * w).astype(np.int64) % w
        row = np.floor((1.0 - uv[:, 1]) * h).astype(np.int64) % h
        return tex[row, col]
    if filter != "bilinear":
        raise ValueError(f"filter: expected 'bilinear' or 'nearest' (use sample_mipmapped for "
                         f"'trilinear'), got {filter!r}")
    x = uv[:, 0] * w - 0.5
    y = (1.0 - uv[:, 1]) * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0)[:, None].astype(np.float32)
    fy = (y - y0)[:, None].astype(np.float32)
    c0 = x0.astype(np.int64) % w
    r0 = y0.astype(np.int64) % h
    c1 = (c0 + 1) % w
    r1 = (r0 + 1) % h
    top = tex[r0, c0] * (1 - fx) + tex[r0, c1] * fx
    bot = tex[r1, c0] * (1 - fx) + tex[r1, c1] * fx
    return top * (1 - fy) + bot * fy


def mip_pyramid(texture) -> list:
    """[texture, texture halved, ...] down to 1x1, each level the 2x2 box average of the one
    before (an odd row or column is folded into its neighbour's average by edge padding)."""
    levels = [np.asarray(texture, dtype=np.float32)]
    while max(levels[-1].shape[:2]) > 1:
        t = levels[-1]
        h, w = t.shape[:2]
        if h % 2 and h > 1:
            t = np.concatenate([t, t[-1:]], axis=0)
        if w % 2 and w > 1:
            t = np.concatenate([t, t[:, -1:]], axis=1)
        h2, w2 = max(1, t.shape[0] // 2), max(1, t.shape[1] // 2)
        fy, fx = t.shape[0] // h2, t.shape[1] // w2
        levels.append(t.reshape(h2, fy, w2, fx, -1).mean(axis=(1, 3)).astype(np.float32))
    return levels


def sample_mipmapped(mips, uv, lod) -> np.ndarray:
    """Trilinear sampling: bilinear in the two mip levels around ``lod`` (N,) (0 = full size,
    each +1 halves the resolution), blended linearly, as OpenGL's LINEAR_MIPMAP_LINEAR."""
    uv = np.asarray(uv, dtype=np.float64)
    lod = np.clip(np.nan_to_num(np.asarray(lod, dtype=np.float64), nan=0.0), 0.0, len(mips) - 1)
    lo = np.floor(lod).astype(np.int64)
    frac = (lod - lo).astype(np.float32)[:, None]
    out = np.empty((len(uv), mips[0].shape[2]), np.float32)
    for level in np.unique(lo):
        rows = np.flatnonzero(lo == level)
        a = sample_texture(mips[level], uv[rows], "bilinear")
        if level + 1 < len(mips):
            b = sample_texture(mips[level + 1], uv[rows], "bilinear")
            a = a * (1 - frac[rows]) + b * frac[rows]
        out[rows] = a
    return out


def texel_density(vertices, faces, uv, shape) -> np.ndarray:
    """(F,) texels per unit length on each face: sqrt(texel area / surface area)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    t = uv[faces] * np.array([shape[1], shape[0]], float)
    e1, e2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.sqrt(np.where(area > 0, uv_area / area, 0.0))
    return np.nan_to_num(d, nan=0.0, posinf=0.0)
