"""vlfgl.distributed against one process: the same rays and the same animation.

On this machine's cores: a LocalCluster of 2 worker processes x 1 thread (numba 1 thread each)
against the in-process field with numba's 2 threads. Rays: RAYS random rays through the bench's
room (from all around it through its bounds), traced as dask arrays in chunks of CHUNK rays
(the numpy rays sent from the client, as a user's would be), every answer compared with the
in-process field's; the per-task cost from a sweep of chunk sizes. The animation: the demo room's
FRAMES frames at 320x240, rendered frame by frame in process against render_frames on the
workers. The first computation on the cluster (each worker loading the saved field) is timed
apart; medians of cfg.repeats after it.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import log, timed
from .multihit import _through_rays
from .scenes import room

RAYS = 2_000_000
CHUNK = 250_000
SWEEP = (10_000, 50_000, 250_000, 1_000_000)
FRAMES = 24


def distributed(cfg) -> dict:
    import dask
    import dask.array as da
    from distributed import Client
    from distributed import wait as distributed_wait

    import vlfgl
    from vlfgl import distributed as vd
    from vlfgl.builtin import demo_camera, demo_lights, demo_scene

    backend = cfg.backends[0]
    where = Path(tempfile.mkdtemp(prefix="vlfgl-dask-"))
    res = {"rays": RAYS, "chunk": CHUNK, "frames": FRAMES, "backend": backend, "cores": os.cpu_count()}
    cluster = vd.local_cluster(2, threads=1)
    client = Client(cluster)
    try:
        bs = room()
        field = vlfgl.VisibilityField(bs.scene, backend=backend)
        field.save(where / "room")
        o, d = _through_rays(bs, RAYS, np.random.default_rng(5))
        field.cast_rays(o, d)

        def on_dask(chunk):
            hits = vd.cast_rays(where / "room", da.from_array(o, chunks=(chunk, 3)), da.from_array(d, chunks=(chunk, 3)))
            return dask.compute(hits["t"], hits["prim_id"])

        t0 = time.perf_counter()
        on_dask(CHUNK)
        res["first_compute_s"] = time.perf_counter() - t0
        want, local = timed(lambda: field.cast_rays(o, d), cfg.repeats)
        got, spread = timed(lambda: on_dask(CHUNK), cfg.repeats)
        res["rays_local"], res["rays_dask"] = local, spread
        res["rays_overhead"] = spread["median"] / local["median"] - 1.0
        res["rays_same"] = bool(np.array_equal(got[0], want.t) and np.array_equal(got[1], want.prim_id))
        log(f"  {RAYS:,} rays: in process {1e3 * local['median']:.0f} ms, 2 workers {1e3 * spread['median']:.0f} ms "
            f"(overhead {100 * res['rays_overhead']:+.0f}%; first compute {res['first_compute_s']:.2f} s); "
            f"same answers: {res['rays_same']}")
        # the same rays already on the workers (a pipeline that makes its rays there), the answers
        # left there too: the tracing's own overhead, without the transfers
        o_w = client.persist(da.from_array(o, chunks=(CHUNK, 3)))
        d_w = client.persist(da.from_array(d, chunks=(CHUNK, 3)))

        def on_workers():
            t = client.persist(vd.cast_rays(where / "room", o_w, d_w)["t"])
            distributed_wait(t)
            return t

        on_workers()
        _, kept = timed(on_workers, cfg.repeats)
        res["rays_on_workers"] = kept
        res["rays_on_workers_overhead"] = kept["median"] / local["median"] - 1.0
        log(f"  the same rays already on the workers, answers left there: {1e3 * kept['median']:.0f} ms "
            f"(overhead {100 * res['rays_on_workers_overhead']:+.0f}%)")
        res["sweep"] = []
        for chunk in SWEEP:
            _, s = timed(lambda: on_dask(chunk), cfg.repeats)
            tasks = -(-RAYS // chunk)
            res["sweep"].append({"chunk": chunk, "tasks": tasks, "seconds": s})
            log(f"    chunks of {chunk:,} ({tasks} tasks): {1e3 * s['median']:.0f} ms")
        field.close()

        scene, dyn, animate = demo_scene(1)
        demo = vlfgl.VisibilityField(scene, backend=backend)
        demo.save(where / "demo")
        cam, lights = demo_camera(320, 240), demo_lights()
        poses = []
        for f in range(FRAMES):
            animate(scene, f, FRAMES)
            poses.append({i: scene.mesh(i).pose.copy() for i in dyn})

        def frames_local():
            images = []
            for p in poses:
                for i, pose in p.items():
                    scene.set_pose(i, pose)
                demo.update()
                images.append(vlfgl.render(demo, cam, lights=lights).color)
            return images

        def frames_dask():
            return vd.render_frames(where / "demo", scene, cam, poses, client=client, progress=False, lights=lights)

        t0 = time.perf_counter()
        frames_dask()
        res["first_animation_s"] = time.perf_counter() - t0
        frames_local()
        imgs_local, local_f = timed(frames_local, cfg.repeats)
        imgs_dask, dask_f = timed(frames_dask, cfg.repeats)
        res["frames_local"], res["frames_dask"] = local_f, dask_f
        res["frames_overhead"] = dask_f["median"] / local_f["median"] - 1.0
        res["frames_same"] = all(np.array_equal(a, b) for a, b in zip(imgs_local, imgs_dask))
        log(f"  {FRAMES} frames 320x240: in process {local_f['median']:.2f} s, 2 workers {dask_f['median']:.2f} s "
            f"(overhead {100 * res['frames_overhead']:+.0f}%; first {res['first_animation_s']:.2f} s); "
            f"same images: {res['frames_same']}")
        demo.close()
    finally:
        client.close()
        cluster.close()
        shutil.rmtree(where, ignore_errors=True)
    return res
