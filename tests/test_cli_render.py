"""`vlfgl render`, `vlfgl demo` and `vlfgl compare` run headless and write real pictures."""
import json

import imageio.v3 as iio
import numpy as np
import pytest

from support.scenes import shared_scene
from vlfgl.cli import main

# Small and quick everywhere: exactness does not depend on the field's size.
FIELD = ["--backend", "cpu", "--level", "2", "--resolution", "32"]


def _assert_picture(path, shape=None, needs_background=False):
    img = iio.imread(path)
    if shape is not None:
        assert img.shape[:2] == shape
    assert img.ndim == 3 and img.dtype == np.uint8
    lit = img.reshape(-1, img.shape[-1])[:, :3].astype(int).sum(axis=1) > 30
    assert lit.mean() > 0.05, f"{path}: nearly blank"
    assert img.std() > 10, f"{path}: flat"
    if needs_background:
        assert (~lit).mean() > 0.05, f"{path}: the object fills the frame, framing is off"
    return img


@pytest.mark.parametrize("name", ["Duck.glb", "fuze.obj", "teapot.stl", "bunny.ply", "CesiumMilkTruck.glb"])
def test_render_files(name, tmp_path):
    path = shared_scene(name)
    out = tmp_path / "img.png"
    assert main(["render", str(path), "--out", str(out), "--width", "64", "--height", "48", *FIELD]) == 0
    _assert_picture(out, (48, 64), needs_background=True)


def test_render_builtin_with_options(tmp_path, capsys):
    out = tmp_path / "sub" / "room.png"
    depth = tmp_path / "depth.png"
    rc = main(["render", "builtin", "--out", str(out), "--width", "80", "--height", "60",
               "--reflections", "1", "--ao", "4", "--depth-out", str(depth), *FIELD])
    assert rc == 0
    img = _assert_picture(out, (60, 80))
    _assert_picture(depth, (60, 80))
    assert "triangles" in capsys.readouterr().out
    # --eye/--target move the camera: a different picture.
    out2 = tmp_path / "room2.png"
    assert main(["render", "builtin", "--out", str(out2), "--width", "80", "--height", "60",
                 "--eye", "3", "2", "3", "--target", "-2", "1", "-3", "--no-shadows", *FIELD]) == 0
    assert not np.array_equal(iio.imread(out2), img)


def test_render_ortho_with_a_sun(tmp_path, capsys):
    """--ortho: a parallel view framing the scene; --sun: a directional light whose shadow falls
    on the floor; the field stores both directions."""
    import trimesh

    floor = trimesh.creation.box(extents=(4.0, 0.1, 4.0))
    block = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    block.apply_translation([0.0, 0.55, 0.0])
    path = tmp_path / "block.ply"
    trimesh.util.concatenate([floor, block]).export(path)
    lit, shaded = tmp_path / "ortho.png", tmp_path / "ortho_sun.png"
    args = ["render", str(path), "--width", "80", "--height", "60", "--ortho", "--eye", "3", "4", "5", *FIELD]
    assert main([*args, "--out", str(lit)]) == 0
    assert ", 1 extra direction)" in capsys.readouterr().out
    assert main([*args, "--out", str(shaded), "--sun", "-1", "-2", "0.5"]) == 0
    assert ", 2 extra directions)" in capsys.readouterr().out
    a, b = _assert_picture(lit, (60, 80)), _assert_picture(shaded, (60, 80))
    assert not np.array_equal(a, b)
    rc = main([*args, "--out", str(tmp_path / "x.png"), "--sun", "0", "0", "0"])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("vlfgl render: error: direction") and err.count("\n") == 1, err


def test_render_rejects_a_missing_file_in_one_line(tmp_path, capsys):
    rc = main(["render", str(tmp_path / "nope.glb"), "--out", str(tmp_path / "x.png"), *FIELD])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("vlfgl render: error: scene: no such file") and err.count("\n") == 1, err
    assert not (tmp_path / "x.png").exists()


def test_a_bad_value_is_one_line_not_a_traceback(tmp_path, capsys):
    rc = main(["render", "builtin", "--out", str(tmp_path / "x.png"), "--yfov", "200", *FIELD])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith("vlfgl render: error: yfov") and err.count("\n") == 1, err


def test_version_debug_and_python_dash_m(tmp_path, capsys):
    import subprocess
    import sys

    import vlfgl

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"vlfgl {vlfgl.__version__}"
    # a mistake: one line by default, the traceback with --debug
    with pytest.raises(ValueError, match="no such file"):
        main(["--debug", "render", str(tmp_path / "nope.glb"), "--out", str(tmp_path / "x.png"), *FIELD])
    with pytest.raises(SystemExit) as done:
        main(["render", "builtin", "--out", str(tmp_path / "x.png"), "--resolution", "foo"])
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert "--resolution: expected an integer or 'auto', got 'foo'" in err and "_resolution_arg" not in err
    res = subprocess.run([sys.executable, "-m", "vlfgl", "--version"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == f"vlfgl {vlfgl.__version__}"


def test_a_missing_texture_is_named_in_a_warning(tmp_path, caplog):
    (tmp_path / "q.mtl").write_text("newmtl m\nKd 0.8 0.8 0.8\nmap_Kd -s 1 1 1 gone.png\n")
    (tmp_path / "q.obj").write_text("mtllib q.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\n"
                                    "usemtl m\nf 1/1 2/2 3/3\n")
    with caplog.at_level("WARNING", logger="vlfgl"):
        assert main(["render", str(tmp_path / "q.obj"), "--out", str(tmp_path / "q.png"), "--width", "32",
                     "--height", "24", *FIELD]) == 0
    assert any("'gone.png'" in r.getMessage() and "base colour" in r.getMessage() for r in caplog.records)
    (tmp_path / "gone.png").write_bytes(iio.imwrite("<bytes>", np.zeros((2, 2, 3), np.uint8), extension=".png"))
    caplog.clear()
    with caplog.at_level("WARNING", logger="vlfgl"):
        assert main(["render", str(tmp_path / "q.obj"), "--out", str(tmp_path / "q.png"), "--width", "32",
                     "--height", "24", *FIELD]) == 0
    assert not any("gone.png" in r.getMessage() for r in caplog.records)


def test_render_names_the_camera_it_chose(tmp_path, capsys):
    assert main(["render", "builtin", "--out", str(tmp_path / "a.png"), "--width", "32", "--height", "24",
                 *FIELD]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("camera: "))
    assert "pinhole" in line and "eye [" in line and "up [" in line and "32x24" in line


def test_demo_writes_still_animation_and_timings(tmp_path, capsys):
    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--width", "64", "--height", "48", "--frames", "3",
               "--ao", "4", "--no-progress", *FIELD])
    assert rc == 0
    _assert_picture(out / "still.png", (48, 64))
    _assert_picture(out / "depth_normal.png", (48, 128))
    frames = iio.imread(out / "animation.gif", index=None)
    assert frames.shape[0] == 3 and frames.shape[1:3] == (48, 64)
    # The dynamic objects move: consecutive frames differ.
    assert not np.array_equal(frames[0], frames[1]) and not np.array_equal(frames[1], frames[2])
    import imageio.v2 as iio2

    video = np.stack(iio2.mimread(out / "animation.mp4", memtest=False))
    assert video.shape == (3, 48, 64, 3)
    # the same frames (H.264 is lossy; the GIF is dithered to 256 colours)
    assert np.abs(video.astype(int) - frames[..., :3].astype(int)).mean() < 12
    t = json.loads((out / "timings.json").read_text())
    assert t["frames"] == 3 and len(t["frames_detail"]) == 3 and t["build_seconds"] > 0
    assert t["compile_seconds"] > 0 and t["still_spp"] == 4
    assert {"update", "trace", "shadow", "shade"} <= set(t["frame_mean"])
    assert t["field"].get("backend") == "cpu"
    assert "vlfgl demo" in capsys.readouterr().out


def test_compare_cli_builtin(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "builtin", "--out", str(out), "--width", "64", "--height", "48", *FIELD]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["mask_iou"] == 1.0 and m["depth_agreement"] >= 0.99
    sbs = iio.imread(out / "side_by_side.png")
    assert sbs.shape[:2] == (48 + 32, 192)        # the panels between a caption and a legend strip
    assert "mask IoU" in capsys.readouterr().out
