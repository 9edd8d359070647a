"""The renderer's per-hit arithmetic as numba kernels: one pass a stage over the hits, where
numpy made a dozen over (N, 3) temporaries (the frame's shading cost more than its rays).

- ``light_terms``: for one point or directional light, each hit's direction to the light,
  irradiance, cosine with the shading normal, and its shadow ray (from the shading point);
- ``add_light``: a light's Lambert + Blinn-Phong contribution where it reaches the hit;
- ``smooth_surface``: interpolated vertex normals mapped to the world, turned to the viewer's
  side, and the terminator's lift of the hit point (``shading_lift``; Hanika, "Hacking the
  shadow terminator", Ray Tracing Gems II, 2021);
- ``draw_stored``: AO directions drawn among a field's stored ones (rendering's
  stored_cosine_directions).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(parallel=True, cache=True)
def light_terms(p, nrm, shadow_from, light, is_point, intensity, eps, L, irr, cos, s_dir, s_tmax):
    """Row i: L[i] the unit direction from p[i] to the light (``light``: a point light's position,
    or a directional light's direction of travel), irr[i] its irradiance (intensity over the
    squared distance for a point light), cos[i] = nrm[i].L[i]; the shadow ray from
    shadow_from[i]: s_dir[i] towards the light, s_tmax[i] up to 2 eps before it (inf for a
    directional light)."""
    for i in nb.prange(p.shape[0]):
        if is_point:
            x, y, z = light[0] - p[i, 0], light[1] - p[i, 1], light[2] - p[i, 2]
            d = max(math.sqrt(x * x + y * y + z * z), 1e-300)
            lx, ly, lz = x / d, y / d, z / d
            irr[i] = intensity / (d * d)
            sx, sy, sz = light[0] - shadow_from[i, 0], light[1] - shadow_from[i, 1], light[2] - shadow_from[i, 2]
            ds = math.sqrt(sx * sx + sy * sy + sz * sz)
            dd = max(ds, 1e-300)
            s_dir[i, 0], s_dir[i, 1], s_dir[i, 2] = sx / dd, sy / dd, sz / dd
            s_tmax[i] = max(ds - 2.0 * eps, 0.0)
        else:
            lx, ly, lz = -light[0], -light[1], -light[2]
            irr[i] = intensity
            s_dir[i, 0], s_dir[i, 1], s_dir[i, 2] = lx, ly, lz
            s_tmax[i] = np.inf
        L[i, 0], L[i, 1], L[i, 2] = lx, ly, lz
        cos[i] = nrm[i, 0] * lx + nrm[i, 1] * ly + nrm[i, 2] * lz


@nb.njit(parallel=True, cache=True)
def add_light(color, lit, L, irr, cos, nrm, wo, albedo, specular, shininess, light_color):
    """color[i] += the light's Lambert and normalised Blinn-Phong terms where lit[i]: E = irr
    cos x light colour times (albedo / pi + specular (s + 8) / (8 pi) max(n.h, 0)^s), h the
    half vector of L and the direction to the viewer wo."""
    for i in nb.prange(color.shape[0]):
        if not lit[i]:
            continue
        hx, hy, hz = L[i, 0] + wo[i, 0], L[i, 1] + wo[i, 1], L[i, 2] + wo[i, 2]
        hn = math.sqrt(hx * hx + hy * hy + hz * hz)
        if hn > 0.0:
            hx, hy, hz = hx / hn, hy / hn, hz / hn
        nh = max(nrm[i, 0] * hx + nrm[i, 1] * hy + nrm[i, 2] * hz, 0.0)
        s = np.float64(shininess[i])
        spec = specular[i] * (s + 8.0) / (8.0 * math.pi) * nh ** s
        e = irr[i] * cos[i]
        for c in range(3):
            color[i, c] += e * light_color[c] * (albedo[i, c] / math.pi + spec)


@nb.njit(cache=True, inline="always")
def _lift_at(P, N, i0, i1, i2, side, b0, b1, b2):
    """The terminator's lift of the point b0 P[i0] + b1 P[i1] + b2 P[i2] of a triangle whose
    corners' normals are side x N[i0], N[i1], N[i2] (on the lit side): minus
    sum_k b_k min(0, (p - c_k).n_k) n_k."""
    px = b0 * P[i0, 0] + b1 * P[i1, 0] + b2 * P[i2, 0]
    py = b0 * P[i0, 1] + b1 * P[i1, 1] + b2 * P[i2, 1]
    pz = b0 * P[i0, 2] + b1 * P[i1, 2] + b2 * P[i2, 2]
    ox = 0.0
    oy = 0.0
    oz = 0.0
    for k in range(3):
        v = i0 if k == 0 else (i1 if k == 1 else i2)
        w = b0 if k == 0 else (b1 if k == 1 else b2)
        nx, ny, nz = side * N[v, 0], side * N[v, 1], side * N[v, 2]
        below = min((px - P[v, 0]) * nx + (py - P[v, 1]) * ny + (pz - P[v, 2]) * nz, 0.0)
        ox -= w * below * nx
        oy -= w * below * ny
        oz -= w * below * nz
    return ox, oy, oz


@nb.njit(parallel=True, cache=True)
def lift_rows(corners, corner_normals, bary, out):
    """out[i] = the lift of the point bary[i] of triangle i (corners (k, 3, 3) and their
    normals, on the lit side)."""
    P = corners.reshape(-1, 3)
    N = corner_normals.reshape(-1, 3)
    for i in nb.prange(corners.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _lift_at(P, N, 3 * i, 3 * i + 1, 3 * i + 2, 1.0,
                                                   bary[i, 0], bary[i, 1], bary[i, 2])


@nb.njit(parallel=True, cache=True)
def smooth_surface(rows, faces, f, w1, w2, vertices, vertex_normals, inv_lin, lin, geometric, normal, lift):
    """For hit rows[r] on face f[r] (barycentric w1, w2 of its corners 1 and 2) of a mesh
    (faces, local vertices, unit local vertex normals; its pose's linear part lin and that
    part's inverse inv_lin): normal[rows[r]] = the interpolated normal mapped to the world by the
    inverse transpose, unit, on the side of geometric[rows[r]] (kept when it vanishes), and
    lift[rows[r]] = the terminator's lift of the hit point (world)."""
    for r in nb.prange(rows.shape[0]):
        i = rows[r]
        b1 = w1[r]
        b2 = w2[r]
        b0 = 1.0 - b1 - b2
        lx = 0.0
        ly = 0.0
        lz = 0.0
        for k in range(3):
            v = faces[f[r], k]
            b = b0 if k == 0 else (b1 if k == 1 else b2)
            lx += vertex_normals[v, 0] * b
            ly += vertex_normals[v, 1] * b
            lz += vertex_normals[v, 2] * b
        # row vector times the inverse: the inverse transpose applied to the normal
        wx = lx * inv_lin[0, 0] + ly * inv_lin[1, 0] + lz * inv_lin[2, 0]
        wy = lx * inv_lin[0, 1] + ly * inv_lin[1, 1] + lz * inv_lin[2, 1]
        wz = lx * inv_lin[0, 2] + ly * inv_lin[1, 2] + lz * inv_lin[2, 2]
        length = math.sqrt(wx * wx + wy * wy + wz * wz)
        gx, gy, gz = geometric[i, 0], geometric[i, 1], geometric[i, 2]
        if not length > 1e-12:
            normal[i, 0], normal[i, 1], normal[i, 2] = gx, gy, gz
            continue
        side = -1.0 if wx * gx + wy * gy + wz * gz < 0.0 else 1.0
        normal[i, 0], normal[i, 1], normal[i, 2] = side * wx / length, side * wy / length, side * wz / length
        ox, oy, oz = _lift_at(vertices, vertex_normals, faces[f[r], 0], faces[f[r], 1], faces[f[r], 2], side,
                              b0, b1, b2)
        for a in range(3):
            lift[i, a] = ox * lin[a, 0] + oy * lin[a, 1] + oz * lin[a, 2]


@nb.njit(parallel=True, cache=True)
def draw_stored(normals, V, area, u, out):
    """out[i, j] = the stored vector where point i's cumulative weight (cos x solid angle, over
    V in order) first exceeds u[i, j] times the total; u ascending along j (stratified), so one
    pass over V serves all of a point's samples."""
    m = V.shape[0]
    k = u.shape[1]
    for i in nb.prange(normals.shape[0]):
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        total = 0.0
        for v in range(m):
            c = n0 * V[v, 0] + n1 * V[v, 1] + n2 * V[v, 2]
            if c > 0.0:
                total += c * area[v]
        acc = 0.0
        v = -1
        last = 0
        for j in range(k):
            goal = u[i, j] * total
            while v < m - 1 and (acc <= goal or v < 0):
                v += 1
                c = n0 * V[v, 0] + n1 * V[v, 1] + n2 * V[v, 2]
                if c > 0.0:
                    acc += c * area[v]
                    last = v
            pick = v if (n0 * V[v, 0] + n1 * V[v, 1] + n2 * V[v, 2]) > 0.0 else last
            for a in range(3):
                out[i, j, a] = V[pick, a]


def shading_lift(corners, corner_normals, bary) -> np.ndarray:
    """(k, 3) offsets from the points sum_i bary_i corners_i of k triangles to their shading
    points (Hanika, "Hacking the shadow terminator", Ray Tracing Gems II, 2021): the point
    projected onto the tangent plane of each corner's normal where it lies below that plane,
    the projections blended by the barycentric weights. On a curved surface this lifts the point
    from the flat facet towards the smooth surface its normals describe, so that a shadow ray
    leaving it towards a light the shading normal faces is not stopped by the neighbouring
    facets (the faceted terminator). Zero where the corners' planes all lie below the point
    (flat or concave). corners, corner_normals (k, 3, 3), the normals on the lit side; bary
    (k, 3)."""
    out = np.empty((len(corners), 3))
    lift_rows(np.ascontiguousarray(corners, np.float64), np.ascontiguousarray(corner_normals, np.float64),
              np.ascontiguousarray(bary, np.float64), out)
    return out
