"""`vlfgl demo`: the built-in static + dynamic scene, end to end.

Builds the visibility field of vlfgl.builtin's room, renders a still (shadows, mirror
reflections, ambient occlusion), a depth | normal picture, and an animation in which the
dynamic objects move: per frame ``animate`` poses them, ``field.update()`` re-rasterises only
the dynamic meshes, and the frame is traced.  Writes still.png, depth_normal.png,
animation.mp4, animation.gif and timings.json into --out (default vlfgl-demo).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np


def add_arguments(parser) -> None:
    from .render import add_field_arguments

    parser.add_argument("--out", default="vlfgl-demo", help="output folder (default: vlfgl-demo)")
    parser.add_argument("--width", type=int, default=320, help="image width (default 320)")
    parser.add_argument("--height", type=int, default=240, help="image height (default 240)")
    parser.add_argument("--frames", type=int, default=24, help="animation frames (default 24)")
    parser.add_argument("--fps", type=float, default=12.0, help="animation frame rate (default 12)")
    add_field_arguments(parser)
    parser.add_argument("--no-shadows", dest="shadows", action="store_false", default=True,
                        help="no shadow rays")
    parser.add_argument("--reflections", type=int, default=2, help="mirror bounces (default 2)")
    parser.add_argument("--ao", type=int, default=8,
                        help="ambient-occlusion rays per pixel in the still (default 8; the "
                             "animation uses none, to stay quick)")
    parser.add_argument("--spp", type=int, default=4,
                        help="colour samples a pixel in the still (anti-aliasing; default 4, each with its "
                             "own AO rays; the animation uses 1)")
    parser.add_argument("--detail", type=int, default=1, help="tessellation of the curved objects (default 1)")
    parser.add_argument("--no-progress", dest="progress", action="store_false", default=True,
                        help="no progress bar")
    spread = parser.add_mutually_exclusive_group()
    spread.add_argument("--dask", metavar="SCHEDULER_ADDRESS", default=None,
                        help="render the animation's frames on this Dask cluster (needs vlfgl[dask]); "
                             "its workers must see the output folder, where the field is saved")
    spread.add_argument("--workers", type=int, default=None, metavar="N",
                        help="render the animation's frames on a local Dask cluster of N worker processes "
                             "(needs vlfgl[dask])")


def _check(args):
    for name, lo in (("width", 1), ("height", 1), ("frames", 1), ("spp", 1)):
        if getattr(args, name) < lo:
            raise ValueError(f"{name}: expected an integer >= {lo}, got {getattr(args, name)}")
    if not args.fps > 0:
        raise ValueError(f"fps: expected a positive number, got {args.fps}")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {args.workers}")
    if args.dask is not None or args.workers is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ValueError("--dask / --workers need Dask: pip install \"vlfgl[dask]\"") from None


def run_demo(out="vlfgl-demo", width=320, height=240, frames=24, fps=12.0, level=3, resolution="auto",
             backend="gl", shadows=True, reflections=2, ao=8, detail=1, progress=True, spp=4,
             dask=None, workers=None) -> dict:
    """Everything `vlfgl demo` does; returns the timings dict it writes to timings.json.
    ``dask`` (a scheduler's address) or ``workers`` (a local cluster of that many processes):
    the animation's frames rendered on a Dask cluster (vlfgl.distributed), from the field saved
    in ``out``/field."""
    import imageio.v3 as iio
    from tqdm import tqdm

    from ..builtin import demo_camera, demo_lights, demo_scene
    from ..field import VisibilityField
    from ..rendering import depth_image, normal_image, render
    from ..video import write_gif, write_mp4

    def say(msg):
        # long stages announce themselves (on stderr, beside tqdm's bar): the first run of vlfgl
        # on a machine spends minutes compiling its numba kernels with nothing else to show
        if progress:
            print(f"vlfgl demo: {msg}", file=sys.stderr, flush=True)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    say("compiling vlfgl's kernels on a tiny room (the first run on a machine: minutes on 2 cores; "
        "cached beside the package afterwards)")
    t0 = time.perf_counter()
    _compile_kernels(backend, shadows, reflections, ao)
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    say(f"kernels ready in {t_compile:.1f} s; building the demo room and its visibility field ({backend} tiler)")
    scene, dyn, animate = demo_scene(detail)
    t_scene = time.perf_counter() - t0
    t0 = time.perf_counter()
    field = VisibilityField(scene, level=level, resolution=resolution, backend=backend)
    t_build = time.perf_counter() - t0
    cam = demo_camera(width, height)
    lights = demo_lights()

    say(f"field built in {t_build:.1f} s; rendering the still {width}x{height}, {spp} samples a pixel")
    still = render(field, cam, lights=lights, shadows=shadows, reflections=reflections, ao_samples=ao,
                   samples_per_pixel=spp)
    iio.imwrite(out / "still.png", still.color)
    iio.imwrite(out / "depth_normal.png", np.concatenate([depth_image(still), normal_image(still)], axis=1))

    say(f"still in {still.timings['total']:.1f} s -> {out / 'still.png'}; animating {frames} frames")
    per_frame = []
    spread = None
    if dask is not None or workers is not None:
        t0 = time.perf_counter()
        images, spread = _frames_on_dask(field, scene, dyn, animate, frames, cam, lights, shadows, reflections, out,
                                         dask, workers, progress, say)
        spread["seconds"] = time.perf_counter() - t0
    else:
        images = []
        for f in tqdm(range(frames), desc="vlfgl demo", unit="frame", disable=not progress):
            t0 = time.perf_counter()
            animate(scene, f, frames)
            field.update()
            t_update = time.perf_counter() - t0
            img = render(field, cam, lights=lights, shadows=shadows, reflections=reflections)
            images.append(img.color)
            per_frame.append({"frame": f, "update": t_update, **img.timings, "rays": img.rays})
    say(f"writing {out / 'animation.mp4'} and {out / 'animation.gif'}")
    write_mp4(out / "animation.mp4", np.stack(images), fps, progress=progress)
    write_gif(out / "animation.gif", np.stack(images), fps, progress=progress)

    try:
        stats = {k: v for k, v in field.stats().items() if isinstance(v, (int, float, str, bool, type(None)))}
    except Exception as exc:  # a report; must not lose the images
        stats = {"error": repr(exc)}

    def mean(key):
        vals = [p.get(key, 0.0) for p in per_frame]
        return float(np.mean(vals)) if vals else 0.0

    summary = {
        "width": width, "height": height, "frames": frames, "backend": backend, "level": level,
        "resolution": field.resolution, "shadows": shadows, "reflections": reflections, "still_ao": ao, "still_spp": spp,
        "triangles": int(sum(len(m.faces) for m in scene.meshes)),
        "dynamic_triangles": int(sum(len(scene.mesh(i).faces) for i in dyn)),
        "compile_seconds": t_compile, "scene_seconds": t_scene, "build_seconds": t_build,
        "still": {**still.timings, "rays": still.rays},
        "frame_mean": {k: mean(k) for k in ("update", "trace", "shadow", "materials", "shade", "total")},
        "frames_detail": per_frame,
        "field": stats,
        "distributed": spread,
    }
    with open(out / "timings.json", "w") as fh:
        json.dump(summary, fh, indent=2, default=float)
    return summary


def _frames_on_dask(field, scene, dyn, animate, frames, cam, lights, shadows, reflections, out, address, workers,
                    progress, say):
    """The animation's frames rendered on a Dask cluster (the scheduler at ``address``, or a
    local one of ``workers`` processes, numba's threads shared out among them) from the field
    saved in out/field: (images, what ran where)."""
    from distributed import Client

    from ..distributed import local_cluster, render_frames

    path = field.save(out / "field")
    poses = []
    for f in range(frames):
        animate(scene, f, frames)
        poses.append({i: scene.mesh(i).pose.copy() for i in dyn})
    if address is not None:
        cluster, where = None, address
    else:
        cluster = local_cluster(workers)
        where = f"a local cluster of {workers} worker processes"
    say(f"rendering the frames on {where} (the field saved in {path})")
    try:
        with Client(cluster if cluster is not None else address) as client:
            n_workers = len(client.scheduler_info()["workers"])
            images = render_frames(path, scene, cam, poses, client=client, progress=progress, lights=lights,
                                   shadows=shadows, reflections=reflections)
    finally:
        if cluster is not None:
            cluster.close()
    return images, {"scheduler": where, "workers": n_workers, "field": str(path)}


def _compile_kernels(backend, shadows, reflections, ao) -> None:
    """Everything the demo runs, once, on the room at its coarsest and a 64 x 64 image (a batch
    big enough for the camera's origin map; two frames, so that the second batch from the eye
    builds the static bound): numba compiles (or loads from its cache) every kernel here, so
    that the timings after it are the work's own."""
    from ..builtin import demo_camera, demo_lights, demo_scene
    from ..field import VisibilityField
    from ..rendering import render

    scene, _, animate = demo_scene(0)
    cam = demo_camera(64, 64)
    with VisibilityField(scene, level=1, resolution=8, backend=backend) as field:
        for frame in range(2):
            animate(scene, frame, 2)
            field.update()
            render(field, cam, lights=demo_lights(), shadows=shadows, reflections=reflections,
                   ao_samples=min(ao, 2), samples_per_pixel=2)


def main(args) -> int:
    _check(args)
    s = run_demo(out=args.out, width=args.width, height=args.height, frames=args.frames, fps=args.fps,
                 level=args.level, resolution=args.resolution, backend=args.backend,
                 shadows=args.shadows, reflections=args.reflections, ao=args.ao, detail=args.detail,
                 progress=args.progress, spp=args.spp, dask=args.dask, workers=args.workers)
    fm = s["frame_mean"]
    if s["distributed"] is not None:
        d = s["distributed"]
        print(f"vlfgl demo ({s['backend']}, {s['triangles']} triangles, {s['dynamic_triangles']} dynamic): "
              f"kernels compiled or loaded in {s['compile_seconds']:.2f} s; field built in {s['build_seconds']:.2f} s; "
              f"still {s['still']['total']:.2f} s; {s['frames']} frames on {d['workers']} Dask workers in "
              f"{d['seconds']:.2f} s -> {args.out}/ (still.png, depth_normal.png, animation.mp4, animation.gif, "
              "timings.json, field/)")
        return 0
    print(f"vlfgl demo ({s['backend']}, {s['triangles']} triangles, {s['dynamic_triangles']} dynamic): "
          f"kernels compiled or loaded in {s['compile_seconds']:.2f} s; field built in {s['build_seconds']:.2f} s; "
          f"still {s['still']['total']:.2f} s; "
          f"per frame update {fm['update']:.3f} s + trace {fm['trace']:.3f} s + shadow {fm['shadow']:.3f} s "
          f"+ shade {fm['shade'] + fm['materials']:.3f} s -> {args.out}/ "
          "(still.png, depth_normal.png, animation.mp4, animation.gif, timings.json)")
    return 0
