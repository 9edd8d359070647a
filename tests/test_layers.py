"""The package's layers, read from its source: no import cycles between vlfgl's modules, and
each outside library imported only by the layer that owns it (the traversal knows nothing of
OpenGL, pyrender lives in vlfgl.interop, nothing in the library imports the command line)."""
import ast
from pathlib import Path

import pytest

from support.scenes import repo_root

PACKAGE = repo_root() / "vlfgl"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path):
    """(module imported, at module level?) for every import in the file, relative ones resolved."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))
    top_level = {id(node) for node in tree.body}
    for stmt in tree.body:  # imports under a module-level if/try still run at import time
        if isinstance(stmt, (ast.If, ast.Try)):
            top_level.update(id(n) for n in ast.walk(stmt))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, id(node) in top_level
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield target, id(node) in top_level
            for alias in node.names:  # `from . import x` imports the submodule x
                yield f"{target}.{alias.name}", id(node) in top_level


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imported(module: str, top_level_only: bool = False) -> set:
    return {m for m, top in _imports(MODULES[module]) if top or not top_level_only}


def _internal(names) -> set:
    return {n for n in names if n in MODULES}


def test_no_import_cycles_between_modules():
    graph = {m: _internal(_imported(m, top_level_only=True)) - {m} for m in MODULES}
    state = {}

    def visit(m, path):
        state[m] = "open"
        for dep in sorted(graph[m]):
            if state.get(dep) == "open":
                cycle = path[path.index(dep):] + [dep]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep, path + [dep])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def _owners(library: str) -> set:
    return {m for m in MODULES if any(n == library or n.startswith(library + ".") for n in _imported(m))}


def test_outside_libraries_are_imported_by_their_layer_only():
    assert _owners("pyrender") == {"vlfgl.interop.pyrender"}
    assert _owners("OpenGL") <= {"vlfgl.interop.pyrender"}
    assert _owners("moderngl") <= {"vlfgl.tiling.gl", "vlfgl.tiling.context"}
    assert _owners("glcontext") <= {"vlfgl.tiling.context"}


@pytest.mark.parametrize("module", ["vlfgl.traversal", "vlfgl.geometry", "vlfgl.lists", "vlfgl.frames",
                                    "vlfgl.directions", "vlfgl.ray_order", "vlfgl.origin_map"])
def test_the_traversal_layer_knows_nothing_of_opengl_or_rendering(module):
    imported = _imported(module)
    forbidden = [n for n in imported if n.split(".")[0] in ("moderngl", "glcontext", "OpenGL", "pyrender")
                 or n.startswith(("vlfgl.tiling", "vlfgl.rendering", "vlfgl.cli", "vlfgl.interop"))]
    assert not forbidden, f"{module} imports {forbidden}"


def test_only_the_command_line_imports_the_command_line():
    # vlfgl/__main__.py is the command line too: `python -m vlfgl`
    users = {m for m in MODULES if not m.startswith("vlfgl.cli") and m != "vlfgl.__main__"
             and any(n.startswith("vlfgl.cli") for n in _imported(m))}
    assert not users, f"library modules import vlfgl.cli: {sorted(users)}"


def test_a_scene_needs_nothing_of_the_renderer():
    assert not {n for n in _imported("vlfgl.builtin") if n.startswith("vlfgl.rendering")}
