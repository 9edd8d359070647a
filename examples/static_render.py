"""Render a static scene with shadows: a mesh file if one is given, else a procedural one.

    python examples/static_render.py [OUT_DIR] [MESH_FILE]
"""
import sys

import imageio.v3 as iio
import numpy as np
import trimesh

import vlfgl
from vlfgl.builtin import checker_floor, torus_knot
from vlfgl.camera import frame_bounds
from vlfgl.rendering import AmbientLight, PointLight, render

from _common import make_field, out_dir

out = out_dir()
if len(sys.argv) > 2:
    # Any file trimesh reads; node transforms of glTF scenes become mesh poses.
    scene = vlfgl.Scene.from_trimesh(trimesh.load(sys.argv[2], force="scene"))
    lights = None                       # the renderer's default headlight
else:
    scene = vlfgl.Scene()
    scene.add(checker_floor((-3, 0, -3), (3, 0, 3), tiles=(6, 6)), name="floor")
    knot = torus_knot(2, 3, radius=1.0, tube=0.2, segments=200, sides=16)
    knot.visual.vertex_colors = (200, 80, 30, 255)
    scene.add(knot, pose=trimesh.transformations.translation_matrix((0, 1.2, 0)), name="knot")
    lights = [PointLight((2.0, 4.0, 2.5), intensity=60.0), AmbientLight(intensity=0.1)]

field = make_field(scene)
cam = frame_bounds(scene.bounds(), np.radians(45), 640, 480)
img = render(field, cam, lights=lights, shadows=True)
iio.imwrite(out / "static_render.png", img.color)
print(f"{sum(len(m.faces) for m in scene.meshes)} triangles, field built in "
      f"{field.stats()['build_seconds']:.2f} s; rendered in {img.timings['total']:.2f} s "
      f"(trace {img.timings['trace']:.2f} s, shadows {img.timings['shadow']:.2f} s) -> {out / 'static_render.png'}")
