"""vlfgl.interop.open3d.RaycastingScene: the applicable tests of Open3D's own
python/test/t/geometry/test_raycasting_scene.py (the ray queries and occupancy; its closest-point
and distance queries are not ray queries), rebuilt with numpy arrays, so that they run without
Open3D; compared with Open3D itself where it is installed."""
import numpy as np
import pytest
import trimesh.creation as tc

from support.rays import random_rays
from vlfgl.bruteforce import count_intersections_bruteforce
from vlfgl.interop.open3d import RaycastingScene

OPTIONS = {"backend": "cpu", "level": 2, "resolution": 16}
TRIANGLE = (np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], np.float32), np.array([[0, 1, 2]], np.uint32))
RAYS = np.array([[0.2, 0.1, 1, 0, 0, -1], [10, 10, 10, 1, 0, 0]], np.float32)
BOX_RAYS = np.array([[0.5, 0.5, -1, 0, 0, 1], [0.5, 0.5, 0.5, 0, 0, 1], [10, 10, 10, 1, 0, 0]], np.float32)


def _triangle_scene():
    scene = RaycastingScene(**OPTIONS)
    return scene, scene.add_triangles(*TRIANGLE)


def _box_scene():
    """Open3D's create_box: the unit cube [0, 1]^3, each face split along a diagonal."""
    box = tc.box()
    box.apply_translation([0.5, 0.5, 0.5])
    scene = RaycastingScene(**OPTIONS)
    scene.add_triangles(box.vertices.astype(np.float32), box.faces.astype(np.uint32))
    return scene


def test_cast_rays():
    scene, geom_id = _triangle_scene()
    ans = scene.cast_rays(RAYS)
    assert ans["geometry_ids"][0] == geom_id
    assert np.isclose(ans["t_hit"][0], 1.0)
    assert ans["geometry_ids"][1] == RaycastingScene.INVALID_ID
    assert np.isinf(ans["t_hit"][1])


def test_cast_lots_of_rays():
    scene, _ = _triangle_scene()
    rays = np.random.RandomState(123).rand(765432, 6).astype(np.float32)
    ans = scene.cast_rays(rays)
    assert ans["t_hit"].shape == (765432,)


def test_test_occlusions():
    scene, _ = _triangle_scene()
    ans = scene.test_occlusions(RAYS)
    assert ans[0] and not ans[1]
    assert not scene.test_occlusions(RAYS, tfar=0.5).any()
    assert not scene.test_occlusions(RAYS, tnear=1.5).any()
    lots = scene.test_occlusions(np.random.RandomState(123).rand(765432, 6).astype(np.float32))
    assert lots.shape == (765432,)


def test_add_triangle_mesh_and_count_intersections():
    box = tc.box()
    box.apply_translation([0.5, 0.5, 0.5])
    scene = RaycastingScene(**OPTIONS)
    scene.add_triangles(box)                      # a mesh object, as Open3D takes its own
    np.testing.assert_equal(scene.count_intersections(BOX_RAYS), [2, 1, 0])
    np.testing.assert_equal(_box_scene().count_intersections(BOX_RAYS), [2, 1, 0])
    _ = _box_scene().count_intersections(np.random.RandomState(123).rand(123456, 6).astype(np.float32))


def test_list_intersections():
    scene = _box_scene()
    ans = scene.list_intersections(BOX_RAYS)
    np.testing.assert_allclose(ans["t_hit"], [1.0, 2.0, 0.5], rtol=1e-6, atol=1e-6)
    assert ans["ray_splits"].tolist() == [0, 2, 3, 3]
    assert ans["ray_ids"].tolist() == [0, 0, 1]
    _ = scene.list_intersections(np.random.RandomState(123).rand(123456, 6).astype(np.float32))


def test_compute_occupancy():
    scene = _box_scene()
    np.testing.assert_allclose(scene.compute_occupancy(np.array([[0.5, 0.5, 0.5], [-0.5, -0.5, -0.5]])), [1.0, 0.0])


@pytest.mark.parametrize("shape", ([11], [1, 2, 3], [32, 14]))
def test_output_shapes(shape):
    scene, _ = _triangle_scene()
    rs = np.random.RandomState(123)
    rays = rs.uniform(size=shape + [6]).astype(np.float32)
    points = rs.uniform(size=shape + [3]).astype(np.float32)
    assert list(scene.count_intersections(rays).shape) == shape
    assert list(scene.compute_occupancy(points).shape) == shape
    last_dim = {"t_hit": [], "geometry_ids": [], "primitive_ids": [], "primitive_uvs": [2],
                "primitive_normals": [3], "ray_ids": [], "ray_splits": []}
    for k, v in scene.cast_rays(rays).items():
        assert list(v.shape) == shape + last_dim[k], k
    ans = scene.list_intersections(rays)
    nx = int(np.sum(scene.count_intersections(rays)))
    for k, v in ans.items():
        alt = [int(np.prod(shape)) + 1] if k == "ray_splits" else [nx]
        assert list(v.shape) == alt + last_dim[k], k


def test_sphere_occupancy_on_a_grid():
    """Open3D's test_sphere_wrong_occupancy grid (points in line with a sphere's vertices and
    edges) around a radius-0.8 sphere: inside exactly where the sphere holds the point."""
    sphere = tc.icosphere(subdivisions=3, radius=0.8)
    scene = RaycastingScene(**OPTIONS)
    scene.add_triangles(sphere)
    lo, hi = sphere.vertices.min(0) * 1.1, sphere.vertices.max(0) * 1.1
    axes = np.linspace(lo, hi, num=6)
    points = np.stack(np.meshgrid(*axes.T), axis=-1)
    occupancy = scene.compute_occupancy(points)
    radius = np.linalg.norm(points, axis=-1)
    assert occupancy.shape == (6, 6, 6)
    np.testing.assert_equal(occupancy, (radius < 0.79).astype(np.float32))
    assert scene.compute_occupancy(points, nsamples=3).tolist() == occupancy.tolist()
    with pytest.raises(ValueError, match="nsamples"):
        scene.compute_occupancy(points, nsamples=2)


def test_crossings_against_brute_force():
    """count_intersections: brute force's hits less those at the same point of a ray (the faces
    around an edge or vertex), on random rays; never more, and zero only where brute force has
    none."""
    sphere = tc.icosphere(subdivisions=2)
    scene = RaycastingScene(**OPTIONS)
    scene.add_triangles(sphere)
    o, d = random_rays(sphere.triangles, 4000, np.random.default_rng(9))
    got = scene.count_intersections(np.concatenate([o, d], axis=1))
    want = count_intersections_bruteforce(np.asarray(sphere.triangles), o, d)
    assert np.all(got <= want) and np.array_equal(got > 0, want > 0)
    assert np.mean(got == want) > 0.99


def test_errors():
    scene = RaycastingScene(**OPTIONS)
    with pytest.raises(ValueError, match="no geometry"):
        scene.cast_rays(RAYS)
    scene.add_triangles(*TRIANGLE)
    with pytest.raises(ValueError, match="rays"):
        scene.cast_rays(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="query_points"):
        scene.compute_occupancy(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="vertex_positions"):
        scene.add_triangles(object())
    # errors name the arguments as Open3D's callers pass them
    with pytest.raises(ValueError, match="triangle_indices: row 0 indexes past"):
        scene.add_triangles(np.eye(3), np.array([[0, 1, 5]]))
    with pytest.raises(ValueError, match=r"rays \(columns 3-5, the directions\): row 1 has zero length"):
        scene.count_intersections(np.array([[0, 0, 1, 0, 0, -1], [0, 0, 1, 0, 0, 0]], np.float32))
    with pytest.raises(ValueError, match="tnear"):
        scene.test_occlusions(RAYS, tnear=np.nan)
    with pytest.raises(ValueError, match="query_points: row 0 is not finite"):
        scene.compute_occupancy(np.array([[np.inf, 0.0, 0.0]]))
    assert "1 geometries" in repr(scene)
    scene.cast_rays(RAYS)
    scene.close()                         # the field goes; the next query builds it again
    assert scene._field is None and scene.cast_rays(RAYS)["geometry_ids"][0] == 0


def test_the_same_answers_as_open3d():
    """Where Open3D is installed: its tensors in, tensors out, and the same faces and counts as
    its RaycastingScene on rays clear of edges (where float32 decides for Open3D)."""
    o3d = pytest.importorskip("open3d")
    sphere = tc.icosphere(subdivisions=3)
    ours = RaycastingScene(**OPTIONS)
    ours.add_triangles(o3d.core.Tensor(sphere.vertices.astype(np.float32)),
                       o3d.core.Tensor(sphere.faces.astype(np.uint32)))
    theirs = o3d.t.geometry.RaycastingScene()
    theirs.add_triangles(o3d.core.Tensor(sphere.vertices.astype(np.float32)),
                         o3d.core.Tensor(sphere.faces.astype(np.uint32)))
    o, d = random_rays(sphere.triangles, 3000, np.random.default_rng(10))
    rays = o3d.core.Tensor(np.concatenate([o, d], axis=1).astype(np.float32))
    a, b = ours.cast_rays(rays), theirs.cast_rays(rays)
    assert isinstance(a["t_hit"], o3d.core.Tensor)
    uv = a["primitive_uvs"].numpy()
    clear = np.isinf(a["t_hit"].numpy()) | (np.min(np.column_stack([uv, 1 - uv.sum(1)]), 1) > 1e-4)
    assert clear.mean() > 0.95
    assert np.array_equal(a["primitive_ids"].numpy()[clear], b["primitive_ids"].numpy()[clear])
    np.testing.assert_allclose(a["t_hit"].numpy()[clear], b["t_hit"].numpy()[clear], rtol=1e-4)
    counts_a = ours.count_intersections(rays).numpy()
    counts_b = theirs.count_intersections(rays).numpy()
    assert np.mean(counts_a == counts_b) > 0.99
    # Open3D's own meshes, tensor and legacy: its create_box, and its test's counts
    for mesh in (o3d.t.geometry.TriangleMesh.create_box(), o3d.geometry.TriangleMesh.create_box()):
        box = RaycastingScene(**OPTIONS)
        box.add_triangles(mesh)
        np.testing.assert_equal(box.count_intersections(o3d.core.Tensor(BOX_RAYS)).numpy(), [2, 1, 0])
        np.testing.assert_allclose(box.list_intersections(BOX_RAYS)["t_hit"], [1.0, 2.0, 0.5])
