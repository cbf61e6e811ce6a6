"""Pole-placement modal controller: rigid poles for the bandwidth, damped flexible modes.

An example design script: the package ships this design as
``workbench.designs.pole_placement`` (``wb.design("pole_placement", model)``); this file writes
it out to copy and change. It defines ``design(model, **targets) -> LinearController`` and
runs as a script::

    python designs/pole_placement.py --model MODEL.npz --out pp.npz [--target bandwidth_hz=180]

or through ``workbench design designs/pole_placement.py --model MODEL.npz --out pp.npz``. The
pole pattern is derived from the model and the targets (``crossover_hz``, ``s_max_db``,
``flexible_damping``); ``TARGETS`` is the pattern tuned once on the paper's stage
(``design(model, **TARGETS)``). See :mod:`workbench.designs.pole_placement` and
``docs/controller.md``.
"""

from __future__ import annotations

import sys

from workbench.controllers import LinearController
from workbench.controllers.scripts import script_main
from workbench.designs import pole_placement as shipped
from workbench.models import ModalModel

TARGETS = dict(shipped.TARGETS)   # tuned on the paper's stage: bandwidth_hz=182.5, flexible_damping=0.272, ...
SPECIFICATION = shipped.SPECIFICATION   # every target: unit, default, meaning


def design_report(model: ModalModel, **targets) -> dict:
    """The design with its targets and the design model's prediction (see the shipped design)."""
    return shipped.design_report(model, **targets)


def design(model: ModalModel, **targets) -> LinearController:
    """Modal pole-placement controller for ``model`` (``fs``, ``crossover_hz``, ``s_max_db``,
    ``flexible_damping`` or any pole-placement target)."""
    return design_report(model, **targets)["controller"]


if __name__ == "__main__":
    sys.exit(script_main(design, "pole placement (modal state feedback + observer)", script=__file__,
                         design_report=design_report))
