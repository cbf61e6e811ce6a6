"""Residual analysis of a model against measured lines: where, how much and what shape.

:func:`residual_analysis` reports, for a model response ``G`` on :class:`GapLines`,

* the normalised SML residual per line, per band and per output channel and band, with
  p-values (about 1 for the right model; the noise model is the consistent one of the SML fit);
* the structure of the ratio between measurement and model at every line (square plants):
  ``R = G^-1 G_hat`` (input side: a column pattern, e.g. an actuator gain) and
  ``Q = G_hat G^-1`` (output side: a row pattern, e.g. sensor crosstalk), with the share of
  ``R - I`` that a scalar per line explains (a delay or a low-pass on every input);
* the phase slope of that scalar against frequency (an apparent delay), its magnitude trend,
  the low-frequency apparent stiffness of every rigid axis, and the residual's peaks, each
  marked as near a mode of the model (shifted) or new (an extra resonance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fit.sml import CHECK_BANDS_HZ, cost_moments, scaled_chi2_sf
from ..models import ModalModel
from .lines import GapLines

__all__ = ["ResidualAnalysis", "residual_analysis"]


@dataclass(frozen=True, eq=False)
class ResidualAnalysis:
    """The residual of one model on the measured lines (see the module docstring)."""

    f_hz: np.ndarray
    line_z: np.ndarray                   # per line: cost / its expectation
    bands: tuple[dict, ...]              # band_hz, normalised, p_value
    channels: tuple[dict, ...]           # output, band_hz, normalised
    ratio: dict                          # scalar_share, input_share, output_share
    apparent_delay_s: float
    gain_trend: float                    # d|scalar| / df per kHz (negative: roll-off)
    stiffness_hz: dict                   # rigid axis -> apparent suspension frequency (NaN: none)
    peaks: tuple[dict, ...]              # frequency_hz, z, near_mode

    def as_dict(self) -> dict:
        return {"bands": list(self.bands), "channels": list(self.channels), "ratio": self.ratio,
                "apparent_delay_s": self.apparent_delay_s, "gain_trend_per_khz": self.gain_trend,
                "stiffness_hz": self.stiffness_hz, "peaks": list(self.peaks)}


def _bands(lines: GapLines, lc: np.ndarray) -> list[dict]:
    out = []
    edges = list(CHECK_BANDS_HZ) + [np.inf]
    f = lines.f_hz
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (f >= lo) & (f < hi)
        if not np.any(sel):
            continue
        n = int(np.count_nonzero(sel))
        mean, var = cost_moments(lines.nu, lines.l, lines.n_exp, n, 0)
        s = float(lc[sel].sum())
        out.append({"band_hz": [float(max(lo, f[sel].min())), float(f[sel].max())], "lines": n,
                    "normalised": s / mean, "p_value": scaled_chi2_sf(s, mean, var)})
    return out


def _channels(lines: GapLines, G: np.ndarray, bands: list[dict]) -> list[dict]:
    oc = lines.output_cost(G)
    mu1 = lines.nu / (lines.nu - 1) * lines.m
    out = []
    for b in bands:
        lo, hi = b["band_hz"]
        sel = (lines.f_hz >= lo) & (lines.f_hz <= hi)
        for a, name in enumerate(lines.output_names):
            out.append({"output": name, "band_hz": b["band_hz"], "normalised": float(oc[sel, a].mean() / mu1)})
    return out


def _ratios(lines: GapLines, G: np.ndarray) -> tuple[dict, float, float]:
    nan = {"scalar_share": float("nan"), "input_share": float("nan"), "output_share": float("nan")}
    if lines.l != lines.m:
        return nan, float("nan"), float("nan")
    sel = lines.snr_ok()
    if np.count_nonzero(sel) < 3:
        return nan, float("nan"), float("nan")
    try:
        Ginv = np.linalg.inv(G[sel])
    except np.linalg.LinAlgError:
        return nan, float("nan"), float("nan")
    Gh = lines.G_hat[sel]
    Iden = np.eye(lines.m)
    R = Ginv @ Gh                                   # input side
    Q = Gh @ Ginv                                   # output side
    rho = np.trace(R, axis1=1, axis2=2) / lines.m
    dR = R - Iden
    tot = float(np.sum(np.abs(dR) ** 2)) or 1e-300
    scalar = 1 - float(np.sum(np.abs(R - rho[:, None, None] * Iden) ** 2)) / tot
    diag_in = 1 - float(np.sum(np.abs(R - np.einsum("kii->ki", R)[:, :, None] * Iden) ** 2)) / tot
    dQ = Q - Iden
    offq = dQ * (1 - Iden)
    out_share = float(np.sum(np.abs(offq) ** 2)) / (float(np.sum(np.abs(dQ) ** 2)) or 1e-300)
    w = 2 * np.pi * lines.f_hz[sel]
    ph = np.unwrap(np.angle(rho))
    delay = float(-np.polyfit(w, ph, 1)[0]) if w.size > 1 else float("nan")
    trend = float(np.polyfit(lines.f_hz[sel] / 1000.0, np.abs(rho), 1)[0]) if w.size > 1 else float("nan")
    return {"scalar_share": scalar, "input_share": diag_in, "output_share": out_share}, delay, trend


def _stiffness(lines: GapLines, G: np.ndarray, model: ModalModel, f_max: float = 30.0) -> dict:
    out = {}
    sel = lines.snr_ok() & (lines.f_hz <= f_max)
    rig = [int(i) for i in model.indices("rigid") if model.omega[i] == 0]
    if np.count_nonzero(sel) < 2 or not rig:
        return out
    w2 = (2 * np.pi * lines.f_hz[sel]) ** 2
    for i in rig:
        a = int(np.argmax(np.abs(model.c_q[:, i])))
        g, gh = G[sel, a, :], lines.G_hat[sel, a, :]
        q = np.real(np.sum(gh * g.conj(), axis=1) / np.maximum(np.sum(np.abs(g) ** 2, axis=1), 1e-300))
        est = w2 * (1 - 1 / np.where(np.abs(q) > 1e-12, q, np.nan))
        v = float(np.nanmedian(est))
        out[model.mode_names[i]] = float(np.sqrt(v) / (2 * np.pi)) if v > 0 else float("nan")
    return out


def _peaks(lines: GapLines, z: np.ndarray, model: ModalModel, threshold: float = 3.0, n: int = 5) -> list[dict]:
    zs = np.convolve(z, np.ones(3) / 3, mode="same")
    f = lines.f_hz
    flex = [(model.mode_names[i], float(model.frequency_hz[i])) for i in model.indices("flexible")]
    out: list[dict] = []
    for k in np.argsort(zs)[::-1]:
        if len(out) >= n or zs[k] < threshold:
            break
        if any(abs(f[k] - p["frequency_hz"]) <= 0.05 * p["frequency_hz"] for p in out):
            continue
        near = [name for name, fm in flex if abs(f[k] - fm) <= 0.1 * fm]
        out.append({"frequency_hz": float(f[k]), "z": float(zs[k]), "near_mode": near[0] if near else None})
    return out


def residual_analysis(lines: GapLines, G: np.ndarray, model: ModalModel) -> ResidualAnalysis:
    """The residual of response ``G`` (of ``model`` plus any effects) on ``lines``."""
    lc = lines.line_cost(G)
    z = lc / lines.line_mean
    bands = _bands(lines, lc)
    ratio, delay, trend = _ratios(lines, G)
    return ResidualAnalysis(lines.f_hz, z, tuple(bands), tuple(_channels(lines, G, bands)), ratio, delay, trend,
                            _stiffness(lines, G, model), tuple(_peaks(lines, z, model)))
