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

    L.extend(_dynamic_markdown(res))
    L.extend(_secondary_markdown(res))
    L.extend(_multihit_markdown(res))
    L.extend(_persist_markdown(res))
    L.extend(_distributed_markdown(res))
    L.extend(_pencils_markdown(res))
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

    if res.get("fig2"):
        _plot_fig2(res, out, plt)
        made.append("fig2_dynamic.png")
    if _g(res, "frame_vs_open3d", "rows"):
        _plot_frame_vs_open3d(res, out, plt)
        made.append("frame_vs_open3d.png")
    if _g(res, "secondary", "scenes"):
        _plot_secondary(res, out, plt)
        made.append("secondary_rays.png")
    if _g(res, "pencils", "scenes"):
        _plot_pencils(res, out, plt)
        made.append("pencils.png")
    return made


# -- the dynamic section ------------------------------------------------------------------------------

A_FEW_MS = 0.005          # "a few ms": the update targets' absolute bound, seconds
DYN_STYLE = {  # (backend, mode) -> colour; retile dashed, big movers squares
    ("gl", "instanced"): "#1f77b4", ("gl", "retile"): "#1f77b4",
    ("cpu", "instanced"): "#ff7f0e", ("cpu", "retile"): "#ff7f0e"}
DYN_STYLE_BIG = {("gl", "instanced"): "#9467bd", ("gl", "retile"): "#9467bd",
                 ("cpu", "instanced"): "#8c564b", ("cpu", "retile"): "#8c564b"}
BAR_COLORS = {"vlfgl-gl-instanced": "#1f77b4", "vlfgl-gl-retile": "#aec7e8",
              "vlfgl-cpu-instanced": "#ff7f0e", "vlfgl-cpu-retile": "#ffbb78", "open3d": "#2ca02c",
              "vlfgl-gl": "#1f77b4", "vlfgl-cpu": "#ff7f0e"}


def _ms(x, fmt="{:.2f}"):
    return "—" if x is None else fmt.format(1e3 * x)


def _fig2_curves(f2):
    """Figure 2's curves; an older results.json has one, its rows keyed by backend alone."""
    if f2.get("curves"):
        return f2["curves"]
    rows = []
    for r in f2.get("rows", []):
        r = dict(r)
        for b in ("gl", "cpu"):
            if isinstance(r.get(b), dict):
                r[f"{b}-retile"] = r.pop(b)           # the seed's method was the only one
        rows.append(r)
    return [{"mover_triangles": f2.get("mover_triangles"), "rows": rows}]


def _configs(row, prefix=""):
    """The (key, backend, mode) of a row's vlfgl entries, gl before cpu, instanced before retile."""
    out = []
    for b in ("gl", "cpu"):
        for m in ("instanced", "retile"):
            k = f"{prefix}{b}-{m}"
            if isinstance(row.get(k), dict):
                out.append((k, b, m))
    if prefix:                                        # older results: vlfgl-gl, vlfgl-cpu
        for b in ("gl", "cpu"):
            if isinstance(row.get(f"{prefix}{b}"), dict):
                out.append((f"{prefix}{b}", b, "retile"))
    return out


def dynamic_targets(res: dict) -> list[dict]:
    """The issue's dynamic targets against what this run measured: target, goal, measured value,
    pass (True / False / None where nothing was measured)."""
    out = []
    dt = res.get("dynamic_targets") or {}
    for r in _g(dt, "mover_size", "rows") or []:
        if "error" in r:
            out.append({"target": f"update, instanced movers of two sizes ({r['backend']})", "goal": "",
                        "measured": f"error: {r['error']}", "pass": None})
            continue
        n, b = r["movers"], r["backend"]
        ratio = r["update_ratio_big_over_small"]
        out.append({"target": f"update() + instance tiling, {n} instanced movers of {r['big_triangles']:,} vs "
                              f"{r['small_triangles']:,} triangles, {b}",
                    "goal": "ratio <= 1.5", "value": ratio,
                    "measured": f"{ratio:.2f} ({_ms(r['update_small_s'])} -> {_ms(r['update_big_s'])} ms)",
                    "pass": bool(ratio <= 1.5)})
        worst = max(r["update_small_s"], r["update_big_s"])
        one = (f"; update() alone, numba on one thread {_ms(r['update_small_1thread_s'])} / "
               f"{_ms(r['update_big_1thread_s'])} ms"
               if r.get("update_big_1thread_s") is not None else "")
        out.append({"target": f"update() + instance tiling, {n} instanced movers (either size), absolute, {b}",
                    "goal": f"a few ms (<= {A_FEW_MS * 1e3:.0f} ms)", "value": worst,
                    "measured": f"{_ms(r['update_small_s'])} / {_ms(r['update_big_s'])} ms{one}",
                    "pass": bool(worst <= A_FEW_MS)})
    for r in _g(dt, "movers_vs_static", "rows") or []:
        if "error" in r:
            out.append({"target": f"frame with movers / static frame ({r['backend']})", "goal": "",
                        "measured": f"error: {r['error']}", "pass": None})
            continue
        out.append({"target": f"primary frame with {r['movers']} instanced movers / the static room alone, "
                              f"{r['backend']}",
                    "goal": "<= 1.3", "value": r["frame_ratio"],
                    "measured": f"{r['frame_ratio']:.2f} ({_ms(r['frame_movers_s'], '{:.1f}')} / "
                                f"{_ms(r['frame_static_s'], '{:.1f}')} ms; trace alone {r['trace_ratio']:.2f})",
                    "pass": bool(r["frame_ratio"] <= 1.3)})
    for r in _g(res, "frame_vs_open3d", "rows") or []:
        if r.get("static") == "room":
            goal = 0.5
        elif (r.get("static_triangles") or 0) >= 200_000:
            goal = 1.0
        else:
            continue
        o3 = _g(r, "open3d", "frame_s")
        for key, b, m in _configs(r, "vlfgl-"):
            e = r[key]
            what = (f"Open3D frame / vlfgl frame, {r['movers']} movers over {r['static']} "
                    f"({r['static_triangles']:,} static), {b} {m}")
            if "error" in e or not e.get("frame_s") or not o3:
                out.append({"target": what, "goal": f">= {goal}", "pass": None,
                            "measured": (e.get("error") or _g(r, "open3d", "skipped") or "not measured")[:80]})
                continue
            ratio = o3 / e["frame_s"]
            out.append({"target": what, "goal": f">= {goal}", "value": ratio,
                        "measured": f"{ratio:.2f} ({_ms(o3, '{:.1f}')} / {_ms(e['frame_s'], '{:.1f}')} ms)",
                        "pass": bool(ratio >= goal)})
    return out


def _dynamic_markdown(res: dict) -> list[str]:
    L = []
    tg = dynamic_targets(res)
    if tg:
        L.append("## Dynamic targets\n")
        L.append("| target | goal | measured | pass / miss |")
        L.append("|---|---|---|---|")
        for t in tg:
            p = "—" if t["pass"] is None else ("pass" if t["pass"] else "**miss**")
            L.append(f"| {t['target']} | {t['goal']} | {t['measured']} | {p} |")
        L.append("\nA frame = set_pose of every mover + field.update() + the primary rays "
                 "(medians over frames; the two fields of a ratio measured turn about, each one "
                 "frame unmeasured then one measured); Open3D's frame = posing the movers' vertices + "
                 "a new RaycastingScene of every triangle + the same rays.\n")

    f2 = res.get("fig2")
    if f2:
        L.append(f"## Figure 2: frame cost against movers (room, primary frame {f2['image'][0]}x{f2['image'][1]}, "
                 f"median of {f2.get('frames', '?')} frames; ms)\n")
        for c in _fig2_curves(f2):
            L.append(f"### Icospheres of {c.get('mover_triangles'):,} triangles\n")
            L.append("| movers | dyn tris | backend | mode | set_pose | update | pose / proto / retile / inst tile "
                     "| trace | frame | Open3D rebuild + trace = frame | O3D / vlfgl | entries (inst / retiled) |")
            L.append("|---:|---:|---|---|---:|---:|---|---:|---:|---|---:|---|")
            for r in c["rows"]:
                o3 = r.get("open3d", {})
                o3s = (f"{_ms(_g(o3, 'rebuild', 'median'), '{:.1f}')} + {_ms(_g(o3, 'trace', 'median'), '{:.1f}')}"
                       f" = {_ms(o3.get('frame_s'), '{:.1f}')}") if o3.get("frame_s") else (o3.get("skipped") or "—")[:40]
                for key, b, m in _configs(r):
                    e = r[key]
                    if "error" in e:
                        L.append(f"| {r['objects']} | {r.get('dynamic_triangles')} | {b} | {m} | error: {e['error']} "
                                 f"| | | | | {o3s} | | |")
                        continue
                    p = e.get("update_parts", {})
                    parts = " / ".join(_ms(_g(p, k, "median")) for k in (
                        "update_pose_seconds", "update_prototype_seconds", "update_retile_seconds",
                        "update_instance_tile_seconds"))
                    fs = e.get("frame_s")
                    L.append(f"| {r['objects']} | {r.get('dynamic_triangles')} | {b} | {m} | "
                             f"{_ms(_g(e, 'set_pose', 'median'))} | {_ms(_g(e, 'update', 'median'))} | {parts} | "
                             f"{_ms(_g(e, 'trace', 'median'), '{:.1f}')} | {_ms(fs, '{:.1f}')} | {o3s} | "
                             f"{_f(o3.get('frame_s') / fs if fs and o3.get('frame_s') else None, '{:.2f}')} | "
                             f"{e.get('instance_entries', '—')} / {e.get('dynamic_entries')} |")
            L.append("")
        L.append("CSV: fig2_dynamic.csv. Update = field.update() (its parts from stats(): posing, "
                 "prototype fields, re-tiling, tiling the instances' boxes); frame = set_pose + update + "
                 "traversal of the primary frame (no shading). Open3D's rebuild includes posing the "
                 "movers' vertices.\n")

    fr = res.get("frame_vs_open3d")
    if fr:
        L.append(f"## Frame time against Open3D rebuilding every frame (primary {fr['image'][0]}x{fr['image'][1]}; ms)\n")
        L.append("| static | static tris | movers (dyn tris) | engine | build s | set_pose + update / rebuild | trace | frame | Open3D frame / engine frame |")
        L.append("|---|---:|---|---|---:|---:|---:|---:|---:|")
        for r in fr["rows"]:
            mv = f"{r.get('movers')} ({r['dynamic_triangles']})"
            for ename in [k for k, _, _ in _configs(r, "vlfgl-")] + ["open3d"]:
                e = r.get(ename, {})
                if "error" in e or "skipped" in e:
                    L.append(f"| {r['static']} | {r['static_triangles']} | {mv} | {ename} | "
                             f"{e.get('error') or e.get('skipped')} | | | | |")
                    continue
                if ename == "open3d":
                    upd = _g(e, "rebuild", "median")
                else:
                    upd = (_g(e, "update", "median") or 0) + (_g(e, "set_pose", "median") or 0)
                L.append(f"| {r['static']} | {r['static_triangles']} | {mv} | {ename} | "
                         f"{_f(e.get('build_s'), '{:.1f}')} | {_ms(upd)} | {_ms(_g(e, 'trace', 'median'), '{:.1f}')} | "
                         f"{_ms(e.get('frame_s'), '{:.1f}')} | {_f(e.get('frame_ratio_open3d_over_vlfgl'), '{:.2f}')} |")
        L.append("")

    dt = res.get("dynamic_targets") or {}
    ms = _g(dt, "mover_size", "rows")
    if ms:
        L.append(f"## update() against mover size (room, instanced, median of "
                 f"{_g(dt, 'mover_size', 'frames')} frames turn about; ms)\n")
        L.append("| backend | movers | triangles each | set_pose | update | pose / proto / retile / inst tile "
                 "| update, numba on 1 thread | inst tile, 1 thread | instance entries | prototype build s |")
        L.append("|---|---:|---:|---:|---:|---|---:|---:|---:|---:|")
        for r in ms:
            if "error" in r:
                L.append(f"| {r['backend']} | error: {r['error']} | | | | | | | | |")
                continue
            for s in r["sizes"]:
                p = s.get("update_parts", {})
                parts = " / ".join(_ms(_g(p, k, "median"), "{:.3f}") for k in (
                    "update_pose_seconds", "update_prototype_seconds", "update_retile_seconds",
                    "update_instance_tile_seconds"))
                L.append(f"| {r['backend']} | {r['movers']} | {s['mover_triangles']} | "
                         f"{_ms(_g(s, 'set_pose', 'median'), '{:.3f}')} | {_ms(_g(s, 'update', 'median'), '{:.3f}')} | "
                         f"{parts} | {_ms(_g(s, 'update_1thread', 'median'), '{:.3f}')} | "
                         f"{_ms(_g(s, 'update_parts_1thread', 'update_instance_tile_seconds', 'median'), '{:.3f}')} | "
                         f"{_g(s, 'stats', 'instance_entries')} | "
                         f"{_f(_g(s, 'stats', 'prototype_build_seconds'), '{:.2f}')} |")
        L.append("\nThe 1-thread columns: the same rounds again with numba.set_num_threads(1), what the "
                 "update costs without the parallel kernels' fork/join (on a busy machine a parallel "
                 "kernel of a millisecond's work waits for a descheduled thread). Load average (1 min) "
                 "after each backend: " + ", ".join(f"{r['backend']} {r.get('loadavg_end')}" for r in ms) + ".\n")
    mvs = _g(dt, "movers_vs_static", "rows")
    if mvs:
        L.append("## The primary frame with movers against the static room alone (instanced, turn about; ms)\n")
        L.append("| backend | movers | static: trace | movers: set_pose | update | trace | frame | frame ratio | trace ratio |")
        L.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for r in mvs:
            if "error" in r:
                L.append(f"| {r['backend']} | error: {r['error']} | | | | | | | |")
                continue
            s, m = r["static"], r["with_movers"]
            L.append(f"| {r['backend']} | {r['movers']} | {_ms(_g(s, 'trace', 'median'), '{:.1f}')} | "
                     f"{_ms(_g(m, 'set_pose', 'median'))} | {_ms(_g(m, 'update', 'median'))} | "
                     f"{_ms(_g(m, 'trace', 'median'), '{:.1f}')} | {_ms(m['frame_s'], '{:.1f}')} | "
                     f"{r['frame_ratio']:.2f} | {r['trace_ratio']:.2f} |")
        L.append("")

    fo = res.get("follow")
    if fo and (fo.get("bunny") or fo.get("room")):
        L.append("## Update time follows the dynamic triangles only\n")
        L.append("| static scenes | backend | mode | dyn tris | static tris (small / large) | update ms (small) | update ms (large) | large / small |")
        L.append("|---|---|---|---:|---|---:|---:|---:|")
        for p in fo.get("bunny", []):
            a, b = _g(p, "sub0", "update", "median"), _g(p, "sub2", "update", "median")
            st = p.get("static_triangles") or ["?", "?"]
            L.append(f"| bunny 16k / bunny 261k | {p['backend']} | {p.get('mode', 'retile')} | "
                     f"{p.get('dynamic_triangles') or _g(p, 'sub0', 'dynamic_triangles')} | "
                     f"{st[0]} / {st[1]} | {_ms(a)} | {_ms(b)} | {_f(p.get('update_ratio_261k_over_16k'), '{:.2f}')} |")
        for p in fo.get("room", []):
            L.append(f"| room 23k / {p['large']} | {p['backend']} | {p.get('mode', 'retile')} | {p['dynamic_triangles']} | "
                     f"{p['static_small']} / {p['static_large']} | {_ms(p['update_small_s'])} | "
                     f"{_ms(p['update_large_s'])} | {_f(p['ratio'], '{:.2f}')} |")
        L.append("\nThe room rows compare sections of the run taken minutes apart.\n")
    return L


def _plot_fig2(res, out, plt):
    f2 = res["fig2"]
    curves = _fig2_curves(f2)
    fig, axs = plt.subplots(1, 2, figsize=(14, 6.6))
    counts = sorted({r["objects"] for c in curves for r in c["rows"]})
    o3_styles = ["x-", "+:"]
    for ci, c in enumerate(curves):
        rows = sorted(c["rows"], key=lambda r: r["objects"])
        big = ci > 0
        tri = c.get("mover_triangles")
        for b in ("gl", "cpu"):
            for m in ("instanced", "retile"):
                key = f"{b}-{m}"
                pts = [(r["objects"], r[key]) for r in rows if isinstance(r.get(key), dict) and "error" not in r[key]]
                if not pts:
                    continue
                col = (DYN_STYLE_BIG if big else DYN_STYLE)[(b, m)]
                sty = ("s" if big else "o") + ("-" if m == "instanced" else "--")
                lab = f"{b} {m} ({tri:,}-tri movers)"
                for ax, path in ((axs[0], ("update", "median")), (axs[1], ("frame_s",))):
                    ys = [_g(e, *path) for _, e in pts]
                    ax.plot([n for n, _ in pts], [np.nan if y is None else 1e3 * y for y in ys], sty,
                            color=col, label=lab, mfc="none" if m == "retile" else col)
        o3 = [(r["objects"], r["open3d"]) for r in rows if _g(r, "open3d", "frame_s")]
        if o3:
            axs[1].plot([n for n, _ in o3], [1e3 * e["frame_s"] for _, e in o3], o3_styles[min(ci, 1)],
                        color="#2ca02c", label=f"Open3D frame ({tri:,}-tri movers)")
            axs[0].plot([n for n, _ in o3], [1e3 * e["rebuild"]["median"] for _, e in o3], o3_styles[min(ci, 1)],
                        color="#2ca02c", alpha=0.6, label=f"Open3D rebuild ({tri:,}-tri movers)")
    titles = ("update() (ms, log)", "frame = set_pose + update + primary rays (ms, log)")
    for ax, t in zip(axs, titles):
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        _logfmt(ax)
        ax.set_xticks(counts, [str(k) for k in counts])
        ax.minorticks_off()
        ax.set_xlabel("moving objects (icospheres)")
        ax.set_ylabel(t)
        ax.grid(alpha=0.3, which="both")
    handles = {}
    for ax in axs:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=4, fontsize=8)
    fig.suptitle(f"Figure 2 redone: movers over the 23k room, instanced (solid) and re-tiled (dashed), "
                 f"{f2['image'][0]}x{f2['image'][1]} primary frame, median of {f2.get('frames', '?')} frames")
    fig.tight_layout(rect=(0, 0.04 + 0.03 * ((len(handles) + 3) // 4), 1, 1))
    fig.savefig(out / "fig2_dynamic.png", dpi=110)
    plt.close(fig)


def _plot_frame_vs_open3d(res, out, plt):
    fr = res["frame_vs_open3d"]
    rows = fr["rows"]
    engines = []
    for r in rows:
        for k in [k for k, _, _ in _configs(r, "vlfgl-")] + ["open3d"]:
            if k in r and k not in engines:
                engines.append(k)
    fig, ax = plt.subplots(figsize=(max(9, 3.2 * len(rows)), 5.2))
    x = np.arange(len(rows))
    w = 0.8 / max(1, len(engines))
    top = 0.0
    for k, e in enumerate(engines):
        if e == "open3d":
            up = [_g(r, e, "rebuild", "median") for r in rows]
        else:
            up = [None if _g(r, e, "update", "median") is None else
                  _g(r, e, "update", "median") + (_g(r, e, "set_pose", "median") or 0) for r in rows]
        up = np.array([np.nan if v is None else 1e3 * v for v in up])
        tr = np.array([np.nan if _g(r, e, "trace", "median") is None else 1e3 * _g(r, e, "trace", "median")
                       for r in rows])
        xs = x + (k - (len(engines) - 1) / 2) * w
        col = BAR_COLORS.get(e)
        ax.bar(xs, up, w, label=f"{e.replace('vlfgl-', '')}: {'rebuild' if e == 'open3d' else 'set_pose + update'}",
               color=col, edgecolor="k", linewidth=0.4)
        ax.bar(xs, tr, w, bottom=up, label=f"{e.replace('vlfgl-', '')}: trace", color=col, alpha=0.45,
               hatch="//", edgecolor="k", linewidth=0.4)
        for xi, r, u, t in zip(xs, rows, up, tr):
            ratio = _g(r, e, "frame_ratio_open3d_over_vlfgl")
            if ratio is not None and np.isfinite(u + t):
                ax.text(xi, u + t, f"{ratio:.2f}", ha="center", va="bottom", fontsize=7, rotation=90)
            if np.isfinite(u + t):
                top = max(top, u + t)
    ax.set_ylim(0, top * 1.18 if top else 1)
    ax.set_xticks(x, [f"{r['static']} ({r['static_triangles'] / 1000:.0f}k)\n+ {r.get('movers')} movers "
                      f"({r['dynamic_triangles'] / 1000:.1f}k dyn)" for r in rows])
    ax.set_xlabel("static scene + movers")
    ax.set_ylabel("ms per frame")
    ax.set_title(f"Frame = set_pose + update + primary rays ({fr['image'][0]}x{fr['image'][1]}) against Open3D "
                 f"rebuilding its scene\n(numbers above the bars: Open3D frame / vlfgl frame; median of "
                 f"{fr.get('frames', '?')} frames)", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "frame_vs_open3d.png", dpi=110)
    plt.close(fig)


# -- the secondary-rays section -------------------------------------------------------------------

SECONDARY_LABELS = {"sun": "sun shadows (stored direction)", "sun_unstored": "sun shadows (direction not stored)",
                    "ortho": "orthographic 640x480 (stored direction)", "ao_stored": "AO along stored directions",
                    "ao_random": "AO, random directions", "bounce": "diffuse bounce (closest hit)"}


def _target_cells(row) -> str:
    """The "target | pass / miss" cells of a row measured against Open3D (empty without a target)."""
    tgt = row.get("target")
    if tgt is None:
        return " | "
    return f">= {tgt} | " + ("pass" if row["ratio_vs_open3d"] >= tgt else "**miss**")


def _scene_table(sec, title: str, header: str, rule: str, scene_rows) -> list[str]:
    """A section's table: ``title``, ``header`` and ``rule``, then each scene's lines
    (``scene_rows(sc)``), or one row naming the error of a scene that failed; [] when the
    section measured no scene."""
    if not sec or not sec.get("scenes"):
        return []
    blanks = " |" * (header.count("|") - 4)      # the cells after scene, tris and the error
    L = [title, header, rule]
    for sc in sec["scenes"]:
        L += [f"| {sc['scene']} | | error: {sc['error']} |{blanks}"] if "error" in sc else scene_rows(sc)
    L.append("")
    return L


def _secondary_markdown(res: dict) -> list[str]:
    sec = res.get("secondary")

    def rows(sc):
        return [f"| {sc['scene']} ({sc['backend']}) | {sc['triangles']:,} | {SECONDARY_LABELS.get(r['workload'], r['workload'])} "
                f"| {_rate(r['vlfgl_rays_per_s'])} | {_rate(r['open3d_rays_per_s'])} | {r['ratio_vs_open3d']:.2f} "
                f"| {_target_cells(r)} | {r['mismatches']} of {r['checked']} differ |" for r in sc["rows"]]

    return _scene_table(sec, f"## Secondary rays (origins: {sec['points']:,} points over the surfaces)\n" if sec else "",
                        "| scene | tris | workload | vlfgl rays/s | Open3D rays/s | x O3D | target | pass / miss | brute force |",
                        "|---|---:|---|---:|---:|---:|---:|---|---:|", rows)


def _plot_secondary(res, out, plt):
    sec = res["secondary"]
    scenes = [sc for sc in sec["scenes"] if "rows" in sc]
    names = [r["workload"] for r in scenes[0]["rows"]] if scenes else []
    fig, ax = plt.subplots(figsize=(10, 4.5))
    width = 0.8 / max(len(scenes), 1)
    for k, sc in enumerate(scenes):
        ratios = [next((r["ratio_vs_open3d"] for r in sc["rows"] if r["workload"] == n), 0.0) for n in names]
        xs = np.arange(len(names)) + (k - (len(scenes) - 1) / 2) * width
        bars = ax.bar(xs, ratios, width, label=f"{sc['scene']} ({sc['triangles']:,} tris, {sc['backend']})")
        for b, v in zip(bars, ratios):
            ax.text(b.get_x() + b.get_width() / 2, v, f"{v:.2f}", ha="center", va="bottom", fontsize=8)
    for n_i, n in enumerate(names):
        tgt = next((r.get("target") for r in scenes[0]["rows"] if r["workload"] == n), None)
        if tgt:
            ax.hlines(tgt, n_i - 0.45, n_i + 0.45, colors="k", linestyles="dashed", linewidth=1)
    ax.axhline(1.0, color="grey", linewidth=0.8)
    ax.set_xticks(np.arange(len(names)))
    ax.set_xticklabels([SECONDARY_LABELS.get(n, n).replace(" (", "\n(") for n in names], fontsize=8)
    ax.set_ylabel("vlfgl rays/s / Open3D rays/s")
    ax.set_title(f"Secondary rays from {sec['points']:,} surface points, against Open3D (dashed: the issue's targets)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "secondary_rays.png", dpi=110)
    plt.close(fig)



# -- the pencils section ---------------------------------------------------------------------------

PENCIL_LABELS = {"camera": "camera rays, fixed camera's pencil", "camera_moving": "camera rays, pencil re-tiled each call",
                 "shadow": "shadow rays to the point light (cube pencil)",
                 "frame": "demo room frame: update + primary + shadows + shading",
                 "frame_mirrors": "demo room frame with two mirror bounces"}


def _pencil_table_rows(groups):
    L = []
    for sc in groups:
        if "error" in sc:
            L.append(f"| {sc['scene']} ({sc.get('backend')}) | | error: {sc['error']} | | | | | | |")
            continue
        for r in sc["rows"]:
            check = "" if r.get("checked") is None else f"{r['mismatches']} of {r['checked']} differ"
            if r["kind"] == "frame":
                check = f"{100 * r['pixels_same_mesh']:.2f}% pixels same mesh"
                speed = (f"{1e3 * r['vlfgl']['median']:.1f} ms", f"{1e3 * r['open3d']['median']:.1f} ms")
            else:
                speed = (_rate(r["vlfgl_rays_per_s"]), _rate(r["open3d_rays_per_s"]))
            L.append(f"| {sc['scene']} ({sc['backend']}) | {sc['triangles']:,} | {PENCIL_LABELS.get(r['workload'], r['workload'])} "
                     f"| {speed[0]} | {speed[1]} | {r['ratio_vs_open3d']:.2f} | {_target_cells(r)} | {check} |")
    return L


def _pencils_markdown(res: dict) -> list[str]:
    sec = res.get("pencils")
    if not sec or not (sec.get("scenes") or sec.get("frames")):
        return []
    L = ["## Pencil fields (camera and point-light rays through tile lists around their point)\n",
         "| scene | tris | workload | vlfgl | Open3D | x O3D | target | pass / miss | brute force |",
         "|---|---:|---|---:|---:|---:|---:|---|---:|"]
    L += _pencil_table_rows(sec.get("scenes", []) + sec.get("frames", []))
    L.append("")
    builds = [sc for sc in sec.get("scenes", []) if "rows" in sc]
    if builds:
        L.append("Pencil builds: " + "; ".join(
            f"{sc['scene']} ({sc['backend']}): camera {1e3 * sc['camera_pencil_build_s']:.1f} ms, "
            f"light {1e3 * sc['light_pencil_build_s']:.1f} ms" for sc in builds) + "\n")
    return L


def _plot_pencils(res, out, plt):
    sec = res["pencils"]
    groups = [g for g in sec.get("scenes", []) + sec.get("frames", []) if "rows" in g]
    fig, ax = plt.subplots(figsize=(10, 4.5))
    short = {"camera": "camera", "camera_moving": "camera,\nre-tiled", "shadow": "shadow", "frame": "frame",
             "frame_mirrors": "frame,\nmirrors"}
    labels, ratios, targets, colours = [], [], [], []
    for g in groups:
        for r in g["rows"]:
            labels.append(f"{short.get(r['workload'], r['workload'])}\n{g['scene']}")
            ratios.append(r["ratio_vs_open3d"])
            targets.append(r.get("target"))
            colours.append("tab:blue" if g["backend"] == "gl" else "tab:orange")
    xs = np.arange(len(labels))
    bars = ax.bar(xs, ratios, 0.7, color=colours)
    ax.bar([0], [0], color="tab:blue", label="gl tiler")
    ax.bar([0], [0], color="tab:orange", label="cpu tiler")
    ax.legend(fontsize=8, loc="upper right")
    for b, v in zip(bars, ratios):
        ax.text(b.get_x() + b.get_width() / 2, v, f"{v:.2f}", ha="center", va="bottom", fontsize=8)
    for x, tgt in zip(xs, targets):
        if tgt:
            ax.hlines(tgt, x - 0.4, x + 0.4, colors="k", linestyles="dashed", linewidth=1)
    ax.axhline(1.0, color="grey", linewidth=0.8)
    ax.set_xticks(xs)
    ax.set_xticklabels(labels, fontsize=7)
    ax.set_ylabel("Open3D time / vlfgl time")
    ax.set_title("Pencil fields against Open3D on the same rays (dashed: issue #23's targets)")
    fig.tight_layout()
    fig.savefig(out / "pencils.png", dpi=110)
    plt.close(fig)


# -- the multi-hit section ------------------------------------------------------------------------
def _multihit_markdown(res: dict) -> list[str]:
    def rows(sc):
        L = []
        for r in sc["rows"]:
            checks = " | | "
            if r["query"] == "list":
                checks = (f"{r['hits']:,} | {r['mismatches']} of {r['checked']} differ | "
                          f"{100 * r['counts_as_open3d']:.2f}%")
            L.append(f"| {sc['scene']} ({sc['backend']}) | {sc['triangles']:,} | {r['workload']} ({r['rays']:,}) "
                     f"| {r['query']} | {_rate(r['vlfgl_rays_per_s'])} | {_rate(r['open3d_rays_per_s'])} "
                     f"| {r['ratio_vs_open3d']:.2f} | {checks} |")
        return L

    return _scene_table(res.get("multihit"),
                        "## Multi-hit queries (count_intersections / list_intersections, same rays as Open3D)\n",
                        "| scene | tris | rays | query | vlfgl rays/s | Open3D rays/s | x O3D | hits | brute force "
                        "| counts as Open3D's |", "|---|---:|---|---|---:|---:|---:|---:|---:|---:|", rows)


# -- the saved-fields section ---------------------------------------------------------------------
def _persist_markdown(res: dict) -> list[str]:
    def rows(sc):
        return [f"| {sc['scene']} ({sc['backend']}) | {sc['triangles']:,} | {sc['build']['median']:.2f} "
                f"| {sc['save']['median']:.2f} | {1e3 * sc['load_mapped']['median']:.1f} "
                f"| {1e3 * sc['load_whole']['median']:.1f} | {sc['bytes'] / 2**20:.0f} | {sc['build_over_load']:.0f}x "
                f"| {1e3 * sc['first_query_loaded_s']:.0f} / {1e3 * sc['first_query_built_s']:.0f} "
                f"| {'yes' if sc['same_answers'] else '**no**'} |"]

    return _scene_table(res.get("persist"), "## Saved fields (build against load)\n",
                        "| scene | tris | build s | save s | load ms (mmap) | load ms (read whole) | MiB | build / load "
                        "| first camera batch ms: loaded / built | same answers |",
                        "|---|---:|---:|---:|---:|---:|---:|---:|---|---|", rows)


# -- the Dask section -----------------------------------------------------------------------------
def _distributed_markdown(res: dict) -> list[str]:
    r = res.get("distributed")
    if not r:
        return []
    L = [f"## Dask: 2 worker processes x 1 thread against 1 process x {r['cores']} threads\n",
         "| work | in process | on 2 workers | overhead | same answers |", "|---|---:|---:|---:|---|",
         f"| {r['rays']:,} rays through the room, sent from the client in chunks of {r['chunk']:,} "
         f"| {1e3 * r['rays_local']['median']:.0f} ms | {1e3 * r['rays_dask']['median']:.0f} ms "
         f"| {100 * r['rays_overhead']:+.0f}% | {'yes' if r['rays_same'] else '**no**'} |",
         f"| the same rays already on the workers, answers left there | {1e3 * r['rays_local']['median']:.0f} ms "
         f"| {1e3 * r['rays_on_workers']['median']:.0f} ms | {100 * r['rays_on_workers_overhead']:+.0f}% | |",
         f"| {r['frames']} frames of the demo room, 320x240 | {r['frames_local']['median']:.2f} s "
         f"| {r['frames_dask']['median']:.2f} s | {100 * r['frames_overhead']:+.0f}% "
         f"| {'yes' if r['frames_same'] else '**no**'} |", "",
         "| rays a chunk | tasks | seconds |", "|---:|---:|---:|"]
    L += [f"| {x['chunk']:,} | {x['tasks']} | {x['seconds']['median']:.2f} |" for x in r["sweep"]]
    L.append("")
    return L
