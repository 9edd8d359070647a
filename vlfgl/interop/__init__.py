"""Bridges to the libraries users already have: each submodule imports its library inside
its functions, so ``import vlfgl`` loads none of them.

- ``pyrender``: the reference rasteriser that vlfgl.compare checks vlfgl's images against.
- ``trimesh``: ``RayMeshIntersector``, trimesh's ray interface (``mesh.ray = ...``) over a field.
- ``open3d``: ``RaycastingScene``, Open3D's ray queries by its names, numpy or Open3D tensors
  (Open3D itself is not needed).
"""

_SUBMODULES = ("pyrender", "trimesh", "open3d")


def __getattr__(name):
    # vlfgl.interop.trimesh etc. reachable after a plain `import vlfgl`, loaded on first use
    if name in _SUBMODULES:
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
