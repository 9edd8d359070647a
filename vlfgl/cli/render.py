"""`vlfgl render SCENE --out IMG.png`: ray-trace any file trimesh loads to a PNG.

The file is loaded with ``trimesh.load(path, force="scene")`` (node transforms become mesh
poses), the camera frames the whole scene unless --eye/--target are given, and the default
light is vlfgl.lights.default_lights' headlight.  The camera, field and loading helpers here
are shared with `vlfgl compare`.
"""
from __future__ import annotations

import logging
import math
import time
from pathlib import Path

log = logging.getLogger("vlfgl")

BUILTIN_NAMES = ("builtin", "demo")


def load_scene(path, dynamic: bool = False):
    """A vlfgl Scene from a file trimesh loads, or the built-in demo scene for 'builtin'."""
    if str(path) in BUILTIN_NAMES:
        from ..builtin import demo_scene

        return demo_scene()[0]
    import trimesh

    from ..scene import Scene

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"scene: no such file {str(path)!r} (or use 'builtin')")
    for name in missing_textures(p):
        log.warning(f"vlfgl: texture {name!r} of {p.name} cannot be read; its material renders in its base colour")
    try:
        loaded = trimesh.load(str(p), force="scene")
    except Exception as exc:
        raise ValueError(f"scene: trimesh cannot load {str(path)!r} ({exc})") from None
    scene = Scene.from_trimesh(loaded, dynamic=dynamic)
    if len(scene) == 0:
        raise ValueError(f"scene: {str(path)!r} holds no triangle mesh")
    return scene


def missing_textures(path) -> list[str]:
    """The texture files an OBJ's material libraries name (map_Kd) that cannot be read (trimesh
    loads such a material without its image, and says nothing)."""
    p = Path(path)
    if p.suffix.lower() != ".obj":
        return []
    missing = []
    try:
        libs = [line.split(None, 1)[1].strip() for line in p.read_text(errors="replace").splitlines()
                if line.startswith("mtllib") and len(line.split(None, 1)) == 2]
    except OSError:
        return []
    for lib in libs:
        mtl = p.parent / lib
        try:
            lines = mtl.read_text(errors="replace").splitlines()
        except OSError:
            continue
        for line in lines:
            parts = line.strip().split()
            if parts and parts[0].lower() == "map_kd" and len(parts) > 1:
                name = parts[-1]        # options (-s, -o ...) come before the file name
                if not (mtl.parent / name).is_file():
                    missing.append(name)
    return missing


def scene_lights(path):
    """The lights a scene comes with: the built-in room's ceiling light, else None (the
    renderer's default headlight)."""
    if str(path) in BUILTIN_NAMES:
        from ..builtin import demo_lights

        return demo_lights()
    return None


def _positive(kind):
    def parse(text):
        v = kind(text)
        if not v > 0:
            raise ValueError(f"expected a positive number, got {text}")
        return v
    parse.__name__ = kind.__name__
    return parse


def add_camera_arguments(parser, width=640, height=480) -> None:
    g = parser.add_argument_group("camera")
    g.add_argument("--width", type=_positive(int), default=width, help=f"image width (default {width})")
    g.add_argument("--height", type=_positive(int), default=height, help=f"image height (default {height})")
    g.add_argument("--yfov", type=_positive(float), default=50.0,
                   help="vertical field of view in degrees (default 50)")
    g.add_argument("--eye", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="camera position (default: framing the whole scene)")
    g.add_argument("--target", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="point looked at (default: the scene's centre)")
    g.add_argument("--up", type=float, nargs=3, metavar=("X", "Y", "Z"), default=(0.0, 1.0, 0.0),
                   help="the scene's up direction: the camera keeps it up in the image and frames the "
                        "scene from the front, a little above (default 0 1 0, glTF's; Z-up files such as "
                        "many STL and PLY want --up 0 0 1)")
    g.add_argument("--ortho", action="store_true",
                   help="a parallel (orthographic) view from the same side, framing the whole scene; "
                        "the field stores its direction")


def _resolution_arg(text: str):
    """--resolution: an integer, or "auto" (VisibilityField picks it from the triangle count)."""
    import argparse

    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or 'auto', got {text!r}") from None


def add_field_arguments(parser) -> None:
    g = parser.add_argument_group("visibility field")
    g.add_argument("--level", type=int, default=3, help="direction-set level (default 3)")
    g.add_argument("--resolution", type=_resolution_arg, default="auto",
                   help="tiles per side per direction, or auto (default: 64, more for >80k triangles)")
    g.add_argument("--backend", choices=("gl", "cpu"), default="gl",
                   help="tiling backend: gl (rasterised, default) or cpu (scan-line)")


def camera_from_args(args, scene):
    """The camera the options ask for: --eye/--target, else one framing the scene (for the
    built-in scene, its own camera)."""
    import numpy as np

    from ..camera import Camera, frame_bounds

    yfov = math.radians(args.yfov)
    if not 0 < yfov < math.pi:
        raise ValueError(f"yfov: expected degrees in (0, 180), got {args.yfov}")
    cam = _perspective_from_args(args, scene, yfov)
    if not getattr(args, "ortho", False):
        return cam
    from ..camera import OrthographicCamera

    # the pinhole's viewing direction, the whole scene in view
    return OrthographicCamera.frame_bounds(scene.bounds(), -cam.forward, args.width, args.height, up=args.up)


def _perspective_from_args(args, scene, yfov):
    import numpy as np

    from ..camera import Camera, frame_bounds

    bounds = scene.bounds()
    if args.eye is None and args.target is None:
        if str(getattr(args, "scene", "")) in BUILTIN_NAMES:
            from ..builtin import demo_camera

            return demo_camera(args.width, args.height, yfov=yfov)
        return frame_bounds(bounds, yfov, args.width, args.height, up=args.up)
    target = np.asarray(args.target if args.target is not None else bounds.mean(axis=0), float)
    if args.eye is None:
        cam = frame_bounds(bounds, yfov, args.width, args.height, up=args.up)
        eye = cam.position + (target - bounds.mean(axis=0))
    else:
        eye = np.asarray(args.eye, float)
    return Camera.look_at(eye, target, args.up, yfov, args.width, args.height)


def lights_and_directions(args, scene, cam):
    """The lights to render with (the scene's, else the default headlight; --sun: a directional
    light beside the scene's, or in place of the headlight, with a little ambient light) and
    the directions the field should store besides its own (the sun's, a parallel view's;
    None: none)."""
    import numpy as np

    from ..camera import OrthographicCamera
    from ..directions import PARALLEL_TOL
    from ..lights import AmbientLight, DirectionalLight

    lights = scene_lights(args.scene)
    extra = []
    if isinstance(cam, OrthographicCamera):
        extra.append(cam.forward)
    if args.sun is not None:
        sun = DirectionalLight(direction=tuple(args.sun), intensity=3.0)
        lights = (lights if lights is not None else [AmbientLight(intensity=0.12)]) + [sun]
        # along the view's direction already: one stored direction serves both
        if not extra or abs(float(np.dot(extra[0], sun.direction))) < 1.0 - PARALLEL_TOL:
            extra.append(sun.direction)
    return lights, (np.array(extra) if extra else None)


def camera_summary(cam) -> str:
    """One line naming the camera a command chose: kind, eye, viewing direction, up, field of view."""
    import numpy as np

    from ..camera import OrthographicCamera

    eye = np.round(cam.position, 3).tolist()
    fwd = np.round(cam.forward, 3).tolist()
    up = np.round(cam.pose[:3, 1] / np.linalg.norm(cam.pose[:3, 1]), 3).tolist()
    if isinstance(cam, OrthographicCamera):
        view = f"orthographic {2 * cam.xmag:.3g} x {2 * cam.ymag:.3g}"
    else:
        view = f"pinhole, vertical field of view {np.degrees(cam.yfov):.0f} deg"
    return f"{view}, eye {eye}, looking along {fwd}, up {up}, {cam.width}x{cam.height}"


def extra_note(field) -> str:
    """', k extra directions' when the field stores directions of its own (the sun's, the view's)."""
    k = len(field.directions.extra)
    return f", {k} extra direction{'s' if k != 1 else ''}" if k else ""


def add_arguments(parser) -> None:
    parser.add_argument("scene", help="a mesh or scene file trimesh loads (glTF/GLB, OBJ, PLY, STL), "
                                      "or 'builtin' for the built-in demo scene")
    parser.add_argument("--out", required=True, help="output PNG path")
    add_camera_arguments(parser)
    add_field_arguments(parser)
    parser.add_argument("--shadows", dest="shadows", action="store_true", default=True,
                        help="trace hard shadows (default)")
    parser.add_argument("--no-shadows", dest="shadows", action="store_false", help="no shadows")
    parser.add_argument("--reflections", type=int, default=0, help="mirror bounces (default 0)")
    parser.add_argument("--ao", type=int, default=0, help="ambient-occlusion rays per pixel (default 0)")
    parser.add_argument("--spp", type=int, default=1,
                        help="colour samples a pixel (anti-aliasing; default 1: the pixel centre)")
    parser.add_argument("--sun", type=float, nargs=3, metavar=("X", "Y", "Z"), default=None,
                        help="a sun: a directional light travelling along X Y Z, in place of the default "
                             "headlight (the field stores its direction: its shadow rays stay in one tile)")
    parser.add_argument("--depth-out", default=None, help="also write a depth picture to this PNG")


def main(args) -> int:
    import imageio.v3 as iio

    from ..field import VisibilityField
    from ..rendering import depth_image, render

    t0 = time.perf_counter()
    scene = load_scene(args.scene)
    cam = camera_from_args(args, scene)
    t_load = time.perf_counter() - t0
    lights, extra = lights_and_directions(args, scene, cam)
    print(f"camera: {camera_summary(cam)}")
    t0 = time.perf_counter()
    field = VisibilityField(scene, level=args.level, resolution=args.resolution, backend=args.backend,
                            extra_directions=extra)
    t_build = time.perf_counter() - t0
    img = render(field, cam, lights=lights, shadows=args.shadows, reflections=args.reflections,
                 ao_samples=args.ao, samples_per_pixel=args.spp)
    out = Path(args.out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(out, img.color)
    if args.depth_out:
        iio.imwrite(args.depth_out, depth_image(img))
    n_tris = sum(len(m.faces) for m in scene.meshes)
    stages = ", ".join(f"{k} {v:.3f}" for k, v in img.timings.items() if k != "total")
    print(f"{args.scene}: {len(scene)} meshes, {n_tris} triangles; load {t_load:.2f} s, "
          f"field ({args.backend}{extra_note(field)}) {t_build:.2f} s, render {img.timings['total']:.2f} s ({stages}); "
          f"{img.mask.mean() * 100:.1f}% of pixels hit -> {out}")
    return 0
