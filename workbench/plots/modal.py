"""Modal-analysis figures: mode superposition of one DOF (the paper's Figure 5) and the
s-plane pole map (the closed-loop frequency-vs-damping view is
:func:`workbench.plots.control.damping_map`).

Functions take models or poles and draw; they never compute models.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..errors import ModalError
from ..models import ModalModel
from ._common import continuous_poles, figure_axes

__all__ = ["mode_superposition", "pole_map"]


def _index(names, key, what: str) -> int:
    if isinstance(key, (int, np.integer)):
        if not 0 <= int(key) < len(names):
            raise ModalError(f"{what}: expected an index in 0..{len(names) - 1} or one of {list(names)}, got {key}")
        return int(key)
    if key not in names:
        raise ModalError(f"{what}: expected one of {list(names)}, got {key!r}")
    return list(names).index(key)


def mode_superposition(modal: ModalModel, output: str | int = "y", input: str | int | None = None,
                       f_hz=None, fig=None, rel_floor: float = 1e-6):
    """Magnitude and phase of each mode's contribution to one output/input pair, and their sum.

    Parameters
    ----------
    modal : ModalModel
    output : str or int
        Output (DOF) name or index; default ``"y"`` (the paper's Figure 5).
    input : str or int, optional
        Input name or index; default the input with the same index as the output.
    f_hz : array_like, optional
        Frequencies (Hz); default 1 Hz to 5 kHz.
    fig : matplotlib Figure, optional
    rel_floor : float
        Modes whose contribution stays below ``rel_floor`` times the sum at every frequency
        are not drawn (e.g. the rigid modes of other DOFs, whose output columns are zero here).
    """
    if not isinstance(modal, ModalModel):
        raise ModalError(f"modal: expected a ModalModel, got {type(modal).__name__}")
    names = list(modal.output_names)
    if isinstance(output, str) and output not in names and output == "y":
        output = min(1, len(names) - 1)
    o = _index(names, output, "output")
    i = _index(list(modal.input_names), o if input is None and o < modal.n_inputs else (input or 0), "input")
    f = np.geomspace(1.0, 5e3, 2000) if f_hz is None else np.asarray(f_hz, float)
    parts = modal.mode_contributions(f)[:, :, o, i]  # (k, n_freq)
    total = modal.frequency_response(f)[:, o, i]
    fig = fig or Figure(figsize=(7.5, 6))
    ax_m, ax_p = fig.subplots(2, 1, sharex=True) if not fig.axes else fig.axes[:2]
    ref = np.maximum(np.abs(total), 1e-300)
    for k, name in enumerate(modal.mode_names):
        if np.max(np.abs(parts[k]) / ref) < rel_floor:
            continue
        style = "--" if modal.kinds[k] == "rigid" else "-."
        at = "" if modal.kinds[k] == "rigid" else f", {modal.frequency_hz[k]:.1f} Hz"
        label = f"{name} ({modal.kinds[k]}{at})"
        ax_m.loglog(f, np.abs(parts[k]), style, lw=1.2, label=label)
        ax_p.semilogx(f, np.degrees(np.angle(parts[k])), style, lw=1.0)
    ax_m.loglog(f, np.abs(total), "k", lw=1.8, label="sum")
    ax_p.semilogx(f, np.degrees(np.angle(total)), "k", lw=1.5)
    ax_m.set_ylabel("magnitude")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_p.set_yticks([-180, -90, 0, 90, 180])
    ax_m.set_title(f"Mode superposition: {modal.output_names[o]} / {modal.input_names[i]}")
    ax_m.legend(fontsize=8)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    return fig


def pole_map(modal: ModalModel | np.ndarray, reference=None, ax=None, labels: bool = True, *,
             fs: float | None = None):
    """Poles in the s-plane in Hz (``Re s / 2 pi`` on a symlog axis, ``Im s / 2 pi``).

    Parameters
    ----------
    modal : ModalModel or array_like
        A modal model (its poles are drawn and, with ``labels``, annotated per mode) or an
        array of poles: continuous-time (rad/s), or z-plane poles when ``fs`` is given.
    reference : array_like, optional
        Poles of the model that was converted, drawn as circles (same units as ``modal``).
    ax : matplotlib Axes, optional
    labels : bool
        Annotate the modes of a ModalModel.
    fs : float, optional
        Sampling frequency (Hz) of z-plane poles, mapped by ``s = fs log z``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    is_modal = isinstance(modal, ModalModel)
    p = modal.poles() if is_modal else continuous_poles(modal, fs)
    fig, ax = figure_axes(ax, figsize=(6.5, 5), layout=None)
    if reference is not None:
        r = continuous_poles(reference, fs)
        ax.plot(r.real / (2 * np.pi), r.imag / (2 * np.pi), "o", mfc="none", ms=9, label="input model")
    ax.plot(p.real / (2 * np.pi), p.imag / (2 * np.pi), "x", ms=8, mew=2, label="modal model" if is_modal else "poles")
    if labels and is_modal:
        for k in range(modal.n_modes):
            if modal.kinds[k] != "rigid":
                pk = p[2 * k:2 * k + 2]
                top = pk[np.argmax(pk.imag)]
                ax.annotate(f"{modal.mode_names[k]}: {modal.frequency_hz[k]:.1f} Hz, zeta {modal.zeta[k]:.3g}",
                            (top.real / (2 * np.pi), top.imag / (2 * np.pi)), fontsize=8,
                            xytext=(5, 5), textcoords="offset points")
        n_r = len(modal.indices("rigid"))
        if n_r:
            ax.annotate(f"{n_r} rigid modes (double poles at 0)", (0, 0), fontsize=8,
                        xytext=(5, -12), textcoords="offset points")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.axvline(0, color="k", lw=0.6)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("Re s / 2 pi [Hz]")
    ax.set_ylabel("Im s / 2 pi [Hz]")
    ax.set_title("Pole map")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig
