"""Shared bits of the benchmark: configuration, timing, progress, machine facts, JSON."""
from __future__ import annotations

import inspect
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

T_START = time.perf_counter()


def log(msg: str) -> None:
    el = time.perf_counter() - T_START
    print(f"[bench {int(el // 60):02d}:{el % 60:05.2f}] {msg}", flush=True)


def vlfgl_defaults() -> dict:
    """The library's current default level and resolution (read, never assumed)."""
    import vlfgl

    p = inspect.signature(vlfgl.VisibilityField.__init__).parameters
    return {"level": p["level"].default, "resolution": p["resolution"].default,
            "backend": p["backend"].default}


@dataclass
class Config:
    quick: bool = False
    width: int = 640
    height: int = 480
    repeats: int = 5
    ao_per_hit: int = 8
    scenes: list = field(default_factory=lambda: ["room", "bunny", "bunny261k", "mix"])
    backends: list = field(default_factory=lambda: ["gl", "cpu"])
    # backends for scenes whose builds are expensive (quick mode trims these)
    big_scene_backends: list = field(default_factory=lambda: ["gl", "cpu"])
    trimesh_rays: int = 300
    bruteforce_rays: int = 128
    bruteforce_max_triangles: int = 30_000
    curve_levels: list = field(default_factory=lambda: [1, 2, 3, 4])
    curve_resolutions: list = field(default_factory=lambda: [16, 32, 64, 128, 256])
    curve_full_grid: bool = True          # every (level, resolution); else two 1D sweeps
    curve_extra_points: list = field(default_factory=lambda: [[5, 32], [5, 64]])  # beyond 1..4
    curve_gl_builds: bool = True          # GL build times on the 1D sweeps too
    size_subdivisions: list = field(default_factory=lambda: [0, 1, 2])
    # dynamic section: a frame = set_pose of every mover + update() + the primary rays; medians
    # over fig2_frames frames (after one warm-up frame)
    fig2_counts: list = field(default_factory=lambda: [1, 4, 16, 64, 256])   # x 1,280 triangles
    fig2_frames: int = 5
    fig2_modes: list = field(default_factory=lambda: ["instanced", "retile"])
    fig2_backends: list = field(default_factory=lambda: ["gl", "cpu"])
    fig2_big_subdiv: int = 5                                               # 20,480 triangles
    fig2_big_counts: list = field(default_factory=lambda: [1, 4, 16, 64, 256])
    fig2_big_retile_max: int = 16          # retile the big movers only up to this many
    frame_statics: list = field(default_factory=lambda: ["room", "room100k", "room267k"])
    frame_movers: list = field(default_factory=lambda: [16])   # x 1,280 triangles
    target_movers: int = 16                # update() against mover size: this many movers
    target_size_subdivs: list = field(default_factory=lambda: [2, 3, 5])   # 320, 1,280, 20,480
    target_static_movers: int = 64         # the frame with this many movers against none
    update_frames: int = 15                # update-only medians (cheap: more frames)
    follow_movers: int = 4
    follow_backends: list = field(default_factory=lambda: ["gl", "cpu"])
    only: list = field(default_factory=list)

    @classmethod
    def make(cls, quick: bool, only=None) -> "Config":
        c = cls()
        if quick:
            c.quick = True
            c.width, c.height = 320, 240
            c.repeats = 3
            c.scenes = ["room", "bunny", "bunny261k"]
            c.big_scene_backends = ["gl"]
            c.trimesh_rays = 50
            c.bruteforce_rays = 16
            c.curve_levels = [1, 2, 3, 4]
            c.curve_resolutions = [16, 32, 64, 128, 256]
            c.curve_full_grid = False
            c.curve_gl_builds = False
            c.curve_extra_points = []
            c.size_subdivisions = [0, 1, 2]
            c.fig2_counts = [1, 16, 64]
            c.fig2_frames = 3
            c.fig2_big_counts = [1, 16]
            c.fig2_big_retile_max = 1
            c.frame_statics = ["room", "room267k"]
            c.frame_movers = [16]
            c.target_size_subdivs = [2, 5]
            c.update_frames = 7
            c.follow_movers = 4
            c.follow_backends = ["gl"]
        c.only = list(only or [])
        return c

    def to_dict(self):
        return asdict(self)


# idle seconds before every timed workload call in the round-robin. Some peers leave worker
# threads spinning after they return (measured here: right after trimesh+embreex, vlfgl's primary
# rays on the 261k bunny took 45-78 ms instead of 31, Open3D's 25-31 ms instead of 20-24; after
# a 0.2 s pause neither was slowed), and whichever engine came next paid for it
QUIET_S = 0.3


def timed(fn, repeats: int):
    """Run fn() ``repeats`` times; (last result, dict of seconds: median/min/max/all)."""
    times, res = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return res, seconds_summary(times)


def turn_about(mine, theirs, repeats):
    """(seconds summary of mine, of theirs, mine's last answer): both called once to warm up
    (compiles, first touches), then one call each in turn, ``repeats`` times: the same rays for
    two engines in one process, so that the host's drift falls on both."""
    mine(), theirs()
    tv, to = [], []
    answer = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        answer = mine()
        tv.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        theirs()
        to.append(time.perf_counter() - t0)
    return seconds_summary(tv), seconds_summary(to), answer


def seconds_summary(times) -> dict:
    times = [float(t) for t in times]
    return {"median": statistics.median(times), "min": min(times), "max": max(times),
            "all": times}


def rate(n: int, secs: dict) -> dict:
    """rays/s from a seconds summary: median and spread (from the fastest/slowest repeat)."""
    med = secs["median"]
    return {"rays": int(n), "rays_per_s": n / med if med > 0 else None,
            "rays_per_s_min": n / secs["max"] if secs["max"] > 0 else None,
            "rays_per_s_max": n / secs["min"] if secs["min"] > 0 else None,
            "spread_rel": (secs["max"] - secs["min"]) / med if med > 0 else None,
            "seconds": secs}


def machine_facts() -> dict:
    facts = {"nproc": os.cpu_count(), "platform": platform.platform(),
             "python": sys.version.split()[0]}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    facts["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal"):
                    facts["mem_total_gib"] = round(int(line.split()[1]) / 2 ** 20, 1)
    except OSError:
        pass
    try:
        facts["loadavg_start"] = os.getloadavg()
    except OSError:
        pass
    facts["vlfgl_git"] = _git_state()
    for mod in ("numpy", "numba", "open3d", "trimesh", "embreex", "moderngl"):
        try:
            facts[f"{mod}_version"] = __import__(mod).__version__
        except Exception as e:  # noqa: BLE001
            facts[f"{mod}_version"] = f"unavailable ({type(e).__name__})"
    try:
        import numba

        facts["numba_threads"] = numba.config.NUMBA_NUM_THREADS
    except Exception:
        pass
    return facts


def _git_state() -> dict:
    """HEAD and whether vlfgl/ has uncommitted changes (the library moves while we measure)."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                              text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--short", "--", "vlfgl", "glsl"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.split("\n")
        return {"head": head, "vlfgl_uncommitted": [d.strip() for d in dirty if d.strip()]}
    except Exception as e:  # noqa: BLE001
        return {"error": str(e)}


def jsonable(x):
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, float):
        return x if np.isfinite(x) else None
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def write_json(path: Path, obj) -> None:
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(jsonable(obj), indent=1))
    tmp.replace(path)


def dig(d, *path):
    """d[path[0]][path[1]]..., or None where a level is missing (results.json is sparse)."""
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


def each_scene(makers, run, describe) -> list:
    """[run(bs) for bs made by each of makers], each scene announced by ``describe(bs)``; a scene
    that fails is an error row ({"scene", "error"}), the others still run."""
    rows = []
    for make in makers:
        bs = make()
        log(describe(bs))
        try:
            rows.append(run(bs))
        except Exception as e:  # noqa: BLE001
            rows.append({"scene": bs.name, "error": f"{type(e).__name__}: {e}"})
            log(f"  FAILED {rows[-1]['error']}")
    return rows
