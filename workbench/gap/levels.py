"""Two excitation levels compared: does the best linear approximation move with the level?

A linear plant has one FRF at every level; a nonlinear one has a best linear approximation (BLA)
that depends on the excitation's level. :func:`compare_levels` measures the lines of both
datasets (the same noise model as :func:`workbench.gap.find_gap`: the record's, from the bins
between the excited lines) and fits, for every candidate of the level-dependent library, one
parameter separately at each level (the *split* model) against the same parameter shared by
both (the *shared* model), every other parameter of the candidate shared:

=========================  ==========================================  ==================================
name                       parameter that moves with the level         how it moves
=========================  ==========================================  ==================================
``nonlinear_stiffness``    a mode's frequency and damping (a rigid      up: hardening (a cubic spring,
                           axis: its suspension, a flexible mode: its   a clearance closing); down:
                           scales)                                      softening
``saturation``             one input's gain                             down with the level
``dead_zone``              one input's gain                             up with the level
=========================  ==========================================  ==================================

The test is the likelihood ratio of split against shared, ``LR = (q / nu) 2 (V_shared -
V_split)``, as many degrees of freedom as parameters split, divided by the split model's normalised residual when that
is above 1 (a quasi-likelihood scale: one realization of a multisine leaves the BLA's stochastic
nonlinear distortion in the residual, which the noise model does not hold), at ``alpha`` over
the candidates (Bonferroni), with a positive information-criterion gain ``LR - k ln N``; a fit
with a parameter at a bound of its search is not accepted. The best score names the effect;
with none significant the BLA does not move with the level (``none``).

The nominal model is the one given plus the linear effects found at the low level (``found``),
so the level comparison starts from the low level's best linear explanation.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.stats

from ..errors import ConfigError, DatasetError
from ..frf import FRF
from ..models import ModalModel
from .candidates import Candidate, Context, _gain, _mode_shift, _parasitic, stage_response
from .check import bound_flags
from .lines import realization_noise
from .search import _least_squares
from .workflow import measured_lines

__all__ = ["LevelComparison", "compare_levels", "LEVEL_EFFECTS"]

LEVEL_EFFECTS = ("nonlinear_stiffness", "saturation", "dead_zone")


@dataclass(frozen=True, eq=False)
class LevelComparison:
    """What :func:`compare_levels` found (see :meth:`as_dict` for the JSON form)."""

    effect: str
    parameters: dict
    candidates: tuple[dict, ...]
    levels: dict
    alpha: float
    notes: tuple[str, ...] = field(default=())

    def as_dict(self) -> dict:
        return {"effect": self.effect, "parameters": self.parameters, "candidates": list(self.candidates),
                "levels": self.levels, "alpha": float(self.alpha), "notes": list(self.notes)}


def _rms_level(data) -> float:
    """Rms of the excitation (``r``, else ``u``) of a dataset over its steady periods (NaN for an FRF)."""
    if isinstance(data, FRF):
        return float("nan")
    x = data.r if data.r is not None else data.u
    return float(np.sqrt(np.mean(np.asarray(x, float) ** 2)))


def _pair(low: Candidate, high: Candidate, ctx_l: Context, ctx_h: Context, level: float, split_idx: tuple[int, ...]
          ) -> dict | None:
    """Shared and split fits of one candidate on the two levels (the parameters ``split_idx`` split)."""
    ll, lh = ctx_l.lines, ctx_h.lines
    lo, hi = np.asarray(low.lower, float), np.asarray(low.upper, float)
    n, idx = low.n_params, list(split_idx)

    def res_levels(x_l, x_h):
        try:
            return ll.residual(low.response(ctx_l, x_l)), lh.residual(high.response(ctx_h, x_h))
        except Exception:  # noqa: BLE001 - outside the effect's domain: a large, finite residual
            return np.full(ll.n_real, 1e6), np.full(lh.n_real, 1e6)

    def high_x(z):
        x_h = z[:n].copy()
        x_h[idx] = z[n:]
        return x_h

    def shared(x):
        return np.concatenate(res_levels(x, x))

    def split(z):
        return np.concatenate(res_levels(z[:n], high_x(z)))

    # each level alone, then the shared and split fits from those
    alone = []
    for cand, ctx in ((low, ctx_l), (high, ctx_h)):
        def one(x, cand=cand, ctx=ctx):
            try:
                return ctx.lines.residual(cand.response(ctx, x))
            except Exception:  # noqa: BLE001
                return np.full(ctx.lines.n_real, 1e6)
        sol, _ = _least_squares(one, list(cand.starts), lo, hi, 60)
        alone.append(np.asarray(cand.starts[0], float) if sol is None else sol.x)
    sh, _ = _least_squares(shared, alone, lo, hi, 60)
    if sh is None:
        return None
    z0 = [np.concatenate([alone[0], alone[1][idx]]), np.concatenate([sh.x, sh.x[idx]])]
    sp, _ = _least_squares(split, z0, np.append(lo, lo[idx]), np.append(hi, hi[idx]), 80)
    if sp is None:
        return None
    r_sh, r_sp = shared(sh.x), split(sp.x)
    n_l = ll.n_real
    c_sh = (0.5 * float(r_sh[:n_l] @ r_sh[:n_l]), 0.5 * float(r_sh[n_l:] @ r_sh[n_l:]))
    c_sp = (0.5 * float(r_sp[:n_l] @ r_sp[:n_l]), 0.5 * float(r_sp[n_l:] @ r_sp[n_l:]))
    lr = 2.0 * ((c_sh[0] - c_sp[0]) * ll.lr_scale + (c_sh[1] - c_sp[1]) * lh.lr_scale)
    # quasi-likelihood: the split model's residual over its expectation, when above 1
    kappa = max(1.0, 0.5 * (ll.normalised_from_cost(c_sp[0], n + len(idx))
                            + lh.normalised_from_cost(c_sp[1], n + len(idx))))
    lr = max(0.0, lr / kappa)
    k = len(idx)
    p = float(scipy.stats.chi2.sf(lr, k))
    score = lr - k * np.log(n_l + lh.n_real)
    x_l, x_h = sp.x[:n], high_x(sp.x)
    flags = tuple(bound_flags(low, x_l)) + tuple(bound_flags(high, x_h))
    return {"x_low": x_l, "x_high": x_h, "x_shared": sh.x, "lr": lr, "p_value": p, "score": float(score),
            "n_params": k, "kappa": kappa, "significant": bool(p < level and score > 0 and not flags),
            "implausible": list(flags), "phys_low": low.physical(x_l), "phys_high": high.physical(x_h)}


def _describe(name: str, target: str, fit: dict) -> tuple[str, dict]:
    pl, ph = fit["phys_low"], fit["phys_high"]
    if name == "stiffness":
        f_l, f_h = float(pl["frequency_hz"]), float(ph["frequency_hz"])
        return "nonlinear_stiffness", {
            "mode": target, "frequency_hz_low": f_l, "frequency_hz_high": f_h, "shift_hz": f_h - f_l,
            "relative_shift": f_h / f_l - 1.0, "kind": "hardening" if f_h > f_l else "softening",
            "damping_low": float(pl["damping"]), "damping_high": float(ph["damping"])}
    g_l, g_h = float(pl["gain"]), float(ph["gain"])
    return ("saturation" if g_h < g_l else "dead_zone"), {
        "input": target, "gain_low": g_l, "gain_high": g_h, "relative_change": g_h / g_l - 1.0}


def compare_levels(low, high, model: ModalModel | None = None, *, found: tuple = (), alpha: float = 0.001,
                   band_hz: tuple[float, float] | None = None, max_shift: float = 0.5) -> LevelComparison:
    """Compare the best linear approximations of two excitation levels (see the module docstring).

    Parameters
    ----------
    low, high : Dataset or FRF
        The same experiment at a low and a high level (periodic; a dataset gives the record's
        noise model, an FRF the period spread's).
    model : ModalModel, optional
        The nominal model (default: the paper's stage).
    found : tuple of Effect
        Linear effects found at the low level (:attr:`GapResult.findings`), part of the base model.
    alpha : float
        Level over the candidates (Bonferroni).
    band_hz : (float, float), optional
        Lines used.
    max_shift : float
        Largest relative frequency change of a flexible mode tried (at either level).

    Returns
    -------
    LevelComparison
        ``effect`` is ``nonlinear_stiffness``, ``saturation``, ``dead_zone`` or ``none``.

    Examples
    --------
    >>> import numpy as np
    >>> from workbench.data import Dataset
    >>> from workbench.models import ModalModel
    >>> m = ModalModel([2 * np.pi * 20.0], [0.05], [[(2 * np.pi * 20.0) ** 2]], [[1.0]], [[0.0]])
    >>> rng = np.random.default_rng(0)
    >>> u = np.tile(rng.normal(size=400), 6)
    >>> from workbench.gap import stage_response
    >>> def record(level):
    ...     U = np.fft.rfft(level * u.reshape(6, 400), axis=1)
    ...     Y = U * stage_response(m, (), np.arange(201) * 200.0 / 400, 1 / 200.0)[:, 0, 0]
    ...     y = np.fft.irfft(Y, n=400, axis=1).reshape(-1) + 1e-4 * rng.normal(size=2400)
    ...     return Dataset.open_loop(200.0, level * u[None, :, None], y[None, :, None], period=400)
    >>> compare_levels(record(1.0), record(3.0), m).effect
    'none'
    """
    if not 0 < alpha < 1:
        raise ConfigError(f"alpha: expected a level in (0, 1), got {alpha!r}")
    if not 0 < max_shift < 1:
        raise ConfigError(f"max_shift: expected a relative shift in (0, 1), got {max_shift!r}")
    model, lines_l, _ = measured_lines(low, model, band_hz=band_hz, noise="record")
    _, lines_h, _ = measured_lines(high, model, band_hz=band_hz, noise="record")
    notes = []
    if lines_l.n_exp > lines_l.m and lines_h.n_exp > lines_h.m:
        # several realizations: weighted by the total variance (noise and stochastic distortion)
        lines_l, lines_h = (ln.with_record_noise(*realization_noise(ln)) for ln in (lines_l, lines_h))
        notes.append("noise: the spread over the phase realizations (noise and stochastic nonlinear distortion)")
    if (lines_l.l, lines_l.m) != (lines_h.l, lines_h.m) or abs(lines_l.fs - lines_h.fs) > 1e-9 * lines_l.fs:
        raise DatasetError(f"high: expected the low level's outputs, inputs and sample rate ({lines_l.l}, "
                           f"{lines_l.m}, {lines_l.fs} Hz), got ({lines_h.l}, {lines_h.m}, {lines_h.fs} Hz)")
    found = tuple(e for e in found if e.group in ("modal", "actuator"))
    ctxs = [Context(ln, model, found, stage_response(model, found, ln.f_hz, 1.0 / ln.fs)) for ln in (lines_l, lines_h)]
    modal = ctxs[0].current_modal()
    f_min = float(min(lines_l.f_hz.min(), lines_h.f_hz.min()))
    f_max = float(max(lines_l.f_hz.max(), lines_h.f_hz.max()))
    f_par = max(0.25 * f_min, 0.05)
    builders: list[tuple[str, str, Callable[[Context], Candidate]]] = []
    mode_names = list(modal.mode_names or ())
    for i in modal.indices("rigid"):
        if modal.omega[i] == 0:
            builders.append(("stiffness", mode_names[i], functools.partial(_parasitic, axis=mode_names[i],
                                                                           f_lo=f_par, f_hi=f_max)))
    for i in modal.indices("flexible"):
        builders.append(("stiffness", mode_names[i], functools.partial(_mode_shift, name=mode_names[i],
                                                                       max_shift=max_shift)))
    for j in range(lines_l.m):
        builders.append(("gain", lines_l.input_names[j], functools.partial(_gain, j=j)))
    level = alpha / max(len(builders), 1)
    rows = []
    for kind, target, build in builders:
        fit = _pair(build(ctxs[0]), build(ctxs[1]), ctxs[0], ctxs[1], level, (0, 1) if kind == "stiffness" else (0,))
        if fit is None:
            continue
        name, params = _describe(kind, target, fit)
        rows.append({"effect": name, "target": target, "lr": fit["lr"], "p_value": fit["p_value"],
                     "n_params": fit["n_params"],
                     "score": fit["score"], "significant": fit["significant"], "scale": fit["kappa"],
                     "implausible": fit["implausible"], "parameters": params})
    rows.sort(key=lambda r: -r["score"])
    sig = [r for r in rows if r["significant"]]
    r_l, r_h = _rms_level(low), _rms_level(high)
    levels = {"rms_low": r_l, "rms_high": r_h, "ratio": r_h / r_l if r_l > 0 else float("nan")}
    if np.isfinite(levels["ratio"]) and levels["ratio"] <= 1:
        notes.append(f"high: its excitation rms {r_h:.4g} is not above the low level's {r_l:.4g}")
    if not sig:
        notes.append("the best linear approximation does not move with the level (no candidate significant)")
        return LevelComparison("none", {}, tuple(rows), levels, alpha, tuple(notes))
    win = sig[0]
    return LevelComparison(win["effect"], win["parameters"], tuple(rows), levels, alpha, tuple(notes))
