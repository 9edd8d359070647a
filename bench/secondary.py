"""Secondary rays: origins scattered over a scene's surfaces, against Open3D on the same rays.

Per scene, SECONDARY_POINTS points sampled over the surfaces (area-weighted), each lifted off its
surface along the normal by OFFSET of the scene's diagonal on the side facing the sun, and:

- ``sun``: occlusion toward a directional light whose direction the field stores
  (``extra_directions``), no t_max; ``sun_unstored``: the same toward a direction it does not;
- ``ortho``: a 640x480 orthographic view along a stored direction (closest hit);
- ``ao_stored``: occlusion along stored directions on the normal's side, drawn as
  ``render(..., ao_directions="field")`` draws them, reach AO_REACH of the diagonal;
- ``ao_random``: the same with cosine-weighted random directions;
- ``bounce``: closest hit along the random directions (a diffuse bounce).

Each workload: vlfgl and Open3D turn about, median of cfg.repeats; a subset of every workload
checked against float64 brute force (vlfgl.bruteforce).
"""
from __future__ import annotations

import time

import numpy as np

from .common import each_scene, log, turn_about
from .peers import Open3DEngine
from .scenes import bunny_subdivided, mix

SECONDARY_POINTS = 300_000
OFFSET = 1e-5               # of the diagonal, off the surface
AO_REACH = 0.1              # of the diagonal
CHECKED_RAYS = 1000         # rays a workload checked against brute force
SUN = np.array([-0.35, -1.0, -0.25])
UNSTORED_SUN = np.array([0.55, -1.0, 0.1])
VIEW = np.array([0.3, -0.6, -0.75])
WORKLOADS = ("sun", "sun_unstored", "ortho", "ao_stored", "ao_random", "bounce")
TARGETS = {"sun": 1.5, "ortho": 1.5, "ao_stored": 1.5, "bounce": 0.6, "ao_random": 0.6}


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def surface_points(tris, n, rng):
    """n area-weighted points on the triangles and their unit normals."""
    area = 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    k = rng.choice(len(tris), n, p=area / area.sum())
    w = rng.dirichlet([1.0, 1.0, 1.0], n)
    p = np.einsum("ij,ijk->ik", w, tris[k])
    nrm = np.cross(tris[k, 1] - tris[k, 0], tris[k, 2] - tris[k, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    return p, nrm


def workloads(bs, field, rng, n=SECONDARY_POINTS):
    """{name: (kind "closest" | "occlusion", o, d, t_max)} of the scene's secondary rays."""
    from vlfgl.camera import OrthographicCamera
    from vlfgl.rendering import cosine_hemisphere, stored_cosine_directions

    scene = bs.scene
    tris = np.concatenate([m.world_triangles() for m in scene.meshes])
    diag = bs.size
    sun, other = _unit(SUN), _unit(UNSTORED_SUN)
    p, nrm = surface_points(tris, n, rng)
    nrm[(nrm @ -sun) < 0] *= -1          # the side facing the sun, as a renderer offsets
    o = p + nrm * (OFFSET * diag)
    cam = OrthographicCamera.frame_bounds(scene.bounds(), -_unit(VIEW), 640, 480)
    oc, dc = cam.generate_rays()
    rand = cosine_hemisphere(nrm, 1, rng)
    stored = stored_cosine_directions(nrm, 1, rng, field.directions)
    inf = np.full(n, np.inf)
    return dict(zip(WORKLOADS, (
        ("occlusion", o, np.ascontiguousarray(np.broadcast_to(-sun, o.shape)), inf),
        ("occlusion", o, np.ascontiguousarray(np.broadcast_to(-other, o.shape)), inf),
        ("closest", oc, dc, np.full(len(oc), np.inf)),
        ("occlusion", o, stored, np.full(n, AO_REACH * diag)),
        ("occlusion", o, rand, np.full(n, AO_REACH * diag)),
        ("closest", o, rand, inf),
    )))


def _check(scene, kind, o, d, t_max, answer, rng):
    """Rays of a workload whose answer differs from float64 brute force (hit/miss and t)."""
    from vlfgl.bruteforce import cast_rays_bruteforce

    idx = rng.choice(len(o), min(CHECKED_RAYS, len(o)), replace=False)
    ref = cast_rays_bruteforce(scene, o[idx], d[idx], 0.0, t_max[idx])
    if kind == "occlusion":
        return int(np.count_nonzero(answer[idx] != np.isfinite(ref.t))), len(idx)
    t = answer[idx]
    fa, fb = np.isfinite(t), np.isfinite(ref.t)
    both = fa & fb
    bad = (fa != fb)
    bad[both] = np.abs(t[both] - ref.t[both]) > 1e-9 * np.maximum(np.abs(ref.t[both]), 1e-300)
    return int(bad.sum()), len(idx)


def bench_scene(bs, cfg, backend: str) -> dict:
    import vlfgl

    rng = np.random.default_rng(7)
    t0 = time.perf_counter()
    field = vlfgl.VisibilityField(bs.scene, backend=backend, extra_directions=[-_unit(SUN), _unit(VIEW)])
    build = time.perf_counter() - t0
    o3d = Open3DEngine()
    if not o3d.available:
        field.close()
        return {"scene": bs.name, "error": o3d.why}
    o3d_build = o3d.build(bs.triangles)
    rows = []
    for name, (kind, o, d, t_max) in workloads(bs, field, rng).items():
        if kind == "occlusion":
            mine = lambda: field.occluded(o, d, t_max=t_max)      # noqa: E731
            theirs = lambda: o3d.occluded(o, d, t_max)           # noqa: E731
        else:
            mine = lambda: field.cast_rays(o, d).t               # noqa: E731
            theirs = lambda: o3d.cast(o, d)["t"]                 # noqa: E731
        sv, so, answer = turn_about(mine, theirs, cfg.repeats)
        bad, checked = _check(bs.scene, kind, o, d, t_max, answer, rng)
        row = {"workload": name, "kind": kind, "rays": int(len(o)), "vlfgl": sv, "open3d": so,
               "vlfgl_rays_per_s": len(o) / sv["median"], "open3d_rays_per_s": len(o) / so["median"],
               "ratio_vs_open3d": so["median"] / sv["median"], "target": TARGETS.get(name),
               "checked": checked, "mismatches": bad}
        log(f"  {bs.name} {name}: vlfgl {1e3 * sv['median']:.1f} ms, Open3D {1e3 * so['median']:.1f} ms, "
            f"{row['ratio_vs_open3d']:.2f}x; brute force: {bad} of {checked} differ")
        rows.append(row)
    stats = field.stats()
    field.close()
    o3d.close()
    return {"scene": bs.name, "triangles": bs.n_triangles, "backend": backend, "build_s": build,
            "open3d_build_s": o3d_build, "directions": stats["directions"], "resolution": stats["resolution"],
            "rows": rows}


def secondary(cfg) -> dict:
    scenes = [lambda: mix(subdivisions=1), lambda: bunny_subdivided(2)]
    if cfg.quick:
        scenes = [lambda: mix(subdivisions=0)]
    backend = cfg.backends[0]
    rows = each_scene(scenes, lambda bs: bench_scene(bs, cfg, backend),
                      lambda bs: f"secondary rays: {bs.name} ({bs.n_triangles} triangles), {SECONDARY_POINTS} "
                                 f"surface points, backend {backend}")
    return {"points": SECONDARY_POINTS, "scenes": rows}
