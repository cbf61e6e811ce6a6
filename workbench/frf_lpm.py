"""The local polynomial method (LPM): FRFs of non-periodic records and of records with transients.

A finite record of a linear system obeys, at every DFT line ``k``, exactly

    Z(k) = G_zr(k) R(k) + T(k) + V(k),        Z = [Y; U],

with ``R`` the spectrum of the exogenous excitation ``r``, ``T`` the leakage (transient) term
and ``V`` the noise (Pintelon & Schoukens, *System Identification*, 2nd ed., ch. 7). ``G_zr``
and ``T`` are smooth in frequency, the noise is not: over a window of ``w`` neighbouring lines
both are polynomials of degree ``R`` in the line offset, and a linear least squares per window
gives ``G_zr`` at the window's centre, the transient, and -- from the residual -- the noise
covariance ``C_Z`` with ``q = n_exp w - (R + 1)(n_r + n_exp)`` degrees of freedom (one
transient polynomial per experiment). Two cases:

1. **Non-periodic excitation** (:func:`lpm_frf` on a dataset with ``period = 0``, e.g.
   filtered noise): the regression above at every ``step``-th line. The plant's response is
   the *three-point* estimate ``G = G_yr G_ur^-1`` (from ``r`` to ``y`` and to ``u``): in closed
   loop it is consistent where ``G_yu`` from ``u`` alone is not, because ``r`` is the only
   signal not correlated with the noise; in open loop (``r = u``) ``G_ur = I`` and it is the
   plain LPM from ``u`` to ``y``. Default ``step = w``: non-overlapping windows, so the
   estimates at the returned lines are independent (a fit weighting them by their variances
   then has honest standard deviations).
2. **Periodic excitation, few periods, transient included** (``period > 0``): on the DFT of
   the whole record ``r`` is non-zero only at the excited harmonics. The transient and the
   noise are estimated from the non-excited neighbours of each excited line (``w`` of them, a
   polynomial of degree ``R``), the transient is subtracted at the excited line, and the noise
   covariance there is ``(1 + h) C_Z`` (``h`` the leverage of the polynomial's value at the
   line). ``G = Y U^-1`` over the experiments as for the periodic estimate.

Either way the result carries, like :func:`workbench.frf.estimate_frf`, the line spectra
``Y_lines``, ``U_lines`` (columns with independent noise of covariance ``noise_cov``) and the
degrees of freedom ``noise_dof = q`` of ``noise_cov``: the sample maximum-likelihood fit and
the gap workflow take them as they take the period-to-period spread (``n_periods = 1``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._checks import integer
from .errors import DatasetError
from .frf import FRF, _input_snr, excited_lines

__all__ = ["lpm_frf", "LPM_DEGREE", "lpm_default_dof"]

#: Non-periodic records: lines whose local excitation power is this far (dB) below the
#: strongest window's are not estimated (beyond a noise filter's band ``G_ur`` is lost in noise).
EXCITED_POWER_DB = -60.0

#: Default polynomial degree of the local models (quadratic: Pintelon & Schoukens' choice).
LPM_DEGREE = 2


def lpm_default_dof(l: int, m: int) -> int:
    """Default noise degrees of freedom per window: ``l + m + 4`` (the SML fit needs ``>= l + 2``)."""
    return int(l + m + 4)


def _whiten_columns(Gz: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``Gz L^-T`` with ``S = L L^H``: columns with independent noise of the residual covariance."""
    L = np.linalg.cholesky(0.5 * (S + S.conj().transpose(0, 2, 1)))
    # Gz (T, c, n) @ L^-T: solve L X^T = Gz^T  ->  X = (L^-1 Gz^T)^T
    X = np.linalg.solve(L, Gz.transpose(0, 2, 1))
    return X.transpose(0, 2, 1)


def _lines_frf(Yl: np.ndarray, Ul: np.ndarray, Cz: np.ndarray, l: int):
    """``G = Y U^+``, its element variance and the input SNR from whitened line spectra."""
    W = np.linalg.pinv(Ul)                                   # (T, n_col, m)
    G = Yl @ W
    m = Ul.shape[1]
    M = np.concatenate([np.broadcast_to(np.eye(l), G.shape[:1] + (l, l)), -G], axis=2)   # [I, -G]
    Ce = M @ Cz @ M.conj().transpose(0, 2, 1)
    var = np.einsum("kjb,ka->kab", np.abs(W) ** 2, np.real(np.diagonal(Ce, axis1=1, axis2=2)))
    u_snr = _input_snr(Ul, Cz[:, l:, l:]) if m else None
    return G, var, u_snr


def _aligned_step(N: int, w: int) -> int:
    """The smallest divisor of ``N`` in ``[w, 2 w]`` (else ``w``): lines at its multiples lie on the
    exact DFT grid of ``N / step`` samples and their windows do not overlap."""
    for d in range(w, 2 * w + 1):
        if N % d == 0:
            return d
    return w


def _window_starts(targets: np.ndarray, n_bins: int, w: int) -> np.ndarray:
    return np.clip(targets - w // 2, 0, n_bins - w)


class _Record(NamedTuple):
    """What both LPM variants start from: the sizes, the spectra and the noise dof asked for."""

    n_exp: int
    N: int          #: samples per experiment
    n_r: int
    m: int
    l: int
    R: np.ndarray   #: rfft of r over the samples, (n_exp, N // 2 + 1, n_r)
    Z: np.ndarray   #: rfft of z = [y, u], (n_exp, N // 2 + 1, l + m)
    q: int          #: noise degrees of freedom per window asked for (default :func:`lpm_default_dof`)


def _record(ds, dof: int | None, *, at_least: str) -> _Record:
    """The record of ``ds``, with at least as many ``at_least`` (``"n_r"``: excitation channels, or
    ``"n_exp"``: experiments) as inputs."""
    n_exp, N, n_r = ds.r.shape
    m, l = ds.u.shape[2], ds.y.shape[2]
    if at_least == "n_r" and n_r < m:
        raise DatasetError(f"r: expected at least as many excitation channels as inputs ({m}) for the three-point "
                           f"estimate G = G_yr G_ur^-1, got {n_r}")
    if at_least == "n_exp" and n_exp < m:
        raise DatasetError(f"n_experiments: expected at least as many experiments as inputs ({m}) to determine the "
                           f"MIMO FRF, got {n_exp}")
    q = lpm_default_dof(l, m) if dof is None else integer(dof, "dof", DatasetError, low=1)
    R = np.fft.rfft(ds.r, axis=1)
    Z = np.fft.rfft(np.concatenate([ds.y, ds.u], axis=2), axis=1)
    return _Record(n_exp, N, n_r, m, l, R, Z, q)


def _nonperiodic(ds, degree: int, dof: int | None, step: int | None, band_hz) -> FRF:
    n_exp, N, n_r, m, l, R, Z, q = _record(ds, dof, at_least="n_r")
    R_all = R[:, 1:(N - 1) // 2 + 1]      # bins 1 .. ceil(N/2) - 1 (no DC, no Nyquist)
    Z_all = Z[:, 1:(N - 1) // 2 + 1]
    n_bins = R_all.shape[1]
    p = (degree + 1) * (n_r + n_exp)
    w = int(np.ceil((q + p) / n_exp))
    q = n_exp * w - p
    if w > n_bins:
        raise DatasetError(f"n_samples: expected a record of more than {2 * w + 2} samples for local windows of "
                           f"{w} lines (degree {degree}, {n_r} excitation channels), got {N}")
    step = _aligned_step(N, w) if step is None else integer(step, "step", DatasetError, low=1)
    bins = np.arange(1, n_bins + 1)
    f_all = bins * ds.fs / N
    power = np.convolve(np.sum(np.abs(R_all) ** 2, axis=(0, 2)), np.ones(w) / w, mode="same")
    # lines where r is present: local power within EXCITED_POWER_DB of the strongest window
    ok = power > 10 ** (EXCITED_POWER_DB / 10) * power.max() if power.max() > 0 else np.zeros_like(power, bool)
    if band_hz is not None:
        ok &= (f_all >= band_hz[0]) & (f_all <= band_hz[1])
    if not np.any(ok):
        raise DatasetError("r: expected an excitation with power in the band, got none")
    cand = np.flatnonzero(ok)
    targets = cand[(cand + 1) % step == 0]             # bins that are multiples of step
    if targets.size == 0:
        targets = cand[:1]
    start = _window_starts(targets, n_bins, w)
    idx = start[:, None] + np.arange(w)                      # (T, w)
    off = (idx - targets[:, None]) / max(w // 2, 1)
    Pw = off[..., None] ** np.arange(degree + 1)             # (T, w, R+1)
    T_ = targets.size
    Rw = R_all[:, idx, :]                                    # (n_exp, T, w, n_r)
    KG = (Rw[..., :, None] * Pw[None, :, :, None, :]).reshape(n_exp, T_, w, n_r * (degree + 1))
    KT = np.zeros((n_exp, T_, w, n_exp * (degree + 1)), complex)
    for e in range(n_exp):
        KT[e, :, :, e * (degree + 1):(e + 1) * (degree + 1)] = Pw
    K = np.concatenate([KG, KT], axis=3).transpose(1, 0, 2, 3).reshape(T_, n_exp * w, p)
    Zw = Z_all[:, idx, :].transpose(1, 0, 2, 3).reshape(T_, n_exp * w, l + m)
    scale = np.sqrt(np.mean(np.abs(K) ** 2, axis=1, keepdims=True))
    scale[scale == 0] = 1.0
    Q, Rq = np.linalg.qr(K / scale)
    s = np.abs(np.diagonal(Rq, axis1=1, axis2=2))
    if np.any(s.min(axis=1) <= 1e-10 * s.max(axis=1)):
        bad = int(np.sum(s.min(axis=1) <= 1e-10 * s.max(axis=1)))
        raise DatasetError(f"r: the excitation channels are (nearly) dependent in {bad} of {T_} local windows; the "
                           "MIMO LPM needs independent excitation of every input")
    Theta = np.linalg.solve(Rq, Q.conj().transpose(0, 2, 1) @ Zw) / scale.transpose(0, 2, 1)
    E = Zw - K @ Theta
    Cz = np.einsum("kta,ktc->kac", E, E.conj()) / q
    Rinv = np.linalg.inv(Rq) / scale.transpose(0, 2, 1)      # rows scaled: (K^H K)^-1 = Rinv Rinv^H
    centre = np.arange(n_r) * (degree + 1)
    S = (Rinv @ Rinv.conj().transpose(0, 2, 1))[:, centre][:, :, centre]
    Gz = Theta[:, centre, :].transpose(0, 2, 1)              # (T, l+m, n_r) = G_zr
    Zl = _whiten_columns(Gz, S)
    Yl, Ul = Zl[:, :l], Zl[:, l:]
    G, var, u_snr = _lines_frf(Yl, Ul, Cz, l)
    lines = targets + 1
    open_loop = bool(np.array_equal(ds.r, ds.u))
    name = "lpm" if open_loop else "three-point"
    what = ("local polynomial method" if open_loop
            else "three-point estimate G = G_yr G_ur^-1 by the local polynomial method")
    notes = (f"{what}: degree {degree}, windows of {w} lines ({w * ds.fs / N:.3g} Hz), {q} noise degrees of freedom "
             f"per window, every {step}th line ({T_} lines{', independent estimates' if step >= w else ''})",)
    return _result(ds, G, var, lines, N, Yl, Ul, Cz, q, u_snr, name, notes, l)


def _result(ds, G, var, lines, N, Yl, Ul, Cz, q, u_snr, method, notes, l) -> FRF:
    empty = np.zeros((0,), int)
    noise_y = np.real(np.diagonal(Cz[:, :l, :l], axis1=1, axis2=2))
    return FRF(f_hz=lines * ds.fs / N, G=G, var=var, lines=lines, detection_lines=empty,
               detection_level=np.zeros((0, l)), detection_floor=np.zeros((0, l)), even_lines=empty,
               even_level=np.zeros((0, l)), even_floor=np.zeros((0, l)), noise_y=noise_y, n_periods=1,
               n_transient=0, fs=float(ds.fs), period=int(N), input_names=tuple(ds.input_names),
               output_names=tuple(ds.output_names), Y_lines=Yl, U_lines=Ul, noise_cov=Cz, noise_dof=int(q),
               u_snr=u_snr, method=method, notes=tuple(notes))


def _periodic(ds, degree: int, dof: int | None, threshold: float) -> FRF:
    n_exp, N, _, m, l, R, Z, q_need = _record(ds, dof, at_least="n_exp")
    k = excited_lines(R, threshold)
    k = k[(k > 0) & (k < (N - 1) / 2)]
    if k.size == 0:
        raise DatasetError("r: no excited line found below the Nyquist frequency")
    free = np.setdiff1d(np.arange(1, (N - 1) // 2 + 1), k)
    per = int(np.ceil(q_need / n_exp))       # dof per experiment and window
    w = per + degree + 1
    if free.size < w:
        raise DatasetError(f"n_samples: expected at least {w} non-excited lines for the transient's local "
                           f"polynomials, got {free.size} (record of {N} samples)")
    # the w non-excited lines nearest to each excited line
    pos = np.searchsorted(free, k)
    start = np.clip(pos - w // 2, 0, free.size - w)
    idx = free[start[:, None] + np.arange(w)]                     # (n_k, w) bins
    spread = max(float(np.max(np.abs(idx - k[:, None]))), 1.0)
    off = (idx - k[:, None]) / spread
    Pw = off[..., None] ** np.arange(degree + 1)                  # (n_k, w, R+1)
    Q, Rq = np.linalg.qr(Pw)
    Zw = Z[:, idx, :]                                             # (n_exp, n_k, w, c)
    coef = np.linalg.solve(Rq[None], Q.conj().transpose(0, 2, 1)[None] @ Zw)   # (n_exp, n_k, R+1, c)
    E = Zw - Pw[None] @ coef
    q_each = w - (degree + 1)
    q = n_exp * q_each
    Cz = np.einsum("ekta,ektc->kac", E, E.conj()) / q
    t0 = coef[:, :, 0, :]                                         # transient at the line (offset 0)
    Rinv = np.linalg.inv(Rq)
    h = np.real(np.abs(Rinv[:, 0, :]) ** 2).sum(axis=1)           # leverage of p(0) = e_0
    Zc = (Z[:, k, :] - t0).transpose(1, 2, 0)                     # (n_k, c, n_exp)
    Czl = Cz * (1.0 + h)[:, None, None]
    Yl, Ul = Zc[:, :l], Zc[:, l:]
    sv = np.linalg.svd(Ul, compute_uv=False)
    if np.any(sv[:, -1] <= 1e-10 * sv[:, 0]):
        raise DatasetError("u: the input spectra of the experiments are (nearly) dependent at some excited lines; "
                           "the MIMO FRF needs an orthogonal multi-experiment excitation")
    G, var, u_snr = _lines_frf(Yl, Ul, Czl, l)
    notes = (f"local polynomial method on a periodic record with its transient: {k.size} excited lines, the "
             f"transient and the noise from {w} non-excited neighbours each (degree {degree}), {q} noise degrees of "
             f"freedom",)
    return _result(ds, G, var, k, N, Yl, Ul, Czl, q, u_snr, "lpm", notes, l)


def lpm_frf(dataset, *, degree: int = LPM_DEGREE, dof: int | None = None, step: int | None = None,
            band_hz: tuple[float, float] | None = None, threshold: float = 1e-8) -> FRF:
    """FRF of a non-periodic record, or of a few periods with a transient, by the LPM.

    Parameters
    ----------
    dataset : Dataset
        Open or closed loop; ``period = 0``: any exogenous ``r`` (one or more experiments,
        ``n_r >= m`` channels); ``period > 0``: periodic ``r``, the whole record used (the
        transient periods too), ``n_exp >= m``.
    degree : int
        Degree ``R`` of the local polynomials (default 2).
    dof : int, optional
        Noise degrees of freedom per window (default :func:`lpm_default_dof`); sets the
        window width ``w``.
    step : int, optional
        Non-periodic records: estimate at the multiples of ``step`` (default: the smallest
        divisor of ``n_samples`` from ``w`` to ``2 w``, else ``w``: non-overlapping windows,
        independent estimates on the exact DFT grid of ``n_samples / step`` samples).
    band_hz : (float, float), optional
        Non-periodic records: only lines in this band.
    threshold : float
        Periodic records: relative amplitude of ``r`` above which a line counts as excited.

    Returns
    -------
    FRF
        ``method`` ``"lpm"`` (open loop or periodic record) or ``"three-point"`` (closed loop,
        non-periodic); ``noise_dof`` the residual degrees of freedom, ``n_periods = 1``.
    """
    degree = integer(degree, "degree", DatasetError, low=0)
    if band_hz is not None:
        lo, hi = (float(v) for v in band_hz)
        if not 0 <= lo < hi:
            raise DatasetError(f"band_hz: expected (low, high) with 0 <= low < high, got {band_hz}")
        band_hz = (lo, hi)
    if getattr(dataset, "period", 0):
        return _periodic(dataset, degree, dof, threshold)
    return _nonperiodic(dataset, degree, dof, step, band_hz)
