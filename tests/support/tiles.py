"""Checks of tile lists: CSR keys, the separating-axis oracle of which tiles a triangle meets,
grids fitted to points."""
from __future__ import annotations

import numpy as np


def csr_keys(offsets, ids, n_tris):
    """Sorted int64 keys tile * n_tris + id of a CSR list (ids are ascending within a tile)."""
    tiles = np.repeat(np.arange(len(offsets) - 1, dtype=np.int64), np.diff(offsets))
    keys = tiles * n_tris + np.asarray(ids, np.int64)
    if len(keys) > 1 and not np.all(keys[1:] > keys[:-1]):
        keys = np.unique(keys)
    return keys


def not_in(a, b):
    """Elements of sorted a that are not in sorted b."""
    if len(b) == 0:
        return a
    pos = np.searchsorted(b, a).clip(max=len(b) - 1)
    return a[b[pos] != a]


def strictly_ascending_per_tile(offsets, ids):
    """True when every tile's ids are strictly ascending (sorted, no duplicates)."""
    ids = np.asarray(ids, np.int64)
    if len(ids) < 2:
        return True
    step_ok = ids[1:] > ids[:-1]
    starts = np.zeros(len(ids), bool)
    starts[offsets[:-1][np.diff(offsets) > 0]] = True
    return bool(np.all(step_ok | starts[1:]))


def project_all(frames, tris):
    """(L, T, 3, 2) float64 tile coordinates of every corner in every direction."""
    rel = tris.reshape(-1, 3) - frames.centre
    e = frames.basis[:, :2, :]                                   # (L, 2, 3)
    q = np.einsum("lij,pj->lpi", e, rel)                          # (L, P, 2)
    q = (q - frames.origin[:, None, :]) * frames.inv_size[:, None, :]
    return q.reshape(len(frames.basis), len(tris), 3, 2)


def sat_overlap(P, n, eps):
    """(L, T, n*n) bool: projected triangle P (L, T, 3, 2) overlaps tile square widened by eps.

    Separating axes: x, y and the three edge normals (complete for triangles, segments and points
    alike: a zero edge gives a zero axis, which never separates).
    """
    L, T = P.shape[:2]
    jj, ii = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    tile_i = ii.ravel().astype(float)                                # tile = j * n + i
    tile_j = jj.ravel().astype(float)
    lo_x, hi_x = tile_i - eps, tile_i + 1.0 + eps
    lo_y, hi_y = tile_j - eps, tile_j + 1.0 + eps
    xmin, xmax = P[..., 0].min(-1), P[..., 0].max(-1)
    ymin, ymax = P[..., 1].min(-1), P[..., 1].max(-1)
    ok = (xmin[..., None] <= hi_x) & (xmax[..., None] >= lo_x) & \
         (ymin[..., None] <= hi_y) & (ymax[..., None] >= lo_y)
    cx = 0.5 * (lo_x + hi_x)
    cy = 0.5 * (lo_y + hi_y)
    hw = 0.5 + eps
    for k in range(3):
        a = P[:, :, k]
        b = P[:, :, (k + 1) % 3]
        ax = -(b[..., 1] - a[..., 1])
        ay = b[..., 0] - a[..., 0]
        proj = ax[..., None] * P[..., 0] + ay[..., None] * P[..., 1]     # (L, T, 3)
        pmin, pmax = proj.min(-1), proj.max(-1)
        sc = ax[..., None] * cx + ay[..., None] * cy
        sr = (np.abs(ax) + np.abs(ay))[..., None] * hw
        ok &= ~((pmin[..., None] > sc + sr) | (pmax[..., None] < sc - sr))
    return ok


def sat_keys(frames, tris, eps):
    P = project_all(frames, tris)
    L, T = P.shape[:2]
    n = frames.n
    ok = sat_overlap(P, n, eps)                                  # (L, T, n*n)
    l, t, tile = np.nonzero(ok)
    return np.unique((l * n * n + tile).astype(np.int64) * T + t)


def direction_field_arrays(field):
    """Everything of a field's static lists that must agree between backends."""
    return {"_s_offsets": field._s_offsets, "_s_ids": field._s_ids,
            "_s_words": field._s_words}


def sat_entries(frames, tris, keys, eps):
    """bool per key (tile * T + t): does triangle t overlap its tile widened by eps (float64 SAT)?"""
    T = len(tris)
    n = frames.n
    keys = np.asarray(keys, np.int64)
    tile = keys // T
    t = keys % T
    l = tile // (n * n)
    rest = tile % (n * n)
    j = rest // n
    i = rest % n
    rel = tris[t] - frames.centre                                 # (K, 3, 3)
    e = frames.basis[l][:, :2, :]                                 # (K, 2, 3)
    q = np.einsum("kij,kcj->kci", e, rel)                         # (K, 3, 2)
    P = (q - frames.origin[l][:, None, :]) * frames.inv_size[l][:, None, :]
    lo_x, hi_x = i - eps, i + 1.0 + eps
    lo_y, hi_y = j - eps, j + 1.0 + eps
    ok = (P[:, :, 0].min(1) <= hi_x) & (P[:, :, 0].max(1) >= lo_x) & \
         (P[:, :, 1].min(1) <= hi_y) & (P[:, :, 1].max(1) >= lo_y)
    cx, cy, hw = i + 0.5, j + 0.5, 0.5 + eps
    for k in range(3):
        a, b = P[:, k], P[:, (k + 1) % 3]
        ax, ay = -(b[:, 1] - a[:, 1]), b[:, 0] - a[:, 0]
        proj = ax[:, None] * P[:, :, 0] + ay[:, None] * P[:, :, 1]
        sc = ax * cx + ay * cy
        sr = (np.abs(ax) + np.abs(ay)) * hw
        ok &= ~((proj.min(1) > sc + sr) | (proj.max(1) < sc - sr))
    return ok


def frames_for(ds, points, n, centre=None):
    """GridFrames of every direction of ds over ``points`` (as the field fits them)."""
    from vlfgl.frames import GridFrames, direction_bases

    pts = np.asarray(points, float).reshape(-1, 3)
    lo, hi = pts.min(0), pts.max(0)
    c = 0.5 * (lo + hi) if centre is None else np.asarray(centre, float)
    scale = float(np.linalg.norm(hi - lo)) or 1.0
    return GridFrames.fit(direction_bases(ds.vectors), c, pts, n, scale)


def world_from_tile(frames, l, xys):
    """World points whose tile coordinates in direction l are (x, y) and depth s: (P, 3)."""
    xys = np.asarray(xys, float)
    u = xys[:, 0] / frames.inv_size[l, 0] + frames.origin[l, 0]
    w = xys[:, 1] / frames.inv_size[l, 1] + frames.origin[l, 1]
    b = frames.basis[l]
    return frames.centre + u[:, None] * b[0] + w[:, None] * b[1] + xys[:, 2:3] * b[2]
