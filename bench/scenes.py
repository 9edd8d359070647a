"""Benchmark scenes: a closed room, the bunny (plain and subdivided), a mix of the shared models.

Every builder returns a :class:`BenchScene`: the ``vlfgl.Scene``, the world-space triangles the
peers get (one ``(vertices, faces)`` pair per mesh, at the current poses), a pinhole camera of its
own (this module does not depend on vlfgl's renderer), a point light and the scene size (the
diagonal of its bounds). The shared meshes come from ``$VLFGL_SCENES``, or else ``../shared/scenes``
next to the checkout.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

import vlfgl

# -- where the shared meshes live -------------------------------------------------------------------


def scenes_dir() -> Path:
    cands = [os.environ.get("VLFGL_SCENES"), Path(__file__).resolve().parents[2] / "shared" / "scenes"]
    for c in cands:
        if c and Path(c).is_dir() and (Path(c) / "bunny.ply").is_file():
            return Path(c).resolve()
    raise FileNotFoundError("shared scenes not found: set VLFGL_SCENES to the folder holding bunny.ply")


@lru_cache(maxsize=None)
def _load(name: str) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.load(scenes_dir() / name, force="mesh", process=False)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def load_mesh(name: str) -> trimesh.Trimesh:
    v, f = _load(name)
    return trimesh.Trimesh(v.copy(), f.copy(), process=False)


# -- camera -----------------------------------------------------------------------------------------


@dataclass
class Pinhole:
    """A pinhole camera: eye, target, up, vertical field of view (degrees), image size.

    ``rays()`` gives one ray per pixel, row-major from the top-left pixel, through pixel centres,
    unit directions; the camera looks down its -Z axis with +Y up (pyrender's convention).
    """

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    yfov_deg: float = 60.0
    width: int = 640
    height: int = 480

    def resized(self, width: int, height: int) -> "Pinhole":
        return Pinhole(self.eye, self.target, self.up, self.yfov_deg, width, height)

    def pose(self) -> np.ndarray:
        eye = np.asarray(self.eye, float)
        fwd = np.asarray(self.target, float) - eye
        fwd /= np.linalg.norm(fwd)
        right = np.cross(fwd, np.asarray(self.up, float))
        right /= np.linalg.norm(right)
        up = np.cross(right, fwd)
        pose = np.eye(4)
        pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, up, -fwd, eye
        return pose

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        w, h = int(self.width), int(self.height)
        tan_y = np.tan(np.radians(self.yfov_deg) / 2)
        tan_x = tan_y * w / h
        xs = ((np.arange(w) + 0.5) / w * 2 - 1) * tan_x
        ys = (1 - (np.arange(h) + 0.5) / h * 2) * tan_y
        X, Y = np.meshgrid(xs, ys)
        cam = np.stack([X.ravel(), Y.ravel(), -np.ones(w * h)], 1)
        pose = self.pose()
        d = cam @ pose[:3, :3].T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(pose[:3, 3], d.shape).copy()
        return o, d


# -- scene record -----------------------------------------------------------------------------------


@dataclass
class BenchScene:
    name: str
    scene: vlfgl.Scene
    camera: Pinhole
    light: np.ndarray
    dynamic_ids: list = field(default_factory=list)

    @property
    def triangles(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """World (vertices, faces) of every mesh at its current pose: what the peers get."""
        return world_meshes(self.scene)

    @property
    def n_triangles(self) -> int:
        return sum(len(m.faces) for m in self.scene.meshes)

    @property
    def size(self) -> float:
        b = self.scene.bounds()
        return float(np.linalg.norm(b[1] - b[0]))

    def __iter__(self):                 # scene, triangles, camera = bench.scenes.room()
        return iter((self.scene, self.triangles, self.camera))


def world_meshes(scene: vlfgl.Scene) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for m in scene.meshes:
        v = m.vertices @ m.pose[:3, :3].T + m.pose[:3, 3]
        out.append((v, m.faces))
    return out


def merged(meshes) -> tuple[np.ndarray, np.ndarray]:
    """One (vertices, faces) from a list of them (face order kept: mesh by mesh)."""
    vs, fs, base = [], [], 0
    for v, f in meshes:
        vs.append(np.asarray(v, np.float64))
        fs.append(np.asarray(f, np.int64) + base)
        base += len(v)
    if not vs:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    return np.concatenate(vs), np.concatenate(fs)


# -- geometry helpers -------------------------------------------------------------------------------


def _rot_x(deg: float) -> np.ndarray:
    a = np.radians(deg)
    r = np.eye(4)
    r[1, 1], r[1, 2], r[2, 1], r[2, 2] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
    return r


def _rot_y(deg: float) -> np.ndarray:
    a = np.radians(deg)
    r = np.eye(4)
    r[0, 0], r[0, 2], r[2, 0], r[2, 2] = np.cos(a), np.sin(a), -np.sin(a), np.cos(a)
    return r


def place_on_floor(vertices: np.ndarray, height: float | None, at_xz, yaw_deg: float = 0.0,
                   pre=None, floor_y: float = 0.0, extent: float | None = None) -> np.ndarray:
    """4x4 pose that (optionally pre-rotates), scales to ``height`` tall (y) -- or, with
    ``extent``, to that largest side --, centres in x/z at ``at_xz`` and sets the lowest point on
    the floor."""
    pre = np.eye(4) if pre is None else pre
    v = vertices @ pre[:3, :3].T
    lo, hi = v.min(0), v.max(0)
    s = extent / (hi - lo).max() if extent is not None else height / (hi[1] - lo[1])
    centre = 0.5 * (lo + hi)
    T = np.eye(4)
    T[:3, :3] *= s
    T[:3, 3] = -s * np.array([centre[0], lo[1], centre[2]])
    place = np.eye(4)
    place[:3, 3] = [at_xz[0], floor_y, at_xz[1]]
    return place @ _rot_y(yaw_deg) @ T @ pre


def grid_plane(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit square [0,1]^2 in the xy plane (normal +z), nx x ny quads, 2 triangles each."""
    xs, ys = np.linspace(0, 1, nx + 1), np.linspace(0, 1, ny + 1)
    X, Y = np.meshgrid(xs, ys)
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    idx = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v, f


def box_inward(lo, hi, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The six faces of the box [lo, hi], each k x k quads, triangles facing inwards."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    pv, pf = grid_plane(k, k)
    meshes = []
    # (axis u, axis v, fixed axis, fixed at lo?) with u x v pointing into the box
    for fixed in range(3):
        u, w = [a for a in range(3) if a != fixed]
        for at_lo in (True, False):
            v = np.zeros((len(pv), 3))
            v[:, u] = lo[u] + pv[:, 0] * (hi[u] - lo[u])
            v[:, w] = lo[w] + pv[:, 1] * (hi[w] - lo[w])
            v[:, fixed] = lo[fixed] if at_lo else hi[fixed]
            n = np.cross(np.eye(3)[u], np.eye(3)[w])
            inward = np.eye(3)[fixed] * (1 if at_lo else -1)
            f = pf if np.dot(n, inward) > 0 else pf[:, ::-1]
            meshes.append((v, f))
    return merged(meshes)


def subdivided(vertices, faces, times: int) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.Trimesh(vertices, faces, process=False)
    for _ in range(times):
        m = m.subdivide()
    return np.asarray(m.vertices), np.asarray(m.faces)


def icosphere(subdivisions: int = 3, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices), np.asarray(m.faces)


def translation(x, y, z) -> np.ndarray:
    p = np.eye(4)
    p[:3, 3] = [x, y, z]
    return p


# -- the scenes -------------------------------------------------------------------------------------

ROOM_LO = np.array([-3.0, 0.0, -3.0])
ROOM_HI = np.array([3.0, 3.0, 3.0])


def room(wall_k: int = 17, bunny_subdivisions: int = 0, detail: int = 0,
         dynamic_sphere: bool = True, width: int = 640, height: int = 480) -> BenchScene:
    """A closed 6 x 3 x 6 room (inward walls, floor, ceiling, each wall_k x wall_k quads) holding
    the bunny, the teapot, suzanne and an icosphere (radius 0.45, 1,280 triangles, dynamic when
    ``dynamic_sphere``). ~23k triangles as built by default. ``bunny_subdivisions`` and ``detail``
    (subdivisions of teapot and suzanne) make larger static scenes: (1, 2) ~100k, (2, 0) ~267k."""
    s = vlfgl.Scene()
    wv, wf = box_inward(ROOM_LO, ROOM_HI, wall_k)
    s.add((wv, wf), name="walls")
    bv, bf = subdivided(*_load("bunny.ply"), bunny_subdivisions)
    s.add((bv, bf), pose=place_on_floor(bv, 1.4, (-1.4, -1.3), yaw_deg=25), name="bunny")
    tv, tf = subdivided(*_load("teapot.stl"), detail)
    s.add((tv, tf), pose=place_on_floor(tv, 0.8, (1.3, -1.0), yaw_deg=-30, pre=_rot_x(-90)), name="teapot")
    sv, sf = subdivided(*_load("suzanne.ply"), detail)
    s.add((sv, sf), pose=place_on_floor(sv, 1.0, (0.3, -2.2), yaw_deg=-10), name="suzanne")
    iv, if_ = icosphere(3, radius=0.45)
    sphere_id = s.add((iv, if_), dynamic=dynamic_sphere, pose=translation(-0.1, 0.45, -0.2),
                      name="sphere")
    cam = Pinhole(eye=np.array([0.4, 1.7, 2.8]), target=np.array([-0.3, 0.6, -1.6]),
                  yfov_deg=60.0, width=width, height=height)
    name = "room" if (bunny_subdivisions, detail) == (0, 0) else f"room_b{bunny_subdivisions}_d{detail}"
    return BenchScene(name, s, cam, light=np.array([0.8, 2.8, 0.6]),
                      dynamic_ids=[sphere_id] if dynamic_sphere else [])


def bunny(width: int = 640, height: int = 480, subdivisions: int = 0) -> BenchScene:
    """The 16k Stanford bunny alone, seen from outside (front-left, slightly above)."""
    s = vlfgl.Scene()
    v, f = subdivided(*_load("bunny.ply"), subdivisions)
    s.add((v, f), name="bunny")
    lo, hi = v.min(0), v.max(0)
    c = 0.5 * (lo + hi)
    h = float(hi[1] - lo[1])
    cam = Pinhole(eye=c + np.array([-0.5, 0.35, 1.9]) * h, target=c, yfov_deg=40.0,
                  width=width, height=height)
    name = "bunny" if subdivisions == 0 else ("bunny261k" if subdivisions == 2 else f"bunny_sub{subdivisions}")
    return BenchScene(name, s, cam, light=c + np.array([1.0, 2.5, 2.0]) * h)


def bunny_subdivided(times: int = 2, width: int = 640, height: int = 480) -> BenchScene:
    """The bunny subdivided ``times`` times (trimesh ``subdivide()``; 2 -> ~261k), same view."""
    return bunny(width, height, subdivisions=times)


MIX_MODELS = [  # (file, pre-rotation to y-up)
    ("bunny.ply", None), ("suzanne.ply", None), ("teapot.stl", _rot_x(-90)),
    ("fandisk.obj", None), ("featuretype.STL", _rot_x(-90)), ("chair_model.obj", None),
    ("quadknot.obj", None), ("Duck.glb", None), ("CesiumMilkTruck.glb", None),
    ("fuze.obj", _rot_x(-90)), ("wood.obj", _rot_x(-90)),
]


def mix(width: int = 640, height: int = 480, subdivisions: int = 0) -> BenchScene:
    """Every shared model (sizes normalised to ~1) on a 4 x 3 grid over a ground plane, seen
    from above and in front; ``subdivisions``: each model's triangles split in four that many
    times (1: ~200k triangles)."""
    s = vlfgl.Scene()
    gv, gf = grid_plane(8, 8)
    gv = gv[:, [0, 2, 1]] * np.array([7.0, 1.0, 5.5]) + np.array([-3.5, 0.0, -2.75])
    s.add((gv, gf[:, ::-1]), name="ground")          # normal +y
    for k, (fname, pre) in enumerate(MIX_MODELS):
        try:
            v, f = subdivided(*_load(fname), subdivisions)
        except Exception:                               # a model that does not load is left out
            continue
        r, c = divmod(k, 4)
        pose = place_on_floor(v, None, (-2.4 + 1.6 * c, -1.6 + 1.6 * r), yaw_deg=20 * k, pre=pre,
                              extent=1.0)
        s.add((v, f), pose=pose, name=fname.split(".")[0])
    cam = Pinhole(eye=np.array([0.6, 3.2, 5.6]), target=np.array([0.0, 0.2, 0.0]), yfov_deg=50.0,
                  width=width, height=height)
    return BenchScene("mix" if subdivisions == 0 else f"mix_s{subdivisions}", s, cam, light=np.array([2.0, 6.0, 3.0]))


SCENES = {"room": room, "bunny": bunny, "bunny261k": bunny_subdivided, "mix": mix}
