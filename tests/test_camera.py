"""Camera conventions: pyrender's pose and projection, pixel centres, framing, bad input."""
import math
import os

import numpy as np
import pytest

from vlfgl.camera import Camera, frame_bounds


def _pose(angle=0.3, t=(1.0, 2.0, 3.0)):
    c, s = math.cos(angle), math.sin(angle)
    p = np.eye(4)
    p[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    p[:3, 3] = t
    return p


def test_rays_are_row_major_from_the_top_left_through_pixel_centres():
    cam = Camera(math.radians(60), 4, 3, np.eye(4))
    o, d = cam.generate_rays()
    assert o.shape == (12, 3) and d.shape == (12, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.allclose(o, 0.0)
    # Row 0 is the top row (+Y), column 0 the left (-X); all rays go down -Z.
    assert d[0, 0] < 0 and d[0, 1] > 0 and d[3, 0] > 0 and d[3, 1] > 0
    assert d[-1, 0] > 0 and d[-1, 1] < 0
    assert np.all(d[:, 2] < 0)
    # The pixel centre of (row 1, column 2) of a 4x3 image: ndc x = 2*2.5/4-1, y = 1-2*1.5/3.
    ty = math.tan(math.radians(30))
    want = np.array([(2 * 2.5 / 4 - 1) * ty * 4 / 3, (1 - 2 * 1.5 / 3) * ty, -1.0])
    assert np.allclose(d[1 * 4 + 2], want / np.linalg.norm(want))


def test_unnormalised_rays_have_t_equal_to_depth_and_project_to_pixel_centres():
    cam = Camera(math.radians(45), 7, 5, _pose())
    o, d = cam.generate_rays(normalize=False)
    pts = o + d * 2.5
    assert np.allclose(cam.depth_of(pts), 2.5)
    px = cam.project(pts)
    cols, rows = np.meshgrid(np.arange(7) + 0.5, np.arange(5) + 0.5)
    assert np.allclose(px[:, 0], cols.ravel()) and np.allclose(px[:, 1], rows.ravel())
    # Odd sizes: the centre pixel looks straight ahead.
    _, du = cam.generate_rays()
    assert np.allclose(du[2 * 7 + 3], cam.forward)


def test_matches_pyrender_projection_matrix():
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    pyrender = pytest.importorskip("pyrender")
    cam = Camera(math.radians(55), 40, 30, _pose(0.7, (0.3, -1.0, 4.0)), znear=0.1)
    P = pyrender.PerspectiveCamera(yfov=cam.yfov, znear=0.1).get_projection_matrix(40, 30)
    o, d = cam.generate_rays()
    pts = o + d * 3.0
    clip = (np.linalg.inv(cam.pose) @ np.c_[pts, np.ones(len(pts))].T).T @ P.T
    ndc = clip[:, :2] / clip[:, 3:4]
    # OpenGL window coordinates have y up; image rows go down.
    col = (ndc[:, 0] + 1) / 2 * 40
    row = (1 - ndc[:, 1]) / 2 * 30
    cols, rows = np.meshgrid(np.arange(40) + 0.5, np.arange(30) + 0.5)
    assert np.allclose(col, cols.ravel()) and np.allclose(row, rows.ravel())


def test_ray_window_clips_at_znear_and_zfar_depths():
    cam = Camera(math.radians(70), 9, 6, _pose(), znear=0.5, zfar=8.0)
    o, d = cam.generate_rays()
    lo, hi = cam.ray_window(d)
    assert np.allclose(cam.depth_of(o + d * lo[:, None]), 0.5)
    assert np.allclose(cam.depth_of(o + d * hi[:, None]), 8.0)


def test_look_at_points_the_camera_at_the_target():
    cam = Camera.look_at((3, 4, 5), (1, 1, 1), (0, 1, 0), math.radians(40), 32, 24)
    f = np.array([1, 1, 1.0]) - [3, 4, 5]
    assert np.allclose(cam.forward, f / np.linalg.norm(f))
    up = cam.pose[:3, 1]
    assert up[1] > 0 and abs(np.dot(up, cam.forward)) < 1e-12
    assert np.allclose(cam.pose[:3, :3] @ cam.pose[:3, :3].T, np.eye(3))
    assert np.linalg.det(cam.pose[:3, :3]) > 0
    px = cam.project(np.array([[1.0, 1.0, 1.0]]))
    assert np.allclose(px, [[16, 12]])


@pytest.mark.parametrize("scale", [0.15, 1.0, 170.0, 5000.0])
def test_frame_bounds_sees_every_corner_at_any_scale(scale):
    b = np.array([[-0.4, 0.1, -0.2], [0.6, 1.0, 0.3]]) * scale + scale * 0.5
    for direction in [(0.55, 0.4, 1.0), (0, 0, 1), (-1, 0.2, 0), (0, 1, 0)]:
        cam = frame_bounds(b, math.radians(50), 80, 60, direction=direction)
        corners = np.array([[b[i][0], b[j][1], b[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        px = cam.project(corners)
        assert np.all(px >= 0) and np.all(px[:, 0] <= 80) and np.all(px[:, 1] <= 60), direction
        assert np.all(cam.depth_of(corners) > cam.znear)
        # Not absurdly far: the box fills a fair part of the frame.
        span = px.max(0) - px.min(0)
        assert span[0] > 0.4 * 80 or span[1] > 0.4 * 60


def test_from_pyrender_node_and_bare_camera():
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    pyrender = pytest.importorskip("pyrender")
    pose = _pose(1.1, (0.0, 0.5, -2.0))
    pc = pyrender.PerspectiveCamera(yfov=0.9, znear=0.01, aspectRatio=16 / 9)
    node = pyrender.Node(camera=pc, matrix=pose)
    a = Camera.from_pyrender(node, height=90)
    b = Camera.from_pyrender(pc, pose=pose, width=160)
    for cam in (a, b):
        assert (cam.width, cam.height) == (160, 90)
        assert cam.yfov == 0.9 and cam.znear == 0.01 and cam.zfar is None
        assert np.allclose(cam.pose, pose)
    assert np.allclose(a.generate_rays()[1], b.generate_rays()[1])
    with pytest.raises(ValueError, match="aspectRatio"):
        Camera.from_pyrender(pc, pose=pose, width=100, height=100)
    with pytest.raises(ValueError, match="pose"):
        Camera.from_pyrender(pc)
    with pytest.raises(ValueError, match="node_or_camera"):
        Camera.from_pyrender(pyrender.Node(matrix=pose))
    back = a.to_pyrender()
    assert back.yfov == a.yfov and abs(back.aspectRatio - 16 / 9) < 1e-12


@pytest.mark.parametrize("kwargs, name", [
    (dict(pose=np.eye(3)), "pose"),
    (dict(pose=np.zeros((4, 4))), "pose"),
    (dict(pose=np.full((4, 4), np.nan)), "pose"),
    (dict(width=0), "width"),
    (dict(width=-3), "width"),
    (dict(height=2.5), "height"),
    (dict(height=True), "height"),
    (dict(yfov=0.0), "yfov"),
    (dict(yfov=math.pi), "yfov"),
    (dict(znear=-1.0), "znear"),
    (dict(zfar=0.01), "zfar"),
])
def test_bad_input_names_the_argument(kwargs, name):
    args = dict(yfov=1.0, width=8, height=6, pose=np.eye(4))
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        Camera(**args)


def test_bad_look_at_and_bounds():
    with pytest.raises(ValueError, match="target"):
        Camera.look_at((1, 1, 1), (1, 1, 1))
    with pytest.raises(ValueError, match="up"):
        Camera.look_at((0, 5, 0), (0, 0, 0), up=(0, 1, 0))
    with pytest.raises(ValueError, match="bounds"):
        frame_bounds(np.zeros(3))
    with pytest.raises(ValueError, match="bounds"):
        frame_bounds([[1, 1, 1], [0, 0, 0]])


# -- parallel views ------------------------------------------------------------------------------
def test_orthographic_rays_are_parallel_from_the_pixel_centres_of_the_camera_plane():
    from vlfgl.camera import OrthographicCamera

    cam = Camera.orthographic(2.0, 1.5, 4, 3, _pose(0.4, (1.0, -2.0, 0.5)))
    assert isinstance(cam, OrthographicCamera) and isinstance(cam, Camera)
    o, d = cam.generate_rays()
    assert np.allclose(d, cam.forward) and np.allclose(np.linalg.norm(d, axis=1), 1.0)
    local = (np.linalg.inv(cam.pose) @ np.c_[o, np.ones(len(o))].T).T[:, :3]
    xs = (2.0 * (np.arange(4) + 0.5) / 4 - 1.0) * 2.0
    ys = (1.0 - 2.0 * (np.arange(3) + 0.5) / 3) * 1.5
    assert np.allclose(local[:, 0], np.tile(xs, 3)) and np.allclose(local[:, 1], np.repeat(ys, 4))
    assert np.allclose(local[:, 2], 0.0)
    pts = o + d * 2.5
    assert np.allclose(cam.depth_of(pts), 2.5)
    cols, rows = np.meshgrid(np.arange(4) + 0.5, np.arange(3) + 0.5)
    px = cam.project(pts)
    assert np.allclose(px[:, 0], cols.ravel()) and np.allclose(px[:, 1], rows.ravel())
    t_min, t_max = Camera.orthographic(1.0, 1.0, 2, 2, np.eye(4), znear=0.5, zfar=3.0).ray_window(d[:4] * 0 + [0, 0, -1])
    assert np.allclose(t_min, 0.5) and np.allclose(t_max, 3.0)
    assert np.allclose(cam.pixel_footprint([1.0, 100.0]), 1.0)
    assert cam.footprint_model == (1.0, 0.0)


def test_orthographic_matches_pyrender_projection_and_round_trips():
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    pyrender = pytest.importorskip("pyrender")
    cam = Camera.orthographic(1.2, 0.9, 40, 30, _pose(0.7, (0.3, -1.0, 4.0)), znear=0.1, zfar=20.0)
    P = cam.to_pyrender().get_projection_matrix(40, 30)
    o, d = cam.generate_rays()
    pts = o + d * 3.0
    clip = (np.linalg.inv(cam.pose) @ np.c_[pts, np.ones(len(pts))].T).T @ P.T
    ndc = clip[:, :2] / clip[:, 3:4]
    cols, rows = np.meshgrid(np.arange(40) + 0.5, np.arange(30) + 0.5)
    assert np.allclose((ndc[:, 0] + 1) / 2 * 40, cols.ravel()) and np.allclose((1 - ndc[:, 1]) / 2 * 30, rows.ravel())
    back = Camera.from_pyrender(pyrender.OrthographicCamera(xmag=1.2, ymag=0.9, znear=0.1, zfar=20.0), pose=cam.pose)
    assert type(back) is type(cam) and (back.width, back.height) == (640, 480)
    assert (back.xmag, back.ymag, back.znear, back.zfar) == (1.2, 0.9, 0.1, 20.0)


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_orthographic_frame_bounds_sees_every_corner(scale):
    from vlfgl.camera import OrthographicCamera

    b = np.array([[-1.0, 0.0, -2.0], [3.0, 0.5, 1.0]]) * scale
    cam = OrthographicCamera.frame_bounds(b, direction=(0.3, 0.5, 1.0), width=64, height=48)
    corners = np.array([[b[i][0], b[j][1], b[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    px = cam.project(corners)
    assert np.all((px[:, 0] > 0) & (px[:, 0] < 64) & (px[:, 1] > 0) & (px[:, 1] < 48))
    assert np.all(cam.depth_of(corners) > cam.znear)
    assert np.allclose(cam.forward, -np.array([0.3, 0.5, 1.0]) / np.linalg.norm([0.3, 0.5, 1.0]))


@pytest.mark.parametrize("kwargs, name", [({"xmag": 0.0}, "xmag"), ({"ymag": -1.0}, "ymag"),
                                          ({"xmag": np.inf}, "xmag"), ({"ymag": "x"}, "ymag"),
                                          ({"width": 0}, "width")])
def test_bad_orthographic_input_names_the_argument(kwargs, name):
    args = {"xmag": 1.0, "ymag": 1.0, "width": 8, "height": 8, **kwargs}
    with pytest.raises(ValueError, match=name):
        Camera.orthographic(**args)
