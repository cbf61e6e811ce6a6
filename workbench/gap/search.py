"""Fit every candidate, test it, name the winner, repeat on the augmented model.

One round, on the current model (nominal plus the effects found so far):

1. every candidate of :mod:`workbench.gap.candidates` is fitted by sample maximum likelihood on
   the measured lines with only its own parameters free (:func:`fit_candidate`), so the effect
   is named rather than absorbed by a refit of the whole model;
2. each is tested by the likelihood ratio ``LR = (q / nu) 2 (V_0 - V_1)`` against chi-square
   with as many degrees of freedom as the candidate has parameters (``q / nu`` corrects for the
   estimated noise covariance), at level ``alpha / n_candidates`` (Bonferroni: the round's
   family of tests keeps its false-alarm rate at ``alpha``), and with a positive score (below);
   a fit with a parameter at a bound of its search (:func:`workbench.gap.check.bound_flags`) is
   not accepted, however large its likelihood ratio (an implausible explanation);
3. among the significant candidates the winner has the best Bayesian information criterion
   gain, ``score = LR - k ln(N)`` (``N`` real residuals): the right effect explains the
   residual with the fewest parameters.

Rounds repeat until no candidate is significant (``none``) or ``max_effects`` are found; the
effects found are then refined together, and their parameters reported with standard
deviations (``nu^2 / (q^2 - 1)`` times the inverse Gauss-Newton matrix, as the SML fit).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.stats

from .. import effects as fx
from ..fit.fitting import gauss_newton_covariance
from ..fit.sml import interior
from .candidates import Candidate, Context
from .check import bound_flags

__all__ = ["CandidateFit", "fit_candidate", "select", "joint_refit", "flatten_numeric"]


@dataclass(frozen=True, eq=False)
class CandidateFit:
    """A fitted candidate: its parameters, cost and test against the current model."""

    candidate: Candidate
    x: np.ndarray
    cost: float
    cost0: float
    lr: float
    p_value: float
    score: float
    significant: bool
    effect: fx.Effect
    parameters: dict
    parameter_std: dict
    converged: bool
    n_evaluations: int
    implausible: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.candidate.effect

    def as_dict(self) -> dict:
        return {"effect": self.candidate.effect, "target": self.candidate.target, "score": float(self.score),
                "lr": float(self.lr), "p_value": float(self.p_value), "n_params": self.candidate.n_params,
                "significant": bool(self.significant), "cost": float(self.cost), "parameters": self.parameters,
                "parameter_std": self.parameter_std, "implausible": list(self.implausible)}


def flatten_numeric(d: dict) -> tuple[list[str], np.ndarray]:
    """Keys and values of the numeric leaves of a parameter dict (lists flattened in order)."""
    keys, vals = [], []
    for k, v in d.items():
        if isinstance(v, (bool, str, int)) or v is None:
            continue
        try:
            a = np.asarray(v, float).reshape(-1) if np.ndim(v) else np.asarray([v], float)
        except (TypeError, ValueError):  # names, mixed lists: not a numeric leaf
            continue
        keys.append(k)
        vals.append(a)
    return keys, (np.concatenate(vals) if vals else np.zeros(0))


def _std_like(d: dict, keys: list[str], std: np.ndarray) -> dict:
    out, s = {}, 0
    for k in keys:
        v = d[k]
        n = int(np.size(v))
        part = std[s:s + n]
        out[k] = part.reshape(np.shape(v)).tolist() if np.ndim(v) else float(part[0])
        s += n
    return out


def _interior(x, lo, hi):
    return interior(x, lo, hi, rel=1e-7)


def physical_std(physical, x: np.ndarray, cov: np.ndarray) -> dict:
    """Delta-method standard deviations of the numeric values of ``physical(x)``."""
    base = physical(x)
    keys, v0 = flatten_numeric(base)
    J = np.empty((v0.size, x.size))
    for i in range(x.size):
        h = 1e-6 * max(1.0, abs(x[i]))
        xp = x.copy()
        xp[i] += h
        J[:, i] = (flatten_numeric(physical(xp))[1] - v0) / h
    var = np.einsum("ij,jk,ik->i", J, cov, J)
    return _std_like(base, keys, np.sqrt(np.maximum(var, 0.0)))


def _covariance(ctx: Context, J: np.ndarray, cost: float, n_params: int) -> np.ndarray:
    lines = ctx.lines
    kappa = lines.covariance_factor * max(1.0, lines.normalised_from_cost(cost, n_params))
    return gauss_newton_covariance(J.T @ J, kappa)


#: Relative tolerance of a candidate's fit (cost, step and gradient).
TOL = 1e-8


def _least_squares(fun, starts, lo, hi, max_nfev: int):
    best, nfev = None, 0
    for x0 in starts:
        x0 = _interior(x0, lo, hi)
        try:
            sol = scipy.optimize.least_squares(fun, x0, bounds=(lo, hi), method="trf", x_scale="jac",
                                               ftol=TOL, xtol=TOL, gtol=TOL, max_nfev=max_nfev)
        except (ValueError, np.linalg.LinAlgError):
            continue
        nfev += int(sol.nfev)
        if best is None or sol.cost < best.cost:
            best = sol
    return best, nfev


def fit_candidate(ctx: Context, cand: Candidate, cost0: float, *, level: float, max_nfev: int = 60) -> CandidateFit:
    """Fit ``cand`` on ``ctx`` and test it against the current model (cost ``cost0``)."""
    lines = ctx.lines

    def fun(x):
        try:
            return lines.residual(cand.response(ctx, x))
        except Exception:  # noqa: BLE001 - outside the effect's domain: a large, finite residual
            return np.full(lines.n_real, 1e6)

    starts = list(cand.starts)
    if len(starts) > 2:                  # the two best starting points only
        costs = [0.5 * float(np.sum(fun(_interior(x, cand.lower, cand.upper)) ** 2)) for x in starts]
        starts = [starts[i] for i in np.argsort(costs)[:2]]
    sol, nfev = _least_squares(fun, starts, cand.lower, cand.upper, max_nfev)
    if sol is None:
        x, cost, J, ok = np.asarray(cand.starts[0], float), cost0, None, False
    else:
        x, cost, J, ok = sol.x, float(sol.cost), sol.jac, bool(sol.status > 0)
    lr = max(0.0, 2.0 * (cost0 - cost) * lines.lr_scale)
    k = cand.n_params
    p = min(1.0, cand.selection * float(scipy.stats.chi2.sf(lr, k)))
    score = lr - k * np.log(lines.n_real)
    params = cand.physical(x)
    std = physical_std(cand.physical, x, _covariance(ctx, J, cost, k)) if J is not None else {}
    # a fit with a parameter at the bound of its search is no physical explanation: not accepted
    flags = tuple(bound_flags(cand, x))
    return CandidateFit(cand, x, cost, cost0, lr, p, float(score), bool(p < level and score > 0 and not flags),
                        cand.build(x), params, std, ok, nfev, flags)


def select(fits: list[CandidateFit]) -> CandidateFit | None:
    """The winner of a round: the significant candidate with the best score (None: ``none``)."""
    sig = [f for f in fits if f.significant]
    return max(sig, key=lambda f: f.score) if sig else None


@dataclass(frozen=True, eq=False)
class JointFit:
    """The effects found, refined together."""

    effects: tuple
    parameters: tuple[dict, ...]
    parameter_std: tuple[dict, ...]
    cost: float
    n_params: int
    x: np.ndarray = field(repr=False)


def joint_refit(ctx0: Context, fits: list[CandidateFit], *, max_nfev: int = 80) -> JointFit:
    """Refine the parameters of every effect found at once (nominal model fixed)."""
    cands = [f.candidate for f in fits]
    sizes = [c.n_params for c in cands]
    cuts = np.cumsum([0] + sizes)
    lines = ctx0.lines

    def effects(x):
        return tuple(c.build(x[a:b]) for c, a, b in zip(cands, cuts[:-1], cuts[1:]))

    def fun(x):
        try:
            return lines.residual(ctx0.response(effects(x)))
        except Exception:  # noqa: BLE001
            return np.full(lines.n_real, 1e6)

    x0 = np.concatenate([f.x for f in fits])
    lo = np.concatenate([c.lower for c in cands])
    hi = np.concatenate([c.upper for c in cands])
    sol, _ = _least_squares(fun, [x0], lo, hi, max_nfev)
    if sol is None or sol.cost > fits[-1].cost:
        x, cost, J = x0, fits[-1].cost, None
    else:
        x, cost, J = sol.x, float(sol.cost), sol.jac
    n = int(cuts[-1])
    cov = _covariance(ctx0, J, cost, n) if J is not None else None
    params, stds = [], []
    for c, a, b in zip(cands, cuts[:-1], cuts[1:]):
        params.append(c.physical(x[a:b]))
        stds.append(physical_std(c.physical, x[a:b], cov[a:b, a:b]) if cov is not None else {})
    return JointFit(effects(x), tuple(params), tuple(stds), cost, n, x)
