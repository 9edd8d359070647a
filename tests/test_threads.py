"""Queries from several threads on one field: each gets its own answers. (numba's kernels hold
the GIL, but the sorted trace runs several of them in turn, and another thread may run between
two of them: buffers kept on the field between calls must not be shared by the threads.)"""
from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import vlfgl
from support.oracle import Snapshot, assert_exact
from support.rays import random_rays
from support.scenes import procedural_meshes


def test_queries_from_several_threads_on_one_field(monkeypatch):
    import vlfgl.field

    # many small sorted blocks and a thread switch as often as the interpreter allows: the
    # threads' calls interleave between the kernels of one query
    monkeypatch.setattr(vlfgl.field, "SORT_BLOCK", 97)
    interval = sys.getswitchinterval()
    scene = vlfgl.Scene()
    for name, mesh in list(procedural_meshes().items())[:3]:
        scene.add(mesh, name=name)
    field = vlfgl.VisibilityField(scene, level=2, resolution=24, backend="cpu")
    snap = Snapshot(scene)
    rng = np.random.default_rng(3)
    batches = []
    for k in range(8):
        o, d = random_rays(snap.tris, 1500, rng, outside=0.3)     # incoherent: traced sorted
        if k % 2:
            d = np.tile(d[0], (len(d), 1))                          # one direction: its columns shared
        batches.append((o, d, rng.uniform(0.2, 3.0, len(o))))
    alone = [(field.cast_rays(o, d, t_max=t).t, field.occluded(o, d, t_max=t)) for o, d, t in batches]

    def query(k):
        o, d, t = batches[k % len(batches)]
        return k, field.cast_rays(o, d, t_max=t).t, field.occluded(o, d, t_max=t)

    try:
        sys.setswitchinterval(1e-6)
        with ThreadPoolExecutor(4) as pool:
            together = list(pool.map(query, range(32)))
    finally:
        sys.setswitchinterval(interval)
    for k, t, occluded in together:
        assert np.array_equal(t, alone[k % len(batches)][0]), f"batch {k}: closest hits differ"
        assert np.array_equal(occluded, alone[k % len(batches)][1]), f"batch {k}: occlusion differs"
    o, d, t = batches[0]
    assert_exact(field, snap, o, d, t_max=t, label="threads")
