"""Dynamic meshes: after any sequence of set_pose + update() the field is exact (both backends)."""
import gc
import tracemalloc

import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
from vlfgl.field import extra_auto_resolution
from support.oracle import Snapshot, assert_exact
from support.rays import aimed_rays, random_directions, random_rays
from support.scenes import pose, soup, translate

LEVEL, RES = 2, 24


@pytest.fixture(params=["instanced", "retile"])
def movers(request):
    """Both ways a field holds rigid movers: instances of their own fields, or re-tiled."""
    return request.param


def _rays_for(scene, rng, n=1500, movers=()):
    """Random rays over the whole scene plus rays aimed at the movers' vertices and centroids."""
    snap = Snapshot(scene)
    o, d = random_rays(snap.tris, n, rng)
    parts_o, parts_d = [o], [d]
    for mid in movers:
        tris = scene.mesh(mid).world_triangles()
        pts = np.concatenate([tris.reshape(-1, 3), tris.mean(axis=1)])
        pts = pts[rng.choice(len(pts), min(len(pts), n // 3), replace=False)]
        ao, ad = aimed_rays(pts, tris, rng, dist=(0.5, 3.0))
        parts_o.append(ao)
        parts_d.append(ad)
    return snap, np.concatenate(parts_o), np.concatenate(parts_d)


def _check(field, scene, rng, label, movers=(), n=1500):
    snap, o, d = _rays_for(scene, rng, n, movers)
    assert_exact(field, snap, o, d, label=label)


def _static_plus_movers():
    scene = vlfgl.Scene()
    scene.add(soup(80, 40), name="soup")                                   # in [0, 1]^3 roughly
    floor = tc.box(extents=(12.0, 12.0, 0.2))
    scene.add(floor, pose=translate((3.0, 0.0, -1.0)), name="floor")
    ball = scene.add(tc.icosphere(subdivisions=2, radius=0.3), dynamic=True,
                     pose=translate((4.0, 0.0, 0.5)), name="ball")
    crate = scene.add(tc.box(extents=(0.4, 0.6, 0.3)), dynamic=True,
                      pose=translate((6.0, 2.0, 0.5)), name="crate")
    return scene, ball, crate


def _down_ray(point):
    """A ray straight down (-z) through ``point`` from 5 units above it."""
    p = np.asarray(point, float)
    return (p + [0.0, 0.0, 5.0])[None], np.array([[0.0, 0.0, -1.0]])


def test_rays_along_an_extra_direction_among_movers(backend, movers):
    """Shadow rays along an extra direction (through its own finer grid) from points scattered
    over every surface, static and moving, their opposites, and rays leaning just off it (which
    walk the static grid), before and after the movers move: exact."""
    scene, ball, crate = _static_plus_movers()
    sun = np.array([0.3, -0.4, 1.0])
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers,
                                  extra_directions=[sun])
    assert field.extra_resolution == extra_auto_resolution(RES) > RES
    assert field.stats()["extra_resolution"] == field.extra_resolution
    assert field.stats()["extra_entries"] > 0
    rng = np.random.default_rng(23)
    for step in range(2):
        if step:
            scene.set_pose(ball, translate((4.4, 0.3, 0.1)))
            scene.set_pose(crate, pose((0.2, 1.0, 0.3), 0.7, (5.0, 1.0, 0.4)))
            field.update()
        snap = Snapshot(scene)
        tris = snap.tris
        k = rng.integers(0, len(tris), 2500)
        o = np.einsum("ij,ijk->ik", rng.dirichlet([1.0, 1.0, 1.0], 2500), tris[k])
        d = sun * rng.choice([-1.0, 1.0], (len(o), 1)) * rng.uniform(0.5, 2.0, (len(o), 1))
        leaning = d + rng.normal(size=d.shape) * 1e-4 * np.linalg.norm(d, axis=1, keepdims=True)
        for label, dd in (("along", d), ("leaning", leaning)):
            assert_exact(field, snap, o, dd, t_min=1e-9, label=f"step {step} {label}")
            assert_exact(field, snap, o, dd, t_max=0.3, label=f"step {step} {label} short")


def test_moves_are_exact_and_generation_steps_by_one(backend, movers):
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(1)
    g = field.generation
    assert isinstance(g, int)
    _check(field, scene, rng, "initial", (ball, crate))
    path = [(4.0, 0.0, 0.5), (4.6, 0.0, 0.5), (5.5, -1.0, 0.6), (7.0, -2.5, 0.5), (2.5, 3.0, 1.5),
            (4.0, 0.0, 0.5)]
    old = path[0]
    for k, new in enumerate(path[1:]):
        scene.set_pose(ball, pose((1, 1, 0), 0.5 * k, new))
        scene.set_pose(crate, pose((0, 0, 1), -0.4 * k, (6.0 - 0.3 * k, 2.0, 0.5)))
        field.update()
        assert field.generation == g + k + 1, "generation must step by exactly one per update()"
        _check(field, scene, rng, f"move {k}", (ball, crate))
        # a ray down through the old centre no longer meets the ball; one through the new does
        o, d = _down_ray(old)
        h = field.cast_rays(o, d)
        if np.linalg.norm(np.subtract(new, old)[:2]) > 0.7:
            assert h.mesh_id[0] != ball, f"move {k}: the ball is still hit where it was ({old})"
        o, d = _down_ray(new)
        h = field.cast_rays(o, d)
        assert h.mesh_id[0] == ball, f"move {k}: the ball is not hit where it is now ({new})"
        assert field.occluded(o, d, t_max=h.t[0] * (1 + 1e-12))[0]
        assert not field.occluded(o, d, t_max=h.t[0] * (1 - 1e-9))[0]
        old = new


def test_pose_without_update_takes_effect_only_at_update(backend, movers):
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    before = Snapshot(scene)
    rng = np.random.default_rng(2)
    scene.set_pose(ball, translate((1.5, -2.0, 0.5)))
    _, o, d = _rays_for(scene, rng, 1000, (ball,))
    # until update() the field answers for the poses it was built with
    assert_exact(field, before, o, d, label="before update")
    field.update()
    assert_exact(field, scene, o, d, label="after update")


def test_leaving_the_static_bounds_and_coming_back(backend, movers):
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(3)
    size = float(np.linalg.norm(np.subtract(*scene.bounds())))
    far = [(1e3 * size, 0.0, 0.0), (-1e3 * size, 5e2 * size, 2e2 * size), (4.0, 0.0, 0.5),
           (0.0, 0.0, 1e3 * size), (6.0, 2.0, 0.5)]
    for k, p in enumerate(far):
        scene.set_pose(ball, translate(p))
        scene.set_pose(crate, translate(np.multiply(p, -1.0) + [0.5, 0.5, 0.5]))
        field.update()
        _check(field, scene, rng, f"far move {k} to {p}", (ball, crate))
        # rays from near the static scene towards the far mover
        c = np.asarray(p)
        o = rng.uniform(-1, 1, (300, 3))
        ball_pts = scene.mesh(ball).world_triangles().reshape(-1, 3)
        tgt = ball_pts[rng.integers(0, len(ball_pts), 300)]
        assert_exact(field, scene, o, tgt - o, label=f"towards far mover {k}")
        o1, d1 = _down_ray(c)
        assert field.cast_rays(o1, d1).mesh_id[0] == ball


def test_many_small_movers(backend, movers):
    rng = np.random.default_rng(4)
    scene = vlfgl.Scene()
    scene.add(soup(60, 41, scale=4.0))
    tet = (np.array([[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0, 0, 0.2]], float),
           np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]))
    tets = [scene.add(tet, dynamic=True, pose=translate(rng.uniform(0, 4, 3))) for _ in range(50)]
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    for k in range(5):
        for m in tets:
            scene.set_pose(m, pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(-0.5, 4.5, 3)))
        field.update()
        _check(field, scene, rng, f"50 movers, step {k}", tets[::7])


def test_one_mover_with_many_triangles(backend, movers):
    scene = vlfgl.Scene()
    scene.add(tc.box(extents=(3.0, 3.0, 0.1)), pose=translate((0, 0, -1.5)))
    big = scene.add(tc.icosphere(subdivisions=5, radius=1.0), dynamic=True)
    assert len(scene.mesh(big).faces) == 20480
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(5)
    for k, p in enumerate([(0.3, 0.0, 0.0), (-1.0, 0.5, 0.2), (5.0, 5.0, 5.0)]):
        scene.set_pose(big, pose((0, 1, 1), 0.7 * k, p))
        field.update()
        _check(field, scene, rng, f"icosphere(5) step {k}", (big,), n=900)


def test_dynamic_only_scene(backend, movers):
    scene = vlfgl.Scene()
    a = scene.add(tc.icosphere(subdivisions=2), dynamic=True)
    b = scene.add(soup(40, 42), dynamic=True)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(6)
    _check(field, scene, rng, "dynamic only, initial", (a, b))
    for k in range(4):
        scene.set_pose(a, pose((1, 0, 0), k, (k * 2.0, 0, 0)))
        scene.set_pose(b, pose((0, 1, 0), -k, (0, k * 3.0, 1.0)))
        field.update()
        _check(field, scene, rng, f"dynamic only, step {k}", (a, b))


def test_update_without_moves_changes_nothing(backend, movers):
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(7)
    _, o, d = _rays_for(scene, rng, 2000, (ball, crate))
    h0 = field.cast_rays(o, d)
    occ0 = field.occluded(o, d)
    for k in range(3):
        g = field.generation
        field.update()
        assert field.generation == g + 1
        h = field.cast_rays(o, d)
        assert np.array_equal(h.t, h0.t) and np.array_equal(h.mesh_id, h0.mesh_id) \
            and np.array_equal(h.prim_id, h0.prim_id) and np.array_equal(h.uv, h0.uv) \
            and np.array_equal(h.normal, h0.normal)
        assert np.array_equal(field.occluded(o, d), occ0)
    assert_exact(field, scene, o, d, label="after idle updates")


def test_scale_and_shear_poses(backend, movers):
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(8)
    shear = np.eye(4)
    shear[0, 1] = 0.8
    shear[2, 0] = -0.5
    shear[:3, 3] = (4.0, 1.0, 0.5)
    flat = np.diag([3.0, 1e-3, 1.0, 1.0])
    flat[:3, 3] = (5.0, -1.0, 0.5)
    mirror = np.diag([-1.0, 2.0, 0.5, 1.0])
    mirror[:3, 3] = (3.0, 3.0, 0.5)
    for k, m in enumerate([pose((1, 0, 0), 0.3, (4.0, 0.0, 0.5), scale=(2.0, 0.5, 1.0)), shear, flat,
                           mirror, pose((0, 0, 1), 1.0, (6.0, 2.0, 0.5), scale=50.0)]):
        scene.set_pose(ball, m)
        scene.set_pose(crate, m @ translate((0.5, 0.0, 0.0)))
        field.update()
        _check(field, scene, rng, f"affine pose {k}", (ball, crate))


def test_hull_points_span_the_posed_corners_along_every_axis():
    # the dynamic grids are fitted to each mover's cached hull vertices, posed; their extent
    # along any direction must be the posed corners' (the hull of an affine image is the image
    # of the hull), whatever the pose, including faces that leave vertices unused
    rng = np.random.default_rng(21)
    mesh = tc.icosphere(2)
    v = np.concatenate([mesh.vertices, [[40.0, 40.0, 40.0]]])   # an unused, far vertex
    scene = vlfgl.Scene()
    mid = scene.add((v, mesh.faces), dynamic=True)
    shear = np.eye(4)
    shear[0, 1], shear[2, 0], shear[:3, 3] = 0.8, -0.5, (4.0, 1.0, 0.5)
    dirs = random_directions(rng, 200)
    for m in [np.eye(4), shear, pose((1, 0, 0), 0.3, (4.0, 0.0, 0.5), scale=(2.0, 0.5, 1e-3))]:
        scene.set_pose(mid, m)
        corners = scene.mesh(mid).world_triangles().reshape(-1, 3)
        hull = scene.dynamic_hull_points()
        assert len(hull) < len(corners)
        want, got = (corners @ dirs.T).max(axis=0), (hull @ dirs.T).max(axis=0)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(corners).max())


def test_zero_scale_pose_makes_the_mover_unhittable(backend, movers):
    """Re-tiled, a mover squashed to a point has no area and is never hit; held as an
    instance, its pose cannot be inverted: update() refuses it, naming the mesh, and the field
    answers as before."""
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(9)
    squash = np.diag([0.0, 0.0, 0.0, 1.0])
    squash[:3, 3] = (4.0, 0.0, 0.5)
    scene.set_pose(ball, squash)
    if movers == "instanced":
        generation = field.generation
        with pytest.raises(ValueError, match=r"mesh 2 \('ball'\) has a singular pose"):
            field.update()
        assert field.generation == generation
        scene.set_pose(ball, translate((4.0, 0.0, 0.5)))
        snap_rays = _rays_for(scene, rng, 400, (ball,))
        assert_exact(field, snap_rays[0], snap_rays[1], snap_rays[2], label="after a refused pose")
        return
    field.update()
    o, d = _down_ray((4.0, 0.0, 0.5))
    assert field.cast_rays(o, d).mesh_id[0] != ball
    pts = rng.uniform(-2, 2, (500, 3)) + [4.0, 0.0, 0.5]
    dirs = np.array([4.0, 0.0, 0.5]) - pts
    h = field.cast_rays(pts, dirs)
    assert not np.any(h.mesh_id == ball), "a zero-area (point) mover was hit"
    assert_exact(field, scene, pts, dirs, label="squashed mover")
    scene.set_pose(ball, translate((4.0, 0.0, 0.5)))
    field.update()
    assert field.cast_rays(o, d).mesh_id[0] == ball


def test_static_set_pose_then_update_rebuilds(backend, movers):
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(10)
    g = field.generation
    scene.set_pose(0, pose((0, 1, 0), 0.8, (-3.0, 1.0, 2.0)))      # the static soup moves
    field.update()
    assert field.generation == g + 1
    _check(field, scene, rng, "after a static move", (0, ball))
    tris = scene.mesh(0).world_triangles()
    c = tris.mean(axis=1)[:5]
    o = c + [0.0, 0.0, 10.0]
    h = field.cast_rays(o, c - o)
    assert np.all(np.isfinite(h.t))
    # the old place of the soup is empty now (nothing but the floor under it)
    old = soup(80, 40)[0][soup(80, 40)[1]].mean(axis=1)
    far_from_new = np.min(np.linalg.norm(old[:, None, :2] - tris.reshape(-1, 3)[None, :, :2], axis=2), axis=1) > 1.0
    if far_from_new.any():
        p = old[far_from_new][:3]
        o, d = p + [0, 0, 5.0], np.tile([0, 0, -1.0], (len(p), 1))
        assert not np.any(field.cast_rays(o, d).mesh_id == 0)
    # and again: move the floor, and a mover, in the same update
    scene.set_pose(1, translate((3.0, 0.0, -3.0)))
    scene.set_pose(ball, translate((0.0, 0.0, -2.0)))
    field.update()
    _check(field, scene, rng, "after a second static move", (ball,))


def test_meshes_added_after_the_build(backend, movers):
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(11)
    extra = scene.add(tc.icosphere(subdivisions=1, radius=0.5), dynamic=True, pose=translate((-3, -3, 0.5)))
    field.update()
    _check(field, scene, rng, "dynamic mesh added", (extra, ball))
    wall = scene.add(tc.box(extents=(0.2, 4.0, 4.0)), pose=translate((-5.0, 0.0, 1.0)))
    field.update()
    _check(field, scene, rng, "static mesh added", (extra, wall))


def test_memory_stays_flat_over_300_updates(backend, movers):
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend=backend, movers=movers)
    cycle = [pose((0, 0, 1), 0.3 * k, (4.0 + 0.5 * np.cos(k), 0.5 * np.sin(k), 0.5)) for k in range(10)]
    far = [translate((1e3, 1e3, 0.0)), translate((4.0, 0.0, 0.5))]
    poses = cycle + far
    bytes_at = {}
    o = np.random.default_rng(12).uniform(-1, 6, (200, 3))
    d = random_directions(np.random.default_rng(13), 200)

    def step(k):
        scene.set_pose(ball, poses[k % len(poses)])
        scene.set_pose(crate, poses[(k + 3) % len(poses)] @ translate((1.0, 1.0, 0.0)))
        field.update()
        field.cast_rays(o, d)
        return field.stats()["bytes"]

    for k in range(len(poses)):          # warm up one full cycle (caches, GL buffers)
        bytes_at[k] = step(k)

    def check(k):
        b = step(k)
        assert b == bytes_at[k % len(poses)], (
            f"update {k}: stats()['bytes'] = {b}, {bytes_at[k % len(poses)]} at the same poses before")

    for k in range(len(poses), 180):
        check(k)
    gc.collect()
    tracemalloc.start()                  # (slows every allocation: only over the last 120)
    try:
        base, _ = tracemalloc.get_traced_memory()
        for k in range(180, 300):
            check(k)
        gc.collect()
        now, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert now - base < 1 << 20, f"python memory grew by {(now - base) / 1e6:.2f} MB over 120 updates"


@pytest.mark.parametrize("gl_options", [{}, {"initial_capacity": 16}])
def test_gl_objects_are_released_over_many_updates(gl_options, movers):
    from support.gl import skip_unless_gl

    skip_unless_gl()
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=2, resolution=32, backend="gl", gl_options=gl_options,
                                  movers=movers)
    ctx = field._tiler.ctx
    # what the tiler keeps from pass to pass: the dynamic meshes' pool and the movers' boxes' pool
    def kept_state():
        return [field._tiler._dyn, field._tiler._box_pool]

    held_before = len(_gl_objects_held(kept_state()))
    created = []
    originals = {}
    for name in ("buffer", "vertex_array", "empty_framebuffer", "framebuffer", "texture",
                 "program", "renderbuffer"):
        if hasattr(ctx, name):
            fn = getattr(ctx, name)
            originals[name] = fn

            def wrapper(*a, _fn=fn, _name=name, **k):
                obj = _fn(*a, **k)
                created.append((_name, obj))
                return obj
            setattr(ctx, name, wrapper)
    try:
        for k in range(300):
            # the mover's footprint grows and shrinks (small, huge, far): buffers are resized
            scale = [1.0, 8.0, 0.1, 30.0][k % 4] if k % 50 < 25 else 1.0
            scene.set_pose(ball, pose((0, 0, 1), 0.1 * k, (4.0 + 0.01 * k, 0.0, 0.5), scale=scale))
            field.update()
            field._instance_grid.tiled()    # what the first query walking the instance grid does
    finally:
        for name in originals:
            try:
                delattr(ctx, name)
            except AttributeError:
                setattr(ctx, name, originals[name])
    held = _gl_objects_held(kept_state())
    kept = {id(o) for o in held}
    alive = [(n, o) for n, o in created
             if id(o) not in kept and type(getattr(o, "mglo", None)).__name__ != "InvalidObject"]
    if gl_options:
        assert created, "overflowing passes created no GL object: the test would prove nothing"
    assert len(alive) == 0, (f"{len(alive)} GL objects created during 300 updates are never released "
                             f"(first: {alive[0][0]}); {len(created)} created in all")
    assert len(held) <= max(32, held_before), f"the dynamic state holds {len(held)} GL objects"
    assert all(type(o.mglo).__name__ != "InvalidObject" for o in held), "held objects were released"
    assert field._tiler.reruns >= (1 if gl_options else 0)
    o, d = _rays_for(scene, np.random.default_rng(14), 500, (ball,))[1:]
    assert_exact(field, scene, o, d, label="after 300 updates")


def _gl_objects_held(obj, depth=0, seen=None):
    """Every moderngl object reachable from ``obj`` (dicts, lists, plain objects; a few levels)."""
    seen = set() if seen is None else seen
    out = []
    if obj is None or id(obj) in seen or depth > 4:
        return out
    seen.add(id(obj))
    if hasattr(obj, "mglo") and type(obj).__module__.startswith("moderngl"):
        if type(obj).__name__ not in ("Context", "Program"):
            out.append(obj)
        return out
    if isinstance(obj, dict):
        items = list(obj.values())
    elif isinstance(obj, (list, tuple, set)):
        items = list(obj)
    elif hasattr(obj, "__dict__") and not isinstance(obj, (np.ndarray, type)):
        items = [v for k, v in vars(obj).items() if k != "ctx"]
    else:
        items = []
    for v in items:
        out += _gl_objects_held(v, depth + 1, seen)
    return out


def test_gl_tiler_close_releases_dynamic_buffers():
    from support.gl import skip_unless_gl

    skip_unless_gl()
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend="gl", movers="retile")
    bufs = list(field._tiler._dyn["buffers"].values())
    assert bufs
    field._tiler.close()
    assert all(type(b.mglo).__name__ == "InvalidObject" for b in bufs)


def test_stats_have_the_contract_keys(backend, movers):
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend=backend, movers=movers)
    field.update()
    st = field.stats()
    for key in ("backend", "gl_renderer", "directions", "resolution", "static_entries",
                "dynamic_entries", "bytes", "build_seconds", "update_seconds"):
        assert key in st, f"stats() lacks {key!r}"
    assert st["backend"] == backend and st["directions"] == len(field.directions) == 7
    assert st["resolution"] == 8
    assert st["static_entries"] > 0 and st["bytes"] > 0
    assert st["movers"] == movers
    if movers == "instanced":
        # two movers of two geometries: two bottom-level fields, 24 proxy triangles on top
        assert st["dynamic_entries"] == 0 and st["instances"] == 2 and st["prototypes"] == 2
        assert st["proxy_triangles"] == 24 and st["instance_entries"] > 0
        assert st["prototype_triangles"] == len(scene.mesh(ball).faces) + len(scene.mesh(crate).faces)
        assert st["prototype_bytes"] > 0
    else:
        assert st["dynamic_entries"] > 0 and st["instances"] == 0 and st["prototypes"] == 0
    for part in ("update_pose_seconds", "update_prototype_seconds", "update_retile_seconds",
                 "update_instance_place_seconds"):
        assert 0 <= st[part] <= st["update_seconds"]
    # the instance grid is tiled at the first query that walks it (here: stats() itself)
    assert st["update_instance_tile_seconds"] >= 0
    assert st["build_seconds"] >= 0 and st["update_seconds"] >= 0
    if backend == "gl":
        assert isinstance(st["gl_renderer"], str) and st["gl_renderer"]


def test_movers_with_far_local_coordinates_and_large_scales(backend, movers):
    """float32 on the GPU: local corners at 1e5 brought back by the pose; a tiny mesh scaled 3000x."""
    scene = vlfgl.Scene()
    scene.add(soup(50, 43))
    ico = tc.icosphere(subdivisions=2, radius=0.3)
    a = scene.add((ico.vertices + 1e5, ico.faces), dynamic=True,
                  pose=translate((-1e5 + 0.5, -1e5 + 0.5, -1e5 + 0.5)))
    b = scene.add((ico.vertices * 1e-4, ico.faces), dynamic=True,
                  pose=pose((1, 0, 0), 0.3, (1.5, 0.5, 0.5), scale=3e3))
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(15)
    for k in range(3):
        scene.set_pose(a, translate((-1e5 + 0.5 + 0.3 * k, -1e5 + 0.5, -1e5 + 0.5)))
        field.update()
        _check(field, scene, rng, f"far local coordinates {k}", (a, b), n=600)


def test_rays_at_a_movers_bounding_box(backend, movers):
    from test_exact_static import _box_boundary_rays
    scene = vlfgl.Scene()
    scene.add(tc.icosphere(subdivisions=2, radius=0.5))
    box = tc.box(extents=(0.4, 0.3, 0.2))
    mid = scene.add(box, dynamic=True)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(5)
    for step, offset in enumerate([(0.9, 0.0, 0.0), (3.0, -2.0, 1.0), (0.0, 0.0, 0.45)]):
        scene.set_pose(mid, pose(offset=offset))
        field.update()
        snap = Snapshot(scene)
        lo, hi = box.bounds + np.asarray(offset)
        for distance in (0.3, 1e4):
            o, d = _box_boundary_rays(lo, hi, rng, 400, distance)
            assert_exact(field, snap, o, d, label=f"mover's box, step {step}, from {distance}")


def test_gl_buffers_of_retiled_meshes_go_when_none_is_retiled():
    """Instanced movers need no per-triangle GL buffers; a deforming mesh brings them, and they
    are released at the first update at which no mesh is re-tiled any more."""
    from support.gl import skip_unless_gl

    skip_unless_gl()
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend="gl")
    assert field._tiler._dyn is None
    scene.set_vertices(ball, scene.mesh(ball).vertices * 1.1)
    field.update()
    assert field._tiler._dyn is not None
    scene.set_rigid(ball)
    field.update()
    assert field._tiler._dyn is None
    _check(field, scene, np.random.default_rng(12), "rigid again", (ball, crate), n=400)


def test_gl_tiler_close_releases_the_boxes_pool():
    """The instanced movers' boxes keep their pass's GL objects from update to update; close()
    releases them."""
    from support.gl import skip_unless_gl

    skip_unless_gl()
    scene, ball, crate = _static_plus_movers()
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend="gl", movers="instanced")
    field.update()
    field._instance_grid.tiled()
    held = _gl_objects_held(field._tiler._box_pool)
    assert held
    field._tiler.close()
    assert field._tiler._box_pool is None
    assert all(type(o.mglo).__name__ == "InvalidObject" for o in held)
