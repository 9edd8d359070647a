"""Queries from several threads on one field: each gets its own answers. (numba runs the
parallel kernels without the GIL, and a query keeps buffers and caches on the field between its kernels
and between calls: without the field's query lock, threads shared them.)"""
from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np

import vlfgl
from support.oracle import Snapshot, assert_exact
from support.rays import random_rays
from support.scenes import procedural_meshes

THREADS = 4


def _small_field():
    scene = vlfgl.Scene()
    for name, mesh in list(procedural_meshes().items())[:3]:
        scene.add(mesh, name=name)
    return vlfgl.VisibilityField(scene, level=2, resolution=24, backend="cpu"), Snapshot(scene)


def _assert_as_alone(query, n_batches, n_queries, names):
    """query(k): the answers (named ``names``) to batch k. Each batch's, asked n_queries times
    in turn from THREADS threads that switch as often as the interpreter allows, must equal
    its answers asked alone."""
    alone = [query(k) for k in range(n_batches)]
    interval = sys.getswitchinterval()
    try:
        sys.setswitchinterval(1e-6)
        with ThreadPoolExecutor(THREADS) as pool:
            together = list(pool.map(lambda k: query(k % n_batches), range(n_queries)))
    finally:
        sys.setswitchinterval(interval)
    for k, got in enumerate(together):
        for name, x, y in zip(names, got, alone[k % n_batches]):
            assert np.array_equal(x, y), f"query {k} (batch {k % n_batches}): {name} differs"


def test_queries_from_several_threads_on_one_field(monkeypatch):
    import vlfgl.field

    # many small sorted blocks: the threads' calls interleave between the kernels of one query
    monkeypatch.setattr(vlfgl.field, "SORT_BLOCK", 97)
    field, snap = _small_field()
    rng = np.random.default_rng(3)
    batches = []
    for k in range(8):
        o, d = random_rays(snap.tris, 1500, rng, outside=0.3)     # incoherent: traced sorted
        if k % 2:
            d = np.tile(d[0], (len(d), 1))                          # one direction: its columns shared
        batches.append((o, d, rng.uniform(0.2, 3.0, len(o))))

    def query(k):
        o, d, t = batches[k]
        hits = field.cast_rays(o, d, t_max=t)
        return hits.t, hits.mesh_id, hits.prim_id, hits.uv, field.occluded(o, d, t_max=t)

    _assert_as_alone(query, len(batches), 32, ("t", "mesh_id", "prim_id", "uv", "occluded"))
    o, d, t = batches[0]
    assert_exact(field, snap, o, d, t_max=t, label="threads")


def test_pencil_queries_from_several_threads():
    """A point light's pencil queried from several threads at once: each answer as alone (its
    hits' triangles are the pencil's scratch until named)."""
    field, snap = _small_field()
    lo, hi = snap.tris.reshape(-1, 3).min(axis=0), snap.tris.reshape(-1, 3).max(axis=0)
    pencil = field.pencil(0.5 * (lo + hi) + 0.1 * (hi - lo), resolution=16)
    rng = np.random.default_rng(4)
    batches = [rng.normal(size=(300, 3)) for _ in range(6)]

    def query(k):
        hits = pencil.cast_rays(batches[k])
        return hits.t, hits.mesh_id, hits.prim_id

    _assert_as_alone(query, len(batches), 400, ("t", "mesh_id", "prim_id"))
    assert_exact(field, snap, np.broadcast_to(pencil.centre, batches[0].shape), batches[0], label="pencil threads")
