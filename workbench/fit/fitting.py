"""The two modal fits: to a subspace estimate's response, then to the measured FRF.

Both are weighted nonlinear least squares on the complex response, split into real and
imaginary parts, ``cost = 1/2 ||r(p)||^2`` with ``r = w * (G(p) - G_target)``:

1. :func:`fit_to_model` matches an identified (discrete) model on a frequency grid with
   relative weights (each line divided by the Frobenius norm of the target there), starting
   from the modal conversion (:func:`workbench.fit.start.default_start`);
2. :func:`fit_to_frf` refines on the nonparametric FRF with weights ``sqrt(2 / var)`` per element
   and line (``var`` the variance of the complex estimate, so each weighted real residual has unit
   variance: a maximum-likelihood output-error criterion for circular complex noise).

The residual and its Jacobian are CasADi functions (the one-line response ``G(p, w)`` lifted
over the grid with ``map``), built once per structure and grid (:class:`ResponseProblem`) and
reused for every target. Solvers: ``"gauss-newton"`` (Levenberg-Marquardt on the CasADi
Jacobian, bounds by projection) and ``"ipopt"`` (``ca.nlpsol`` with the Gauss-Newton Hessian
``J^T J`` supplied as ``hess_lag``). Standard deviations come from the Jacobian at the optimum:
``cov = s^2 (J^T J)^-1`` with ``s^2 = ||r||^2 / (N - n_p)`` (chi^2 per degree of freedom), mapped to
physical parameters by the delta method.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from .._checks import as_real_array, integer
from ..errors import ConfigError, FitError
from ..frf import relative_error
from ..models import ModalModel, StateSpaceModel
from .start import default_start
from .structure import ModalStructure, StructureOptions

__all__ = [
    "FitSettings", "FitReport", "FitResult", "FitWarning", "ResponseProblem",
    "fit_to_model", "fit_to_frf", "fit_modal", "relative_frf_error", "subspace_fit_grid", "continued_start",
    "gauss_newton_covariance",
]


class FitWarning(UserWarning):
    """A fit stopped without converging; its best model is returned flagged."""


#: Relative cost decrease per iteration at which the first fit (the refinement's start) stops
#: by default (:func:`fit_modal`).
START_TOL = 1e-4


@dataclass(frozen=True, kw_only=True)
class FitSettings:
    """Solver settings shared by both fits.

    Parameters
    ----------
    method : {"gauss-newton", "ipopt"}
        Levenberg-Marquardt on the CasADi Jacobian, or IPOPT with a Gauss-Newton Hessian.
    max_iter : int
        Iteration limit per fit.
    tol : float
        Convergence: relative cost decrease below ``tol`` with a step below ``step_tol``
        (scaled units), or IPOPT's own tolerance.
    n_grid : int
        Log-spaced lines of the first fit's grid (plus lines around each flexible mode).
    band_hz : (float, float) or None
        Lines of the FRF used by the refinement (default: all).
    """

    method: Literal["gauss-newton", "ipopt"] = "gauss-newton"
    max_iter: int = 100
    tol: float = 1e-10
    step_tol: float = 1e-8
    n_grid: int = 400
    band_hz: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.method not in ("gauss-newton", "ipopt"):
            raise ConfigError(f"method: expected 'gauss-newton' or 'ipopt', got {self.method!r}")
        object.__setattr__(self, "max_iter", integer(self.max_iter, "max_iter", ConfigError, low=1))
        if not self.tol > 0:
            raise ConfigError(f"tol: expected > 0, got {self.tol}")
        object.__setattr__(self, "n_grid", integer(self.n_grid, "n_grid", ConfigError, low=10))


@dataclass(frozen=True)
class FitReport:
    """Diagnostics of one fit step.

    ``step`` names it: ``"subspace"`` (the fit to the subspace estimate's response,
    :func:`fit_to_model`) or ``"frf"`` (the refinement on the measured FRF, :func:`fit_to_frf`).
    """

    step: str
    solver: str
    status: str
    converged: bool
    iterations: int
    seconds: float
    cost_start: float
    cost: float
    n_residuals: int
    n_params: int
    chi2_per_dof: float

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True, eq=False)
class FitResult:
    """A fitted modal model with its uncertainties.

    Attributes
    ----------
    model : ModalModel
        The fitted continuous-time model.
    std : dict of str -> ndarray
        Standard deviation of every physical parameter block (same shapes as
        :meth:`ModalStructure.physical`; 0 for fixed entries).
    p, covariance : ndarray
        Scaled parameter vector and its covariance.
    structure : ModalStructure
    reports : tuple of FitReport
        One per fit, in order.
    start : ModalModel
        Where the first fit started.
    converged : bool
        All fits converged.
    history : tuple of ModalModel
        The model after each fit, in order (the last is ``model``).
    check : SMLCheck or None
        The self-check of a sample maximum-likelihood refinement
        (:class:`workbench.fit.sml.SMLCheck`: ``consistent``, ``cost_per_dof``, ``p_value``),
        else None.
    """

    model: ModalModel
    std: dict[str, np.ndarray]
    p: np.ndarray
    covariance: np.ndarray
    structure: ModalStructure
    reports: tuple[FitReport, ...]
    start: ModalModel
    converged: bool
    history: tuple[ModalModel, ...] = ()
    check: Any = None

    @property
    def report(self) -> FitReport:
        """The last fit's report."""
        return self.reports[-1]

    @property
    def frequency_hz_std(self) -> np.ndarray:
        """Standard deviation of each mode's natural frequency in Hz (0 for rigid modes)."""
        return self._per_mode("omega") / (2 * np.pi)

    @property
    def damping_ratio_std(self) -> np.ndarray:
        """Standard deviation of each mode's damping ratio (0 for rigid modes)."""
        return self._per_mode("zeta")

    def _per_mode(self, key: str) -> np.ndarray:
        out = np.zeros(self.model.n_modes)
        for i, nm in enumerate(self.model.mode_names):
            if f"{nm}.{key}" in self.std:
                out[i] = self.std[f"{nm}.{key}"][0]
        if key == "omega" and "rigid.damping" in self.std:  # a viscous mode's omega is its damping rate
            for j, i in enumerate(self.model.integrating()):
                if self.model.kinds[i] == "viscous":
                    out[i] = self.std["rigid.damping"][j]
        return out

    def parameter_table(self) -> list[dict[str, Any]]:
        """Per flexible, real or viscous mode: name, kind, frequency and damping with their std
        (for a viscous mode the frequency of its real pole; its damping ratio is not used)."""
        rows = []
        for i, nm in enumerate(self.model.mode_names):
            if self.model.kinds[i] == "rigid":
                continue
            rows.append(dict(mode=nm, kind=self.model.kinds[i], frequency_hz=float(self.model.frequency_hz[i]),
                             frequency_hz_std=float(self.frequency_hz_std[i]), damping_ratio=float(self.model.zeta[i]),
                             damping_ratio_std=float(self.damping_ratio_std[i])))
        return rows


def _stack(G: np.ndarray) -> np.ndarray:
    """(n_freq, l, m) complex -> (2 l m, n_freq) real, matching ``response_function``."""
    n = G.shape[0]
    flat = G.transpose(0, 2, 1).reshape(n, -1)  # column-major vec per line
    return np.concatenate([flat.real, flat.imag], axis=1).T


class ResponseProblem:
    """Weighted response residual on a fixed grid, built once and reused.

    Per line, one SX function gives the weighted residual's cost, gradient ``J^T r`` and
    Gauss-Newton matrix ``J^T J`` (the line's Jacobian is sparse: each element depends on a
    few parameters); ``map`` with output reduction sums them over the grid, so the full
    Jacobian is never formed. ``target`` and ``weight`` are ``(n_freq, l, m)`` (complex
    target, real weight applied to the real and imaginary parts).
    """

    def __init__(self, structure: ModalStructure, f_hz) -> None:
        f = as_real_array(f_hz, "f_hz", 1, FitError)
        if f.size == 0 or np.any(f <= 0):
            raise FitError(f"f_hz: expected positive frequencies, got {f.size} values")
        self.structure, self.f_hz = structure, f
        l, m = structure.start.n_outputs, structure.start.n_inputs
        self.shape = (f.size, l, m)
        self.n_residuals = 2 * l * m * f.size
        n, k = structure.n_params, 2 * l * m
        G1 = structure.response_function()
        p, w = ca.SX.sym("p", n), ca.SX.sym("w")
        tg, wg = ca.SX.sym("target", k), ca.SX.sym("weight", k)
        r = wg * (G1(p, w) - tg)
        J = ca.jacobian(r, p)
        line = ca.Function("line", [p, w, tg, wg], [0.5 * ca.sumsqr(r), ca.mtimes(J.T, r), ca.mtimes(J.T, J)])
        cost = ca.Function("line_cost", [p, w, tg, wg], [0.5 * ca.sumsqr(r)])
        res = ca.Function("line_res", [p, w, tg, wg], [r])
        self._w = (2 * np.pi * f)[None, :]
        self._gn = line.map("gn", "serial", f.size, [0], [0, 1, 2])
        self._cost = cost.map("cost", "serial", f.size, [0], [0])
        self._res = res.map(f.size)
        self._nlp = None

    def pack(self, target: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        target = np.asarray(target)
        weight = np.broadcast_to(np.asarray(weight, float), self.shape)
        if target.shape != self.shape:
            raise FitError(f"target: expected shape {self.shape}, got {target.shape}")
        if not (np.all(np.isfinite(target)) and np.all(np.isfinite(weight)) and np.all(weight >= 0)):
            raise FitError("target/weight: expected finite values and weights >= 0")
        w = weight.transpose(0, 2, 1).reshape(self.shape[0], -1)
        return _stack(target.astype(complex)), np.concatenate([w, w], axis=1).T

    def cost(self, p, tgt, wgt) -> float:
        return float(self._cost(p, self._w, tgt, wgt))

    def residual(self, p, tgt, wgt) -> np.ndarray:
        """Weighted residual, shape ``(2 l m, n_freq)``."""
        return np.array(self._res(p, self._w, tgt, wgt))

    def gauss_newton(self, p, tgt, wgt) -> tuple[float, np.ndarray, np.ndarray]:
        """``(cost, J^T r, J^T J)`` at ``p``."""
        c, g, H = self._gn(p, self._w, tgt, wgt)
        return float(c), np.array(g).reshape(-1), np.array(H)

    def nlp_solver(self, max_iter: int, tol: float):
        """IPOPT on ``1/2 ||r||^2`` with the Gauss-Newton Hessian (built on first use)."""
        if self._nlp is not None and self._nlp[0] == (max_iter, tol):
            return self._nlp[1]
        n = self.structure.n_params
        k, nf = 2 * self.shape[1] * self.shape[2], self.shape[0]
        x = ca.MX.sym("x", n)
        par = ca.MX.sym("par", 2 * k * nf)
        tgt = ca.reshape(par[: k * nf], k, nf)
        wgt = ca.reshape(par[k * nf:], k, nf)
        c, g, H = self._gn(x, self._w, tgt, wgt)
        f = self._cost(x, self._w, tgt, wgt)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
        hess = ca.Function("hess_gn", [x, par, lam_f, lam_g], [ca.triu(lam_f * H)])
        grad = ca.Function("grad_f", [x, par], [c, g])
        opts = {"hess_lag": hess, "grad_f": grad, "print_time": False,
                "ipopt": {"print_level": 0, "max_iter": max_iter, "tol": tol, "sb": "yes"}}
        S = ca.nlpsol("fit", "ipopt", {"x": x, "p": par, "f": f}, opts)
        self._nlp = ((max_iter, tol), S)
        return S


def _lm(problem: ResponseProblem, tgt, wgt, p0, lo, hi, settings: FitSettings):
    p = np.clip(p0, lo, hi)
    cost, g, H = problem.gauss_newton(p, tgt, wgt)
    cost0 = cost
    mu, status, it = 1e-3, "max_iter", 0
    for it in range(1, settings.max_iter + 1):  # noqa: B007 (the count is returned)
        dH = np.maximum(np.diag(H), 1e-12 * max(np.max(np.diag(H)), 1e-300))
        accepted = False
        while mu < 1e12:
            try:
                dp = -np.linalg.solve(H + mu * np.diag(dH), g)
            except np.linalg.LinAlgError:
                mu *= 10
                continue
            p_new = np.clip(p + dp, lo, hi)
            c_new = problem.cost(p_new, tgt, wgt)
            if np.isfinite(c_new) and c_new <= cost:
                accepted = True
                break
            mu *= 4
        if not accepted:
            status = "stalled (no descent step)"
            break
        step = float(np.max(np.abs(p_new - p)))
        drop = (cost - c_new) / max(cost, 1e-300)
        p = p_new
        cost, g, H = problem.gauss_newton(p, tgt, wgt)
        mu = max(mu / 3, 1e-9)
        if (drop < settings.tol and step < settings.step_tol * 1e3) or step < settings.step_tol:
            status = "converged"
            break
    return p, cost, H, cost0, it, status


def _ipopt(problem: ResponseProblem, tgt, wgt, p0, lo, hi, settings: FitSettings):
    S = problem.nlp_solver(settings.max_iter, max(settings.tol, 1e-12))
    par = np.concatenate([tgt.reshape(-1, order="F"), wgt.reshape(-1, order="F")])
    p0 = np.clip(p0, lo, hi)
    cost0 = problem.cost(p0, tgt, wgt)
    sol = S(x0=p0, p=par, lbx=lo, ubx=hi)
    stats = S.stats()
    p = np.array(sol["x"]).reshape(-1)
    cost, _, H = problem.gauss_newton(p, tgt, wgt)
    ok = bool(stats.get("success", False))
    status = str(stats.get("return_status", "unknown"))
    return p, cost, H, cost0, int(stats.get("iter_count", -1)), status, ok


def _solve(problem, target, weight, p0, settings: FitSettings, step: str):
    st = problem.structure
    tgt, wgt = problem.pack(target, weight)
    lo, hi = st.lower, st.upper
    t0 = time.perf_counter()
    if settings.method == "ipopt":
        p, c, H, c0, it, status, ok = _ipopt(problem, tgt, wgt, p0, lo, hi, settings)
    else:
        p, c, H, c0, it, status = _lm(problem, tgt, wgt, p0, lo, hi, settings)
        ok = status == "converged"
    seconds = time.perf_counter() - t0
    dof = max(problem.n_residuals - st.n_params, 1)
    s2 = 2 * c / dof
    rep = FitReport(step, settings.method, status, ok, it, seconds, c0, c, problem.n_residuals, st.n_params, s2)
    return p, H, s2, rep


def gauss_newton_covariance(JtJ: np.ndarray, kappa: float) -> np.ndarray:
    """``kappa (J^T J)^-1`` from the Gauss-Newton matrix ``JtJ`` (a pseudo-inverse after scaling
    it to a unit diagonal)."""
    d = np.sqrt(np.maximum(np.diag(JtJ), 1e-300))
    return kappa * np.linalg.pinv(JtJ / np.outer(d, d), rcond=1e-12) / np.outer(d, d)


def _uncertainty(structure: ModalStructure, p, JtJ, s2):
    cov = gauss_newton_covariance(JtJ, s2)
    pf = ca.SX.sym("p", structure.n_params)
    phys = structure.physical_function()
    Jp = np.array(ca.Function("jp", [pf], [ca.jacobian(phys(pf), pf)])(p))
    var = np.sum((Jp @ cov) * Jp, axis=1)
    std = structure.split_physical(np.sqrt(np.maximum(var, 0)))
    return cov, std


def _finish(structure, problem, target, weight, p0, settings, step, start, previous=(), history=()):
    p, J, s2, rep = _solve(problem, target, weight, p0, settings, step)
    cov, std = _uncertainty(structure, p, J, s2)
    reports = tuple(previous) + (rep,)
    converged = all(r.converged for r in reports)
    if not rep.converged:
        warnings.warn(f"modal fit '{step}' did not converge ({settings.method}: {rep.status} after "
                      f"{rep.iterations} iterations); returning its best model, flagged unconverged",
                      FitWarning, stacklevel=3)
    model = structure.to_modal(p)
    return FitResult(model, std, p, cov, structure, reports, start, converged, tuple(history) + (model,))


#: The fit to the subspace estimate starts at this many times the estimate's rigid tolerance
#: (see :func:`fit_to_model`).
SUBSPACE_FIT_FACTOR = 10.0


def subspace_fit_grid(model: ModalModel, fs: float, n_grid: int = 400, f_min: float = 1.0) -> np.ndarray:
    """Log-spaced lines from ``f_min`` to 0.45 fs plus 41 lines over +-6 half-power bandwidths
    of every flexible mode of ``model``."""
    f = [np.geomspace(f_min, 0.45 * fs, n_grid)]
    for i in model.indices("flexible"):
        fi, zi = model.frequency_hz[i], model.zeta[i]
        f.append(fi * (1 + np.linspace(-6, 6, 41) * max(zi, 1e-4)))
    f = np.unique(np.concatenate(f))
    return f[(f > 0) & (f < 0.5 * fs)]


def _as_discrete(identified) -> StateSpaceModel:
    model = getattr(identified, "model", identified)
    if not isinstance(model, StateSpaceModel):
        raise FitError(f"identified: expected an Identified result or a StateSpaceModel, "
                       f"got {type(identified).__name__}")
    return model


def fit_to_model(identified, start: ModalModel | None = None, *, fs: float | None = None,
                 options: StructureOptions | None = None, settings: FitSettings | None = None,
                 f_hz=None, f_min: float | None = None) -> FitResult:
    """Fit the modal structure to an identified model's frequency response.

    Parameters
    ----------
    identified : Identified or StateSpaceModel
        The subspace estimate (discrete with ``dt = 1/fs``, or continuous with ``fs`` given).
    start : ModalModel, optional
        Starting point; default :func:`workbench.fit.start.default_start` without an FRF (the
        modal conversion with the estimate's rigid tolerance, cleaned by ``starting_model``;
        rigid modes rebuilt, if needed, from the estimate's own response).
    fs : float, optional
        Sample rate of the data; default ``1/model.dt``.
    f_hz : array_like, optional
        Grid; default :func:`subspace_fit_grid` from ``f_min``.
    f_min : float, optional
        Lowest frequency of the default grid (Hz). Default: :data:`SUBSPACE_FIT_FACTOR` times
        the estimate's rigid tolerance (``Identified.rigid_tol_hz``) when known, else 1 Hz, and
        at most half the lowest flexible frequency of ``start``. The subspace estimate's rigid
        poles scatter up to about that tolerance; a pole pair at ``p`` Hz departs from a double
        integrator by about ``(p / f)^2`` at ``f``, so from ``10 p`` on the estimate is a double
        integrator to about 1 % and does not pull the structured fit off.
    """
    settings = settings or FitSettings()
    model = _as_discrete(identified)
    fs = _fs(fs, model, None)
    if start is None:
        start = _convert(identified, None, fs)
    structure = ModalStructure.from_model(start, options, dt=1.0 / fs)
    if f_min is None:
        tol = getattr(identified, "rigid_tol_hz", None)
        f_min = 1.0 if tol is None else SUBSPACE_FIT_FACTOR * float(tol)
        flex = start.frequency_hz[start.indices("flexible")]
        if flex.size:
            f_min = min(f_min, 0.5 * float(flex.min()))
    if f_hz is None:
        f = subspace_fit_grid(start, fs, settings.n_grid, f_min)
    else:
        f = as_real_array(f_hz, "f_hz", 1, FitError)
    target = model.frequency_response(f) if model.is_discrete else model.c2d(1.0 / fs).frequency_response(f)
    norm = np.linalg.norm(target, axis=(1, 2))
    weight = 1.0 / np.maximum(norm, 1e-300)[:, None, None] / np.sqrt(target[0].size)
    problem = ResponseProblem(structure, f)
    return _finish(structure, problem, target, weight, structure.p0, settings, "subspace", start)


def frf_weight(frf) -> np.ndarray:
    """``sqrt(2 / var)`` per line and element (zero-variance entries floored at 1e-6 x median)."""
    var = np.asarray(frf.var, float)
    if np.any(var < 0) or not np.all(np.isfinite(var)):
        raise FitError("frf.var: expected finite variances >= 0")
    floor = 1e-6 * np.median(var[var > 0]) if np.any(var > 0) else 1.0
    return np.sqrt(2.0 / np.maximum(var, floor))


def _frf_lines(frf, band_hz):
    f = as_real_array(frf.f_hz, "frf.f_hz", 1, FitError)
    G = np.asarray(frf.G)
    if G.ndim != 3 or G.shape[0] != f.size or np.shape(frf.var) != G.shape:
        raise FitError(f"frf: expected G and var shaped (n_freq, l, m) with n_freq = {f.size}, got "
                       f"{G.shape} and {np.shape(frf.var)}")
    keep = f > 0
    if band_hz is not None:
        keep &= (f >= band_hz[0]) & (f <= band_hz[1])
    if not np.any(keep):
        raise FitError(f"band_hz: no FRF lines in {band_hz}")
    return keep


def continued_start(start) -> tuple[ModalModel, tuple, tuple, ModalModel | None]:
    """What a refinement continues from: ``(model, earlier reports, earlier models, first start)``.

    ``start`` is a :class:`ModalModel` (a fresh start) or the :class:`FitResult` of an earlier
    fit, whose reports and history the refinement's result carries on.
    """
    if isinstance(start, FitResult):
        return start.model, start.reports, start.history, start.start
    if isinstance(start, ModalModel):
        return start, (), (), None
    raise FitError(f"start: expected a ModalModel or FitResult, got {type(start).__name__}")


def fit_to_frf(start, frf, *, fs: float | None = None, options: StructureOptions | None = None,
               settings: FitSettings | None = None, problem: ResponseProblem | None = None) -> FitResult:
    """Refine a modal model on a nonparametric FRF (inverse-variance weighted output error).

    Parameters
    ----------
    start : ModalModel or FitResult
        Starting point (a previous fit's result keeps its reports).
    frf : FRF
        Any object with ``f_hz`` (n_freq,), ``G`` and ``var`` (n_freq, l, m); ``fs`` from
        ``frf.fs`` unless given.
    problem : ResponseProblem, optional
        A problem built earlier on the same structure and lines (reused: no rebuild).
    """
    settings = settings or FitSettings()
    start_model, previous, history, first_start = continued_start(start)
    fs = _fs(fs, None, frf)
    keep = _frf_lines(frf, settings.band_hz)
    f = np.asarray(frf.f_hz, float)[keep]
    if problem is None:
        structure = ModalStructure.from_model(start_model, options, dt=1.0 / fs)
        problem = ResponseProblem(structure, f)
    else:
        structure = problem.structure
        if problem.f_hz.shape != f.shape or not np.allclose(problem.f_hz, f):
            raise FitError("problem: built on other lines than this FRF's")
    p0 = _p_for(structure, start_model)
    weight = frf_weight(frf)[keep]
    return _finish(structure, problem, np.asarray(frf.G)[keep], weight, p0, settings, "frf",
                   start_model if first_start is None else first_start, previous, history)


def _p_for(structure: ModalStructure, model: ModalModel) -> np.ndarray:
    """Scaled vector of ``model`` in ``structure`` (same modes; structure's fixed entries kept)."""
    if model is structure.start:
        return structure.p0
    other = ModalStructure.from_model(model, structure.options, dt=structure.dt)
    p = []
    for b, ob in zip(structure.blocks, other.blocks):
        if b.name != ob.name:
            raise FitError(f"start: its modes do not match the structure ({ob.name} vs {b.name})")
        vals = ob.start.reshape(-1, order="F")[b.free.reshape(-1, order="F")]
        if b.transform == "log":
            p.append(np.log(vals / b.start.reshape(-1, order="F")[b.free.reshape(-1, order="F")]))
        else:
            scale = np.broadcast_to(b.scale, b.start.shape).reshape(-1, order="F")
            p.append(vals / scale[b.free.reshape(-1, order="F")])
    return np.concatenate(p)


def _fs(fs, model, frf) -> float:
    if fs is not None:
        if not fs > 0:
            raise FitError(f"fs: expected a sample rate > 0 Hz, got {fs}")
        return float(fs)
    if model is not None and model.is_discrete:
        return 1.0 / model.dt
    if frf is not None and getattr(frf, "fs", None):
        return float(frf.fs)
    raise FitError("fs: the sample rate is unknown; pass fs= (the model is continuous and the FRF has no fs)")


def _convert(identified, frf, fs: float) -> ModalModel:
    """The default start: :func:`workbench.fit.start.default_start` (the estimate's modal
    conversion with its own rigid tolerance, cleaned by ``starting_model``)."""
    return default_start(identified, frf, fs)[0]


def fit_modal(identified, frf, *, start: ModalModel | None = None, fs: float | None = None,
              options: StructureOptions | None = None, settings: FitSettings | None = None,
              refine_settings: FitSettings | None = None, refine="frf") -> FitResult:
    """Both fits: the subspace estimate's response, then the measured data (module docstring).

    Parameters
    ----------
    identified : Identified or StateSpaceModel
        Subspace estimate (``.model`` discrete at the data's rate).
    frf : FRF
        Nonparametric FRF of the same data (``f_hz``, ``G``, ``var``).
    start : ModalModel, optional
        Starting modal model; default :func:`workbench.fit.start.default_start`: the modal
        conversion of the estimate with its own rigid tolerance (``Identified.rigid_tol_hz``),
        cleaned by :func:`workbench.fit.start.starting_model` against ``frf`` -- the start
        :func:`workbench.fit.dataset.fit_dataset` uses.
    settings, refine_settings : FitSettings, optional
        Settings of the first fit and the output-error refinement (given ``settings`` serve
        both). By default the first fit, which only makes the refinement's start, stops at a
        relative cost decrease of :data:`START_TOL` per iteration: on a noisy estimate its
        Gauss-Newton steps otherwise crawl along poorly determined output coefficients for
        their whole iteration limit, for a cost change of a few 1e-5, which the refinement
        makes on the data anyway (it ends at the same optimum from either start); the
        refinement keeps :class:`FitSettings`' tolerance.
    refine : "frf" or callable
        The refinement: ``"frf"``, the output error on ``G_hat`` weighted by its inverse
        variance (:func:`fit_to_frf`), or a function called as
        ``refine(first, frf, fs=fs, options=options)`` that returns a :class:`FitResult`, e.g.
        :func:`workbench.fit.sml.fit_sml`, the sample maximum-likelihood fit on the period means
        and the joint (y, u) noise covariance (``docs/fit.md``): consistent where ``u``'s SNR is
        low and checked against its own distribution (``result.check``).
        :func:`workbench.fit.fit_dataset` takes ``refine="sml"`` for it.

    Returns
    -------
    FitResult
        The refined model; ``reports`` holds both fits; ``converged`` is False (with a
        :class:`FitWarning`) when either did not converge.
    """
    if not (refine == "frf" or callable(refine)):
        raise ConfigError(f"refine: expected 'frf' or a refinement function (e.g. workbench.fit.sml.fit_sml), "
                          f"got {refine!r}")
    refine_settings = refine_settings or settings or FitSettings()
    settings = settings or FitSettings(tol=START_TOL)
    model = _as_discrete(identified)
    fs = _fs(fs, model if model.is_discrete else None, frf)
    if start is None:
        start = _convert(identified, frf, fs)
    first = fit_to_model(identified, start, fs=fs, options=options, settings=settings)
    if callable(refine):
        return refine(first, frf, fs=fs, options=options)
    return fit_to_frf(first, frf, fs=fs, options=options, settings=refine_settings)


def relative_frf_error(model: ModalModel, G_ref: np.ndarray, f_hz, fs: float | None = None) -> np.ndarray:
    """Per line ``||G_model - G_ref||_F / ||G_ref||_F`` (ZOH response at ``fs`` if given)."""
    f = as_real_array(f_hz, "f_hz", 1, FitError)
    ss = model.to_statespace()
    G = ss.c2d(1.0 / fs).frequency_response(f) if fs else ss.frequency_response(f)
    return relative_error(G, G_ref)
