"""Saved fields: loading a field against building it (the 261k bunny and the 23k room).

Per scene: the build (median of cfg.repeats, backend cfg.backends[0]), save, and load
memory-mapped and read whole (each a median over fresh loads of the same directory; the first
load after the save finds the files in the page cache, as every worker after the first would),
the directory's size, and the first batch of camera rays after a load against the same batch on
the built field (a memory-mapped load reads its pages then). Answers compared bit for bit.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import each_scene, log, timed
from .scenes import bunny_subdivided, room


def bench_scene(bs, cfg, backend: str) -> dict:
    import vlfgl

    field, build = timed(lambda: vlfgl.VisibilityField(bs.scene, backend=backend), cfg.repeats)
    where = Path(tempfile.mkdtemp(prefix="vlfgl-field-"))
    try:
        _, save = timed(lambda: field.save(where / "f"), 1)
        size = sum(p.stat().st_size for p in (where / "f").iterdir())
        loaded, mapped = timed(lambda: vlfgl.VisibilityField.load(where / "f", bs.scene), cfg.repeats)
        _, whole = timed(lambda: vlfgl.VisibilityField.load(where / "f", bs.scene, mmap=False), cfg.repeats)
        o, d = bs.camera.rays()
        t0 = time.perf_counter()
        got = loaded.cast_rays(o, d)
        first_loaded = time.perf_counter() - t0
        t0 = time.perf_counter()
        want = field.cast_rays(o, d)
        first_built = time.perf_counter() - t0
        same = all(np.array_equal(getattr(got, k), getattr(want, k)) for k in ("t", "mesh_id", "prim_id", "uv"))
    finally:
        shutil.rmtree(where, ignore_errors=True)
    row = {"scene": bs.name, "triangles": bs.n_triangles, "backend": backend, "build": build, "save": save,
           "load_mapped": mapped, "load_whole": whole, "bytes": int(size),
           "build_over_load": build["median"] / mapped["median"],
           "first_query_loaded_s": first_loaded, "first_query_built_s": first_built, "same_answers": bool(same)}
    log(f"  {bs.name}: build {build['median']:.2f} s, save {save['median']:.2f} s, load {1e3 * mapped['median']:.1f} ms "
        f"mapped / {1e3 * whole['median']:.1f} ms whole ({size / 2**20:.0f} MiB): build / load "
        f"{row['build_over_load']:.0f}x; first camera batch {1e3 * first_loaded:.0f} ms loaded, "
        f"{1e3 * first_built:.0f} ms built; same answers: {same}")
    field.close()
    loaded.close()
    return row


def persist(cfg) -> dict:
    backend = cfg.backends[0]
    rows = each_scene((lambda: bunny_subdivided(2), room), lambda bs: bench_scene(bs, cfg, backend),
                      lambda bs: f"saved fields: {bs.name} ({bs.n_triangles} triangles), backend {backend}")
    return {"scenes": rows}
