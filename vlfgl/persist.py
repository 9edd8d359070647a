"""Saved fields: a field's static part written once, loaded by any number of processes.

Format (a directory; ``FORMAT_VERSION`` 1)::

    field.json       the header: format, version, the direction set (level, extra directions),
                     resolution (and the extra directions' own, their grids built on loading),
                     backend, movers mode, the static cuboid's centre and scale, a
                     SHA-256 of the scene's static triangles, and every array's dtype and shape
    <name>.npy       one array each (ARRAYS): the static lists (tile words, entry ids, entry
                     words), the static triangles as stored (with their mesh and face), their
                     box, the grids' frames, the direction vectors, and the scene's geometry

A field file is data, never code: the arrays load with ``allow_pickle=False``, and every dtype,
shape, offset and index is checked against the header, the scene and one another before use, so
that a crafted or truncated file is a ValueError that says what is wrong, never code run or a
read out of bounds. The static lists load memory-mapped copy-on-write (``mmap_mode="c"``): the
kernels see ordinary writable arrays (numba compiles a read-only array as a type of its own), and
processes that load one file share its pages in the page cache, which nothing ever writes.
Dynamic meshes' tile lists (movers' own fields, re-tiled meshes) are not saved: a loaded field
builds them from the scene, as a new field does. The scene's geometry is saved too (each distinct
geometry once, every mesh's pose and flags; no materials), so that a field loads without the
caller's scene (``load_scene``), as vlfgl.distributed's workers load it.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from .frames import MAX_RESOLUTION
from .lists import TILE_START_MASK

FORMAT = "vlfgl-field"
FORMAT_VERSION = 1
HEADER = "field.json"
# name -> (dtype, number of dimensions); shapes are checked against the header and one another
ARRAYS = {
    "tiles": ("uint64", 2), "ids": ("int32", 1), "words": ("uint32", 1),
    "tris": ("float64", 3), "mesh": ("int64", 1), "prim": ("int64", 1), "box": ("float64", 2),
    "frame_origin": ("float64", 2), "frame_inv_size": ("float64", 2), "frame_depth": ("float64", 2),
    "directions": ("float64", 2),
    # the scene's geometry (so that a field loads without one: vlfgl.distributed's workers):
    # each distinct geometry once, then every mesh's geometry, pose and flags
    "geometry_vertices": ("float64", 2), "geometry_faces": ("int64", 2),
    "geometry_vertex_starts": ("int64", 1), "geometry_face_starts": ("int64", 1),
    "mesh_geometry": ("int64", 1), "mesh_pose": ("float64", 3), "mesh_flags": ("int64", 1),
}
DYNAMIC, DEFORMING = 1, 2     # mesh_flags bits
# the large arrays, memory-mapped; the others are read whole
MAPPED = ("tiles", "ids", "words", "tris")


def static_hash(scene, static=None) -> str:
    """SHA-256 of the scene's static triangles (corners, mesh ids, face indices, in scene order);
    ``static``: scene.static_triangles() if the caller has it already."""
    tris, mesh_of, prim_of = static if static is not None else scene.static_triangles()
    h = hashlib.sha256()
    for a in (np.ascontiguousarray(tris, np.float64), np.ascontiguousarray(mesh_of, np.int64),
              np.ascontiguousarray(prim_of, np.int64)):
        h.update(np.asarray(a.shape, np.int64).tobytes())
        h.update(a.tobytes())
    return h.hexdigest()


def save(field, path) -> Path:
    """Write ``field``'s static part to the directory ``path`` (made if missing; a field saved
    there before is replaced). Returns the path."""
    from . import __version__

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"path: {path} exists and is not a directory")
    path.mkdir(parents=True, exist_ok=True)
    sf = field._static_frames
    # the static grid's tiles end with a row that holds only the end of its entries (in the
    # field, the extra directions' grids may follow it: their first tile's word is that row)
    tiles = np.array(field._s_tiles)
    tiles[-1] = [tiles[-1, 0] & TILE_START_MASK, 0]
    arrays = {"tiles": tiles, "ids": field._s_ids, "words": field._s_words, "tris": field._s_tris,
              "mesh": field._s_mesh, "prim": field._s_prim, "box": field._s_box, "frame_origin": sf.origin,
              "frame_inv_size": sf.inv_size, "frame_depth": sf.depth, "directions": field.directions.vectors}
    arrays.update(_scene_arrays(field.scene))
    header = {
        "format": FORMAT, "version": FORMAT_VERSION, "vlfgl": __version__,
        "level": int(field.directions.level), "extra": np.asarray(field.directions.extra, np.float64).tolist(),
        "resolution": int(field.resolution), "extra_resolution": int(field.extra_resolution),
        "backend": field.backend, "movers": field.movers,
        "centre": [float(x) for x in field._centre], "scale": float(field._scale),
        "static_sha256": static_hash(field.scene),
        "mesh_names": [m.name for m in field.scene.meshes],
        "arrays": {},
    }
    for name, arr in arrays.items():
        want = ARRAYS[name][0]
        a = np.ascontiguousarray(arr, dtype=want)
        np.save(path / f"{name}.npy", a, allow_pickle=False)
        header["arrays"][name] = {"dtype": want, "shape": list(a.shape)}
    # the header last: a directory whose header is missing holds no (complete) field
    (path / HEADER).write_text(json.dumps(header, indent=1))
    return path


def _scene_arrays(scene) -> dict:
    """The scene's meshes as ARRAYS' geometry_* and mesh_* arrays (geometries shared by
    several meshes, as add_instance shares them, stored once)."""
    index, geoms = {}, []
    mesh_geometry, poses, flags = [], [], []
    for m in scene.meshes:
        if m.geometry_key not in index:
            index[m.geometry_key] = len(geoms)
            geoms.append((m.vertices, m.faces))
        mesh_geometry.append(index[m.geometry_key])
        poses.append(m.pose)
        flags.append((DYNAMIC if m.dynamic else 0) | (DEFORMING if m.deforming else 0))
    v_starts = np.concatenate([[0], np.cumsum([len(v) for v, _ in geoms])]).astype(np.int64)
    f_starts = np.concatenate([[0], np.cumsum([len(f) for _, f in geoms])]).astype(np.int64)
    return {"geometry_vertices": np.concatenate([v for v, _ in geoms]) if geoms else np.zeros((0, 3)),
            "geometry_faces": np.concatenate([f for _, f in geoms]) if geoms else np.zeros((0, 3), np.int64),
            "geometry_vertex_starts": v_starts, "geometry_face_starts": f_starts,
            "mesh_geometry": np.asarray(mesh_geometry, np.int64),
            "mesh_pose": np.stack(poses) if poses else np.zeros((0, 4, 4)),
            "mesh_flags": np.asarray(flags, np.int64)}


def load_scene(path):
    """The Scene saved with the field at ``path`` (its meshes' geometry, poses and dynamic
    flags; no materials or textures), checked as the field's arrays are."""
    from .scene import Scene

    path = Path(path)
    header = read_header(path)
    a = {name: _array(path, header, name, mmap=False) for name in ARRAYS if name.startswith(("geometry_", "mesh_"))}
    names = header.get("mesh_names")
    M = len(a["mesh_geometry"])
    if not isinstance(names, list) or len(names) != M or not all(isinstance(x, str) for x in names):
        _fail(path, "mesh_names is not one name a mesh")
    vs, fs = a["geometry_vertex_starts"], a["geometry_face_starts"]
    G = len(vs) - 1
    if (G < 0 or len(fs) != G + 1 or vs[0] != 0 or fs[0] != 0 or vs[-1] != len(a["geometry_vertices"])
            or fs[-1] != len(a["geometry_faces"]) or np.any(np.diff(vs) < 0) or np.any(np.diff(fs) < 0)):
        _fail(path, "the geometries' offsets do not run from 0 to their sizes in order")
    if a["geometry_vertices"].shape[1:] != (3,) or a["geometry_faces"].shape[1:] != (3,):
        _fail(path, "the geometries are not (V, 3) vertices and (F, 3) faces")
    if a["mesh_pose"].shape != (M, 4, 4) or len(a["mesh_flags"]) != M:
        _fail(path, "the meshes' poses and flags do not match their number")
    if M and (a["mesh_geometry"].min() < 0 or a["mesh_geometry"].max() >= G):
        _fail(path, "a mesh names a geometry out of range")
    if np.any((a["mesh_flags"] & ~(DYNAMIC | DEFORMING)) != 0):
        _fail(path, "a mesh's flags are not flags")
    scene = Scene()
    first = {}
    try:
        for m in range(M):
            g = int(a["mesh_geometry"][m])
            dynamic = bool(a["mesh_flags"][m] & DYNAMIC)
            if g in first:
                k = scene.add_instance(first[g], pose=a["mesh_pose"][m], name=names[m], dynamic=dynamic)
            else:
                v = a["geometry_vertices"][vs[g]:vs[g + 1]]
                f = a["geometry_faces"][fs[g]:fs[g + 1]]
                k = first[g] = scene.add((v, f), dynamic=dynamic, pose=a["mesh_pose"][m], name=names[m])
            scene.mesh(k).deforming = bool(a["mesh_flags"][m] & DEFORMING) and dynamic
    except ValueError as e:          # a face out of range, a pose that is not one
        _fail(path, f"its scene does not build ({e})")
    return scene


def _fail(path, what: str):
    raise ValueError(f"path: {path} is not a usable vlfgl field: {what}")


def read_header(path) -> dict:
    """The header of the field saved at ``path``, checked for format and version."""
    path = Path(path)
    try:
        header = json.loads((path / HEADER).read_text())
    except FileNotFoundError:
        _fail(path, f"no {HEADER} (not a saved field, or its save did not finish)")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        _fail(path, f"{HEADER} does not read as JSON ({e})")
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        _fail(path, f"{HEADER} is not a {FORMAT} header")
    version = header.get("version")
    if not isinstance(version, int) or version < 1:
        _fail(path, f"format version {version!r} is not a version")
    if version > FORMAT_VERSION:
        _fail(path, f"format version {version} is newer than this vlfgl reads ({FORMAT_VERSION}); "
                    "upgrade vlfgl or save the field again")
    for key, kind in (("level", int), ("resolution", int), ("backend", str), ("movers", str), ("scale", float),
                      ("static_sha256", str), ("arrays", dict), ("extra", list), ("centre", list)):
        value = header.get(key)
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or isinstance(value, bool):
            _fail(path, f"header field {key!r} is missing or not a {kind.__name__}")
        header[key] = value
    # (the extra directions' own grids are built on loading, as fine as when saved; a file
    # from before they existed has none)
    extra_resolution = header.get("extra_resolution", header["resolution"])
    if (not isinstance(extra_resolution, int) or isinstance(extra_resolution, bool)
            or not 1 <= extra_resolution <= MAX_RESOLUTION):
        _fail(path, f"header field 'extra_resolution' is not a resolution ({extra_resolution!r})")
    header["extra_resolution"] = extra_resolution
    return header


def _array(path, header, name, mmap: bool) -> np.ndarray:
    dtype, ndim = ARRAYS[name]
    spec = header["arrays"].get(name)
    if not isinstance(spec, dict) or spec.get("dtype") != dtype or not isinstance(spec.get("shape"), list):
        _fail(path, f"the header does not describe array {name!r} as {dtype}")
    try:
        arr = np.load(path / f"{name}.npy", allow_pickle=False,
                      mmap_mode="c" if mmap and name in MAPPED else None)
    except FileNotFoundError:
        _fail(path, f"{name}.npy is missing")
    except (OSError, ValueError, EOFError) as e:        # truncated, not an .npy, an object array
        _fail(path, f"{name}.npy does not load ({e})")
    if arr.dtype != np.dtype(dtype) or arr.ndim != ndim or list(arr.shape) != spec["shape"]:
        _fail(path, f"{name}.npy holds {arr.dtype} {arr.shape}, the header says {dtype} {tuple(spec['shape'])}")
    if not arr.flags.c_contiguous:
        arr = np.ascontiguousarray(arr)
    return arr


def load_static(path, scene, mmap: bool = True) -> tuple[dict, dict]:
    """(header, arrays) of the field saved at ``path``, every array checked against the header,
    ``scene`` and the others (see the module's docstring). The direction set is the caller's to
    rebuild from the header and compare with ``arrays["directions"]``."""
    path = Path(path)
    header = read_header(path)
    static = scene.static_triangles()
    s_tris, s_mesh = static[0], static[1]
    if static_hash(scene, static) != header["static_sha256"]:
        _fail(path, "its static triangles differ from the scene's (it was saved for another scene, or the "
                    "scene's static meshes changed since)")
    a = {name: _array(path, header, name, mmap) for name in ARRAYS if not name.startswith(("geometry_", "mesh_"))}
    n, L = header["resolution"], len(a["directions"])
    if not 1 <= n <= MAX_RESOLUTION:
        _fail(path, f"resolution {n} out of range")
    if a["directions"].shape[1] != 3 or not np.all(np.isfinite(a["directions"])):
        _fail(path, "the direction vectors are not (L, 3) finite numbers")
    for name in ("frame_origin", "frame_inv_size", "frame_depth"):
        if a[name].shape != (L, 2) or not np.all(np.isfinite(a[name])):
            _fail(path, f"{name} is not ({L}, 2) finite numbers")
    if not np.all(a["frame_inv_size"] > 0):
        _fail(path, "a tile size is not positive")
    if len(header["centre"]) != 3 or not all(isinstance(c, (int, float)) for c in header["centre"]):
        _fail(path, "the centre is not three numbers")
    tris, mesh, prim = a["tris"], a["mesh"], a["prim"]
    T, E = len(tris), len(a["ids"])
    if tris.shape[1:] != (3, 3) or len(mesh) != T or len(prim) != T or a["box"].shape != (2, 3):
        _fail(path, "the triangles, their mesh and face ids and their box do not match in size")
    # the stored triangles are the scene's static ones, each once, in some order
    if T != len(s_tris):
        _fail(path, f"{T} static triangles, the scene has {len(s_tris)}")
    if T:
        n_meshes = len(scene.meshes)
        if mesh.min() < 0 or mesh.max() >= n_meshes:
            _fail(path, "a triangle names a mesh the scene does not have")
        # scene order: static meshes in id order, each mesh's faces in order
        first = np.full(n_meshes, -1, np.int64)
        faces = np.zeros(n_meshes, np.int64)
        ids, starts = np.unique(s_mesh, return_index=True)
        first[ids] = starts
        faces[ids] = np.bincount(s_mesh, minlength=n_meshes)[ids]
        if np.any(first[mesh] < 0) or np.any(prim < 0) or np.any(prim >= faces[mesh]):
            _fail(path, "a triangle names a face the scene's static meshes do not have")
        row = first[mesh] + prim
        if len(np.unique(row)) != T or not np.array_equal(s_tris[row], tris):
            _fail(path, "the stored triangles are not the scene's static triangles")
    tiles = a["tiles"]
    if tiles.shape != (L * n * n + 1, 2):
        _fail(path, f"tiles is {tiles.shape}, expected ({L * n * n + 1}, 2) for {L} directions at resolution {n}")
    starts = (tiles[:, 0] & np.uint64(TILE_START_MASK)).astype(np.int64)
    if starts[0] != 0 or starts[-1] != E or np.any(np.diff(starts) < 0):
        _fail(path, "the tile offsets do not run from 0 to the entry count in order")
    if len(a["words"]) != E:
        _fail(path, "entry ids and entry words differ in number")
    if E and (a["ids"].min() < 0 or a["ids"].max() >= T):
        _fail(path, "an entry names a triangle out of range")
    return header, a
