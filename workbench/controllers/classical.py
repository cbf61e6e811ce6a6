"""The classical loop: rigid-body decoupling, per-axis PID + lead + low-pass and notches at the modes.

What a stage engineer tunes by hand. The rigid-body part of a modal model is ``G_r(s) = C_r B_r
/ s^2``; the controller decouples it with ``(C_r B_r)^-1`` (as the baseline,
:func:`workbench.baseline.baseline_controller`) and closes every decoupled axis ``i`` on
``1/s^2`` with

``C_i(s) = PID-lead-low-pass(s; w_c,i) * prod_k N_k(s)``

the baseline's axis filter (lead ``a`` centred on the crossover ``w_c,i``, integrator at
``w_c,i / integral_ratio``, second-order low-pass at ``lowpass_ratio * w_c,i``) times one
skewed notch per flexible mode that axis's loop sees (:func:`derived_notches`):

``N(s) = (w_p / w_z)^2 (s^2 + 2 zeta_z w_z s + w_z^2) / (s^2 + 2 zeta_p w_p s + w_p^2)``

(unit gain at DC; depth ``zeta_z / zeta_p`` at ``w_z`` when ``w_p = w_z``; ``zeta_z`` at the
mode's own damping and ``w_z`` at its frequency: the inverse of the resonance). The
PID-lead-low-pass is discretised by Tustin as the baseline's; each notch by Tustin pre-warped
at its zero frequency, so the discrete notch has its zeros' frequency exactly there.

Examples
--------
>>> from workbench.models import paper_model
>>> m = paper_model()
>>> [(n.axis, n.mode) for n in derived_notches(m, 1e4)]
[(0, 7), (1, 6), (2, 6), (2, 7), (3, 6), (3, 7), (4, 7)]
>>> K = classical_controller(m, 1e4, 100.0, notches=derived_notches(m, 1e4))
>>> K.name, K.n_states
('classical 100 Hz', 38)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import scipy.linalg
import scipy.signal

from .._checks import real_number
from ..baseline import _axis_filter, _decoupling
from ..errors import ControllerError
from ..models import LinearController, ModalModel

__all__ = ["NOTCH_THRESHOLD_DB", "Notch", "modal_peak_ratio", "derived_notches", "classical_controller",
           "tustin_prewarped"]


#: A notch on an axis for each flexible mode whose peak on that decoupled axis is at least this
#: relative to the rigid line (:func:`modal_peak_ratio`). Measured on the model fitted to the demo's
#: data (docs/controller.md): -6 dB (5 notches) gives a lowest x/y/z crossover of 120 Hz, -12 dB
#: (7) 132 Hz, -20 dB (9) 135 Hz.
NOTCH_THRESHOLD_DB = -12.0


@dataclasses.dataclass(frozen=True, kw_only=True)
class Notch:
    """One skewed notch on one decoupled axis (see the module docstring).

    Attributes
    ----------
    axis : int
        The decoupled axis (index of the model's rigid axes, i.e. its outputs).
    mode : int
        The model's mode it is placed for (an index of the model's modes; for the record).
    frequency_hz : float
        Frequency of the zeros ``w_z / 2 pi`` (> 0, below the Nyquist frequency).
    zero_damping : float
        Damping of the zeros ``zeta_z`` (>= 0; the depth at ``w_z`` is ``zeta_z / zeta_p``).
    pole_damping : float
        Damping of the poles ``zeta_p`` (> 0; the width).
    pole_frequency_hz : float or None
        Frequency of the poles ``w_p / 2 pi`` (the skew); None: ``frequency_hz``.

    Examples
    --------
    >>> Notch(axis=0, mode=6, frequency_hz=900.0, zero_damping=0.01, pole_damping=0.2).depth_db
    -26.0...
    """

    axis: int
    mode: int
    frequency_hz: float
    zero_damping: float
    pole_damping: float
    pole_frequency_hz: float | None = None

    def __post_init__(self):
        for name in ("axis", "mode"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ControllerError(f"notches.{name}: expected an index >= 0, got {v!r}")
            object.__setattr__(self, name, int(v))
        object.__setattr__(self, "frequency_hz", real_number(self.frequency_hz, "notches.frequency_hz",
                                                             ControllerError, low=0.0, strict=True))
        object.__setattr__(self, "zero_damping", real_number(self.zero_damping, "notches.zero_damping",
                                                             ControllerError, low=0.0))
        object.__setattr__(self, "pole_damping", real_number(self.pole_damping, "notches.pole_damping",
                                                             ControllerError, low=0.0, strict=True))
        fp = self.frequency_hz if self.pole_frequency_hz is None else self.pole_frequency_hz
        object.__setattr__(self, "pole_frequency_hz", real_number(fp, "notches.pole_frequency_hz", ControllerError,
                                                                  low=0.0, strict=True))

    @property
    def depth_db(self) -> float:
        """``20 log10(zeta_z / zeta_p)``: the continuous notch's gain at ``w_z`` without skew."""
        return float(20 * np.log10(max(self.zero_damping, 1e-12) / self.pole_damping))

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """``(num, den)`` of ``N(s)`` (polynomials in ``s``, highest power first)."""
        wz, wp = 2 * np.pi * self.frequency_hz, 2 * np.pi * float(self.pole_frequency_hz or self.frequency_hz)
        num = (wp / wz) ** 2 * np.array([1.0, 2 * self.zero_damping * wz, wz**2])
        return num, np.array([1.0, 2 * self.pole_damping * wp, wp**2])

    def discrete(self, fs: float) -> tuple[np.ndarray, np.ndarray]:
        """``(num, den)`` of the notch at ``fs`` (polynomials in ``z``): Tustin pre-warped at ``w_z``."""
        return tustin_prewarped(*self.continuous(), fs, self.frequency_hz)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def tustin_prewarped(num: Sequence[float] | np.ndarray, den: Sequence[float] | np.ndarray, fs: float,
                     f_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Tustin's discretisation ``s = w0 / tan(w0 / (2 fs)) (z - 1) / (z + 1)``, exact at ``f_hz``.

    Parameters
    ----------
    num, den : sequence of float
        The continuous transfer function (powers of ``s``, highest first).
    fs : float
        Sample rate in Hz.
    f_hz : float
        The pre-warping frequency (0 < f_hz < fs / 2): the discrete response at ``f_hz`` is the
        continuous one there.

    Returns
    -------
    num, den : ndarray
        Powers of ``z``, highest first.
    """
    if not 0 < f_hz < fs / 2:
        raise ControllerError(f"f_hz: expected a pre-warping frequency in (0, fs/2 = {fs / 2:g}) Hz, got {f_hz}")
    w0 = 2 * np.pi * f_hz
    # scipy's bilinear uses s = 2 fs' (z - 1)/(z + 1): the pre-warped map is that at fs' below
    b, a = scipy.signal.bilinear(num, den, fs=w0 / (2 * np.tan(w0 / (2 * fs))))
    return np.asarray(b, float), np.asarray(a, float)


def modal_peak_ratio(model: ModalModel) -> np.ndarray:
    """``(n_flexible, n_axes)``: each flexible mode's peak on each decoupled axis over the rigid line there.

    On the decoupled plant ``G(s) (C_r B_r)^-1`` the rigid line of every axis is ``1/s^2``; a
    flexible mode ``k`` adds ``(c_q,k + s c_v,k) b_k (C_r B_r)^-1 / (s^2 + 2 zeta_k w_k s +
    w_k^2)``, whose diagonal element ``i`` at ``s = j w_k`` over ``1/w_k^2`` is
    ``|(c_q,ik + j w_k c_v,ik) (b_k (C_r B_r)^-1)_i| / (2 zeta_k)``. This is the share of the
    axis in the mode's loop gain (the rank-one mode's loop eigenvalue is the sum over the axes).
    """
    dec = _decoupling(model)
    fl = model.indices("flexible")
    out = np.zeros((fl.size, dec.shape[0]))
    for j, k in enumerate(fl):
        w = float(model.omega[k])
        c = model.c_q[:, k] + 1j * w * model.c_v[:, k]
        out[j] = np.abs(c * (model.b[k] @ dec)) / (2 * max(float(model.zeta[k]), 1e-4))
    return out


def derived_notches(model: ModalModel, fs: float, threshold_db: float = NOTCH_THRESHOLD_DB) -> tuple[Notch, ...]:
    """The notches the model asks for: one per (axis, flexible mode) whose peak on that decoupled
    axis is at least ``threshold_db`` relative to the rigid line (:func:`modal_peak_ratio`), for
    every mode below ``0.45 fs``; placed as the inverse resonance (zeros at the mode's frequency
    and damping, poles damped 0.3), sorted by axis then mode."""
    ratio = modal_peak_ratio(model)
    fl = model.indices("flexible")
    out = []
    for i in range(ratio.shape[1]):
        for j, k in enumerate(fl):
            f = float(model.frequency_hz[k])
            if 20 * np.log10(max(ratio[j, i], 1e-300)) >= threshold_db and 0 < f < 0.45 * fs:
                out.append(Notch(axis=i, mode=int(k), frequency_hz=f, zero_damping=float(model.zeta[k]),
                                 pole_damping=0.3))
    return tuple(out)


def _series(sections: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, ...]:
    """One SISO state space of discrete sections in series (each section's own realisation)."""
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.ones((1, 1))
    for num, den in sections:
        a, b, c, d = scipy.signal.tf2ss(num, den)
        n1, n2 = A.shape[0], a.shape[0]
        An = np.zeros((n1 + n2, n1 + n2))
        An[:n1, :n1], An[n1:, :n1], An[n1:, n1:] = A, b @ C, a
        A, B, C, D = An, np.vstack([B, b @ D]), np.hstack([d @ C, c]), d @ D
    return A, B, C, D


def classical_controller(
    model: ModalModel,
    fs: float,
    crossover_hz: float | Sequence[float],
    *,
    lead_ratio: float = 4.0,
    integral_ratio: float = 10.0,
    lowpass_ratio: float = 6.0,
    lowpass_damping: float = 0.7,
    notches: Sequence[Notch] = (),
) -> LinearController:
    """Rigid-body decoupling plus per-axis PID-lead, low-pass and notches, discrete at ``fs``.

    Parameters
    ----------
    model : ModalModel
        Model whose rigid-body modes are decoupled (``C_r B_r`` square and invertible).
    fs : float
        Controller sample rate in Hz.
    crossover_hz : float or sequence of float
        Crossover of every axis, or one per decoupled axis (each in ``(0, fs/4)``).
    lead_ratio, integral_ratio, lowpass_ratio, lowpass_damping : float
        The axis filter's shape (:mod:`workbench.baseline`); ``integral_ratio=0`` drops the integrator.
    notches : sequence of Notch
        The notches (:class:`Notch`, each on its axis).

    Returns
    -------
    LinearController
        From the measured outputs to the plant inputs, feedback sign inside (as the baseline's).
    """
    fs = real_number(fs, "fs", ControllerError, low=0.0, strict=True)
    dec = _decoupling(model)
    n = dec.shape[0]
    wc = np.broadcast_to(np.asarray(crossover_hz, float).reshape(-1), (n,)) if np.size(crossover_hz) in (1, n) \
        else None
    if wc is None:
        raise ControllerError(f"crossover_hz: expected one value or one per axis ({n}), got {np.size(crossover_hz)}")
    if not np.all((wc > 0) & (wc < fs / 4)):
        raise ControllerError(f"crossover_hz: expected 0 < crossover < fs/4 = {fs / 4:g} Hz, got {wc.tolist()}")
    if not lead_ratio >= 1:
        raise ControllerError(f"lead_ratio: expected >= 1, got {lead_ratio}")
    if not (integral_ratio == 0 or integral_ratio > 0) or not lowpass_ratio > 0 or not lowpass_damping > 0:
        raise ControllerError(f"integral_ratio, lowpass_ratio, lowpass_damping: expected >= 0, > 0, > 0, got "
                              f"{integral_ratio}, {lowpass_ratio}, {lowpass_damping}")
    for nt in notches:
        if not isinstance(nt, Notch):
            raise ControllerError(f"notches: expected Notch records, got {type(nt).__name__}")
        if nt.axis >= n:
            raise ControllerError(f"notches.axis: expected an axis index < {n}, got {nt.axis}")
        if not max(nt.frequency_hz, float(nt.pole_frequency_hz or 0.0)) < fs / 2:
            raise ControllerError(f"notches.frequency_hz: expected below fs/2 = {fs / 2:g} Hz, got "
                                  f"{nt.frequency_hz:g} / {nt.pole_frequency_hz:g} Hz")
    blocks = []
    for i in range(n):
        num, den = _axis_filter(2 * np.pi * wc[i], lead_ratio, integral_ratio, lowpass_ratio, lowpass_damping)
        sections = [scipy.signal.bilinear(num, den, fs)] + [nt.discrete(fs) for nt in notches if nt.axis == i]
        blocks.append(_series(sections))
    Ak, Bk, Cb, Db = (scipy.linalg.block_diag(*parts) for parts in zip(*blocks))
    label = f"{wc[0]:.4g} Hz" if np.allclose(wc, wc[0]) else f"{wc.min():.4g}-{wc.max():.4g} Hz"
    return LinearController(Ak, Bk, -dec @ Cb, -dec @ Db, 1.0 / fs, model.output_names, model.input_names,
                            name=f"classical {label}")
