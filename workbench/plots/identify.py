"""Identification figures: the singular values of the subspace step and the identified poles.

Functions take an :class:`~workbench.identify.Identified` result (or arrays) and draw; they
never identify anything.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from ._common import figure_axes

__all__ = ["singular_values", "poles"]

_axes = partial(figure_axes, figsize=(6.4, 4.0), layout=None)


def singular_values(result, order: int | None = None, ax=None, fig=None, *, title: str | None = None):
    """Singular values of the weighted projection on a log scale, the chosen order marked.

    Parameters
    ----------
    result : Identified or array_like
        An identification result, or the singular values themselves.
    order : int, optional
        Order to mark (default ``result.order``).
    ax, fig : matplotlib Axes / Figure, optional
        Where to draw.

    Returns
    -------
    matplotlib.figure.Figure
    """
    s = np.asarray(getattr(result, "singular_values", result), float)
    order = getattr(result, "order", None) if order is None else order
    fig, ax = _axes(ax, fig)
    k = np.arange(1, s.size + 1)
    ax.semilogy(k, np.maximum(s, 1e-300), "o-", ms=3, lw=0.8)
    if order:
        ax.axvline(order + 0.5, color="C3", ls="--", lw=1, label=f"order {order}")
        ax.legend(loc="upper right")
    ax.set_xlabel("index")
    ax.set_ylabel("singular value")
    weighting = getattr(result, "weighting", None)
    ax.set_title(title or ("Singular values" + (f" ({weighting.upper()})" if weighting else "")))
    ax.grid(True, which="both", alpha=0.3)
    return fig


def poles(model, ax=None, fig=None, *, title: str | None = None):
    """Poles of a discrete model in the z-plane with the unit circle (zoomed view inset-free).

    Parameters
    ----------
    model : StateSpaceModel or Identified
        Discrete-time model (an ``Identified`` result's ``model`` is used).

    Returns
    -------
    matplotlib.figure.Figure
    """
    model = getattr(model, "model", model)
    p = model.poles()
    fig, ax = _axes(ax, fig)
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), color="0.6", lw=0.8)
    ax.plot(p.real, p.imag, "x", color="C0")
    ax.set_aspect("equal")
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.set_title(title or "Identified poles")
    ax.grid(True, alpha=0.3)
    return fig
