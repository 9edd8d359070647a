"""Curves that choose the library's defaults: rays/s, build time and memory of the room's primary
rays against ``level`` (1..4) and ``resolution`` (16..256)."""
from __future__ import annotations

import gc
import time

import numpy as np

from . import scenes, workloads
from . import peers
from .common import log, rate, seconds_summary, vlfgl_defaults


def _point(bs, prim, level, res, backend, repeats, trace=True, o3d=None):
    """One field: build, stats, primary rays/s (round-robin with Open3D on the same rays when
    ``o3d`` is given, so the ratio is immune to load drifting between points), update time."""
    import vlfgl

    t0 = time.perf_counter()
    field = vlfgl.VisibilityField(bs.scene, level=level, resolution=res, backend=backend)
    build = time.perf_counter() - t0
    st = field.stats()
    out = {"level": level, "resolution": res, "backend": backend, "directions": st["directions"],
           "build_s": build, "static_tile_s": st.get("static_tile_seconds"),
           "order_s": build - (st.get("static_tile_seconds") or 0.0),
           "static_entries": st["static_entries"], "bytes": st["bytes"],
           "entries_per_triangle_direction": st.get("entries_per_triangle_direction"),
           "static_tiler_tri_dirs_per_second": st.get("static_tiler_tri_dirs_per_second"),
           "max_angle_deg": st.get("max_angle_deg")}
    if trace:
        field.cast_rays(prim.o[:2048], prim.d[:2048])          # warm-up
        mine, theirs = [], []
        for _ in range(repeats):
            t1 = time.perf_counter()
            field.cast_rays(prim.o, prim.d)
            mine.append(time.perf_counter() - t1)
            if o3d is not None:
                t1 = time.perf_counter()
                o3d.cast(prim.o, prim.d)
                theirs.append(time.perf_counter() - t1)
        out["primary"] = rate(len(prim), seconds_summary(mine))
        out["rays_per_s"] = out["primary"]["rays_per_s"]
        if theirs:
            out["open3d_rays_per_s"] = rate(len(prim), seconds_summary(theirs))["rays_per_s"]
            out["ratio_vs_open3d"] = out["rays_per_s"] / out["open3d_rays_per_s"]
        if bs.dynamic_ids:
            ups = []
            mid = bs.dynamic_ids[0]
            p0 = bs.scene.mesh(mid).pose.copy()
            for k in range(3):
                p = p0.copy()
                p[:3, 3] += [0.01 * (k + 1), 0.0, 0.0]
                bs.scene.set_pose(mid, p)
                t1 = time.perf_counter()
                field.update()
                ups.append(time.perf_counter() - t1)
            bs.scene.set_pose(mid, p0)
            field.update()
            out["update_s"] = float(np.median(ups[1:]))
    field.close()
    del field
    gc.collect()
    return out


def level_resolution(cfg) -> dict:
    defaults = vlfgl_defaults()
    bs = scenes.room(width=cfg.width, height=cfg.height)
    if defaults["resolution"] == "auto":
        # the n that resolution="auto" picks for this scene marks the default point
        from vlfgl.field import scene_auto_resolution

        defaults = {**defaults, "resolution": scene_auto_resolution(bs.scene), "resolution_rule": "auto"}
    prim = workloads.primary(bs.camera)
    dl, dr = defaults["level"], defaults["resolution"]
    if cfg.curve_full_grid:
        grid = [(l, r) for l in cfg.curve_levels for r in cfg.curve_resolutions]
    else:
        grid = sorted({(l, dr) for l in cfg.curve_levels} | {(dl, r) for r in cfg.curve_resolutions})
    grid += [tuple(p) for p in cfg.curve_extra_points if tuple(p) not in grid]
    o3d = peers.Open3DEngine()
    if o3d.available:
        o3d.build(bs.triangles)
        o3d.cast(prim.o[:256], prim.d[:256])
    else:
        o3d = None
    points = []
    for (l, r) in grid:
        log(f"curves: level {l}, resolution {r} (cpu tiler build + primary rays)")
        try:
            p = _point(bs, prim, l, r, "cpu", cfg.repeats, o3d=o3d)
            log(f"  L={p['directions']} build {p['build_s']:.2f} s, {p['rays_per_s'] / 1e6:.3f} Mrays/s "
                f"({p.get('ratio_vs_open3d', float('nan')):.3f}x Open3D), {p['bytes'] / 2 ** 20:.0f} MiB")
        except Exception as e:  # noqa: BLE001
            p = {"level": l, "resolution": r, "backend": "cpu", "error": f"{type(e).__name__}: {e}"}
            log(f"  FAILED {p['error']}")
        points.append(p)
    gl_points = []
    if cfg.curve_gl_builds:
        sweep = sorted({(l, dr) for l in cfg.curve_levels} | {(dl, r) for r in cfg.curve_resolutions})
        for (l, r) in sweep:
            log(f"curves: GL build, level {l}, resolution {r}")
            try:
                p = _point(bs, prim, l, r, "gl", cfg.repeats, trace=False)
                log(f"  build {p['build_s']:.2f} s (tiling {p['static_tile_s']:.2f} s)")
            except Exception as e:  # noqa: BLE001
                p = {"level": l, "resolution": r, "backend": "gl", "error": f"{type(e).__name__}: {e}"}
                log(f"  FAILED {p['error']}")
            gl_points.append(p)
    out = {"scene": bs.name, "triangles": bs.n_triangles, "image": [cfg.width, cfg.height],
           "defaults": defaults, "points": points, "gl_build_points": gl_points}
    out["recommendation"] = recommend(points, defaults)
    return out


def recommend(points, defaults) -> dict:
    """Best (level, resolution) by speed, by speed per build second and by speed per MiB; the
    Pareto set over (speed up, build s down, bytes down); and a pick: within 15% of the fastest,
    the least build s x bytes. Speed is rays/s / Open3D rays/s measured alongside when every
    point has it (immune to load drifting between points), else rays/s."""
    ok = [p for p in points if p.get("rays_per_s")]
    if not ok:
        return {}
    use_ratio = all(p.get("ratio_vs_open3d") for p in ok)

    def speed(p):
        return p["ratio_vs_open3d"] if use_ratio else p["rays_per_s"]

    def key(p):
        return {"level": p["level"], "resolution": p["resolution"], "rays_per_s": p["rays_per_s"],
                "ratio_vs_open3d": p.get("ratio_vs_open3d"), "build_s": p["build_s"],
                "mib": p["bytes"] / 2 ** 20}

    fastest = max(ok, key=speed)
    per_build = max(ok, key=lambda p: speed(p) / p["build_s"])
    per_mib = max(ok, key=lambda p: speed(p) / p["bytes"])
    pareto = [p for p in ok if not any(
        speed(q) >= speed(p) and q["build_s"] <= p["build_s"] and q["bytes"] <= p["bytes"]
        and (speed(q) > speed(p) or q["build_s"] < p["build_s"] or q["bytes"] < p["bytes"])
        for q in ok)]
    near = [p for p in ok if speed(p) >= 0.85 * speed(fastest)]
    pick = min(near, key=lambda p: p["build_s"] * p["bytes"])
    cur = [p for p in ok if p["level"] == defaults["level"] and p["resolution"] == defaults["resolution"]]
    return {"speed_measure": "rays/s / Open3D rays/s" if use_ratio else "rays/s",
            "fastest": key(fastest), "best_speed_per_build_second": key(per_build),
            "best_speed_per_mib": key(per_mib),
            "pick_within_15pct_of_fastest_least_build_x_bytes": key(pick),
            "pareto": [key(p) for p in sorted(pareto, key=lambda p: (p["level"], p["resolution"]))],
            "current_default": key(cur[0]) if cur else None}
