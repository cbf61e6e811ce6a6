"""One scenario through the whole pipeline: experiment -> fit -> design -> validation.

:func:`run_scenario` is what every worker runs (a process of the local pool or a Dask
worker): it takes a scenario's resolved parameters (:mod:`workbench.sweep.spec`) and returns
a plain dict (``status``, ``metrics``, ``error``, ``seconds``) that pickles and stores as JSON.
It never raises: a scenario that fails is ``status = "failed"`` with the error's text, and the
sweep goes on.

Steps, all seeded by the scenario's ``seed``, run as a :class:`~workbench.case.Case`
(:func:`workbench.case.run_case`, the orchestration the demo and the tests use):

1. the closed-loop experiment on the scenario's stage
   (:func:`workbench.experiment.run_experiment`);
2. identify -> modal -> fit (:func:`workbench.fit.fit_dataset`);
3. the design on the fitted model (``targets``, with ``fs`` the experiment's rate);
4. the controller closed on the *true* stage (with what ``after_fit`` names on top of the
   experiment's stage): loop metrics and the design's verifiable targets, overridden by
   ``validation`` (:func:`workbench.case.validate`).

Steps 1-3 depend only on what the experiment sees (the stage before ``after_fit``, the
experiment, seed, fit, design and targets), so scenarios that differ only in what ``after_fit``
names or in ``validation`` share them: a worker keeps the last :data:`SHARED_DESIGNS` designs
and runs the experiment, fit and design once per such group (the same numbers as running them
again: every step is seeded), then validates each scenario on its own true stage.

Metrics (JSON; ``None`` where a number is not finite):

``crossover_hz`` (per loop), ``crossover_min_hz`` / ``crossover_mean_hz`` (over the loops of
the crossover target, ``validation.crossover_axes``, default all), ``S_peak_db`` (``||S||inf``
in dB) and ``S_peak`` (the same, absolute), ``S_peak_hz``, ``stable``, ``spectral_radius``,
``disk_margin_mimo``, ``flexible_damping_min`` (least damping of the closed-loop poles in the
bands around the flexible modes) and ``flexible_poles``, ``targets`` (one row per target,
:func:`~workbench.specification.check_targets`) and ``targets_met``, ``specification`` (the targets
checked), the fit's ``fit_converged``, ``fit_consistent``, ``fit_cost_per_dof`` and
``fit_p_value`` (the SML self-check; ``None`` after an FRF refinement), ``fit_frequencies_hz``
and ``fit_input_delay_s``, the design model's own ``predicted_crossover_min_hz`` and
``predicted_S_peak_db``, and the ``warnings`` raised on the way.
"""

from __future__ import annotations

import hashlib
import json
import time
import traceback
import warnings
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..io import json_number as _finite
from ..io import jsonable

__all__ = ["run_scenario"]


def run_scenario(params: Mapping, root: str | None = None) -> dict:
    """Run one scenario and return ``{"status", "metrics", "error", "seconds"}``.

    Parameters
    ----------
    params : mapping
        The scenario's resolved parameters (:attr:`workbench.sweep.spec.Scenario.params`).
    root : str, optional
        Folder a design script's relative path is resolved against (the scenario file's).

    Returns
    -------
    dict
        ``status`` ``"ok"`` or ``"failed"``; ``metrics`` (``None`` when failed); ``error``
        (``None``, or the error's type and message); ``seconds`` (wall time of the scenario).
    """
    t0 = time.perf_counter()
    try:
        metrics = _run(params, root)
        return {"status": "ok", "metrics": metrics, "error": None, "seconds": time.perf_counter() - t0}
    except Exception as exc:   # a failing scenario is recorded, never stops the sweep
        text = f"{type(exc).__name__}: {exc}"
        from ..errors import WorkbenchError

        if not isinstance(exc, WorkbenchError):
            tb = traceback.extract_tb(exc.__traceback__)
            if tb:
                text += f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})"
        return {"status": "failed", "metrics": None, "error": text, "seconds": time.perf_counter() - t0}


#: Designs (experiment -> fit -> design) a worker keeps for the scenarios that share them.
SHARED_DESIGNS = 8
_designs: OrderedDict[str, tuple] = OrderedDict()


def _design_key(params: Mapping, stage, root: str | None) -> str:
    """What steps 1-3 depend on: the experiment's stage (its effects) and the parameters that
    are not the stage's (``STAGE_KEYS``: their effect is in the stage) nor the validation's."""
    from .stages import STAGE_KEYS

    doc = {k: v for k, v in params.items() if k not in STAGE_KEYS and k != "validation"}
    doc["stage"] = [repr(e) for e in stage.effects]
    doc["root"] = root
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()).hexdigest()


def _designed(params: Mapping, stage, root: str | None):
    """The :class:`~workbench.case.CaseResult` of steps 1-3 and its warnings, shared by the
    scenarios of one key."""
    from ..case import Case, run_case
    from .stages import design_path, experiment_config

    key = _design_key(params, stage, root)
    if key in _designs:
        _designs.move_to_end(key)
        return _designs[key]
    f = params["fit"]
    case = Case(stage, experiment=experiment_config(params), seed=int(params["seed"]),
                fit={"order": f["order"] or None, "fit_delay": f["fit_delay"], "refine": f["refine"]},
                design=design_path(params["design"], root), targets=dict(params["targets"]))
    with warnings.catch_warnings(record=True) as log:
        warnings.simplefilter("always")
        entry = (run_case(case, until="design"), tuple(log))
    _designs[key] = entry
    while len(_designs) > SHARED_DESIGNS:
        _designs.popitem(last=False)
    return entry


def _run(params: Mapping, root: str | None) -> dict:
    from ..case import specification_of, validate, warning_texts
    from .stages import build_stages

    with warnings.catch_warnings(record=True) as log:
        warnings.simplefilter("always")
        stage, true_stage = build_stages(params)
        designed, shared_log = _designed(params, stage, root)
        out, K = designed.design, designed.controller
        spec = specification_of(out, params["validation"])
        metrics = validate(true_stage, K, designed.fs, spec, band_margin=params["validation"]["band_margin"])
    caught = list(warning_texts(list(shared_log) + list(log)))
    result = designed.fitted.result
    check = getattr(result, "check", None)
    model = result.model
    predicted = out.get("predicted") or {}
    pxo = [v for v in (predicted.get("crossover_hz") or {}).values() if v is not None]
    metrics.update({
        "specification": jsonable(spec.to_dict()),
        "controller": K.name,
        "fit_converged": bool(result.converged),
        "fit_consistent": None if check is None else bool(check.consistent),
        "fit_cost_per_dof": None if check is None else _finite(check.cost_per_dof),
        "fit_p_value": None if check is None else _finite(check.p_value),
        "fit_frequencies_hz": [_finite(model.frequency_hz[i]) for i in model.indices("flexible")],
        "fit_input_delay_s": _finite(np.mean(model.input_delay)) if model.input_delay is not None else None,
        "predicted_crossover_min_hz": _finite(min(pxo)) if pxo else None,
        "predicted_S_peak_db": _finite(predicted.get("S_peak_db")),
        "warnings": caught,
    })
    return metrics
