"""The seed's Figure 2 and friends: the cost of dynamic objects, movers held as instances
(``movers="instanced"``, the default) and re-tiled every frame (``movers="retile"``, the seed's).

A frame = ``set_pose`` of every mover + ``field.update()`` + the primary rays of the camera;
Open3D's frame = posing the movers' vertices + a new RaycastingScene of every triangle + the same
rays. Every timing is a median over frames (``Config.fig2_frames``).

* ``fig2``: frame cost as the number of movers grows (1 .. 256 icospheres of 1,280 triangles over
  the 23k room, and a curve of movers of 20,480 triangles), both modes, both backends (gl, cpu);
  update, its parts (``stats()``), trace and frame; Open3D rebuilding its scene every frame.
* ``frame_vs_open3d``: frame time with 16 movers over the 23k room and larger static rooms
  (~100k, ~267k), both modes and backends, against Open3D rebuilding every frame.
* ``mover_size``: update with 16 instanced movers of 320 .. 20,480 triangles (should not grow).
* ``movers_vs_static``: the primary frame with 64 instanced movers against the static room alone
  (the same camera), the two fields measured turn about.
* ``follow``: update time follows the dynamic triangles only: the same movers over the 16k bunny
  and the 261k subdivided bunny (and, for free, over the 23k room and the larger rooms above).
"""
from __future__ import annotations

import csv
import gc
import os
import time

import numpy as np

from . import scenes, workloads
from .common import QUIET_S, dig as _g, log, seconds_summary

MOVER_SUBDIV = 3          # icosphere(3): 1,280 triangles
BIG_SUBDIV = 5            # icosphere(5): 20,480 triangles
MODES = ("instanced", "retile")
MOVER_RADIUS = 0.22
# the update's parts as field.stats() reports them (seconds of the last update)
UPDATE_PARTS = ("update_seconds", "update_pose_seconds", "update_prototype_seconds",
                "update_retile_seconds", "update_instance_place_seconds", "update_instance_tile_seconds",
                "dynamic_tile_seconds")
# counts and sizes of the last update, as field.stats() reports them
STAT_KEYS = ("movers", "instances", "prototypes", "prototype_triangles", "prototype_build_seconds",
             "proxy_triangles", "instance_entries", "instance_resolution", "dynamic_triangles",
             "dynamic_entries", "dynamic_resolution", "static_triangles", "directions", "resolution",
             "retiled_meshes", "bytes", "prototype_bytes")


def loadavg():
    """The 1-minute load average (this machine is shared: a busy one slows the parallel kernels)."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def mover_triangles(subdiv: int) -> int:
    return 20 * 4 ** int(subdiv)


def _mover_mesh(radius, subdiv=MOVER_SUBDIV):
    return scenes.icosphere(subdiv, radius)


def _lattice(nx, ny, nz, seed=7):
    """The room's mover lattice (x, y, z counts), in a fixed random order."""
    xs = np.linspace(-2.2, 2.2, nx) if nx == 4 else np.linspace(-2.45, 2.45, nx)
    ys = np.linspace(0.5, 2.4, ny)
    zs = np.linspace(-2.2, 1.4, nz) if nz == 4 else np.linspace(-2.45, 1.75, nz)
    lattice = np.array([[x, y, z] for x in xs for y in ys for z in zs])
    return lattice[np.random.default_rng(seed).permutation(len(lattice))]


def room_slots(n: int) -> list[np.ndarray]:
    """n centres spread over the room: up to 64, a fixed permutation of a 4 x 4 x 4 lattice
    (as the earlier runs placed them); up to 256, of an 8 x 4 x 8 lattice (0.7 x 0.63 x 0.6
    apart, which with ``room_amp`` keeps movers of radius 0.22 from ever meeting); beyond, the
    256 again, shifted a little per round (those overlap)."""
    lattice = _lattice(4, 4, 4) if n <= 64 else _lattice(8, 4, 8)
    m = len(lattice)
    return [lattice[i % m] + np.array([0.13, 0.0, 0.11]) * (i // m) for i in range(n)]


def room_amp(n: int) -> float:
    """How far the room's movers swing about their centres: 0.25 on the sparse lattice, 0.07 on
    the dense one (2 x 0.22 + 2 x 0.07 <= 0.6, its closest spacing). The update's cost does not
    depend on it: every mover is posed anew every frame either way."""
    return 0.25 if n <= 64 else 0.07


def mover_pose(centre, phase, frame, amp):
    a = phase + 0.4 * frame
    p = scenes._rot_y(np.degrees(a))
    p[:3, 3] = centre + amp * np.array([np.cos(a), 0.3 * np.sin(2 * a), np.sin(a)])
    return p


class Movers:
    """n icospheres added to a BenchScene as dynamic meshes (one geometry: the same arrays, so
    a field holds them as instances of one prototype); ``frame(k)`` poses them."""

    def __init__(self, bs, n, centres, radius, amp, subdiv=MOVER_SUBDIV):
        self.bs, self.amp = bs, amp
        v, f = _mover_mesh(radius, subdiv)
        self.local = (v, f)
        self.subdiv = subdiv
        self.centres = centres[:n]
        self.phases = np.linspace(0, 2 * np.pi, n, endpoint=False)
        self.ids = [bs.scene.add((v, f), dynamic=True, pose=mover_pose(c, ph, 0, amp), name=f"mover{i}")
                    for i, (c, ph) in enumerate(zip(self.centres, self.phases))]
        bs.dynamic_ids = list(bs.dynamic_ids) + self.ids
        self.n = n
        self.mesh_triangles = len(f)
        self.triangles = len(f) * n

    def frame(self, k):
        for mid, c, ph in zip(self.ids, self.centres, self.phases):
            self.bs.scene.set_pose(mid, mover_pose(c, ph, k, self.amp))

    def world(self, k):
        """World (V, F) of all movers at frame k (for the peers, computed per frame)."""
        v, f = self.local
        out = []
        for c, ph in zip(self.centres, self.phases):
            p = mover_pose(c, ph, k, self.amp)
            out.append((v @ p[:3, :3].T + p[:3, 3], f))
        return scenes.merged(out)


def room_with_movers(n, cfg, bunny_subdivisions=0, detail=0, subdiv=MOVER_SUBDIV):
    bs = scenes.room(bunny_subdivisions=bunny_subdivisions, detail=detail, dynamic_sphere=False,
                     width=cfg.width, height=cfg.height)
    mv = Movers(bs, n, room_slots(n), radius=MOVER_RADIUS, amp=room_amp(n), subdiv=subdiv)
    return bs, mv


def bunny_with_movers(n, cfg, subdivisions):
    bs = scenes.bunny(cfg.width, cfg.height, subdivisions=subdivisions)
    v, _ = scenes.merged(bs.triangles)
    lo, hi = v.min(0), v.max(0)
    c, h = 0.5 * (lo + hi), float(hi[1] - lo[1])
    ang = np.linspace(0, 2 * np.pi, max(n, 1), endpoint=False)
    centres = [c + h * np.array([0.75 * np.cos(a), 0.15 * np.sin(3 * a), 0.75 * np.sin(a)]) for a in ang]
    mv = Movers(bs, n, centres, radius=0.06 * h, amp=0.08 * h)
    return bs, mv


# -- one configuration: a field, F frames --------------------------------------------------------------


def _stat_subset(st) -> dict:
    out = {k: st.get(k) for k in STAT_KEYS if k in st}
    glp = st.get("gl_last_pass") or {}
    if glp:
        out["gl_last_pass_what"] = glp.get("what")
    return out


def _summaries(rows: dict) -> dict:
    return {k: seconds_summary(v) for k, v in rows.items() if v and all(x is not None for x in v)}


def run_frames(bs, mv, backend, frames, prim, trace=True, movers="instanced"):
    """Build a field (backend, movers mode), warm it up, then time ``frames`` frames: set_pose of
    every mover, update(), and (with ``trace``) the primary rays. Medians and every frame's
    value; the update's parts from stats() after each update."""
    import vlfgl

    t0 = time.perf_counter()
    field = vlfgl.VisibilityField(bs.scene, backend=backend, movers=movers)
    build = time.perf_counter() - t0
    # warm-up: a whole frame, unmeasured (numba compiled, GL programs linked, buffers sized)
    mv.frame(1)
    field.update()
    field.cast_rays(prim.o if trace else prim.o[:2048], prim.d if trace else prim.d[:2048])
    time.sleep(QUIET_S)
    poses, ups, trs = [], [], []
    parts = {k: [] for k in UPDATE_PARTS}
    raster_s = []
    for k in range(2, 2 + frames):
        t0 = time.perf_counter()
        mv.frame(k)
        t1 = time.perf_counter()
        field.update()
        t2 = time.perf_counter()
        if trace:
            field.cast_rays(prim.o, prim.d)
        t3 = time.perf_counter()
        poses.append(t1 - t0)
        ups.append(t2 - t1)
        trs.append(t3 - t2)
        st = field.stats()
        for key in UPDATE_PARTS:
            parts[key].append(float(st.get(key) or 0.0))
        raster_s.append((st.get("gl_last_pass") or {}).get("raster_seconds"))
    st = field.stats()
    L = st["directions"]
    out = {"backend": backend, "mode": movers, "build_s": build, "frames": frames,
           "set_pose": seconds_summary(poses), "update": seconds_summary(ups),
           "update_parts": _summaries(parts),
           "dynamic_tile": seconds_summary(parts["dynamic_tile_seconds"]),
           "stats": _stat_subset(st),
           # flat copies the older readers use
           "dynamic_triangles": st["dynamic_triangles"], "dynamic_entries": st["dynamic_entries"],
           "instance_entries": st.get("instance_entries"), "instances": st.get("instances"),
           "static_triangles": st["static_triangles"], "directions": L}
    if st["dynamic_triangles"]:
        out["update_tri_dirs_per_second"] = st["dynamic_triangles"] * L / float(np.median(ups))
    if trace:
        out["trace"] = seconds_summary(trs)
        out["frame"] = seconds_summary(np.array(poses) + np.array(ups) + np.array(trs))
        out["frame_s"] = out["frame"]["median"]
    if raster_s and all(r is not None for r in raster_s):
        out["gl_raster"] = seconds_summary(raster_s)
    field.close()
    del field
    gc.collect()
    return out


def _try_run(label, fn):
    try:
        r = fn()
    except Exception as e:  # noqa: BLE001
        r = {"error": f"{type(e).__name__}: {e}"}
        log(f"  {label} FAILED {r['error']}")
        return r
    parts = r.get("update_parts", {})
    inst = _g(parts, "update_instance_tile_seconds", "median")
    ret = _g(parts, "update_retile_seconds", "median")
    log(f"  {label}: update {1e3 * r['update']['median']:.2f} ms (instance tiling "
        f"{1e3 * (inst or 0):.2f}, retile {1e3 * (ret or 0):.2f}), set_pose "
        f"{1e3 * r['set_pose']['median']:.2f} ms"
        + (f", trace {1e3 * r['trace']['median']:.1f} ms, frame {1e3 * r['frame_s']:.1f} ms" if "trace" in r else "")
        + f"; build {r['build_s']:.2f} s")
    return r


def open3d_frames(bs, mv, frames, prim):
    """Open3D: rebuild the RaycastingScene (static + movers at this frame) and trace, per frame."""
    try:
        import open3d as o3d
    except Exception as e:  # noqa: BLE001
        return {"skipped": f"open3d does not import: {e}"}
    static = [(v, f) for (v, f), m in zip(bs.triangles, bs.scene.meshes) if not m.dynamic]
    sv, sf = scenes.merged(static)
    sv32, sf32 = o3d.core.Tensor(sv.astype(np.float32)), o3d.core.Tensor(sf.astype(np.uint32))
    rays = o3d.core.Tensor(np.hstack([prim.o, prim.d]).astype(np.float32))
    builds, trs = [], []
    for k in range(1, 2 + frames):
        t0 = time.perf_counter()
        dv, df = mv.world(k)
        sc = o3d.t.geometry.RaycastingScene()
        sc.add_triangles(sv32, sf32)
        sc.add_triangles(o3d.core.Tensor(dv.astype(np.float32)), o3d.core.Tensor(df.astype(np.uint32)))
        sc.cast_rays(o3d.core.Tensor(np.array([[0, 0, 0, 0, 0, 1]], np.float32)))  # commit
        t1 = time.perf_counter()
        sc.cast_rays(rays)["t_hit"].numpy()
        t2 = time.perf_counter()
        if k >= 2:
            builds.append(t1 - t0)
            trs.append(t2 - t1)
        del sc
    time.sleep(QUIET_S)       # Open3D's worker threads spin a while after it returns
    return {"rebuild": seconds_summary(builds), "trace": seconds_summary(trs),
            "frame": seconds_summary(np.array(builds) + np.array(trs)),
            "frame_s": float(np.median(np.array(builds) + np.array(trs)))}


def _log_open3d(o3):
    if "frame_s" in o3:
        log(f"  open3d frame {1e3 * o3['frame_s']:.1f} ms (rebuild {1e3 * o3['rebuild']['median']:.1f} + "
            f"trace {1e3 * o3['trace']['median']:.1f})")
    else:
        log(f"  open3d {o3}")


# -- the experiments --------------------------------------------------------------------------------


def _fig2_curve(cfg, subdiv, counts, retile_max) -> dict:
    rows = []
    tri = mover_triangles(subdiv)
    for n in counts:
        row = {"objects": n, "dynamic_triangles": n * tri, "loadavg_start": loadavg()}
        for mode in cfg.fig2_modes:
            if mode == "retile" and retile_max is not None and n > retile_max:
                continue
            for backend in cfg.fig2_backends:
                bs, mv = room_with_movers(n, cfg, subdiv=subdiv)
                prim = workloads.primary(bs.camera)
                log(f"fig2: {n} movers x {tri} triangles ({mv.triangles} dynamic), {backend}, {mode}")
                row[f"{backend}-{mode}"] = _try_run(f"{backend}-{mode}", lambda: run_frames(
                    bs, mv, backend, cfg.fig2_frames, prim, movers=mode))
        bs, mv = room_with_movers(n, cfg, subdiv=subdiv)
        row["open3d"] = open3d_frames(bs, mv, cfg.fig2_frames, workloads.primary(bs.camera))
        _log_open3d(row["open3d"])
        o3 = _g(row, "open3d", "frame_s")
        for k, r in row.items():
            if isinstance(r, dict) and r.get("frame_s") and o3:
                r["frame_ratio_open3d_over_vlfgl"] = o3 / r["frame_s"]
        rows.append(row)
    return {"mover_subdivisions": subdiv, "mover_triangles": tri, "rows": rows}


def fig2(cfg, out_dir) -> dict:
    curves = [_fig2_curve(cfg, MOVER_SUBDIV, cfg.fig2_counts, None)]
    if cfg.fig2_big_counts:
        curves.append(_fig2_curve(cfg, cfg.fig2_big_subdiv, cfg.fig2_big_counts, cfg.fig2_big_retile_max))
    _write_fig2_csv(curves, out_dir / "fig2_dynamic.csv", cfg)
    return {"image": [cfg.width, cfg.height], "mover_triangles": mover_triangles(MOVER_SUBDIV),
            "static_scene": "room", "modes": list(cfg.fig2_modes), "backends": list(cfg.fig2_backends),
            "frames": cfg.fig2_frames, "curves": curves, "rows": curves[0]["rows"]}


def _write_fig2_csv(curves, path, cfg):
    cols = ["mover_triangles", "objects", "dynamic_triangles", "backend", "mode", "set_pose_s", "update_s",
            "update_pose_s", "update_prototype_s", "update_retile_s", "update_instance_tile_s", "trace_s",
            "frame_s", "gl_raster_s", "instance_entries", "dynamic_entries", "open3d_rebuild_s",
            "open3d_trace_s", "open3d_frame_s", "open3d_over_vlfgl", "image_w", "image_h"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for c in curves:
            for r in c["rows"]:
                for key, e in r.items():
                    if not isinstance(e, dict) or "mode" not in e:
                        continue
                    p = e.get("update_parts", {})
                    w.writerow([c["mover_triangles"], r["objects"], r.get("dynamic_triangles"), e["backend"],
                                e["mode"], _g(e, "set_pose", "median"), _g(e, "update", "median"),
                                _g(p, "update_pose_seconds", "median"), _g(p, "update_prototype_seconds", "median"),
                                _g(p, "update_retile_seconds", "median"),
                                _g(p, "update_instance_tile_seconds", "median"), _g(e, "trace", "median"),
                                e.get("frame_s"), _g(e, "gl_raster", "median"), e.get("instance_entries"),
                                e.get("dynamic_entries"), _g(r, "open3d", "rebuild", "median"),
                                _g(r, "open3d", "trace", "median"), _g(r, "open3d", "frame_s"),
                                e.get("frame_ratio_open3d_over_vlfgl"), cfg.width, cfg.height])


STATICS = {"room": dict(bunny_subdivisions=0, detail=0),
           "room100k": dict(bunny_subdivisions=1, detail=2),
           "room267k": dict(bunny_subdivisions=2, detail=0)}


def frame_vs_open3d(cfg) -> dict:
    rows = []
    for sname in cfg.frame_statics:
        for nm in cfg.frame_movers:
            bs, mv = room_with_movers(nm, cfg, **STATICS[sname])
            prim = workloads.primary(bs.camera)
            row = {"static": sname, "static_triangles": bs.n_triangles - mv.triangles,
                   "dynamic_triangles": mv.triangles, "movers": nm,
                   "mover_triangles": mv.mesh_triangles, "loadavg_start": loadavg()}
            for mode in cfg.fig2_modes:
                for backend in cfg.fig2_backends:
                    bs, mv = room_with_movers(nm, cfg, **STATICS[sname])
                    log(f"frame: {sname} ({row['static_triangles']} static) + {nm} movers "
                        f"({mv.triangles} dynamic), vlfgl {backend} {mode}")
                    row[f"vlfgl-{backend}-{mode}"] = _try_run(f"{backend}-{mode}", lambda: run_frames(
                        bs, mv, backend, cfg.fig2_frames, prim, movers=mode))
            row["open3d"] = open3d_frames(bs, mv, cfg.fig2_frames, prim)
            _log_open3d(row["open3d"])
            o3 = _g(row, "open3d", "frame_s")
            for k, e in row.items():
                if k.startswith("vlfgl-") and e.get("frame_s") and o3:
                    e["frame_ratio_open3d_over_vlfgl"] = o3 / e["frame_s"]
                    log(f"  {k}: Open3D frame / vlfgl frame = {e['frame_ratio_open3d_over_vlfgl']:.2f}")
            rows.append(row)
    return {"image": [cfg.width, cfg.height], "modes": list(cfg.fig2_modes),
            "backends": list(cfg.fig2_backends), "frames": cfg.fig2_frames, "rows": rows}


# -- turn-about measurements (the ratios of the targets) --------------------------------------------------


def _turnabout(cases, rounds, trace, single_thread_too=False):
    """Time cases turn about: every round, each case runs one frame unmeasured (its own data back
    in the caches) and one measured. ``cases``: dicts with label, bs, mv (None: a static scene,
    its frame is the trace alone), backend, mode, prim. With ``single_thread_too`` the rounds are
    run again with numba on one thread (``*_1thread``: what the work costs without the parallel
    kernels' fork/join, which a busy machine makes dear). Returns {label: result}."""
    import numba

    import vlfgl

    out, fields = {}, {}

    def run_rounds(tag):
        k = 2
        for c in cases:
            out[c["label"]][tag] = ({"set_pose": [], "update": [], "trace": [], "frame": []},
                                    {key: [] for key in UPDATE_PARTS})
        time.sleep(QUIET_S)
        for _ in range(rounds):
            for c in cases:
                f = fields[c["label"]]
                times, parts = out[c["label"]][tag]
                for measured in (False, True):
                    t0 = time.perf_counter()
                    if c["mv"] is not None:
                        c["mv"].frame(k)
                    t1 = time.perf_counter()
                    if c["mv"] is not None:
                        f.update()
                    t2 = time.perf_counter()
                    if trace:
                        f.cast_rays(c["prim"].o, c["prim"].d)
                    t3 = time.perf_counter()
                    k += 1
                    if measured:
                        for key, v in (("set_pose", t1 - t0), ("update", t2 - t1), ("trace", t3 - t2),
                                       ("frame", t3 - t0)):
                            times[key].append(v)
                        st = f.stats()
                        for key in UPDATE_PARTS:
                            parts[key].append(float(st.get(key) or 0.0))

    def summarise(c, tag, suffix):
        r = out[c["label"]]
        times, parts = r.pop(tag)
        for key in (("set_pose", "update", "trace", "frame") if trace else ("set_pose", "update")):
            r[key + suffix] = seconds_summary(times[key])
        if trace:
            r["frame_s" + suffix] = r["frame" + suffix]["median"]
        if c["mv"] is not None:
            r["update_parts" + suffix] = _summaries(parts)

    try:
        for c in cases:
            t0 = time.perf_counter()
            f = vlfgl.VisibilityField(c["bs"].scene, backend=c["backend"], movers=c["mode"])
            fields[c["label"]] = f
            build = time.perf_counter() - t0
            if c["mv"] is not None:
                c["mv"].frame(1)
                f.update()
            n_warm = len(c["prim"].o) if trace else 2048
            f.cast_rays(c["prim"].o[:n_warm], c["prim"].d[:n_warm])
            out[c["label"]] = {"backend": c["backend"], "mode": c["mode"], "build_s": build,
                               "movers": c["mv"].n if c["mv"] is not None else 0,
                               "mover_triangles": c["mv"].mesh_triangles if c["mv"] is not None else 0}
        run_rounds("_t")
        if single_thread_too:
            threads = numba.get_num_threads()
            try:
                numba.set_num_threads(1)
                run_rounds("_t1")
            finally:
                numba.set_num_threads(threads)
        for c in cases:
            summarise(c, "_t", "")
            if single_thread_too:
                summarise(c, "_t1", "_1thread")
            out[c["label"]]["stats"] = _stat_subset(fields[c["label"]].stats())
    finally:
        for f in fields.values():
            f.close()
        fields.clear()
        gc.collect()
    return out


def mover_size(cfg) -> dict:
    """update() with ``target_movers`` instanced movers of each size, both backends, turn about."""
    rows = []
    n = cfg.target_movers
    for backend in cfg.fig2_backends:
        cases = []
        for sub in cfg.target_size_subdivs:
            bs, mv = room_with_movers(n, cfg, subdiv=sub)
            cases.append({"label": f"sub{sub}", "bs": bs, "mv": mv, "backend": backend, "mode": "instanced",
                          "prim": workloads.primary(bs.camera)})
        log(f"mover size: {n} instanced movers of " + ", ".join(
            str(mover_triangles(s)) for s in cfg.target_size_subdivs) + f" triangles, {backend}")
        try:
            res = _turnabout(cases, cfg.update_frames, trace=False, single_thread_too=True)
        except Exception as e:  # noqa: BLE001
            rows.append({"backend": backend, "error": f"{type(e).__name__}: {e}"})
            log(f"  FAILED {rows[-1]['error']}")
            continue
        row = {"backend": backend, "movers": n, "sizes": [], "loadavg_end": loadavg()}
        for sub in cfg.target_size_subdivs:
            r = res[f"sub{sub}"]
            r["subdivisions"] = sub
            row["sizes"].append(r)
            inst = _g(r, "update_parts", "update_instance_tile_seconds", "median")
            log(f"  {mover_triangles(sub)} triangles: update {1e3 * r['update']['median']:.2f} ms "
                f"(instance tiling {1e3 * (inst or 0):.2f} ms; numba on one thread "
                f"{1e3 * r['update_1thread']['median']:.2f} ms), set_pose {1e3 * r['set_pose']['median']:.2f} ms; "
                f"prototype built in {r['stats'].get('prototype_build_seconds') or 0:.2f} s")
        small, big = row["sizes"][0], row["sizes"][-1]
        row["small_triangles"], row["big_triangles"] = small["mover_triangles"], big["mover_triangles"]
        # update() places the boxes; the instance grid is tiled at the first query that walks it
        # (here the stats() after each update): the target counts both
        for sz in (small, big):
            sz["update_with_tiling_s"] = sz["update"]["median"] + (
                _g(sz, "update_parts", "update_instance_tile_seconds", "median") or 0.0)
        row["update_small_s"], row["update_big_s"] = small["update_with_tiling_s"], big["update_with_tiling_s"]
        row["update_ratio_big_over_small"] = row["update_big_s"] / row["update_small_s"]
        row["update_small_1thread_s"] = small["update_1thread"]["median"]
        row["update_big_1thread_s"] = big["update_1thread"]["median"]
        log(f"  update + instance tiling {row['big_triangles']} / {row['small_triangles']} triangles: "
            f"{row['update_ratio_big_over_small']:.2f}")
        rows.append(row)
    return {"rows": rows, "frames": cfg.update_frames}


def movers_vs_static(cfg) -> dict:
    """The primary frame with ``target_static_movers`` instanced movers against the static room
    alone (same camera, no update), both backends, turn about."""
    rows = []
    n = cfg.target_static_movers
    for backend in cfg.fig2_backends:
        bs0 = scenes.room(dynamic_sphere=False, width=cfg.width, height=cfg.height)
        bs, mv = room_with_movers(n, cfg)
        cases = [{"label": "static", "bs": bs0, "mv": None, "backend": backend, "mode": "instanced",
                  "prim": workloads.primary(bs0.camera)},
                 {"label": "movers", "bs": bs, "mv": mv, "backend": backend, "mode": "instanced",
                  "prim": workloads.primary(bs.camera)}]
        log(f"movers vs static: room alone against room + {n} instanced movers, {backend}")
        try:
            res = _turnabout(cases, cfg.fig2_frames, trace=True)
        except Exception as e:  # noqa: BLE001
            rows.append({"backend": backend, "error": f"{type(e).__name__}: {e}"})
            log(f"  FAILED {rows[-1]['error']}")
            continue
        s, m = res["static"], res["movers"]
        row = {"backend": backend, "movers": n, "static": s, "with_movers": m,
               "frame_static_s": s["frame_s"], "frame_movers_s": m["frame_s"],
               "frame_ratio": m["frame_s"] / s["frame_s"],
               "trace_ratio": m["trace"]["median"] / s["trace"]["median"], "loadavg_end": loadavg()}
        log(f"  static frame {1e3 * s['frame_s']:.1f} ms; with {n} movers {1e3 * m['frame_s']:.1f} ms "
            f"(update {1e3 * m['update']['median']:.2f} + trace {1e3 * m['trace']['median']:.1f}): "
            f"ratio {row['frame_ratio']:.2f} (trace alone {row['trace_ratio']:.2f})")
        rows.append(row)
    return {"rows": rows, "frames": cfg.fig2_frames, "image": [cfg.width, cfg.height]}


def targets(cfg) -> dict:
    return {"mover_size": mover_size(cfg), "movers_vs_static": movers_vs_static(cfg)}


def follow(cfg, fig2_res=None, frame_res=None) -> dict:
    """Update time with the same movers over small and large static scenes."""
    out = {"movers": cfg.follow_movers, "bunny": [], "room": []}
    if not cfg.quick:
        for backend in cfg.follow_backends:
            for mode in cfg.fig2_modes:
                pair = {"backend": backend, "mode": mode}
                for sub in (0, 2):
                    bs, mv = bunny_with_movers(cfg.follow_movers, cfg, sub)
                    prim = workloads.primary(bs.camera)
                    log(f"follow: bunny sub{sub} ({bs.n_triangles - mv.triangles} static) + "
                        f"{mv.triangles} dynamic, {backend} {mode}")
                    pair["dynamic_triangles"] = mv.triangles
                    pair[f"sub{sub}"] = _try_run(f"{backend}-{mode}", lambda: run_frames(
                        bs, mv, backend, max(5, cfg.fig2_frames), prim, trace=False, movers=mode))
                a, b = _g(pair, "sub0", "update", "median"), _g(pair, "sub2", "update", "median")
                if a and b:
                    pair["static_triangles"] = [pair["sub0"]["static_triangles"], pair["sub2"]["static_triangles"]]
                    pair["update_ratio_261k_over_16k"] = b / a
                out["bunny"].append(pair)
    # free: the same room movers over the 23k room (fig2) and the larger rooms (frame test)
    if fig2_res and frame_res:
        small = {r["objects"]: r for r in fig2_res["rows"]}
        for fr in frame_res["rows"]:
            base = small.get(fr["movers"])
            if base is None or fr["static"] == "room":
                continue
            for mode in cfg.fig2_modes:
                for backend in cfg.fig2_backends:
                    a = _g(base, f"{backend}-{mode}", "update", "median")
                    b = _g(fr, f"vlfgl-{backend}-{mode}", "update", "median")
                    if a and b:
                        out["room"].append({"backend": backend, "mode": mode, "movers": fr["movers"],
                                            "dynamic_triangles": fr["dynamic_triangles"],
                                            "static_small": base[f"{backend}-{mode}"]["static_triangles"],
                                            "static_large": fr["static_triangles"], "large": fr["static"],
                                            "update_small_s": a, "update_large_s": b, "ratio": b / a})
    return out
