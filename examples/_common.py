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
    """A field on the GL backend (rasterised tiles) when an OpenGL 4.5 context can be made, else on
    the CPU scan-line backend (backend="auto" logs why once); both give the same, exact answers."""
    return VisibilityField(scene, backend="auto", **kwargs)
