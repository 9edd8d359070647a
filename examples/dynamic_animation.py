"""Animate the built-in room: move the dynamic meshes, update the field, render each frame.

    python examples/dynamic_animation.py [OUT_DIR]

Only the dynamic meshes are re-rasterised by field.update(); the static room keeps its tile
lists.  The per-frame timings show what an update costs next to tracing.
"""
import imageio.v3 as iio
import numpy as np

from vlfgl.builtin import demo_camera, demo_lights, demo_scene
from vlfgl.rendering import render

from _common import make_field, out_dir

out = out_dir()
scene, dynamic_ids, animate = demo_scene()
field = make_field(scene)
cam = demo_camera(320, 240)
frames = []
n = 16
for i in range(n):
    animate(scene, i, n)            # scene.set_pose for each dynamic mesh
    field.update()                  # re-rasterise the dynamic meshes only
    img = render(field, cam, lights=demo_lights(), reflections=1)
    frames.append(img.color)
    print(f"frame {i:2d}: update {field.stats()['update_seconds']:.3f} s, "
          f"trace {img.timings['trace']:.3f} s, shadows {img.timings['shadow']:.3f} s")
iio.imwrite(out / "dynamic_animation.gif", np.stack(frames), duration=80, loop=0)
print(f"{len(dynamic_ids)} dynamic meshes -> {out / 'dynamic_animation.gif'}")
