"""Tile lists: the CPU scan-line tiler is exact, the GL rasteriser a superset within its slack.

Every check is against an independent float64 separating-axis test written here (support.tiles.sat_*):
    SAT(eps=0) <= CPU <= SAT(eps=CPU_EPS)   and   CPU <= GL <= SAT(eps=GL slack).
"""
import numpy as np
import pytest

import vlfgl
from support.gl import gl_unavailable_reason, skip_unless_gl
from support.scenes import degenerate_triangles, needles_and_specks, pose, procedural_meshes, soup, translate
from support.tiles import csr_keys, direction_field_arrays, frames_for, not_in, project_all, sat_entries, sat_keys, strictly_ascending_per_tile, world_from_tile
from vlfgl.tiling.cpu import CPU_EPS, tile_cpu


def _tris(vf):
    v, f = vf
    return np.ascontiguousarray(np.asarray(v, float)[np.asarray(f)])


def _edge_on(ds, seed, per_dir=3):
    """Triangles whose plane contains a stored direction: seen edge-on (a segment) there."""
    rng = np.random.default_rng(seed)
    out = []
    for l in range(min(len(ds), 6)):
        v = ds.vectors[l]
        for _ in range(per_dir):
            p = rng.uniform(0.2, 0.8, 3)
            w = rng.normal(size=3)
            out.append([p, p + rng.uniform(0.1, 0.5) * v, p + 0.3 * w / np.linalg.norm(w)])
    # and one along an axis, for the axis-aligned stored directions of level >= 1
    out.append([[0.5, 0.5, 0.1], [0.5, 0.5, 0.9], [0.5, 0.9, 0.5]])
    return np.array(out)


CUBE = np.array([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])


def _border_triangles(frames, n):
    """Triangles with corners at integer tile coordinates (edges on tile borders, corner touches)."""
    out = []
    lo, hi = max(1, n // 4), max(1, (3 * n) // 4)
    span = max(1, hi - lo)
    for l in range(min(len(frames.basis), 4)):
        s = 0.0
        shapes = [
            [(lo, lo, s), (lo + span, lo, s), (lo, lo + span, s)],           # legs on borders
            [(lo, lo, s), (lo + 1, lo, s), (lo, lo + 1, s)],                 # one tile, corner-only elsewhere
            [(lo + 0.5, lo, s), (lo + 0.5, lo + span, s), (lo + 0.75, lo + 0.5, s)],  # edge on the line y=lo
            [(lo, lo + 0.5, s), (lo, lo + 0.5 + 0.25, s + 0.01), (lo, lo + 0.5, s + 0.02)],  # on x=lo, edge-on
            [(lo, lo, s), (lo, lo, s + 0.1), (lo, lo, s + 0.2)],             # a point at a tile corner
            [(lo + 1, lo + 1, s), (lo + 2, lo, s), (lo + 2, lo + 2, s)],     # touches tile (lo, lo) at a corner
        ]
        for tri in shapes:
            out.append(world_from_tile(frames, l, np.array(tri, float)))
    return np.array(out)


def _scene_tris(kind, ds, n):
    """(tris, frames) for a named small scene."""
    if kind == "soup":
        tris = _tris(soup(30, 1))
    elif kind == "soup_far":
        tris = _tris(soup(30, 2, offset=(1e5, -2e5, 3e5)))
    elif kind == "soup_tiny":
        tris = _tris(soup(30, 3, scale=1e-3))
    elif kind == "soup_huge":
        tris = _tris(soup(30, 4, scale=1e4))
    elif kind == "slivers":
        tris = _tris(needles_and_specks(5, n_needles=40, n_specks=0))
    elif kind == "specks":
        tris = np.concatenate([_tris(needles_and_specks(6, n_needles=0, n_specks=40)), CUBE[[0, 3, 5]][None]])
    elif kind == "degenerate":
        tris = np.concatenate([degenerate_triangles(7, 12), _tris(soup(5, 8))])
    elif kind == "edge_on":
        tris = _edge_on(ds, 9)
    elif kind == "borders":
        frames = frames_for(ds, CUBE * 2.0 - 1.0, n, centre=np.zeros(3))
        return _border_triangles(frames, n), frames
    else:
        raise KeyError(kind)
    return tris, frames_for(ds, tris, n)


KINDS = ["soup", "soup_far", "soup_tiny", "soup_huge", "slivers", "specks", "degenerate", "edge_on",
         "borders"]


@pytest.fixture(scope="module")
def gl_tiler():
    skip_unless_gl()
    from vlfgl.tiling.gl import GLTiler

    return GLTiler()


def _gl_bound(tiler, tris, frames):
    """The GL tiler's widening (its documented slack) with a margin for float32 rounding."""
    radius = float(np.abs(tris.reshape(-1, 3) - frames.centre).max())
    slack = tiler._frames_block(frames, radius)[:, 3, :2].astype(float)
    return max(1.5e-3, 1.25 * float(slack.max()))


@pytest.mark.parametrize("n", [1, 7, 16])
@pytest.mark.parametrize("level", [0, 2])
@pytest.mark.parametrize("kind", KINDS)
def test_cpu_lists_are_exact(kind, level, n):
    ds = vlfgl.DirectionSet(level)
    tris, frames = _scene_tris(kind, ds, n)
    T = len(tris)
    offsets, ids = tile_cpu(tris, frames)
    assert offsets.shape == (frames.n_tiles + 1,) and offsets[0] == 0 and offsets[-1] == len(ids)
    assert np.all(np.diff(offsets) >= 0)
    assert ids.min(initial=0) >= 0 and ids.max(initial=0) < T
    assert strictly_ascending_per_tile(offsets, ids), "CPU ids not strictly ascending per tile"
    cpu = csr_keys(offsets, ids, T)
    must = sat_keys(frames, tris, 0.0)
    missing = not_in(must, cpu)
    assert len(missing) == 0, (f"{len(missing)} (tile, triangle) overlaps missing from the CPU lists, "
                               f"first tile {missing[0] // T} triangle {missing[0] % T}: "
                               f"{tris[missing[0] % T].tolist()}")
    near = sat_entries(frames, tris, cpu, CPU_EPS * 1.01 + 1e-12)
    assert near.all(), (f"{(~near).sum()} CPU entries farther than CPU_EPS from their tile, first "
                        f"tile {cpu[~near][0] // T} triangle {cpu[~near][0] % T}")


@pytest.mark.parametrize("level,n", [(0, 1), (0, 7), (2, 7), (2, 16), (2, 64), (4, 16)])
@pytest.mark.parametrize("kind", KINDS)
def test_gl_lists_contain_cpu_lists_and_extras_touch_the_tile(gl_tiler, kind, level, n):
    ds = vlfgl.DirectionSet(level)
    tris, frames = _scene_tris(kind, ds, n)
    T = len(tris)
    c_off, c_ids = tile_cpu(tris, frames)
    g_off, g_ids = gl_tiler.tile(tris, frames)
    assert g_off.shape == c_off.shape and g_off[-1] == len(g_ids)
    cpu = csr_keys(c_off, c_ids, T)
    assert strictly_ascending_per_tile(g_off, g_ids), "GL ids not strictly ascending per tile (duplicates?)"
    gl = csr_keys(g_off, g_ids, T)
    missing = not_in(cpu, gl)
    assert len(missing) == 0, (f"{len(missing)} CPU entries missing from the GL lists, first tile "
                               f"{missing[0] // T} triangle {missing[0] % T}: {tris[missing[0] % T].tolist()}")
    extra = not_in(gl, cpu)
    if len(extra):
        bound = _gl_bound(gl_tiler, tris, frames)
        near = sat_entries(frames, tris, extra, bound)
        assert near.all(), (f"{(~near).sum()} GL entries farther than {bound:.2e} tile units from "
                            f"their tile, first tile {extra[~near][0] // T} triangle {extra[~near][0] % T}")


def test_gl_split_draws_give_the_same_lists(gl_tiler):
    """progress=True splits the directions over several draws: same lists, same order."""
    ds = vlfgl.DirectionSet(4)                    # 469 directions: 4 draws of 128
    tris = _tris(soup(40, 11))
    frames = frames_for(ds, tris, 8)
    a = gl_tiler.tile(tris, frames)
    b = gl_tiler.tile(tris, frames, progress=True)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    c = tile_cpu(tris, frames)
    assert len(not_in(csr_keys(*c, len(tris)), csr_keys(*a, len(tris)))) == 0


def test_gl_large_grid_fills_many_atlas_rows(gl_tiler):
    """n = 256 at level 3: 109 directions over two rows of the 16384-wide atlas."""
    ds = vlfgl.DirectionSet(3)
    tris = _tris(soup(20, 12, size=0.05))
    frames = frames_for(ds, tris, 256)
    c_off, c_ids = tile_cpu(tris, frames)
    g_off, g_ids = gl_tiler.tile(tris, frames)
    T = len(tris)
    cpu, gl = csr_keys(c_off, c_ids, T), csr_keys(g_off, g_ids, T)
    assert len(not_in(cpu, gl)) == 0
    extra = not_in(gl, cpu)
    assert sat_entries(frames, tris, extra, _gl_bound(gl_tiler, tris, frames)).all()


@pytest.mark.parametrize("poses", ["rigid", "scaled", "far"])
def test_gl_dynamic_lists_contain_cpu_lists(gl_tiler, poses):
    """tile_dynamic (local corners on the GPU, float32 poses) covers the exact lists too."""
    import trimesh.creation as tc

    ds = vlfgl.DirectionSet(2)
    scene = vlfgl.Scene()
    scene.add(tc.icosphere(subdivisions=1), dynamic=True)
    v, f = soup(20, 13)
    scene.add((v - 0.5, f), dynamic=True)
    if poses == "rigid":
        scene.set_pose(0, pose((1, 2, 3), 0.7, (0.3, -0.2, 0.1)))
        scene.set_pose(1, pose((0, 1, 0), -1.1, (2.0, 0.0, 0.5)))
    elif poses == "scaled":
        scene.set_pose(0, pose((1, 0, 0), 0.3, (0.0, 0.0, 0.0), scale=(3.0, 0.2, 1.0)))
        scene.set_pose(1, pose((0, 0, 1), 0.5, (1.0, 1.0, 1.0), scale=0.01))
    else:
        scene.set_pose(0, translate((1e5, 2e5, -1e5)))
        scene.set_pose(1, translate((1e5 + 3.0, 2e5, -1e5)))
    tris = scene.dynamic_triangles()[0]
    for n in (7, 32):
        frames = frames_for(ds, tris, n)
        c_off, c_ids = tile_cpu(tris, frames)
        gl_tiler.release_dynamic()
        g_off, g_ids = gl_tiler.tile_dynamic(scene, frames)
        T = len(tris)
        cpu, gl = csr_keys(c_off, c_ids, T), csr_keys(g_off, g_ids, T)
        missing = not_in(cpu, gl)
        assert len(missing) == 0, f"n={n}: {len(missing)} exact entries missing from the dynamic GL lists"
        extra = not_in(gl, cpu)
        bound = _gl_bound(gl_tiler, tris, frames)
        assert sat_entries(frames, tris, extra, bound).all()
    gl_tiler.release_dynamic()


def test_gl_pooled_selection_buffers_are_drawn_to_their_current_length(gl_tiler):
    """The dynamic pass keeps its GL buffers between updates, and a pooled buffer of the
    triangles a pass selects can be longer than the current selection (16 bytes at least,
    headroom after growth): every draw must stop at the selection's end, or stale entries
    append triangles twice."""
    ds = vlfgl.DirectionSet(2)
    scene = vlfgl.Scene()
    one = scene.add((np.array([[0.0, 0, 0], [0.3, 0, 0], [0, 0.3, 0.1]]), np.array([[0, 1, 2]])),
                    dynamic=True)
    scene.add(soup(30, 14), dynamic=True)
    gl_tiler.release_dynamic()
    for k, scale in enumerate((1.0, 40.0, 1.0, 0.05)):     # selections shrink and grow
        scene.set_pose(one, pose((0, 0, 1), 0.3 * k, (0.1 * k, 0.0, 0.0), scale=scale))
        tris = scene.dynamic_triangles()[0]
        frames = frames_for(ds, tris, 16)
        g_off, g_ids = gl_tiler.tile_dynamic(scene, frames)
        assert strictly_ascending_per_tile(g_off, g_ids), f"update {k}: a triangle appended twice"
        c_off, c_ids = tile_cpu(tris, frames)
        T = len(tris)
        assert len(not_in(csr_keys(c_off, c_ids, T), csr_keys(g_off, g_ids, T))) == 0
    gl_tiler.release_dynamic()


# -- the field's static lists: the same float64 clip filters both backends -----------------------
def _field_scene(kind):
    scene = vlfgl.Scene()
    if kind == "procedural":
        for k, (name, m) in enumerate(procedural_meshes().items()):
            scene.add(m, pose=translate((3.0 * (k % 3), 3.0 * (k // 3), 0.0)), name=name)
    elif kind == "soup":
        scene.add(soup(200, 21))
    elif kind == "needles":
        scene.add(needles_and_specks(22))
        scene.add(soup(20, 23))
    elif kind == "far":
        scene.add(soup(100, 24, offset=(1e5, 1e5, -1e5)))
    return scene


def _assert_same_static(a, b, what):
    for name, arr in direction_field_arrays(a).items():
        other = direction_field_arrays(b)[name]
        assert arr.dtype == other.dtype and arr.shape == other.shape, \
            f"{what}: {name} {arr.dtype}{arr.shape} vs {other.dtype}{other.shape}"
        if not np.array_equal(arr, other):
            bad = np.flatnonzero(arr != other)
            raise AssertionError(f"{what}: {name} differs at {len(bad)} places, first {bad[0]}")


@pytest.mark.parametrize("kind", ["procedural", "soup", "needles", "far"])
@pytest.mark.parametrize("level,n", [(1, 7), (2, 32)])
def test_static_lists_identical_across_backends(kind, level, n):
    skip_unless_gl()
    scene = _field_scene(kind)
    cpu = vlfgl.VisibilityField(scene, level=level, resolution=n, backend="cpu")
    gl = vlfgl.VisibilityField(scene, level=level, resolution=n, backend="gl")
    _assert_same_static(cpu, gl, f"{kind} level={level} n={n}")
    assert cpu.stats()["static_entries"] == gl.stats()["static_entries"]


@pytest.mark.parametrize("vertex_tiles", [0, 1, 4, 64])
def test_vertex_stage_and_rasteriser_paths_give_identical_lists(vertex_tiles):
    """Footprints up to vertex_tiles a side are resolved in the vertex stage, the rest by point
    sprites or covering triangles: every split must give the CPU tiler's lists (0: everything
    rasterised; 64: nearly everything in the vertex stage)."""
    skip_unless_gl()
    scene = _field_scene("procedural")
    cpu = vlfgl.VisibilityField(scene, level=2, resolution=32, backend="cpu")
    gl = vlfgl.VisibilityField(scene, level=2, resolution=32, backend="gl",
                               gl_options={"vertex_tiles": vertex_tiles})
    assert gl._tiler.last["vertex_tiles"] == vertex_tiles
    _assert_same_static(cpu, gl, f"vertex_tiles={vertex_tiles}")


def test_draws_split_over_direction_batches_give_identical_lists():
    """With a progress bar the GL pass draws 128 directions at a time (the points' frames start at
    each batch's base instance): 469 directions in 4 batches must give the CPU tiler's lists."""
    skip_unless_gl()
    scene = _field_scene("soup")
    cpu = vlfgl.VisibilityField(scene, level=4, resolution=8, backend="cpu")
    gl = vlfgl.VisibilityField(scene, level=4, resolution=8, backend="gl", progress=True)
    assert len(gl.directions) > 3 * 128
    _assert_same_static(cpu, gl, "level 4 in batches of 128 directions")


def test_overflow_rerun_gives_identical_lists():
    skip_unless_gl()
    scene = _field_scene("soup")
    cpu = vlfgl.VisibilityField(scene, level=2, resolution=16, backend="cpu")
    gl = vlfgl.VisibilityField(scene, level=2, resolution=16, backend="gl",
                               gl_options={"initial_capacity": 16})
    assert gl._tiler.reruns >= 1, "a 16-entry pair buffer must overflow and re-run"
    _assert_same_static(cpu, gl, "initial_capacity=16")


def test_overflow_rerun_on_dynamic_updates():
    skip_unless_gl()
    from support.oracle import assert_exact
    from support.rays import random_rays

    scene = vlfgl.Scene()
    scene.add(soup(50, 25))
    mid = scene.add(soup(60, 26), dynamic=True)
    gl = vlfgl.VisibilityField(scene, level=2, resolution=16, backend="gl",
                               gl_options={"initial_capacity": 16})
    before = gl._tiler.reruns
    rng = np.random.default_rng(0)
    for k in range(3):
        scene.set_pose(mid, pose((1, 1, 0), 0.4 * k, (0.2 * k, 0.0, 0.0)))
        gl.update()
        o, d = random_rays(scene.all_triangles()[0], 1500, rng)
        assert_exact(gl, scene, o, d, label=f"overflowing update {k}")
    assert gl._tiler.reruns >= before + 1


def test_covering_triangle_path_gives_identical_lists():
    skip_unless_gl()
    scene = _field_scene("procedural")
    scene.add(soup(30, 27, size=1.0, scale=6.0))     # big triangles: wide footprints
    cpu = vlfgl.VisibilityField(scene, level=2, resolution=32, backend="cpu")
    gl = vlfgl.VisibilityField(scene, level=2, resolution=32, backend="gl",
                               gl_options={"max_point_side": 2})
    last = gl._tiler.last
    assert last.get("covering_triangles", 0) > 0, f"no triangle went the covering-triangle path: {last}"
    _assert_same_static(cpu, gl, "max_point_side=2")


def test_entry_stream_to_csr():
    """The GL tiler's stream: a triangle's header (top bit | id), then its tile keys. Keys are
    bucketed by tile, each with the triangle of the last header before it (also across the
    chunks the parse splits the stream into); a stream with a key outside the grid or without a
    leading header is refused."""
    from vlfgl.tiling.gl import ENTRY_TRIANGLE, stream_to_csr

    rng = np.random.default_rng(5)
    n_tiles = 50
    words, pairs = [], []
    # long runs first, so that every split into 2-4 chunks cuts one: a chunk then starts with
    # keys whose triangle only the last header before the cut names
    for tri, run in ((60001, 50000), (60002, 90000), (60003, 30000), (60004, 70000)):
        keys = rng.integers(0, n_tiles, run)
        words += [int(ENTRY_TRIANGLE) | tri] + [int(k) for k in keys]
        pairs += [(int(k), tri) for k in keys]
    for tri in rng.permutation(50000)[:40000]:
        keys = rng.choice(n_tiles, rng.integers(1, 6), replace=False)
        words += [int(ENTRY_TRIANGLE) | int(tri)] + [int(k) for k in keys]
        pairs += [(int(k), int(tri)) for k in keys]
    words = np.array(words, np.uint32)      # > 2 x 65536 words: parsed in chunks by two threads
    assert len(words) > 2 * 65536
    for chunks in (2, 3, 4):
        assert not words[-(-len(words) // chunks)] & ENTRY_TRIANGLE, "a chunk would start at a header"
    offsets, ids = stream_to_csr(words, n_tiles, ascending=True)
    want = sorted(pairs)
    assert offsets[-1] == len(want) == len(ids)
    got = [(t, int(i)) for t in range(n_tiles) for i in ids[offsets[t]:offsets[t + 1]]]
    assert got == want
    unsorted_offsets, unsorted_ids = stream_to_csr(words, n_tiles, ascending=False)
    assert np.array_equal(unsorted_offsets, offsets)
    for t in range(n_tiles):
        assert sorted(unsorted_ids[offsets[t]:offsets[t + 1]]) == list(ids[offsets[t]:offsets[t + 1]])
    with pytest.raises(RuntimeError, match="malformed"):
        stream_to_csr(np.array([int(ENTRY_TRIANGLE) | 1, 3, n_tiles], np.uint32), n_tiles)
    with pytest.raises(RuntimeError, match="malformed"):
        stream_to_csr(np.array([3, int(ENTRY_TRIANGLE) | 1, 4], np.uint32), n_tiles)


def test_wide_footprint_list_overflow_reruns_with_identical_lists(monkeypatch):
    """Footprints too wide for the compute pass's masks are listed for the point draw; a list
    that starts too short (4 items) must be caught and the pass re-run, never truncated."""
    skip_unless_gl()
    from vlfgl.tiling import gl as gl_tiling

    monkeypatch.setattr(gl_tiling, "WIDE_MAX", 4)
    scene = _field_scene("procedural")
    scene.add(soup(30, 28, size=0.5, scale=3.0))     # big triangles: wide footprints
    cpu = vlfgl.VisibilityField(scene, level=2, resolution=32, backend="cpu")
    gl = vlfgl.VisibilityField(scene, level=2, resolution=32, backend="gl")
    last = gl._tiler.last
    assert last["point_footprints"] > 4, f"too few wide footprints to overflow the list: {last}"
    assert gl._tiler.reruns >= 1, "a 4-item list of wide footprints must overflow and re-run"
    _assert_same_static(cpu, gl, "WIDE_MAX=4")


@pytest.mark.parametrize("backend", ["cpu", "gl"])
def test_entry_cover_holds_every_point_of_its_triangle(backend):
    """Each static entry's 4 x 4 sub-cell cover (lists.py) must contain the sub-cell of every
    point of its triangle inside the tile: corners, edge points and interior points, in dense
    tiles (where the traversal filters by cover) and sparse ones. A missing bit would make a ray
    skip a triangle it hits."""
    skip_unless_gl(backend)
    with vlfgl.VisibilityField(_cover_scene(), level=1, resolution=8, backend=backend, progress=False) as field:
        offsets = field._s_offsets
        assert (np.diff(offsets) > 8).any(), "no crowded tile: the cover filter is never used"
        _assert_covers_hold_points(field._static_frames, field._s_tris, offsets, field._s_ids, field._s_words)


@pytest.mark.parametrize("n", [5, 24])
def test_trimmed_covers_hold_every_point_of_their_triangle(n):
    """The extra directions' grids trim each entry's cover to the sub-cells its triangle itself
    meets (order_static_lists(..., trim_covers=True)): every point of the triangle, corners and
    edges above all, still lies in a sub-cell of its entry's cover, and trimming drops bits (it
    is not the box's cover again)."""
    from vlfgl.directions import DirectionSet
    from vlfgl.lists import order_static_lists

    scene = _cover_scene()
    tris = np.concatenate([m.world_triangles() for m in scene.meshes])
    frames = frames_for(DirectionSet(1), tris, n)
    offsets, ids = tile_cpu(tris, frames)
    box = order_static_lists(tris, frames, offsets, ids)
    tiles, t_ids, words = order_static_lists(tris, frames, offsets, ids, trim_covers=True)
    assert np.array_equal(tiles, box[0]) and np.array_equal(t_ids, box[1])
    bits = lambda w: np.unpackbits((w >> 16).astype(np.uint16).view(np.uint8)).reshape(-1, 16).sum(1)  # noqa: E731
    assert bits(words).sum() < bits(box[2]).sum()
    assert np.all((words >> 16) & ~(box[2] >> 16) == 0), "a trimmed cover holds a sub-cell the box's does not"
    _assert_covers_hold_points(frames, tris, (tiles[:, 0] & np.uint64(0xFFFFFFFF)).astype(np.int64), t_ids, words)


def _cover_scene():
    scene = vlfgl.Scene()
    scene.add(soup(400, 32, size=0.03))          # small triangles: crowded tiles
    scene.add(soup(30, 33, size=0.6))            # large ones: many tiles each
    return scene


def _assert_covers_hold_points(frames, tris, offsets, ids, words):
    """Every corner, edge point and interior point of every triangle lies, in every direction
    of ``frames``, in a tile whose list (CSR offsets, ids, words) holds the triangle, in a
    sub-cell of that entry's cover."""
    rng = np.random.default_rng(31)
    T, n = len(tris), frames.n
    tile_of_entry = np.repeat(np.arange(frames.n_tiles), np.diff(offsets))
    keys = tile_of_entry * T + ids
    order = np.argsort(keys)
    keys, words = keys[order], words[order]
    # points on every triangle: corners, edge points (where a trimmed cover is tightest) and
    # interior barycentric samples
    along = rng.uniform(0, 1, 8)
    edges = np.concatenate([np.stack([along, 1 - along, 0 * along], 1), np.stack([0 * along, along, 1 - along], 1),
                            np.stack([1 - along, 0 * along, along], 1)])
    bary = np.concatenate([np.eye(3), [[0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5]], edges,
                           rng.dirichlet(np.ones(3), 24)])
    pts = np.einsum("kc,tcj->tkj", bary, tris)                       # (T, K, 3)
    K = len(bary)
    P = project_all(frames, pts.reshape(-1, 3, 3)).reshape(-1, T, K, 2)  # (L, T, K, 2)
    x, y = P[..., 0], P[..., 1]
    i = np.clip(np.floor(x), 0, n - 1).astype(np.int64)
    j = np.clip(np.floor(y), 0, n - 1).astype(np.int64)
    bit = (np.clip(np.floor((y - j) * 4), 0, 3) * 4 + np.clip(np.floor((x - i) * 4), 0, 3)).astype(np.int64)
    L = len(frames.basis)
    tile = (np.arange(L)[:, None, None] * n + j) * n + i
    want = (tile * T + np.arange(T)[None, :, None]).ravel()
    at = np.searchsorted(keys, want)
    found = (at < len(keys)) & (keys[np.minimum(at, len(keys) - 1)] == want)
    assert found.all(), f"{(~found).sum()} triangle points lie in tiles whose list lacks the triangle"
    cover = (words[at].astype(np.int64) >> 16) & 0xFFFF
    missing = (cover >> bit.ravel()) & 1 == 0
    assert not missing.any(), f"{missing.sum()} of {missing.size} points outside their entry's cover"


@pytest.mark.parametrize("backend", ["cpu", "gl"])
def test_tile_occupancy_holds_the_depth_of_every_point_in_the_tile(backend):
    """Each static tile's occupancy word (lists.py: 64 depth bins over its direction's range)
    must hold the bin of every point of every triangle listed in it: a ray skips a tile whose
    occupancy misses its depth window, so a missing bit would hide a hit."""
    skip_unless_gl(backend)
    from vlfgl.lists import OCC_SHIFT, Q_MAX
    rng = np.random.default_rng(37)
    scene = vlfgl.Scene()
    scene.add(soup(300, 38, size=0.05))
    scene.add(soup(20, 39, size=0.8))            # long triangles: wide depth ranges, many bins
    with vlfgl.VisibilityField(scene, level=1, resolution=8, backend=backend, progress=False) as field:
        frames = field._static_frames
        tris = field._s_tris
        T, n, L = len(tris), frames.n, len(frames.basis)
        bary = np.concatenate([np.eye(3), [[0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5]],
                               rng.dirichlet(np.ones(3), 24)])
        pts = np.einsum("kc,tcj->tkj", bary, tris).reshape(-1, 3)            # (T K, 3)
        P = project_all(frames, pts.reshape(-1, 3, 3)).reshape(L, -1, 2)    # (L, T K, 2)
        s = np.einsum("lj,pj->lp", frames.basis[:, 2, :], pts - frames.centre)
        span = frames.depth[:, 1] - frames.depth[:, 0]
        q = (s - frames.depth[:, :1]) * (Q_MAX / span)[:, None]
        inside = (P >= 0).all(-1) & (P < n).all(-1)
        i = np.floor(P[..., 0]).astype(np.int64).clip(0, n - 1)
        j = np.floor(P[..., 1]).astype(np.int64).clip(0, n - 1)
        tile = (np.arange(L)[:, None] * n + j) * n + i
        occ = field._s_tiles[tile, 1]
        b = (np.floor(q).clip(0, Q_MAX).astype(np.int64) >> OCC_SHIFT).astype(np.uint64)
        missing = inside & ((occ >> b) & np.uint64(1) == 0)
        assert inside.sum() > 1000
        assert not missing.any(), f"{missing.sum()} of {inside.sum()} points outside their tile's occupancy"
        empty = np.diff(field._s_offsets) == 0
        assert (field._s_tiles[:-1, 1][empty] == 0).all(), "an empty tile has occupied bins"


@pytest.mark.parametrize("seed", [0, 1])
def test_box_lists_hold_every_tile_the_boxes_triangles_reach(seed):
    """The instance grid's boxes: the CPU tiler's fill of each projected box lists every tile
    that its 12 triangles, tiled one by one, reach (and so every tile the box overlaps), each
    box once; the GL tiler's box lists are the same as its triangles' lists folded per box."""
    from vlfgl.tiling.boxes import BOX_FACES, boxes_per_tile
    from vlfgl.tiling.cpu import tile_boxes_cpu, tile_cpu

    rng = np.random.default_rng(seed)
    ds = vlfgl.DirectionSet(2)
    k = 12
    # sheared, scaled, rotated boxes, some thin, some overlapping
    c = np.arange(8)
    unit = np.stack([c & 1, c >> 1 & 1, c >> 2 & 1], axis=1).astype(float)
    lin = rng.normal(size=(k, 3, 3)) * rng.choice([0.05, 0.5, 1.0], size=(k, 1, 3))
    corners = np.einsum("kij,cj->kci", lin, unit) + rng.uniform(-2, 2, (k, 1, 3))
    frames = frames_for(ds, corners.reshape(-1, 3), 16)
    offsets, ids = tile_boxes_cpu(corners, frames)
    t_off, t_ids = boxes_per_tile(*tile_cpu(np.ascontiguousarray(corners[:, BOX_FACES].reshape(-1, 3, 3)), frames))
    for tile in range(frames.n_tiles):
        got = ids[offsets[tile]:offsets[tile + 1]]
        want = t_ids[t_off[tile]:t_off[tile + 1]]
        assert np.all(np.diff(got) > 0), f"tile {tile}: a box listed twice or out of order"
        assert set(want) <= set(got), f"tile {tile}: boxes {sorted(set(want) - set(got))} missing"
    assert len(ids) <= 1.01 * len(t_ids) + 8, "far more entries than the boxes' triangles reach"
    if gl_unavailable_reason() is None:
        from vlfgl.tiling.gl import GLTiler

        gl = GLTiler()
        try:
            g_off, g_ids = gl.tile_boxes(corners, frames)
        finally:
            gl.close()
        for tile in range(frames.n_tiles):
            assert set(t_ids[t_off[tile]:t_off[tile + 1]]) <= set(g_ids[g_off[tile]:g_off[tile + 1]])
