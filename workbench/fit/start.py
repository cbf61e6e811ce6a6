"""The starting model of the fits: the modal conversion of the estimate, made usable.

:func:`default_start` is what every fit starts from unless told otherwise (the demo, ``workbench
fit``, :func:`workbench.fit.fit_modal` and ``workbench.fit``): the estimate converted to modal form
with its own rigid tolerance (:func:`workbench.modal.to_modal` with
``Identified.rigid_tol_hz``), then cleaned by :func:`starting_model`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import FitError
from ..modal import to_modal
from ..models import ModalModel, StateSpaceModel

__all__ = ["starting_model", "default_start"]


@dataclass(frozen=True)
class _Response:
    """A model's frequency response in the shape :func:`starting_model` reads from an FRF."""

    f_hz: np.ndarray
    G: np.ndarray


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

    Parameters
    ----------
    modal : ModalModel
        The modal conversion of the estimate.
    frf : FRF
        Anything with ``f_hz`` (n_freq,) and ``G`` (n_freq, l, m): the measured FRF.
    fs : float
        Sample rate of the data in Hz.

    Returns
    -------
    (ModalModel, list of str)
        The start and one note per change.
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
    n_out = start.n_outputs
    rig = start.indices("rigid")
    if rig.size != n_out:
        start = _replace_rigid(start, frf, fs, rigid_band_hz)
        notes.append(f"rigid modes: {rig.size} from the conversion, replaced by {n_out} with unit output columns "
                     f"and b rows from the FRF over {rigid_band_hz[0]:g}-{rigid_band_hz[1]:g} Hz")
    return start, notes


def _replace_rigid(start: ModalModel, frf, fs: float, rigid_band_hz: tuple[float, float]) -> ModalModel:
    """One rigid mode per output (unit ``c_q``), ``b`` rows by least squares on the FRF."""
    n_out = start.n_outputs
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
    rigid = ModalModel(np.zeros(n_out), np.zeros(n_out), B, np.eye(n_out), np.zeros((n_out, n_out)),
                       input_names=start.input_names, output_names=start.output_names, mode_names=names,
                       kinds=["rigid"] * n_out)
    flex_names = [n if n not in names else f"{n}_flex" for n in flex.mode_names]
    return ModalModel(
        np.concatenate([rigid.omega, flex.omega]), np.concatenate([rigid.zeta, flex.zeta]),
        np.vstack([rigid.b, flex.b]), np.hstack([rigid.c_q, flex.c_q]), np.hstack([rigid.c_v, flex.c_v]),
        start.D, start.input_delay, ["rigid"] * n_out + list(flex.kinds), start.input_names, start.output_names,
        names + flex_names)


def default_start(identified, frf=None, fs: float | None = None):
    """The default start of the fits, with the modal conversion it came from.

    Parameters
    ----------
    identified : Identified or StateSpaceModel
        The subspace estimate; its ``rigid_tol_hz`` (when it has one) sets the rigid cluster
        of the conversion.
    frf : FRF, optional
        The measured FRF, used when the rigid modes have to be rebuilt; default: the
        estimate's own response over 1-20 Hz.
    fs : float, optional
        Sample rate; default ``1/dt`` of the discrete estimate, else ``frf.fs``.

    Returns
    -------
    (ModalModel, list of str, ModalConversion)
        The start, the notes of :func:`starting_model` and the conversion.
    """
    model = getattr(identified, "model", identified)
    if not isinstance(model, StateSpaceModel):
        raise FitError(f"identified: expected an Identified result or a StateSpaceModel, "
                       f"got {type(identified).__name__}")
    if fs is None:
        fs = 1.0 / model.dt if model.is_discrete else getattr(frf, "fs", None)
    if not fs or not fs > 0:
        raise FitError(f"fs: expected a sample rate > 0 Hz (the estimate is continuous and no FRF fs), got {fs}")
    conversion = to_modal(model, rigid_tol_hz=getattr(identified, "rigid_tol_hz", None), warn=False)
    if frf is None:
        f = np.geomspace(1.0, 20.0, 40)
        G = model.frequency_response(f) if model.is_discrete else model.c2d(1.0 / fs).frequency_response(f)
        frf = _Response(f, G)
    start, notes = starting_model(conversion.modal, frf, float(fs))
    return start, notes, conversion
