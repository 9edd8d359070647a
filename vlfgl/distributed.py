"""Ray batches and animations on Dask: a field saved once (persist.py), loaded once per worker.

``cast_rays`` and ``occluded`` take dask arrays of rays ((N, 3) origins and directions; numpy
arrays are wrapped) and answer with dask arrays, one task a chunk of rows: each worker process
loads the saved field at its first task and keeps it for the next ones (``worker_field``). Nothing
is computed until the caller computes the answers, on whatever scheduler it runs (a
``distributed`` cluster, or dask's local ones). ``render_animation`` renders the frames of an
animation on a cluster's workers, one task a frame, and writes them in order as MP4 or GIF.

``local_cluster`` starts a cluster of worker processes on this machine set up for vlfgl (see
WORKER_MALLOC: a cluster started otherwise wants the same worker environment). A task that fails
on a worker (the field file missing or refused there) raises on the client with
the worker's message, which names the path. A worker lost mid-run has its tasks run again
elsewhere by the scheduler; every task is a pure function of its rays and the saved field, so the
answers are the same.

Needs ``dask[distributed]`` (``pip install "vlfgl[dask]"``); this module imports it on use.
"""
from __future__ import annotations

import threading
import uuid
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .persist import HEADER

# per process: (resolved path, header's mtime, the scene's token, or None) -> HeldField
_FIELDS: dict = {}
_FIELDS_LOCK = threading.Lock()
# a worker keeps this many loaded fields (the oldest goes first)
FIELDS_KEPT = 4
# packed answer columns of cast_rays' tasks: t, mesh_id, prim_id, u, v, normal x, y, z
_PACKED = 8


class HeldField(NamedTuple):
    """A worker's loaded field, the lock of tasks that change it (poses, update(); queries alone
    need none) and its dynamic meshes' poses as loaded."""

    field: object
    lock: threading.Lock
    start_poses: dict


# The environment a worker process starts with (distributed's nanny sets it before it spawns
# the process, where glibc reads it). distributed sets MALLOC_TRIM_THRESHOLD_ low there, to give
# memory back; that also fixes glibc's mmap threshold at its 128 KiB floor, so that every
# temporary a frame's shading makes (megabytes each) is a fresh mapping whose pages fault in
# again at each use. Large temporaries come from the heap again with the mmap threshold raised
# and the trim threshold with it.
WORKER_MALLOC = {"MALLOC_MMAP_THRESHOLD_": str(32 << 20), "MALLOC_TRIM_THRESHOLD_": str(1 << 30)}


def local_cluster(workers: int, threads: int | None = None):
    """A distributed LocalCluster of ``workers`` processes on the loopback interface, one task
    at a time each, numba's ``threads`` each (default: the cores shared out), with WORKER_MALLOC
    in their environment; no dashboard."""
    import os

    import dask
    from distributed import LocalCluster

    workers = int(workers)
    if workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers}")
    threads = threads or max(1, (os.cpu_count() or 1) // workers)
    # glibc reads its thresholds when a process starts: the nanny's pre-spawn environment, which
    # it also writes into this process's os.environ (harmless here: this process has started).
    # numba's thread count goes in the worker's own environment (applied in the worker before
    # it imports numba): in this process's it would break numba, whose threads are running.
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.update(WORKER_MALLOC)
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address=None, env={"NUMBA_NUM_THREADS": str(int(threads))})


def worker_field(path, scene=None, token=None) -> HeldField:
    """The field saved at ``path``, loaded at the first call in this process and kept (a newer
    save at the same path is loaded anew). ``scene``: the Scene to load it with (None: the one
    saved with it); ``token``: a name of that scene's content (dask's tokenize), so that a later
    call with an equal scene finds the field it loaded (None: the scene object's identity)."""
    from .field import VisibilityField

    p = Path(path)
    try:
        stamp = (p / HEADER).stat().st_mtime_ns
    except OSError:
        stamp = None
    key = (str(p.resolve()), stamp, None if scene is None else (token or id(scene)))
    with _FIELDS_LOCK:
        held = _FIELDS.get(key)
        if held is None:
            try:
                field = VisibilityField.load(p, scene)
            except ValueError as e:
                raise ValueError(f"{e} (on {_where()})") from None
            start = {i: m.pose.copy() for i, m in enumerate(field.scene.meshes) if m.dynamic}
            held = _FIELDS[key] = HeldField(field, threading.Lock(), start)
            while len(_FIELDS) > FIELDS_KEPT:
                _FIELDS.pop(next(iter(_FIELDS))).field.close()
    return held


def _where() -> str:
    """This worker's address, for messages ("this process" outside a cluster)."""
    try:
        from distributed import get_worker

        return f"worker {get_worker().address}"
    except (ImportError, ValueError):
        return "this process"


def _rays(origins, directions, t_min, t_max):
    """Origins and directions as dask arrays of one chunking along the rows (columns in one
    chunk), the windows as scalars or dask arrays chunked alike."""
    import dask.array as da

    o = da.asarray(origins)
    d = da.asarray(directions)
    if o.ndim != 2 or o.shape[1] != 3:
        raise ValueError(f"origins: expected an (N, 3) array, got shape {o.shape}")
    if d.shape != o.shape:
        raise ValueError(f"directions: expected the origins' shape {o.shape}, got {d.shape}")
    o = o.rechunk({1: 3})
    d = d.rechunk(o.chunks)
    windows = []
    for name, w in (("t_min", t_min), ("t_max", t_max)):
        if np.ndim(w) == 0:
            windows.append(float(w))
            continue
        w = da.asarray(w)
        if w.shape != (o.shape[0],):
            raise ValueError(f"{name}: expected a scalar or one value a ray ({o.shape[0]},), got shape {w.shape}")
        windows.append(w.rechunk((o.chunks[0],)))
    return o, d, windows


def _block_args(o, d, windows):
    """blockwise's (array, index) arguments (the rays "ij", the windows that are arrays "i"),
    a flag a window saying whether it is an array, and the scalar ones (None for arrays)."""
    args = [o, "ij", d, "ij"]
    for w in windows:
        if not isinstance(w, float):
            args += [w, "i"]
    return args, [not isinstance(w, float) for w in windows], [w if isinstance(w, float) else None for w in windows]


def _unpack(blocks, is_array, windows):
    """(o, d, t_min, t_max) of a task's blocks: the window arrays (1D) where given."""
    o, d, *rest = blocks
    it = iter(rest)
    lo, hi = (next(it) if a else w for a, w in zip(is_array, windows))
    return o, d, lo, hi


def _cast_block(*blocks, path, is_array, windows):
    o, d, lo, hi = _unpack(blocks, is_array, windows)
    hits = worker_field(path).field.cast_rays(o, d, t_min=lo, t_max=hi)
    out = np.empty((len(o), _PACKED))
    out[:, 0] = hits.t
    out[:, 1] = hits.mesh_id
    out[:, 2] = hits.prim_id
    out[:, 3:5] = hits.uv
    out[:, 5:8] = hits.normal
    return out


def _occluded_block(*blocks, path, is_array, windows):
    o, d, lo, hi = _unpack(blocks, is_array, windows)
    return worker_field(path).field.occluded(o, d, t_min=lo, t_max=hi)


def _check_path(field_path) -> str:
    """The field's path, absolute (workers run in directories of their own), after checking
    here that a field is saved there (each worker checks it again: a worker without the file
    says so)."""
    from .persist import read_header

    read_header(field_path)
    return str(Path(field_path).resolve())


def cast_rays(field_path, origins, directions, *, t_min=0.0, t_max=np.inf) -> dict:
    """The nearest hit of every ray through the field saved at ``field_path``, as a dict of dask
    arrays: ``t`` (N,), ``mesh_id`` (N,), ``prim_id`` (N,), ``uv`` (N, 2), ``normal`` (N, 3)
    (VisibilityField.cast_rays' answers, bit for bit). ``origins``, ``directions``: dask (or
    numpy) arrays (N, 3); the tasks follow the origins' row chunks. ``t_min``, ``t_max``:
    scalars or (N,) arrays. Compute them together (``dask.compute(*hits.values())``) so that
    each chunk is traced once."""
    import dask.array as da

    path = _check_path(field_path)
    o, d, windows = _rays(origins, directions, t_min, t_max)
    args, is_array, scalars = _block_args(o, d, windows)
    packed = da.blockwise(_cast_block, "ij", *args, path=path, is_array=is_array, windows=scalars, dtype=np.float64,
                          adjust_chunks={"j": _PACKED}, concatenate=True, name=f"vlfgl-cast-rays-{uuid.uuid4().hex}")
    return {"t": packed[:, 0], "mesh_id": packed[:, 1].astype(np.int64), "prim_id": packed[:, 2].astype(np.int64),
            "uv": packed[:, 3:5], "normal": packed[:, 5:8]}


def occluded(field_path, origins, directions, *, t_min=0.0, t_max=np.inf):
    """Is anything hit in [t_min, t_max] along each ray, through the field saved at
    ``field_path``: a dask bool array (N,) (see cast_rays)."""
    import dask.array as da

    path = _check_path(field_path)
    o, d, windows = _rays(origins, directions, t_min, t_max)
    args, is_array, scalars = _block_args(o, d, windows)
    return da.blockwise(_occluded_block, "i", *args, path=path, is_array=is_array, windows=scalars, dtype=bool,
                        concatenate=True, name=f"vlfgl-occluded-{uuid.uuid4().hex}")


def _render_frame(path, scene, token, camera, poses, options):
    """One frame on a worker: the worker's field of ``scene`` posed as ``poses`` says (every
    dynamic mesh not named there at its pose in ``scene`` as given), updated and rendered."""
    from .rendering import render

    held = worker_field(path, scene, token)
    with held.lock:
        for i, pose in held.start_poses.items():
            held.field.scene.set_pose(i, poses.get(i, pose))
        held.field.update()
        return render(held.field, camera, **options).color


def render_animation(field_path, scene, camera, frames, out, *, client=None, fps: float = 24.0,
                     progress: bool = True, **render_options) -> Path:
    """Render an animation on a Dask cluster (render_frames) and write it to ``out`` (.mp4 or
    .gif) at ``fps``; returns ``out``."""
    from .video import write_gif, write_mp4

    out = Path(out)
    if out.suffix.lower() not in (".mp4", ".gif"):
        raise ValueError(f"out: expected a .mp4 or .gif path, got {out.name!r}")
    images = render_frames(field_path, scene, camera, frames, client=client, progress=progress, **render_options)
    (write_mp4 if out.suffix.lower() == ".mp4" else write_gif)(out, images, fps)
    return out


def render_frames(field_path, scene, camera, frames, *, client=None, progress: bool = True,
                  **render_options) -> list:
    """The frames of an animation rendered on a Dask cluster's workers, in order: a list of
    (H, W, 3) uint8 images.

    ``frames``: one dict a frame, {mesh id: 4x4 pose} of the dynamic meshes that move (the others
    stay at their poses in ``scene``); ``scene``: the Scene the field at ``field_path`` was saved
    for (with its materials), sent to each worker once; ``camera``, ``render_options``: as
    vlfgl.render takes them. One task a frame, each a pure function of its poses (a worker sets
    every dynamic mesh's pose before it renders), so that frames come back the same whichever
    worker renders them, in any order. ``client``: a distributed Client (None: the current one)."""
    from dask.base import tokenize
    from distributed import as_completed, get_client
    from tqdm.auto import tqdm

    frames = list(frames)
    if not frames:
        raise ValueError("frames: expected at least one frame")
    for k, poses in enumerate(frames):
        if not isinstance(poses, dict):
            raise ValueError(f"frames: frame {k} is not a dict of mesh id -> pose")
        for i in poses:
            if not 0 <= int(i) < len(scene) or not scene.mesh(i).dynamic:
                raise ValueError(f"frames: frame {k} poses mesh {i}, which is not a dynamic mesh of the scene")
    path = _check_path(field_path)
    client = client or get_client()
    # a key of its own (hash=False): the same scene scattered by an earlier call must not share
    # a key that call's release would drop under this one's tasks
    shared = client.scatter(scene, broadcast=True, hash=False)
    token = tokenize(scene)
    run = uuid.uuid4().hex
    futures = [client.submit(_render_frame, path, shared, token, camera, {int(i): np.asarray(p, np.float64)
                                                                  for i, p in poses.items()},
                             render_options, key=f"vlfgl-frame-{k}-{run}")
               for k, poses in enumerate(frames)]
    index = {f.key: k for k, f in enumerate(futures)}
    images = [None] * len(frames)
    with tqdm(total=len(frames), desc="frames", unit="frame", disable=not progress) as bar:
        for fut in as_completed(futures):
            images[index[fut.key]] = fut.result()
            bar.update(1)
    return images
