"""A probe, not part of vlfgl: a plain BVH in numba on the secondary section's rays.

    python -m bench.bvh_probe [--scene mix_s1|bunny261k] [--repeats N]

Issue #18 asks scattered AO and bounce rays of the visibility field for 0.6x Open3D's rays/s.
Whether that gap is the field's structure or a scalar float64 numba traversal against Embree's
is what this probe tells: a binned-SAH BVH2 (LEAF triangles a leaf, BINS bins an axis, the
triangles stored in leaf order), traversed a ray at a time, both children's boxes tested at an inner node and the nearer one
met entered first, with vlfgl's own watertight float64 test, in blocks over the
threads as vlfgl's kernels take their rays, as given and (``bvh, rays sorted``) counted into the
Morton order of their origins first, gathered, traced and put back (a stacked node is entered without testing its box
again against the shortened window: a ray may visit a little more than it must). The field, the BVH and Open3D run the secondary
section's workloads in turn in one process; the BVH's answers are checked against brute force
on a subset. It is a floor for what a hand-written numba BVH reaches, not a tuned one (no SIMD,
no wide nodes, no float32 boxes, no ray-sign child order).
"""
from __future__ import annotations

import argparse
import time

import numba as nb
import numpy as np

from vlfgl.geometry import intersect_sheared_at, ray_shear

LEAF = 4          # at most this many triangles a leaf
BINS = 12         # SAH bins an axis
STACK = 64        # traversal stack a ray (a BVH2 of n leaves is about log2(n) deep; SAH trees deeper)
RAY_BLOCK = 256


@nb.njit(cache=True)
def _bounds(tris):
    n = tris.shape[0]
    lo, hi, centre = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        for k in range(3):
            lo[i, k] = min(tris[i, 0, k], min(tris[i, 1, k], tris[i, 2, k]))
            hi[i, k] = max(tris[i, 0, k], max(tris[i, 1, k], tris[i, 2, k]))
            centre[i, k] = 0.5 * (lo[i, k] + hi[i, k])
    return lo, hi, centre


@nb.njit(cache=True)
def _area(lo, hi):
    dx, dy, dz = hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]
    return dx * dy + dy * dz + dz * dx


@nb.njit(cache=True)
def _best_split(idx, a, b, lo, hi, centre, c_lo, c_hi):
    """(axis, bin) of the cheapest SAH split of triangles idx[a:b] (-1: none separates them)."""
    best_cost, best_axis, best_bin = np.inf, -1, 0
    bin_lo, bin_hi, bin_n = np.empty((BINS, 3)), np.empty((BINS, 3)), np.zeros(BINS, np.int64)
    for k in range(3):
        extent = c_hi[k] - c_lo[k]
        if extent <= 0.0:
            continue
        bin_lo[:] = np.inf
        bin_hi[:] = -np.inf
        bin_n[:] = 0
        for t in range(a, b):
            i = idx[t]
            q = min(BINS - 1, int((centre[i, k] - c_lo[k]) / extent * BINS))
            bin_n[q] += 1
            for m in range(3):
                bin_lo[q, m] = min(bin_lo[q, m], lo[i, m])
                bin_hi[q, m] = max(bin_hi[q, m], hi[i, m])
        for s in range(1, BINS):
            n_left = bin_n[:s].sum()
            n_right = bin_n[s:].sum()
            if n_left == 0 or n_right == 0:
                continue
            l_lo, l_hi, r_lo, r_hi = np.full(3, np.inf), np.full(3, -np.inf), np.full(3, np.inf), np.full(3, -np.inf)
            for q in range(BINS):
                if bin_n[q] == 0:
                    continue
                for m in range(3):
                    if q < s:
                        l_lo[m], l_hi[m] = min(l_lo[m], bin_lo[q, m]), max(l_hi[m], bin_hi[q, m])
                    else:
                        r_lo[m], r_hi[m] = min(r_lo[m], bin_lo[q, m]), max(r_hi[m], bin_hi[q, m])
            cost = n_left * _area(l_lo, l_hi) + n_right * _area(r_lo, r_hi)
            if cost < best_cost:
                best_cost, best_axis, best_bin = cost, k, s
    return best_axis, best_bin


@nb.njit(cache=True)
def build_bvh(tris):
    """(boxes (m, 2, 3), first child (-1: a leaf), leaf start, leaf count, triangle order)."""
    n = tris.shape[0]
    lo, hi, centre = _bounds(tris)
    idx = np.arange(n)
    box = np.empty((2 * n, 2, 3))
    child = np.full(2 * n, -1)
    start = np.zeros(2 * n, np.int64)
    count = np.zeros(2 * n, np.int64)
    todo = np.empty((128, 3), np.int64)       # (node, a, b) still to split
    todo[0] = (0, 0, n)
    n_todo, n_nodes = 1, 1
    while n_todo > 0:
        n_todo -= 1
        node, a, b = todo[n_todo, 0], todo[n_todo, 1], todo[n_todo, 2]
        b_lo, b_hi = np.full(3, np.inf), np.full(3, -np.inf)
        c_lo, c_hi = np.full(3, np.inf), np.full(3, -np.inf)
        for t in range(a, b):
            i = idx[t]
            for k in range(3):
                b_lo[k], b_hi[k] = min(b_lo[k], lo[i, k]), max(b_hi[k], hi[i, k])
                c_lo[k], c_hi[k] = min(c_lo[k], centre[i, k]), max(c_hi[k], centre[i, k])
        box[node, 0], box[node, 1] = b_lo, b_hi
        if b - a <= LEAF:
            start[node], count[node] = a, b - a
            continue
        axis, split = _best_split(idx, a, b, lo, hi, centre, c_lo, c_hi)
        mid = (a + b) // 2
        if axis >= 0:
            extent = c_hi[axis] - c_lo[axis]
            i0, i1 = a, b - 1
            while i0 <= i1:
                if min(BINS - 1, int((centre[idx[i0], axis] - c_lo[axis]) / extent * BINS)) < split:
                    i0 += 1
                else:
                    idx[i0], idx[i1] = idx[i1], idx[i0]
                    i1 -= 1
            if a < i0 < b:
                mid = i0
        child[node] = n_nodes
        todo[n_todo] = (n_nodes, a, mid)
        todo[n_todo + 1] = (n_nodes + 1, mid, b)
        n_todo += 2
        n_nodes += 2
    return box[:n_nodes].copy(), child[:n_nodes].copy(), start[:n_nodes].copy(), count[:n_nodes].copy(), idx


@nb.njit(cache=True, inline="always")
def _slabs(box, node, o0, o1, o2, inv0, inv1, inv2, best):
    """(near, far) of the ray over node's box, clipped to [0, best]: near > far for a miss."""
    ta, tb = (box[node, 0, 0] - o0) * inv0, (box[node, 1, 0] - o0) * inv0
    near, far = min(ta, tb), max(ta, tb)
    ta, tb = (box[node, 0, 1] - o1) * inv1, (box[node, 1, 1] - o1) * inv1
    near, far = max(near, min(ta, tb)), min(far, max(ta, tb))
    ta, tb = (box[node, 0, 2] - o2) * inv2, (box[node, 1, 2] - o2) * inv2
    near, far = max(max(near, min(ta, tb)), 0.0), min(min(far, max(ta, tb)), best)
    return near, far * (1.0 + 1e-7)


@nb.njit(parallel=True, cache=True)
def trace_bvh(o, d, t_max, any_hit, box, child, start, count, leaf_tris, out_t):
    """Closest hit t (inf: none) or, with any_hit, any hit (out_t finite) of rays o + t d, t in
    [0, t_max]; leaf_tris: the triangles in build_bvh's order. At an inner node both children's
    boxes are tested; the ray goes on into the nearer one it meets and keeps the other."""
    n = o.shape[0]
    for blk in nb.prange((n + RAY_BLOCK - 1) // RAY_BLOCK):
        stack = np.empty(STACK, np.int64)
        for r in range(blk * RAY_BLOCK, min(n, (blk + 1) * RAY_BLOCK)):
            d0, d1, d2 = d[r, 0], d[r, 1], d[r, 2]
            o0, o1, o2 = o[r, 0], o[r, 1], o[r, 2]
            kx, ky, kz, sx, sy, sz = ray_shear(d0, d1, d2)
            okx, oky, okz = o[r, kx], o[r, ky], o[r, kz]
            inv0 = 1.0 / d0 if d0 != 0.0 else np.inf
            inv1 = 1.0 / d1 if d1 != 0.0 else np.inf
            inv2 = 1.0 / d2 if d2 != 0.0 else np.inf
            best = t_max[r]
            hit = False
            near, far = _slabs(box, 0, o0, o1, o2, inv0, inv1, inv2, best)
            sp = 0
            node = 0 if near <= far else -1
            while node >= 0:
                first = child[node]
                if first < 0:
                    for t in range(start[node], start[node] + count[node]):
                        th, _, _ = intersect_sheared_at(okx, oky, okz, kx, ky, kz, sx, sy, sz, leaf_tris, t, 0.0, best)
                        if th < np.inf:
                            best, hit = th, True
                            if any_hit:
                                break
                    if hit and any_hit:
                        break
                    node = stack[sp - 1] if sp > 0 else -1
                    sp -= 1
                    continue
                n1, f1 = _slabs(box, first, o0, o1, o2, inv0, inv1, inv2, best)
                n2, f2 = _slabs(box, first + 1, o0, o1, o2, inv0, inv1, inv2, best)
                in1, in2 = n1 <= f1, n2 <= f2
                if in1 and in2:
                    if n2 < n1:
                        stack[sp] = first
                        node = first + 1
                    else:
                        stack[sp] = first + 1
                        node = first
                    sp += 1
                elif in1:
                    node = first
                elif in2:
                    node = first + 1
                else:
                    node = stack[sp - 1] if sp > 0 else -1
                    sp -= 1
            out_t[r] = best if hit else np.inf


MORTON_BITS = 6   # an axis: 2^18 cells over the origins' box, counted in one pass


@nb.njit(parallel=True, cache=True)
def _morton_keys(o, keys):
    lo = np.empty(3)
    scale = np.empty(3)
    side = (1 << MORTON_BITS) - 1
    for k in range(3):
        lo[k] = o[:, k].min()
        extent = o[:, k].max() - lo[k]
        scale[k] = side / extent if extent > 0.0 else 0.0
    for r in nb.prange(o.shape[0]):
        key = 0
        for k in range(3):
            q = min(side, max(0, int((o[r, k] - lo[k]) * scale[k])))
            for bit in range(MORTON_BITS):
                key |= ((q >> bit) & 1) << (3 * bit + k)
        keys[r] = key


@nb.njit(parallel=True, cache=True)
def _gather(order, o, d, t_max, o_out, d_out, t_out):
    for k in nb.prange(order.shape[0]):
        r = order[k]
        for c in range(3):
            o_out[k, c] = o[r, c]
            d_out[k, c] = d[r, c]
        t_out[k] = t_max[r]


@nb.njit(parallel=True, cache=True)
def _scatter(order, t_sorted, out_t):
    for k in nb.prange(order.shape[0]):
        out_t[order[k]] = t_sorted[k]


def trace_bvh_sorted(o, d, t_max, any_hit, bvh, out_t, scratch):
    """trace_bvh over the rays sorted by their origins' Morton cells (counted, gathered, traced,
    put back): rays near each other in space share the nodes and leaves they read."""
    from vlfgl.ray_order import counting_order

    keys, order, o_s, d_s, t_s, out_s = scratch
    _morton_keys(o, keys)
    counting_order(keys, 1 << (3 * MORTON_BITS), order)
    _gather(order, o, d, t_max, o_s, d_s, t_s)
    trace_bvh(o_s, d_s, t_s, any_hit, *bvh, out_s)
    _scatter(order, out_s, out_t)


def main(argv=None) -> None:
    import vlfgl
    from vlfgl.bruteforce import cast_rays_bruteforce

    from .common import log
    from .peers import Open3DEngine
    from .scenes import bunny_subdivided, mix
    from .secondary import SUN, VIEW, _unit, workloads

    ap = argparse.ArgumentParser(prog="python -m bench.bvh_probe", description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=("mix_s1", "bunny261k"), default="mix_s1")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    bs = mix(subdivisions=1) if args.scene == "mix_s1" else bunny_subdivided(2)
    tris = np.ascontiguousarray(np.concatenate([m.world_triangles() for m in bs.scene.meshes]))
    build_bvh(tris[:64])                                   # compiles
    t0 = time.perf_counter()
    box, child, start, count, order = build_bvh(tris)
    log(f"{bs.name}: BVH of {len(tris)} triangles, {len(box)} nodes, built in {time.perf_counter() - t0:.2f} s")
    leaf_tris = np.ascontiguousarray(tris[order])
    o3d = Open3DEngine()
    if not o3d.available:
        raise SystemExit(f"bench.bvh_probe needs Open3D: {o3d.why}")
    o3d.build(bs.triangles)
    field = vlfgl.VisibilityField(bs.scene, backend="gl", extra_directions=[-_unit(SUN), _unit(VIEW)], progress=False)
    rng = np.random.default_rng(7)
    for name, (kind, o, d, t_max) in workloads(bs, field, rng).items():
        any_hit = kind == "occlusion"
        bvh_t, sorted_t = np.empty(len(o)), np.empty(len(o))
        m = len(o)
        scratch = (np.empty(m, np.int64), np.empty(m, np.int64), np.empty((m, 3)), np.empty((m, 3)), np.empty(m),
                   np.empty(m))
        bvh = (box, child, start, count, leaf_tris)
        calls = {
            "bvh": lambda: trace_bvh(o, d, t_max, any_hit, *bvh, bvh_t),
            "bvh, rays sorted": lambda: trace_bvh_sorted(o, d, t_max, any_hit, bvh, sorted_t, scratch),
            "vlfgl": (lambda: field.occluded(o, d, t_max=t_max)) if any_hit else (lambda: field.cast_rays(o, d).t),
            "open3d": (lambda: o3d.occluded(o, d, t_max)) if any_hit else (lambda: o3d.cast(o, d)["t"]),
        }
        for call in calls.values():
            call()
        times = {k: [] for k in calls}
        for _ in range(args.repeats):
            for k, call in calls.items():
                t0 = time.perf_counter()
                call()
                times[k].append(time.perf_counter() - t0)
        med = {k: float(np.median(v)) for k, v in times.items()}
        sub = rng.choice(len(o), 500, replace=False)
        ref = cast_rays_bruteforce(bs.scene, o[sub], d[sub], 0.0, t_max[sub]).t
        mine = bvh_t[sub]
        if any_hit:
            bad = np.isfinite(mine) != np.isfinite(ref)
        else:
            both = np.isfinite(mine) & np.isfinite(ref)
            bad = np.isfinite(mine) != np.isfinite(ref)
            bad[both] = np.abs(mine[both] - ref[both]) > 1e-9 * np.abs(ref[both])
        log(f"  {name} ({len(o)} rays): " + ", ".join(
            f"{k} {1e3 * m:.1f} ms ({med['open3d'] / m:.2f}x Open3D)" for k, m in med.items())
            + f"; the BVH against brute force: {int(bad.sum())} of {len(sub)} differ"
            + ("" if np.array_equal(bvh_t, sorted_t) else "; SORTED ANSWERS DIFFER"))
    field.close()
    o3d.close()


if __name__ == "__main__":
    main()
