"""vlfgl benchmark suite: one command runs everything.

    cd /work/main && PYTHONPATH=. /work/venv/bin/python -m bench            # full run, 7-10 min here (2 cores)
    cd /work/main && PYTHONPATH=. /work/venv/bin/python -m bench --quick    # < ~5 min (2 cores)
    python -m bench --only scenes|curves|size|dynamic|secondary|pencils|multihit|persist|distributed|room|bunny|bunny261k|mix ...  [--out DIR]
    python -m bench --replot [--out DIR]     # re-render results.md + PNGs from DIR/results.json

Writes DIR/results.json (everything measured), DIR/results.md (tables), DIR/fig2_dynamic.csv and
PNG plots (rays_per_second, curves_level_resolution, size_curve, fig2_dynamic, frame_vs_open3d);
DIR defaults to bench/results. Progress goes to stdout.

Sections:
  scenes   room (23k, camera inside), bunny (16k), bunny261k (subdivided twice), mix (the shared
           models): primary, shadow and AO rays for vlfgl (backends gl and cpu), Open3D
           RaycastingScene, trimesh+embreex, trimesh ray_triangle (ray subset), numpy brute force
           (tiny scenes, ray subset); build/update time, stats(), agreement with Open3D.
  curves   rays/s, build time and memory against level (1..4) and resolution (16..256), room.
  size     rays/s against scene size (bunny subdivided 0, 1, 2 times).
  dynamic  movers held as instances (movers="instanced") and re-tiled (movers="retile"), backends
           gl and cpu: the seed's Figure 2 (update, its parts, trace and frame against 1..256
           icospheres of 1,280 triangles, and a curve of 20,480-triangle movers; Open3D rebuilding
           per frame alongside), frame time with 16 movers against Open3D over the 23k, ~100k and
           ~267k rooms, update() against mover size (320 .. 20,480 triangles), the frame with 64
           movers against the static room alone, "update time follows the dynamic triangles
           only", and a "Dynamic targets" table (results.md) of the issue's targets, pass/miss.
  multihit count_intersections and list_intersections against Open3D's on the same rays (the room
           and the bunny: camera rays and rays through the whole scene), checked against brute
           force, the counts compared with Open3D's.
  persist  saved fields: build against save and load (memory-mapped and read whole), the 261k
           bunny and the room, answers compared.
  distributed  vlfgl.distributed on a local cluster of 2 workers x 1 thread against the field in
           process (2 threads): 2M rays (sent from the client, and already on the workers), a
           chunk-size sweep, the demo's 24 frames.
--quick: 320x240 images, 3 repeats, fewer scenes/backends/points (see bench/common.py Config.make).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _parse(argv):
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small images, fewer repeats: < ~5 min")
    ap.add_argument("--only", nargs="+", default=[], metavar="NAME",
                    help="sections (scenes curves size dynamic) or scenes (room bunny bunny261k mix)")
    ap.add_argument("--replot", action="store_true",
                    help="only re-render results.md and the PNGs from OUT/results.json")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"),
                    help="output folder (default bench/results)")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parse(argv)
    import warnings

    warnings.filterwarnings("ignore", message=".*TBB.*")     # numba's threading-layer notice
    if args.replot:
        from .run import replot

        return replot(Path(args.out))
    from .run import main as run_main

    return run_main(args.quick, args.only, Path(args.out), argv)


if __name__ == "__main__":
    sys.exit(main())
