"""The origin map (origin_map.py): a batch of rays from one point gets its movers from a cube map
of directions around that point instead of the instance grid's walk.

Two kinds of check: the map itself is conservative (every direction from the origin towards a
point of a mover's padded box falls in a cell that lists the mover; no static triangle point is
nearer than the static bound of the cell it is seen through), and a field answering
camera-style batches through it is exact against float64 brute force (support.oracle.assert_exact),
with the origin outside every mover, inside one's box, a hair from one's face, and among movers
that straddle the cube's faces.
"""
import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
from vlfgl.field import ORIGIN_MAP_MIN_RAYS
from vlfgl.instances import proxy_boxes
from vlfgl._linalg import world_to_local
from vlfgl.origin_map import RESOLUTION, OriginMap, ray_cell, static_near
from support.oracle import Snapshot, assert_exact
from support.rays import edge_points
from support.scenes import rotation, soup, translate

LEVEL, RES = 2, 20


def _affine(rng, offset, kind):
    R1 = rotation(rng.normal(size=3), rng.uniform(0, 2 * np.pi))[:3, :3]
    R2 = rotation(rng.normal(size=3), rng.uniform(0, 2 * np.pi))[:3, :3]
    A = {"rigid": R1, "mirror": R1 @ np.diag([-1.0, 1.3, 0.7]) @ R2,
         "aniso": R1 @ np.diag([3.0, 0.05, 1.0]) @ R2}[kind]
    P = np.eye(4)
    P[:3, :3] = A
    P[:3, 3] = offset
    return P


def _cells_listing(omap, m):
    """The set of cells whose list holds mover m."""
    counts = np.diff(omap.start)
    cell_of_entry = np.repeat(np.arange(len(counts)), counts)
    return set(cell_of_entry[omap.items == m].tolist())


def _map_of(origin, local_boxes, poses):
    inv = world_to_local(poses)
    corners, lo, hi = proxy_boxes(local_boxes, poses, inv)
    return OriginMap(origin, corners, lo, hi, inv), lo, hi


@pytest.mark.parametrize("case", ["outside", "inside", "hair", "near", "straddle", "behind", "far"])
def test_map_lists_every_mover_in_every_direction_it_can_be_seen(case):
    """Directions from the origin to random points of each mover's padded box (its corners,
    edges, faces and interior) fall in cells that list the mover."""
    rng = np.random.default_rng({"outside": 1, "inside": 2, "hair": 3, "near": 4, "straddle": 5, "behind": 6,
                                 "far": 7}[case])
    M = 12
    local = np.stack([-rng.uniform(0.1, 0.6, (M, 3)), rng.uniform(0.1, 0.6, (M, 3))], axis=1)
    kinds = ["rigid", "mirror", "aniso"]
    offsets = rng.uniform(-3, 3, (M, 3))
    origin = np.array([0.3, -0.2, 0.1])
    if case == "far":
        origin = origin + 1e4
        offsets = offsets + 1e4
    poses = np.stack([_affine(rng, offsets[m], kinds[m % 3]) for m in range(M)])
    if case == "inside":
        poses[0, :3, 3] = origin + 0.01
    elif case in ("hair", "near"):
        # the origin just outside mover 0's padded box, in its frame along +x: a hair (listed
        # everywhere), or near (projected: its rectangles span most of the cube's faces)
        inv = world_to_local(poses[:1])
        _, lo, hi = proxy_boxes(local[:1], poses[:1], inv)
        gap = 1e-8 if case == "hair" else 1e-3
        local_o = np.array([hi[0, 0] + gap, 0.5 * (lo[0, 1] + hi[0, 1]), 0.5 * (lo[0, 2] + hi[0, 2])])
        origin = poses[0, :3, :3] @ local_o + poses[0, :3, 3]
    elif case == "straddle":
        # every mover's box centred on one of the planes through the origin that bound the faces
        for m in range(M):
            axis = m % 3
            poses[m, :3, 3] = origin + rng.uniform(-2, 2, 3)
            poses[m, axis, 3] = origin[axis] + rng.uniform(-0.05, 0.05)
    elif case == "behind":
        poses[:, 2, 3] = origin[2] - rng.uniform(0.7, 3.0, M)
    omap, lo, hi = _map_of(origin, local, poses)
    for m in range(M):
        listed = _cells_listing(omap, m)
        # points of the padded local box: corners, edge points, face points, interior
        k = 4000
        u = rng.random((k, 3))
        snap = rng.integers(0, 3, (k, 3))           # 0: free, 1: lo face, 2: hi face
        u = np.where(snap == 1, 0.0, np.where(snap == 2, 1.0, u))
        pts_local = lo[m] + u * (hi[m] - lo[m])
        pts = pts_local @ poses[m, :3, :3].T + poses[m, :3, 3]
        dirs = pts - origin
        dirs = dirs[np.linalg.norm(dirs, axis=1) > 0]
        missing = [tuple(d) for d in dirs if ray_cell(d[0], d[1], d[2], omap.resolution) not in listed]
        assert not missing, f"{case}: mover {m} seen in {len(missing)} directions its cells do not list"
    everywhere = 6 * omap.resolution ** 2
    if case in ("inside", "hair"):
        assert len(_cells_listing(omap, 0)) == everywhere


def test_ray_cell_at_face_edges_and_corners():
    """Directions on the cube's edges and corners (|d_a| = |d_b|) get a cell of the face of the
    lowest such axis, at its border; every cell index is in range."""
    res = 8
    assert ray_cell(1.0, 1.0, 0.0, res) == (0 * res + res // 2) * res + res - 1
    assert ray_cell(-1.0, 1.0, 1.0, res) == (1 * res + res - 1) * res + res - 1
    assert ray_cell(0.0, -2.0, -2.0, res) == (3 * res + 0) * res + res // 2
    rng = np.random.default_rng(0)
    for d in rng.normal(size=(2000, 3)):
        assert 0 <= ray_cell(d[0], d[1], d[2], res) < 6 * res * res


def _static_case(case, rng):
    """(origin, triangles (T, 3, 3)) of an adversarial static scene for static_near."""
    origin = np.array([0.3, -0.2, 0.1])
    tris = rng.uniform(-3, 3, (1, 3)) + rng.normal(0, 0.3, (200, 3, 3))
    if case == "big":
        # walls of a room around the origin, two triangles each, and a grazing floor
        lo, hi = np.array([-4.0, -1.0, -5.0]), np.array([5.0, 3.0, 4.0])
        corners = np.array([[x, y, z] for z in (lo[2], hi[2]) for y in (lo[1], hi[1]) for x in (lo[0], hi[0])])
        from vlfgl.geometry import BOX_FACES
        tris = np.concatenate([corners[BOX_FACES], tris])
    elif case == "hair":
        # the origin a hair in front of a triangle (within NEAR of it: no bound anywhere)
        t0 = tris[0]
        n = np.cross(t0[1] - t0[0], t0[2] - t0[0])
        origin = t0.mean(axis=0) + 1e-9 * n / np.linalg.norm(n)
    elif case == "near":
        # the origin a little in front of a large triangle: its plane bound does the work
        tris[0] = origin + np.array([[-5.0, -5.0, 1e-3], [5.0, -5.0, 1e-3], [0.0, 5.0, 1e-3]])
    elif case == "in_plane":
        # triangles whose planes pass through the origin (seen edge-on) and slivers
        a = rng.normal(size=(60, 3))
        b = rng.normal(size=(60, 3))
        k = rng.uniform(1, 3, (60, 1))
        base = origin + k * a
        tris[:60] = np.stack([base, base + 0.5 * (a - b), base + 0.7 * b], axis=1)
        tris[60:100, 2] = tris[60:100, 0] + 1e-9 * (tris[60:100, 1] - tris[60:100, 0])
    elif case == "straddle":
        # triangles across the planes through the origin that bound the cube's faces
        tris = origin + rng.normal(0, 0.05, (200, 3, 3)) + rng.uniform(-2, 2, (200, 1, 3)) * np.array([1.0, 1.0, 0.0])
    elif case == "far":
        origin = origin + 1e4
        tris = tris + 1e4
    return origin, tris


@pytest.mark.parametrize("case", ["soup", "big", "hair", "near", "in_plane", "straddle", "far"])
def test_static_near_bounds_every_triangle_point_seen_through_its_cell(case):
    """Points of every triangle (corners, edges, interior): their distance from the origin is
    at least the bound of the cell ray_cell puts their direction in."""
    rng = np.random.default_rng({"soup": 31, "big": 32, "hair": 33, "near": 34, "in_plane": 35, "straddle": 36,
                                 "far": 37}[case])
    origin, tris = _static_case(case, rng)
    res = 32
    near = static_near(origin, tris, res)
    k = 60
    w = rng.random((len(tris), k, 3))
    snap = rng.integers(0, 4, (len(tris), k))      # 0: interior, 1-3: on the edge opposite that corner
    for c in range(3):
        w[:, :, c] = np.where(snap == c + 1, 0.0, w[:, :, c])
    w /= w.sum(axis=2, keepdims=True)
    pts = np.concatenate([np.einsum("tkc,tcx->tkx", w, tris).reshape(-1, 3), tris.reshape(-1, 3)])
    d = pts - origin
    dist = np.linalg.norm(d, axis=1)
    cells = np.array([ray_cell(x[0], x[1], x[2], res) for x in d])
    low = dist < near[cells]
    assert not low.any(), f"{case}: {low.sum()} points nearer than their cell's bound, e.g. {pts[low][:3]}"
    if case == "hair":
        assert not near.any(), "a triangle within NEAR of the origin leaves no bound"
    else:
        # the bound is worth having: where a cell sees something, it is near its nearest point
        seen = np.isfinite(near)
        assert seen.any() and np.median(near[seen]) > 0
        nearest = np.full(len(near), np.inf)
        np.minimum.at(nearest, cells, dist)
        both = np.isfinite(nearest) & seen
        assert np.median(near[both] / nearest[both]) > 0.3, case


# -- the field, camera-style batches -------------------------------------------------------------
def _scene(rng):
    scene = vlfgl.Scene()
    scene.add(soup(60, 71, scale=3.0), name="soup")
    scene.add(tc.box(extents=(12.0, 12.0, 0.2)), pose=translate((1.5, 1.5, -1.6)), name="floor")
    ball = tc.icosphere(subdivisions=2, radius=0.4)
    ids = [scene.add(ball, dynamic=True, name=f"ball{k}") for k in range(6)]
    ids.append(scene.add(tc.box(extents=(0.6, 0.4, 0.8)), dynamic=True, name="crate"))
    kinds = ["rigid", "mirror", "aniso"]
    for k, mid in enumerate(ids):
        scene.set_pose(mid, _affine(rng, rng.uniform(-1.0, 4.0, 3), kinds[k % 3]))
    return scene, ids


def _camera_rays(scene, origin, ids, rng, n=ORIGIN_MAP_MIN_RAYS):
    """n rays from ``origin``: random directions, directions to the movers' posed vertices, edge
    points and centroids, and directions on the cube's edges and corners."""
    targets = []
    for mid in ids:
        tris = scene.mesh(mid).world_triangles()
        targets += [tris.reshape(-1, 3), edge_points(tris, rng, 1), tris.mean(axis=1)]
    targets = np.concatenate(targets)
    aimed = targets[rng.choice(len(targets), min(len(targets), n // 2), replace=False)] - origin
    s = np.array([-1.0, 1.0])
    diag = np.array([[a, b, c] for a in s for b in s for c in (-1.0, 0.0, 1.0)] +
                    [[a, 0.0, c] for a in s for c in s] + [[0.0, b, c] for b in s for c in s])
    rest = n - len(aimed) - len(diag)
    d = np.concatenate([aimed, diag, rng.normal(size=(max(rest, 0), 3))])
    return np.tile(origin, (len(d), 1)), d


def _skipped(field, o, d):
    """How many of the rays (o, d) from one point skip the scene's grids: their mover hit lies
    nearer than the static bound of their cell."""
    h = field.cast_rays(o, d)
    near = field._static_near_last
    movers = np.array([m.dynamic for m in field.scene.meshes])
    on_mover = (h.mesh_id >= 0) & movers[np.maximum(h.mesh_id, 0)]
    cells = np.array([ray_cell(x[0], x[1], x[2], RESOLUTION) for x in d])
    return int(np.sum(on_mover & (h.t * np.linalg.norm(d, axis=1) < near[cells])))


@pytest.mark.parametrize("hierarchy", [True, False])
@pytest.mark.parametrize("where", ["outside", "inside", "hair", "among"])
def test_camera_batches_through_the_origin_map_are_exact(backend, where, hierarchy, monkeypatch):
    """A batch of >= ORIGIN_MAP_MIN_RAYS rays from one point is answered through the origin map
    (stats: origin_map_entries > 0) and agrees with brute force: closest hit, occlusion, and
    t windows, after two updates of the movers' poses. Its movers traced apart, the static
    triangles go through their hierarchy (a field that keeps one) or the walk."""
    import vlfgl.field

    calls = []
    trace_bvh = vlfgl.field.trace_bvh
    monkeypatch.setattr(vlfgl.field, "trace_bvh", lambda o, *a: calls.append(len(o)) or trace_bvh(o, *a))
    rng = np.random.default_rng({"outside": 11, "inside": 12, "hair": 13, "among": 14}[where])
    scene, ids = _scene(rng)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, hierarchy=hierarchy)
    for step in range(2):
        if step:
            for k, mid in enumerate(ids):
                scene.set_pose(mid, _affine(rng, rng.uniform(-1.0, 4.0, 3), ["rigid", "mirror", "aniso"][k % 3]))
            field.update()
        if where == "outside":
            origin = np.array([1.5, -6.0, 2.0])
        elif where == "inside":
            origin = scene.mesh(ids[1]).world_triangles().reshape(-1, 3).mean(axis=0)
        elif where == "hair":
            tris = scene.mesh(ids[6]).world_triangles()
            centre = tris.reshape(-1, 3).mean(axis=0)
            corner = tris.reshape(-1, 3)[0]
            origin = corner + 1e-9 * (corner - centre)
        else:
            origin = np.mean([scene.mesh(m).world_triangles().reshape(-1, 3).mean(axis=0) for m in ids], axis=0)
        o, d = _camera_rays(scene, origin, ids, rng)
        snap = Snapshot(scene)
        assert_exact(field, snap, o, d, label=f"{where} step {step}")
        assert field.stats()["origin_map_entries"] > 0, "the batch did not go through the origin map"
        # the same origin again: the scene's grids now have the static bound around it, and
        # rays whose mover hit lies nearer than it skip them
        assert_exact(field, snap, o, d, label=f"{where} step {step} with the static bound")
        assert field.stats()["static_near_bound"]
        assert _skipped(field, o, d) > 0, "no ray skipped the scene's grids: the bound went untested"
        t = field.cast_rays(o, d).t
        finite = np.isfinite(t)
        t_max = np.where(finite, 0.5 * t, 1.0)
        assert_exact(field, snap, o, d, t_min=0.1 * np.where(finite, t, 0.0), t_max=t_max,
                     label=f"{where} step {step} windows")
    assert (sum(calls) >= len(o)) == hierarchy, calls


def test_origin_map_answers_agree_with_the_instance_grid_walk(backend):
    """The same rays from one point, once as a batch (origin map, movers' pencils) and once a
    ray at a time below ORIGIN_MAP_MIN_RAYS (the instance grid's walk): the same t and mesh
    for every ray, bit for bit. The face may differ only where two faces are hit at the same t
    (the pencils and the walk meet a mover's triangles in different orders), and both answers
    are exact against brute force."""
    rng = np.random.default_rng(21)
    scene, ids = _scene(rng)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    o, d = _camera_rays(scene, np.array([1.0, 1.0, 1.0]), ids, rng)
    whole = field.cast_rays(o, d)
    assert field.stats()["origin_map_entries"] > 0 and field.stats()["pencils"] > 0
    part = ORIGIN_MAP_MIN_RAYS - 1
    parts = [field.cast_rays(o[a:a + part], d[a:a + part]) for a in range(0, len(o), part)]
    for name in ("t", "mesh_id"):
        got = np.concatenate([getattr(p, name) for p in parts])
        assert np.array_equal(getattr(whole, name), got), name
    same_face = whole.prim_id == np.concatenate([p.prim_id for p in parts])
    for name in ("uv", "normal"):
        got = np.concatenate([getattr(p, name) for p in parts])
        assert np.array_equal(getattr(whole, name)[same_face], got[same_face]), name
    if not same_face.all():
        snap = Snapshot(scene)
        assert_exact(field, snap, o, d, label="batch (pencils)", check_occluded=False)
        rows = np.nonzero(~same_face)[0]
        assert_exact(field, snap, o[rows], d[rows], label="ray by ray (walks)", check_occluded=False)
    occ = field.occluded(o, d)
    occ_parts = np.concatenate([field.occluded(o[a:a + part], d[a:a + part]) for a in range(0, len(o), part)])
    assert np.array_equal(occ, occ_parts)


def test_no_static_bound_while_triangles_are_re_tiled(backend):
    """A deforming mesh's triangles are re-tiled into the dynamic grid, which the static bound
    does not cover: the camera's rays search the scene's grids in full, and stay exact."""
    rng = np.random.default_rng(41)
    scene, ids = _scene(rng)
    blob = scene.add(tc.icosphere(subdivisions=1, radius=0.5), dynamic=True, name="blob")
    v = scene.mesh(blob).vertices
    scene.set_vertices(blob, v * rng.uniform(0.8, 1.2, v.shape) + np.array([1.0, 1.0, 0.5]))
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    o, d = _camera_rays(scene, np.array([1.5, -6.0, 2.0]), ids + [blob], rng)
    snap = Snapshot(scene)
    for k in range(2):
        assert_exact(field, snap, o, d, label=f"deforming, cast {k}")
    assert not field.stats()["static_near_bound"]


@pytest.mark.parametrize("case", ["far_local", "grazing"])
def test_camera_batches_through_the_movers_pencils_are_exact(backend, case):
    """The movers' pencils (mover_pencils.py) with what strains their rounding: geometries whose
    own coordinates lie far from their origin (posed back beside the camera), and movers seen
    nearly edge-on at the edge of the camera's view, close and far; closest hit, occlusion and
    windows against brute force, after each of three updates."""
    rng = np.random.default_rng({"far_local": 51, "grazing": 52}[case])
    scene = vlfgl.Scene()
    scene.add(soup(40, 53, scale=3.0), name="soup")
    ball = tc.icosphere(subdivisions=2, radius=0.4)
    crate = tc.box(extents=(2.0, 0.05, 1.0))
    ids = []
    for k in range(8):
        mesh = (ball if k % 2 else crate).copy()
        if case == "far_local":
            mesh.apply_translation([1e4, -2e4, 5e3])
        ids.append(scene.add(mesh, dynamic=True, name=f"m{k}"))
    origin = np.array([0.5, -0.3, 0.2])
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    kinds = ["rigid", "mirror", "aniso"]
    for step in range(3):
        for k, mid in enumerate(ids):
            if case == "far_local":
                back = np.eye(4)
                back[:3, 3] = -np.array([1e4, -2e4, 5e3])
                P = _affine(rng, origin + rng.uniform(-3.0, 3.0, 3), kinds[k % 3]) @ back
            else:
                # a thin slab beside the origin, seen edge-on, at distances from a hair to far
                P = _affine(rng, origin + rng.choice([0.05, 0.6, 6.0]) * rng.normal(size=3), kinds[k % 3])
            scene.set_pose(mid, P)
        field.update()
        o, d = _camera_rays(scene, origin, ids, rng)
        snap = Snapshot(scene)
        for repeat in range(2):     # the second from the same point with the static bound
            assert_exact(field, snap, o, d, label=f"{case} step {step} cast {repeat}")
        assert field.stats()["pencils"] > 0
        t = field.cast_rays(o, d).t
        finite = np.isfinite(t)
        assert_exact(field, snap, o, d, t_min=0.3 * np.where(finite, t, 0.0), t_max=np.where(finite, 1.0001 * t, 2.0),
                     label=f"{case} step {step} windows")
