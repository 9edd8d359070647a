"""The `vlfgl` command: info, demo, render, compare.

Each subcommand is a module of this package with ``add_arguments(parser)`` and ``main(args)``;
this file only wires them up, importing the chosen one alone, so that `vlfgl info` never
imports pyrender or builds anything. The library's own modules never import this package.
"""
from __future__ import annotations

import argparse
import importlib
import sys

_SUBCOMMANDS = {
    "info": ("vlfgl.cli.info", "GL vendor, renderer, version, context path and capabilities used"),
    "demo": ("vlfgl.cli.demo", "the built-in static + dynamic scene: a still PNG, an animation, timings"),
    "render": ("vlfgl.cli.render", "ray-trace a mesh or scene file to a PNG"),
    "compare": ("vlfgl.cli.compare", "vlfgl against pyrender: side-by-side image + metrics JSON"),
}


def main(argv=None) -> int:
    from .. import __version__

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="vlfgl", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"vlfgl {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="on an error, the full traceback instead of one line")
    sub = parser.add_subparsers(dest="command", required=True)
    # Only the chosen subcommand's module is imported (argparse needs its options).
    chosen = next((a for a in argv if a in _SUBCOMMANDS), None)
    for name, (module_name, help_text) in _SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            importlib.import_module(module_name).add_arguments(p)
    args = parser.parse_args(argv)
    module = importlib.import_module(_SUBCOMMANDS[args.command][0])
    from ..tiling.context import GLUnavailable

    try:
        return int(module.main(args) or 0)
    except (ValueError, OSError, GLUnavailable) as e:
        # a user's mistake (a missing file, a bad value, no GL for --backend gl): one line, as
        # argparse reports a bad option, not a traceback (--debug: the traceback)
        if args.debug:
            raise
        print(f"vlfgl {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
