"""The origin map (origin_map.py): a batch of rays from one point gets its movers from a cube map
of directions around that point instead of the instance grid's walk.

Two kinds of check: the map itself is conservative (every direction from the origin towards a
point of a mover's padded box falls in a cell that lists the mover), and a field answering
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
from vlfgl.origin_map import OriginMap, ray_cell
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


@pytest.mark.parametrize("where", ["outside", "inside", "hair", "among"])
def test_camera_batches_through_the_origin_map_are_exact(backend, where):
    """A batch of >= ORIGIN_MAP_MIN_RAYS rays from one point is answered through the origin map
    (stats: origin_map_entries > 0) and agrees with brute force: closest hit, occlusion, and
    t windows, after two updates of the movers' poses."""
    rng = np.random.default_rng({"outside": 11, "inside": 12, "hair": 13, "among": 14}[where])
    scene, ids = _scene(rng)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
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
        t = field.cast_rays(o, d).t
        finite = np.isfinite(t)
        t_max = np.where(finite, 0.5 * t, 1.0)
        assert_exact(field, snap, o, d, t_min=0.1 * np.where(finite, t, 0.0), t_max=t_max,
                     label=f"{where} step {step} windows")


def test_origin_map_answers_equal_the_instance_grid_walk(backend):
    """The same rays from one point, once as a batch (origin map) and once a ray at a time below
    ORIGIN_MAP_MIN_RAYS (the instance grid): identical answers."""
    rng = np.random.default_rng(21)
    scene, ids = _scene(rng)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    o, d = _camera_rays(scene, np.array([1.0, 1.0, 1.0]), ids, rng)
    whole = field.cast_rays(o, d)
    assert field.stats()["origin_map_entries"] > 0
    part = ORIGIN_MAP_MIN_RAYS - 1
    parts = [field.cast_rays(o[a:a + part], d[a:a + part]) for a in range(0, len(o), part)]
    for name in ("t", "mesh_id", "prim_id", "uv", "normal"):
        got = np.concatenate([getattr(p, name) for p in parts])
        assert np.array_equal(getattr(whole, name), got), name
    occ = field.occluded(o, d)
    occ_parts = np.concatenate([field.occluded(o[a:a + part], d[a:a + part]) for a in range(0, len(o), part)])
    assert np.array_equal(occ, occ_parts)
