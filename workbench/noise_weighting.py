"""The noise-weighted residual of a model at the lines of periodic data (the SML whitening).

At every line ``k`` with the period means ``Y_k`` (``l x n_exp``), ``U_k`` (``m x n_exp``) and the
joint noise covariance ``C_Z,k`` of one period's ``Z = [Y; U]``, the residual ``E_k = Y_k - G_k U_k``
of a model ``G`` has the covariance ``C_e,k = [I, -G_k] C_Z,k [I, -G_k]^H / P`` (``P`` periods
averaged), and ``V = sum_k tr(E_k^H C_e,k^-1 E_k)`` is the sample maximum-likelihood cost
(:mod:`workbench.fit.sml`). Kept here, below the identification and the fit, so both score a
model by the same residual.
"""

from __future__ import annotations

import numpy as np

from .errors import FitError, WorkbenchError

__all__ = ["residual_cholesky", "whiten", "whitened", "noise_weighted_cost", "cost_moments"]


def residual_cholesky(G, Cz, P: int, error: type[WorkbenchError] = FitError) -> np.ndarray:
    """Cholesky factor ``L`` of ``C_e = [I, -G] C_Z [I, -G]^H / P`` at every line.

    Raises ``error`` (default :class:`~workbench.errors.FitError`) when ``C_e`` is not positive
    definite at some line.
    """
    l = G.shape[1]
    Cyy, Cyu, Cuu = Cz[:, :l, :l], Cz[:, :l, l:], Cz[:, l:, l:]
    X = G @ Cyu.conj().transpose(0, 2, 1)                              # G C_uy
    Ce = (Cyy - X - X.conj().transpose(0, 2, 1) + G @ Cuu @ G.conj().transpose(0, 2, 1)) / P
    Ce = 0.5 * (Ce + Ce.conj().transpose(0, 2, 1))
    try:
        return np.linalg.cholesky(Ce)
    except np.linalg.LinAlgError:
        raise error("frf.noise_cov: the residual covariance [I, -G] C_Z [I, -G]^H is not positive definite "
                    "at some line (too few periods, or noise-free data)") from None


def whiten(G, Y, U, Cz, P: int) -> tuple[np.ndarray, np.ndarray]:
    """The SML whitening at every line: ``(L^-1, L^-1 E)`` with ``E = Y - G U`` and
    ``L L^H = C_e = [I, -G] C_Z [I, -G]^H / P``.

    Parameters
    ----------
    G : ndarray, shape (n, l, m)
        Model response at the lines.
    Y, U : ndarray, shape (n, l, n_exp) / (n, m, n_exp)
        Period means of the output and input spectra.
    Cz : ndarray, shape (n, l+m, l+m)
        Joint noise covariance of one period's ``[Y; U]``.
    P : int
        Periods averaged.
    """
    Linv = np.linalg.inv(residual_cholesky(G, Cz, P))
    return Linv, Linv @ (Y - G @ U)


def whitened(G, Y, U, Cz, P: int, error: type[WorkbenchError] = FitError) -> np.ndarray:
    """``L^-1 E`` of :func:`whiten` alone, by forward substitution (no inverse formed)."""
    L = residual_cholesky(G, Cz, P, error)
    E = Y - G @ U
    r = np.empty_like(E)
    for i in range(E.shape[1]):
        acc = E[:, i] - np.einsum("kj,kje->ke", L[:, i, :i], r[:, :i]) if i else E[:, i]
        r[:, i] = acc / L[:, i, i][:, None]
    return r


def noise_weighted_cost(G, Y, U, Cz, P: int = 1, error: type[WorkbenchError] = FitError) -> float:
    """``V = sum_k tr(E_k^H C_e,k^-1 E_k)`` (the squared norm of :func:`whitened`); the arguments as
    for :func:`whiten` (``Cz`` of the averaged spectra with ``P = 1``).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> K, E = 2000, 1
    >>> Cz = np.tile(np.eye(2), (K, 1, 1)).astype(complex)
    >>> U = rng.standard_normal((K, 1, E)) + 0j
    >>> noise = (rng.standard_normal((K, 1, E)) + 1j * rng.standard_normal((K, 1, E))) / np.sqrt(2)
    >>> G = np.full((K, 1, 1), 0.5 + 0j)
    >>> V = noise_weighted_cost(G, G @ U + noise * np.sqrt(1.25), U, Cz)   # C_e = 1 + 0.25
    >>> bool(abs(V / K - 1) < 0.1)
    True
    """
    r = whitened(G, Y, U, Cz, P, error)
    return float(np.sum(np.abs(r) ** 2))


def cost_moments(nu: int, l: int, n_exp: int, n_lines: int, n_params: int) -> tuple[float, float]:
    """Mean and variance of the SML cost at the true model (see :mod:`workbench.fit.sml`), for
    ``nu`` noise degrees of freedom, ``l`` outputs, ``n_exp`` experiments, ``n_lines`` lines and
    ``n_params`` fitted parameters."""
    q = nu - l
    per_var = nu**3 * n_exp * l * (q + n_exp) / (q**2 * (q**2 - 1))
    frac = max(1.0 - 0.5 * n_params / (n_lines * n_exp * l), 1e-6)
    return nu / q * (n_lines * n_exp * l - 0.5 * n_params), n_lines * per_var * frac
