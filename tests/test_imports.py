"""Every module of the package imports on its own (``make quick`` runs this first of all)."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

import workbench

MODULES = sorted(m.name for m in pkgutil.walk_packages(workbench.__path__, "workbench."))


def test_the_package_has_its_layers():
    assert {"workbench.models", "workbench.identify", "workbench.fit", "workbench.controllers",
            "workbench.gap", "workbench.sweep", "workbench.cli"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_module_imports(name):
    module = importlib.import_module(name)
    assert module.__name__ == name
