"""Frequency-response figures: the MIMO Bode magnitude grid and the distortion (detection-line) plot.

Functions take data (an :class:`~workbench.frf.FRF` or ``(f_hz, G)`` arrays, optionally a
model to overlay) and draw; they never estimate anything.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..errors import ConfigError
from ._common import db

__all__ = ["bode_grid", "distortion_plot"]


def bode_grid(frf, model=None, var=None, fig=None, *, n_sigma: float = 2.0, input_names=None,
              output_names=None, title: str | None = None, model_label: str = "model",
              data_label: str = "measured"):
    """An ``l x m`` grid of Bode magnitudes (dB), measured over model, with an uncertainty band.

    Parameters
    ----------
    frf : FRF or (f_hz, G)
        Measured response; ``G`` shaped ``(n_freq, l, m)``.
    model : object with ``frequency_response(f_hz)``, or array ``(n_freq, l, m)``, optional
        Drawn dashed over the measurement (evaluated at the measured frequencies).
    var : array_like ``(n_freq, l, m)``, optional
        Element variances; taken from ``frf.var`` when ``frf`` is an FRF. The band is
        ``|G| +- n_sigma * sigma``.
    fig : matplotlib Figure, optional
        Figure to draw on (cleared); a new one otherwise.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if hasattr(frf, "G") and hasattr(frf, "f_hz"):
        f, G = np.asarray(frf.f_hz), np.asarray(frf.G)
        var = frf.var if var is None else var
        input_names = input_names or frf.input_names
        output_names = output_names or frf.output_names
    else:
        try:
            f, G = (np.asarray(a) for a in frf)
        except (TypeError, ValueError):
            raise ConfigError("frf: expected an FRF or a pair (f_hz, G)") from None
    if G.ndim != 3 or G.shape[0] != f.size:
        raise ConfigError(f"frf: expected G of shape ({f.size}, l, m), got {G.shape}")
    n_f, l, m = G.shape
    Gm = None
    if model is not None:
        Gm = np.asarray(model.frequency_response(f) if hasattr(model, "frequency_response") else model)
        if Gm.shape != G.shape:
            raise ConfigError(f"model: expected a response of shape {G.shape}, got {Gm.shape}")
    sigma = None
    if var is not None:
        sigma = np.sqrt(np.asarray(var, dtype=float))
        if sigma.shape != G.shape:
            raise ConfigError(f"var: expected shape {G.shape}, got {sigma.shape}")
    input_names = list(input_names or [f"u{j + 1}" for j in range(m)])
    output_names = list(output_names or [f"y{i + 1}" for i in range(l)])
    if fig is None:
        fig = Figure(figsize=(2.3 * m + 1, 1.9 * l + 1))
        # a fixed layout: constrained layout doubles the drawing time of a 36-axes grid
        fig.subplots_adjust(left=0.07, right=0.99, bottom=0.06, top=0.92, wspace=0.38, hspace=0.22)
    else:
        fig.clear()
    axes = fig.subplots(l, m, sharex=True, squeeze=False)
    for i in range(l):
        for j in range(m):
            ax = axes[i, j]
            mag = np.abs(G[:, i, j])
            if sigma is not None:
                lo = np.maximum(mag - n_sigma * sigma[:, i, j], mag * 1e-3)
                ax.fill_between(f, db(lo), db(mag + n_sigma * sigma[:, i, j]), color="C0", alpha=0.3, lw=0)
            ax.semilogx(f, db(mag), color="C0", lw=0.7, label=data_label)
            if Gm is not None:
                ax.semilogx(f, db(Gm[:, i, j]), color="C3", lw=0.8, ls="--", label=model_label)
            ax.tick_params(labelsize=6)
            ax.grid(True, which="both", lw=0.2)
            if i == 0:
                ax.set_title(input_names[j], fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{output_names[i]} [dB]", fontsize=7)
            if i == l - 1:
                ax.set_xlabel("f [Hz]", fontsize=7)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if sigma is not None:
        from matplotlib.patches import Patch

        handles.append(Patch(color="C0", alpha=0.3))
        labels.append(f"+-{n_sigma:g} sigma")
    fig.legend(handles, labels, loc="upper right", fontsize=7, ncols=len(labels), frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def distortion_plot(frf, fig=None, *, title: str | None = None):
    """Output level on excited, detection (odd) and even lines against the noise floor.

    Per output: the noise floor at the excited lines and the level and floor at the
    non-excited lines, in dB. A linear system shows the detection levels scattered around
    the floor; nonlinear distortion lifts them above it.

    Parameters
    ----------
    frf : FRF
    fig : matplotlib Figure, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    for name in ("detection_level", "detection_floor", "noise_y"):
        if not hasattr(frf, name):
            raise ConfigError(f"frf: expected an FRF (with {name}), got {type(frf).__name__}")
    l = frf.detection_level.shape[1]
    if fig is None:
        fig = Figure(figsize=(10, 1.6 * l + 1))
        fig.subplots_adjust(left=0.08, right=0.99, bottom=0.07, top=0.92, hspace=0.15)
    else:
        fig.clear()
    axes = fig.subplots(l, 1, sharex=True, squeeze=False)[:, 0]
    fd, fe = frf.detection_f_hz, frf.even_f_hz
    for i, ax in enumerate(axes):
        ax.semilogx(fd, 10 * np.log10(np.maximum(frf.detection_level[:, i], 1e-300)), ".", ms=2, color="C3",
                    label="odd detection lines")
        if fe.size:
            ax.semilogx(fe, 10 * np.log10(np.maximum(frf.even_level[:, i], 1e-300)), ".", ms=1.5, color="C2",
                        alpha=0.6, label="even lines")
        ax.semilogx(fd, 10 * np.log10(np.maximum(frf.detection_floor[:, i], 1e-300)), "-", lw=0.6, color="k",
                    label="noise floor")
        ax.set_ylabel(f"{frf.output_names[i]} [dB]", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.grid(True, which="both", lw=0.2)
    axes[-1].set_xlabel("f [Hz]", fontsize=7)
    axes[0].legend(fontsize=6, ncols=3, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
