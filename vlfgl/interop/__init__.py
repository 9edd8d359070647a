"""Bridges to the libraries users already have: each submodule imports its library inside
its functions, so ``import vlfgl`` loads none of them.

- ``pyrender``: the reference rasteriser that vlfgl.compare checks vlfgl's images against.
- ``trimesh``: ``RayMeshIntersector``, trimesh's ray interface (``mesh.ray = ...``) over a field.
- ``open3d``: ``RaycastingScene``, Open3D's ray queries by its names, numpy or Open3D tensors
  (Open3D itself is not needed).
"""
