"""Bad input raises ValueError naming the argument and the first offending row; odd but valid
input (degenerate triangles, empty scenes, other dtypes and memory orders) is accepted."""
import re

import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
from support.oracle import Snapshot, assert_exact
from support.rays import random_rays
from support.scenes import degenerate_triangles, soup, translate, tris_mesh


def _raises(fn, *names, row=None):
    """fn() raises ValueError whose message names one of ``names`` (and ``row N`` if given)."""
    with pytest.raises(ValueError) as exc:
        fn()
    msg = str(exc.value)
    assert any(re.search(rf"\b{re.escape(n)}\b", msg) for n in names), \
        f"message does not name {names}: {msg!r}"
    if row is not None:
        assert re.search(rf"\brow {row}\b", msg), f"message does not name row {row}: {msg!r}"
    return msg


@pytest.fixture(scope="module")
def scene():
    s = vlfgl.Scene()
    s.add(soup(30, 50))
    s.add(tc.icosphere(subdivisions=1, radius=0.3), dynamic=True, pose=translate((2.0, 0.0, 0.0)))
    return s


@pytest.fixture(scope="module")
def fields(scene):
    from support.gl import gl_unavailable_reason

    out = {"cpu": vlfgl.VisibilityField(scene, level=1, resolution=8, backend="cpu")}
    if gl_unavailable_reason() is None:
        out["gl"] = vlfgl.VisibilityField(scene, level=1, resolution=8, backend="gl")
    return out


@pytest.fixture
def field(fields, backend):
    return fields[backend]


def _rays(n=6, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 2, (n, 3)), rng.normal(size=(n, 3))


# -- geometry ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_vertices(value):
    v, f = soup(5, 1)
    v[7, 2] = value
    v[11, 0] = value
    _raises(lambda: vlfgl.Scene().add((v, f)), "vertices", "mesh.vertices", row=7)


def test_faces_past_the_vertex_count_negative_and_non_integer():
    v, f = soup(5, 2)                         # 15 vertices
    bad = f.copy()
    bad[2, 1] = 15
    _raises(lambda: vlfgl.Scene().add((v, bad)), "faces", "mesh.faces", row=2)
    neg = f.copy()
    neg[3, 0] = -1
    _raises(lambda: vlfgl.Scene().add((v, neg)), "faces", "mesh.faces", row=3)
    frac = f.astype(float)
    frac[4, 2] = 1.5
    _raises(lambda: vlfgl.Scene().add((v, frac)), "faces", "mesh.faces", row=4)
    nan = f.astype(float)
    nan[1, 2] = np.nan
    _raises(lambda: vlfgl.Scene().add((v, nan)), "faces", "mesh.faces", row=1)


@pytest.mark.parametrize("faces", [np.zeros((3, 4), int), np.zeros(9, int), np.zeros((2, 3, 1), int),
                                   np.array([["a", "b", "c"]])])
def test_faces_of_the_wrong_shape_or_type(faces):
    v, _ = soup(5, 3)
    _raises(lambda: vlfgl.Scene().add((v, faces)), "faces", "mesh.faces")


@pytest.mark.parametrize("verts", [np.zeros((5, 2)), np.zeros(15), np.zeros((5, 3, 1)),
                                   np.array([["a", "b", "c"]] * 5)])
def test_vertices_of_the_wrong_shape_or_type(verts):
    _raises(lambda: vlfgl.Scene().add((verts, np.zeros((1, 3), int))), "vertices", "mesh.vertices")


def test_mesh_that_is_neither_trimesh_nor_pair():
    _raises(lambda: vlfgl.Scene().add("bunny.ply"), "mesh")
    _raises(lambda: vlfgl.Scene().add((np.zeros((3, 3)),)), "mesh")
    _raises(lambda: vlfgl.Scene.from_trimesh("x"), "obj")


# -- poses and mesh ids ---------------------------------------------------------------------------
@pytest.mark.parametrize("mesh_id", [99, 2, -1, 1.0, "0", None, True])
def test_unknown_mesh_id(scene, mesh_id):
    _raises(lambda: scene.set_pose(mesh_id, np.eye(4)), "mesh_id", "mesh id")


@pytest.mark.parametrize("bad", [np.eye(3), np.eye(4)[:3], np.eye(5), np.ones(16), [[1, 2], [3, 4]],
                                 "eye"])
def test_pose_not_4x4(scene, bad):
    _raises(lambda: scene.set_pose(0, bad), "pose")
    _raises(lambda: vlfgl.Scene().add(soup(2, 4), pose=bad), "pose")


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_pose(scene, value):
    p = np.eye(4)
    p[2, 3] = value
    _raises(lambda: scene.set_pose(0, p), "pose", row=2)
    _raises(lambda: vlfgl.Scene().add(soup(2, 4), pose=p), "pose", row=2)


def test_projective_pose_is_rejected(scene):
    p = np.eye(4)
    p[3, 0] = 0.5
    _raises(lambda: scene.set_pose(1, p), "pose")


def test_failed_set_pose_leaves_the_scene_unchanged(scene):
    before = scene.mesh(0).pose.copy()
    sv, dv = scene.static_version, scene.dynamic_version
    with pytest.raises(ValueError):
        scene.set_pose(0, np.full((4, 4), np.nan))
    assert np.array_equal(scene.mesh(0).pose, before)
    assert (scene.static_version, scene.dynamic_version) == (sv, dv)


# -- rays ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["origins", "directions"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_rays(field, which, value):
    o, d = _rays()
    (o if which == "origins" else d)[3, 1] = value
    (o if which == "origins" else d)[5, 0] = value
    _raises(lambda: field.cast_rays(o, d), which, row=3)
    _raises(lambda: field.occluded(o, d), which, row=3)


def test_zero_length_direction(field):
    o, d = _rays()
    d[3] = 0.0
    d[4] = -0.0
    _raises(lambda: field.cast_rays(o, d), "directions", row=3)
    _raises(lambda: field.occluded(o, d), "directions", row=3)


def test_wrong_ray_shapes(field):
    o, d = _rays()
    _raises(lambda: field.cast_rays(o[:, :2], d), "origins")
    _raises(lambda: field.cast_rays(o, d[:, :2]), "directions")
    _raises(lambda: field.cast_rays(o[0], d[0]), "origins")
    # (1, N, 3) is an image-shaped batch (answers shaped (1, N)); with flat directions it is not
    assert field.cast_rays(o[None], d[None]).t.shape == (1, len(o))
    _raises(lambda: field.cast_rays(o[None], d), "directions")
    _raises(lambda: field.cast_rays(o, d[:4]), "directions")
    _raises(lambda: field.occluded(o[:5], d), "directions", "origins")
    _raises(lambda: field.cast_rays(o, d, t_min=np.zeros(5)), "t_min")
    _raises(lambda: field.cast_rays(o, d, t_max=np.ones(7)), "t_max")
    _raises(lambda: field.occluded(o, d, t_max=np.ones((6, 1))), "t_max")
    _raises(lambda: field.occluded(o, d, t_min=np.zeros(2)), "t_min")
    _raises(lambda: field.cast_rays(o.astype(str), d), "origins")
    _raises(lambda: field.cast_rays([[0, 0, 0], [1, 2]], [[1, 0, 0], [1, 0, 0]]), "origins")


def test_bad_windows(field):
    o, d = _rays()
    lo = np.zeros(6)
    hi = np.ones(6)
    lo[4] = 2.0
    lo[5] = 3.0
    _raises(lambda: field.cast_rays(o, d, t_min=lo, t_max=hi), "t_min", "t_max", row=4)
    _raises(lambda: field.occluded(o, d, t_max=hi, t_min=lo), "t_min", "t_max", row=4)
    _raises(lambda: field.cast_rays(o, d, t_min=1.0, t_max=0.5), "t_min", "t_max", row=0)
    nan = np.zeros(6)
    nan[2] = np.nan
    _raises(lambda: field.cast_rays(o, d, t_min=nan), "t_min", row=2)
    _raises(lambda: field.occluded(o, d, t_max=np.where(nan == 0, np.inf, np.nan)), "t_max", row=2)
    _raises(lambda: field.cast_rays(o, d, t_min=np.inf, t_max=1.0), "t_min", "t_max")


def test_the_rays_check_and_the_row_flags_agree():
    """The pass every query makes (_check_rays, on the floats' bits) and the flags its messages
    come from (_flag_bad_rays) judge each batch alike: bad values planted at random, among them
    -0.0 and denormal directions, infinite windows and equal ends."""
    from vlfgl._validate import _check_rays, _flag_bad_rays

    rng = np.random.default_rng(11)
    values = [np.nan, np.inf, -np.inf, 0.0, -0.0, 5e-324, -2.0, 7.0]
    shared = rng.normal(size=3)
    for trial in range(400):
        m = int(rng.integers(1, 40))
        o = rng.normal(size=(m, 3))
        d = np.tile(shared, (m, 1)) if trial % 2 else rng.normal(size=(m, 3))
        lo, hi = np.zeros(m), np.full(m, np.inf)
        for _ in range(int(rng.integers(0, 3))):
            r, what, v = int(rng.integers(m)), int(rng.integers(6)), values[int(rng.integers(len(values)))]
            if what == 0:
                o[r, rng.integers(3)] = v
            elif what == 1:
                d[r, rng.integers(3)] = v
            elif what == 2:
                d[r] = [v, -0.0, 0.0] if rng.random() < 0.5 else v
            elif what == 3:
                lo[r] = v
            elif what == 4:
                hi[r] = v
            else:
                lo[r], hi[r] = v, v
        flags = np.empty(m, np.uint8)
        assert _check_rays(o, d, lo, hi) == _flag_bad_rays(o, d, lo, hi, flags), trial
    assert _check_rays(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0)) == (False,) * 4


def test_bruteforce_validates_like_the_field(scene):
    from vlfgl.bruteforce import cast_rays_bruteforce

    o, d = _rays()
    d[2] = 0.0
    _raises(lambda: cast_rays_bruteforce(scene, o, d), "directions", row=2)


# -- field construction ---------------------------------------------------------------------------------
@pytest.mark.parametrize("level", [-1, 99, 7, 2.5, "x", None, True, np.float64(2.0)])
def test_nonsense_level(scene, level):
    _raises(lambda: vlfgl.VisibilityField(scene, level=level, resolution=8, backend="cpu"), "level")


@pytest.mark.parametrize("resolution", [0, -3, 1.5, "8", "Auto", "", None, True, 10 ** 9])
def test_nonsense_resolution(scene, resolution):
    _raises(lambda: vlfgl.VisibilityField(scene, level=1, resolution=resolution, backend="cpu"),
            "resolution")


@pytest.mark.parametrize("bad", ["vulkan", "GL", "", None, 1])
def test_unknown_backend(scene, bad):
    _raises(lambda: vlfgl.VisibilityField(scene, level=1, resolution=8, backend=bad), "backend")


def test_not_a_scene_or_direction_set(scene):
    _raises(lambda: vlfgl.VisibilityField("scene", backend="cpu"), "scene")
    _raises(lambda: vlfgl.VisibilityField(scene, directions=np.eye(3), backend="cpu"), "directions")


@pytest.mark.parametrize("bad", ["yes", 1, 0, None, "False"])
def test_bad_hierarchy(scene, bad):
    _raises(lambda: vlfgl.VisibilityField(scene, level=1, resolution=8, backend="cpu", hierarchy=bad), "hierarchy")


@pytest.mark.parametrize("bad", ["fine", 0, -4, 5000, 2.5, None])
def test_bad_extra_resolution(scene, bad):
    _raises(lambda: vlfgl.VisibilityField(scene, level=1, resolution=8, backend="cpu", extra_directions=[[0, 0, 1]],
                                          extra_resolution=bad), "extra_resolution")


@pytest.mark.parametrize("bad", [[[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0], [-3.0, 0.0, 0.0]], [[np.nan, 1.0, 0.0]],
                                 [[1.0, 2.0]], "sun"])
def test_bad_extra_directions(scene, bad):
    _raises(lambda: vlfgl.VisibilityField(scene, level=1, resolution=8, backend="cpu", extra_directions=bad),
            "extra_directions")
    # with a DirectionSet of one's own, the extras go to it
    _raises(lambda: vlfgl.VisibilityField(scene, directions=vlfgl.DirectionSet(1), backend="cpu",
                                          extra_directions=[[0.0, 0.0, 1.0]]), "extra_directions")


def test_numpy_integer_level_and_resolution_are_fine(scene):
    f = vlfgl.VisibilityField(scene, level=np.int64(1), resolution=np.int32(4), backend="cpu")
    assert f.resolution == 4 and len(f.directions) == 7


def test_auto_resolution_is_the_default_and_grows_with_the_static_triangles(scene):
    from vlfgl.field import auto_resolution

    f = vlfgl.VisibilityField(scene, level=1, backend="cpu")
    assert f.resolution == 64 and f.stats()["resolution"] == 64       # a small scene keeps 64
    picks = [auto_resolution(t) for t in (0, 1, 20_000, 65_536, 82_000, 100_000, 150_000, 260_816, 10 ** 7)]
    assert picks == [64, 64, 64, 64, 64, 80, 96, 128, 128]
    assert picks == sorted(picks) and all(p % 16 == 0 for p in picks)
    # dynamic triangles do not count: they have grids of their own
    s = vlfgl.Scene()
    s.add(tc.icosphere(subdivisions=7), dynamic=True)     # 327,680 triangles
    s.add(tc.box())
    assert vlfgl.VisibilityField(s, level=0, backend="cpu").resolution == 64


# -- odd but valid input --------------------------------------------------------------------------------
def test_degenerate_triangles_are_accepted_and_never_hit(backend):
    tris = degenerate_triangles(60, 30)
    scene = vlfgl.Scene()
    scene.add(tris_mesh(tris))
    field = vlfgl.VisibilityField(scene, level=2, resolution=16, backend=backend)
    rng = np.random.default_rng(1)
    targets = np.concatenate([tris.reshape(-1, 3), tris.mean(axis=1)])
    o = rng.uniform(-1, 2, (len(targets), 3))
    d = targets - o
    h = field.cast_rays(o, d)
    assert not np.isfinite(h.t).any(), "a zero-area triangle was hit"
    assert not field.occluded(o, d).any()
    assert_exact(field, scene, o, d, label="degenerate only")
    # mixed with real triangles: the degenerate ones never show up
    scene.add(soup(30, 61))
    field = vlfgl.VisibilityField(scene, level=2, resolution=16, backend=backend)
    o2, d2 = random_rays(Snapshot(scene).tris, 3000, rng)
    h = field.cast_rays(np.concatenate([o, o2]), np.concatenate([d, d2]))
    assert not np.any(h.mesh_id == 0)
    assert_exact(field, scene, np.concatenate([o, o2]), np.concatenate([d, d2]), label="mixed")


def test_empty_scene_misses_everything(backend):
    scene = vlfgl.Scene()
    field = vlfgl.VisibilityField(scene, level=2, resolution=8, backend=backend)
    o, d = _rays(500, 3)
    h = field.cast_rays(o, d)
    assert np.all(h.t == np.inf) and np.all(h.mesh_id == -1) and np.all(h.prim_id == -1)
    assert np.all(h.normal == 0.0)
    assert not field.occluded(o, d).any()
    field.update()
    assert field.generation == 1
    assert np.all(field.cast_rays(o, d).t == np.inf)
    st = field.stats()
    assert st["static_entries"] == 0 and st["dynamic_entries"] == 0


def test_mesh_without_faces_and_empty_ray_batches(backend):
    scene = vlfgl.Scene()
    scene.add((np.zeros((0, 3)), np.zeros((0, 3), int)))
    scene.add((np.eye(3), np.zeros((0, 3), int)), dynamic=True)
    scene.add(soup(10, 4))
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend=backend)
    o, d = _rays(300, 5)
    assert_exact(field, scene, o, d, label="meshes without faces")
    h = field.cast_rays(np.zeros((0, 3)), np.zeros((0, 3)))
    assert h.t.shape == (0,) and h.mesh_id.shape == (0,) and h.uv.shape == (0, 2) and h.normal.shape == (0, 3)
    assert field.occluded(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)


@pytest.mark.parametrize("empty", ["no vertices", "no faces"])
def test_empty_dynamic_mesh_beside_a_real_one(backend, empty):
    """A dynamic mesh without faces (or vertices) next to real dynamic meshes: accepted, exact."""
    scene = vlfgl.Scene()
    v = np.zeros((0, 3)) if empty == "no vertices" else np.eye(3)
    scene.add((v, np.zeros((0, 3), int)), dynamic=True)
    mover = scene.add(tc.box(), dynamic=True)
    scene.add(soup(10, 5))
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend=backend)
    o, d = _rays(400, 6)
    assert_exact(field, scene, o, d, label=f"empty dynamic mesh ({empty})")
    scene.set_pose(mover, translate((0.5, 0.5, 0.5)))
    scene.set_pose(0, translate((1.0, 0.0, 0.0)))
    field.update()
    assert_exact(field, scene, o, d, label=f"empty dynamic mesh ({empty}), after update")


def test_same_mesh_added_twice(backend):
    scene = vlfgl.Scene()
    m = tc.box()
    scene.add(m, dynamic=True)
    scene.add(m, dynamic=True, pose=translate((3.0, 0.0, 0.0)))
    scene.add(m, pose=translate((0.0, 3.0, 0.0)))
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend=backend)
    o = np.array([[0.0, 0.0, 5.0], [3.0, 0.0, 5.0], [0.0, 3.0, 5.0]])
    d = np.tile([0.0, 0.0, -1.0], (3, 1))
    assert field.cast_rays(o, d).mesh_id.tolist() == [0, 1, 2]
    scene.set_pose(1, translate((-3.0, 0.0, 0.0)))
    field.update()
    assert field.cast_rays(o, d).mesh_id.tolist() == [0, -1, 2]
    o2, d2 = _rays(500, 7)
    assert_exact(field, scene, o2 * 3, d2, label="one mesh, three records")


def test_dtypes_and_memory_orders_give_the_same_answers(backend):
    rng = np.random.default_rng(6)
    v, f = soup(40, 7)
    v = np.round(v * 64) / 64                         # exactly representable in float16..float64
    ref_scene = vlfgl.Scene()
    ref_scene.add((v.astype(np.float64), f.astype(np.int64)))
    ref = vlfgl.VisibilityField(ref_scene, level=2, resolution=16, backend=backend)
    o = np.round(rng.uniform(-1, 2, (2000, 3)) * 8) / 8
    d = np.round(rng.normal(size=(2000, 3)) * 8)
    d[~np.any(d != 0, axis=1)] = [1.0, 0.0, 0.0]
    want = ref.cast_rays(o, d, t_min=0.0, t_max=np.inf)
    want_occ = ref.occluded(o, d)
    variants = {
        "float32": (v.astype(np.float32), f.astype(np.int32)),
        "float16": (v.astype(np.float16), f.astype(np.uint16)),
        "fortran": (np.asfortranarray(v), np.asfortranarray(f)),
        "float faces": (v, f.astype(np.float64)),
        "lists": (v.tolist(), f.tolist()),
        "strided": (np.repeat(v, 2, axis=0)[::2], np.repeat(f, 2, axis=0)[::2]),
    }
    for name, mesh in variants.items():
        s = vlfgl.Scene()
        s.add(mesh)
        fld = vlfgl.VisibilityField(s, level=2, resolution=16, backend=backend)
        got = fld.cast_rays(o, d)
        assert np.array_equal(got.t, want.t) and np.array_equal(got.prim_id, want.prim_id), name
    ray_variants = {
        "float32": (o.astype(np.float32), d.astype(np.float32)),
        "float16": (o.astype(np.float16), d.astype(np.float16)),
        "int dirs": (o, d.astype(np.int64)),
        "fortran": (np.asfortranarray(o), np.asfortranarray(d)),
        "strided": (np.repeat(o, 2, axis=0)[::2], np.repeat(d, 2, axis=0)[::2]),
        "lists": (o.tolist(), d.tolist()),
    }
    for name, (oo, dd) in ray_variants.items():
        got = ref.cast_rays(oo, dd)
        assert np.array_equal(got.t, want.t) and np.array_equal(got.mesh_id, want.mesh_id) \
            and np.array_equal(got.prim_id, want.prim_id), name
        assert np.array_equal(ref.occluded(oo, dd), want_occ), name
    # windows of other dtypes
    got = ref.cast_rays(o, d, t_min=np.zeros(len(o), np.float32), t_max=np.full(len(o), 100, np.int32))
    assert np.array_equal(got.t, np.where(want.t <= 100, want.t, np.inf))
    got = ref.cast_rays(o, d, t_min=0, t_max=100)
    assert np.array_equal(got.t, np.where(want.t <= 100, want.t, np.inf))
    # poses of other dtypes
    s = vlfgl.Scene()
    s.add((v, f), pose=np.eye(4, dtype=np.float32))
    s.add((v, f), pose=np.asfortranarray(translate((5.0, 0, 0))), dynamic=True)
    s.set_pose(1, np.eye(4, dtype=np.int64) + np.pad(np.array([[5], [0], [0]]), ((0, 1), (3, 0))))
    fld = vlfgl.VisibilityField(s, level=2, resolution=16, backend=backend)
    assert_exact(fld, s, o, d, label="pose dtypes")


def test_inputs_are_not_modified(fields):
    field = fields["cpu"]
    o, d = _rays(100, 9)
    o0, d0 = o.copy(), d.copy()
    lo = np.zeros(100)
    hi = np.full(100, 5.0)
    field.cast_rays(o, d, t_min=lo, t_max=hi)
    field.occluded(o, d, t_min=lo, t_max=hi)
    assert np.array_equal(o, o0) and np.array_equal(d, d0)
    assert np.all(lo == 0) and np.all(hi == 5)


def test_a_trimesh_scene_passed_to_add_points_at_from_trimesh():
    import trimesh

    _raises(lambda: vlfgl.Scene().add(trimesh.Scene([trimesh.creation.box()])), "mesh")
    with pytest.raises(ValueError, match="from_trimesh"):
        vlfgl.Scene().add(trimesh.Scene([trimesh.creation.box()]))


def test_image_shaped_batches_need_one_shape(scene):
    f = vlfgl.VisibilityField(scene, level=1, resolution=8, backend="cpu")
    o = np.zeros((4, 5, 3))
    d = np.tile([0.0, 0.0, 1.0], (4, 5, 1))
    _raises(lambda: f.cast_rays(o, d[:, :4]), "directions")
    _raises(lambda: f.cast_rays(o, d, t_max=np.ones(20)), "t_max")
    _raises(lambda: f.occluded(o, d, t_min=np.zeros((5, 4))), "t_min")
