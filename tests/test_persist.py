"""Saved fields (VisibilityField.save / load, vlfgl/persist.py): a loaded field answers bit for
bit as the saved one, before and after its movers move, on both backends; a file that is not a
field, is for other triangles, is newer, truncated or crafted is a ValueError that says so."""
import json

import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
from support.rays import random_rays
from support.scenes import pose, soup

LEVEL, RES = 2, 16


def _scene():
    sc = vlfgl.Scene()
    sc.add(tc.icosphere(2))
    sc.add(soup(80, 5, offset=(1.5, 0.0, 0.0)))
    sc.add(tc.capsule(height=1.0, radius=0.3), dynamic=True, pose=pose((0, 1, 0), 0.4, (-1.5, 0.3, 0.0)))
    blob = sc.add((tc.icosphere(1).vertices * 0.4 + [0.0, 1.5, 0.0], tc.icosphere(1).faces), dynamic=True)
    sc.set_vertices(blob, tc.icosphere(1).vertices * 0.5 + [0.0, 1.4, 0.2])
    return sc


def _same_answers(a, b, o, d):
    ha, hb = a.cast_rays(o, d), b.cast_rays(o, d)
    for name in ("t", "mesh_id", "prim_id", "uv", "normal"):
        assert np.array_equal(getattr(ha, name), getattr(hb, name)), name
    assert np.array_equal(a.occluded(o, d, t_max=2.0), b.occluded(o, d, t_max=2.0))
    la, lb = a.list_intersections(o, d), b.list_intersections(o, d)
    assert np.array_equal(la.ray_splits, lb.ray_splits) and np.array_equal(la.t, lb.t)


@pytest.fixture
def saved(tmp_path):
    sc = _scene()
    field = vlfgl.VisibilityField(sc, level=LEVEL, resolution=RES, backend="cpu")
    field.update()
    field.save(tmp_path / "field")
    return sc, field, tmp_path / "field"


def test_a_loaded_field_answers_as_the_saved_one(backend, tmp_path):
    sc = _scene()
    with vlfgl.VisibilityField(sc, level=LEVEL, resolution=RES, backend=backend,
                               extra_directions=[[0.3, -1.0, 0.2]]) as field:
        field.update()
        field.save(tmp_path / "f")
        loaded = vlfgl.VisibilityField.load(tmp_path / "f", sc)
        assert loaded.backend == backend and loaded.resolution == RES
        assert len(loaded.directions) == len(field.directions)
        assert isinstance(loaded._prototypes.tiles, np.ndarray)
        # the extra direction's own grid, built again on loading
        assert loaded.extra_resolution == field.extra_resolution > RES
        assert loaded.stats()["extra_entries"] == field.stats()["extra_entries"] > 0
        loaded.update()
        rng = np.random.default_rng(1)
        o, d = random_rays(sc.all_triangles()[0], 4000, rng)
        d[::2] = [0.3, -1.0, 0.2]          # along the extra direction
        _same_answers(field, loaded, o, d)
        # the movers move: both follow
        sc.set_pose(2, pose((1, 0, 0), 1.1, (1.0, -1.0, 0.5)))
        sc.set_vertices(3, sc.mesh(3).vertices * 0.9)
        field.update()
        loaded.update()
        _same_answers(field, loaded, o, d)
        loaded.close()


def test_a_file_saved_before_extra_resolution_loads_without_extra_grids(tmp_path):
    sc = _scene()
    with vlfgl.VisibilityField(sc, level=LEVEL, resolution=RES, backend="cpu", extra_directions=[[0.3, -1.0, 0.2]],
                               extra_resolution=RES) as old:
        old.save(tmp_path / "f")
        header = json.loads((tmp_path / "f" / "field.json").read_text())
        del header["extra_resolution"]
        (tmp_path / "f" / "field.json").write_text(json.dumps(header))
        loaded = vlfgl.VisibilityField.load(tmp_path / "f", sc)
        assert loaded.extra_resolution == RES and loaded.stats()["extra_grids"] == 0
        o, d = random_rays(sc.all_triangles()[0], 2000, np.random.default_rng(4))
        _same_answers(old, loaded, o, d)
        loaded.close()


def test_memory_mapped_or_read_whole(saved):
    sc, field, path = saved
    static_only = vlfgl.Scene()
    static_only.add(tc.icosphere(2))
    f = vlfgl.VisibilityField(static_only, level=LEVEL, resolution=RES, backend="cpu")
    f.save(path.parent / "static")
    mapped = vlfgl.VisibilityField.load(path.parent / "static", static_only)
    whole = vlfgl.VisibilityField.load(path.parent / "static", static_only, mmap=False)
    assert isinstance(mapped._prototypes.tiles, np.memmap) and not isinstance(whole._prototypes.tiles, np.memmap)
    o, d = random_rays(static_only.all_triangles()[0], 2000, np.random.default_rng(2))
    _same_answers(f, mapped, o, d)
    _same_answers(f, whole, o, d)
    assert mapped.stats()["load_seconds"] > 0
    # loaded without the static triangles' hierarchy: the tile lists answer, the same answers
    lists_only = vlfgl.VisibilityField.load(path.parent / "static", static_only, hierarchy=False)
    assert mapped.hierarchy and not lists_only.hierarchy
    _same_answers(f, lists_only, o, d)
    assert lists_only.stats()["bvh_bytes"] == 0 < mapped.stats()["bvh_bytes"]


def test_a_field_is_for_its_own_static_triangles(saved):
    sc, field, path = saved
    other = _scene()
    other.set_pose(0, pose(offset=(0.0, 0.0, 1e-9)))
    with pytest.raises(ValueError, match="static triangles differ"):
        vlfgl.VisibilityField.load(path, other)
    # dynamic meshes may differ: they are built from the scene
    moved = _scene()
    moved.set_pose(2, pose(offset=(3.0, 0.0, 0.0)))
    vlfgl.VisibilityField.load(path, moved)


def _rewrite_header(path, **changes):
    header = json.loads((path / "field.json").read_text())
    header.update(changes)
    (path / "field.json").write_text(json.dumps(header))


def _broken(path, how):
    """Damage the saved field at path in one way."""
    if how == "no header":
        (path / "field.json").unlink()
    elif how == "header garbage":
        (path / "field.json").write_text("{not json")
    elif how == "not a field":
        _rewrite_header(path, format="something-else")
    elif how == "newer":
        _rewrite_header(path, version=99)
    elif how == "truncated":
        data = (path / "tiles.npy").read_bytes()
        (path / "tiles.npy").write_bytes(data[:len(data) // 2])
    elif how == "missing array":
        (path / "words.npy").unlink()
    elif how == "pickled":
        np.save(path / "ids.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    elif how == "dtype":
        np.save(path / "ids.npy", np.load(path / "ids.npy").astype(np.int64))
    elif how == "shape":
        np.save(path / "words.npy", np.load(path / "words.npy")[:-1])
    elif how == "id out of range":
        ids = np.load(path / "ids.npy")
        ids[len(ids) // 2] = 1 << 30
        np.save(path / "ids.npy", ids)
    elif how == "offsets":
        tiles = np.load(path / "tiles.npy")
        tiles[len(tiles) // 2, 0] = (1 << 32) - 1
        np.save(path / "tiles.npy", tiles)
    elif how == "triangles":
        tris = np.load(path / "tris.npy")
        tris[3, 1, 2] += 0.5
        np.save(path / "tris.npy", tris)
    elif how == "faces":
        prim = np.load(path / "prim.npy")
        prim[0] = 10 ** 9
        np.save(path / "prim.npy", prim)
    elif how == "directions":
        dirs = np.load(path / "directions.npy")
        dirs[0] = dirs[1]
        np.save(path / "directions.npy", dirs)
    elif how == "resolution":
        _rewrite_header(path, resolution=RES + 1)
    elif how == "header types":
        _rewrite_header(path, level="three")


@pytest.mark.parametrize("how, says", [
    ("no header", "no field.json"), ("header garbage", "JSON"), ("not a field", "not a vlfgl-field"),
    ("newer", "newer"), ("truncated", "tiles.npy does not load"), ("missing array", "words.npy is missing"),
    ("pickled", "ids.npy"), ("dtype", "ids.npy holds int64"), ("shape", "words.npy holds"),
    ("id out of range", "out of range"), ("offsets", "tile offsets"), ("triangles", "not the scene's static"),
    ("faces", "face"), ("directions", "directions"), ("resolution", "tiles is"), ("header types", "level"),
])
def test_damaged_or_crafted_files_are_refused(saved, how, says):
    sc, field, path = saved
    _broken(path, how)
    with pytest.raises(ValueError, match=says):
        vlfgl.VisibilityField.load(path, sc)


def test_save_arguments(saved, tmp_path):
    sc, field, path = saved
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        field.save(tmp_path / "a_file")
    with pytest.raises(ValueError, match="scene"):
        vlfgl.VisibilityField.load(path, "not a scene")
    field.save(path)                      # saving over a saved field replaces it
    vlfgl.VisibilityField.load(path, sc)


def test_a_field_loads_with_the_scene_saved_in_it(saved):
    sc, field, path = saved
    loaded = vlfgl.VisibilityField.load(path)
    assert [m.name for m in loaded.scene.meshes] == [m.name for m in sc.meshes]
    assert [(m.dynamic, m.deforming) for m in loaded.scene.meshes] == [(m.dynamic, m.deforming) for m in sc.meshes]
    loaded.update()
    o, d = random_rays(sc.all_triangles()[0], 3000, np.random.default_rng(3))
    _same_answers(field, loaded, o, d)
    # instances share their geometry in the file as in the scene
    shared = vlfgl.Scene()
    shared.add(tc.box(extents=(4.0, 4.0, 0.2)))
    ball = shared.add(tc.icosphere(1), dynamic=True)
    shared.add_instance(ball, pose=pose(offset=(1.0, 0.0, 1.0)))
    f = vlfgl.VisibilityField(shared, level=LEVEL, resolution=RES, backend="cpu")
    f.save(path.parent / "shared")
    back = vlfgl.VisibilityField.load(path.parent / "shared")
    assert back.scene.mesh(2).vertices is back.scene.mesh(1).vertices
    assert back.stats()["prototypes"] == 1
    np.save(path / "mesh_geometry.npy", np.array([0, 1, 7, 3], np.int64))
    with pytest.raises(ValueError, match="geometry out of range"):
        vlfgl.VisibilityField.load(path)
