"""Pencil fields (issue #23): the camera's rays and a point light's shadow rays through pencils
(VisibilityField.pencil), against Open3D on the same rays, and whole frames of the demo room.

Per scene (the bench's room with its instanced sphere; the demo room with its two orbiters), per
backend, 640x480:

- ``camera``: the camera's rays through its pencil (closest hit), the pencil built once;
- ``camera_moving``: the same with the pencil re-tiled before every query (``move``: a camera
  that moves every frame), the re-tiling timed with the query;
- ``shadow``: from every camera hit (lifted off its surface by OFFSET of the diagonal) to the
  point light, through the light's cube pencil (occlusion of the segment);
- the pencils' build times;
- ``frame`` (the demo room): animate the movers + field.update() + render() (primary rays,
  shadows, shading; render keeps both pencils on the field) against animate + a new
  RaycastingScene of every triangle + the same render() through Open3D's rays
  (``Open3DRays``: the same shading code, only the rays differ); ``frame_mirrors``: the same
  with the demo's two mirror bounces.

vlfgl and Open3D turn about, medians of cfg.repeats; CHECKED_RAYS rays of every ray workload are
checked against float64 brute force (vlfgl.bruteforce), the two frames' images compared.
"""
from __future__ import annotations

import math
import time

import numpy as np

from .common import log, turn_about
from .scenes import room, world_meshes

OFFSET = 1e-4               # of the diagonal: shadow rays leave their hit lifted off the surface
CHECKED_RAYS = 1000
TARGETS = {"camera": 2.0, "camera_moving": 1.0, "shadow": 2.0, "frame": 1.0}


class Open3DRays:
    """Open3D's RaycastingScene (peers.Open3DEngine) behind the two queries render() asks of a
    field (cast_rays, occluded) over every triangle of a vlfgl Scene at its current poses;
    rebuild() makes a new RaycastingScene (what a frame with moving objects costs there)."""

    def __init__(self, scene):
        from .peers import Open3DEngine

        self.scene = scene
        self._engine = Open3DEngine()
        self.rebuild()

    def rebuild(self) -> None:
        meshes = world_meshes(self.scene)
        # the merged faces' order is the meshes' (scenes.merged): a hit's face names its mesh
        counts = [len(f) for _, f in meshes]
        self._mesh_of = np.repeat(np.arange(len(meshes)), counts)
        self._prim_of = np.concatenate([np.arange(k) for k in counts])
        self._engine.build(meshes)

    def cast_rays(self, origins, directions, *, t_min=0.0, t_max=np.inf):
        """RayHits of the nearest hits in [t_min, t_max] (the window's start by moving the
        origins along the rays, its end by dropping farther hits)."""
        from vlfgl.hits import RayHits

        o, d = np.asarray(origins, np.float64), np.asarray(directions, np.float64)
        lo = np.broadcast_to(np.asarray(t_min, np.float64), (len(o),))
        hi = np.broadcast_to(np.asarray(t_max, np.float64), (len(o),))
        r = self._engine.cast(o + d * lo[:, None], d)
        t = r["t"] + lo
        hit = np.isfinite(t) & (t <= hi)
        t[~hit] = np.inf
        k = np.where(hit, r["tri"], 0)
        return RayHits(t=t, mesh_id=np.where(hit, self._mesh_of[k], -1), prim_id=np.where(hit, self._prim_of[k], -1),
                       uv=np.where(hit[:, None], r["uv"].astype(np.float64), 0.0),
                       normal=np.where(hit[:, None], r["normal"].astype(np.float64), 0.0))

    def occluded(self, origins, directions, *, t_min=0.0, t_max=np.inf):
        o, d = np.asarray(origins, np.float64), np.asarray(directions, np.float64)
        lo = np.broadcast_to(np.asarray(t_min, np.float64), (len(o),))
        hi = np.broadcast_to(np.asarray(t_max, np.float64), (len(o),))
        return self._engine.occluded(o + d * lo[:, None], d, t_max=hi - lo)


def _vlfgl_camera(bs):
    from vlfgl.camera import Camera

    return Camera(math.radians(bs.camera.yfov_deg), bs.camera.width, bs.camera.height, pose=bs.camera.pose())


def _mismatches(scene, o, d, t_min, t_max, answer, kind, rng):
    """(rays whose answer differs from float64 brute force, rays checked): hit / miss for an
    occlusion, hit / miss and t (to 1e-9) for a closest hit."""
    from vlfgl.bruteforce import cast_rays_bruteforce

    idx = rng.choice(len(o), min(CHECKED_RAYS, len(o)), replace=False)
    lo = np.broadcast_to(np.asarray(t_min, float), (len(o),))[idx]
    hi = np.broadcast_to(np.asarray(t_max, float), (len(o),))[idx]
    ref = cast_rays_bruteforce(scene, o[idx], d[idx], lo, hi)
    if kind == "occlusion":
        return int(np.count_nonzero(answer[idx] != np.isfinite(ref.t))), len(idx)
    t = answer[idx]
    fa, fb = np.isfinite(t), np.isfinite(ref.t)
    bad = fa != fb
    both = fa & fb
    bad[both] = np.abs(t[both] - ref.t[both]) > 1e-9 * np.abs(ref.t[both])
    return int(bad.sum()), len(idx)


def _row(name, kind, n, sv, so, checked=None, bad=None, extra=None):
    row = {"workload": name, "kind": kind, "rays": int(n), "vlfgl": sv, "open3d": so,
           "vlfgl_rays_per_s": n / sv["median"], "open3d_rays_per_s": n / so["median"],
           "ratio_vs_open3d": so["median"] / sv["median"], "target": TARGETS.get(name),
           "checked": checked, "mismatches": bad, **(extra or {})}
    log(f"  {name}: vlfgl {1e3 * sv['median']:.1f} ms, Open3D {1e3 * so['median']:.1f} ms, "
        f"{row['ratio_vs_open3d']:.2f}x" + ("" if checked is None else f"; brute force: {bad} of {checked} differ"))
    return row


def ray_rows(bs, backend, cfg) -> dict:
    """The camera, moving-camera and shadow workloads of one scene and backend."""
    import vlfgl

    from .peers import Open3DEngine

    rng = np.random.default_rng(3)
    scene = bs.scene
    t0 = time.perf_counter()
    field = vlfgl.VisibilityField(scene, backend=backend)
    build = time.perf_counter() - t0
    o3d = Open3DEngine()
    if not o3d.available:
        field.close()
        return {"scene": bs.name, "backend": backend, "error": o3d.why}
    o3d.build(bs.triangles)
    cam = _vlfgl_camera(bs)
    o, d = cam.generate_rays()
    rows = []
    t0 = time.perf_counter()
    view = field.pencil(frustum=cam)
    camera_build = time.perf_counter() - t0
    sv, so, h = turn_about(lambda: view.cast_rays(d), lambda: o3d.cast(o, d), cfg.repeats)
    bad, checked = _mismatches(scene, o, d, 0.0, np.inf, h.t, "closest", rng)
    rows.append(_row("camera", "closest", len(o), sv, so, checked, bad, {"entries": view.stats()["entries"]}))

    # a moving camera: re-tiled around the camera's new pose before every query (the poses
    # cycle through a small orbit, so that every call re-tiles)
    poses = []
    for k in range(4):
        p = cam.pose.copy()
        a = 0.02 * (k + 1)
        c, s = math.cos(a), math.sin(a)
        p[:3, :3] = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ p[:3, :3]
        poses.append(p)
    moving = [vlfgl.Camera(cam.yfov, cam.width, cam.height, pose=p) for p in poses]
    rays_of = [m.generate_rays() for m in moving]
    turn = [0]

    def mine_moving():
        k = turn[0] % len(moving)
        turn[0] += 1
        view.move(moving[k])
        return view.cast_rays(rays_of[k][1])

    def theirs_moving():
        k = (turn[0] - 1) % len(moving)
        return o3d.cast(*rays_of[k])

    sv, so, h = turn_about(mine_moving, theirs_moving, cfg.repeats)
    k = (turn[0] - 1) % len(moving)
    bad, checked = _mismatches(scene, rays_of[k][0], rays_of[k][1], 0.0, np.inf, h.t, "closest", rng)
    rows.append(_row("camera_moving", "closest", len(o), sv, so, checked, bad,
                     {"rebuild_s": view.stats()["build_seconds"]}))
    view.move(cam)

    hits = view.cast_rays(d)
    hit = np.isfinite(hits.t)
    p = o[hit] + hits.t[hit, None] * d[hit]
    nrm = hits.normal[hit] * np.where(np.einsum("ij,ij->i", hits.normal[hit], d[hit]) > 0, -1.0, 1.0)[:, None]
    start = p + nrm * (OFFSET * bs.size)
    light = np.asarray(bs.light, np.float64)
    t0 = time.perf_counter()
    lamp = field.pencil(light)
    light_build = time.perf_counter() - t0
    to_light = light - start
    sv, so, occ = turn_about(lambda: lamp.occluded(start), lambda: o3d.occluded(start, to_light, t_max=1.0), cfg.repeats)
    # the pencil's own rays (from the light back to each point) against brute force
    bad, checked = _mismatches(scene, np.broadcast_to(light, start.shape).copy(), start - light, 0.0, 1.0, occ,
                               "occlusion", rng)
    rows.append(_row("shadow", "occlusion", len(start), sv, so, checked, bad, {"entries": lamp.stats()["entries"]}))
    stats = field.stats()
    field.close()
    o3d.close()
    return {"scene": bs.name, "triangles": bs.n_triangles, "backend": backend, "field_build_s": build,
            "camera_pencil_build_s": camera_build, "light_pencil_build_s": light_build,
            "gl_renderer": stats.get("gl_renderer"), "rows": rows}


def frame_rows(backend, cfg) -> dict:
    """Whole 640x480 frames of the demo room: vlfgl (update + render through its pencils)
    against Open3D (a new RaycastingScene + the same render through its rays)."""
    import vlfgl
    from vlfgl.builtin import demo_camera, demo_lights, demo_scene

    scene, dyn, animate = demo_scene()
    field = vlfgl.VisibilityField(scene, backend=backend)
    rays = Open3DRays(scene)
    cam = demo_camera(cfg.width, cfg.height)
    lights = demo_lights()
    rows = []
    for name, reflections in (("frame", 0), ("frame_mirrors", 2)):
        frame = [0]
        images = {}

        def mine():
            animate(scene, frame[0], 24)
            field.update()
            images["vlfgl"] = vlfgl.render(field, cam, lights=lights, reflections=reflections)
            return images["vlfgl"]

        def theirs():
            animate(scene, frame[0], 24)
            frame[0] += 1
            rays.rebuild()
            images["open3d"] = vlfgl.render(rays, cam, lights=lights, reflections=reflections)
            return images["open3d"]

        sv, so, _ = turn_about(mine, theirs, cfg.repeats)
        a, b = images["vlfgl"], images["open3d"]
        same_mesh = float(np.mean(a.mesh_id == b.mesh_id))
        rows.append(_row(name, "frame", cam.width * cam.height, sv, so,
                         extra={"reflections": reflections, "pixels_same_mesh": same_mesh,
                                "vlfgl_timings": a.timings, "open3d_timings": b.timings}))
    stats = field.stats()
    field.close()
    return {"scene": "demo room", "triangles": int(sum(len(m.faces) for m in scene.meshes)), "backend": backend,
            "kept_pencils": stats["kept_pencils"], "rows": rows}


def pencils(cfg) -> dict:
    out = {"scenes": [], "frames": []}
    for backend in cfg.backends:
        bs = room()
        log(f"pencils: {bs.name} ({bs.n_triangles} triangles), backend {backend}")
        try:
            out["scenes"].append(ray_rows(bs, backend, cfg))
        except Exception as e:  # noqa: BLE001
            out["scenes"].append({"scene": bs.name, "backend": backend, "error": f"{type(e).__name__}: {e}"})
            log(f"  FAILED {out['scenes'][-1]['error']}")
        log(f"pencils: the demo room's frames, backend {backend}")
        try:
            out["frames"].append(frame_rows(backend, cfg))
        except Exception as e:  # noqa: BLE001
            out["frames"].append({"scene": "demo room", "backend": backend, "error": f"{type(e).__name__}: {e}"})
            log(f"  FAILED {out['frames'][-1]['error']}")
    return out
