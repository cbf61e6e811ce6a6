"""Step 2 of the ORT method: the deterministic subspace step (LQ, weighted SVD, A and C from the
shift invariance, B and D by weighted least squares in the frequency domain)."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.linalg

from ..errors import IdentificationError
from ..models import StateSpaceModel

N4SID_TRUNCATION = 3.0
#: Passes of the B, D least squares re-weighted by the inverse residual rms per band (after
#: the first pass weighted by the inverse output rms); see ``_subspace``.
BD_REWEIGHTING_PASSES = 1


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

    def hankel(e):
        Hu = _block_hankel(ud[e], 2 * i, circulant)
        Hy = _block_hankel(yd[e], 2 * i, circulant)
        mi, li = Hu.shape[0] // 2, Hy.shape[0] // 2
        return np.vstack([Hu[mi:], Hu[:mi], Hy[:li], Hy[li:]])

    # one experiment's Hankel matrix at a time (rebuilt on the second pass): memory is that of
    # a single experiment, not of all columns
    rows = 2 * i * (ud[0].shape[1] + yd[0].shape[1])
    try:
        R = None
        for _pass in range(2):
            G = np.zeros((rows, rows))
            for e in it if _pass == 0 else range(len(ud)):
                H = hankel(e)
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
    for e in range(len(ud)):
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
