"""Multi-hit queries (count_intersections, list_intersections) against brute force over every
triangle, and the rule for an origin on a face (t = 0).

Every comparison is exact: the same hits per ray, in the same order (t, mesh, face), the same t
and uv to the bit, on the static grid, instanced movers, deforming meshes, both backends, with the
adversarial ray families of the static suite (through vertices and edges, along the axes and the
stored directions, grazing, from on a triangle)."""
import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
from support.rays import random_rays, standard_ray_cases
from support.scenes import pose, soup
from vlfgl.bruteforce import cast_rays_bruteforce, count_intersections_bruteforce, list_intersections_bruteforce

LEVEL, RES = 2, 16


def _assert_lists_equal(got, want, label=""):
    assert np.array_equal(got.ray_splits, want.ray_splits), f"{label}: hit counts differ"
    for name in ("ray_ids", "t", "mesh_id", "prim_id", "uv"):
        a, b = getattr(got, name), getattr(want, name)
        bad = np.flatnonzero(~np.all((a == b).reshape(len(a), -1), axis=1)) if len(a) else []
        assert len(bad) == 0, f"{label}: {name} differs at hit {bad[0]}: {a[bad[0]]} vs {b[bad[0]]}"


def _mixed_scene():
    """A closed sphere and box (static), an instanced torus-like mover posed with a shear, a
    soup, and a deforming sphere moved by set_vertices."""
    sc = vlfgl.Scene()
    sphere = tc.icosphere(2)
    sc.add((sphere.vertices.copy(), sphere.faces))
    sc.add((tc.box().vertices * [3.0, 0.4, 3.0] + [0.0, -1.6, 0.0], tc.box().faces))
    sc.add(soup(60, 3, offset=(1.5, 0.5, -1.0)))
    mover = sc.add(tc.capsule(height=1.0, radius=0.3), dynamic=True)
    shear = pose((1, 1, 0), 0.7, (-1.4, 0.6, 0.3))
    shear[0, 1] = 0.3
    sc.set_pose(mover, shear)
    blob = sc.add((sphere.vertices * 0.4 + [0.0, 1.4, 0.0], sphere.faces), dynamic=True)
    sc.set_vertices(blob, sphere.vertices * [0.5, 0.3, 0.4] + [0.2, 1.3, 0.1])
    return sc


def test_lists_and_counts_match_brute_force(backend):
    sc = _mixed_scene()
    rng = np.random.default_rng(7)
    with vlfgl.VisibilityField(sc, level=LEVEL, resolution=RES, backend=backend) as field:
        field.update()
        tris = sc.all_triangles()[0]
        for name, (o, d) in {"random": random_rays(tris, 3000, rng),
                             **standard_ray_cases(tris, field.directions, rng, 1600)}.items():
            want = list_intersections_bruteforce(sc, o, d)
            got = field.list_intersections(o, d)
            _assert_lists_equal(got, want, name)
            assert np.array_equal(field.count_intersections(o, d), np.diff(want.ray_splits)), name
        # after the movers move: the instance grid and the dynamic lists of the new generation
        sc.set_pose(3, pose((0, 0, 1), 1.9, (1.2, -0.2, 1.1)))
        sc.set_vertices(4, sc.mesh(4).vertices * 1.1)
        field.update()
        o, d = random_rays(tris, 3000, rng)
        _assert_lists_equal(field.list_intersections(o, d), list_intersections_bruteforce(sc, o, d), "moved")


def test_windows_and_the_first_hit(backend):
    """t_min / t_max per ray cut the list as brute force does; the first listed hit is
    cast_rays' hit."""
    sc = _mixed_scene()
    rng = np.random.default_rng(8)
    tris = sc.all_triangles()[0]
    o, d = random_rays(tris, 4000, rng)
    lo = rng.uniform(0.0, 2.0, len(o)) * (rng.random(len(o)) < 0.5)
    hi = lo + rng.exponential(3.0, len(o))
    with vlfgl.VisibilityField(sc, level=LEVEL, resolution=RES, backend=backend) as field:
        field.update()
        got = field.list_intersections(o, d, t_min=lo, t_max=hi)
        _assert_lists_equal(got, list_intersections_bruteforce(sc, o, d, lo, hi), "windows")
        hits = field.cast_rays(o, d, t_min=lo, t_max=hi)
        counts = got.counts
        first = got.ray_splits[:-1][counts > 0]
        assert np.array_equal(got.t[first], hits.t[counts > 0])
        assert np.array_equal(np.isfinite(hits.t), counts > 0)
        assert np.array_equal(field.occluded(o, d, t_min=lo, t_max=hi), counts > 0)


def test_edges_and_vertices_count_as_the_watertight_test_says():
    """A ray through a shared edge hits both faces, through a vertex every face around it
    (each once, however many tiles list them): the counts are brute force's."""
    box = tc.box()
    sc = vlfgl.Scene()
    sc.add(box)
    rng = np.random.default_rng(3)
    verts = box.vertices
    edges = box.vertices[box.edges_unique].mean(axis=1)
    targets = np.concatenate([verts, edges, [[0.5, 0.5, 0.5], [0.0, 0.0, 0.5]]])
    o = np.repeat(targets, 40, axis=0) - rng.normal(size=(len(targets) * 40, 3)) * 3.0
    d = np.repeat(targets, 40, axis=0) - o
    field = vlfgl.VisibilityField(sc, level=LEVEL, resolution=RES, backend="cpu")
    want = count_intersections_bruteforce(sc, o, d)
    assert np.array_equal(field.count_intersections(o, d), want)
    # along +z through the middle of the bottom face: its diagonal is a shared edge
    straight = field.list_intersections([[0.0, 0.0, -1.0]], [[0.0, 0.0, 1.0]])
    assert straight.counts.tolist() == [4] and np.array_equal(straight.t, [0.5, 0.5, 1.5, 1.5])


def test_image_shapes_and_arguments():
    sc = vlfgl.Scene()
    sc.add(tc.icosphere(1))
    field = vlfgl.VisibilityField(sc, level=1, resolution=8, backend="cpu")
    rng = np.random.default_rng(0)
    o = rng.normal(size=(2, 3, 5, 3)) * 3
    d = -o + rng.normal(size=o.shape) * 0.3
    counts = field.count_intersections(o, d)
    assert counts.shape == (2, 3, 5) and counts.dtype == np.int64
    lists = field.list_intersections(o, d)
    assert lists.shape == (2, 3, 5) and len(lists.ray_splits) == 31
    assert np.array_equal(lists.counts, counts)
    assert np.array_equal(lists.ray_ids, np.repeat(np.arange(30), counts.reshape(-1)))
    assert "30 rays" in repr(lists)
    r = int(np.argmax(counts.reshape(-1)))
    assert len(lists.of_ray(r)["t"]) == counts.reshape(-1)[r]
    empty = field.list_intersections(np.zeros((0, 3)), np.zeros((0, 3)))
    assert len(empty) == 0 and empty.ray_splits.tolist() == [0]
    with pytest.raises(TypeError):
        field.count_intersections(o, d, 0.0)          # the window is keyword-only
    with pytest.raises(ValueError, match="directions"):
        field.count_intersections([[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="t_max"):
        field.list_intersections(o, d, t_max=np.ones(3))


def test_an_origin_on_a_face_meets_it_at_zero():
    """Origins exactly on a box's faces: with t_min = 0 the face is hit at t = 0 every time, in
    the field and in brute force alike (rounding once left it to a coin toss); with t_min > 0
    it is not."""
    box = tc.box(extents=(2.0, 3.0, 1.5))
    rng = np.random.default_rng(5)
    n = 4000
    f = rng.integers(0, len(box.faces), n)
    tri = box.triangles[f]
    o = np.einsum("nk,nkj->nj", rng.dirichlet([1, 1, 1], n), tri)
    axis = np.abs(box.face_normals[f]).argmax(1)
    o[np.arange(n), axis] = tri[np.arange(n), 0, axis]       # exactly on the face's plane
    d = rng.normal(size=(n, 3))
    sc = vlfgl.Scene()
    sc.add(box)
    field = vlfgl.VisibilityField(sc, level=LEVEL, resolution=RES, backend="cpu")
    hits = field.cast_rays(o, d)
    assert np.all(hits.t == 0.0)
    assert np.array_equal(hits.t, cast_rays_bruteforce(sc, o, d).t)
    assert np.all(field.count_intersections(o, d) >= 1)
    later = field.cast_rays(o, d, t_min=1e-9)
    assert np.array_equal(later.t, cast_rays_bruteforce(sc, o, d, 1e-9).t)
    assert np.array_equal(later.prim_id, cast_rays_bruteforce(sc, o, d, 1e-9).prim_id)


def test_rays_with_many_hits(backend):
    """150 parallel squares one behind the other: rays through the stack hit 150 to 300 faces
    (past the counting pass's kept hits and its first scratch, which grows), in order."""
    from support.scenes import plane_grid

    v, f = plane_grid(k=1, size=1.0)
    sc = vlfgl.Scene()
    for z in range(150):
        sc.add((v + [0.0, 0.0, 0.01 * z], f))
    rng = np.random.default_rng(12)
    o = np.column_stack([rng.uniform(0.3, 0.7, (300, 2)), np.full(300, -1.0)])
    d = np.column_stack([rng.uniform(-0.05, 0.05, (300, 2)), np.ones(300)])
    o[:20, :2] = 0.5        # through the squares' shared diagonal: both faces of every square
    d[:20, :2] = 0.0
    with vlfgl.VisibilityField(sc, level=LEVEL, resolution=RES, backend=backend) as field:
        got = field.list_intersections(o, d)
        _assert_lists_equal(got, list_intersections_bruteforce(sc, o, d), "stack")
        assert got.counts.max() == 300 and got.counts.min() >= 1
        assert np.all(np.diff(got.t)[np.diff(got.ray_ids) == 0] >= 0)


def test_merging_and_containment():
    """merge_coincident: the faces of one mesh around an edge are one crossing, two meshes at
    the same t stay two; contains_points on nested closed meshes and a torus."""
    box = tc.box()
    sc = vlfgl.Scene()
    sc.add(box)
    sc.add(tc.box(extents=(0.5, 0.5, 0.5), transform=np.eye(4)))
    sc.add((box.vertices + [2.0, 0.0, 0.0], box.faces))
    sc.add((box.vertices + [2.0, 0.0, 0.0], box.faces))          # the same box twice: two meshes
    field = vlfgl.VisibilityField(sc, level=1, resolution=8, backend="cpu")
    lists = field.list_intersections([[0.0, 0.0, -2.0], [2.0, 0.0, -2.0]], [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    assert lists.counts.tolist() == [8, 8]                       # every diagonal hit twice
    merged = lists.merge_coincident(1e-9)
    assert merged.counts.tolist() == [4, 4]
    assert merged.mesh_id[:4].tolist() == [0, 1, 1, 0] and sorted(merged.mesh_id[4:].tolist()) == [2, 2, 3, 3]
    with pytest.raises(ValueError, match="t_tolerance"):
        lists.merge_coincident([1e-9, 1e-9, 1e-9])
    pts = np.array([[0.1, 0.1, 0.1], [0.4, 0.0, 0.0], [0.6, 0.0, 0.0], [2.0, 0.1, 0.2], [9.0, 0.0, 0.0]])
    # inside the inner box: inside both surfaces (even); between them: inside one (odd)
    assert field.contains_points(pts).tolist() == [False, True, False, False, False]
    torus = tc.torus(major_radius=1.0, minor_radius=0.3)
    tf = vlfgl.VisibilityField(vlfgl.Scene.from_trimesh(torus), level=2, resolution=16, backend="cpu")
    rng = np.random.default_rng(4)
    p = rng.uniform(-1.4, 1.4, (3000, 3)) * [1.0, 1.0, 0.3]
    ring = np.hypot(np.hypot(p[:, 0], p[:, 1]) - 1.0, p[:, 2])
    clear = np.abs(ring - 0.3) > 0.02                             # away from the faceted surface
    assert np.array_equal(tf.contains_points(p)[clear], (ring < 0.3)[clear])
    assert tf.contains_points(p.reshape(30, 100, 3)).shape == (30, 100)
    with pytest.raises(ValueError, match="points"):
        tf.contains_points([[np.nan, 0.0, 0.0]])
