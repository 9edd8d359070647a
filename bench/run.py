"""Run the benchmark sections in order, saving results.json after each one."""
from __future__ import annotations

import datetime
import os
import sys
import time
import traceback
from pathlib import Path

from . import curves, distributed, dynamic, multihit, pencils, persist, report, secondary, static
from .common import Config, jsonable, log, machine_facts, vlfgl_defaults, write_json

SECTIONS = ("scenes", "curves", "size", "dynamic", "secondary", "pencils", "multihit", "persist", "distributed")
SCENE_NAMES = ("room", "bunny", "bunny261k", "mix")


def _gl_renderer() -> str | None:
    try:
        import numpy as np

        import vlfgl

        s = vlfgl.Scene()
        s.add((np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]])))
        f = vlfgl.VisibilityField(s, level=1, resolution=4, backend="gl")
        st = f.stats()
        return f"{st.get('gl_renderer')} ({st.get('context')})"
    except Exception as e:  # noqa: BLE001
        return f"unavailable: {type(e).__name__}: {e}"


def _lock(out: Path):
    """One run per output folder: two runs writing the same results.json garble each other."""
    lock = out / ".bench.lock"
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        try:
            pid = int(lock.read_text().strip() or 0)
            os.kill(pid, 0)                          # alive?
        except (ValueError, ProcessLookupError, PermissionError, OSError):
            lock.unlink(missing_ok=True)             # stale lock of a dead run
            return _lock(out)
        return None, pid
    os.write(fd, str(os.getpid()).encode())
    os.close(fd)
    return lock, None


def main(quick: bool, only: list[str], out: Path, argv: list[str]) -> int:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock, other = _lock(out)
    if lock is None:
        print(f"another benchmark run (pid {other}) is writing to {out}; wait for it or pass "
              f"--out OTHER_DIR", file=sys.stderr)
        return 3
    try:
        return _main(quick, only, out, argv)
    finally:
        lock.unlink(missing_ok=True)


def _main(quick: bool, only: list[str], out: Path, argv: list[str]) -> int:
    cfg = Config.make(quick, only)
    wanted = set(only or SECTIONS)
    # --only may name a scene: run the scene table for just those
    scene_only = [s for s in wanted if s in SCENE_NAMES]
    if scene_only:
        cfg.scenes = [s for s in cfg.scenes if s in scene_only] or scene_only
        wanted.add("scenes")
    unknown = wanted - set(SECTIONS) - set(SCENE_NAMES)
    if unknown:
        print(f"--only: unknown name(s) {sorted(unknown)}; choose from {SECTIONS + SCENE_NAMES}",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    res = {"command": "python -m bench " + " ".join(argv), "started": datetime.datetime.now().isoformat(timespec="seconds"),
           "config": cfg.to_dict(), "machine": machine_facts(), "vlfgl_defaults": vlfgl_defaults(),
           "errors": []}
    res["machine"]["gl_renderer"] = _gl_renderer()
    log(f"machine: {res['machine'].get('nproc')} cores, {res['machine'].get('cpu_model')}, "
        f"GL: {res['machine']['gl_renderer']}; mode {'quick' if quick else 'full'}; out {out}")

    def save(plots=False):
        """results.json + results.md after every section (a crash keeps what was measured);
        the PNGs at the end only (rendering them takes seconds)."""
        res["total_seconds"] = time.perf_counter() - t0
        try:
            res["machine"]["loadavg_end"] = os.getloadavg()
        except OSError:
            pass
        if plots:
            try:
                res["plots"] = report.plots(res, out)
            except Exception as e:  # noqa: BLE001
                res["errors"].append(f"plots: {type(e).__name__}: {e}")
                traceback.print_exc()
        write_json(out / "results.json", res)
        (out / "results.md").write_text(report.markdown(jsonable(res)))

    def section(name, fn):
        try:
            fn()
        except Exception as e:  # noqa: BLE001 -- a failing section must not lose the others
            msg = f"{name}: {type(e).__name__}: {e}"
            res["errors"].append(msg)
            log(f"SECTION FAILED {msg}")
            traceback.print_exc()
        save()

    if "scenes" in wanted:
        def run_scenes():
            res["scenes"] = {}
            for s in cfg.scenes:
                res["scenes"][s] = static.bench_scene(s, cfg, res)
                save()
        section("scenes", run_scenes)
    if "curves" in wanted:
        section("curves", lambda: res.__setitem__("curves", curves.level_resolution(cfg)))
    if "size" in wanted:
        section("size", lambda: res.__setitem__("size_curve", static.size_curve(cfg, res)))
    if "dynamic" in wanted:
        t_dyn = time.perf_counter()

        def run_dynamic():
            res["fig2"] = dynamic.fig2(cfg, out)
            save()
            res["frame_vs_open3d"] = dynamic.frame_vs_open3d(cfg)
            save()
            res["dynamic_targets"] = dynamic.targets(cfg)
            res["dynamic_targets"]["summary"] = report.dynamic_targets(res)
            save()
            res["follow"] = dynamic.follow(cfg, res.get("fig2"), res.get("frame_vs_open3d"))
        section("dynamic", run_dynamic)
        log(f"dynamic section: {time.perf_counter() - t_dyn:.0f} s")
        res["dynamic_seconds"] = time.perf_counter() - t_dyn
    # the sections that are one call each: results under their name, their time beside it
    for name, run in (("secondary", secondary.secondary), ("pencils", pencils.pencils),
                      ("multihit", multihit.multihit), ("persist", persist.persist),
                      ("distributed", distributed.distributed)):
        if name in wanted:
            t_sec = time.perf_counter()
            section(name, lambda run=run, name=name: res.__setitem__(name, run(cfg)))
            res[f"{name}_seconds"] = time.perf_counter() - t_sec
    save(plots=True)
    log(f"done in {time.perf_counter() - t0:.0f} s: {out / 'results.json'}, {out / 'results.md'}, "
        + ", ".join(res.get("plots", [])))
    return 0


def replot(out: Path) -> int:
    import json

    out = Path(out)
    res = json.loads((out / "results.json").read_text())
    if res.get("scenes") and res.get("size_curve"):
        cfg = Config(**{k: v for k, v in res["config"].items() if k in Config.__dataclass_fields__})
        res["size_curve"] = static.size_curve(cfg, res)      # from the stored sections only
    if isinstance(res.get("dynamic_targets"), dict):
        res["dynamic_targets"]["summary"] = report.dynamic_targets(res)
    res["plots"] = report.plots(res, out)
    write_json(out / "results.json", res)
    (out / "results.md").write_text(report.markdown(jsonable(res)))
    log(f"re-rendered {out / 'results.md'} and " + ", ".join(res["plots"]))
    return 0
