"""Ray/triangle intersection shared by the traversal and by brute force.

The test is the watertight one of Woop, Benthin and Wald (JCGT 2013), in float64 and
double-sided: a ray through a shared edge or vertex of a closed mesh never slips between the
triangles. A triangle whose sheared 2D area is below float64 noise (the ray lies in its plane, or
it has no area) is never hit, so no ray picks up a phantom hit at a meaningless t. Both the field's traversal and the brute-force reference call this same function, so
"exact" means: the field finds the same closest hit as testing every triangle.

An origin on a face meets it at t = 0 (inside any window that starts at or below 0): a t whose
numerator is within its rounding bound of 0, and whose hit lies within rounding of the origin,
is 0.
"""
from __future__ import annotations

import numba as nb
import numpy as np

NO_HIT = np.inf
DET_NOISE = 2.0 ** -48   # a few dozen ulps of the 2x2 products behind the edge functions
# the same margin for the numerator of t: below it, t's sign is rounding's, and t counts as 0
T_NOISE = 2.0 ** -48

# the 12 triangles of a box from its 8 corners (corner c has x = c & 1, y = c >> 1 & 1, z = c >> 2:
# _linalg.box_corners)
BOX_FACES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int64)
# its 12 edges by their corners
BOX_EDGES = np.array([[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7],
                      [0, 4], [1, 5], [2, 6], [3, 7]], np.int64)



@nb.njit(cache=True, inline="always", fastmath=False)
def ray_shear(d0, d1, d2):
    """Per-ray constants of the watertight test: the dominant axis kz and the shear."""
    a0, a1, a2 = abs(d0), abs(d1), abs(d2)
    if a0 >= a1 and a0 >= a2:
        kz = 0
    elif a1 >= a2:
        kz = 1
    else:
        kz = 2
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    dz = d0 if kz == 0 else (d1 if kz == 1 else d2)
    if dz < 0.0:
        kx, ky = ky, kx
    dx = d0 if kx == 0 else (d1 if kx == 1 else d2)
    dy = d0 if ky == 0 else (d1 if ky == 1 else d2)
    return kx, ky, kz, dx / dz, dy / dz, 1.0 / dz


@nb.njit(cache=True, inline="always", fastmath=False)
def intersect_sheared(o, kx, ky, kz, sx, sy, sz, tris, i, t_lo, t_hi):
    """Test triangle ``tris[i]`` (3x3 corners) against the sheared ray from ``o``.

    Returns (t, u, v) with t = inf on a miss; u, v weight corners 1 and 2.
    """
    return intersect_sheared_at(o[kx], o[ky], o[kz], kx, ky, kz, sx, sy, sz, tris, i, t_lo, t_hi)


@nb.njit(cache=True, inline="always", fastmath=False)
def intersect_sheared_at(okx, oky, okz, kx, ky, kz, sx, sy, sz, tris, i, t_lo, t_hi):
    """intersect_sheared with the origin's coordinates already permuted (okx = o[kx], ...):
    a walk picks them once per ray, which also serves an origin held in a tuple (whose
    element at a run-time index numba fetches through a copy to the stack)."""
    ax = tris[i, 0, kx] - okx
    ay = tris[i, 0, ky] - oky
    az = tris[i, 0, kz] - okz
    bx = tris[i, 1, kx] - okx
    by = tris[i, 1, ky] - oky
    bz = tris[i, 1, kz] - okz
    cx = tris[i, 2, kx] - okx
    cy = tris[i, 2, ky] - oky
    cz = tris[i, 2, kz] - okz
    return _sheared_test(ax, ay, az, bx, by, bz, cx, cy, cz, sx, sy, sz, t_lo, t_hi)


@nb.njit(cache=True, inline="always", fastmath=False)
def intersect_sheared_rel(q, e, kx, ky, kz, sx, sy, sz, t_lo, t_hi):
    """intersect_sheared_at of a triangle whose corners less the ray's origin are held already
    (q[e]: a pencil's entries, every ray of which leaves one point): the same numbers, to the
    bit, without the subtractions or the look-up of the triangle."""
    return _sheared_test(q[e, 0, kx], q[e, 0, ky], q[e, 0, kz], q[e, 1, kx], q[e, 1, ky], q[e, 1, kz],
                         q[e, 2, kx], q[e, 2, ky], q[e, 2, kz], sx, sy, sz, t_lo, t_hi)


@nb.njit(cache=True, inline="always", fastmath=False)
def _sheared_test(ax, ay, az, bx, by, bz, cx, cy, cz, sx, sy, sz, t_lo, t_hi):
    """The watertight test's shear, edge functions and t of corners a, b, c taken relative to
    the ray's origin and permuted to (kx, ky, kz)."""
    ax = ax - sx * az
    ay = ay - sy * az
    bx = bx - sx * bz
    by = by - sy * bz
    cx = cx - sx * cz
    cy = cy - sy * cz
    eu = cx * by - cy * bx
    ev = ax * cy - ay * cx
    ew = bx * ay - by * ax
    # bitwise, not short-circuit: each sign alone is a coin toss that a branch would mispredict,
    # while the combined answer (mostly "miss") predicts well: about half the time of a test
    if ((eu < 0.0) | (ev < 0.0) | (ew < 0.0)) & ((eu > 0.0) | (ev > 0.0) | (ew > 0.0)):
        return NO_HIT, 0.0, 0.0
    det = eu + ev + ew
    # A ray in the triangle's plane (or a zero-area triangle) has det = 0 exactly; rounding
    # leaves noise of the order of the products that formed eu, ev, ew, whose sign means
    # nothing. Below that noise the triangle counts as seen edge-on: never hit.
    ra = abs(ax) + abs(ay)
    rb = abs(bx) + abs(by)
    rc = abs(cx) + abs(cy)
    if abs(det) <= DET_NOISE * (rb * rc + rc * ra + ra * rb):
        return NO_HIT, 0.0, 0.0
    # An origin on the triangle has t = 0 exactly, but the numerator's rounding leaves a residue
    # of either sign, so such a face would be found at t = 0 by a window from 0 half of the time.
    # The residue is bounded by a few ulps of the products that form it (each edge function is
    # bounded by the corners' sheared sizes). A numerator within that bound says the origin lies
    # on the plane as far as float64 can tell; the hit is then the origin itself (t = 0) when
    # the t computed also puts it within rounding of the origin. (A ray grazing the plane from
    # an origin beside the triangle has a numerator near 0 too, but its hit lies far along it.)
    num = eu * az + ev * bz + ew * cz
    t = num * sz / det
    if (abs(num) <= T_NOISE * (rb * rc * abs(az) + rc * ra * abs(bz) + ra * rb * abs(cz))
            and abs(t) <= T_NOISE * (ra + rb + rc + abs(az) + abs(bz) + abs(cz)) * abs(sz)):
        t = 0.0
    if not ((t >= t_lo) & (t <= t_hi)):
        return NO_HIT, 0.0, 0.0
    return t, ev / det, ew / det


@nb.njit(cache=True, inline="always")
def bounding_sphere(tris, t, c0, c1, c2):
    """(size, centroid x, y, z, squared radius) of triangle t: size the largest |coordinate| of
    its corners and of the point (c0, c1, c2), the sphere about the centroid through its
    farthest corner."""
    size = max(abs(c0), max(abs(c1), abs(c2)))
    m0 = m1 = m2 = 0.0
    for k in range(3):
        for q in range(3):
            size = max(size, abs(tris[t, k, q]))
        m0 += tris[t, k, 0] / 3.0
        m1 += tris[t, k, 1] / 3.0
        m2 += tris[t, k, 2] / 3.0
    r2 = 0.0
    for k in range(3):
        r2 = max(r2, (tris[t, k, 0] - m0) ** 2 + (tris[t, k, 1] - m1) ** 2 + (tris[t, k, 2] - m2) ** 2)
    return size, m0, m1, m2, r2


@nb.njit(cache=True, inline="always")
def edges_and_normal(tris, i):
    """Edges e1 = p1 - p0, e2 = p2 - p0 of triangle i and their (unnormalised) cross product."""
    e1x = tris[i, 1, 0] - tris[i, 0, 0]
    e1y = tris[i, 1, 1] - tris[i, 0, 1]
    e1z = tris[i, 1, 2] - tris[i, 0, 2]
    e2x = tris[i, 2, 0] - tris[i, 0, 0]
    e2y = tris[i, 2, 1] - tris[i, 0, 1]
    e2z = tris[i, 2, 2] - tris[i, 0, 2]
    return (e1x, e1y, e1z, e2x, e2y, e2z,
            e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x)


@nb.njit(cache=True, inline="always")
def unit_normal(tris, i):
    nx, ny, nz = edges_and_normal(tris, i)[6:]
    s = np.sqrt(nx * nx + ny * ny + nz * nz)
    if s == 0.0:
        return 0.0, 0.0, 0.0
    return nx / s, ny / s, nz / s


@nb.njit(cache=True, inline="always")
def barycentric(tris, i, o, d, t):
    """(u, v) of the point o + t d on triangle i, from the triangle's own 3D geometry.

    The edge functions of the sheared test give u, v too, but for a grazing ray the sheared
    triangle is a sliver and those ratios lose most of their digits; the 3D solve is as well
    conditioned as the triangle itself.
    """
    e1x, e1y, e1z, e2x, e2y, e2z, nx, ny, nz = edges_and_normal(tris, i)
    wx = o[0] + t * d[0] - tris[i, 0, 0]
    wy = o[1] + t * d[1] - tris[i, 0, 1]
    wz = o[2] + t * d[2] - tris[i, 0, 2]
    # u = ((w x e2) . n) / |n|^2, v = ((e1 x w) . n) / |n|^2 with n = e1 x e2: cross products
    # keep the conditioning of a needle triangle at its aspect ratio (normal equations square it)
    nn = nx * nx + ny * ny + nz * nz
    if nn == 0.0:
        return 0.0, 0.0
    ax = wy * e2z - wz * e2y
    ay = wz * e2x - wx * e2z
    az = wx * e2y - wy * e2x
    bx = e1y * wz - e1z * wy
    by = e1z * wx - e1x * wz
    bz = e1x * wy - e1y * wx
    return (ax * nx + ay * ny + az * nz) / nn, (bx * nx + by * ny + bz * nz) / nn


@nb.njit(cache=True, inline="always")
def map_point(m, k, p0, p1, p2):
    """Row-major 3x4 affine map ``m[k]`` applied to the point (p0, p1, p2)."""
    return (m[k, 0, 0] * p0 + m[k, 0, 1] * p1 + m[k, 0, 2] * p2 + m[k, 0, 3],
            m[k, 1, 0] * p0 + m[k, 1, 1] * p1 + m[k, 1, 2] * p2 + m[k, 1, 3],
            m[k, 2, 0] * p0 + m[k, 2, 1] * p1 + m[k, 2, 2] * p2 + m[k, 2, 3])


@nb.njit(cache=True, inline="always")
def map_vector(m, k, v0, v1, v2):
    """The linear part of ``m[k]`` applied to the vector (v0, v1, v2)."""
    return (m[k, 0, 0] * v0 + m[k, 0, 1] * v1 + m[k, 0, 2] * v2,
            m[k, 1, 0] * v0 + m[k, 1, 1] * v1 + m[k, 1, 2] * v2,
            m[k, 2, 0] * v0 + m[k, 2, 1] * v1 + m[k, 2, 2] * v2)


@nb.njit(cache=True, inline="always")
def map_ray_into(m, k, o0, o1, o2, d0, d1, d2, out_o, out_d):
    """The ray (o, d) in the frame of instance k: out_o = m[k] o, out_d = m[k]'s linear part d,
    with m[k] the instance's world-to-local map. d is not renormalised, so a hit at t in the
    instance's frame is the hit at t in the world. Field and brute force both call this, so
    an instance's triangles meet the same ray, to the bit, in both."""
    out_o[0], out_o[1], out_o[2] = map_point(m, k, o0, o1, o2)
    out_d[0], out_d[1], out_d[2] = map_vector(m, k, d0, d1, d2)


@nb.njit(cache=True, inline="always")
def normal_to_world(m, k, sign, nx, ny, nz):
    """Unit world normal of a triangle whose unit normal in instance k's frame is (nx, ny, nz):
    the inverse transpose of the pose (m[k] is already the inverse, so its transpose), times
    the sign of the pose's determinant so that it is the posed triangle's own geometric normal
    (a mirror turns the winding, and the cross product of the posed edges with it)."""
    wx = sign * (m[k, 0, 0] * nx + m[k, 1, 0] * ny + m[k, 2, 0] * nz)
    wy = sign * (m[k, 0, 1] * nx + m[k, 1, 1] * ny + m[k, 2, 1] * nz)
    wz = sign * (m[k, 0, 2] * nx + m[k, 1, 2] * ny + m[k, 2, 2] * nz)
    s = np.sqrt(wx * wx + wy * wy + wz * wz)
    if s == 0.0:
        return 0.0, 0.0, 0.0
    return wx / s, wy / s, wz / s
