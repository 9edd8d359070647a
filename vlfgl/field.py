"""The visibility field: static tile lists (ordered), movers as instances of their own
ordered fields, and re-tiled dynamic tile lists (stamped).

Data flow::

    Scene --static_triangles--> GridFrames.fit --tiler--> raw CSR --lists.order--> static lists
    rigid mover geometry -----> the same, in its own frame, once per geometry --> its own lists
    rigid movers' boxes, posed -> (at the first query that walks them) GridFrames.fit --tiler-->
                      raw CSR --stamp GV--> instance lists
    deforming meshes (and, with movers="retile", every mover), posed
                      --------> GridFrames.fit --tiler--> raw CSR --stamp GV--> dynamic lists
    rays --traversal.trace(static, movers' own, instance, dynamic lists)--> RayHits / occluded
    rays from one point --OriginMap(movers' boxes)--> traversal.trace_movers_from, then
                      traversal.trace(static, dynamic lists) with windows cut at the movers' hits
    static triangles --bvh.StaticBVH (at the first batch that takes it)--> the hierarchy, which
                      answers the static part of the batches not along one stored direction
                      (aligned.trace_aligned takes those), the movers traced apart first
                      (trace_movers_from, or traversal.trace with the static grid left out)

The static part is built once, and each distinct geometry that moves rigidly gets its own
ordered field once (shared by all its instances), stored after the static lists in the same
arrays. Every ``update()`` increments the generation GV; it places the movers' posed bounding
boxes (tiled, 12 triangles each, into the instance grid when a query first needs it), and tiles
the deforming meshes' triangles into the
dynamic grid, each fitted to where they are now (so a mover may leave the static cuboid and
stay exact); each tile written gets the stamp V = GV, and tiles not written keep an older
stamp, so their stale entries are ignored without being visited.
"""
from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import numba as nb
import numpy as np

from ._linalg import MAX_POSE_CONDITION, world_to_local
from ._validate import RayBatch, as_int_in_range, positional_window
from .directions import DirectionSet, check_extra, nearest_many
from .frames import MAX_RESOLUTION, GridFrames, direction_bases
from .hits import Intersections, RayHits
from .instances import InstanceGrid, Prototypes
from .lists import TILE_START_MASK, morton_order, order_static_lists, stamp_lists
from .mover_pencils import MoverPencils, PencilScratch
from .multi_hit import KEPT_HITS, trace_all
from .origin_map import OriginMap, shared_origin, static_near
from .pencil import Pencil
from .aligned import is_aligned, trace_aligned
from .bvh import StaticBVH, trace_bvh
from .ray_order import (MORTON_KEYS, count_scratch, counting_order, fill_shared, gather_rays, incoherent,
                        incoherent_sampled, key_cells, origin_cells, origin_morton_keys, origins_scattered,
                        scatter_answers, scattered)
from .scene import MOVERS, Scene
from .tiling import BACKENDS, make_tiler
from .traversal import (Answers, DynamicGrid, StaticGrid, StaticWalk, hit_ids, keep_mover_hits, trace,
                        trace_movers_from, window_ends, world_box)

log = logging.getLogger("vlfgl")

# contains_points' votes: fixed unit directions far from the axes and from one another (an
# odd number, so that the vote has no tie)
CONTAINS_DIRECTIONS = np.array([[0.4395064455, 0.617598629942, 0.652231566745],
                                [-0.7258771, 0.3141592, 0.6119210],
                                [0.2718281, -0.8281828, 0.4901639],
                                [-0.3819660, -0.4472136, -0.8090170],
                                [0.8660254, 0.1234567, -0.4841229]])
CONTAINS_DIRECTIONS /= np.linalg.norm(CONTAINS_DIRECTIONS, axis=1)[:, None]
# hits of one ray on one mesh closer than this times the scene's largest |coordinate| (along a
# unit direction) are one crossing of its surface: the faces around an edge or a vertex the ray
# passes through, whose t differ by rounding alone
COINCIDENT_REL = 2.0 ** -36
RAY_CHUNK = 1 << 20          # rays per traversal call: bounds the temporaries of huge batches
_NO_BOUND = np.zeros(0)      # trace_movers_from's `near` when the scene's grids get no bound
_NO_DIRECTIONS = np.zeros(0, np.int64)   # _trace_sorted's ray_dir for the hierarchy, which needs none
_NO_NAMES = (np.zeros(0, np.int64), np.zeros(0, np.int64))   # trace_aligned's names: hits as found
STATIC_NEAR_KEPT = 4         # points (a camera, its point lights) whose static bound a field keeps
# a chunk of rays from one point gets its movers from an origin map (origin_map.py) when it has
# at least this many rays: fewer walk the instance grid rather than pay for the map's cells
ORIGIN_MAP_MIN_RAYS = 4096
SORT_BLOCK = 1 << 16         # rays of an incoherent batch gathered and traced at a time
STAMP_LIMIT = 2 ** 31 - 1    # dynamic tile stamps are int32
MAX_TILES = 2 ** 31          # tile keys are 32-bit on the GPU
# resolution="auto" (see auto_resolution): n = 64 sqrt(T / 65536) for T static triangles, in [64, 128]
AUTO_BASE_RESOLUTION = 64
AUTO_BASE_TRIANGLES = 65536
AUTO_MAX_RESOLUTION = 128
# extra_resolution="auto": the extra directions' own grids are this many times finer than the
# static one, up to EXTRA_MAX_RESOLUTION tiles a side (one direction's grid holds each triangle
# in a few tiles, so a fine grid costs a few directions' memory; the rays along it, which stay
# in one tile, read fewer entries; bench/README.md has the curve and the sizes)
EXTRA_RESOLUTION_FACTOR = 4
EXTRA_MAX_RESOLUTION = 512


class VisibilityField:
    """Exact ray queries against a Scene through per-direction tile lists."""

    def __init__(self, scene: Scene, level: int = 3, resolution: int | str = "auto", backend: str = "gl",
                 directions: DirectionSet | None = None, progress: bool | None = None, gl_options=None,
                 movers: str = "instanced", extra_directions=None, extra_resolution: int | str = "auto",
                 hierarchy: bool = True, _saved=None):
        if not isinstance(scene, Scene):
            raise ValueError(f"scene: expected a vlfgl.Scene, got {type(scene).__name__}")
        if backend not in BACKENDS + ("auto",):
            raise ValueError(f"backend: expected one of {BACKENDS + ('auto',)}, got {backend!r}")
        if backend == "auto":
            backend = _auto_backend()
        if movers not in MOVERS:
            raise ValueError(f"movers: expected one of {MOVERS}, got {movers!r}")
        if not isinstance(hierarchy, (bool, np.bool_)):
            raise ValueError(f"hierarchy: expected True or False, got {hierarchy!r}")
        self.movers = movers
        # a scene of static triangles alone answers the rays not along a stored direction
        # through a hierarchy of boxes over them (bvh.py), made at the first such query
        self.hierarchy = bool(hierarchy)
        self.scene = scene
        if isinstance(resolution, str):
            if resolution != "auto":
                raise ValueError(f"resolution: expected an integer in [1, {MAX_RESOLUTION}] or 'auto', "
                                 f"got {resolution!r}")
            resolution = scene_auto_resolution(scene)
        self.resolution = as_int_in_range("resolution", resolution, 1, MAX_RESOLUTION)
        if isinstance(extra_resolution, str):
            if extra_resolution != "auto":
                raise ValueError(f"extra_resolution: expected an integer in [1, {MAX_RESOLUTION}] or 'auto', "
                                 f"got {extra_resolution!r}")
            extra_resolution = extra_auto_resolution(self.resolution)
        # an extra direction gets a grid of its own only when it is finer than the static one
        self.extra_resolution = max(self.resolution,
                                    as_int_in_range("extra_resolution", extra_resolution, 1, MAX_RESOLUTION))
        if directions is None:
            directions = DirectionSet(level, extra=check_extra(extra_directions, "extra_directions"))
        elif not isinstance(directions, DirectionSet):
            raise ValueError(f"directions: expected a vlfgl.DirectionSet, got {type(directions).__name__}")
        elif extra_directions is not None:
            raise ValueError("extra_directions: give them to the DirectionSet passed as directions "
                             "(DirectionSet(level, extra=...))")
        self.directions = directions
        self.backend = backend
        self.progress = progress
        self._basis = direction_bases(directions.vectors)
        # gl_options concern the GL tiler alone (a CPU field accepts and ignores them)
        self._tiler = make_tiler(backend, **(gl_options or {})) if backend == "gl" else make_tiler(backend)
        self.generation = 0
        self._timing = {"build_seconds": 0.0, "update_seconds": 0.0, "static_tile_seconds": 0.0,
                        "dynamic_tile_seconds": 0.0, "update_pose_seconds": 0.0,
                        "update_prototype_seconds": 0.0, "update_instance_place_seconds": 0.0,
                        "update_retile_seconds": 0.0, "origin_map_seconds": 0.0,
                        "static_near_seconds": 0.0, "pencils_seconds": 0.0, "bvh_seconds": 0.0,
                        "pencil_build_seconds": 0.0}
        self._origin_map = None     # (the movers' corners it was made for, OriginMap)
        self._mover_scratch = {}    # any_hit -> (answers, windows) of _trace_movers_from
        self._sort_scratch = {}     # _trace_sorted's buffers (_sort_buffers)
        self._bvh = None            # bvh.StaticBVH of the static triangles, made at its first batch (_static_bvh)
        self._aligned_left = np.zeros(0, np.bool_)     # the aligned path's flags (_trace)
        # held by every cast_rays / occluded: a query fills the scratch above and the caches
        # below (origin maps, their static bounds, the movers' pencils), and numba runs its
        # parallel kernels without the GIL, so queries from several threads take turns (each
        # already runs on every core)
        self._query_lock = threading.RLock()
        self._pencil_scratch = PencilScratch()
        self._kept_pencils = {}     # render's pencils: ("camera",), ("light", i) -> Pencil
        # (origin, resolution, static version) -> its static_near bound, None until its second use
        self._static_near = {}
        self._static_near_last = None   # the bound the last batch from one point used
        self._check_memory()
        self._prototypes = Prototypes(self._basis, self._tiler)
        self._instance_grid = InstanceGrid()
        if _saved is None:
            self._build_static()
        else:
            self._restore_static(*_saved)
        # per-tile dynamic arrays, allocated when the scene first has a dynamic mesh
        self._dyn_stamps = np.zeros(0, np.int32)
        self._dyn_offsets = np.zeros(0, np.int64)
        self._dyn_counts = np.zeros(0, np.int32)
        self._dyn_ids = np.zeros(0, np.int32)
        self._d_retiled_before = False
        self._refresh_dynamic()

    # -- building -----------------------------------------------------------------------------
    def _check_memory(self) -> None:
        """Refuse, before building, a field whose tile arrays alone would not fit."""
        L, n = len(self.directions), self.resolution
        tiles = L * n * n + self._fine_count() * self.extra_resolution ** 2
        if tiles >= MAX_TILES:
            raise ValueError(f"resolution: {L} directions x {n}^2 tiles (and the extra directions' own "
                             f"grids) = {tiles} tiles exceeds the {MAX_TILES} a field can index; lower level, "
                             "resolution or extra_resolution")
        # static tile records (16 B: word and occupancy) plus, with dynamic meshes, 16 B a tile
        # for each stamped grid (the re-tiled one, the instance one); entries come on top
        has_dynamic = any(m.dynamic for m in self.scene.meshes)
        need = tiles * (16 + (32 if has_dynamic else 0))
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
        # memory (a tile's entries index them, and a ray's tests then read nearby lines); hits
        # map back to (mesh, face) through _s_mesh and _s_prim
        order = morton_order(tris)
        tris, mesh_of, prim_of = tris[order], mesh_of[order], prim_of[order]
        self._s_tris, self._s_mesh, self._s_prim = tris, mesh_of, prim_of
        self._s_box = world_box(tris)
        self._bvh = None
        frames = GridFrames.fit(self._basis, self._centre, tris.reshape(-1, 3), self.resolution, self._scale)
        t1 = time.perf_counter()
        # a progress bar for long builds (None: when there are millions of triangle-directions)
        progress = self.progress if self.progress is not None else len(tris) * len(self._basis) > 5e6
        # any order within a tile: order_static_lists sorts each tile by (near depth, id) itself
        offsets, ids = self._tiler.tile(tris, frames, what="static", progress=progress, ascending=False)
        t2 = time.perf_counter()
        lists = order_static_lists(tris, frames, offsets, ids)
        self._static_frames = frames
        self._static_version = scene.static_version
        self._timing["static_tile_seconds"] = t2 - t1
        self._timing["static_raw_entries"] = int(len(ids))
        self._attach_static(*lists, progress)
        self._timing["build_seconds"] = time.perf_counter() - t0

    def _fine_count(self) -> int:
        """How many directions have a grid of their own (the extras, when finer)."""
        return len(self.directions.extra) if self.extra_resolution > self.resolution else 0

    def _attach_static(self, tiles, ids, words, progress=False) -> None:
        """The static lists (built or loaded) and the extra directions' own grids, built here
        from the static triangles with the field's tiler, into the store: the static field's
        tiles, then the fine grids' (ids index the same triangles). _s_tiles, _s_ids and
        _s_words stay the static field's alone (views of the store): multi-hit queries and
        saving read them as the static grid of L n^2 tiles."""
        n_tiles, n_entries = len(tiles), len(ids)
        sf = self._static_frames
        L = len(self.directions)
        # (the grid trace walks for each direction, origin_cells' keys over those grids): the
        # static grid alone, and with each extra direction's own grid in its place
        coarse = StaticWalk(sf.origin, sf.inv_size, sf.depth, np.full(L, self.resolution, np.int64),
                            np.zeros(L, np.int64))
        self._static_order = (coarse, key_cells(coarse.n, np.zeros(L, bool)))
        self._extra_order = self._static_order
        fine_ids = self.directions.extra_ids if self._fine_count() else np.zeros(0, np.int64)
        if len(fine_ids):
            t0 = time.perf_counter()
            tris = self._s_tris
            nf = self.extra_resolution
            frames = GridFrames.fit(np.ascontiguousarray(self._basis[fine_ids]), self._centre, tris.reshape(-1, 3),
                                    nf, self._scale)
            f_offsets, f_ids = self._tiler.tile(tris, frames, what="static", progress=progress, ascending=False)
            # the covers trimmed to the triangle's own sub-cells: these grids are few and small
            # beside the static one, and their rays (one direction, from anywhere) test fewer
            # triangles for it
            f_tiles, f_ids, f_words = order_static_lists(tris, frames, f_offsets, f_ids, trim_covers=True)
            if n_entries + len(f_ids) >= 2 ** 32:
                raise MemoryError(f"{n_entries + len(f_ids)} static entries exceed the 2^32 a field can index; "
                                  "lower level, resolution or extra_resolution")
            # the start field is the word's low 32 bits: adding the base carries into none
            tiles = np.concatenate([tiles[:-1], f_tiles + np.array([n_entries, 0], np.uint64)])
            ids = np.concatenate([ids, f_ids])
            words = np.concatenate([words, f_words])
            walk = StaticWalk(*(np.array(x) for x in coarse))
            walk.origin[fine_ids] = frames.origin
            walk.inv_size[fine_ids] = frames.inv_size
            walk.depth[fine_ids] = frames.depth
            walk.n[fine_ids] = nf
            # extra k's tiles begin at n_tiles - 1 + k nf^2 (the static grid's end row is the
            # first fine tile's word); the walk adds l nf^2 itself
            walk.tile_base[fine_ids] = n_tiles - 1 + (np.arange(len(fine_ids)) - fine_ids) * nf * nf
            fine = np.zeros(L, bool)
            fine[fine_ids] = True
            self._extra_order = (walk, key_cells(walk.n, fine))
            self._timing["extra_tile_seconds"] = time.perf_counter() - t0
        self._s_tiles = tiles[:n_tiles]
        self._n_static_entries = n_entries
        self._prototypes.attach_static(tiles, ids, words, self._s_tris, self._s_mesh, self._s_prim)
        self._take_static_views()

    def _take_static_views(self) -> None:
        """_s_ids, _s_words, _s_tris as the store holds them (views, not copies), the static
        field's entries alone."""
        ids, words, self._s_tris = self._prototypes.static_views
        self._s_ids, self._s_words = ids[:self._n_static_entries], words[:self._n_static_entries]

    def _restore_static(self, header: dict, arrays: dict) -> None:
        """The static part as persist.load_static read it (in place of _build_static)."""
        self._centre = np.asarray(header["centre"], np.float64)
        self._scale = float(header["scale"])
        self._s_tris, self._s_mesh, self._s_prim = arrays["tris"], arrays["mesh"], arrays["prim"]
        self._s_box = arrays["box"]
        self._static_frames = GridFrames(self._basis, self._centre, arrays["frame_origin"], arrays["frame_inv_size"],
                                         arrays["frame_depth"], self.resolution)
        self._static_version = self.scene.static_version
        self._timing["static_raw_entries"] = int(len(arrays["ids"]))
        self._attach_static(arrays["tiles"], arrays["ids"], arrays["words"])
        self._timing["build_seconds"] = 0.0

    def save(self, path) -> Path:
        """Write the field's static part to the directory ``path`` (docs/api.md, persist.py):
        VisibilityField.load(path, scene) gives it back, answering bit for bit as this one does."""
        from .persist import save

        return save(self, path)

    @classmethod
    def load(cls, path, scene: Scene | None = None, *, backend: str | None = None, mmap: bool = True,
             progress=None, gl_options=None, hierarchy: bool = True) -> "VisibilityField":
        """The field saved at ``path`` for ``scene`` (whose static triangles must be those it was
        saved with; None: the scene saved with it, geometry and poses without materials): the
        static lists read (memory-mapped with ``mmap``), the dynamic meshes built from the scene
        as a new field builds them (``backend``: the saved one unless given). A file that is not
        a field, was saved for other static triangles, is of a newer format, or is truncated or
        corrupt is a ValueError that says which."""
        from .persist import load_scene, load_static

        if scene is None:
            scene = load_scene(path)
        if not isinstance(scene, Scene):
            raise ValueError(f"scene: expected a vlfgl.Scene, got {type(scene).__name__}")
        t0 = time.perf_counter()
        header, arrays = load_static(path, scene, mmap=mmap)
        try:
            directions = DirectionSet(header["level"], extra=header["extra"] or None)
        except ValueError as e:
            raise ValueError(f"path: {path} is not a usable vlfgl field: its direction set does not build ({e})")
        if not np.array_equal(directions.vectors, arrays["directions"]):
            raise ValueError(f"path: {path} is not a usable vlfgl field: its directions are not the ones this "
                             "vlfgl makes for its level and extra directions")
        field = cls(scene, resolution=header["resolution"], backend=backend or header["backend"],
                    directions=directions, progress=progress, gl_options=gl_options, movers=header["movers"],
                    extra_resolution=header["extra_resolution"], hierarchy=hierarchy, _saved=(header, arrays))
        field._timing["load_seconds"] = time.perf_counter() - t0
        return field

    def _refresh_dynamic(self, instanced=None) -> None:
        """Place the movers at their current poses: rigid ones as instances (their posed boxes
        tiled into the instance grid), the others' triangles re-tiled into the dynamic grid;
        both grids' written tiles stamped with GV."""
        t0 = time.perf_counter()
        scene = self.scene
        meshes = scene.meshes
        instanced, poses = self._instanced_ids() if instanced is None else instanced
        held = set(instanced)
        retiled = [i for i, m in enumerate(meshes) if m.dynamic and len(m.faces) and i not in held]
        if self.generation >= STAMP_LIMIT:
            # the int32 stamps would wrap: start every tile of both grids stale
            self.generation %= STAMP_LIMIT
            self._dyn_stamps = np.zeros(0, np.int32)
            self._instance_grid.reset()
        t1 = time.perf_counter()
        # bottom level: a field of each geometry not seen before (built once, kept while used)
        proto_of = self._prototypes.ensure([meshes[i] for i in instanced])
        self._take_static_views()
        t2 = time.perf_counter()
        self._timing["update_pose_seconds"] = t1 - t0
        self._timing["update_prototype_seconds"] = t2 - t1
        self._retile(retiled)
        t3 = time.perf_counter()
        self._timing["update_retile_seconds"] = t3 - t2
        self._instance_grid.place(np.asarray(instanced, np.int64), poses, proto_of, self._prototypes,
                                  self._basis, self._centre, self._scale, self.resolution, self._tiler,
                                  self.generation, self._static_frames.n_tiles)
        self._timing["update_instance_place_seconds"] = time.perf_counter() - t3
        self._dynamic_version = scene.dynamic_version
        self._timing["update_seconds"] = time.perf_counter() - t0

    def _instanced_ids(self):
        """(mesh ids, poses) of the movers held as instances; a singular pose is refused."""
        meshes = self.scene.meshes
        ids = [i for i, m in enumerate(meshes) if m.rigid_mover] if self.movers == "instanced" else []
        poses = np.stack([meshes[i].pose for i in ids]) if ids else np.zeros((0, 4, 4))
        _check_instance_poses(meshes, ids, poses)
        return ids, poses

    def _retile(self, mesh_ids) -> None:
        """The seed's method: tile the meshes' posed triangles into the dynamic grid."""
        scene = self.scene
        tris, mesh_of, prim_of = scene.triangles_of(mesh_ids)
        self._d_tris = tris
        self._d_box = world_box(tris)
        self._d_mesh, self._d_prim = mesh_of, prim_of
        frames = GridFrames.fit(self._basis, self._centre, scene.dynamic_hull_points(mesh_ids),
                                dynamic_resolution(len(tris), self.resolution), self._scale, hull_points=True)
        self._dynamic_frames = frames
        self._timing["dynamic_tile_seconds"] = 0.0
        if len(tris):
            if len(self._dyn_stamps) == 0:
                # first retiled mesh, or the stamps were reset: start every tile stale. Sized
                # for the finest dynamic grid; a coarser one uses a prefix, and a tile index
                # reused across grid sizes only ever meets an older stamp.
                tiles = self._static_frames.n_tiles
                self._dyn_stamps = np.full(tiles, -1, np.int32)
                self._dyn_offsets = np.zeros(tiles, np.int64)
                self._dyn_counts = np.zeros(tiles, np.int32)
            t1 = time.perf_counter()
            # any order within a tile: the dynamic search is linear and breaks ties by index
            records = [(i, scene.mesh(i)) for i in mesh_ids]
            offsets, ids = self._tiler.tile_dynamic(records, frames, tris, ascending=False)
            self._timing["dynamic_tile_seconds"] = time.perf_counter() - t1
            stamp_lists(self._dyn_stamps, self._dyn_offsets, self._dyn_counts, offsets, self.generation)
            self._dyn_ids = ids        # the previous generation's entries are reclaimed here
        else:
            self._dyn_ids = np.zeros(0, np.int32)
            if self._d_retiled_before:
                self._tiler.release_dynamic()    # no mesh is re-tiled any more: their GL buffers go
        self._d_retiled_before = len(tris) > 0

    def close(self) -> None:
        """Release the GL resources the field holds (the dynamic meshes' buffers)."""
        self._tiler.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def update(self) -> None:
        """Place the dynamic meshes at their current poses (rigid movers: their boxes into the
        instance grid; deforming or re-tiled ones: their triangles); GV += 1. Static lists
        untouched (unless the static geometry itself changed since the build: then it is
        rebuilt). A new rigid geometry gets its own field here, once."""
        if self.scene.static_version != self._static_version:
            log.warning("vlfgl: static meshes changed since the field was built; rebuilding the static lists")
            self._build_static()
        instanced = self._instanced_ids()     # refuses a singular pose before anything changes
        self.generation += 1
        self._refresh_dynamic(instanced)

    # -- queries ------------------------------------------------------------------------------
    def _run(self, origins, directions, t_min, t_max, any_hit: bool, named: bool = False):
        """The answers of a query (as _answers holds them). named: the hits come named, each
        row's mesh in the instance column and its face in the triangle column (as _hits names
        them), by the kernels that can write the names as they answer; otherwise as the trace
        finds them (triangle and instance: what _hits takes)."""
        with self._query_lock:
            return self._run_locked(origins, directions, t_min, t_max, any_hit, named)

    def _run_locked(self, origins, directions, t_min, t_max, any_hit: bool, named: bool):
        rays = RayBatch(origins, directions, t_min, t_max)
        n = rays.n
        # only the answers the query returns are allocated (the trace writes either the hit
        # arrays or the occlusion flags): faulting in fresh pages costs a fair part of a query,
        # and an occlusion query would never read the hit arrays
        out = _answers(0 if any_hit else n, n if any_hit else 0)
        ds = self.directions
        for a in range(0, n, RAY_CHUNK):
            b = min(n, a + RAY_CHUNK)
            o, d, lo, hi, shared = rays.chunk_with_shared(a, b)
            omap = self._origin_map_for(o)
            movers = None
            if omap is not None:
                # rays from one point: their movers first, through the origin map, then the
                # scene's grids with each window cut at the ray's mover hit
                movers, hi = self._trace_movers_from(omap, d, lo, hi, any_hit)
                shared = (shared[0], shared[1], False)
            elif self._movers_apart(d, shared[0]):
                # any other batch that the static triangles' hierarchy would take in a scene of
                # them alone: the movers first, by the walk of the instance grid alone, then
                # the hierarchy with each window cut at the ray's mover hit
                movers, hi = self._trace_movers_alone(o, d, lo, hi, any_hit)
                shared = (shared[0], shared[1], False)
            with_movers = movers is None
            # the movers' answers join the chunk's after its trace, as found: then it is named
            # once they have
            name = named and not any_hit and with_movers
            if self._hierarchy_serves(d, shared[0], movers is not None):
                # through the static triangles' hierarchy, which needs no ray's stored direction:
                # in the Morton order of the origins when the rays hop between directions or
                # their origins jump about (AO, bounces, shadow rays from points everywhere),
                # in their own order otherwise (a camera's, shadow rays from an image's hits)
                if (not shared[0] and incoherent_sampled(d, ds.lookup)) or origins_scattered(o):
                    self._trace_sorted(o, d, lo, hi, any_hit, _NO_DIRECTIONS, out, a, with_movers, None, shared, name)
                else:
                    self._trace_hierarchy(o, d, lo, hi, any_hit, _rows(out, a, b, any_hit), name)
            else:
                ray_dir = np.empty(b - a, np.int64)
                if shared[0]:
                    # one direction: one look-up
                    nearest_many(d[:1], *ds.lookup, ray_dir[:1])
                    ray_dir[1:] = ray_dir[0]
                else:
                    nearest_many(d, *ds.lookup, ray_dir)
                # rays that change direction or jump between origin cells often (AO and bounce rays,
                # shadow rays from points scattered over the surfaces) read the lists of a new tile
                # nearly every ray, and are traced in key order; camera rays, and rays from the hits
                # of an image in its order (which step to neighbouring cells), keep their own
                # (the extra directions' own grids serve the rays of the latter, along one direction
                # from everywhere; in a batch of every direction, a ray along an extra direction is
                # a chance, and one leaning off it would cross more of the finer tiles; a coherent
                # batch reads each tile for several rays running, and coarser tiles keep more of them
                # in cache)
                if incoherent(ray_dir):
                    self._trace_sorted(o, d, lo, hi, any_hit, ray_dir, out, a, with_movers, self._static_order, shared,
                                       name)
                elif scattered(o, ray_dir, self._basis, self._centre, self._extra_order[0], self._extra_order[1][0]):
                    self._trace_sorted(o, d, lo, hi, any_hit, ray_dir, out, a, with_movers, self._extra_order, shared,
                                       name)
                else:
                    self._trace(o, d, lo, hi, any_hit, ray_dir, _rows(out, a, b, any_hit), with_movers,
                                self._static_order[0], shared[0], name)
            if movers is not None:
                rows = _rows(out, a, b, any_hit)
                if any_hit:
                    np.logical_or(rows[5], movers[5], out=rows[5])
                else:
                    keep_mover_hits(*movers[:5], *rows[:5])
                    if named:
                        self._name_hits(rows)
        return out

    def _trace_movers_from(self, omap, d, lo, hi, any_hit):
        """Answers (as _answers holds them) of the movers alone for rays d from omap's origin,
        and the ends of the windows the scene's grids are then searched over (-inf: nothing
        left to search), both _movers_scratch's (the same reason _run allocates only the
        answers a query returns)."""
        res, cut = self._movers_scratch(len(d), any_hit)
        trace_movers_from(omap.origin, d, lo, hi, any_hit, self._basis, self.directions.lookup, omap.cells,
                          self._static_near_for(omap), self._pencils_for(omap).arrays,
                          self._instance_grid.trace_arrays(self._prototypes, walk=False), self._static_grid(),
                          Answers(*res), cut, nb.get_num_threads())
        return res, cut

    def _movers_scratch(self, n: int, any_hit: bool):
        """(answers, windows' ends) for n rays, as the movers' first pass writes them: scratch
        kept on the field from call to call (fresh pages cost more to fault in than the pass)."""
        scratch = self._mover_scratch.get(any_hit)
        if scratch is None or len(scratch[1]) < n:
            scratch = (_answers(0 if any_hit else n, n if any_hit else 0), np.empty(n))
            self._mover_scratch[any_hit] = scratch
        return _rows(scratch[0], 0, n, any_hit), scratch[1][:n]

    def _movers_apart(self, d, same_d) -> bool:
        """Are a chunk's movers traced apart from its static triangles (_trace_movers_alone):
        movers held as instances alone (no re-tiled triangles: the walk's to search), no more
        of their triangles than static ones (beyond, the movers' own walk is most of a ray's
        time, and it runs faster in the walk's order: bench/README.md, "the scene table at
        `9a380cb`"), a field that keeps the static triangles' hierarchy, and rays that are not
        all along one stored direction (those walk, as they did before the aligned path had a
        field of static triangles alone to serve)?"""
        grid = self._instance_grid
        if not self.hierarchy or len(self._d_tris) or not len(grid.mesh):
            return False
        if int(self._prototypes.tri_count[grid.proto].sum()) > len(self._s_tris):
            return False
        return not self._along_one_stored(d, same_d)

    def _trace_movers_alone(self, o, d, lo, hi, any_hit):
        """As _trace_movers_from, for rays from anywhere: the movers' answers by traversal.trace
        with the static grid left out (the instance grid's walk and each mover's own field),
        and the ends of the windows the static triangles are then searched over (the ray's
        mover hit, -inf where a mover occludes it), both _movers_scratch's."""
        res, cut = self._movers_scratch(len(d), any_hit)
        # (no stored directions: trace looks up those of the rays that meet the movers' box)
        self._walk_rays(o, d, lo, hi, any_hit, _NO_DIRECTIONS, res, True, self._static_order[0], with_static=False)
        window_ends(any_hit, res[0], res[5], hi, cut)
        return res, cut

    def _pencils_for(self, omap):
        """The movers' pencils around omap's origin (mover_pencils.py), made at its first batch:
        kept with the map while the poses and the origin stay (the field holds one map, and so
        one set of pencils, at a time: they share one scratch)."""
        if omap.pencils is None:
            t0 = time.perf_counter()
            grid, protos = self._instance_grid, self._prototypes
            omap.pencils = MoverPencils(omap.origin, grid.inv, grid.proto, protos.box, protos.tri_start,
                                        protos.tri_count, protos.tris, self._pencil_scratch)
            self._timing["pencils_seconds"] = time.perf_counter() - t0
        return omap.pencils

    def _static_near_for(self, omap):
        """origin_map.static_near of the static triangles around omap's origin, built the second
        time rays leave that point (a camera that stays for a frame more; one that moves every
        frame would pay for a bound it uses once) and kept for the last few such points (a
        camera and its lights) while the static scene stays; an empty array (no bound) before
        that, and while triangles are re-tiled into the dynamic grid (the bound does not cover
        them)."""
        self._static_near_last = None
        if len(self._d_tris) or not len(self._s_tris):
            return _NO_BOUND
        key = (omap.origin.tobytes(), omap.resolution, self._static_version)
        kept = self._static_near
        if key not in kept:
            kept[key] = None
            while len(kept) > STATIC_NEAR_KEPT:
                kept.pop(next(iter(kept)))
            return _NO_BOUND
        if kept[key] is None:
            t0 = time.perf_counter()
            kept[key] = static_near(omap.origin, self._s_tris, omap.resolution)
            self._timing["static_near_seconds"] = time.perf_counter() - t0
        self._static_near_last = kept[key]
        return kept[key]

    def _origin_map_for(self, o):
        """An origin map of the movers around the common origin of rays o (a chunk) when they
        have one and are many enough to pay for it (kept while the movers and the origin stay);
        None: the chunk walks the instance grid."""
        grid = self._instance_grid
        if len(grid.mesh) == 0 or len(o) < ORIGIN_MAP_MIN_RAYS or not shared_origin(o):
            return None
        return self._origin_map_at(o[0])

    def _origin_map_at(self, point):
        """The origin map of the movers around ``point`` (kept while the movers and the point
        stay; the field holds one)."""
        grid = self._instance_grid
        cache = self._origin_map
        # the grid's corners are a new array at every placing of the movers (held here, so that
        # the identity cannot be reused)
        if cache is None or cache[0] is not grid.corners or cache[1].origin.tolist() != list(map(float, point)):
            t0 = time.perf_counter()
            omap = OriginMap(point, grid.corners, grid.local_lo, grid.local_hi, grid.inv)
            self._timing["origin_map_seconds"] = time.perf_counter() - t0
            self._origin_map = cache = (grid.corners, omap)
        return cache[1]

    def _trace_sorted(self, o, d, lo, hi, any_hit, ray_dir, out, a, with_movers, grids, shared, name):
        """Trace a chunk (rows a.. of ``out``) in direction and origin-cell order (see
        ray_order.py), its static triangles walked through the grids ``grids`` names
        (_static_order or _extra_order: the StaticWalk, and key_cells' cells over it), or, for
        grids=None (a field of static triangles alone), in the Morton order of the origins
        through the static triangles' hierarchy (bvh.py; ray_dir then empty: it needs no stored
        directions); SORT_BLOCK rays at a time gathered
        into buffers reused block after block, the answers put back after each block
        (gathering a whole chunk into fresh arrays would cost more in page faults than the
        gather itself). The columns every ray shares (``shared``: whether
        every ray has one direction, t_min, t_max, as RayBatch.chunk_with_shared finds them: a
        sun's direction, a window given as a number) are filled once, not gathered. name: the
        hits are put back named (_run's ``named``), each block's while it is in cache."""
        m = len(o)
        keys, order, bufs, block_out = self._sort_buffers(m, any_hit)
        n_threads = nb.get_num_threads()
        if grids is None:
            origin_morton_keys(o, keys)
            n_keys = MORTON_KEYS
        else:
            walk, (cells, n_keys) = grids
            origin_cells(o, ray_dir, self._basis, self._centre, walk, cells, keys)
        counting_order(keys, order, self._count_scratch(n_keys, n_threads), n_threads)
        fill_shared(shared, d, lo, hi, ray_dir, *bufs[1:])
        for s in range(0, m, SORT_BLOCK):
            idx = order[s:s + SORT_BLOCK]
            k = len(idx)
            view = [x[:k] for x in bufs]
            gather_rays(idx, o, d, lo, hi, ray_dir, *view, shared)
            res = _rows(block_out, 0, k, any_hit)
            if grids is None:
                self._trace_hierarchy(*view[:4], any_hit, res, name)
            else:
                self._trace(*view[:4], any_hit, view[4], res, with_movers, walk, shared[0], name)
            scatter_answers(idx, a, any_hit, res, out)

    def _count_scratch(self, n_keys: int, n_threads: int) -> np.ndarray:
        """counting_order's counts for keys below n_keys and n_threads threads, kept on the
        field (the largest asked for so far)."""
        self._sort_scratch["counts"] = count_scratch(n_keys, n_threads, self._sort_scratch.get("counts"))
        return self._sort_scratch["counts"]

    def _sort_buffers(self, m: int, any_hit: bool):
        """_trace_sorted's scratch for a chunk of m rays, kept on the field from call to call
        (fresh pages cost more to fault in than the sort and the gather that fill them): the
        rays' keys and order (m), the gathered rays (origins, directions, t_min, t_max, stored
        directions) and a block's answers (SORT_BLOCK, or m when fewer)."""
        scratch = self._sort_scratch
        if len(scratch.get("keys", ())) < m:
            scratch["keys"], scratch["order"] = np.empty(m, np.int64), np.empty(m, np.int64)
        size = min(SORT_BLOCK, m)
        if len(scratch.get("rays", ((),))[0]) < size:
            scratch["rays"] = (np.empty((size, 3)), np.empty((size, 3)), np.empty(size), np.empty(size),
                               np.empty(size, np.int64))
        answers = scratch.get(any_hit)
        if answers is None or len(answers[5 if any_hit else 0]) < size:
            answers = scratch[any_hit] = _answers(0 if any_hit else size, size if any_hit else 0)
        return scratch["keys"][:m], scratch["order"][:m], scratch["rays"], answers

    def _static_alone(self) -> bool:
        """Does the field hold static triangles alone (no movers, no re-tiled meshes)? Then a
        batch along one stored direction takes the aligned path, and the others the static
        triangles' hierarchy (bvh.py) when the field keeps one."""
        return not len(self._d_tris) and not len(self._instance_grid.mesh)

    def _hierarchy_serves(self, d, same_d, movers_apart: bool) -> bool:
        """Does the static triangles' hierarchy answer a chunk of rays with directions d: a
        field that keeps one (``hierarchy``) and holds no re-tiled triangles (the walk's to
        search), whose movers are none or were traced apart (``movers_apart``: by the origin
        map or _trace_movers_alone, leaving the static triangles alone to trace), and rays that
        are not all along one stored direction in a field of static triangles alone (those
        take the aligned path)? same_d: whether every row of d is the same
        (RayBatch.chunk_with_shared)."""
        if not self.hierarchy or len(self._d_tris):
            return False
        if movers_apart:
            return True
        if len(self._instance_grid.mesh):
            return False
        return not self._along_one_stored(d, same_d)

    def _along_one_stored(self, d, same_d) -> bool:
        """Do the rays of directions d all lie along one stored direction, to rounding (every
        row the same, ``same_d``, and is_aligned with its nearest stored one)?"""
        return bool(same_d) and is_aligned(d[0], int(self.directions.nearest(d[:1])[0]), self._basis)

    def _trace_hierarchy(self, o, d, lo, hi, any_hit, res, name) -> None:
        """trace_bvh over rays in the order given into ``res`` (as _answers holds them), the
        hits named when ``name`` (_run's ``named``)."""
        trace_bvh(o, d, lo, hi, any_hit, self._static_bvh().arrays, Answers(*res), nb.get_num_threads())
        if name:
            self._name_hits(res)

    def _static_bvh(self) -> StaticBVH:
        """The static triangles' hierarchy, made at the first batch that takes it (kept while
        the static triangles stay)."""
        if self._bvh is None:
            t0 = time.perf_counter()
            self._bvh = StaticBVH(self._s_tris)
            self._timing["bvh_seconds"] = time.perf_counter() - t0
        return self._bvh

    def _static_grid(self) -> StaticGrid:
        sf, store = self._static_frames, self._prototypes
        return StaticGrid(self._s_box, sf.origin, sf.inv_size, sf.depth, store.tiles, store.ids, store.words, store.tris)

    def _trace(self, o, d, lo, hi, any_hit, ray_dir, res, with_movers, walk, same_d, name):
        """trace over rays in the order given, the static triangles walked through ``walk``
        (a StaticWalk: the static grid's, or an extra direction's own). A batch along one stored direction, in a
        field of static triangles alone, takes the aligned path (aligned.py) and leaves the walk
        only the rays that reach past their tiles. same_d: whether every row of d is the same
        (RayBatch.chunk_with_shared); name: the hits written named (_run's ``named``)."""
        if not self._aligned_batch(d, ray_dir, same_d):
            self._walk_rays(o, d, lo, hi, any_hit, ray_dir, res, with_movers, walk)
            if name:
                self._name_hits(res)
            return
        if len(self._aligned_left) < len(d):
            self._aligned_left = np.empty(len(d), np.bool_)
        left = self._aligned_left[:len(d)]
        trace_aligned(o, d[0], lo, hi, any_hit, int(ray_dir[0]), self._basis, self._centre, self._static_grid(), walk,
                      self._static_names(name), Answers(*res), left, nb.get_num_threads())
        rows = np.flatnonzero(left)
        if len(rows):
            sub = _answers(0 if any_hit else len(rows), len(rows) if any_hit else 0)
            self._walk_rays(o[rows], d[rows], lo[rows], hi[rows], any_hit, ray_dir[rows], sub, with_movers, walk)
            if name:
                self._name_hits(sub)
            scatter_answers(rows, 0, any_hit, sub, res)

    def _static_names(self, name: bool):
        """trace_aligned's ``names``: every static triangle's mesh and face (the store's first
        rows are the static triangles), or empty arrays for the store's indices."""
        if not name:
            return _NO_NAMES
        store = self._prototypes
        return store.mesh, store.prim

    def _name_hits(self, answers, mesh_id=None, prim_id=None) -> None:
        """The hits of answers (as _answers holds them) named as scene mesh and face: into
        mesh_id and prim_id, or in place (over the instance and triangle columns) without them."""
        tri, inst = answers[1], answers[2]
        store = self._prototypes
        hit_ids(tri, inst, store.mesh, store.prim, self._d_mesh, self._d_prim, self._instance_grid.mesh,
                inst if mesh_id is None else mesh_id, tri if prim_id is None else prim_id)

    def _aligned_batch(self, d, ray_dir, same_d) -> bool:
        """Does the batch take the aligned path: static triangles alone in the field, and every
        ray along one direction (same_d: False for no rays) that a stored direction matches to
        rounding?"""
        return bool(same_d) and self._static_alone() and is_aligned(d[0], int(ray_dir[0]), self._basis)

    def _walk_rays(self, o, d, lo, hi, any_hit, ray_dir, res, with_movers, walk, with_static=True):
        """traversal.trace over the rays in the order given (``walk``: the StaticWalk of the
        static triangles; with_static=False: the movers alone)."""
        df = self._dynamic_frames
        dynamic = DynamicGrid(self._d_box, df.n, df.origin, df.inv_size, df.depth, self._dyn_offsets, self._dyn_counts,
                              self._dyn_ids, self._dyn_stamps, self.generation, self._d_tris)
        trace(o, d, lo, hi, any_hit, ray_dir, self._basis, self._centre, self.directions.lookup,
              self._static_grid(), walk, dynamic, self._instance_grid.trace_arrays(self._prototypes, with_movers),
              with_static, Answers(*res), nb.get_num_threads())

    def cast_rays(self, origins, directions, *window, t_min=0.0, t_max=np.inf) -> RayHits:
        """The nearest hit in [t_min, t_max] of every ray. origins, directions: (N, 3), or
        (..., 3) arrays of one shape (an image of rays: the answers come shaped (...));
        t_min, t_max: scalars or arrays of the rays' shape, by keyword (as every query takes
        them; given by position, as (t_min, t_max), they still work, with a DeprecationWarning)."""
        t_min, t_max = positional_window("cast_rays", window, ("t_min", "t_max"), t_min, t_max)
        origins, directions, t_min, t_max, shape = flat_batch(origins, directions, t_min, t_max)
        t, prim_id, mesh_id, uv, normal = self._run(origins, directions, t_min, t_max, False, named=True)[:5]
        return _named_hits(t, mesh_id, prim_id, uv, normal, shape)

    def _hits(self, t, tri, inst, uv, normal, shape) -> RayHits:
        """RayHits of a trace's answers (triangles and instances named as scene mesh and face, in
        fresh arrays), shaped ``shape`` (None: flat): for answers kept from call to call (a
        pencil's scratch), which the next query rewrites. A query's own answers come named
        from _run(..., named=True), in place."""
        mesh_id, prim_id = np.empty(len(t), np.int64), np.empty(len(t), np.int64)
        self._name_hits((t, tri, inst), mesh_id, prim_id)
        return _named_hits(t, mesh_id, prim_id, uv, normal, shape)

    def occluded(self, origins, directions, *window, t_min=0.0, t_max=np.inf) -> np.ndarray:
        """Is anything hit in [t_min, t_max] along each ray: bool of the rays' shape (see
        cast_rays; by position, this query's window was (t_max, t_min), which still works, with a
        DeprecationWarning)."""
        t_min, t_max = positional_window("occluded", window, ("t_max", "t_min"), t_min, t_max)
        origins, directions, t_min, t_max, shape = flat_batch(origins, directions, t_min, t_max)
        out = self._run(origins, directions, t_min, t_max, True)[5]
        return out if shape is None else out.reshape(shape)

    def count_intersections(self, origins, directions, *, t_min=0.0, t_max=np.inf) -> np.ndarray:
        """How many faces each ray hits in [t_min, t_max]: int64 of the rays' shape (see
        cast_rays). Every face the watertight test hits counts once: a ray through an edge two
        faces share counts both, through a vertex every face around it (see docs/api.md)."""
        origins, directions, t_min, t_max, shape = flat_batch(origins, directions, t_min, t_max)
        counts = self._all_hits(origins, directions, t_min, t_max, False)[0]
        return counts if shape is None else counts.reshape(shape)

    def list_intersections(self, origins, directions, *, t_min=0.0, t_max=np.inf) -> Intersections:
        """Every face each ray hits in [t_min, t_max] (those count_intersections counts), as
        Intersections: CSR over the rays (``ray_splits``), each ray's hits sorted by
        (t, mesh_id, prim_id), with ``ray_ids``, ``t``, ``mesh_id``, ``prim_id``, ``uv``."""
        origins, directions, t_min, t_max, shape = flat_batch(origins, directions, t_min, t_max)
        counts, t, mesh, prim, uv = self._all_hits(origins, directions, t_min, t_max, True)
        splits = np.zeros(len(counts) + 1, np.int64)
        np.cumsum(counts, out=splits[1:])
        ray_ids = np.repeat(np.arange(len(counts), dtype=np.int64), counts)
        return Intersections(ray_splits=splits, ray_ids=ray_ids, t=t, mesh_id=mesh, prim_id=prim, uv=uv,
                             shape=(len(counts),) if shape is None else tuple(shape))

    def contains_points(self, points) -> np.ndarray:
        """Is each point inside the scene's closed surfaces: bool of the points' shape ((..., 3)
        in). A point is inside when rays from it cross the surfaces an odd number of times (so
        inside two nested or overlapping meshes counts as outside, as Open3D's occupancy): the
        vote of CONTAINS_DIRECTIONS rays in fixed directions, each ray's hits through a shared
        edge or vertex counted once (Intersections.merge_coincident). Meant for closed meshes
        (an open one answers as a closed one would that has a hole's rays leak); a point on a
        surface may come out either way; a point outside the scene's bounds is outside."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim == 0 or pts.shape[-1] != 3:
            raise ValueError(f"points: expected an (..., 3) array, got shape {pts.shape}")
        shape = pts.shape[:-1]
        flat = pts.reshape(-1, 3)
        if not np.all(np.isfinite(flat)):
            raise ValueError(f"points: row {int(np.flatnonzero(~np.isfinite(flat).all(1))[0])} is not finite")
        inside = np.zeros(len(flat), bool)
        lo, hi = self.scene.bounds()
        near = np.flatnonzero(np.all((flat >= lo) & (flat <= hi), axis=1))
        if len(near) and any(len(m.faces) for m in self.scene.meshes):
            k = len(CONTAINS_DIRECTIONS)
            o = np.repeat(flat[near], k, axis=0)
            d = np.tile(CONTAINS_DIRECTIONS, (len(near), 1))
            odd = (np.diff(self._crossings(o, d).ray_splits) % 2).reshape(len(near), k)
            inside[near] = 2 * odd.sum(axis=1) > k
        return inside.reshape(shape)

    def _crossings(self, origins, directions, t_min=0.0) -> Intersections:
        """list_intersections of (N, 3) rays with the hits of one mesh at one point of a ray
        (the faces around an edge or vertex it passes through) merged into one crossing of its
        surface: Intersections.merge_coincident within COINCIDENT_REL of the scene's largest
        |coordinate| (from its bounds at the build), in each ray's units of t. What
        contains_points and the trimesh and Open3D interfaces count."""
        hits = self.list_intersections(origins, directions, t_min=t_min)
        extent = float(np.max(np.abs(self._centre)) + self._scale) or 1.0
        norm = np.linalg.norm(np.asarray(directions, np.float64).reshape(-1, 3), axis=1)
        return hits.merge_coincident(COINCIDENT_REL * extent / np.where(norm > 0, norm, 1.0))

    def _all_hits(self, origins, directions, t_min, t_max, write: bool):
        """multi_hit.trace_all over the batch, a chunk at a time: the hit counts, and with
        ``write`` the hits (t, mesh, prim, uv), ray after ray."""
        rays = RayBatch(origins, directions, t_min, t_max)
        n = rays.n
        counts = np.zeros(n, np.int64)
        parts = []
        store = self._prototypes
        names = (store.mesh, store.prim, self._d_mesh, self._d_prim, self._instance_grid.mesh)
        df = self._dynamic_frames
        dynamic = DynamicGrid(self._d_box, df.n, df.origin, df.inv_size, df.depth, self._dyn_offsets, self._dyn_counts,
                              self._dyn_ids, self._dyn_stamps, self.generation, self._d_tris)
        instances = self._instance_grid.trace_arrays(store)
        empty = (np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)))
        for a in range(0, n, RAY_CHUNK):
            b = min(n, a + RAY_CHUNK)
            o, d, lo, hi = rays.chunk(a, b)
            ray_dir = np.empty(b - a, np.int64)
            nearest_many(d, *self.directions.lookup, ray_dir)
            args = (o, d, lo, hi, ray_dir, self._basis, self._centre, self.resolution, self.directions.lookup,
                    self._static_grid(), dynamic, instances, names)
            c = counts[a:b]
            k = KEPT_HITS if write else 0
            kept = (np.empty((b - a, k)), np.empty((b - a, k), np.int64), np.empty((b - a, k), np.int64),
                    np.empty((b - a, k, 2)))
            trace_all(*args, False, c, c, *empty, kept, nb.get_num_threads())
            if write:
                starts = np.zeros(b - a, np.int64)
                np.cumsum(c[:-1], out=starts[1:])
                h = int(c.sum())
                out = (np.empty(h), np.empty(h, np.int64), np.empty(h, np.int64), np.empty((h, 2)))
                trace_all(*args, True, c, starts, *out, kept, nb.get_num_threads())
                parts.append(out)
        if not write:
            return (counts,)
        if not parts:
            return (counts, *empty)
        return (counts, *(np.concatenate([p[k] for p in parts]) for k in range(4)))

    def pencil(self, centre=None, *, frustum=None, resolution=None) -> Pencil:
        """Tile lists around one point (pencil.py), for rays that all pass through it: with
        ``frustum`` a perspective Camera, one face framing its view (``resolution``: cells across
        the image's width, default a cell per 4 x 4 pixels; ``centre``: its eye, or None); else
        a cube map of six faces around ``centre`` (``resolution`` cells a side, default 128), for
        a point light. Its cast_rays / occluded answer exactly as the field's do, for rays from
        the centre; it follows the field's updates, and move() re-tiles it around a new point."""
        p = Pencil(self, centre, frustum=frustum, resolution=resolution)
        self._timing["pencil_build_seconds"] = p.stats()["build_seconds"]
        return p

    def _kept_pencil(self, key, centre=None, frustum=None) -> Pencil:
        """The pencil kept on the field under ``key`` (render's: its camera's, each point
        light's), made at first use and re-tiled (Pencil.move) when its point or view moved."""
        p = self._kept_pencils.get(key)
        if p is None:
            p = self._kept_pencils[key] = self.pencil(centre, frustum=frustum)
            return p
        if frustum is not None:
            old = p.frustum
            moved = not (np.array_equal(old.pose, frustum.pose) and old.yfov == frustum.yfov
                         and (old.width, old.height) == (frustum.width, frustum.height))
        else:
            moved = not np.array_equal(p.centre, centre)
        if moved:
            p.move(frustum if frustum is not None else centre)
            self._timing["pencil_build_seconds"] = p.stats()["build_seconds"]
        return p

    def __repr__(self) -> str:
        return (f"VisibilityField({self.backend}, level {self.directions.level}, {len(self.directions)} directions, "
                f"resolution {self.resolution}, {len(self._s_tris)} static triangles, "
                f"{len(self._instance_grid.mesh)} instanced movers, generation {self.generation})")

    @property
    def _s_offsets(self) -> np.ndarray:
        """CSR offsets of the static lists (the start field of the packed tile words)."""
        return (self._s_tiles[:, 0] & TILE_START_MASK).astype(np.int64)

    # -- reporting ----------------------------------------------------------------------------
    def stats(self) -> dict:
        """Sizes and timings of the field (the movers' instance grid is tiled first if no query
        has walked it since the last update, so that its entries are counted)."""
        protos, grid = self._prototypes, self._instance_grid.tiled()
        pencils = self._origin_map[1].pencils if self._origin_map is not None else None
        # the static lists with the extra directions' own grids after them
        static_lists = self._prototypes.static_lists
        static_bytes = sum(a.nbytes for a in static_lists)
        dyn_bytes = (self._dyn_stamps.nbytes + self._dyn_offsets.nbytes + self._dyn_counts.nbytes
                     + self._dyn_ids.nbytes)
        tri_bytes = self._s_tris.nbytes + self._d_tris.nbytes
        bvh_bytes = self._bvh.nbytes if self._bvh is not None else 0
        L = len(self.directions)
        n_static = len(self._s_tris)
        static_entries = int(len(self._s_ids))
        out = {
            "backend": self.backend,
            "gl_renderer": None,          # the GL tiler's stats() say which
            "context": None,
            "directions": L,
            "level": self.directions.level,
            "extra_directions": len(self.directions.extra),
            "resolution": self.resolution,
            # the extra directions' own grids (none when no finer than the static one)
            "extra_resolution": self.extra_resolution,
            "extra_grids": self._fine_count(),
            "extra_entries": int(len(static_lists[1]) - static_entries),
            "dynamic_resolution": self._dynamic_frames.n,
            "max_angle_deg": float(np.degrees(self.directions.max_angle)),
            "static_triangles": n_static,
            "dynamic_triangles": len(self._d_tris),      # re-tiled at every update
            "static_entries": static_entries,
            "dynamic_entries": int(len(self._dyn_ids)),
            "entries_per_triangle_direction": static_entries / max(1, n_static * L),
            "bytes_per_entry": 8,
            "bytes": int(static_bytes + dyn_bytes + tri_bytes + self._prototypes.nbytes + grid.nbytes + bvh_bytes),
            # the static triangles' hierarchy (bvh.py), made at the first incoherent batch
            "bvh_bytes": bvh_bytes,
            "generation": self.generation,
            "movers": self.movers,
            # the two levels of rigid movers: their geometries' own fields, and the posed boxes
            "instances": len(grid.mesh),
            "prototypes": len(protos.items),
            "prototype_triangles": int(sum(len(p.tris) for p in protos.items)),
            "prototype_resolutions": [int(p.frames.n) for p in protos.items],
            "prototype_bytes": int(protos.nbytes),
            "prototype_build_seconds": protos.build_seconds,
            "instance_resolution": int(grid.frames.n) if grid.frames is not None else 0,
            "instance_entries": int(len(grid.ids)),
            "origin_map_entries": int(len(self._origin_map[1].items)) if self._origin_map is not None else 0,
            # the movers' pencils around the last origin map's point (mover_pencils.py)
            "pencils": pencils.n_pencils if pencils is not None else 0,
            "pencil_entries": pencils.n_entries if pencils is not None else 0,
            # whether the last batch from one point had the static scene's bound around it
            # (origin_map.static_near)
            "static_near_bound": self._static_near_last is not None,
            # the pencils render keeps on the field (pencil.py): their entries and last query
            "kept_pencils": len(self._kept_pencils),
            "kept_pencil_entries": int(sum(p.stats()["entries"] for p in self._kept_pencils.values())),
            "proxy_triangles": int(grid.proxy_triangles),
            "retiled_meshes": int(len(np.unique(self._d_mesh))),
        }
        out.update(self._timing)
        # the movers' boxes' last tiling, at the first query that walked the instance grid after
        # an update (or at this call; see InstanceGrid.tiled)
        out["update_instance_tile_seconds"] = grid.tile_seconds
        st = self._timing["static_tile_seconds"]
        out["static_tiler_tri_dirs_per_second"] = (n_static * L / st) if st > 0 else None
        out.update(self._tiler.stats())
        return out


def _answers(n_hits: int, n_flags: int):
    """Output arrays of trace: hit t, triangle, instance, uv, normal for n_hits rays; occlusion
    flags for n_flags rays."""
    return (np.empty(n_hits), np.empty(n_hits, np.int64), np.empty(n_hits, np.int64), np.empty((n_hits, 2)),
            np.empty((n_hits, 3)), np.zeros(n_flags, np.bool_))


def _named_hits(t, mesh_id, prim_id, uv, normal, shape) -> RayHits:
    """RayHits of named answers, shaped ``shape`` (None: flat)."""
    if shape is not None:
        t, mesh_id, prim_id = t.reshape(shape), mesh_id.reshape(shape), prim_id.reshape(shape)
        uv, normal = uv.reshape(shape + (2,)), normal.reshape(shape + (3,))
    return RayHits(t=t, mesh_id=mesh_id, prim_id=prim_id, uv=uv, normal=normal)


def _rows(answers, a: int, b: int, any_hit: bool):
    """Rows [a, b) of the answers a query fills (the other kind stays empty)."""
    t, tri, inst, uv, normal, occ = answers
    if any_hit:
        return t, tri, inst, uv, normal, occ[a:b]
    return t[a:b], tri[a:b], inst[a:b], uv[a:b], normal[a:b], occ


_AUTO_REASON_SAID = []


def _auto_backend() -> str:
    """backend="auto": "gl" when an OpenGL 4.5 context can be made here, else "cpu", the reason
    logged once a process."""
    from .tiling.context import GLUnavailable, get_context

    try:
        get_context()
        return "gl"
    except GLUnavailable as e:
        if not _AUTO_REASON_SAID:
            log.warning(f"vlfgl: backend='auto' uses the cpu tiler: {e}")
            _AUTO_REASON_SAID.append(True)
        return "cpu"


def flat_batch(origins, directions, t_min, t_max):
    """Rays given as (..., 3) arrays of one shape, flattened to (N, 3) rows (t_min, t_max: scalars
    or of the rays' shape, flattened alike), and the shape to give the answers (None for a flat
    (N, 3) batch, whose answers stay (N,))."""
    try:
        o, d = np.asarray(origins), np.asarray(directions)
    except ValueError:          # ragged: RayBatch names the argument
        return origins, directions, t_min, t_max, None
    if o.ndim <= 2 and d.ndim <= 2:
        return origins, directions, t_min, t_max, None
    if o.shape != d.shape or o.shape[-1] != 3:
        raise ValueError(f"directions: expected the origins' shape {o.shape} (..., 3), got {d.shape}")
    shape = o.shape[:-1]
    windows = []
    for name, w in (("t_min", t_min), ("t_max", t_max)):
        arr = np.asarray(w)
        if arr.ndim == 0:
            windows.append(w)
        elif arr.shape == shape:
            windows.append(arr.reshape(-1))
        else:
            raise ValueError(f"{name}: expected a scalar or the rays' shape {shape}, got {arr.shape}")
    return o.reshape(-1, 3), d.reshape(-1, 3), windows[0], windows[1], shape


def extra_auto_resolution(resolution: int) -> int:
    """Tiles a side of the extra directions' own grids for ``extra_resolution="auto"``:
    EXTRA_RESOLUTION_FACTOR times the static grid's, at most EXTRA_MAX_RESOLUTION (and never
    coarser than the static grid)."""
    return max(resolution, min(EXTRA_MAX_RESOLUTION, EXTRA_RESOLUTION_FACTOR * resolution))


def scene_auto_resolution(scene: Scene) -> int:
    """auto_resolution of the scene's static triangle count (dynamic meshes have grids of their own)."""
    return auto_resolution(sum(len(m.faces) for m in scene.meshes if not m.dynamic))


def auto_resolution(n_static_triangles: int) -> int:
    """Tiles a side for ``resolution="auto"``: 64 up to ~80k static triangles, then growing as
    their square root (a tile's list grows as triangles / n^2, and its length is what a ray pays
    for), in steps of 16, up to 128: beyond that a large scene's rays gain little more while its
    memory keeps growing, and a small scene, whose lists are short already, is slower at a high
    n (bench/README.md has the curves behind these constants)."""
    n = AUTO_BASE_RESOLUTION * np.sqrt(max(n_static_triangles, 1) / AUTO_BASE_TRIANGLES)
    return int(min(AUTO_MAX_RESOLUTION, max(AUTO_BASE_RESOLUTION, 16 * round(n / 16))))


def dynamic_resolution(n_triangles: int, resolution: int) -> int:
    """Tiles a side of the dynamic grids: as fine as the static ones for many movers, coarser
    for few. The dynamic grid is fitted to the movers alone, so at full resolution a single
    small object would be cut into n x n tiles and each of its triangles listed in dozens of
    them; about sqrt(T) tiles a side keeps a triangle in a few tiles of each direction."""
    return int(min(resolution, max(4, np.ceil(np.sqrt(max(n_triangles, 1))))))


def _check_instance_poses(meshes, mesh_ids, poses) -> None:
    """Refuse a singular (or nearly singular) pose of a mover held as an instance: a ray can
    not be mapped into its frame."""
    if not len(mesh_ids):
        return
    sv = np.linalg.svd(poses[:, :3, :3], compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(sv[:, 2] > 0.0, sv[:, 0] / sv[:, 2], np.inf)
    bad = np.flatnonzero(~(cond <= MAX_POSE_CONDITION))
    if len(bad):
        k = int(bad[0])
        rec = meshes[mesh_ids[k]]
        raise ValueError(f"pose: mesh {mesh_ids[k]} ({rec.name!r}) has a singular pose (condition number "
                         f"{cond[k]:.3g} > {MAX_POSE_CONDITION:g}); a rigid mover is held as an instance "
                         "and needs an invertible pose (movers='retile' tiles its posed triangles instead)")


def _available_memory():
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None
