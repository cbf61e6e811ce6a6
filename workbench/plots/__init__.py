"""Figures. One module per area; functions take data (and an optional ax/fig) and return the figure.

This is the presentation layer: the only part of the package that imports matplotlib. Results
computed below it (an FRF, a fit, a loop) have a ``.plot()`` method that only calls in here.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..io import atomic_write

__all__ = ["save_figure"]

DPI = 110


def save_figure(fig, path: str | os.PathLike, *, dpi: int = DPI) -> Path:
    """Write ``fig`` as a PNG to ``path`` atomically and return the path.

    Examples
    --------
    >>> import os, tempfile
    >>> from matplotlib.figure import Figure
    >>> fig = Figure()
    >>> _ = fig.subplots().plot([0, 1], [1, 0])
    >>> save_figure(fig, os.path.join(tempfile.mkdtemp(), "line.png")).name
    'line.png'
    """
    return atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=dpi))
