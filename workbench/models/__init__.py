"""The model layer: linear state space (plants and controllers) and the paper's modal model.

:class:`StateSpaceModel` is one linear system ``x' = A x + B u``, ``y = C x + D u``,
continuous-time (``dt == 0``) or discrete-time (``dt > 0``), with per-input transport delays.
It owns the linear-systems maths of the package: the zero-order hold (:func:`zoh`, one
augmented matrix exponential, also used by the stage simulator), :meth:`~StateSpaceModel.c2d`
with input delays, fractional ones included, as exact extra states, its inverse
:meth:`~StateSpaceModel.d2c`, :meth:`~StateSpaceModel.frequency_response` and the
python-control conversions (:meth:`~StateSpaceModel.to_control`,
:meth:`~StateSpaceModel.from_control`; :mod:`workbench.interop` is the public front for
them, FRFs included). python-control is imported only when a conversion is asked for.

A controller is a discrete state-space model: :class:`LinearController` is a
:class:`StateSpaceModel` from measured outputs to plant inputs (``Ak, Bk, Ck, Dk`` name its
matrices). It is one implementation of the :class:`Controller` protocol (``reset`` /
``step``), which the closed-loop simulator and the experiment accept, so that a controller
that is not linear (e.g. a constrained, optimisation-based one) can close the same loop.

:class:`ModalModel` is the paper's modal-decomposition-dependent model (eqs. (5)-(8)): every
mode ``i`` is a 2x2 block ``A_i = [[0, 1], [-w_i^2, -2 zeta_i w_i]]``, ``B_i = [[0...0], [b_i]]``,
``C_i = [c_qi, c_vi]``; rigid-body modes have ``w_i = 0``. A rigid mode with viscous damping
(kind ``"viscous"``: an integrator with a real pole, e.g. a motor axis with viscous friction) has
the block ``[[0, 1], [0, -w_i]]``: ``w_i`` is the rate of its real pole ``s = -w_i`` and ``zeta_i``
is not used.

All are frozen dataclasses of numpy arrays plus names. Frequency responses are arrays shaped
``(n_freq, n_outputs, n_inputs)`` and take frequencies in Hz. Units are the paper's consistent
"stage units" (inputs in actuator units, outputs in position units, time in seconds).
``StateSpaceModel`` is what identification produces and what model files
(``workbench.model/1``, see ``docs/model.md``) hold.
"""

from __future__ import annotations

from .controller import Controller, LinearController
from .conversion import control_name, control_names, recorded_names
from .lti import DelayedZOH, zoh, zoh_delayed
from .modal_model import INTEGRATING_KINDS, MODE_KINDS, ModalModel, ModeKind, paper_model
from .statespace import StateSpaceModel

__all__ = [
    "StateSpaceModel", "LinearController", "Controller", "ModalModel", "ModeKind", "paper_model", "zoh",
    "control_name", "control_names", "recorded_names", "MODE_KINDS", "INTEGRATING_KINDS", "zoh_delayed",
    "DelayedZOH",
]
