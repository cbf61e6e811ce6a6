"""Figures of the structured modal fit: Bode overlay of fitted models on the measured FRF,
and the relative FRF error per line before and after each fit.

Functions take precomputed responses (arrays) and draw; they never fit or evaluate models.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from ..errors import ConfigError
from ._common import db, phase_deg, phase_near_deg, shade_bands

__all__ = ["fit_overlay", "fit_error_plot"]


def fit_overlay(f_hz, G_measured, responses: Mapping[str, np.ndarray], fig=None, *,
                pairs: Sequence[tuple[int, int]] | str | None = None, output_names=None, input_names=None,
                title: str | None = None, shade=None):
    """Magnitude and phase of selected elements: the measurement and each model's response.

    Parameters
    ----------
    f_hz : array_like, shape (n_freq,)
    G_measured : ndarray, shape (n_freq, l, m)
    responses : mapping label -> ndarray (n_freq, l, m)
        Model responses at ``f_hz`` (e.g. "start", "subspace fit", "refined").
    pairs : sequence of (output, input), or "all", optional
        Elements to draw (default: the diagonal, side by side); ``"all"`` draws every element
        in an ``l x m`` grid (magnitude over phase).
    fig : matplotlib Figure, optional
    shade : sequence of (f_lo, f_hi), optional
        Frequency bands to shade (e.g. the FRF's noise-dominated bands).

    The phases are unwrapped along frequency on the last model's branch: the other models
    are shifted by the multiple of 360 degrees closest to it, the measurement is the last
    model's phase plus the wrapped difference; they are compared like for like.

    Returns
    -------
    matplotlib.figure.Figure
    """
    f = np.asarray(f_hz, float)
    G = np.asarray(G_measured)
    if G.ndim != 3 or G.shape[0] != f.size:
        raise ConfigError(f"G_measured: expected shape ({f.size}, l, m), got {G.shape}")
    for k, v in responses.items():
        if np.shape(v) != G.shape:
            raise ConfigError(f"responses[{k!r}]: expected shape {G.shape}, got {np.shape(v)}")
    l, m = G.shape[1:]
    grid = isinstance(pairs, str)
    if grid and pairs != "all":
        raise ConfigError(f"pairs: expected a list of (output, input) pairs or 'all', got {pairs!r}")
    if grid:
        pairs = [(i, j) for i in range(l) for j in range(m)]
    pairs = list(pairs) if pairs is not None else [(i, i) for i in range(min(l, m))]
    out_n = output_names or [f"y{i + 1}" for i in range(l)]
    in_n = input_names or [f"u{j + 1}" for j in range(m)]
    if grid:
        fig = fig or Figure(figsize=(2.6 * m + 1.2, 1.6 * 2 * l + 1.2))
        fig.clear()
        fig.subplots_adjust(left=0.08, right=0.99, bottom=0.05, top=0.93, wspace=0.42, hspace=0.12)
        axes = fig.subplots(2 * l, m, sharex=True, squeeze=False)
        axes[0, 0].set_xscale("log")     # once for the shared axes (semilogx per line re-scales all of them)
        cells = {(i, j): (axes[2 * i, j], axes[2 * i + 1, j]) for i, j in pairs}
    else:
        fig = fig or Figure(figsize=(3.2 * len(pairs), 5.2))
        fig.clear()
        axes = fig.subplots(2, len(pairs), sharex=True, squeeze=False)
        axes[0, 0].set_xscale("log")
        cells = {p: (axes[0, c], axes[1, c]) for c, p in enumerate(pairs)}
    for (i, j), (ax_m, ax_p) in cells.items():
        shade_bands(ax_m, shade, label="noise-dominated")
        shade_bands(ax_p, shade)
        ax_m.plot(f, db(G[:, i, j]), ".", ms=1.5, color="0.45", label="measured")
        last = list(responses.values())[-1][:, i, j] if responses else None
        ref = phase_deg(last) if last is not None else phase_deg(G[:, i, j])
        ax_p.plot(f, phase_near_deg(G[:, i, j], last) if last is not None else ref, ".", ms=1.5, color="0.45")
        for k, (label, R) in enumerate(responses.items()):
            ls = "-" if k == len(responses) - 1 else "--"
            ax_m.plot(f, db(R[:, i, j]), lw=1.0, ls=ls, label=label, color=f"C{k}")
            ax_p.plot(f, phase_deg(R[:, i, j], reference=ref), lw=1.0, ls=ls, color=f"C{k}")
        if grid:
            if i == 0:
                ax_m.set_title(f"from {in_n[j]}", fontsize=10)
            if j == 0:
                ax_m.set_ylabel(f"{out_n[i]}\n|G| [dB]", fontsize=9)
                ax_p.set_ylabel("phase [deg]", fontsize=9)
            if i == l - 1:
                ax_p.set_xlabel("frequency [Hz]", fontsize=9)
        else:
            ax_m.set_title(f"{out_n[i]} / {in_n[j]}", fontsize=10)
            ax_p.set_xlabel("frequency [Hz]")
        for ax in (ax_m, ax_p):
            if grid:
                ax.xaxis.set_minor_locator(NullLocator())   # decades only: the grid draws much faster
            ax.grid(True, which="major" if grid else "both", alpha=0.3)
            ax.tick_params(labelsize=8)
    if not grid:
        axes[0, 0].set_ylabel("magnitude [dB]")
        axes[1, 0].set_ylabel("phase [deg]")
    first = next(iter(cells.values()))[0]
    handles, labels = first.get_legend_handles_labels()
    if grid:
        fig.legend(handles, labels, loc="upper right", fontsize=9, ncols=len(labels), frameon=False)
    else:
        axes[0, -1].legend(fontsize=8, loc="lower left")
    if title:
        fig.suptitle(title, fontsize=12, x=0.02 if grid else 0.5, ha="left" if grid else "center")
    if not grid:
        fig.tight_layout()
    return fig


def fit_error_plot(f_hz, errors: Mapping[str, np.ndarray], ax=None, *, title: str | None = None):
    """Relative FRF error per line (``||G_model - G||_F / ||G||_F``) for each labelled model."""
    f = np.asarray(f_hz, float)
    if ax is None:
        fig = Figure(figsize=(7, 3.5))
        ax = fig.add_subplot(1, 1, 1)
    fig = ax.figure
    for label, e in errors.items():
        e = np.asarray(e, float)
        if e.shape != f.shape:
            raise ConfigError(f"errors[{label!r}]: expected shape {f.shape}, got {e.shape}")
        ax.loglog(f, np.maximum(e, 1e-12), lw=0.8, label=label)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("relative error")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig
