"""Ambient occlusion: cosine-weighted hemisphere rays through field.occluded.

    python examples/ambient_occlusion.py [OUT_DIR] [--compare]

Lit by uniform ambient light only, so every shade of grey in the right image is occlusion:
creases, contacts and the undersides of objects darken.  Left: the same without AO.

--compare also writes ao_field_vs_random.png: a reference (1,024 random rays a pixel), then 16
random rays a pixel, then 16 rays along the field's stored directions (ao_directions="field"),
with each one's mean absolute difference from the reference (docs/rendering.md).
"""
import sys

import imageio.v3 as iio
import numpy as np

from vlfgl.builtin import demo_camera, demo_scene
from vlfgl.materials import set_material
from vlfgl.rendering import AmbientLight, render

from _common import make_field, out_dir

compare = "--compare" in sys.argv
if compare:
    sys.argv.remove("--compare")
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

if compare:
    # the visible fraction a pixel: AO image over the flat one, in linear light
    base = flat.linear.mean(axis=2)
    hit = flat.mask & (base > 0)

    def visible(img):
        return np.where(hit, img.linear.mean(axis=2) / np.where(hit, base, 1.0), 0.0)

    ref = render(field, cam, lights=light, ao_samples=1024, ao_distance=1.5, seed=1)
    stored = render(field, cam, lights=light, ao_samples=16, ao_distance=1.5, ao_directions="field")
    v_ref, v_rand, v_field = visible(ref), visible(ao), visible(stored)
    for name, v, img in (("random", v_rand, ao), ("field", v_field, stored)):
        diff = np.abs(v - v_ref)[hit]
        print(f"16 {name} rays a pixel: mean |visible - reference| {diff.mean():.4f}, "
              f"mean (visible - reference) {(v - v_ref)[hit].mean():+.4f}, p99 {np.percentile(diff, 99):.3f}; "
              f"{img.rays['ao'] / max(img.timings['ao'], 1e-9) / 1e6:.2f} M rays/s")
    grey = [np.repeat((np.clip(v, 0, 1) * 255).astype(np.uint8)[:, :, None], 3, axis=2) for v in (v_ref, v_rand, v_field)]
    iio.imwrite(out / "ao_field_vs_random.png", np.concatenate(grey, axis=1))
    print(f"-> {out / 'ao_field_vs_random.png'}")
