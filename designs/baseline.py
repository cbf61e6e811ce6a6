"""Baseline design: rigid-body decoupling, per-axis PID-lead and a low-pass, one bandwidth.

An example design script: the package ships this design as ``workbench.designs.baseline``
(``wb.design("baseline", model)``); this file writes it out to copy and change. It defines
``design(model, **targets) -> LinearController`` and runs as a script::

    python designs/baseline.py --model MODEL.npz --out baseline.npz [--target bandwidth_hz=80]
    python designs/baseline.py --model MODEL.npz --search     # highest bandwidth, as JSON

or through ``workbench design designs/baseline.py --model MODEL.npz --out baseline.npz``. The
loop shape (``SHAPE``) and the targets (``crossover_hz``, ``s_max_db``: without a crossover
the highest one that meets ``s_max_db`` on the design model) are the package's; see
:mod:`workbench.designs.baseline`.
"""

from __future__ import annotations

import sys

from workbench.controllers import LinearController
from workbench.designs import baseline as shipped
from workbench.models import ModalModel

SHAPE = dict(shipped.SHAPE)   # lead 4, integrator at wc/10, low-pass at 6 wc


SPECIFICATION = shipped.SPECIFICATION   # every target: unit, default, meaning


def design_report(model: ModalModel, **targets) -> dict:
    """The design with its targets and the design model's prediction (see the shipped design)."""
    return shipped.design_report(model, **{**SHAPE, **targets})


def design(model: ModalModel, **targets) -> LinearController:
    """Baseline controller for ``model`` (``fs``, ``crossover_hz`` or ``bandwidth_hz``, ``s_max_db``, shape)."""
    return design_report(model, **targets)["controller"]


def search(model: ModalModel, *, fs: float | None = None, s_max_db: float | None = None) -> dict:
    """Highest bandwidth of this loop shape with ``||S||inf <= s_max_db`` on the simulated stage."""
    return shipped.search(model, fs=fs, s_max_db=s_max_db, design=design)


def main(argv=None) -> int:
    """``--search`` prints the bandwidth search as JSON; otherwise design and save."""
    return shipped.main(argv, design=design, script=__file__, design_report=design_report)


if __name__ == "__main__":
    sys.exit(main())
