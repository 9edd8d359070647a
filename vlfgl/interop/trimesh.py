"""trimesh's ray interface over a visibility field: ``mesh.ray = RayMeshIntersector(mesh)``.

The methods and returns are those of trimesh's own intersectors (trimesh.ray.ray_triangle and
ray_pyembree): ``intersects_id``, ``intersects_location``, ``intersects_first``,
``intersects_any``, ``contains_points``; the answers are the field's, exact in float64. Hits are
those strictly in front of the origin (t > 0: a ray leaving a face does not hit it). With ``multiple_hits`` every face the ray crosses is
listed once per crossing: the faces around an edge or a vertex the ray passes through are one
hit (the first by face index), as trimesh lists unique locations.

The field is built at the first query (building an intersector costs nothing, as trimesh's do)
and again after the mesh's geometry changes (trimesh's hash of it says so).
"""
from __future__ import annotations

import numpy as np

from .._validate import renamed_arguments
from ..field import VisibilityField
from ..scene import Scene

# hits strictly in front of the origin: a ray that leaves a face does not hit it (the face an
# origin lies on is met at t = 0 exactly, geometry.py)
T_FRONT = np.nextafter(0.0, 1.0)


def _ray_names():
    """Errors about the rays named as trimesh's callers pass them."""
    return renamed_arguments({"origins": "ray_origins", "directions": "ray_directions"})


class RayMeshIntersector:
    """trimesh's RayMeshIntersector interface, answered by a VisibilityField of ``mesh``.
    ``field_options`` go to VisibilityField (default ``backend="auto"``: GL where a context
    can be made, else the CPU tiler)."""

    def __init__(self, mesh, **field_options):
        if not hasattr(mesh, "vertices") or not hasattr(mesh, "faces"):
            raise ValueError(f"mesh: expected a trimesh.Trimesh, got {type(mesh).__name__}")
        self.mesh = mesh
        self._options = {"backend": "auto", **field_options}
        self._field = None
        self._key = None

    @property
    def field(self) -> VisibilityField:
        """The VisibilityField of the mesh as it is now (built at first use, rebuilt after the
        mesh changes)."""
        key = hash(self.mesh)
        if self._field is None or key != self._key:
            if self._field is not None:
                self._field.close()
            scene = Scene()
            scene.add((np.asarray(self.mesh.vertices, np.float64), np.asarray(self.mesh.faces, np.int64)))
            self._field = VisibilityField(scene, **self._options)
            self._key = key
        return self._field

    def __repr__(self) -> str:
        return f"vlfgl RayMeshIntersector({len(self.mesh.faces)} faces)"

    def close(self) -> None:
        """Release the field's GL objects now (the next query builds the field again)."""
        if self._field is not None:
            self._field.close()
            self._field = None

    def _rays(self, ray_origins, ray_directions):
        try:
            o = np.asarray(ray_origins, dtype=np.float64)
            d = np.asarray(ray_directions, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"ray_origins, ray_directions: expected arrays of numbers ({e})") from None
        if o.ndim != 2 or o.shape[-1] != 3:
            raise ValueError(f"ray_origins: expected an (n, 3) array, got shape {o.shape}")
        if d.shape != o.shape:
            raise ValueError(f"ray_directions: expected the origins' shape {o.shape}, got {d.shape}")
        return o, d

    def _crossings(self, o, d, max_hits=None):
        """Every crossing of the surface along each ray: list_intersections with the faces around
        an edge or vertex merged, at most ``max_hits`` a ray (the nearest) when given."""
        with _ray_names():
            hits = self.field._crossings(o, d, t_min=T_FRONT)
        if max_hits is not None:
            rank = np.arange(len(hits.t)) - hits.ray_splits[hits.ray_ids]
            keep = rank < int(max_hits)
            return hits.ray_ids[keep], hits.prim_id[keep], hits.t[keep]
        return hits.ray_ids, hits.prim_id, hits.t

    def intersects_id(self, ray_origins, ray_directions, return_locations=False, multiple_hits=True,
                      max_hits=None, **kwargs):
        """(index_tri, index_ray) of the hits, and their locations with ``return_locations``:
        every crossing with ``multiple_hits``, else each ray's first hit. ``max_hits``: at most
        that many hits a ray, the nearest (trimesh's embree intersector takes it too)."""
        o, d = self._rays(ray_origins, ray_directions)
        if multiple_hits:
            index_ray, index_tri, t = self._crossings(o, d, max_hits)
        else:
            with _ray_names():
                hits = self.field.cast_rays(o, d, t_min=T_FRONT)
            index_ray = np.flatnonzero(np.isfinite(hits.t))
            index_tri, t = hits.prim_id[index_ray], hits.t[index_ray]
        if return_locations:
            return index_tri, index_ray, o[index_ray] + t[:, None] * d[index_ray]
        return index_tri, index_ray

    def intersects_location(self, ray_origins, ray_directions, **kwargs):
        """(locations, index_ray, index_tri) of the hits (every crossing unless
        ``multiple_hits=False``)."""
        index_tri, index_ray, locations = self.intersects_id(ray_origins, ray_directions, return_locations=True,
                                                             **kwargs)
        return locations, index_ray, index_tri

    def intersects_first(self, ray_origins, ray_directions, **kwargs):
        """The face each ray hits first, -1 where it hits none."""
        o, d = self._rays(ray_origins, ray_directions)
        with _ray_names():
            return self.field.cast_rays(o, d, t_min=T_FRONT).prim_id

    def intersects_any(self, ray_origins, ray_directions, **kwargs):
        """Does each ray hit the mesh at all."""
        o, d = self._rays(ray_origins, ray_directions)
        with _ray_names():
            return self.field.occluded(o, d, t_min=T_FRONT)

    def contains_points(self, points):
        """Is each point inside the (closed) mesh: VisibilityField.contains_points."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[-1] != 3:
            raise ValueError(f"points: expected an (n, 3) array, got shape {pts.shape}")
        return self.field.contains_points(pts)
