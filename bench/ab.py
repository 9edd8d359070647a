"""Two versions of vlfgl in one process, turn about, on the secondary section's rays.

    python -m bench.ab REV_A REV_B [--scene mix|mix_s1|bunny261k] [--workloads sun,ortho,...]
                                   [--repeats N] [--backend cpu|gl]

The host's drift between processes (bench/README.md says how large) hides any change smaller
than it; within one process it falls on both sides. Each revision's ``vlfgl`` package
(``git archive`` of a commit, kept under ~/.cache/vlfgl-ab; ``.``: the working tree, copied into
a scratch folder) is loaded as a package of its own name (``vlfgl_a``, ``vlfgl_b``: vlfgl
imports itself relatively, and numba caches by file, so the two compile and run independently),
a field of the same scene is built with each, and each workload is run by both in turn, in
both orders (the second of a pair runs a few percent slower or faster for reasons of its own),
``repeats`` times each order. Prints each workload's medians and b/a per order, and fails if
the two answer differently. The first comparison of a commit compiles it (minutes); its
kernels are kept for the next.
"""
from __future__ import annotations

import argparse
import importlib
import io
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

from .common import log, turn_about
from .scenes import bunny_subdivided, mix
from .secondary import SUN, VIEW, _unit, workloads

REPO = Path(__file__).resolve().parents[1]
CACHE = Path.home() / ".cache" / "vlfgl-ab"     # commits' packages and their compiled kernels
SCENES = {"mix": lambda: mix(subdivisions=0), "mix_s1": lambda: mix(subdivisions=1),
          "bunny261k": lambda: bunny_subdivided(2)}


def _package(rev: str, name: str, scratch: Path) -> Path:
    """The folder that holds revision rev's vlfgl/ as package ``name``: the working tree's (for
    '.') copied into ``scratch``, a commit's kept under CACHE/<sha> with numba's caches beside
    it (a commit never changes, so its compiled kernels serve the next comparison too; the
    working tree's are compiled afresh, as numba's cache misses changes in a callee's file)."""
    if rev == ".":
        shutil.copytree(REPO / "vlfgl", scratch / name, ignore=shutil.ignore_patterns("__pycache__"))
        return scratch
    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", rev + "^{commit}"], check=True,
                         capture_output=True, text=True).stdout.strip()
    home = CACHE / sha
    if not (home / name / "__init__.py").is_file():
        data = subprocess.run(["git", "-C", str(REPO), "archive", sha, "vlfgl"], check=True,
                              capture_output=True).stdout
        tmp = Path(tempfile.mkdtemp(prefix="extract-", dir=scratch))
        with tarfile.open(fileobj=io.BytesIO(data)) as tar:
            tar.extractall(tmp, filter="data")
        home.mkdir(parents=True, exist_ok=True)
        part = home / (name + ".part")     # moved whole, then renamed: never a half-copied package
        shutil.rmtree(part, ignore_errors=True)
        shutil.move(str(tmp / "vlfgl"), str(part))
        part.rename(home / name)
    return home


def _field(pkg, bs, backend):
    """A field of the bench scene ``bs`` built by package ``pkg`` (its own Scene type)."""
    scene = pkg.Scene()
    for m in bs.scene.meshes:
        scene.add((m.vertices, m.faces), pose=m.pose, dynamic=m.dynamic, name=m.name)
    return pkg.VisibilityField(scene, backend=backend, progress=False,
                               extra_directions=[-_unit(SUN), _unit(VIEW)])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.ab", description=__doc__.split("\n\n")[0])
    ap.add_argument("rev_a")
    ap.add_argument("rev_b")
    ap.add_argument("--scene", default="mix_s1", choices=sorted(SCENES))
    ap.add_argument("--workloads", default="sun,ortho,ao_stored,ao_random,bounce")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--backend", default="cpu", choices=["cpu", "gl"])
    args = ap.parse_args(argv)
    scratch = Path(tempfile.mkdtemp(prefix="vlfgl-ab-"))
    try:
        for rev, name in ((args.rev_a, "vlfgl_a"), (args.rev_b, "vlfgl_b")):
            sys.path.insert(0, str(_package(rev, name, scratch)))
        a, b = importlib.import_module("vlfgl_a"), importlib.import_module("vlfgl_b")
        bs = SCENES[args.scene]()
        log(f"{args.scene} ({bs.n_triangles} triangles): building a field with each version ({args.backend})")
        fa, fb = _field(a, bs, args.backend), _field(b, bs, args.backend)
        rays = workloads(bs, fa, np.random.default_rng(7))
        for w in args.workloads.split(","):
            if w not in rays:
                raise SystemExit(f"--workloads: {w!r} is not one of {', '.join(rays)}")
            kind, o, d, t_max = rays[w]
            if kind == "occlusion":
                qa = lambda: fa.occluded(o, d, t_max=t_max)      # noqa: E731
                qb = lambda: fb.occluded(o, d, t_max=t_max)      # noqa: E731
            else:
                qa = lambda: fa.cast_rays(o, d).t                # noqa: E731
                qb = lambda: fb.cast_rays(o, d).t                # noqa: E731
            if not np.array_equal(qa(), qb()):
                log(f"  {w}: the two versions answer differently")
                return 1
            a1, b1 = (x["median"] for x in turn_about(qa, qb, args.repeats)[:2])
            b2, a2 = (x["median"] for x in turn_about(qb, qa, args.repeats)[:2])
            log(f"  {w}: a {1e3 * a1:.1f} / {1e3 * a2:.1f} ms, b {1e3 * b1:.1f} / {1e3 * b2:.1f} ms "
                f"(a first / b first); b/a {b1 / a1:.3f} / {b2 / a2:.3f}")
        fa.close()
        fb.close()
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
