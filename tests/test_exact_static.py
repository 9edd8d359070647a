"""Static scenes: every ray agrees with brute force (0 mismatches), both backends.

Scenes: a random soup, trimesh's procedural meshes, a closed room with the camera inside, tiny /
huge / far-from-origin copies, one triangle, a flat plane, needles and specks, real meshes. Rays:
random, aimed at vertices / edges / centroids, axis-parallel, exactly stored directions and exactly
between two, grazing, starting on a triangle; windows scalar and per ray; any direction length.
"""
import zlib

import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
from vlfgl.camera import OrthographicCamera
from vlfgl.field import extra_auto_resolution
from support.oracle import Snapshot, assert_exact, brute
from support.rays import random_directions, random_rays, standard_ray_cases
from support.scenes import (load_real_mesh, needles_and_specks, plane_grid, pose, procedural_meshes, room_scene,
                            scaled_copy, scene_of, shared_scene, soup, translate)
from support.tiles import world_from_tile

LEVEL, RES = 2, 32


def _soup_and_sphere(scale=1.0, offset=0.0):
    scene = vlfgl.Scene()
    scene.add(scaled_copy(soup(150, 31), scale, offset))
    scene.add(scaled_copy(tc.icosphere(subdivisions=2, radius=0.3), scale, offset + 0.5 * scale))
    return scene


def _build(name):
    if name == "soup":
        return scene_of(soup(300, 30))
    if name.startswith("procedural_"):
        return scene_of(procedural_meshes()[name.split("_", 1)[1]])
    if name == "room":
        return room_scene()
    if name == "tiny":
        return _soup_and_sphere(scale=1e-3)
    if name == "huge":
        return _soup_and_sphere(scale=1e4)
    if name == "far":
        return _soup_and_sphere(offset=1e5)
    if name == "far_tiny":
        return _soup_and_sphere(scale=1e-2, offset=-3e4)
    if name == "single":
        return scene_of((np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), [[0, 1, 2]]))
    if name == "plane":
        return scene_of(plane_grid(8))
    if name == "tilted_plane":
        s = vlfgl.Scene()
        s.add(plane_grid(6), pose=pose((1, 1, 0), 0.9, (0.1, 0.2, 0.3)))
        return s
    if name == "needles":
        s = scene_of(needles_and_specks(32))
        s.add(soup(20, 33))
        return s
    if name in ("bunny.ply", "teapot.stl", "suzanne.ply"):
        return scene_of(load_real_mesh(name))
    raise KeyError(name)


SCENES = ["soup", "procedural_icosphere", "procedural_box", "procedural_torus", "procedural_capsule",
          "procedural_cylinder", "procedural_annulus", "room", "tiny", "huge", "far", "far_tiny",
          "single", "plane", "tilted_plane", "needles", "bunny.ply", "teapot.stl", "suzanne.ply"]

_scene_cache: dict = {}
_field_cache: dict = {}


def get_scene(name):
    if name not in _scene_cache:
        _scene_cache[name] = _build(name)
    return _scene_cache[name]


def get_field(name, backend, level=LEVEL, n=RES, hierarchy=False):
    """The cached field of scene ``name``: without the static triangles' hierarchy unless asked
    (these tests are the walk's; the hierarchy's ask for it, and test_scene_is_exact runs both)."""
    key = (name, backend, level, n, hierarchy)
    if key not in _field_cache:
        _field_cache[key] = vlfgl.VisibilityField(get_scene(name), level=level, resolution=n,
                                                  backend=backend, hierarchy=hierarchy)
    return _field_cache[key]


def assert_standard_cases_exact(field, scene, seed, label, n=1500):
    """Every standard ray case except the grazing one, exact against brute force; returns the
    snapshot and the random generator (for the caller's further rays)."""
    snap = Snapshot(scene)
    rng = np.random.default_rng(seed)
    for case, (o, d) in standard_ray_cases(snap.tris, field.directions, rng, n).items():
        if case != "grazing":
            assert_exact(field, snap, o, d, label=f"{label}/{case}")
    return snap, rng


def field_and_snapshot(name, backend, hierarchy=False):
    """The cached field of scene ``name`` (get_field's) and the brute-force snapshot of that
    scene."""
    return get_field(name, backend, hierarchy=hierarchy), Snapshot(get_scene(name))


@pytest.mark.parametrize("hierarchy", [False, True])
@pytest.mark.parametrize("name", SCENES)
def test_scene_is_exact(name, backend, hierarchy):
    field, snap = field_and_snapshot(name, backend, hierarchy)
    tris = snap.tris
    n_rays = 800 if len(tris) > 5000 else 2000
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    for case, (o, d) in standard_ray_cases(tris, field.directions, rng, n_rays).items():
        # grazing rays: field vs brute force here; whether their hits are real: test_grazing_*
        assert_exact(field, snap, o, d, label=f"{name}/{case}", check_geometry=case != "grazing")


def test_room_from_inside_every_ray_hits(backend):
    """A closed room, camera inside: every ray hits something, and exactly the right thing."""
    scene = get_scene("room")
    field = get_field("room", backend)
    rng = np.random.default_rng(5)
    eye = np.array([0.3, 0.2, -2.5])
    d = random_directions(rng, 6000)
    o = np.broadcast_to(eye, d.shape)
    assert_exact(field, scene, o, d, label="room eye")
    assert np.all(np.isfinite(field.cast_rays(o, d).t)), "a ray escaped the closed room"
    # shadow-like rays from hit points towards a light, windows just short of the light
    h = field.cast_rays(o, d)
    p = o + d * h.t[:, None] + h.normal * 1e-9
    light = np.array([0.0, 2.5, 0.0])
    to_light = light - p
    assert_exact(field, scene, p, to_light, t_min=1e-6, t_max=1.0 - 1e-6, label="room shadows")


@pytest.mark.parametrize("level,n", [(0, 16), (1, 16), (3, 16), (4, 16), (2, 1), (2, 2), (2, 7),
                                     (2, 64), (2, 128), (0, 128), (4, 1), (4, 64), (0, 1)])
def test_levels_and_resolutions(level, n, backend):
    name = "soup"
    field = get_field(name, backend, level, n)
    snap = Snapshot(get_scene(name))
    rng = np.random.default_rng(level * 1000 + n)
    cases = standard_ray_cases(snap.tris, field.directions, rng, 1200)
    for case in ("random", "aimed_vertices", "aimed_edges", "axis", "stored_dirs", "between_dirs",
                 "grazing", "on_triangle"):
        o, d = cases[case]
        assert_exact(field, snap, o, d, label=f"{name}/{case}", check_geometry=case != "grazing")


def test_windows(backend):
    name = "procedural_torus"
    field, snap = field_and_snapshot(name, backend)
    rng = np.random.default_rng(11)
    o, d = random_rays(snap.tris, 3000, rng, outside=0.8)
    t_hit = brute(snap, o, d)[0]
    hit = np.isfinite(t_hit)
    assert hit.sum() > 1000
    oh, dh, th = o[hit], d[hit], t_hit[hit]
    # scalar windows
    for lo, hi in [(0.0, np.inf), (0.5, 2.0), (-np.inf, np.inf), (-5.0, 0.0), (-5.0, -1.0),
                   (1e9, np.inf), (0.0, 0.0), (1.0, 1.0)]:
        assert_exact(field, snap, o, d, t_min=lo, t_max=hi, label=f"window [{lo}, {hi}]")
    # per-ray windows: exactly the hit, just before and just after it
    assert_exact(field, snap, oh, dh, t_min=th, t_max=th, label="t_min = t_max = t_hit")
    got = field.cast_rays(oh, dh, t_min=th, t_max=th)
    assert np.array_equal(got.t, th), "a window [t_hit, t_hit] must return t_hit"
    before = np.nextafter(th, -np.inf)
    after = np.nextafter(th, np.inf)
    assert_exact(field, snap, oh, dh, t_min=0.0, t_max=before, label="t_max just before the hit")
    assert_exact(field, snap, oh, dh, t_min=0.0, t_max=after, label="t_max just after the hit")
    assert np.array_equal(field.cast_rays(oh, dh, t_max=after).t, th)
    assert_exact(field, snap, oh, dh, t_min=after, t_max=np.inf, label="t_min just past the hit")
    assert_exact(field, snap, oh, dh, t_min=before, t_max=np.inf, label="t_min just before the hit")
    # random per-ray windows, negative t_min included
    lo = rng.uniform(-3.0, 2.0, len(o))
    hi = lo + rng.exponential(1.0, len(o))
    hi[::7] = np.inf
    lo[::11] = -np.inf
    assert_exact(field, snap, o, d, t_min=lo, t_max=hi, label="random per-ray windows")
    # mixed: scalar t_min, per-ray t_max (and the reverse)
    assert_exact(field, snap, o, d, t_min=0.1, t_max=np.maximum(hi, 0.1), label="scalar t_min, per-ray t_max")
    assert_exact(field, snap, o, d, t_min=np.minimum(lo, 0.0), t_max=3.0, label="per-ray t_min")


@pytest.mark.parametrize("length", [1e-6, 1e6, "mixed", 1e-150, 1e150, 1e300])
def test_direction_length_sets_the_unit_of_t(length, backend):
    name = "procedural_capsule"
    field, snap = field_and_snapshot(name, backend)
    rng = np.random.default_rng(12)
    o, d = random_rays(snap.tris, 3000, rng, outside=0.7)
    d = d / np.linalg.norm(d, axis=1)[:, None]
    k = 10.0 ** rng.uniform(-6, 6, len(d)) if length == "mixed" else np.full(len(d), length)
    ds = d * k[:, None]
    assert_exact(field, snap, o, ds, label=f"|d| = {length}")
    unit = field.cast_rays(o, d)
    scaled = field.cast_rays(o, ds)
    hit = np.isfinite(unit.t)
    assert np.array_equal(hit, np.isfinite(scaled.t))
    assert np.allclose(scaled.t[hit] * k[hit], unit.t[hit], rtol=1e-9, atol=0.0)
    # windows are in the same units
    w = 0.5 * unit.t.copy()
    w[~hit] = 1.0
    assert_exact(field, snap, o, ds, t_min=w / k, label="window in units of |d|")


@pytest.mark.parametrize("distance", [1e2, 1e3, 1e6, 1e8])
def test_origins_far_outside(distance, backend):
    name = "procedural_icosphere"
    field, snap = field_and_snapshot(name, backend)
    rng = np.random.default_rng(13)
    u = random_directions(rng, 3000)
    targets = snap.tris.reshape(-1, 3)[rng.integers(0, snap.tris.size // 3, len(u))]
    targets[::2] = rng.uniform(-1, 1, (len(u[::2]), 3))
    o = u * distance * 2.0
    assert_exact(field, snap, o, targets - o, label=f"origins {distance} x away, aimed")
    assert_exact(field, snap, o, -u, label=f"origins {distance} x away, radial")
    assert_exact(field, snap, o, random_directions(rng, len(u)), label="origins far, random dirs")


@pytest.mark.parametrize("name", ["soup", "tilted_plane", "procedural_torus", "suzanne.ply"])
def test_grazing_hits_are_on_the_triangle(name, backend):
    """Rays in a triangle's plane: a reported hit must be a point of the named triangle.

    (The shared watertight test sees a coplanar triangle as a segment; rounding of its edge
    functions must not turn that into a 'hit' at an arbitrary t.)
    """
    field, snap = field_and_snapshot(name, backend)
    rng = np.random.default_rng(zlib.crc32(name.encode()) + 1)
    o, d = standard_ray_cases(snap.tris, field.directions, rng, 2000)["grazing"]
    assert_exact(field, snap, o, d, label=f"{name}/grazing", check_geometry=True)


def test_coplanar_ray_minimal():
    """Minimal case: a tilted flat grid, a ray along the grid's plane through one of its vertices.

    The ray misses every triangle geometrically (it only runs along the plane); brute force (and
    so the yardstick) must not report a hit at t = 3.18 on a triangle 20 tiles away."""
    scene = get_scene("tilted_plane")
    o = np.array([[2.504326938590258, 2.293521954454926, 0.02305211515825234]])
    d = np.array([[-0.7071067811865475, -0.7071067811865475, 0.0]])
    from vlfgl.bruteforce import cast_rays_bruteforce

    bf = cast_rays_bruteforce(scene, o, d)
    if np.isfinite(bf.t[0]):
        tri = scene.mesh(int(bf.mesh_id[0])).world_triangles()[bf.prim_id[0]]
        u, v = bf.uv[0]
        p = (1 - u - v) * tri[0] + u * tri[1] + v * tri[2]
        q = o[0] + bf.t[0] * d[0]
        assert np.linalg.norm(p - q) < 1e-9, (
            f"brute force reports a phantom hit: t={bf.t[0]} prim={bf.prim_id[0]} uv={bf.uv[0]}, "
            f"o + t d = {q.tolist()} but the barycentric point is {p.tolist()}")


def test_scene_from_a_trimesh_scene_with_node_transforms(backend):
    """Scene.from_trimesh(trimesh.Scene): one mesh per geometry node, node transforms as poses."""
    import trimesh

    path = shared_scene("CesiumMilkTruck.glb")
    tm = trimesh.load(path)
    assert isinstance(tm, trimesh.Scene) and len(tm.graph.nodes_geometry) > 1
    scene = vlfgl.Scene.from_trimesh(tm)
    assert len(scene) == len(tm.graph.nodes_geometry)
    # the world triangles are trimesh's own placement of every node
    want = []
    for node in tm.graph.nodes_geometry:
        transform, geom = tm.graph[node]
        g = tm.geometry[geom]
        v = np.asarray(g.vertices) @ transform[:3, :3].T + transform[:3, 3]
        want.append(v[np.asarray(g.faces)])
    assert np.allclose(scene.all_triangles()[0], np.concatenate(want), rtol=0, atol=1e-12)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    snap, rng = assert_standard_cases_exact(field, scene, 14, "milk truck")
    ids = field.cast_rays(*random_rays(snap.tris, 3000, rng)).mesh_id
    assert len(set(ids[ids >= 0].tolist())) > 1, "hits should name several of the scene's meshes"
    single = vlfgl.Scene.from_trimesh(tc.icosphere(), dynamic=True)
    assert len(single) == 1 and single.mesh(0).dynamic


def _border_rays(frames, rng, k=40):
    """Rays along each stored direction whose projection lies exactly on tile borders and corners
    (and some moving along a border line), at depths inside and outside the cuboid."""
    n = frames.n
    O, D = [], []
    for l in range(len(frames.basis)):
        ij = rng.integers(0, n + 1, (k, 2)).astype(float)
        ij[k // 2:, 0] += rng.uniform(0, 1, k - k // 2)
        s = rng.uniform(1.5 * frames.depth[l, 0], 1.5 * frames.depth[l, 1], k)
        p = world_from_tile(frames, l, np.column_stack([ij, s]))
        d = np.tile(frames.basis[l, 2], (k, 1)) * rng.choice([-1.0, 1.0], (k, 1))
        m = k // 3
        d[:m] += frames.basis[l, 0] * rng.uniform(-0.3, 0.3, (m, 1))
        d[m:2 * m] += frames.basis[l, 1] * rng.uniform(-0.3, 0.3, (m, 1))
        O.append(p)
        D.append(d)
    return np.concatenate(O), np.concatenate(D)


@pytest.mark.parametrize("n", [1, 7, 32])
def test_rays_on_tile_borders(backend, n):
    scene = get_scene("soup")
    field = get_field("soup", backend, 2, n)
    snap = Snapshot(scene)
    rng = np.random.default_rng(15 + n)
    o, d = _border_rays(field._static_frames, rng)
    assert_exact(field, snap, o, d, label="static tile borders")
    lo = rng.uniform(-1, 1, len(o))
    assert_exact(field, snap, o, d, t_min=lo, t_max=lo + rng.exponential(1.0, len(o)),
                 label="static tile borders, windows")


def test_rays_on_dynamic_tile_borders(backend):
    scene = vlfgl.Scene()
    scene.add(soup(100, 34))
    m = scene.add(tc.icosphere(subdivisions=2, radius=0.4), dynamic=True)
    field = vlfgl.VisibilityField(scene, level=2, resolution=16, backend=backend)
    rng = np.random.default_rng(16)
    for p in [(0.5, 0.5, 0.5), (30.0, -10.0, 2.0)]:
        scene.set_pose(m, translate(p))
        field.update()
        o, d = _border_rays(field._dynamic_frames, rng)
        assert_exact(field, scene, o, d, label=f"dynamic tile borders at {p}")


@pytest.mark.parametrize("level,n", [(0, 1024), (1, 512)])
def test_high_resolution(backend, level, n):
    scene = vlfgl.Scene()
    scene.add(tc.icosphere(subdivisions=2))
    scene.add(tc.box(extents=(0.3, 0.3, 3.0)))
    field = vlfgl.VisibilityField(scene, level=level, resolution=n, backend=backend)
    assert_standard_cases_exact(field, scene, 17, f"n={n}")


def test_occluded_argument_order(backend):
    """occluded(o, d, t_max, t_min): t_max comes first (unlike cast_rays)."""
    name = "procedural_box"
    field = get_field(name, backend)
    snap = Snapshot(get_scene(name))
    rng = np.random.default_rng(18)
    o, d = random_rays(snap.tris, 2000, rng, outside=0.9)
    t = brute(snap, o, d)[0]
    assert np.isfinite(t).sum() > 300
    for lo, hi in [(0.0, 0.5), (0.5, 2.0), (1.0, np.inf)]:
        want = np.isfinite(brute(snap, o, d, lo, hi)[0])
        assert np.array_equal(field.occluded(o, d, t_min=lo, t_max=hi), want)
        assert np.array_equal(field.occluded(o, d, t_max=hi, t_min=lo), want)
        assert np.array_equal(np.isfinite(field.cast_rays(o, d, t_min=lo, t_max=hi).t), want)


def test_directions_argument_equals_level(backend):
    scene = get_scene("procedural_cylinder")
    ds = vlfgl.DirectionSet(1)
    a = vlfgl.VisibilityField(scene, directions=ds, resolution=16, backend=backend)
    b = vlfgl.VisibilityField(scene, level=1, resolution=16, backend=backend)
    assert a.directions is ds and len(a.directions) == 7
    o, d = random_rays(Snapshot(scene).tris, 2000, np.random.default_rng(19))
    ha, hb = a.cast_rays(o, d), b.cast_rays(o, d)
    assert np.array_equal(ha.t, hb.t) and np.array_equal(ha.prim_id, hb.prim_id)
    assert_exact(a, scene, o, d, label="directions=DirectionSet(1)")


def _box_boundary_rays(lo, hi, rng, n, distance):
    """Rays aimed at points on the faces, edges and corners of the box [lo, hi] (where a world
    bounding box used to skip grids sits exactly), from near and far, plus rays running exactly
    in the box's face planes."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    face_pts = rng.uniform(lo, hi, (n, 3))
    axis = rng.integers(0, 3, n)
    side = rng.integers(0, 2, n)
    face_pts[np.arange(n), axis] = np.where(side == 1, hi[axis], lo[axis])
    edge_pts = corners[rng.integers(0, 8, n)] * 1.0
    k = rng.integers(0, 3, n)
    edge_pts[np.arange(n), k] = rng.uniform(lo[k], hi[k])
    targets = np.concatenate([face_pts, edge_pts, corners[rng.integers(0, 8, n)]])
    u = random_directions(rng, len(targets))
    o = targets + u * distance
    # in-plane rays: origin on a face plane outside the box, direction within that plane
    plane_o = face_pts + np.where(np.arange(3) == axis[:, None], 0.0, rng.uniform(-2, 2, (n, 3)))
    plane_d = rng.normal(size=(n, 3))
    plane_d[np.arange(n), axis] = 0.0
    return np.concatenate([o, plane_o]), np.concatenate([targets - o, plane_d])


@pytest.mark.parametrize("distance", [0.5, 1e3, 1e7])
def test_rays_at_the_bounding_box(distance, backend):
    box = tc.box(extents=(1.0, 2.0, 0.5))
    box.apply_translation((0.3, -0.2, 0.1))
    scene = scene_of(box)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    snap = Snapshot(scene)
    lo, hi = box.bounds
    o, d = _box_boundary_rays(lo, hi, np.random.default_rng(int(np.log10(distance * 10))), 700, distance)
    assert_exact(field, snap, o, d, label=f"box faces/edges/corners from {distance}")


@pytest.mark.parametrize("n_threads", [1, 2, 3, 8])
def test_counting_order_is_a_stable_sort_on_any_number_of_threads(n_threads):
    """counting_order, counting a share of the rays a thread over the keys' own span, gives the
    order a stable sort gives: keys spread over their whole range, bunched at its top, all one
    key; batches too small to share and batches shared unevenly."""
    from vlfgl.ray_order import COUNT_MIN_RAYS, count_scratch, counting_order

    rng = np.random.default_rng(n_threads)
    n_keys = 5000
    counts = count_scratch(n_keys, n_threads)
    for n in (1, 7, COUNT_MIN_RAYS - 1, 3 * COUNT_MIN_RAYS + 11):
        for keys in (rng.integers(0, n_keys, n), rng.integers(n_keys - 40, n_keys, n), np.full(n, 17)):
            order = np.full(n, -1, np.int64)
            counting_order(keys.astype(np.int64), order, counts, n_threads)
            assert np.array_equal(order, np.argsort(keys, kind="stable")), (n, keys[:5])


@pytest.mark.parametrize("block", [1 << 16, 700])
def test_incoherent_batches_are_traced_by_direction_with_the_same_answers(backend, block, monkeypatch):
    """A batch whose rays hop between stored directions (random, like AO rays) is traced sorted
    by direction and origin cell, its answers put back in place; a batch grouped by direction
    is sorted by origin cell alone (its origins are scattered). Both give the same answers, bit
    for bit, and agree with brute force. (block: rays gathered and traced at a time; 700 splits
    the batch unevenly.)"""
    import vlfgl.field
    from vlfgl.ray_order import count_scratch, counting_order, incoherent, origin_cells

    monkeypatch.setattr(vlfgl.field, "SORT_BLOCK", block)

    name = "procedural_torus"
    field, snap = field_and_snapshot(name, backend)
    rng = np.random.default_rng(21)
    o, d = random_rays(snap.tris, 4000, rng, outside=0.3)
    ds = field.directions
    ray_dir = ds.nearest(d)
    assert incoherent(ray_dir), "random rays should count as incoherent"
    keys = np.empty(len(d), np.int64)
    walk, (cells, n_keys) = field._static_order
    origin_cells(o, ray_dir, field._basis, field._centre, walk, cells, keys)
    order = np.empty(len(d), np.int64)
    counting_order(keys, order, count_scratch(n_keys, 1), 1)
    assert np.array_equal(order, np.argsort(keys, kind="stable"))
    assert np.all(keys // (n_keys // len(ds)) == ray_dir) and len(np.unique(keys)) > 2 * len(np.unique(ray_dir))
    grouped = np.argsort(ray_dir, kind="stable")
    assert not incoherent(ray_dir[grouped]), "rays grouped by direction are coherent"
    t_max = rng.uniform(0.1, 3.0, len(d))
    a = field.cast_rays(o, d, t_max=t_max)
    b = field.cast_rays(o[grouped], d[grouped], t_max=t_max[grouped])
    for key in ("t", "mesh_id", "prim_id", "uv", "normal"):
        assert np.array_equal(getattr(a, key)[grouped], getattr(b, key)), key
    assert np.array_equal(field.occluded(o, d, t_max=t_max)[grouped], field.occluded(o[grouped], d[grouped], t_max=t_max[grouped]))
    assert np.array_equal(field.occluded(o, d, t_max=t_max), np.isfinite(a.t))
    assert_exact(field, snap, o, d, t_max=t_max, label="incoherent batch")


@pytest.mark.parametrize("route", ["hierarchy", "walk"])
@pytest.mark.parametrize("odd", [None, "direction", "t_min", "t_max"])
def test_sorted_batches_fill_the_columns_every_ray_shares(backend, odd, route, monkeypatch):
    """A sun's shadow rays from points scattered over the surfaces share their direction and
    their window (given as numbers): traced sorted, those columns are filled once instead of
    gathered. With one ray, the last (past the first block), differing from the rest in one of
    them, that column is gathered ray by ray (and so with every 97th). Exact against brute force either way, and the
    same answers as the rays traced in any order. The sun is not a stored direction: in a field
    of static triangles alone the rays go through the static triangles' hierarchy; in one
    without it (route "walk"), through the sorted walk."""
    import vlfgl.field

    monkeypatch.setattr(vlfgl.field, "SORT_BLOCK", 700)
    calls = _hierarchy_spy(monkeypatch)
    seen = []
    fill_shared = vlfgl.field.fill_shared
    monkeypatch.setattr(vlfgl.field, "fill_shared", lambda shared, *a: seen.append(tuple(shared)) or fill_shared(shared, *a))
    field, snap = field_and_snapshot("procedural_torus", backend, hierarchy=route == "hierarchy")
    rng = np.random.default_rng(5)
    tris = snap.tris
    k = rng.integers(0, len(tris), 2000)
    o = np.einsum("ij,ijk->ik", rng.dirichlet([1.0, 1.0, 1.0], len(k)), tris[k])
    sun = np.array([0.3, -1.0, 0.2])
    d = np.tile(sun, (len(o), 1))
    t_min = np.zeros(len(o))
    t_max = np.full(len(o), np.inf)
    # the odd rays: every 97th and the last
    odd_rays = np.r_[np.arange(96, len(o), 97), len(o) - 1]
    if odd == "direction":
        d[odd_rays] = -sun
    elif odd == "t_min":
        t_min[odd_rays] = 0.3
    elif odd == "t_max":
        t_max[odd_rays] = 1e-3
    assert_exact(field, snap, o, d, t_min=t_min, t_max=t_max, label=f"sun, odd {odd}")
    assert seen, "scattered rays along one direction are traced sorted"
    assert all(s == tuple(c != odd for c in ("direction", "t_min", "t_max")) for s in seen)
    assert (sum(calls) >= len(o)) == (route == "hierarchy"), calls
    flip = rng.permutation(len(o))
    a = field.cast_rays(o, d, t_min=t_min, t_max=t_max)
    b = field.cast_rays(o[flip], d[flip], t_min=t_min[flip], t_max=t_max[flip])
    for key in ("t", "mesh_id", "prim_id", "uv", "normal"):
        assert np.array_equal(getattr(a, key)[flip], getattr(b, key)), key
    occluded = field.occluded(o, d, t_min=t_min, t_max=t_max)
    assert np.array_equal(occluded, np.isfinite(a.t))
    assert np.array_equal(occluded[flip], field.occluded(o[flip], d[flip], t_min=t_min[flip], t_max=t_max[flip]))


def test_the_shared_columns_compare_bits():
    """RayBatch.chunk_with_shared: every ray's direction, t_min, t_max equal to the first ray's,
    bit for bit (the validation's own pass): 0.0 and -0.0 differ, and a difference in the last
    ray, or in any one value, is found; no rays share nothing."""
    from vlfgl._validate import RayBatch

    for n in (1, 2, 3, 1000, 5003):
        o = np.zeros((n, 3))
        d = np.tile([0.5, -0.0, 2.0], (n, 1))
        lo, hi = np.full(n, -0.0), np.full(n, np.inf)
        assert RayBatch(o, d, lo, hi).chunk_with_shared(0, n)[4] == (True, True, True)
        assert RayBatch(o, d, 0.0, np.inf).chunk_with_shared(0, n)[4] == (True, True, True)
        for r, column, value in ((n - 1, 2, -2.0), (n - 1, 1, 0.0), (n // 2, 0, np.nextafter(0.5, 1.0))):
            if r == 0:
                continue
            other = d.copy()
            other[r, column] = value
            assert RayBatch(o, other, lo, hi).chunk_with_shared(0, n)[4] == (False, True, True), (n, r, column)
            odd_lo, odd_hi = lo.copy(), hi.copy()
            odd_lo[r] = 0.0
            odd_hi[r] = np.nextafter(np.inf, 0.0)
            assert RayBatch(o, d, odd_lo, odd_hi).chunk_with_shared(0, n)[4] == (True, False, False), (n, r)
    assert RayBatch(np.zeros((0, 3)), np.zeros((0, 3)), 0.0, 1.0).chunk_with_shared(0, 0)[4] == (False, False, False)


@pytest.mark.parametrize("name", ["soup", "room", "far"])
def test_rays_along_extra_directions_are_exact(backend, name):
    """A field storing directions of the caller's choosing (a sun's, an orthographic view's, a
    few random ones), each with a finer grid of its own: shadow rays from points scattered over
    the surfaces along them, their opposites, the parallel rays of an orthographic camera, the
    same directions nudged by a few ulps (the next stored direction may be another) and leaning
    off them a little, closest hit and occlusion, windows ending on and short of the surfaces;
    in batches of every extra direction (walked through the static grid) and of one at a time
    (scattered shadow rays: through its own grid)."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    scene = _build(name)
    snap = Snapshot(scene)
    tris = snap.tris
    sun = np.array([0.3, -1.0, 0.2])
    extra = np.concatenate([[sun], rng.normal(size=(3, 3))])
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, extra_directions=extra)
    assert field.stats()["extra_directions"] == 4 and field.stats()["extra_grids"] == 4
    assert field.extra_resolution == extra_auto_resolution(RES) > RES
    ds = field.directions
    # points on the surfaces (where shadow and AO rays start), and in the air
    k = rng.integers(0, len(tris), 1500)
    w = rng.dirichlet([1.0, 1.0, 1.0], 1500)
    on = np.einsum("ij,ijk->ik", w, tris[k])
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    air = rng.uniform(lo, hi, (500, 3))
    o = np.concatenate([on, air])
    pick = rng.integers(0, len(extra), len(o))
    d = extra[pick] * rng.choice([-1.0, 1.0], (len(o), 1)) * rng.uniform(0.1, 10.0, (len(o), 1))
    assert np.array_equal(ds.nearest(d), ds.extra_ids[pick])
    nudged = d * (1.0 + rng.integers(-4, 5, d.shape) * np.finfo(float).eps)
    # leaning off them (still nearest to them): a walk across several of the finer tiles
    leaning = d + rng.normal(size=d.shape) * rng.choice([3e-7, 1e-6, 3e-6], (len(d), 1)) * np.abs(d).max(axis=1,
                                                                                                          keepdims=True)
    diag = float(np.linalg.norm(hi - lo))
    for label, dd in (("along", d), ("nudged", nudged), ("leaning", leaning)):
        assert_exact(field, snap, o, dd, t_min=1e-6 * diag, label=f"{name} {label}")
        # one direction at a time, as a sun's shadow rays come: through its own finer grid
        for e in range(len(extra)):
            one = pick == e
            assert_exact(field, snap, o[one], dd[one], t_min=1e-6 * diag, label=f"{name} {label} extra {e}")
        t = field.cast_rays(o, dd, t_min=1e-6 * diag).t
        end = np.where(np.isfinite(t), t, 1.0)
        assert_exact(field, snap, o, dd, t_min=1e-6 * diag, t_max=np.where(rng.random(len(o)) < 0.5, end, 0.5 * end),
                     label=f"{name} {label} windows")
    # an orthographic camera along one of them, storing its direction
    cam = OrthographicCamera.frame_bounds(np.stack([lo, hi]), -extra[2], 48, 36)
    oc, dc = cam.generate_rays()
    assert np.all(ds.nearest(dc) == ds.extra_ids[2])
    t_min, t_max = cam.ray_window(dc)
    assert_exact(field, snap, oc, dc, t_min=t_min, t_max=t_max, label=f"{name} orthographic")


def _field_with_sun(name, backend, seed):
    """(rng, snapshot, field, lo, hi, diagonal) of scene ``name`` in a field that stores a sun's
    direction besides the subdivision's (rng seeded from the name and ``seed``)."""
    rng = np.random.default_rng(zlib.crc32(name.encode()) + seed)
    scene = _build(name)
    snap = Snapshot(scene)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend,
                                  extra_directions=[np.array([0.3, -1.0, 0.2])])
    lo, hi = snap.tris.reshape(-1, 3).min(axis=0), snap.tris.reshape(-1, 3).max(axis=0)
    return rng, snap, field, lo, hi, float(np.linalg.norm(hi - lo))


def _aligned_spy(monkeypatch):
    """Counts of the aligned path's batches and of the rays it left to the walk."""
    seen = {"batches": 0, "left": 0}
    real = vlfgl.field.trace_aligned

    def spy(*args):
        real(*args)
        seen["batches"] += 1
        seen["left"] += int(np.count_nonzero(args[-2]))      # (..., out, left, n_threads)

    monkeypatch.setattr(vlfgl.field, "trace_aligned", spy)
    return seen


def _grid_border_points(basis, centre, origin, inv_size, depth, n, l, rng, k):
    """k world points whose projections onto direction l's grid (origin, inv_size: its tile
    frame, n tiles a side, depth its cuboid's range) lie on tile borders and corners, at depths
    inside and beyond the cuboid."""
    ij = rng.integers(0, n + 1, (k, 2)).astype(float)
    ij[k // 2:, 0] += rng.uniform(0, 1, k - k // 2)
    u = ij[:, 0] / inv_size[l, 0] + origin[l, 0]
    w = ij[:, 1] / inv_size[l, 1] + origin[l, 1]
    s = rng.uniform(1.5 * depth[l, 0] - 0.5 * depth[l, 1], 1.5 * depth[l, 1] - 0.5 * depth[l, 0], k)
    return centre + u[:, None] * basis[l, 0] + w[:, None] * basis[l, 1] + s[:, None] * basis[l, 2]


@pytest.mark.parametrize("name", ["soup", "room", "far"])
def test_aligned_batches_are_exact(backend, name, monkeypatch):
    """Batches of rays that all share one direction stored by the field (an extra one, with its
    own finer grid, or one of the subdivision's; either sign; any length) take the aligned path:
    shadow rays from points scattered over the surfaces and in the air (sorted, through the
    extra grid), an orthographic view's parallel rays (in image order, through the static grid),
    and rays from points on the tile borders of the grid they walk, which rounding may carry
    into the next tile (left to the walk); closest hit and occlusion, windows from 0, from a
    little above it, from behind the origin, ending on the surfaces and short of them."""
    seen = _aligned_spy(monkeypatch)
    rng, snap, field, lo, hi, diag = _field_with_sun(name, backend, 7)
    tris = snap.tris
    ds, basis, centre = field.directions, field._basis, field._centre
    k = rng.integers(0, len(tris), 600)
    on = np.einsum("ij,ijk->ik", rng.dirichlet([1.0, 1.0, 1.0], 600), tris[k])
    scattered = np.concatenate([on, rng.uniform(lo - 0.2 * diag, hi + 0.2 * diag, (300, 3))])
    static_l = int(ds.nearest(np.array([[0.2, 0.5, 0.8]]))[0])
    extra_l = int(ds.extra_ids[0])
    walk = field._extra_order[0]
    sf = field._static_frames
    batches = 0
    for l, scale in ((extra_l, 1.0), (extra_l, -3.7), (static_l, 1e-3), (static_l, -1.0)):
        v = ds.vectors[l] * scale
        assert int(ds.nearest(v[None])[0]) == l
        # the grid this direction's scattered rays walk, and the one an image's rays walk
        grids = [(walk.origin, walk.inv_size, walk.depth, int(walk.n[l])), (sf.origin, sf.inv_size, sf.depth, sf.n)]
        on_borders = [_grid_border_points(basis, centre, *g, l, rng, 300) for g in grids]
        cam = OrthographicCamera.frame_bounds(np.stack([lo, hi]), v, 40, 30)
        oc, dc = cam.generate_rays()
        assert np.all(ds.nearest(dc.reshape(-1, 3)) == l)
        # the same points moved back along the rays by far more than the grid's depth (its
        # slab then taken by division)
        afar = scattered - 1e7 * diag * v / np.linalg.norm(v)
        cases = (("scattered", scattered, None), ("borders, own grid", on_borders[0], None),
                 ("borders, static grid", on_borders[1], None),
                 ("orthographic", oc.reshape(-1, 3), dc.reshape(-1, 3)), ("from afar", afar, None))
        for label, o, d in cases:
            d = np.tile(v, (len(o), 1)) if d is None else d
            t = field.cast_rays(o, d).t
            end = np.where(np.isfinite(t), t, 1.0)
            short = np.where(rng.random(len(o)) < 0.5, end, 0.5 * end)
            for t_min, t_max in ((0.0, np.inf), (1e-6 * diag, np.inf), (0.0, end),
                                 (rng.uniform(0, 0.5, len(o)) * end, short), (-end, short), (-np.inf, 0.0)):
                assert_exact(field, snap, o, d, t_min=t_min, t_max=t_max,
                             label=f"{name} direction {l} x {scale} {label}")
            batches += 1
    assert seen["batches"] >= batches, seen
    assert seen["left"] > 0, "rays on tile borders should be left to the walk"


@pytest.mark.parametrize("name", ["soup", "far_tiny"])
def test_origins_far_from_the_scene_are_exact(backend, name, monkeypatch):
    """Rays from 1e3 and 1e5 scene sizes away (inside the bound docs/api.md gives for exactness:
    the origin's rounding in the grid's tile units far inside the lists' margin) towards points
    of the scene: random directions (the walk), subdivision directions and the sun's (the
    aligned path, one batch a direction), closest hit and occlusion."""
    seen = _aligned_spy(monkeypatch)
    rng, snap, field, lo, hi, size = _field_with_sun(name, backend, 11)
    tris = snap.tris
    ds = field.directions
    k = rng.integers(0, len(tris), 800)
    targets = np.concatenate([np.einsum("ij,ijk->ik", rng.dirichlet([1.0, 1.0, 1.0], 800), tris[k]),
                              rng.uniform(lo, hi, (400, 3))])
    along = [ds.vectors[int(ds.extra_ids[0])], -ds.vectors[5], ds.vectors[17]]
    for far in (1e3, 1e5):
        d = random_directions(rng, len(targets))
        assert_exact(field, snap, targets - far * size * d, d, label=f"{name}: {far:g} sizes away, random")
        for v in along:
            d = np.tile(v, (len(targets), 1))
            assert_exact(field, snap, targets - far * size * d, d, label=f"{name}: {far:g} sizes away along {v}")
    assert seen["batches"] >= 2 * len(along)


def test_aligned_path_only_for_one_stored_direction_in_a_static_field(backend, monkeypatch):
    """Batches the aligned path does not take: a direction leaning off the stored one by more
    than rounding, rays whose directions differ, and any batch while the field holds moving
    triangles; each still exact."""
    seen = _aligned_spy(monkeypatch)
    rng = np.random.default_rng(41)
    scene = _build("soup")
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    snap = Snapshot(scene)
    v = field.directions.vectors[3]
    o = rng.uniform(-1.0, 1.0, (500, 3))
    leaning = v + 1e-9 * field._basis[3, 0]
    mixed = np.tile(v, (len(o), 1))
    mixed[rng.integers(0, len(o))] *= 1.0 + 2 * np.finfo(float).eps
    for d in (np.tile(leaning, (len(o), 1)), mixed):
        assert_exact(field, snap, o, d, label="not aligned")
    assert seen["batches"] == 0
    assert_exact(field, snap, o, np.tile(v, (len(o), 1)), label="aligned")
    aligned = seen["batches"]
    assert aligned > 0
    moving = _build("soup")
    moving.add(tc.icosphere(subdivisions=1, radius=0.2), dynamic=True)
    with vlfgl.VisibilityField(moving, level=LEVEL, resolution=RES, backend=backend) as f2:
        assert_exact(f2, Snapshot(moving), o, np.tile(v, (len(o), 1)), label="moving triangles")
    assert seen["batches"] == aligned


def test_aligned_kernel_is_exact_along_any_direction(backend, monkeypatch):
    """The aligned kernel handed batches that lean off their stored direction (the field would
    walk them): each ray that stays in its tile over its window is answered there, the rest
    are left to the walk, and every answer is exact."""
    seen = _aligned_spy(monkeypatch)
    monkeypatch.setattr(vlfgl.field, "is_aligned", lambda *args: True)
    rng = np.random.default_rng(43)
    scene = _build("soup")
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    snap = Snapshot(scene)
    o = rng.uniform(-1.0, 1.0, (800, 3))
    for lean in (1e-9, 1e-4, 0.05):
        d = np.tile(field.directions.vectors[5] + lean * field._basis[5, 0], (len(o), 1))
        assert_exact(field, snap, o, d, label=f"leaning {lean}")
        assert_exact(field, snap, o, d, t_max=rng.uniform(0.0, 0.3, len(o)), label=f"leaning {lean}, short")
        # windows reaching behind the origins, where a ray may lie off the grid
        assert_exact(field, snap, o, d, t_min=-np.inf, label=f"leaning {lean}, from behind")
        assert_exact(field, snap, o, d, t_min=-rng.uniform(0.0, 2.0, len(o)), t_max=rng.uniform(0.0, 0.3, len(o)),
                     label=f"leaning {lean}, around the origin")
    assert seen["batches"] > 0 and seen["left"] > 0, seen


def test_image_shaped_batches_answer_in_their_shape(backend):
    """Rays given as (H, W, 3) arrays: the answers come shaped (H, W) (uv (H, W, 2), normal
    (H, W, 3)), equal to the same rays as a flat batch; windows of the rays' shape too."""
    scene = _build("soup")
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    rng = np.random.default_rng(11)
    o, d = random_rays(np.concatenate([m.world_triangles() for m in scene.meshes]), 6 * 7, rng)
    t_max = rng.uniform(0.5, 5.0, 6 * 7)
    flat = field.cast_rays(o, d, t_max=t_max)
    img = field.cast_rays(o.reshape(6, 7, 3), d.reshape(6, 7, 3), t_max=t_max.reshape(6, 7))
    assert img.t.shape == (6, 7) and img.uv.shape == (6, 7, 2) and img.normal.shape == (6, 7, 3)
    for name in ("t", "mesh_id", "prim_id", "uv", "normal"):
        assert np.array_equal(getattr(img, name).reshape(getattr(flat, name).shape), getattr(flat, name)), name
    occ = field.occluded(o.reshape(2, 3, 7, 3), d.reshape(2, 3, 7, 3), t_max=2.0)
    assert occ.shape == (2, 3, 7) and np.array_equal(occ.ravel(), field.occluded(o, d, t_max=2.0))
    assert "shape (6, 7)" in repr(img) and f"{int(np.isfinite(flat.t).sum())} hit" in repr(img)


def _hierarchy_spy(monkeypatch):
    """Counts the batches vlfgl.field traces through the static triangles' hierarchy."""
    import vlfgl.field

    calls = []
    real = vlfgl.field.trace_bvh

    def spy(origins, *args):
        calls.append(len(origins))
        return real(origins, *args)

    monkeypatch.setattr(vlfgl.field, "trace_bvh", spy)
    return calls


@pytest.mark.parametrize("name", ["soup", "procedural_torus", "room", "plane", "needles", "far", "tiny",
                                  "single", "teapot.stl"])
def test_scattered_rays_through_the_hierarchy_are_exact(name, backend, monkeypatch):
    """Every standard ray case, shuffled into one batch that hops between directions (as AO and
    bounce rays do), goes through the static triangles' hierarchy (bvh.py) and agrees with
    brute force: closest hits, occlusion, windows from below 0 and cut short; the grazing rays
    and the rays through edges and vertices among them."""
    calls = _hierarchy_spy(monkeypatch)
    field, snap = field_and_snapshot(name, backend, hierarchy=True)
    rng = np.random.default_rng(zlib.crc32(name.encode()) + 7)
    cases = standard_ray_cases(snap.tris, field.directions, rng, 1200)
    o = np.concatenate([c[0] for c in cases.values()])
    d = np.concatenate([c[1] for c in cases.values()])
    shuffle = rng.permutation(len(o))
    o, d = o[shuffle], d[shuffle]
    size = float(np.linalg.norm(np.ptp(snap.tris.reshape(-1, 3), axis=0))) or 1.0
    t_min = np.where(rng.random(len(o)) < 0.2, -rng.uniform(0, 0.5 * size, len(o)), 0.0)
    t_max = np.where(rng.random(len(o)) < 0.5, rng.uniform(0.05, 2.0, len(o)) * size, np.inf)
    for lo, hi in ((0.0, np.inf), (t_min, t_max)):
        calls.clear()
        assert_exact(field, snap, o, d, t_min=lo, t_max=hi, label=f"{name}/hierarchy", check_geometry=False)
        assert sum(calls) >= 2 * len(o), "the batch did not go through the hierarchy"
    assert field.stats()["bvh_bytes"] > 0


def test_rays_on_the_hierarchy_boxes_planes_are_exact(monkeypatch):
    """Rays with zero (+0 and -0) and subnormal direction components from origins exactly on
    the planes of the hierarchy's boxes (where 0 times an infinite reciprocal is a NaN bound,
    and a subnormal's reciprocal overflows), in a batch that hops between directions: exact
    against brute force, closest hits and occlusion."""
    calls = _hierarchy_spy(monkeypatch)
    field, snap = field_and_snapshot("soup", "cpu", hierarchy=True)
    rng = np.random.default_rng(23)
    corners = snap.tris.reshape(-1, 3)
    n = 1500
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    o = rng.uniform(lo, hi, (n, 3))
    d = rng.normal(size=(n, 3))
    field.occluded(o[:8], d[:8])                 # the hierarchy is made at the first such batch
    box = field._static_bvh().arrays[0]
    for r in range(n):
        k = int(rng.integers(3))
        node, side, c = int(rng.integers(len(box))), int(rng.integers(2)), int(rng.integers(box.shape[3]))
        if np.isfinite(box[node, side, k, c]):
            o[r, k] = box[node, side, k, c]
        d[r, k] = (0.0, -0.0, 5e-324, -5e-324)[int(rng.integers(4))]
        if rng.random() < 0.3:
            d[r, (k + 1) % 3] = (0.0, -0.0)[int(rng.integers(2))]
    calls.clear()
    assert_exact(field, snap, o, d, label="soup/hierarchy planes", check_geometry=False)
    assert sum(calls) >= 2 * n, "the batch did not go through the hierarchy"


@pytest.mark.parametrize("name", ["soup", "room", "bunny.ply"])
def test_coherent_batches_take_the_hierarchy_with_the_walks_answers(name, backend, monkeypatch):
    """In a field of static triangles alone, a camera's rays go through the static triangles'
    hierarchy in their own order (one origin: not sorted), and so do shadow rays from its hits
    toward a point light (sorted or not, as their origins' jumps say: this image is coarse),
    with the walk's answers bit for bit (a field without the hierarchy), exact against brute
    force; a field without it never makes one."""
    import vlfgl.field

    calls = _hierarchy_spy(monkeypatch)
    sorts = []
    counting_order = vlfgl.field.counting_order
    monkeypatch.setattr(vlfgl.field, "counting_order", lambda *a: sorts.append(len(a[0])) or counting_order(*a))
    walk, snap = field_and_snapshot(name, backend)
    routed = get_field(name, backend, hierarchy=True)
    lo, hi = snap.tris.reshape(-1, 3).min(axis=0), snap.tris.reshape(-1, 3).max(axis=0)
    eye = hi + 0.6 * (hi - lo) if name != "room" else np.array([0.3, 0.2, -2.5])
    # a 64 x 48 image's rays (row by row) towards the scene's box, from one eye
    u, v = np.meshgrid(np.linspace(0, 1, 64), np.linspace(0, 1, 48))
    target = lo + np.stack([u.ravel(), v.ravel(), np.full(u.size, 0.5)], axis=1) * (hi - lo)
    d = target - eye
    o = np.broadcast_to(eye, d.shape)
    hits = {}
    for label, field in (("walk", walk), ("hierarchy", routed)):
        calls.clear()
        sorts.clear()
        hits[label] = field.cast_rays(o, d)
        assert (sum(calls) > 0) == (label == "hierarchy") and not (sorts and label == "hierarchy"), (label, sorts)
    for key in ("t", "mesh_id", "prim_id", "uv", "normal"):
        assert np.array_equal(getattr(hits["walk"], key), getattr(hits["hierarchy"], key)), key
    assert_exact(routed, snap, o, d, label=f"{name}/camera through the hierarchy")
    # shadow rays from the hits towards a point light, windows short of it
    h = hits["walk"]
    seen = np.isfinite(h.t)
    p = (o + d * h.t[:, None])[seen] + 1e-9 * h.normal[seen]
    to_light = (lo + hi) / 2 + np.array([0.1, 0.9, 0.2]) * (hi - lo) - p
    shadowed = walk.occluded(p, to_light, t_min=1e-6, t_max=1.0 - 1e-6)
    calls.clear()
    sorts.clear()
    assert np.array_equal(shadowed, routed.occluded(p, to_light, t_min=1e-6, t_max=1.0 - 1e-6))
    assert sum(calls) > 0, "the shadow rays did not go through the hierarchy"
    assert_exact(routed, snap, p, to_light, t_min=1e-6, t_max=1.0 - 1e-6,
                 label=f"{name}/shadows through the hierarchy")
    assert walk.stats()["bvh_bytes"] == 0 and routed.stats()["bvh_bytes"] > 0


def test_the_hierarchy_holds_every_triangle_once_inside_nested_boxes():
    """bvh.StaticBVH: each triangle in one leaf, every leaf's triangles inside its slot's box,
    every node's children's boxes inside its own slot's box in its parent, every node reached
    once, unused slots empty boxes, the stack a ray may fill within the traversal's; also for
    triangles whose centres coincide (no plane separates them) and for sizes that grow
    geometrically (the surface area heuristic splits one triangle off at a time)."""
    from vlfgl.bvh import LEAF_BITS, LEAF_SIZE, STACK_DEPTH, WIDTH, StaticBVH

    rng = np.random.default_rng(5)
    same_centre = np.repeat(rng.normal(size=(1, 3, 3)), 300, axis=0) * rng.uniform(0.5, 2.0, (300, 1, 1))
    growing = np.stack([np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float) * 1.3 ** k + [1.3 ** k, 0, 0]
                        for k in range(200)])
    for tris in (soup(500, 3)[0][soup(500, 3)[1]], same_centre, growing, np.zeros((0, 3, 3))):
        tris = np.ascontiguousarray(tris, dtype=np.float64)
        box, link, leaf_tris, order = StaticBVH(tris).arrays
        assert box.shape == (len(link), 2, 3, WIDTH) and link.shape == (len(link), WIDTH)
        assert np.array_equal(np.sort(order), np.arange(len(tris)))
        assert np.array_equal(leaf_tris, tris[order])
        held = np.zeros(len(tris), np.int64)
        reached = np.zeros(len(link), np.int64)
        todo = [(0, None, 0)]                   # (node, its slot's box in the parent, the stack below it)
        deepest = 0
        while todo:
            node, outer, kept = todo.pop()
            reached[node] += 1
            used = np.flatnonzero(link[node] != -1)
            deepest = max(deepest, kept + len(used) - 1)
            for c in range(WIDTH):
                lo, hi = box[node, 0, :, c], box[node, 1, :, c]
                if link[node, c] == -1:         # an unused slot: no ray enters an empty box
                    assert np.all(lo == np.inf) and np.all(hi == -np.inf)
                    continue
                if outer is not None:
                    assert np.all(lo >= outer[0]) and np.all(hi <= outer[1])
                if link[node, c] >= 0:
                    todo.append((link[node, c], (lo, hi), kept + len(used) - 1))
                    continue
                code = -1 - link[node, c]
                first, count = code >> LEAF_BITS, code & ((1 << LEAF_BITS) - 1)
                assert 1 <= count <= LEAF_SIZE
                held[first:first + count] += 1
                corners = leaf_tris[first:first + count].reshape(-1, 3)
                assert np.all(corners >= lo) and np.all(corners <= hi)
        assert np.all(held == 1) and np.all(reached == 1)
        assert deepest <= (WIDTH - 1) * STACK_DEPTH
