"""Pole-placement modal controller: rigid poles for the bandwidth, damped flexible modes.

An example design script: the package ships this design as
``workbench.designs.pole_placement`` (``wb.design("pole_placement", model)``); this file writes
it out to copy and change. It defines ``design(model, **targets) -> LinearController`` and
runs as a script::

    python designs/pole_placement.py --model MODEL.npz --out pp.npz [--target bandwidth_hz=180]

or through ``workbench design designs/pole_placement.py --model MODEL.npz --out pp.npz``. The
pole pattern (``TARGETS``) is the package's, tuned once on the paper's stage; see
:mod:`workbench.designs.pole_placement` and ``docs/controller.md``.
"""

from __future__ import annotations

import sys

from workbench.controllers import LinearController
from workbench.controllers.pole_placement import pole_placement
from workbench.controllers.scripts import script_main
from workbench.designs import pole_placement as shipped
from workbench.models import ModalModel

TARGETS = dict(shipped.TARGETS)   # e.g. bandwidth_hz=182.5, flexible_damping=0.272, ...


def design(model: ModalModel, *, fs: float = 10_000.0, **targets) -> LinearController:
    """Modal pole-placement controller for ``model`` at ``fs`` (``targets`` override TARGETS)."""
    return pole_placement(model, fs, **{**TARGETS, **targets})


if __name__ == "__main__":
    sys.exit(script_main(design, "pole placement (modal state feedback + observer)", script=__file__))
