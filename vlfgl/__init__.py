"""vlfgl: exact ray tracing of static and moving triangle scenes through a visibility field.

The pipeline, one module a stage:
    scene -> directions -> tiling (gl | cpu) -> field (static + dynamic) -> traversal
          -> rendering / reference
"""
from .directions import DirectionSet
from .scene import Scene
from .hits import RayHits

# name -> module, imported on first use
_RENDERING = {
    "Camera": ".camera", "frame_bounds": ".camera",
    "render": ".rendering", "RenderResult": ".rendering", "PointLight": ".rendering",
    "DirectionalLight": ".rendering", "AmbientLight": ".rendering",
    "Material": ".materials", "set_material": ".materials",
}
__all__ = ["DirectionSet", "Scene", "RayHits", "VisibilityField", *_RENDERING]
__version__ = "0.1.0"


def __getattr__(name):
    # The field (numba kernels) and rendering load on first use so `import vlfgl` stays light.
    if name == "VisibilityField":
        from .field import VisibilityField

        return VisibilityField
    if name in _RENDERING:
        import importlib

        return getattr(importlib.import_module(_RENDERING[name], __name__), name)
    raise AttributeError(f"module 'vlfgl' has no attribute {name!r}")
