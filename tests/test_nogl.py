"""Without OpenGL: `import vlfgl` and backend='cpu' work, backend='gl' raises GLUnavailable whose
message says what to install. With VLFGL_GL=osmesa (libOSMesa present) the GL backend runs on
OSMesa and is exact."""
import ctypes.util
import json
import os
import subprocess
import sys
import textwrap

import pytest

from support.scenes import repo_root

PRELUDE = """
import json, sys
import numpy as np
"""

# Make every context path fail the way a machine without the libraries does.
NO_GL = """
import vlfgl.tiling.context as glc
def _no_gl(path):
    raise glc.GLUnavailable(f"{path}: simulated, the library is not installed")
glc._create = _no_gl
"""

BODY = """
import vlfgl
from vlfgl.tiling.context import GLUnavailable
out = {}
s = vlfgl.Scene()
s.add((np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]), np.array([[0, 1, 2], [0, 1, 3]])))
s.add((np.array([[0, 0, 2.0], [1, 0, 2], [0, 1, 2]]), np.array([[0, 1, 2]])), dynamic=True)
f = vlfgl.VisibilityField(s, level=1, resolution=4, backend="cpu")
h = f.cast_rays(np.array([[0.2, 0.2, 1.0], [0.2, 0.2, 3.0]]), np.array([[0, 0, -1.0], [0, 0, -1.0]]))
out["cpu_t"] = h.t.tolist()
out["cpu_mesh"] = h.mesh_id.tolist()
f.update()
out["cpu_generation"] = f.generation
out["cpu_stats_backend"] = f.stats()["backend"]
try:
    vlfgl.VisibilityField(s, level=1, resolution=4, backend="gl")
    out["gl"] = "built"
except GLUnavailable as exc:
    out["gl"] = "GLUnavailable"
    out["gl_message"] = str(exc)
except Exception as exc:
    out["gl"] = type(exc).__name__
    out["gl_message"] = str(exc)
print("RESULT " + json.dumps(out))
"""


def _run(code, env_extra=None, timeout=400):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(repo_root())
    env.update(env_extra or {})
    res = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, env=env, timeout=timeout, cwd=str(repo_root()))
    assert res.returncode == 0, f"subprocess failed ({res.returncode}):\n{res.stdout[-2000:]}\n{res.stderr[-3000:]}"
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("RESULT ")]
    assert line, f"no result line:\n{res.stdout[-2000:]}\n{res.stderr[-2000:]}"
    return json.loads(line[-1][len("RESULT "):])


@pytest.mark.parametrize("gl_path", ["auto", "egl", "osmesa"])
def test_without_gl_cpu_works_and_gl_says_what_to_install(gl_path):
    out = _run(PRELUDE + NO_GL + BODY, {"VLFGL_GL": gl_path})
    assert out["cpu_t"] == [1.0, 1.0] and out["cpu_mesh"] == [0, 1]
    assert out["cpu_generation"] == 1 and out["cpu_stats_backend"] == "cpu"
    assert out["gl"] == "GLUnavailable", f"backend='gl' without GL gave {out['gl']}: {out.get('gl_message')}"
    msg = out["gl_message"]
    assert "apt-get install" in msg, msg
    if gl_path in ("auto", "egl"):
        assert "libegl" in msg.lower() and "libgl1-mesa-dri" in msg, msg
    if gl_path in ("auto", "osmesa"):
        assert "libosmesa6" in msg, msg
    assert "cpu" in msg, f"the message should point at backend='cpu': {msg}"


def test_import_vlfgl_does_not_touch_gl():
    code = PRELUDE + """
import vlfgl.tiling.context as glc
calls = []
def _spy(path):
    calls.append(path)
    raise glc.GLUnavailable("spy")
glc._create = _spy
import vlfgl
vlfgl.DirectionSet(2); vlfgl.Scene()
print("RESULT " + json.dumps({"calls": calls, "loaded": sorted(m for m in sys.modules if m.startswith("moderngl"))}))
"""
    out = _run(code)
    assert out["calls"] == [], "import vlfgl (or a Scene/DirectionSet) created a GL context"
    assert out["loaded"] == [], f"import vlfgl (or a Scene/DirectionSet) imported {out['loaded']}"


def test_osmesa_library_missing_gives_a_clear_message():
    code = PRELUDE + """
import ctypes.util
_find = ctypes.util.find_library
ctypes.util.find_library = lambda name: "/nonexistent/libOSMesa.so.8" if "OSMesa" in name else _find(name)
""" + BODY
    out = _run(code, {"VLFGL_GL": "osmesa"})
    assert out["gl"] == "GLUnavailable", out
    assert "libosmesa6" in out["gl_message"] and "OSMesa" in out["gl_message"]


def test_unknown_vlfgl_gl_value_is_a_value_error():
    code = PRELUDE + """
import vlfgl
s = vlfgl.Scene(); s.add((np.eye(3), np.array([[0, 1, 2]])))
try:
    vlfgl.VisibilityField(s, level=0, resolution=2, backend="gl")
    r = "built"
except ValueError as exc:
    r = "ValueError: " + str(exc)
except Exception as exc:
    r = type(exc).__name__ + ": " + str(exc)
print("RESULT " + json.dumps({"r": r}))
"""
    out = _run(code, {"VLFGL_GL": "vulkan"})
    assert out["r"].startswith("ValueError") and "VLFGL_GL" in out["r"], out


def test_info_command_without_gl_reports_cpu():
    code = PRELUDE + NO_GL + """
import io, contextlib
from vlfgl.cli import main
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    rc = main(["info"])
print("RESULT " + json.dumps({"rc": rc, "text": buf.getvalue()}))
"""
    out = _run(code)
    assert out["rc"] == 0 and "cpu" in out["text"] and "apt-get install" in out["text"], out


OSMESA_EXACT = """
import vlfgl, trimesh.creation as tc
from vlfgl.bruteforce import cast_rays_bruteforce
s = vlfgl.Scene()
s.add(tc.icosphere(subdivisions=2))
v = np.random.default_rng(0).uniform(-1, 1, (60, 3)) * 1.5
s.add((v, np.arange(60).reshape(-1, 3)))
m = s.add(tc.box(extents=(0.5, 0.5, 0.5)), dynamic=True)
f = vlfgl.VisibilityField(s, level=2, resolution=16, backend="gl")
rng = np.random.default_rng(1)
out = {"context": f.stats()["context"], "renderer": f.stats()["gl_renderer"], "bad": []}
for k in range(3):
    p = np.eye(4); p[:3, 3] = (0.5 * k, -0.3 * k, 0.2)
    s.set_pose(m, p)
    f.update()
    o = rng.uniform(-3, 3, (3000, 3))
    d = rng.normal(size=(3000, 3))
    tgt = s.all_triangles()[0].mean(axis=1)
    d[:1500] = tgt[rng.integers(0, len(tgt), 1500)] - o[:1500]
    h = f.cast_rays(o, d)
    bf = cast_rays_bruteforce(s, o, d)
    occ = f.occluded(o, d)
    same = (np.isinf(h.t) & np.isinf(bf.t)) | (np.abs(h.t - bf.t) <= 1e-9 * np.abs(bf.t))
    out["bad"].append(int((~same).sum() + (occ != np.isfinite(bf.t)).sum()))
print("RESULT " + json.dumps(out))
"""


def test_osmesa_backend_is_exact():
    if ctypes.util.find_library("OSMesa") is None and not os.path.exists("/usr/lib/x86_64-linux-gnu/libOSMesa.so.8"):
        pytest.skip("libOSMesa is not installed (apt-get install libosmesa6)")
    out = _run(PRELUDE + OSMESA_EXACT, {"VLFGL_GL": "osmesa"})
    assert out["context"] == "osmesa", out
    assert out["bad"] == [0, 0, 0], f"OSMesa-tiled field disagrees with brute force: {out}"


def test_info_command_with_gl_names_the_renderer():
    from support.gl import skip_unless_gl

    skip_unless_gl()
    code = PRELUDE + """
import io, contextlib
from vlfgl.cli import main
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    rc = main(["info"])
print("RESULT " + json.dumps({"rc": rc, "text": buf.getvalue()}))
"""
    out = _run(code)
    text = out["text"]
    assert out["rc"] == 0 and "backend in use: gl" in text, text
    for word in ("renderer", "version", "context_path"):
        assert word in text, f"`vlfgl info` does not print {word}: {text}"
