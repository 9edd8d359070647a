"""The seed's Figure 2 and friends: the cost of dynamic objects.

* ``fig2``: frame cost as the number of moving objects grows (icospheres, 1,280 triangles each,
  moving over the room): update by GPU tiling (backend gl), update by the CPU scan-line tiler
  (backend cpu), traversal of a primary frame; Open3D rebuilding its scene every frame alongside.
* ``frame_vs_open3d``: frame time (update + primary frame) for static scenes of ~100k and ~267k
  triangles with ~1k and ~5k dynamic triangles, against Open3D rebuilding every frame.
* ``follow``: update time follows the dynamic triangles only: the same movers over the 16k bunny
  and the 261k subdivided bunny (and, for free, over the 23k room and the larger rooms above).
"""
from __future__ import annotations

import csv
import gc
import time

import numpy as np

from . import scenes, workloads
from .common import dig as _g, log, seconds_summary

MOVER_SUBDIV = 3          # icosphere(3): 1,280 triangles


def _mover_mesh(radius):
    return scenes.icosphere(MOVER_SUBDIV, radius)


def room_slots(n: int) -> list[np.ndarray]:
    """n centres spread over the room (a fixed permutation of a 4 x 4 x 4 lattice)."""
    xs = np.linspace(-2.2, 2.2, 4)
    ys = np.linspace(0.5, 2.4, 4)
    zs = np.linspace(-2.2, 1.4, 4)
    lattice = np.array([[x, y, z] for x in xs for y in ys for z in zs])
    order = np.random.default_rng(7).permutation(len(lattice))
    reps = -(-n // len(lattice))
    pts = [lattice[order[i % len(lattice)]] + np.array([0.13, 0.0, 0.11]) * (i // len(lattice))
           for i in range(n)]
    del reps
    return pts


def mover_pose(centre, phase, frame, amp):
    a = phase + 0.4 * frame
    p = scenes._rot_y(np.degrees(a))
    p[:3, 3] = centre + amp * np.array([np.cos(a), 0.3 * np.sin(2 * a), np.sin(a)])
    return p


class Movers:
    """n icospheres added to a BenchScene as dynamic meshes; ``frame(k)`` poses them."""

    def __init__(self, bs, n, centres, radius, amp):
        self.bs, self.amp = bs, amp
        v, f = _mover_mesh(radius)
        self.local = (v, f)
        self.centres = centres[:n]
        self.phases = np.linspace(0, 2 * np.pi, n, endpoint=False)
        self.ids = [bs.scene.add((v, f), dynamic=True, pose=mover_pose(c, ph, 0, amp), name=f"mover{i}")
                    for i, (c, ph) in enumerate(zip(self.centres, self.phases))]
        bs.dynamic_ids = list(bs.dynamic_ids) + self.ids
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


def room_with_movers(n, cfg, bunny_subdivisions=0, detail=0):
    bs = scenes.room(bunny_subdivisions=bunny_subdivisions, detail=detail, dynamic_sphere=False,
                     width=cfg.width, height=cfg.height)
    mv = Movers(bs, n, room_slots(n), radius=0.22, amp=0.25)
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


def run_frames(bs, mv, backend, frames, prim, trace=True):
    import vlfgl

    t0 = time.perf_counter()
    field = vlfgl.VisibilityField(bs.scene, backend=backend)
    build = time.perf_counter() - t0
    # warm-up: one update and a small trace (numba compiled, GL programs linked)
    mv.frame(1)
    field.update()
    field.cast_rays(prim.o[:2048], prim.d[:2048])
    ups, trs, tile_s, raster_s = [], [], [], []
    for k in range(2, 2 + frames):
        mv.frame(k)
        t1 = time.perf_counter()
        field.update()
        t2 = time.perf_counter()
        if trace:
            field.cast_rays(prim.o, prim.d)
        t3 = time.perf_counter()
        ups.append(t2 - t1)
        trs.append(t3 - t2)
        st = field.stats()
        tile_s.append(st.get("dynamic_tile_seconds") or 0.0)
        raster_s.append((st.get("gl_last_pass") or {}).get("raster_seconds"))
    st = field.stats()
    L = st["directions"]
    out = {"backend": backend, "build_s": build, "update": seconds_summary(ups),
           "dynamic_tile": seconds_summary(tile_s),
           "dynamic_triangles": st["dynamic_triangles"], "dynamic_entries": st["dynamic_entries"],
           "static_triangles": st["static_triangles"], "directions": L,
           "update_tri_dirs_per_second": st["dynamic_triangles"] * L / float(np.median(ups))}
    if trace:
        out["trace"] = seconds_summary(trs)
        out["frame_s"] = float(np.median(np.array(ups) + np.array(trs)))
    if raster_s and raster_s[0] is not None:
        out["gl_raster"] = seconds_summary(raster_s)
    field.close()
    del field
    gc.collect()
    return out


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
    return {"rebuild": seconds_summary(builds), "trace": seconds_summary(trs),
            "frame_s": float(np.median(np.array(builds) + np.array(trs)))}


# -- the three experiments --------------------------------------------------------------------------


def fig2(cfg, out_dir) -> dict:
    rows = []
    for n in cfg.fig2_counts:
        row = {"objects": n}
        for backend in ("gl", "cpu"):
            bs, mv = room_with_movers(n, cfg)
            prim = workloads.primary(bs.camera)
            row["dynamic_triangles"] = mv.triangles
            log(f"fig2: {n} objects ({mv.triangles} dynamic triangles), backend {backend}")
            try:
                r = run_frames(bs, mv, backend, cfg.fig2_frames, prim)
                row[backend] = r
                log(f"  update {r['update']['median']:.3f} s, traversal {r['trace']['median']:.3f} s, "
                    f"{r['dynamic_entries']} dynamic entries")
            except Exception as e:  # noqa: BLE001
                row[backend] = {"error": f"{type(e).__name__}: {e}"}
                log(f"  FAILED {row[backend]['error']}")
        bs, mv = room_with_movers(n, cfg)
        row["open3d"] = open3d_frames(bs, mv, cfg.fig2_frames, workloads.primary(bs.camera))
        if "frame_s" in row["open3d"]:
            log(f"  open3d rebuild {row['open3d']['rebuild']['median']:.3f} s + trace "
                f"{row['open3d']['trace']['median']:.3f} s")
        rows.append(row)
    _write_fig2_csv(rows, out_dir / "fig2_dynamic.csv", cfg)
    return {"image": [cfg.width, cfg.height], "mover_triangles": 20 * 4 ** MOVER_SUBDIV,
            "static_scene": "room", "rows": rows}


def _write_fig2_csv(rows, path, cfg):
    cols = ["objects", "dynamic_triangles", "update_gl_s", "update_cpu_s", "traversal_s",
            "traversal_cpu_field_s", "frame_gl_s", "frame_cpu_s", "gl_raster_s",
            "dynamic_entries_gl", "dynamic_entries_cpu", "open3d_rebuild_s", "open3d_trace_s",
            "image_w", "image_h"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow([r["objects"], r.get("dynamic_triangles"),
                        _g(r, "gl", "update", "median"), _g(r, "cpu", "update", "median"),
                        _g(r, "gl", "trace", "median"), _g(r, "cpu", "trace", "median"),
                        _g(r, "gl", "frame_s"), _g(r, "cpu", "frame_s"),
                        _g(r, "gl", "gl_raster", "median"),
                        _g(r, "gl", "dynamic_entries"), _g(r, "cpu", "dynamic_entries"),
                        _g(r, "open3d", "rebuild", "median"), _g(r, "open3d", "trace", "median"),
                        cfg.width, cfg.height])


STATICS = {"room100k": dict(bunny_subdivisions=1, detail=2),
           "room267k": dict(bunny_subdivisions=2, detail=0)}


def frame_vs_open3d(cfg) -> dict:
    rows = []
    backends = ["gl", "cpu"] if not cfg.quick else list(cfg.follow_backends)
    for sname in cfg.frame_statics:
        for nm in cfg.frame_movers:
            bs, mv = room_with_movers(nm, cfg, **STATICS[sname])
            prim = workloads.primary(bs.camera)
            row = {"static": sname, "static_triangles": bs.n_triangles - mv.triangles,
                   "dynamic_triangles": mv.triangles, "movers": nm}
            for backend in backends:
                bs, mv = room_with_movers(nm, cfg, **STATICS[sname])
                log(f"frame: {sname} ({row['static_triangles']} static) + {mv.triangles} dynamic, "
                    f"vlfgl {backend}")
                try:
                    r = run_frames(bs, mv, backend, cfg.fig2_frames, prim)
                    row[f"vlfgl-{backend}"] = r
                    log(f"  build {r['build_s']:.1f} s; frame {r['frame_s']:.3f} s (update "
                        f"{r['update']['median']:.3f} + trace {r['trace']['median']:.3f})")
                except Exception as e:  # noqa: BLE001
                    row[f"vlfgl-{backend}"] = {"error": f"{type(e).__name__}: {e}"}
                    log(f"  FAILED {row[f'vlfgl-{backend}']['error']}")
            row["open3d"] = open3d_frames(bs, mv, cfg.fig2_frames, prim)
            if "frame_s" in row["open3d"]:
                log(f"  open3d frame {row['open3d']['frame_s']:.3f} s (rebuild "
                    f"{row['open3d']['rebuild']['median']:.3f} + trace {row['open3d']['trace']['median']:.3f})")
                for b in backends:
                    fs = _g(row, f"vlfgl-{b}", "frame_s")
                    if fs:
                        row[f"vlfgl-{b}"]["frame_ratio_open3d_over_vlfgl"] = row["open3d"]["frame_s"] / fs
            rows.append(row)
    return {"image": [cfg.width, cfg.height], "rows": rows}


def follow(cfg, fig2_res=None, frame_res=None) -> dict:
    """Update time with the same movers over small and large static scenes."""
    out = {"movers": cfg.follow_movers, "bunny": [], "room": []}
    if not cfg.quick:
        for backend in cfg.follow_backends:
            pair = {"backend": backend}
            for sub in (0, 2):
                bs, mv = bunny_with_movers(cfg.follow_movers, cfg, sub)
                prim = workloads.primary(bs.camera)
                log(f"follow: bunny sub{sub} ({bs.n_triangles - mv.triangles} static) + "
                    f"{mv.triangles} dynamic, {backend}")
                try:
                    r = run_frames(bs, mv, backend, max(3, cfg.fig2_frames), prim, trace=False)
                    pair[f"sub{sub}"] = r
                    log(f"  update {r['update']['median']:.3f} s")
                except Exception as e:  # noqa: BLE001
                    pair[f"sub{sub}"] = {"error": f"{type(e).__name__}: {e}"}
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
            if base is None:
                continue
            for backend in ("gl", "cpu"):
                a = _g(base, backend, "update", "median")
                b = _g(fr, f"vlfgl-{backend}", "update", "median")
                if a and b:
                    out["room"].append({"backend": backend, "movers": fr["movers"],
                                        "dynamic_triangles": fr["dynamic_triangles"],
                                        "static_small": base[backend]["static_triangles"],
                                        "static_large": fr["static_triangles"], "large": fr["static"],
                                        "update_small_s": a, "update_large_s": b, "ratio": b / a})
    return out
