"""Pole-placement modal controller: rigid poles for the bandwidth, damped flexible modes.

``design(model, **targets)`` returns the controller; run as a module::

    python -m workbench.designs.pole_placement --model MODEL.npz --out pp.npz [--target bandwidth_hz=180]

The numbers below were tuned once on the paper's stage (a local search over the pole
pattern, including per-axis factors, for the smallest ``||S||inf`` with crossovers >= 205 Hz
on x, y, z, flexible damping >= 0.16 and low process sensitivity at the modes; thy, which
sees the 1031 Hz mode most, ends up with a lower crossover). The design itself uses only
``model``, so the same targets apply to a fitted model. See ``docs/controller.md``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from ..controllers.base import LinearController
from ..controllers.pole_placement import pole_placement
from ..controllers.scripts import script_main
from ..models import ModalModel

__all__ = ["TARGETS", "design", "main"]

#: Pole pattern (see :func:`workbench.controllers.pole_placement.pole_placement_design`).
TARGETS = dict(
    bandwidth_hz=182.5,            # rigid pairs' natural frequency (crossover ~205-212 Hz on x, y, z)
    rigid_damping=0.867,
    integral_ratio=9.55,           # integrator pole at bandwidth / 9.55
    delay_pole_hz=3905.0,          # pole of each delayed-input state
    observer_ratio=3.644,          # rigid observer pairs at 3.644 x bandwidth
    observer_rigid_damping=0.910,
    flexible_damping=0.272,        # state feedback: 918 / 1031 Hz pairs to zeta 0.27
    observer_damping=0.299,        # observer pairs at the modes, zeta 0.30 (robust to +/-3 %)
    axis_bandwidth_scale=(1.0, 1.0, 1.0, 1.052, 0.583, 1.100),  # x, y, z, thx, thy, thz
)

DESCRIPTION = "pole placement (modal state feedback + observer)"


def design(model: ModalModel, *, fs: float = 10_000.0, **targets) -> LinearController:
    """Modal pole-placement controller for ``model`` at ``fs`` (``targets`` override TARGETS)."""
    return pole_placement(model, fs, **{**TARGETS, **targets})


def main(argv=None, *, design: Callable[..., LinearController] = design, script: str = __file__) -> int:
    """Design and save: ``--model MODEL.npz --out C.npz [--target K=V ...]``."""
    return script_main(design, DESCRIPTION, argv, script=script)


if __name__ == "__main__":
    sys.exit(main())
