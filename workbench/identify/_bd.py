"""B and D of the subspace step: weighted least squares over the DFT lines of the records, given
A and C (the resolvent rows C (zI - A)^-1 per line, the transient of each experiment as extra
unknowns, re-weighted by the residual per band)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft
import scipy.linalg

__all__ = ["BD_REWEIGHTING_PASSES", "BD_WEIGHT_LINES", "RESOLVENT_EIG_MAX_CONDITION"]

#: Passes of the B, D least squares re-weighted by the inverse residual rms per band (after
#: the first pass weighted by the inverse output rms); see ``_estimate_bd``.
BD_REWEIGHTING_PASSES = 1
#: Lines used by the weighting passes (all lines in the final pass).
BD_WEIGHT_LINES = 4096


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
