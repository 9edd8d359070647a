"""Property tests (hypothesis): generated scenes and rays agree with brute force on both backends.

These check the traversal's exactness only (field vs brute force, ray by ray); the geometric
sanity of the shared intersection test itself (phantom hits, zero-area triangles) is checked in
test_exact_static.py / test_bad_input.py.
"""
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vlfgl
from support.oracle import Snapshot, assert_exact
from support.scenes import pose

SETTINGS = dict(deadline=None, derandomize=True, print_blob=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                       HealthCheck.data_too_large])

coord = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False, width=64)
grid_coord = st.integers(-8, 8).map(lambda k: k / 8.0)     # shared edges, axis-aligned faces
point = st.tuples(st.one_of(coord, grid_coord), st.one_of(coord, grid_coord), st.one_of(coord, grid_coord))


@st.composite
def scenes(draw, max_tris=16):
    n = draw(st.integers(1, max_tris))
    pts = np.array(draw(st.lists(point, min_size=3, max_size=3 * n + 3)), float)
    faces = np.array(draw(st.lists(st.tuples(*[st.integers(0, len(pts) - 1)] * 3), min_size=1,
                                   max_size=n)), int)
    scale = 10.0 ** draw(st.integers(-3, 4))
    offset = np.array(draw(st.tuples(*[st.sampled_from([0.0, 1.0, -3.5, 1e3, -1e4])] * 3)))
    return pts * scale + offset * scale, faces, scale


@st.composite
def rays(draw, tris, scale, n_max=24):
    """Origins anywhere around the scene; directions random or aimed at vertices / edges / faces."""
    lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
    centre = 0.5 * (lo + hi)
    span = max(float(np.linalg.norm(hi - lo)), 1e-3 * scale)
    k = draw(st.integers(1, n_max))
    out_o, out_d = [], []
    for _ in range(k):
        o = centre + np.array(draw(point)) * span * draw(st.sampled_from([0.3, 1.0, 3.0, 50.0]))
        kind = draw(st.sampled_from(["random", "vertex", "edge", "face", "axis"]))
        t = tris[draw(st.integers(0, len(tris) - 1))]
        if kind == "random":
            d = np.array(draw(point))
        elif kind == "vertex":
            d = t[draw(st.integers(0, 2))] - o
        elif kind == "edge":
            w = draw(st.sampled_from([0.0, 0.25, 0.5, 1.0 / 3.0, 0.9]))
            a = draw(st.integers(0, 2))
            d = t[a] + w * (t[(a + 1) % 3] - t[a]) - o
        elif kind == "face":
            b = np.array([draw(st.floats(0.01, 1.0)) for _ in range(3)])
            d = (b / b.sum()) @ t - o
        else:
            d = np.eye(3)[draw(st.integers(0, 2))] * draw(st.sampled_from([-1.0, 1.0]))
        if not np.any(d != 0.0):
            d = np.array([0.0, 0.0, 1.0])
        d = d * draw(st.sampled_from([1.0, 1e-3, 1e3]))
        out_o.append(o)
        out_d.append(d)
    return np.array(out_o), np.array(out_d)


@given(data=st.data())
@settings(max_examples=35, **SETTINGS)
def test_generated_static_scenes(backend, data):
    v, f, scale = data.draw(scenes())
    scene = vlfgl.Scene()
    scene.add((v, f))
    level = data.draw(st.integers(0, 3), label="level")
    n = data.draw(st.sampled_from([1, 2, 3, 5, 8, 16, 33]), label="resolution")
    field = vlfgl.VisibilityField(scene, level=level, resolution=n, backend=backend)
    snap = Snapshot(scene)
    o, d = data.draw(rays(snap.tris, scale))
    window = data.draw(st.sampled_from(["none", "scalar", "per-ray"]), label="window")
    if window == "none":
        lo, hi = 0.0, np.inf
    elif window == "scalar":
        lo = data.draw(st.sampled_from([-1.0, 0.0, 0.5]))
        hi = lo + data.draw(st.sampled_from([0.0, 0.5, 2.0, np.inf]))
    else:
        lo = np.array([data.draw(st.sampled_from([-np.inf, -1.0, 0.0, 0.3, 1.0])) for _ in range(len(o))])
        hi = lo + np.array([data.draw(st.sampled_from([0.0, 0.7, 1.0, np.inf])) for _ in range(len(o))])
        hi = np.where(np.isnan(hi), np.inf, hi)
    assert_exact(field, snap, o, d, t_min=lo, t_max=hi, label="generated static",
                 check_geometry=False)


move = st.tuples(point, st.floats(-3.2, 3.2), point, st.sampled_from([1.0, 1.0, 0.5, 2.0, 30.0]))


@given(data=st.data())
@settings(max_examples=25, **SETTINGS)
def test_generated_move_sequences(backend, data):
    v, f, scale = data.draw(scenes(max_tris=10))
    mv, mf, _ = data.draw(scenes(max_tris=8))
    scene = vlfgl.Scene()
    scene.add((v, f))
    mover = scene.add((mv / max(1.0, np.abs(mv).max()) * scale, mf), dynamic=True)
    field = vlfgl.VisibilityField(scene, level=data.draw(st.integers(0, 2)),
                                  resolution=data.draw(st.sampled_from([1, 4, 9, 16])), backend=backend)
    moves = data.draw(st.lists(move, min_size=1, max_size=5))
    for k, (axis, angle, offset, s) in enumerate(moves):
        if np.linalg.norm(axis) < 1e-6:
            axis = (0.0, 0.0, 1.0)
        g = field.generation
        far = data.draw(st.sampled_from([1.0, 1.0, 1.0, 1e3]))
        scene.set_pose(mover, pose(axis, angle, np.array(offset) * scale * 2.0 * far, scale=s))
        field.update()
        assert field.generation == g + 1
        snap = Snapshot(scene)
        o, d = data.draw(rays(snap.tris, scale, n_max=16))
        assert_exact(field, snap, o, d, label=f"move {k}", check_geometry=False)
