"""Deprecation shims kept for one release."""

from __future__ import annotations

import sys
import types
import warnings
from collections.abc import Callable
from typing import Any


class _CallablePackage(types.ModuleType):
    """A package that still answers a call to the function that used to shadow it."""

    __deprecated_call__: tuple[Callable[..., Any], str]

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        function, message = self.__deprecated_call__
        warnings.warn(message, DeprecationWarning, stacklevel=2)
        return function(*args, **kwargs)


def callable_package(module_name: str, function: Callable[..., Any], old: str, new: str) -> None:
    """Make the package ``module_name`` callable as ``function``, with a :class:`DeprecationWarning`.

    ``wb.fit`` and ``wb.identify`` were functions that replaced the subpackages ``workbench.fit``
    and ``workbench.identify`` on the package root; they are the subpackages again, and calling
    them still runs the function (``old`` -> ``new``) for one release.

    Parameters
    ----------
    module_name : str
        The package's ``__name__`` (it must be in :data:`sys.modules`).
    function : callable
        What a call of the package runs.
    old, new : str
        The deprecated spelling and its replacement, for the warning.
    """
    module = sys.modules[module_name]
    module.__class__ = _CallablePackage
    package: _CallablePackage = module  # type: ignore[assignment]   # (its class was just changed)
    package.__deprecated_call__ = (function, f"{old}(...) is deprecated: call {new}(...) ({old} is the package)")
