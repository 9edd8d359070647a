"""vlfgl against pyrender: the same scene, camera and lights; masks, depths and colours.

    python examples/compare_pyrender.py [OUT_DIR] [MESH_FILE]

Without a mesh file the built-in room is compared.  Writes side_by_side.png (vlfgl | pyrender |
difference) and metrics.json into OUT_DIR/compare.
"""
import sys

import numpy as np
import trimesh

import vlfgl
from vlfgl.builtin import demo_camera, demo_lights, demo_scene
from vlfgl.camera import frame_bounds
from vlfgl.compare import compare

from _common import make_field, out_dir

out = out_dir()
if len(sys.argv) > 2:
    scene = vlfgl.Scene.from_trimesh(trimesh.load(sys.argv[2], force="scene"))
    cam, lights = frame_bounds(scene.bounds(), np.radians(45), 320, 240), None
else:
    scene = demo_scene()[0]
    cam, lights = demo_camera(320, 240), demo_lights()
field = make_field(scene)
m = compare(scene, cam, field=field, lights=lights, out=out / "compare")
print(f"mask IoU {m['mask_iou']:.4f}, depth agreement {m['depth_agreement']:.4f}, "
      f"median relative depth error {m['depth_rel_error_median']:.2e}, PSNR {m['psnr']:.1f} dB")
