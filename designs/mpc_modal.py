"""Modal MPC: LQR-weighted modal MPC with an offset-free observer, force and slew bounds.

An example design script: the package ships this design as ``workbench.designs.mpc_modal``
(``wb.design("mpc_modal", model)``); this file writes it out to copy and change. It defines
``design(model, **targets)`` (a ``ModalMPC``, which is also its unconstrained linear
equivalent, a ``LinearController``) and runs as a script::

    python designs/mpc_modal.py --model MODEL.npz --out mpc.npz [--target horizon=10]

or through ``workbench design designs/mpc_modal.py --model MODEL.npz --out mpc.npz``
(``--help`` lists the targets). The weights and bounds (``TARGETS``) are the package's, tuned
once on the paper's stage; see :mod:`workbench.designs.mpc_modal` and ``docs/mpc.md``.
"""

from __future__ import annotations

import sys

from workbench.controllers.mpc import ModalMPC, modal_mpc
from workbench.designs import mpc_modal as shipped
from workbench.models import ModalModel

TARGETS = dict(shipped.TARGETS)   # e.g. bandwidth_hz=220, flexible_weight=(333.3, 30), u_max=4e-5, ...


def design(model: ModalModel, *, fs: float = 10_000.0, **targets) -> ModalMPC:
    """Modal MPC for ``model`` at ``fs`` (``targets`` override TARGETS)."""
    return modal_mpc(model, fs, **{**TARGETS, **targets})


def main(argv=None) -> int:
    """Design and save: ``--model MODEL.npz --out C.npz [--target K=V ...]``."""
    return shipped.main(argv, design=design, script=__file__)


if __name__ == "__main__":
    sys.exit(main())
