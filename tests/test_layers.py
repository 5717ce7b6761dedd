"""Imports go one way: every module's imports — at the top, inside functions, under TYPE_CHECKING, and the
``"module:attr"`` entry points it loads lazily — point to its own package or a lower layer, never a higher one.

The layers, lowest first (docs/decisions.md, "Layers"):

0. the helpers that import no package of causalplan: ``errors``, ``limits``, ``_yaml``, ``digest``,
   ``redact``, ``untrusted`` (text from outside made valid and printable), ``options`` (the base of declared
   options), ``plugins`` (entry-point loading), ``processes``
   (is a pid still the process it was), ``lazy`` (a package's names loaded on first use);
1. ``objects`` (data and loading); 2. ``pomdp`` (the two tasks, belief, reward);
3. ``llm`` (prompts, parsing, backends, cache: it uses only the core types);
4. ``planners`` (greedy, POMCP, the LLM planners; they use llm);
5. ``experiments`` and ``gym`` (the grid and store; the Gymnasium adapter) — beside each other, neither
   imports the other;
6. ``report`` (reads the store); 7. ``assist`` (the assistant, an application over the store and the planners);
8. ``cli``; 9. ``__main__`` and the package's own ``__init__`` (the public facade), on top.

No two files import each other, directly or in a circle (inside a package too; an import for annotations
only, under ``if TYPE_CHECKING:``, counts as well: a reader of either file must read the other first). A file
that needs only a few attributes of a higher one's object names them in a ``Protocol`` of its own (e.g.
``assist/explain.py``'s ``SessionView``).

Bare ``import causalplan`` (for ``__version__`` and ``__file__``) is no layer's import: the package is loaded
before any of its modules. A service a lower layer needs from a higher one is passed in (e.g. the
``elicit`` of :func:`causalplan.objects.sources.resolve_causal_models`).
"""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "causalplan"

LAYERS: list[set[str]] = [
    {"errors", "limits", "_yaml", "digest", "redact", "untrusted", "options", "run_options", "plugins", "processes", "lazy"},
    {"objects"},
    {"pomdp"},
    {"llm"},
    {"planners"},
    {"experiments", "gym"},
    {"report"},
    {"assist"},
    {"cli"},
    {"__main__", ""},
]
RANK = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}

_ENTRY_POINT = re.compile(r"^(causalplan(?:\.\w+)+):\w+$")


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def unit(module: str) -> str:
    """The package (or top-level module) of ``causalplan`` a module belongs to; "" for the package's own ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def imports(module: str, path: Path) -> list[tuple[str, int]]:
    """(imported module, line) for every import of ``module``'s file, wherever it stands (under
    ``if TYPE_CHECKING:`` too)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    found: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in MODULES]
            found += [(t, node.lineno) for t in subs] or [(target, node.lineno)]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and (m := _ENTRY_POINT.match(node.value)):
            found.append((m.group(1), node.lineno))
    return [(t, line) for t, line in found if t == "causalplan" or t.startswith("causalplan.")]


@functools.cache
def upward_imports() -> list[tuple[str, str, int]]:
    out = []
    for module, path in MODULES.items():
        here = unit(module)
        for target, line in imports(module, path):
            if target == "causalplan":  # the package itself: loaded first anyway (__version__, __file__)
                continue
            there = unit(target)
            if there == here:
                continue
            if here not in RANK or there not in RANK:
                out.append((module, f"{target} (a package this test does not place: add it to LAYERS)", line))
            elif RANK[there] >= RANK[here] and not (RANK[there] == RANK[here] == 0):
                out.append((module, target, line))
    return out


def test_every_package_has_a_layer() -> None:
    units = {unit(m) for m in MODULES}
    assert units <= set(RANK), f"place {sorted(units - set(RANK))} in LAYERS (and in docs/decisions.md)"


def test_no_module_imports_a_higher_layer() -> None:
    bad = upward_imports()
    assert not bad, "upward or sideways imports (module → target, line):\n" + "\n".join(
        f"  {m} → {t} (line {line})" for m, t, line in bad
    )


def test_the_walk_sees_imports_inside_functions_and_entry_points(tmp_path: Path) -> None:
    """The checker itself: an import inside a function, a relative one and a lazy entry point all count."""
    code = (
        "def f():\n    from causalplan.planners.options import LLMOptions\n"
        "from ..planners import registry\n"
        "FACTORY = 'causalplan.experiments.runner:run_experiment'\n"
        "if TYPE_CHECKING:\n    from causalplan.report.build import build_report\n"
    )
    path = tmp_path / "probe.py"
    path.write_text(code, encoding="utf-8")
    found = {t for t, _ in imports("causalplan.llm.probe", path)}
    assert {"causalplan.planners.options", "causalplan.planners.registry", "causalplan.experiments.runner",
            "causalplan.report.build"} <= found


# ----- no circle between files ------------------------------------------------------------------
@functools.cache
def import_cycles() -> list[frozenset[str]]:
    """The sets of modules that import each other in a circle (strongly connected, more than one module),
    counting every import (one for annotations under TYPE_CHECKING too)."""
    graph = {m: sorted({t for t, _ in imports(m, p) if t in MODULES and t != m}) for m, p in MODULES.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[frozenset[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(frozenset(component))

    for v in graph:
        if v not in index:
            visit(v)
    return cycles


def test_no_import_circle_between_files() -> None:
    """Inside a package too: e.g. pomdp/problem.py imports none of the task modules that build on it."""
    bad = [sorted(c) for c in import_cycles()]
    assert not bad, "modules importing each other in a circle:\n" + "\n".join(f"  {' ↔ '.join(c)}" for c in bad)


# ----- no module reads another's private names ----------------------------------------------------
@functools.cache
def private_imports() -> list[tuple[str, str, int]]:
    """(module, imported private name, line): ``from M import _name`` where ``_name`` is not a module."""
    out = []
    for module, path in MODULES.items():
        package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ImportFrom):
                continue
            base = package[: len(package) - (node.level - 1)] if node.level else []
            target = ".".join(base + ([node.module] if node.module else []))
            for a in node.names:
                private = a.name.startswith("_") and not a.name.startswith("__")
                if private and f"{target}.{a.name}" not in MODULES:
                    out.append((module, f"{target}.{a.name}", node.lineno))
    return out


def test_no_module_imports_another_modules_private_names() -> None:
    """e.g. llm/elicit.py reads parsing's public ``json_candidates``, not a private helper."""
    bad = private_imports()
    assert not bad, "private names imported from another module:\n" + "\n".join(
        f"  {m} → {t} (line {line})" for m, t, line in bad
    )



# ----- a package's names never hide its subpackages ---------------------------------------------------
def _bound_names(tree: ast.Module) -> list[tuple[str, int, ast.stmt]]:
    """(name, line, statement) for each name a module's top level binds."""
    out: list[tuple[str, int, ast.stmt]] = []
    for node in tree.body:
        if isinstance(node, ast.ImportFrom):
            out += [(a.asname or a.name, node.lineno, node) for a in node.names]
        elif isinstance(node, ast.FunctionDef | ast.ClassDef):
            out.append((node.name, node.lineno, node))
        elif isinstance(node, ast.Assign):
            out += [(t.id, node.lineno, node) for t in node.targets if isinstance(t, ast.Name)]
    return out


def shadowed_submodules() -> list[tuple[str, str, int]]:
    """(package, name, line): a package's ``__init__`` binds a name that is also one of its submodules to
    something else, so ``import package.name.sub as x`` and ``package.name.attr`` fail."""
    out = []
    for module, path in MODULES.items():
        if path.name != "__init__.py":
            continue
        for name, line, node in _bound_names(ast.parse(path.read_text(encoding="utf-8"))):
            sub = f"{module}.{name}"
            if sub not in MODULES:
                continue
            if isinstance(node, ast.ImportFrom) and not node.level and node.module == module:
                continue  # ``from package import sub``: the submodule itself
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module is None:
                continue  # ``from . import sub``
            out.append((module, name, line))
    return out


def test_no_package_hides_a_subpackage_behind_a_name() -> None:
    """``causalplan.llm`` once exported a function ``backends`` that hid the subpackage ``llm.backends``."""
    bad = shadowed_submodules()
    assert not bad, "names that hide a submodule:\n" + "\n".join(f"  {p}.{n} (line {line})" for p, n, line in bad)


def test_the_backends_subpackage_imports_as_written() -> None:
    import subprocess
    import sys

    code = ("import causalplan.llm.backends.base as base, causalplan.llm.backends.registry as reg, causalplan.llm; "
            "assert causalplan.llm.backends.registry.BACKENDS is reg.BACKENDS; "
            "assert causalplan.llm.backends.base is base; print(sorted(reg.BACKENDS.entries())[:1])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "['embedded']"
