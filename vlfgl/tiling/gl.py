"""Backend "gl": tile lists by GPU rasterisation (moderngl, headless EGL or OSMesa).

Every direction owns an n x n cell of one atlas framebuffer without attachments (one pixel a
tile). Every triangle a point sprite can cover in every direction (nearly all of them) goes
through one compute invocation of tile_in_compute.comp per batch of directions: it places its
corners once and loops over the batch; a footprint of at most 8x8 tiles (VERTEX_TILES, the
masks' limit) is tested there tile by tile and its entries written after one atomic, while a
wider one is listed for the rasteriser. The listed (triangle, direction) footprints are drawn as
point sprites by an indirect draw whose count the compute pass wrote (tile_points.vert, which
still resolves footprints up to vertex_tiles itself), and the fragment stage keeps the tiles the
triangle really overlaps; triangles too large for a point get one covering triangle per
direction (tile_triangles.vert). All of them append to one
stream of 32-bit words, a triangle's header followed by the tile keys of its entries (one
header a compute invocation's batch, one an entry from a fragment), in a buffer sized from the
expected entry count. The host reads the stream back, re-runs the pass with a larger buffer if
it overflowed, and buckets it into CSR lists.

Buffers are created per pass and released at its end, except the dynamic state (corners of the
dynamic meshes, uploaded once; poses, rewritten per update; the entry buffer, reused), which
lives until the field is closed.
"""
from __future__ import annotations

import functools
import re
import time
from importlib import resources
from pathlib import Path

import moderngl
import numba as nb
import numpy as np

from ..frames import GridFrames, project_point
from .context import get_context
from .boxes import BOX_FACES, boxes_per_tile
from .cpu import dynamic_records

MAX_ATLAS = 16384
F32_ERROR = 2.0 ** -24
SLACK_MIN = 1e-3           # tile units: float32 rounding of the projection stays far below this
DIRECTIONS_PER_DRAW = 128  # draws are split so that long builds can show progress
FRAME_BYTES = 64           # one DirectionFrame (4 vec4), the same in std430 and std140
# footprints of up to this many tiles a side are resolved without rasterising (a rasterised draw
# costs llvmpipe more than the exact test of a small footprint's tiles; bench/README.md)
VERTEX_TILES = 8
MASK_SIDE = 8              # tile_common.glsl: a compute invocation keeps a box's tiles in 64 bits
COMPUTE_GROUP = 64         # tile_in_compute.comp's local size
MAX_GROUPS = 65535         # work groups along one dimension of a dispatch (the GL minimum)
WIDE_MAX = 1 << 24         # (triangle, direction) items the list of wide footprints starts with at most
WIDE_COMMAND_STRIDE = 256  # bytes between batches' indirect commands (a storage-buffer offset alignment)


def _glsl_dir() -> Path:
    try:
        root = resources.files("vlfgl.glsl")
        if root.joinpath("tile_append.frag").is_file():
            return Path(str(root))
    except (ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).resolve().parents[2] / "glsl"     # a source checkout


def load_shader(name: str) -> str:
    """Shader source with `#pragma include "file"` lines replaced by that file."""
    folder = _glsl_dir()
    src = (folder / name).read_text()
    return re.sub(r'#pragma include "([^"]+)"', lambda m: (folder / m.group(1)).read_text(), src)


def coverage_strategy(ctx, vertex_tiles: int | None = None) -> str:
    nv = "GL_NV_conservative_raster" in ctx.extensions
    k = VERTEX_TILES if vertex_tiles is None else vertex_tiles
    m = min(k, MASK_SIDE)
    return (f"built by hand: a compute pass places each triangle's corners once per batch of "
            f"directions and tests footprints of up to {m}x{m} tiles exactly; wider ones are "
            "listed and drawn as point sprites (or covering triangles, when wider than the largest "
            "point) over the tile box, each fragment kept by an exact triangle/square overlap test"
            + (" (GL_NV_conservative_raster present, not needed)" if nv else ""))


_programs: dict = {}


def _programs_for(ctx):
    key = id(ctx)
    if key not in _programs:
        frag = load_shader("tile_append.frag")
        _programs[key] = {
            "points": ctx.program(vertex_shader=load_shader("tile_points.vert"), fragment_shader=frag),
            "triangles": ctx.program(vertex_shader=load_shader("tile_triangles.vert"), fragment_shader=frag),
            "in_compute": ctx.compute_shader(load_shader("tile_in_compute.comp")),
        }
    return _programs[key]


CSR_CHUNKS = 4   # at most this many threads bucket the entries (each keeps a count per tile)
ENTRY_TRIANGLE = np.uint32(0x80000000)   # tile_common.glsl: a header word, the triangle's id below
TRIANGLE_MASK = np.uint32(0x7FFFFFFF)


@nb.njit(parallel=True, cache=True)
def _count_stream(words, n_tiles, chunks, cursor, chunk_tri):
    """First pass over the entry stream (headers and keys, tile_common.glsl), in a few chunks,
    each counted by its own thread: per chunk, the entries of every tile and the triangle its
    first keys belong to (the last header before it). Returns the number of entries, or -1 if a
    key lies outside the grid or the stream does not start with a header."""
    W = words.shape[0]
    step = -(-W // chunks)
    bad = 0
    headers = 0
    for c in nb.prange(chunks):
        a = c * step
        b = min(W, (c + 1) * step)
        k = a
        while k > 0 and words[k] & ENTRY_TRIANGLE == 0:
            k -= 1
        chunk_tri[c] = np.int64(words[k] & TRIANGLE_MASK)
        if words[k] & ENTRY_TRIANGLE == 0:
            bad += 1
        for k in range(a, b):
            w = words[k]
            if w & ENTRY_TRIANGLE:
                headers += 1
            elif w < n_tiles:
                cursor[c, w] += 1
            else:
                bad += 1
    if bad:
        return -1
    return W - headers


@nb.njit(parallel=True, cache=True)
def _scatter_stream(words, n_tiles, chunks, cursor, chunk_tri, offsets, ids):
    """Second pass: a counting sort of the entries by tile (a chunk's slots in a tile follow the
    earlier chunks'), each id the triangle of the last header before its key."""
    W = words.shape[0]
    step = -(-W // chunks)
    offsets[0] = 0
    for t in range(n_tiles):
        at = offsets[t]
        for c in range(chunks):
            m = cursor[c, t]
            cursor[c, t] = at      # from counts to each chunk's first slot in the tile
            at += m
        offsets[t + 1] = at
    for c in nb.prange(chunks):
        tri = chunk_tri[c]
        for k in range(c * step, min(W, (c + 1) * step)):
            w = words[k]
            if w & ENTRY_TRIANGLE:
                tri = np.int64(w & TRIANGLE_MASK)
            else:
                ids[cursor[c, w]] = tri
                cursor[c, w] += 1


INSERTION_MAX = 16   # segments up to this long are insertion-sorted, longer ones quicksorted


@nb.njit(parallel=True, cache=True)
def _sort_segments(offsets, ids):
    """Ids ascending within each tile (atomics append in any order; results must not depend on it).
    The compute pass's threads interleave their appends, so a long segment arrives as several
    ascending runs: an insertion sort would take quadratic time there (1 s of a 261k-triangle
    build), a quicksort takes m log m."""
    for t in nb.prange(offsets.shape[0] - 1):
        a = offsets[t]
        b = offsets[t + 1]
        if b - a > INSERTION_MAX:
            ids[a:b].sort()
            continue
        for x in range(a + 1, b):
            v = ids[x]
            y = x
            while y > a and ids[y - 1] > v:
                ids[y] = ids[y - 1]
                y -= 1
            ids[y] = v


def stream_to_csr(words: np.ndarray, n_tiles: int, ascending: bool = True):
    """The tiler's entry stream (uint32 headers and keys) -> CSR lists (offsets, ids), ids
    ascending within a tile if asked (else in the stream's order)."""
    # a chunk's per-tile counts cost 8 bytes a tile: more chunks only where the entries outnumber
    # the tiles, so that the counts never outweigh the entries themselves (a sparse, huge grid)
    chunks = max(1, min(nb.get_num_threads(), CSR_CHUNKS, len(words) // 65536, len(words) // max(n_tiles, 1)))
    offsets = np.zeros(n_tiles + 1, np.int64)
    if len(words) == 0:
        return offsets, np.zeros(0, np.int32)
    cursor = np.zeros((chunks, n_tiles), np.int64)
    chunk_tri = np.empty(chunks, np.int64)
    entries = _count_stream(words, n_tiles, chunks, cursor, chunk_tri)
    if entries < 0:
        raise RuntimeError("the GL tiler's entry stream is malformed (a key outside the grid, or no "
                           "leading triangle header)")
    ids = np.empty(entries, np.int32)
    _scatter_stream(words, n_tiles, chunks, cursor, chunk_tri, offsets, ids)
    if ascending:
        _sort_segments(offsets, ids)
    return offsets, ids


@nb.njit(cache=True)
def _expected_entries_in(tris, basis, centre, origin, inv_size, n, dirs, out):
    """out[t]: the mean over the directions ``dirs`` of the expected number of tiles triangle t
    touches: a convex shape dropped at a random offset on a grid of unit squares touches on
    average the area of its Minkowski sum with a square, area + x-width + y-width + 1 (tiles)."""
    xs = np.empty(3)
    ys = np.empty(3)
    out[:] = 0.0
    for l in dirs:
        for t in range(tris.shape[0]):
            for k in range(3):
                xs[k], ys[k], _ = project_point(basis, centre, origin, inv_size, l, tris[t, k])
            area = 0.5 * abs((xs[1] - xs[0]) * (ys[2] - ys[0]) - (xs[2] - xs[0]) * (ys[1] - ys[0]))
            wx = max(xs[0], max(xs[1], xs[2])) - min(xs[0], min(xs[1], xs[2]))
            wy = max(ys[0], max(ys[1], ys[2])) - min(ys[0], min(ys[1], ys[2]))
            out[t] += min(area + wx + wy + 1.0, float(n * n))
    out /= len(dirs)


def expected_entries(tris: np.ndarray, frames: GridFrames, samples: int = 8) -> np.ndarray:
    """(T,) expected entries of each triangle over all directions, from a few of them: within a
    few percent on the bench scenes, so the entry buffer is sized once instead of guessed."""
    L = len(frames.basis)
    out = np.zeros(len(tris))
    if len(tris) == 0:
        return out
    dirs = np.unique(np.linspace(0, L - 1, min(samples, L)).astype(np.int64))
    _expected_entries_in(tris, frames.basis, frames.centre, frames.origin, frames.inv_size, frames.n, dirs, out)
    return L * out


def _with_context_current(method):
    """Run a GL method with this tiler's context current: another GL user in the process
    (pyrender, a window) may have made its own current, or torn its display down, since.
    Re-entrant: a nested call must not end the outer one's currency on its way out."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        if self._current_depth:
            return method(self, *args, **kwargs)
        with self.ctx:
            self._current_depth += 1
            try:
                return method(self, *args, **kwargs)
            finally:
                self._current_depth -= 1
    return wrapper


class GLTiler:
    """Rasterise triangles into the tile grids of all directions."""

    def __init__(self, context: str | None = None, initial_capacity: int | None = None,
                 max_point_side: int | None = None, vertex_tiles: int = VERTEX_TILES):
        self._current_depth = 0
        self.ctx, self.context_path = get_context(context)
        self.renderer = self.ctx.info.get("GL_RENDERER")
        with self.ctx:       # another GL user may have made its own context current since
            self.programs = _programs_for(self.ctx)
        # directions per compute dispatch: the size of its uniform block of frames, read from the
        # linked program so that the shader's BATCH_DIRECTIONS is the only definition
        self.batch_directions = self.programs["in_compute"]["BatchFrames"].size // FRAME_BYTES
        self.max_point_side = int(max_point_side or min(255, int(self.ctx.info.get("GL_POINT_SIZE_RANGE", (1, 255))[1])))
        self.initial_capacity = initial_capacity
        # footprints up to this many tiles a side are resolved without rasterising (0: never)
        self.vertex_tiles = int(vertex_tiles)
        self.reruns = 0
        self.last = {}
        self._dyn = None
        self._box_pool = None     # tile_boxes' GL objects, kept from update to update

    # -- the Tiler protocol (tiling/__init__.py) --------------------------------------------------
    @_with_context_current
    def tile(self, tris, frames: GridFrames, what="static", progress=False, ascending=True):
        """CSR lists (offsets, ids) of the triangles over every direction's tiles. ascending=False
        leaves the ids of a tile in the order they were appended (any order), for a caller that
        orders each tile itself: the compute pass's threads interleave their appends, so sorting
        them back costs a sizeable part of a build."""
        return self._tile_triangles(tris, frames, what, progress, ascending, pool=None)

    def _tile_triangles(self, tris, frames, what, progress, ascending, pool):
        """tile's pass; with a ``pool`` the triangles are uploaded into its buffers and every GL
        object stays there for the next pass (tile_boxes: the same few boxes every update),
        without one they are released at the end."""
        rel = np.ascontiguousarray(tris.reshape(-1, 9) - np.tile(frames.centre, 3), np.float32)
        pose_of = np.zeros(len(tris), np.uint32)
        poses = np.eye(4, dtype=np.float32)[None]
        radius = float(np.abs(tris.reshape(-1, 3) - frames.centre).max()) if len(tris) else 0.0
        diam = _diameters(tris)
        if pool is None:
            buffers = self._upload(rel, pose_of)
        else:
            buffers = {"corners": pool.buffer("upload_corners", rel.tobytes() or b"\0" * 16),
                       "pose_of": pool.buffer("upload_pose_of", pose_of.tobytes() or b"\0" * 16)}
        try:
            return self._tile_pass(buffers, poses, frames, diam, radius, progress, what,
                                   expected_entries(tris, frames), pool=pool, ascending=ascending)
        finally:
            if pool is None:
                for b in buffers.values():
                    b.release()

    @_with_context_current
    def tile_dynamic(self, meshes, frames: GridFrames, world=None, ascending=True):
        """Dynamic meshes (a Scene's, or a list of (mesh id, MeshRecord)): corners uploaded
        once, only poses change between updates. ascending=False: a tile's ids in append order
        (see tile)."""
        recs = dynamic_records(meshes)
        layout = tuple((i, id(m.vertices), id(m.faces)) for i, m in recs)
        if self._dyn is None or self._dyn["layout"] != layout:
            self.release_dynamic()
            local = np.concatenate([m.vertices[m.faces].reshape(-1, 9) for _, m in recs])
            pose_of = np.concatenate([np.full(len(m.faces), k, np.uint32) for k, (_, m) in enumerate(recs)])
            local_diam = np.concatenate([_diameters(m.vertices[m.faces]) for _, m in recs])
            local_radius = np.concatenate([np.full(len(m.faces), np.abs(m.vertices).max() if len(m.faces) else 0.0)
                                           for _, m in recs])
            self._dyn = {"layout": layout, "buffers": self._upload(local.astype(np.float32), pose_of),
                         "pose_of": pose_of, "local_diam": local_diam, "local_radius": local_radius,
                         "pool": _Pool(self.ctx)}
        dyn = self._dyn
        poses64 = np.stack([m.pose for _, m in recs])
        poses64[:, :3, 3] -= frames.centre
        gain = np.array([np.linalg.norm(p[:3, :3], 2) for p in poses64])
        diam = dyn["local_diam"] * gain[dyn["pose_of"]]
        if world is None:      # the world triangles bound float32 error and size the pass
            world = np.concatenate([m.world_triangles() for _, m in recs])
        radius = float(max(np.abs(world.reshape(-1, 3) - frames.centre).max(),
                           (dyn["local_radius"] * gain[dyn["pose_of"]]).max()))
        # column-major for GLSL's mat4
        poses32 = np.ascontiguousarray(poses64.transpose(0, 2, 1), np.float32)
        # sized afresh each update: movers that spread out need more room than the last pass had
        # (sizing from the last count alone re-ran about one update in eight of 8 random movers)
        return self._tile_pass(dyn["buffers"], poses32, frames, diam, radius, False, "dynamic",
                               expected_entries(world, frames), pool=dyn["pool"], ascending=ascending)

    @_with_context_current
    def tile_boxes(self, corners, frames: GridFrames):
        """CSR lists of posed boxes (corners (K, 8, 3)): each box's 12 triangles rasterised
        like any others (left in the order they were appended), then each box listed once,
        ascending, in every tile they reach. The pass's GL objects are kept for the next
        update's boxes: the pass is small, and creating and releasing them would be a fixed
        cost of every update."""
        corners = np.asarray(corners, np.float64)
        tris = np.ascontiguousarray(corners[:, BOX_FACES].reshape(-1, 3, 3))
        if self._box_pool is None:
            self._box_pool = _Pool(self.ctx)
        offsets, ids = self._tile_triangles(tris, frames, "instances", False, False, pool=self._box_pool)
        return boxes_per_tile(offsets, ids, len(BOX_FACES))

    @_with_context_current
    def release_dynamic(self):
        if self._dyn is not None:
            for b in self._dyn["buffers"].values():
                b.release()
            self._dyn["pool"].release()
            self._dyn = None

    @_with_context_current
    def release_boxes(self):
        if self._box_pool is not None:
            self._box_pool.release()
            self._box_pool = None

    def close(self):
        self.release_dynamic()
        self.release_boxes()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def stats(self) -> dict:
        return {"gl_renderer": self.renderer, "context": self.context_path, "gl_reruns": self.reruns,
                "gl_last_pass": dict(self.last)}

    # -- internals -----------------------------------------------------------------------------
    def _upload(self, corners32: np.ndarray, pose_of: np.ndarray) -> dict:
        ctx = self.ctx
        return {"corners": ctx.buffer(corners32.tobytes() or b"\0" * 16),
                "pose_of": ctx.buffer(pose_of.astype(np.uint32).tobytes() or b"\0" * 16)}

    def _frames_block(self, frames: GridFrames, radius: float) -> np.ndarray:
        L = len(frames.basis)
        block = np.zeros((L, 4, 4), np.float32)
        block[:, 0, :3] = frames.basis[:, 0]
        block[:, 1, :3] = frames.basis[:, 1]
        block[:, 2, :2] = frames.origin
        block[:, 2, 2:] = frames.inv_size
        # float32 error of a projected corner, in tile units: a few roundings of numbers as large
        # as the scene's radius, scaled by tiles per world unit
        slack = SLACK_MIN + 64.0 * F32_ERROR * (radius + np.abs(frames.origin)) * frames.inv_size
        block[:, 3, :2] = slack
        return block

    def _tile_pass(self, buffers, poses32, frames, diam, radius, progress, what, expected, pool=None,
                   ascending=True):
        """One tiling pass; ``pool`` keeps its GL objects for the next pass (dynamic updates),
        without one they are released at the end."""
        own = pool is None
        pool = _Pool(self.ctx) if own else pool
        try:
            return self._tile_pass_in(pool, buffers, poses32, frames, diam, radius, progress, what, expected,
                                      ascending)
        finally:
            if own:
                pool.release()

    def _tile_pass_in(self, pool, buffers, poses32, frames, diam, radius, progress, what, expected, ascending):
        ctx = self.ctx
        n = frames.n
        L = len(frames.basis)
        T = len(diam)
        n_tiles = frames.n_tiles
        if T == 0:
            return np.zeros(n_tiles + 1, np.int64), np.zeros(0, np.int32)
        t0 = time.perf_counter()
        block = self._frames_block(frames, radius)
        # widest footprint of each triangle over all directions, in tiles
        side = diam * float(frames.inv_size.max()) + 2.0 * float(block[:, 3, :2].max()) + 2.0
        # a point sprite can cover it in every direction: the compute dispatch, which resolves
        # the footprints of up to mask_tiles a side (its masks hold at most 8x8) and lists the
        # wider ones for the points' draw; the others (huge triangles) get covering triangles
        mask_tiles = min(self.vertex_tiles, MASK_SIDE)
        in_compute = side <= self.max_point_side
        may_list = in_compute & (side > mask_tiles)      # may have a footprint too wide for a mask
        draw_listed = bool(may_list.any())
        sel_compute = np.flatnonzero(in_compute).astype(np.uint32)
        sel_tris = np.flatnonzero(~in_compute).astype(np.uint32)

        cols = max(1, min(L, MAX_ATLAS // n))
        rows = max(1, min(-(-L // cols), MAX_ATLAS // n))
        per_draw = min(cols * rows, DIRECTIONS_PER_DRAW if progress else cols * rows)
        rows_used = -(-min(per_draw, L) // cols)
        atlas = (cols * n, rows_used * n)

        # room for the entry stream, in words: the expected entries with a margin for the slack,
        # plus their headers (one per compute triangle and dispatch, one per entry of the
        # rasterised triangles), and at least the last pass's count in this pool; an overflow is
        # still caught and re-run below
        batches = [(base, min(per_draw, L - base)) for base in range(0, L, per_draw)]
        dispatches = sum(-(-count // self.batch_directions) for _, count in batches)
        guess = (1.2 * float(expected.sum()) + len(sel_compute) * dispatches
                 + 1.2 * float(expected[may_list | ~in_compute].sum()))
        guess = max(guess, 1.1 * pool.last_appended)
        capacity = int(self.initial_capacity or max(1 << 16, guess))
        # padded by a batch, so that every batch's uniform range is a whole block
        frames_buf = pool.buffer("frames", block.tobytes() + bytes(self.batch_directions * FRAME_BYTES))
        poses_buf = pool.buffer("poses", poses32.tobytes())
        sel_t = pool.buffer("triangles", sel_tris.tobytes())
        sel_c = pool.buffer("in_compute", sel_compute.tobytes())
        counter = pool.buffer("counter", reserve=4)
        fbo = pool.framebuffer(atlas)
        vaos = pool.vertex_arrays(self.programs)
        # the list of wide footprints holds one batch's at a time: at most every listable
        # triangle in every direction of the batch (capped; an overflow re-runs with room)
        listed_max = int(np.count_nonzero(may_list)) * min(per_draw, L)
        wide_capacity = max(1, min(listed_max, WIDE_MAX))
        # per batch an indirect draw command (count, instances, first, base instance) whose count
        # the compute pass raises; one per WIDE_COMMAND_STRIDE bytes (storage-buffer offsets
        # must be aligned)
        commands_init = np.zeros((len(batches), WIDE_COMMAND_STRIDE // 4), np.uint32)
        commands_init[:, 1] = 1
        bar = None
        try:
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=L, desc=f"gl tiling ({what})", unit="dir", leave=False)
            while True:
                entries_buf = pool.buffer("entries", reserve=capacity * 4)
                wide_buf = pool.buffer("wide", reserve=wide_capacity * 8)
                commands = pool.buffer("commands", commands_init.tobytes())
                counter.write(np.zeros(1, np.uint32).tobytes())
                buffers["corners"].bind_to_storage_buffer(0)
                frames_buf.bind_to_storage_buffer(1)
                poses_buf.bind_to_storage_buffer(2)
                buffers["pose_of"].bind_to_storage_buffer(3)
                counter.bind_to_storage_buffer(5)
                entries_buf.bind_to_storage_buffer(6)
                wide_buf.bind_to_storage_buffer(8)
                fbo.use()
                ctx.viewport = (0, 0) + atlas
                ctx.enable_only(moderngl.PROGRAM_POINT_SIZE)   # the vertex stage sizes points
                for p in self.programs.values():
                    _set_uniforms(p, n=n, atlas_cols=cols, atlas_px=atlas, capacity=capacity,
                                  vertex_tiles=self.vertex_tiles, mask_tiles=mask_tiles,
                                  wide_capacity=wide_capacity)
                for batch, (base, count) in enumerate(batches):
                    if len(sel_compute):
                        commands.bind_to_storage_buffer(7, offset=batch * WIDE_COMMAND_STRIDE, size=16)
                        self._dispatch_in_compute(sel_c, len(sel_compute), frames_buf, base, count)
                    for p in self.programs.values():
                        _set_uniforms(p, dir_base=base)
                    if draw_listed:
                        # the list and its count, written by the dispatch, feed this draw
                        ctx.memory_barrier()
                        vaos["points"].render_indirect(commands, moderngl.POINTS, count=1,
                                                       first=batch * WIDE_COMMAND_STRIDE // 16)
                    if len(sel_tris):
                        sel_t.bind_to_storage_buffer(4)
                        vaos["triangles"].render(moderngl.TRIANGLES, vertices=3 * len(sel_tris), instances=count)
                    if bar is not None:
                        ctx.finish()
                        bar.update(count)
                ctx.memory_barrier()
                appended = int(np.frombuffer(counter.read(), np.uint32)[0])
                listed = int(np.frombuffer(commands.read(), np.uint32).reshape(len(batches), -1)[:, 0].max())
                if appended <= capacity and listed <= wide_capacity:
                    break
                # overflow: the counters kept counting past the ends; re-run with room for all
                self.reruns += 1
                capacity = max(capacity, int(appended * 1.05) + 1024)
                wide_capacity = max(wide_capacity, int(listed * 1.05) + 1024)
                if bar is not None:
                    bar.reset()
            t1 = time.perf_counter()
            words = np.empty(appended, np.uint32)
            entries_buf.read_into(words, size=appended * 4)
            t_read = time.perf_counter()
            offsets, ids = stream_to_csr(words, n_tiles, ascending)
            del words
            t2 = time.perf_counter()
        finally:
            if bar is not None:
                bar.close()
        pool.last_appended = appended
        self.last = {"what": what, "triangles": T, "directions": L, "entries": int(len(ids)),
                     "stream_words": appended,
                     "vertex_tiles": self.vertex_tiles,
                     "compute_triangles": int(len(sel_compute)), "point_footprints": listed,
                     "covering_triangles": int(len(sel_tris)),
                     "raster_seconds": t1 - t0, "readback_seconds": t_read - t1, "csr_seconds": t2 - t_read,
                     "tri_dirs_per_second": T * L / (t1 - t0) if t1 > t0 else None,
                     "capacity_words": capacity}
        return offsets, ids

    def _dispatch_in_compute(self, selected, n_triangles, frames_buf, base, count):
        """The compute pass over the first n_triangles of ``selected`` (the pooled buffer may be
        longer) for directions base .. base + count, a uniform block of frames at a time."""
        program = self.programs["in_compute"]
        selected.bind_to_storage_buffer(4)
        groups = -(-n_triangles // COMPUTE_GROUP)
        gx = min(groups, MAX_GROUPS)
        gy = -(-groups // gx)
        step = self.batch_directions
        for first in range(base, base + count, step):
            _set_uniforms(program, dir_base=first, dir_count=min(step, base + count - first),
                          selected_count=n_triangles)
            frames_buf.bind_to_uniform_block(0, offset=first * FRAME_BYTES, size=step * FRAME_BYTES)
            program.run(gx, gy, 1)


class _Pool:
    """The GL objects of tiling passes: buffers grown on demand and reused, one framebuffer per
    atlas size, one vertex array per program. Released together."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.buffers = {}
        self.fbo = None
        self.vaos = None
        self.last_appended = 0

    def buffer(self, name, data: bytes | None = None, reserve: int = 0):
        need = max(len(data) if data is not None else reserve, 16)
        buf = self.buffers.get(name)
        if buf is None or buf.size < need:
            if buf is not None:
                buf.release()
            # a little headroom, so that a mover's slowly varying needs do not reallocate
            buf = self.ctx.buffer(reserve=int(need * 1.25) if buf is not None else need)
            self.buffers[name] = buf
        if data:
            buf.write(data)
        return buf

    def framebuffer(self, size):
        if self.fbo is None or tuple(self.fbo.size) != tuple(size):
            if self.fbo is not None:
                self.fbo.release()
            self.fbo = self.ctx.empty_framebuffer(size)
        return self.fbo

    def vertex_arrays(self, programs):
        """Both draws pull everything from storage buffers: vertex arrays without attributes."""
        if self.vaos is None:
            self.vaos = {"points": self.ctx.vertex_array(programs["points"], []),
                         "triangles": self.ctx.vertex_array(programs["triangles"], [])}
        return self.vaos

    def release_vertex_arrays(self):
        for v in (self.vaos or {}).values():
            v.release()
        self.vaos = None

    def release(self):
        for b in self.buffers.values():
            b.release()
        self.buffers.clear()
        self.release_vertex_arrays()
        if self.fbo is not None:
            self.fbo.release()
            self.fbo = None


def _set_uniforms(program, **values) -> None:
    """Set the uniforms a program uses (the GLSL compiler drops the ones a stage never reads)."""
    for name, value in values.items():
        if name in program:
            program[name].value = value


def _diameters(tris: np.ndarray) -> np.ndarray:
    """Longest edge of each triangle (an upper bound on its projected extent)."""
    if len(tris) == 0:
        return np.zeros(0)
    e = np.stack([tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 1], tris[:, 0] - tris[:, 2]], 1)
    return np.linalg.norm(e, axis=2).max(axis=1)
