"""The built-in demo scene (after the seed paper's Figure 1), made procedurally: no files needed.

A closed room (checkered floor, coloured walls, ceiling) with static objects (boxes, an
icosphere, a cylinder, a mirror panel on the back wall) and a dynamic part (three spheres on
orbits and a spinning, bobbing torus).  ``room_scene`` builds a bigger room of about 20k
triangles for benchmarks.  Units are metres, +Y is up; colours are linear RGB (vlfgl.materials).
"""
from __future__ import annotations

import math

import numpy as np
import trimesh

from .camera import Camera
from .lights import AmbientLight, PointLight
from .materials import set_material
from .scene import Scene

ROOM_MIN = np.array([-5.0, 0.0, -4.0])
ROOM_MAX = np.array([5.0, 4.0, 4.0])
WALL = 0.2   # wall thickness (walls are closed boxes outside the room's interior)


def _rgb8(rgb):
    return (np.clip(np.asarray(rgb, float), 0, 1) * 255 + 0.5).astype(np.uint8)


def _colored(mesh: trimesh.Trimesh, rgb) -> trimesh.Trimesh:
    """Give a mesh one colour as vertex colours (pyrender can then shade it smoothly too)."""
    c = np.append(_rgb8(rgb), 255)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=np.tile(c, (len(mesh.vertices), 1)))
    return mesh


def _pose(translation=(0, 0, 0), yaw_deg=0.0, axis=(0, 1, 0)):
    pose = trimesh.transformations.rotation_matrix(math.radians(yaw_deg), axis)
    pose[:3, 3] = translation
    return pose


def checker_floor(lo, hi, tiles=(10, 8), colors=((0.62, 0.6, 0.55), (0.25, 0.24, 0.22))):
    """A flat grid at y = lo[1] over [lo, hi] in x and z, two triangles per tile, face colours
    alternating in a checkerboard (its normals face +Y)."""
    nx, nz = tiles
    xs = np.linspace(lo[0], hi[0], nx + 1)
    zs = np.linspace(lo[2], hi[2], nz + 1)
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    verts = np.stack([X.ravel(), np.full(X.size, lo[1]), Z.ravel()], axis=1)
    idx = np.arange(X.size).reshape(nx + 1, nz + 1)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, d, c], 1), np.stack([a, c, b], 1)])
    ii, kk = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
    parity = ((ii + kk) % 2).ravel()
    fc = np.array([np.append(_rgb8(colors[p]), 255) for p in parity])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=np.concatenate([fc, fc]))
    return mesh


def _room(scene: Scene, lo=ROOM_MIN, hi=ROOM_MAX, tiles=(10, 8)):
    """Floor, ceiling and four walls: closed, seen from inside.  The floor is a grid (not a box)
    so that no second surface lies in its plane: coplanar faces would tie for every ray."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    size = hi - lo
    mid = (lo + hi) / 2
    ids = {"floor": scene.add(checker_floor(lo, hi, tiles), name="floor")}
    t = WALL
    walls = {
        "ceiling": ((size[0] + 2 * t, t, size[2] + 2 * t), (mid[0], hi[1] + t / 2, mid[2]), (0.85, 0.85, 0.85)),
        "wall_left": ((t, size[1], size[2]), (lo[0] - t / 2, mid[1], mid[2]), (0.63, 0.12, 0.1)),
        "wall_right": ((t, size[1], size[2]), (hi[0] + t / 2, mid[1], mid[2]), (0.12, 0.45, 0.15)),
        "wall_back": ((size[0] + 2 * t, size[1], t), (mid[0], mid[1], lo[2] - t / 2), (0.75, 0.73, 0.68)),
        "wall_front": ((size[0] + 2 * t, size[1], t), (mid[0], mid[1], hi[2] + t / 2), (0.45, 0.55, 0.7)),
    }
    for name, (ext, pos, rgb) in walls.items():
        ids[name] = scene.add(_colored(trimesh.creation.box(ext), rgb), pose=_pose(pos), name=name)
    return ids


def demo_scene(detail: int = 1):
    """(scene, dynamic_ids, animate): the demo room; ``animate(scene, frame, n_frames)`` poses the
    dynamic meshes for that frame of a loop (call ``field.update()`` after it).

    detail: tessellation (1 = a few thousand triangles; each step about quadruples the curved
    objects' triangles).
    """
    if isinstance(detail, bool) or not isinstance(detail, (int, np.integer)) or not 0 <= detail <= 4:
        raise ValueError(f"detail: expected an integer in [0, 4], got {detail!r}")
    d = int(detail)
    sections = 16 * 2 ** d
    scene = Scene()
    _room(scene)
    scene.add(_colored(trimesh.creation.box((1.1, 1.1, 1.1)), (0.8, 0.35, 0.08)),
              pose=_pose((-2.6, 0.55, -1.6), 25), name="box")
    scene.add(_colored(trimesh.creation.box((0.8, 2.2, 0.8)), (0.7, 0.7, 0.72)),
              pose=_pose((3.0, 1.1, -2.3), -18), name="pillar")
    scene.add(_colored(trimesh.creation.icosphere(subdivisions=1 + d, radius=0.75), (0.1, 0.2, 0.75)),
              pose=_pose((1.2, 0.75, -1.9)), name="sphere")
    scene.add(_colored(trimesh.creation.cylinder(radius=0.4, height=1.3, sections=sections), (0.85, 0.7, 0.15)),
              pose=_pose((-1.4, 0.65, 0.6), 90, axis=(1, 0, 0)), name="cylinder")
    # The mirror: a thin panel just in front of the back wall, nearly white, mostly reflective.
    mirror = scene.add(_colored(trimesh.creation.box((4.2, 2.3, 0.04)), (0.9, 0.9, 0.9)),
                       pose=_pose((-0.4, 1.75, ROOM_MIN[2] + 0.03)), name="mirror")
    set_material(scene, mirror, reflectivity=0.85, specular=0.6, shininess=300.0)

    dyn = []
    orbit_colors = [(0.8, 0.1, 0.5), (0.1, 0.65, 0.7), (0.45, 0.75, 0.1)]
    for i, rgb in enumerate(orbit_colors):
        dyn.append(scene.add(_colored(trimesh.creation.icosphere(subdivisions=1 + d, radius=0.32), rgb),
                             dynamic=True, name=f"orbiter{i}"))
    dyn.append(scene.add(_colored(trimesh.creation.torus(0.55, 0.17, major_sections=24 * 2 ** d,
                                                         minor_sections=8 * 2 ** d), (0.9, 0.6, 0.2)),
                         dynamic=True, name="torus"))

    def animate(scene: Scene, frame, n_frames) -> None:
        if not n_frames > 0:
            raise ValueError(f"n_frames: expected a positive number, got {n_frames!r}")
        phase = 2.0 * math.pi * (float(frame) % n_frames) / n_frames
        centre = np.array([0.0, 0.0, -0.6])
        for i, mid in enumerate(dyn[:3]):
            a = phase + 2.0 * math.pi * i / 3.0
            r = 2.1
            pos = centre + [r * math.cos(a), 0.9 + 0.35 * i + 0.25 * math.sin(2 * a), r * math.sin(a)]
            scene.set_pose(mid, _pose(pos))
        spin = trimesh.transformations.rotation_matrix(phase, (0, 1, 0)) @ \
            trimesh.transformations.rotation_matrix(math.radians(60), (1, 0, 0)) @ \
            trimesh.transformations.rotation_matrix(2 * phase, (0, 0, 1))
        spin[:3, 3] = (0.2, 2.5 + 0.2 * math.sin(phase), -1.2)
        scene.set_pose(dyn[3], spin)

    animate(scene, 0, 1)
    return scene, dyn, animate


def demo_lights() -> list:
    """A ceiling point light (irradiance about 3 on the floor below it) and a little ambient."""
    pos = np.array([0.5, ROOM_MAX[1] - 0.3, 1.0])
    return [PointLight(pos, color=(1.0, 0.96, 0.9), intensity=3.0 * pos[1] ** 2),
            AmbientLight(intensity=0.1)]


def demo_camera(width: int = 320, height: int = 240, yfov: float = math.radians(60.0)) -> Camera:
    """The demo's view: from near the front wall, looking at the mirror and the objects."""
    return Camera.look_at((0.4, 2.0, 3.7), (-0.1, 1.15, -1.6), (0, 1, 0), yfov, width, height, znear=0.05)


def _tube(curve: np.ndarray, radius: float, sides: int) -> trimesh.Trimesh:
    """A closed tube around a closed polyline (parallel-transported frames; watertight)."""
    n = len(curve)
    tangent = np.roll(curve, -1, axis=0) - np.roll(curve, 1, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0]) if abs(tangent[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    normal = np.empty_like(curve)
    nrm = np.cross(tangent[0], ref)
    for i in range(n):
        nrm = nrm - tangent[i] * np.dot(nrm, tangent[i])
        nrm /= np.linalg.norm(nrm)
        normal[i] = nrm
    binormal = np.cross(tangent, normal)
    a = 2 * math.pi * np.arange(sides) / sides
    verts = (curve[:, None, :] + radius * (np.cos(a)[None, :, None] * normal[:, None, :]
                                           + np.sin(a)[None, :, None] * binormal[:, None, :]))
    idx = np.arange(n * sides).reshape(n, sides)
    i0, i1 = idx, np.roll(idx, -1, axis=0)
    j0, j1 = i0, np.roll(i0, -1, axis=1)
    k1 = np.roll(i1, -1, axis=1)
    faces = np.concatenate([np.stack([j0.ravel(), i1.ravel(), k1.ravel()], 1),
                            np.stack([j0.ravel(), k1.ravel(), j1.ravel()], 1)])
    return trimesh.Trimesh(verts.reshape(-1, 3), faces, process=False)


def torus_knot(p=2, q=3, radius=1.0, tube=0.15, segments=256, sides=16) -> trimesh.Trimesh:
    t = np.linspace(0, 2 * math.pi, segments, endpoint=False)
    r = radius * (0.6 + 0.3 * np.cos(q * t))
    curve = np.stack([r * np.cos(p * t), 0.3 * radius * np.sin(q * t), r * np.sin(p * t)], axis=1)
    return _tube(curve, tube, sides)


def room_scene(triangles: int = 20000, dynamic: bool = True):
    """(scene, dynamic_ids, animate): a benchmark room of about ``triangles`` triangles (walls,
    subdivided floor, icospheres, a torus knot, a torus, boxes; the two orbiting spheres are
    dynamic unless ``dynamic=False``)."""
    if isinstance(triangles, bool) or not isinstance(triangles, (int, np.integer)) or not 2000 <= triangles <= 5_000_000:
        raise ValueError(f"triangles: expected an integer in [2000, 5000000], got {triangles!r}")
    scale = triangles / 20000.0
    scene = Scene()
    tiles = max(4, int(round(20 * math.sqrt(scale))))
    _room(scene, tiles=(tiles, int(tiles * 0.8)))
    used = sum(len(m.faces) for m in scene.meshes)
    budget = max(triangles - used, 1000)
    # Shares of the remaining budget: knot 30%, torus 20%, two static spheres 30%, orbiters 20%.
    knot_seg = max(32, int(math.sqrt(0.30 * budget / 2 * 16)))
    knot_sides = max(6, int(0.30 * budget / 2 / knot_seg))
    scene.add(_colored(torus_knot(2, 3, 1.0, 0.18, knot_seg, knot_sides), (0.75, 0.3, 0.1)),
              pose=_pose((-1.8, 1.3, -1.5)), name="knot")
    tor_major = max(16, int(math.sqrt(0.20 * budget / 2 * 2)))
    tor_minor = max(8, int(0.20 * budget / 2 / tor_major))
    scene.add(_colored(trimesh.creation.torus(0.7, 0.22, major_sections=tor_major, minor_sections=tor_minor),
                       (0.85, 0.75, 0.2)), pose=_pose((2.2, 0.22, 0.4), 0), name="torus")

    def sphere(tris):
        sub = max(1, min(7, int(round(math.log(max(tris, 80) / 20.0, 4)))))
        return trimesh.creation.icosphere(subdivisions=sub, radius=1.0)

    s1 = sphere(0.15 * budget)
    scene.add(_colored(s1.copy().apply_scale(0.8), (0.15, 0.3, 0.8)), pose=_pose((1.5, 0.8, -2.2)), name="sphere_a")
    scene.add(_colored(s1.copy().apply_scale(0.5), (0.8, 0.8, 0.8)), pose=_pose((-3.2, 0.5, 1.2)), name="sphere_b")
    scene.add(_colored(trimesh.creation.box((1.0, 1.4, 1.0)), (0.6, 0.6, 0.62)), pose=_pose((3.3, 0.7, -2.6), 30), name="box")
    s2 = sphere(0.10 * budget)
    dyn = [scene.add(_colored(s2.copy().apply_scale(0.4), c), dynamic=dynamic, name=f"orbiter{i}")
           for i, c in enumerate([(0.8, 0.1, 0.5), (0.1, 0.7, 0.6)])]

    def animate(scene: Scene, frame, n_frames) -> None:
        if not n_frames > 0:
            raise ValueError(f"n_frames: expected a positive number, got {n_frames!r}")
        phase = 2.0 * math.pi * (float(frame) % n_frames) / n_frames
        for i, mid in enumerate(dyn):
            a = phase + math.pi * i
            scene.set_pose(mid, _pose((2.0 * math.cos(a), 1.5 + 0.5 * i, -0.5 + 2.0 * math.sin(a))))

    animate(scene, 0, 1)
    return scene, dyn, animate
