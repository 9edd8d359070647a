"""Scenes of the correctness suite: the shared real meshes, procedural meshes, adversarial
triangle sets, poses."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

import vlfgl


def scenes_dir() -> Path:
    env = os.environ.get("VLFGL_SCENES")
    if env:
        return Path(env)
    return repo_root().parent / "shared" / "scenes"


def shared_scene(name: str) -> Path:
    """The path of a file of the shared scenes folder, or pytest.skip with the reason."""
    import pytest

    path = scenes_dir() / name
    if not path.is_file():
        pytest.skip(f"{path} is absent (the shared test scenes are not checked out; set VLFGL_SCENES)")
    return path


def load_real_mesh(name: str):
    """A trimesh.Trimesh from the shared scenes folder, or pytest.skip with the reason."""
    import trimesh

    return trimesh.load(shared_scene(name), force="mesh")


def repo_root() -> Path:
    return Path(__file__).resolve().parents[2]      # tests/support/scenes.py


# -- geometry builders -----------------------------------------------------------------------------
def translate(offset):
    p = np.eye(4)
    p[:3, 3] = offset
    return p


def rotation(axis, angle):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    c, s = np.cos(angle), np.sin(angle)
    C = 1 - c
    R = np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                  [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                  [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])
    p = np.eye(4)
    p[:3, :3] = R
    return p


def pose(rot_axis=(0, 0, 1), angle=0.0, offset=(0, 0, 0), scale=1.0):
    p = rotation(rot_axis, angle)
    p[:3, :3] = p[:3, :3] @ (np.diag(np.broadcast_to(np.asarray(scale, float), 3)))
    p[:3, 3] = offset
    return p


def soup(n, seed, size=0.25, scale=1.0, offset=(0.0, 0.0, 0.0)):
    """(vertices, faces) of n random triangles in the unit cube (times scale, plus offset)."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.0, 1.0, (n, 1, 3))
    tris = centres + rng.normal(0.0, size, (n, 3, 3))
    v = tris.reshape(-1, 3) * scale + np.asarray(offset, float)
    f = np.arange(3 * n).reshape(-1, 3)
    return v, f


def tris_mesh(tris):
    tris = np.asarray(tris, float).reshape(-1, 3, 3)
    return tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3)


def needles_and_specks(seed, n_needles=40, n_specks=40, extent=1.0):
    """Needle triangles (long, hair-thin) and specks (far smaller than any tile), mixed."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_needles):
        a = rng.uniform(0, extent, 3)
        b = rng.uniform(0, extent, 3)
        w = rng.normal(0, 1, 3)
        w *= 10.0 ** rng.uniform(-9, -4) * extent / np.linalg.norm(w)
        out.append([a, b, a + w] if rng.random() < 0.5 else [a, b, 0.5 * (a + b) + w])
    for _ in range(n_specks):
        c = rng.uniform(0, extent, 3)
        out.append(c + rng.normal(0, 10.0 ** rng.uniform(-8, -4) * extent, (3, 3)))
    return tris_mesh(np.array(out))


def degenerate_triangles(seed, n=10):
    """Exactly zero-area triangles: collinear corners, two equal corners, all three equal.

    Coordinates are multiples of 1/64, so the collinear third corner a + 3/8 (b - a) is exact."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        a = rng.integers(0, 65, 3) / 64.0
        b = rng.integers(0, 65, 3) / 64.0
        kind = k % 3
        if kind == 0:
            out.append([a, b, a + 0.375 * (b - a)])     # collinear, exactly
        elif kind == 1:
            out.append([a, b, a])
        else:
            out.append([a, a, a])
    return np.array(out)


def plane_grid(k=8, size=1.0, z=0.0):
    """A flat k x k grid of 2 k^2 coplanar triangles in the plane z = z."""
    xs = np.linspace(0, size, k + 1)
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    v = np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], 1)
    idx = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f


def procedural_meshes():
    """The built-in trimesh.creation meshes, named."""
    import trimesh.creation as tc

    return {
        "icosphere": tc.icosphere(subdivisions=2),
        "box": tc.box(extents=(1.0, 2.0, 0.5)),
        "torus": tc.torus(major_radius=1.0, minor_radius=0.3, major_sections=24, minor_sections=12),
        "capsule": tc.capsule(height=1.0, radius=0.4, count=(12, 12)),
        "cylinder": tc.cylinder(radius=0.5, height=1.5, sections=24),
        "annulus": tc.annulus(r_min=0.3, r_max=0.8, height=0.4, sections=24),
    }


def room_scene(dynamic_objects=False):
    """A closed room (an inward-facing box, 10 x 6 x 8) with a few objects inside."""
    import trimesh.creation as tc

    scene = vlfgl.Scene()
    walls = tc.box(extents=(10.0, 6.0, 8.0))
    walls.invert()
    scene.add(walls, name="walls")
    scene.add(tc.icosphere(subdivisions=2, radius=1.0), pose=translate((-2.0, -1.5, 0.5)),
              dynamic=dynamic_objects, name="ball")
    scene.add(tc.box(extents=(1.5, 1.0, 2.0)), pose=pose((0, 1, 0), 0.6, (2.5, -2.0, -1.0)),
              dynamic=dynamic_objects, name="crate")
    scene.add(tc.capsule(height=1.5, radius=0.4, count=(10, 10)), pose=translate((0.5, 1.0, 2.0)),
              dynamic=dynamic_objects, name="pill")
    return scene


def scene_of(*meshes, dynamic=False):
    scene = vlfgl.Scene()
    for m in meshes:
        scene.add(m, dynamic=dynamic)
    return scene


def scaled_copy(mesh, scale=1.0, offset=0.0):
    """(vertices, faces) of a trimesh or (V, F) pair, scaled then offset."""
    if hasattr(mesh, "vertices"):
        v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    else:
        v, f = mesh
    return np.asarray(v, float) * scale + offset, np.asarray(f)


def voxel_surface(filled, cell=1.0, origin=(0.0, 0.0, 0.0)):
    """The closed surface of a boolean voxel array as a trimesh: a quad (two triangles, facing
    out) wherever a filled cell meets an empty one or the array's end, vertices shared."""
    import trimesh

    filled = np.asarray(filled, bool)
    quads = []
    for idx in np.argwhere(filled):
        for axis in range(3):
            for side in (0, 1):
                nb = idx.copy()
                nb[axis] += 1 if side else -1
                if 0 <= nb[axis] < filled.shape[axis] and filled[tuple(nb)]:
                    continue
                u, v = [a for a in range(3) if a != axis]
                corner = idx.astype(float)
                corner[axis] += side
                q = []
                for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    p = corner.copy()
                    p[u] += du
                    p[v] += dv
                    q.append(p)
                normal = np.zeros(3)
                normal[axis] = 1.0 if side else -1.0
                if np.dot(np.cross(q[1] - q[0], q[2] - q[0]), normal) < 0:
                    q = q[::-1]
                quads.append(q)
    quads = np.asarray(quads) * cell + np.asarray(origin, float)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return trimesh.Trimesh(vertices=tris.reshape(-1, 3), faces=np.arange(len(tris) * 3).reshape(-1, 3), process=True)


def seven_eighths_cube():
    """A 10-unit cube about the origin less its (+x, +y, +z) octant: trimesh's 7/8 cube test mesh
    rebuilt (its inner corner is the origin, its inner edges lie along the positive axes)."""
    filled = np.ones((2, 2, 2), bool)
    filled[1, 1, 1] = False
    return voxel_surface(filled, cell=5.0, origin=(-5.0, -5.0, -5.0))
