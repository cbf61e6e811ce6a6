"""Designs shipped with the package, and loading a design by name or by script path.

Layer 11 (the design layer). A design is a module with ``design(model, **targets) ->
LinearController``. Four ship here: :mod:`workbench.designs.baseline` (rigid-body decoupling,
PID-lead, low-pass; one bandwidth), :mod:`workbench.designs.classical` (the same loop with
notches at the modes, every parameter searched for the specification),
:mod:`workbench.designs.pole_placement` (modal state feedback with an observer) and
:mod:`workbench.designs.mpc_modal` (a constrained modal MPC, itself a LinearController: its
unconstrained equivalent). The ``designs/`` folder of the source tree holds the same four as
example scripts to copy; :func:`load_design` takes
either a built-in name or such a script's path.

Examples
--------
>>> from workbench.models import paper_model
>>> K = design("baseline", paper_model(), bandwidth_hz=60.0)
>>> K.name
'baseline 60 Hz'
>>> sorted(BUILTIN)
['baseline', 'classical', 'mpc_modal', 'pole_placement']
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from types import ModuleType

from ..controllers.base import LinearController
from ..controllers.scripts import load_design_model, load_design_model_file, load_design_script, model_rate
from ..errors import ConfigError, ControllerError
from ..models import ModalModel

__all__ = ["BUILTIN", "load_design", "design", "design_model"]

#: Built-in design name -> its module.
BUILTIN = {"baseline": f"{__name__}.baseline", "classical": f"{__name__}.classical",
           "pole_placement": f"{__name__}.pole_placement", "mpc_modal": f"{__name__}.mpc_modal"}


def load_design(spec: str | os.PathLike) -> ModuleType:
    """The design module ``spec`` names: a built-in name (``"baseline"``, ``"classical"``,
    ``"pole_placement"``, ``"mpc_modal"``) or the path of a design script (``*.py``)."""
    if isinstance(spec, ModuleType):
        if not callable(getattr(spec, "design", None)):
            raise ConfigError(f"design: module {spec.__name__!r} has no design(model, **targets)")
        return spec
    if not isinstance(spec, (str, os.PathLike)):
        raise ConfigError(f"design: expected a built-in design name {sorted(BUILTIN)} or a design script path, "
                          f"got {type(spec).__name__}")
    key = str(spec).strip().replace("-", "_").replace(" ", "_")
    if key in BUILTIN:
        return importlib.import_module(BUILTIN[key])
    path = Path(spec)
    if path.suffix == ".py" or path.is_file():
        return load_design_script(path)
    raise ConfigError(f"design: expected a built-in design name {sorted(BUILTIN)} or a design script path (.py), "
                      f"got {str(spec)!r}")


def design_model(model) -> ModalModel:
    """The design model: a :class:`ModalModel`, anything with a ``.model`` that is one (a fit
    result), ``"paper"`` or a fitted-model file."""
    if isinstance(model, ModalModel):
        return model
    inner = getattr(model, "model", None)
    if isinstance(inner, ModalModel):
        return inner
    if isinstance(model, (str, os.PathLike)):
        return load_design_model(model)
    raise ControllerError(f"model: expected a ModalModel, a fit result, 'paper' or a fitted model file, "
                          f"got {type(model).__name__}")


def design(spec: str | os.PathLike, model, **targets) -> LinearController:
    """Run a design on a model.

    Parameters
    ----------
    spec : str or path
        A built-in design name (``"baseline"``, ``"pole_placement"``) or a design script path.
    model : ModalModel, fit result, "paper" or path
        The design model (see :func:`design_model`).
    **targets
        Passed to the design's ``design(model, **targets)`` (e.g. ``fs``, ``crossover_hz``,
        ``s_max_db``, ``flexible_damping``; ``workbench design DESIGN --list-targets`` lists
        them). A model file's sample rate (its metadata ``fs``) is the default ``fs``.

    Returns
    -------
    LinearController
    """
    module = load_design(spec)
    m = design_model(model)
    if isinstance(model, (str, os.PathLike)) and "fs" not in targets:
        rate = model_rate(load_design_model_file(model)[1])
        if rate:
            targets = {**targets, "fs": rate}
    try:
        K = module.design(m, **targets)
    except TypeError as exc:
        raise ControllerError(f"targets: design {str(spec)!r} rejected the targets {sorted(targets)} ({exc})") from exc
    if not isinstance(K, LinearController):
        raise ControllerError(f"design: expected a LinearController from {str(spec)!r}, got {type(K).__name__}")
    return K
