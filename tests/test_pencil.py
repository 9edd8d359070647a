"""Pencil fields (pencil.py): tile lists around one point, for the camera's rays and a point
light's shadow rays. Every answer is checked against float64 brute force
(support.oracle.assert_exact), both backends: cube pencils around points outside, inside and a
hair from the geometry, with rays at the cube's face edges and corners and aimed at vertices and
edges; camera pencils on the camera's own rays and on rays outside its view (the field's walk);
movers held as instances and deforming ones, across updates; move(); occluded(points); and
render() with pencils against render() without."""
import math

import numpy as np
import pytest

import vlfgl
from vlfgl._validate import rays_from_one_point
from vlfgl.camera import Camera, OrthographicCamera
from support.oracle import Snapshot, assert_exact, brute
from support.rays import edge_points
from support.scenes import pose, soup

LEVEL, RES = 2, 16


class _FromCentre:
    """A pencil seen through the field's query signature, so that the oracle's compare can
    check it: every ray must leave the pencil's centre."""

    def __init__(self, field, pencil):
        self.p = pencil
        self.movers, self.backend = field.movers, field.backend
        self.directions, self.resolution = field.directions, field.resolution

    def cast_rays(self, origins, directions, t_min=0.0, t_max=np.inf):
        assert np.array_equal(np.asarray(origins), np.broadcast_to(self.p.centre, np.shape(origins)))
        return self.p.cast_rays(directions, t_min, t_max)

    def occluded(self, origins, directions, t_max=np.inf, t_min=0.0):
        # the same rays as cast_rays (occluded(points) asks of the segment c + t (p - c), whose
        # direction rounds otherwise: test_cube_pencil_occluded_points_agree_with_brute_force)
        assert np.array_equal(np.asarray(origins), np.broadcast_to(self.p.centre, np.shape(origins)))
        return self.p._query(*rays_from_one_point(directions, t_min, t_max), True)[5]


def _scene(seed=3, n=600, size=0.25):
    s = vlfgl.Scene()
    s.add(soup(n, seed, size=size))
    return s


def _rays_from(centre, tris, rng, n=3000):
    """Random directions, directions to vertices, edge points and centroids, and the cube
    map's face edges and corners."""
    pts = np.concatenate([tris.reshape(-1, 3), edge_points(tris, rng, 1), tris.mean(axis=1)])
    aimed = pts[rng.choice(len(pts), min(len(pts), n // 2), replace=False)] - centre
    s = (-1.0, 1.0)
    edges = [[a, b, c] for a in s for b in s for c in (-1.0, 0.0, 1.0)] + [[a, 0.0, c] for a in s for c in s] \
        + [[0.0, b, c] for b in s for c in s] + list(np.eye(3)) + list(-np.eye(3))
    # directions a rounding away from the faces' edges
    tilt = np.array(edges[:8]) * (1.0 + np.array([1e-15, -1e-15, 0.0]))
    seam = _seam_directions(centre, tris)
    seam = seam[rng.choice(len(seam), min(len(seam), n // 4), replace=False)] if len(seam) else seam
    d = np.concatenate([aimed, edges, tilt, seam, rng.normal(size=(max(n - len(aimed) - len(seam), 0), 3))])
    return np.broadcast_to(centre, d.shape).copy(), d


def _seam_directions(centre, tris):
    """Directions on the planes between two cube faces (|d_i| = |d_j| >= |d_k|) through the
    points where the triangles' edges cross those planes: rays that meet a triangle on a seam,
    which only the listing of its sliver on one side can catch."""
    out = []
    q = tris - centre
    q2 = np.roll(q, -1, axis=1)
    for i, j in ((0, 1), (0, 2), (1, 2)):
        for sign in (1.0, -1.0):
            fa = q[..., i] - sign * q[..., j]
            fb = q2[..., i] - sign * q2[..., j]
            cross = fa * fb < 0
            w = (fa / np.where(cross, fa - fb, 1.0))[cross]
            p = q[cross] + w[:, None] * (q2[cross] - q[cross])
            p[:, j] = sign * p[:, i]                # exactly on the seam
            k = 3 - i - j
            out.append(p[np.abs(p[:, i]) >= np.abs(p[:, k])])
    return np.concatenate(out)


@pytest.mark.parametrize("where", ["inside", "outside", "hair", "near", "specks"])
def test_cube_pencil_is_exact(backend, where):
    rng = np.random.default_rng({"inside": 1, "outside": 2, "hair": 3, "near": 4, "specks": 5}[where])
    scene = _scene(n=4000, size=0.004) if where == "specks" else _scene()
    tris = scene.meshes[0].world_triangles()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    centre = {"inside": np.array([0.5, 0.45, 0.55]), "outside": np.array([3.0, -2.0, 0.4]),
              "hair": tris[7, 1] + 1e-9 * (tris[7, 1] - tris[7].mean(axis=0)),
              "specks": np.array([0.5, 0.45, 0.55]),
              "near": tris[9].mean(axis=0) + 1e-4 * np.cross(tris[9, 1] - tris[9, 0], tris[9, 2] - tris[9, 0])}[where]
    pencil = field.pencil(centre, resolution=24)
    assert pencil.kind == "cube" and pencil.stats()["entries"] > 0
    o, d = _rays_from(centre, tris, rng)
    snap = Snapshot(scene)
    assert_exact(_FromCentre(field, pencil), snap, o, d, label=where)
    t = pencil.cast_rays(d).t
    fin = np.isfinite(t)
    assert_exact(_FromCentre(field, pencil), snap, o, d, t_min=0.3 * np.where(fin, t, 0.0),
                 t_max=np.where(fin, 0.8 * t, 2.0), label=f"{where} windows")


def test_cube_pencil_occluded_points_agree_with_brute_force(backend):
    """occluded(points): the closed segment from the centre to each point, as brute force sees
    the ray centre + t (p - c), t in [t_min, 1]."""
    rng = np.random.default_rng(5)
    scene = _scene(seed=8, size=0.05)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    centre = np.array([0.4, 0.6, 0.5])
    pencil = field.pencil(centre)
    tris = scene.meshes[0].world_triangles()
    pts = np.concatenate([rng.uniform(-0.5, 1.5, (2000, 3)), tris.reshape(-1, 3)[:500], edge_points(tris, rng)[:500]])
    occ = pencil.occluded(pts)
    t, _, _ = brute(scene, np.broadcast_to(centre, pts.shape), pts - centre, 0.0, 1.0)
    assert np.array_equal(occ, np.isfinite(t))
    assert 0.05 < occ.mean() < 0.95
    part = pencil.occluded(pts, t_min=0.5)
    t, _, _ = brute(scene, np.broadcast_to(centre, pts.shape), pts - centre, 0.5, 1.0)
    assert np.array_equal(part, np.isfinite(t))


def _camera(eye, target, width=96, height=64):
    return Camera.look_at(eye, target, yfov=math.radians(55.0), width=width, height=height)


def test_camera_pencil_is_exact_inside_and_outside_its_view(backend):
    """The camera's rays (pixel centres and jittered samples) go through the pencil; rays
    outside its view (behind the camera too) through the field's walk: all exact."""
    rng = np.random.default_rng(7)
    scene = _scene(seed=4)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    cam = _camera([0.5, 0.4, 3.0], [0.5, 0.5, 0.5])
    pencil = field.pencil(frustum=cam)
    assert pencil.kind == "camera"
    o, d = cam.generate_rays()
    o2, d2 = cam.generate_rays(subpixel=rng.uniform(0.0, 1.0, (cam.width * cam.height, 2)))
    _, d3 = _rays_from(cam.position, scene.meshes[0].world_triangles(), rng, n=2000)
    d_all = np.concatenate([d, d2, d3])
    o_all = np.broadcast_to(cam.position, d_all.shape).copy()
    snap = Snapshot(scene)
    adapter = _FromCentre(field, pencil)
    assert_exact(adapter, snap, o_all, d_all, label="camera")
    lo, hi = cam.ray_window(d)
    assert_exact(adapter, snap, o, d, t_min=lo, t_max=hi, label="camera window")
    pencil.cast_rays(d)
    assert pencil._rays_outside == 0, "a camera ray fell outside its own pencil"
    pencil.cast_rays(d3)
    assert pencil._rays_outside > 0


def _movers_scene():
    s = _scene(seed=6, n=300)
    import trimesh.creation as tc

    ball = tc.icosphere(2, radius=0.2)
    box = tc.box((0.3, 0.2, 0.25))
    ids = [s.add(ball, dynamic=True, pose=pose(offset=(0.2, 0.3, 0.4))),
           s.add(box, dynamic=True, pose=pose((1, 1, 0), 0.7, offset=(0.8, 0.6, 0.3))),
           s.add(ball, dynamic=True, pose=pose(offset=(0.6, 0.9, 0.7), scale=(1.0, 0.4, 2.0)))]
    return s, ids


def test_pencils_follow_the_movers_across_updates(backend):
    """Instanced movers (through the origin map) and a deforming one (the pencil's stamped
    dynamic lists), both kinds of pencil, over three updates; then move()."""
    rng = np.random.default_rng(9)
    scene, ids = _movers_scene()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    light = field.pencil(np.array([0.5, 1.6, 0.5]), resolution=16)
    cam = _camera([0.5, 0.5, 2.5], [0.5, 0.5, 0.5], 64, 48)
    view = field.pencil(frustum=cam)
    for step in range(3):
        if step:
            scene.set_pose(ids[0], pose(offset=rng.uniform(0.0, 1.0, 3)))
            scene.set_pose(ids[1], pose(rng.normal(size=3), rng.uniform(0, 6), offset=rng.uniform(0.0, 1.0, 3)))
            if step == 2:
                # the third mover deforms: re-tiled, into the pencils' dynamic lists
                scene.set_vertices(ids[2], scene.mesh(ids[2]).vertices * rng.uniform(0.8, 1.2, 3))
            field.update()
        snap = Snapshot(scene)
        targets = np.concatenate([scene.mesh(m).world_triangles() for m in ids])
        for p in (light, view):
            o, d = _rays_from(p.centre, targets, rng, n=1500)
            if p is view:
                o2, d2 = cam.generate_rays()
                o, d = np.concatenate([o, o2]), np.concatenate([d, d2])
            assert_exact(_FromCentre(field, p), snap, o, d, label=f"{p.kind} step {step}")
        if step == 2:
            assert light.stats()["dynamic_entries"] > 0 and light.stats()["dynamic_generation"] == field.generation
    # a pencil inside a mover's box: that mover has no pencil of its own around the centre, and
    # the rays that meet its box take the field's walk
    inner = field.pencil(scene.mesh(ids[0]).pose[:3, 3])
    o, d = _rays_from(inner.centre, targets, rng, n=1500)
    assert_exact(_FromCentre(field, inner), snap, o, d, label="inside a mover")
    assert inner._rays_outside > 0
    light.move(np.array([0.1, 0.2, 1.4]))
    view.move(_camera([1.5, 0.8, 2.0], [0.5, 0.5, 0.5], 64, 48))
    snap = Snapshot(scene)
    for p in (light, view):
        o, d = _rays_from(p.centre, scene.meshes[0].world_triangles(), rng, n=1500)
        assert_exact(_FromCentre(field, p), snap, o, d, label=f"{p.kind} moved")


def test_gl_and_cpu_pencils_give_the_same_hits():
    from support.gl import skip_unless_gl

    skip_unless_gl()
    rng = np.random.default_rng(10)
    scene = _scene(seed=11)
    centre = np.array([0.5, 0.5, 0.5])
    d = rng.normal(size=(5000, 3))
    answers = []
    for backend in ("cpu", "gl"):
        with vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend) as field:
            h = field.pencil(centre).cast_rays(d)
            answers.append((h.t, h.mesh_id, h.prim_id))
    assert np.array_equal(answers[0][0], answers[1][0])


def test_pencil_arguments_are_checked():
    scene = _scene(n=50)
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend="cpu")
    with pytest.raises(ValueError, match="centre"):
        field.pencil([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="centre"):
        field.pencil(None)
    with pytest.raises(ValueError, match="resolution"):
        field.pencil([0.0, 0.0, 0.0], resolution=0)
    with pytest.raises(ValueError, match="frustum"):
        field.pencil(frustum=OrthographicCamera(1.0, 1.0, 8, 8))
    with pytest.raises(ValueError, match="frustum"):
        field.pencil(frustum="camera")
    cam = _camera([0.5, 0.5, 3.0], [0.5, 0.5, 0.5], 8, 8)
    with pytest.raises(ValueError, match="centre"):
        field.pencil([0.0, 0.0, 0.0], frustum=cam)
    p = field.pencil([0.5, 0.5, 3.0])
    with pytest.raises(ValueError, match="points: row 1"):
        p.occluded([[0.0, 0.0, 0.0], [0.5, 0.5, 3.0]])
    with pytest.raises(ValueError, match="points: row 0"):
        p.occluded([[np.inf, 0.0, 0.0]])
    with pytest.raises(ValueError, match="directions"):
        p.cast_rays([[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="t_min"):
        p.cast_rays([[0.0, 0.0, 1.0]], t_min=2.0, t_max=1.0)
    assert "Pencil(cube" in repr(p)


def test_render_through_pencils_matches_render_without():
    """render() with pencils (the camera's, each point light's) gives the image render()
    without them gives, also after the camera and the light move and a mover moves."""
    scene, ids = _movers_scene()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend="cpu")
    lights = [vlfgl.PointLight(position=(0.5, 1.5, 1.2), intensity=3.0), vlfgl.AmbientLight(intensity=0.2)]
    for step in range(2):
        cam = _camera([0.5 + 0.3 * step, 0.5, 2.5], [0.5, 0.5, 0.5], 64, 48)
        if step:
            lights[0] = vlfgl.PointLight(position=(0.2, 1.4, 1.0), intensity=3.0)
            scene.set_pose(ids[0], pose(offset=(0.3, 0.5, 0.6)))
            field.update()
        a = vlfgl.render(field, cam, lights=lights, pencils=False)
        b = vlfgl.render(field, cam, lights=lights)
        assert np.array_equal(a.depth, b.depth) and np.array_equal(a.mesh_id, b.mesh_id)
        assert np.array_equal(a.color, b.color)
        assert field.stats()["kept_pencils"] == 2


def test_render_keeps_no_reference_cycle_on_the_field():
    """render() keeps its pencils on the field; the pencils must not hold the field back (a
    cycle would leave a GL field's release to the cyclic collector, at any moment): the field
    goes as soon as its last reference does, and a pencil kept past it says so."""
    import gc
    import weakref

    scene, _ = _movers_scene()
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend="cpu")
    vlfgl.render(field, _camera([0.5, 0.5, 2.5], [0.5, 0.5, 0.5], 16, 12),
                 lights=[vlfgl.PointLight(position=(0.5, 1.5, 1.2))])
    pencil = field._kept_pencils[("camera",)]
    gone = weakref.ref(field)
    gc.disable()
    try:
        del field
        assert gone() is None, "the field outlived its last reference (a reference cycle)"
    finally:
        gc.enable()
    with pytest.raises(ValueError, match="VisibilityField is gone"):
        pencil.cast_rays([[0.0, 0.0, -1.0]])


def test_answers_stay_the_callers_after_the_next_query(backend):
    """The field names its hits in the arrays the trace wrote for that query alone, and a pencil
    (whose triangle and instance answers are scratch kept from call to call) in fresh ones: a
    query's RayHits share no memory with the next query's, and the next query leaves them as
    they were."""
    scene = _scene()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    centre = np.array([0.5, 0.45, 0.55])
    pencil = field.pencil(centre, resolution=24)
    rng = np.random.default_rng(8)
    keys = ("t", "mesh_id", "prim_id", "uv", "normal")
    for query in (lambda d: field.cast_rays(np.broadcast_to(centre, d.shape), d), pencil.cast_rays):
        first = query(rng.normal(size=(500, 3)))
        kept = {k: getattr(first, k).copy() for k in keys}
        assert np.any(first.mesh_id >= 0)
        second = query(rng.normal(size=(500, 3)))
        for k in keys:
            assert not np.shares_memory(getattr(first, k), getattr(second, k)), k
            assert np.array_equal(getattr(first, k), kept[k]), k
