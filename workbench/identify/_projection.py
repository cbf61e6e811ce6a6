"""Step 1 of the ORT method: projection of ``u``, ``y`` onto the exogenous excitation ``r``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.linalg

from ..errors import IdentificationError
from ..periodicity import is_periodic

__all__ = ["PeriodicProjection", "is_periodic", "project_periodic", "project_onto_excitation",
           "DIRECT_FIR_PARAMETERS", "CG_TOLERANCE", "CG_MAX_ITERATIONS"]

#: FIR projections with at most this many parameters per signal (``past * n_r``) solve the
#: normal equations directly (Cholesky); longer ones by conjugate gradients with FFT products.
DIRECT_FIR_PARAMETERS = 3072
#: Relative residual at which the conjugate-gradient FIR solve stops, and its iteration cap.
#: At 1e-6 the taps are within about 1e-6 (relative) of the exact least-squares solution, far
#: below the effect of the measurement noise on them.
CG_TOLERANCE = 1e-6
CG_MAX_ITERATIONS = 500


# ---------------------------------------------------------------------------------------------
# step 1: projection onto r
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PeriodicProjection:
    """The periodic projection of ``u``, ``y`` onto ``r`` (:func:`project_periodic`).

    Attributes
    ----------
    u, y : ndarray, shape (n_exp, period, m) and (n_exp, period, l)
        One averaged, exactly periodic period per experiment, with only the excited lines.
    lines : ndarray of int
        The excited DFT lines of the period.
    U, Y : ndarray, shape (n_exp, n_lines, m) and (n_exp, n_lines, l)
        The DFTs of the averaged periods at those lines.
    info : dict
        Diagnostics: periods averaged, transient periods, number of lines, period, lowest line.
    noise : ndarray, shape (n_lines, m + l, m + l), or None
        Covariance ``E[N N^H]`` of the noise left in the averaged spectra ``[U; Y]`` at each
        line, from the period-to-period spread pooled over the experiments (the noise does not
        depend on ``r``): ``sum_e sum_p D D^H / (n_exp P (P - 1))`` with ``D`` a period's
        spectrum minus the experiment's mean and ``P`` the periods averaged. None with a
        single steady-state period.
    """

    u: np.ndarray
    y: np.ndarray
    lines: np.ndarray
    U: np.ndarray
    Y: np.ndarray
    info: dict
    noise: np.ndarray | None = None


def project_periodic(r, u, y, period: int, transient_periods: int | None) -> PeriodicProjection:
    """Period average over the steady-state periods, keeping only the excited DFT lines.

    ``transient_periods`` leading periods are discarded (default 1).
    """
    E, n, _ = r.shape
    n_per = n // period
    if transient_periods is None:
        transient_periods = 1
    if n_per - transient_periods < 1:
        raise IdentificationError(
            f"transient_periods: expected fewer than the {n_per} complete period(s) in the data, "
            f"got {transient_periods}"
        )
    sl = slice(transient_periods * period, n_per * period)

    def avg(x):
        return x[:, sl].reshape(E, n_per - transient_periods, period, x.shape[2]).mean(axis=1)

    rb, ub, yb = avg(r), avg(u), avg(y)
    Rk = np.fft.rfft(rb, axis=1)
    power = np.sum(np.abs(Rk) ** 2, axis=(0, 2))
    power[0] = 0.0  # a constant r cannot be told apart from offsets
    lines = np.flatnonzero(power > 1e-12 * power.max()) if power.max() > 0 else np.zeros(0, int)
    if lines.size == 0:
        raise IdentificationError("r: no DFT line of the period is excited (r is zero or constant)")
    Uk = np.fft.rfft(ub, axis=1)[:, lines]
    Yk = np.fft.rfft(yb, axis=1)[:, lines]
    mask = np.zeros(period // 2 + 1, bool)
    mask[lines] = True
    ud = np.fft.irfft(np.fft.rfft(ub, axis=1) * mask[None, :, None], n=period, axis=1)
    yd = np.fft.irfft(np.fft.rfft(yb, axis=1) * mask[None, :, None], n=period, axis=1)
    info = {"periods_averaged": n_per - transient_periods, "transient_periods": transient_periods,
            "n_lines": int(lines.size), "period": period, "lowest_excited_line": int(lines[0])}
    return PeriodicProjection(u=ud, y=yd, lines=lines, U=Uk, Y=Yk, info=info,
                              noise=_averaged_noise(u[:, sl], y[:, sl], period, lines))


def _averaged_noise(u: np.ndarray, y: np.ndarray, period: int, lines: np.ndarray) -> np.ndarray | None:
    """Covariance of the noise in the period-averaged spectra of ``[u, y]`` at ``lines``
    (see :attr:`PeriodicProjection.noise`); None with fewer than two periods."""
    E, n, _ = u.shape
    P = n // period
    if P < 2:
        return None
    z = np.concatenate([u, y], axis=2).reshape(E, P, period, -1)
    Z = np.fft.rfft(z, axis=2)[:, :, lines]  # (E, P, K, c)
    D = Z - Z.mean(axis=1, keepdims=True)
    return np.einsum("epka,epkb->kab", D, D.conj()) / (E * P * (P - 1))


def project_onto_excitation(r, z, past: int, *, ridge: float = 1e-10) -> tuple[np.ndarray, dict]:
    """Least-squares projection of signals ``z`` onto the past of the excitation ``r``.

    Finds the FIR ``h_0..h_{p-1}`` minimising ``sum_t |z(t) - sum_a h_a r(t-a)|^2`` over all
    experiments (one common filter; ``r`` before the record start taken as zero), i.e. the
    projection of ``z`` onto the row space of the block-Hankel matrix of the past ``p`` samples
    of ``r``. Up to :data:`DIRECT_FIR_PARAMETERS` parameters (``p n_r``) the normal equations
    are formed exactly (block-Toeplitz correlations from FFTs with the end-of-record
    corrections) and solved by Cholesky; longer windows are solved by preconditioned
    conjugate gradients whose products with the Gram matrix are FFT convolutions of length
    ``2 p`` (memory and time per iteration ``O(n_exp p log p)``, independent of the record
    length and of ``p^2``; the iteration count is in ``info["cg_iterations"]``). The Gram
    matrix of an exciting ``r`` is well conditioned.

    Parameters
    ----------
    r : ndarray, shape (n_exp, n_samples, n_r)
        Exogenous excitation (mean removed by the caller).
    z : ndarray, shape (n_exp, n_samples, n_z)
        Signals to project (e.g. ``[u, y]``).
    past : int
        FIR length ``p`` in samples.
    ridge : float
        Relative Tikhonov term added to the Gram diagonal (numerical safeguard only).

    Returns
    -------
    z_hat : ndarray, shape (n_exp, n_samples, n_z)
        The projection ``sum_a h_a r(t-a)``.
    info : dict
        ``past``, ``fir_tail`` (energy fraction of the last 10 % of the taps; a value that
        is not small means ``past`` is too short for the slowest dynamics) and
        ``cg_iterations`` (0 for the direct solve).
    """
    E, n, nr = r.shape
    p = int(past)
    nfft = scipy.fft.next_fast_len(n + p)
    Rf = scipy.fft.rfft(r, nfft, axis=1)
    Zf = scipy.fft.rfft(z, nfft, axis=1)
    # c(d)[i, j] = sum_t r_i(t) r_j(t - d), summed over experiments, d = 0..p-1
    Rft = Rf.transpose(1, 2, 0)  # (f, n_r, E)
    c = scipy.fft.irfft(Rft @ Rf.conj().transpose(1, 0, 2), nfft, axis=0)[:p]
    # cross terms cz(a)[i, j] = sum_t r_i(t - a) z_j(t)
    cz = scipy.fft.irfft(Rft.conj() @ Zf.transpose(1, 0, 2), nfft, axis=0)[:p]
    if p * nr <= DIRECT_FIR_PARAMETERS:
        h = _fir_direct(r, c, cz, ridge)
        iters = 0
    else:
        h, iters = _fir_cg(r, c, cz, n)
    Hf = scipy.fft.rfft(h, nfft, axis=0)
    zh = scipy.fft.irfft(np.matmul(Rf.transpose(1, 0, 2), Hf), nfft, axis=0)[:n].transpose(1, 0, 2)
    energy = np.sum(h**2, axis=(1, 2))
    tail_frac = float(energy[int(0.9 * p):].sum() / max(energy.sum(), 1e-300))
    return zh, {"past": p, "fir_tail": tail_frac, "cg_iterations": iters}


def _fir_direct(r, c, cz, ridge):
    """FIR normal equations formed exactly (pre-windowed Toeplitz blocks) and solved by Cholesky."""
    E, n, nr = r.shape
    p, nz = cz.shape[0], cz.shape[2]
    G = np.zeros((p, nr, p, nr))
    for d in range(p):
        a = np.arange(p - d)
        # Block(a, a + d) = c(d) - sum_{k=1..a} r(N-k) r(N-k-d)^T  (pre-windowed sums)
        if p - d > 1:
            idx = n - 1 - np.arange(p - d - 1)
            tail = np.einsum("eki,ekj->kij", r[:, idx], r[:, idx - d])
            cum = np.concatenate([np.zeros((1, nr, nr)), np.cumsum(tail, axis=0)])
        else:
            cum = np.zeros((1, nr, nr))
        blocks = c[d][None] - cum
        G[a, :, a + d, :] = blocks
        if d:
            G[a + d, :, a, :] = blocks.transpose(0, 2, 1)
    G = G.reshape(p * nr, p * nr)
    G[np.diag_indices_from(G)] += ridge * np.trace(G) / G.shape[0]
    try:
        cf = scipy.linalg.cho_factor(G, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        raise IdentificationError(
            "r: the past-window Gram matrix of r is singular; r does not excite enough directions for this window"
        ) from None
    return scipy.linalg.cho_solve(cf, cz.reshape(p * nr, nz), check_finite=False).reshape(p, nr, nz)


def _fir_cg(r, c, cz, n, tol=None, max_iter=None):
    """FIR normal equations ``R^T R h = R^T z`` by preconditioned conjugate gradients.

    ``R`` (the pre-windowed block-Toeplitz matrix of ``r``) is never formed. Its Gram is the
    block-Toeplitz matrix ``T`` of the lag correlations ``c(0..p-1)`` minus, per experiment,
    ``W^T W``, where ``W`` holds the ``p - 1`` rows the pre-windowing cuts off after the
    record's end (they involve only its last ``p - 1`` samples). ``T h`` and ``W h`` are
    convolutions of length ``2 p`` by FFT, so an iteration costs ``O(E p log p)``, independent
    of the record length ``N``, and memory is ``O(E p)``. The preconditioner is T. Chan's
    optimal block-circulant approximation of ``T`` (inverted per DFT line), which captures the
    spectrum of ``r`` at the window's resolution; the iteration count is then set by the
    spectral fluctuations and the end-of-record term, about ten for white ``r``. One
    independent recursion per column of ``z`` (vectorised). Stops at a relative residual of
    ``tol`` (default :data:`CG_TOLERANCE`).
    """
    tol = CG_TOLERANCE if tol is None else tol
    max_iter = CG_MAX_ITERATIONS if max_iter is None else max_iter
    p, nr, nz = cz.shape
    try:
        np.linalg.cholesky(c[0])
    except np.linalg.LinAlgError:
        raise IdentificationError(
            "r: the lag-0 covariance of r is singular; r does not excite enough directions"
        ) from None
    m2 = scipy.fft.next_fast_len(2 * p)
    # (T H)[a] = sum_b g[a - b] H[b] with g[d] = c(d)^T, g[-d] = c(d): a circular convolution
    g = np.zeros((m2, nr, nr))
    g[:p] = c.transpose(0, 2, 1)
    g[m2 - p + 1 :] = c[1:][::-1]
    Gf = scipy.fft.rfft(g, axis=0)  # (f, nr, nr)
    # W H = (rho * H)[p-1 : 2p-2], rho the last p-1 samples of each record
    Tf = scipy.fft.rfft(r[:, n - p + 1 :], m2, axis=1).transpose(1, 0, 2)  # (f, E, nr)
    Tfh = Tf.conj().transpose(0, 2, 1)  # (f, nr, E)

    def gram(H):
        Hf = scipy.fft.rfft(H, m2, axis=0).reshape(-1, nr, nz)
        V = scipy.fft.irfft(np.matmul(Tf, Hf), m2, axis=0)  # (m2, E, nz)
        V[: p - 1] = 0.0
        V[2 * p - 2 :] = 0.0
        Vf = scipy.fft.rfft(V, axis=0)
        return scipy.fft.irfft(Gf @ Hf - Tfh @ Vf, m2, axis=0)[:p]

    # T. Chan's circulant: s[d] = ((p - d) g[d] + d g[d - p]) / p, d = 0..p-1
    dd = np.arange(p)[:, None, None]
    s = (p - dd) * g[:p]
    s[1:] += dd[1:] * g[m2 - p + 1 :]
    try:
        Sinv = np.linalg.inv(scipy.fft.rfft(s / p, axis=0))
    except np.linalg.LinAlgError:
        raise IdentificationError(
            "r: its spectrum is singular at some frequency; r does not excite enough directions"
        ) from None

    def prec(X):
        return scipy.fft.irfft(Sinv @ scipy.fft.rfft(X, axis=0), p, axis=0)

    b = cz
    bn = np.sqrt(np.sum(b * b, axis=(0, 1)))
    bn = np.where(bn > 0, bn, 1.0)
    H = np.zeros_like(b)
    res = b.copy()
    zr = prec(res)
    d = zr.copy()
    rz = np.sum(res * zr, axis=(0, 1))
    for it in range(1, max_iter + 1):
        q = gram(d)
        dq = np.sum(d * q, axis=(0, 1))
        alpha = np.where(dq > 0, rz / np.where(dq > 0, dq, 1.0), 0.0)
        H += alpha * d
        res -= alpha * q
        if np.max(np.sqrt(np.sum(res * res, axis=(0, 1))) / bn) < tol:
            return H, it
        zr = prec(res)
        rz_new = np.sum(res * zr, axis=(0, 1))
        beta = np.where(rz > 0, rz_new / np.where(rz > 0, rz, 1.0), 0.0)
        d = zr + beta * d
        rz = rz_new
    return H, max_iter
