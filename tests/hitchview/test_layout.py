"""The library's rooms: argument parsing only in the commands, plain imports, no test helpers in
product code, rerun only in the view package (and that only in the commands), and packages that
import one another without cycles."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import hitchview

LIBRARY = Path(hitchview.__file__).resolve().parent
# Where argparse may be imported: the console command and its subcommands.
ARGPARSE_HOMES = ("cli.py", "commands/")
# The one module of test helpers; everything else is product code.
TESTING_MODULE = "hitchview.testing"


def _sources() -> list[Path]:
    return [p for p in sorted(LIBRARY.rglob("*.py")) if "_pb2" not in p.name]


def _imports(path: Path) -> list[str]:
    """Every module name `path` imports (absolute; relative imports resolved within hitchview)."""
    names: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module is not None:
            names.append(node.module)
            names.extend(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def _relative(path: Path) -> str:
    return path.relative_to(LIBRARY).as_posix()


def test_argparse_only_in_the_commands() -> None:
    offenders = [
        _relative(p)
        for p in _sources()
        if "argparse" in _imports(p) and not _relative(p).startswith(ARGPARSE_HOMES)
    ]
    assert offenders == []


def test_no_import_machinery_in_the_library() -> None:
    # importlib.resources (package data) is fine; loading modules by name strings is not.
    offenders = [
        _relative(p)
        for p in _sources()
        if ("importlib" in _imports(p) and "importlib.resources" not in _imports(p))
        or "importlib.import_module" in _imports(p)
        or "import_module(" in p.read_text(encoding="utf-8")
    ]
    assert offenders == []


def test_product_code_does_not_import_the_test_helpers() -> None:
    offenders = [
        _relative(p)
        for p in _sources()
        if _relative(p) != "testing.py" and any(n.startswith(TESTING_MODULE) for n in _imports(p))
    ]
    assert offenders == []


def test_only_the_view_package_imports_rerun_and_only_the_commands_import_the_view() -> None:
    rerun_importers: set[str] = set()
    view_importers: set[str] = set()
    for path in _sources():
        where = _relative(path)
        modules = _imports(path)
        if any(name.split(".")[0] == "rerun" for name in modules):
            rerun_importers.add(where)
        if any(name.startswith("hitchview.view") for name in modules) and not where.startswith("view/"):
            view_importers.add(where)
    assert rerun_importers == {"view/viewer.py"}
    # The vehicle's services (hitchview.nodes, hitchview.service) never reach rerun.
    assert all(where.startswith("commands/") for where in view_importers), view_importers


def test_packages_import_one_another_without_cycles() -> None:
    graph: dict[str, set[str]] = defaultdict(set)
    for path in _sources():
        parts = path.relative_to(LIBRARY).parts
        package = parts[0].removesuffix(".py")
        for name in _imports(path):
            chunks = name.split(".")
            if chunks[0] == "hitchview" and len(chunks) > 1 and chunks[1] != package:
                graph[package].add(chunks[1].removesuffix(".py"))
    # The console command and the test helpers sit on top of everything.
    top = {"cli", "commands", "testing"}
    graph = defaultdict(set, {k: v - top for k, v in graph.items() if k not in top})
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(node: str, trail: list[str]) -> bool:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle.extend([*trail, node, nxt])
                return True
            if nxt not in state and visit(nxt, [*trail, node]):
                return True
        state[node] = 2
        return False

    for package in sorted(graph):
        if package not in state and visit(package, []):
            break
    assert cycle == [], " -> ".join(cycle)
