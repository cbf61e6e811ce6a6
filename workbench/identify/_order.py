"""The automatic model order chosen by what predicts (open-loop, non-periodic records).

:func:`order_by_validation`: the subspace step on all but a held-out part of every experiment
(its last part, then its first), the simulation of the held-out part (initial state by least
squares, :func:`~workbench.identify.simulation_vaf`) for every candidate order; the smallest
order whose held-out error is not significantly above the smallest one is chosen, then
re-estimated on the whole record (:func:`reestimate_stable`). The criterion per candidate order
is the evidence (:class:`OrderSelection`).

A candidate with poles outside the unit circle (the structure is stable) is reflected into it
only when the reflected model simulates the held-out part no worse; otherwise it is no
candidate: unstable poles lower the order instead of being reflected.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._subspace import (
    DeterministicData,
    OrderEstimate,
    SubspaceSVD,
    model_of_order,
    simulation_residual,
    simulation_vaf,
    subspace_svd,
)

__all__ = ["OrderSelection", "order_by_validation", "reestimate_stable", "VALIDATION_FRACTION",
           "VALIDATION_MIN_SAMPLES", "VALIDATION_MIN_GAIN_PERCENT", "error_tolerance"]

#: Fraction of every experiment's samples held out by :func:`order_by_validation`: its last part
#: (estimated on the rest), and then its first part (estimated on the rest).
VALIDATION_FRACTION = 0.2
#: An order is worth its states only when it lowers the held-out error by more than two standard
#: errors and by more than this (percent of the output power, VAF points): finer differences
#: are far below what the use of a model tells apart (short-record comparisons are made at 1 point).
VALIDATION_MIN_GAIN_PERCENT = 0.1
#: Fewer held-out samples than this per experiment: no validation (the singular-value rule).
VALIDATION_MIN_SAMPLES = 40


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
    details : dict
        Held-out samples, estimation samples, horizon, tolerance, best order.
    note : str
        One sentence for the notes.
    """

    criterion: str
    order: int
    orders: tuple[int, ...]
    values: tuple[float | None, ...]
    unstable: tuple[int, ...] = ()
    reflected: tuple[int, ...] = ()
    details: dict = field(default_factory=dict)
    note: str = ""

    def to_dict(self) -> dict:
        """A JSON-ready record (finite numbers or None)."""
        def num(v):
            return None if v is None or not np.isfinite(v) else float(v)

        return {"criterion": self.criterion, "order": int(self.order), "orders": [int(n) for n in self.orders],
                "values": [num(v) for v in self.values], "unstable": [int(n) for n in self.unstable],
                "reflected": [int(n) for n in self.reflected],
                **{k: (num(v) if isinstance(v, float) else v) for k, v in self.details.items()}}


def order_by_validation(data: DeterministicData, *, fs: float, horizon: int, max_order: int | None,
                        weighting: str, feedthrough: bool, bd_weighting: str, stable_beyond_hz: float | None,
                        horizon_for: callable) -> OrderSelection | None:
    """The order whose estimate on the first part of the record simulates the held-out last part
    best.

    The last :data:`VALIDATION_FRACTION` of every experiment is held out. For each candidate
    order (1 up to what the estimation part's horizon supports, at most ``max_order``) the
    subspace model is estimated on the first part and simulated on the held-out part
    (initial state by least squares); the score is the held-out error power relative to the
    output power, summed over the outputs. The smallest order whose error power is within
    :func:`validation_tolerance` of the smallest is chosen. With ``stable_beyond_hz`` (a stable
    structure) an estimate with poles outside the unit circle is no candidate.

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
    for n in orders:
        errs = []
        for svd, (_, val_part) in zip(svds, folds):
            u_val, y_val = data.u[:, val_part], data.y[:, val_part]
            cand = model_of_order(svd, n, reflect=False, **kw)
            err = _error(cand, u_val, y_val)
            if cand.unstable:
                err_refl = _error(model_of_order(svd, n, reflect=True, **kw), u_val, y_val)
                if not err_refl <= err * (1.0 + tol_reflect):  # the reflection changes what the model predicts
                    errs = None
                    break
                err = err_refl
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
    best = min(e for e, _ in finite)
    n_best = min(finite)[1]
    res = [_validation_residual(model_of_order(svd, n_best, reflect=True, **kw).model, data.u[:, val_part],
                                data.y[:, val_part]) for svd, (_, val_part) in zip(svds, folds)]
    tol = error_tolerance(np.concatenate(res, axis=1))
    chosen = min(n for e, n in finite if e <= best * (1.0 + tol) + VALIDATION_MIN_GAIN_PERCENT / 100.0)
    note = (f"order: {chosen} chosen by validation (estimated on {N - n_val} samples of each experiment, simulated "
            f"on the {n_val} held out, the last and then the first: VAF {vafs[orders.index(chosen)]:.2f} %, the best "
            f"{vafs[orders.index(n_best)]:.2f} % at order {n_best}; the smallest order within two standard errors, "
            f"{100 * tol:.1f} %, and {VALIDATION_MIN_GAIN_PERCENT:g} point of the smallest held-out error), then "
            f"estimated on the whole record")
    if unstable:
        note += (f"; orders {_ranges(unstable)} had poles outside the unit circle whose reflection simulates "
                 f"worse and were no candidates")
    if reflected:
        note += (f"; orders {_ranges(reflected)} had poles just outside the unit circle, reflected (the held-out "
                 f"simulation no worse)")
    return OrderSelection(criterion="validation", order=chosen, orders=orders, values=tuple(vafs),
                          unstable=tuple(unstable), reflected=tuple(reflected),
                          details={"estimation_samples": int(N - n_val), "validation_samples": int(n_val),
                                   "horizon": int(i_est), "tolerance": float(tol), "best_order": int(n_best)},
                          note=note)


def _error(est: OrderEstimate, u: np.ndarray, y: np.ndarray) -> float:
    """Simulation error power of ``est`` on the held-out ``u``, ``y`` relative to the output power
    (initial state by least squares, :func:`~workbench.identify.simulation_vaf`), averaged over the
    outputs; ``inf`` when the simulation overflows."""
    vaf = simulation_vaf(est.model, u, y)
    return float(np.mean(1.0 - vaf / 100.0)) if np.all(np.isfinite(vaf)) else np.inf


def _validation_residual(model, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The simulation residual on ``u``, ``y`` (:func:`~workbench.identify._subspace.simulation_residual`),
    each output scaled by its rms, ``(n_exp, n_samples, l)``."""
    r = simulation_residual(model, u, y)
    if r is None:
        return np.zeros_like(np.asarray(y, float))
    return r / np.maximum(np.sqrt(np.mean(r**2, axis=(0, 1))), 1e-300)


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
