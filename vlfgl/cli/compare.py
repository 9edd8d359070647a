"""`vlfgl compare`: vlfgl against pyrender on one scene (vlfgl.compare does the work)."""
from __future__ import annotations

from .render import (add_camera_arguments, add_field_arguments, camera_from_args, camera_summary, load_scene,
                     scene_lights)


def add_arguments(parser) -> None:
    parser.add_argument("scene", help="a mesh or scene file trimesh loads (glTF/GLB, OBJ, PLY, STL), "
                                      "or 'builtin' for the built-in demo scene")
    parser.add_argument("--out", default="vlfgl-compare", help="output folder (default: vlfgl-compare)")
    add_camera_arguments(parser, width=320, height=240)
    add_field_arguments(parser)
    parser.add_argument("--shadows", action="store_true",
                        help="trace shadows in vlfgl's image (pyrender draws none)")
    parser.add_argument("--msaa", action="store_true",
                        help="let pyrender multisample (its depth then comes from an off-centre sample)")


def main(args) -> int:
    from ..compare import compare

    scene = load_scene(args.scene)
    cam = camera_from_args(args, scene)
    print(f"camera: {camera_summary(cam)}")
    m = compare(scene, cam, lights=scene_lights(args.scene), out=args.out, level=args.level,
                resolution=args.resolution, backend=args.backend, shadows=args.shadows, msaa=args.msaa)
    return 0 if m["mask_iou"] > 0 or m["hit_reference"] == 0 else 1
