"""Layout of maritime_env: no import circle between its modules (lazy imports inside functions included)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = "maritime_env"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE


def _module_names() -> set[str]:
    return {PACKAGE if p.name == "__init__.py" else f"{PACKAGE}.{p.stem}" for p in ROOT.glob("*.py")}


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The maritime_env modules that ``path`` imports anywhere (module level, functions, ``TYPE_CHECKING`` blocks).

    ``from maritime_env import x`` counts as importing the submodule ``maritime_env.x`` when that is a module, else
    the package itself (its ``__init__``); importing a submodule's parent package is implicit and not counted."""
    this = PACKAGE if path.name == "__init__.py" else f"{PACKAGE}.{path.stem}"
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name in modules)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import: resolve against this module's package
                base = PACKAGE if node.level == 1 else None
                module = base if not node.module else f"{base}.{node.module}"
            else:
                module = node.module
            if module is None or not (module == PACKAGE or module.startswith(PACKAGE + ".")):
                continue
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                found.add(sub if sub in modules else module)
    found.discard(this)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = _module_names()
    return {(PACKAGE if p.name == "__init__.py" else f"{PACKAGE}.{p.stem}"): _imports(p, modules) for p in ROOT.glob("*.py")}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` as a path ``[a, b, …, a]``, or None (depth-first search)."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt):], nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)):
            return cycle
    return None


def test_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_the_parser_sees_lazy_imports(tmp_path):
    src = tmp_path / "rendering.py"
    src.write_text("def f():\n"
                   "    from maritime_env.image_detector import detect_objects\n"
                   "    if True:\n"
                   "        from maritime_env import camera, not_a_module\n")
    modules = {"maritime_env", "maritime_env.image_detector", "maritime_env.camera"}
    assert _imports(src, modules) == {"maritime_env.image_detector", "maritime_env.camera", "maritime_env"}


def test_no_import_cycle_between_maritime_env_modules():
    graph = import_graph()
    assert "maritime_env.camera" in graph and "maritime_env.rendering" in graph
    cycle = find_cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle or [])


@pytest.mark.parametrize("module", ["maritime_env.camera", "maritime_env.rendering"])
def test_the_camera_model_and_the_renderer_need_no_simulator(module):
    """The camera model imports no other maritime_env module; the renderer only the camera model."""
    allowed = {"maritime_env.camera": set(), "maritime_env.rendering": {"maritime_env.camera"}}[module]
    assert import_graph()[module] <= allowed
