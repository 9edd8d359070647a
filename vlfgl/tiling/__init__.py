"""Tilers: triangles -> per-tile lists for every direction, as CSR (offsets, ids).

Two interchangeable backends behind one protocol (``Tiler``), made by ``make_tiler(backend,
**options)``: ``cpu`` (the paper's scan-line fill, numba; the reference and fallback) and ``gl``
(GPU rasterisation through moderngl, on the context of ``tiling.context``). Both return every
exact entry; an extra entry may only be a triangle that touches a tile within float tolerance
of its border (``frames.LIST_EPS`` for the CPU fill, the GL tiler's float32 slack beyond it).
"""
from __future__ import annotations

import importlib
from typing import Protocol

import numpy as np

# backend name -> (module, class); a module is imported when its backend is first asked for, so
# that a CPU-only user never loads moderngl
_REGISTRY = {"gl": ("vlfgl.tiling.gl", "GLTiler"), "cpu": ("vlfgl.tiling.cpu", "CpuTiler")}
BACKENDS = tuple(_REGISTRY)


class Tiler(Protocol):
    """What the field asks of a backend."""

    def tile(self, tris: np.ndarray, frames, what: str = "static", progress: bool = False,
             ascending: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """CSR lists (offsets (L n n + 1,), ids) of triangles (T, 3, 3) in the grids of
        ``frames``; ids ascending within each tile unless ascending=False allows any order."""

    def tile_dynamic(self, meshes, frames, world=None, ascending: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The same for the meshes re-tiled at an update (a Scene, its dynamic meshes, or a list
        of (mesh id, MeshRecord)); ``world``: their world triangles, if the caller has them."""

    def tile_boxes(self, corners: np.ndarray, frames) -> tuple[np.ndarray, np.ndarray]:
        """Posed boxes (corners (K, 8, 3)), each listed once, ascending, in every tile it
        overlaps (the instance grid)."""

    def release_dynamic(self) -> None:
        """Release what tile_dynamic keeps between updates (GL buffers)."""

    def close(self) -> None:
        """Release everything the tiler holds."""

    def stats(self) -> dict:
        """The backend's part of field.stats(): for GL its renderer, context and passes."""


def make_tiler(backend: str, **options) -> Tiler:
    """The tiler of ``backend`` ("gl" or "cpu"); options go to its constructor."""
    if backend not in _REGISTRY:
        raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
    module, name = _REGISTRY[backend]
    return getattr(importlib.import_module(module), name)(**options)
