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
import scipy.linalg

from ..errors import FitError, ModalError
from ..modal import LIGHT_DAMPING, ModalConversion, to_modal
from ..models import ModalModel, StateSpaceModel

__all__ = ["starting_model", "default_start", "rigid_evidence", "viscous_min_hz", "VISCOUS_MIN_LINES"]

#: A rigid mode of the estimate whose real pole is at least this many times the lowest excited
#: frequency of the data away from ``s = 0`` is a rigid mode with viscous damping (kind
#: ``"viscous"``, :func:`workbench.modal.to_modal`'s ``viscous_min_hz``). Below the lowest
#: excited line the data cannot tell such a pole from ``s = 0``. Measured: the viscous rates of
#: the double-integrator clusters of ``tests/realistic.py`` (6 rigid modes, 4 seeds and periods)
#: are at most 0.46 times the lowest line; a 0.34 Hz viscous pole seen from 0.16 Hz lines is 2.1.
VISCOUS_MIN_LINES = 1.0


def viscous_min_hz(identified) -> float | None:
    """The smallest viscous rate (Hz) the estimate's data resolve: :data:`VISCOUS_MIN_LINES` times
    the lowest excited frequency of its data (``diagnostics["lowest_excited_hz"]``), None if unknown."""
    f_lo = (getattr(identified, "diagnostics", None) or {}).get("lowest_excited_hz")
    if isinstance(f_lo, (int, float)) and not isinstance(f_lo, bool) and f_lo > 0 and np.isfinite(f_lo):
        return VISCOUS_MIN_LINES * float(f_lo)
    return None


@dataclass(frozen=True)
class _Response:
    """A model's frequency response in the shape :func:`starting_model` reads from an FRF."""

    f_hz: np.ndarray
    G: np.ndarray


RigidChoice = int | str | None


def _rigid_count(rigid: RigidChoice) -> int | None:
    """``None`` (decide from the data), or the number of rigid modes (``"none"`` is 0)."""
    if rigid is None or (isinstance(rigid, str) and rigid.strip().lower() == "auto"):
        return None
    if isinstance(rigid, str) and rigid.strip().lower() == "none":
        return 0
    if isinstance(rigid, str) and rigid.strip().isdigit():
        return int(rigid.strip())
    if isinstance(rigid, (bool, np.bool_)) or not isinstance(rigid, (int, np.integer)) or rigid < 0:
        raise FitError(f"rigid: expected None (from the data), 'none' or a number of rigid modes >= 0, got {rigid!r}")
    return int(rigid)


def rigid_evidence(conversion: ModalConversion) -> dict:
    """What the estimate says about its rigid-body modes (JSON-ready).

    ``tol_hz``: the rigid tolerance of the conversion; ``poles_within``: the number of
    continuous-time poles of the estimate with ``|s| / 2 pi <= tol_hz``; ``max_within_hz``:
    the largest of them; ``lowest_other_hz``: the lowest pole outside; ``conversion``: the rigid
    modes the conversion made of them (the rank of the cluster's double-integrator terms), rigid
    and viscous; ``viscous``: the viscous ones, with the frequency of their real pole (Hz).
    """
    poles = np.asarray(conversion.continuous.poles(), complex)
    f = np.abs(poles) / (2 * np.pi)
    tol = float(conversion.rigid_tol_hz)
    inside = f <= tol * (1 + 1e-12)
    return {
        "tol_hz": tol, "poles_within": int(np.count_nonzero(inside)),
        "max_within_hz": float(f[inside].max()) if np.any(inside) else None,
        "lowest_other_hz": float(f[~inside].min()) if np.any(~inside) else None,
        "conversion": int(conversion.modal.integrating().size),
        "viscous": {conversion.modal.mode_names[i]: float(conversion.modal.frequency_hz[i])
                    for i in conversion.modal.indices("viscous")},
    }


def _evidence_text(ev: dict | None) -> str:
    if not ev:
        return ""
    within = ev["poles_within"]
    text = f"{within} pole{'s' if within != 1 else ''} of the estimate within the rigid tolerance {ev['tol_hz']:.3g} Hz"
    if within:
        text += f" (up to {ev['max_within_hz']:.3g} Hz)"
    if ev["lowest_other_hz"] is not None:
        text += f", the next pole at {ev['lowest_other_hz']:.4g} Hz"
    if ev.get("viscous"):
        text += ("; with viscous damping (an integrator and a real pole, resolved by the excited lines): "
                 + ", ".join(f"{k} (pole at {v:.3g} Hz)" for k, v in ev["viscous"].items()))
    return text


def starting_model(modal: ModalModel, frf, fs: float, *, max_damping: float = LIGHT_DAMPING,
                   rigid_band_hz: tuple[float, float] = (1.0, 20.0), rigid: RigidChoice = None,
                   evidence: dict | None = None, keep_feedthrough: bool = False) -> tuple[ModalModel, list[str]]:
    """A usable start for the fits from a modal conversion, with notes on every decision.

    The estimate's feedthrough is set to zero (it is held fixed unless fitted, and a subspace
    estimate's small ``D`` is not physical for a force-driven stage), unless
    ``keep_feedthrough`` (the feedthrough is fitted, e.g. of acceleration outputs): then the
    estimate's ``D`` is the start.

    Keeps the rigid modes and the lightly damped resonances (``0 < zeta <= max_damping``,
    below Nyquist); drops unstable, overdamped or real-pole modes below the lowest kept
    resonance as *fragments* of a badly identified rigid cluster, and the others as spurious.
    Modes keep the names of the conversion.

    **How many rigid modes.** ``rigid=None`` decides from the data: one per pair of poles of
    the estimate within its rigid tolerance (``evidence["poles_within"]``, default: the
    conversion's rigid modes) and per pair of dropped fragments, at most ``min(l, m)`` (the
    rank ``C_r B_r`` can have) and not fewer than the conversion's rigid modes. An integer (or
    ``"none"`` for 0) overrides it. When the number differs from the conversion's, the rigid
    modes are rebuilt: output columns that are unit vectors
    on the outputs that carry the rigid response (all outputs when there are as many rigid
    modes as outputs) and ``b`` rows from a linear least-squares fit of the FRF over
    ``rigid_band_hz`` (after removing the kept resonances), using the exact ZOH response
    ``T^2 (z + 1) / (2 (z - 1)^2)`` of ``1/s^2``.

    Parameters
    ----------
    modal : ModalModel
        The modal conversion of the estimate.
    frf : FRF
        Anything with ``f_hz`` (n_freq,) and ``G`` (n_freq, l, m): the measured FRF.
    fs : float
        Sample rate of the data in Hz.
    max_damping : float
        Largest damping ratio of a kept resonance.
    rigid_band_hz : (float, float)
        Band of the least-squares fit of rebuilt rigid modes.
    rigid : None, int or "none"
        Number of rigid modes (None: from the data).
    evidence : dict, optional
        :func:`rigid_evidence` of the conversion, quoted in the notes.
    keep_feedthrough : bool
        Start from the estimate's feedthrough (when it is fitted) instead of zero.

    Returns
    -------
    (ModalModel, list of str)
        The start and one note per decision (the rigid modes' always comes first).

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> pm = paper_model()
    >>> class Line:  # the model's own response at a few low lines
    ...     f_hz = np.array([2.0, 5.0, 10.0])
    ...     G = pm.to_statespace().c2d(1e-4).frequency_response(f_hz)
    >>> start, notes = starting_model(pm, Line, 1e4, rigid="none")
    >>> start.kinds, notes[0]
    (('flexible', 'flexible'), 'rigid modes: 0 as given (rigid=none); the conversion has 6')
    """
    wanted = _rigid_count(rigid)
    integrating = ("rigid", "viscous")
    modal, mirrored = _mirror_unstable_resonances(modal, fs, max_damping)
    keep = [i for i in range(modal.n_modes) if modal.kinds[i] in integrating or (
        modal.kinds[i] == "flexible" and 0 < modal.zeta[i] <= max_damping and 0 < modal.frequency_hz[i] < 0.5 * fs)]
    near: list[int] = []
    if wanted is None and evidence:
        # too few rigid modes for a square plant and a resonance within twice the rigid tolerance:
        # that resonance is a fragment of the cluster (the data cannot tell it from a rigid mode)
        if evidence["poles_within"] // 2 < min(modal.n_outputs, modal.n_inputs):
            near = [i for i in keep if modal.kinds[i] == "flexible" and modal.frequency_hz[i] < 2 * evidence["tol_hz"]]
        keep = [i for i in keep if i not in near]
    notes, fragments = list(mirrored), []
    kept_flex = [modal.frequency_hz[i] for i in keep if modal.kinds[i] not in integrating]
    f_low = min(kept_flex) if kept_flex else 0.5 * fs
    for i in range(modal.n_modes):
        if i in keep:
            continue
        kind, f, z = modal.kinds[i], modal.frequency_hz[i], modal.zeta[i]
        frag = i in near or (f < f_low and (kind == "real" or z <= 0 or z > max_damping))
        if frag:
            fragments.append(i)
        why = "not a lightly damped resonance below Nyquist"
        if frag:
            why = "a fragment of the rigid cluster" + (" (a resonance within twice the rigid tolerance)" * (i in near))
        notes.append(f"dropped mode {modal.mode_names[i]} ({kind}, {f:.4g} Hz, zeta {z:.3g}): {why}")
    start = modal.select(keep)
    if near:  # the resonances keep their order: m1, m2, ... again after a dropped m-named fragment
        start, renamed = _renumber(start)
        if renamed:
            notes.append("modes renumbered after the dropped fragment: " + ", ".join(f"{a} -> {b}" for a, b in renamed))
    if np.any(start.D) and keep_feedthrough:
        notes.append(f"feedthrough: fitted, from the estimate's (max |D| {np.max(np.abs(start.D)):.3g})")
    elif np.any(start.D):
        notes.append(f"feedthrough of the estimate (max |D| {np.max(np.abs(start.D)):.3g}) set to 0: a force-driven "
                     "plant is strictly proper (fit it with StructureOptions(fit_feedthrough=True), "
                     "workbench fit --fit-feedthrough)")
        start = dataclasses.replace(start, D=np.zeros_like(start.D))
    rig = start.integrating()
    n_conv = rig.size
    l, m = start.n_outputs, start.n_inputs
    if wanted is None:
        # a lone real pole is a critically damped block with a cancelled pole (|zeta| = 1): one pole
        n_poles = sum(1 if modal.kinds[i] == "real" and abs(modal.zeta[i]) == 1 else 2 for i in fragments)
        # one rigid mode per pole pair within the tolerance, and per pair of fragments of the cluster
        # outside it (a badly identified cluster), as far as C_r B_r can have that rank
        within = int(evidence["poles_within"]) if evidence else 2 * n_conv
        n = max(n_conv, min((within + n_poles) // 2, l, m))
        how = f"from the data: {_evidence_text(evidence) or f'{n_conv} in the conversion'}"
        if fragments:
            how += (f"; {len(fragments)} dropped fragment(s) of the rigid cluster below {f_low:.4g} Hz "
                    f"({n_poles} pole{'s' if n_poles != 1 else ''})")
        how += "; override with rigid=N or rigid='none' (workbench fit --rigid)"
    else:
        n = wanted
        how = f"as given (rigid={'none' if n == 0 else n}); the conversion has {n_conv}"
    notes.insert(0, f"rigid modes: {n} {how}")
    if n != n_conv:
        if n > min(l, m) and n > 0:
            raise FitError(f"rigid: expected at most min(outputs, inputs) = {min(l, m)} rigid modes (only C_r B_r "
                           f"of rank <= {min(l, m)} is identifiable), got {n}")
        start, outs = _replace_rigid(start, frf, fs, rigid_band_hz, n)
        if n:
            notes.append(f"rigid modes: {n_conv} from the conversion, rebuilt as {n} with unit output columns on "
                         f"{outs} and b rows from the FRF over {rigid_band_hz[0]:g}-{rigid_band_hz[1]:g} Hz")
        else:
            notes.append(f"rigid modes: the conversion's {n_conv} removed")
    return start, notes


def _mirror_unstable_resonances(modal: ModalModel, fs: float, max_damping: float) -> tuple[ModalModel, list[str]]:
    """Resonances of the conversion estimated just unstable get the mirrored damping ``|zeta|``
    (at least ten times the fit's lower damping bound), with a note.

    Just unstable: a damping ratio in ``[-zeta_min, 0]``, ``zeta_min`` the smallest damping of
    the lightly damped resonances (``0 < zeta <= max_damping``, below Nyquist), at or above the
    lowest of them in frequency. Such a mode is no more unstable than the lightest mode of the
    structure is stable: its damping is within its uncertainty of zero (biased, e.g., by a
    nonlinear distortion), it is a mode of the structure, not something to drop; the fit then
    finds its damping. Below the lowest resonance such poles are fragments of a rigid cluster,
    and more negative damping is no light damping (:func:`starting_model` drops both)."""
    from .structure import ZETA_BOUNDS

    z, f = np.asarray(modal.zeta, float), np.asarray(modal.frequency_hz, float)
    flex = [i for i in range(modal.n_modes) if modal.kinds[i] == "flexible" and 0 < f[i] < 0.5 * fs]
    damped = [i for i in flex if 0 < z[i] <= max_damping]
    if not damped:
        return modal, []
    zeta_min, f_min = min(z[i] for i in damped), min(f[i] for i in damped)
    idx = [i for i in flex if -zeta_min <= z[i] <= 0 and f[i] >= f_min]
    if not idx:
        return modal, []
    zeta = z.copy()
    notes = []
    for i in idx:
        zeta[i] = max(abs(z[i]), ZETA_BOUNDS["flexible"][0] * 10)
        notes.append(f"mode {modal.mode_names[i]} ({f[i]:.4g} Hz) estimated with damping {z[i]:.3g} (just unstable): "
                     f"started at {zeta[i]:.3g}, mirrored; the fit finds its damping")
    return dataclasses.replace(modal, zeta=zeta), notes


def _renumber(model: ModalModel) -> tuple[ModalModel, list[tuple[str, str]]]:
    """Flexible modes named ``m<k>`` renamed ``m1, m2, ...`` in order; the renamings."""
    names, renamed, k = list(model.mode_names), [], 0
    for i, name in enumerate(names):
        if model.kinds[i] == "flexible" and name.startswith("m") and name[1:].isdigit():
            k += 1
            if name != f"m{k}":
                renamed.append((name, f"m{k}"))
                names[i] = f"m{k}"
    return dataclasses.replace(model, mode_names=names), renamed


def _replace_rigid(start: ModalModel, frf, fs: float, rigid_band_hz: tuple[float, float],
                   n_rigid: int) -> tuple[ModalModel, list[str]]:
    """``n_rigid`` rigid modes with unit ``c_q`` on the outputs carrying the rigid response
    (all of them when ``n_rigid`` is the number of outputs), ``b`` rows by least squares on
    the FRF; returns the model and those outputs' names."""
    n_out = start.n_outputs
    others = start.select([i for i in range(start.n_modes) if start.kinds[i] not in ("rigid", "viscous")])
    if n_rigid == 0:
        return others, []
    f = np.asarray(frf.f_hz, float)
    sel = (f >= rigid_band_hz[0]) & (f <= rigid_band_hz[1])
    if not np.any(sel):
        sel = np.argsort(f)[: max(3, min(10, f.size))]
    f = f[sel]
    G = np.asarray(frf.G)[sel]
    if others.n_modes:
        G = G - others.to_statespace().c2d(1 / fs).frequency_response(f)
    T = 1 / fs
    z = np.exp(2j * np.pi * f * T)
    h = T**2 * (z + 1) / (2 * (z - 1) ** 2)
    B = np.real(np.einsum("f,fij->ij", np.conj(h), G)) / np.sum(np.abs(h) ** 2)
    if n_rigid == n_out:
        rows, Cq, b = list(range(n_out)), np.eye(n_out), B
    else:  # the best rank-n_rigid C_q b of B, with unit columns on the best-conditioned outputs
        U, s, Vt = np.linalg.svd(B, full_matrices=False)
        Cq0, b0 = U[:, :n_rigid] * s[:n_rigid], Vt[:n_rigid]
        _, _, piv = scipy.linalg.qr(Cq0.T, pivoting=True, mode="economic")
        rows = sorted(int(k) for k in piv[:n_rigid])
        Mt = np.linalg.inv(Cq0[rows])
        Cq, b = Cq0 @ Mt, np.linalg.solve(Mt, b0)
        Cq[np.abs(Cq) < 1e-13 * max(np.abs(Cq).max(), 1e-300)] = 0.0
        Cq[rows] = np.eye(n_rigid)
    names = [start.output_names[k] for k in rows]
    flex_names = [nm if nm not in names else f"{nm}_flex" for nm in others.mode_names]
    return ModalModel(
        np.concatenate([np.zeros(n_rigid), others.omega]), np.concatenate([np.zeros(n_rigid), others.zeta]),
        np.vstack([b, others.b]), np.hstack([Cq, others.c_q]), np.hstack([np.zeros((n_out, n_rigid)), others.c_v]),
        start.D, start.input_delay, ["rigid"] * n_rigid + list(others.kinds), start.input_names,
        start.output_names, names + flex_names), names


def default_start(identified, frf=None, fs: float | None = None, *, rigid: RigidChoice = None,
                  rigid_tol_hz: float | None = None, keep_feedthrough: bool = False):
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
    rigid : None, int or "none"
        Number of rigid modes (default: from the data, see :func:`starting_model`).
    rigid_tol_hz : float, optional
        Rigid tolerance of the conversion (default: the estimate's ``rigid_tol_hz``, e.g. the
        one ``workbench identify`` records in its model file).
    keep_feedthrough : bool
        Start from the estimate's feedthrough (see :func:`starting_model`).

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
    tol = rigid_tol_hz if rigid_tol_hz is not None else getattr(identified, "rigid_tol_hz", None)
    conversion, fold_note = _convert_estimate(model, tol, viscous_min_hz(identified))
    if frf is None:
        f = np.geomspace(1.0, 20.0, 40)
        G = model.frequency_response(f) if model.is_discrete else model.c2d(1.0 / fs).frequency_response(f)
        frf = _Response(f, G)
    start, notes = starting_model(conversion.modal, frf, float(fs), rigid=rigid, evidence=rigid_evidence(conversion),
                                  keep_feedthrough=keep_feedthrough)
    if fold_note:
        notes.append(fold_note)
    return start, notes, conversion


def _convert_estimate(model: StateSpaceModel, tol: float | None,
                      viscous_hz: float | None = None) -> tuple[ModalConversion, str]:
    """The estimate's modal conversion; poles of a discrete estimate on the negative real axis
    (no continuous-time equivalent: noise at the Nyquist frequency) are folded into ``D`` with
    the fast poles, which is noted."""
    try:
        return to_modal(model, rigid_tol_hz=tol, warn=False, viscous_min_hz=viscous_hz), ""
    except ModalError:
        if not model.is_discrete:
            raise
        z = model.poles()
        neg = np.abs(z[(np.abs(z.imag) < 1e-9 * np.maximum(1.0, np.abs(z))) & (z.real <= 0)])
        if not neg.size or neg.max() >= 0.99:
            raise
        fold = float(min(max(0.05, 1.01 * neg.max()), 0.995))
        conv = to_modal(model, rigid_tol_hz=tol, warn=False, fast_pole_tol=fold, viscous_min_hz=viscous_hz)
        return conv, (f"estimate: {neg.size} pole(s) on the negative real axis of the z-plane (|z| up to "
                      f"{neg.max():.3g}, no continuous-time equivalent) folded into D with all poles of "
                      f"|z| < {fold:.3g}")
