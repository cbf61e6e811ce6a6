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

__all__ = ["db", "figure_axes", "pole_sets", "continuous_poles"]


def db(x) -> np.ndarray:
    """``20 log10 |x|`` (zeros give a very small number instead of ``-inf``)."""
    return 20 * np.log10(np.maximum(np.abs(x), 1e-300))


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
