"""Tilers: triangles -> per-tile lists for every direction, as CSR (offsets, ids).

Two interchangeable backends with one signature, ``tile(tris, frames, what, progress,
ascending) -> (offsets, ids)`` and ``tile_dynamic(scene, frames, world, ascending)`` (ids
ascending within each tile unless ascending=False allows any order):
``cpu`` (the paper's scan-line fill, numba; the reference and fallback) and ``gl`` (GPU
rasterisation through moderngl). Both return every exact entry; an extra entry may only be a
triangle that touches a tile within float tolerance of its border.
"""
from __future__ import annotations

BACKENDS = ("gl", "cpu")
