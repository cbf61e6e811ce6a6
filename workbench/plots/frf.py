"""Frequency-response figures: the MIMO Bode magnitude grid and the distortion (detection-line) plot.

Functions take data (an :class:`~workbench.frf.FRF` or ``(f_hz, G)`` arrays, optionally a
model to overlay) and draw; they never estimate anything.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import NullLocator

from ..errors import ConfigError
from ._common import db, phase_deg, phase_near_deg, shade_bands

__all__ = ["bode_grid", "distortion_plot"]


def bode_grid(frf, model=None, var=None, fig=None, *, n_sigma: float = 2.0, input_names=None,
              output_names=None, title: str | None = None, model_label: str = "model",
              data_label: str = "measured", phase: bool = False, shade=None,
              shade_label: str = "noise-dominated (u SNR < 3)", unit: str | None = None):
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
    phase : bool
        Draw the phase (degrees) under each magnitude; with a model, the measurement is drawn
        on the model's unwrapped branch (the model's phase plus the wrapped difference).
    shade : sequence of (f_lo, f_hi), optional
        Frequency bands to shade (default for an FRF: its noise-dominated bands,
        ``frf.low_snr_bands_hz()``); ``()`` for none.
    unit : str, optional
        Unit of the magnitude, e.g. ``"dB re 1 m/N"`` (default ``"dB"``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if hasattr(frf, "G") and hasattr(frf, "f_hz"):
        f, G = np.asarray(frf.f_hz), np.asarray(frf.G)
        var = frf.var if var is None else var
        input_names = input_names or frf.input_names
        output_names = output_names or frf.output_names
        if shade is None and callable(getattr(frf, "low_snr_bands_hz", None)):
            shade = frf.low_snr_bands_hz()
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
    rows = 2 * l if phase else l
    unit = unit or "dB"
    if fig is None:
        fig = Figure(figsize=(2.6 * m + 1.2, (1.6 if phase else 2.1) * rows + 1.2))
        # a fixed layout: constrained layout doubles the drawing time of a 36-axes grid
        fig.subplots_adjust(left=0.08, right=0.99, bottom=0.05, top=0.93, wspace=0.42,
                            hspace=0.12 if phase else 0.22)
    else:
        fig.clear()
    axes = fig.subplots(rows, m, sharex=True, squeeze=False)
    axes[0, 0].set_xscale("log")     # once for the shared axes (semilogx per line re-scales all of them)
    for i in range(l):
        for j in range(m):
            ax = axes[2 * i if phase else i, j]
            mag = np.abs(G[:, i, j])
            shade_bands(ax, shade, label=shade_label)
            if sigma is not None:
                lo = np.maximum(mag - n_sigma * sigma[:, i, j], mag * 1e-3)
                ax.fill_between(f, db(lo), db(mag + n_sigma * sigma[:, i, j]), color="C0", alpha=0.3, lw=0)
            ax.plot(f, db(mag), color="C0", lw=0.7, label=data_label)
            if Gm is not None:
                ax.plot(f, db(Gm[:, i, j]), color="C3", lw=0.8, ls="--", label=model_label)
            ax.tick_params(labelsize=8)
            ax.xaxis.set_minor_locator(NullLocator())   # decades only: a 36-cell grid draws twice as fast
            ax.grid(True, lw=0.3)
            if i == 0:
                ax.set_title(f"from {input_names[j]}", fontsize=10)
            if j == 0:
                ax.set_ylabel(f"{output_names[i]}\n|G| [{unit}]", fontsize=9)
            if phase:
                axp = axes[2 * i + 1, j]
                shade_bands(axp, shade)
                if Gm is not None:   # the measurement on the model's branch
                    axp.plot(f, phase_near_deg(G[:, i, j], Gm[:, i, j]), color="C0", lw=0.7)
                    axp.plot(f, phase_deg(Gm[:, i, j]), color="C3", lw=0.8, ls="--")
                else:
                    axp.plot(f, phase_deg(G[:, i, j]), color="C0", lw=0.7)
                axp.tick_params(labelsize=8)
                axp.xaxis.set_minor_locator(NullLocator())
                axp.grid(True, lw=0.3)
                if j == 0:
                    axp.set_ylabel("phase [deg]", fontsize=9)
            last = axes[-1, j]
            last.set_xlabel("frequency [Hz]", fontsize=9)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if sigma is not None:
        from matplotlib.patches import Patch

        handles.append(Patch(color="C0", alpha=0.3))
        labels.append(f"+-{n_sigma:g} sigma")
    fig.legend(handles, labels, loc="upper right", fontsize=9, ncols=len(labels), frameon=False)
    if title:
        fig.suptitle(title, fontsize=12, x=0.02, ha="left")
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
        ax.set_ylabel(f"{frf.output_names[i]}\nlevel [dB]", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(True, which="both", lw=0.2)
    axes[-1].set_xlabel("frequency [Hz]", fontsize=9)
    axes[0].legend(fontsize=8, ncols=3, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=12)
    return fig
