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

With ``search=True`` the weights are searched on the design model instead
(:func:`design_report`): per rigid axis the LQR bandwidth, the rigid velocity weight, per
flexible mode its energy weight and observer noise, and the observer ratio, for the highest
lowest crossover meeting every target of the :class:`~workbench.specification.Specification`
(the same search and check as the pole placement's, :mod:`workbench.designs.search`), started
from ``TARGETS`` and from ``TARGETS`` at the highest scanned bandwidth meeting ``s_max_db``;
weights given as targets are held fixed.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from ..controllers.mpc import ModalMPC, MPCWeights, modal_mpc
from ..controllers.scripts import script_main
from ..errors import ControllerError
from ..io import jsonable
from ..models import ModalModel
from ..specification import SPECIFICATION_HELP, Specification, default_specification
from .search import checked_design, optimise_design, scan_bandwidth

__all__ = ["TARGETS", "TARGET_HELP", "SPECIFICATION", "WeightSpace", "design", "design_report", "main"]

#: Weights, bounds and solver settings (fields of MPCWeights).
TARGETS: dict[str, Any] = dict(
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

#: The weight search's own targets and, with ``search=true``, the specification's fields.
SPECIFICATION = {
    "search": ("-", "false", "true: search the weights on the design model for the specification below"),
    "max_evaluations": ("1", "900", "evaluations of the weight search (its only budget)"),
    **SPECIFICATION_HELP,
}

DESCRIPTION = ("modal MPC (exact dual active-set QP in C, or OSQP; unconstrained equivalent = observer + LQR). "
               "Targets (--target KEY=VALUE), "
               "defaults: " + ", ".join(f"{k}={v}" for k, v in TARGETS.items()) + "; also "
               + ", ".join(f for f in MPCWeights.fields() if f not in TARGETS)
               + " (see workbench.controllers.mpc.MPCWeights)")


class WeightSpace:
    """The box of the weight search (``lower``, ``upper``, ``log``); ``vector(weights)`` and
    ``weights(vector)`` convert. The vector: ``[rigid bandwidth (per axis, Hz),
    rigid_velocity_weight, flexible_weight (per mode), observer_ratio, observer_flexible_noise
    (per mode)]``; ``bandwidth_hz`` is the geometric mean of the axes' bandwidths (the observer's
    reference), ``axis_bandwidth_scale`` each axis's over it."""

    def __init__(self, model: ModalModel, fs: float):
        self.nr, self.nf = model.integrating().size, model.indices("flexible").size
        nr, nf = self.nr, self.nf
        self.lower = np.array([max(1.0, fs / 1000)] * nr + [0.0] + [1e-2] * nf + [1.5] + [1e-3] * nf)
        self.upper = np.array([0.999 * fs / 8] * nr + [2.0] + [1e4] * nf + [8.0] + [10.0] * nf)
        self.log = np.array([True] * nr + [False] + [True] * nf + [True] + [True] * nf)

    def vector(self, weights: dict) -> np.ndarray:
        w = MPCWeights(**{k: v for k, v in weights.items() if k in MPCWeights.fields()})
        scale = np.ones(self.nr) if w.axis_bandwidth_scale is None else np.asarray(w.axis_bandwidth_scale, float)
        p = np.concatenate([w.bandwidth_hz * scale, [w.rigid_velocity_weight],
                            np.broadcast_to(np.asarray(w.flexible_weight, float), (self.nf,)), [w.observer_ratio],
                            np.broadcast_to(np.asarray(w.observer_flexible_noise, float), (self.nf,))])
        return np.clip(p, self.lower, self.upper)

    def weights(self, p: np.ndarray) -> dict:
        nr, nf = self.nr, self.nf
        f = np.asarray(p[:nr], float)
        bw = float(np.exp(np.mean(np.log(f))))
        return dict(bandwidth_hz=bw, axis_bandwidth_scale=tuple(float(v) for v in f / bw),
                    rigid_velocity_weight=float(p[nr]),
                    flexible_weight=tuple(float(v) for v in p[nr + 1:nr + 1 + nf]),
                    observer_ratio=float(p[nr + 1 + nf]),
                    observer_flexible_noise=tuple(float(v) for v in p[nr + 2 + nf:nr + 2 + 2 * nf]))


def design_report(model: ModalModel, *, fs: float = 10_000.0, search: bool = False, max_evaluations: int = 900,
                  **targets) -> dict:
    """The design and what it was made for: ``{"controller", "targets"}``, and with ``search``
    also ``"specification"``, ``"verdicts"``, ``"predicted"`` and ``"search"`` (the
    :class:`~workbench.designs.search.SearchResult`), as :func:`workbench.designs.pole_placement.design_report`.

    ``targets``: fields of :class:`~workbench.controllers.mpc.MPCWeights` (held fixed) and, with
    ``search``, of :class:`~workbench.specification.Specification` (defaults
    :func:`~workbench.specification.default_specification`).
    """
    if not isinstance(search, (bool, np.bool_)):
        raise ControllerError(f"search: expected true or false, got {search!r}")
    spec_keys = set(Specification.fields()) - set(MPCWeights.fields())
    weights = {k: v for k, v in targets.items() if k not in spec_keys}
    spec_args = {k: v for k, v in targets.items() if k in spec_keys}
    if not search:
        if spec_args:
            raise TypeError(f"{sorted(spec_args)[0]}: a specification field is a target of the weight search only "
                            "(search=true)")
        return {"controller": design(model, fs=fs, **weights), "targets": jsonable({"fs": fs, **weights})}
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, (int, float, np.integer, np.floating)) \
            or not float(max_evaluations).is_integer() or max_evaluations < 1:
        raise ControllerError(f"max_evaluations: expected an integer >= 1, got {max_evaluations!r}")
    if not isinstance(model, ModalModel):
        raise ControllerError(f"model: expected a ModalModel, got {type(model).__name__}")
    spec = default_specification(model, **spec_args)
    space = WeightSpace(model, fs)
    # TARGETS' per-axis and per-mode weights where the model has as many axes and modes, else the defaults
    sizes = {"axis_bandwidth_scale": space.nr, "flexible_weight": space.nf, "observer_flexible_noise": space.nf}
    base = {k: v for k, v in TARGETS.items() if np.size(v) in (1, sizes.get(k, 1))}
    base.update(weights)

    def make(p: np.ndarray) -> ModalMPC:
        return modal_mpc(model, fs, **{**base, **space.weights(p), **weights})

    # TARGETS' weights, and the same at the highest scanned bandwidth meeting s_max_db (a feasible start)
    bw = scan_bandwidth(lambda b: modal_mpc(model, fs, **{**base, "bandwidth_hz": b}), model, fs, spec)
    starts = [space.vector(base), space.vector({**base, "bandwidth_hz": bw})]
    found = optimise_design(make, starts, space.lower, space.upper, model, fs, spec,
                            log_scale=space.log, max_evaluations=int(max_evaluations))
    K = found.controller
    spec, verdicts, m = checked_design(model, K, fs, spec, stacklevel=4)
    chosen = {**base, **space.weights(found.parameters), **weights}
    return {"controller": K, "targets": jsonable(chosen), "specification": spec, "verdicts": verdicts,
            "predicted": m.to_dict(), "search": found}


def design(model: ModalModel, *, fs: float = 10_000.0, search: bool = False, **targets) -> ModalMPC:
    """Modal MPC for ``model`` at ``fs`` (``targets`` override TARGETS; ``search=True``: the
    weights searched for the specification, see :func:`design_report`)."""
    if search:
        return design_report(model, fs=fs, search=True, **targets)["controller"]
    return modal_mpc(model, fs, **{**TARGETS, **targets})


def main(argv=None, *, design: Callable[..., ModalMPC] = design, script: str = __file__,
         design_report: Callable[..., dict] | None = None) -> int:
    """Design and save: ``--model MODEL.npz --out C.npz [--target K=V ...]``."""
    return script_main(design, DESCRIPTION, argv, script=script, design_report=design_report)


if __name__ == "__main__":
    sys.exit(main(design_report=design_report))
