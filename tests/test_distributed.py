"""vlfgl.distributed on a LocalCluster of two worker processes (started here, on the loopback
interface): ray batches as dask arrays and an animation's frames, every answer compared with the
in-process field's; a worker killed mid-run; a worker that cannot open the field."""
import os
import shutil
import signal

import numpy as np
import pytest
import trimesh.creation as tc

import vlfgl
from support.rays import random_rays
from support.scenes import pose

distributed = pytest.importorskip("distributed")
da = pytest.importorskip("dask.array")
import dask  # noqa: E402

from vlfgl import distributed as vd  # noqa: E402


@pytest.fixture(scope="module")
def client():
    before = os.environ.get("NUMBA_NUM_THREADS")
    cluster = vd.local_cluster(2, threads=1)
    # the workers' numba setting stays theirs: in this process it would break numba, whose
    # threads are running (the whole suite after this module failed so, once)
    assert os.environ.get("NUMBA_NUM_THREADS") == before
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


def _scene():
    sc = vlfgl.Scene()
    sc.add(tc.icosphere(3))
    sc.add(tc.box(extents=(6.0, 0.2, 6.0)), pose=pose(offset=(0.0, -1.2, 0.0)))
    sc.add(tc.capsule(height=0.8, radius=0.3), dynamic=True, pose=pose(offset=(1.6, 0.0, 0.0)))
    return sc


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    sc = _scene()
    field = vlfgl.VisibilityField(sc, level=2, resolution=16, backend="cpu")
    path = tmp_path_factory.mktemp("dask") / "field"
    field.save(path)
    return sc, field, path


def test_ray_batches_answer_as_the_field_does(client, saved):
    sc, field, path = saved
    rng = np.random.default_rng(0)
    o, d = random_rays(sc.all_triangles()[0], 40_000, rng)
    lo = rng.uniform(0.0, 0.5, len(o))
    hits = vd.cast_rays(path, da.from_array(o, chunks=(7_000, 3)), da.from_array(d, chunks=(7_000, 3)), t_min=lo)
    assert isinstance(hits["t"], da.Array)
    got = dict(zip(hits, dask.compute(*hits.values())))
    want = field.cast_rays(o, d, t_min=lo)
    for name in ("t", "mesh_id", "prim_id", "uv", "normal"):
        assert np.array_equal(got[name], getattr(want, name)), name
    occ = vd.occluded(path, o, d, t_max=1.5).compute()
    assert np.array_equal(occ, field.occluded(o, d, t_max=1.5))
    with pytest.raises(ValueError, match="directions"):
        vd.cast_rays(path, o, d[:10])
    with pytest.raises(ValueError, match="t_max"):
        vd.occluded(path, o, d, t_max=np.ones(3))
    with pytest.raises(ValueError, match="no field.json"):
        vd.cast_rays(path.parent / "nothing", o, d)


def test_frames_rendered_on_the_workers_are_the_local_ones(client, saved, tmp_path):
    sc, field, path = saved
    cam = vlfgl.Camera.look_at(eye=(0.0, 1.0, 5.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), yfov=0.9,
                               width=48, height=36)
    frames = [{2: pose((0, 1, 0), 0.5 * k, (1.6 * np.cos(k), 0.0, 1.6 * np.sin(k)))} for k in range(5)]
    images = vd.render_frames(path, sc, cam, frames, progress=False)
    local = vlfgl.VisibilityField.load(path, _scene())
    for k, poses in enumerate(frames):
        local.scene.set_pose(2, poses[2])
        local.update()
        assert np.array_equal(images[k], vlfgl.render(local, cam).color), k
    out = vd.render_animation(path, sc, cam, frames, tmp_path / "a.gif", fps=5, progress=False)
    assert out.stat().st_size > 0
    with pytest.raises(ValueError, match="not a dynamic mesh"):
        vd.render_frames(path, sc, cam, [{0: np.eye(4)}])
    with pytest.raises(ValueError, match="out"):
        vd.render_animation(path, sc, cam, frames, tmp_path / "a.png")


def test_a_worker_killed_mid_run(client, saved):
    """One of the two workers is killed once the first chunks are done: the scheduler runs its
    tasks on the other (and on the one its nanny starts again); the answers are complete and
    the same."""
    sc, field, path = saved
    rng = np.random.default_rng(1)
    o, d = random_rays(sc.all_triangles()[0], 400_000, rng)
    t = vd.cast_rays(path, da.from_array(o, chunks=(5_000, 3)), da.from_array(d, chunks=(5_000, 3)))["t"]
    futures = client.compute(t.to_delayed().ravel().tolist())
    distributed.wait(futures, return_when="FIRST_COMPLETED")
    busy = [w for w, tasks in client.processing().items() if tasks]
    assert busy, "every chunk finished before a worker could be killed"
    pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
    os.kill(pid, signal.SIGKILL)
    got = np.concatenate(client.gather(futures))
    assert np.array_equal(got, field.cast_rays(o, d).t)


def test_a_worker_without_the_field_says_which_path(client, saved, tmp_path):
    sc, field, path = saved
    copy = tmp_path / "copy"
    shutil.copytree(path, copy)
    lazy = vd.occluded(copy, np.zeros((10, 3)), np.ones((10, 3)))      # checked here: the file is there
    shutil.rmtree(copy)                                                 # ... and gone on the workers
    with pytest.raises(ValueError, match=f"{copy}.*no field.json.*worker tcp://127.0.0.1"):
        lazy.compute()


def test_the_demo_renders_its_frames_on_local_workers(tmp_path, capsys):
    from vlfgl.cli import main

    out = tmp_path / "demo"
    code = main(["demo", "--out", str(out), "--workers", "2", "--frames", "3", "--width", "48", "--height", "36",
                 "--backend", "cpu", "--level", "1", "--resolution", "16", "--ao", "0", "--spp", "1",
                 "--no-progress"])
    assert code == 0
    assert "3 frames on 2 Dask workers" in capsys.readouterr().out
    assert (out / "animation.mp4").stat().st_size > 0 and (out / "field" / "field.json").exists()
    assert main(["demo", "--workers", "0"]) == 2
    assert capsys.readouterr().err.strip().endswith("workers: expected an integer >= 1, got 0")
