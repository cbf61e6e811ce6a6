"""From a dataset to a fitted modal model: the one identify -> modal -> fit orchestration.

:func:`fit_dataset` is what the demo, ``workbench fit`` and ``workbench.fit`` (the front door)
all run: the nonparametric FRF (:func:`workbench.frf.estimate_frf`), the ORT subspace estimate
(:func:`workbench.identify.identify_ort`), its modal conversion and starting model
(:func:`workbench.fit.start.default_start`), then the two fits
(:func:`workbench.fit.fit_modal`). :func:`frf_errors` and :func:`fit_summary` are the numbers
the demo and the command line report about the result.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data import load_dataset
from ..frf import FRF, estimate_frf
from ..identify import Identified, identify_ort
from ..modal import ModalConversion
from ..models import ModalModel
from .files import modal_std_arrays
from .fitting import FitResult, FitSettings, fit_modal, relative_frf_error
from .start import default_start
from .structure import StructureOptions

__all__ = ["DatasetFit", "fit_dataset", "frf_errors", "fit_summary"]

STEPS = ("frf", "identify", "modal", "fit")


@dataclass(frozen=True, eq=False)
class DatasetFit:
    """Everything :func:`fit_dataset` produced, step by step.

    Attributes
    ----------
    frf : FRF
        The nonparametric FRF of the dataset (the refinement's target).
    identified : Identified
        The ORT subspace estimate.
    conversion : ModalConversion
        The estimate in the paper's modal form (with its rigid tolerance).
    start : ModalModel
        The starting model of the fits (:func:`workbench.fit.start.starting_model`).
    start_notes : tuple of str
        What the starting model changed in the conversion.
    result : FitResult
        The two fits; ``result.model`` is the fitted continuous-time modal model.
    timings : dict of str -> float
        Seconds per step (``frf``, ``identify``, ``modal``, ``fit``) and ``total``.
    """

    frf: FRF
    identified: Identified
    conversion: ModalConversion
    start: ModalModel
    start_notes: tuple[str, ...]
    result: FitResult
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def model(self) -> ModalModel:
        """The fitted modal model (``result.model``)."""
        return self.result.model


def fit_dataset(dataset, *, order: int | None = None, options: StructureOptions | None = None,
                settings: FitSettings | None = None, progress: bool = False) -> DatasetFit:
    """Identify (ORT), convert to modal form, fit to the estimate, refine on the FRF.

    Parameters
    ----------
    dataset : workbench.data.Dataset or path
        Periodic closed-loop data (the FRF needs whole periods), or a dataset file
        (:func:`workbench.data.load_dataset`).
    order : int, optional
        Subspace model order (default: the automatic choice).
    options : StructureOptions, optional
        What the fits may change (default :class:`StructureOptions`).
    settings : FitSettings, optional
        Solver settings of both fits.
    progress : bool
        Show a progress bar over the steps (for the command line).

    Returns
    -------
    DatasetFit
    """
    if isinstance(dataset, (str, os.PathLike)):
        dataset = load_dataset(dataset)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(STEPS), desc="fit", unit="step")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()

    def done(name: str) -> None:
        nonlocal t0
        now = time.perf_counter()
        timings[name] = now - t0
        t0 = now
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update(1)

    try:
        frf = estimate_frf(dataset)
        done("frf")
        identified = identify_ort(dataset, order) if order is not None else identify_ort(dataset)
        done("identify")
        start, notes, conversion = default_start(identified, frf, dataset.fs)
        done("modal")
        result = fit_modal(identified, frf, start=start, fs=dataset.fs, options=options, settings=settings)
        done("fit")
    finally:
        if bar is not None:
            bar.close()
    timings["total"] = sum(timings.values())
    return DatasetFit(frf, identified, conversion, start, tuple(notes), result, timings)


def frf_errors(model: ModalModel, frf, fs: float | None = None, G_ref=None) -> dict[str, float]:
    """Relative error ``||G_model - G_ref||_F / ||G_ref||_F`` per line at the FRF's lines:
    median over the rigid band (1-20 Hz) and over 20 Hz - 3 kHz. ``G_ref`` defaults to the
    measured ``frf.G`` (pass a true model's response at ``frf.f_hz`` to compare with it)."""
    fs = fs or frf.fs
    f = np.asarray(frf.f_hz, float)
    e = relative_frf_error(model, np.asarray(frf.G if G_ref is None else G_ref), f, fs)
    out = {}
    for key, (lo, hi) in (("rigid_1_20hz", (1.0, 20.0)), ("band_20hz_3khz", (20.0, 3000.0))):
        sel = (f >= lo) & (f <= hi)
        out[key] = float(np.median(e[sel])) if np.any(sel) else float("nan")
    return out


def fit_summary(result: FitResult) -> dict[str, Any]:
    """JSON-ready summary: ``modes``, ``rigid_b`` and the fits' diagnostics (``fits``, one per
    fit step)."""
    m = result.model
    std = modal_std_arrays(result)
    modes = []
    for i in range(m.n_modes):
        modes.append(dict(
            name=m.mode_names[i], kind=m.kinds[i], frequency_hz=float(m.frequency_hz[i]),
            damping_ratio=float(m.zeta[i]), b=m.b[i].tolist(), c_q=m.c_q[:, i].tolist(),
            c_v=m.c_v[:, i].tolist(), frequency_hz_std=float(std["omega"][i] / (2 * np.pi)),
            damping_ratio_std=float(std["zeta"][i])))
    rig = m.indices("rigid")
    return dict(
        modes=modes, rigid_b=m.b[rig].tolist(), rigid_b_std=std["b"][rig].tolist(),
        converged=bool(result.converged), fits=[r.as_dict() for r in result.reports],
    )
