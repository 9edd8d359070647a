"""Scenes: triangle meshes with poses, each flagged static or dynamic.

A Scene only holds geometry and poses; it knows nothing of directions, tiles or GL. Fields read
it through :meth:`Scene.static_triangles` / :meth:`Scene.dynamic_triangles`, and watch its
``static_version`` to notice when the static part changed under them.

A dynamic mesh is *rigid* (it only changes pose: a field may hold it as an instance of its own
geometry) until :meth:`Scene.set_vertices` makes it *deforming* (its triangles are re-tiled at
every update). Meshes added from the same object, or by :meth:`Scene.add_instance`, share their
vertex and face arrays, and a field shares one bottom-level field between them.
"""
from __future__ import annotations

from dataclasses import dataclass, field as dc_field

import numpy as np

from ._linalg import transform_rows

# how a field may hold a dynamic mesh that only changes pose: as an instance of its geometry's
# own field, or re-tiled at every update (see docs/dynamic.md)
MOVERS = ("instanced", "retile")
from ._validate import as_faces, as_float_rows, as_pose


@dataclass
class MeshRecord:
    """One mesh of a scene: local geometry, its pose and the source object (for materials)."""

    vertices: np.ndarray          # (V, 3) float64, in the mesh's own frame
    faces: np.ndarray             # (F, 3) int64
    pose: np.ndarray              # (4, 4) float64 mesh-to-world
    dynamic: bool
    name: str
    source: object = None         # the trimesh.Trimesh it came from, if any (visuals for shading)
    deforming: bool = False       # set_vertices was called on this dynamic mesh (re-tiled, not instanced)
    material: object = None       # its vlfgl.Material override (materials.set_material); shading reads it
    world_cache: tuple = dc_field(default=None, repr=False)
    hull_cache: np.ndarray = dc_field(default=None, repr=False)

    def world_triangles(self) -> np.ndarray:
        """(F, 3, 3) float64 corners of every face at the current pose."""
        if self.world_cache is not None and self.world_cache[0] is self.pose:
            return self.world_cache[1]
        v = transform_rows(self.vertices, self.pose[:3, :3]) + self.pose[:3, 3]
        tris = np.ascontiguousarray(v[self.faces])
        self.world_cache = (self.pose, tris)
        return tris

    @property
    def rigid_mover(self) -> bool:
        """Dynamic, with geometry that only moves by its pose (a candidate for instancing)."""
        return self.dynamic and not self.deforming and len(self.faces) > 0

    @property
    def geometry_key(self) -> tuple:
        """Identity of the geometry (the arrays themselves): records that share it share a
        bottom-level field."""
        return id(self.vertices), id(self.faces)

    def world_hull_points(self) -> np.ndarray:
        """(H, 3) world positions, at the current pose, of the vertices on the convex hull of
        the face corners: every extent of the mesh along any axis is attained at one of them.
        A pose is affine, so the hull of the posed corners is the posed hull: the hull is found
        once per mesh, and a moving mesh's grid is refitted from H points, not 3F corners."""
        if self.hull_cache is None:
            from .frames import extreme_points     # here: frames loads numba, scene stays light

            used = np.unique(self.faces)
            self.hull_cache = used[extreme_points(self.vertices[used], indices=True)]
        return transform_rows(self.vertices[self.hull_cache], self.pose[:3, :3]) + self.pose[:3, 3]


class Scene:
    """An ordered set of meshes; ``add`` returns ids 0, 1, 2, ..."""

    def __init__(self):
        self._meshes: list[MeshRecord] = []
        # id(source object) -> (object, vertices, faces) of what add() made of it: adding the
        # same object again shares the arrays (the object is kept so that its id stays its own)
        self._shared: dict[int, tuple] = {}
        self.static_version = 0    # bumped whenever the static geometry changes
        self.dynamic_version = 0   # bumped whenever a dynamic pose or the dynamic set changes

    # -- building -----------------------------------------------------------------------------
    def __repr__(self) -> str:
        dyn = sum(1 for m in self._meshes if m.dynamic)
        tris = sum(len(m.faces) for m in self._meshes)
        return f"Scene({len(self._meshes)} meshes, {dyn} dynamic, {tris} triangles)"

    def add(self, mesh, dynamic: bool = False, pose=None, name: str | None = None) -> int:
        """Add a trimesh.Trimesh or a (vertices, faces) pair; returns its mesh id. Adding the
        same object again (the same Trimesh, or a pair of the same arrays) shares its geometry,
        as add_instance does."""
        pose = as_pose("pose", pose)
        shared = self._shared.get(_source_key(mesh))
        if shared is not None and _same_source(shared, mesh):
            vertices, faces = shared[1], shared[2]
            source = mesh if hasattr(mesh, "vertices") else None
        else:
            vertices, faces, source = _mesh_arrays(mesh)
            self._shared[_source_key(mesh)] = (mesh, vertices, faces)
        return self._append(MeshRecord(vertices=vertices, faces=faces, pose=pose, dynamic=bool(dynamic),
                                       name=name or f"mesh{len(self._meshes)}", source=source))

    def add_instance(self, mesh_id, pose=None, name: str | None = None, dynamic: bool = True) -> int:
        """Another mesh with the geometry of ``mesh_id`` (shared, not copied) at its own pose;
        a field holds every rigid mover of one geometry through one bottom-level field."""
        rec = self.mesh(mesh_id)
        return self._append(MeshRecord(vertices=rec.vertices, faces=rec.faces, pose=as_pose("pose", pose),
                                       dynamic=bool(dynamic), name=name or f"mesh{len(self._meshes)}",
                                       source=rec.source))

    def _append(self, rec: MeshRecord) -> int:
        self._meshes.append(rec)
        self._bump(rec.dynamic)
        return len(self._meshes) - 1

    def set_pose(self, mesh_id, pose) -> None:
        rec = self.mesh(mesh_id)
        rec.pose = as_pose("pose", pose)
        self._bump(rec.dynamic)

    def set_vertices(self, mesh_id, vertices) -> None:
        """New local vertex positions for a mesh (same count, same faces). A dynamic mesh so
        changed becomes *deforming*: fields re-tile its triangles at every update (the seed's
        method) instead of holding it as an instance, until :meth:`set_rigid`."""
        rec = self.mesh(mesh_id)
        v = as_float_rows("vertices", vertices)
        if v.shape != rec.vertices.shape:
            raise ValueError(f"vertices: mesh {int(mesh_id)} ({rec.name!r}) has {len(rec.vertices)} vertices, "
                             f"got {len(v)}")
        rec.vertices = v if v is not vertices else v.copy()     # its own array: no longer shared
        rec.world_cache = None
        rec.hull_cache = None
        if rec.dynamic:
            rec.deforming = True
        self._bump(rec.dynamic)

    def set_rigid(self, mesh_id) -> None:
        """A deforming mesh moves rigidly again: fields hold it as an instance of its current
        vertices (a bottom-level field of them is built at the next update)."""
        rec = self.mesh(mesh_id)
        if rec.deforming:
            rec.deforming = False
            self._bump(rec.dynamic)

    @classmethod
    def from_trimesh(cls, obj, dynamic: bool = False) -> "Scene":
        import trimesh

        scene = cls()
        if isinstance(obj, trimesh.Trimesh):
            scene.add(obj, dynamic=dynamic)
        elif isinstance(obj, trimesh.Scene):
            for node in obj.graph.nodes_geometry:
                transform, geom_name = obj.graph[node]
                geom = obj.geometry[geom_name]
                if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
                    continue
                scene.add(geom, dynamic=dynamic, pose=transform, name=str(node))
        else:
            raise ValueError(f"obj: expected a trimesh.Trimesh or trimesh.Scene, got {type(obj).__name__}")
        return scene

    @classmethod
    def from_pyrender(cls, pr_scene, dynamic=()) -> "Scene":
        """A Scene of a pyrender.Scene's triangle meshes at their nodes' world poses (one mesh a
        primitive); ``dynamic``: the nodes, or node names, that move (set_pose them, then
        field.update())."""
        from .interop.pyrender import scene_from_pyrender

        return scene_from_pyrender(pr_scene, dynamic)

    # -- reading ------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._meshes)

    def mesh(self, mesh_id) -> MeshRecord:
        if isinstance(mesh_id, (bool, np.bool_)) or not isinstance(mesh_id, (int, np.integer)) \
                or not 0 <= int(mesh_id) < len(self._meshes):
            raise ValueError(f"mesh_id: unknown mesh id {mesh_id!r} (the scene has {len(self._meshes)} meshes)")
        return self._meshes[int(mesh_id)]

    @property
    def meshes(self) -> list[MeshRecord]:
        return list(self._meshes)

    def dynamic_hull_points(self, mesh_ids=None) -> np.ndarray:
        """(P, 3) world points whose extents along any axis are those of the dynamic meshes (or
        of the meshes ``mesh_ids``) at their current poses (their hull vertices; see
        MeshRecord.world_hull_points)."""
        ids = self._ids_of(True) if mesh_ids is None else mesh_ids
        pts = [self._meshes[i].world_hull_points() for i in ids if len(self._meshes[i].faces)]
        return np.concatenate(pts) if pts else np.zeros((0, 3))

    def triangles_of(self, mesh_ids):
        """(tris (T,3,3) world float64, mesh id per tri, face index per tri) of the meshes
        ``mesh_ids`` at their current poses, in that order."""
        ids = list(mesh_ids)
        if not ids:
            return np.zeros((0, 3, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64)
        tris = np.concatenate([self._meshes[i].world_triangles() for i in ids])
        mesh_of = np.concatenate([np.full(len(self._meshes[i].faces), i, np.int64) for i in ids])
        prim_of = np.concatenate([np.arange(len(self._meshes[i].faces), dtype=np.int64) for i in ids])
        return np.ascontiguousarray(tris), mesh_of, prim_of

    def _ids_of(self, dynamic: bool) -> list[int]:
        return [i for i, m in enumerate(self._meshes) if m.dynamic == dynamic]

    def static_triangles(self):
        """(tris (T,3,3) world float64, mesh id per tri, face index per tri) of the static meshes."""
        return self.triangles_of(self._ids_of(False))

    def dynamic_triangles(self):
        """The same for the dynamic meshes, at their current poses."""
        return self.triangles_of(self._ids_of(True))

    def all_triangles(self):
        tris_s, mesh_s, prim_s = self.static_triangles()
        tris_d, mesh_d, prim_d = self.dynamic_triangles()
        return (np.concatenate([tris_s, tris_d]), np.concatenate([mesh_s, mesh_d]),
                np.concatenate([prim_s, prim_d]))

    def bounds(self) -> np.ndarray:
        """(2, 3) world AABB of everything at the current poses (zeros for an empty scene)."""
        tris = self.all_triangles()[0]
        if len(tris) == 0:
            return np.zeros((2, 3))
        pts = tris.reshape(-1, 3)
        return np.stack([pts.min(0), pts.max(0)])

    def _bump(self, dynamic: bool) -> None:
        if dynamic:
            self.dynamic_version += 1
        else:
            self.static_version += 1


def _source_key(mesh) -> int:
    """What add() recognises a mesh by: the Trimesh object, or the vertex array of a pair."""
    if isinstance(mesh, (tuple, list)) and len(mesh) == 2:
        return id(mesh[0])
    return id(mesh)


def _same_source(shared, mesh) -> bool:
    """Is ``mesh`` the object add() saw before (for a pair: the same two arrays), with the same
    vertices and faces as then (an object edited in between is new geometry)?"""
    seen, vertices, faces = shared
    if isinstance(mesh, (tuple, list)):
        if not (isinstance(seen, (tuple, list)) and seen[0] is mesh[0] and seen[1] is mesh[1]):
            return False
        v, f = mesh
    elif seen is mesh:
        v, f = mesh.vertices, mesh.faces
    else:
        return False
    v, f = np.asarray(v), np.asarray(f)
    return v.shape == vertices.shape and f.shape == faces.shape and np.array_equal(v, vertices) \
        and np.array_equal(f, faces)


def _mesh_arrays(mesh):
    """(vertices float64, faces int64, source) from a trimesh.Trimesh or a (V, F) pair."""
    source = None
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        source = mesh
        vertices, faces = mesh.vertices, mesh.faces
    elif isinstance(mesh, (tuple, list)) and len(mesh) == 2:
        vertices, faces = mesh
    elif hasattr(mesh, "geometry") and hasattr(mesh, "graph"):
        raise ValueError("mesh: a trimesh.Scene holds many meshes and their poses: use "
                         "vlfgl.Scene.from_trimesh(scene) (or add its meshes one by one)")
    else:
        raise ValueError("mesh: expected a trimesh.Trimesh or a (vertices, faces) pair, "
                         f"got {type(mesh).__name__}")
    v = as_float_rows("mesh.vertices", vertices)
    f = as_faces("mesh.faces", faces, len(v))
    return v, f, source
