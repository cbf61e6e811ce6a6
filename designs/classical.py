"""Classical loop (decoupling, PID + lead + low-pass, notches), designed by optimisation: written out to copy.

An example design script. It does what the shipped ``workbench.designs.classical`` does, step
by step, so each step can be changed:

1. the specification (:func:`workbench.specification.default_specification`; here with a
   payload variant added: the design must also hold with a 10 % heavier moving body),
2. the notches: one per (decoupled axis, flexible mode) whose peak on that axis is at least
   ``NOTCH_THRESHOLD_DB`` (the package's, -12 dB) relative to the rigid line there
   (:func:`workbench.controllers.classical.modal_peak_ratio`), started as the inverse of the
   resonance,
3. the search space and its starts (the baseline's loop shape and a derived one, each at the
   highest crossover a scan finds meeting ``s_max_db``, and the derived one below that),
4. the search (:func:`workbench.designs.search.optimise_design`: the highest lowest crossover
   meeting every target on the model and its variants; the flexible damping, which notches do
   not move, is checked and not searched),
5. the check of the stored targets on the design model (:func:`workbench.specification.check_targets`),
   a warning for each one missed.

Run it as a script::

    python designs/classical.py --model MODEL.npz --out classical.npz [--target s_max_db=6]

or through ``workbench design designs/classical.py --model MODEL.npz --out classical.npz``.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

from workbench.analysis import loop_metrics
from workbench.controllers import LinearController
from workbench.controllers.classical import NOTCH_THRESHOLD_DB, Notch, classical_controller, modal_peak_ratio
from workbench.controllers.pole_placement import DesignWarning
from workbench.controllers.scripts import script_main
from workbench.designs import classical as shipped
from workbench.designs.search import optimise_design, scan_bandwidth
from workbench.io import jsonable
from workbench.models import ModalModel
from workbench.specification import Variant, check_targets, default_specification, missed

SHAPE = dict(shipped.SHAPE)                   # the baseline's loop shape: one start of the search
DERIVED_SHAPE = dict(shipped.DERIVED_SHAPE)   # the other start
SPECIFICATION = shipped.SPECIFICATION         # every target: unit, default, meaning

#: The variants this example adds to the default specification.
VARIANTS = (Variant(name="payload +10 %", payload=1 / 1.1),)


def design_report(model: ModalModel, *, fs: float | None = None, max_evaluations: int = 900,
                  **targets) -> dict:
    """The design, its specification and its own check (the keys of the shipped design's report)."""
    fs = 10_000.0 if fs is None else float(fs)
    # 1. the specification: the defaults for this model, the engineer's targets, the variants
    spec = default_specification(model, **targets)
    spec = spec.replace(variants=spec.variants + VARIANTS)
    # 2. the notches: the modes each decoupled axis sees, each notch the inverse of its resonance
    ratio_db = 20 * np.log10(np.maximum(modal_peak_ratio(model), 1e-300))   # (n_flexible, n_axes)
    flexible = model.indices("flexible")
    notches = [Notch(axis=i, mode=int(k), frequency_hz=float(model.frequency_hz[k]),
                     zero_damping=float(model.zeta[k]), pole_damping=0.3)
               for i in range(ratio_db.shape[1]) for j, k in enumerate(flexible)
               if ratio_db[j, i] >= NOTCH_THRESHOLD_DB and model.frequency_hz[k] < 0.45 * fs]
    # 3. the search space and the starts
    space = shipped.ClassicalSpace(model.integrating().size, fs, notches, {})

    def make(p: np.ndarray) -> LinearController:
        return classical_controller(model, fs, **space.loop(p))

    starts = []
    for shape in (SHAPE, DERIVED_SHAPE):
        bw = scan_bandwidth(lambda b, s=shape: make(space.vector(s, b, spec)), model, fs, spec)
        starts.append(space.vector(shape, bw, spec))   # (DERIVED_SHAPE's integrator: from the 10 Hz target)
    # the scan sees the nominal model only: the derived shape also below it, for the shifted modes and the variants
    starts += [space.vector(DERIVED_SHAPE, bw / k, spec) for k in shipped.START_STEPS]
    # 4. the search on the design model (and its variants); the damping is checked below, not searched
    found = optimise_design(make, starts, space.lower, space.upper, model, fs, spec.replace(flexible_damping=None),
                            log_scale=space.log, max_evaluations=max_evaluations)
    K = found.controller
    # 5. the reached crossover stored, every stored target checked on the design model
    m = loop_metrics(model, K, fs)
    axes = list(m.axes)
    xo = m.crossover_hz[[axes.index(a) for a in (spec.crossover_axes or axes)]]
    if spec.crossover_hz is None and np.any(np.isfinite(xo)):
        spec = spec.replace(crossover_hz=round(float(np.nanmin(xo)), 1))
    verdicts = check_targets(model, K, fs, spec, metrics=m)
    for v in missed(verdicts):
        warnings.warn(f"{v.target}: the design model misses the target by {v.missed_by:.3g} (required "
                      f"{v.required}; predicted {v.measured})", DesignWarning, stacklevel=2)
    loop = space.loop(found.parameters)
    record = {**loop, "notches": [nt.to_dict() for nt in loop["notches"]]}
    return {"controller": K, "targets": jsonable(record), "specification": spec, "verdicts": verdicts,
            "predicted": m.to_dict(), "search": found}


def design(model: ModalModel, **targets) -> LinearController:
    """Classical controller for ``model`` (``fs``, ``max_evaluations`` and any specification field)."""
    return design_report(model, **targets)["controller"]


if __name__ == "__main__":
    sys.exit(script_main(design, "classical loop searched on the design model (example)", script=__file__,
                         design_report=design_report))
