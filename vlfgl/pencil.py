"""Pencil fields: tile lists around one point, for the rays that all pass through it.

A camera's rays all leave the eye, and every shadow ray of a point light ends at the light. A
stored direction is parallel to none of them, so through the field each walks several tiles of
grids built for parallel beams. A pencil is the same machinery with a perspective instead of a
parallel projection: around its centre c the directions are cut into cells (one face framing a
camera's view, or the six faces of a cube map around a point light), each cell lists every
triangle seen through it, ordered by how near it can be along the cell's directions, and a ray
from c reads the one cell its direction falls in, nearest entry first, until the next entry
begins beyond its best hit.

Building (both backends): each triangle is put into every face's frame (rows e1, e2, e3 about
c), clipped to the half-space z >= delta in front of the face, projected (u, v) = (x, y) / z
onto the face's plane, clipped to the face's window widened by half a cell, and fanned into
triangles in cell units; the tiler (GPU rasterisation or the CPU scan-line fill, the same as
the field's, through one orthographic grid that holds the faces side by side with a spare
column and row between them) lists the cells each projected triangle meets. Then, in float64
on the CPU, each (cell, triangle) entry gets its depth bound, entries that cannot be hit
through their cell are dropped, and each cell is sorted by (bound, triangle) with duplicates
(a triangle fanned into pieces) removed.

Exactness. A ray from c with direction d hits triangle T at p = c + t d. (1) Its cell lists T:
in the face the ray belongs to, p's image is the image of d; p lies in front of the face at z
>= delta (every point of the face's pyramid nearer than delta in depth lies within delta
sqrt(1 + U^2 + V^2) of c, U, V the window's largest |u|, |v|; delta is half of a lower bound
of T's distance over that, so no point of T lies there), so p is in T's clipped, projected
polygon, which the tiler lists in every cell it comes within LIST_EPS cell units of (the GL
tiler's float32 slack more). The ray's own u, v and the projection round far below that margin
while T stays further than NEAR x the coordinates' size from c; a triangle that does not is
listed in every cell of every face (bound 0). (2) The bound is below p's depth z = t (e3.d):
z is linear over T, so its corners' least z bounds it, and so does delta; and along a direction
D = u e1 + v e2 + e3 of the cell, T's plane n.(x - c) = h lies at depth h / (n.D), n.D being
affine in (u, v): over the cell (widened by CELL_MARGIN) it is at most its largest value at a
corner, which, raised by the normal's and h's rounding (a triangle whose normal or h is
ill-conditioned takes the corner bound alone), bounds z from below; where that largest value is
not positive the plane is behind every direction of the cell and the entry is dropped. Bounds
are deflated by DEPTH_SLACK of themselves and of the coordinates. So the search may stop at the
first entry whose bound exceeds t (e3.d) of the best hit.

Movers. Rigid movers held as instances are searched first, through the field's origin map and
movers' pencils around c (origin_map.py, mover_pencils.py), and their hit cuts the window the
pencil's lists are searched over; a ray that meets the box of a mover with no pencil around c
(c inside or beside the box) is left to the field's own walk, as is a ray outside a camera
pencil's window. The meshes the field re-tiles (deforming ones) are tiled into the pencil's
dynamic lists at the first query after the field's generation GV has moved on, each written
cell stamped V = GV; a cell whose stamp is older is passed over without a look at its stale
entries.
"""
from __future__ import annotations

import time
import weakref

import numba as nb
import numpy as np

from .camera import Camera, OrthographicCamera
from ._validate import _window_chunk, _window_raw, as_int_in_range, as_numeric_rows, rays_from_one_point
from .frames import GridFrames
from .geometry import bounding_sphere, edges_and_normal
from .lists import stamp_lists
from .mover_pencils import N_FRAME, PencilScratch
from .pencil_cells import PencilDynamic, PencilLists
from .hits import RayHits
from .traversal import Answers, trace_pencil

NEAR = 1e-5            # a triangle nearer c than this x (its and c's largest |coordinate|) is everywhere
CELL_MARGIN = 1e-7     # cell units: the plane bound's cells are widened by this much
NORMAL_ERROR = 1e-8    # the unit normal's and h's rounding, relative, for a well-shaped triangle
# the plane bound applies to a triangle whose normal is well defined (the cross product of its
# edges no shorter than SHAPE_MIN times its longer edge squared) and whose plane is not seen
# edge-on (h no smaller than SHAPE_MIN times its reach)
SHAPE_MIN = 1e-6
COORD_ROUNDING = 4e-12  # a difference of coordinates rounds by at most this x their largest |value|
DEPTH_SLACK = 1e-9     # depth bounds are deflated by this much of themselves ...
DEPTH_SLACK_ABS = 1e-12    # ... and by this much of the coordinates' largest |value|
CLIP_BEYOND = 0.5      # cell units: projected polygons are clipped to the window widened by this
MAX_POLY = 12          # vertices a clipped polygon can have (3, +1 at the near plane, +4 at the window)
TRI_BLOCK = 256        # triangles a parallel iteration projects (sharing its polygon scratch)
CUBE_RESOLUTION = 128  # cells a side of each cube face by default
FRUSTUM_PIXELS = 4     # a camera pencil's cells span about this many pixels a side by default
MAX_CELLS = 1 << 24    # cells a pencil may have in all
ATLAS_COLUMNS = 3      # the faces sit in the tiler's grid 3 a row (a cube: 3 x 2)


def cube_faces() -> np.ndarray:
    """(6, 3, 3) rows e1, e2, e3 of the cube map's faces: face 2a + s looks along (-1)^s axis a,
    (u, v) = the other two axes in order over |d_a| (origin_map.ray_cell's numbering), so that
    a ray's face and cell come from its components without rounding past the face's edge."""
    faces = np.zeros((6, 3, 3))
    for f in range(6):
        a, sign = f >> 1, (1.0 if f & 1 == 0 else -1.0)
        b, c = (1 if a == 0 else 0), (1 if a == 2 else 2)
        faces[f, 0, b] = 1.0
        faces[f, 1, c] = 1.0
        faces[f, 2, a] = sign
    return faces


# -- building -------------------------------------------------------------------------------------
@nb.njit(cache=True, inline="always")
def _plane(tris, t, c, size):
    """(well shaped, unit normal oriented away from c, h = its plane's distance from c, reach: a
    bound of |p - c| over the triangle)."""
    u0, u1, u2, v0, v1, v2, nx, ny, nz = edges_and_normal(tris, t)
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    q0, q1, q2 = tris[t, 0, 0] - c[0], tris[t, 0, 1] - c[1], tris[t, 0, 2] - c[2]
    reach = np.sqrt(q0 * q0 + q1 * q1 + q2 * q2) + np.sqrt(u0 * u0 + u1 * u1 + u2 * u2) \
        + np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if not nn > SHAPE_MIN * max(u0 * u0 + u1 * u1 + u2 * u2, v0 * v0 + v1 * v1 + v2 * v2):
        return False, 0.0, 0.0, 0.0, 0.0, reach
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    h = nx * q0 + ny * q1 + nz * q2
    if h < 0.0:
        nx, ny, nz, h = -nx, -ny, -nz, -h
    return h > SHAPE_MIN * reach + COORD_ROUNDING * size, nx, ny, nz, h, reach


# columns of a triangle's row in info (_prepare): the lower bound of its distance from c (<= 0:
# it is listed everywhere), its and c's largest |coordinate|, its unit normal (oriented away
# from c) and h less their rounding when the plane bound applies (else h_lo = 0)
I_DIST, I_SIZE, I_NX, I_NY, I_NZ, I_HLO = 0, 1, 2, 3, 4, 5
N_INFO = 6


@nb.njit(parallel=True, cache=True)
def _prepare(tris, c, faces, info, z_min):
    """info[t]: what every face and cell of the build asks of triangle t (I_* columns);
    z_min[t, f]: its corners' least depth in face f."""
    for t in nb.prange(tris.shape[0]):
        for f in range(faces.shape[0]):
            z = np.inf
            for k in range(3):
                q0, q1, q2 = tris[t, k, 0] - c[0], tris[t, k, 1] - c[1], tris[t, k, 2] - c[2]
                z = min(z, faces[f, 2, 0] * q0 + faces[f, 2, 1] * q1 + faces[f, 2, 2] * q2)
            z_min[t, f] = z
        # lower bounds of the distance from c: the bounding sphere's about the centroid, and
        # (well shaped) the plane's, less their rounding
        size, m0, m1, m2, r2 = bounding_sphere(tris, t, c[0], c[1], c[2])
        dist = np.sqrt((m0 - c[0]) ** 2 + (m1 - c[1]) ** 2 + (m2 - c[2]) ** 2) - np.sqrt(r2) - COORD_ROUNDING * size
        ok, nx, ny, nz, h, reach = _plane(tris, t, c, size)
        h_lo = h - NORMAL_ERROR * reach - COORD_ROUNDING * size
        if ok:
            dist = max(dist, h_lo)
        info[t, I_DIST] = dist if dist > NEAR * size else 0.0
        info[t, I_SIZE] = size
        if ok and h_lo > 0.0:
            info[t, I_NX], info[t, I_NY], info[t, I_NZ], info[t, I_HLO] = nx, ny, nz, h_lo
        else:
            info[t, I_NX] = info[t, I_NY] = info[t, I_NZ] = info[t, I_HLO] = 0.0


@nb.njit(cache=True, inline="always")
def _clip(px, py, pz, n, axis, bound, keep_above, qx, qy, qz):
    """Sutherland-Hodgman: the polygon (px, py, pz)[:n] cut to coordinate ``axis`` >= bound
    (keep_above) or <= bound, into q; returns its vertex count."""
    m = 0
    for k in range(n):
        k1 = k + 1 if k + 1 < n else 0
        a = (px[k] if axis == 0 else (py[k] if axis == 1 else pz[k])) - bound
        b = (px[k1] if axis == 0 else (py[k1] if axis == 1 else pz[k1])) - bound
        if not keep_above:
            a, b = -a, -b
        if a >= 0.0:
            qx[m], qy[m], qz[m] = px[k], py[k], pz[k]
            m += 1
        if (a >= 0.0) != (b >= 0.0):
            w = a / (a - b)
            qx[m] = px[k] + w * (px[k1] - px[k])
            qy[m] = py[k] + w * (py[k1] - py[k])
            qz[m] = pz[k] + w * (pz[k1] - pz[k])
            m += 1
    return m


@nb.njit(cache=True)
def _face_polygon(tris, t, c, faces, win, f, nx, ny, delta, everywhere, px, py, pz, qx, qy, qz):
    """Triangle t seen in face f: its part in front (z >= delta), projected and in cell units of
    the face, clipped to the window widened by CLIP_BEYOND; returns the vertex count (in p)."""
    lo_x, hi_x = -CLIP_BEYOND, nx + CLIP_BEYOND
    lo_y, hi_y = -CLIP_BEYOND, ny + CLIP_BEYOND
    if everywhere:
        px[0], py[0], px[1], py[1] = lo_x, lo_y, hi_x, lo_y
        px[2], py[2], px[3], py[3] = hi_x, hi_y, lo_x, hi_y
        for k in range(4):
            pz[k] = 0.0
        return 4
    front = 0
    for k in range(3):
        q0, q1, q2 = tris[t, k, 0] - c[0], tris[t, k, 1] - c[1], tris[t, k, 2] - c[2]
        px[k] = faces[f, 0, 0] * q0 + faces[f, 0, 1] * q1 + faces[f, 0, 2] * q2
        py[k] = faces[f, 1, 0] * q0 + faces[f, 1, 1] * q1 + faces[f, 1, 2] * q2
        pz[k] = faces[f, 2, 0] * q0 + faces[f, 2, 1] * q1 + faces[f, 2, 2] * q2
        if pz[k] >= delta:
            front += 1
    if front == 0:
        return 0
    n = 3
    if front < 3:
        n = _clip(px, py, pz, n, 2, delta, True, qx, qy, qz)
        for k in range(n):
            px[k], py[k], pz[k] = qx[k], qy[k], qz[k]
    u0, v0, su, sv = win[f, 0], win[f, 1], win[f, 2], win[f, 3]
    inside = True
    for k in range(n):
        px[k] = (px[k] / pz[k] - u0) * su
        py[k] = (py[k] / pz[k] - v0) * sv
        pz[k] = 0.0
        inside = inside and px[k] >= lo_x and px[k] <= hi_x and py[k] >= lo_y and py[k] <= hi_y
    if inside:
        return n
    for axis in range(2):
        for side in range(2):
            bound = (lo_x if side == 0 else hi_x) if axis == 0 else (lo_y if side == 0 else hi_y)
            n = _clip(px, py, pz, n, axis, bound, side == 0, qx, qy, qz)
            for k in range(n):
                px[k], py[k], pz[k] = qx[k], qy[k], qz[k]
            if n < 3:
                return 0
    return n


@nb.njit(parallel=True, cache=True)
def _project(tris, c, info, faces, win, nx, ny, reach_uv, counts, first, fill, out, src):
    """Count (fill False: counts[t] = the fan triangles of triangle t over all faces) or write
    (out[first[t]:], src = t) the projected triangles, in the tiler's cell units: face f's
    cells at columns (f % ATLAS_COLUMNS) (nx + 1) and rows (f // ATLAS_COLUMNS) (ny + 1)."""
    T = tris.shape[0]
    F = faces.shape[0]
    for blk in nb.prange((T + TRI_BLOCK - 1) // TRI_BLOCK):
        px = np.empty(MAX_POLY)
        py = np.empty(MAX_POLY)
        pz = np.empty(MAX_POLY)
        qx = np.empty(MAX_POLY)
        qy = np.empty(MAX_POLY)
        qz = np.empty(MAX_POLY)
        for t in range(blk * TRI_BLOCK, min(T, (blk + 1) * TRI_BLOCK)):
            dist = info[t, I_DIST]
            everywhere = dist == 0.0
            delta = 0.5 * dist / reach_uv
            k = first[t]
            total = 0
            for f in range(F):
                n = _face_polygon(tris, t, c, faces, win, f, nx, ny, delta, everywhere, px, py, pz, qx, qy, qz)
                if n < 3:
                    continue
                total += n - 2
                if fill:
                    ox = (f % ATLAS_COLUMNS) * (nx + 1)
                    oy = (f // ATLAS_COLUMNS) * (ny + 1)
                    for a in range(1, n - 1):
                        for v in range(3):
                            p = 0 if v == 0 else a + v - 1
                            out[k, v, 0] = px[p] + ox
                            out[k, v, 1] = py[p] + oy
                            out[k, v, 2] = 0.0
                        src[k] = t
                        k += 1
            if not fill:
                counts[t] = total


@nb.njit(cache=True, inline="always")
def _entry_bound(t, info, z_min, faces, f, u_lo, u_hi, v_lo, v_hi, d_hi, reach_uv):
    """The depth bound of triangle t through the cell [u_lo, u_hi] x [v_lo, v_hi] of face f,
    whose directions D have |D| <= d_hi (the module's docstring), or -1 when it cannot be hit
    through that cell."""
    dist = info[t, I_DIST]
    if dist == 0.0:
        return 0.0
    bound = max(0.5 * dist / reach_uv, z_min[t, f])
    h_lo = info[t, I_HLO]
    if h_lo > 0.0:
        nx, ny, nz = info[t, I_NX], info[t, I_NY], info[t, I_NZ]
        a = nx * faces[f, 0, 0] + ny * faces[f, 0, 1] + nz * faces[f, 0, 2]
        b = nx * faces[f, 1, 0] + ny * faces[f, 1, 1] + nz * faces[f, 1, 2]
        e = nx * faces[f, 2, 0] + ny * faces[f, 2, 1] + nz * faces[f, 2, 2]
        # n.D is affine in (u, v): largest at a corner of the cell
        w_hi = max(a * u_lo, a * u_hi) + max(b * v_lo, b * v_hi) + e + NORMAL_ERROR * d_hi
        if not w_hi > 0.0:
            return -1.0            # the plane lies behind every direction of the cell
        bound = max(bound, h_lo / w_hi)
    return max(bound * (1.0 - DEPTH_SLACK) - DEPTH_SLACK_ABS * info[t, I_SIZE], 0.0)


SHELL_GAPS = np.array([701, 301, 132, 57, 23, 10, 4, 1], np.int64)    # Ciura's


@nb.njit(cache=True, inline="always")
def _sort_entries(depth, tri, a, b):
    """Sort entries [a, b) by (depth bound, triangle) in place: a Shell sort, which needs no
    scratch (most lists are short, a few run to hundreds)."""
    for g in SHELL_GAPS:
        if g >= b - a:
            continue
        for p in range(a + g, b):
            kd, kt = depth[p], tri[p]
            q = p
            while q - g >= a and (depth[q - g] > kd or (depth[q - g] == kd and tri[q - g] > kt)):
                depth[q] = depth[q - g]
                tri[q] = tri[q - g]
                q -= g
            depth[q] = kd
            tri[q] = kt


@nb.njit(parallel=True, cache=True)
def _refine(offsets, ids, src, info, z_min, faces, win, nx, ny, atlas_n, reach_uv, depth, tri, kept):
    """Per cell of the tiler's grid that belongs to a face: its entries' source triangles and
    depth bounds in place (depth, tri, aligned with ids), sorted by (bound, triangle), without
    duplicates or entries that cannot be hit; kept[cell] = how many (cells numbered face by
    face, row by row)."""
    F = faces.shape[0]
    for row in nb.prange(atlas_n):
        fy, j = row // (ny + 1), row % (ny + 1)
        for col in range(atlas_n):
            fx, i = col // (nx + 1), col % (nx + 1)
            f = fy * ATLAS_COLUMNS + fx
            if i >= nx or j >= ny or fx >= ATLAS_COLUMNS or f >= F:
                continue
            tile = row * atlas_n + col
            a, b = offsets[tile], offsets[tile + 1]
            if a == b:
                kept[(f * ny + j) * nx + i] = 0
                continue
            # the cell, widened; |D| is convex, so largest at a corner too
            u_lo = win[f, 0] + (i - CELL_MARGIN) / win[f, 2]
            u_hi = win[f, 0] + (i + 1.0 + CELL_MARGIN) / win[f, 2]
            v_lo = win[f, 1] + (j - CELL_MARGIN) / win[f, 3]
            v_hi = win[f, 1] + (j + 1.0 + CELL_MARGIN) / win[f, 3]
            um = max(abs(u_lo), abs(u_hi))
            vm = max(abs(v_lo), abs(v_hi))
            d_hi = np.sqrt(um * um + vm * vm + 1.0)
            m = 0
            for e in range(a, b):
                t = src[ids[e]]
                bound = _entry_bound(t, info, z_min, faces, f, u_lo, u_hi, v_lo, v_hi, d_hi, reach_uv)
                if bound >= 0.0:
                    depth[a + m] = bound
                    tri[a + m] = t
                    m += 1
            _sort_entries(depth, tri, a, a + m)
            u = 0
            for p in range(a, a + m):
                if u > 0 and tri[a + u - 1] == tri[p]:
                    continue        # a triangle fanned into pieces: the same bound, adjacent
                depth[a + u] = depth[p]
                tri[a + u] = tri[p]
                u += 1
            kept[(f * ny + j) * nx + i] = u


@nb.njit(parallel=True, cache=True)
def _compact(offsets, depth, tri, nx, ny, atlas_n, start, tris, c, out_depth, out_tri, out_q):
    """The kept entries of every face cell, in the pencil's own CSR (start), each with its
    triangle's corners less the centre (the same subtraction the ray's test would make)."""
    F = (start.shape[0] - 1) // (nx * ny)
    for cell in nb.prange(F * nx * ny):
        f = cell // (nx * ny)
        j = (cell // nx) % ny
        i = cell % nx
        tile = ((f // ATLAS_COLUMNS) * (ny + 1) + j) * atlas_n + (f % ATLAS_COLUMNS) * (nx + 1) + i
        a = offsets[tile]
        for k in range(start[cell + 1] - start[cell]):
            e = start[cell] + k
            t = tri[a + k]
            out_depth[e] = depth[a + k]
            out_tri[e] = t
            for v in range(3):
                for x in range(3):
                    out_q[e, v, x] = tris[t, v, x] - c[x]


def build_lists(tiler, tris, centre, faces, window, nx, ny):
    """The pencil's lists of triangles ``tris`` (T, 3, 3): CSR (start (cells + 1,), triangle,
    depth bound, corners less the centre) over the faces' cells, and the number of projected
    triangles tiled."""
    F = len(faces)
    n_cells = F * nx * ny
    tris = np.ascontiguousarray(tris, np.float64)
    c = np.ascontiguousarray(centre, np.float64)
    u, v = _window_bounds(window, nx, ny)
    reach_uv = float(np.sqrt(1.0 + np.max(np.abs(u)) ** 2 + np.max(np.abs(v)) ** 2))
    empty = (np.zeros(n_cells + 1, np.int64), np.zeros(0, np.int32), np.zeros(0), np.zeros((0, 3, 3)), 0)
    if len(tris) == 0:
        return empty
    info = np.empty((len(tris), N_INFO))
    z_min = np.empty((len(tris), F))
    _prepare(tris, c, faces, info, z_min)
    counts = np.zeros(len(tris), np.int64)
    first = np.zeros(len(tris) + 1, np.int64)
    _project(tris, c, info, faces, window, nx, ny, reach_uv, counts, first, False, np.empty((0, 3, 3)),
             np.empty(0, np.int64))
    np.cumsum(counts, out=first[1:])
    k = int(first[-1])
    if k == 0:
        return empty
    flat = np.empty((k, 3, 3))
    src = np.empty(k, np.int64)
    _project(tris, c, info, faces, window, nx, ny, reach_uv, counts, first, True, flat, src)
    rows = -(-F // ATLAS_COLUMNS)
    atlas_n = max(min(F, ATLAS_COLUMNS) * (nx + 1), rows * (ny + 1))
    frames = GridFrames(basis=np.eye(3)[None].copy(), centre=np.zeros(3), origin=np.zeros((1, 2)),
                        inv_size=np.ones((1, 2)), depth=np.array([[-1.0, 1.0]]), n=atlas_n)
    offsets, ids = tiler.tile(flat, frames, what="pencil", ascending=False)
    depth = np.empty(len(ids))
    tri = np.empty(len(ids), np.int32)
    kept = np.zeros(n_cells, np.int64)
    _refine(offsets, ids, src, info, z_min, faces, window, nx, ny, atlas_n, reach_uv, depth, tri, kept)
    start = np.zeros(n_cells + 1, np.int64)
    np.cumsum(kept, out=start[1:])
    out_depth = np.empty(int(start[-1]))
    out_tri = np.empty(int(start[-1]), np.int32)
    out_q = np.empty((int(start[-1]), 3, 3))
    _compact(offsets, depth, tri, nx, ny, atlas_n, start, tris, c, out_depth, out_tri, out_q)
    return start, out_tri, out_depth, out_q, k


def _window_bounds(window, nx, ny):
    """(|u| extremes, |v| extremes) of every face's window."""
    u = np.concatenate([window[:, 0], window[:, 0] + nx / window[:, 2]])
    v = np.concatenate([window[:, 1], window[:, 1] + ny / window[:, 3]])
    return u, v


@nb.njit(cache=True)
def _first_bad_segment(p, c, lo, hi):
    """(row, why) of the first bad segment from c to p[row] (why: 1 the point is not finite, 2 it
    is c, 3 t_min is NaN, 4 t_max is NaN, 5 t_min > t_max), or (-1, 0)."""
    for r in range(p.shape[0]):
        if not (np.isfinite(p[r, 0]) and np.isfinite(p[r, 1]) and np.isfinite(p[r, 2])):
            return r, 1
        if p[r, 0] - c[0] == 0.0 and p[r, 1] - c[1] == 0.0 and p[r, 2] - c[2] == 0.0:
            return r, 2
        if np.isnan(lo[r]):
            return r, 3
        if np.isnan(hi[r]):
            return r, 4
        if lo[r] > hi[r]:
            return r, 5
    return -1, 0


# -- the pencil -----------------------------------------------------------------------------------
_NO_STAMPS = np.zeros(0, np.int32)
# an origin map and movers' pencils of no mover (the bundle's types stay those of real ones)
_NO_CELLS = (1, np.zeros(6, np.int64), np.zeros(6, np.int64), np.zeros(0, np.int64))
_NO_PENCILS = (np.zeros((0, N_FRAME)), np.zeros(1, np.int64), np.zeros(0, np.int32), np.zeros(0))


def _centre(value) -> np.ndarray:
    try:
        c = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        c = None
    if c is None or c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"centre: expected a finite point (3,), got {value!r}")
    return c


def camera_face(cam, nx: int, ny: int):
    """(faces (1, 3, 3), window (1, 4)) of a perspective camera's pencil: the frame (right, up,
    forward) at its eye, and the window on the plane z = 1 that holds the image's four corner
    directions (widened by a millionth of its size), cut into nx x ny cells."""
    rot = np.asarray(cam.pose, np.float64)[:3, :3]
    e3 = cam.forward
    e1 = rot[:, 0] - np.dot(rot[:, 0], e3) * e3
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(e3, e1)
    if np.dot(e2, rot[:, 1]) < 0:
        e2 = -e2
    faces = np.stack([e1, e2, e3])[None]
    ty = np.tan(cam.yfov / 2.0)
    corners = np.array([[sx * ty * cam.aspect, sy * ty, -1.0] for sx in (-1, 1) for sy in (-1, 1)]) @ rot.T
    q = corners @ faces[0].T
    u, v = q[:, 0] / q[:, 2], q[:, 1] / q[:, 2]
    pad_u = 1e-6 * (u.max() - u.min()) + 1e-12
    pad_v = 1e-6 * (v.max() - v.min()) + 1e-12
    u0, u1, v0, v1 = u.min() - pad_u, u.max() + pad_u, v.min() - pad_v, v.max() + pad_v
    return faces, np.array([[u0, v0, nx / (u1 - u0), ny / (v1 - v0)]])


class Pencil:
    """Tile lists around one point of a field's scene (see the module's docstring): ``kind``
    "cube" (six faces, every direction: a point light's) or "camera" (one face framing a
    perspective camera's view: its primary rays). Made by VisibilityField.pencil; it follows
    the field's updates by itself."""

    def __init__(self, field, centre, frustum=None, resolution=None):
        # a weak reference: the field keeps render's pencils (field._kept_pencils), and a cycle
        # would leave a GL field to the cyclic collector, whose finalisers (releasing GL objects,
        # making the tiler's context current) then run at any moment, in the middle of another
        # library's rendering too
        self._field_ref = weakref.ref(field)
        self._scratch = PencilScratch()
        self._timing = {"build_seconds": 0.0, "static_tile_seconds": 0.0, "dynamic_tile_seconds": 0.0,
                        "query_seconds": 0.0}
        self._set_view(centre, frustum, resolution)
        self._build()

    # -- building -------------------------------------------------------------------------------
    def _set_view(self, centre, frustum, resolution) -> None:
        if frustum is not None:
            if isinstance(frustum, OrthographicCamera):
                raise ValueError("frustum: an orthographic camera's rays are parallel, not through one point "
                                 "(give the field its view direction: extra_directions)")
            if not isinstance(frustum, Camera):
                raise ValueError(f"frustum: expected a vlfgl.Camera or None, got {type(frustum).__name__}")
            eye = frustum.position
            if centre is not None and not np.array_equal(_centre(centre), eye):
                raise ValueError(f"centre: a camera pencil's centre is the camera's eye {eye.tolist()}, "
                                 f"got {np.asarray(centre).tolist()}")
            centre = eye
        if centre is None:
            raise ValueError("centre: expected a finite point (3,), got None")
        self._centre = _centre(centre)
        self.frustum = frustum
        if frustum is None:
            n = CUBE_RESOLUTION if resolution is None else as_int_in_range("resolution", resolution, 1, 4096)
            nx = ny = n
            self._faces = cube_faces()
            self._window = np.tile([[-1.0, -1.0, n / 2.0, n / 2.0]], (6, 1))
        else:
            w, h = frustum.width, frustum.height
            if resolution is None:
                nx = max(1, -(-w // FRUSTUM_PIXELS))
            else:
                nx = as_int_in_range("resolution", resolution, 1, 1 << 14)
            ny = max(1, int(round(nx * h / w)))
            self._faces, self._window = camera_face(frustum, nx, ny)
        if len(self._faces) * nx * ny > MAX_CELLS:
            raise ValueError(f"resolution: {len(self._faces)} faces of {nx} x {ny} cells exceed the "
                             f"{MAX_CELLS} a pencil may have")
        self._nx, self._ny = nx, ny

    def _build(self) -> None:
        """The static lists around the centre; the dynamic ones start stale."""
        t0 = time.perf_counter()
        f = self._field
        n_static = f._prototypes.n_static_tris
        self._static_source = f._s_tris
        self._s_start, self._s_tri, self._s_depth, self._s_q, self._projected = build_lists(
            f._tiler, f._s_tris[:n_static], self._centre, self._faces, self._window, self._nx, self._ny)
        t1 = time.perf_counter()
        n_cells = len(self._s_start) - 1
        self._d_stamp = np.full(n_cells, -1, np.int32)
        self._d_offsets = np.zeros(n_cells, np.int64)
        self._d_counts = np.zeros(n_cells, np.int32)
        self._d_tri = np.zeros(0, np.int32)
        self._d_depth = np.zeros(0)
        self._d_q = np.zeros((0, 3, 3))
        self._d_generation = None
        self._d_projected = 0
        self._timing["static_tile_seconds"] = t1 - t0
        self._timing["build_seconds"] = t1 - t0
        self._timing["dynamic_tile_seconds"] = 0.0

    def _refresh(self) -> None:
        """Follow the field: its static lists rebuilt (the pencil's too), its re-tiled meshes
        moved (their triangles tiled into the dynamic lists, each written cell stamped GV)."""
        f = self._field
        if f._s_tris is not self._static_source:
            self._build()
        if not len(f._d_tris) or self._d_generation == f.generation:
            return
        t0 = time.perf_counter()
        if self._d_generation is not None and f.generation < self._d_generation:
            self._d_stamp[:] = -1        # the field's generation wrapped: every old stamp is stale
        start, tri, depth, q, k = build_lists(f._tiler, f._d_tris, self._centre, self._faces, self._window,
                                              self._nx, self._ny)
        stamp_lists(self._d_stamp, self._d_offsets, self._d_counts, start, f.generation)
        self._d_tri, self._d_depth, self._d_q, self._d_projected = tri, depth, q, k
        self._d_generation = f.generation
        self._timing["dynamic_tile_seconds"] = time.perf_counter() - t0

    def move(self, centre) -> None:
        """Re-tile the pencil around a new point: ``centre`` (3,) for a cube pencil; for a camera
        pencil, the moved Camera (its eye and view) or a point (the same view from there)."""
        if self.frustum is not None:
            if not isinstance(centre, Camera):
                old = self.frustum
                pose = old.pose.copy()
                pose[:3, 3] = _centre(centre)
                centre = Camera(old.yfov, old.width, old.height, pose=pose, znear=old.znear, zfar=old.zfar)
            self._set_view(None, centre, self._nx)
        else:
            self._set_view(centre, None, self._nx)
        self._build()

    @property
    def _field(self):
        field = self._field_ref()
        if field is None:
            raise ValueError("pencil: its VisibilityField is gone (a pencil answers through the field it "
                             "was made from; keep a reference to that field)")
        return field

    @property
    def centre(self) -> np.ndarray:
        return self._centre.copy()

    @property
    def kind(self) -> str:
        return "cube" if self.frustum is None else "camera"

    # -- queries --------------------------------------------------------------------------------
    def _query(self, d, lo, hi, any_hit, to_points=False):
        """Answers (field._answers' layout) of rays d (validated, float64) from the centre (with
        to_points, d holds points and the rays run from the centre towards them). Callers hold
        the field's query lock: the query reads and fills the field's caches and its own
        scratch, and the triangles and instances it answers are that scratch."""
        t0 = time.perf_counter()
        f = self._field
        self._refresh()
        n = len(d)
        # what the caller gets is fresh; what only this query reads (triangles and instances
        # before they are named, which rays were inside) is scratch kept from call
        # to call (fresh pages cost a fair part of a query)
        k = 0 if any_hit else n
        tri, inst, inside = (self._scratch.get("tri", k, np.int64), self._scratch.get("inst", k, np.int64),
                             self._scratch.get("inside", n, np.bool_))
        out = (np.empty(k), tri, inst, np.empty((k, 2)), np.empty((k, 3)), np.zeros(n if any_hit else 0, np.bool_))
        store = f._prototypes
        lists = PencilLists(self._faces, self._window, self._nx, self._ny, self.frustum is None, self._s_start,
                            self._s_tri, self._s_depth, self._s_q)
        dynamic = PencilDynamic(self._d_offsets, self._d_counts, self._d_stamp if len(f._d_tris) else _NO_STAMPS,
                                f.generation, self._d_tri, self._d_depth, self._d_q, f._d_tris, len(store.tris))
        if len(f._instance_grid.mesh) and n:
            # the movers around the centre: the field's origin map there and its movers' pencils
            omap = f._origin_map_at(self._centre)
            cells, pencils = omap.cells, f._pencils_for(omap).arrays
        else:
            cells, pencils = _NO_CELLS, _NO_PENCILS
        trace_pencil(self._centre, d, lo, hi, any_hit, lists, dynamic, cells, pencils,
                     f._instance_grid.trace_arrays(store, walk=False), store.tris, Answers(*out), inside, to_points)
        rest = np.flatnonzero(~inside)
        if len(rest):
            # outside a camera pencil's window, or at a mover without a pencil: the field's walk
            d_rest = d[rest] - self._centre if to_points else d[rest]
            sub = f._run(np.broadcast_to(self._centre, (len(rest), 3)), d_rest, lo[rest], hi[rest], any_hit)
            for dst, src in zip(out, sub):
                if len(dst):
                    dst[rest] = src
        self._timing["query_seconds"] = time.perf_counter() - t0
        self._rays_outside = len(rest)
        return out

    def cast_rays(self, directions, t_min=0.0, t_max=np.inf) -> RayHits:
        """The nearest hit in [t_min, t_max] of every ray from the centre along ``directions``
        (N, 3) (not unit: t is in their units), as VisibilityField.cast_rays answers it."""
        with self._field._query_lock:
            return self._field._hits(*self._query(*rays_from_one_point(directions, t_min, t_max), False)[:5], None)

    def occluded(self, points, t_min=0.0, t_max=1.0) -> np.ndarray:
        """(N,) bool: is anything hit on the segment from the centre to each point, the rays
        c + t (p - c) for t in [t_min, t_max] (the whole segment by default, its ends
        included: a point on a surface is hidden by that surface; lift it off first, as
        render does)."""
        p = np.ascontiguousarray(as_numeric_rows("points", points), dtype=np.float64)
        n = len(p)
        lo = _window_chunk(_window_raw("t_min", t_min, n), 0, n)
        hi = _window_chunk(_window_raw("t_max", t_max, n), 0, n)
        row, why = _first_bad_segment(p, self._centre, lo, hi)
        if row >= 0:
            name, what = {1: ("points", f"is not finite ({p[row].tolist()})"),
                          2: ("points", "is the pencil's centre (no segment)"), 3: ("t_min", "is NaN"),
                          4: ("t_max", "is NaN"), 5: ("t_min", f"is greater than t_max ({lo[row]} > {hi[row]})")}[why]
            raise ValueError(f"{name}: row {row} {what}")
        with self._field._query_lock:
            return self._query(p, lo, hi, True, to_points=True)[5]

    def stats(self) -> dict:
        """Its kind, cells, entries and costs (the last build and query)."""
        return {
            "kind": self.kind,
            "faces": len(self._faces),
            "cells": [self._nx, self._ny],
            "entries": int(len(self._s_tri)),
            "projected_triangles": int(self._projected),
            "dynamic_entries": int(len(self._d_tri)),
            "dynamic_generation": self._d_generation,
            "bytes": int(sum(a.nbytes for a in (self._s_start, self._s_tri, self._s_depth, self._s_q, self._d_stamp,
                                                self._d_offsets, self._d_counts, self._d_tri, self._d_depth,
                                                self._d_q))),
            **self._timing,
        }

    def __repr__(self) -> str:
        return (f"Pencil({self.kind}, centre {np.round(self._centre, 4).tolist()}, {len(self._faces)} x "
                f"{self._nx} x {self._ny} cells, {len(self._s_tri)} entries)")
