"""The baseline loop: rigid-body decoupling plus per-axis PID-lead and low-pass.

This is the experiment's default loop (a 30 Hz baseline closes the stage while it is
identified), so it sits low in the package, right above the closed-loop simulator; the design
layer re-exports it (:mod:`workbench.controllers.baseline`) for design scripts.

The rigid-body part of a modal model is ``G_r(s) = C_r B_r / s^2``. The controller
decouples it with ``(C_r B_r)^-1`` and closes every axis on ``1/s^2`` with

``C(s) = k (1 + s/w_z) / (1 + s/w_p) * (1 + w_i/s) * w_l^2 / (s^2 + 2 zeta_l w_l s + w_l^2)``

where ``w_z = w_c/a``, ``w_p = a w_c`` (phase lead centred on the crossover ``w_c``),
``k = w_c^2 / a``, ``w_i = w_c / integral_ratio`` and ``w_l = lowpass_ratio * w_c``.
Everything is tuned by one number, the target crossover ``bandwidth_hz``.

Examples
--------
>>> from workbench.models import paper_model
>>> K = baseline_controller(paper_model(), fs=10_000.0, bandwidth_hz=30.0)
>>> K.name, K.n_states
('baseline 30 Hz', 24)
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.signal

from .errors import ControllerError
from .models import LinearController, ModalModel

__all__ = ["baseline_controller", "rigid_gain"]


def rigid_gain(model: ModalModel) -> np.ndarray:
    """The rigid-body gain ``C_r B_r`` (l x m): ``y = C_r B_r u / s^2`` at low frequency."""
    idx = model.integrating()
    if idx.size == 0:
        raise ControllerError("model: expected rigid-body modes to decouple, found none")
    return model.c_q[:, idx] @ model.b[idx]


def _decoupling(model: ModalModel) -> np.ndarray:
    """``(C_r B_r)^-1``, the rigid-body decoupling (refused unless ``C_r B_r`` is square and invertible)."""
    G0 = rigid_gain(model)
    if G0.shape[0] != G0.shape[1] or np.linalg.matrix_rank(G0) < G0.shape[0]:
        raise ControllerError(f"model: the rigid-body gain C_r B_r must be square and invertible, got shape {G0.shape}")
    return np.linalg.inv(G0)


def _axis_filter(wc: float, lead_ratio: float, integral_ratio: float, lowpass_ratio: float,
                 lowpass_damping: float):
    a = lead_ratio
    wz, wp, k = wc / a, wc * a, wc**2 / a
    wl = lowpass_ratio * wc
    # k (s/wz + 1)/(s/wp + 1) * (s + wi)/s * wl^2/(s^2 + 2 zl wl s + wl^2)
    num = k * np.polymul(np.polymul([1 / wz, 1], [1, wc / integral_ratio if integral_ratio else 0.0]), [wl**2])
    den = np.polymul(np.polymul([1 / wp, 1], [1, 0] if integral_ratio else [1]), [1, 2 * lowpass_damping * wl, wl**2])
    return num, den


def baseline_controller(
    model: ModalModel,
    fs: float,
    bandwidth_hz: float = 30.0,
    *,
    lead_ratio: float = 3.0,
    integral_ratio: float = 8.0,
    lowpass_ratio: float = 6.0,
    lowpass_damping: float = 0.7,
) -> LinearController:
    """Rigid-body decoupling plus per-axis PID-lead, discretized by Tustin at ``fs``.

    Parameters
    ----------
    model : ModalModel
        Model whose rigid-body modes are decoupled (usually the paper's stage or a fit).
    fs : float
        Controller sample rate in Hz.
    bandwidth_hz : float
        Target crossover frequency of every axis loop.
    lead_ratio, integral_ratio, lowpass_ratio, lowpass_damping : float
        Shape of the loop (see the module docstring). ``integral_ratio=0`` drops the
        integrator.
    """
    if not fs > 0:
        raise ControllerError(f"fs: expected a sample rate > 0 Hz, got {fs}")
    if not 0 < bandwidth_hz < fs / 4:
        raise ControllerError(f"bandwidth_hz: expected 0 < bandwidth < fs/4 = {fs / 4:g} Hz, got {bandwidth_hz}")
    if lead_ratio < 1:
        raise ControllerError(f"lead_ratio: expected >= 1, got {lead_ratio}")
    decouple = _decoupling(model)
    num, den = _axis_filter(2 * np.pi * bandwidth_hz, lead_ratio, integral_ratio, lowpass_ratio, lowpass_damping)
    numd, dend = scipy.signal.bilinear(num, den, fs)
    a, b, c, d = scipy.signal.tf2ss(numd, dend)
    n_axes = decouple.shape[0]
    Ak = scipy.linalg.block_diag(*[a] * n_axes)
    Bk = scipy.linalg.block_diag(*[b] * n_axes)
    Ck = -decouple @ scipy.linalg.block_diag(*[c] * n_axes)
    Dk = -decouple * float(d[0, 0])
    return LinearController(Ak, Bk, Ck, Dk, 1.0 / fs, model.output_names, model.input_names,
                            name=f"baseline {bandwidth_hz:g} Hz")
