"""vlfgl's images against pyrender's on real scenes, and the metrics' own behaviour."""
import json
import math

import numpy as np
import pytest
import trimesh

from vlfgl import Scene, VisibilityField
from vlfgl.camera import frame_bounds
from vlfgl.compare import compare, depth_metrics, psnr

from support.scenes import shared_scene


def _load(name):
    path = shared_scene(name)
    return Scene.from_trimesh(trimesh.load(path, force="scene"))


# Three views each: front-right-above, from the side, from below-behind.
VIEWS = [(0.55, 0.4, 1.0), (1.0, 0.1, -0.2), (-0.4, -0.6, -1.0)]


@pytest.mark.parametrize("name", ["bunny.ply", "Duck.glb", "fuze.obj", "teapot.stl"])
def test_depth_matches_pyrender_from_several_views(name, tmp_path):
    scene = _load(name)
    field = VisibilityField(scene, level=2, resolution=32, backend="cpu")
    for i, view in enumerate(VIEWS):
        cam = frame_bounds(scene.bounds(), math.radians(45), 120, 90, direction=view)
        m = compare(scene, cam, field=field, out=tmp_path / f"v{i}" if i == 0 else None, verbose=False)
        assert m["hit_reference"] > 0.05 * m["pixels"], (name, view)      # the object is in view
        assert m["depth_compared"] > 0.5 * m["hit_reference"], (name, view)
        assert m["mask_iou"] >= 0.99, (name, view, m["mask_iou"])
        assert m["depth_agreement"] >= 0.99, (name, view, m["depth_agreement"])
        assert m["depth_rel_error_median"] < 1e-4, (name, view)
        assert m["psnr_hit"] > 18.0, (name, view, m["psnr_hit"])          # same colours, roughly
    saved = json.loads((tmp_path / "v0" / "metrics.json").read_text())
    assert saved["mask_iou"] >= 0.99 and "psnr" in saved
    import imageio.v3 as iio

    sbs = iio.imread(tmp_path / "v0" / "side_by_side.png")
    assert sbs.shape == (90 + 32, 360, 3)          # the panels, a caption strip and a legend strip


def test_builtin_scene_matches_pyrender_without_files(tmp_path):
    from vlfgl.builtin import demo_camera, demo_lights, demo_scene

    scene, _, _ = demo_scene(detail=0)
    cam = demo_camera(96, 72)
    m = compare(scene, cam, lights=demo_lights(), out=tmp_path, level=2, resolution=32,
                backend="cpu", verbose=False)
    assert m["mask_iou"] == 1.0                     # a closed room: every ray hits
    assert m["depth_agreement"] >= 0.99
    assert m["psnr"] > 15.0


class _SkewedField:
    """A field whose depths are 1% too far: compare must notice."""

    def __init__(self, field):
        self.field = field
        self.scene = field.scene

    def cast_rays(self, origins, directions, t_min=0.0, t_max=np.inf):
        hits = self.field.cast_rays(origins, directions, t_min=t_min, t_max=t_max)
        hits.t = hits.t * 1.01
        return hits

    def occluded(self, *args, **kwargs):
        return self.field.occluded(*args, **kwargs)

    def stats(self):
        return {}


def test_compare_detects_wrong_depths():
    scene = Scene()
    scene.add(trimesh.creation.icosphere(subdivisions=3, radius=1.0))
    field = VisibilityField(scene, level=2, resolution=32, backend="cpu")
    cam = frame_bounds(scene.bounds(), math.radians(45), 128, 96)
    assert compare(scene, cam, field=field, verbose=False)["depth_agreement"] >= 0.99
    m = compare(scene, cam, field=_SkewedField(field), verbose=False)
    assert m["mask_iou"] >= 0.99              # same silhouette ...
    assert m["depth_agreement"] < 0.5         # ... but 1% too deep


def test_depth_metrics_by_construction():
    z = np.zeros((20, 20))
    z[5:15, 5:15] = 2.0
    m = depth_metrics(z, z)
    assert m["mask_iou"] == 1.0 and m["depth_agreement"] == 1.0
    assert m["depth_compared"] == 8 * 8                  # the 3x3-interior of the 10x10 square
    shifted = np.zeros_like(z)
    shifted[5:15, 6:16] = 2.0
    assert depth_metrics(shifted, z)["mask_iou"] == pytest.approx(90 / 110)
    assert depth_metrics(z * 1.001, z)["depth_agreement"] == 1.0      # within 0.2%
    assert depth_metrics(z * 1.01, z)["depth_agreement"] == 0.0       # 1% off a flat surface
    # A slope: depth grows 1% a pixel, so a 0.5% difference is within half a pixel's footprint
    # (plus 0.2%), and 1% is not.
    ramp = np.where(z > 0, 2.0 * 1.01 ** np.arange(20)[None, :], 0.0)
    assert depth_metrics(ramp * 1.005, ramp)["depth_agreement"] == 1.0
    assert depth_metrics(ramp * 1.01, ramp)["depth_agreement"] == 0.0
    # A depth step (an object in front of another) is skipped, not counted as disagreement.
    step = z.copy()
    step[5:15, 10:15] = 4.0
    m = depth_metrics(step, step)
    assert m["depth_skipped_jump"] == 2 * 8 and m["depth_agreement"] == 1.0
    with pytest.raises(ValueError, match="ref_depth"):
        depth_metrics(z, z[:5])


def test_psnr():
    a = np.zeros((4, 4, 3), np.uint8)
    assert psnr(a, a) == math.inf
    b = a.copy()
    b[0, 0, 0] = 255
    assert psnr(a, b) == pytest.approx(10 * math.log10(48))


def test_compare_leaves_the_gl_backend_working():
    # pyrender terminates the EGL device display that vlfgl's GL backend shares; the reference
    # renderer must leave the field's context alive and current.
    from support.gl import gl_unavailable_reason
    from vlfgl.builtin import demo_camera, demo_lights, demo_scene
    from vlfgl.rendering import render

    reason = gl_unavailable_reason()
    if reason is not None:
        pytest.skip(f"GLUnavailable: {reason}")
    scene, _, animate = demo_scene(detail=0)
    field = VisibilityField(scene, level=2, resolution=32, backend="gl")
    cam = demo_camera(48, 36)
    for frame in range(2):
        m = compare(scene, cam, field=field, lights=demo_lights(), verbose=False)
        assert m["depth_agreement"] >= 0.99
        animate(scene, frame + 1, 8)
        field.update()                          # GL work after pyrender has run
    cpu = VisibilityField(scene, level=2, resolution=32, backend="cpu")
    assert np.array_equal(render(field, cam).depth, render(cpu, cam).depth)


@pytest.mark.parametrize("view", VIEWS)
def test_orthographic_depth_matches_pyrender(view, tmp_path):
    """A parallel view (pyrender's OrthographicCamera) of a few solids: the same pixels hit and
    the same depths; the field stores the view's direction."""
    from vlfgl.camera import OrthographicCamera

    scene = Scene()
    scene.add(trimesh.creation.icosphere(subdivisions=3, radius=0.6))
    box = trimesh.creation.box(extents=(1.5, 0.2, 0.9))
    box.apply_translation([0.4, -0.7, 0.2])
    scene.add(box)
    torus = trimesh.creation.torus(0.5, 0.15)
    torus.apply_translation([-0.8, 0.5, -0.3])
    scene.add(torus)
    cam = OrthographicCamera.frame_bounds(scene.bounds(), direction=view, width=120, height=90)
    field = VisibilityField(scene, level=2, resolution=32, backend="cpu", extra_directions=[cam.forward])
    m = compare(scene, cam, field=field, out=tmp_path, verbose=False)
    assert m["hit_reference"] > 0.2 * m["pixels"], view
    assert m["mask_iou"] >= 0.99, (view, m["mask_iou"])
    assert m["depth_agreement"] >= 0.99, (view, m["depth_agreement"])
    assert m["depth_rel_error_median"] < 1e-4, (view, m["depth_rel_error_median"])
    assert json.loads((tmp_path / "metrics.json").read_text())["yfov"] is None


def test_a_pyrender_scene_becomes_the_same_vlfgl_scene():
    """Scene.from_pyrender: every mesh node's triangles at its world pose (here the pyrender
    scene vlfgl builds for its own comparisons): the same hits as the scene it came from; the
    nodes named as dynamic move."""
    import math

    from vlfgl import Camera
    from vlfgl.interop.pyrender import build_pyrender_scene

    scene = Scene()
    scene.add(trimesh.creation.icosphere(subdivisions=2, radius=0.6), name="ball")
    box = trimesh.creation.box(extents=(1.5, 0.2, 0.9))
    scene.add(box, pose=np.array([[0.0, -1, 0, 0.4], [1, 0, 0, -0.7], [0, 0, 1, 0.2], [0, 0, 0, 1]]), name="crate")
    cam = Camera.look_at((2.0, 1.5, 3.0), (0.0, 0.0, 0.0), (0, 1, 0), math.radians(50), 48, 36)
    pr = build_pyrender_scene(scene, cam)
    back = Scene.from_pyrender(pr, dynamic=["crate"])
    assert len(back) == 2 and {m.name: m.dynamic for m in back.meshes} == {"ball": False, "crate": True}
    o, d = cam.generate_rays()
    a = VisibilityField(scene, level=2, resolution=16, backend="cpu").cast_rays(o, d)
    b = VisibilityField(back, level=2, resolution=16, backend="cpu").cast_rays(o, d)
    assert np.isfinite(a.t).sum() > 100
    assert np.array_equal(np.isfinite(a.t), np.isfinite(b.t))
    assert np.allclose(a.t[np.isfinite(a.t)], b.t[np.isfinite(b.t)], rtol=1e-6)
    with pytest.raises(ValueError, match="pr_scene"):
        Scene.from_pyrender("not a scene")
