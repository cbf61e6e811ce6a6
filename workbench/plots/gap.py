"""Figures of the gap workflow: the residual before and after, per line and per channel and
band, and the candidates' scores.

Functions take a :class:`workbench.gap.GapResult`'s numbers and draw; they never fit.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["residual_lines", "residual_cells", "candidate_scores"]


def residual_lines(f_hz, before, after, *, title: str | None = None, fig=None):
    """Normalised residual per line (cost over its expectation, 1 for a right model), before
    and after the effects found, on a log-log scale."""
    fig = fig or Figure(figsize=(8, 3.6))
    ax = fig.subplots()
    f = np.asarray(f_hz, float)
    ax.loglog(f, np.maximum(before, 1e-3), ".", ms=3, color="tab:red", label="nominal model")
    ax.loglog(f, np.maximum(after, 1e-3), ".", ms=3, color="tab:blue", label="with the effects found")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="expected for a right model")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("normalised residual [1]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def residual_cells(channels_before, channels_after, *, fig=None):
    """Normalised residual per output channel (rows) and band (columns), before and after,
    as two heat maps on a common log colour scale."""
    fig = fig or Figure(figsize=(9, 3.8))
    axes = fig.subplots(1, 2, sharey=True)
    mats, outs, bands = [], [], []
    for chans in (channels_before, channels_after):
        outs = list(dict.fromkeys(c["output"] for c in chans))
        bands = list(dict.fromkeys(tuple(c["band_hz"]) for c in chans))
        M = np.full((len(outs), len(bands)), np.nan)
        for c in chans:
            M[outs.index(c["output"]), bands.index(tuple(c["band_hz"]))] = c["normalised"]
        mats.append(np.log10(np.maximum(M, 1e-3)))
    vmax = max(1.0, float(np.nanmax(mats[0])) if mats[0].size else 1.0)
    for ax, M, title in zip(axes, mats, ("nominal model", "with the effects found")):
        im = ax.imshow(M, aspect="auto", cmap="magma_r", vmin=-0.5, vmax=vmax)
        ax.set_xticks(range(len(bands)), [f"{lo:.0f}-{hi:.0f}" for lo, hi in bands], rotation=45, fontsize=7)
        ax.set_yticks(range(len(outs)), outs)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("band [Hz]")
    fig.subplots_adjust(bottom=0.3, top=0.9)
    fig.colorbar(im, ax=list(axes), label="log10 normalised residual")
    return fig


def candidate_scores(candidates, *, fig=None, n: int = 12):
    """The candidates of a round: their score (likelihood ratio minus the BIC penalty), the
    significant ones filled."""
    fig = fig or Figure(figsize=(8, 3.6))
    ax = fig.subplots()
    rows = list(candidates)[:n]
    labels = [c["effect"] + (f"({c['target']})" if c.get("target") else "") for c in rows]
    scores = np.array([float(c["score"]) for c in rows])
    sym = np.sign(scores) * np.log10(1 + np.abs(scores))
    colors = ["tab:green" if c.get("significant") else "lightgray" for c in rows]
    ax.barh(range(len(rows)), sym, color=colors, edgecolor="k", lw=0.5)
    ax.set_yticks(range(len(rows)), labels, fontsize=8)
    ax.invert_yaxis()
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("score, sign(s) log10(1 + |s|)  (green: significant)")
    fig.tight_layout()
    return fig
