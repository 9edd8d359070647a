"""Open3D's RaycastingScene interface over a visibility field, without needing Open3D.

``RaycastingScene`` keeps Open3D's names, arguments and returns for the ray queries:
``add_triangles`` (vertex positions and triangle indices, or a mesh: Open3D's tensor or legacy
TriangleMesh, a trimesh.Trimesh), ``cast_rays`` (rays (..., 6): origin and direction) giving
``t_hit``, ``geometry_ids``, ``primitive_ids``, ``primitive_uvs``, ``primitive_normals``;
``test_occlusions``; ``count_intersections``; ``list_intersections`` (``ray_splits``,
``ray_ids``, ``t_hit``, ``geometry_ids``, ``primitive_ids``, ``primitive_uvs``) and
``compute_occupancy``. It takes numpy arrays or Open3D tensors, and answers in kind: numpy
arrays for numpy input, Open3D tensors (on the CPU) for tensor input. The answers are the
field's, exact in float64 (t and uv stay float64; ids are uint32, counts int32, as Open3D's).

As Open3D counts them, hits along a ray are crossings of a surface: the faces around an edge or
vertex the ray passes through are one hit (Intersections.merge_coincident); a hit at t = 0
(an origin on a face) is in the window [tnear, tfar] when tnear is 0.
"""
from __future__ import annotations

import numpy as np

from .._validate import renamed_arguments
from ..field import VisibilityField
from ..scene import Scene

INVALID_ID = np.uint32(0xFFFFFFFF)


def _array(x, name: str, dtype) -> np.ndarray:
    """A numpy array of x (a numpy array, a sequence, an Open3D tensor or vector)."""
    if hasattr(x, "numpy") and not isinstance(x, np.ndarray):
        x = x.numpy()
    try:
        return np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: expected an array of numbers, got {type(x).__name__}") from e


def _mesh_arrays(mesh):
    """(vertices, triangles) of an Open3D tensor or legacy TriangleMesh, or a trimesh."""
    if hasattr(mesh, "vertex") and hasattr(mesh, "triangle"):          # open3d.t.geometry.TriangleMesh
        return _array(mesh.vertex.positions, "mesh", np.float64), _array(mesh.triangle.indices, "mesh", np.int64)
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):           # trimesh.Trimesh
        return _array(mesh.vertices, "mesh", np.float64), _array(mesh.faces, "mesh", np.int64)
    if hasattr(mesh, "vertices") and hasattr(mesh, "triangles"):       # open3d.geometry.TriangleMesh
        return _array(mesh.vertices, "mesh", np.float64), _array(mesh.triangles, "mesh", np.int64)
    raise ValueError(f"vertex_positions: expected vertex positions and triangle indices, or a mesh, "
                     f"got {type(mesh).__name__}")


def _ray_names():
    """Errors about the rays named as Open3D's callers pass them: one (..., 6) array."""
    return renamed_arguments({"origins": "rays (columns 0-2, the origins)", "directions": "rays (columns 3-5, the directions)",
                              "t_min": "tnear", "t_max": "tfar"})


class RaycastingScene:
    """Open3D's ``open3d.t.geometry.RaycastingScene`` for ray queries, answered by a
    VisibilityField of the triangles added (built at the first query after an addition).
    ``field_options`` go to VisibilityField (default ``backend="auto"``). ``nthreads`` and
    ``device`` are accepted for Open3D's signature; numba's thread count applies."""

    INVALID_ID = INVALID_ID

    def __init__(self, nthreads: int = 0, device=None, **field_options):
        self._scene = Scene()
        self._options = {"backend": "auto", **field_options}
        self._field = None

    def __repr__(self) -> str:
        return f"vlfgl RaycastingScene({len(self._scene)} geometries)"

    def close(self) -> None:
        """Release the field's GL objects now (the next query builds the field again)."""
        if self._field is not None:
            self._field.close()
            self._field = None

    def add_triangles(self, vertex_positions, triangle_indices=None) -> int:
        """Add a triangle mesh; returns its geometry id (0, 1, ... in the order added)."""
        if triangle_indices is None:
            vertices, triangles = _mesh_arrays(vertex_positions)
        else:
            vertices = _array(vertex_positions, "vertex_positions", np.float64)
            triangles = _array(triangle_indices, "triangle_indices", np.int64)
        with renamed_arguments({"mesh.vertices": "vertex_positions", "mesh.faces": "triangle_indices"}):
            geometry_id = self._scene.add((vertices, triangles))
        if self._field is not None:
            self._field.close()
            self._field = None
        return geometry_id

    @property
    def field(self) -> VisibilityField:
        """The VisibilityField of every geometry added so far."""
        if self._field is None:
            if len(self._scene) == 0:
                raise ValueError("RaycastingScene: no geometry added (add_triangles first)")
            self._field = VisibilityField(self._scene, **self._options)
        return self._field

    def _rays(self, rays):
        r = _array(rays, "rays", np.float64)
        if r.ndim == 0 or r.shape[-1] != 6:
            raise ValueError(f"rays: expected an (..., 6) array (origin, direction), got shape {r.shape}")
        return r[..., :3], r[..., 3:], r.shape[:-1]

    def cast_rays(self, rays, nthreads: int = 0) -> dict:
        """The first hit of each ray (t in [0, inf)): t_hit (inf on a miss), geometry_ids and
        primitive_ids (INVALID_ID on a miss), primitive_uvs, primitive_normals."""
        o, d, shape = self._rays(rays)
        with _ray_names():
            hits = self.field.cast_rays(o, d)
        miss = ~np.isfinite(hits.t)
        return self._answer(rays, {
            "t_hit": hits.t,
            "geometry_ids": np.where(miss, INVALID_ID, hits.mesh_id).astype(np.uint32),
            "primitive_ids": np.where(miss, INVALID_ID, hits.prim_id).astype(np.uint32),
            "primitive_uvs": hits.uv,
            "primitive_normals": hits.normal,
        })

    def test_occlusions(self, rays, tnear: float = 0.0, tfar: float = np.inf, nthreads: int = 0):
        """Is anything hit along each ray in [tnear, tfar]."""
        o, d, shape = self._rays(rays)
        with _ray_names():
            return self._answer(rays, self.field.occluded(o, d, t_min=tnear, t_max=tfar))

    def _crossings(self, o, d):
        with _ray_names():
            return self.field._crossings(o.reshape(-1, 3), d.reshape(-1, 3))

    def count_intersections(self, rays, nthreads: int = 0):
        """How many times each ray crosses the surfaces (t >= 0), int32 of the rays' shape."""
        o, d, shape = self._rays(rays)
        hits = self._crossings(o, d)
        return self._answer(rays, np.diff(hits.ray_splits).astype(np.int32).reshape(shape))

    def list_intersections(self, rays, nthreads: int = 0) -> dict:
        """Every crossing of each ray (t >= 0), flat over the rays: ray_splits (N + 1), ray_ids,
        t_hit, geometry_ids, primitive_ids, primitive_uvs; each ray's sorted by t."""
        o, d, shape = self._rays(rays)
        hits = self._crossings(o, d)
        return self._answer(rays, {
            "ray_splits": hits.ray_splits.astype(np.uint32),
            "ray_ids": hits.ray_ids.astype(np.uint32),
            "t_hit": hits.t,
            "geometry_ids": hits.mesh_id.astype(np.uint32),
            "primitive_ids": hits.prim_id.astype(np.uint32),
            "primitive_uvs": hits.uv,
        })

    def compute_occupancy(self, query_points, nthreads: int = 0, nsamples: int = 1):
        """1.0 where a point is inside the (closed) surfaces, else 0.0, float32 of the points'
        shape: VisibilityField.contains_points (its vote of several rays stands for Open3D's
        ``nsamples``, which is accepted and must be a positive odd number)."""
        if int(nsamples) < 1 or int(nsamples) % 2 == 0:
            raise ValueError(f"nsamples: expected a positive odd number, got {nsamples!r}")
        pts = _array(query_points, "query_points", np.float64)
        if pts.ndim == 0 or pts.shape[-1] != 3:
            raise ValueError(f"query_points: expected an (..., 3) array, got shape {pts.shape}")
        with renamed_arguments({"points": "query_points"}):
            return self._answer(query_points, self.field.contains_points(pts).astype(np.float32))

    @staticmethod
    def _answer(given, answer):
        """The answer as Open3D tensors when the query came as one, else as numpy arrays."""
        if isinstance(given, np.ndarray) or not hasattr(given, "numpy") or not hasattr(type(given), "from_numpy"):
            return answer
        make = type(given).from_numpy
        if isinstance(answer, dict):
            return {k: make(np.ascontiguousarray(v)) for k, v in answer.items()}
        return make(np.ascontiguousarray(answer))
