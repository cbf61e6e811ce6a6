"""Step 2 of the ORT method: the deterministic subspace step (LQ, weighted SVD, A and C from the
shift invariance, B and D by weighted least squares in the frequency domain)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.linalg

from ..errors import IdentificationError
from ..models import StateSpaceModel

__all__ = ["DeterministicData", "ExcitedLines", "SubspaceFit", "SubspaceSVD", "OrderEstimate", "subspace_step",
           "subspace_svd", "model_of_order", "unstable_poles", "default_horizon", "select_order",
           "simulation_vaf", "simulation_residual", "forced_and_free_response",
           "N4SID_TRUNCATION", "BD_REWEIGHTING_PASSES", "BD_WEIGHT_LINES", "GRAM_MIN_DIAGONAL_RATIO",
           "RESOLVENT_EIG_MAX_CONDITION"]

N4SID_TRUNCATION = 3.0
#: Passes of the B, D least squares re-weighted by the inverse residual rms per band (after
#: the first pass weighted by the inverse output rms); see ``_estimate_bd``.
BD_REWEIGHTING_PASSES = 1
#: Lines used by the weighting passes (all lines in the final pass).
BD_WEIGHT_LINES = 4096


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


@dataclass(frozen=True, eq=False)
class _LineData:
    """Frequency-domain data ``Y(z_k) = G(z_k) U(z_k) (+ transient)`` for the B, D least squares."""

    z: np.ndarray  # (K,)
    U: np.ndarray  # (n_exp, K, m)
    Y: np.ndarray  # (n_exp, K, l)


@dataclass(frozen=True, eq=False)
class _BDFit:
    B: np.ndarray
    D: np.ndarray
    fit_percent: np.ndarray


# ---------------------------------------------------------------------------------------------
# step 2: deterministic subspace step
# ---------------------------------------------------------------------------------------------
def _block_hankel(x: np.ndarray, rows: int, circulant: bool) -> np.ndarray:
    """Block-Hankel matrix of ``x`` (T, c): ``rows`` block rows, rows ordered (block, channel)."""
    if circulant:
        x = np.concatenate([x, x[: rows - 1]], axis=0)
    w = np.lib.stride_tricks.sliding_window_view(x, rows, axis=0)  # (cols, c, rows)
    return np.ascontiguousarray(w.transpose(2, 1, 0).reshape(rows * x.shape[1], -1))


#: The LQ factor is the Cholesky factor of the Hankel Gram matrix (assembled from lag
#: correlations, without forming the Hankel matrix) while that factor's diagonal stays above
#: this fraction of its largest entry; closer to rank deficiency (noise-free data) the Gram's
#: squared condition number would cost accuracy, and the Hankel matrix itself is factored
#: (CholeskyQR2, then Householder QR).
GRAM_MIN_DIAGONAL_RATIO = 1e-6


def _circulant_hankel_gram(x: np.ndarray, rows: int) -> np.ndarray:
    """``H H^T`` of the circulant block-Hankel matrix of :func:`_block_hankel`, without
    forming ``H``.

    ``x`` is one period ``(T, c)``; the result is ``(rows c, rows c)`` in ``(block, channel)``
    order. Block ``(a, b)`` is the circular correlation of ``x`` at lag ``b - a``: ``rows``
    products of ``x`` with its shifted copies, ``O(T rows c^2)`` instead of the
    ``O(T rows^2 c^2)`` of forming ``H H^T``.
    """
    T, c = x.shape
    xp = np.concatenate([x, x[: rows - 1]], axis=0)
    F = np.empty((rows, c, c))
    for lag in range(rows):
        F[lag] = x.T @ xp[lag : lag + T]  # sum_s x(s) x((s + lag) mod T)^T
    return _toeplitz_blocks(F)


def _noise_hankel_gram(noise: np.ndarray, lines: np.ndarray, period: int, rows: int,
                       scale: np.ndarray) -> np.ndarray:
    """Expected contribution of the noise left in one averaged period to its circulant Hankel
    Gram matrix (:func:`_circulant_hankel_gram`).

    A periodic ``x`` with DFT ``X_k`` has the circular lag correlation
    ``sum_s x(s) x(s + lag)^T = (1 / T) sum_k conj(X_k) X_k^T e^{2 pi j k lag / T}``, so noise
    with covariance ``C_k = E[N_k N_k^H]`` at the positive lines ``k`` adds
    ``(2 / T) Re sum_k C_k^T e^{2 pi j k lag / T}`` (``1 / T`` at the Nyquist line) at every lag.
    ``noise`` is ``C_k`` ``(K, c, c)`` in data units, ``scale`` the channel scaling of the
    Hankel data (``w = x / scale``).
    """
    T = period
    C = noise / np.outer(scale, scale)[None]
    wk = np.where(2 * lines == T, 1.0 / T, 2.0 / T)
    ph = np.exp(2j * np.pi * np.outer(np.arange(rows), lines) / T) * wk[None, :]  # (rows, K)
    F = np.einsum("lk,kba->lab", ph, C).real
    return _toeplitz_blocks(np.ascontiguousarray(F))


def _hankel_gram_from_spectra(w: np.ndarray, Wf: np.ndarray, rows: int) -> np.ndarray:
    """``sum_e H_e H_e^T`` of the (non-circulant) block-Hankel matrices of the records ``w``
    ``(E, T, c)``, from their DFTs ``Wf = rfft(w, axis=1)``.

    The lag correlations come from the experiment-summed cross-spectra through an inverse DFT
    evaluated at the ``rows`` lags only (one matrix product), as circular correlations; the
    wrap-around products (at most ``rows - 1`` per lag) and the edge terms are subtracted per
    experiment. The records are read once, not once per lag, and the cost is
    ``O(E T c^2 + T rows c^2)`` instead of the ``O(E T rows^2 c^2)`` of forming ``H H^T``.
    """
    E, T, c = w.shape
    K = Wf.shape[1]
    P = np.matmul(Wf.transpose(1, 2, 0).conj(), Wf.transpose(1, 0, 2)).reshape(K, c * c)  # (K, c c)
    # half-spectrum weights: DC (and Nyquist for even T) once, the other lines twice
    wk = np.full(K, 2.0 / T)
    wk[0] = 1.0 / T
    if T % 2 == 0:
        wk[-1] = 1.0 / T
    lags = np.arange(rows)
    Ek = np.exp(2j * np.pi * np.outer(np.arange(K), lags) / T) * wk[:, None]  # (K, rows)
    F = np.ascontiguousarray((P.T @ Ek).real.T).reshape(rows, c, c)  # circular, summed over e
    G = np.zeros((rows * c, rows * c))
    for e in range(E):
        x = w[e]
        for lag in range(1, rows):
            F[lag] -= x[T - lag :].T @ x[:lag]  # products that wrapped around the record end
        G -= _hankel_edge_terms(x, rows)
    return G + _toeplitz_blocks(F)


def _toeplitz_blocks(F: np.ndarray) -> np.ndarray:
    """Block ``(a, b)`` = ``F[b - a]`` for ``b >= a`` and ``F[a - b]^T`` below, flattened."""
    rows, c = F.shape[0], F.shape[1]
    a = np.arange(rows)
    d = a[None, :] - a[:, None]  # b - a
    G = np.where((d >= 0)[:, :, None, None], F[np.abs(d)], F[np.abs(d)].transpose(0, 1, 3, 2))
    return G.transpose(0, 2, 1, 3).reshape(rows * c, rows * c)


def _hankel_edge_terms(x: np.ndarray, rows: int) -> np.ndarray:
    """What the linear lag correlations of ``x`` hold beyond the Hankel columns.

    The products before column 0, ``sum_{k=1..min(a,b)} x(a-k) x(b-k)^T``, and after the
    last one, ``sum_{j <= rows-2-max(a,b)} x(K+j+a) x(K+j+b)^T``, as ``L L^T`` with ``L``
    built from the first and the last ``rows - 1`` samples.
    """
    T, c = x.shape
    K = T - rows + 1
    a, k = np.arange(rows), np.arange(rows - 1)
    out = np.zeros((rows * c, rows * c))
    for idx, seg in ((a[:, None] - 1 - k[None, :], x[: rows - 1]), (a[:, None] + k[None, :], x[K:])):
        ok = (idx >= 0) & (idx <= rows - 2)
        Lc = np.where(ok[:, :, None], seg[np.clip(idx, 0, rows - 2)], 0.0)  # (rows, rows-1, c)
        Lc = Lc.transpose(0, 2, 1).reshape(rows * c, rows - 1)
        out += Lc @ Lc.T
    return out


def _lq(w: np.ndarray, m: int, i: int, circulant: bool, progress: bool,
        spectra: np.ndarray | None = None, noise_gram: np.ndarray | None = None) -> np.ndarray:
    """Lower-triangular L of ``[U_f; U_p; Y_p; Y_f] = L Q^T``, experiments' columns stacked.

    ``w`` is ``(n_exp, n_samples, m + l)``: the inputs in the first ``m`` columns, then the
    outputs; ``spectra`` its DFT along the samples (``rfft``; computed if not given), from
    which the Gram matrix of non-circulant data is assembled.

    ``L`` is the Cholesky factor of the Hankel Gram matrix ``H H^T``
    (:func:`_hankel_gram_from_spectra`, or :func:`_circulant_hankel_gram` summed over
    experiments for periodic data) when that factor is far enough from singular
    (:data:`GRAM_MIN_DIAGONAL_RATIO`). Otherwise the Hankel matrices are formed, one
    experiment at a time: a second Cholesky-QR pass on ``H R^-1`` (CholeskyQR2, as accurate
    as a Householder QR while the condition number is below ~1e7), or for a Hankel matrix
    closer to rank deficient (noise-free data) an incremental Householder QR.

    ``noise_gram`` (circulant data only) is subtracted from the Gram matrix first: the expected
    contribution of the noise left in the data (:func:`_noise_hankel_gram`), so that ``L`` is
    that of the noise-free Hankel matrix. The corrected Gram matrix is made positive
    semi-definite by clipping its eigenvalues at ``1e-13`` of the largest (the excitation's
    band limit leaves near-null directions) before its Cholesky factor is taken.
    """
    E, _, c = w.shape
    l = c - m
    rows = 2 * i * c
    perm = np.concatenate([
        (np.arange(i, 2 * i)[:, None] * c + np.arange(m)).ravel(),
        (np.arange(i)[:, None] * c + np.arange(m)).ravel(),
        (np.arange(i)[:, None] * c + m + np.arange(l)).ravel(),
        (np.arange(i, 2 * i)[:, None] * c + m + np.arange(l)).ravel(),
    ])
    it = range(E)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="identify: LQ", unit="exp", leave=False)
    if circulant:
        G = np.zeros((rows, rows))
        for e in it:
            G += _circulant_hankel_gram(w[e], 2 * i)
        if noise_gram is not None and np.trace(noise_gram) > 1e-10 * np.trace(G):
            G = G - noise_gram
            G = 0.5 * (G + G.T)
            ev, V = np.linalg.eigh(G)
            ev = np.maximum(ev, 1e-13 * max(ev.max(), 1e-300))
            G = (V * ev) @ V.T
            G = G[np.ix_(perm, perm)]
            return scipy.linalg.cholesky(0.5 * (G + G.T), lower=True, check_finite=False)
    else:
        G = _hankel_gram_from_spectra(w, scipy.fft.rfft(w, axis=1) if spectra is None else spectra, 2 * i)
    G = G[np.ix_(perm, perm)]
    G = 0.5 * (G + G.T)
    R = None
    try:
        R = scipy.linalg.cholesky(G, lower=False, check_finite=False)
        d = np.abs(np.diag(R))
        if d.min() >= GRAM_MIN_DIAGONAL_RATIO * d.max():
            return R.T
        if d.min() < 1e-7 * d.max():
            R = None
    except np.linalg.LinAlgError:
        R = None

    def hankel(e):
        Hu = _block_hankel(w[e, :, :m], 2 * i, circulant)
        Hy = _block_hankel(w[e, :, m:], 2 * i, circulant)
        mi, li = Hu.shape[0] // 2, Hy.shape[0] // 2
        return np.vstack([Hu[mi:], Hu[:mi], Hy[:li], Hy[li:]])

    if R is not None:
        # second Cholesky-QR pass, one experiment's Hankel matrix at a time
        try:
            G2 = np.zeros((rows, rows))
            for e in range(E):
                Q = scipy.linalg.solve_triangular(R, hankel(e), trans="T", check_finite=False)
                G2 += Q @ Q.T
            return (scipy.linalg.cholesky(G2, lower=False, check_finite=False) @ R).T
        except np.linalg.LinAlgError:
            pass
    Rfac = None
    for e in range(E):
        H = hankel(e)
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
    mi, pi = m * i, (m + l) * i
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

    Rule: values at rounding level (at or below ``1e-12 n s_1`` for ``n`` values: a rank the
    data cannot have, e.g. beyond twice the excited lines of a periodic record) are left out;
    the noise floor is the median of ``log10(s)`` over the lower half of the others;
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
    if s.size:  # values at rounding level are rank the data do not have (e.g. beyond 2 x the excited lines)
        s = s[s > s[0] * 1e-12 * s.size]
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


#: The resolvent uses the eigendecomposition of ``A`` while its eigenvector matrix has a
#: condition number below this (error ~ eps times it); otherwise one LU solve per line.
RESOLVENT_EIG_MAX_CONDITION = 1e8


def _resolvent_rows(A: np.ndarray, C: np.ndarray, z: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """``C (z_k I - A)^-1`` for every line, ``(K, l, n)``.

    By the eigendecomposition ``A = V diag(lam) V^-1``, ``C V diag(1 / (z_k - lam)) V^-1``
    (one matrix product for all lines), when ``V`` is well conditioned; else one batched
    solve with ``l`` right-hand sides per line.
    """
    n, l = A.shape[0], C.shape[0]
    out = np.empty((z.size, l, n), complex)
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) < RESOLVENT_EIG_MAX_CONDITION:
        CV, Vinv = C @ V, np.linalg.inv(V)
        for k0 in range(0, z.size, chunk):
            zk = z[k0 : k0 + chunk]
            T = CV[None] / (zk[:, None] - lam[None, :])[:, None, :]  # (K, l, n)
            out[k0 : k0 + chunk] = (T.reshape(-1, n) @ Vinv).reshape(zk.size, l, n)
        return out
    At, Ct = A.T[None], C.T[None]
    I = np.eye(n)[None]
    for k0 in range(0, z.size, chunk):
        zk = z[k0 : k0 + chunk, None, None]
        out[k0 : k0 + chunk] = np.linalg.solve(zk * I - At, np.broadcast_to(Ct, (zk.shape[0], n, l))).transpose(0, 2, 1)
    return out


def _triangle_maps(q: int):
    """Index maps of a ``q x q`` matrix onto its packed triangles: ``sym[a, b]`` the position
    of ``(min, max)`` in ``triu_indices(q)``, ``anti[a, b]`` that in ``triu_indices(q, 1)``
    (0 on the diagonal) and ``sign[a, b]`` = +1 above, -1 below, 0 on the diagonal."""
    iu, ju = np.triu_indices(q), np.triu_indices(q, 1)
    sym = np.zeros((q, q), int)
    sym[iu] = np.arange(iu[0].size)
    sym = np.maximum(sym, sym.T)
    anti = np.zeros((q, q), int)
    anti[ju] = np.arange(ju[0].size)
    anti = anti + anti.T
    sign = np.sign(np.arange(q)[None, :] - np.arange(q)[:, None])
    return sym, anti, sign


def _bd_least_squares(M, z, U, Y, w, n_exp_transient: int, feedthrough: bool, chunk: int = 256):
    """Solve ``Y = (C (zI-A)^-1 B + D) U + C (zI-A)^-1 z x_e`` for B, D (and x_e).

    ``M`` (K, l, n) is ``C (z_k I - A)^-1`` (:func:`_resolvent_rows`), ``z`` (K,),
    ``U`` (E, K, m), ``Y`` (E, K, l), ``w`` (K,) line weights; with ``n_exp_transient`` one
    transient state per experiment is estimated as well. The normal equations are
    accumulated from their Kronecker structure, one matrix product per block of lines: with
    ``M_k = w_k C (z_k I - A)^-1`` and the input cross-spectrum
    ``S_k = sum_e conj(U_ek) U_ek^T``, the ``B``-``B`` block is ``sum_k S_k (x) M_k^H M_k``
    and so on, so the cost per line is ``m^2 n^2`` rather than ``E l (n m + l m + E n)^2``
    for a QR of the stacked rows. The equilibrated system is solved by Cholesky
    (least squares if it is singular).
    """
    _, l, n = M.shape
    E, _, m = U.shape
    nb, nd = n * m, (l * m if feedthrough else 0)
    nx = E * n if n_exp_transient else 0
    N = np.zeros((nb + nd + nx, nb + nd + nx))
    b = np.zeros(nb + nd + nx)
    # S_k and P_k = M_k^H M_k are Hermitian: Re(S_ab P_ij) = Re S_ab Re P_ij - Im S_ab Im P_ij
    # needs only the upper triangles of the real parts and the strict upper triangles of the
    # imaginary parts (accumulated here, expanded once after the loop)
    iu_m, iu_n, ju_m, ju_n = np.triu_indices(m), np.triu_indices(n), np.triu_indices(m, 1), np.triu_indices(n, 1)
    A1, A2 = np.zeros((iu_m[0].size, iu_n[0].size)), np.zeros((ju_m[0].size, ju_n[0].size))
    D1, D2 = np.zeros((iu_m[0].size, l * n)), np.zeros((ju_m[0].size, l * n))
    T1, T2 = np.zeros((E * m, iu_n[0].size)), np.zeros((E * m, ju_n[0].size))
    DD, XD, XX = np.zeros((m, m)), np.zeros((E * m, l * n)), np.zeros((n, n))
    for k0 in range(0, z.size, chunk):
        zk, wk = z[k0 : k0 + chunk], w[k0 : k0 + chunk]
        K = zk.size
        Ut = U[:, k0 : k0 + chunk].transpose(1, 0, 2)  # (K, E, m)
        Yw = Y[:, k0 : k0 + chunk].transpose(1, 2, 0) * wk[:, None, None]  # (K, l, E)
        Mw = M[k0 : k0 + chunk] * wk[:, None, None]  # (K, l, n)
        MwH = Mw.conj().transpose(0, 2, 1)  # (K, n, l)
        P = MwH @ Mw  # (K, n, n)
        UtH = Ut.conj().transpose(0, 2, 1)  # (K, m, E)
        S = UtH @ Ut  # (K, m, m)
        Q = MwH @ Yw  # (K, n, E): sum_o conj(M_oi) Y_eo
        Pr, Pi = P.real[:, iu_n[0], iu_n[1]], P.imag[:, ju_n[0], ju_n[1]]
        Sr, Si = S.real[:, iu_m[0], iu_m[1]], S.imag[:, ju_m[0], ju_m[1]]
        # B-B: [(a,i),(b,j)] = sum_k S_ab M^H M_ij
        A1 += Sr.T @ Pr
        A2 += Si.T @ Pi
        b[:nb] += np.tensordot(UtH, Q, axes=([0, 2], [0, 2])).real.reshape(nb)
        if feedthrough:
            # B-D: [(a,i),(b,o)] = sum_k S_ab w conj(M_oi);  D-D: sum_k S_ab w^2 delta_op
            X = (Mw.conj() * wk[:, None, None]).reshape(K, l * n)
            D1 += Sr.T @ np.ascontiguousarray(X.real)
            D2 += Si.T @ np.ascontiguousarray(X.imag)
            DD += (S.reshape(K, m * m).T @ wk**2).real.reshape(m, m)
            b[nb : nb + nd] += np.tensordot(UtH * wk[:, None, None], Yw, axes=([0, 2], [0, 2])).real.reshape(nd)
        if nx:
            XX += P.sum(axis=0).real  # |z| = 1
            Uz = (UtH * zk[:, None, None]).transpose(0, 2, 1).reshape(K, E * m)  # (K, (e, a))
            Uzr, Uzi = np.ascontiguousarray(Uz.real), np.ascontiguousarray(Uz.imag)
            T1 += Uzr.T @ Pr
            T2 += Uzi.T @ Pi
            if feedthrough:
                Mf = Mw.reshape(K, l * n)
                XD += ((Uzr * wk[:, None]).T @ np.ascontiguousarray(Mf.real)
                       - (Uzi * wk[:, None]).T @ np.ascontiguousarray(Mf.imag))
            b[nb + nd :] += (zk.conj() @ Q.reshape(K, n * E)).real.reshape(n, E).T.reshape(nx)
    sym_m, anti_m, sgn_m = _triangle_maps(m)
    sym_n, anti_n, sgn_n = _triangle_maps(n)
    BB = A1[sym_m[:, :, None, None], sym_n[None, None]]
    if A2.size:
        BB = BB - sgn_m[:, :, None, None] * sgn_n[None, None] * A2[anti_m[:, :, None, None], anti_n[None, None]]
    N[:nb, :nb] = BB.transpose(0, 2, 1, 3).reshape(nb, nb)
    if feedthrough:
        BD = D1[sym_m] - (sgn_m[:, :, None] * D2[anti_m] if D2.size else 0.0)  # (m, m, l n)
        N[:nb, nb : nb + nd] = BD.reshape(m, m, l, n).transpose(0, 3, 1, 2).reshape(nb, nd)
        N[nb : nb + nd, nb : nb + nd] = np.kron(DD, np.eye(l))
    if nx:
        o = nb + nd
        XB = T1[:, sym_n] - (sgn_n * T2[:, anti_n] if T2.size else 0.0)  # (E m, n, n)
        N[:nb, o:] = XB.reshape(E, m, n, n).transpose(1, 2, 0, 3).reshape(nb, nx)
        if feedthrough:
            N[nb : nb + nd, o:] = XD.reshape(E, m, l, n).transpose(1, 2, 0, 3).reshape(nd, nx)
        for e in range(E):
            N[o + e * n : o + (e + 1) * n, o + e * n : o + (e + 1) * n] = XX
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


def _dft_lines(w: np.ndarray, m: int, spectra: np.ndarray | None = None) -> _LineData:
    """Every DFT line of the records ``w`` (``(n_exp, n_samples, m + l)``, inputs first) except DC.

    At DC (``z = 1``) the rigid-body poles make the transient term unbounded and the mean-free
    excitation carries nothing.
    """
    n = w.shape[1]
    Wf = (scipy.fft.rfft(w, axis=1) if spectra is None else spectra)[:, 1:]
    k = np.arange(1, Wf.shape[1] + 1)
    return _LineData(z=np.exp(2j * np.pi * k / n), U=Wf[..., :m], Y=Wf[..., m:])


def _residuals(M, B, D, X, z, U, Y, chunk: int = 256):
    """Per-line residual power ``mean_{e,o} |Y - Y_model|^2`` (K,) and the fit per output (%).

    ``M`` is ``C (z_k I - A)^-1`` per line (:func:`_resolvent_rows`).
    """
    num = 0.0
    den = 0.0
    pw = np.empty(z.size)
    for k0 in range(0, z.size, chunk):
        zk, Mk = z[k0 : k0 + chunk], M[k0 : k0 + chunk]
        Ut, Yt = U[:, k0 : k0 + chunk].transpose(1, 0, 2), Y[:, k0 : k0 + chunk].transpose(1, 0, 2)  # (K, E, .)
        G = Mk @ B + D  # (K, l, m)
        Yh = Ut @ G.transpose(0, 2, 1)  # (K, E, l)
        if X is not None:
            Yh = Yh + X @ (Mk * zk[:, None, None]).transpose(0, 2, 1)
        r2 = np.abs(Yt - Yh) ** 2
        pw[k0 : k0 + chunk] = r2.mean(axis=(1, 2))
        num = num + np.sum(r2, axis=(0, 1))
        den = den + np.sum(np.abs(Yt) ** 2, axis=(0, 1))
    return pw, 100.0 * (1.0 - np.sqrt(num / np.maximum(den, 1e-300)))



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


def _estimate_bd(A: np.ndarray, C: np.ndarray, lines: _LineData, n_transient: int, feedthrough: bool,
                 bd_weighting: str = "relative") -> _BDFit:
    """``B``, ``D`` (and the transient states) by weighted least squares over the lines.

    ``bd_weighting="relative"``: the first pass weights every line by the inverse output rms
    around it, the next :data:`BD_REWEIGHTING_PASSES` by the inverse rms of the previous
    residual; passes before the last only set the weights (residual power smoothed over a
    relative band), so they use at most :data:`BD_WEIGHT_LINES` evenly spread lines.
    ``bd_weighting="output-error"``: one unweighted pass over all lines, which by Parseval
    minimises the time-domain output (simulation) error of the record, its initial state
    included through the transient term.
    """
    z, Uf, Yf = lines.z, lines.U, lines.Y
    M = _resolvent_rows(A, C, z)
    if bd_weighting == "output-error":
        B, D, X = _bd_least_squares(M, z, Uf, Yf, np.ones(z.size), n_transient, feedthrough)
        _, fit = _residuals(M, B, D, X, z, Uf, Yf)
        return _BDFit(B=B, D=D, fit_percent=fit)
    w = _line_weights(z, Yf)
    for k in range(BD_REWEIGHTING_PASSES + 1):
        last = k == BD_REWEIGHTING_PASSES
        sl = slice(None) if last or z.size <= BD_WEIGHT_LINES else slice(None, None, -(-z.size // BD_WEIGHT_LINES))
        B, D, X = _bd_least_squares(M[sl], z[sl], Uf[:, sl], Yf[:, sl], w[sl], n_transient, feedthrough)
        pw, fit = _residuals(M, B, D, X, z, Uf, Yf)
        if not last:
            w = _line_weights(z, None, power=pw)
    return _BDFit(B=B, D=D, fit_percent=fit)


def simulation_vaf(model: StateSpaceModel, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Simulation VAF per output (percent) of ``model`` on records, the initial state estimated.

    Each experiment is simulated from ``u`` ``(n_exp, n_samples, m)`` with its initial state
    chosen by least squares against ``y`` ``(n_exp, n_samples, l)`` (the free response
    ``C A^t x0`` is linear in ``x0``); the result is
    ``100 (1 - sum (y - y_sim)^2 / sum (y - mean y)^2)`` per output over all experiments
    and samples. A model whose simulation diverges scores ``-inf``.

    Examples
    --------
    >>> A, B, C = np.array([[0.9]]), np.array([[1.0]]), np.array([[1.0]])
    >>> model = StateSpaceModel(A, B, C, np.zeros((1, 1)), 1.0)
    >>> u = np.random.default_rng(0).standard_normal((1, 200, 1))
    >>> x, y = 3.0, np.empty((1, 200, 1))
    >>> for t in range(200):
    ...     y[0, t, 0] = x
    ...     x = 0.9 * x + u[0, t, 0]
    >>> bool(abs(simulation_vaf(model, u, y)[0] - 100.0) < 1e-9)
    True
    """
    y = np.asarray(y, float)
    r = simulation_residual(model, u, y)
    if r is None:
        return np.full(model.C.shape[0], -np.inf)
    yc = y - y.mean(axis=(0, 1))
    den = np.maximum(np.einsum("etc,etc->c", yc, yc), 1e-300)
    return 100.0 * (1.0 - np.einsum("etc,etc->c", r, r) / den)


def simulation_residual(model: StateSpaceModel, u: np.ndarray, y: np.ndarray) -> np.ndarray | None:
    """``y`` minus the simulation of ``model`` on ``u`` (both ``(n_exp, n_samples, .)``), each
    experiment from its initial state fitted by least squares; None when the simulation
    overflows (see :func:`simulation_vaf`)."""
    u, y = np.asarray(u, float), np.asarray(y, float)
    l = model.C.shape[0]
    yf, O, ok = forced_and_free_response(model, u)
    if not ok:
        return None
    E, N, _ = u.shape
    n = model.A.shape[0]
    with np.errstate(over="ignore", invalid="ignore"):
        Phi = O.reshape(N * l, n)
        R = (y - yf).transpose(1, 2, 0).reshape(N * l, E)
        x0 = np.linalg.lstsq(Phi, R, rcond=None)[0]
        r = (R - Phi @ x0).reshape(N, l, E).transpose(2, 0, 1)
    return r if np.all(np.isfinite(r)) else None


def forced_and_free_response(model: StateSpaceModel, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """The response of a discrete ``model`` to ``u`` ``(n_exp, n_samples, m)`` from a zero state,
    ``(n_exp, n_samples, l)``, the free response ``C A^t`` ``(n_samples, l, n)`` (the output is
    the first plus the second times the initial state), and whether both are finite."""
    A, B, C, D = model.A, model.B, model.C, model.D
    E, N, _ = u.shape
    l, n = C.shape
    with np.errstate(over="ignore", invalid="ignore"):
        Bu = u @ B.T  # (E, N, n)
        x = np.zeros((E, n))
        xs = np.empty((N, E, n))
        O = np.empty((N, l, n))  # free response C A^t
        Ct = C.copy()
        At = A.T
        for t in range(N):
            xs[t] = x
            x = x @ At + Bu[:, t]
            O[t] = Ct
            Ct = Ct @ A
        yf = xs.transpose(1, 0, 2) @ C.T + u @ D.T
    return yf, O, bool(np.all(np.isfinite(O)) and np.all(np.isfinite(yf)))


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
