"""results.json -> results.md (tables) and PNG plots."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import dig as _g

WORKLOADS = ("primary", "shadow", "ao")
COLORS = {"vlfgl-gl": "C0", "vlfgl-cpu": "C1", "open3d": "C2", "trimesh+embreex": "C3",
          "trimesh-ray_triangle": "C4", "numpy-bruteforce": "C5"}


def _logfmt(ax, axis="y"):
    """Plain numbers (0.5, 2, 10) on a log axis instead of 5x10^-1."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    a = getattr(ax, f"{axis}axis")
    lo, hi = (ax.get_ylim() if axis == "y" else ax.get_xlim())
    decades = np.log10(max(hi, 1e-300) / max(lo, 1e-300))
    subs = (1.0, 1.5, 2.0, 3.0, 5.0, 7.0) if decades < 1.2 else (1.0, 2.0, 5.0) if decades < 4 else (1.0,)
    a.set_major_locator(LogLocator(base=10, subs=subs))
    a.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    a.set_minor_formatter(NullFormatter())


def _m(x, digits=3):
    """M units with 3 decimals, or more significant digits for tiny numbers."""
    if x is None:
        return "—"
    v = x / 1e6
    return f"{v:.{digits}f}" if v >= 0.01 else f"{v:.2g}"


def _rate(x):
    """rays/s, human: 1.23 M, 45.6 k, 78."""
    if x is None:
        return "—"
    if x >= 1e6:
        return f"{x / 1e6:.3g} M"
    if x >= 1e3:
        return f"{x / 1e3:.3g} k"
    return f"{x:.3g}"


def _ratio(r):
    return "" if r is None else (f" ({r:.3f}x)" if r >= 0.01 else f" ({r:.2g}x)")


def _f(x, fmt="{:.3f}"):
    if x is None:
        return "—"
    try:
        return fmt.format(x)
    except (TypeError, ValueError):
        return str(x)


def _curve_panel(ax, pts, d, cur, key, label, sc, x_key, group_key, group_label, x_label, ticks,
                 tick_labels, base):
    """One panel of the level x resolution figure: `key` against `x_key`, a curve per value of
    `group_key`, the default starred, and the GL tiler's build times beside the CPU ones."""
    for g in sorted({p[group_key] for p in pts}):
        ps = sorted([p for p in pts if p[group_key] == g], key=lambda p: p[x_key])
        if len(ps) >= 2:
            ax.plot([p[x_key] for p in ps], [p[key] * sc for p in ps], "o-", label=group_label(g, ps))
    for p in pts:
        if (p["level"], p["resolution"]) == (d["level"], d["resolution"]):
            ax.plot(p[x_key], p[key] * sc, "*", ms=18, color="red", zorder=5, label="current default")
    if key == "build_s" and cur.get("gl_build_points"):
        # the GL builds of the default's row (its level) or column (its resolution)
        fixed = "level" if group_key == "level" else "resolution"
        gp = sorted([p for p in cur["gl_build_points"] if p.get("build_s") and p[fixed] == d[fixed]],
                    key=lambda p: p[x_key])
        if len(gp) >= 2:
            what = f"level {d['level']}" if fixed == "level" else f"n = {d['resolution']}"
            ax.plot([p[x_key] for p in gp], [p["build_s"] for p in gp], "s--", color="k",
                    label=f"{what}, GL tiler")
    ax.set_xscale("log", base=base)
    ax.set_xticks(ticks, tick_labels)
    if base == 10:
        ax.minorticks_off()
    ax.set_xlabel(x_label)
    ax.set_ylabel(label)
    if key in ("build_s", "bytes"):
        ax.set_yscale("log")
        _logfmt(ax)
    ax.grid(alpha=0.3, which="both")
    if ax.get_subplotspec().colspan.start == 0 or key == "build_s":
        ax.legend(fontsize=7, framealpha=0.7)


# -- markdown -------------------------------------------------------------------------------------------


def markdown(res: dict) -> str:
    L = []
    m = res.get("machine", {})
    cfg = res.get("config", {})
    L.append("# vlfgl benchmark results\n")
    L.append(f"Command: `{res.get('command', '')}`  \n"
             f"Mode: {'quick' if cfg.get('quick') else 'full'}; images {cfg.get('width')}x{cfg.get('height')}; "
             f"repeats {cfg.get('repeats')} (median; spread = (slowest - fastest) / median); "
             f"AO {cfg.get('ao_per_hit')} rays per hit.  \n"
             f"Machine: {m.get('nproc')} cores, {m.get('cpu_model')}, {m.get('mem_total_gib')} GiB; "
             f"GL renderer: {m.get('gl_renderer')}; load average at start {m.get('loadavg_start')}, "
             f"at end {m.get('loadavg_end')}.  \n"
             f"vlfgl git: {m.get('vlfgl_git')}.  \n"
             f"vlfgl defaults: {res.get('vlfgl_defaults')}; started {res.get('started')}, "
             f"took {_f(res.get('total_seconds'), '{:.0f}')} s.\n")
    L.append("Numbers drift by tens of percent between runs on this shared machine: compare the "
             "ratios within one run (x O3D = engine rays/s / Open3D rays/s on the same rays).\n")

    scenes = res.get("scenes", {})
    if scenes:
        L.append("## Rays per second (median of repeats; x O3D = rays/s / Open3D rays/s, in brackets)\n")
        L.append("| scene | tris | engine | build s | update s | primary | shadow | AO | agree O3D (primary) | exact vs f64 brute force |")
        L.append("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|")
        for sname, sc in scenes.items():
            for ename, row in sc["engines"].items():
                if "skipped" in row:
                    L.append(f"| {sname} | {sc['triangles']} | {ename} | skipped: {row['skipped']} | | | | | | |")
                    continue
                if "error" in row and "workloads" not in row:
                    L.append(f"| {sname} | {sc['triangles']} | {ename} | error: {row['error']} | | | | | | |")
                    continue
                cells = []
                for w in WORKLOADS:
                    r = _g(row, "workloads", w)
                    if not r:
                        cells.append("—")
                        continue
                    ratio = r.get("ratio_vs_open3d")
                    sub = "*" if r.get("subset") else ""
                    pm = f" ±{50 * r['spread_rel']:.0f}%" if r.get("spread_rel") is not None else ""
                    cells.append(f"{_rate(r['rays_per_s'])}{sub}{pm}" + (_ratio(ratio) if ename != "open3d" else ""))
                ag = _g(row, "agree_open3d_primary", "agree")
                ag_s = f"{ag:.5f}" if ag is not None else (
                    _f(row.get("agree_open3d_primary_hit_miss"), "{:.4f} (hit/miss)"))
                bf = _g(row, "agree_bruteforce_primary", "agree")
                upd = _g(row, "update", "seconds", "median")
                L.append(f"| {sname} | {sc['triangles']} | {ename} | {_f(row.get('build_s'))} | {_f(upd)} | "
                         + " | ".join(cells) + f" | {ag_s} | {_f(bf, '{:.4f}')} |")
        L.append("\n± = (slowest - fastest repeat) / (2 x median). "
                 "`*` measured on a fixed subset of the rays (the engine is too slow for all of "
                 "them); rays/s is per ray measured. Shadow rays: from every primary hit (pushed "
                 "1e-4 x scene size off the surface) to the point light, t_max = distance; AO: "
                 "8 cosine rays per hit, t_max = 0.1 x scene size; both occlusion queries. Update: set_pose + update() of the room's "
                 "dynamic icosphere (1,280 triangles). Agreement with Open3D: hit/miss equal and "
                 "|t - t_O3D| <= 1e-4 t_O3D (Open3D is float32); exactness: the same against a "
                 "float64 numpy brute force on a subset, |dt| <= 1e-9 t.\n")
        # occlusion agreement
        occ = []
        for sname, sc in scenes.items():
            for ename, row in sc["engines"].items():
                if ename.startswith("vlfgl") and "agree_open3d_shadow" in row:
                    occ.append(f"{sname}/{ename}: shadow {row['agree_open3d_shadow']:.5f}, "
                               f"AO {row.get('agree_open3d_ao', float('nan')):.5f}")
        if occ:
            L.append("Occlusion answers equal to Open3D's: " + "; ".join(occ) + ".\n")

        L.append("## vlfgl fields: memory and tiler throughput\n")
        L.append("| scene | backend | L | n | static entries | entries / tri / dir | bytes | bytes / entry (stats) | bytes / triangle | static tile s | build s | static tiler tri-dirs/s | GL raster tri-dirs/s (GLTiler.last) |")
        L.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for sname, sc in scenes.items():
            for ename, row in sc["engines"].items():
                st = row.get("stats")
                if not st:
                    continue
                glp = row.get("stats", {}).get("gl_last_pass") or {}
                glr = glp.get("tri_dirs_per_second")
                glr_s = f"{_m(glr, 2)} M ({glp.get('what')} pass, {glp.get('triangles')} tris)" if glr else "—"
                tris = sc["triangles"]
                L.append(f"| {sname} | {st.get('backend')} | {st.get('directions')} | {st.get('resolution')} | "
                         f"{st.get('static_entries')} | {_f(st.get('entries_per_triangle_direction'), '{:.2f}')} | "
                         f"{st.get('bytes')} ({st.get('bytes', 0) / 2 ** 20:.0f} MiB) | {st.get('bytes_per_entry')} | "
                         f"{st.get('bytes', 0) / max(1, tris):.0f} | {_f(st.get('static_tile_seconds'), '{:.2f}')} | "
                         f"{_f(row.get('build_s'), '{:.2f}')} | {_m(st.get('static_tiler_tri_dirs_per_second'), 2)} M | "
                         f"{glr_s} |")
        L.append("\nbuild s = static tiling + ordering of the lists (lists.order_static_lists) + the "
                 "initial dynamic tiling; bytes from stats()['bytes'] (lists + triangles). Static tiler "
                 "tri-dirs/s = stats()['static_tiler_tri_dirs_per_second'] (static triangles x "
                 "directions / static tiling seconds, host CSR included); GL raster = "
                 "GLTiler.last['tri_dirs_per_second'] right after the build, i.e. of the last GL pass, "
                 "which is the dynamic pass where the scene has a dynamic mesh.\n")

    cur = res.get("curves")
    if cur:
        L.append(f"## Level / resolution curves (room, {cur['triangles']} triangles, primary rays "
                 f"{cur['image'][0]}x{cur['image'][1]}, CPU-tiler builds)\n")
        L.append("| level | L | n | build s | tiling s | ordering s | update s | M rays/s | x O3D (same moment) | MiB | entries/tri/dir | rays/s per build s | rays/s per MiB |")
        L.append("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        d = cur["defaults"]
        for p in cur["points"]:
            if "error" in p:
                L.append(f"| {p['level']} | | {p['resolution']} | error: {p['error']} | | | | | | | | | |")
                continue
            mark = " (default)" if (p["level"], p["resolution"]) == (d["level"], d["resolution"]) else ""
            L.append(f"| {p['level']}{mark} | {p['directions']} | {p['resolution']} | {p['build_s']:.2f} | "
                     f"{_f(p.get('static_tile_s'), '{:.2f}')} | {_f(p.get('order_s'), '{:.2f}')} | "
                     f"{_f(p.get('update_s'), '{:.3f}')} | {_m(p.get('rays_per_s'))} | {_f(p.get('ratio_vs_open3d'))} | {p['bytes'] / 2 ** 20:.0f} | "
                     f"{_f(p.get('entries_per_triangle_direction'), '{:.2f}')} | "
                     f"{_f(p['rays_per_s'] / p['build_s'], '{:.0f}')} | {_f(p['rays_per_s'] / (p['bytes'] / 2 ** 20), '{:.0f}')} |")
        if cur.get("gl_build_points"):
            L.append("\nGL-tiler builds of the same fields:\n")
            L.append("| level | n | build s | tiling s |")
            L.append("|---:|---:|---:|---:|")
            for p in cur["gl_build_points"]:
                L.append(f"| {p['level']} | {p['resolution']} | {_f(p.get('build_s'), '{:.2f}')} | "
                         f"{_f(p.get('static_tile_s'), '{:.2f}')} |")
        rec = cur.get("recommendation", {})
        if rec:
            L.append(f"\nRecommendation inputs (speed = {rec.get('speed_measure')}): " + "; ".join(
                f"{k.replace('_', ' ')}: level {v['level']}, n={v['resolution']} "
                f"({v['rays_per_s'] / 1e6:.3f} M rays/s, {_f(v.get('ratio_vs_open3d'))}x O3D, "
                f"{v['build_s']:.1f} s, {v['mib']:.0f} MiB)"
                for k, v in rec.items() if isinstance(v, dict)) + ".  ")
            L.append("Pareto set (rays/s up, build s down, MiB down): " + ", ".join(
                f"({v['level']}, {v['resolution']})" for v in rec.get("pareto", [])) + ".\n")

    sz = res.get("size_curve")
    if sz:
        L.append("## Primary rays/s against scene size (bunny subdivided 0, 1, 2 times; x O3D in brackets)\n")
        L.append("| engine | " + " | ".join(f"{t} tris" for t in sz["triangles"]) + " |")
        L.append("|---|" + "---:|" * len(sz["triangles"]))
        for ename, e in sz["engines"].items():
            if not any(e["rays_per_s"]):
                continue
            ratios = e.get("ratio_vs_open3d") or [None] * len(e["rays_per_s"])
            L.append(f"| {ename} | " + " | ".join(
                _rate(r) + (_ratio(q) if ename != "open3d" else "") for r, q in zip(e["rays_per_s"], ratios)) + " |")
        L.append("\nEach size is measured in its own scene section (round-robin within it): compare "
                 "the x O3D ratios across sizes rather than raw rays/s, which follow the machine's load.\n")

    f2 = res.get("fig2")
    if f2:
        L.append(f"## Figure 2: frame cost against dynamic objects (room, icospheres of "
                 f"{f2['mover_triangles']} triangles, primary frame {f2['image'][0]}x{f2['image'][1]})\n")
        L.append("| objects | dyn tris | update gl s | update cpu s | gl / cpu | GL raster s | traversal s (gl field / cpu field) | frame gl s | frame cpu s | Open3D rebuild + trace s | dyn entries |")
        L.append("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in f2["rows"]:
            ug, uc = _g(r, "gl", "update", "median"), _g(r, "cpu", "update", "median")
            o3 = r.get("open3d", {})
            L.append(f"| {r['objects']} | {r.get('dynamic_triangles')} | {_f(ug)} | {_f(uc)} | "
                     f"{_f(ug / uc if ug and uc else None, '{:.2f}')} | {_f(_g(r, 'gl', 'gl_raster', 'median'))} | "
                     f"{_f(_g(r, 'gl', 'trace', 'median'))} / {_f(_g(r, 'cpu', 'trace', 'median'))} | "
                     f"{_f(_g(r, 'gl', 'frame_s'))} | {_f(_g(r, 'cpu', 'frame_s'))} | "
                     f"{_f(_g(o3, 'rebuild', 'median'))} + {_f(_g(o3, 'trace', 'median'))} | "
                     f"{_g(r, 'gl', 'dynamic_entries')} |")
        L.append("\nCSV: fig2_dynamic.csv. Update = set_pose of every mover + field.update(); frame = "
                 "update + traversal of the primary frame (no shading).\n")

    fr = res.get("frame_vs_open3d")
    if fr:
        L.append(f"## Frame time against Open3D rebuilding every frame (primary {fr['image'][0]}x{fr['image'][1]})\n")
        L.append("| static | static tris | dyn tris | engine | build s | update / rebuild s | trace s | frame s | Open3D frame / engine frame |")
        L.append("|---|---:|---:|---|---:|---:|---:|---:|---:|")
        for r in fr["rows"]:
            for ename in [k for k in r if k.startswith("vlfgl-")] + ["open3d"]:
                e = r.get(ename, {})
                if "error" in e or "skipped" in e:
                    L.append(f"| {r['static']} | {r['static_triangles']} | {r['dynamic_triangles']} | {ename} | "
                             f"{e.get('error') or e.get('skipped')} | | | | |")
                    continue
                upd = _g(e, "update", "median") if ename != "open3d" else _g(e, "rebuild", "median")
                L.append(f"| {r['static']} | {r['static_triangles']} | {r['dynamic_triangles']} | {ename} | "
                         f"{_f(e.get('build_s'), '{:.1f}')} | {_f(upd)} | {_f(_g(e, 'trace', 'median'))} | "
                         f"{_f(e.get('frame_s'))} | {_f(e.get('frame_ratio_open3d_over_vlfgl'), '{:.2f}')} |")
        L.append("")

    fo = res.get("follow")
    if fo:
        L.append("## Update time follows the dynamic triangles only\n")
        L.append("| static scenes | backend | dyn tris | static tris (small / large) | update s (small) | update s (large) | large / small |")
        L.append("|---|---|---:|---|---:|---:|---:|")
        for p in fo.get("bunny", []):
            a, b = _g(p, "sub0", "update", "median"), _g(p, "sub2", "update", "median")
            st = p.get("static_triangles") or ["?", "?"]
            L.append(f"| bunny 16k / bunny 261k | {p['backend']} | {_g(p, 'sub0', 'dynamic_triangles')} | "
                     f"{st[0]} / {st[1]} | {_f(a)} | {_f(b)} | {_f(p.get('update_ratio_261k_over_16k'), '{:.2f}')} |")
        for p in fo.get("room", []):
            L.append(f"| room 23k / {p['large']} | {p['backend']} | {p['dynamic_triangles']} | "
                     f"{p['static_small']} / {p['static_large']} | {_f(p['update_small_s'])} | "
                     f"{_f(p['update_large_s'])} | {_f(p['ratio'], '{:.2f}')} |")
        L.append("")
    if res.get("errors"):
        L.append("## Errors\n")
        for e in res["errors"]:
            L.append(f"- {e}")
    L.append("\nPlots: " + ", ".join(res.get("plots", [])))
    return "\n".join(L) + "\n"


# -- plots ------------------------------------------------------------------------------------------------


def plots(res: dict, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    made = []
    plt.rcParams.update({"font.size": 10})

    scenes = res.get("scenes", {})
    if scenes:
        engines = []
        for sc in scenes.values():
            for e in sc["engines"]:
                if e not in engines and "workloads" in sc["engines"][e]:
                    engines.append(e)
        fig, axs = plt.subplots(1, len(WORKLOADS), figsize=(5 * len(WORKLOADS), 4.6), sharey=True)
        names = list(scenes)
        x = np.arange(len(names))
        w = 0.8 / max(1, len(engines))
        for ax, wl in zip(axs, WORKLOADS):
            for k, e in enumerate(engines):
                vals = [(_g(scenes[s], "engines", e, "workloads", wl, "rays_per_s") or np.nan) / 1e6 for s in names]
                ax.bar(x + (k - (len(engines) - 1) / 2) * w, vals, w, label=e, color=COLORS.get(e))
            ax.set_yscale("log")
            _logfmt(ax)
            ax.set_xticks(x, names)
            ax.set_title(f"{wl} rays")
            ax.set_xlabel("scene")
            ax.grid(axis="y", which="both", alpha=0.3)
        axs[0].set_ylabel("M rays / s (log)")
        h, lab = axs[0].get_legend_handles_labels()
        fig.legend(h, lab, loc="lower center", ncol=len(engines), fontsize=9)
        fig.suptitle("Ray throughput per engine (median of repeats; same rays for every engine)")
        fig.tight_layout(rect=(0, 0.07, 1, 1))
        fig.savefig(out / "rays_per_second.png", dpi=110)
        plt.close(fig)
        made.append("rays_per_second.png")

    cur = res.get("curves")
    if cur and cur.get("points"):
        pts = [p for p in cur["points"] if "error" not in p]
        d = cur["defaults"]
        metrics = [("rays_per_s", "primary M rays / s", 1e-6)]
        if all(p.get("ratio_vs_open3d") for p in pts):
            metrics.append(("ratio_vs_open3d", "primary rays/s ÷ Open3D (measured alongside)", 1.0))
        metrics += [("build_s", "build s (CPU tiler)", 1.0), ("bytes", "field memory MiB", 1 / 2 ** 20)]
        fig, axs = plt.subplots(2, len(metrics), figsize=(4.8 * len(metrics), 8.5))
        levels = sorted({p["level"] for p in pts})
        ress = sorted({p["resolution"] for p in pts})
        lv = sorted({(p["directions"], p["level"]) for p in pts})
        # row 0: against resolution, one curve a level; row 1: against L, one curve a resolution
        rows = (("resolution", "level", lambda g, ps: f"level {g} (L={ps[0]['directions']})",
                 "resolution n (tiles per side)", ress, [str(r) for r in ress], 2),
                ("directions", "resolution", lambda g, ps: f"n = {g}",
                 "directions L", [a for a, _ in lv], [f"{a}\n(level {b})" for a, b in lv], 10))
        for row, (x_key, group_key, group_label, x_label, ticks, tick_labels, base) in enumerate(rows):
            for col, (key, label, sc) in enumerate(metrics):
                _curve_panel(axs[row, col], pts, d, cur, key, label, sc, x_key, group_key, group_label,
                             x_label, ticks, tick_labels, base)
        fig.suptitle(f"vlfgl on the room ({cur['triangles']} triangles), primary rays "
                     f"{cur['image'][0]}x{cur['image'][1]}: choosing level and resolution")
        fig.tight_layout()
        fig.savefig(out / "curves_level_resolution.png", dpi=100)
        plt.close(fig)
        made.append("curves_level_resolution.png")

    sz = res.get("size_curve")
    if sz:
        fig, axs = plt.subplots(1, 3, figsize=(16, 4.5))
        for ename, e in sz["engines"].items():
            ys = [np.nan if r is None else r / 1e6 for r in e["rays_per_s"]]
            if np.all(np.isnan(ys)):
                continue
            axs[0].plot(sz["triangles"], ys, "o-", label=ename, color=COLORS.get(ename))
            rs = [np.nan if r is None else r for r in (e.get("ratio_vs_open3d") or [None] * len(ys))]
            if ename != "open3d" and not np.all(np.isnan(rs)):
                axs[2].plot(sz["triangles"], rs, "o-", label=ename, color=COLORS.get(ename))
            bs = [np.nan if b is None else b for b in e["build_s"]]
            if not np.all(np.isnan(bs)):
                axs[1].plot(sz["triangles"], bs, "o-", label=ename, color=COLORS.get(ename))
        for ax, lab in zip(axs, ("primary M rays / s (log)", "build s (log)",
                                 "primary rays/s ÷ Open3D (same section, log)")):
            ax.set_xscale("log")
            ax.set_yscale("log")
            _logfmt(ax)
            ax.set_xticks(sz["triangles"], [f"{t // 1000}k\n(sub {s})" for t, s in zip(sz["triangles"], sz["subdivisions"])])
            ax.minorticks_off()
            ax.set_xlabel("triangles (bunny subdivided)")
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7, framealpha=0.7)
        fig.suptitle("Scene size: the same bunny, subdivided (identical image)")
        fig.tight_layout()
        fig.savefig(out / "size_curve.png", dpi=110)
        plt.close(fig)
        made.append("size_curve.png")

    f2 = res.get("fig2")
    if f2:
        rows = f2["rows"]
        n = [r["objects"] for r in rows]
        fig, ax = plt.subplots(figsize=(8, 5))
        series = [(("gl", "update", "median"), "update: GPU tiling (backend gl)", "o-"),
                  (("cpu", "update", "median"), "update: CPU scan-line tiler (backend cpu)", "s-"),
                  (("gl", "trace", "median"), "traversal of the primary frame", "^-"),
                  (("open3d", "rebuild", "median"), "Open3D: rebuild scene", "x--"),
                  (("open3d", "trace", "median"), "Open3D: trace primary frame", "+--")]
        for path, lab, sty in series:
            ys = [_g(r, *path) for r in rows]
            ys = [np.nan if y is None else y for y in ys]
            ax.plot(n, ys, sty, label=lab)
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        _logfmt(ax)
        ax.set_xticks(n, [f"{k}\n({k * f2['mover_triangles'] / 1000:.0f}k)" for k in n])
        ax.minorticks_off()
        ax.set_xlabel("dynamic objects (dynamic triangles)")
        ax.set_ylabel("seconds per frame (log)")
        ax.set_title(f"Figure 2 redone: cost of dynamic objects in the room "
                     f"({f2['image'][0]}x{f2['image'][1]} primary frame)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "fig2_dynamic.png", dpi=110)
        plt.close(fig)
        made.append("fig2_dynamic.png")

    fr = res.get("frame_vs_open3d")
    if fr and fr.get("rows"):
        rows = fr["rows"]
        fig, ax = plt.subplots(figsize=(9, 4.8))
        engines = []
        for r in rows:
            for k in r:
                if (k.startswith("vlfgl-") or k == "open3d") and k not in engines:
                    engines.append(k)
        x = np.arange(len(rows))
        w = 0.8 / max(1, len(engines))
        for k, e in enumerate(engines):
            up = [(_g(r, e, "update", "median") if e != "open3d" else _g(r, e, "rebuild", "median")) or np.nan for r in rows]
            tr = [_g(r, e, "trace", "median") or np.nan for r in rows]
            xs = x + (k - (len(engines) - 1) / 2) * w
            ax.bar(xs, up, w, label=f"{e}: {'rebuild' if e == 'open3d' else 'update'}", color=COLORS.get(e))
            ax.bar(xs, tr, w, bottom=up, label=f"{e}: trace", color=COLORS.get(e), alpha=0.45, hatch="//")
        ax.set_xticks(x, [f"{r['static']}\n+{r['dynamic_triangles']} dyn" for r in rows])
        ax.set_xlabel("static scene + dynamic triangles")
        ax.set_ylabel("seconds per frame")
        ax.set_title(f"Frame = update + primary frame ({fr['image'][0]}x{fr['image'][1]}) vs Open3D rebuilding")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "frame_vs_open3d.png", dpi=110)
        plt.close(fig)
        made.append("frame_vs_open3d.png")
    return made
