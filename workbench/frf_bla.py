"""The robust best linear approximation (BLA): noise and nonlinear distortion separated per line.

A nonlinear plant excited by random-phase multisines of one amplitude spectrum behaves, at the
excited lines, as ``G_i = G_BLA + G_S,i + N_i``: the best linear approximation, a stochastic
nonlinear contribution that changes from one phase realization to the next (zero mean, variance
``var_S``) and noise (Pintelon & Schoukens, *System Identification*, 2nd ed., ch. 3 and 4).
Over ``M`` realizations of ``P`` periods each (:func:`robust_bla`):

1. the transient period(s) are dropped and every realization's FRF ``G_i = Y_i U_i^-1`` is
   taken from its period means (a realization is ``m`` consecutive experiments, the orthogonal
   multisine design of :mod:`workbench.excitation`; one experiment for a single input);
2. the noise variance of every ``G_i``: with ``P >= 2`` from the period-to-period spread (as
   :func:`workbench.frf.estimate_frf`); with one period from the non-excited *even* lines next
   to each excited line (an odd excitation's odd-order distortion does not reach them, so they
   hold the noise, plus any even-order distortion), ``var(G_ab) = sum_j |W_jb|^2 (s_y,a +
   sum_c |G_ac|^2 s_u,c)`` with ``s_y``, ``s_u`` the output and input noise levels there;
3. ``G_BLA = mean_i G_i``; its total variance is the sample variance over the realizations
   divided by ``M`` (noise and nonlinear distortion together), its noise variance the mean
   noise variance divided by ``M``, and the nonlinear variance the difference (floored at 0).

The FRF's ``var`` is the total (what a fit of the BLA should be weighted by), ``var_noise`` and
``var_nonlinear`` its parts; ``M var_nonlinear`` is the distortion's variance in one realization.
"""

from __future__ import annotations

import numpy as np

from ._checks import integer
from .errors import DatasetError
from .frf import FRF, excited_lines

__all__ = ["robust_bla", "EVEN_NEIGHBOURS"]

#: One period per realization: non-excited even lines used on each side of an excited line
#: for the noise level there.
EVEN_NEIGHBOURS = 4


def _noise_from_even_lines(Y: np.ndarray, k: np.ndarray, even: np.ndarray) -> np.ndarray:
    """Mean ``|Y|^2`` over the ``2 EVEN_NEIGHBOURS`` even lines nearest each excited line.

    ``Y`` ``(n_exp, n_bins, c)``; returns ``(n_k, c)`` pooled over the experiments.
    """
    n = min(2 * EVEN_NEIGHBOURS, even.size)
    pos = np.searchsorted(even, k)
    start = np.clip(pos - n // 2, 0, even.size - n)
    idx = even[start[:, None] + np.arange(n)]              # (n_k, n)
    return np.mean(np.abs(Y[:, idx, :]) ** 2, axis=(0, 2, 3))


def robust_bla(dataset, *, n_transient: int | None = None, threshold: float = 1e-8) -> FRF:
    """The robust BLA of a periodic dataset of ``M`` realizations (see the module docstring).

    Parameters
    ----------
    dataset : Dataset
        Periodic; ``n_experiments = M m`` with ``M >= 2`` (realization ``i`` is experiments
        ``i m .. i m + m - 1``); at least one period after the transient.
    n_transient : int, optional
        Leading periods to drop; default ``dataset.metadata["transient_periods"]`` or 1, at most
        ``n_periods - 1`` (one period per realization drops none).
    threshold : float
        Relative amplitude of ``r`` above which a line counts as excited.

    Returns
    -------
    FRF
        ``method = "robust-bla"``, ``var`` the total variance, ``var_noise`` and
        ``var_nonlinear`` its parts, ``noise_dof = M - 1`` (of ``var``).
    """
    if not getattr(dataset, "period", 0):
        raise DatasetError("period: the robust BLA needs a periodic dataset (period > 0), got period = 0")
    if n_transient is None:
        # one period per realization: nothing to drop (a lead-in is cut before, e.g. --samples)
        n_transient = min(int(dataset.metadata.get("transient_periods", 1)), dataset.n_periods - 1)
    n_transient = integer(n_transient, "n_transient", DatasetError, low=0)
    P = dataset.n_periods - n_transient
    if P < 1:
        raise DatasetError(f"n_periods: expected at least {n_transient + 1} periods ({n_transient} transient + 1), "
                           f"got {dataset.n_periods}")
    m, l, n_exp, N = dataset.n_inputs, dataset.n_outputs, dataset.n_experiments, dataset.period
    M = n_exp // m
    if n_exp % m or M < 2:
        raise DatasetError(f"n_experiments: expected M >= 2 realizations of {m} experiment(s) each (a multiple of "
                           f"{m}, at least {2 * m}), got {n_exp}")
    per = dataset.periods()
    R = np.fft.rfft(per.r[:, n_transient:], axis=2).mean(axis=1)
    k = excited_lines(R, threshold)
    k = k[k < N / 2]
    if k.size == 0:
        raise DatasetError("r: no excited line found below the Nyquist frequency")
    U = np.fft.rfft(per.u[:, n_transient:], axis=2)        # (n_exp, P, n_bins, m)
    Y = np.fft.rfft(per.y[:, n_transient:], axis=2)
    Ub, Yb = U.mean(axis=1), Y.mean(axis=1)
    inside = np.arange(1, N // 2)
    free = np.setdiff1d(inside, k)
    even = free[free % 2 == 0]
    if P == 1 and even.size < 2:
        raise DatasetError("period: one period per realization needs non-excited even lines for the noise level, got "
                           f"{even.size}")
    Gs, var_n = [], []
    for i in range(M):
        sl = slice(i * m, (i + 1) * m)
        Uk = Ub[sl][:, k, :].transpose(1, 2, 0)           # (n_k, m, m)
        Yk = Yb[sl][:, k, :].transpose(1, 2, 0)
        s = np.linalg.svd(Uk, compute_uv=False)
        if np.any(s[:, -1] <= 1e-10 * s[:, 0]):
            raise DatasetError(f"u: the input spectra of realization {i} are (nearly) dependent at some excited "
                               "lines; each realization needs an orthogonal multi-experiment excitation")
        W = np.linalg.inv(Uk)
        G = Yk @ W
        if P >= 2:
            dU = (U[sl][:, :, k, :] - Ub[sl][:, None, k, :]).transpose(2, 0, 1, 3)
            dY = (Y[sl][:, :, k, :] - Yb[sl][:, None, k, :]).transpose(2, 0, 1, 3)
            E = dY - np.einsum("kab,kjpb->kjpa", G, dU)
            var_e = np.sum(np.abs(E) ** 2, axis=2) / ((P - 1) * P)           # (n_k, m_exp, l)
        else:
            sy = np.stack([_noise_from_even_lines(Yb[sl][..., a:a + 1], k, even) for a in range(l)], axis=1)
            su = np.stack([_noise_from_even_lines(Ub[sl][..., c:c + 1], k, even) for c in range(m)], axis=1)
            ce = sy + np.einsum("kac,kc->ka", np.abs(G) ** 2, su)             # (n_k, l)
            var_e = np.broadcast_to(ce[:, None, :], (k.size, m, l))
        var_n.append(np.einsum("kjb,kja->kab", np.abs(W) ** 2, var_e))
        Gs.append(G)
    Gs = np.stack(Gs)                                      # (M, n_k, l, m)
    G_bla = Gs.mean(axis=0)
    var_total = np.sum(np.abs(Gs - G_bla) ** 2, axis=0) / (M * (M - 1))
    var_noise = np.mean(var_n, axis=0) / M
    var_nl = np.maximum(var_total - var_noise, 0.0)
    empty = np.zeros((0,), int)
    how = "the period-to-period spread" if P >= 2 else f"the {2 * EVEN_NEIGHBOURS} nearest non-excited even lines"
    notes = (f"robust best linear approximation over {M} realizations x {P} period(s) ({n_transient} transient "
             f"dropped): total variance from the realizations' spread, noise variance from {how}, nonlinear "
             "variance the difference",)
    return FRF(f_hz=k * dataset.fs / N, G=G_bla, var=var_total, lines=k, detection_lines=empty,
               detection_level=np.zeros((0, l)), detection_floor=np.zeros((0, l)), even_lines=empty,
               even_level=np.zeros((0, l)), even_floor=np.zeros((0, l)),
               noise_y=np.full((k.size, l), np.nan), n_periods=P, n_transient=n_transient, fs=float(dataset.fs),
               period=N, input_names=tuple(dataset.input_names), output_names=tuple(dataset.output_names),
               noise_dof=M - 1, method="robust-bla", var_noise=var_noise, var_nonlinear=var_nl, notes=notes)
