"""The subspace step's data matrices: block-Hankel matrices of the records (circulant for
periodic data), their Gram matrices from lag correlations or spectra, the LQ factor and the
weighted SVD (N4SID / MOESP / CVA) with the automatic order from its singular values."""

from __future__ import annotations

import numpy as np
import scipy.fft
import scipy.linalg

__all__ = ["select_order", "GRAM_MIN_DIAGONAL_RATIO", "N4SID_TRUNCATION"]

N4SID_TRUNCATION = 3.0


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
