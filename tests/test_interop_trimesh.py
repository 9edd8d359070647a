"""vlfgl.interop.trimesh.RayMeshIntersector: trimesh's own ray tests (its tests/test_ray.py, cases
rebuilt here without its model files), answers against brute force on adversarial rays, and
against trimesh's ray_triangle intersector where it is installed."""
import numpy as np
import pytest
import trimesh
import trimesh.creation as tc

from support.rays import aimed_rays, edge_points, random_rays
from support.scenes import seven_eighths_cube, voxel_surface
from vlfgl.bruteforce import count_intersections_bruteforce, list_intersections_bruteforce
from vlfgl.interop.trimesh import T_FRONT as FRONT, RayMeshIntersector

OPTIONS = {"backend": "cpu", "level": 2, "resolution": 16}


def _with_vlfgl(mesh):
    mesh.ray = RayMeshIntersector(mesh, **OPTIONS)
    return mesh


def unit_cube():
    return _with_vlfgl(tc.box(extents=(1.0, 1.0, 1.0)))


def unit_sphere():
    return _with_vlfgl(tc.icosphere(subdivisions=3))


# -- trimesh's test_ray.py cases ----------------------------------------------------------------
def test_rps_and_empty_queries_return_arrays():
    sphere = unit_sphere()
    rng = np.random.default_rng(0)
    o = rng.random((2000, 3))
    o[:, 2] = -5
    for d, hits in (([0, 0, 1], True), ([0, 1, 0], False)):
        dirs = np.tile(d, (len(o), 1))
        a = sphere.ray.intersects_id(o, dirs)
        b = sphere.ray.intersects_location(o, dirs)
        assert all(isinstance(x, np.ndarray) for x in a + b)
        assert (len(a[0]) > 0) == hits
        # a unit sphere crossed along z: two crossings where the ray meets it, none elsewhere
        if hits:
            meets = np.hypot(o[:, 0], o[:, 1]) < 0.98
            counts = np.bincount(a[1], minlength=len(o))
            assert np.all(counts[meets] == 2)


def test_contains():
    mesh = unit_cube()
    assert mesh.ray.contains_points(mesh.vertices / 1.5).all()
    assert not mesh.ray.contains_points(mesh.vertices * 1.5).any()
    rng = np.random.default_rng(1)
    assert not mesh.ray.contains_points(rng.random((30, 3)) * 100 + 1.0 + mesh.bounds[1]).any()
    assert mesh.ray.contains_points([mesh.center_mass]).all()
    assert mesh.contains([[0.1, 0.2, -0.3]]).all()     # trimesh's own method goes through mesh.ray


def test_on_vertex():
    """Rays from the box's centre through each of its corners: one hit each, though every
    corner is shared by six triangles."""
    m = _with_vlfgl(tc.box())
    origins = np.zeros_like(m.vertices)
    assert m.ray.intersects_any(ray_origins=origins, ray_directions=m.vertices).all()
    _, index_ray, _ = m.ray.intersects_location(ray_origins=origins, ray_directions=m.vertices)
    assert (np.bincount(index_ray, minlength=len(origins)) == 1).all()


def test_on_edge():
    m = _with_vlfgl(seven_eighths_cube())
    assert m.is_watertight
    points = [[4.5, 0, -23], [4.5, 0, -2], [0, -1e-6, 0.0], [0, 0, -1]]
    truth = [False, True, True, True]
    assert (m.ray.contains_points(points) == truth).all()
    assert (trimesh.ray.ray_util.contains_points(m.ray, points) == truth).all()


def test_multiple_hits():
    f = 1000.0
    h, w = 256, 256
    grid = np.stack(np.meshgrid(np.arange(-h / 2, h / 2 + 1, 2.0), np.arange(-w / 2, w / 2 + 1, 2.0)), -1)
    dirs = np.column_stack((grid.reshape(-1, 2), np.full(grid.size // 2, f)))
    origins = np.tile([0, 0, -15.0], (len(dirs), 1))
    cube = _with_vlfgl(tc.box(extents=[2, 2, 2]))
    first, _ = cube.ray.intersects_id(ray_origins=origins, ray_directions=dirs, multiple_hits=False)
    assert len(np.unique(first)) == 2
    every, _ = cube.ray.intersects_id(ray_origins=origins, ray_directions=dirs, multiple_hits=True)
    assert len(np.unique(every)) > 2


def test_contain_single_on_an_open_mesh():
    """Not watertight (a box with one face open): every point answers, none fails."""
    filled = np.ones((3, 3, 3), bool)
    mesh = voxel_surface(filled)
    mesh.update_faces(np.flatnonzero(mesh.face_normals[:, 2] < 0.5))     # the top open
    mesh = _with_vlfgl(mesh)
    points = trimesh.primitives.Box(bounds=mesh.bounds).sample_grid(step=0.5)
    assert len(mesh.ray.contains_points(points)) == len(points)
    for point in mesh.bounding_box.vertices:
        mesh.ray.contains_points([point])


def test_box():
    """Rays along z over a grid across the cube: each hit lies above its origin, on the top or
    bottom face."""
    mesh = unit_cube()
    lo, hi = mesh.bounds[0, :2] - 0.02, mesh.bounds[1, :2] + 0.02
    xy = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], 100), np.linspace(lo[1], hi[1], 100)), -1).reshape(-1, 2)
    origins = np.column_stack((xy, np.full(len(xy), -100.0)))
    vectors = np.tile([0, 0, 1.0], (len(origins), 1))
    pos, ray, _ = mesh.ray.intersects_location(ray_origins=origins, ray_directions=vectors)
    assert len(pos) > 0
    assert np.array_equal(pos[:, :2], origins[ray][:, :2])
    assert np.all(np.isclose(pos[:, 2, None], mesh.bounds[:, 2]).any(axis=1))


def test_no_duplicate_hits_at_large_coordinates():
    """A 10,000-unit box, a ray from the middle of its top face straight down: it leaves that
    face (not a hit in front of it) and hits the bottom once."""
    mesh = _with_vlfgl(tc.box())
    mesh.apply_scale(10000.0)
    index_tri, _ = mesh.ray.intersects_id([[0.0, 0.0, 5000.0]], [[0.0, 0.0, -1.0]], multiple_hits=True)
    assert len(index_tri) == 1


# -- beyond trimesh's own tests ---------------------------------------------------------------
def test_crossings_are_brute_force_hits_with_edges_merged():
    """Every listed crossing is a brute-force hit, and brute force's hits are the crossings plus
    the faces around the same edge or vertex, on rays through vertices and edges."""
    mesh = _with_vlfgl(tc.icosphere(subdivisions=2))
    tris = mesh.triangles
    rng = np.random.default_rng(2)
    targets = np.concatenate([mesh.vertices, edge_points(tris, rng, 0)])
    o, d = aimed_rays(targets, tris, rng)
    o2, d2 = random_rays(tris, 2000, rng)
    o, d = np.concatenate([o, o2]), np.concatenate([d, d2])
    index_tri, index_ray, loc = mesh.ray.intersects_id(o, d, return_locations=True)
    brute = list_intersections_bruteforce(np.asarray(tris), o, d, t_min=FRONT)
    pairs = set(zip(brute.ray_ids.tolist(), brute.prim_id.tolist()))
    assert set(zip(index_ray.tolist(), index_tri.tolist())) <= pairs
    counts = np.bincount(index_ray, minlength=len(o))
    want = np.diff(brute.ray_splits)
    assert np.all(counts <= want)
    assert np.all((counts > 0) == (want > 0))
    # a ray through a vertex or edge of this convex mesh crosses it at most twice
    assert counts.max() <= 2
    first = mesh.ray.intersects_first(o, d)
    assert np.array_equal(first >= 0, want > 0)
    assert np.array_equal(mesh.ray.intersects_any(o, d), want > 0)
    assert np.array_equal(count_intersections_bruteforce(np.asarray(tris), o, d, t_min=FRONT),
                          want)


@pytest.mark.parametrize("theirs_module", ["rtree", "embreex"])
def test_against_trimesh_intersectors(theirs_module):
    """Where trimesh's own intersectors run (ray_triangle needs rtree, ray_pyembree embreex), the
    same faces first and the same number of crossings, on rays that stay clear of edges (where
    their tolerances and float32 decide)."""
    pytest.importorskip(theirs_module)
    if theirs_module == "rtree":
        from trimesh.ray.ray_triangle import RayMeshIntersector as TrimeshIntersector
    else:
        from trimesh.ray.ray_pyembree import RayMeshIntersector as TrimeshIntersector

    mesh = tc.icosphere(subdivisions=3)
    ours = RayMeshIntersector(mesh, **OPTIONS)
    theirs = TrimeshIntersector(mesh)
    rng = np.random.default_rng(4)
    o, d = random_rays(mesh.triangles, 3000, rng)
    mine = ours.intersects_first(o, d)
    other = theirs.intersects_first(o, d)
    hits = ours.field.cast_rays(o, d)
    clear = np.ones(len(o), bool)
    clear[mine >= 0] = np.min(np.column_stack([hits.uv[mine >= 0], 1 - hits.uv[mine >= 0].sum(1)]), 1) > 1e-6
    assert clear.mean() > 0.95
    assert np.array_equal(mine[clear], other[clear])
    count_ours = np.bincount(ours.intersects_id(o, d)[1], minlength=len(o))
    count_theirs = np.bincount(theirs.intersects_id(o, d)[1], minlength=len(o))
    assert np.array_equal(count_ours[clear], count_theirs[clear])


def test_max_hits_and_bad_input():
    sphere = unit_sphere()
    o = np.array([[0.0, 0.0, -5.0], [0.1, 0.0, -5.0]])
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    loc, ray, _ = sphere.ray.intersects_location(o, d, max_hits=1)
    assert ray.tolist() == [0, 1]
    first, _, _ = sphere.ray.intersects_location(o, d, multiple_hits=False)
    assert np.array_equal(loc, first)
    with pytest.raises(ValueError, match="ray_directions"):
        sphere.ray.intersects_id(o, d[:1])
    with pytest.raises(ValueError, match="ray_origins"):
        sphere.ray.intersects_any(o.ravel(), d.ravel())
    with pytest.raises(ValueError, match="mesh"):
        RayMeshIntersector(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="ray_directions: row 1 has zero length"):
        sphere.ray.intersects_id(o, [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="ray_origins: row 0 is not finite"):
        sphere.ray.intersects_first([[np.nan, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    # a changed mesh gets a new field
    before = sphere.ray.field
    sphere.apply_translation([10.0, 0.0, 0.0])
    assert sphere.ray.field is not before
    assert not sphere.ray.intersects_any(o, d).any()
    sphere.ray.close()
    assert sphere.ray._field is None and not sphere.ray.intersects_any(o, d).any()
