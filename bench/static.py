"""Static scenes: every engine on the same primary / shadow / AO rays (the main table)."""
from __future__ import annotations

import gc
import time

import numpy as np

from . import peers, scenes, workloads
from .common import QUIET_S, log, rate, seconds_summary, timed

REL_TOL = 1e-4


def make_scene(name: str, cfg):
    if name == "room":
        return scenes.room(width=cfg.width, height=cfg.height)
    if name == "bunny":
        return scenes.bunny(cfg.width, cfg.height)
    if name == "bunny261k":
        return scenes.bunny_subdivided(2, cfg.width, cfg.height)
    if name.startswith("bunny_sub"):
        return scenes.bunny_subdivided(int(name[len("bunny_sub"):]), cfg.width, cfg.height)
    if name == "mix":
        return scenes.mix(cfg.width, cfg.height)
    raise ValueError(f"unknown scene {name!r}")


def prepare(bs, cfg):
    """(workloads dict, reference dict, world triangle array) for a BenchScene."""
    meshes = bs.triangles
    v, f = scenes.merged(meshes)
    tris = np.ascontiguousarray(v[f])
    prim = workloads.primary(bs.camera)
    ref_engine = peers.Open3DEngine()
    if ref_engine.available:
        ref_engine.build(meshes)
        r = ref_engine.cast(prim.o, prim.d)
        ref_name = "open3d"
        ref_engine.close()
    else:
        e = peers.VlfglEngine("cpu")
        e.build(meshes)
        h = e.field.cast_rays(prim.o, prim.d)
        r = {"t": h.t, "tri": _global_tri(bs, h)}
        ref_name = "vlfgl-cpu"
        e.close()
    shadow, ao = workloads.secondary(prim, r["t"], r["tri"], tris, bs.light, bs.size,
                                     ao_per_hit=cfg.ao_per_hit)
    return {"primary": prim, "shadow": shadow, "ao": ao}, ref_name, tris


def _global_tri(bs, hits):
    """vlfgl (mesh_id, prim_id) -> index into scenes.merged(bs.triangles) faces."""
    sizes = np.array([len(m.faces) for m in bs.scene.meshes], np.int64)
    base = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    out = np.where(hits.mesh_id >= 0, base[np.maximum(hits.mesh_id, 0)] + hits.prim_id, -1)
    return out


def agreement(t_a, t_b, rel=REL_TOL) -> dict:
    """Fraction of rays whose hit/miss agree and, where both hit, |t_a - t_b| <= rel * t_b."""
    fa, fb = np.isfinite(t_a), np.isfinite(t_b)
    same_hit = fa == fb
    both = fa & fb
    close = np.zeros(len(t_a), bool)
    close[both] = np.abs(t_a[both] - t_b[both]) <= rel * np.maximum(np.abs(t_b[both]), 1e-300)
    ok = (~fa & ~fb) | close
    return {"rays": int(len(t_a)), "agree": float(ok.mean()) if len(ok) else None,
            "hit_miss_agree": float(same_hit.mean()) if len(ok) else None,
            "disagree_rays": int((~ok).sum()),
            "max_rel_dt_where_both_hit": float(np.max(np.abs(t_a[both] - t_b[both]) /
                                                     np.maximum(np.abs(t_b[both]), 1e-300)))
            if both.any() else None}


def engines_for(cfg, scene_name: str, n_tris: int):
    out = []
    backends = cfg.backends if scene_name not in ("bunny261k", "mix") else cfg.big_scene_backends
    for b in backends:
        out.append(peers.VlfglEngine(b))
    out.append(peers.Open3DEngine())
    out.append(peers.EmbreexEngine())
    out.append(peers.TrimeshTriangleEngine(max_rays=cfg.trimesh_rays))
    out.append(peers.NumpyBruteForce(max_rays=cfg.bruteforce_rays,
                                     max_triangles=cfg.bruteforce_max_triangles))
    return out


def _call(engine, wl, sub):
    if wl.kind == "closest":
        return engine.cast(sub.o, sub.d)
    return engine.occluded(sub.o, sub.d, t_max=sub.t_max)


def bench_scene(name: str, cfg, results: dict) -> dict:
    """Build every engine, then time the workloads round-robin (repeat r of every engine, then
    repeat r + 1, ..., each round starting one engine later) so that load from other processes
    falls on all engines alike, with QUIET_S idle before every call so that none runs in the
    wake of the one before (threads some peers leave spinning)."""
    log(f"scene {name}: building geometry and workloads")
    bs = make_scene(name, cfg)
    wls, ref_name, tris = prepare(bs, cfg)
    meshes = bs.triangles
    info = {"scene": name, "triangles": bs.n_triangles, "size": bs.size,
            "dynamic_triangles": int(sum(len(bs.scene.mesh(i).faces) for i in bs.dynamic_ids)),
            "image": [bs.camera.width, bs.camera.height], "workload_reference": ref_name,
            "workload_rays": {k: len(w) for k, w in wls.items()},
            "primary_hit_fraction": None, "timing": "round-robin over engines", "engines": {}}
    log(f"  {bs.n_triangles} triangles; rays: " + ", ".join(f"{k} {len(w)}" for k, w in wls.items()))
    answers = {}
    live = []
    try:
        # -- builds ------------------------------------------------------------------------------
        for eng in engines_for(cfg, name, bs.n_triangles):
            if not eng.available:
                info["engines"][eng.name] = {"skipped": getattr(eng, "why", "unavailable")}
                log(f"  {eng.name}: skipped ({getattr(eng, 'why', '')})")
                continue
            if eng.max_triangles is not None and bs.n_triangles > eng.max_triangles:
                info["engines"][eng.name] = {"skipped": f"more than {eng.max_triangles} triangles"}
                continue
            row = info["engines"].setdefault(eng.name, {})
            try:
                if isinstance(eng, peers.VlfglEngine):
                    log(f"  {eng.name}: building the field (level {eng.level}, n={eng.resolution})")
                    row["build_s"] = eng.build(meshes, bench_scene=bs)
                    row["stats"] = eng.build_stats
                    eng.warm_up(wls["primary"].o, wls["primary"].d)
                else:
                    _, b = timed(lambda: eng.build(meshes), 3 if eng.name == "open3d" else 1)
                    row["build_s"] = b["median"]
                    row["build_seconds"] = b
                log(f"  {eng.name}: built in {row['build_s']:.3f} s")
                row["workloads"] = {}
                live.append(eng)
            except Exception as e:  # noqa: BLE001 -- one engine failing must not end the run
                row["error"] = f"{type(e).__name__}: {e}"
                log(f"  {eng.name}: FAILED {row['error']}")
                eng.close()
        # -- workloads, round-robin ----------------------------------------------------------------
        for wname, wl in wls.items():
            subs = {e.name: wl.subset(e.max_rays) for e in live}
            times = {e.name: [] for e in live}
            for e in list(live):
                try:
                    k = min(len(wl), 256)
                    _call(e, wl, wl.subset(k))                    # warm-up
                except Exception as ex:  # noqa: BLE001
                    info["engines"][e.name]["error"] = f"{wname}: {type(ex).__name__}: {ex}"
                    log(f"  {e.name}: FAILED {info['engines'][e.name]['error']}")
                    times.pop(e.name)
            for r in range(cfg.repeats):
                # each round starts one engine later: the first engine of a round runs right
                # after the previous round's slow peers (pure-Python intersectors) and had paid
                # for it in every run (vlfgl-gl, always first, spread 18-38% where the identical
                # CPU-built field spread 4-15%)
                shift = r % len(live)
                for e in live[shift:] + live[:shift]:
                    if e.name not in times or (e.max_rays is not None and r >= 3):
                        continue
                    time.sleep(QUIET_S)      # let the previous engine's threads go idle
                    t0 = time.perf_counter()
                    res = _call(e, wl, subs[e.name])
                    times[e.name].append(time.perf_counter() - t0)
                    if r == 0:
                        answers[(e.name, wname)] = (res, subs[e.name])
            for e in live:
                if not times.get(e.name):
                    continue
                out = rate(len(subs[e.name]), seconds_summary(times[e.name]))
                out["subset"] = len(subs[e.name]) < len(wl)
                info["engines"][e.name]["workloads"][wname] = out
                log(f"  {e.name:22s} {wname:8s} {out['rays_per_s'] / 1e6:9.4f} Mrays/s "
                    f"({out['rays']} rays{' subset' if out['subset'] else ''}, "
                    f"{len(times[e.name])} repeats, spread {out['spread_rel']:.0%})")
        # -- update time of the dynamic mesh --------------------------------------------------------
        for e in live:
            if isinstance(e, peers.VlfglEngine) and bs.dynamic_ids:
                try:
                    info["engines"][e.name]["update"] = _update_times(e.field, bs, cfg.repeats)
                    log(f"  {e.name}: update (dynamic sphere, {info['dynamic_triangles']} tris) "
                        f"{info['engines'][e.name]['update']['seconds']['median']:.3f} s")
                except Exception as ex:  # noqa: BLE001
                    info["engines"][e.name]["update"] = {"error": f"{type(ex).__name__}: {ex}"}
    finally:
        for e in live:
            e.close()
        gc.collect()

    # agreement of vlfgl with Open3D (all primary rays) and with float64 brute force (subset)
    o3d_prim = answers.get(("open3d", "primary"))
    bf_prim = answers.get(("numpy-bruteforce", "primary"))
    if o3d_prim is not None:
        info["primary_hit_fraction"] = float(np.isfinite(o3d_prim[0]["t"]).mean())
    for ename, row in info["engines"].items():
        if not ename.startswith("vlfgl") or "workloads" not in row:
            continue
        mine = answers.get((ename, "primary"))
        if mine is None:
            continue
        if o3d_prim is not None:
            row["agree_open3d_primary"] = agreement(mine[0]["t"], o3d_prim[0]["t"])
            for w in ("shadow", "ao"):
                a, b = answers.get((ename, w)), answers.get(("open3d", w))
                if a is not None and b is not None:
                    row[f"agree_open3d_{w}"] = float(np.mean(np.asarray(a[0]) == np.asarray(b[0])))
        if bf_prim is not None:
            bf_res, bf_sub = bf_prim
            idx = np.linspace(0, len(wls["primary"]) - 1, len(bf_sub)).astype(np.int64)
            row["agree_bruteforce_primary"] = agreement(mine[0]["t"][idx], bf_res["t"], rel=1e-9)
    for ename in ("trimesh+embreex", "trimesh-ray_triangle"):
        mine = answers.get((ename, "primary"))
        row = info["engines"].get(ename, {})
        if mine is not None and o3d_prim is not None:
            res, sub = mine
            idx = np.linspace(0, len(wls["primary"]) - 1, len(sub)).astype(np.int64)
            row["agree_open3d_primary_hit_miss"] = float(np.mean(
                (np.asarray(res["tri"]) >= 0) == np.isfinite(o3d_prim[0]["t"][idx])))

    # ratios vs Open3D
    o3d_row = info["engines"].get("open3d", {})
    for ename, row in info["engines"].items():
        for w, r in row.get("workloads", {}).items():
            base = o3d_row.get("workloads", {}).get(w, {}).get("rays_per_s")
            if base:
                r["ratio_vs_open3d"] = r["rays_per_s"] / base
    return info


def _update_times(field, bs, repeats):
    """set_pose + update() of the scene's dynamic mesh(es): small moves, then back."""
    ids = bs.dynamic_ids
    start = {i: bs.scene.mesh(i).pose.copy() for i in ids}
    times = []
    for k in range(max(3, repeats) + 1):
        for i in ids:
            p = start[i].copy()
            p[:3, 3] += np.array([np.cos(k), 0.0, np.sin(k)]) * 0.05 * bs.size * 0.1
            bs.scene.set_pose(i, p)
        t0 = time.perf_counter()
        field.update()
        dt = time.perf_counter() - t0
        if k:                       # the first update is a warm-up
            times.append(dt)
    st = field.stats()
    for i in ids:
        bs.scene.set_pose(i, start[i])
    field.update()
    out = {"seconds": seconds_summary(times), "dynamic_entries": st.get("dynamic_entries"),
           "dynamic_tile_seconds_last": st.get("dynamic_tile_seconds"),
           "gl_last_pass": st.get("gl_last_pass")}
    return out


def size_curve(cfg, results) -> dict:
    """Primary rays/s of vlfgl (default backend) and Open3D against the bunny subdivided
    0, 1, 2 times (same camera, same image)."""
    out = {"subdivisions": [], "triangles": [], "engines": {}}
    per_size = []
    for s in cfg.size_subdivisions:
        name = {0: "bunny", 2: "bunny261k"}.get(s, f"bunny_sub{s}")
        log(f"size curve: bunny subdivided {s}x")
        prev = results.get("scenes", {}).get(name) or results.get("extra_scenes", {}).get(name)
        if prev is None:
            prev = bench_scene(name, _only_default_backend(cfg), results)
            results.setdefault("extra_scenes", {})[name] = prev
        out["subdivisions"].append(s)
        out["triangles"].append(prev["triangles"])
        per_size.append(prev)
    names = sorted({e for p in per_size for e in p["engines"]})
    for ename in names:
        rows = [p["engines"].get(ename, {}) for p in per_size]
        out["engines"][ename] = {
            "rays_per_s": [r.get("workloads", {}).get("primary", {}).get("rays_per_s") for r in rows],
            "ratio_vs_open3d": [r.get("workloads", {}).get("primary", {}).get("ratio_vs_open3d")
                                for r in rows],
            "build_s": [r.get("build_s") for r in rows],
            "bytes": [r.get("stats", {}).get("bytes") for r in rows]}
    return out


def _only_default_backend(cfg):
    import copy

    c = copy.copy(cfg)
    c.backends = list(cfg.big_scene_backends)
    c.big_scene_backends = list(cfg.big_scene_backends)
    return c
