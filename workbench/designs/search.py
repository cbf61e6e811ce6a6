"""Design by optimisation on the design model: the highest crossover that meets every target.

A design maps a vector of free parameters ``p`` (in a box ``lower <= p <= upper``) to a
controller, ``make(p) -> LinearController``. :func:`optimise_design` searches ``p`` with
scipy's COBYLA (derivative-free, inequality constraints) in the epigraph form

    maximise ``t``  subject to  ``xo_i(p) >= t`` (every loop of ``crossover_axes``),
    ``xo_j(p) >= other_crossover_ratio t`` (the other loops), ``xo_i(p) >= min_crossover_hz``,
    ``||S(p)||inf <= s_max_db - design_margin_db`` and stable, every variant of the
    specification stable with ``||S||inf <= robust_s_max_db - design_margin_db``, the
    flexible poles damped ``>= flexible_damping + design_margin_damping``,
    ``sigma_max(S)`` at ``low_frequency_hz`` ``<= low_frequency_s_db - design_margin_db``,
    ``||T||inf`` and ``||K S||inf`` below ``t_max_db`` and ``ks_max_db`` (less the margin) when given,
    ``sigma_max(T)`` above ``uncertainty_hz`` below ``-uncertainty_db`` (the same),

all on the design model (:class:`~workbench.specification.LoopEvaluator`), with ``t <=
crossover_hz`` when a crossover is asked for (then the lowest crossover is held within
``[1, 1.02] crossover_hz`` and the objective is the lowest ``||S||inf``).
Without rigid modes (no crossover to raise) the objective is ``||S||inf``. The ``||S||inf``
limits enter as one constraint per frequency bin of the evaluator (``Evaluation.s_bins_db``):
each local peak of ``sigma_max(S)`` is then a smooth constraint of its own, where the single
peak jumps between frequencies and COBYLA's linear models of it fail (measured on the
held-out 8 kHz stage model: the lowest x/y/z crossover 187 -> 225 Hz at the same budget).
The search runs COBYLA from every start (the derived pattern, a tuned one), again from the
best point while that improves it (``restarts``), then a seeded (1+1) evolution strategy from
the best point, and keeps the best point it has seen: the feasible one with the highest
crossover, else the one with the smallest total violation. It never raises where a stable
design was seen; the caller checks the result with
:func:`~workbench.specification.check_targets` and warns with what is missed.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ..analysis import LoopMetrics, loop_metrics
from ..controllers.pole_placement import DesignWarning
from ..errors import ControllerError
from ..models import LinearController
from ..specification import Evaluation, LoopEvaluator, Specification, Verdict, check_targets, missed

__all__ = ["SearchResult", "optimise_design", "constraints", "checked_design", "scan_bandwidth"]


@dataclass(frozen=True, eq=False)
class SearchResult:
    """The best point of :func:`optimise_design`.

    Attributes
    ----------
    parameters : ndarray
        The free parameters (in the design's own units).
    controller : LinearController
    evaluation : Evaluation
        Its numbers on the design model (the search grid).
    crossover_hz : float
        Its lowest crossover of ``crossover_axes`` on the design model (the objective).
    feasible : bool
        Every search constraint met.
    violation : float
        Sum of the violated constraints (0 when feasible; constraint units of :func:`constraints`).
    n_evaluations : int
    elapsed_s : float
    starts : tuple of (float, bool)
        Per start: its crossover and feasibility before the search.
    progress : tuple of (int, float, float)
        Each time the best point changed: the evaluations spent, its crossover (Hz) and its
        violation (how the search converged; its last entry is the result).
    """

    parameters: np.ndarray
    controller: LinearController
    evaluation: Evaluation
    crossover_hz: float
    feasible: bool
    violation: float
    n_evaluations: int
    elapsed_s: float
    starts: tuple[tuple[float, bool], ...] = ()
    progress: tuple[tuple[int, float, float], ...] = ()


def _unstable(rho: float) -> float:
    return -(5.0 + 50.0 * max(rho - 1.0, 0.0))


def constraints(ev: Evaluation, spec: Specification, primary: Sequence[int], t: float,
                damping: bool = True, bins: bool = False) -> np.ndarray:
    """The search constraints ``g >= 0`` of an evaluation (dB, 10 x log of crossover ratios,
    50 x damping), for the objective crossover ``t`` (Hz); ``damping``: the plant has flexible
    bands (no closed-loop pole in them counts as a violation); ``bins``: the ``||S||inf``
    limits per frequency bin of the evaluator (``Evaluation.s_bins_db``), else on the peaks."""
    m = spec.design_margin_db
    if bins and ev.s_bins_db is not None and ev.variant_s_bins_db is not None:
        # one constraint per frequency bin: each local peak of sigma_max(S) is its own smooth constraint
        parts = [(spec.s_max_db, ev.s_bins_db, ev.spectral_radius)]
        parts += [(spec.robust_s_max_db, b, r) for b, r in zip(ev.variant_s_bins_db, ev.variant_radius)]
        g = [v for lim, b, r in parts
             for v in (lim - m - b if r < 1.0 else np.full(b.size, _unstable(r)))]
    else:
        g = [spec.s_max_db - m - ev.s_peak_db if ev.spectral_radius < 1.0 else _unstable(ev.spectral_radius)]
        for s, r in zip(ev.variant_s_peak_db, ev.variant_radius):
            g.append(spec.robust_s_max_db - m - s if r < 1.0 else _unstable(r))
    if spec.flexible_damping is not None and damping:
        g.append(50.0 * (ev.flexible_damping - spec.flexible_damping - spec.design_margin_damping)
                 if np.isfinite(ev.flexible_damping) else -1.0)
    if spec.robust_damping is not None and damping and ev.variant_damping is not None:
        g += [50.0 * (d - spec.robust_damping - spec.design_margin_damping) if np.isfinite(d) else 0.0
              for d in ev.variant_damping]
    if spec.low_frequency_s_db is not None:
        g.append(spec.low_frequency_s_db - m - ev.low_frequency_db)
    for limit, peak in ((spec.t_max_db, ev.t_peak_db), (spec.ks_max_db, ev.ks_peak_db)):
        if limit is not None:
            g.append(limit - m - peak if np.isfinite(peak) else -10.0)
    if spec.uncertainty_hz is not None:   # nan: no grid line above uncertainty_hz, nothing to hold
        g.append(-spec.uncertainty_db - m - ev.t_high_db if np.isfinite(ev.t_high_db) else 0.0)
    xo = np.maximum(np.asarray(ev.crossover_hz, float), 1e-3)
    if t > 0 and len(primary):
        g += list(10.0 * np.log(xo[list(primary)] / t))
        others = [i for i in range(xo.size) if i not in primary]
        if spec.other_crossover_ratio is not None and others:
            g += list(10.0 * np.log(xo[others] / (spec.other_crossover_ratio * t)))
    if spec.min_crossover_hz is not None:
        g += list(10.0 * np.log(xo / spec.min_crossover_hz))
    return np.array(g, float)


class _Stop(Exception):
    pass


def optimise_design(make: Callable[[np.ndarray], LinearController], starts: Sequence[np.ndarray],
                    lower: np.ndarray, upper: np.ndarray, plant, fs: float, spec: Specification, *,
                    log_scale: np.ndarray | None = None, maximise_crossover: bool = True,
                    max_evaluations: int = 700, cobyla_share: float = 0.35, restarts: int = 5,
                    rng: np.random.Generator | int | None = 0) -> SearchResult:
    """Search the design's parameters for the highest crossover meeting ``spec`` on ``plant``.

    Parameters
    ----------
    make : callable
        ``make(p) -> LinearController``; a :class:`~workbench.errors.ControllerError` marks ``p``
        as infeasible.
    starts : sequence of ndarray
        Starting points (clipped into the box).
    lower, upper : ndarray
        The box of the parameters.
    plant : ModalModel
        The design model.
    fs : float
        Controller rate in Hz.
    spec : Specification
        The targets (``crossover_hz`` None: as high as possible).
    log_scale : ndarray of bool, optional
        Parameters searched on a log scale (positive ones spanning decades).
    maximise_crossover : bool
        False: minimise ``||S||inf`` under the constraints (a plant without rigid modes).
    max_evaluations : int
        Evaluations of ``make`` over all starts: the search's only budget, so the result depends
        on the model, the specification and ``rng`` alone, not on the machine's load.
    cobyla_share : float
        At most this share of ``max_evaluations`` per COBYLA run from a start (half of it per
        restart); the rest goes to a (1+1) evolution strategy from the best point seen.
    restarts : int
        COBYLA runs restarted from the best point seen (first step 0.03 of the box instead of
        0.08), until one does not improve it.
    rng : numpy Generator or int, optional
        The evolution strategy's random steps (default seed 0: the same search each time).

    Returns
    -------
    SearchResult

    Raises
    ------
    ControllerError
        When no evaluated point gave a stable loop on the design model.
    """
    t0 = time.perf_counter()
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    n = lower.size
    logs = np.zeros(n, bool) if log_scale is None else np.asarray(log_scale, bool)
    lo = np.where(logs, np.log(np.where(logs, lower, 1.0)), lower)   # (a linear parameter may start at 0)
    hi = np.where(logs, np.log(np.where(logs, upper, 1.0)), upper)

    def to_p(u):
        v = lo + np.clip(u[:n], 0.0, 1.0) * (hi - lo)
        return np.where(logs, np.exp(v), v)

    def to_u(p):
        q = np.clip(p, lower, upper)
        v = np.where(logs, np.log(np.where(logs, q, 1.0)), q)
        return (v - lo) / np.where(hi > lo, hi - lo, 1.0)

    ev_tool = LoopEvaluator(plant, fs, spec)
    axes = list(ev_tool.axes)
    primary = list(range(len(axes))) if spec.crossover_axes is None else [axes.index(a) for a in spec.crossover_axes]
    t_cap = spec.crossover_hz if spec.crossover_hz is not None else 0.49 * fs
    t_lo = max(1.0, fs / 2000)
    # a crossover asked for: the lowest crossover within [1, 1.02] x it, the objective ||S||inf
    target = spec.crossover_hz if maximise_crossover else None
    raise_t = maximise_crossover and target is None
    has_bands = bool(ev_tool.bands)
    n_g: list[int] = []
    cache: dict = {}
    best: dict = {}
    count = [0]
    progress: list[tuple[int, float, float]] = []

    def evaluate(p):
        key = p.tobytes()
        if key in cache:
            return cache[key]
        if count[0] >= max_evaluations:
            raise _Stop
        count[0] += 1
        try:
            K = make(p)
            ev = ev_tool.evaluate(K)
        except (ControllerError, np.linalg.LinAlgError, ValueError):
            K, ev = None, None
        cache[key] = (K, ev)
        return K, ev

    def t_of(u):
        return float(np.exp(np.log(t_lo) + np.clip(u[n], 0.0, 1.0) * (np.log(t_cap) - np.log(t_lo))))

    def g_at(ev, t, bins=False):
        g = constraints(ev, spec, primary if maximise_crossover else [], t, has_bands, bins)
        if target is not None:
            xo = float(np.min(np.asarray(ev.crossover_hz)[primary]))
            g = np.append(g, 10.0 * np.log(1.02 * target / max(xo, 1e-3)))
        return g

    def g_of(u):
        p = to_p(u)
        K, ev = evaluate(p)
        if ev is None:
            return np.full(n_g[0] if n_g else 1, -100.0), None, None
        t = t_of(u) if raise_t else (target or 0.0)
        g = g_at(ev, t, bins=True)
        n_g[:] = [g.size]
        _keep(p, K, ev, g)
        return g, K, ev

    def _keep(p, K, ev, g):
        xo = float(np.min(np.asarray(ev.crossover_hz)[primary])) if primary else 0.0
        score = min(xo, t_cap) if raise_t else -ev.s_peak_db
        # the point's own objective value: its lowest primary crossover (the epigraph t may lag)
        g_true = g_at(ev, xo if raise_t else (target or 0.0))
        viol = float(-np.sum(np.minimum(g_true, 0.0)))
        stable = ev.spectral_radius < 1.0
        cand = dict(p=p.copy(), K=K, ev=ev, xo=xo, viol=viol, score=score, stable=stable)
        if (not best or (viol <= 1e-9 and (best["viol"] > 1e-9 or score > best["score"]))
                or (viol > 1e-9 and best["viol"] > 1e-9 and (viol < best["viol"] or (stable and not best["stable"])))):
            best.update(cand)
            progress.append((count[0], xo, viol))

    def objective(u):
        if raise_t:
            return -float(u[n])
        _, ev = evaluate(to_p(u))
        return 30.0 if ev is None else float(min(ev.s_peak_db, 30.0))

    def cons(u):
        return g_of(u)[0]

    start_info = []
    us = []
    for p0 in starts:
        u0 = to_u(np.asarray(p0, float))
        try:
            K, ev = evaluate(to_p(u0))
        except _Stop:
            break
        if ev is None:   # a start the design rejects: searched last
            us.append((1e9, 0.0, np.append(u0, 0.5)))
            start_info.append((float("nan"), False))
            continue
        xo = float(np.min(np.asarray(ev.crossover_hz)[primary])) if primary else 0.0
        tt = min(max(0.97 * xo, t_lo * 1.01), t_cap) if raise_t else t_lo
        g = g_at(ev, tt if raise_t else (target or 0.0))
        n_g[:] = [g_at(ev, 1.0, bins=True).size]
        _keep(to_p(u0), K, ev, g)
        start_info.append((xo, bool(np.all(g >= 0))))
        ut = (np.log(tt) - np.log(t_lo)) / (np.log(t_cap) - np.log(t_lo))
        us.append((float(-np.sum(np.minimum(g, 0.0))), -xo, np.append(u0, ut)))
    # the nearly feasible starts first, the highest crossover first; each runs until COBYLA
    # converges or the budget is spent, the next ones get what is left
    us.sort(key=lambda r: (r[0] > 1.0, r[1] if r[0] <= 1.0 else r[0]))
    share = max(n + 3, int(cobyla_share * max_evaluations))
    for _, _, u0 in us:
        try:
            minimize(objective, u0, method="COBYLA", constraints=[{"type": "ineq", "fun": cons}],
                     bounds=[(0.0, 1.0)] * (n + 1),
                     options=dict(maxiter=max(n + 3, min(share, max_evaluations - count[0])), rhobeg=0.08, tol=2e-4))
        except _Stop:
            break
    # COBYLA again from the best point seen (a smaller first step), as long as a run improves it
    for _ in range(restarts):
        if not best or not best["stable"] or count[0] >= max_evaluations:
            break
        before = (best["viol"], best["score"])
        u0 = to_u(best["p"])
        tt = min(max(0.99 * best["xo"], t_lo * 1.01), t_cap) if raise_t else t_lo
        ut = (np.log(tt) - np.log(t_lo)) / (np.log(t_cap) - np.log(t_lo))
        try:
            minimize(objective, np.append(u0, ut), method="COBYLA", constraints=[{"type": "ineq", "fun": cons}],
                     bounds=[(0.0, 1.0)] * (n + 1),
                     options=dict(maxiter=max(n + 3, min(share // 2, max_evaluations - count[0])), rhobeg=0.03,
                                  tol=2e-4))
        except _Stop:
            break
        if (best["viol"], best["score"]) == before:
            break
    # then a (1+1) evolution strategy from the best point seen (feasible first, then the higher
    # crossover; the step grows by 1.5 on a success and shrinks by 0.9 on a failure)
    gen = np.random.default_rng(rng)
    sigma = 0.05
    try:
        while best and best["stable"]:
            u = to_u(best["p"])
            cand = np.clip(u + sigma * gen.standard_normal(n), 0.0, 1.0)
            before = (best["viol"], best["score"])
            p = to_p(cand)
            K, ev = evaluate(p)
            if ev is not None:
                _keep(p, K, ev, None)
            improved = (best["viol"], best["score"]) != before
            sigma = float(np.clip(sigma * (1.5 if improved else 0.9), 0.004, 0.25))
    except _Stop:
        pass
    if not best or best["K"] is None or not best["stable"]:
        raise ControllerError("model: expected a plant a controller of this structure can stabilise; no searched "
                              f"design gave a stable loop on the design model ({count[0]} tried)")
    return SearchResult(parameters=best["p"], controller=best["K"], evaluation=best["ev"], crossover_hz=best["xo"],
                        feasible=best["viol"] <= 1e-9, violation=best["viol"], n_evaluations=count[0],
                        elapsed_s=time.perf_counter() - t0, starts=tuple(start_info), progress=tuple(progress))


def checked_design(model, controller: LinearController, fs: float, spec: Specification, *,
                   stacklevel: int = 3) -> tuple[Specification, tuple[Verdict, ...], LoopMetrics]:
    """The stored specification of a searched design, its verdicts on the design model and the loop metrics.

    A crossover "as high as possible" (``spec.crossover_hz`` None) is filled in with the lowest
    crossover of ``crossover_axes`` the design reached on its model (on a model with rigid
    modes); every target is then checked with :func:`~workbench.specification.check_targets`
    on the grid ``workbench validate`` uses, and each one missed is a
    :class:`~workbench.controllers.pole_placement.DesignWarning` naming it and by how much.
    """
    m = loop_metrics(model, controller, fs)
    axes = list(m.axes)
    primary = [axes.index(a) for a in (spec.crossover_axes or axes)]
    xo = m.crossover_hz[primary]
    if spec.crossover_hz is None and np.any(np.isfinite(xo)) and model.integrating().size:
        spec = spec.replace(crossover_hz=round(float(np.nanmin(xo)), 1))
    verdicts = check_targets(model, controller, fs, spec, metrics=m)
    for v in missed(verdicts):
        warnings.warn(f"{v.target}: the design model misses the target by {v.missed_by:.3g} (required {v.required}; "
                      f"predicted {v.measured})", DesignWarning, stacklevel=stacklevel)
    return spec, verdicts, m


def scan_bandwidth(make_at: Callable[[float], LinearController], plant, fs: float, spec: Specification) -> float:
    """A start's bandwidth: the highest on a geometric scan (x1.25 from ``max(10, fs/500)`` Hz
    up to ``fs/8``) whose loop ``make_at(bandwidth)`` meets ``s_max_db - design_margin_db`` on
    the nominal ``plant`` (one sample of delay), the lowest ``||S||inf`` when none does; the
    scan stops at the first failure above a success."""
    ev = LoopEvaluator(plant, fs, spec.replace(robust_shift=0.0, variants=(), delay_samples=(1.0, 1.0)))
    bw, best = max(10.0, fs / 500), None
    lowest: tuple[float | None, float] = (None, np.inf)
    while bw < fs / 8:
        try:
            e = ev.evaluate(make_at(bw))
            peak = e.s_peak_db if e.spectral_radius < 1 else np.inf
        except (ControllerError, np.linalg.LinAlgError, ValueError):
            peak = np.inf
        if peak < lowest[1]:
            lowest = (bw, peak)
        if peak <= spec.s_max_db - spec.design_margin_db:
            best = bw
        elif best is not None:
            break
        bw *= 1.25
    return best if best is not None else (lowest[0] or fs / 100)
