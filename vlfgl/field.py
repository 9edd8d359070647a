"""The visibility field: static tile lists (ordered) plus dynamic tile lists (stamped).

Data flow::

    Scene --static_triangles--> GridFrames.fit --tiler--> raw CSR --lists.order--> static lists
    Scene --dynamic_triangles-> GridFrames.fit --tiler--> raw CSR --stamp GV-----> dynamic lists
    rays --traversal.trace(static lists, dynamic lists)--> RayHits / occluded

The static part is built once. Every ``update()`` increments the generation GV and tiles the
dynamic meshes at their current poses into a grid fitted to where they are now (so a mover may
leave the static cuboid and stay exact); each tile it touches gets the stamp V = GV, and tiles
it misses keep an older stamp, so their stale entries are ignored without being visited.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from ._validate import RayBatch, as_int_in_range
from .directions import DirectionSet, nearest_many
from .frames import GridFrames, direction_bases
from .hits import RayHits
from .lists import TILE_START_MASK, order_static_lists
from .scene import Scene
from .tiling import BACKENDS
from .traversal import counting_order, gather_rays, hit_ids, incoherent, origin_cells, trace, world_box

log = logging.getLogger("vlfgl")

MAX_RESOLUTION = 4096
RAY_CHUNK = 1 << 20          # rays per traversal call: bounds the temporaries of huge batches
SORT_BLOCK = 1 << 16         # rays of an incoherent batch gathered and traced at a time
STAMP_LIMIT = 2 ** 31 - 1    # dynamic tile stamps are int32
MAX_TILES = 2 ** 31          # tile keys are 32-bit on the GPU
# resolution="auto" (see auto_resolution): n = 64 sqrt(T / 65536) for T static triangles, in [64, 128]
AUTO_BASE_RESOLUTION = 64
AUTO_BASE_TRIANGLES = 65536
AUTO_MAX_RESOLUTION = 128


class VisibilityField:
    """Exact ray queries against a Scene through per-direction tile lists."""

    def __init__(self, scene: Scene, level: int = 3, resolution: int | str = "auto", backend: str = "gl",
                 directions: DirectionSet | None = None, progress: bool | None = None, gl_options=None):
        if not isinstance(scene, Scene):
            raise ValueError(f"scene: expected a vlfgl.Scene, got {type(scene).__name__}")
        if backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
        self.scene = scene
        if isinstance(resolution, str):
            if resolution != "auto":
                raise ValueError(f"resolution: expected an integer in [1, {MAX_RESOLUTION}] or 'auto', "
                                 f"got {resolution!r}")
            resolution = scene_auto_resolution(scene)
        self.resolution = as_int_in_range("resolution", resolution, 1, MAX_RESOLUTION)
        if directions is None:
            directions = DirectionSet(level)
        elif not isinstance(directions, DirectionSet):
            raise ValueError(f"directions: expected a vlfgl.DirectionSet, got {type(directions).__name__}")
        self.directions = directions
        self.backend = backend
        self.progress = progress
        self._basis = direction_bases(directions.vectors)
        self._tiler = _make_tiler(backend, gl_options or {})
        self.generation = 0
        self._timing = {"build_seconds": 0.0, "update_seconds": 0.0, "static_tile_seconds": 0.0,
                        "dynamic_tile_seconds": 0.0}
        self._check_memory()
        self._build_static()
        # per-tile dynamic arrays, allocated when the scene first has a dynamic mesh
        self._dyn_stamps = np.zeros(0, np.int32)
        self._dyn_offsets = np.zeros(0, np.int64)
        self._dyn_counts = np.zeros(0, np.int32)
        self._dyn_ids = np.zeros(0, np.int32)
        self._refresh_dynamic()

    # -- building -----------------------------------------------------------------------------
    def _check_memory(self) -> None:
        """Refuse, before building, a field whose tile arrays alone would not fit."""
        L, n = len(self.directions), self.resolution
        tiles = L * n * n
        if tiles >= MAX_TILES:
            raise ValueError(f"resolution: {L} directions x {n}^2 tiles = {tiles} tiles exceeds the "
                             f"{MAX_TILES} a field can index; lower level or resolution")
        # static tile records (16 B: word and occupancy) plus, with dynamic meshes, 16 B a tile;
        # entries come on top
        has_dynamic = any(m.dynamic for m in self.scene.meshes)
        need = tiles * (16 + (16 if has_dynamic else 0))
        avail = _available_memory()
        if avail is not None and need > 0.8 * avail:
            raise MemoryError(f"a field of {L} directions at resolution {n} needs {need / 2**30:.1f} GiB "
                              f"for its tiles alone, more than the {avail / 2**30:.1f} GiB available; "
                              "lower level or resolution")

    def _build_static(self) -> None:
        t0 = time.perf_counter()
        scene = self.scene
        bounds = scene.bounds()
        self._centre = 0.5 * (bounds[0] + bounds[1])
        self._scale = float(np.linalg.norm(bounds[1] - bounds[0])) or 1.0
        tris, mesh_of, prim_of = scene.static_triangles()
        # stored in Morton order of their centroids, so that triangles near in space lie near in
        # memory (a tile's entries index them); hits map back to (mesh, face) through _s_mesh and
        # _s_prim. A/B on the 261k bunny, two threads, same answers: AO 1.05-1.06x, shadow
        # 1.01-1.04x, primary 1.0-1.04x against the order the meshes came in
        order = _morton_order(tris)
        tris, mesh_of, prim_of = tris[order], mesh_of[order], prim_of[order]
        self._s_tris, self._s_mesh, self._s_prim = tris, mesh_of, prim_of
        self._s_box = world_box(tris)
        frames = GridFrames.fit(self._basis, self._centre, tris.reshape(-1, 3), self.resolution, self._scale)
        t1 = time.perf_counter()
        # a progress bar for long builds (None: when there are millions of triangle-directions)
        progress = self.progress if self.progress is not None else len(tris) * len(self._basis) > 5e6
        # any order within a tile: order_static_lists sorts each tile by (near depth, id) itself
        offsets, ids = self._tiler.tile(tris, frames, what="static", progress=progress, ascending=False)
        t2 = time.perf_counter()
        self._s_tiles, self._s_ids, self._s_words = order_static_lists(tris, frames, offsets, ids)
        self._static_frames = frames
        self._static_version = scene.static_version
        self._timing["static_tile_seconds"] = t2 - t1
        self._timing["static_raw_entries"] = int(len(ids))
        self._timing["build_seconds"] = time.perf_counter() - t0

    def _refresh_dynamic(self) -> None:
        """Tile the dynamic meshes at their current poses and stamp the tiles with GV."""
        t0 = time.perf_counter()
        scene = self.scene
        tris, mesh_of, prim_of = scene.dynamic_triangles()
        self._d_tris = tris
        self._d_box = world_box(tris)
        # mesh id and face index of every triangle index the traversal reports (static first)
        self._tri_mesh = np.concatenate([self._s_mesh, mesh_of]).astype(np.int64)
        self._tri_prim = np.concatenate([self._s_prim, prim_of]).astype(np.int64)
        frames = GridFrames.fit(self._basis, self._centre, scene.dynamic_hull_points(),
                                dynamic_resolution(len(tris), self.resolution), self._scale, hull_points=True)
        self._dynamic_frames = frames
        self._dynamic_version = scene.dynamic_version
        if len(tris):
            if len(self._dyn_stamps) == 0 or self.generation >= STAMP_LIMIT:
                # first dynamic mesh, or the int32 stamps would wrap: start every tile stale.
                # Sized for the finest dynamic grid; a coarser one uses a prefix, and a tile
                # index reused across grid sizes only ever meets an older stamp.
                tiles = self._static_frames.n_tiles
                self._dyn_stamps = np.full(tiles, -1, np.int32)
                self._dyn_offsets = np.zeros(tiles, np.int64)
                self._dyn_counts = np.zeros(tiles, np.int32)
                self.generation %= STAMP_LIMIT
            t1 = time.perf_counter()
            # any order within a tile: the dynamic search is linear and breaks ties by index
            offsets, ids = self._tiler.tile_dynamic(scene, frames, tris, ascending=False)
            self._timing["dynamic_tile_seconds"] = time.perf_counter() - t1
            counts = np.diff(offsets)
            touched = np.flatnonzero(counts)
            # only the tiles this generation wrote are visited; the rest keep an old stamp V != GV
            self._dyn_stamps[touched] = self.generation
            self._dyn_offsets[touched] = offsets[touched]
            self._dyn_counts[touched] = counts[touched]
            self._dyn_ids = ids        # the previous generation's entries are reclaimed here
        else:
            self._dyn_ids = np.zeros(0, np.int32)
        self._timing["update_seconds"] = time.perf_counter() - t0

    def close(self) -> None:
        """Release the GL resources the field holds (the dynamic meshes' buffers)."""
        close = getattr(self._tiler, "close", None)
        if close is not None:
            close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def update(self) -> None:
        """Re-tile the dynamic meshes at their current poses; GV += 1. Static lists untouched
        (unless the static geometry itself changed since the build: then it is rebuilt)."""
        if self.scene.static_version != self._static_version:
            log.warning("vlfgl: static meshes changed since the field was built; rebuilding the static lists")
            self._build_static()
        self.generation += 1
        self._refresh_dynamic()

    # -- queries ------------------------------------------------------------------------------
    def _run(self, origins, directions, t_min, t_max, any_hit: bool):
        rays = RayBatch(origins, directions, t_min, t_max)
        n = rays.n
        # only the answers the query returns are allocated (the trace writes either the hit
        # arrays or the occlusion flags): fresh pages are dear here (44 MB of new arrays took
        # 5-72 ms to fault in), and the unused hit arrays of the bench's 617k AO rays are 35 MB
        out = _answers(0 if any_hit else n, n if any_hit else 0)
        ds = self.directions
        for a in range(0, n, RAY_CHUNK):
            b = min(n, a + RAY_CHUNK)
            o, d, lo, hi = rays.chunk(a, b)
            ray_dir = np.empty(b - a, np.int64)
            nearest_many(d, ds._grid, ds._cell_offsets, ds._cell_items, ds.vectors, ray_dir)
            if incoherent(ray_dir):
                self._trace_sorted(o, d, lo, hi, any_hit, ray_dir, out, a)
            else:
                self._trace(o, d, lo, hi, any_hit, ray_dir, _rows(out, a, b, any_hit))
        return out

    def _trace_sorted(self, o, d, lo, hi, any_hit, ray_dir, out, a):
        """Trace an incoherent chunk (rows a.. of ``out``) in direction and origin-cell order
        (see traversal.INCOHERENT_FRACTION), SORT_BLOCK rays at a time gathered into buffers
        reused block after block, the answers put back after each block. (Gathering a whole
        1M-ray chunk into fresh arrays took 86-130 ms here; 617k rays into warm ones, 9 ms.)"""
        m = len(ray_dir)
        sf = self._static_frames
        keys = np.empty(m, np.int64)
        n_keys = origin_cells(o, ray_dir, self._basis, self._centre, sf.origin, sf.inv_size,
                              self.resolution, keys)
        order = np.empty(m, np.int64)
        counting_order(keys, n_keys, order)
        size = min(SORT_BLOCK, m)
        bufs = (np.empty((size, 3)), np.empty((size, 3)), np.empty(size), np.empty(size), np.empty(size, np.int64))
        block_out = _answers(0 if any_hit else size, size if any_hit else 0)
        for s in range(0, m, SORT_BLOCK):
            idx = order[s:s + SORT_BLOCK]
            k = len(idx)
            view = [x[:k] for x in bufs]
            gather_rays(idx, o, d, lo, hi, ray_dir, *view)
            res = _rows(block_out, 0, k, any_hit)
            self._trace(*view[:4], any_hit, view[4], res)
            rows = idx + a
            if any_hit:
                out[4][rows] = res[4]
            else:
                for dst, src in zip(out[:4], res[:4]):
                    dst[rows] = src

    def _trace(self, o, d, lo, hi, any_hit, ray_dir, res):
        sf, df = self._static_frames, self._dynamic_frames
        trace(o, d, lo, hi, any_hit, ray_dir, self._basis, self._centre, self.resolution,
              self._s_box, sf.origin, sf.inv_size, sf.depth, self._s_tiles, self._s_ids, self._s_words,
              self._s_tris,
              self._d_box, df.n, df.origin, df.inv_size, df.depth, self._dyn_offsets, self._dyn_counts, self._dyn_ids,
              self._dyn_stamps, self.generation, self._d_tris, *res)

    def cast_rays(self, origins, directions, t_min=0.0, t_max=np.inf) -> RayHits:
        t, tri, uv, normal, _ = self._run(origins, directions, t_min, t_max, False)
        mesh_id = np.empty(len(t), np.int64)
        prim_id = np.empty(len(t), np.int64)
        hit_ids(tri, self._tri_mesh, self._tri_prim, mesh_id, prim_id)
        return RayHits(t=t, mesh_id=mesh_id, prim_id=prim_id,
                       uv=uv, normal=normal)

    def occluded(self, origins, directions, t_max=np.inf, t_min=0.0) -> np.ndarray:
        return self._run(origins, directions, t_min, t_max, True)[4]

    @property
    def _s_offsets(self) -> np.ndarray:
        """CSR offsets of the static lists (the start field of the packed tile words)."""
        return (self._s_tiles[:, 0] & TILE_START_MASK).astype(np.int64)

    # -- reporting ----------------------------------------------------------------------------
    def stats(self) -> dict:
        static_bytes = self._s_tiles.nbytes + self._s_ids.nbytes + self._s_words.nbytes
        dyn_bytes = (self._dyn_stamps.nbytes + self._dyn_offsets.nbytes + self._dyn_counts.nbytes
                     + self._dyn_ids.nbytes)
        tri_bytes = self._s_tris.nbytes + self._d_tris.nbytes
        L = len(self.directions)
        n_static = len(self._s_tris)
        static_entries = int(len(self._s_ids))
        out = {
            "backend": self.backend,
            "gl_renderer": self._tiler.renderer,
            "context": self._tiler.context_path,
            "directions": L,
            "level": self.directions.level,
            "resolution": self.resolution,
            "dynamic_resolution": self._dynamic_frames.n,
            "max_angle_deg": float(np.degrees(self.directions.max_angle)),
            "static_triangles": n_static,
            "dynamic_triangles": len(self._d_tris),
            "static_entries": static_entries,
            "dynamic_entries": int(len(self._dyn_ids)),
            "entries_per_triangle_direction": static_entries / max(1, n_static * L),
            "bytes_per_entry": 8,
            "bytes": int(static_bytes + dyn_bytes + tri_bytes),
            "generation": self.generation,
        }
        out.update(self._timing)
        st = self._timing["static_tile_seconds"]
        out["static_tiler_tri_dirs_per_second"] = (n_static * L / st) if st > 0 else None
        out.update(self._tiler.stats())
        return out


def _spread_bits(x: np.ndarray) -> np.ndarray:
    """The 10 low bits of x moved to every third bit (bit k -> bit 3k)."""
    x = x & np.uint64(0x3FF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x30000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x300F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x9249249)
    return x


def _morton_order(tris: np.ndarray) -> np.ndarray:
    """Permutation that sorts triangles by the 30-bit Morton code of their centroids (stable)."""
    if len(tris) < 2:
        return np.arange(len(tris))
    c = tris.mean(axis=1)
    lo, hi = c.min(axis=0), c.max(axis=0)
    with np.errstate(over="ignore", invalid="ignore"):     # coordinates near 1e308: any key will do
        q = np.nan_to_num(np.clip((c - lo) * (1023.0 / np.maximum(hi - lo, 1e-300)), 0, 1023)).astype(np.uint64)
    key = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) | (_spread_bits(q[:, 2]) << np.uint64(2))
    return np.argsort(key, kind="stable")


def _answers(n_hits: int, n_flags: int):
    """Output arrays of trace: hit t, triangle, uv, normal for n_hits rays; occlusion flags for
    n_flags rays."""
    return (np.empty(n_hits), np.empty(n_hits, np.int64), np.empty((n_hits, 2)), np.empty((n_hits, 3)),
            np.zeros(n_flags, np.bool_))


def _rows(answers, a: int, b: int, any_hit: bool):
    """Rows [a, b) of the answers a query fills (the other kind stays empty)."""
    t, tri, uv, normal, occ = answers
    return (t, tri, uv, normal, occ[a:b]) if any_hit else (t[a:b], tri[a:b], uv[a:b], normal[a:b], occ)


def scene_auto_resolution(scene: Scene) -> int:
    """auto_resolution of the scene's static triangle count (dynamic meshes have grids of their own)."""
    return auto_resolution(sum(len(m.faces) for m in scene.meshes if not m.dynamic))


def auto_resolution(n_static_triangles: int) -> int:
    """Tiles a side for ``resolution="auto"``: 64 up to ~80k static triangles, then growing as
    their square root (a tile's list grows as triangles / n^2, and its length is what a ray pays
    for), in steps of 16, up to 128.

    Measured here (one thread, bench rays): the 261k-triangle bunny traces shadow rays in 520,
    464, 430, 414, 405 ns at n = 64, 96, 128, 160, 192 and primary rays in 186, 172, 165, 166,
    165 ns, for 352, 418, 491 MiB at 64, 96, 128; the 23k-triangle room is fastest at 32 to 64
    and slower at 128 (bench curves), where its lists are short already."""
    n = AUTO_BASE_RESOLUTION * np.sqrt(max(n_static_triangles, 1) / AUTO_BASE_TRIANGLES)
    return int(min(AUTO_MAX_RESOLUTION, max(AUTO_BASE_RESOLUTION, 16 * round(n / 16))))


def dynamic_resolution(n_triangles: int, resolution: int) -> int:
    """Tiles a side of the dynamic grids: as fine as the static ones for many movers, coarser
    for few. The dynamic grid is fitted to the movers alone, so at full resolution a single
    small object would be cut into n x n tiles and each of its triangles listed in dozens of
    them; about sqrt(T) tiles a side keeps a triangle in a few tiles of each direction."""
    return int(min(resolution, max(4, np.ceil(np.sqrt(max(n_triangles, 1))))))


def _available_memory():
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _make_tiler(backend: str, gl_options: dict):
    if backend == "cpu":
        from .tiling.cpu import CpuTiler

        return CpuTiler()
    from .tiling.gl import GLTiler

    return GLTiler(**gl_options)
