"""Baseline design: rigid-body decoupling, per-axis PID-lead and a low-pass, one bandwidth.

``design(model, **targets)`` returns the controller; run as a script::

    python designs/baseline.py --model MODEL.npz --out baseline.npz [--target bandwidth_hz=80]

The default bandwidth (80 Hz) sits just below the highest crossover at which this loop shape
keeps ``||S||inf <= 6 dB`` on the simulated stage (about 88 Hz with one sample of computation
delay, found by :func:`workbench.analysis.search_bandwidth`; see ``docs/controller.md``):
above it the lightly damped 918 / 1031 Hz modes, which this controller does not see, push
the sensitivity peak up and finally destabilise the loop.
"""

from __future__ import annotations

import sys

from workbench.controllers import LinearController, baseline_controller
from workbench.controllers.scripts import script_main
from workbench.models import ModalModel

#: Loop shape tuned once on the paper's stage (lead 4, integrator at wc/10, low-pass at 6 wc).
SHAPE = dict(lead_ratio=4.0, integral_ratio=10.0, lowpass_ratio=6.0, lowpass_damping=0.7)


def design(model: ModalModel, *, fs: float = 10_000.0, bandwidth_hz: float = 80.0, **shape) -> LinearController:
    """Baseline controller for ``model`` at ``fs`` with crossover ``bandwidth_hz``."""
    return baseline_controller(model, fs, bandwidth_hz, **{**SHAPE, **shape})


if __name__ == "__main__":
    sys.exit(script_main(design, "baseline (decoupling + PID-lead + low-pass)", script=__file__))
