"""`vlfgl info`: the GL context's identity and the capabilities the GL tiler uses."""
from __future__ import annotations

from .. import __version__
from ..tiling.context import PATHS, GLUnavailable, get_context


def describe(path: str | None = None) -> dict:
    """What `vlfgl info` prints: the context's identity and the capabilities the tiler uses."""
    from ..tiling.gl import coverage_strategy

    ctx, used = get_context(path)
    ext = ctx.extensions
    return {
        "context_path": used,
        "vendor": ctx.info.get("GL_VENDOR"),
        "renderer": ctx.info.get("GL_RENDERER"),
        "version": ctx.info.get("GL_VERSION"),
        "max_framebuffer": [ctx.info.get("GL_MAX_FRAMEBUFFER_WIDTH"), ctx.info.get("GL_MAX_FRAMEBUFFER_HEIGHT")],
        "max_point_size": ctx.info.get("GL_POINT_SIZE_RANGE"),
        "conservative_coverage": coverage_strategy(ctx),
        "GL_NV_conservative_raster": "GL_NV_conservative_raster" in ext,
        "capabilities_used": ["SSBO", "atomicAdd in compute, vertex and fragment shaders",
                              "indirect draw whose count a compute shader writes (wide footprints)",
                              "vertex pulling", "instancing over directions (covering triangles)",
                              "framebuffer without attachments", "program point size",
                              "compute shader with a uniform block of direction frames "
                              "(triangles small in every direction)"],
    }


def add_arguments(parser) -> None:
    parser.add_argument("--gl", choices=("auto",) + PATHS, default=None,
                        help="context path (default: $VLFGL_GL or auto = EGL, then OSMesa)")


def main(args) -> int:
    print(f"vlfgl {__version__}")
    try:
        info = describe(args.gl)
    except GLUnavailable as exc:
        print(f"backend in use: cpu (no GL)\n{exc}")
        return 0
    print("backend in use: gl")
    for k, v in info.items():
        print(f"{k:>26}: {v}")
    return 0
