"""Tilers: triangles -> per-tile lists for every direction, as CSR (offsets, ids).

Two interchangeable backends with one signature, ``tile(tris, frames, what, progress,
ascending) -> (offsets, ids)``, ``tile_dynamic(meshes, frames, world, ascending)`` (ids
ascending within each tile unless ascending=False allows any order; ``meshes`` a Scene or a
list of (mesh id, MeshRecord)) and ``tile_boxes(corners, frames)`` (posed boxes, each listed
once, ascending, in every tile it overlaps: the instance grid):
``cpu`` (the paper's scan-line fill, numba; the reference and fallback) and ``gl`` (GPU
rasterisation through moderngl). Both return every exact entry; an extra entry may only be a
triangle that touches a tile within float tolerance of its border.
"""
from __future__ import annotations

BACKENDS = ("gl", "cpu")
