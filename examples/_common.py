"""Shared by the examples: where to write, and a field on the GL backend when GL is there."""
import sys
from pathlib import Path

from vlfgl import VisibilityField


def out_dir(default="examples_out") -> Path:
    """The folder named by the first command-line argument, else examples_out/."""
    out = Path(sys.argv[1] if len(sys.argv) > 1 else default)
    out.mkdir(parents=True, exist_ok=True)
    return out


def make_field(scene, **kwargs) -> VisibilityField:
    """The GL backend (rasterised tiles) when an OpenGL 4.5 context can be made, else the CPU
    scan-line backend; both give the same, exact answers."""
    from vlfgl.tiling.context import GLUnavailable

    try:
        return VisibilityField(scene, backend="gl", **kwargs)
    except GLUnavailable as exc:
        print(f"(no GL context: {exc}; using the cpu backend)")
        return VisibilityField(scene, backend="cpu", **kwargs)
