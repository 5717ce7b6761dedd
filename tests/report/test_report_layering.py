"""The report's modules import one way — no circle among them, no private name of another
module, nothing above the report (the assistant, the CLI) — counting imports inside functions too."""

from __future__ import annotations

import ast
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import causalplan.report

REPORT = Path(causalplan.report.__file__).parent


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, names) of every ``import`` / ``from … import`` in the file, at any depth."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            found.append((node.module, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            found += [(a.name, []) for a in node.names]
    return found


def _modules() -> dict[str, list[tuple[str, list[str]]]]:
    return {f"causalplan.report.{p.stem}": _imports(p) for p in sorted(REPORT.glob("*.py")) if p.stem != "__init__"}


def test_report_modules_import_no_higher_layer() -> None:
    for module, imports in _modules().items():
        upward = [m for m, _ in imports if m.startswith(("causalplan.assist", "causalplan.cli"))]
        assert not upward, f"{module} imports {upward}: pass what it needs in (as build_report's sessions=)"


def test_report_modules_import_no_private_name_of_another() -> None:
    for module, imports in _modules().items():
        private = [(m, n) for m, names in imports if m.startswith("causalplan.report") for n in names if n.startswith("_")]
        assert not private, f"{module} imports private names {private}"


def test_report_modules_import_each_other_without_a_circle() -> None:
    modules = _modules()
    graph = {m: {i for i, _ in imports if i in modules and i != m} for m, imports in modules.items()}
    try:
        order = list(TopologicalSorter(graph).static_order())
    except CycleError as exc:
        raise AssertionError(f"an import circle among the report's modules: {exc.args[1]}") from None
    assert order.index("causalplan.report.source") < order.index("causalplan.report.failures") < order.index(
        "causalplan.report.build")
