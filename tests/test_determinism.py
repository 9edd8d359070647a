"""Determinism: separate builds give bit-identical answers; shared edges resolve the same way."""
import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
from support.gl import skip_unless_gl
from support.oracle import Snapshot, brute
from support.rays import aimed_rays, aimed_targets, edge_points, random_rays
from support.scenes import soup, translate


def _scene(dynamic=False):
    s = vlfgl.Scene()
    s.add(soup(120, 70))
    s.add(tc.icosphere(subdivisions=2, radius=0.4), pose=translate((0.5, 0.5, 0.5)), dynamic=dynamic)
    s.add(tc.box(extents=(0.5, 0.5, 0.5)), pose=translate((1.5, 0.2, 0.3)), dynamic=dynamic)
    return s


def _rays(scene, seed=0):
    rng = np.random.default_rng(seed)
    snap = Snapshot(scene)
    o, d = random_rays(snap.tris, 4000, rng)
    # plenty of rays through shared edges and vertices of the closed meshes
    tris = scene.mesh(1).world_triangles()
    e = edge_points(tris, rng, 1)
    eo, ed = aimed_rays(np.concatenate([e, tris.reshape(-1, 3)]), tris, rng, n=3000)
    return np.concatenate([o, eo]), np.concatenate([d, ed])


def _answers(field, o, d):
    h = field.cast_rays(o, d)
    return h.t, h.mesh_id, h.prim_id, h.uv, h.normal, field.occluded(o, d)


def _same(a, b, what):
    names = ["t", "mesh_id", "prim_id", "uv", "normal", "occluded"]
    for name, x, y in zip(names, a, b):
        assert x.dtype == y.dtype and x.shape == y.shape
        if not np.array_equal(x, y):
            bad = np.flatnonzero(np.any((x != y).reshape(len(x), -1), axis=1))
            raise AssertionError(f"{what}: {name} differs on {len(bad)} rays, first {bad[0]}: "
                                 f"{x[bad[0]]!r} vs {y[bad[0]]!r}")


@pytest.mark.parametrize("dynamic", [False, True])
def test_two_builds_are_bit_identical(backend, dynamic):
    scene = _scene(dynamic)
    o, d = _rays(scene)
    a = vlfgl.VisibilityField(scene, level=2, resolution=32, backend=backend)
    b = vlfgl.VisibilityField(scene, level=2, resolution=32, backend=backend)
    ra = _answers(a, o, d)
    _same(ra, _answers(b, o, d), "second build")
    _same(ra, _answers(a, o, d), "same field, asked again")
    # the answer of a ray does not depend on the batch it came in (parallel order, chunking)
    perm = np.random.default_rng(1).permutation(len(o))
    rp = _answers(a, o[perm], d[perm])
    _same(tuple(x[perm] for x in ra), rp, "permuted batch")
    part = _answers(a, o[:777], d[:777])
    _same(tuple(x[:777] for x in ra), part, "sub-batch")
    one = _answers(a, o[5:6], d[5:6])
    _same(tuple(x[5:6] for x in ra), one, "single ray")
    if dynamic:
        scene.set_pose(1, translate((0.6, 0.4, 0.5)))
        a.update()
        b.update()
        _same(_answers(a, o, d), _answers(b, o, d), "after the same update")


def test_backends_agree_bit_for_bit_on_static_scenes():
    """The static lists are identical across backends, so every answer is too."""
    skip_unless_gl()
    scene = _scene(False)
    o, d = _rays(scene, 2)
    cpu = vlfgl.VisibilityField(scene, level=2, resolution=32, backend="cpu")
    gl = vlfgl.VisibilityField(scene, level=2, resolution=32, backend="gl")
    _same(_answers(cpu, o, d), _answers(gl, o, d), "cpu vs gl")


def _two_triangles():
    # tri 0 and tri 1 share the edge (0,0,0)-(1,0,0); written in opposite windings, as a mesh does
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 1.0, 0.0], [0.5, -1.0, 0.0]])
    f = np.array([[0, 1, 2], [1, 0, 3]])
    return v, f


@pytest.mark.parametrize("level,n", [(0, 1), (2, 16), (3, 64)])
def test_ray_through_a_shared_edge_always_picks_the_same_triangle(backend, level, n):
    v, f = _two_triangles()
    scene = vlfgl.Scene()
    scene.add((v, f))
    rng = np.random.default_rng(3)
    xs = np.concatenate([[0.25, 0.5, 0.75, 0.1, 0.9], rng.uniform(0.01, 0.99, 40)])
    target = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], 1)
    dirs = np.concatenate([[[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.3, 0.0, -1.0], [0.0, 0.4, -1.0]],
                           rng.normal(size=(20, 3))])
    dirs[np.abs(dirs[:, 2]) < 0.1, 2] = 1.0
    o = (target[:, None, :] - 3.0 * dirs[None, :, :]).reshape(-1, 3)
    d = np.tile(dirs, (len(target), 1))
    first = None
    for rep in range(3):
        field = vlfgl.VisibilityField(scene, level=level, resolution=n, backend=backend)
        for ask in range(3):
            h = field.cast_rays(o, d)
            assert np.all(np.isfinite(h.t)), \
                f"{np.sum(~np.isfinite(h.t))} rays slipped through the shared edge (not watertight)"
            assert np.allclose(h.t, 3.0, rtol=1e-12)
            assert np.all(field.occluded(o, d))
            if first is None:
                first = h.prim_id.copy()
            assert np.array_equal(h.prim_id, first), f"build {rep}, ask {ask}: the tie resolved differently"
    # and the choice is the same ray by ray, whatever batch the ray is in
    for k in range(0, len(o), 97):
        assert field.cast_rays(o[k:k + 1], d[k:k + 1]).prim_id[0] == first[k]


def test_rays_through_mesh_vertices_are_watertight_and_stable(backend):
    """Rays through the vertices and edges of a closed mesh never slip through, and the triangle
    each picks (one of the 5-6 meeting there) is the same in every build."""
    scene = vlfgl.Scene()
    scene.add(tc.icosphere(subdivisions=2))
    tris = scene.mesh(0).world_triangles()
    rng = np.random.default_rng(4)
    targets = aimed_targets(tris, rng, 400)
    pts = np.concatenate([targets["vertices"], targets["edges"]])
    o = pts * 3.0 + rng.normal(0, 0.2, pts.shape)
    d = pts - o
    ids = []
    for rep in range(2):
        field = vlfgl.VisibilityField(scene, level=2, resolution=24, backend=backend)
        h = field.cast_rays(o, d)
        assert np.all(np.isfinite(h.t)), "a ray through a vertex or edge of a closed mesh slipped through"
        ids.append(h.prim_id)
    assert np.array_equal(ids[0], ids[1])


@pytest.mark.parametrize("n", [4, 32])
def test_static_lists_do_not_depend_on_the_order_entries_arrive_in(n):
    """The GL tiler hands the static lists over in append order (its compute threads interleave):
    lists.order_static_lists must give the same tiles, ids and words whatever order each tile's
    raw ids come in. n=4 makes crowded tiles (over 128 entries: the argsort path), n=32 short ones."""
    from vlfgl.frames import GridFrames, direction_bases
    from vlfgl.lists import order_static_lists
    from vlfgl.tiling.cpu import tile_cpu

    tris = np.concatenate([v[f] for v, f in (soup(400, 71), soup(300, 72, scale=0.1))])
    basis = direction_bases(vlfgl.DirectionSet(2).vectors)
    lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
    frames = GridFrames.fit(basis, 0.5 * (lo + hi), tris.reshape(-1, 3), n, float(np.linalg.norm(hi - lo)))
    offsets, ids = tile_cpu(tris, frames)
    assert np.diff(offsets).max() > (128 if n == 4 else 8)
    reference = order_static_lists(tris, frames, offsets, ids)
    rng = np.random.default_rng(3)
    for trial in range(3):
        shuffled = ids.copy()
        for t in range(len(offsets) - 1):
            a, b = offsets[t], offsets[t + 1]
            shuffled[a:b] = shuffled[a:b][rng.permutation(b - a)] if trial else shuffled[a:b][::-1]
        got = order_static_lists(tris, frames, offsets, shuffled)
        for name, x, y in zip(("tiles", "ids", "words"), reference, got):
            assert np.array_equal(x, y), f"{name} differ after shuffling each tile's raw ids (trial {trial})"


def test_dynamic_answers_do_not_depend_on_the_order_of_a_tiles_entries(backend):
    """The GL tiler hands the dynamic lists over in append order, and the dynamic search is
    linear: a tie (a ray through a shared edge or vertex, a triangle listed twice) must go to
    the same triangle, the lowest index as in brute force, whatever order a tile lists them in."""
    scene = vlfgl.Scene()
    scene.add(soup(60, 73))
    sphere = tc.icosphere(subdivisions=2, radius=0.4)
    scene.add(sphere, pose=translate((0.5, 0.5, 0.5)), dynamic=True)
    # the same sphere again, on top of the first: every hit on it is an exact tie
    scene.add(sphere, pose=translate((0.5, 0.5, 0.5)), dynamic=True)
    rng = np.random.default_rng(5)
    tris = scene.mesh(1).world_triangles()
    targets = aimed_targets(tris, rng, 300)
    pts = np.concatenate([targets["vertices"], targets["edges"], tris.mean(axis=1)])
    out = pts - (0.5, 0.5, 0.5)
    o = pts + 2.0 * out / np.linalg.norm(out, axis=1)[:, None] + rng.normal(0, 0.3, pts.shape)
    d = pts - o
    for movers in ("instanced", "retile"):
        field = vlfgl.VisibilityField(scene, level=2, resolution=16, backend=backend, movers=movers)
        field.update()
        reference = _answers(field, o, d)
        h = field.cast_rays(o, d)
        on_sphere = np.isin(h.mesh_id, (1, 2))
        assert on_sphere.sum() > 0.6 * len(o)
        assert np.all(h.mesh_id[on_sphere] == 1), f"a tie between the copies went to the later mesh ({movers})"
        bf_t, bf_mesh, _ = brute(scene, o, d, movers=movers)
        assert np.array_equal(h.t, bf_t) and np.array_equal(h.mesh_id, bf_mesh)
        if movers == "retile":      # the same triangle too (held as instances, the walk takes any of a tie)
            assert np.array_equal(h.prim_id, brute(scene, o, d, movers=movers)[2])
    live = np.flatnonzero((field._dyn_stamps == field.generation) & (field._dyn_counts > 1))
    assert len(live) > 100
    original = field._dyn_ids.copy()
    for trial in range(2):
        shuffled = original.copy()
        for t in live:
            a, b = field._dyn_offsets[t], field._dyn_offsets[t] + field._dyn_counts[t]
            shuffled[a:b] = shuffled[a:b][::-1] if trial == 0 else shuffled[a:b][rng.permutation(b - a)]
        field._dyn_ids = shuffled
        _same(reference, _answers(field, o, d), f"each tile's dynamic ids reordered (trial {trial})")



@pytest.mark.parametrize("n_threads", [1, 2, 3, 7, 16])
def test_block_order_deals_every_block_once_in_equal_shares(n_threads):
    from vlfgl.traversal import SEGMENTS_PER_THREAD, block_order

    for n_blocks in [0, 1, 2, 5, 8 * n_threads - 1, 8 * n_threads, 301, 1200]:
        order = block_order(n_blocks, n_threads)
        assert sorted(order.tolist()) == list(range(n_blocks))
        if n_blocks < SEGMENTS_PER_THREAD * n_threads:
            continue
        # the loop's static schedule hands thread t iterations [t n / T, (t + 1) n / T): each
        # share holds runs from both ends of the batch, and as many blocks as any other, to a run
        shares = np.array_split(order, n_threads)
        run = -(-n_blocks // (SEGMENTS_PER_THREAD * n_threads))
        assert max(map(len, shares)) - min(map(len, shares)) <= run
        for share in shares if n_threads > 1 else ():
            assert share.min() < n_blocks // 4 and share.max() >= 3 * n_blocks // 4


def test_answers_do_not_depend_on_the_number_of_threads():
    import numba

    from vlfgl.camera import Camera, OrthographicCamera

    scene = _scene()
    scene.add(tc.icosphere(subdivisions=1, radius=0.3), pose=translate((1.0, 1.2, 0.4)), dynamic=True)
    field = vlfgl.VisibilityField(scene, level=2, resolution=24, backend="cpu",
                                  extra_directions=[(0.3, -1.0, 0.2)])
    static = vlfgl.VisibilityField(_scene(), level=2, resolution=24, backend="cpu",
                                   extra_directions=[(0.3, -1.0, 0.2)])
    o, d = _rays(scene)
    cam = Camera.frame_bounds(scene.bounds(), width=96, height=72)
    eye, rays = cam.generate_rays()
    ortho = OrthographicCamera.frame_bounds(scene.bounds(), (-0.3, 1.0, -0.2), 96, 72).generate_rays()
    sun = np.broadcast_to(np.array([0.3, -1.0, 0.2]) / np.linalg.norm([0.3, -1.0, 0.2]), o.shape)
    pencil = field.pencil(eye[0])

    def everything():
        out = [*_answers(field, o, d), *_answers(field, eye, rays), *_answers(static, *ortho),
               static.occluded(o, sun), field.count_intersections(o, d)]
        h = pencil.cast_rays(rays)
        return out + [h.t, h.mesh_id, h.prim_id]

    limit = numba.config.NUMBA_NUM_THREADS
    if limit < 2:
        pytest.skip("numba runs one thread here: nothing to compare")
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        alone = everything()
        for k in sorted({2, 3, limit} & set(range(2, limit + 1))):
            numba.set_num_threads(k)
            for i, (x, y) in enumerate(zip(everything(), alone)):
                assert np.array_equal(x, y), f"answer {i} differs with {k} threads"
    finally:
        numba.set_num_threads(before)
        field.close()
        static.close()
