"""The static triangles' hierarchy (vlfgl/bvh.py) against the field's own walk, on the
secondary section's rays and on AO rays from a camera's hits, with Open3D beside them.

    python -m bench.bvh_probe [--scene mix_s1|bunny261k|mix|bunny] [--repeats N]

One field, one process: each workload is run with the field routing its batches as it does
(incoherent batches of a static field through the hierarchy) and with the hierarchy turned off
(``VisibilityField._static_alone`` answering False: the sorted walk, as before the hierarchy),
and by Open3D, in turn; the two vlfgl answers must be identical. (At ``4976023`` this file held
a BVH of its own, the probe behind bench/README.md's "A plain BVH on the same rays".)
"""
from __future__ import annotations

import argparse
import time

import numpy as np


def _camera_ao(bs, field):
    """AO rays from the camera's hits as the static section casts them (8 a hit)."""
    from . import workloads

    tris = np.concatenate([m.world_triangles() for m in bs.scene.meshes])
    first = np.concatenate([[0], np.cumsum([len(m.faces) for m in bs.scene.meshes])])
    prim = workloads.primary(bs.camera)
    hits = field.cast_rays(prim.o, prim.d)
    index = np.where(hits.mesh_id >= 0, first[np.maximum(hits.mesh_id, 0)] + hits.prim_id, -1)
    _, ao = workloads.secondary(prim, hits.t, index, tris, bs.light, bs.size)
    return "occlusion", ao.o, ao.d, ao.t_max


def main(argv=None) -> None:
    import vlfgl
    import vlfgl.field

    from .common import log
    from .peers import Open3DEngine
    from .scenes import bunny, bunny_subdivided, mix
    from .secondary import SUN, VIEW, _unit, workloads

    ap = argparse.ArgumentParser(prog="python -m bench.bvh_probe", description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=("mix_s1", "bunny261k", "mix", "bunny"), default="mix_s1")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    make = {"mix_s1": lambda: mix(subdivisions=1), "bunny261k": lambda: bunny_subdivided(2), "mix": mix,
            "bunny": bunny}[args.scene]
    bs = make()
    o3d = Open3DEngine()
    if not o3d.available:
        raise SystemExit(f"bench.bvh_probe needs Open3D: {o3d.why}")
    o3d.build(bs.triangles)
    field = vlfgl.VisibilityField(bs.scene, backend="gl", extra_directions=[-_unit(SUN), _unit(VIEW)], progress=False)
    runs = {"camera AO": _camera_ao(bs, field)}
    runs.update(workloads(bs, field, np.random.default_rng(7)))
    routed = vlfgl.VisibilityField._static_alone
    try:
        for name, (kind, o, d, t_max) in runs.items():
            if kind == "occlusion":
                mine, theirs = (lambda: field.occluded(o, d, t_max=t_max)), (lambda: o3d.occluded(o, d, t_max))
            else:
                mine, theirs = (lambda: field.cast_rays(o, d).t), (lambda: o3d.cast(o, d)["t"])
            modes = {"hierarchy": routed, "walk": lambda self: False}
            answers, times = {}, {k: [] for k in (*modes, "open3d")}
            for k, rule in modes.items():
                vlfgl.VisibilityField._static_alone = rule
                answers[k] = mine()
            theirs()
            for _ in range(args.repeats):
                for k in times:
                    if k in modes:
                        vlfgl.VisibilityField._static_alone = modes[k]
                    t0 = time.perf_counter()
                    (theirs if k == "open3d" else mine)()
                    times[k].append(time.perf_counter() - t0)
            vlfgl.VisibilityField._static_alone = routed
            med = {k: float(np.median(v)) for k, v in times.items()}
            same = np.array_equal(answers["hierarchy"], answers["walk"], equal_nan=True)
            log(f"  {bs.name} {name} ({len(o)} rays): " + ", ".join(
                f"{k} {1e3 * m:.1f} ms ({med['open3d'] / m:.2f}x Open3D)" for k, m in med.items())
                + f"; hierarchy / walk {med['hierarchy'] / med['walk']:.3f}; answers "
                + ("identical" if same else "DIFFER"))
            if not same:
                raise SystemExit(f"{name}: the hierarchy and the walk answer differently")
    finally:
        vlfgl.VisibilityField._static_alone = routed
        log(f"  the hierarchy: {field.stats()['bvh_bytes'] / 2**20:.1f} MiB, built in "
            f"{field.stats()['bvh_seconds']:.2f} s")
        field.close()
        o3d.close()


if __name__ == "__main__":
    main()
