"""A plain, non-editable install ships the shaders and the GL tiler finds them there."""
import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from support.gl import gl_unavailable_reason
from support.scenes import repo_root

SHADERS = ["tile_append.frag", "tile_points.vert", "tile_triangles.vert", "tile_common.glsl"]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """Build the wheel from a copy of the checkout (so no build/ or egg-info lands in the repo)."""
    src = tmp_path_factory.mktemp("src") / "vlfgl"
    shutil.copytree(repo_root(), src, ignore=shutil.ignore_patterns(
        ".git", "__pycache__", "build", "dist", "*.egg-info", ".pytest_cache", ".hypothesis",
        ".venv", "tests", "bench", "examples", "out"))
    out = tmp_path_factory.mktemp("wheel")
    base = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)]
    res = subprocess.run(base[:4] + ["--no-build-isolation"] + base[4:], capture_output=True, text=True,
                         timeout=300)
    if res.returncode != 0 and "bdist_wheel" in (res.stdout + res.stderr):
        # this environment's setuptools has no bdist_wheel (the `wheel` package, a declared
        # build requirement, is not installed here): build in an isolated environment instead
        res = subprocess.run(base, capture_output=True, text=True, timeout=300)
        if res.returncode != 0 and any(s in res.stdout + res.stderr for s in
                                       ("No matching distribution", "Could not find a version",
                                        "Network is unreachable", "Temporary failure in name")):
            pytest.skip("cannot build a wheel: no `wheel` package here and no package index reachable "
                        f"for an isolated build: {res.stderr[-400:]}")
    assert res.returncode == 0, f"pip wheel failed:\n{res.stdout[-2000:]}\n{res.stderr[-3000:]}"
    wheels = list(out.glob("vlfgl-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def test_wheel_contains_the_shaders(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    for s in SHADERS:
        assert f"vlfgl/glsl/{s}" in names, f"vlfgl/glsl/{s} missing from the wheel: {sorted(names)}"
    assert "vlfgl/tiling/gl.py" in names and "vlfgl/tiling/cpu.py" in names
    # the shaders in the wheel are the checkout's
    z = zipfile.ZipFile(wheel)
    for s in SHADERS:
        assert z.read(f"vlfgl/glsl/{s}") == (repo_root() / "glsl" / s).read_bytes()


CHECK = """
import json, sys
import numpy as np
import vlfgl
import vlfgl.tiling.gl as glmod
out = {"file": vlfgl.__file__, "glsl": str(glmod._glsl_dir())}
s = vlfgl.Scene()
s.add((np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]), np.array([[0, 1, 2], [0, 1, 3]])))
backends = ["cpu"] + (["gl"] if sys.argv[1] == "gl" else [])
for b in backends:
    f = vlfgl.VisibilityField(s, level=1, resolution=4, backend=b)
    h = f.cast_rays(np.array([[0.2, 0.2, 1.0], [0.3, 3.0, 0.3]]), np.array([[0, 0, -1.0], [0, -1.0, 0]]))
    out[b] = {"t": h.t.tolist(), "prim": h.prim_id.tolist(), "ids": f._s_ids.tolist(),
              "offsets": f._s_offsets.tolist(), "shader_src": glmod.load_shader("tile_append.frag")[:60]}
print("RESULT " + json.dumps(out))
"""


def test_installed_copy_finds_its_shaders(wheel, tmp_path):
    target = tmp_path / "site"
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
                          "-q", "--target", str(target), str(wheel)], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert not (target / "glsl").exists(), "the shaders must install inside the package, not beside it"
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = dict(os.environ)
    env["PYTHONPATH"] = str(target)
    # a fresh install location means a cold numba cache: run the tiny scene interpreted
    env["NUMBA_DISABLE_JIT"] = "1"
    use_gl = "gl" if gl_unavailable_reason() is None else "cpu"
    res = subprocess.run([sys.executable, "-c", textwrap.dedent(CHECK), use_gl], capture_output=True,
                         text=True, env=env, cwd=str(work), timeout=300)
    assert res.returncode == 0, f"{res.stdout[-2000:]}\n{res.stderr[-3000:]}"
    out = json.loads([ln for ln in res.stdout.splitlines() if ln.startswith("RESULT ")][-1][7:])
    assert Path(out["file"]).resolve().is_relative_to(target.resolve()), \
        f"imported {out['file']}, not the installed copy"
    glsl = Path(out["glsl"]).resolve()
    assert glsl.is_relative_to(target.resolve()), f"_glsl_dir() = {glsl} is outside the install {target}"
    for s in SHADERS:
        assert (glsl / s).is_file()
    assert out["cpu"]["t"] == pytest.approx([1.0, 3.0], rel=1e-12) and out["cpu"]["prim"] == [0, 1]
    if use_gl == "gl":
        assert out["gl"]["shader_src"].startswith("#version 450")
        assert out["gl"]["ids"] == out["cpu"]["ids"] and out["gl"]["offsets"] == out["cpu"]["offsets"]
        assert out["gl"]["t"] == out["cpu"]["t"] and out["gl"]["prim"] == out["cpu"]["prim"]
    else:
        pytest.skip(f"GL part skipped: {gl_unavailable_reason()}")
