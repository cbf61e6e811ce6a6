"""The package is a layer cake: every module imports only from its own layer or lower ones.

The import graph is read from the source with :mod:`ast` (every ``import`` statement, those
inside functions included, relative imports resolved). The test fails on

1. an import cycle between modules,
2. an import of a higher layer,
3. a matplotlib import below the presentation layer,
4. a submodule importing the package root ``workbench`` (the front door is for users).

One exception is declared: inside a method named ``plot``, a result may import
``workbench.plots.*`` (python-control style ``.plot()`` delegation).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "workbench"

#: The declared layers, lowest first. A module belongs to the longest prefix listed here (a
#: package prefix covers its submodules; the root ``workbench`` covers only its ``__init__``).
LAYERS: dict[int, tuple[str, tuple[str, ...]]] = {
    0: ("foundation", ("workbench.errors", "workbench._checks", "workbench.io")),
    1: ("models", ("workbench.models", "workbench.modelfile", "workbench.interop")),
    2: ("stage", ("workbench._effect_params", "workbench.effects", "workbench.stage")),
    3: ("simulate", ("workbench.simulate",)),
    4: ("baseline", ("workbench.baseline",)),
    5: ("data", ("workbench.excitation", "workbench._dataset_files", "workbench.data", "workbench.experiment")),
    6: ("frf", ("workbench.frf",)),
    7: ("identify", ("workbench.identify",)),
    8: ("modal", ("workbench.modal",)),
    9: ("fit", ("workbench.fit",)),
    10: ("analysis", ("workbench.analysis", "workbench.specification", "workbench.servo", "workbench.gap")),
    11: ("controllers", ("workbench.controllers", "workbench.designs")),
    12: ("presentation", ("workbench.plots", "workbench.report", "workbench.sections")),
    13: ("pipeline", ("workbench.pipeline", "workbench.sweep")),
    14: ("cli", ("workbench.cli", "workbench.__main__")),
    15: ("front door", ("workbench",)),
}

PRESENTATION = 12
ROOT = "workbench"
PLOT_EXCEPTION = ("plot", "workbench.plots")   # (method name, imported package)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


MODULES = _modules()


def layer_of(module: str) -> int | None:
    """The declared layer of a ``workbench`` module (longest matching prefix), else None."""
    best, best_len = None, -1
    for layer, (_, prefixes) in LAYERS.items():
        for prefix in prefixes:
            covers = module == prefix or (prefix != ROOT and module.startswith(prefix + "."))
            if covers and len(prefix) > best_len:
                best, best_len = layer, len(prefix)
    return best


def _layer_name(layer: int) -> str:
    return f"{layer} ({LAYERS[layer][0]})"


class _Imports(ast.NodeVisitor):
    """Every import of one module: ``(target, line, enclosing function names)``."""

    def __init__(self, module: str, is_package: bool) -> None:
        self.module = module
        self.package = module if is_package else module.rpartition(".")[0]
        self.stack: list[str] = []
        self.found: list[tuple[str, int, tuple[str, ...]]] = []

    def _add(self, target: str, node) -> None:
        self.found.append((target, node.lineno, tuple(self.stack)))

    def visit_FunctionDef(self, node) -> None:
        self.stack.append(node.name)
        self.generic_visit(node)
        self.stack.pop()

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            parts = self.package.split(".")
            base_parts = parts[: len(parts) - (node.level - 1)]
            base = ".".join(base_parts + ([node.module] if node.module else []))
        else:
            base = node.module or ""
        if base == "__future__":
            return
        targets = []
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            target = sub if sub in MODULES else base
            if target not in targets:
                targets.append(target)
        for target in targets:
            self._add(target, node)


def _imports(module: str) -> list[tuple[str, int, tuple[str, ...]]]:
    path = MODULES[module]
    visitor = _Imports(module, path.name == "__init__.py")
    visitor.visit(ast.parse(path.read_text(), filename=str(path)))
    return visitor.found


IMPORTS = {m: _imports(m) for m in MODULES}


def _is_plot_exception(target: str, functions: tuple[str, ...]) -> bool:
    name, package = PLOT_EXCEPTION
    return bool(functions) and functions[-1] == name and (target == package or target.startswith(package + "."))


def _internal_edges() -> dict[str, set[str]]:
    """Module -> the ``workbench`` modules its imports execute (a package's ``__init__`` too,
    when the import enters it from outside)."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for module, found in IMPORTS.items():
        for target, _, _ in found:
            if target != ROOT and not target.startswith(ROOT + "."):
                continue
            graph[module].add(target)
            parts = target.split(".")
            for k in range(2, len(parts)):
                parent = ".".join(parts[:k])
                if parent in MODULES and not (module == parent or module.startswith(parent + ".")):
                    graph[module].add(parent)
    for module in graph:
        graph[module].discard(module)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_every_module_has_a_declared_layer():
    missing = sorted(m for m in MODULES if layer_of(m) is None)
    assert not missing, f"modules without a declared layer (add them to LAYERS): {missing}"


def test_no_import_cycle():
    cycles = _cycles(_internal_edges())
    assert not cycles, "import cycles (function-level imports included):\n" + "\n".join(
        "  " + " <-> ".join(c) for c in cycles)


def test_no_upward_import():
    bad = []
    for module, found in IMPORTS.items():
        here = layer_of(module)
        if module == ROOT:
            continue
        for target, line, functions in found:
            if target == ROOT or not target.startswith(ROOT + ".") or _is_plot_exception(target, functions):
                continue
            there = layer_of(target)
            if there is None or there > here:
                where = f" (in {'.'.join(functions)})" if functions else ""
                bad.append(f"  {module} [layer {_layer_name(here)}] line {line}{where} imports {target} "
                           f"[layer {_layer_name(there) if there is not None else 'undeclared'}]")
    assert not bad, "imports of a higher layer:\n" + "\n".join(bad)


def test_no_matplotlib_below_presentation():
    bad = []
    for module, found in IMPORTS.items():
        if layer_of(module) >= PRESENTATION:
            continue
        for target, line, functions in found:
            if target == "matplotlib" or target.startswith(("matplotlib.", "pylab")):
                where = f" (in {'.'.join(functions)})" if functions else ""
                bad.append(f"  {module} [layer {_layer_name(layer_of(module))}] line {line}{where} imports {target}")
    assert not bad, (f"matplotlib below the presentation layer {_layer_name(PRESENTATION)} "
                     "(a result's .plot() may call workbench.plots instead):\n" + "\n".join(bad))


def test_no_submodule_imports_the_package_root():
    bad = [f"  {module} line {line} imports the package root '{ROOT}'"
           for module, found in IMPORTS.items() if module != ROOT
           for target, line, _ in found if target == ROOT]
    assert not bad, ("submodules must import what they need from its module, not from the front door "
                     f"'{ROOT}':\n" + "\n".join(bad))


@pytest.mark.parametrize("source, expected", [
    ("from .. import errors", "workbench.errors"),
    ("from ..models import ModalModel", "workbench.models"),
    ("from . import conversion", "workbench.modal.conversion"),
    ("import workbench.fit.structure", "workbench.fit.structure"),
])
def test_relative_imports_are_resolved(source, expected):
    visitor = _Imports("workbench.modal.table", False)
    visitor.visit(ast.parse(source))
    assert [t for t, _, _ in visitor.found] == [expected]


def test_plot_exception_is_only_for_plot_methods():
    assert _is_plot_exception("workbench.plots.frf", ("FRF", "plot")) or _is_plot_exception(
        "workbench.plots.frf", ("plot",))
    assert not _is_plot_exception("workbench.plots.frf", ("add_section",))
    assert not _is_plot_exception("workbench.report", ("plot",))
