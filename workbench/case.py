"""One case through the workbench: experiment (or a dataset) -> fit -> design -> validation.

The one orchestration of the steps: the demo (:mod:`workbench.pipeline`), the scenario sweep
(:mod:`workbench.sweep`) and the tests run a :class:`Case` with :func:`run_case`, and the command
line's sub-commands (``experiment``, ``fit``, ``design``, ``validate``) call the same step
functions one at a time:

=============  ===============================================  =====================================
step           what it runs                                     skipped when
=============  ===============================================  =====================================
experiment     :func:`workbench.experiment.run_experiment`       ``dataset`` or ``model`` is given
fit            :func:`workbench.fit.fit_dataset`                 ``model`` is given
design         :func:`workbench.controllers.scripts.run_design`  ``design`` is None
validation     :func:`validate` (loop metrics and the targets)   ``validate_on`` is None
=============  ===============================================  =====================================

Every step is seeded by the case's ``seed``: the same case gives the same numbers. The
validation checks the specification the design stored (:mod:`workbench.specification`), with
the case's ``validation`` entries on top, on the true plant ``validate_on``.

Examples
--------
>>> from workbench.models import paper_model
>>> res = run_case(Case(model=paper_model(), fs=10_000.0, design="baseline",
...                     targets={"bandwidth_hz": 80.0}, validate_on=Stage()))
>>> res.metrics["stable"], res.controller.name, list(res.seconds)
(True, 'baseline 80 Hz', ['design', 'validation'])
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ConfigError, ControllerError
from .io import json_number as _finite
from .io import jsonable
from .models import LinearController, ModalModel
from .stage import Stage

__all__ = ["Case", "CaseResult", "run_case", "validate", "specification_of", "warning_texts", "STEPS"]

#: The steps of a case, in order (``run_case(..., until=...)`` stops after one).
STEPS = ("experiment", "fit", "design", "validation")


@dataclass(frozen=True, eq=False)
class Case:
    """What one run of the workbench is given (see the module docstring).

    Attributes
    ----------
    stage : Stage
        The stage the experiment runs on (default: the paper's stage, no effects).
    experiment : ExperimentConfig, optional
        The experiment's settings (default: :class:`~workbench.experiment.ExperimentConfig()`).
    dataset : Dataset, optional
        Measured data instead of the experiment.
    model : ModalModel, optional
        A design model instead of the experiment and the fit (then ``fs`` is required).
    fs : float, optional
        Controller rate in Hz (default: the data's rate).
    seed : int or numpy Generator
        Seeds the experiment (a Generator is drawn from, and goes on for the caller's next steps).
    fit : mapping
        Keywords of :func:`workbench.fit.fit_dataset` (``order``, ``refine``, ...; ``fit_delay``
        goes to its structure options).
    design : str or module, optional
        A built-in design's name, a design script's path or a loaded design module; None: no design.
    targets : mapping
        The design's targets (``fs`` defaults to the case's rate).
    validate_on : Stage, optional
        The true plant the controller is closed on; None: no validation.
    validation : mapping
        Entries of the stored specification replaced for the validation (``crossover_hz``,
        ``s_max_db``, ``robust_shift``, ...; ``flexible_damping = 0`` turns that check off).
    band_margin : float
        Relative margin of the flexible-mode bands of the loop metrics.
    """

    stage: Stage = field(default_factory=Stage)
    experiment: Any = None
    dataset: Any = None
    model: ModalModel | None = None
    fs: float | None = None
    seed: Any = 0
    fit: Mapping[str, Any] = field(default_factory=dict)
    design: Any = None
    targets: Mapping[str, Any] = field(default_factory=dict)
    validate_on: Stage | None = None
    validation: Mapping[str, Any] = field(default_factory=dict)
    band_margin: float = 0.2

    def __post_init__(self) -> None:
        if not isinstance(self.stage, Stage):
            raise ConfigError(f"stage: expected a Stage, got {type(self.stage).__name__}")
        if self.model is not None and not isinstance(self.model, ModalModel):
            raise ConfigError(f"model: expected a ModalModel, got {type(self.model).__name__}")
        if self.model is not None and self.fs is None:
            raise ConfigError("fs: expected the controller rate in Hz with a given model, got None")
        if self.fs is not None and not float(self.fs) > 0:
            raise ConfigError(f"fs: expected a rate > 0 Hz, got {self.fs!r}")
        if self.validate_on is not None and not isinstance(self.validate_on, Stage):
            raise ConfigError(f"validate_on: expected a Stage or None, got {type(self.validate_on).__name__}")
        unknown = sorted(set(self.validation) - set(_VALIDATION_KEYS))
        if unknown:
            raise ConfigError(f"validation: unknown key {unknown[0]!r}; expected one of {', '.join(_VALIDATION_KEYS)}")


@dataclass(frozen=True, eq=False)
class CaseResult:
    """What :func:`run_case` made, step by step (None for a step not run).

    Attributes
    ----------
    case : Case
    dataset : Dataset or None
        The experiment's data (or the case's own dataset).
    fitted : DatasetFit or None
        The fit (identified model, start, result).
    model : ModalModel
        The design model: the fitted one, or the case's own.
    fs : float
        The controller rate.
    design : dict or None
        The design's output (``controller``, ``specification``, ``predicted``, ``verdicts``, ...).
    metrics : dict or None
        The validation: loop metrics and the verdict of every target (:func:`validate`).
    warnings : tuple of str
        The warnings raised on the way (``Category: message``, each once).
    seconds : dict
        Wall time per step run.
    """

    case: Case
    dataset: Any
    fitted: Any
    model: ModalModel | None
    fs: float
    design: dict | None
    metrics: dict | None
    warnings: tuple[str, ...]
    seconds: dict[str, float]

    def designed(self) -> dict:
        """The design's output; a :class:`~workbench.errors.ControllerError` when the case ran no design."""
        if self.design is None:
            raise ControllerError("design: the case ran no design step (design None, or until before 'design')")
        return self.design

    @property
    def controller(self) -> LinearController | None:
        return None if self.design is None else self.design["controller"]

    @property
    def specification(self):
        """The specification the validation checks (the design's with the case's ``validation``)."""
        return specification_of(self.design, self.case.validation)


_VALIDATION_KEYS = ("crossover_hz", "crossover_tolerance", "s_max_db", "flexible_damping", "robust_shift",
                    "robust_s_max_db", "crossover_axes")


def specification_of(design: Mapping | None, validation: Mapping[str, Any] | None = None):
    """The :class:`~workbench.specification.Specification` a design stored (none stored: the
    loop targets alone) with ``validation``'s entries on top (0 turns the damping check off)."""
    from .specification import Specification

    stored = (design or {}).get("specification")
    spec = Specification.from_dict(stored or {"flexible_damping": None, "robust_shift": 0.0})
    validation = validation or {}
    changes = {k: validation[k] for k in _VALIDATION_KEYS if validation.get(k) is not None and k != "crossover_axes"}
    if validation.get("crossover_axes"):        # none or empty: the stored axes
        changes["crossover_axes"] = tuple(validation["crossover_axes"])
    if changes.get("flexible_damping") == 0:
        changes["flexible_damping"] = None
    return spec.replace(**changes)


def validate(stage, controller: LinearController, fs: float, specification, *, band_margin: float = 0.2) -> dict:
    """The loop metrics and the targets of ``controller`` closed on ``stage`` (one sample of
    computation delay), as plain JSON values (None where a number is not finite).

    ``crossover_hz`` (per loop), ``crossover_min_hz`` / ``crossover_mean_hz`` (over the loops of
    the crossover target), ``S_peak_db`` / ``S_peak`` / ``S_peak_hz``, ``stable``,
    ``spectral_radius``, ``disk_margin_mimo``, ``flexible_damping_min`` and ``flexible_poles``,
    ``targets`` (one row per target, :func:`~workbench.specification.check_targets`) and
    ``targets_met``.
    """
    from .analysis import loop_metrics
    from .specification import Specification, check_targets

    specification = Specification.from_dict(specification)
    m = loop_metrics(stage, controller, fs, band_margin=band_margin)
    rows = [v.to_dict() for v in check_targets(stage, controller, fs, specification, metrics=m)]
    axes = list(specification.crossover_axes or m.axes)
    xo = np.array([m.crossover_hz[list(m.axes).index(a)] for a in axes], float)
    fin = xo[np.isfinite(xo)]
    whole = fin.size == xo.size and fin.size > 0
    return {
        "crossover_hz": {a: _finite(v) for a, v in zip(m.axes, m.crossover_hz)},
        "crossover_axes": axes,
        "crossover_min_hz": _finite(fin.min()) if whole else None,
        "crossover_mean_hz": _finite(fin.mean()) if whole else None,
        "S_peak_db": _finite(m.S_peak_db),
        "S_peak": _finite(10 ** (m.S_peak_db / 20)),
        "S_peak_hz": _finite(m.S_peak_hz),
        "stable": bool(m.stable),
        "spectral_radius": _finite(m.spectral_radius),
        "disk_margin_mimo": _finite(m.disk_margin_mimo),
        "flexible_damping_min": _finite(m.min_flexible_damping),
        "flexible_poles": [{"frequency_hz": _finite(f), "damping": _finite(d)}
                           for f, d in zip(m.flexible_frequency_hz, m.flexible_damping)],
        "targets": jsonable(rows),
        "targets_met": bool(all(r["met"] is not False for r in rows)),
    }


def _design_module(design):
    from .designs import load_design

    return design if hasattr(design, "design") else load_design(str(design))


def run_case(case: Case, *, until: str = "validation", progress: bool = False) -> CaseResult:
    """Run ``case``'s steps (see the module docstring) up to and including ``until``.

    Parameters
    ----------
    case : Case
    until : str
        The last step to run, one of :data:`STEPS` (the steps the case skips are skipped).
    progress : bool
        Progress bars of the experiment and the fit.

    Returns
    -------
    CaseResult
    """
    if not isinstance(case, Case):
        raise ConfigError(f"case: expected a Case, got {type(case).__name__}")
    if until not in STEPS:
        raise ConfigError(f"until: expected one of {', '.join(STEPS)}, got {until!r}")
    last = STEPS.index(until)
    seconds: dict[str, float] = {}
    dataset, fitted, model, design, metrics = case.dataset, None, case.model, None, None
    seed = case.seed if isinstance(case.seed, np.random.Generator) else int(case.seed)
    with warnings.catch_warnings(record=True) as log:
        warnings.simplefilter("always")
        if model is None and dataset is None:
            from .experiment import ExperimentConfig, run_experiment

            t0 = time.perf_counter()
            dataset = run_experiment(case.stage, case.experiment or ExperimentConfig(), rng=seed, progress=progress)
            seconds["experiment"] = time.perf_counter() - t0
        fs = float(case.fs) if case.fs is not None else float(dataset.fs)
        if model is None and last >= STEPS.index("fit"):
            from .fit import fit_dataset
            from .fit.structure import StructureOptions

            t0 = time.perf_counter()
            kw = dict(case.fit)
            options = StructureOptions(fit_delay=bool(kw.pop("fit_delay"))) if "fit_delay" in kw else None
            fitted = fit_dataset(dataset, options=options, progress=progress, **kw)
            model = fitted.result.model
            seconds["fit"] = time.perf_counter() - t0
        if case.design is not None and last >= STEPS.index("design"):
            from .controllers.scripts import run_design

            if model is None:
                raise ConfigError("design: expected a model (the fit's or the case's own), got none")
            t0 = time.perf_counter()
            targets = dict(case.targets)
            targets.setdefault("fs", fs)
            design = run_design(_design_module(case.design), model, targets)
            seconds["design"] = time.perf_counter() - t0
        if design is not None and case.validate_on is not None and last >= STEPS.index("validation"):
            t0 = time.perf_counter()
            spec = specification_of(design, case.validation)
            metrics = validate(case.validate_on, design["controller"], fs, spec, band_margin=case.band_margin)
            seconds["validation"] = time.perf_counter() - t0
    for w in log:   # recorded for the result, and passed on to the caller's own filters
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return CaseResult(case, dataset, fitted, model, fs, design, metrics, warning_texts(log), seconds)


def warning_texts(records) -> tuple[str, ...]:
    """``Category: message`` (at most 300 characters of it) of recorded warnings, each once, in order."""
    out: list[str] = []
    for w in records:
        text = f"{w.category.__name__}: {str(w.message)[:300]}"
        if text not in out:
            out.append(text)
    return tuple(out)
