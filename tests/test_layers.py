"""The package is a layer cake: every module imports only from its own layer or lower ones.

The layers and the matplotlib ban are import-linter contracts (``[tool.importlinter]`` in
``pyproject.toml``, run by ``lint-imports`` in ``make lint`` and by
:func:`test_import_contracts_are_kept`). This file checks what the contracts do not say,
reading the import graph from the source with :mod:`ast` (every ``import`` statement, those
inside functions included, relative imports resolved):

1. every module belongs to a declared layer,
2. no import cycle between modules,
3. the contracts' ignored imports are all ``.plot()`` delegations: inside a method named
   ``plot``, a result may import ``workbench.plots.*`` (python-control style),
4. no submodule imports the package root ``workbench`` (the front door is for users).
"""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "workbench"
CONTRACTS = {c["name"]: c for c in tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())[
    "tool"]["importlinter"]["contracts"]}
LAYER_CONTRACT = CONTRACTS["layers only import downwards"]

#: The declared layers, lowest first (the contract lists them highest first). A module belongs
#: to the longest prefix listed here (a package prefix covers its submodules); the root
#: ``workbench`` (the front door) is the top layer and covers only its ``__init__``.
LAYERS: dict[int, tuple[str, ...]] = {
    i: tuple(m.strip() for m in layer.split(":")) for i, layer in enumerate(reversed(LAYER_CONTRACT["layers"]))}
LAYERS[len(LAYERS)] = ("workbench",)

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
    for layer, prefixes in LAYERS.items():
        for prefix in prefixes:
            covers = module == prefix or (prefix != ROOT and module.startswith(prefix + "."))
            if covers and len(prefix) > best_len:
                best, best_len = layer, len(prefix)
    return best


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


def test_import_contracts_are_kept():
    """``lint-imports``: no upward import, no matplotlib below the presentation layer."""
    r = subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
                        "sys.exit(lint_imports_command())", "--no-cache"],
                       cwd=PACKAGE.parent, capture_output=True, text=True)
    assert r.returncode == 0 and f"{len(CONTRACTS)} kept, 0 broken" in r.stdout, r.stdout + r.stderr


def test_ignored_imports_are_plot_methods():
    ignored = {i for c in CONTRACTS.values() for i in c.get("ignore_imports", [])}
    assert ignored, "expected the .plot() delegations among the contracts' ignored imports"
    for item in ignored:
        importer, _, imported = (x.strip() for x in item.partition("->"))
        found = [functions for target, _, functions in IMPORTS[importer] if target == imported]
        assert found and all(_is_plot_exception(imported, f) for f in found), (
            f"{item}: ignored by the import contracts, but not only imported inside a method named plot")


def test_the_matplotlib_ban_covers_every_layer_below_presentation():
    banned = set(CONTRACTS["numerics never import matplotlib"]["source_modules"])
    presentation = next(i for i, prefixes in LAYERS.items() if "workbench.plots" in prefixes)
    below = {p for i, prefixes in LAYERS.items() if i < presentation for p in prefixes}
    assert banned == below, sorted(banned ^ below)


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
