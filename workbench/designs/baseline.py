"""Baseline design: rigid-body decoupling, per-axis PID-lead and a low-pass, one bandwidth.

``design(model, **targets)`` returns the controller; run as a module::

    python -m workbench.designs.baseline --model MODEL.npz --out baseline.npz [--target bandwidth_hz=80]
    python -m workbench.designs.baseline --model MODEL.npz --search     # highest bandwidth, as JSON

``crossover_hz`` (the same as ``bandwidth_hz``: this loop shape crosses over at its
bandwidth) sets the crossover; without either, the design takes the highest bandwidth whose
loop *on the design model* is stable with ``||S||inf <= s_max_db - design_margin_db``
(:func:`workbench.analysis.search_bandwidth`). On the paper's stage the edge is about 88 Hz
with one sample of computation delay (``docs/controller.md``): above it the lightly damped
918 / 1031 Hz modes, which this controller does not see, push the sensitivity peak up and
finally destabilise the loop. When the design model predicts ``||S||inf`` above
``s_max_db`` the design warns.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Callable

from .._checks import real_number
from ..controllers.base import LinearController
from ..controllers.baseline import baseline_controller
from ..controllers.pole_placement import DesignWarning
from ..controllers.scripts import load_design_model, script_main
from ..errors import ControllerError
from ..models import ModalModel
from ..specification import Specification

__all__ = ["SHAPE", "SPECIFICATION", "design", "design_report", "search", "main"]

#: Loop shape tuned once on the paper's stage (lead 4, integrator at wc/10, low-pass at 6 wc).
SHAPE = dict(lead_ratio=4.0, integral_ratio=10.0, lowpass_ratio=6.0, lowpass_damping=0.7)

DESCRIPTION = ("baseline (decoupling + PID-lead + low-pass); --search: highest bandwidth "
               "with ||S||inf <= 6 dB on the stage")


#: What the design is asked for: (unit, default, meaning).
SPECIFICATION = {
    "fs": ("Hz", "the model's rate, else 10000", "controller sample rate"),
    "crossover_hz": ("Hz", "none: highest that meets s_max_db", "crossover of every axis (alias: bandwidth_hz)"),
    "bandwidth_hz": ("Hz", "crossover_hz", "the same as crossover_hz"),
    "s_max_db": ("dB", "the Specification's", "||S||inf limit (the bandwidth search's and the validation target)"),
    "design_margin_db": ("dB", "the Specification's",
                         "the bandwidth search aims at s_max_db - design_margin_db on the model"),
    "robust_shift": ("1", "the Specification's", "validation target: flexible frequencies x (1 +/- robust_shift)"),
    "robust_s_max_db": ("dB", "the Specification's", "validation target: ||S||inf of the shifted plants"),
    "lead_ratio": ("1", "4.0", "lead zero at crossover / lead_ratio, pole at crossover x lead_ratio"),
    "integral_ratio": ("1", "10.0", "integrator corner at crossover / integral_ratio"),
    "lowpass_ratio": ("1", "6.0", "second-order low-pass at lowpass_ratio x crossover"),
    "lowpass_damping": ("1", "0.7", "damping of the low-pass"),
}


def _number(value, name: str) -> float:
    return real_number(value, name, ControllerError)


def design_report(model: ModalModel, *, fs: float | None = None, bandwidth_hz: float | None = None,
                  crossover_hz: float | None = None, s_max_db: float | None = None,
                  design_margin_db: float | None = None, robust_shift: float | None = None,
                  robust_s_max_db: float | None = None, **shape) -> dict:
    """The design and what it was made for (see :func:`design`): ``{"controller", "targets",
    "specification", "predicted"}``. Targets not given are :class:`Specification`'s defaults
    (the one place they are written)."""
    from ..analysis import _flexible_hz, frequency_grid, loop_metrics, search_bandwidth

    fs = 10_000.0 if fs is None else _number(fs, "fs")
    asked = dict(s_max_db=s_max_db, design_margin_db=design_margin_db, robust_shift=robust_shift,
                 robust_s_max_db=robust_s_max_db)
    base = Specification(flexible_damping=None).replace(**{k: v for k, v in asked.items() if v is not None})
    s_max_db, design_margin_db = base.s_max_db, base.design_margin_db
    unknown = sorted(set(shape) - set(SHAPE))
    if unknown:
        raise TypeError(f"{unknown[0]}: not a baseline target; expected one of {', '.join(SPECIFICATION)}")
    given = crossover_hz if crossover_hz is not None else bandwidth_hz
    if given is not None:
        given = _number(given, "crossover_hz" if crossover_hz is not None else "bandwidth_hz")
        if not given > 0:
            raise ControllerError(f"crossover_hz: expected a frequency > 0 Hz, got {given}")
    f_hz = frequency_grid(fs, n=1200, dense=_flexible_hz(model))

    def make(bw):
        return baseline_controller(model, fs, bw, **{**SHAPE, **shape})

    if given is None:
        try:
            given = search_bandwidth(make, model, fs, s_max_db=s_max_db - design_margin_db,
                                     lo=min(10.0, fs / 400), hi=0.999 * fs / 8, growth=1.15, tol=0.25,
                                     f_hz=f_hz).parameter
        except ControllerError as exc:
            raise ControllerError(f"s_max_db: expected a target the design model can meet, got {s_max_db:g} dB "
                                  f"({exc})") from exc
    K = make(given)
    m = loop_metrics(model, K, fs, f_hz=f_hz)
    if not m.stable or m.S_peak_db > s_max_db + 1e-9:
        warnings.warn(f"s_max_db: the design model predicts ||S||inf = {m.S_peak_db:.2f} dB "
                      f"({'stable' if m.stable else 'UNSTABLE'}) above the target {s_max_db:g} dB", DesignWarning,
                      stacklevel=3)
    spec = base.replace(crossover_hz=float(given))
    from ..specification import check_targets

    return {"controller": K, "targets": {"bandwidth_hz": float(given), **SHAPE, **shape}, "specification": spec,
            "verdicts": check_targets(model, K, fs, spec), "predicted": m.to_dict()}


def design(model: ModalModel, *, fs: float | None = None, bandwidth_hz: float | None = None,
           crossover_hz: float | None = None, s_max_db: float | None = None, **shape) -> LinearController:
    """Baseline controller for ``model`` at ``fs`` with crossover ``crossover_hz`` (or ``bandwidth_hz``).

    Without a crossover: the highest one whose loop on the design model keeps
    ``||S||inf <= s_max_db - design_margin_db`` (both :class:`Specification`'s by default).
    ``crossover_hz`` (or no crossover) also checks the design model's ``||S||inf`` and warns
    (:class:`~workbench.controllers.pole_placement.DesignWarning`) above ``s_max_db``;
    ``bandwidth_hz`` alone is the bare loop shape (no check; :func:`design_report` checks).
    ``fs`` defaults to 10 kHz (``workbench design`` passes the model file's rate).

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> design(paper_model(), crossover_hz=60.0).name
    'baseline 60 Hz'
    """
    if bandwidth_hz is not None and crossover_hz is None:   # the bare loop shape: no prediction, no search
        unknown = sorted(set(shape) - set(SHAPE))
        if unknown:
            raise TypeError(f"{unknown[0]}: not a baseline target; expected one of {', '.join(SPECIFICATION)}")
        return baseline_controller(model, 10_000.0 if fs is None else _number(fs, "fs"),
                                   _number(bandwidth_hz, "bandwidth_hz"), **{**SHAPE, **shape})
    return design_report(model, fs=fs, bandwidth_hz=bandwidth_hz, crossover_hz=crossover_hz, s_max_db=s_max_db,
                         **shape)["controller"]


def search(model: ModalModel, *, fs: float | None = None, s_max_db: float | None = None,
           design: Callable[..., LinearController] = design) -> dict:
    """Highest bandwidth of this loop shape with ``||S||inf <= s_max_db`` (default: the
    :class:`Specification`'s) on the simulated stage (``design`` a function like :func:`design`
    taking ``fs`` and ``bandwidth_hz``)."""
    from ..analysis import search_bandwidth
    from ..stage import Stage

    fs = 10_000.0 if fs is None else fs
    s_max_db = Specification().s_max_db if s_max_db is None else _number(s_max_db, "s_max_db")
    res = search_bandwidth(lambda bw: design(model, fs=fs, bandwidth_hz=bw), Stage(), fs, s_max_db=s_max_db,
                           lo=40.0, step=10.0, tol=0.25)
    return dict(bandwidth_hz=res.parameter, crossover_hz=res.metrics.to_dict()["crossover_hz"],
                S_peak_db=res.metrics.S_peak_db, SG_peak_db=res.metrics.to_dict()["SG_peak_db"])


def main(argv=None, *, design: Callable[..., LinearController] = design, script: str = __file__,
         design_report: Callable[..., dict] | None = design_report) -> int:
    """``--search`` prints the bandwidth search as JSON; otherwise design and save."""
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)   # --search, else the design command line
    pre.add_argument("--search", action="store_true")
    pre.add_argument("--model", default="paper")
    known, _ = pre.parse_known_args(argv)
    if known.search:
        print(json.dumps(search(load_design_model(known.model), design=design), indent=2))
        return 0
    return script_main(design, DESCRIPTION, argv, script=script, design_report=design_report)


if __name__ == "__main__":
    sys.exit(main())
