"""Every hit along a ray, containment, the trimesh and Open3D interfaces, and a saved field.

    python examples/every_hit.py [OUT_DIR]

Lists every face rays cross in the built-in room (checked against brute force), asks which
points lie inside a closed mesh, answers trimesh's and Open3D's own calls through vlfgl, and saves
the field to OUT_DIR/room.vlf to load it back.
"""
import numpy as np
import trimesh

import vlfgl
from vlfgl.bruteforce import list_intersections_bruteforce
from vlfgl.builtin import demo_scene
from vlfgl.interop.open3d import RaycastingScene
from vlfgl.interop.trimesh import RayMeshIntersector

from _common import make_field, out_dir

out = out_dir()
scene, _, _ = demo_scene()
field = make_field(scene)

# every face each ray hits, sorted along the ray (CSR: ray r's hits are rows
# ray_splits[r] .. ray_splits[r + 1] - 1)
rng = np.random.default_rng(0)
lo, hi = scene.bounds()
origins = rng.uniform(lo + 0.1, hi - 0.1, size=(20_000, 3))
directions = rng.normal(size=(20_000, 3))
every = field.list_intersections(origins, directions)
print(f"{len(origins)} rays, {len(every)} hits, up to {every.counts.max()} a ray")
ray0 = every.of_ray(0)
print("ray 0 crosses meshes", [scene.mesh(m).name for m in ray0["mesh_id"]], "at t =", np.round(ray0["t"], 3))
want = list_intersections_bruteforce(scene, origins[:500], directions[:500])
assert np.array_equal(field.list_intersections(origins[:500], directions[:500]).t, want.t)
print("the first 500 rays' lists equal brute force's")

# trimesh's interface: mesh.ray answered by vlfgl (exact, float64)
torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
torus.ray = RayMeshIntersector(torus, backend="auto", level=2)
points = rng.uniform(-1.4, 1.4, size=(8, 3)) * [1, 1, 0.3]
print("inside the torus:", torus.contains(points))
locations, index_ray, index_tri = torus.ray.intersects_location([[-3.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]])
print("a ray along x crosses the torus at x =", np.round(locations[:, 0], 4))

# Open3D's interface, without Open3D
o3d_like = RaycastingScene(backend="auto", level=2)
o3d_like.add_triangles(torus.vertices, torus.faces)
rays = np.array([[-3.0, 0.0, 0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 5.0, 0.0, 0.0, -1.0]])
print("Open3D-style counts:", o3d_like.count_intersections(rays), "t_hit:", o3d_like.cast_rays(rays)["t_hit"])

# build once, load anywhere (bit-identical answers)
path = field.save(out / "room.vlf")
loaded = vlfgl.VisibilityField.load(path)
assert np.array_equal(loaded.cast_rays(origins, directions).t, field.cast_rays(origins, directions).t)
print(f"saved to {path} and loaded back: the same answers")
