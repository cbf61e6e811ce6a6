"""What the demo's steps share: the state, and the small helpers of their report sections."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..experiment import ExperimentConfig
from ..frf import relative_error
from ..report import Report
from ..stage import Stage

__all__ = ["DemoState", "frf_quality"]


@dataclass
class DemoState:
    """What the demo steps share: settings, intermediate results and the report."""

    out_dir: Path
    rng: np.random.Generator
    progress: bool = True
    stage: Stage = field(default_factory=Stage)
    config: ExperimentConfig = field(default_factory=ExperimentConfig)
    report: Report = field(default_factory=lambda: Report("Workbench demo: 6-DOF wafer stage"))
    results: dict[str, Any] = field(default_factory=dict)   # step name -> its outputs
    timings: dict[str, float] = field(default_factory=dict)
    designs_dir: Path | None = None   # folder with baseline.py, pole_placement.py (default: the shipped designs)


def frf_quality(frf, G_model: np.ndarray, band: tuple[float, float] = (2.0, 3000.0)) -> dict[str, float]:
    """Agreement of a measured FRF with a model response at the same lines.

    Returns the median and maximum per-line relative error ``||G - G_m||_F / ||G_m||_F``,
    the fraction of lines in ``band`` within 1 %, and the rms z-score ``|G - G_m| / sigma``
    over all lines and elements.
    """
    err = relative_error(frf.G, G_model)
    sel = (frf.f_hz >= band[0]) & (frf.f_hz <= band[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        z2 = np.abs(frf.G - G_model) ** 2 / frf.var
    finite = np.isfinite(z2)
    return {
        "median_rel_error": float(np.median(err)),
        "max_rel_error": float(err.max()),
        "fraction_within_1pct": float(np.mean(err[sel] < 0.01)) if sel.any() else float("nan"),
        "z_rms": float(np.sqrt(np.mean(z2[finite]))) if finite.any() else float("nan"),
    }


def _truth_rows(model, reference) -> dict:
    """Flexible modes of ``model`` next to those of ``reference`` (matched by frequency)."""
    rows: dict[str, list] = {"mode": [], "f [Hz]": [], "f true [Hz]": [], "f error [1]": [], "zeta [1]": [],
                             "zeta true [1]": [], "zeta error [%]": []}
    fr, zr = reference.frequency_hz[reference.indices("flexible")], reference.zeta[reference.indices("flexible")]
    for i in model.indices("flexible"):
        j = int(np.argmin(np.abs(fr - model.frequency_hz[i])))
        rows["mode"].append(model.mode_names[i])
        rows["f [Hz]"].append(f"{model.frequency_hz[i]:.4f}")
        rows["f true [Hz]"].append(f"{fr[j]:.4f}")
        rows["f error [1]"].append(f"{model.frequency_hz[i] / fr[j] - 1:+.2e}")
        rows["zeta [1]"].append(f"{model.zeta[i]:.5f}")
        rows["zeta true [1]"].append(f"{zr[j]:.5f}")
        rows["zeta error [%]"].append(f"{model.zeta[i] / zr[j] - 1:+.2%}")
    return rows


def _yes(ok: bool) -> str:
    return "yes" if ok else "NO"


def _relative(path) -> str:
    """``path`` relative to the working directory when below it, else as given."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(p)
