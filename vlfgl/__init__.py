"""vlfgl: exact ray tracing of static and moving triangle scenes through a visibility field.

The pipeline, one module a stage:
    scene -> directions -> tiling (gl | cpu) -> field (static + dynamic) -> traversal
          -> rendering / reference
"""
from .directions import DirectionSet
from .scene import Scene
from .hits import RayHits

__all__ = ["DirectionSet", "Scene", "RayHits", "VisibilityField", "Camera", "render"]
__version__ = "0.1.0"


def __getattr__(name):
    # The field (numba kernels) and rendering load on first use so `import vlfgl` stays light.
    if name == "VisibilityField":
        from .field import VisibilityField

        return VisibilityField
    if name in ("Camera", "render", "RenderResult"):
        from . import camera, rendering

        return {"Camera": camera.Camera, "render": rendering.render,
                "RenderResult": rendering.RenderResult}[name]
    raise AttributeError(f"module 'vlfgl' has no attribute {name!r}")
