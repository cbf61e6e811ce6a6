"""From a dataset to a fitted modal model: the one identify -> modal -> fit orchestration.

:func:`fit_dataset` is what the demo, ``workbench fit`` and ``workbench.fit`` (the front door)
all run: the nonparametric FRF (:func:`workbench.frf.estimate_frf`), the ORT subspace estimate
(:func:`workbench.identify.identify_ort`), its modal conversion and starting model
(:func:`workbench.fit.start.default_start`), then the two fits
(:func:`workbench.fit.fit_modal`). :func:`frf_errors` and :func:`fit_summary` are the numbers
the demo and the command line report about the result.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..data import load_dataset
from ..errors import ConfigError, FitError, WorkbenchError
from ..frf import FRF, estimate_frf
from ..identify import Identified, identify_ort
from ..modal import ModalConversion
from ..models import ModalModel, StateSpaceModel
from .files import modal_std_arrays
from .fitting import FitResult, FitSettings, fit_modal, fit_to_frf, relative_frf_error
from .sml import fit_sml, sml_applicable
from .start import default_start, rigid_evidence
from .structure import StructureOptions

__all__ = ["DatasetFit", "fit_dataset", "frf_errors", "error_bands", "band_lines", "fit_summary"]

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
    rigid_evidence : dict
        What the estimate says about its rigid modes
        (:func:`workbench.fit.start.rigid_evidence`).
    """

    frf: FRF
    identified: Identified
    conversion: ModalConversion
    start: ModalModel
    start_notes: tuple[str, ...]
    result: FitResult
    timings: dict[str, float] = field(default_factory=dict)
    rigid_evidence: dict = field(default_factory=dict)

    @property
    def model(self) -> ModalModel:
        """The fitted modal model (``result.model``)."""
        return self.result.model


def fit_dataset(dataset, *, order: int | None = None, options: StructureOptions | None = None,
                settings: FitSettings | None = None, progress: bool = False, rigid=None,
                identified: Identified | StateSpaceModel | None = None, rigid_tol_hz: float | None = None,
                identify_options: Mapping[str, Any] | None = None, start_delay: float | None = None,
                refine: str = "auto",
                sml_settings=None, output_kind: str | None = None, frf: FRF | None = None) -> DatasetFit:
    """Identify (ORT), convert to modal form, fit to the estimate, refine on the FRF.

    Parameters
    ----------
    dataset : workbench.data.Dataset or path
        Periodic data, open or closed loop (the FRF needs whole periods and as many
        experiments as inputs), or a dataset file (:func:`workbench.data.load_dataset`).
    order : int, optional
        Subspace model order (default: the automatic choice).
    options : StructureOptions, optional
        What the fits may change (default :class:`StructureOptions`). With
        ``rigid_outputs="unit"`` (the default) and fewer rigid modes than outputs, the rigid
        output columns of the start (unit vectors on the outputs that carry them) are kept
        (``"fixed"``), which is said in ``start_notes``.
    settings : FitSettings, optional
        Solver settings of both fits.
    progress : bool
        Show a progress bar over the steps (for the command line).
    rigid : None, int or "none"
        Number of rigid modes of the start; default: from the data (the estimate's poles
        within its rigid tolerance, :func:`workbench.fit.start.starting_model`).
    identified : Identified or StateSpaceModel, optional
        A subspace estimate of these data made before (e.g. the model of ``workbench
        identify``'s file): the fit starts from it instead of identifying again.
    rigid_tol_hz : float, optional
        Rigid tolerance of the modal conversion (default: the estimate's own).
    identify_options : mapping, optional
        Identification settings (:class:`workbench.identify.IdentifySettings` fields, e.g.
        ``method``, ``horizon``, ``weighting``) when the estimate is made here.
    start_delay : float, optional
        Input delay of the start in seconds (all inputs): where ``options.fit_delay`` starts,
        within the sample interval that holds it (default: the conversion's, usually 0).
    refine : {"auto", "sml", "frf"}
        The refinement (:func:`workbench.fit.fit_modal`): the sample maximum-likelihood fit
        with its self-check (:func:`workbench.fit.sml.fit_sml`, ``docs/fit.md``), or output
        error on the FRF weighted by its variance at ``G_hat`` (biased toward the inverse
        controller where u's SNR is low). ``"auto"`` (default): SML whenever the FRF carries
        the period means and enough periods for the noise covariance, else ``"frf"`` with a
        note saying why.
    sml_settings : SMLSettings, optional
        Settings of the SML refinement.
    output_kind : {"displacement", "velocity", "acceleration"}, optional
        What the outputs measure; the structure follows from it: displacements have rigid modes
        (double integrators, from the data) and no feedthrough; velocities and accelerations of
        a structure have no rigid mode (a free body's velocity is a single integrator, its
        acceleration a constant) and accelerations a feedthrough, which is then fitted.
        Default: from the units of the output columns (:func:`workbench.data.output_kind`),
        else ``"displacement"``. ``rigid`` and ``options.fit_feedthrough`` given explicitly win.
    frf : FRF, optional
        The nonparametric FRF to refine on (default :func:`workbench.frf.estimate_frf` of the
        dataset), e.g. an LPM estimate or a measured FRF (:func:`workbench.fit.from_frf.fit_frf`).

    Returns
    -------
    DatasetFit
        ``start_notes`` holds every decision about the start (the rigid modes first);
        ``rigid_evidence`` the numbers behind the rigid one.
    """
    if isinstance(dataset, (str, os.PathLike)):
        dataset = load_dataset(dataset)
    if identified is not None and order is not None:
        raise FitError(f"order: expected no order with a given estimate (it has order "
                       f"{getattr(identified, 'order', '?')}), got {order}")
    if identified is not None and identify_options:
        raise FitError(f"identify_options: expected none with a given estimate, got {sorted(identify_options)}")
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

    options = options or StructureOptions()
    kind_notes: list[str] = []
    rigid, options = _structure_for_output(dataset, output_kind, rigid, options, kind_notes)
    step, partial = STEPS[0], {}
    try:
        frf = estimate_frf(dataset) if frf is None else frf
        partial["frf"] = frf
        done("frf")
        step = "identify"
        if identified is None:
            identified = identify_ort(dataset, order, **dict(identify_options or {}))
        else:
            _check_estimate(identified, dataset)
        partial["identified"] = identified
        done("identify")
        step = "modal"
        start, notes, conversion = default_start(identified, frf, dataset.fs, rigid=rigid, rigid_tol_hz=rigid_tol_hz,
                                                 keep_feedthrough=options.fit_feedthrough)
        notes.extend(kind_notes + list(getattr(frf, "notes", ())))
        if start_delay is not None:
            if not (np.isfinite(start_delay) and start_delay >= 0):
                raise FitError(f"start_delay: expected an input delay >= 0 s, got {start_delay!r}")
            start = dataclasses.replace(start, input_delay=float(start_delay))
            notes.append(f"input delay of the start: {start_delay:.4g} s ({start_delay * dataset.fs:.3g} samples)"
                         + ("" if options.fit_delay else ", held fixed (fit it with StructureOptions(fit_delay=True))"))
        n_rigid = start.indices("rigid").size
        if options.rigid_outputs == "unit" and 0 < n_rigid != start.n_outputs:
            options = dataclasses.replace(options, rigid_outputs="fixed")
            notes.append(f"rigid output columns: {n_rigid} rigid mode(s) for {start.n_outputs} outputs, so the "
                         f"start's unit columns on {[start.mode_names[i] for i in start.indices('rigid')]} are "
                         f"kept (rigid_outputs='fixed') and the rigid b rows fitted")
        partial["start"] = start
        done("modal")
        step = "fit"
        if refine == "auto":
            why = sml_applicable(frf)
            refine = "sml" if why is None else "frf"
            if why is not None:
                notes.append(f"refinement: output error on the FRF, not SML ({why})")
        result = fit_modal(identified, frf, start=start, fs=dataset.fs, options=options, settings=settings,
                           refine=_refinement(refine, sml_settings))
        if options.fit_delay:
            result = _follow_delay(result, identified, frf, dataset.fs, options, settings,
                                   _refinement(refine, sml_settings), notes)
            result = _restart_first_fit(result, identified, frf, dataset.fs, options, settings,
                                        _refinement(refine, sml_settings), notes)
        done("fit")
    except WorkbenchError as exc:
        exc.step, exc.partial = step, partial  # which step stopped, and what the steps before it made
        raise
    except (ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
        err = FitError(f"{step}: the step stopped ({type(exc).__name__}: {exc})")
        err.step, err.partial = step, partial
        raise err from exc
    finally:
        if bar is not None:
            bar.close()
    timings["total"] = sum(timings.values())
    evidence = rigid_evidence(conversion)
    return DatasetFit(frf, identified, conversion, start, tuple(notes), result, timings, evidence)


def _structure_for_output(dataset, output_kind: str | None, rigid, options: StructureOptions,
                          notes: list) -> tuple[Any, StructureOptions]:
    """The rigid choice and the structure options that follow from what the outputs measure."""
    from ..data import OUTPUT_KINDS
    from ..data import output_kind as kind_of

    if output_kind is None:
        found, why = kind_of(dataset)
        kind, how = (found, f"from the data: {why}") if found else ("displacement", f"displacement assumed ({why})")
    elif output_kind in OUTPUT_KINDS:
        kind, how = output_kind, "as given"
    else:
        raise ConfigError(f"output_kind: expected one of {list(OUTPUT_KINDS)} or None, got {output_kind!r}")
    changes = []
    if kind in ("velocity", "acceleration") and rigid is None:
        rigid = "none"
        changes.append("no rigid mode (a free body's " + ("velocity is a single integrator, not a double one)"
                                                          if kind == "velocity" else "acceleration is a constant)"))
    if kind == "acceleration" and not options.fit_feedthrough:
        options = dataclasses.replace(options, fit_feedthrough=True)
        changes.append("the feedthrough fitted (an acceleration responds to the force directly)")
    if kind != "displacement" or output_kind is not None:
        notes.append(f"outputs: {kind} ({how})" + (": " + "; ".join(changes) if changes else ""))
    return rigid, options


#: How many neighbouring sample intervals a fitted input delay may walk into (see :func:`_follow_delay`).
DELAY_RESTARTS = 4


def _restart_first_fit(result: FitResult, identified, frf, fs: float, options, settings, refine,
                       notes: list) -> FitResult:
    """Run both fits again when the first one stopped with its delay at the end of its interval.

    The fit to the subspace estimate searches the delay within the sample interval of the
    start; a delay of more than that ends at the interval's end (converged there or not).
    Both fits are then run from the start with the delay in the middle of the next interval;
    the new result is kept when it converged and its refinement's cost is not higher.
    """
    start = result.start
    if len(result.history) < 2:
        return result
    tau = float(np.mean(result.history[0].input_delay)) * fs
    began = float(np.mean(start.input_delay)) * fs
    k = round(tau)
    if abs(tau - k) > 1e-3 or tau <= began + 1e-3:
        return result
    try:
        again = fit_modal(identified, frf, start=dataclasses.replace(start, input_delay=(k + 0.5) / fs), fs=fs,
                          options=options, settings=settings, refine=refine)
    except FitError:
        return result
    if not (again.converged and again.report.cost <= result.report.cost * (1 + 1e-6)):
        return result
    notes.append(f"input delay: the first fit stopped at {tau:.4g} samples, the end of the sample interval it "
                 f"could search; both fits restarted from the start at {k + 0.5:g} samples")
    return again


def _follow_delay(result: FitResult, identified, frf, fs: float, options, settings, refine, notes: list) -> FitResult:
    """Follow a fitted input delay that ends at an end of its sample interval into the next one.

    The sampled structure holds the delay within one sample interval (the one that holds the
    start); a refinement that ends at its end is run again from its own model with the delay
    in the middle of the next interval, while that lowers the cost (at most
    :data:`DELAY_RESTARTS` times). Each restart is a note.
    """
    for _ in range(DELAY_RESTARTS):
        tau = float(np.mean(result.model.input_delay)) * fs
        began = float(np.mean(result.start.input_delay)) * fs
        k = round(tau)
        if abs(tau - k) > 1e-3 or (k == 0 and tau <= began + 1e-3):
            break
        new = k + 0.5 if tau > began else k - 0.5
        if new < 0:
            break
        # the refinement again, from the refined model with the delay moved (after the same first fit)
        moved = dataclasses.replace(result, model=dataclasses.replace(result.model, input_delay=new / fs),
                                    reports=result.reports[:1], history=result.history[:1])
        try:
            if refine == "frf":
                again = fit_to_frf(moved, frf, fs=fs, options=options, settings=settings)
            else:
                again = refine(moved, frf, fs=fs, options=options)
        except FitError:
            break
        if not again.report.cost < result.report.cost:
            break
        notes.append(f"input delay: the fit ended at {tau:.4g} samples, the end of the sample interval it could "
                     f"search; restarted from its model at {new:g} samples, ending at "
                     f"{float(np.mean(again.model.input_delay)) * fs:.4g} samples")
        result = again
    return result


def _refinement(refine: str, sml_settings):
    """``fit_modal``'s ``refine`` for the name ``"frf"`` or ``"sml"``."""
    if refine == "frf":
        return "frf"
    if refine == "sml":
        return functools.partial(fit_sml, settings=sml_settings)
    raise ConfigError(f"refine: expected 'auto', 'sml' or 'frf', got {refine!r}")


def _check_estimate(identified, dataset) -> None:
    """A given estimate must be a discrete model at the data's rate with the data's channels."""
    model = getattr(identified, "model", identified)
    if not isinstance(model, StateSpaceModel):
        raise FitError(f"identified: expected an Identified result or a StateSpaceModel, "
                       f"got {type(identified).__name__}")
    if not model.is_discrete or not np.isclose(model.dt * dataset.fs, 1.0, rtol=1e-9):
        raise FitError(f"identified: expected a discrete estimate at the data's rate (dt = 1/{dataset.fs:g} s), "
                       f"got dt = {model.dt:g} s")
    if (model.n_outputs, model.n_inputs) != (dataset.n_outputs, dataset.n_inputs):
        raise FitError(f"identified: expected {dataset.n_outputs} outputs and {dataset.n_inputs} inputs (as the "
                       f"data), got {model.n_outputs} and {model.n_inputs}")


#: Nominal edges (Hz) of the two error bands: the rigid band and the flexible band above it.
ERROR_BANDS_HZ = ((1.0, 20.0), (20.0, 3000.0))


def _edge_name(hz: float) -> str:
    return f"{hz / 1000:g}khz" if hz >= 1000 else f"{hz:g}hz"


def _edge_text(hz: float) -> str:
    return f"{hz / 1000:g} kHz" if hz >= 1000 else f"{hz:g} Hz"


#: With the data's lines, the errors are taken over the excited band: one band if it spans at most
#: this ratio, else its lowest part up to this times the lowest line (1-20 Hz for an excitation
#: from 1 Hz, the stage's rigid band) and the rest.
DATA_BAND_RATIO = 20.0


def error_bands(fs: float, f_hz=None) -> dict[str, dict[str, Any]]:
    """The bands :func:`frf_errors` takes its medians over, for data sampled at ``fs``.

    Without ``f_hz``: the nominal bands of the stage (:data:`ERROR_BANDS_HZ`: 1-20 Hz, the
    rigid band, and 20 Hz-3 kHz) with each upper edge capped at Nyquist (a capped band holds
    the lines below ``fs / 2``). With ``f_hz`` (the FRF's excited lines): the bands follow
    the excited band ``[f_lo, f_hi]``: the whole of it when ``f_hi <= 20 f_lo``
    (:data:`DATA_BAND_RATIO`), else ``[f_lo, 20 f_lo]`` and ``[20 f_lo, f_hi]``; every band
    then holds lines. Each is named by its actual edges.

    Parameters
    ----------
    fs : float
        Sample rate of the data in Hz.
    f_hz : array_like, optional
        The excited lines in Hz.

    Returns
    -------
    dict
        ``key -> {"hz": (lo, hi), "label": text, "below_nyquist": bool}``, in band order; the key
        (a JSON key of ``workbench fit --json``'s ``frf_errors``) and the label name the edges.

    Examples
    --------
    >>> list(error_bands(10_000.0))
    ['rigid_1_20hz', 'band_20hz_3khz']
    >>> b = error_bands(2000.0)["band_20hz_1khz"]
    >>> b["hz"], b["label"]
    ((20.0, 1000.0), '20 Hz-1 kHz')
    >>> {k: b["label"] for k, b in error_bands(400.0, [2.0, 7.5, 15.0]).items()}
    {'band_2hz_15hz': '2 Hz-15 Hz'}
    """
    nyquist = 0.5 * float(fs)
    out = {}
    if f_hz is not None:
        f = np.asarray(f_hz, float)
        f = f[np.isfinite(f) & (f > 0)]
        if f.size == 0:
            return out
        lo, hi = float(f.min()), float(f.max())
        edges = [lo, hi] if hi <= DATA_BAND_RATIO * lo else [lo, DATA_BAND_RATIO * lo, hi]
        for a, b in zip(edges[:-1], edges[1:]):
            key = f"band_{_edge_name(_round(a))}_{_edge_name(_round(b))}"
            out[key] = {"hz": (a, b), "label": f"{_edge_text(_round(a))}-{_edge_text(_round(b))}",
                        "below_nyquist": False}
        return out
    for k, (lo, hi) in enumerate(ERROR_BANDS_HZ):
        capped = hi >= nyquist
        hi = min(hi, nyquist)
        if lo >= hi:
            continue
        if k == 0:
            key, label = f"rigid_{lo:g}_{hi:g}hz", f"{lo:g}-{hi:g} Hz"
        else:
            key, label = f"band_{_edge_name(lo)}_{_edge_name(hi)}", f"{_edge_text(lo)}-{_edge_text(hi)}"
        out[key] = {"hz": (lo, hi), "label": label, "below_nyquist": capped}
    return out


def _round(hz: float) -> float:
    """An edge to three significant digits, for names and labels."""
    return float(f"{hz:.3g}")


def band_lines(f_hz, band: Mapping[str, Any]) -> np.ndarray:
    """Boolean mask of the lines ``f_hz`` inside one band of :func:`error_bands`: both edges
    included, except an upper edge capped at Nyquist (only lines below ``fs / 2``).

    Examples
    --------
    >>> band_lines([1.0, 20.0, 21.0, 1000.0], error_bands(2000.0)["band_20hz_1khz"]).tolist()
    [False, True, True, False]
    """
    f = np.asarray(f_hz, float)
    lo, hi = band["hz"]
    return (f >= lo) & ((f < hi) if band["below_nyquist"] else (f <= hi))


def frf_errors(model: ModalModel, frf, fs: float | None = None, G_ref=None, *,
               bands: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, float | None]:
    """Relative error ``||G_model - G_ref||_F / ||G_ref||_F`` per line at the FRF's lines:
    the median over each band of ``bands`` (default :func:`error_bands` of ``fs``: 1-20 Hz and
    20 Hz-3 kHz, capped at Nyquist; pass ``error_bands(fs, frf.f_hz)`` for bands that follow
    the excited band), keyed by the band's edges (e.g. ``rigid_1_20hz``, ``band_20hz_3khz``,
    or ``band_20hz_1khz`` for data at 2 kHz; None for a band without lines). ``G_ref``
    defaults to the measured ``frf.G`` (pass a true model's response at ``frf.f_hz`` to
    compare with it)."""
    fs = fs or frf.fs
    f = np.asarray(frf.f_hz, float)
    e = relative_frf_error(model, np.asarray(frf.G if G_ref is None else G_ref), f, fs)
    out: dict[str, float | None] = {}
    for key, band in (error_bands(fs) if bands is None else bands).items():
        sel = band_lines(f, band) & np.isfinite(e)
        out[key] = float(np.median(e[sel])) if np.any(sel) else None
    return out


def fit_summary(result: FitResult) -> dict[str, Any]:
    """JSON-ready summary: ``modes``, ``rigid_b`` and the fits' diagnostics (``fits``, one per
    fit step; ``self_check`` after an SML refinement, see :class:`workbench.fit.sml.SMLCheck`)."""
    m = result.model
    std = modal_std_arrays(result)
    modes = []
    for i in range(m.n_modes):
        modes.append(dict(
            name=m.mode_names[i], kind=m.kinds[i], frequency_hz=float(m.frequency_hz[i]),
            damping_ratio=float(m.zeta[i]), b=m.b[i].tolist(), c_q=m.c_q[:, i].tolist(),
            c_v=m.c_v[:, i].tolist(), frequency_hz_std=float(std["omega"][i] / (2 * np.pi)),
            damping_ratio_std=float(std["zeta"][i])))
    rig = m.integrating()
    out = dict(
        modes=modes, rigid_b=m.b[rig].tolist(), rigid_b_std=std["b"][rig].tolist(),
        converged=bool(result.converged), fits=[r.as_dict() for r in result.reports],
    )
    if getattr(result, "check", None) is not None:
        out["self_check"] = result.check.as_dict()
    return out
