"""The final check: is what is left of the residual noise, and is every effect found plausible?

After the last round the augmented model ``G`` is tested against a flexible alternative of the
same data with the same noise model: in every window of ``n_window`` consecutive lines, ``G``
plus a constant complex correction,

* ``G + Delta`` (``Delta`` any ``l x m`` matrix: ``2 l m`` real parameters),
* ``G diag(d)`` (input side: ``2 m``) and ``diag(d) G`` (output side: ``2 l``),
* one output's row or one input's column of ``Delta`` free (where: channels),

each fitted by least squares on the whitened residual (linear in the correction) and tested by
an F test: the cost reduction per parameter over the corrected model's own residual per degree
of freedom, so the verdict does not rest on the noise model's absolute level (which a leaking
disturbance or few periods make uncertain), only on its shape across outputs and lines. The
full correction decides, at ``alpha`` over the windows (Bonferroni); the others say where the
residual stays. The statistic is computed on the same whitened lines as the search's, and it
is local: an effect confined to a band is not averaged away by the lines it leaves alone.

Plausibility: an effect found with a parameter at the bound of its search, an extra mode
outside the excited band, an actuator lag far beyond the Nyquist frequency (in band only a
phase lag, a delay's twin) or a delay at its largest value is flagged (a candidate whose fit
sits at a bound, :func:`bound_flags`, is not accepted by the search in the first place).
``explained`` is true only when no window is significant, nothing is flagged and the
non-excited bins show no distortion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.stats

from ..fit.sml import _residual_cholesky, whitened
from .lines import GapLines

__all__ = ["FinalCheck", "final_check", "plausibility", "bound_flags"]


@dataclass(frozen=True, eq=False)
class FinalCheck:
    """The final check's verdict (see the module docstring)."""

    explained: bool
    windows: tuple[dict, ...]          # the significant windows: band_hz, lr, dof, p_value, side, outputs, inputs
    flags: tuple[dict, ...]            # implausible effects: effect, reason
    n_windows: int
    level: float
    distorted: bool = False

    def as_dict(self) -> dict:
        return {"explained": bool(self.explained), "unexplained_windows": list(self.windows),
                "implausible": list(self.flags), "n_windows": int(self.n_windows), "level": float(self.level),
                "distorted": bool(self.distorted)}

    @property
    def where(self) -> str:
        """A one-line summary of where the residual stays."""
        parts = []
        for w in self.windows:
            lo, hi = w["band_hz"]
            ch = ",".join(w["outputs"]) or "-"
            ins = ",".join(w["inputs"]) or "-"
            parts.append(f"{lo:.0f}-{hi:.0f} Hz ({w['side']}; outputs {ch}; inputs {ins})")
        return "; ".join(parts)


def _rss(A: np.ndarray, r: np.ndarray) -> float:
    """``min ||r - A d||^2`` for complex ``A`` (n, k), ``r`` (n,)."""
    d, *_ = np.linalg.lstsq(A, r, rcond=None)
    res = r - A @ d
    return float(np.vdot(res, res).real)


def _f_p(rss_small: float, rss_big: float, k: int, n: int) -> float:
    """p-value of the F test of ``k`` more real parameters (``n`` real residuals, the bigger
    model's residual ``rss_big`` its own noise estimate)."""
    if k <= 0 or n - k <= 0:
        return 1.0
    F = max(rss_small - rss_big, 0.0) / k / max(rss_big / (n - k), 1e-300)
    return float(scipy.stats.f.sf(F, k, n - k))


def _null(lines: GapLines, Linv, R, starts, ends):
    """``(mean, dof)`` of a scaled chi-square fitted to the full correction's F statistic on the
    bins next to the lines (noise alone, the same designs and whitening), or None without them."""
    En = getattr(lines, "E_next", None)
    if En is None:
        return None
    draws = []
    l = lines.l
    for a, b in zip(starts, ends):
        full = np.einsum("kia,kbe->kieab", Linv[a:b], R[a:b]).reshape(-1, l * R.shape[1])
        for i in range(En.shape[1]):
            rn = (Linv[a:b] @ En[a:b, i]).reshape(-1)
            rss0 = float(np.vdot(rn, rn).real)
            rss1 = _rss(full, rn)
            k, n = 2 * full.shape[1], 2 * rn.size
            draws.append((rss0 - rss1) / k / (rss1 / (n - k)))
    d = np.asarray(draws)
    if d.size < 10:
        return None
    mean, var = float(np.mean(d)), float(np.var(d, ddof=1))
    dof = float(np.clip(2 * mean**2 / max(var, 1e-300), 1.0, 2 * l * R.shape[1]))
    return mean, dof


def _designs(Linv: np.ndarray, G: np.ndarray, U: np.ndarray, R: np.ndarray):
    """Whitened designs of one window's corrections, rows (line, output, experiment): the full
    one on the excitation ``R`` (noise-free: in closed loop ``u``'s noise is correlated with the
    residual, and a regression on it is biased), the one-sided ones on ``u``."""
    n, l, m = G.shape
    n_exp, n_r = U.shape[2], R.shape[1]
    # full: d vec(Delta) -> L^-1 Delta R; entry (a, b) contributes L^-1[:, a] R[b, :]
    full = np.einsum("kia,kbe->kieab", Linv, R).reshape(n * l * n_exp, l * n_r)
    LG = Linv @ G                                                    # (n, l, m)
    inp = np.einsum("kib,kbe->kieb", LG, U).reshape(n * l * n_exp, m)
    GU = G @ U                                                       # (n, l, n_exp)
    out = np.einsum("kia,kae->kiea", Linv, GU).reshape(n * l * n_exp, l)
    return full.reshape(n * l * n_exp, l, n_r), inp, out


def final_check(lines: GapLines, G: np.ndarray, *, alpha: float, n_window: int = 12) -> tuple[tuple[dict, ...], int,
                                                                                               float]:
    """The windows where ``G`` plus a constant correction explains the data significantly better.

    Parameters
    ----------
    lines : GapLines
    G : ndarray, shape (n_lines, l, m)
        The augmented model's response at the lines.
    alpha : float
        Level over all windows (Bonferroni).
    n_window : int
        Lines per window.

    Returns
    -------
    windows : tuple of dict
        The significant windows (``band_hz``, ``f_statistic``, ``dof``, ``p_value``, ``side``,
        ``outputs``, ``inputs``).
    n_windows : int
    level : float
        The per-window level.
    """
    r = whitened(G, lines.Y, lines.U, lines.Cz, lines.P)             # (n_lines, l, n_exp)
    L = _residual_cholesky(G, lines.Cz, lines.P)
    Linv = np.linalg.inv(L)
    l, m = lines.l, lines.m
    R = lines.R if getattr(lines, "R", None) is not None else lines.U
    names_r = lines.input_names if R.shape[1] == m else tuple(f"r{j + 1}" for j in range(R.shape[1]))
    starts = list(range(0, lines.n_lines, n_window))
    if len(starts) > 1 and lines.n_lines - starts[-1] < n_window // 2:
        starts.pop()                                                 # the last short window joins the one before
    ends = starts[1:] + [lines.n_lines]
    level = alpha / max(len(starts), 1)
    out = []
    null = _null(lines, Linv, R, starts, ends)
    for a, b in zip(starts, ends):
        rw = r[a:b].reshape(-1)
        n_real = 2 * rw.size
        full, inp, outp = _designs(Linv[a:b], G[a:b], lines.U[a:b], R[a:b])
        n_r = full.shape[2]
        k_full = 2 * l * n_r
        rss0 = float(np.vdot(rw, rw).real)
        rss_full = _rss(full.reshape(full.shape[0], -1), rw)
        F = (rss0 - rss_full) / k_full / (rss_full / (n_real - k_full))
        p = _f_p(rss0, rss_full, k_full, n_real) if null is None else float(scipy.stats.chi2.sf(F * null[1] / null[0],
                                                                                                 null[1]))
        if not p < level:
            continue
        rss_in, rss_out = _rss(inp, rw), _rss(outp, rw)
        # which side: the one-sided correction that leaves nothing significant for the full one
        rest_in = _f_p(rss_in, rss_full, k_full - 2 * m, n_real)
        rest_out = _f_p(rss_out, rss_full, k_full - 2 * l, n_real)
        sides = [s for s, rest in (("input", rest_in), ("output", rest_out)) if rest > level]
        side = sides[0] if len(sides) == 1 else ("input or output" if sides else "neither (a full correction)")
        lev_ch = level / (l + m)
        # where: the rows (outputs) and columns (excitation channels) the full correction cannot do without
        flat = full.reshape(full.shape[0], -1)
        rows_idx = np.arange(l * n_r).reshape(l, n_r)
        outs = [lines.output_names[i] for i in range(l)
                if _f_p(_rss(np.delete(flat, rows_idx[i], axis=1), rw), rss_full, 2 * n_r, n_real) < lev_ch]
        ins = [names_r[j] for j in range(n_r)
               if _f_p(_rss(np.delete(flat, rows_idx[:, j], axis=1), rw), rss_full, 2 * l, n_real) < lev_ch]
        out.append({"band_hz": [float(lines.f_hz[a]), float(lines.f_hz[b - 1])], "lines": int(b - a),
                    "f_statistic": float(F), "dof": [k_full, n_real - k_full], "p_value": p, "side": side,
                    "p_rest_input_side": rest_in, "p_rest_output_side": rest_out, "outputs": outs, "inputs": ins,
                    "residual_share_explained": float(1 - rss_full / rss0)})
    return tuple(out), len(starts), level


def bound_flags(cand, x, *, rel: float = 1e-3) -> list[str]:
    """Reasons why the fitted parameters ``x`` of candidate ``cand`` sit at a bound of its search
    (within ``rel`` of the bound's range; a delay at zero is no bound hit of the physics)."""
    x = np.asarray(x, float)
    lo, hi = np.asarray(cand.lower, float), np.asarray(cand.upper, float)
    span = np.where(np.isfinite(hi - lo), hi - lo, np.inf)
    out = []
    for i, lab in enumerate(cand.labels):
        if not np.isfinite(span[i]):
            continue
        tol = rel * span[i]
        if x[i] - lo[i] <= tol or hi[i] - x[i] <= tol:
            side = "lower" if x[i] - lo[i] <= tol else "upper"
            if cand.effect in ("time_delay", "input_delay") and side == "lower":
                continue
            out.append(f"{lab} at the {side} bound of its search ({(lo if side == 'lower' else hi)[i]:.4g})")
    return out


def plausibility(fits, lines: GapLines, *, rel: float = 1e-3) -> tuple[dict, ...]:
    """Flags of implausible effects among the fitted candidates ``fits`` (see the module)."""
    flags = []
    f_lo, f_hi = float(lines.f_hz.min()), float(lines.f_hz.max())
    for fit in fits:
        c = fit.candidate
        flags += [{"effect": c.title, "reason": r} for r in bound_flags(c, fit.x, rel=rel)]
        p = fit.parameters
        if c.effect == "extra_mode" and not f_lo <= p["frequency_hz"] <= f_hi:
            flags.append({"effect": c.title, "reason": f"frequency {p['frequency_hz']:.4g} Hz outside the excited band "
                                                       f"{f_lo:.4g}-{f_hi:.4g} Hz"})
        if c.effect in ("actuator_lag", "input_lag") and p["cutoff_hz"] > 2 * lines.fs:
            flags.append({"effect": c.title, "reason": f"cut-off {p['cutoff_hz']:.4g} Hz far beyond the Nyquist "
                                                       f"frequency {lines.fs / 2:.4g} Hz (in band a delay's twin)"})
    return tuple(flags)
