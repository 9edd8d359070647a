"""DirectionSet: the stored hemisphere of directions, nearest() and the max_angle bound."""
import os
import subprocess
import sys

import numpy as np
import pytest

import vlfgl
from support.scenes import repo_root

LEVELS = [0, 1, 2, 3, 4, 5]


@pytest.fixture(scope="module")
def sets():
    return {lv: vlfgl.DirectionSet(level=lv) for lv in LEVELS}


def _independent_points(level):
    """Vertices of the recursively subdivided regular tetrahedron, written independently."""
    corners = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / np.sqrt(3.0)
    faces = [(corners[a], corners[b], corners[c]) for a, b, c in
             [(0, 1, 2), (0, 3, 1), (0, 2, 3), (1, 3, 2)]]
    unit = lambda p: p / np.linalg.norm(p)  # noqa: E731
    for _ in range(level):
        nxt = []
        for a, b, c in faces:
            ab, bc, ca = unit(a + b), unit(b + c), unit(c + a)
            nxt += [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        faces = nxt
    pts = np.array([p for f in faces for p in f])
    keys = np.round(pts * 1e8).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return pts[first]


def _classes_up_to_sign(pts):
    """Number of distinct +-v classes among unit vectors."""
    keys = []
    for p in pts:
        q = p
        for c in (2, 1, 0):
            if abs(p[c]) > 1e-9:
                q = p if p[c] > 0 else -p
                break
        keys.append(tuple(np.round(q * 1e8).astype(np.int64)))
    return len(set(keys))


def _ref_nearest_abs_dot(d, vectors):
    """max |dot| over all stored directions (d normalised carefully, huge/tiny included)."""
    u = d / np.abs(d).max(axis=1)[:, None]
    u = u / np.linalg.norm(u, axis=1)[:, None]
    best = np.empty(len(d))
    for a in range(0, len(d), 20000):
        best[a:a + 20000] = np.abs(u[a:a + 20000] @ vectors.T).max(axis=1)
    return u, best


def _chosen_abs_dot(u, vectors, idx):
    return np.abs(np.einsum("ij,ij->i", u, vectors[idx]))


@pytest.mark.parametrize("level", LEVELS)
def test_vectors_are_the_subdivided_tetrahedron_one_per_antipodal_pair(sets, level):
    ds = sets[level]
    v = ds.vectors
    assert v.shape == (len(ds), 3) and v.dtype == np.float64
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
    # no v and -v both (and no duplicates)
    dots = v @ v.T
    np.fill_diagonal(dots, 0.0)
    assert np.abs(dots).max() < 1.0 - 1e-9, "two stored directions are equal or opposite"
    # exactly the subdivided tetrahedron's vertices, up to sign
    pts = _independent_points(level)
    assert len(ds) == _classes_up_to_sign(pts)
    best = np.abs(pts @ v.T).max(axis=1)
    assert np.all(best > 1.0 - 1e-9), "a vertex of the subdivided tetrahedron is not stored (up to sign)"
    best_back = np.abs(v @ pts.T).max(axis=1)
    assert np.all(best_back > 1.0 - 1e-9), "a stored direction is not a vertex of the subdivision"


def test_lengths_grow_with_level(sets):
    lens = [len(sets[lv]) for lv in LEVELS]
    assert lens[0] == 4           # the tetrahedron has no antipodal vertices
    assert lens[1] == 7           # + 6 edge midpoints = the 3 axes, 3 antipodal pairs
    assert all(b > 3 * a for a, b in zip(lens[1:], lens[2:]))


def _adversarial(ds, rng):
    v = ds.vectors
    out = [v, -v, np.eye(3), -np.eye(3)]
    # midpoints between each stored direction and its nearest neighbours (either sign)
    dots = v @ v.T
    np.fill_diagonal(dots, 0.0)
    order = np.argsort(-np.abs(dots), axis=1)[:, :min(6, len(v) - 1)]
    for k in range(order.shape[1]):
        j = order[:, k]
        s = np.sign(dots[np.arange(len(v)), j])[:, None]
        m = v + s * v[j]
        out += [m, -m, v - s * v[j]]
    z0 = rng.normal(size=(5000, 3))
    z0[:, 2] = 0.0
    z0n = z0.copy()
    z0n[:, 2] = -0.0
    out += [z0, z0n]
    # on the octahedral folds and the coordinate planes
    xy = rng.normal(size=(2000, 3))
    xy[:, 0] = xy[:, 1]
    out.append(xy)
    xz = rng.normal(size=(2000, 3))
    xz[:, 1] = 0.0
    out.append(xz)
    xz2 = rng.normal(size=(2000, 3))
    xz2[:, 0] = 0.0
    out.append(xz2)
    out.append(np.array([[1, 1, 0], [1, -1, 0], [-1, 1, 0], [-1, -1, 0], [1, 1, 1], [-1, -1, -1],
                         [0, 1, 1], [1, 0, 1], [0, -1, 1], [0, 1e-300, 1], [1e-300, 0, -1]], float))
    d = np.concatenate([np.asarray(a, float) for a in out])
    keep = np.any(d != 0.0, axis=1)
    return d[keep]


@pytest.mark.parametrize("level", LEVELS)
def test_nearest_is_the_argmax_of_abs_dot(sets, level):
    ds = sets[level]
    rng = np.random.default_rng(100 + level)
    d = np.concatenate([rng.normal(size=(100_000, 3)), _adversarial(ds, rng)])
    idx = ds.nearest(d)
    assert idx.shape == (len(d),) and idx.dtype == np.int64
    assert idx.min() >= 0 and idx.max() < len(ds)
    u, best = _ref_nearest_abs_dot(d, ds.vectors)
    chosen = _chosen_abs_dot(u, ds.vectors, idx)
    bad = chosen < best - 1e-12
    assert not bad.any(), (f"{bad.sum()} queries: nearest() is not the argmax of |dot|, "
                           f"first {d[bad][0].tolist()} -> {idx[bad][0]}")
    # a stored direction (or its negative) is its own nearest
    L = len(ds)
    assert np.array_equal(ds.nearest(ds.vectors), np.arange(L))
    assert np.array_equal(ds.nearest(-ds.vectors), np.arange(L))


def test_runs_of_one_direction_get_each_row_s_own_answer(sets):
    """nearest_many gives a row equal to the one before it that row's answer: runs of one
    direction (a sun's rays), runs that cross its blocks' borders, a signed zero beside an
    unsigned one and runs broken by single other rows must all answer as row by row."""
    from vlfgl.directions import NEAREST_BLOCK

    ds = sets[3]
    rng = np.random.default_rng(8)
    picks = rng.normal(size=(40, 3))
    picks[0] = [0.0, -0.0, 1.0]
    picks[1] = [-0.0, 0.0, 1.0]
    runs = rng.integers(1, 2 * NEAREST_BLOCK, 40)
    d = np.repeat(picks, runs, axis=0)
    d[rng.choice(len(d), 50, replace=False)] = rng.normal(size=(50, 3))
    one_by_one = np.array([ds.nearest(row[None])[0] for row in np.unique(d, axis=0)])
    want = one_by_one[np.unique(d, axis=0, return_inverse=True)[1].ravel()]
    assert np.array_equal(ds.nearest(d), want)


@pytest.mark.parametrize("level", [0, 2, 5])
@pytest.mark.parametrize("magnitude", [1e-300, 1e-310, 1e-150, 1e150, 1e300, 1e308])
def test_nearest_ignores_the_length(sets, level, magnitude):
    """any length > 0: tiny (even subnormal) and huge (finite) vectors give the same index."""
    ds = sets[level]
    rng = np.random.default_rng(7)
    u = rng.normal(size=(5000, 3))
    u /= np.abs(u).max(axis=1)[:, None]          # components in [-1, 1], the largest is +-1
    d = u * magnitude
    assert np.all(np.isfinite(d)) and np.all(np.any(d != 0, axis=1))
    _, best = _ref_nearest_abs_dot(u, ds.vectors)
    idx = ds.nearest(d)
    chosen = _chosen_abs_dot(u / np.linalg.norm(u, axis=1)[:, None], ds.vectors, idx)
    bad = chosen < best - 1e-12
    assert not bad.any(), (f"{bad.sum()}/{len(d)} vectors of length ~{magnitude:g} get a wrong "
                           f"nearest direction, e.g. {d[bad][0].tolist()} -> {idx[bad][0]}")


def _angles_to_nearest(ds, d):
    u = d / np.linalg.norm(d, axis=1)[:, None]
    idx = ds.nearest(u)
    c = np.clip(_chosen_abs_dot(u, ds.vectors, idx), -1.0, 1.0)
    return np.arccos(c)


def _refined_worst(ds, rng, n_samples=200_000, keep=40, rounds=60):
    """Observed worst angle: dense random samples, then a local ascent from the worst ones."""
    d = rng.normal(size=(n_samples, 3))
    ang = _angles_to_nearest(ds, d)
    worst = ang.max()
    pts = d[np.argsort(-ang)[:keep]]
    pts /= np.linalg.norm(pts, axis=1)[:, None]
    cur = _angles_to_nearest(ds, pts)
    sigma = 0.5 * ds.max_angle
    for _ in range(rounds):
        trial = pts[:, None, :] + rng.normal(0, sigma, (keep, 16, 3))
        trial = trial.reshape(-1, 3)
        a = _angles_to_nearest(ds, trial).reshape(keep, 16)
        k = a.argmax(axis=1)
        better = a[np.arange(keep), k] > cur
        pts[better] = trial.reshape(keep, 16, 3)[better, k[better]]
        pts /= np.linalg.norm(pts, axis=1)[:, None]
        cur = np.maximum(cur, a[np.arange(keep), k])
        sigma *= 0.85
    return max(worst, cur.max()), ang


@pytest.mark.parametrize("level", LEVELS)
def test_max_angle_is_an_honest_and_tight_bound(sets, level):
    ds = sets[level]
    rng = np.random.default_rng(200 + level)
    assert isinstance(ds.max_angle, float) and 0.0 < ds.max_angle < np.pi / 2
    observed, ang = _refined_worst(ds, rng)
    assert ang.max() <= ds.max_angle, f"a random vector is {np.degrees(ang.max())} deg away"
    assert observed <= ds.max_angle, (f"observed {np.degrees(observed):.6f} deg > max_angle "
                                      f"{np.degrees(ds.max_angle):.6f} deg")
    assert observed >= 0.97 * ds.max_angle, (f"max_angle {np.degrees(ds.max_angle):.4f} deg is loose: "
                                             f"the worst vector found is {np.degrees(observed):.4f} deg")
    # the adversarial vectors are within the bound too
    adv = _adversarial(ds, rng)
    assert _angles_to_nearest(ds, adv).max() <= ds.max_angle


def test_max_angle_of_the_tetrahedron_is_known(sets):
    # +-tetrahedron = the cube's corners: the worst vector is a face centre, arccos(1/sqrt 3) away
    assert sets[0].max_angle == pytest.approx(np.arccos(1 / np.sqrt(3.0)), rel=1e-9)
    # every subdivision strictly shrinks the bound
    angles = [sets[lv].max_angle for lv in LEVELS]
    assert all(b < a for a, b in zip(angles, angles[1:]))


@pytest.mark.parametrize("bad_row", [0, 3])
@pytest.mark.parametrize("value", [0.0, np.nan, np.inf, -np.inf])
def test_zero_or_non_finite_rows_raise_naming_d_and_the_row(sets, bad_row, value):
    ds = sets[2]
    d = np.random.default_rng(0).normal(size=(6, 3))
    if value == 0.0:
        d[bad_row] = 0.0
    else:
        d[bad_row, 1] = value
    with pytest.raises(ValueError) as exc:
        ds.nearest(d)
    msg = str(exc.value)
    assert "d" in msg.split(":")[0] and f"row {bad_row}" in msg, msg


def test_nearest_rejects_wrong_shapes_and_empty_input(sets):
    ds = sets[1]
    for bad in (np.zeros((0, 3)), np.ones(3), np.ones((4, 2)), np.ones((2, 3, 1)), [[1, 2], [3]]):
        with pytest.raises(ValueError):
            ds.nearest(bad)


def test_nearest_accepts_lists_ints_float32_and_fortran_order(sets):
    ds = sets[3]
    rng = np.random.default_rng(3)
    d = rng.normal(size=(1000, 3))
    want = ds.nearest(d)
    assert np.array_equal(ds.nearest(np.asfortranarray(d)), want)
    d32 = d.astype(np.float32)
    assert np.array_equal(ds.nearest(d32), ds.nearest(d32.astype(np.float64)))
    di = np.round(d * 10).astype(np.int32)
    di[~np.any(di != 0, axis=1)] = [1, 0, 0]
    assert np.array_equal(ds.nearest(di), ds.nearest(di.astype(np.float64)))
    assert np.array_equal(ds.nearest(d.tolist()), want)


@pytest.mark.parametrize("level", [-1, 99, 2.5, "x", None, True])
def test_nonsense_level_raises(level):
    with pytest.raises(ValueError) as exc:
        vlfgl.DirectionSet(level=level)
    assert "level" in str(exc.value)


def test_a_million_queries_run(sets):
    ds = sets[4]
    d = np.random.default_rng(5).normal(size=(1_000_000, 3))
    idx = ds.nearest(d)
    assert idx.shape == (1_000_000,)
    sample = np.random.default_rng(6).choice(len(d), 2000, replace=False)
    u, best = _ref_nearest_abs_dot(d[sample], ds.vectors)
    assert np.all(_chosen_abs_dot(u, ds.vectors, idx[sample]) >= best - 1e-12)


def test_every_accepted_level_can_be_built():
    """The largest level the validation accepts builds in bounded memory (6 GiB here) and is the
    full subdivision; one more is refused with a ValueError."""
    import vlfgl.directions as vd

    top = vd.MAX_LEVEL
    with pytest.raises(ValueError):
        vlfgl.DirectionSet(level=top + 1)
    code = (
        "import resource, sys\n"
        "resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30))\n"
        "import numpy as np, vlfgl\n"
        f"ds = vlfgl.DirectionSet(level={top})\n"
        "d = np.random.default_rng(0).normal(size=(20000, 3))\n"
        "i = ds.nearest(d)\n"
        "u = d / np.linalg.norm(d, axis=1)[:, None]\n"
        "ok = np.abs((u * ds.vectors[i]).sum(1)) >= np.abs(u @ ds.vectors.T).max(1) - 1e-12\n"
        "print(len(ds), bool(ok.all()))\n")
    env = dict(os.environ, PYTHONPATH=str(repo_root()))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=300)
    assert res.returncode == 0, (f"DirectionSet(level={top}) (accepted by the validation) failed "
                                 f"within 6 GiB: {res.stderr[-800:]}")
    L, ok = res.stdout.split()
    assert int(L) == _classes_up_to_sign(_independent_points(top)) and ok == "True"


# -- directions of the caller's choosing ---------------------------------------------------------
def test_extra_directions_are_stored_exactly_and_are_their_own_nearest():
    rng = np.random.default_rng(7)
    extra = rng.normal(size=(12, 3)) * rng.uniform(1e-3, 1e3, (12, 1))
    base = vlfgl.DirectionSet(level=2)
    ds = vlfgl.DirectionSet(level=2, extra=extra)
    assert len(ds) == len(base) + 12 and len(ds.extra_ids) == 12
    unit = extra / np.linalg.norm(extra, axis=1)[:, None]
    stored = ds.vectors[ds.extra_ids]
    # up to sign, to the last bits of a normalisation
    assert np.allclose(np.abs(np.einsum("ij,ij->i", stored, unit)), 1.0, rtol=0, atol=4e-16)
    for sign in (1.0, -1.0):
        assert np.array_equal(ds.nearest(sign * extra), ds.extra_ids)
    # the subdivision's directions keep their places and stay their own nearest
    assert np.array_equal(ds.vectors[:len(base)], base.vectors)
    assert np.array_equal(ds.nearest(ds.vectors), np.arange(len(ds)))
    # nearest() is still the argmax of |dot| over everything stored, extras included
    d = np.concatenate([rng.normal(size=(50_000, 3)), extra + 1e-9 * rng.normal(size=extra.shape)])
    u, best = _ref_nearest_abs_dot(d, ds.vectors)
    assert not np.any(_chosen_abs_dot(u, ds.vectors, ds.nearest(d)) < best - 1e-12)
    assert ds.max_angle <= base.max_angle + 1e-12
    assert "extra=12" in repr(ds)


def test_an_extra_parallel_to_a_subdivision_direction_takes_its_place():
    base = vlfgl.DirectionSet(level=1)
    v = base.vectors[3]
    ds = vlfgl.DirectionSet(level=1, extra=[-2.5 * v, [0.3, -0.2, 0.9]])
    assert len(ds) == len(base) + 1
    assert ds.extra_ids[0] == 3 and np.allclose(np.abs(ds.vectors[3] @ v), 1.0, atol=4e-16)
    assert ds.nearest([v])[0] == 3
    one = vlfgl.DirectionSet(level=1, extra=(0.0, 0.0, 7.0))       # a single 3-vector
    assert len(one.extra_ids) == 1 and np.allclose(np.abs(one.vectors[one.extra_ids[0]]), [0, 0, 1])


@pytest.mark.parametrize("extra, words", [
    ([[0.0, 0.0, 0.0]], "row 0 has zero length"),
    ([[1.0, 2.0, 3.0], [0.0, 1.0, 0.0], [-2.0, -4.0, -6.0]], "rows 0 and 2 are parallel"),
    ([[1.0, np.nan, 0.0]], "extra"),
    ([[1.0, 2.0]], "extra"),
    ("up", "extra"),
    ([object(), 1.0, 2.0], "extra"),
    (np.ones((1025, 3)) + np.arange(1025)[:, None] * [0, 0, 1], "at most 1024"),
])
def test_bad_extra_directions_raise_naming_extra(extra, words):
    with pytest.raises(ValueError, match=words):
        vlfgl.DirectionSet(level=1, extra=extra)
