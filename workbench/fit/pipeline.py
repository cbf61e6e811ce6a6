"""From a dataset to a fitted modal model file: identify, convert, fit twice, save.

The model file is ``workbench.model/1`` (see ``docs/model.md``): the continuous-time fitted
model's ``A, B, C, D`` (paper block form) with the modal parameters and their standard
deviations stored beside them as extras:

``modal_omega``, ``modal_zeta`` (n_modes,), ``modal_b`` (n_modes, m), ``modal_c_q``,
``modal_c_v`` (l, n_modes), ``modal_D`` (l, m), ``modal_input_delay`` (m,), ``modal_kind``
(n_modes,: 0 rigid, 1 flexible, 2 real), and ``*_std`` for ``omega``, ``zeta``, ``b``, ``c_q``,
``c_v``. Mode names go in the metadata (``modal_mode_names``).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ModelError
from ..models import ModalModel
from .fitting import FitResult, FitSettings, fit_modal, relative_frf_error
from .structure import StructureOptions

__all__ = ["FitPipelineResult", "fit_dataset", "starting_model", "modal_std_arrays", "fit_summary", "save_fitted_model",
           "load_fitted_model", "frf_errors"]

_KINDS = ("rigid", "flexible", "real")


@dataclass(frozen=True, eq=False)
class FitPipelineResult:
    """Everything :func:`fit_dataset` produced (the fit, and what it started from)."""

    result: FitResult
    frf: Any
    identified: Any
    conversion: Any
    seconds: dict
    notes: tuple[str, ...] = ()


def fit_dataset(dataset, *, order: int | None = None, options: StructureOptions | None = None,
                settings: FitSettings | None = None, progress: bool = False) -> FitPipelineResult:
    """Identify (ORT), convert to modal form, fit to the estimate, refine on the FRF.

    Parameters
    ----------
    dataset : workbench.data.Dataset
        Periodic closed-loop data (the FRF needs whole periods).
    order : int, optional
        Subspace model order (default: the automatic choice).
    progress : bool
        Show a progress bar over the steps (for the CLI).
    """
    from ..frf import estimate_frf
    from ..identify import identify_ort
    from ..modal import to_modal

    steps = ["frf", "identify", "modal", "fit"]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(steps), desc="workbench fit", unit="step")
    sec: dict[str, float] = {}

    def tick(name, t0):
        sec[name] = time.perf_counter() - t0
        if bar is not None:
            bar.set_postfix_str(name)
            bar.update(1)

    try:
        t0 = time.perf_counter()
        frf = estimate_frf(dataset)
        tick("frf", t0)
        t0 = time.perf_counter()
        identified = identify_ort(dataset, order) if order is not None else identify_ort(dataset)
        tick("identify", t0)
        t0 = time.perf_counter()
        conversion = to_modal(identified.model, rigid_tol_hz=identified.rigid_tol_hz, warn=False)
        tick("modal", t0)
        t0 = time.perf_counter()
        start, notes = starting_model(conversion.modal, frf, dataset.fs)
        result = fit_modal(identified, frf, start=start, fs=dataset.fs, options=options, settings=settings)
        tick("fit", t0)
    finally:
        if bar is not None:
            bar.close()
    sec["total"] = sum(sec.values())
    return FitPipelineResult(result, frf, identified, conversion, sec, tuple(notes))


def starting_model(modal: ModalModel, frf, fs: float, *, max_damping: float = 0.2,
                   rigid_band_hz: tuple[float, float] = (1.0, 20.0)) -> tuple[ModalModel, list[str]]:
    """A usable start for the fits from a modal conversion, with notes on what was changed.

    The estimate's feedthrough is set to zero (it is held fixed unless fitted, and a subspace
    estimate's small ``D`` is not physical for a force-driven stage).

    Keeps the rigid modes and the lightly damped resonances (``0 < zeta <= max_damping``,
    below Nyquist); drops unstable, overdamped or real-pole modes (typically fragments of a
    badly identified rigid cluster). If the rigid modes are not one per output, they are
    replaced by one per output with unit output columns and ``b`` rows from a linear least
    squares fit of the FRF over ``rigid_band_hz`` (after removing the kept resonances), using
    the exact ZOH response ``T^2 (z + 1) / (2 (z - 1)^2)`` of ``1/s^2``.
    """
    notes = []
    keep = []
    for i in range(modal.n_modes):
        kind, f, z = modal.kinds[i], modal.frequency_hz[i], modal.zeta[i]
        if kind == "rigid" or (kind == "flexible" and 0 < z <= max_damping and 0 < f < 0.5 * fs):
            keep.append(i)
        else:
            notes.append(f"dropped mode {modal.mode_names[i]} ({kind}, {f:.4g} Hz, zeta {z:.3g})")
    start = modal.select(keep)
    if np.any(start.D):
        notes.append(f"feedthrough of the estimate (max |D| {np.max(np.abs(start.D)):.3g}) set to 0: a force-driven "
                     "stage is strictly proper (fit it with StructureOptions(fit_feedthrough=True))")
        start = dataclasses.replace(start, D=np.zeros_like(start.D))
    l = start.n_outputs
    rig = start.indices("rigid")
    if rig.size != l:
        flex = start.select(start.indices("flexible"))
        f = np.asarray(frf.f_hz, float)
        sel = (f >= rigid_band_hz[0]) & (f <= rigid_band_hz[1])
        if not np.any(sel):
            sel = np.argsort(f)[: max(3, min(10, f.size))]
        f = f[sel]
        G = np.asarray(frf.G)[sel]
        if flex.n_modes:
            G = G - flex.to_statespace().c2d(1 / fs).frequency_response(f)
        T = 1 / fs
        z = np.exp(2j * np.pi * f * T)
        h = T**2 * (z + 1) / (2 * (z - 1) ** 2)
        B = np.real(np.einsum("f,fij->ij", np.conj(h), G)) / np.sum(np.abs(h) ** 2)
        names = list(start.output_names)
        rigid = ModalModel(np.zeros(l), np.zeros(l), B, np.eye(l), np.zeros((l, l)), input_names=start.input_names,
                           output_names=start.output_names, mode_names=names, kinds=["rigid"] * l)
        flex_names = [n if n not in names else f"{n}_flex" for n in flex.mode_names]
        start = ModalModel(
            np.concatenate([rigid.omega, flex.omega]), np.concatenate([rigid.zeta, flex.zeta]),
            np.vstack([rigid.b, flex.b]), np.hstack([rigid.c_q, flex.c_q]), np.hstack([rigid.c_v, flex.c_v]),
            start.D, start.input_delay, ["rigid"] * l + list(flex.kinds), start.input_names, start.output_names,
            names + flex_names)
        notes.append(f"rigid modes: {rig.size} from the conversion, replaced by {l} with unit output columns and b "
                     f"rows from the FRF over {rigid_band_hz[0]:g}-{rigid_band_hz[1]:g} Hz")
    return start, notes


def modal_std_arrays(result: FitResult) -> dict[str, np.ndarray]:
    """Standard deviations shaped like the model's arrays: omega, zeta, b, c_q, c_v, D."""
    m = result.model
    out = dict(omega=np.zeros(m.n_modes), zeta=np.zeros(m.n_modes), b=np.zeros(m.b.shape),
               c_q=np.zeros(m.c_q.shape), c_v=np.zeros(m.c_v.shape), D=result.std.get("D", np.zeros(m.D.shape)))
    rig = m.indices("rigid")
    if rig.size:
        out["b"][rig] = result.std["rigid.b"]
        out["c_q"][:, rig] = result.std["rigid.c_q"]
        out["c_v"][:, rig] = result.std["rigid.c_v"]
    for i, nm in enumerate(m.mode_names):
        if m.kinds[i] == "rigid":
            continue
        out["omega"][i] = result.std[f"{nm}.omega"][0]
        out["zeta"][i] = result.std[f"{nm}.zeta"][0]
        out["b"][i] = result.std[f"{nm}.b"]
        out["c_q"][:, i] = result.std[f"{nm}.c_q"]
        out["c_v"][:, i] = result.std[f"{nm}.c_v"]
    return out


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
    """JSON-ready summary: ``modes``, ``rigid_b`` and the fits' diagnostics."""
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


def save_fitted_model(path, result: FitResult, metadata: dict | None = None):
    """Write the fitted model (continuous time) with its modal parameters and std (atomic)."""
    from ..modelfile import save_model

    m = result.model
    std = modal_std_arrays(result)
    extras = dict(
        modal_omega=m.omega, modal_zeta=m.zeta, modal_b=m.b, modal_c_q=m.c_q, modal_c_v=m.c_v, modal_D=m.D,
        modal_input_delay=np.asarray(m.input_delay, float), modal_kind=np.array([_KINDS.index(k) for k in m.kinds]),
        modal_omega_std=std["omega"], modal_zeta_std=std["zeta"], modal_b_std=std["b"],
        modal_c_q_std=std["c_q"], modal_c_v_std=std["c_v"],
    )
    meta = dict(metadata or {})
    meta.update(modal_mode_names=list(m.mode_names), fit=fit_summary(result)["fits"], converged=bool(result.converged))
    return save_model(path, m.to_statespace(), extras=extras, metadata=meta)


def load_fitted_model(path) -> ModalModel:
    """The :class:`ModalModel` stored by :func:`save_fitted_model` (from the file's extras)."""
    from ..modelfile import load_model_file

    model, extras, metadata = load_model_file(path)
    need = ("modal_omega", "modal_zeta", "modal_b", "modal_c_q", "modal_c_v")
    missing = [k for k in need if k not in extras]
    if missing:
        raise ModelError(f"{path}: expected the fitted modal parameters {list(need)} in the model file's extras, "
                         f"missing {missing} (was it written by 'workbench fit'?)")
    kinds = None
    if "modal_kind" in extras:
        codes = np.asarray(extras["modal_kind"]).astype(int).reshape(-1)
        if np.any((codes < 0) | (codes > 2)):
            raise ModelError(f"modal_kind: expected codes 0 (rigid), 1 (flexible), 2 (real), got {codes.tolist()}")
        kinds = [_KINDS[c] for c in codes]
    names = (metadata or {}).get("modal_mode_names")
    return ModalModel(
        np.asarray(extras["modal_omega"]).reshape(-1), np.asarray(extras["modal_zeta"]).reshape(-1),
        extras["modal_b"], extras["modal_c_q"], extras["modal_c_v"], extras.get("modal_D", model.D),
        extras.get("modal_input_delay", model.input_delay), kinds, model.input_names, model.output_names, names,
    )
