"""Modal MPC: LQR-weighted modal MPC with an offset-free observer, force and slew bounds.

``design(model, **targets)`` returns the controller (a
:class:`~workbench.controllers.mpc.ModalMPC`: the constrained MPC, and as a
:class:`~workbench.models.LinearController` its unconstrained linear equivalent); run as a
module::

    python -m workbench.designs.mpc_modal --model MODEL.npz --out mpc.npz [--target horizon=10]

The weights were tuned once on the paper's stage (a local search for the largest margins to
crossovers >= 205 Hz on x, y, z, ``||S||inf <= 5.7 dB``, closed-loop damping >= 0.12 in
750-1250 Hz and ``||S||inf <= 7.2 dB`` with the flexible frequencies at -3 % / +3 %): the
918 Hz mode is weighted 10x the 1031 Hz one, thy (which sees the 1031 Hz mode most) gets half
the bandwidth, and the observer's modal filters are narrow for the 918 Hz mode and broad for
the 1031 Hz one. The design uses only ``model``, so the same targets apply to a fitted model.
The bounds are the actuators' (force ``4e-5``, slew ``0.05`` per second, stage units; the
aggressive scan's feedforward needs the whole force range and half the slew range). Every
target is a field of :class:`~workbench.controllers.mpc.MPCWeights`; see ``docs/mpc.md``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from ..controllers.mpc import ModalMPC, MPCWeights, modal_mpc
from ..controllers.scripts import script_main
from ..models import ModalModel

__all__ = ["TARGETS", "TARGET_HELP", "design", "main"]

#: Weights, bounds and solver settings (fields of MPCWeights).
TARGETS = dict(
    bandwidth_hz=220.0,                 # rigid weighting: an axis alone has its LQR poles at 220 Hz
    axis_bandwidth_scale=(1.0, 1.0, 1.0, 1.0, 0.5, 1.0),   # x, y, z, thx, thy, thz
    flexible_weight=(333.3, 30.0),      # energy weights of the 918 / 1031 Hz modes
    observer_ratio=4.2,                 # observer at 4.2 x the bandwidth
    observer_flexible_noise=(0.037, 0.333),
    horizon=20,
    u_max=4e-5,                         # force bound per input (total, feedforward included)
    du_max=0.05,                        # slew bound per input, per second
    eps=1e-3,                           # OSQP tolerance before the exact active-set step
)

#: Every target: (unit, default, meaning); ``workbench design mpc_modal --list-targets`` prints it.
TARGET_HELP = {
    "bandwidth_hz": ("Hz", "220", "rigid weighting: an axis alone has its LQR poles at this natural frequency"),
    "axis_bandwidth_scale": ("1", "(1, 1, 1, 1, 0.5, 1)", "per rigid axis factor on bandwidth_hz"),
    "rigid_velocity_weight": ("1", "0", "extra weight on the rigid velocities (more rigid damping)"),
    "flexible_weight": ("1", "(333.3, 30)", "energy weight of each flexible mode relative to the rigid error"),
    "input_rate_weight": ("1", "0", "weight of the input increments"),
    "observer_ratio": ("1", "4.2", "observer bandwidth / bandwidth_hz"),
    "observer_flexible_noise": ("1", "(0.037, 0.333)", "observer process noise per flexible mode (breadth)"),
    "observer_disturbance_noise": ("1", "1", "observer process noise of the input disturbances"),
    "horizon": ("samples", "20", "prediction horizon"),
    "u_max": ("input units", "4e-5", "bound of |u + r1| per input (inf: none)"),
    "du_max": ("input units/s", "0.05", "bound of the slew of u + r1 per input (inf: none)"),
    "y_max": ("output units", "inf", "soft bound of the servo error per output (one slack each)"),
    "slack_weight": ("1", "1e3", "weight of the soft bounds' slacks"),
    "solver": ("-", "auto", "'native' (the C export's dual active-set QP; 'auto' when a C compiler is found), "
               "'osqp' (then the exact active-set step) or the exact reference 'daqp'"),
    "eps": ("1", "1e-3", "OSQP tolerance before the exact active-set step"),
    "fs": ("Hz", "10000", "controller rate"),
}

DESCRIPTION = ("modal MPC (exact dual active-set QP in C, or OSQP; unconstrained equivalent = observer + LQR). "
               "Targets (--target KEY=VALUE), "
               "defaults: " + ", ".join(f"{k}={v}" for k, v in TARGETS.items()) + "; also "
               + ", ".join(f for f in MPCWeights.fields() if f not in TARGETS)
               + " (see workbench.controllers.mpc.MPCWeights)")


def design(model: ModalModel, *, fs: float = 10_000.0, **targets) -> ModalMPC:
    """Modal MPC for ``model`` at ``fs`` (``targets`` override TARGETS)."""
    return modal_mpc(model, fs, **{**TARGETS, **targets})


def main(argv=None, *, design: Callable[..., ModalMPC] = design, script: str = __file__) -> int:
    """Design and save: ``--model MODEL.npz --out C.npz [--target K=V ...]``."""
    return script_main(design, DESCRIPTION, argv, script=script)


if __name__ == "__main__":
    sys.exit(main())
