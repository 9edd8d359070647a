"""vlfgl: exact ray tracing of static and moving triangle scenes through a visibility field.

The pipeline, one module a stage:
    scene -> directions -> tiling (gl | cpu, tiling/context: the GL context) -> lists
          -> field (static + dynamic: instances, origin_map) -> traversal
          -> rendering (camera, lights, materials) / compare (interop/pyrender: the reference)
    cli/: the `vlfgl` command (info, demo, render, compare), on top of all of it.
"""
from .directions import DirectionSet
from .scene import Scene
from .hits import Intersections, RayHits

# name -> module, imported on first use
_LAZY = {
    "Camera": ".camera", "OrthographicCamera": ".camera", "frame_bounds": ".camera",
    "render": ".rendering", "RenderResult": ".rendering", "PointLight": ".lights",
    "DirectionalLight": ".lights", "AmbientLight": ".lights",
    "Material": ".materials", "set_material": ".materials",
    "GLUnavailable": ".tiling.context",
}
__all__ = ["DirectionSet", "Scene", "RayHits", "Intersections", "VisibilityField", *_LAZY]
__version__ = "0.1.0"


# submodules the docs name as vlfgl.<name>: importable as attributes after a plain `import vlfgl`
_SUBMODULES = ("bruteforce", "camera", "compare", "rendering", "materials", "lights", "interop", "video")


def __getattr__(name):
    # The field (numba kernels) and rendering load on first use so `import vlfgl` stays light.
    if name in _SUBMODULES:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    if name == "VisibilityField":
        from .field import VisibilityField

        return VisibilityField
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module 'vlfgl' has no attribute {name!r}")
