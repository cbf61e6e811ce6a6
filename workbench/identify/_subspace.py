"""Step 2 of the ORT method: the deterministic subspace step (LQ, weighted SVD, A and C from the
shift invariance, B and D by weighted least squares in the frequency domain).

Its parts: the data matrices, their LQ factor and the weighted SVD in :mod:`._hankel`, B and D
in :mod:`._bd`, the simulation fit of a model in :mod:`._simulation`; here the records, the
channel scaling, the order and the models of each order."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.linalg

from ..errors import IdentificationError
from ..models import StateSpaceModel
from ._bd import (
    _dft_lines,
    _estimate_bd,
    _LineData,
)
from ._hankel import _lq, _noise_hankel_gram, _weighted_svd, select_order
from ._simulation import simulation_vaf

__all__ = ["DeterministicData", "ExcitedLines", "SubspaceFit", "SubspaceSVD", "OrderEstimate", "subspace_step",
           "subspace_svd", "model_of_order", "unstable_poles", "default_horizon"]


# ---------------------------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ExcitedLines:
    """The DFTs of one period of the deterministic signals at the excited lines (periodic data)."""

    lines: np.ndarray  # DFT line indices of the period
    period: int  # samples
    U: np.ndarray  # (n_exp, n_lines, m)
    Y: np.ndarray  # (n_exp, n_lines, l)
    noise: np.ndarray | None = None  # (n_lines, m + l, m + l): covariance of the noise left in [U; Y]


@dataclass(frozen=True, eq=False)
class DeterministicData:
    """The signals the subspace step identifies from.

    ``u`` ``(n_exp, n_samples, m)`` and ``y`` ``(n_exp, n_samples, l)``: the deterministic
    (projected) or mean-free raw signals. For periodic data one exactly periodic period per
    experiment with ``excited`` its DFT at the excited lines (circulant Hankel columns, no
    transient); otherwise ``excited`` is None.
    """

    u: np.ndarray
    y: np.ndarray
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    excited: ExcitedLines | None = None


@dataclass(frozen=True, eq=False)
class SubspaceFit:
    """Result of :func:`subspace_step`."""

    model: StateSpaceModel
    singular_values: np.ndarray
    order: int
    order_auto: int
    fit_percent: np.ndarray
    order_note: str = ""


@dataclass(frozen=True, eq=False)
class _Scaled:
    w: np.ndarray  # [u / su, y / sy], (n_exp, n_samples, m + l)
    su: np.ndarray  # rms per input channel
    sy: np.ndarray  # rms per output channel


@dataclass(frozen=True, eq=False)
class _OrderChoice:
    order: int
    order_auto: int
    note: str = ""


# ---------------------------------------------------------------------------------------------
# step 2: deterministic subspace step
# ---------------------------------------------------------------------------------------------
def _ac_from_gamma(Gam: np.ndarray, l: int):
    C = Gam[:l]
    A = np.linalg.lstsq(Gam[:-l], Gam[l:], rcond=None)[0]
    return A, C


def _scale_channels(data: DeterministicData) -> _Scaled:
    """``w = [u / su, y / sy]`` with the rms of every channel; a zero channel is an error."""
    ud, yd = data.u, data.y
    E, T, m = ud.shape
    l = yd.shape[2]
    su = np.sqrt(np.einsum("etc,etc->c", ud, ud) / (E * T))
    sy = np.sqrt(np.einsum("etc,etc->c", yd, yd) / (E * T))
    for nm, s, lab in ((data.input_names, su, "u"), (data.output_names, sy, "y")):
        dead = [nm[j] for j in np.flatnonzero(s <= 0)]
        if dead:
            raise IdentificationError(f"{lab}: the deterministic part of channel(s) {dead} is zero; "
                                      f"r does not reach them")
    w = np.empty((E, T, m + l))
    np.divide(ud, su, out=w[..., :m])
    np.divide(yd, sy, out=w[..., m:])
    return _Scaled(w=w, su=su, sy=sy)


def _choose_order(s: np.ndarray, weighting: str, horizon: int, l: int, order: int | None,
                  max_order: int | None) -> _OrderChoice:
    """The automatic order and the one used (``order`` if given), checked against the data."""
    # CVA values are canonical correlations (<= 1); rank them by the signal-to-noise ratio
    # rho / sqrt(1 - rho^2) of the canonical variates, where a gap is visible.
    s_rank = s / np.sqrt(np.maximum(1.0 - np.minimum(s, 1.0) ** 2, 1e-30)) if weighting == "cva" else s
    n_max = l * (horizon - 1)
    n_auto = select_order(s_rank, max_order=n_max if max_order is None else max_order)
    supported = int(np.sum(s > s[0] * 1e-12 * s.size))
    note = ""
    if order is None and n_auto > supported:  # the automatic order never exceeds what the data hold
        note = (f"order: the automatic choice {n_auto} is capped at {supported}, the states the data support "
                f"(singular values above numerical zero)")
        n_auto = supported
    n = n_auto if order is None else order
    if n > n_max:
        raise IdentificationError(
            f"order: expected at most l (horizon - 1) = {n_max} for horizon {horizon}, got {n}; increase horizon"
        )
    if n > supported:
        raise IdentificationError(
            f"order: the data support at most {supported} states (singular values above numerical zero), got {n}"
        )
    return _OrderChoice(order=n, order_auto=n_auto, note=note)


def _reflect_unstable(A: np.ndarray, fs: float, beyond_hz: float) -> tuple[np.ndarray, int, float]:
    """``A`` with its poles outside the unit circle reflected into it, ``z -> 1 / conj(z)``.

    Only poles with ``|ln z| fs / 2 pi >= beyond_hz`` are moved (those closer to ``z = 1`` are
    rigid-body poles, which scatter to both sides). Each moved pole keeps its angle (its
    frequency) and gets the mirror-image decay, ``|z| -> 1 / |z|``. The reflection is done on
    the real Schur form ``A = Z T Z^T``: a ``1 x 1`` block ``t`` becomes ``1 / t``, a ``2 x 2``
    block of a complex pair with modulus ``rho`` is divided by ``rho^2``; the quasi-triangular
    structure, and so the other poles, are kept. Returns the new ``A``, the number of poles
    moved and the largest modulus before.
    """
    T, Z = scipy.linalg.schur(A, output="real")
    n = A.shape[0]
    thr = 2 * np.pi * beyond_hz / fs
    moved, rho_max, k = 0, float(np.max(np.abs(np.linalg.eigvals(A)))) if n else 0.0, 0
    while k < n:
        size = 2 if k + 1 < n and T[k + 1, k] != 0.0 else 1
        blk = T[k : k + size, k : k + size]
        lam = np.linalg.eigvals(blk).astype(complex)
        rho = float(np.max(np.abs(lam)))
        if rho > 1.0 and np.min(np.abs(np.log(lam))) >= thr:
            T[k : k + size, k : k + size] = 1.0 / blk if size == 1 else blk / rho**2
            moved += size
        k += size
    return (Z @ T @ Z.T if moved else A), moved, rho_max


def subspace_step(data: DeterministicData, *, fs: float, horizon: int, order: int | None = None,
                  max_order: int | None = None, weighting: str = "moesp", feedthrough: bool = True,
                  progress: bool = False, bd_weighting: str = "relative",
                  stable_beyond_hz: float | None = None, noise_compensation: bool = False) -> SubspaceFit:
    """Deterministic subspace step (step 2 of the ORT method) on projected or raw data.

    The channels are scaled to unit rms, ``w = [u / su, y / sy]``; then the LQ factor of the
    block-Hankel matrices (:func:`_lq`), the weighted SVD, the order, ``A`` and ``C`` from the
    shift invariance of the extended observability matrix, and ``B``, ``D`` by weighted least
    squares in the frequency domain (periodic data: at the excited lines; otherwise every DFT
    line except DC, with one transient state per experiment).

    Parameters
    ----------
    data : DeterministicData
        The deterministic signals (``data.excited`` set for periodic data).
    fs : float
        Sample rate in Hz (the model's ``dt = 1 / fs``).
    horizon : int
        Block rows ``i`` of past and future.
    order, max_order, weighting, feedthrough, progress
        As the fields of :class:`workbench.identify.IdentifySettings`.
    bd_weighting : {"relative", "output-error"}
        Line weights of the ``B``, ``D`` least squares (see :func:`_estimate_bd`):
        ``"output-error"`` minimises the simulation error of the record (open-loop data).
    stable_beyond_hz : float, optional
        The model is made stable: poles outside the unit circle farther than this from
        ``s = 0`` (Hz; rigid-body poles closer to it are kept) are reflected into it before
        ``B`` and ``D`` are estimated (:func:`_reflect_unstable`), and ``order_note`` says so.
        Default None: the poles are kept as estimated.
    noise_compensation : bool
        Periodic data with ``data.excited.noise`` (the covariance of the noise left in the
        averaged spectra): remove the noise's expected contribution from the Gram matrix of
        the Hankel data (:func:`_noise_hankel_gram`, :func:`_lq`). The noise left after
        averaging a few periods is not small where the excitation's power per line is low
        (a full multisine spreads it over every line), and in closed loop it is correlated
        between ``u`` and ``y``; left in, it biases the poles (damping up, frequency down,
        growing with the noise power and with a horizon that is short against the modes'
        periods). Default False.

    The result's ``fit_percent`` is the simulation VAF per output on ``data``
    (:func:`simulation_vaf`; for periodic data the steady-state response at the excited
    lines, which is the simulation of the periodic record).
    """
    svd = subspace_svd(data, fs=fs, horizon=horizon, weighting=weighting, progress=progress,
                       noise_compensation=noise_compensation)
    chosen = _choose_order(svd.s, weighting, horizon, svd.l, order, max_order)
    est = model_of_order(svd, chosen.order, feedthrough=feedthrough, bd_weighting=bd_weighting,
                         stable_beyond_hz=stable_beyond_hz)
    return SubspaceFit(model=est.model, singular_values=svd.s, order=chosen.order, order_auto=chosen.order_auto,
                       fit_percent=est.fit_percent, order_note="; ".join(x for x in (chosen.note, est.note) if x))


@dataclass(frozen=True, eq=False)
class SubspaceSVD:
    """The weighted SVD of one data set (:func:`subspace_svd`), from which the model of any
    order follows (:func:`model_of_order`)."""

    data: DeterministicData
    fs: float
    horizon: int
    weighting: str
    scaled: _Scaled
    spectra: np.ndarray | None
    Us: np.ndarray
    s: np.ndarray
    W1inv: np.ndarray | None
    noise_compensated: bool

    @property
    def m(self) -> int:
        return self.data.u.shape[2]

    @property
    def l(self) -> int:  # noqa: E743 (the number of outputs, as everywhere in the package)
        return self.data.y.shape[2]

    @property
    def circulant(self) -> bool:
        return self.data.excited is not None

    @property
    def n_max(self) -> int:
        """The largest order the horizon and the data support."""
        s = self.s
        supported = int(np.sum(s > s[0] * 1e-12 * s.size)) if s.size else 0
        return min(self.l * (self.horizon - 1), supported)


@dataclass(frozen=True, eq=False)
class OrderEstimate:
    """The model of one order from a :class:`SubspaceSVD` (:func:`model_of_order`)."""

    model: StateSpaceModel
    fit_percent: np.ndarray
    note: str = ""
    reflected: int = 0  # poles reflected into the unit circle
    unstable: int = 0  # poles outside the unit circle (beyond the rigid tolerance) before any reflection
    max_abs_pole: float = 0.0


def subspace_svd(data: DeterministicData, *, fs: float, horizon: int, weighting: str = "moesp",
                 progress: bool = False, noise_compensation: bool = False) -> SubspaceSVD:
    """The LQ factor and the weighted SVD of the subspace step (see :func:`subspace_step` for the
    arguments)."""
    E, _, m = data.u.shape
    i = horizon
    scaled = _scale_channels(data)
    circulant = data.excited is not None
    spectra = None if circulant else scipy.fft.rfft(scaled.w, axis=1)
    noise_gram = None
    if circulant and noise_compensation and data.excited.noise is not None:
        ex = data.excited
        scale = np.concatenate([scaled.su, scaled.sy])
        noise_gram = E * _noise_hankel_gram(ex.noise, ex.lines, ex.period, 2 * i, scale)
    L = _lq(scaled.w, m, i, circulant, progress, spectra, noise_gram)
    Us, s, W1inv = _weighted_svd(L, m, data.y.shape[2], i, weighting)
    return SubspaceSVD(data=data, fs=fs, horizon=i, weighting=weighting, scaled=scaled, spectra=spectra, Us=Us, s=s,
                       W1inv=W1inv, noise_compensated=noise_gram is not None)


def unstable_poles(A: np.ndarray, fs: float, beyond_hz: float) -> tuple[int, float]:
    """The number of eigenvalues of ``A`` outside the unit circle farther than ``beyond_hz`` from
    ``z = 1`` (``|ln z| fs / 2 pi``), and the largest modulus."""
    lam = np.linalg.eigvals(A).astype(complex) if A.size else np.zeros(0, complex)
    if lam.size == 0:
        return 0, 0.0
    with np.errstate(divide="ignore"):
        far = np.abs(np.log(np.where(lam == 0, 1e-300, lam))) * fs / (2 * np.pi) >= beyond_hz
    return int(np.sum((np.abs(lam) > 1.0) & far)), float(np.max(np.abs(lam)))


def model_of_order(svd: SubspaceSVD, n: int, *, feedthrough: bool = True, bd_weighting: str = "relative",
                   stable_beyond_hz: float | None = None, reflect: bool = True,
                   simulate: bool = True) -> OrderEstimate:
    """The order-``n`` model of a :class:`SubspaceSVD`: ``A``, ``C`` from the shift invariance,
    ``B``, ``D`` by least squares in the frequency domain, and its simulation VAF on the data
    (NaN with ``simulate=False``, for a caller that scores the model on other data).

    With ``stable_beyond_hz`` the poles outside the unit circle farther than that from ``z = 1``
    are counted (``unstable``) and, with ``reflect``, reflected into it
    (:func:`_reflect_unstable`, noted) before ``B`` and ``D`` are estimated.
    """
    data, scaled = svd.data, svd.scaled
    m, l = svd.m, svd.l
    Gam = svd.Us[:, :n] * np.sqrt(svd.s[:n])
    if svd.W1inv is not None:
        Gam = svd.W1inv @ Gam
    A, Cs = _ac_from_gamma(Gam, l)
    note, moved, n_unstable, rho = "", 0, 0, 0.0
    if stable_beyond_hz is not None:
        n_unstable, rho = unstable_poles(A, svd.fs, stable_beyond_hz)
        if reflect and n_unstable:
            A, moved, rho = _reflect_unstable(A, svd.fs, stable_beyond_hz)
            if moved:
                note = (f"stability: {moved} pole(s) of the order-{n} estimate lay outside the unit circle (max |z| "
                        f"{rho:.4g}); reflected into it (z -> 1/conj(z), frequency kept) before B and D were "
                        f"estimated")
    # B, D by least squares in the frequency domain on the scaled data
    if svd.circulant:
        ex = data.excited
        lines = _LineData(z=np.exp(2j * np.pi * ex.lines / ex.period), U=ex.U / scaled.su, Y=ex.Y / scaled.sy)
    else:
        lines = _dft_lines(scaled.w, m, spectra=svd.spectra)
    bd = _estimate_bd(A, Cs, lines, 0 if svd.circulant else data.u.shape[0], feedthrough, bd_weighting)
    su, sy = scaled.su, scaled.sy
    model = StateSpaceModel(A, bd.B / su[None, :], Cs * sy[:, None], sy[:, None] * bd.D / su[None, :], 1.0 / svd.fs,
                            input_names=data.input_names, output_names=data.output_names)
    if svd.circulant:  # periodic steady state: the line residual is the simulation error (Parseval)
        vaf = 100.0 * (1.0 - (1.0 - bd.fit_percent / 100.0) ** 2)
    elif not simulate:
        vaf = np.full(l, np.nan)
    else:
        vaf = simulation_vaf(StateSpaceModel(A, bd.B, Cs, bd.D, 1.0 / svd.fs), scaled.w[..., :m], scaled.w[..., m:])
    return OrderEstimate(model=model, fit_percent=vaf, note=note, reflected=moved, unstable=n_unstable,
                         max_abs_pole=rho)


def default_horizon(l: int) -> int:
    """Default block rows for ``l`` outputs: ``max(8, ceil(96 / l))`` (16 for six outputs)."""
    return max(8, int(np.ceil(96 / l)))
