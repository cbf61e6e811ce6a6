"""Errors raised by the workbench.

Every error a user can provoke is a :class:`WorkbenchError`. Messages name the argument,
what was expected and what was received, e.g.
``DatasetError("u: expected shape (n_experiments, n_samples, 6), got (6, 20000)")``.
"""

from __future__ import annotations

__all__ = [
    "WorkbenchError",
    "DatasetError",
    "ModelError",
    "IdentificationError",
    "ModalError",
    "FitError",
    "ControllerError",
    "ConfigError",
]


class WorkbenchError(Exception):
    """Base class of every error the workbench raises on bad input or failed work."""


class ConfigError(WorkbenchError, ValueError):
    """A setting, option or effect parameter is not valid."""


class DatasetError(WorkbenchError, ValueError):
    """A dataset (file or arrays) does not conform to ``workbench.dataset/1``."""


class ModelError(WorkbenchError, ValueError):
    """A model (arrays or file) is malformed or not usable for the requested operation."""


class IdentificationError(WorkbenchError, ValueError):
    """Subspace identification cannot run on the given data or settings."""


class ModalError(WorkbenchError, ValueError):
    """A model cannot be converted to, or analysed in, modal form."""


class FitError(WorkbenchError, RuntimeError):
    """A structured fit failed in a way that leaves no usable model."""


class ControllerError(WorkbenchError, ValueError):
    """A controller (arrays, file or design) is malformed or its design failed."""
