"""Rigid movers held as instances (movers="instanced", the default): brute-force exactness of the
two-level path, both backends, compared where meaningful with movers="retile".

Every check goes through support.oracle.assert_exact (float64 brute force over every triangle, an
instance's triangles tested against the ray mapped into its frame as the field does; hit/miss,
t, the named triangle, uv, normal and occluded()).
"""
import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
from support.oracle import Snapshot, assert_exact, brute
from support.rays import aimed_rays, edge_points, random_directions, random_rays
from support.scenes import plane_grid, pose, rotation, soup, translate

LEVEL, RES = 2, 20


@pytest.fixture(params=["instanced", "retile"])
def movers(request):
    """Both ways a field holds rigid movers: instances of their own fields, or re-tiled."""
    return request.param


# -- helpers -----------------------------------------------------------------------------------
def _rays_for(scene, rng, n=1200, movers=(), per_mover=300):
    """(snapshot, origins, directions): random rays over the whole scene plus, per mover, rays
    aimed at its posed vertices, edge points and centroids."""
    snap = Snapshot(scene)
    o, d = random_rays(snap.tris, n, rng)
    parts_o, parts_d = [o], [d]
    for mid in movers:
        tris = scene.mesh(mid).world_triangles()
        pts = np.concatenate([tris.reshape(-1, 3), edge_points(tris, rng, 1), tris.mean(axis=1)])
        pts = pts[rng.choice(len(pts), min(len(pts), per_mover), replace=False)]
        ao, ad = aimed_rays(pts, tris, rng, dist=(0.5, 3.0))
        parts_o.append(ao)
        parts_d.append(ad)
    return snap, np.concatenate(parts_o), np.concatenate(parts_d)


def _check(field, scene, rng, label, movers=(), n=1200, per_mover=300, must_hit=()):
    """assert_exact on _rays_for's rays; every mesh in ``must_hit`` must be hit by some ray
    (so that the rays exercise the movers at all)."""
    snap, o, d = _rays_for(scene, rng, n, movers, per_mover)
    assert_exact(field, snap, o, d, label=label)
    if must_hit:
        hit = set(np.unique(field.cast_rays(o, d).mesh_id).tolist())
        missing = [m for m in must_hit if m not in hit]
        assert not missing, f"[{label}] no ray hit meshes {missing}: the check exercised nothing"
    return snap, o, d


def _random_affine(rng, offset, kind):
    """A 4x4 affine pose of the given kind: 'mirror' (det < 0), 'aniso' (scale (3, 0.05, 1)
    between two rotations), 'shear', or 'general' (random matrix, condition kept < 50)."""
    R1 = rotation(rng.normal(size=3), rng.uniform(0, 2 * np.pi))[:3, :3]
    R2 = rotation(rng.normal(size=3), rng.uniform(0, 2 * np.pi))[:3, :3]
    if kind == "mirror":
        A = R1 @ np.diag([-1.0, 1.3, 0.7]) @ R2
    elif kind == "aniso":
        A = R1 @ np.diag([3.0, 0.05, 1.0]) @ R2
    elif kind == "shear":
        S = np.eye(3)
        S[0, 1], S[0, 2], S[1, 2] = rng.uniform(0.5, 1.5), rng.uniform(-1.0, 1.0), rng.uniform(-0.8, 0.8)
        A = R1 @ S
    else:
        while True:
            A = rng.normal(size=(3, 3))
            if np.linalg.cond(A) < 50:
                break
    P = np.eye(4)
    P[:3, :3] = A
    P[:3, 3] = offset
    return P


def _static_part(scene):
    scene.add(soup(60, 70, scale=3.0), name="soup")
    scene.add(tc.box(extents=(10.0, 10.0, 0.2)), pose=translate((1.5, 1.5, -1.5)), name="floor")


def _static_scene_with_three_movers():
    """(scene, (a, b, c)): _static_part's scene with two instances of one icosphere (a, and b
    of a) and a capsule (c), at (1, 1, 0.5), (2, 0.5, 0.5) and (0.5, 2, 0.5)."""
    scene = vlfgl.Scene()
    _static_part(scene)
    a = scene.add(tc.icosphere(subdivisions=2, radius=0.4), dynamic=True, pose=translate((1.0, 1.0, 0.5)), name="a")
    b = scene.add_instance(a, pose=translate((2.0, 0.5, 0.5)), name="b")
    c = scene.add(tc.capsule(height=0.8, radius=0.25, count=(8, 8)), dynamic=True,
                  pose=translate((0.5, 2.0, 0.5)), name="c")
    return scene, (a, b, c)


def _brute_hits(snap, o, d, movers, t_min=0.0, t_max=np.inf):
    return brute(snap, o, d, t_min=t_min, t_max=t_max, movers=movers)


# -- 1. random affine pose sequences -------------------------------------------------------------
def test_random_affine_pose_sequences(backend, movers):
    """Six updates of random affine poses (mirrors with det < 0, scale (3, 0.05, 1) between two
    rotations, shears, general matrices) of a flat plane grid, a closed icosphere and a box,
    with the poses' kinds rotating over the movers: exact after every update, for random rays
    and rays aimed at the movers' posed vertices, edges and centroids."""
    scene = vlfgl.Scene()
    _static_part(scene)
    grid = scene.add(plane_grid(6, size=1.2), dynamic=True, name="grid")
    ball = scene.add(tc.icosphere(subdivisions=2, radius=0.5), dynamic=True, name="ball")
    crate = scene.add(tc.box(extents=(0.6, 0.4, 0.8)), dynamic=True, name="crate")
    ids = (grid, ball, crate)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    if movers == "instanced":
        st = field.stats()
        assert st["instances"] == 3 and st["prototypes"] == 3 and st["retiled_meshes"] == 0
        assert st["proxy_triangles"] == 36 and st["dynamic_triangles"] == 0
    rng = np.random.default_rng(101)
    kinds = ["mirror", "aniso", "shear", "general"]
    dets = []
    _check(field, scene, rng, "initial", ids, must_hit=ids)
    for step in range(6):
        for j, mid in enumerate(ids):
            kind = kinds[(step + j) % len(kinds)]
            P = _random_affine(rng, rng.uniform(-0.5, 3.5, 3), kind)
            dets.append(np.linalg.det(P[:3, :3]))
            scene.set_pose(mid, P)
        field.update()
        _check(field, scene, rng, f"affine step {step}", ids, must_hit=ids)
    assert min(dets) < 0 < max(dets), "the sequence must include mirrors and proper poses"


# -- 2. leaving the static box -----------------------------------------------------------------
def test_movers_far_outside_the_static_box_and_back(backend, movers):
    """Two instances of one geometry and a second mover go 1e3 scene sizes away (in different
    directions, rotated and scaled), come back inside the static box, go far again: exact after
    every update, also for rays from the static scene towards the far movers and from the far
    movers back towards the static scene; the place a mover left is empty."""
    scene, ids = _static_scene_with_three_movers()
    a, b, c = ids
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    size = float(np.linalg.norm(np.subtract(*scene.bounds())))
    rng = np.random.default_rng(102)
    home = {a: (1.0, 1.0, 0.5), b: (2.0, 0.5, 0.5), c: (0.5, 2.0, 0.5)}
    far = [{a: (1e3 * size, 0, 0), b: (0, -1e3 * size, 3e2 * size), c: (-7e2 * size, 7e2 * size, 0)},
           home,
           {a: (0, 0, 1e3 * size), b: (1e3 * size, 1e3 * size, 1e3 * size), c: home[c]},
           {a: home[b], b: home[a], c: (0, 0, -1e3 * size)},
           home]
    for k, where in enumerate(far):
        for j, mid in enumerate(ids):
            scene.set_pose(mid, pose(rng.normal(size=3), rng.uniform(0, 6), where[mid],
                                     scale=rng.uniform(0.5, 2.0, 3)))
        field.update()
        snap, _, _ = _check(field, scene, rng, f"far step {k}", ids, must_hit=ids)
        for mid in ids:
            pts = scene.mesh(mid).world_triangles().reshape(-1, 3)
            tgt = pts[rng.integers(0, len(pts), 200)]
            o = rng.uniform(-1.0, 4.0, (200, 3))
            assert_exact(field, snap, o, tgt - o, label=f"far step {k}: towards mesh {mid}")
            # from around the mover back to the static scene
            centre = pts.mean(axis=0)
            o2 = centre + random_directions(rng, 200) * rng.uniform(1.0, 4.0, (200, 1))
            d2 = rng.uniform(-1.0, 4.0, (200, 3)) - o2
            assert_exact(field, snap, o2, d2, label=f"far step {k}: from mesh {mid} to the scene")
    # every mover is home again: nothing is left where they were far away
    for mid in ids:
        p = np.asarray(far[0][mid], float)
        o = p + random_directions(rng, 100) * 5.0
        h = field.cast_rays(o, p - o)
        assert np.all(~np.isfinite(h.t)), f"mesh {mid} is still hit at its old far place {p}"


def test_origins_far_from_the_scene_are_exact(backend, movers):
    """Rays from 1e3 and 1e5 scene sizes away (inside the bound docs/api.md gives for exactness)
    towards the static scene and towards two instances of one geometry and a second mover,
    posed off their rest: exact in either movers mode."""
    scene, ids = _static_scene_with_three_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(131)
    for mid, where in zip(ids, ((1.0, 1.0, 0.5), (2.0, 0.5, 0.5), (0.5, 2.0, 0.5))):
        scene.set_pose(mid, pose(rng.normal(size=3), rng.uniform(0, 6), where, scale=rng.uniform(0.5, 2.0, 3)))
    field.update()
    snap = Snapshot(scene)
    lo, hi = scene.bounds()
    size = float(np.linalg.norm(np.subtract(hi, lo)))
    targets = [rng.uniform(lo, hi, (600, 3))]
    for mid in ids:
        pts = scene.mesh(mid).world_triangles().reshape(-1, 3)
        targets.append(pts[rng.integers(0, len(pts), 200)])
    targets = np.concatenate(targets)
    for far in (1e3, 1e5):
        d = random_directions(rng, len(targets))
        assert_exact(field, snap, targets - far * size * d, d, label=f"{far:g} sizes away")


# -- 3. overlapping and nested movers ------------------------------------------------------------
def test_overlapping_and_nested_movers(backend, movers):
    """Two instances of one icosphere interpenetrating (centres 0.6 radius apart), and a small
    sphere mover entirely inside a large box mover; moved together over four updates. Ray
    origins inside the outer box (and inside the overlap and the inner sphere) as well as
    outside: closest hits between overlapping instances and from inside nested ones are exact."""
    scene = vlfgl.Scene()
    _static_part(scene)
    ico = tc.icosphere(subdivisions=2, radius=0.5)
    s1 = scene.add(ico, dynamic=True, name="s1")
    s2 = scene.add_instance(s1, name="s2")
    outer = scene.add(tc.box(extents=(2.0, 1.6, 1.2)), dynamic=True, name="outer")
    inner = scene.add(tc.icosphere(subdivisions=2, radius=0.3), dynamic=True, name="inner")
    ids = (s1, s2, outer, inner)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(103)
    for k in range(4):
        G = pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(0.0, 3.0, 3), scale=rng.uniform(0.7, 1.5, 3))
        H = pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(0.0, 3.0, 3))
        scene.set_pose(s1, G @ translate((-0.15, 0.0, 0.0)))
        scene.set_pose(s2, G @ rotation((0, 1, 1), 0.4 * k) @ translate((0.15, 0.0, 0.0)))
        scene.set_pose(outer, H)
        scene.set_pose(inner, H @ pose((1, 0, 0), 0.3 * k, (0.3, -0.2, 0.1)))
        field.update()
        snap, _, _ = _check(field, scene, rng, f"overlap step {k}", ids, n=800, must_hit=ids)
        # origins inside the outer box (local box, posed), inside the inner sphere, in the overlap
        local = rng.uniform([-1.0, -0.8, -0.6], [1.0, 0.8, 0.6], (800, 3))
        o_box = local @ H[:3, :3].T + H[:3, 3]
        d_box = random_directions(rng, 800)
        inner_tris = scene.mesh(inner).world_triangles()
        d_box[:300] = inner_tris.reshape(-1, 3)[rng.integers(0, inner_tris.size // 3, 300)] - o_box[:300]
        assert_exact(field, snap, o_box, d_box, label=f"overlap step {k}: origins in the outer box")
        h = field.cast_rays(o_box, d_box)
        assert np.any(h.mesh_id == outer) and np.any(h.mesh_id == inner)
        centre_in = inner_tris.reshape(-1, 3).mean(axis=0)
        o_in = centre_in + rng.uniform(-0.05, 0.05, (300, 3))
        assert_exact(field, snap, o_in, random_directions(rng, 300), label=f"overlap step {k}: in the inner sphere")
        lens = (G @ np.array([0.0, 0.0, 0.0, 1.0]))[:3]         # between the two centres: in both spheres
        o_lens = lens + rng.uniform(-0.05, 0.05, (300, 3))
        d_lens = random_directions(rng, 300)
        assert_exact(field, snap, o_lens, d_lens, label=f"overlap step {k}: in the overlap")
        hl = field.cast_rays(o_lens, d_lens)
        assert np.any(hl.mesh_id == s1) and np.any(hl.mesh_id == s2)


# -- 4. origins inside a mover, windows ending inside it --------------------------------------------
def _windows_around_hits(snap, o, d, movers):
    """Rays and per-ray (t_min, t_max) windows whose ends fall just before/after the first and
    second brute-force hits, and half-way between them (inside a closed mover that the ray
    crosses)."""
    t1, _, _ = _brute_hits(snap, o, d, movers)
    ok = np.isfinite(t1) & (t1 > 1e-6)
    o, d, t1 = o[ok], d[ok], t1[ok]
    t2, _, _ = _brute_hits(snap, o, d, movers, t_min=t1 * (1 + 1e-6))
    two = np.isfinite(t2)
    t2f = np.where(two, t2, 2.0 * t1)
    mid = 0.5 * (t1 + t2f)
    inf = np.full_like(t1, np.inf)
    zero = np.zeros_like(t1)
    windows = {
        "t_max=0.999*t1": (zero, 0.999 * t1),
        "t_max=1.001*t1": (zero, 1.001 * t1),
        "t_min=0.999*t1": (0.999 * t1, inf),
        "t_min=1.001*t1": (1.001 * t1, inf),
        "[0.999, 1.001]*t1": (0.999 * t1, 1.001 * t1),
        "t_max=mid": (zero, mid),
        "t_min=mid": (mid, inf),
        "[mid, 0.999*t2]": (mid, np.maximum(mid, 0.999 * t2f)),
        "[mid, 1.001*t2]": (mid, 1.001 * t2f),
        "[1.001*t1, 0.999*t2]": (1.001 * t1, np.maximum(1.001 * t1, 0.999 * t2f)),
    }
    return o, d, windows, int(two.sum())


def test_origins_inside_a_mover_and_windows_ending_inside(backend, movers):
    """Ray origins inside a mover's box (a sheared, mirrored capsule and an instance pair of a
    torus), and t_min/t_max windows just before/after the first and second brute-force hits
    and half-way between them (inside the mover): closest hit and occluded() both exact."""
    scene = vlfgl.Scene()
    _static_part(scene)
    caps = scene.add(tc.capsule(height=1.2, radius=0.4, count=(10, 10)), dynamic=True, name="capsule")
    tor = scene.add(tc.torus(major_radius=0.6, minor_radius=0.2, major_sections=16, minor_sections=8),
                    dynamic=True, name="torus")
    tor2 = scene.add_instance(tor, name="torus2")
    ids = (caps, tor, tor2)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(104)
    shear = np.eye(4)
    shear[0, 1], shear[2, 0] = 0.7, -0.4
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
    for k in range(3):
        scene.set_pose(caps, translate(rng.uniform(0.5, 2.5, 3)) @ shear @ (mirror if k % 2 else np.eye(4))
                       @ rotation(rng.normal(size=3), rng.uniform(0, 6)))
        scene.set_pose(tor, pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(0.5, 2.5, 3),
                                 scale=(1.5, 1.0, 0.6)))
        scene.set_pose(tor2, pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(0.5, 2.5, 3)))
        field.update()
        snap = Snapshot(scene)
        parts_o, parts_d = [], []
        for mid in ids:
            tris = scene.mesh(mid).world_triangles()
            lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
            o = rng.uniform(lo, hi, (500, 3))
            d = random_directions(rng, 500)
            # half of them aimed at the mover's own vertices and centroids from inside its box
            tgt = np.concatenate([tris.reshape(-1, 3), tris.mean(axis=1)])
            d[:250] = tgt[rng.integers(0, len(tgt), 250)] - o[:250]
            parts_o.append(o)
            parts_d.append(d)
        # and rays from outside through the movers (entry and exit inside the same mover)
        for mid in ids:
            tris = scene.mesh(mid).world_triangles()
            ao, ad = aimed_rays(tris.mean(axis=1), tris, rng, n=200, dist=(0.5, 3.0))
            parts_o.append(ao)
            parts_d.append(ad)
        o, d = np.concatenate(parts_o), np.concatenate(parts_d)
        assert_exact(field, snap, o, d, label=f"step {k}: origins in the movers' boxes")
        wo, wd, windows, n_two = _windows_around_hits(snap, o, d, movers)
        assert len(wo) > 1000 and n_two > 500, "too few rays hit twice: the windows test nothing"
        for name, (lo, hi) in windows.items():
            assert_exact(field, snap, wo, wd, t_min=lo, t_max=hi, label=f"step {k}: window {name}")
        # the windows that end just before the first hit see nothing closer, those just after it do
        occ = field.occluded(wo, wd, t_max=windows["t_max=0.999*t1"][1])
        assert not occ.any()
        assert field.occluded(wo, wd, t_max=windows["t_max=1.001*t1"][1]).all()


# -- 5. many instances of one geometry ----------------------------------------------------------
@pytest.mark.parametrize("how", ["add_instance", "same_object"])
def test_many_instances_share_one_prototype(backend, movers, how):
    """40 movers of one geometry, made by add_instance or by adding the same trimesh object 40
    times (plus, for the latter, one static copy of the same object): exact over three updates
    of random poses; instanced, they share one bottom-level field (stats()['prototypes'] == 1,
    40 instances, 480 proxy triangles); every instance is hit, and hits name each instance's
    own mesh_id (the id brute force finds)."""
    scene = vlfgl.Scene()
    scene.add(soup(40, 75, scale=6.0), name="soup")
    mesh = tc.icosphere(subdivisions=1, radius=0.25)
    rng = np.random.default_rng(105)
    if how == "add_instance":
        first = scene.add(mesh, dynamic=True, pose=translate(rng.uniform(0, 6, 3)))
        ids = [first] + [scene.add_instance(first, pose=translate(rng.uniform(0, 6, 3))) for _ in range(39)]
    else:
        scene.add(mesh, pose=translate((3.0, 3.0, -1.0)), name="static copy")
        ids = [scene.add(mesh, dynamic=True, pose=translate(rng.uniform(0, 6, 3))) for _ in range(40)]
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    faces = len(mesh.faces)
    for k in range(3):
        for mid in ids:
            scene.set_pose(mid, pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(0, 6, 3),
                                     scale=rng.uniform(0.6, 1.6, 3) * rng.choice([-1.0, 1.0], 3)))
        field.update()
        st = field.stats()
        if movers == "instanced":
            assert st["prototypes"] == 1, st["prototypes"]
            assert st["instances"] == 40 and st["proxy_triangles"] == 480
            assert st["prototype_triangles"] == faces and st["retiled_meshes"] == 0
            assert st["dynamic_triangles"] == 0
        else:
            assert st["prototypes"] == 0 and st["instances"] == 0
            assert st["dynamic_triangles"] == 40 * faces and st["retiled_meshes"] == 40
        snap = Snapshot(scene)
        # rays from close by at every instance's own vertices and centroid
        parts_o, parts_d = [], []
        for mid in ids:
            tris = scene.mesh(mid).world_triangles()
            pts = np.concatenate([tris.reshape(-1, 3)[::4], tris.mean(axis=1)[::4]])
            c = tris.reshape(-1, 3).mean(axis=0)
            dirs = pts - c
            o = c + 3.0 * dirs                 # from outside the instance, towards its surface
            parts_o.append(o)
            parts_d.append(pts - o)
        o, d = np.concatenate(parts_o), np.concatenate(parts_d)
        ro, rd = random_rays(snap.tris, 1000, rng)
        o, d = np.concatenate([o, ro]), np.concatenate([d, rd])
        assert_exact(field, snap, o, d, label=f"{how}, step {k}")
        h = field.cast_rays(o, d)
        bt, bmesh, bprim = _brute_hits(snap, o, d, movers)
        hit = np.isfinite(h.t)
        assert set(ids) <= set(h.mesh_id[hit].tolist()), "some instance is never hit"
        wrong = np.flatnonzero(hit & (h.mesh_id != bmesh))
        assert len(wrong) == 0, (f"{how}, step {k}: {len(wrong)} hits name another mesh than brute force, "
                                 f"first ray {wrong[0] if len(wrong) else None}")


# -- 6. rigid -> deforming -> rigid ------------------------------------------------------------
def test_rigid_deforming_rigid(backend, movers):
    """A rigid mover (sharing its geometry with a second instance) is deformed by set_vertices
    (re-tiled: stats()['retiled_meshes'] == 1 with instanced), moved and deformed again while
    deforming, then made rigid again by set_rigid (retiled_meshes == 0, an own prototype of the
    deformed vertices): exact after every update; the other instance keeps the original
    geometry. set_vertices with a wrong vertex count raises a ValueError naming 'vertices' and
    changes nothing."""
    scene = vlfgl.Scene()
    _static_part(scene)
    ico = tc.icosphere(subdivisions=2, radius=0.5)
    a = scene.add(ico, dynamic=True, pose=translate((1.0, 1.0, 0.5)), name="a")
    b = scene.add_instance(a, pose=translate((2.2, 1.0, 0.5)), name="b")
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(106)
    inst = movers == "instanced"

    def expect(retiled, prototypes, instances):
        st = field.stats()
        assert st["retiled_meshes"] == retiled, (st["retiled_meshes"], retiled)
        assert st["prototypes"] == prototypes, (st["prototypes"], prototypes)
        assert st["instances"] == instances, (st["instances"], instances)

    expect(0 if inst else 2, 1 if inst else 0, 2 if inst else 0)
    _check(field, scene, rng, "rigid", (a, b), must_hit=(a, b))
    v0 = np.asarray(ico.vertices, float)
    # a strong deformation: stretched along x, bulged along z with x, noise
    deformed = v0 * [1.8, 0.7, 1.0] + np.stack([np.zeros(len(v0)), np.zeros(len(v0)), 0.5 * v0[:, 0] ** 2], 1)
    deformed += rng.normal(0, 0.02, deformed.shape)
    scene.set_vertices(a, deformed)
    assert scene.mesh(a).deforming and not scene.mesh(b).deforming
    field.update()
    expect(1 if inst else 2, 1 if inst else 0, 1 if inst else 0)
    assert field.stats()["dynamic_triangles"] == (len(ico.faces) if inst else 2 * len(ico.faces))
    _check(field, scene, rng, "deforming", (a, b), must_hit=(a, b))
    # while deforming: a pose change and another deformation
    scene.set_pose(a, pose((0, 1, 0), 0.7, (1.2, 0.6, 0.8), scale=(1.0, -1.0, 1.3)))
    field.update()
    _check(field, scene, rng, "deforming, moved", (a, b), must_hit=(a, b))
    twisted = deformed.copy()
    ang = 1.5 * deformed[:, 2]
    twisted[:, 0] = np.cos(ang) * deformed[:, 0] - np.sin(ang) * deformed[:, 1]
    twisted[:, 1] = np.sin(ang) * deformed[:, 0] + np.cos(ang) * deformed[:, 1]
    scene.set_vertices(a, twisted)
    field.update()
    expect(1 if inst else 2, 1 if inst else 0, 1 if inst else 0)
    _check(field, scene, rng, "deformed again", (a, b), must_hit=(a, b))
    # a wrong vertex count is refused, naming the argument, and changes nothing
    with pytest.raises(ValueError, match="vertices"):
        scene.set_vertices(a, twisted[:-1])
    with pytest.raises(ValueError, match="vertices"):
        scene.set_vertices(b, np.concatenate([v0, v0[:3]]))
    assert not scene.mesh(b).deforming
    field.update()
    expect(1 if inst else 2, 1 if inst else 0, 1 if inst else 0)
    _check(field, scene, rng, "after refused set_vertices", (a, b), must_hit=(a, b))
    # rigid again: an instance of its (twisted) vertices, its own prototype
    scene.set_rigid(a)
    assert not scene.mesh(a).deforming
    field.update()
    expect(0 if inst else 2, 2 if inst else 0, 2 if inst else 0)
    _check(field, scene, rng, "rigid again", (a, b), must_hit=(a, b))
    for k in range(2):
        scene.set_pose(a, pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(0.5, 2.5, 3)))
        scene.set_pose(b, pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(0.5, 2.5, 3), scale=(1.4, 0.5, 1.0)))
        field.update()
        expect(0 if inst else 2, 2 if inst else 0, 2 if inst else 0)
        _check(field, scene, rng, f"rigid again, moved {k}", (a, b), must_hit=(a, b))


# -- 7. movers only; far local coordinates -------------------------------------------------------
def test_scene_of_instanced_movers_only(backend, movers):
    """No static mesh at all: a plane grid, an icosphere and two add_instance copies of it, as
    instances only, over four updates of rotations, non-uniform scales and mirrors: exact."""
    scene = vlfgl.Scene()
    g = scene.add(plane_grid(5, size=2.0), dynamic=True, name="grid")
    s = scene.add(tc.icosphere(subdivisions=2, radius=0.5), dynamic=True, name="ball")
    s2 = scene.add_instance(s, pose=translate((1.5, 0.0, 0.0)), name="ball2")
    s3 = scene.add_instance(s, pose=translate((0.0, 1.5, 0.5)), name="ball3")
    ids = (g, s, s2, s3)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    st = field.stats()
    assert st["static_triangles"] == 0
    if movers == "instanced":
        assert st["instances"] == 4 and st["prototypes"] == 2 and st["retiled_meshes"] == 0
    rng = np.random.default_rng(107)
    _check(field, scene, rng, "movers only, initial", ids, must_hit=ids)
    for k in range(4):
        for mid in ids:
            scene.set_pose(mid, pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(-2, 2, 3),
                                     scale=rng.uniform(0.3, 2.0, 3) * rng.choice([-1.0, 1.0], 3)))
        field.update()
        _check(field, scene, rng, f"movers only, step {k}", ids, must_hit=ids)


def test_instanced_mover_with_far_local_coordinates(backend, movers):
    """A mover whose local vertices sit near (1e4, 1e4, 1e4) (an icosphere and a plane grid),
    its pose translating (and rotating, scaling) them back next to the static scene, plus an
    instance of the same far geometry: exact over three updates (the bottom-level field is
    tiled far from its origin, in float32 on the GPU)."""
    scene = vlfgl.Scene()
    _static_part(scene)
    off = np.array([1e4, 1e4, 1e4])
    ico = tc.icosphere(subdivisions=2, radius=0.4)
    gv, gf = plane_grid(5, size=1.0)
    back = translate(-off)
    a = scene.add((ico.vertices + off, ico.faces), dynamic=True, pose=translate((1.0, 1.0, 0.5)) @ back, name="far ball")
    b = scene.add((gv + off, gf), dynamic=True, pose=translate((2.0, 0.5, 0.3)) @ back, name="far grid")
    c = scene.add_instance(a, pose=translate((2.5, 2.0, 0.5)) @ back, name="far ball 2")
    ids = (a, b, c)
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(108)
    _check(field, scene, rng, "far local, initial", ids, must_hit=ids)
    for k in range(3):
        for mid in ids:
            R = pose(rng.normal(size=3), rng.uniform(0, 6), rng.uniform(0.5, 2.5, 3), scale=rng.uniform(0.6, 1.8, 3))
            scene.set_pose(mid, R @ back)
        field.update()
        _check(field, scene, rng, f"far local, step {k}", ids, must_hit=ids)


# -- 8. refused input --------------------------------------------------------------------------
def test_singular_pose_is_refused_before_anything_changes(backend, movers):
    """An instanced mover given a pose of condition number 1e7 (scale (1, 1e-7, 1)) in the same
    update as a valid move of another mover: update() raises ValueError "mesh 3 ('thin') has a
    singular pose", field.generation is unchanged and the field answers for the old poses
    (the valid move is not applied either); a nearly singular but allowed pose (condition 1e5)
    is exact. With movers='retile' the same pose is accepted and exact. A deforming mover
    (re-tiled) may take the singular pose under both modes."""
    scene = vlfgl.Scene()
    _static_part(scene)
    ball = scene.add(tc.icosphere(subdivisions=2, radius=0.4), dynamic=True, pose=translate((1.0, 1.0, 0.5)),
                     name="ball")
    thin = scene.add(tc.box(extents=(0.8, 0.8, 0.8)), dynamic=True, pose=translate((2.0, 2.0, 0.5)), name="thin")
    assert thin == 3
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, movers=movers)
    rng = np.random.default_rng(109)
    before, o, d = _rays_for(scene, rng, 800, (ball, thin))
    assert_exact(field, before, o, d, label="before")
    singular = pose((1, 1, 0), 0.4, (2.0, 2.0, 0.5), scale=(1.0, 1e-7, 1.0))
    scene.set_pose(ball, translate((0.2, 2.5, 0.5)))
    scene.set_pose(thin, singular)
    g = field.generation
    if movers == "instanced":
        with pytest.raises(ValueError, match=r"mesh 3 \('thin'\) has a singular pose"):
            field.update()
        assert field.generation == g
        assert_exact(field, before, o, d, label="after the refused update: old poses")
        # nearly singular but allowed
        scene.set_pose(thin, pose((1, 1, 0), 0.4, (2.0, 2.0, 0.5), scale=(1.0, 1e-5, 1.0)))
        field.update()
        assert field.generation == g + 1
        _check(field, scene, rng, "condition 1e5", (ball, thin), n=800)
        # a deforming mesh is re-tiled: any pose, even singular, is accepted
        scene.set_vertices(thin, scene.mesh(thin).vertices * 1.1)
        scene.set_pose(thin, singular)
        field.update()
        assert field.generation == g + 2
        _check(field, scene, rng, "deforming with a singular pose", (ball, thin), n=800)
        # made rigid with that pose: refused again
        scene.set_rigid(thin)
        with pytest.raises(ValueError, match=r"mesh 3 \('thin'\) has a singular pose"):
            field.update()
        assert field.generation == g + 2
    else:
        field.update()
        assert field.generation == g + 1
        _check(field, scene, rng, "retile: singular pose accepted", (ball, thin), n=800)


def test_unknown_movers_mode_is_refused():
    """movers='nonsense' (and None, and 'Instanced') raise a ValueError naming 'movers'."""
    scene = vlfgl.Scene()
    scene.add(tc.icosphere(subdivisions=1), dynamic=True)
    for bad in ("nonsense", None, "Instanced", ""):
        with pytest.raises(ValueError, match="movers"):
            vlfgl.VisibilityField(scene, level=1, resolution=8, backend="cpu", movers=bad)


def _trace_spy(monkeypatch):
    """Each call of traversal.trace from the field, as whether it searched the static grid."""
    import vlfgl.field

    seen = []
    real = vlfgl.field.trace

    def spy(*args):
        seen.append(bool(args[13]))                   # (..., instances, with_static, out, n_threads)
        return real(*args)

    monkeypatch.setattr(vlfgl.field, "trace", spy)
    return seen


def test_batches_from_anywhere_trace_their_movers_apart(backend, monkeypatch):
    """A batch of rays that do not share an origin, in a scene of static triangles and instanced
    movers (fewer of theirs than static ones): the movers go first, by trace with the static
    grid left out, then the static triangles through their hierarchy (a field that keeps one)
    over windows cut at the mover hits; a field without the hierarchy, and a batch along one
    stored direction, walk as before. Exact either way, a static copy of a mover's triangles
    where the mover stands included (a tie in t, which the static triangle wins), closest hit
    and occlusion, windows ending short of and on the hits."""
    seen = _trace_spy(monkeypatch)
    scene, ids = _static_scene_with_three_movers()
    # a mover at the identity pose and a static twin of it: the same t to the bit (the ray
    # mapped into an identity frame is the ray), a tie the static triangle must win
    ball = tc.icosphere(subdivisions=2, radius=0.3)
    ids += (scene.add(ball, dynamic=True, pose=np.eye(4), name="e"),)
    twin = scene.add(ball, name="e's twin")
    scene.add(plane_grid(20, size=6.0), pose=translate((1.5, 1.5, -1.0)), name="more static triangles")
    rng = np.random.default_rng(131)
    for hierarchy in (True, False):
        seen.clear()
        field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend, hierarchy=hierarchy)
        snap, o, d = _rays_for(scene, rng, 1000, ids + (twin,), 300)
        assert_exact(field, snap, o, d, label=f"hierarchy={hierarchy}")
        t = field.cast_rays(o, d).t
        end = np.where(np.isfinite(t), t, 1.0)
        assert_exact(field, snap, o, d, t_max=np.where(rng.random(len(o)) < 0.5, end, 0.5 * end),
                     label=f"hierarchy={hierarchy}, windows")
        hit = field.cast_rays(o, d).mesh_id
        assert np.any(hit == twin) and np.any(np.isin(hit, ids[:3])), "the rays should meet the movers and the twin"
        assert (False in seen) == hierarchy and (True in seen) == (not hierarchy), seen
        # along one stored direction: the walk, movers and all
        seen.clear()
        v = field.directions.vectors[3]
        assert_exact(field, snap, o, np.tile(v, (len(o), 1)), label=f"hierarchy={hierarchy}, one stored direction")
        assert seen and all(seen), seen


def test_batches_walk_where_the_movers_outnumber_the_static_triangles(backend, monkeypatch):
    """More instanced triangles than static ones: a batch from anywhere walks movers and tiles
    together (the movers' own walk is most of its time, and runs faster in the walk's order),
    exact as ever."""
    seen = _trace_spy(monkeypatch)
    scene, ids = _static_scene_with_three_movers()
    field = vlfgl.VisibilityField(scene, level=LEVEL, resolution=RES, backend=backend)
    assert field.stats()["instances"] == 3
    _check(field, scene, np.random.default_rng(137), "movers outnumber the statics", ids, n=600, must_hit=ids)
    assert seen and all(seen), seen
