"""The final check: is what is left of the residual noise, and is every effect found plausible?

After the last round the augmented model ``G`` is tested against a flexible alternative of the
same data with the same noise model: in every window of ``n_window`` consecutive lines, ``G``
plus a constant complex correction,

* ``G + Delta`` (``Delta`` any ``l x m`` matrix: ``2 l m`` real parameters),
* ``G diag(d)`` (input side: ``2 m``) and ``diag(d) G`` (output side: ``2 l``),
* one output's row or one input's column of ``Delta`` free (where: channels),

each fitted by least squares on the whitened residual (linear in the correction) and tested by
the likelihood ratio ``LR = (q / nu) 2 (V_0 - V_1)`` against chi-square. The full correction
decides, at ``alpha`` over the windows (Bonferroni); the others say where the residual stays.
This is as sensitive as the search (the same statistic on the same lines), and it is
local: an effect confined to a band is not averaged away by the lines it leaves alone.

Plausibility: an effect found with a parameter at the bound of its search, an extra mode
outside the excited band, an actuator lag far beyond the Nyquist frequency (in band only a
phase lag, a delay's twin) or a delay at its largest value is flagged. ``explained`` is true
only when no window is significant, nothing is flagged and the detection lines show no
distortion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.stats

from ..fit.sml import _residual_cholesky, whitened
from .lines import GapLines

__all__ = ["FinalCheck", "final_check", "plausibility"]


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


def _lr_of(A: np.ndarray, r: np.ndarray, scale: float) -> float:
    """``scale * 2 * (||r||^2 - min ||r - A d||^2)`` for complex ``A`` (n, k), ``r`` (n,)."""
    d, *_ = np.linalg.lstsq(A, r, rcond=None)
    res = r - A @ d
    return float(scale * 2.0 * (np.vdot(r, r).real - np.vdot(res, res).real))


def _designs(Linv: np.ndarray, G: np.ndarray, U: np.ndarray):
    """Whitened designs of one window's corrections, rows (line, output, experiment)."""
    n, l, m = G.shape
    n_exp = U.shape[2]
    # full: d vec(Delta) -> L^-1 Delta U; entry (a, b) contributes L^-1[:, a] U[b, :]
    full = np.einsum("kia,kbe->kieab", Linv, U).reshape(n * l * n_exp, l * m)
    LG = Linv @ G                                                    # (n, l, m)
    inp = np.einsum("kib,kbe->kieb", LG, U).reshape(n * l * n_exp, m)
    GU = G @ U                                                       # (n, l, n_exp)
    out = np.einsum("kia,kae->kiea", Linv, GU).reshape(n * l * n_exp, l)
    return full.reshape(n * l * n_exp, l, m), inp, out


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
        The significant windows (``band_hz``, ``lr``, ``dof``, ``p_value``, ``side``, ``outputs``,
        ``inputs``).
    n_windows : int
    level : float
        The per-window level.
    """
    r = whitened(G, lines.Y, lines.U, lines.Cz, lines.P)             # (n_lines, l, n_exp)
    L = _residual_cholesky(G, lines.Cz, lines.P)
    Linv = np.linalg.inv(L)
    l, m = lines.l, lines.m
    starts = list(range(0, lines.n_lines, n_window))
    if len(starts) > 1 and lines.n_lines - starts[-1] < n_window // 2:
        starts.pop()                                                 # the last short window joins the one before
    ends = starts[1:] + [lines.n_lines]
    level = alpha / max(len(starts), 1)
    scale = lines.lr_scale
    out = []
    for a, b in zip(starts, ends):
        rw = r[a:b].reshape(-1)
        full, inp, outp = _designs(Linv[a:b], G[a:b], lines.U[a:b])
        k_full = 2 * l * m
        lr = _lr_of(full.reshape(full.shape[0], -1), rw, scale)
        p = float(scipy.stats.chi2.sf(lr, k_full))
        if not p < level:
            continue
        lr_in, lr_out = _lr_of(inp, rw, scale), _lr_of(outp, rw, scale)
        p_in, p_out = float(scipy.stats.chi2.sf(lr_in, 2 * m)), float(scipy.stats.chi2.sf(lr_out, 2 * l))
        # which side: the one-sided correction that leaves what the full one leaves (its rest not significant)
        rest_in = float(scipy.stats.chi2.sf(max(lr - lr_in, 0.0), k_full - 2 * m))
        rest_out = float(scipy.stats.chi2.sf(max(lr - lr_out, 0.0), k_full - 2 * l))
        sides = [s for s, rest in (("input", rest_in), ("output", rest_out)) if rest > level]
        side = sides[0] if len(sides) == 1 else ("input or output" if sides else "neither (a full correction)")
        lev_ch = level / (l + m)
        outs = [lines.output_names[i] for i in range(l)
                if scipy.stats.chi2.sf(_lr_of(full[:, i, :], rw, scale), 2 * m) < lev_ch]
        ins = [lines.input_names[j] for j in range(m)
               if scipy.stats.chi2.sf(_lr_of(full[:, :, j], rw, scale), 2 * l) < lev_ch]
        out.append({"band_hz": [float(lines.f_hz[a]), float(lines.f_hz[b - 1])], "lines": int(b - a), "lr": lr,
                    "dof": k_full, "p_value": p, "side": side, "lr_input_side": lr_in, "p_input_side": p_in,
                    "lr_output_side": lr_out, "p_output_side": p_out, "outputs": outs, "inputs": ins})
    return tuple(out), len(starts), level


def plausibility(fits, lines: GapLines, *, rel: float = 1e-3) -> tuple[dict, ...]:
    """Flags of implausible effects among the fitted candidates ``fits`` (see the module)."""
    flags = []
    f_lo, f_hi = float(lines.f_hz.min()), float(lines.f_hz.max())
    for fit in fits:
        c = fit.candidate
        x = np.asarray(fit.x, float)
        lo, hi = np.asarray(c.lower, float), np.asarray(c.upper, float)
        span = np.where(np.isfinite(hi - lo), hi - lo, np.inf)
        for i, lab in enumerate(c.labels):
            if not np.isfinite(span[i]):
                continue
            tol = rel * span[i]
            if x[i] - lo[i] <= tol or hi[i] - x[i] <= tol:
                # a delay or gain at zero change is no bound hit of the physics: only the far ends count
                side = "lower" if x[i] - lo[i] <= tol else "upper"
                if c.effect in ("time_delay", "input_delay") and side == "lower":
                    continue
                flags.append({"effect": c.title, "reason": f"{lab} at the {side} bound of its search "
                                                             f"({(lo if side == 'lower' else hi)[i]:.4g})"})
        p = fit.parameters
        if c.effect == "extra_mode" and not f_lo <= p["frequency_hz"] <= f_hi:
            flags.append({"effect": c.title, "reason": f"frequency {p['frequency_hz']:.4g} Hz outside the excited band "
                                                       f"{f_lo:.4g}-{f_hi:.4g} Hz"})
        if c.effect in ("actuator_lag", "input_lag") and p["cutoff_hz"] > 2 * lines.fs:
            flags.append({"effect": c.title, "reason": f"cut-off {p['cutoff_hz']:.4g} Hz far beyond the Nyquist "
                                                       f"frequency {lines.fs / 2:.4g} Hz (in band a delay's twin)"})
    return tuple(flags)
