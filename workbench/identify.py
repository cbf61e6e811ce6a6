"""Closed-loop subspace identification by orthogonal decomposition (ORT).

The method of Katayama et al. (the paper's Appendix A) in two steps:

1. **Projection onto the exogenous excitation r.** Everything in the measured ``u`` and ``y``
   that is not a (causal, linear, time-invariant) function of ``r`` is noise, including the
   part of the noise that feedback has correlated with ``u``. Projecting ``u`` and ``y`` onto
   ``r`` keeps their *deterministic components* ``u_d = S_u r`` and ``y_d = G u_d``, which obey
   the open-loop plant relation exactly. Two ways are offered:

   * ``"periodic"`` (exact for periodic excitation): average the steady-state periods and keep
     only the DFT lines at which ``r`` is excited; the result is one exactly periodic period
     per experiment.
   * ``"projection"`` (any exogenous ``r``): least-squares projection of ``u`` and ``y`` onto
     the row space of the block-Hankel matrix of the *past* of ``r`` (a long FIR from ``r`` to
     ``[u, y]``), see :func:`project_onto_excitation`. The window must cover the slowest
     closed-loop poles (0.4 s by default); long windows are solved by conjugate gradients
     with FFT products.

2. **Deterministic subspace step** on the projected data: LQ factorisation (a QR of the
   transposed, stacked block-Hankel matrix ``[U_f; U_p; Y_p; Y_f]``), the oblique projection
   with the N4SID, MOESP or CVA weighting (the paper's Table 2), order from the singular
   values (:func:`select_order`), ``A`` and ``C`` from the shift invariance of the extended
   observability matrix, ``B`` and ``D`` (and, for non-periodic data, one transient state per
   experiment) by linear least squares on the data in the frequency domain, where
   ``Y(z_k) = [C (z_k I - A)^-1 B + D] U(z_k) + C (z_k I - A)^-1 z_k (x(0) - x(N))`` holds
   exactly for a finite record (and without the last term for periodic data). The lines are
   weighted: first by the inverse output rms in a +-5 % band around each line (relative
   errors, so the large low-frequency output of the double integrators does not buy a
   spurious feedthrough that swamps the high-frequency response), then, in a second pass, by
   the inverse rms of the first pass's residual in that band (the noise and model mismatch
   actually left on each line, approximately the best linear unbiased weighting).

For periodic data the block-Hankel matrices are built with wrap-around (circulant) columns of
the averaged period, so there is no transient to handle. Several experiments are stacked by
concatenating their Hankel columns; the LQ factor is accumulated one experiment at a time, so
no matrix with all columns is ever formed and nothing with ``N`` columns is pseudo-inverted.

The result is a discrete-time :class:`~workbench.models.StateSpaceModel` with ``dt = 1/fs``;
:meth:`StateSpaceModel.d2c` gives the continuous-time model and :func:`modes_from_poles` a mode
summary.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal, Sequence

import numpy as np
import scipy.fft
import scipy.linalg

from ._checks import names as _names
from .errors import IdentificationError, ModelError
from .models import StateSpaceModel

__all__ = [
    "Identified",
    "identify_ort",
    "identify_open_loop",
    "project_onto_excitation",
    "select_order",
    "modes_from_poles",
    "RIGID_TOLERANCE_HZ",
]

Weighting = Literal["n4sid", "moesp", "cva"]
Method = Literal["auto", "periodic", "projection"]

#: Continuous-time poles with ``|s| < 2 pi RIGID_TOLERANCE_HZ`` are classified as rigid-body.
RIGID_TOLERANCE_HZ = 0.5
#: An identified model's rigid-body tolerance is at least this many times the lowest excited
#: frequency: a double integrator estimated from data that starts at f_lo scatters into pole
#: pairs of a few f_lo (the square-root sensitivity of a Jordan block), which the data cannot
#: tell apart from s = 0.
RIGID_TOLERANCE_LINES = 5.0

_WEIGHTINGS = ("n4sid", "moesp", "cva")
N4SID_TRUNCATION = 3.0
_METHODS = ("auto", "periodic", "projection")
#: FIR projections with at most this many parameters per signal (``past * n_r``) solve the
#: normal equations directly (Cholesky); longer ones by conjugate gradients with FFT products.
DIRECT_FIR_PARAMETERS = 3072
#: Passes of the B, D least squares re-weighted by the inverse residual rms per band (after
#: the first pass weighted by the inverse output rms); see ``_subspace``.
BD_REWEIGHTING_PASSES = 1
#: Default FIR window of the projection method in seconds (see ``identify_ort``'s ``past``).
PAST_SECONDS = 0.4
CG_TOLERANCE = 1e-9
CG_MAX_ITERATIONS = 500


# ---------------------------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Identified:
    """Result of a subspace identification.

    Attributes
    ----------
    model : StateSpaceModel
        Discrete-time model, ``dt = 1/fs``, with the data's signal names.
    singular_values : ndarray
        Singular values of the weighted projection (length ``l * horizon``), largest first.
    order : int
        Model order used (automatic or requested).
    horizon : int
        Number of block rows ``i`` of the past and of the future.
    weighting : str
        ``"n4sid"``, ``"moesp"`` or ``"cva"``.
    method : str
        ``"periodic"``, ``"projection"`` or ``"raw"`` (no projection, open loop).
    order_auto : int
        Order the automatic rule found (reported even if ``order`` was given).
    fit_percent : ndarray, shape (l,)
        ``100 (1 - ||y_d - y_model|| / ||y_d||)`` per output, on the deterministic data the
        model was estimated from.
    seconds : float
        Wall-clock time of the identification.
    diagnostics : dict
        Method details (lines used, periods averaged, FIR length and its tail energy, ...).
    """

    model: StateSpaceModel
    singular_values: np.ndarray
    order: int
    horizon: int
    weighting: str
    method: str
    order_auto: int
    fit_percent: np.ndarray
    seconds: float
    diagnostics: dict = field(default_factory=dict)

    @property
    def rigid_tol_hz(self) -> float:
        """Rigid-body pole tolerance for this estimate (Hz): the larger of
        :data:`RIGID_TOLERANCE_HZ` and :data:`RIGID_TOLERANCE_LINES` times the lowest excited
        frequency of the data (``diagnostics["lowest_excited_hz"]``)."""
        f_lo = float(self.diagnostics.get("lowest_excited_hz", 0.0) or 0.0)
        return max(RIGID_TOLERANCE_HZ, RIGID_TOLERANCE_LINES * f_lo)

    def modes(self, rigid_tol_hz: float | None = None) -> list[dict]:
        """Mode summary of the identified model (see :func:`modes_from_poles`); the rigid
        tolerance defaults to :attr:`rigid_tol_hz`."""
        return modes_from_poles(self.model, self.rigid_tol_hz if rigid_tol_hz is None else rigid_tol_hz)

    def plot(self, ax=None):
        """Singular-value plot (``workbench.plots.identify.singular_values``)."""
        from .plots.identify import singular_values

        return singular_values(self, ax=ax)


# ---------------------------------------------------------------------------------------------
# input checks
# ---------------------------------------------------------------------------------------------
def _signal(data, name: str, required: bool = True) -> np.ndarray | None:
    value = getattr(data, name, None)
    if value is None:
        if required:
            raise IdentificationError(f"{name}: expected an array shaped (n_experiments, n_samples, n), got None")
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise IdentificationError(f"{name}: expected a real numeric array, got {type(value).__name__}") from exc
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3:
        raise IdentificationError(f"{name}: expected shape (n_experiments, n_samples, n), got {arr.shape}")
    if arr.size == 0:
        raise IdentificationError(f"{name}: expected a non-empty array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise IdentificationError(f"{name}: expected finite values, found {bad} NaN/Inf entries")
    return arr


def _read(data, need_r: bool = True):
    fs = getattr(data, "fs", None)
    try:
        fs = float(fs)
    except (TypeError, ValueError):
        raise IdentificationError(f"fs: expected a sample rate > 0 Hz, got {fs!r}") from None
    if not (np.isfinite(fs) and fs > 0):
        raise IdentificationError(f"fs: expected a sample rate > 0 Hz, got {fs}")
    u = _signal(data, "u")
    y = _signal(data, "y")
    r = _signal(data, "r", required=False)
    if need_r and r is None:
        raise IdentificationError("r: the orthogonal-decomposition method needs the exogenous excitation r")
    shapes = {"u": u.shape, "y": y.shape, **({"r": r.shape} if r is not None else {})}
    if len({s[:2] for s in shapes.values()}) != 1:
        raise IdentificationError(
            "r, u, y: expected the same (n_experiments, n_samples), got " + ", ".join(f"{k} {v}" for k, v in shapes.items())
        )
    period = int(getattr(data, "period", 0) or 0)
    if period < 0:
        raise IdentificationError(f"period: expected 0 (not periodic) or a positive number of samples, got {period}")
    m, l = u.shape[2], y.shape[2]
    in_names = _names(getattr(data, "input_names", None), m, "u", "input_names", IdentificationError)
    out_names = _names(getattr(data, "output_names", None), l, "y", "output_names", IdentificationError)
    return fs, r, u, y, period, in_names, out_names


def _check_excitation(r: np.ndarray, m: int) -> None:
    """Raise unless the mean-free excitation spans at least ``m`` directions."""
    rc = r - r.mean(axis=1, keepdims=True)
    flat = rc.reshape(-1, rc.shape[2])
    scale = np.max(np.abs(r)) if r.size else 0.0
    if scale == 0.0:
        raise IdentificationError("r: the excitation is identically zero; nothing excites the loop")
    gram = flat.T @ flat
    ev = np.clip(np.linalg.eigvalsh(gram), 0.0, None)[::-1]
    if ev[0] <= (1e-12 * scale) ** 2 * flat.shape[0]:
        raise IdentificationError("r: the excitation is constant in every experiment (no variation to project onto)")
    rank = int(np.sum(ev > 1e-10 * ev[0]))
    if rank < m:
        raise IdentificationError(
            f"r: the excitation spans only {rank} independent direction(s) across the {r.shape[0]} "
            f"experiment(s) and {r.shape[2]} channel(s); identifying a model with {m} inputs needs at least {m}"
        )


def _choice(value, allowed, name):
    if value not in allowed:
        raise IdentificationError(f"{name}: expected one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def _check_int(value, name, low):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise IdentificationError(f"{name}: expected an integer >= {low}, got {value!r}")
    return int(value)


# ---------------------------------------------------------------------------------------------
# step 1: projection onto r
# ---------------------------------------------------------------------------------------------
def _is_periodic(r: np.ndarray, period: int) -> bool:
    n = r.shape[1]
    if period <= 0 or n < 2 * period:
        return False
    k = n // period
    blocks = r[:, : k * period].reshape(r.shape[0], k, period, r.shape[2])
    scale = max(np.max(np.abs(r)), 1e-300)
    return bool(np.max(np.abs(blocks - blocks[:, :1])) <= 1e-9 * scale)


def _project_periodic(r, u, y, period, transient_periods):
    """Period average over the steady-state periods, keeping only the excited DFT lines."""
    E, n, _ = r.shape
    n_per = n // period
    if transient_periods is None:
        transient_periods = 1
    if n_per - transient_periods < 1:
        raise IdentificationError(
            f"transient_periods: expected fewer than the {n_per} complete period(s) in the data, got {transient_periods}"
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
    return ud, yd, lines, Uk, Yk, info


def project_onto_excitation(r, z, past: int, *, ridge: float = 1e-10) -> tuple[np.ndarray, dict]:
    """Least-squares projection of signals ``z`` onto the past of the excitation ``r``.

    Finds the FIR ``h_0..h_{p-1}`` minimising ``sum_t |z(t) - sum_a h_a r(t-a)|^2`` over all
    experiments (one common filter; ``r`` before the record start taken as zero), i.e. the
    projection of ``z`` onto the row space of the block-Hankel matrix of the past ``p`` samples
    of ``r``. Up to :data:`DIRECT_FIR_PARAMETERS` parameters (``p n_r``) the normal equations
    are formed exactly (block-Toeplitz correlations from FFTs with the end-of-record
    corrections) and solved by Cholesky; longer windows are solved by preconditioned
    conjugate gradients whose products with the Gram matrix are FFT convolutions (memory and
    time per iteration ``O(N log N)``, independent of ``p^2``; the iteration count is in
    ``info["cg_iterations"]``). The Gram matrix of an exciting ``r`` is well conditioned.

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
    nz = z.shape[2]
    p = int(past)
    nfft = scipy.fft.next_fast_len(n + p)
    Rf = scipy.fft.rfft(r, nfft, axis=1)
    Zf = scipy.fft.rfft(z, nfft, axis=1)
    # c(d)[i, j] = sum_t r_i(t) r_j(t - d), summed over experiments, d = 0..p-1
    c = scipy.fft.irfft(np.einsum("efi,efj->fij", Rf, Rf.conj()), nfft, axis=0)[:p]
    # cross terms cz(a)[i, j] = sum_t r_i(t - a) z_j(t)
    cz = scipy.fft.irfft(np.einsum("efj,efi->fij", Zf, Rf.conj()), nfft, axis=0)[:p]
    if p * nr <= DIRECT_FIR_PARAMETERS:
        h = _fir_direct(r, c, cz, ridge)
        iters = 0
    else:
        h, iters = _fir_cg(Rf, c[0], cz, n, nfft)
    Hf = scipy.fft.rfft(h, nfft, axis=0)
    zh = scipy.fft.irfft(np.einsum("efi,fij->efj", Rf, Hf), nfft, axis=1)[:, :n]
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


def _fir_cg(Rf, c0, cz, n, nfft, tol=CG_TOLERANCE, max_iter=CG_MAX_ITERATIONS):
    """FIR normal equations ``R^T R h = R^T z`` by preconditioned conjugate gradients.

    ``R`` (the pre-windowed block-Toeplitz matrix of ``r``) is never formed: ``R h`` is a
    causal convolution and ``R^T v`` a correlation, both by FFT, so memory and time per
    iteration grow like ``N log N`` and not with ``p^2``. The preconditioner is the inverse of
    the Gram's diagonal block (the lag-0 covariance of ``r``), which whitens the channels; for
    an excitation whose spectrum is roughly flat the Gram is then close to a multiple of the
    identity and a few tens of iterations suffice. One independent recursion per column of
    ``z`` (vectorised).
    """
    p, nr, nz = cz.shape
    try:
        Pc = np.linalg.inv(np.linalg.cholesky(c0))
    except np.linalg.LinAlgError:
        raise IdentificationError(
            "r: the lag-0 covariance of r is singular; r does not excite enough directions"
        ) from None
    Pinv = Pc.T @ Pc  # c0^-1
    Rfc = Rf.conj()

    def gram(H):
        Hf = scipy.fft.rfft(H, nfft, axis=0)
        V = scipy.fft.irfft(np.einsum("efi,fij->efj", Rf, Hf), nfft, axis=1)
        V[:, n:] = 0.0
        Vf = scipy.fft.rfft(V, nfft, axis=1)
        return scipy.fft.irfft(np.einsum("efj,efi->fij", Vf, Rfc), nfft, axis=0)[:p]

    def prec(X):
        return np.einsum("ik,akj->aij", Pinv, X)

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


# ---------------------------------------------------------------------------------------------
# step 2: deterministic subspace step
# ---------------------------------------------------------------------------------------------
def _block_hankel(x: np.ndarray, rows: int, circulant: bool) -> np.ndarray:
    """Block-Hankel matrix of ``x`` (T, c): ``rows`` block rows, rows ordered (block, channel)."""
    if circulant:
        x = np.concatenate([x, x[: rows - 1]], axis=0)
    w = np.lib.stride_tricks.sliding_window_view(x, rows, axis=0)  # (cols, c, rows)
    return np.ascontiguousarray(w.transpose(2, 1, 0).reshape(rows * x.shape[1], -1))


def _lq(ud: Sequence[np.ndarray], yd: Sequence[np.ndarray], i: int, circulant: bool, progress: bool) -> np.ndarray:
    """Lower-triangular L of ``[U_f; U_p; Y_p; Y_f] = L Q^T``, experiments' columns stacked.

    Computed by CholeskyQR2 (two Cholesky-QR passes over the Hankel blocks, as accurate as a
    Householder QR while the matrix condition number is below ~1e7, and BLAS-3 fast), with a
    fall-back to an incremental Householder QR when the Hankel matrix is closer to rank
    deficient (noise-free data).
    """
    it = range(len(ud))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="identify: LQ", unit="exp", leave=False)
    Hs = []
    for e in it:
        Hu = _block_hankel(ud[e], 2 * i, circulant)
        Hy = _block_hankel(yd[e], 2 * i, circulant)
        mi, li = Hu.shape[0] // 2, Hy.shape[0] // 2
        Hs.append(np.vstack([Hu[mi:], Hu[:mi], Hy[:li], Hy[li:]]))
    rows = Hs[0].shape[0]
    try:
        R = None
        for _pass in range(2):
            G = np.zeros((rows, rows))
            for H in Hs:
                Q = H if R is None else scipy.linalg.solve_triangular(R, H, trans="T", check_finite=False)
                G += Q @ Q.T
            Rk = scipy.linalg.cholesky(G, lower=False, check_finite=False)
            d = np.abs(np.diag(Rk))
            if R is None and d.min() < 1e-7 * d.max():
                raise np.linalg.LinAlgError("Hankel matrix too ill-conditioned for Cholesky-QR")
            R = Rk if R is None else Rk @ R
        return R.T
    except np.linalg.LinAlgError:
        pass
    Rfac = None
    for H in Hs:
        chunk = max(1000, 2 * rows)
        for j0 in range(0, H.shape[1], chunk):
            M = H[:, j0 : j0 + chunk].T
            if Rfac is not None:
                M = np.vstack([Rfac, M])
            Rfac = np.linalg.qr(M, mode="r")[:rows]
    if Rfac.shape[0] < rows:
        Rfac = np.vstack([Rfac, np.zeros((rows - Rfac.shape[0], rows))])
    return Rfac.T


def _weighted_svd(L: np.ndarray, m: int, l: int, i: int, weighting: str):
    mi, pi, li = m * i, (m + l) * i, l * i
    L21, L22 = L[mi : mi + pi, :mi], L[mi : mi + pi, mi : mi + pi]
    L32, L33 = L[mi + pi :, mi : mi + pi], L[mi + pi :, mi + pi :]
    if weighting == "n4sid":
        # Pseudo-inverse of L22 truncated at the noise level of the data (the largest
        # singular value of L33, what is left of Y_f after regressing on everything).
        # Directions of the past that are pure noise would otherwise enter the oblique
        # projection multiplied by their (large) correlation with U_f: the projected noise
        # is band-limited, so past and future noise are correlated and the ratio of two
        # noise terms is not small.
        Uu, sv, Vt = np.linalg.svd(L22)
        noise = np.linalg.norm(L33, 2) if L33.size else 0.0
        keep = sv > max(1e-10 * sv[0], N4SID_TRUNCATION * noise)
        L22p = (Vt[keep].T / sv[keep]) @ Uu[:, keep].T
        M = L32 @ L22p @ np.hstack([L21, L22])
        W1inv = None
    else:
        # MOESP and CVA: W2 = projector onto the orthogonal complement of U_f, so the
        # weighted projection is L32 (times an orthogonal factor).
        M = L32
        W1inv = None
        if weighting == "cva":
            Phi = L32 @ L32.T + L33 @ L33.T
            Phi = 0.5 * (Phi + Phi.T)
            ev, V = np.linalg.eigh(Phi)
            ev = np.maximum(ev, 0.0) + 1e-8 * max(ev.max(), 1e-300)
            W1 = (V / np.sqrt(ev)) @ V.T
            W1inv = (V * np.sqrt(ev)) @ V.T
            M = W1 @ M
    Us, s, _ = np.linalg.svd(M, full_matrices=False)
    return Us, s, W1inv


def select_order(singular_values, max_order: int | None = None) -> int:
    """Automatic model order from the singular values of the weighted projection.

    Rule: the noise floor is the median of ``log10(s)`` over the lower half of the values;
    only values more than a decade above it count as signal. Among the gaps
    ``log10(s_k / s_{k+1})`` of those values, the order is the *last* one that is at least
    half as large (in decades) as the largest gap. Taking the last large gap rather than the
    largest keeps weak modes that sit well above the noise floor but far below the dominant
    values (the flexible modes below the rigid-body ones of a motion stage).

    Parameters
    ----------
    singular_values : array_like
        Singular values, largest first.
    max_order : int, optional
        Upper bound on the order (default: half the number of values).

    Returns
    -------
    int
        The order (at least 1).
    """
    s = np.asarray(singular_values, float)
    s = s[s > 0]
    if s.size < 2:
        return int(s.size)
    ls = np.log10(s)
    kmax = s.size // 2 if max_order is None else min(int(max_order), s.size - 1)
    floor = float(np.median(ls[s.size // 2 :]))
    gaps = ls[:-1] - ls[1:]  # gaps[k-1] = log s_k - log s_{k+1}
    cand = np.arange(1, kmax + 1)
    cand = cand[ls[cand - 1] > floor + 1.0]
    if cand.size == 0:
        return 1
    g = gaps[cand - 1]
    big = cand[g >= 0.5 * g.max()]
    return int(big.max())


def _ac_from_gamma(Gam: np.ndarray, l: int):
    C = Gam[:l]
    A = np.linalg.lstsq(Gam[:-l], Gam[l:], rcond=None)[0]
    return A, C


def _line_weights(z: np.ndarray, Y: np.ndarray | None, rel_band: float = 0.05, power=None) -> np.ndarray:
    """Per-line weights ``1 / rms |Y|`` with the rms smoothed over a relative band.

    The frequency-domain least squares of ``B``, ``D`` then minimises the *relative* output
    error, line by line. Unweighted, a double-integrator plant's output is dominated by its
    lowest lines (``|G| ~ 1/f^2``): small low-frequency mismatches (the finite projection
    window, the rigid-pole scatter) then buy a large feedthrough ``D`` that swamps the
    high-frequency response. The rms is over experiments and outputs, averaged over the lines
    within ``+-rel_band`` of each line's frequency (so an unexcited or noisy line does not get
    an extreme weight).
    """
    f = np.abs(np.angle(z))
    pw = np.mean(np.abs(Y) ** 2, axis=(0, 2)) if power is None else power
    order = np.argsort(f)
    fs_, ps = f[order], pw[order]
    cs = np.concatenate([[0.0], np.cumsum(ps)])
    lo = np.searchsorted(fs_, fs_ * (1 - rel_band), side="left")
    hi = np.searchsorted(fs_, fs_ * (1 + rel_band), side="right")
    hi = np.maximum(hi, lo + 1)
    sm = np.empty_like(pw)
    sm[order] = (cs[hi] - cs[lo]) / (hi - lo)
    sm = np.maximum(sm, 1e-30 * max(sm.max(), 1e-300))
    return 1.0 / np.sqrt(sm)


def _bd_least_squares(A, C, z, U, Y, w, n_exp_transient: int, feedthrough: bool, chunk: int = 512):
    """Solve ``Y = (C (zI-A)^-1 B + D) U + C (zI-A)^-1 z x_e`` for B, D (and x_e).

    ``z`` (K,), ``U`` (E, K, m), ``Y`` (E, K, l), ``w`` (K,) line weights; with
    ``n_exp_transient`` one transient state per experiment is estimated as well. The normal
    equations are accumulated from their Kronecker structure, one matrix product per block
    of lines: with ``M_k = w_k C (z_k I - A)^-1`` and the input cross-spectrum
    ``S_k = sum_e conj(U_ek) U_ek^T``, the ``B``-``B`` block is ``sum_k S_k (x) M_k^H M_k``
    and so on, so the cost per line is ``m^2 n^2`` rather than ``E l (n m + l m + E n)^2``
    for a QR of the stacked rows. The equilibrated system is solved by Cholesky
    (least squares if it is singular).
    """
    n, l = A.shape[0], C.shape[0]
    E, _, m = U.shape
    nb, nd = n * m, (l * m if feedthrough else 0)
    nx = E * n if n_exp_transient else 0
    N = np.zeros((nb + nd + nx, nb + nd + nx))
    b = np.zeros(nb + nd + nx)
    I = np.eye(n)
    for k0 in range(0, z.size, chunk):
        zk, wk = z[k0 : k0 + chunk], w[k0 : k0 + chunk]
        Uc, Yw = U[:, k0 : k0 + chunk], Y[:, k0 : k0 + chunk] * wk[None, :, None]
        K = zk.size
        Mw = C[None] @ np.linalg.solve(zk[:, None, None] * I[None] - A[None], np.broadcast_to(I, (K, n, n)))
        Mw *= wk[:, None, None]  # (K, l, n)
        Mh = Mw.conj()
        MhM = np.einsum("koi,koj->kij", Mh, Mw).reshape(K, n * n)
        Uh = Uc.conj()
        S = np.einsum("eka,ekb->kab", Uh, Uc).reshape(K, m * m)
        # B-B: [(a,i),(b,j)] = sum_k S_ab M^H M_ij
        N[:nb, :nb] += (S.T @ MhM).real.reshape(m, m, n, n).transpose(0, 2, 1, 3).reshape(nb, nb)
        b[:nb] += np.einsum("eka,koi,eko->ai", Uh, Mh, Yw).real.reshape(nb)
        if feedthrough:
            # B-D: [(a,i),(b,o)] = sum_k S_ab w conj(M_oi);  D-D: sum_k S_ab w^2 delta_op
            BD = (S.T @ (Mh * wk[:, None, None]).reshape(K, l * n)).real.reshape(m, m, l, n)
            N[:nb, nb : nb + nd] += BD.transpose(0, 3, 1, 2).reshape(nb, nd)
            DD = (S.T @ wk**2).real.reshape(m, m)
            N[nb : nb + nd, nb : nb + nd] += np.kron(DD, np.eye(l))
            b[nb : nb + nd] += np.einsum("eka,k,eko->ao", Uh, wk, Yw).real.reshape(nd)
        if nx:
            o = nb + nd
            XX = MhM.sum(axis=0).real.reshape(n, n)  # |z| = 1
            for e in range(E):
                sl = slice(o + e * n, o + (e + 1) * n)
                Uz = Uh[e] * zk[:, None]  # (K, m)
                N[:nb, sl] += (Uz.T @ MhM).real.reshape(m, n, n).reshape(nb, n)
                if feedthrough:
                    N[nb : nb + nd, sl] += ((Uz * wk[:, None]).T @ Mw.reshape(K, l * n)).real.reshape(nd, n)
                N[sl, sl] += XX
            b[o:] += np.einsum("k,koj,eko->ej", zk.conj(), Mh, Yw).real.reshape(nx)
    N = np.triu(N) + np.triu(N, 1).T
    d = np.sqrt(np.maximum(np.diag(N), 1e-300))
    Ns = N / d[:, None] / d[None, :]
    try:
        theta = scipy.linalg.cho_solve(scipy.linalg.cho_factor(Ns, check_finite=False), b / d, check_finite=False) / d
    except np.linalg.LinAlgError:
        theta = scipy.linalg.lstsq(Ns, b / d)[0] / d
    B = theta[:nb].reshape(m, n).T
    D = theta[nb : nb + nd].reshape(m, l).T if feedthrough else np.zeros((l, m))
    X = theta[nb + nd :].reshape(E, n) if nx else None
    return B, D, X


def _freq_data(ud, yd, periodic_lines=None, Uk=None, Yk=None, period=None):
    """Frequency-domain data ``(z, U, Y)`` for the B, D least squares.

    Periodic data: the excited lines. Otherwise every DFT line of the records except DC
    (``z = 1``, where the rigid-body poles make the transient term unbounded and the
    mean-free excitation carries nothing).
    """
    if periodic_lines is not None:
        return np.exp(2j * np.pi * periodic_lines / period), Uk, Yk
    n = ud.shape[1]
    U = np.fft.rfft(ud, axis=1)[:, 1:]
    Y = np.fft.rfft(yd, axis=1)[:, 1:]
    k = np.arange(1, U.shape[1] + 1)
    return np.exp(2j * np.pi * k / n), U, Y


def _residuals(A, B, C, D, X, z, U, Y, chunk: int = 256):
    """Per-line residual power ``mean_{e,o} |Y - Y_model|^2`` (K,) and the fit per output (%)."""
    n = A.shape[0]
    num = 0.0
    den = 0.0
    pw = np.empty(z.size)
    for k0 in range(0, z.size, chunk):
        zk, Uc, Yc = z[k0 : k0 + chunk], U[:, k0 : k0 + chunk], Y[:, k0 : k0 + chunk]
        Mk = C[None] @ np.linalg.solve(zk[:, None, None] * np.eye(n)[None] - A[None], np.broadcast_to(np.eye(n), (zk.size, n, n)))
        G = Mk @ B[None] + D[None]
        Yh = np.einsum("kij,ekj->eki", G, Uc)
        if X is not None:
            Yh = Yh + np.einsum("kis,es->eki", Mk * zk[:, None, None], X)
        r2 = np.abs(Yc - Yh) ** 2
        pw[k0 : k0 + chunk] = r2.mean(axis=(0, 2))
        num = num + np.sum(r2, axis=(0, 1))
        den = den + np.sum(np.abs(Yc) ** 2, axis=(0, 1))
    return pw, 100.0 * (1.0 - np.sqrt(num / np.maximum(den, 1e-300)))


def _subspace(ud, yd, fs, i, order, max_order, weighting, circulant, freq, feedthrough, progress, names):
    """Deterministic subspace step on (scaled) data; returns the model and diagnostics."""
    E = len(ud)
    m, l = ud[0].shape[1], yd[0].shape[1]
    su = np.sqrt(np.mean([np.mean(x**2, axis=0) for x in ud], axis=0))
    sy = np.sqrt(np.mean([np.mean(x**2, axis=0) for x in yd], axis=0))
    for nm, s, lab in ((names[0], su, "u"), (names[1], sy, "y")):
        dead = [nm[j] for j in np.flatnonzero(s <= 0)]
        if dead:
            raise IdentificationError(f"{lab}: the deterministic part of channel(s) {dead} is zero; r does not reach them")
    uds = [x / su for x in ud]
    yds = [x / sy for x in yd]
    L = _lq(uds, yds, i, circulant, progress)
    Us, s, W1inv = _weighted_svd(L, m, l, i, weighting)
    # CVA values are canonical correlations (<= 1); rank them by the signal-to-noise ratio
    # rho / sqrt(1 - rho^2) of the canonical variates, where a gap is visible.
    s_rank = s / np.sqrt(np.maximum(1.0 - np.minimum(s, 1.0) ** 2, 1e-30)) if weighting == "cva" else s
    n_auto = select_order(s_rank, max_order=l * (i - 1) if max_order is None else max_order)
    n_max = l * (i - 1)
    supported = int(np.sum(s > s[0] * 1e-12 * s.size))
    n = n_auto if order is None else order
    if n > n_max:
        raise IdentificationError(
            f"order: expected at most l (horizon - 1) = {n_max} for horizon {i}, got {n}; increase horizon"
        )
    if n > supported:
        raise IdentificationError(
            f"order: the data support at most {supported} states (singular values above numerical zero), got {n}"
        )
    Gam = Us[:, :n] * np.sqrt(s[:n])
    if W1inv is not None:
        Gam = W1inv @ Gam
    A, Cs = _ac_from_gamma(Gam, l)
    # B, D by least squares in the frequency domain on the scaled data
    z, Uf, Yf = freq(su, sy)
    w = _line_weights(z, Yf)
    B, D, X = _bd_least_squares(A, Cs, z, Uf, Yf, w, 0 if circulant else E, feedthrough)
    pw, fit = _residuals(A, B, Cs, D, X, z, Uf, Yf)
    for _ in range(BD_REWEIGHTING_PASSES):
        w = _line_weights(z, None, power=pw)
        B, D, X = _bd_least_squares(A, Cs, z, Uf, Yf, w, 0 if circulant else E, feedthrough)
        pw, fit = _residuals(A, B, Cs, D, X, z, Uf, Yf)
    model = StateSpaceModel(A, B / su[None, :], Cs * sy[:, None], sy[:, None] * D / su[None, :], 1.0 / fs,
                            input_names=names[0], output_names=names[1])
    return model, s, n, n_auto, fit


def _default_horizon(l: int) -> int:
    return max(8, int(np.ceil(96 / l)))


# ---------------------------------------------------------------------------------------------
# public entry points
# ---------------------------------------------------------------------------------------------
def identify_ort(
    data,
    order: int | None = None,
    *,
    weighting: Weighting = "moesp",
    horizon: int | None = None,
    method: Method = "auto",
    transient_periods: int | None = None,
    past: int | None = None,
    max_order: int | None = None,
    feedthrough: bool = True,
    progress: bool = False,
) -> Identified:
    """Closed-loop subspace identification by orthogonal decomposition.

    Parameters
    ----------
    data : Dataset
        Any object with ``fs`` (Hz), ``r``, ``u``, ``y`` shaped ``(n_exp, n_samples, n)``,
        ``period`` (samples, 0 if not periodic) and optionally ``input_names`` and
        ``output_names`` (a :class:`workbench.data.Dataset`).
    order : int, optional
        Model order; default: automatic (:func:`select_order`).
    weighting : {"moesp", "n4sid", "cva"}
        Subspace weighting (the paper's Table 2). MOESP is the default: it uses ``L32``
        directly, while N4SID's oblique projection needs ``L22^-1`` (truncated at the noise
        level here) and CVA's canonical correlations of the band-limited residual noise are
        close to one; both are more sensitive to the coloured noise left after projection.
    horizon : int, optional
        Block rows ``i`` of past and future; default ``max(8, ceil(96 / l))`` (16 for six
        outputs, so ``l i = 96`` is several times the expected order).
    method : {"auto", "periodic", "projection"}
        ``"periodic"`` needs an exactly periodic ``r`` with at least two periods;
        ``"auto"`` uses it when possible and ``"projection"`` otherwise.
    transient_periods : int, optional
        Leading periods discarded by the periodic method (default: the dataset's
        ``metadata["transient_periods"]`` if present, else 1).
    past : int, optional
        FIR length of the projection method in samples. Default ``round(PAST_SECONDS * fs)``
        (0.4 s), at most an eighth of the record. The window must cover the slowest
        closed-loop dynamics, not only the lightly damped modes: the 30 Hz baseline loop has
        poles near 3.5 Hz (``|z| = 0.9978`` at 10 kHz, time constant 45 ms), whose tail a
        0.1 s window truncates at 10 % of its amplitude; the double integrators then turn
        that mismatch between the projected ``u`` and ``y`` into FRF errors at every
        frequency. 0.4 s is 9 such time constants (``exp(-9) ~ 1e-4``) and 20 of a 900 Hz
        mode with 0.9 % damping. ``diagnostics["fir_tail"]`` reports whether the taps have
        decayed. Long windows are solved by conjugate gradients with FFT products (no
        ``p n_r``-square matrix is formed).
    max_order : int, optional
        Upper bound for the automatic order.
    feedthrough : bool
        Estimate ``D`` (default) or fix it to zero.
    progress : bool
        Show a progress bar (tqdm).

    Returns
    -------
    Identified

    Raises
    ------
    IdentificationError
        Missing or non-exciting ``r``, NaN/Inf data, data too short for the horizon, an
        order the data cannot support, or invalid options.
    """
    t0 = time.perf_counter()
    weighting = _choice(weighting, _WEIGHTINGS, "weighting")
    method = _choice(method, _METHODS, "method")
    order = _check_int(order, "order", 1)
    horizon = _check_int(horizon, "horizon", 2)
    transient_periods = _check_int(transient_periods, "transient_periods", 0)
    past = _check_int(past, "past", 1)
    max_order = _check_int(max_order, "max_order", 1)
    fs, r, u, y, period, in_names, out_names = _read(data, need_r=True)
    E, n_samp, m = u.shape
    l = y.shape[2]
    _check_excitation(r, m)
    i = _default_horizon(l) if horizon is None else horizon
    periodic = _is_periodic(r, period)
    if method == "periodic" and not periodic:
        raise IdentificationError(
            f"method: 'periodic' needs r exactly periodic with period > 0 and at least two periods; "
            f"got period {period} and {n_samp} samples"
            + ("" if period <= 0 or n_samp < 2 * period else " (r differs between periods)")
        )
    use_periodic = method == "periodic" or (method == "auto" and periodic)
    diag: dict[str, Any] = {"n_experiments": E, "fs": fs}
    if use_periodic:
        if period < 2 * (2 * i):
            raise IdentificationError(
                f"horizon: a period of {period} samples is too short for horizon {i} (needs period >= {4 * i})"
            )
        if E * period < 2 * 2 * i * (m + l):
            raise IdentificationError(
                f"horizon: {E} period(s) of {period} samples give fewer Hankel columns than twice the "
                f"{2 * i * (m + l)} rows needed by horizon {i}"
            )
        if transient_periods is None:
            meta = getattr(data, "metadata", None) or {}
            tp = meta.get("transient_periods") if isinstance(meta, dict) else None
            if isinstance(tp, (int, np.integer)) and 0 <= tp < n_samp // period:
                transient_periods = int(tp)
        ud, yd, lines, Uk, Yk, info = _project_periodic(r, u, y, period, transient_periods)
        diag.update(info)
        diag["lowest_excited_hz"] = lines[0] * fs / period

        def freq(su, sy):
            return _freq_data(None, None, lines, Uk / su, Yk / sy, period)

        model, s, n, n_auto, fit = _subspace(list(ud), list(yd), fs, i, order, max_order, weighting, True, freq,
                                             feedthrough, progress, (in_names, out_names))
        used = "periodic"
    else:
        p = int(round(PAST_SECONDS * fs)) if past is None else past
        p = max(1, min(p, n_samp // 8)) if past is None else p
        if 2 * p >= n_samp:
            raise IdentificationError(f"past: expected fewer than half the {n_samp} samples per experiment, got {p}")
        cols = n_samp - p - 2 * i + 1
        if cols < 1 or E * cols < 2 * 2 * i * (m + l):
            raise IdentificationError(
                f"horizon: {E} record(s) of {n_samp} samples (minus the {p}-sample projection window) are too "
                f"short for horizon {i}: need at least {2 * 2 * i * (m + l)} Hankel columns, got {max(E * cols, 0)}"
            )
        rc = r - r.mean(axis=1, keepdims=True)
        zh, info = project_onto_excitation(rc, np.concatenate([u, y], axis=2), p)
        diag.update(info)
        diag["lowest_excited_hz"] = fs / n_samp  # resolution of one record
        ud, yd = zh[:, p:, :m], zh[:, p:, m:]

        def freq(su, sy):
            return _freq_data(ud / su, yd / sy)

        model, s, n, n_auto, fit = _subspace(list(ud), list(yd), fs, i, order, max_order, weighting, False, freq,
                                             feedthrough, progress, (in_names, out_names))
        used = "projection"
    return Identified(model, s, n, i, weighting, used, n_auto, fit, time.perf_counter() - t0, diag)


def identify_open_loop(
    data,
    order: int | None = None,
    *,
    weighting: Weighting = "moesp",
    horizon: int | None = None,
    experiments: Sequence[int] | None = None,
    max_order: int | None = None,
    feedthrough: bool = True,
) -> Identified:
    """Open-loop subspace identification on the raw ``u``, ``y`` (no projection onto r).

    The same deterministic subspace step as :func:`identify_ort`, applied directly to the
    measured signals. On closed-loop data the noise that feedback feeds into ``u`` biases
    it; it exists as a reference to show what the projection removes.

    Parameters
    ----------
    data : Dataset
        As for :func:`identify_ort` (``r`` not needed).
    order, weighting, horizon, max_order, feedthrough
        As for :func:`identify_ort`.
    experiments : sequence of int, optional
        Experiments to use (default all).
    """
    t0 = time.perf_counter()
    weighting = _choice(weighting, _WEIGHTINGS, "weighting")
    order = _check_int(order, "order", 1)
    horizon = _check_int(horizon, "horizon", 2)
    max_order = _check_int(max_order, "max_order", 1)
    fs, _, u, y, _, in_names, out_names = _read(data, need_r=False)
    if experiments is not None:
        idx = np.asarray(list(experiments), int)
        if idx.size == 0 or np.any(idx < 0) or np.any(idx >= u.shape[0]):
            raise IdentificationError(f"experiments: expected indices in 0..{u.shape[0] - 1}, got {idx.tolist()}")
        u, y = u[idx], y[idx]
    E, n_samp, m = u.shape
    l = y.shape[2]
    i = _default_horizon(l) if horizon is None else horizon
    cols = n_samp - 2 * i + 1
    if cols < 1 or E * cols < 2 * 2 * i * (m + l):
        raise IdentificationError(f"horizon: {E} record(s) of {n_samp} samples are too short for horizon {i}")
    ud = u - u.mean(axis=1, keepdims=True)
    yd = y - y.mean(axis=1, keepdims=True)

    def freq(su, sy):
        return _freq_data(ud / su, yd / sy)

    model, s, n, n_auto, fit = _subspace(list(ud), list(yd), fs, i, order, max_order, weighting, False, freq,
                                         feedthrough, False, (in_names, out_names))
    return Identified(model, s, n, i, weighting, "raw", n_auto, fit, time.perf_counter() - t0, {"n_experiments": E})


def modes_from_poles(model: StateSpaceModel, rigid_tol_hz: float = RIGID_TOLERANCE_HZ) -> list[dict]:
    """Mode summary from the continuous-time poles.

    Discrete models are converted with the exact inverse ZOH map ``s = ln(z) / dt`` applied to
    the poles. A pole with ``|s| < 2 pi rigid_tol_hz`` (default 0.5 Hz) is *rigid*; rigid poles
    are reported in pairs (a double integrator per rigid-body mode) with ``frequency_hz`` the
    geometric mean ``sqrt(|s1 s2|) / 2 pi`` and ``damping_ratio`` None. Each remaining complex
    pair is one *flexible* mode, ``frequency_hz = |s| / 2 pi`` and ``damping_ratio = -Re(s)/|s|``;
    each remaining real pole is a *real* mode with ``frequency_hz = |s| / 2 pi`` and
    ``damping_ratio = +1`` (stable) or ``-1`` (unstable). Sorted by kind (rigid first), then
    frequency.

    Parameters
    ----------
    model : StateSpaceModel
        Discrete or continuous model.
    rigid_tol_hz : float
        Rigid-body tolerance in Hz.

    Returns
    -------
    list of dict
        ``{"kind", "frequency_hz", "damping_ratio"}`` per mode.
    """
    if not isinstance(model, StateSpaceModel):
        raise ModelError(f"model: expected a StateSpaceModel, got {type(model).__name__}")
    if not rigid_tol_hz >= 0:
        raise ModelError(f"rigid_tol_hz: expected a tolerance >= 0 Hz, got {rigid_tol_hz}")
    p = model.poles().astype(complex)
    if model.is_discrete:
        if np.any(p == 0):
            raise ModelError("model: a pole at z = 0 has no continuous-time equivalent")
        p = np.log(p) / model.dt
    tol = 2 * np.pi * rigid_tol_hz
    rigid = p[np.abs(p) < tol]
    rest = p[np.abs(p) >= tol]
    out: list[dict] = []
    rigid = sorted(rigid, key=lambda s: (abs(s), s.imag))
    for k in range(0, len(rigid), 2):
        pair = rigid[k : k + 2]
        w = float(np.sqrt(np.abs(np.prod(pair)))) if len(pair) == 2 else float(abs(pair[0]))
        out.append({"kind": "rigid", "frequency_hz": w / (2 * np.pi), "damping_ratio": None})
    flex = rest[rest.imag > 1e-9 * np.abs(rest)]
    real = rest[np.abs(rest.imag) <= 1e-9 * np.abs(rest)]
    modes = [{"kind": "flexible", "frequency_hz": float(abs(s)) / (2 * np.pi), "damping_ratio": float(-s.real / abs(s))}
             for s in flex]
    modes += [{"kind": "real", "frequency_hz": float(abs(s)) / (2 * np.pi), "damping_ratio": 1.0 if s.real < 0 else -1.0}
              for s in real]
    out += sorted(modes, key=lambda d: (d["kind"] != "flexible", d["frequency_hz"]))
    return out
