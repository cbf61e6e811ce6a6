"""The automatic model order chosen by what predicts (open-loop, non-periodic records).

:func:`order_by_validation`: the subspace step on all but a held-out part of every experiment
(its last part, then its first), the simulation of the held-out part (initial state by least
squares, :func:`~workbench.identify.simulation_vaf`) for every candidate order. The estimate that
simulates the held-out parts best is also balanced-truncated to every smaller number of states
(:func:`balanced_truncations`): on a short noisy record the subspace estimate of a low order is
biased, while the truncation of a higher-order estimate keeps what it predicts. For every number
of states the better of the two (direct estimate or truncation) is its score; the smallest number
of states whose held-out error is above the smallest by at most one standard error of the paired
difference (:func:`paired_error_se`, the one-standard-error rule of cross-validation) and
:data:`VALIDATION_MIN_GAIN_PERCENT` is chosen, then made the same way from the whole record
(:func:`reestimate_stable`, the truncation if it simulates the record better than the direct
estimate of as many states). The criterion per candidate order is the evidence
(:class:`OrderSelection`).

A candidate with poles outside the unit circle (the structure is stable) is reflected into it
only when the reflected model simulates the held-out part no worse; otherwise it is no
candidate: unstable poles lower the order instead of being reflected.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from ..models import StateSpaceModel
from ._simulation import simulation_residual, simulation_vaf
from ._subspace import (
    DeterministicData,
    OrderEstimate,
    SubspaceSVD,
    model_of_order,
    subspace_svd,
)

__all__ = ["OrderSelection", "order_by_validation", "reestimate_stable", "balanced_truncations", "paired_error_se",
           "VALIDATION_FRACTION", "VALIDATION_MIN_SAMPLES", "VALIDATION_MIN_GAIN_PERCENT", "VALIDATION_STANDARD_ERRORS",
           "error_tolerance"]

#: Fraction of every experiment's samples held out by :func:`order_by_validation`: its last part
#: (estimated on the rest), and then its first part (estimated on the rest).
VALIDATION_FRACTION = 0.2
#: More states are worth it only when they lower the held-out error by more than
#: :data:`VALIDATION_STANDARD_ERRORS` standard errors of the paired difference and by more than this
#: (percent of the output power, VAF points): finer differences are far below what the use of a
#: model tells apart (short-record comparisons are made at 1 point).
VALIDATION_MIN_GAIN_PERCENT = 0.1
#: Fewer held-out samples than this per experiment: no validation (the singular-value rule).
VALIDATION_MIN_SAMPLES = 40
#: The one-standard-error rule (Hastie, Tibshirani and Friedman, *The Elements of Statistical
#: Learning*, 7.10): the most parsimonious model whose cross-validated error is within one standard
#: error of the smallest; here the standard error of the paired difference of the two errors.
VALIDATION_STANDARD_ERRORS = 1.0


@dataclass(frozen=True, eq=False)
class OrderSelection:
    """The automatic order and its evidence.

    Attributes
    ----------
    criterion : str
        ``"validation"`` (``values``: held-out simulation VAF, percent, higher is better).
    order : int
        The chosen order.
    orders : tuple of int
        The candidate orders.
    values : tuple of float or None
        The criterion per candidate order (None: not a candidate, e.g. unstable).
    unstable : tuple of int
        Candidate orders whose estimate had poles outside the unit circle that the reflection
        into it would change (the reflected model simulates worse): no candidates.
    reflected : tuple of int
        Candidate orders whose poles outside the unit circle were reflected into it, the
        reflected model simulating no worse (poles within their uncertainty of the circle).
    estimated_order : int
        The order of the estimate the chosen model is made from: ``order`` for a direct estimate,
        the best-scoring order when the chosen model is its balanced truncation.
    reduced_values : tuple of float or None
        Held-out simulation VAF (percent) of the best-scoring estimate balanced-truncated to
        1, 2, ... states (None: no truncation of that size).
    details : dict
        Held-out samples, estimation samples, horizon, tolerance (the relative one used to accept
        a reflection), paired_tolerance (the chosen size's margin, relative error power), best
        order, route (``"estimate"`` or ``"truncation"``).
    note : str
        One sentence for the notes.
    """

    criterion: str
    order: int
    orders: tuple[int, ...]
    values: tuple[float | None, ...]
    unstable: tuple[int, ...] = ()
    reflected: tuple[int, ...] = ()
    estimated_order: int = 0
    reduced_values: tuple[float | None, ...] = ()
    details: dict = field(default_factory=dict)
    note: str = ""

    def to_dict(self) -> dict:
        """A JSON-ready record (finite numbers or None)."""
        def num(v):
            return None if v is None or not np.isfinite(v) else float(v)

        return {"criterion": self.criterion, "order": int(self.order), "orders": [int(n) for n in self.orders],
                "values": [num(v) for v in self.values], "unstable": [int(n) for n in self.unstable],
                "reflected": [int(n) for n in self.reflected], "estimated_order": int(self.estimated_order),
                "reduced_values": [num(v) for v in self.reduced_values],
                **{k: (num(v) if isinstance(v, float) else v) for k, v in self.details.items()}}


def order_by_validation(data: DeterministicData, *, fs: float, horizon: int, max_order: int | None,
                        weighting: str, feedthrough: bool, bd_weighting: str, stable_beyond_hz: float | None,
                        horizon_for: callable) -> OrderSelection | None:
    """The smallest number of states that simulates the held-out parts of the record as well as
    the best estimate (see the module's description).

    The last :data:`VALIDATION_FRACTION` of every experiment is held out, then the first. For each
    candidate order (1 up to what the estimation part's horizon supports, at most ``max_order``)
    the subspace model is estimated on the rest and simulated on the held-out part (initial state
    by least squares); the score is the held-out error power relative to the output power,
    averaged over the outputs and the two folds. The best-scoring estimate (order
    ``estimated_order`` of the result when the truncation is chosen) is balanced-truncated to
    every smaller number of states and scored the same way (``reduced_values``). With
    ``stable_beyond_hz`` (a stable structure) an estimate with poles outside the unit circle is
    no candidate unless its reflection simulates the held-out part no worse.

    ``horizon_for(n_samples)`` gives the horizon for an estimation part of that length. Returns
    None when the record is too short to hold out :data:`VALIDATION_MIN_SAMPLES` samples.
    """
    E, N, _ = data.u.shape
    l = data.y.shape[2]
    n_val = int(round(VALIDATION_FRACTION * N))
    if n_val < VALIDATION_MIN_SAMPLES:
        return None
    i_est = min(horizon, horizon_for(N - n_val))
    if i_est < 2:
        return None
    folds = [(slice(0, N - n_val), slice(N - n_val, N)), (slice(n_val, N), slice(0, n_val))]
    svds = []
    for est_part, _ in folds:
        part = DeterministicData(data.u[:, est_part], data.y[:, est_part], data.input_names, data.output_names)
        try:
            svds.append(subspace_svd(part, fs=fs, horizon=i_est, weighting=weighting))
        except Exception:  # a part alone cannot be identified (e.g. a channel without signal)
            return None
    n_hi = min(svd.n_max for svd in svds)
    n_hi = n_hi if max_order is None else min(n_hi, max_order)
    orders = tuple(range(1, max(n_hi, 1) + 1))
    errors: list[float | None] = []
    vafs: list[float | None] = []
    unstable: list[int] = []
    reflected: list[int] = []
    kw = dict(feedthrough=feedthrough, bd_weighting=bd_weighting, stable_beyond_hz=stable_beyond_hz)
    tol_reflect = 2.0 * np.sqrt(2.0 / (E * 2 * n_val * l))  # two standard errors of a white residual's power
    used: dict[tuple[int, int], StateSpaceModel] = {}  # the model scored, per (order, fold)
    for n in orders:
        errs: list[float] | None = []
        for f, (svd, (_, val_part)) in enumerate(zip(svds, folds)):
            u_val, y_val = data.u[:, val_part], data.y[:, val_part]
            cand = model_of_order(svd, n, reflect=False, simulate=False, **kw)
            err = _error(cand, u_val, y_val)
            used[(n, f)] = cand.model
            if cand.unstable:
                refl = model_of_order(svd, n, reflect=True, simulate=False, **kw)
                err_refl = _error(refl, u_val, y_val)
                if not err_refl <= err * (1.0 + tol_reflect):  # the reflection changes what the model predicts
                    errs = None
                    break
                err, used[(n, f)] = err_refl, refl.model
                if n not in reflected:
                    reflected.append(n)
            dof = u_val.shape[0] * u_val.shape[1] * y_val.shape[2]
            err = err * dof / max(dof - n, 1)  # the fitted initial state takes n of the held-out samples
            errs.append(err)
        if errs is None:
            unstable.append(n)
            if n in reflected:
                reflected.remove(n)
            errors.append(None)
            vafs.append(None)
            continue
        err = float(np.mean(errs))
        errors.append(err)
        vafs.append(100.0 * (1.0 - err) if np.isfinite(err) else None)
    finite = [(e, n) for e, n in zip(errors, orders) if e is not None and np.isfinite(e)]
    if not finite:
        return None
    n_est = min(finite)[1]
    # the estimate that predicts best, balanced-truncated to every lower order, on the same folds
    reduced: list[float | None] = []
    fold_models = [used[(n_est, f)] for f in range(len(svds))]
    truncations = [balanced_truncations(M, range(1, n_est + 1)) for M in fold_models]
    for k in range(1, n_est + 1):
        errs = []
        for tr, (_, val_part) in zip(truncations, folds):
            if tr is None or k not in tr[0]:
                errs = None
                break
            u_val, y_val = data.u[:, val_part], data.y[:, val_part]
            dof = u_val.shape[0] * u_val.shape[1] * y_val.shape[2]
            errs.append(_error_of(tr[0][k], u_val, y_val) * dof / max(dof - k, 1))
        err = float(np.mean(errs)) if errs is not None else np.inf
        reduced.append(100.0 * (1.0 - err) if np.isfinite(err) else None)
    # per number of states k: the direct order-k estimate or the truncated order-n_est one, whichever
    # simulates the held-out parts better
    direct = {n: e for e, n in finite}
    score: dict[int, tuple[float, str]] = {}
    for k in range(1, n_est + 1):
        opts = [(direct[k], "estimate")] if k in direct else []
        if reduced[k - 1] is not None and k < n_est:  # at n_est the truncation is the estimate itself
            opts.append(((100.0 - reduced[k - 1]) / 100.0, "truncation"))
        if opts:
            score[k] = min(opts)
    best = min(e for e, _ in score.values())
    k_best = min(k for k, (e, _) in score.items() if e == best)

    def fold_model(k: int, route: str, f: int):
        if route == "truncation":
            return truncations[f][0][k]
        return used[(k, f)]

    def residuals(k: int) -> list[np.ndarray | None]:
        return [simulation_residual(fold_model(k, score[k][1], f), data.u[:, v], data.y[:, v])
                for f, (_, v) in enumerate(folds)]

    ref = residuals(k_best)
    scaled_ref = [np.zeros_like(data.y[:, v]) if r is None else
                  r / np.maximum(np.sqrt(np.mean(r**2, axis=(0, 1))), 1e-300) for r, (_, v) in zip(ref, folds)]
    reflect_tol = error_tolerance(np.concatenate(scaled_ref, axis=1))
    gain = VALIDATION_MIN_GAIN_PERCENT / 100.0
    chosen, tol = k_best, 0.0
    for k in sorted(score):
        if k >= k_best:
            break
        diff = score[k][0] - best
        if diff > 0.5:  # far worse than the best: no test needed
            continue
        se = paired_error_se(residuals(k), ref, [data.y[:, v] for _, v in folds])
        if diff <= VALIDATION_STANDARD_ERRORS * se + gain:
            chosen, tol = k, VALIDATION_STANDARD_ERRORS * se
            break
    route = score[chosen][1]
    v_chosen = 100.0 * (1.0 - score[chosen][0])
    how = (f"balanced-truncated to {chosen} states it gives {v_chosen:.2f} %" if route == "truncation" else
           f"the order-{chosen} estimate gives {v_chosen:.2f} %")
    note = (f"order: {chosen} chosen by validation (estimated on {N - n_val} samples of each experiment, simulated "
            f"on the {n_val} held out, the last and then the first: the order-{n_est} estimate simulates them best, "
            f"VAF {vafs[orders.index(n_est)]:.2f} %; {how}, the smallest number of states whose held-out error is "
            f"above the smallest by at most {VALIDATION_STANDARD_ERRORS:g} standard error(s) of the paired "
            f"difference, {100 * tol:.2f} points, and {VALIDATION_MIN_GAIN_PERCENT:g} point), "
            + (f"then estimated at order {n_est} on the whole record and truncated to {chosen} states"
               if route == "truncation" else "then estimated on the whole record"))
    if unstable:
        note += (f"; orders {_ranges(unstable)} had poles outside the unit circle whose reflection simulates "
                 f"worse and were no candidates")
    if reflected:
        note += (f"; orders {_ranges(reflected)} had poles just outside the unit circle, reflected (the held-out "
                 f"simulation no worse)")
    return OrderSelection(criterion="validation", order=chosen, orders=orders, values=tuple(vafs),
                          unstable=tuple(unstable), reflected=tuple(reflected),
                          estimated_order=n_est if route == "truncation" else chosen,
                          reduced_values=tuple(reduced),
                          details={"estimation_samples": int(N - n_val), "validation_samples": int(n_val),
                                   "horizon": int(i_est), "tolerance": float(reflect_tol),
                                   "paired_tolerance": float(tol),
                                   "best_order": int(n_est), "route": route},
                          note=note)


def balanced_truncations(model: StateSpaceModel, orders) -> tuple[dict[int, StateSpaceModel], np.ndarray] | None:
    """Balanced truncations of a stable discrete ``model`` to each of ``orders``, and its Hankel
    singular values.

    The square-root method: the Gramians ``P``, ``Q`` from the discrete Lyapunov equations
    ``P = A P A^T + B B^T``, ``Q = A^T Q A + C^T C``, factored ``P = Lp Lp^T``, ``Q = Lq Lq^T``;
    ``Lq^T Lp = U S V^T``; the order-``k`` model is ``(Ti A T, Ti B, C T, D)`` with
    ``T = Lp V_k S_k^-1/2`` and ``Ti = S_k^-1/2 U_k^T Lq^T``. Orders whose Hankel singular value is
    zero (to round-off) are left out. Returns None for a model with a pole on or outside the
    unit circle (no Gramians) or a non-finite result.

    Examples
    --------
    >>> A = np.diag([0.9, 0.5]); B = np.array([[1.0], [0.01]]); C = np.array([[1.0, 1.0]])
    >>> tr, hsv = balanced_truncations(StateSpaceModel(A, B, C, np.zeros((1, 1)), 1.0), [1])
    >>> round(float(tr[1].A[0, 0]), 3), bool(hsv[1] < 1e-2 * hsv[0])
    (0.9, True)
    """
    A, B, C, D = model.A, model.B, model.C, model.D
    n = A.shape[0]
    if n == 0 or not np.all(np.isfinite(A)) or np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        return None
    try:
        P = scipy.linalg.solve_discrete_lyapunov(A, B @ B.T)
        Q = scipy.linalg.solve_discrete_lyapunov(A.T, C.T @ C)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Q))):
        return None
    Lp, Lq = _psd_factor(P), _psd_factor(Q)
    U, hsv, Vt = np.linalg.svd(Lq.T @ Lp)
    out: dict[int, StateSpaceModel] = {}
    for k in orders:
        if not 1 <= k <= n or hsv[k - 1] <= 1e-12 * hsv[0]:
            continue
        scale = 1.0 / np.sqrt(hsv[:k])
        T = (Lp @ Vt[:k].T) * scale[None, :]
        Ti = (U[:, :k] * scale[None, :]).T @ Lq.T
        out[int(k)] = StateSpaceModel(Ti @ A @ T, Ti @ B, C @ T, D, model.dt, input_names=model.input_names,
                                      output_names=model.output_names)
    return out, hsv


def _psd_factor(P: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^T = P`` for a symmetric positive semi-definite ``P`` (negative round-off
    eigenvalues set to zero)."""
    ev, V = np.linalg.eigh(0.5 * (P + P.T))
    return V * np.sqrt(np.maximum(ev, 0.0))[None, :]


def _error(est: OrderEstimate, u: np.ndarray, y: np.ndarray) -> float:
    """Simulation error power of ``est`` on the held-out ``u``, ``y`` relative to the output power
    (initial state by least squares, :func:`~workbench.identify.simulation_vaf`), averaged over the
    outputs; ``inf`` when the simulation overflows."""
    return _error_of(est.model, u, y)


def _error_of(model: StateSpaceModel, u: np.ndarray, y: np.ndarray) -> float:
    """:func:`_error` of a model."""
    vaf = simulation_vaf(model, u, y)
    return float(np.mean(1.0 - vaf / 100.0)) if np.all(np.isfinite(vaf)) else np.inf


def paired_error_se(res: list[np.ndarray | None], ref: list[np.ndarray | None], ys: list[np.ndarray]) -> float:
    """The standard error of the difference of two models' held-out errors (relative error power,
    averaged over the outputs and the folds), from their residuals on the same held-out parts.

    Per fold the difference ``d_t = mean_c (r_t,c^2 - ref_t,c^2) / P_c`` (``P_c`` the output's power)
    has the variance of its mean ``(1 / N) sum_|j|<L (1 - |j| / L) gamma_j`` (its autocovariance
    with Bartlett weights, ``L = N / 4``: the residuals of lightly damped modes are narrow-band and
    their squares correlated over many samples; divided by ``1 - L / N``, the bias of the
    mean-removed estimate for a white ``d``); the folds' means are averaged. A common residual
    component (the noise, what neither model explains) cancels in ``d``: the paired difference
    is far better determined than either error. ``inf`` when a residual is missing (an overflow).
    """
    var = 0.0
    for r, q, y in zip(res, ref, ys):
        if r is None or q is None:
            return float("inf")
        yc = y - y.mean(axis=(0, 1))
        power = np.maximum(np.mean(yc**2, axis=(0, 1)), 1e-300)
        d = np.mean((r**2 - q**2) / power, axis=2)  # (E, N)
        E, N = d.shape
        d = d - d.mean()
        L = max(N // 4, 1)
        F = np.fft.rfft(d, n=2 * N, axis=1)
        gamma = np.fft.irfft(np.abs(F) ** 2, n=2 * N, axis=1)[:, :L].sum(axis=0) / (E * N)
        w = 1.0 - np.arange(L) / L
        # removing the mean lowers the estimate by the factor 1 - L / N (white d): undone
        est = float(gamma[0] + 2.0 * np.sum(w[1:] * gamma[1:])) / (1.0 - L / N)
        var += max(est, float(gamma[0]) / N) / (E * N)
    return float(np.sqrt(var) / len(res))


def error_tolerance(residual: np.ndarray) -> float:
    """Two standard errors of a held-out error power, relative, from its residual ``(n_exp, N, l)``.

    For a Gaussian residual with autocorrelation ``rho_k`` the mean of ``e^2`` over ``N`` samples
    has the relative variance ``(2 / N) sum_k rho_k^2`` (all lags): a narrow-band residual (a
    lightly damped mode slightly off) has few independent samples. The sum is taken up to lag
    ``N / 4`` and averaged over the outputs; the result is ``2 sqrt(2 sum rho^2 / (n_exp N))``.
    """
    E, N, l = residual.shape
    F = np.fft.rfft(residual, n=2 * N, axis=1)
    acf = np.fft.irfft(np.abs(F) ** 2, n=2 * N, axis=1)[:, : N // 4]  # (E, lags, l)
    acf = acf.sum(axis=0)
    rho = acf / np.maximum(acf[:1], 1e-300)
    factor = float(np.mean(1.0 + 2.0 * np.sum(rho[1:] ** 2, axis=0)))
    return 2.0 * np.sqrt(2.0 * factor / (E * N))


def _ranges(ns) -> str:
    """``[1, 2, 3, 7, 9, 10]`` -> ``"1-3, 7, 9-10"``."""
    ns = sorted(ns)
    out, start, prev = [], ns[0], ns[0]
    for n in ns[1:] + [None]:
        if n is not None and n == prev + 1:
            prev = n
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if n is not None:
            start = prev = n
    return ", ".join(out)


def reestimate_stable(svd: SubspaceSVD, order: int, *, feedthrough: bool, bd_weighting: str,
                      stable_beyond_hz: float | None, tolerance: float = 0.0) -> tuple[OrderEstimate, int, str]:
    """The order-``order`` model of ``svd`` on a stable structure (``stable_beyond_hz`` given).

    An estimate with poles outside the unit circle is reflected into it when the reflected
    model simulates the data no worse (error power within ``1 + tolerance`` of the estimate's
    as it came: the poles lay within their uncertainty of the circle), with a note giving both
    VAFs; otherwise the order is lowered to the highest order whose estimate is stable or so
    reflected, with a note. Returns the estimate, its order and the note (empty when nothing
    changed)."""
    kw = dict(feedthrough=feedthrough, bd_weighting=bd_weighting, stable_beyond_hz=stable_beyond_hz)
    first = None
    for n in range(order, 0, -1):
        cand = model_of_order(svd, n, reflect=False, **kw)
        first = first or cand
        if not cand.unstable:
            if n == order:
                return cand, n, ""
            return cand, n, (f"order: lowered from {order} to {n}: the order-{order} estimate on the whole record had "
                             f"{first.unstable} pole(s) outside the unit circle (max |z| {first.max_abs_pole:.4g}) "
                             f"whose reflection simulates worse; the order-{n} estimate is stable")
        refl = model_of_order(svd, n, reflect=True, **kw)
        v0, v1 = float(np.mean(cand.fit_percent)), float(np.mean(refl.fit_percent))
        if np.isfinite(v1) and (100.0 - v1) <= (100.0 - v0) * (1.0 + tolerance) or not np.isfinite(v0):
            if not np.isfinite(v1):
                continue
            note = (f"{refl.note}; the reflected model simulates the record no worse (VAF {v1:.2f} % against "
                    f"{v0:.2f} % as estimated)")
            if n < order:
                note = f"order: lowered from {order} to {n} (the reflection of order {order} simulates worse); " + note
            return refl, n, note
    refl = model_of_order(svd, order, reflect=True, **kw)
    return refl, order, refl.note + " (no order gives a stable estimate that simulates as well)"
