"""Multi-hit queries against Open3D on the same rays: count_intersections and list_intersections.

Per scene (the bench's room and the 16k bunny): the camera's 640x480 rays, and MULTIHIT_RAYS rays
from all around the scene through random points of its bounds (every ray crosses it whole). For
each query vlfgl (the field's own, every face the watertight test hits) and Open3D turn about,
median of cfg.repeats; CHECKED_RAYS rays of every workload compared with brute force over every
triangle (vlfgl.bruteforce.list_intersections_bruteforce: the same hits, t and ids, to the bit),
and the counts compared with Open3D's after merging the faces around an edge or vertex a ray
passes through (Intersections.merge_coincident: Open3D counts those once).
"""
from __future__ import annotations

import numpy as np

from .common import each_scene, log, turn_about
from .peers import Open3DEngine
from .scenes import bunny, room

MULTIHIT_RAYS = 300_000
CHECKED_RAYS = 1000


def _through_rays(bs, n, rng):
    """n rays from a sphere around the scene (twice its diagonal) through random points of its
    bounds, unit directions."""
    lo, hi = bs.scene.bounds()
    c, diag = 0.5 * (lo + hi), bs.size
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    target = rng.uniform(lo, hi, (n, 3))
    o = c + d * diag
    d = target - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def _check(bs, field, o, d, rng):
    """(rays whose lists differ from brute force, rays checked)."""
    from vlfgl.bruteforce import list_intersections_bruteforce

    idx = rng.choice(len(o), min(CHECKED_RAYS, len(o)), replace=False)
    got = field.list_intersections(o[idx], d[idx])
    want = list_intersections_bruteforce(bs.scene, o[idx], d[idx])
    bad = np.diff(got.ray_splits) != np.diff(want.ray_splits)
    if not bad.any():
        differs = (got.t != want.t) | (got.mesh_id != want.mesh_id) | (got.prim_id != want.prim_id)
        bad[np.unique(got.ray_ids[differs])] = True
    return int(bad.sum()), len(idx)


def bench_scene(bs, cfg, backend: str) -> dict:
    import open3d as o3c

    import vlfgl
    from vlfgl.field import COINCIDENT_REL

    rng = np.random.default_rng(11)
    field = vlfgl.VisibilityField(bs.scene, backend=backend)
    o3d = Open3DEngine()
    if not o3d.available:
        field.close()
        return {"scene": bs.name, "error": o3d.why}
    o3d.build(bs.triangles)
    rows = []
    scale = float(np.max(np.abs(bs.scene.bounds())))
    for name, (o, d) in {"camera": bs.camera.rays(), "through": _through_rays(bs, MULTIHIT_RAYS, rng)}.items():
        rays = o3c.core.Tensor(np.hstack([o, d]).astype(np.float32))
        for query in ("count", "list"):
            if query == "count":
                mine = lambda: field.count_intersections(o, d)                    # noqa: E731
                theirs = lambda: o3d.scene.count_intersections(rays).numpy()       # noqa: E731
            else:
                mine = lambda: field.list_intersections(o, d)                     # noqa: E731
                theirs = lambda: o3d.scene.list_intersections(rays)                # noqa: E731
            sv, so, answer = turn_about(mine, theirs, cfg.repeats)
            row = {"workload": name, "query": query, "rays": int(len(o)), "vlfgl": sv, "open3d": so,
                   "vlfgl_rays_per_s": len(o) / sv["median"], "open3d_rays_per_s": len(o) / so["median"],
                   "ratio_vs_open3d": so["median"] / sv["median"]}
            if query == "list":
                row["hits"] = int(len(answer))
                row["mismatches"], row["checked"] = _check(bs, field, o, d, rng)
                merged = np.diff(answer.merge_coincident(COINCIDENT_REL * scale).ray_splits)
                row["counts_as_open3d"] = float(np.mean(merged == o3d.scene.count_intersections(rays).numpy()))
                log(f"  {bs.name} {name} {query}: vlfgl {1e3 * sv['median']:.1f} ms, Open3D {1e3 * so['median']:.1f} ms,"
                    f" {row['ratio_vs_open3d']:.2f}x; {row['hits']} hits; brute force: {row['mismatches']} of "
                    f"{row['checked']} rays differ; merged counts equal Open3D's on {100 * row['counts_as_open3d']:.2f}%")
            else:
                log(f"  {bs.name} {name} {query}: vlfgl {1e3 * sv['median']:.1f} ms, Open3D {1e3 * so['median']:.1f} ms,"
                    f" {row['ratio_vs_open3d']:.2f}x")
            rows.append(row)
    field.close()
    o3d.close()
    return {"scene": bs.name, "triangles": bs.n_triangles, "backend": backend, "rows": rows}


def multihit(cfg) -> dict:
    backend = cfg.backends[0]
    scenes = each_scene((room, bunny), lambda bs: bench_scene(bs, cfg, backend),
                        lambda bs: f"multi-hit: {bs.name} ({bs.n_triangles} triangles), backend {backend}")
    return {"rays": MULTIHIT_RAYS, "scenes": scenes}
