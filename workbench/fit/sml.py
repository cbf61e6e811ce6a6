"""Sample maximum-likelihood (SML) refinement on periodic closed-loop data, and its self-check.

The errors-in-variables maximum-likelihood criterion for periodic data (Pintelon and Schoukens,
*System Identification: A Frequency Domain Approach*, the "sample maximum likelihood"
estimator): with the period means ``Y_k`` (``l x n_exp``) and ``U_k`` (``m x n_exp``) at every
excited line ``k`` and the joint noise covariance ``C_Z,k`` of one period's ``Z = [Y; U]``
(:attr:`workbench.frf.FRF.noise_cov`, from the period-to-period spread),

.. math::

    V(\\theta) = \\sum_k \\operatorname{tr}\\big(E_k^H C_{e,k}(\\theta)^{-1} E_k\\big), \\quad
    E_k = Y_k - G_k(\\theta) U_k, \\quad
    C_{e,k} = \\tfrac{1}{P} [I, -G_k] C_{Z,k} [I, -G_k]^H .

Noise on ``u`` (in closed loop the feedback image of the noise on ``y``) enters through
``C_e``: unlike the output-error fit of ``G_hat = Y U^-1`` weighted by ``var(G_hat)``, the
estimate is consistent when ``u``'s SNR is low (``G_hat`` is then biased toward ``-1/K``).

Solver: :func:`scipy.optimize.least_squares` (``method="trf"``, the bounds of the
:class:`~workbench.fit.structure.ModalStructure`) on the whitened residual
``r_k = L_k^{-1} E_k`` (``C_e,k = L_k L_k^H``, real and imaginary parts times ``sqrt 2`` so each
has unit variance). ``C_e`` depends on ``theta`` through ``G``; the Jacobian includes that
dependence exactly (``dr = L^-1 dE - Phi(L^-1 dC L^-H) r``, ``Phi`` the lower triangle with
half the diagonal), so the minimum is the SML estimate, not a reweighted output-error one.

Small-sample corrections (``C_Z`` is a sample covariance with ``nu = n_exp (P - 1)`` degrees of
freedom, ``q = nu - l``):

* the cost's expectation at the true model is ``(nu / q) (n_lines n_exp l - n_theta / 2)``
  (``E[C_hat^-1] = nu / q C^-1`` for a complex Wishart; a line's term is a Lawley-Hotelling
  trace with variance ``nu^3 n_exp l (q + n_exp) / (q^2 (q^2 - 1))``);
* the parameter covariance is ``nu^2 / (q^2 - 1)`` times ``(J^T J)^{-1}`` (the inverse
  Gauss-Newton matrix of the whitened residual), and by ``cost_per_dof`` more when the cost is
  above its expectation.

The self-check (:class:`SMLCheck`) compares the cost with that distribution (scaled
chi-square with matched mean and variance), and the normalised residuals of every FRF element
``|G_hat - G(theta)|^2 / var(G_hat)`` -- the variance evaluated at the *model*, where it does
not collapse -- band by band.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import scipy.optimize
import scipy.stats

from .._checks import as_real_array, integer
from ..errors import ConfigError, FitError
from ..models import ModalModel
from .fitting import FitReport, FitResult, FitWarning, continued_start, gauss_newton_covariance
from .structure import ModalStructure, StructureOptions

__all__ = ["SMLSettings", "SMLCheck", "SMLProblem", "fit_sml", "sml_check", "check_fit", "sml_applicable",
           "CHECK_BANDS_HZ", "whiten", "whitened", "scaled_chi2_sf", "normalised_elements", "interior", "cost_moments",
           "parameter_covariance_factor"]

#: Band edges (Hz) of the self-check's residual cells (the last band runs to Nyquist).
CHECK_BANDS_HZ = (0.0, 20.0, 100.0, 300.0, 700.0, 1500.0, 3000.0)


@dataclass(frozen=True, kw_only=True)
class SMLSettings:
    """Settings of the SML refinement and its self-check.

    Parameters
    ----------
    max_iter : int
        Iteration limit (function evaluations of the trust-region solver).
    tol : float
        ``ftol``, ``xtol`` and ``gtol`` of :func:`scipy.optimize.least_squares`.
    band_hz : (float, float) or None
        Lines used (default: all excited lines).
    alpha : float
        Significance level of the self-check: ``consistent`` when the cost's p-value is at
        least ``alpha``; a residual cell is flagged when its p-value is below ``alpha``
        divided by the number of cells.
    chunk : int
        Lines per block when forming the Jacobian (memory only).
    """

    max_iter: int = 100
    tol: float = 1e-8
    band_hz: tuple[float, float] | None = None
    alpha: float = 0.01
    chunk: int = 256

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_iter", integer(self.max_iter, "max_iter", ConfigError, low=1))
        if not self.tol > 0:
            raise ConfigError(f"tol: expected > 0, got {self.tol!r}")
        if not 0 < self.alpha < 1:
            raise ConfigError(f"alpha: expected a level in (0, 1), got {self.alpha!r}")
        object.__setattr__(self, "chunk", integer(self.chunk, "chunk", ConfigError, low=1))
        if self.band_hz is not None and not (len(self.band_hz) == 2 and self.band_hz[0] < self.band_hz[1]):
            raise ConfigError(f"band_hz: expected (f_lo, f_hi) with f_lo < f_hi, got {self.band_hz!r}")


@dataclass(frozen=True)
class SMLCheck:
    """The fit's self-check: the SML cost against its distribution at the true model.

    Attributes
    ----------
    cost : float
        ``V = sum_k tr(E_k^H C_e,k^-1 E_k)``.
    expected : float
        Its expectation if the model is right (with the small-sample factor ``nu / q``).
    cost_per_dof : float
        ``cost / expected`` (about 1 for a consistent fit).
    p_value : float
        Probability of a cost at least this large if the model is right (scaled chi-square
        with the cost's mean and variance).
    consistent : bool
        ``p_value >= alpha``.
    alpha : float
    nu : int
        Degrees of freedom of the noise covariance.
    n_lines, n_params : int
    flagged : tuple of dict
        Residual cells (output, input, band) whose normalised residual is too large: keys
        ``output``, ``input``, ``band_hz``, ``mean`` (mean normalised residual), ``expected``,
        ``p_value``.
    bands_hz : tuple of (float, float)
        The bands of the cells.
    normalised_residual : float
        Mean of ``|G_hat - G(theta)|^2 / var(G_hat)`` over all lines and elements, over its
        expectation ``nu / (nu - 1)`` (about 1 for a consistent fit).
    """

    cost: float
    expected: float
    cost_per_dof: float
    p_value: float
    consistent: bool
    alpha: float
    nu: int
    n_lines: int
    n_params: int
    flagged: tuple[dict, ...] = ()
    bands_hz: tuple[tuple[float, float], ...] = ()
    normalised_residual: float = float("nan")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return dict(consistent=bool(self.consistent), cost_per_dof=float(self.cost_per_dof),
                    p_value=float(self.p_value), cost=float(self.cost), expected=float(self.expected),
                    alpha=float(self.alpha), nu=int(self.nu), n_lines=int(self.n_lines), n_params=int(self.n_params),
                    normalised_residual=float(self.normalised_residual),
                    flagged=[dict(d, band_hz=list(d["band_hz"])) for d in self.flagged])

    def summary(self) -> str:
        """One line: ``consistent``, cost per degree of freedom and p-value."""
        word = "consistent" if self.consistent else "NOT consistent"
        return f"{word} (cost/dof {self.cost_per_dof:.3f}, p = {self.p_value:.3g})"


def _need_sml_data(frf) -> None:
    missing = [k for k in ("Y_lines", "U_lines", "noise_cov") if getattr(frf, k, None) is None]
    if missing:
        raise FitError(f"frf: the SML fit needs the period means and the joint noise covariance "
                       f"(from workbench.frf.estimate_frf), missing {missing}")
    nu = int(getattr(frf, "noise_dof", 0))
    l = np.shape(frf.Y_lines)[1]
    if nu - l < 2:
        raise FitError(f"frf.noise_dof: the SML cost needs nu = n_exp (n_periods - 1) >= l + 2 = {l + 2} degrees "
                       f"of freedom for the noise covariance, got {nu}")


def sml_applicable(frf) -> str | None:
    """None when ``frf`` carries what the SML fit needs, else the reason it does not."""
    try:
        _need_sml_data(frf)
    except FitError as exc:
        return str(exc)
    return None


class SMLProblem:
    """The SML cost's whitened residual and Jacobian on an FRF's lines, for one structure.

    Parameters
    ----------
    structure : ModalStructure
        The modal structure (its ``dt`` is the data's sample time).
    frf : FRF
        From :func:`workbench.frf.estimate_frf` (``Y_lines``, ``U_lines``, ``noise_cov``).
    band_hz : (float, float), optional
        Lines used (default: all).
    chunk : int
        Lines per block when forming the Jacobian.
    """

    def __init__(self, structure: ModalStructure, frf, band_hz=None, chunk: int = 256) -> None:
        _need_sml_data(frf)
        f = as_real_array(frf.f_hz, "frf.f_hz", 1, FitError)
        keep = f > 0
        if band_hz is not None:
            keep &= (f >= band_hz[0]) & (f <= band_hz[1])
        if not np.any(keep):
            raise FitError(f"band_hz: no FRF lines in {band_hz}")
        l, m = structure.start.n_outputs, structure.start.n_inputs
        Y, U, Cz = np.asarray(frf.Y_lines)[keep], np.asarray(frf.U_lines)[keep], np.asarray(frf.noise_cov)[keep]
        if Y.shape[1] != l or U.shape[1] != m or Cz.shape[1:] != (l + m, l + m):
            raise FitError(f"frf: expected Y_lines (n, {l}, n_exp), U_lines (n, {m}, n_exp) and noise_cov "
                           f"(n, {l + m}, {l + m}), got {Y.shape}, {U.shape}, {Cz.shape}")
        self.structure, self.f_hz = structure, f[keep]
        self.Y, self.U, self.Cz = Y, U, Cz
        self.G_hat = np.asarray(frf.G)[keep]
        self.P = int(frf.n_periods)
        self.nu = int(frf.noise_dof)
        self.l, self.m, self.n_exp = l, m, Y.shape[2]
        self.n_lines = self.f_hz.size
        self.n_residuals = 2 * l * self.n_exp * self.n_lines
        self.chunk = int(chunk)
        self.output_names = tuple(getattr(frf, "output_names", ())) or tuple(structure.start.output_names)
        self.input_names = tuple(getattr(frf, "input_names", ())) or tuple(structure.start.input_names)
        p, w = ca.SX.sym("p", structure.n_params), ca.SX.sym("w")
        g = structure.response_function()(p, w)
        self._g = ca.Function("g", [p, w], [g])
        self._gj = ca.Function("gj", [p, w], [g, ca.densify(ca.jacobian(g, p))])
        self._maps: dict = {}
        self._cache: tuple | None = None

    # -- model response ---------------------------------------------------------------------
    def _evaluate(self, which: str, p, w) -> list[np.ndarray]:
        """The per-line function mapped over ``w`` (shared ``p``), written into numpy buffers."""
        n = w.size
        key = (which, n)
        if key not in self._maps:
            fun = (self._g if which == "g" else self._gj).map(f"{which}{n}", "serial", n, [0], [])
            self._maps[key] = fun
        fun = self._maps[key]
        k, npar = 2 * self.l * self.m, self.structure.n_params
        outs = [np.empty((n, k))] + ([np.empty((n, npar, k))] if which == "gj" else [])
        p = np.ascontiguousarray(p, float)
        w = np.ascontiguousarray(w, float)
        buf, run = fun.buffer()
        buf.set_arg(0, memoryview(p))
        buf.set_arg(1, memoryview(w))
        for i, o in enumerate(outs):
            buf.set_res(i, memoryview(o))
        run()
        return outs

    def _blocks(self):
        for s in range(0, self.n_lines, self.chunk):
            yield slice(s, min(s + self.chunk, self.n_lines))

    def _unpack(self, out: np.ndarray) -> np.ndarray:
        """``(..., 2 l m)`` stacked column-major real/imaginary parts -> complex ``(..., l, m)``."""
        l, m = self.l, self.m
        c = out[..., : l * m] + 1j * out[..., l * m:]
        return np.swapaxes(c.reshape(c.shape[:-1] + (m, l)), -1, -2)

    def response(self, p, sl: slice | None = None) -> np.ndarray:
        """Model response ``G(theta)`` at the lines, shape ``(n, l, m)``."""
        sl = sl or slice(0, self.n_lines)
        return self._unpack(self._evaluate("g", p, 2 * np.pi * self.f_hz[sl])[0])

    def _response_jacobian(self, p, sl: slice):
        g, J = self._evaluate("gj", p, 2 * np.pi * self.f_hz[sl])
        return self._unpack(g), self._unpack(J)                          # (n, l, m), (n, npar, l, m)

    # -- whitened residual ------------------------------------------------------------------
    def _whiten(self, G, sl):
        return whiten(G, self.Y[sl], self.U[sl], self.Cz[sl], self.P)

    def residual(self, p) -> np.ndarray:
        """Whitened real residual (``sqrt 2`` times real and imaginary parts), shape ``(n_residuals,)``."""
        p = np.asarray(p, float)
        out = []
        for sl in self._blocks():
            _, r = self._whiten(self.response(p, sl), sl)
            out.append(np.stack([r.real, r.imag], axis=1).reshape(-1))
        return np.sqrt(2.0) * np.concatenate(out)

    def jacobian(self, p, *, covariance_term: bool = True) -> np.ndarray:
        """Jacobian of :meth:`residual`, shape ``(n_residuals, n_params)``.

        ``covariance_term=False`` drops the dependence of ``C_e`` on ``theta`` (the
        reweighted output-error Jacobian), for comparison.
        """
        p = np.asarray(p, float)
        if self._cache is not None and self._cache[0] == (p.tobytes(), covariance_term):
            return self._cache[1]
        l, npar = self.l, self.structure.n_params
        tril = np.tril(np.ones((l, l)), -1) + 0.5 * np.eye(l)
        rows = []
        for sl in self._blocks():
            G, dG = self._response_jacobian(p, sl)
            Linv, r = self._whiten(G, sl)
            D = Linv[:, None] @ dG                                       # L^-1 dG_i   (n, npar, l, m)
            dr = -(D @ self.U[sl][:, None])                              # L^-1 dE_i
            if covariance_term:
                A = np.concatenate([np.broadcast_to(np.eye(l), G.shape[:1] + (l, l)), -G], axis=2)
                Q = (A @ self.Cz[sl][:, :, l:])                          # C_yu - G C_uu   (n, l, m)
                S = (Linv @ Q)[:, None]
                X = -(D @ S.conj().transpose(0, 1, 3, 2)) / self.P
                X = X + X.conj().transpose(0, 1, 3, 2)                   # L^-1 dC_e L^-H
                dr = dr - (X * tril) @ r[:, None]
            Jb = np.stack([dr.real, dr.imag], axis=2)                    # (n, npar, 2, l, n_exp)
            rows.append(Jb.transpose(0, 2, 3, 4, 1).reshape(-1, npar))
        J = np.sqrt(2.0) * np.concatenate(rows)
        self._cache = ((p.tobytes(), covariance_term), J)
        return J

    def cost(self, p) -> float:
        """The SML cost ``V = sum_k tr(E^H C_e^-1 E)`` (half the squared real residual)."""
        r = self.residual(p)
        return 0.5 * float(r @ r)

    # -- diagnostics -------------------------------------------------------------------------
    def normalised_residuals(self, p) -> np.ndarray:
        """``|G_hat - G(theta)|^2 / var(G_hat)`` per line and element, shape ``(n, l, m)``, with
        ``var(G_hat_ab) = sum_j |W_jb|^2 C_e,aa(theta)`` (``W = U^+``, ``C_e`` at the model)."""
        return np.concatenate([normalised_elements(self.response(p, sl), self.G_hat[sl], self.U[sl], self.Cz[sl],
                                                   self.P) for sl in self._blocks()])


def normalised_elements(G, G_hat, U, Cz, P: int) -> np.ndarray:
    """``|G_hat - G|^2 / var(G_hat)`` per line and element, shape ``(n, l, m)``, with
    ``var(G_hat_ab) = sum_j |W_jb|^2 C_e,aa`` (``W = U^+``, ``C_e`` of :func:`whiten` at ``G``)."""
    l = G.shape[1]
    A = np.concatenate([np.broadcast_to(np.eye(l), G.shape[:1] + (l, l)), -G], axis=2)
    Ce = np.real(np.einsum("kab,kbc,kac->ka", A, Cz, A.conj())) / P
    W = np.linalg.pinv(U)                                                # (n, n_exp, m)
    var = np.einsum("kjb,ka->kab", np.abs(W) ** 2, Ce)
    return np.abs(G_hat - G) ** 2 / np.maximum(var, np.finfo(float).tiny)


def _residual_cholesky(G, Cz, P: int) -> np.ndarray:
    """Cholesky factor ``L`` of ``C_e = [I, -G] C_Z [I, -G]^H / P`` at every line."""
    l = G.shape[1]
    Cyy, Cyu, Cuu = Cz[:, :l, :l], Cz[:, :l, l:], Cz[:, l:, l:]
    X = G @ Cyu.conj().transpose(0, 2, 1)                              # G C_uy
    Ce = (Cyy - X - X.conj().transpose(0, 2, 1) + G @ Cuu @ G.conj().transpose(0, 2, 1)) / P
    Ce = 0.5 * (Ce + Ce.conj().transpose(0, 2, 1))
    try:
        return np.linalg.cholesky(Ce)
    except np.linalg.LinAlgError:
        raise FitError("frf.noise_cov: the residual covariance [I, -G] C_Z [I, -G]^H is not positive definite "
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
    Linv = np.linalg.inv(_residual_cholesky(G, Cz, P))
    return Linv, Linv @ (Y - G @ U)


def whitened(G, Y, U, Cz, P: int) -> np.ndarray:
    """``L^-1 E`` of :func:`whiten` alone, by forward substitution (no inverse formed)."""
    L = _residual_cholesky(G, Cz, P)
    E = Y - G @ U
    r = np.empty_like(E)
    for i in range(E.shape[1]):
        acc = E[:, i] - np.einsum("kj,kje->ke", L[:, i, :i], r[:, :i]) if i else E[:, i]
        r[:, i] = acc / L[:, i, i][:, None]
    return r


def cost_moments(nu: int, l: int, n_exp: int, n_lines: int, n_params: int) -> tuple[float, float]:
    """Mean and variance of the SML cost at the true model (see the module docstring), for
    ``nu`` noise degrees of freedom, ``l`` outputs, ``n_exp`` experiments, ``n_lines`` lines and
    ``n_params`` fitted parameters."""
    q = nu - l
    per_var = nu**3 * n_exp * l * (q + n_exp) / (q**2 * (q**2 - 1))
    frac = max(1.0 - 0.5 * n_params / (n_lines * n_exp * l), 1e-6)
    return nu / q * (n_lines * n_exp * l - 0.5 * n_params), n_lines * per_var * frac


def parameter_covariance_factor(nu: int, l: int) -> float:
    """``nu^2 / (q^2 - 1)``, ``q = nu - l``: the small-sample factor of the parameter covariance
    ``(J^T J)^-1`` of the whitened SML residual (see the module docstring)."""
    q = nu - l
    return nu**2 / (q**2 - 1)


def _cost_moments(problem: SMLProblem, n_params: int) -> tuple[float, float]:
    return cost_moments(problem.nu, problem.l, problem.n_exp, problem.n_lines, n_params)


def scaled_chi2_sf(x: float, mean: float, var: float) -> float:
    a = var / (2 * mean)
    d = 2 * mean**2 / var
    return float(scipy.stats.chi2.sf(x / a, d))


def sml_check(problem: SMLProblem, p, *, alpha: float = 0.01, n_params: int | None = None,
              bands_hz=CHECK_BANDS_HZ) -> SMLCheck:
    """Self-check of the model at ``p`` on ``problem``'s data (see :class:`SMLCheck`).

    Parameters
    ----------
    problem : SMLProblem
    p : array_like
        Scaled parameter vector of ``problem.structure``.
    alpha : float
        Significance level.
    n_params : int, optional
        Parameters fitted on these data (default: the structure's).
    bands_hz : sequence of float
        Band edges of the residual cells (the last band runs to the highest line).

    Returns
    -------
    SMLCheck
    """
    if not 0 < alpha < 1:
        raise ConfigError(f"alpha: expected a level in (0, 1), got {alpha!r}")
    npar = problem.structure.n_params if n_params is None else int(n_params)
    cost = problem.cost(p)
    mean, var = _cost_moments(problem, npar)
    p_value = scaled_chi2_sf(cost, mean, var)
    # per element and band: X = |G_hat - G|^2 / var with C_e,aa estimated (nu dof): F-like
    nu = problem.nu
    z = problem.normalised_residuals(p)
    mu1 = nu / (nu - 1)
    var1 = nu**3 / ((nu - 1) ** 2 * (nu - 2))
    edges = list(bands_hz) + [np.inf]
    f = problem.f_hz
    cells, bands = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (f >= lo) & (f < hi)
        if not np.any(sel):
            continue
        band = (float(max(lo, f[sel].min())), float(f[sel].max()))
        bands.append(band)
        ns = int(np.count_nonzero(sel))
        s = z[sel].sum(axis=0)                                           # (l, m)
        for a in range(problem.l):
            for b in range(problem.m):
                cells.append((band, a, b, float(s[a, b]), ns))
    flagged = []
    level = alpha / max(len(cells), 1)
    for band, a, b, s, ns in cells:
        pv = scaled_chi2_sf(s, ns * mu1, ns * var1)
        if pv < level:
            flagged.append(dict(output=problem.output_names[a], input=problem.input_names[b], band_hz=band,
                                mean=s / ns, expected=mu1, p_value=pv))
    return SMLCheck(cost, mean, cost / mean, p_value, bool(p_value >= alpha), float(alpha), nu, problem.n_lines,
                    npar, tuple(flagged), tuple(bands), float(np.mean(z) / mu1))


def check_fit(fitted, frf, *, fs: float | None = None, options: StructureOptions | None = None,
              alpha: float = 0.01, band_hz=None, warn: bool = False) -> SMLCheck:
    """Self-check of any fitted modal model on periodic data (whatever fit produced it).

    The SML cost of ``fitted`` on ``frf``'s period means and noise covariance, against its
    distribution for a right model (see :class:`SMLCheck`); e.g. the output-error refinement
    :func:`workbench.fit.fit_to_frf` on data where ``u``'s SNR is low is reported inconsistent.

    Parameters
    ----------
    fitted : FitResult or ModalModel
        The model (a :class:`FitResult`'s parameter count is used for the degrees of freedom).
    frf : FRF
        From :func:`workbench.frf.estimate_frf`.
    fs : float, optional
        Sample rate (default ``frf.fs``).
    options : StructureOptions, optional
        Structure options of the fit (default: a :class:`FitResult`'s own).
    alpha : float
        Significance level.
    band_hz : (float, float), optional
        Lines checked (default: all).
    warn : bool
        Emit a :class:`FitWarning` naming the channels and bands whose residuals are too large.

    Returns
    -------
    SMLCheck
    """
    if isinstance(fitted, FitResult):
        model, npar, options = fitted.model, fitted.structure.n_params, options or fitted.structure.options
    elif isinstance(fitted, ModalModel):
        model, npar = fitted, None
    else:
        raise FitError(f"fitted: expected a FitResult or ModalModel, got {type(fitted).__name__}")
    fs = float(fs if fs is not None else getattr(frf, "fs", 0.0) or 0.0)
    if not fs > 0:
        raise FitError(f"fs: expected a sample rate > 0 Hz (pass fs= or an FRF with fs), got {fs}")
    structure = ModalStructure.from_model(model, options, dt=1.0 / fs)
    problem = SMLProblem(structure, frf, band_hz)
    check = sml_check(problem, structure.p0, alpha=alpha, n_params=npar)
    if warn and check.flagged:
        warnings.warn(f"modal fit: normalised residuals too large ({check.summary()}): "
                      f"{_describe_flagged(check.flagged)}", FitWarning, stacklevel=2)
    return check


def _describe_flagged(flagged) -> str:
    by_band: dict = {}
    for d in flagged:
        by_band.setdefault(tuple(d["band_hz"]), []).append(d)
    parts = []
    for band, ds in sorted(by_band.items()):
        outs = sorted({d["output"] for d in ds})
        worst = max(ds, key=lambda d: d["mean"])
        parts.append(f"{band[0]:g}-{band[1]:g} Hz: {len(ds)} elements on outputs {', '.join(outs)} (worst "
                     f"{worst['output']}<-{worst['input']}, mean normalised residual {worst['mean']:.3g} vs "
                     f"{worst['expected']:.3g} expected)")
    return "; ".join(parts)


def _physical_std(structure: ModalStructure, p, cov) -> dict[str, np.ndarray]:
    pf = ca.SX.sym("p", structure.n_params)
    phys = structure.physical_function()
    Jp = np.array(ca.Function("jp", [pf], [ca.jacobian(phys(pf), pf)])(p))
    var = np.sum((Jp @ cov) * Jp, axis=1)
    return structure.split_physical(np.sqrt(np.maximum(var, 0)))


def interior(p0, lo, hi, rel: float = 1e-9) -> np.ndarray:
    """``p0`` moved strictly inside finite bounds, by ``rel`` of their span (at least of 1): the
    trust-region solver starts inside."""
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    eps = rel * np.maximum(span, 1.0)
    return np.minimum(np.maximum(np.asarray(p0, float), lo + eps), hi - eps)


def fit_sml(start, frf, *, fs: float | None = None, options: StructureOptions | None = None,
            settings: SMLSettings | None = None, warn: bool = True) -> FitResult:
    """Refine a modal model on periodic data by sample maximum likelihood (module docstring).

    Parameters
    ----------
    start : ModalModel or FitResult
        Starting point (a previous fit's result keeps its reports and history), e.g. the fit
        to the subspace estimate.
    frf : FRF
        From :func:`workbench.frf.estimate_frf` (period means and joint noise covariance).
    fs : float, optional
        Sample rate (default ``frf.fs``).
    options : StructureOptions, optional
    settings : SMLSettings, optional
    warn : bool
        Emit a :class:`FitWarning` when the fit does not converge or when the self-check
        flags residual cells (channels and band named).

    Returns
    -------
    FitResult
        The refined model; its last report has ``step="sml"`` and ``chi2_per_dof`` the cost
        over its expectation; ``check`` is the self-check at the optimum (:class:`SMLCheck`).
    """
    settings = settings or SMLSettings()
    if not isinstance(settings, SMLSettings):
        raise ConfigError(f"settings: expected SMLSettings, got {type(settings).__name__}")
    start_model, previous, history, first_start = continued_start(start)
    fs = float(fs if fs is not None else getattr(frf, "fs", 0.0) or 0.0)
    if not fs > 0:
        raise FitError(f"fs: expected a sample rate > 0 Hz (pass fs= or an FRF with fs), got {fs}")
    structure = ModalStructure.from_model(start_model, options, dt=1.0 / fs)
    problem = SMLProblem(structure, frf, settings.band_hz, settings.chunk)
    lo, hi = structure.lower, structure.upper
    p0 = interior(structure.p0, lo, hi)
    t0 = time.perf_counter()
    cost0 = problem.cost(p0)
    sol = scipy.optimize.least_squares(problem.residual, p0, jac=problem.jacobian, bounds=(lo, hi), method="trf",
                                       x_scale="jac", ftol=settings.tol, xtol=settings.tol, gtol=settings.tol,
                                       max_nfev=settings.max_iter)
    seconds = time.perf_counter() - t0
    p = sol.x
    converged = bool(sol.status > 0)
    check = sml_check(problem, p, alpha=settings.alpha)
    kappa = parameter_covariance_factor(problem.nu, problem.l) * max(1.0, check.cost_per_dof)
    J = problem.jacobian(p)
    cov = gauss_newton_covariance(J.T @ J, kappa)
    std = _physical_std(structure, p, cov)
    status = {1: "converged (gtol)", 2: "converged (ftol)", 3: "converged (xtol)", 4: "converged (ftol, xtol)",
              0: "max_iter", -1: "failed"}.get(int(sol.status), str(sol.message))
    rep = FitReport("sml", "least_squares-trf", status, converged, int(sol.nfev), seconds, cost0, float(sol.cost),
                    problem.n_residuals, structure.n_params, float(check.cost_per_dof))
    reports = tuple(previous) + (rep,)
    model = structure.to_modal(p)
    result = FitResult(model, std, p, cov, structure, reports, start_model if first_start is None else first_start,
                       all(r.converged for r in reports), tuple(history) + (model,), check)
    if warn and not converged:
        warnings.warn(f"modal fit 'sml' did not converge (least_squares-trf: {status} after {sol.nfev} "
                      f"evaluations); returning its best model, flagged unconverged", FitWarning, stacklevel=2)
    if warn and check.flagged:
        warnings.warn(f"modal fit 'sml': normalised residuals too large ({check.summary()}): "
                      f"{_describe_flagged(check.flagged)}", FitWarning, stacklevel=2)
    return result
