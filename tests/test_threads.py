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
    def answers(o, d, t):
        hits = field.cast_rays(o, d, t_max=t)
        return hits.t, hits.mesh_id, hits.prim_id, hits.uv, field.occluded(o, d, t_max=t)

    alone = [answers(*b) for b in batches]

    def query(k):
        return k, answers(*batches[k % len(batches)])

    try:
        sys.setswitchinterval(1e-6)
        with ThreadPoolExecutor(4) as pool:
            together = list(pool.map(query, range(32)))
    finally:
        sys.setswitchinterval(interval)
    for k, got in together:
        for name, x, y in zip(("t", "mesh_id", "prim_id", "uv", "occluded"), got, alone[k % len(batches)]):
            assert np.array_equal(x, y), f"batch {k}: {name} differs"
    o, d, t = batches[0]
    assert_exact(field, snap, o, d, t_max=t, label="threads")


def test_pencil_queries_from_several_threads():
    """A point light's pencil queried from several threads at once: each answer as alone."""
    interval = sys.getswitchinterval()
    scene = vlfgl.Scene()
    for name, mesh in list(procedural_meshes().items())[:3]:
        scene.add(mesh, name=name)
    field = vlfgl.VisibilityField(scene, level=2, resolution=24, backend="cpu")
    snap = Snapshot(scene)
    lo, hi = snap.tris.reshape(-1, 3).min(axis=0), snap.tris.reshape(-1, 3).max(axis=0)
    pencil = field.pencil(0.5 * (lo + hi) + 0.1 * (hi - lo), resolution=16)
    rng = np.random.default_rng(4)
    batches = [rng.normal(size=(300, 3)) for _ in range(6)]
    def answers(hits):
        return hits.t, hits.mesh_id, hits.prim_id

    alone = [answers(pencil.cast_rays(d)) for d in batches]

    def query(k):
        return k, answers(pencil.cast_rays(batches[k % len(batches)]))

    try:
        sys.setswitchinterval(1e-6)
        with ThreadPoolExecutor(4) as pool:
            together = list(pool.map(query, range(400)))
    finally:
        sys.setswitchinterval(interval)
    for k, got in together:
        for name, x, y in zip(("t", "mesh_id", "prim_id"), got, alone[k % len(batches)]):
            assert np.array_equal(x, y), f"batch {k}: {name} differs"
    c = pencil.centre
    assert_exact(field, snap, np.broadcast_to(c, batches[0].shape), batches[0], label="pencil threads")
