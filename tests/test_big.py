"""Big batches (chunked traversal) and crowded tiles (hundreds of entries a tile)."""
import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
import vlfgl.field as vfield
from support.oracle import Snapshot, assert_exact
from support.rays import random_directions, random_rays
from support.scenes import soup, translate


@pytest.fixture(scope="module")
def small_scene():
    s = vlfgl.Scene()
    s.add(tc.icosphere(subdivisions=2, radius=0.5), pose=translate((0.5, 0.5, 0.5)))
    s.add(soup(50, 80))
    s.add(tc.box(extents=(0.3, 0.3, 0.3)), dynamic=True, pose=translate((1.2, 0.2, 0.4)))
    return s


def test_two_million_rays_in_one_call_equal_four_chunks(small_scene, backend):
    assert vfield.RAY_CHUNK == 1 << 20, "the test assumes 2M rays span two traversal chunks"
    field = vlfgl.VisibilityField(small_scene, level=2, resolution=32, backend=backend)
    N = 2_000_000
    rng = np.random.default_rng(81)
    o = rng.uniform(-0.5, 1.5, (N, 3))
    d = random_directions(rng, N)
    lo = np.where(rng.random(N) < 0.1, rng.uniform(0, 0.5, N), 0.0)
    hi = np.where(rng.random(N) < 0.2, rng.uniform(0.5, 2.0, N), np.inf)
    whole = field.cast_rays(o, d, t_min=lo, t_max=hi)
    occ = field.occluded(o, d, t_min=lo, t_max=hi)
    assert whole.t.shape == (N,) and occ.shape == (N,)
    parts = [field.cast_rays(o[a:a + 500_000], d[a:a + 500_000], t_min=lo[a:a + 500_000], t_max=hi[a:a + 500_000])
             for a in range(0, N, 500_000)]
    for name in ("t", "mesh_id", "prim_id", "uv", "normal"):
        joined = np.concatenate([getattr(p, name) for p in parts])
        assert np.array_equal(getattr(whole, name), joined), f"{name}: one 2M call != 4 calls of 500k"
    occ_parts = np.concatenate([field.occluded(o[a:a + 500_000], d[a:a + 500_000], t_max=hi[a:a + 500_000],
                                               t_min=lo[a:a + 500_000]) for a in range(0, N, 500_000)])
    assert np.array_equal(occ, occ_parts)
    assert np.array_equal(occ, np.isfinite(whole.t))
    # brute force on a sample, including the rays around the chunk boundary
    c = vfield.RAY_CHUNK
    idx = np.unique(np.concatenate([np.arange(c - 300, c + 300), np.arange(0, 300), np.arange(N - 300, N),
                                    rng.choice(N, 6000, replace=False)]))
    assert_exact(field, small_scene, o[idx], d[idx], lo[idx], hi[idx], label="2M sample")
    from vlfgl.bruteforce import cast_rays_bruteforce

    bf = cast_rays_bruteforce(small_scene, o[idx], d[idx], lo[idx], hi[idx])
    assert np.array_equal(np.isfinite(bf.t), np.isfinite(whole.t[idx]))
    hit = np.isfinite(bf.t)
    assert np.allclose(whole.t[idx][hit], bf.t[hit], rtol=1e-9, atol=0)


def _crowded_scene(seed=82, n=300):
    """n large random triangles, each spanning three corners of the scene's cube."""
    rng = np.random.default_rng(seed)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    idx = np.array([rng.choice(8, 3, replace=False) for _ in range(n)])
    tris = corners[idx] * rng.uniform(0.7, 1.0, (n, 3, 1)) + rng.normal(0, 0.05, (n, 3, 3))
    s = vlfgl.Scene()
    s.add((tris.reshape(-1, 3), np.arange(3 * n).reshape(-1, 3)))
    return s


@pytest.mark.parametrize("level,n", [(1, 8), (2, 16)])
def test_crowded_tiles_are_exact(backend, level, n):
    scene = _crowded_scene()
    field = vlfgl.VisibilityField(scene, level=level, resolution=n, backend=backend)
    counts = np.diff(field._s_offsets)
    assert counts.max() > 128, f"tiles are not crowded enough to test the sort path: {counts.max()}"
    assert np.median(counts[counts > 0]) > 50, "most tiles should list dozens to hundreds of triangles"
    snap = Snapshot(scene)
    rng = np.random.default_rng(83)
    o, d = random_rays(snap.tris, 4000, rng, outside=0.4)
    assert_exact(field, snap, o, d, label="crowded")
    lo = rng.uniform(-1, 1, len(o))
    assert_exact(field, snap, o, d, t_min=lo, t_max=lo + rng.exponential(0.5, len(o)),
                 label="crowded, windows")
    # rays from inside the tangle, many candidates before the first hit
    o2 = rng.uniform(-0.3, 0.3, (3000, 3))
    assert_exact(field, snap, o2, random_directions(rng, 3000), label="crowded, from inside")


def test_crowded_dynamic_tiles_are_exact(backend):
    """The same tangle as a dynamic mesh (linear, unordered dynamic lists) next to a static one."""
    s = vlfgl.Scene()
    crowd = _crowded_scene(84, 200).mesh(0)
    s.add((crowd.vertices, crowd.faces), dynamic=True)
    s.add(tc.icosphere(subdivisions=2), pose=translate((0.2, 0.1, 0.0)))
    field = vlfgl.VisibilityField(s, level=2, resolution=16, backend=backend)
    rng = np.random.default_rng(85)
    for k in range(2):
        s.set_pose(0, translate((0.1 * k, -0.2 * k, 0.0)))
        field.update()
        snap = Snapshot(s)
        o, d = random_rays(snap.tris, 3000, rng, outside=0.4)
        assert_exact(field, snap, o, d, label=f"crowded dynamic {k}")


def test_fields_that_cannot_fit_are_refused_before_building(monkeypatch):
    """A field whose tiles alone exceed what a field can index, or the memory available, is
    refused with a clear error before anything big is allocated."""
    scene = vlfgl.Scene()
    scene.add((np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]])))
    # level 5 (1957 directions) x 2048^2 tiles > 2^31 tile keys
    with pytest.raises(ValueError, match="resolution"):
        vlfgl.VisibilityField(scene, level=5, resolution=2048, backend="cpu")
    # pretend only 1 MiB is available: 109 x 64^2 tiles need 3.4 MiB of tile words
    monkeypatch.setattr(vfield, "_available_memory", lambda: 1 << 20)
    with pytest.raises(MemoryError, match="lower level or resolution"):
        vlfgl.VisibilityField(scene, level=3, resolution=64, backend="cpu")
    monkeypatch.undo()
    field = vlfgl.VisibilityField(scene, level=3, resolution=64, backend="cpu")
    assert field.stats()["static_entries"] > 0


def test_ten_million_rays_in_one_call_with_bounded_memory():
    """10M rays in one call: answers right (checked on a sample against brute force) and the
    call's own allocations stay within its outputs plus a bounded working set (chunking)."""
    import tracemalloc

    from vlfgl.bruteforce import cast_rays_bruteforce

    scene = vlfgl.Scene()
    scene.add(tc.box(extents=(2.0, 2.0, 2.0)))
    scene.add(tc.icosphere(subdivisions=1, radius=0.5), pose=translate((2.5, 0.0, 0.0)))
    field = vlfgl.VisibilityField(scene, level=1, resolution=8, backend="cpu")
    n = 10_000_000
    rng = np.random.default_rng(5)
    # float32 input: converting it all at once would take 480 MB; chunked, 2^20 rays at a time
    o = rng.uniform(-4.0, 4.0, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    field.cast_rays(o[:10], d[:10])                   # compile outside the measurement
    tracemalloc.start()
    hits = field.cast_rays(o, d)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    out_bytes = hits.t.nbytes + hits.mesh_id.nbytes + hits.prim_id.nbytes + hits.uv.nbytes + hits.normal.nbytes
    # outputs, the per-ray triangle index and occlusion flags, and per-chunk temporaries of
    # 2^20 rays; a whole-batch float64 copy of the inputs (480 MB) would not fit
    assert peak < out_bytes + n * 16 + (1 << 20) * 200, (peak, out_bytes)
    sample = rng.choice(n, 20_000, replace=False)
    bf = cast_rays_bruteforce(scene, o[sample], d[sample])
    assert np.array_equal(np.isfinite(hits.t[sample]), np.isfinite(bf.t))
    hit = np.isfinite(bf.t)
    assert np.allclose(hits.t[sample][hit], bf.t[hit], rtol=1e-12, atol=0)


def test_a_million_triangles_at_a_modest_level():
    """A scene of a million triangles builds at level 1, n=32 and answers exactly."""
    from vlfgl.bruteforce import cast_rays_bruteforce

    rng = np.random.default_rng(8)
    n_tris = 1_000_000
    centres = rng.uniform(-1.0, 1.0, (n_tris, 1, 3))
    tris = centres + rng.normal(scale=2e-3, size=(n_tris, 3, 3))
    scene = vlfgl.Scene()
    scene.add((tris.reshape(-1, 3), np.arange(3 * n_tris).reshape(-1, 3)))
    field = vlfgl.VisibilityField(scene, level=1, resolution=32, backend="cpu")
    st = field.stats()
    assert st["static_triangles"] == n_tris and st["static_entries"] >= n_tris * st["directions"]
    o = rng.uniform(-1.5, 1.5, (400, 3))
    d = rng.normal(size=(400, 3))
    hits = field.cast_rays(o, d)
    bf = cast_rays_bruteforce(scene, o, d)
    assert np.array_equal(np.isfinite(hits.t), np.isfinite(bf.t))
    hit = np.isfinite(bf.t)
    assert hit.sum() > 50
    assert np.allclose(hits.t[hit], bf.t[hit], rtol=1e-12, atol=0)
