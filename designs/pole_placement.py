"""Pole-placement modal controller, designed by optimisation: the design written out to copy.

An example design script. It does what the shipped ``workbench.designs.pole_placement``
does, step by step, so each step can be changed:

1. the specification (:func:`workbench.specification.default_specification`; here with a
   payload variant added: the design must also hold with a 10 % heavier moving body),
2. the search space of the pole pattern and its starts (the pattern derived from the model
   at a scanned bandwidth, and the pattern tuned once by hand on the paper's stage),
3. the search (:func:`workbench.designs.search.optimise_design`: the highest lowest crossover
   meeting every target on the model and its variants),
4. the check of the stored targets on the design model (:func:`workbench.specification.check_targets`),
   a warning for each one missed.

Run it as a script::

    python designs/pole_placement.py --model MODEL.npz --out pp.npz [--target s_max_db=6]

or through ``workbench design designs/pole_placement.py --model MODEL.npz --out pp.npz``.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

from workbench.analysis import loop_metrics
from workbench.controllers import LinearController
from workbench.controllers.pole_placement import DesignWarning, pole_placement
from workbench.controllers.scripts import script_main
from workbench.designs import pole_placement as shipped
from workbench.designs.search import optimise_design
from workbench.io import jsonable
from workbench.models import ModalModel
from workbench.specification import Variant, check_targets, default_specification, missed

TARGETS = dict(shipped.TARGETS)   # the hand-tuned pattern: one start of the search
SPECIFICATION = shipped.SPECIFICATION   # every target: unit, default, meaning

#: The variants this example adds to the default specification.
VARIANTS = (Variant(name="payload +10 %", payload=1 / 1.1),)


def design_report(model: ModalModel, *, fs: float | None = None, max_evaluations: int = 900,
                  **targets) -> dict:
    """The design, its specification and its own check (the keys of the shipped design's report)."""
    fs = 10_000.0 if fs is None else float(fs)
    if targets.get("bandwidth_hz") is not None or targets.get("rigid_poles") is not None:
        return shipped.design_report(model, fs=fs, **targets)   # an explicit pattern: used as given
    # 1. the specification: the defaults for this model, the engineer's targets, the variants
    spec = default_specification(model, **targets)
    spec = spec.replace(variants=spec.variants + VARIANTS)
    # 2. the search space and the starts
    space = shipped.PatternSpace(model, fs, spec, {})

    def make(p: np.ndarray) -> LinearController:
        return pole_placement(model, fs, **space.pattern(p))

    starts = [space.vector(shipped.derived_pattern(model, fs, fs / 60))]
    if space.nr == len(TARGETS["axis_bandwidth_scale"]):
        starts.append(space.vector({**TARGETS, "delay_pole_hz": TARGETS["delay_pole_hz"] / 1e4 * fs}))
    # 3. the search on the design model (and its variants)
    found = optimise_design(make, starts, space.lower, space.upper, model, fs, spec, log_scale=space.log,
                            maximise_crossover=bool(space.nr), max_evaluations=max_evaluations)
    K = found.controller
    # 4. the reached crossover stored, every stored target checked on the design model
    m = loop_metrics(model, K, fs)
    axes = list(m.axes)
    xo = m.crossover_hz[[axes.index(a) for a in (spec.crossover_axes or axes)]]
    if spec.crossover_hz is None and np.any(np.isfinite(xo)):
        spec = spec.replace(crossover_hz=round(float(np.nanmin(xo)), 1))
    verdicts = check_targets(model, K, fs, spec, metrics=m)
    for v in missed(verdicts):
        warnings.warn(f"{v.target}: the design model misses the target by {v.missed_by:.3g} (required "
                      f"{v.required}; predicted {v.measured})", DesignWarning, stacklevel=2)
    return {"controller": K, "targets": jsonable(space.pattern(found.parameters)), "specification": spec,
            "verdicts": verdicts, "predicted": m.to_dict(), "search": found}


def design(model: ModalModel, **targets) -> LinearController:
    """Modal pole-placement controller for ``model`` (``fs`` and any specification field)."""
    return design_report(model, **targets)["controller"]


if __name__ == "__main__":
    sys.exit(script_main(design, "pole placement searched on the design model (example)", script=__file__,
                         design_report=design_report))
