"""Ambient occlusion: cosine-weighted hemisphere rays through field.occluded.

    python examples/ambient_occlusion.py [OUT_DIR]

Lit by uniform ambient light only, so every shade of grey in the right image is occlusion:
creases, contacts and the undersides of objects darken.  Left: the same without AO.
"""
import imageio.v3 as iio
import numpy as np

from vlfgl.builtin import demo_camera, demo_scene
from vlfgl.materials import set_material
from vlfgl.rendering import AmbientLight, render

from _common import make_field, out_dir

out = out_dir()
scene, _, _ = demo_scene()
for mid in range(len(scene)):
    set_material(scene, mid, color=(0.5, 0.5, 0.5), specular=0.0, reflectivity=0.0)  # plain clay
field = make_field(scene)
cam = demo_camera(320, 240)
light = [AmbientLight(intensity=1.0)]
flat = render(field, cam, lights=light)
ao = render(field, cam, lights=light, ao_samples=16, ao_distance=1.5)
iio.imwrite(out / "ambient_occlusion.png", np.concatenate([flat.color, ao.color], axis=1))
print(f"{ao.rays['ao']} occlusion rays in {ao.timings['ao']:.2f} s "
      f"({ao.rays['ao'] / max(ao.timings['ao'], 1e-9) / 1e6:.2f} M rays/s) -> {out / 'ambient_occlusion.png'}")
