"""The public API's surface: names reachable as the docs name them, objects that describe
themselves, the automatic backend."""


def test_the_public_names_are_reachable_and_described():
    """What the docs name as vlfgl.<name> works after a plain `import vlfgl` (a fresh process),
    and the main objects say what they hold."""
    import subprocess
    import sys

    code = ("import vlfgl; print(vlfgl.bruteforce.cast_rays_bruteforce.__name__, vlfgl.OrthographicCamera.__name__, "
            "vlfgl.video.write_mp4.__name__, vlfgl.bruteforce.list_intersections_bruteforce.__name__, "
            "vlfgl.interop.trimesh.RayMeshIntersector.__name__, vlfgl.interop.open3d.RaycastingScene.__name__, "
            "vlfgl.Intersections.__name__)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split() == ["cast_rays_bruteforce", "OrthographicCamera", "write_mp4",
                                  "list_intersections_bruteforce", "RayMeshIntersector", "RaycastingScene",
                                  "Intersections"]
    import numpy as np
    import trimesh

    import vlfgl

    s = vlfgl.Scene()
    s.add(trimesh.creation.icosphere(subdivisions=1))
    assert repr(s) == "Scene(1 meshes, 0 dynamic, 80 triangles)"
    f = vlfgl.VisibilityField(s, level=1, resolution=8, backend="cpu")
    assert repr(f).startswith("VisibilityField(cpu, level 1, 7 directions, resolution 8, 80 static triangles")
    cam = vlfgl.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0), 0.7, 8, 6)
    r = vlfgl.render(f, cam)
    assert repr(r).startswith("RenderResult(8x6, ") and "pixels hit" in repr(r)
    h = f.cast_rays(np.array([[0.0, 0.0, 4.0]]), np.array([[0.0, 0.0, -1.0]]))
    assert repr(h) == "RayHits(1 rays, 1 hit)"


def test_backend_auto_falls_back_to_the_cpu_tiler_and_says_why(monkeypatch, caplog):
    import trimesh

    import vlfgl
    import vlfgl.field as F
    from vlfgl.tiling import context

    def no_gl(*a, **k):
        raise context.GLUnavailable("no GL here (test)")

    monkeypatch.setattr(context, "get_context", no_gl)
    monkeypatch.setattr(F, "_AUTO_REASON_SAID", [])
    s = vlfgl.Scene()
    s.add(trimesh.creation.box())
    with caplog.at_level("WARNING", logger="vlfgl"):
        f1 = vlfgl.VisibilityField(s, level=1, resolution=8, backend="auto")
        f2 = vlfgl.VisibilityField(s, level=1, resolution=8, backend="auto")
    assert f1.backend == f2.backend == "cpu" and f1.stats()["backend"] == "cpu"
    said = [r for r in caplog.records if "no GL here" in r.getMessage()]
    assert len(said) == 1                              # once a process
