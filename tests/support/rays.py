"""Ray generators of the correctness suite: random, aimed at vertices and edges, along the axes
and the stored directions, between them, grazing, from on a triangle."""
from __future__ import annotations

import numpy as np


def scene_extent(tris):
    pts = tris.reshape(-1, 3)
    lo, hi = pts.min(0), pts.max(0)
    return lo, hi, float(np.linalg.norm(hi - lo)) or 1.0


def random_directions(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1)[:, None]


def random_rays(tris, n, rng, outside=0.5):
    """Origins inside the bounds and (a part ``outside``) around them, random directions."""
    lo, hi, diag = scene_extent(tris)
    centre = 0.5 * (lo + hi)
    o = rng.uniform(lo, hi, (n, 3))
    m = int(n * outside)
    o[:m] = centre + random_directions(rng, m) * diag * rng.uniform(0.6, 3.0, (m, 1))
    d = random_directions(rng, n)
    # aim half of the outside origins towards the scene so they see something
    k = m // 2
    target = rng.uniform(lo, hi, (k, 3))
    d[:k] = target - o[:k]
    return o, d


def edge_points(tris, rng, k_random=1):
    """Edge midpoints and random points on every edge."""
    a = tris
    b = np.roll(tris, -1, axis=1)
    pts = [0.5 * (a + b)]
    for _ in range(k_random):
        w = rng.uniform(0, 1, (len(tris), 3, 1))
        pts.append(a + w * (b - a))
    return np.concatenate([p.reshape(-1, 3) for p in pts])


def aimed_rays(targets, tris, rng, n=None, dist=(0.3, 2.0)):
    """Rays from random origins around the scene towards ``targets`` (vertices, edges, ...)."""
    targets = np.asarray(targets, float)
    if n is not None and len(targets) > n:
        targets = targets[rng.choice(len(targets), n, replace=False)]
    _, _, diag = scene_extent(tris)
    d = random_directions(rng, len(targets)) * diag * rng.uniform(*dist, (len(targets), 1))
    return targets - d, d


def aimed_targets(tris, rng, n):
    """Vertices, edge midpoints, random edge points and centroids (n of each at most)."""
    out = {}
    verts = tris.reshape(-1, 3)
    out["vertices"] = verts[rng.choice(len(verts), min(n, len(verts)), replace=False)]
    e = edge_points(tris, rng)
    out["edges"] = e[rng.choice(len(e), min(n, len(e)), replace=False)]
    c = tris.mean(axis=1)
    out["centroids"] = c[rng.choice(len(c), min(n, len(c)), replace=False)]
    return out


def axis_rays(tris, rng, n):
    """Exactly axis-parallel rays (+-x, +-y, +-z), some through vertices and edge midpoints."""
    lo, hi, diag = scene_extent(tris)
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    d = axes[rng.integers(0, 6, n)]
    o = rng.uniform(lo, hi, (n, 3))
    k = n // 2
    verts = np.concatenate([tris.reshape(-1, 3), edge_points(tris, rng, 0)])
    t = verts[rng.integers(0, len(verts), k)]
    o[:k] = t - d[:k] * diag * 2.0
    return o, d


def stored_direction_rays(tris, ds, rng, n):
    """Directions exactly equal to stored directions and their negatives, aimed at the scene."""
    lo, hi, diag = scene_extent(tris)
    v = np.concatenate([ds.vectors, -ds.vectors])
    d = v[rng.integers(0, len(v), n)]
    targets = np.concatenate([rng.uniform(lo, hi, (n // 2, 3)),
                              tris.reshape(-1, 3)[rng.integers(0, tris.size // 3, n - n // 2)]])
    o = targets - d * diag * rng.uniform(0.0, 2.0, (n, 1))
    return o, d


def between_direction_rays(tris, ds, rng, n):
    """Directions exactly half-way between two neighbouring stored directions (or antipodes)."""
    lo, hi, diag = scene_extent(tris)
    v = ds.vectors
    if len(v) < 2:
        return stored_direction_rays(tris, ds, rng, n)
    dots = v @ v.T
    np.fill_diagonal(dots, 0.0)
    nb_idx = np.argmax(np.abs(dots), axis=1)
    i = rng.integers(0, len(v), n)
    j = nb_idx[i]
    sign = np.sign(dots[i, j])[:, None]
    d = v[i] + sign * v[j]
    d /= np.linalg.norm(d, axis=1)[:, None]
    d *= rng.choice([-1.0, 1.0], (n, 1))
    targets = rng.uniform(lo, hi, (n, 3))
    o = targets - d * diag * rng.uniform(0.0, 2.0, (n, 1))
    return o, d


def grazing_rays(tris, rng, n):
    """Rays lying in a triangle's plane: along its edges and across its interior."""
    nz = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1) > 0
    cand = np.flatnonzero(nz)
    if len(cand) == 0:
        cand = np.arange(len(tris))
    pick = tris[cand[rng.integers(0, len(cand), n)]]
    _, _, diag = scene_extent(tris)
    e = pick[:, 1] - pick[:, 0]
    nrm = np.cross(e, pick[:, 2] - pick[:, 0])
    half = n // 2
    d = np.empty((n, 3))
    o = np.empty((n, 3))
    # along an edge, starting before it
    d[:half] = e[:half]
    o[:half] = pick[:half, 0] - e[:half] * rng.uniform(0.1, 3.0, (half, 1))
    # in the plane through the centroid
    inplane = np.cross(nrm[half:], rng.normal(size=(n - half, 3)))
    inplane[np.linalg.norm(inplane, axis=1) == 0] = e[half:][np.linalg.norm(inplane, axis=1) == 0]
    d[half:] = inplane
    c = pick[half:].mean(axis=1)
    o[half:] = c - inplane / np.linalg.norm(inplane, axis=1)[:, None] * diag * rng.uniform(0.1, 2.0, (n - half, 1))
    bad = np.linalg.norm(d, axis=1) == 0
    d[bad] = [1.0, 0.0, 0.0]
    return o, d


def on_triangle_rays(tris, rng, n):
    """Origins exactly on a triangle (barycentric points, corners, edge midpoints)."""
    pick = tris[rng.integers(0, len(tris), n)]
    w = rng.dirichlet([1.0, 1.0, 1.0], n)
    k = n // 4
    w[:k] = np.eye(3)[rng.integers(0, 3, k)]
    w[k:2 * k] = np.array([0.5, 0.5, 0.0])[np.argsort(rng.random((k, 3)), axis=1)]
    o = np.einsum("nk,nkj->nj", w, pick)
    d = random_directions(rng, n)
    return o, d


def standard_ray_cases(tris, ds, rng, n=2000):
    """The ray families every static test runs, as a dict name -> (origins, directions)."""
    cases = {"random": random_rays(tris, n, rng)}
    for name, tgt in aimed_targets(tris, rng, n // 4).items():
        cases[f"aimed_{name}"] = aimed_rays(tgt, tris, rng)
    cases["axis"] = axis_rays(tris, rng, n // 2)
    cases["stored_dirs"] = stored_direction_rays(tris, ds, rng, n // 2)
    cases["between_dirs"] = between_direction_rays(tris, ds, rng, n // 2)
    cases["grazing"] = grazing_rays(tris, rng, n // 4)
    cases["on_triangle"] = on_triangle_rays(tris, rng, n // 4)
    return cases
