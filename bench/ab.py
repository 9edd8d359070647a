"""Two versions of vlfgl in one process, turn about, on the secondary section's rays.

    python -m bench.ab REV_A REV_B [--scene mix|mix_s1|bunny261k] [--workloads sun,ortho,...]
                                   [--repeats N] [--backend cpu|gl] [--one-process]

The host's drift between processes (bench/README.md says how large) hides any change smaller
than it; within one process it falls on both sides. Each revision's ``vlfgl`` package
(``git archive`` of a commit, kept under ~/.cache/vlfgl-ab-2; ``.``: the working tree, copied into
a scratch folder) is loaded as a package of its own name (``vlfgl_a``, ``vlfgl_b``: vlfgl
imports itself relatively, and numba caches by file, so the two compile and run independently),
a field of the same scene is built with each, and each workload is run by both in turn, in
both orders (the second of a pair runs a few percent slower or faster for reasons of its own),
``repeats`` times each order.

The package loaded as ``vlfgl_b`` runs slower than ``vlfgl_a`` even when both are the same
commit (by 4-15% here, whichever field is built or imported first), so one process cannot tell
a change of that size. Unless ``--one-process``, the comparison is run twice, in two processes,
the second with the revisions' roles swapped: with r1 = B/A measured with B as ``vlfgl_b`` and
r2 = A/B with A as ``vlfgl_b``, B/A is sqrt(r1 / r2) and the side's bias sqrt(r1 r2). Prints each
workload's medians and ratios, and fails if the two answer differently. The first comparison of
a commit compiles it (minutes, once for each of the two names); its kernels are kept for the
next.
"""
from __future__ import annotations

import argparse
import importlib
import io
import json
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

from .common import log, turn_about
from .scenes import bunny_subdivided, mix
from .secondary import SUN, VIEW, WORKLOADS, _unit, workloads

REPO = Path(__file__).resolve().parents[1]
CACHE = Path.home() / ".cache" / "vlfgl-ab-2"   # commits' packages and their compiled kernels, a folder a name
SCENES = {"mix": lambda: mix(subdivisions=0), "mix_s1": lambda: mix(subdivisions=1),
          "bunny261k": lambda: bunny_subdivided(2)}


def _package(rev: str, name: str, scratch: Path) -> Path:
    """The folder that holds revision rev's vlfgl/ as package ``name`` and nothing else (it goes
    on sys.path: a folder holding both names would answer the other side's import too): the
    working tree's (for '.') copied into ``scratch``/``name``, a commit's kept under
    CACHE/<sha>/<name> with numba's caches beside it (a commit never changes, so its compiled
    kernels serve the next comparison too; the working tree's are compiled afresh, as numba's
    cache misses changes in a callee's file)."""
    if rev == ".":
        home = scratch / name
        shutil.copytree(REPO / "vlfgl", home / name, ignore=shutil.ignore_patterns("__pycache__"))
        return home
    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", rev + "^{commit}"], check=True,
                         capture_output=True, text=True).stdout.strip()
    home = CACHE / sha / name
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


def _compare(args) -> dict:
    """{workload: (b/a with a first, b/a with b first)} of one process: args.rev_a loaded as
    vlfgl_a, args.rev_b as vlfgl_b; None when the two answer differently."""
    scratch = Path(tempfile.mkdtemp(prefix="vlfgl-ab-"))
    ratios = {}
    try:
        homes = [_package(rev, name, scratch) for rev, name in ((args.rev_a, "vlfgl_a"), (args.rev_b, "vlfgl_b"))]
        for home in homes:
            sys.path.insert(0, str(home))
        a, b = importlib.import_module("vlfgl_a"), importlib.import_module("vlfgl_b")
        for pkg, home in ((a, homes[0]), (b, homes[1])):
            if Path(pkg.__file__).resolve().parent.parent != home.resolve():
                raise SystemExit(f"{pkg.__name__} was imported from {pkg.__file__}, not from {home}")
        bs = SCENES[args.scene]()
        log(f"{args.scene} ({bs.n_triangles} triangles): building a field with each version ({args.backend}); "
            f"a = {args.rev_a}, b = {args.rev_b}")
        fa, fb = _field(a, bs, args.backend), _field(b, bs, args.backend)
        rays = workloads(bs, fa, np.random.default_rng(7))
        for w in args.workloads.split(","):
            kind, o, d, t_max = rays[w]
            if kind == "occlusion":
                qa = lambda: fa.occluded(o, d, t_max=t_max)      # noqa: E731
                qb = lambda: fb.occluded(o, d, t_max=t_max)      # noqa: E731
            else:
                qa = lambda: fa.cast_rays(o, d).t                # noqa: E731
                qb = lambda: fb.cast_rays(o, d).t                # noqa: E731
            if not np.array_equal(qa(), qb()):
                log(f"  {w}: the two versions answer differently")
                return None
            a1, b1 = (x["median"] for x in turn_about(qa, qb, args.repeats)[:2])
            b2, a2 = (x["median"] for x in turn_about(qb, qa, args.repeats)[:2])
            log(f"  {w}: a {1e3 * a1:.1f} / {1e3 * a2:.1f} ms, b {1e3 * b1:.1f} / {1e3 * b2:.1f} ms "
                f"(a first / b first); b/a {b1 / a1:.3f} / {b2 / a2:.3f}")
            ratios[w] = (b1 / a1, b2 / a2)
        fa.close()
        fb.close()
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return ratios


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.ab", description=__doc__.split("\n\n")[0])
    ap.add_argument("rev_a")
    ap.add_argument("rev_b")
    ap.add_argument("--scene", default="mix_s1", choices=sorted(SCENES))
    ap.add_argument("--workloads", default="sun,ortho,ao_stored,ao_random,bounce")
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--backend", default="cpu", choices=["cpu", "gl"])
    ap.add_argument("--one-process", action="store_true",
                    help="one process, B as vlfgl_b: its b/a carries that side's bias")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)   # the swapped run's report
    args = ap.parse_args(argv)
    for w in args.workloads.split(","):
        if w not in WORKLOADS:
            ap.error(f"--workloads: {w!r} is not one of {', '.join(WORKLOADS)}")
    if args.one_process or args.json:
        ratios = _compare(args)
        if args.json:
            print(json.dumps(ratios))
        return 0 if ratios is not None else 1
    r1 = _compare(args)
    if r1 is None:
        return 1
    log("the same with the roles swapped, in a process of its own")
    # a revision named relative to the working tree must mean the same in the child
    child = [sys.executable, "-m", "bench.ab", args.rev_b, args.rev_a, "--scene", args.scene, "--workloads",
             args.workloads, "--repeats", str(args.repeats), "--backend", args.backend, "--json"]
    run = subprocess.run(child, cwd=REPO, stdout=subprocess.PIPE, text=True)
    lines = run.stdout.strip().splitlines()
    print("\n".join(lines[:-1] if run.returncode == 0 else lines), flush=True)
    if run.returncode != 0:
        return run.returncode
    r2 = json.loads(lines[-1])
    for w, (x1, y1) in r1.items():
        x2, y2 = r2[w]
        b_over_a = np.sqrt(np.sqrt(x1 * y1) / np.sqrt(x2 * y2))
        bias = np.sqrt(np.sqrt(x1 * y1) * np.sqrt(x2 * y2))
        log(f"  {w}: b/a {b_over_a:.3f} (b as vlfgl_b {np.sqrt(x1 * y1):.3f}, a as vlfgl_b "
            f"{1 / np.sqrt(x2 * y2):.3f}; the vlfgl_b side's own bias {bias:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
