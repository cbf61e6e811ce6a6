"""Pole-placement modal controller: rigid poles for the bandwidth, damped flexible modes.

``design(model, **targets)`` returns the controller; run as a script::

    python designs/pole_placement.py --model MODEL.npz --out pp.npz [--target bandwidth_hz=180]

The numbers below were tuned once on the paper's stage (a local search over the pole
pattern for the smallest ``||S||inf`` with crossovers >= 205 Hz on x, y, z, flexible damping
>= 0.16 and low process sensitivity at the modes); the design itself uses only ``model``, so
the same targets apply to a fitted model. See ``docs/controller.md``.
"""

from __future__ import annotations

import sys

from workbench.controllers import LinearController
from workbench.controllers.pole_placement import pole_placement
from workbench.controllers.scripts import script_main
from workbench.models import ModalModel

#: Pole pattern (see :func:`workbench.controllers.pole_placement.pole_placement_design`).
TARGETS = dict(
    bandwidth_hz=184.5,            # rigid pairs' natural frequency (crossover ~205-215 Hz)
    rigid_damping=0.895,
    integral_ratio=10.0,           # integrator pole at bandwidth / 10
    delay_pole_hz=3545.0,          # pole of each delayed-input state
    observer_ratio=3.64,           # rigid observer pairs at 3.64 x bandwidth
    observer_rigid_damping=0.953,
    flexible_damping=0.263,        # state feedback: 918 / 1031 Hz pairs to zeta 0.26
    observer_damping=0.294,        # observer pairs at the modes, zeta 0.29 (robust to +/-3 %)
    axis_bandwidth_scale=(1.0, 1.0, 1.0, 1.0, 0.755, 1.04),  # per axis x, y, z, thx, thy, thz
)


def design(model: ModalModel, *, fs: float = 10_000.0, **targets) -> LinearController:
    """Modal pole-placement controller for ``model`` at ``fs`` (``targets`` override TARGETS)."""
    return pole_placement(model, fs, **{**TARGETS, **targets})


if __name__ == "__main__":
    sys.exit(script_main(design, "pole placement (modal state feedback + observer)"))
