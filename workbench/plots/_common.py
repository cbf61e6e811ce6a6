"""Drawing helpers shared by the figure modules: decibels, axes handling, pole sets.

Examples
--------
>>> db([1.0, 10.0, 0.1])
array([  0.,  20., -20.])
>>> s = continuous_poles(np.exp(np.array([-0.1 + 1.0j])), fs=1.0)
>>> np.round(s, 12)
array([-0.1+1.j])
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["db", "phase_deg", "phase_near_deg", "shade_bands", "figure_axes", "pole_sets", "continuous_poles"]


def db(x) -> np.ndarray:
    """``20 log10 |x|`` (zeros give a very small number instead of ``-inf``)."""
    return 20 * np.log10(np.maximum(np.abs(x), 1e-300))


def phase_deg(x, reference=None) -> np.ndarray:
    """Unwrapped phase of ``x`` in degrees; with ``reference`` (degrees, same length) shifted by
    the multiple of 360 that brings it closest to it (so a model's phase is drawn on the same
    branch as the measurement's).

    Examples
    --------
    >>> phase_deg(np.exp(1j * np.radians([170.0, -170.0])))
    array([170., 190.])
    >>> phase_deg(np.exp(1j * np.radians([10.0])), reference=np.array([370.0]))
    array([370.])
    """
    ph = np.degrees(np.unwrap(np.angle(np.asarray(x, complex))))
    if reference is not None and ph.size:
        ref = np.asarray(reference, float)
        ok = np.isfinite(ref) & np.isfinite(ph)
        if np.any(ok):
            ph = ph - 360.0 * np.round(np.median(ph[ok] - ref[ok]) / 360.0)
    return ph


def phase_near_deg(x, reference_x) -> np.ndarray:
    """Phase of ``x`` in degrees on the branch of ``reference_x``'s unwrapped phase: the
    reference's phase plus the wrapped difference, so a noisy measurement is drawn next to
    its model without 360-degree jumps.

    Examples
    --------
    >>> ref = np.exp(1j * np.radians([170.0, 190.0]))
    >>> phase_near_deg(np.exp(1j * np.radians([-175.0, -160.0])), ref).round(6)
    array([185., 200.])
    """
    ref = phase_deg(reference_x)
    with np.errstate(divide="ignore", invalid="ignore"):
        return ref + np.degrees(np.angle(np.asarray(x, complex) / np.asarray(reference_x, complex)))


def shade_bands(ax, bands, *, label: str | None = None, color: str = "0.85") -> None:
    """Shade frequency ``bands`` (``[(f_lo, f_hi), ...]`` in Hz) behind the curves of ``ax``."""
    for k, (lo, hi) in enumerate(bands or ()):
        ax.axvspan(lo, hi, color=color, alpha=0.6, lw=0, zorder=0, label=label if k == 0 else None)


def figure_axes(ax=None, fig=None, *, figsize=(7, 4), layout: str | None = "constrained"):
    """``(figure, axes)``: the given axes and their figure, the given figure cleared with one new
    axes, or a new single-axes figure of size ``figsize``."""
    if ax is not None:
        return ax.figure, ax
    if fig is None:
        fig = Figure(figsize=figsize, layout=layout)
    else:
        fig.clear()
    return fig, fig.add_subplot(1, 1, 1)


def pole_sets(poles) -> list[np.ndarray]:
    """One complex array per pole set: ``poles`` is an array or a list/tuple of arrays."""
    sets = poles if isinstance(poles, (list, tuple)) else [poles]
    return [np.asarray(p, complex).reshape(-1) for p in sets]


def continuous_poles(poles, fs: float | None = None) -> np.ndarray:
    """Continuous-time poles (rad/s): ``poles`` as they are, or z-plane poles mapped by
    ``s = fs log z`` when the sampling frequency ``fs`` (Hz) is given (``z = 0`` maps to a
    very fast real pole)."""
    p = np.asarray(poles, complex).reshape(-1)
    if fs is None:
        return p
    with np.errstate(divide="ignore"):
        return np.log(np.where(p == 0, 1e-300, p)) * fs
