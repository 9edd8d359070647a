"""Rigid movers as instances: Embree's two levels on the seed's own machinery.

Bottom level: every distinct geometry that moves rigidly gets an ordered field of its own, in its
own coordinates, built once by the field's tiler and shared by every instance of it. The static
field and these fields live in one store (``Prototypes``): their tiles, entries and triangles
concatenated, each field's first tile and first triangle known, so that the traversal walks any
of them through the same arrays.

Top level (``InstanceGrid``): at every update each instance's box (its geometry's box, padded
and posed) is tiled into a grid fitted to the posed boxes by the field's tiler (``tile_boxes``),
one list of instances per tile, stamped with the generation like the dynamic lists. A ray meets the instances listed along its
path, maps itself into each one's frame with the inverse pose and searches its field there.

Exactness: an instance's triangles are its geometry's, met by the ray mapped into its frame
(``geometry.map_ray_into``, the same arithmetic in brute force). The instance grid only has to
list every instance the ray can hit along its path: each posed box is padded, in the world, by
more than the rounding of mapping a ray into its frame (``proxy_pad``), and the tiler adds its
own margin, so a hit point of the mapped ray lies in a tile that lists its instance.
"""
from __future__ import annotations

import time

import numpy as np

from ._linalg import world_to_local
from .frames import GridFrames
from .geometry import BOX_FACES
from .lists import morton_order, order_static_lists, stamp_lists
from .traversal import world_box

PROXY_TRIANGLES = len(BOX_FACES)
# world distance a posed box is padded by, relative to its diagonal plus its distance from the
# origin: far more than the rounding of a ray mapped into the instance's frame and back
# (a few ulps of the origin's coordinates times the pose's condition number, which
# _linalg.MAX_POSE_CONDITION bounds) for rays whose origins lie within ~1e3 box sizes of it
PROXY_PAD = 1e-6
MIN_PROTOTYPE_RESOLUTION = 16
MAX_PROTOTYPE_RESOLUTION = 64


def prototype_resolution(n_triangles: int) -> int:
    """Tiles a side of a geometry's own field: about sqrt(T) in steps of 16, in [16, 64], so
    that a beam through it holds a few triangles (the field is fitted to the geometry alone)."""
    n = 16 * int(np.ceil(np.sqrt(max(n_triangles, 1)) / 16))
    return int(min(MAX_PROTOTYPE_RESOLUTION, max(MIN_PROTOTYPE_RESOLUTION, n)))


def instance_resolution(n_instances: int, resolution: int) -> int:
    """Tiles a side of the instance grid: ~2 sqrt(M), so that an instance's box spans a few
    tiles of each direction and a tile lists a few instances."""
    return int(min(resolution, max(4, np.ceil(2.0 * np.sqrt(max(n_instances, 1))))))


class Prototype:
    """The ordered field of one geometry in its own frame."""

    def __init__(self, vertices, faces, basis, tiler):
        t0 = time.perf_counter()
        self.vertices, self.faces = vertices, faces     # held: their ids are the key
        tris = np.ascontiguousarray(vertices[faces], np.float64)
        order = morton_order(tris)
        self.tris = np.ascontiguousarray(tris[order])
        self.prim = order.astype(np.int64)
        lo, hi = self.tris.reshape(-1, 3).min(0), self.tris.reshape(-1, 3).max(0)
        self.centre = 0.5 * (lo + hi)
        scale = float(np.linalg.norm(hi - lo)) or 1.0
        self.frames = GridFrames.fit(basis, self.centre, self.tris.reshape(-1, 3),
                                     prototype_resolution(len(self.tris)), scale)
        offsets, ids = tiler.tile(self.tris, self.frames, what="prototype", progress=False, ascending=False)
        self.tiles, self.ids, self.words = order_static_lists(self.tris, self.frames, offsets, ids)
        self.box = world_box(self.tris)
        self.build_seconds = time.perf_counter() - t0

    @property
    def key(self) -> tuple:
        return id(self.vertices), id(self.faces)

    @property
    def nbytes(self) -> int:
        return self.tiles.nbytes + self.ids.nbytes + self.words.nbytes + self.tris.nbytes


class Prototypes:
    """The geometries held as instances, and the store of ordered lists the traversal walks:
    the static field's, then each prototype's. Invariants: a tile word's start indexes the
    store's entries, an entry's id the store's triangles; prototype p's tiles begin at
    tile_base[p]; with no prototype the store *is* the static field (no copy)."""

    def __init__(self, basis, tiler):
        self.basis, self.tiler = basis, tiler
        self.items: list[Prototype] = []
        self.build_seconds = 0.0
        self._static = None

    def attach_static(self, tiles, ids, words, tris, mesh, prim) -> None:
        """The static field (built or rebuilt) goes first in the store."""
        self._static = (tiles, ids, words, tris, mesh, prim)
        self._assemble()

    def ensure(self, records) -> np.ndarray:
        """Index of each record's prototype, building those not held yet; prototypes no record
        uses any more are dropped when the store is assembled anew."""
        index = {p.key: k for k, p in enumerate(self.items)}
        missing = {}
        for rec in records:
            if rec.geometry_key not in index and rec.geometry_key not in missing:
                missing[rec.geometry_key] = rec
        if missing:
            t0 = time.perf_counter()
            used = {rec.geometry_key for rec in records}
            self.items = [p for p in self.items if p.key in used]
            self.items += [Prototype(rec.vertices, rec.faces, self.basis, self.tiler) for rec in missing.values()]
            self._assemble()
            self.build_seconds += time.perf_counter() - t0
            index = {p.key: k for k, p in enumerate(self.items)}
        return np.array([index[rec.geometry_key] for rec in records], np.int64)

    def _assemble(self) -> None:
        s_tiles, s_ids, s_words, s_tris, s_mesh, s_prim = self._static
        L = len(self.basis)
        P = len(self.items)
        self.n_static_tris = len(s_tris)
        if P == 0:
            self.tiles, self.ids, self.words, self.tris = s_tiles, s_ids, s_words, s_tris
            self.mesh, self.prim = s_mesh, s_prim
        else:
            parts = [(s_tiles, s_ids, s_words, s_tris)] + [(p.tiles, p.ids, p.words, p.tris) for p in self.items]
            n_entries = sum(len(ids) for _, ids, _, _ in parts)
            if n_entries >= 2 ** 32:
                raise MemoryError(f"{n_entries} entries in the static and instanced fields exceed the 2^32 "
                                  "a field can index; lower level or resolution")
            tiles, ids, tris = [], [], []
            entry_base = tri_base = 0
            self.tile_base = np.zeros(P, np.int64)
            for k, (t, e, _, tr) in enumerate(parts):
                if k > 0:
                    self.tile_base[k - 1] = sum(len(x) for x in tiles)
                # the start field is the word's low 32 bits: adding the base carries into none
                tiles.append(t[:-1] + np.array([entry_base, 0], np.uint64))
                ids.append(e.astype(np.int64) + tri_base)
                tris.append(tr)
                entry_base += len(e)
                tri_base += len(tr)
            tiles.append(np.array([[entry_base, 0]], np.uint64))
            self.tiles = np.ascontiguousarray(np.concatenate(tiles))
            self.ids = np.concatenate(ids).astype(np.int32)
            self.words = np.concatenate([w for _, _, w, _ in parts])
            self.tris = np.ascontiguousarray(np.concatenate(tris))
            self.mesh = np.concatenate([s_mesh] + [np.full(len(p.tris), -1, np.int64) for p in self.items])
            self.prim = np.concatenate([s_prim] + [p.prim for p in self.items])
            # the static arrays become views of the store, so that they are not held twice
            E, T = len(s_ids), len(s_tris)
            self._static = (s_tiles, self.ids[:E], self.words[:E], self.tris[:T], s_mesh, s_prim)
        if P == 0:
            self.tile_base = np.zeros(0, np.int64)
        # prototype p's grid of direction l in row p * L + l: u0, w0, 1/du, 1/dw, s_lo, s_hi
        self.frames = (np.ascontiguousarray(np.concatenate(
            [np.concatenate([p.frames.origin, p.frames.inv_size, p.frames.depth], axis=1) for p in self.items]))
            if P else np.zeros((0, 6)))
        self.n = np.array([p.frames.n for p in self.items], np.int64)
        # prototype p's triangles are the store's tri_start[p] .. + tri_count[p]
        self.tri_count = np.array([len(p.tris) for p in self.items], np.int64)
        self.tri_start = self.n_static_tris + np.concatenate([[0], np.cumsum(self.tri_count)[:-1]]).astype(np.int64)
        self.centre = np.array([p.centre for p in self.items], np.float64).reshape(P, 3)
        self.box = np.array([p.box for p in self.items], np.float64).reshape(P, 2, 3)
        assert self.frames.shape == (P * L, 6)

    @property
    def static_lists(self):
        """(tiles, ids, words) of the static field (with the extra directions' own grids after
        it), the ids and words as held in the store."""
        return self._static[0], self._static[1], self._static[2]

    @property
    def static_views(self):
        """(ids, words, tris) of the static field as held in the store."""
        return self._static[1], self._static[2], self._static[3]

    @property
    def nbytes(self) -> int:
        return sum(p.nbytes for p in self.items)


def proxy_boxes(local_boxes: np.ndarray, poses: np.ndarray, inv: np.ndarray):
    """(M, 8, 3) world corners of each instance's local box, padded so that its posed image
    grows by at least PROXY_PAD x (diagonal + distance from the world origin) in every
    direction (a local axis grows by that distance times its row of the inverse), and the
    padded local boxes' (M, 3) lo and hi."""
    lo, hi = local_boxes[:, 0], local_boxes[:, 1]
    diag = np.linalg.norm(np.einsum("mij,mj->mi", poses[:, :3, :3], hi - lo), axis=1)
    reach = diag + np.linalg.norm(np.einsum("mij,mj->mi", poses[:, :3, :3], lo) + poses[:, :3, 3], axis=1)
    pad = (PROXY_PAD * reach)[:, None] * np.linalg.norm(inv[:, :, :3], axis=2)
    lo, hi = lo - pad, hi + pad
    c = np.arange(8)
    local = np.stack([np.where((c & 1)[None], hi[:, None, 0], lo[:, None, 0]),
                      np.where((c >> 1 & 1)[None], hi[:, None, 1], lo[:, None, 1]),
                      np.where((c >> 2 & 1)[None], hi[:, None, 2], lo[:, None, 2])], axis=2)
    return np.einsum("mij,mcj->mci", poses[:, :3, :3], local) + poses[:, None, :3, 3], lo, hi


def box_depths(corners: np.ndarray, frames: GridFrames) -> np.ndarray:
    """(L, M, 2) each box's depth range [lo, hi] along every direction of ``frames`` (its
    corners' extremes of s = v.(p - c)): what the traversal checks a tile's movers against
    before it maps the ray into their frames."""
    v = frames.basis[:, 2, :]                                   # (L, 3)
    s = (corners - frames.centre) @ v.T                         # (M, 8, L)
    return np.ascontiguousarray(np.stack([s.min(axis=1).T, s.max(axis=1).T], axis=2))


class InstanceGrid:
    """The top level: which instances each tile of each direction meets, at their current poses."""

    def __init__(self):
        self.reset()
        self.mesh = np.zeros(0, np.int64)
        self.inv = np.zeros((0, 3, 4))
        self.sign = np.zeros(0)
        self.proto = np.zeros(0, np.int64)
        self.ids = np.zeros(0, np.int64)
        self.depth = np.zeros((0, 0, 2))
        self.corners = np.zeros((0, 8, 3))
        self.local_lo = self.local_hi = np.zeros((0, 3))
        self.box = world_box(np.zeros((0, 3, 3)))
        self.frames = None
        self.proxy_triangles = 0
        self.tile_seconds = 0.0
        self._pending = None
        self._no_grid = None        # an empty grid, for the bundles that walk none

    def reset(self) -> None:
        """Every tile stale (first use, or the generation wrapped)."""
        self.stamps = np.zeros(0, np.int32)
        self.starts = np.zeros(0, np.int64)
        self.counts = np.zeros(0, np.int32)

    def place(self, mesh_ids, poses, proto_of, prototypes, basis, centre, scale, resolution, tiler,
              generation, n_tiles_alloc) -> None:
        """Place the instances at their poses: their padded posed boxes, to be tiled into a grid
        fitted to them, stamped GV, when a query first walks it (``tiled``): rays from one point
        read their movers from an origin map instead (origin_map.py), and a frame of camera rays
        then never pays for the tiling."""
        M = len(mesh_ids)
        self._pending = None
        self.mesh = mesh_ids
        self.proto = proto_of
        self.inv = world_to_local(poses) if M else np.zeros((0, 3, 4))
        self.sign = np.sign(np.linalg.det(poses[:, :3, :3])) if M else np.zeros(0)
        self.corners = np.zeros((0, 8, 3))
        self.local_lo = self.local_hi = np.zeros((0, 3))
        if M == 0:
            self.ids = np.zeros(0, np.int64)
            self.depth = np.zeros((len(basis), 0, 2))
            self.box = world_box(np.zeros((0, 3, 3)))
            self.frames = GridFrames.fit(basis, centre, np.zeros((0, 3)), 1, scale)
            self.proxy_triangles = 0
            return
        corners, self.local_lo, self.local_hi = proxy_boxes(prototypes.box[proto_of], poses, self.inv)
        self.corners = corners
        self.proxy_triangles = M * PROXY_TRIANGLES
        self.box = world_box(corners)
        self._pending = (basis, centre, scale, instance_resolution(M, resolution), tiler, generation, n_tiles_alloc)

    def tiled(self) -> "InstanceGrid":
        """The grid with the boxes placed last tiled into it (tiled now if they were not yet)."""
        if self._pending is None:
            return self
        t0 = time.perf_counter()
        basis, centre, scale, n, tiler, generation, n_tiles_alloc = self._pending
        corners = self.corners
        self.frames = GridFrames.fit(basis, centre, corners.reshape(-1, 3), n, scale, hull_points=True)
        self.depth = box_depths(corners, self.frames)
        inst_offsets, inst_ids = tiler.tile_boxes(corners, self.frames)
        if len(self.stamps) == 0:
            self.stamps = np.full(n_tiles_alloc, -1, np.int32)
            self.starts = np.zeros(n_tiles_alloc, np.int64)
            self.counts = np.zeros(n_tiles_alloc, np.int32)
        stamp_lists(self.stamps, self.starts, self.counts, inst_offsets, generation)
        self.ids = inst_ids
        self._pending = None
        self.tile_seconds = time.perf_counter() - t0
        return self

    @property
    def nbytes(self) -> int:
        return (self.stamps.nbytes + self.starts.nbytes + self.counts.nbytes + self.ids.nbytes
                + self.inv.nbytes + self.depth.nbytes)

    def trace_arrays(self, prototypes, movers: bool = True, walk: bool = True) -> tuple:
        """The ``instances`` bundle the traversal takes: the grid's part (tiled first, if it was
        not yet), then the instances' and their prototypes'. movers=False: a bundle that holds
        no instance, for the scene's part of a batch whose movers were traced apart;
        walk=False: the instances without their grid (an empty one in its place), for a batch
        that reads its movers from an origin map."""
        if movers and walk:
            grid = self.tiled()
        else:
            if self._no_grid is None:       # made once: these queries come a chunk at a time
                self._no_grid = InstanceGrid()
            grid = self._no_grid
        f = grid.frames
        if f is None:       # nothing placed: a grid of no tiles
            f = grid.frames = GridFrames.fit(prototypes.basis, np.zeros(3), np.zeros((0, 3)), 1, 1.0)
        owner = self if movers else grid
        return (grid.box, f.n, f.origin, f.inv_size, f.depth, grid.starts, grid.counts, grid.ids, grid.stamps,
                grid.depth, owner.inv, owner.sign, owner.proto, prototypes.frames, prototypes.n,
                prototypes.tile_base, prototypes.centre, prototypes.box)
