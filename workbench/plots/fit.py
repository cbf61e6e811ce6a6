"""Figures of the structured modal fit: Bode overlay of fitted models on the measured FRF,
and the relative FRF error per line before and after each fit.

Functions take precomputed responses (arrays) and draw; they never fit or evaluate models.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from ..errors import ConfigError
from ._common import db

__all__ = ["fit_overlay", "fit_error_plot"]


def fit_overlay(f_hz, G_measured, responses: Mapping[str, np.ndarray], fig=None, *,
                pairs: Sequence[tuple[int, int]] | None = None, output_names=None, input_names=None,
                title: str | None = None):
    """Magnitude and phase of selected elements: the measurement and each model's response.

    Parameters
    ----------
    f_hz : array_like, shape (n_freq,)
    G_measured : ndarray, shape (n_freq, l, m)
    responses : mapping label -> ndarray (n_freq, l, m)
        Model responses at ``f_hz`` (e.g. "start", "subspace fit", "refined").
    pairs : sequence of (output, input), optional
        Elements to draw (default: the diagonal).
    fig : matplotlib Figure, optional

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
    pairs = list(pairs) if pairs is not None else [(i, i) for i in range(min(l, m))]
    out_n = output_names or [f"y{i + 1}" for i in range(l)]
    in_n = input_names or [f"u{j + 1}" for j in range(m)]
    fig = fig or Figure(figsize=(3.2 * len(pairs), 5.2))
    fig.clear()
    axes = fig.subplots(2, len(pairs), sharex=True, squeeze=False)
    for c, (i, j) in enumerate(pairs):
        ax_m, ax_p = axes[0, c], axes[1, c]
        ax_m.semilogx(f, db(G[:, i, j]), ".", ms=1.5, color="0.55", label="measured")
        ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(G[:, i, j]))), ".", ms=1.5, color="0.55")
        for k, (label, R) in enumerate(responses.items()):
            ls = "-" if k == len(responses) - 1 else "--"
            ax_m.semilogx(f, db(R[:, i, j]), lw=1.0, ls=ls, label=label)
            ax_p.semilogx(f, np.degrees(np.unwrap(np.angle(R[:, i, j]))), lw=1.0, ls=ls)
        ax_m.set_title(f"{out_n[i]} / {in_n[j]}", fontsize=9)
        ax_p.set_xlabel("frequency [Hz]")
        ax_m.grid(True, which="both", alpha=0.3)
        ax_p.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("magnitude [dB]")
    axes[1, 0].set_ylabel("phase [deg]")
    axes[0, -1].legend(fontsize=7, loc="lower left")
    if title:
        fig.suptitle(title)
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
