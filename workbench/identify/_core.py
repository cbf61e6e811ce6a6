"""ORT and open-loop identification entry points, their settings, result and input checks."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from .._checks import integer
from .._checks import names as _names
from ..errors import IdentificationError, ModelError
from ..models import StateSpaceModel
from ..periodicity import MAX_SPREAD, period_spread
from ._order import OrderSelection, balanced_truncations, order_by_validation, reestimate_stable
from ._projection import is_periodic, project_onto_excitation, project_periodic
from ._simulation import simulation_vaf
from ._subspace import (
    DeterministicData,
    ExcitedLines,
    SubspaceFit,
    default_horizon,
    model_of_order,
    subspace_step,
    subspace_svd,
)

Weighting = Literal["n4sid", "moesp", "cva"]
Method = Literal["auto", "periodic", "projection", "raw"]

#: Continuous-time poles with ``|s| < 2 pi RIGID_TOLERANCE_HZ`` are classified as rigid-body.
RIGID_TOLERANCE_HZ = 0.5
#: ... at most this fraction of the sample rate (0.5 Hz at 10 kHz; 5e-5 cycles/sample for
#: data in normalised frequency, ``fs = 1``).
RIGID_TOLERANCE_FS_FRACTION = 5e-5
#: An identified model's rigid-body tolerance is at least this many times the lowest excited
#: frequency: a double integrator estimated from data that starts at f_lo scatters into pole
#: pairs of a few f_lo (the square-root sensitivity of a Jordan block), which the data cannot
#: tell apart from s = 0.
RIGID_TOLERANCE_LINES = 5.0
#: A simulation VAF (``Identified.fit_percent``) below this (percent) on any output is a warning in
#: the notes (``diagnostics["fit_warning"]``): the model simulates the data worse than their mean.
FIT_WARNING_PERCENT = 0.0
#: The fewest block rows of past and future a record must support when the default horizon is
#: reduced to what it holds (an explicit order ``n`` needs ``n // l + 1`` as well): fewer than
#: this cannot separate a structure's modes, so a shorter record is refused naming ``samples``.
MIN_HORIZON = 4
#: A pole pair with at most this damping ratio, at or above the lowest excited line, is a resonance
#: the data show (a structure's mode), not the scatter of a rigid cluster (:func:`rigid_tolerance`).
RESONANCE_DAMPING = 0.05
#: Default FIR window of the projection method in seconds (see ``identify_ort``'s ``past``).
PAST_SECONDS = 0.4

_WEIGHTINGS = ("n4sid", "moesp", "cva")
_METHODS = ("auto", "periodic", "projection", "raw")


# ---------------------------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Identified:
    """Result of a subspace identification.

    Attributes
    ----------
    model : StateSpaceModel
        Discrete-time model, ``dt = 1/fs``, with the data's signal names.
    singular_values : ndarray
        Singular values of the weighted projection (length ``l * horizon``), largest first.
    order : int
        Model order used (automatic or requested).
    horizon : int
        Number of block rows ``i`` of the past and of the future.
    weighting : str
        ``"n4sid"``, ``"moesp"`` or ``"cva"``.
    method : str
        ``"periodic"``, ``"projection"`` or ``"raw"`` (no projection, open loop).
    order_auto : int
        Order the automatic rule found (reported even if ``order`` was given).
    fit_percent : ndarray, shape (l,)
        Simulation VAF per output in percent, ``100 (1 - ||y_d - y_sim||^2 / ||y_d||^2)``
        (``y_d`` mean-free), on the data the model was estimated from (the deterministic
        data: the raw record for open-loop data, the averaged period for periodic data): a
        time-domain simulation from an initial state fitted by least squares
        (:func:`~workbench.identify.simulation_vaf`); for periodic data the
        steady-state periodic response. An unstable model's simulation diverges and scores
        low (``-inf`` on overflow).
    seconds : float
        Wall-clock time of the identification.
    diagnostics : dict
        Method details (lines used, periods averaged, FIR length and its tail energy, ...).
    settings : IdentifySettings or None
        The settings the identification ran with.
    """

    model: StateSpaceModel
    singular_values: np.ndarray
    order: int
    horizon: int
    weighting: str
    method: str
    order_auto: int
    fit_percent: np.ndarray
    seconds: float
    diagnostics: dict = field(default_factory=dict)
    settings: IdentifySettings | None = None

    @property
    def rigid_tol_hz(self) -> float:
        """Rigid-body pole tolerance for this estimate (Hz): ``settings.rigid_tol_hz`` if it was
        given, else from the poles the estimate shows near zero frequency relative to the lowest
        excited line (:func:`rigid_tolerance`)."""
        if self.settings is not None and self.settings.rigid_tol_hz is not None:
            return self.settings.rigid_tol_hz
        return self._rigid_tolerance()[0]

    @property
    def rigid_tol_reason(self) -> str:
        """Why :attr:`rigid_tol_hz` has its value (for the notes)."""
        if self.settings is not None and self.settings.rigid_tol_hz is not None:
            return f"rigid tolerance {self.settings.rigid_tol_hz:.3g} Hz as given"
        return self._rigid_tolerance()[1]

    def _rigid_tolerance(self) -> tuple[float, str]:
        f_lo = float(self.diagnostics.get("lowest_excited_hz", 0.0) or 0.0)
        fs = float(self.diagnostics.get("fs", 0.0) or 0.0) or 1.0 / self.model.dt
        return rigid_tolerance(self.model, f_lo, fs)

    @property
    def notes(self) -> tuple[str, ...]:
        """What the identification chose on its own and why (``diagnostics["notes"]``): a default
        horizon reduced to what the record holds, an automatic order capped at what the data
        support."""
        return tuple(self.diagnostics.get("notes", ()))

    def modes(self, rigid_tol_hz: float | None = None) -> list[dict]:
        """Mode summary of the identified model (see :func:`modes_from_poles`); the rigid
        tolerance defaults to :attr:`rigid_tol_hz`."""
        return modes_from_poles(self.model, self.rigid_tol_hz if rigid_tol_hz is None else rigid_tol_hz)

    def plot(self, ax=None):
        """Singular-value plot (``workbench.plots.identify.singular_values``)."""
        from ..plots.identify import singular_values

        return singular_values(self, ax=ax)


#: Open-loop records: poles of the estimate outside the unit circle are kept only this close to
#: ``z = 1`` (in Hz, ``|ln z| fs / 2 pi``) and reflected into it otherwise. Zero: an open-loop
#: record is taken to come from a stable plant (a bounded response to a bounded input).
OPEN_LOOP_UNSTABLE_TOLERANCE_HZ = 0.0


def _open_loop_options() -> dict:
    """The :func:`subspace_step` options for open-loop records: ``B``, ``D`` minimising the
    simulation error (what the VAF measures), and a stable model (unstable poles reflected into
    the unit circle, see :data:`OPEN_LOOP_UNSTABLE_TOLERANCE_HZ`)."""
    return dict(bd_weighting="output-error", stable_beyond_hz=OPEN_LOOP_UNSTABLE_TOLERANCE_HZ)


# ---------------------------------------------------------------------------------------------
# input checks
# ---------------------------------------------------------------------------------------------
def _signal(data, name: str, required: bool = True) -> np.ndarray | None:
    value = getattr(data, name, None)
    if value is None:
        if required:
            raise IdentificationError(f"{name}: expected an array shaped (n_experiments, n_samples, n), got None")
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise IdentificationError(f"{name}: expected a real numeric array, got {type(value).__name__}") from exc
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3:
        raise IdentificationError(f"{name}: expected shape (n_experiments, n_samples, n), got {arr.shape}")
    if arr.size == 0:
        raise IdentificationError(f"{name}: expected a non-empty array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise IdentificationError(f"{name}: expected finite values, found {bad} NaN/Inf entries")
    return arr


@dataclass(frozen=True, eq=False)
class _Signals:
    """The checked signals of a dataset."""

    fs: float
    r: np.ndarray | None  # (n_exp, n_samples, n_r)
    u: np.ndarray  # (n_exp, n_samples, m)
    y: np.ndarray  # (n_exp, n_samples, l)
    period: int  # samples, 0 if not periodic
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    metadata: dict

    @property
    def n_experiments(self) -> int:
        return self.u.shape[0]

    @property
    def n_samples(self) -> int:
        return self.u.shape[1]

    @property
    def n_inputs(self) -> int:
        return self.u.shape[2]

    @property
    def n_outputs(self) -> int:
        return self.y.shape[2]


@dataclass(frozen=True, eq=False)
class _Prepared:
    """The data for the subspace step and what their preparation found."""

    data: DeterministicData
    diagnostics: dict


def _read(data, need_r: bool = True) -> _Signals:
    fs = getattr(data, "fs", None)
    try:
        fs = float(fs)
    except (TypeError, ValueError):
        raise IdentificationError(f"fs: expected a sample rate > 0 Hz, got {fs!r}") from None
    if not (np.isfinite(fs) and fs > 0):
        raise IdentificationError(f"fs: expected a sample rate > 0 Hz, got {fs}")
    u = _signal(data, "u")
    y = _signal(data, "y")
    r = _signal(data, "r", required=False)
    if need_r and r is None:
        raise IdentificationError("r: the orthogonal-decomposition method needs the exogenous excitation r")
    shapes = {"u": u.shape, "y": y.shape, **({"r": r.shape} if r is not None else {})}
    if len({s[:2] for s in shapes.values()}) != 1:
        raise IdentificationError(
            "r, u, y: expected the same (n_experiments, n_samples), got "
            + ", ".join(f"{k} {v}" for k, v in shapes.items())
        )
    period = int(getattr(data, "period", 0) or 0)
    if period < 0:
        raise IdentificationError(f"period: expected 0 (not periodic) or a positive number of samples, got {period}")
    m, l = u.shape[2], y.shape[2]
    in_names = _names(getattr(data, "input_names", None), m, "u", "input_names", IdentificationError)
    out_names = _names(getattr(data, "output_names", None), l, "y", "output_names", IdentificationError)
    meta = getattr(data, "metadata", None)
    return _Signals(fs=fs, r=r, u=u, y=y, period=period, input_names=in_names, output_names=out_names,
                    metadata=meta if isinstance(meta, dict) else {})


def _check_excitation(r: np.ndarray, m: int) -> None:
    """Raise unless the mean-free excitation spans at least ``m`` directions."""
    rc = r - r.mean(axis=1, keepdims=True)
    flat = rc.reshape(-1, rc.shape[2])
    scale = np.max(np.abs(r)) if r.size else 0.0
    if scale == 0.0:
        raise IdentificationError("r: the excitation is identically zero; nothing excites the loop")
    gram = flat.T @ flat
    ev = np.clip(np.linalg.eigvalsh(gram), 0.0, None)[::-1]
    if ev[0] <= (1e-12 * scale) ** 2 * flat.shape[0]:
        raise IdentificationError("r: the excitation is constant in every experiment (no variation to project onto)")
    rank = int(np.sum(ev > 1e-10 * ev[0]))
    if rank < m:
        raise IdentificationError(
            f"r: the excitation spans only {rank} independent direction(s) across the {r.shape[0]} "
            f"experiment(s) and {r.shape[2]} channel(s); identifying a model with {m} inputs needs at least {m}"
        )


def _check_experiments_differ(r: np.ndarray, m: int, period: int) -> None:
    """Raise when a periodic multi-experiment ``r`` is the same in every experiment (up to scale).

    At every excited line the excitation vectors of the experiments (``n_r x n_exp``) must span
    ``min(m, n_r, n_exp)`` directions somewhere; rank 1 at every line means the experiments
    repeat one another and the inputs' directions cannot be separated (the estimate would
    invent dynamics in the unexcited directions).
    """
    n_exp, n, n_r = r.shape
    need = min(m, n_r, n_exp)
    if period <= 0 or need < 2 or n % period:
        return
    R = np.fft.rfft(r.reshape(n_exp, n // period, period, n_r).mean(axis=1), axis=1)  # (n_exp, bins, n_r)
    amp = np.abs(R).max(axis=(0, 2))
    amp[0] = 0.0
    if period % 2 == 0:
        amp[-1] = 0.0
    lines = np.flatnonzero(amp > 1e-8 * amp.max()) if amp.max() > 0 else np.zeros(0, int)
    if lines.size == 0:
        return
    sv = np.linalg.svd(R[:, lines, :].transpose(1, 2, 0), compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        independent = sv[:, need - 1] / sv[:, 0] > 1e-10
    if not np.any(independent):
        raise IdentificationError(
            f"r: expected excitations that differ between the {n_exp} experiments (rank {need} across the "
            f"experiments at the excited lines, e.g. the orthogonal multisines of workbench.excitation), got rank 1 "
            f"at all {lines.size} excited lines: every experiment has the same r up to scale"
        )


def _choice(value, allowed, name):
    if value not in allowed:
        raise IdentificationError(f"{name}: expected one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


# ---------------------------------------------------------------------------------------------
# settings
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class IdentifySettings:
    """Settings of a subspace identification (:func:`identify_ort`, :func:`identify_open_loop`).

    Values are checked when the settings are made (an :class:`~workbench.errors.IdentificationError`
    names the field); what depends on the data (an order or horizon the record cannot
    support) is checked by the identification.

    Attributes
    ----------
    order : int or None
        Model order (number of states, >= 1). Default None: automatic, at most ``max_order``:
        for open-loop non-periodic records the smallest number of states that simulates held-out
        parts of the record as well as the best estimate, by a direct estimate or the balanced
        truncation of the best one (:func:`~workbench.identify._order.order_by_validation`, the
        criterion per order in ``diagnostics["order_selection"]``), otherwise
        :func:`select_order` on the singular values.
    max_order : int or None
        Upper bound (>= 1) of the automatic order. Default None: ``l (horizon - 1)``, the
        largest order the horizon supports.
    horizon : int or None
        Block rows ``i`` (>= 2) of the past and of the future. Default None:
        ``max(8, ceil(96 / l))`` for ``l`` outputs (16 for six outputs, so ``l i = 96`` is
        several times the expected order).
    weighting : {"moesp", "n4sid", "cva"}
        Subspace weighting (the paper's Table 2). Default ``"moesp"``: it uses ``L32``
        directly, while N4SID's oblique projection needs ``L22^-1`` (truncated at the noise
        level here) and CVA's canonical correlations of the band-limited residual noise are
        close to one; both are more sensitive to the coloured noise left after projection.
    method : {"auto", "periodic", "projection", "raw"}
        Projection onto ``r``. ``"periodic"`` needs an exactly periodic ``r`` with at least
        two periods; ``"projection"`` is the FIR projection onto the past of ``r``; ``"raw"``
        skips the projection (the subspace step on the mean-free ``u``, ``y``). Default
        ``"auto"``: ``"periodic"`` when possible, else ``"raw"`` when ``r`` is the plant input
        itself (open-loop data; ``diagnostics["open_loop"]`` says so), else ``"projection"``.
    transient_periods : int or None
        Leading periods (>= 0) discarded by the periodic method. Default None: the dataset's
        ``metadata["transient_periods"]`` if present, else 1.
    past : int or None
        FIR length (samples, >= 1) of the projection method. Default None:
        ``round(PAST_SECONDS * fs)`` (0.4 s), at most an eighth of the record. The window must
        cover the slowest closed-loop dynamics, not only the lightly damped modes: the 30 Hz
        baseline loop has poles near 3.5 Hz (time constant 45 ms), whose tail a 0.1 s window
        truncates at 10 % of its amplitude; the double integrators then turn that mismatch
        into FRF errors at every frequency. 0.4 s is 9 such time constants and 20 of a 900 Hz
        mode with 0.9 % damping. ``diagnostics["fir_tail"]`` reports whether the taps have
        decayed.
    feedthrough : bool
        Estimate ``D`` (default True) or fix it to zero.
    rigid_tol_hz : float or None
        Rigid-body pole tolerance (Hz, >= 0) of the estimate: poles with ``|s| / 2 pi`` below
        it count as rigid in :meth:`Identified.modes` and in the modal conversion that starts
        from :attr:`Identified.rigid_tol_hz`. Default None: from the data (see
        :attr:`Identified.rigid_tol_hz`).
    progress : bool
        Show a progress bar (tqdm). Default False.
    noise_compensation : bool or None
        Periodic method: remove the expected contribution of the noise left in the averaged
        period from the Gram matrix of the subspace step, with the noise covariance per line
        estimated from the period-to-period spread (needs at least two steady-state
        periods; see ``subspace_step``). Without it the noise biases the poles (damping up,
        frequency down) in proportion to the noise power per excited line: small for the
        project's default experiment, not for a full multisine (the excitation power spread
        over every line) with 8-10 % measurement noise at 12 kHz. Default None: decided from
        the data (:func:`_compensation_decision`, with a note): on when the noise left in the
        averaged period is above :data:`NOISE_COMPENSATION_MIN_RATIO` of its power and its
        covariance has at least ``m + l`` degrees of freedom, unless compensating changes the
        automatic order or the number of rigid-body poles (then off, with a note saying so);
        for the MOESP weighting only (the others: off unless asked for).

    Examples
    --------
    >>> IdentifySettings(order=16, weighting="n4sid").horizon is None
    True
    >>> IdentifySettings(weighting="pem")
    Traceback (most recent call last):
    ...
    workbench.errors.IdentificationError: weighting: expected one of 'n4sid', 'moesp', 'cva', got 'pem'
    """

    order: int | None = None
    max_order: int | None = None
    horizon: int | None = None
    weighting: Weighting = "moesp"
    method: Method = "auto"
    transient_periods: int | None = None
    past: int | None = None
    feedthrough: bool = True
    rigid_tol_hz: float | None = None
    progress: bool = False
    noise_compensation: bool | None = None

    def __post_init__(self):
        _choice(self.weighting, _WEIGHTINGS, "weighting")
        _choice(self.method, _METHODS, "method")
        for name, low in (("order", 1), ("max_order", 1), ("horizon", 2), ("transient_periods", 0), ("past", 1)):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, integer(value, name, IdentificationError, low=low))
        for name in ("feedthrough", "progress", "noise_compensation"):
            value = getattr(self, name)
            if value is None and name == "noise_compensation":
                continue
            if not isinstance(value, (bool, np.bool_)):
                raise IdentificationError(f"{name}: expected True or False"
                                          f"{' (or None: from the data)' if name == 'noise_compensation' else ''}, "
                                          f"got {value!r}")
            object.__setattr__(self, name, bool(value))
        tol = self.rigid_tol_hz
        if tol is not None:
            if isinstance(tol, (bool, np.bool_)) or not isinstance(tol, (int, float, np.integer, np.floating)) \
                    or not (np.isfinite(tol) and tol >= 0):
                raise IdentificationError(f"rigid_tol_hz: expected a tolerance >= 0 Hz, got {tol!r}")
            object.__setattr__(self, "rigid_tol_hz", float(tol))

    @classmethod
    def fields(cls) -> tuple[str, ...]:
        """The names of the settings, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))


def _resolve_settings(order, settings, options: dict, allowed: Sequence[str] | None = None) -> IdentifySettings:
    """``settings`` (or the defaults) with ``options`` and a given ``order`` applied.

    ``allowed`` restricts the keyword options (the open-loop identification has no projection).
    """
    known = IdentifySettings.fields() if allowed is None else tuple(allowed)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise IdentificationError(f"{unknown[0]}: not an identification setting here; expected one of "
                                  f"{', '.join(known)}")
    if settings is None:
        settings = IdentifySettings()
    elif not isinstance(settings, IdentifySettings):
        raise IdentificationError(f"settings: expected IdentifySettings, got {type(settings).__name__}")
    changes = dict(options)
    if order is not None:
        changes["order"] = order
    return dataclasses.replace(settings, **changes) if changes else settings


# ---------------------------------------------------------------------------------------------
# steps of identify_ort
# ---------------------------------------------------------------------------------------------
def _method_for(settings: IdentifySettings, sig: _Signals, open_loop: bool) -> str:
    """Step 1: ``"periodic"``, ``"projection"`` or ``"raw"`` (the data decide for ``"auto"``)."""
    periodic = is_periodic(sig.r, sig.period)
    if settings.method == "periodic" and not periodic:
        raise IdentificationError(
            f"method: 'periodic' needs r periodic (within {MAX_SPREAD:g} of its rms) with period > 0 and at least "
            "two periods; "
            f"got period {sig.period} and {sig.n_samples} samples"
            + ("" if sig.period <= 0 or sig.n_samples < 2 * sig.period else " (r differs between periods)")
        )
    if settings.method == "periodic" or (settings.method == "auto" and periodic):
        return "periodic"
    if settings.method == "raw" or (settings.method == "auto" and open_loop):
        return "raw"
    return "projection"


def _raw_data(sig: _Signals, i: int) -> _Prepared:
    """The mean-free raw signals (no projection), checked to be long enough for horizon ``i``."""
    E, n_samp, m, l = sig.n_experiments, sig.n_samples, sig.n_inputs, sig.n_outputs
    cols = n_samp - 2 * i + 1
    if cols < 1 or E * cols < 2 * 2 * i * (m + l):
        raise IdentificationError(
            f"horizon: {E} record(s) of {n_samp} samples are too short for horizon {i}: need at least "
            f"{2 * 2 * i * (m + l)} Hankel columns, got {max(E * cols, 0)}"
        )
    ud = sig.u - sig.u.mean(axis=1, keepdims=True)
    yd = sig.y - sig.y.mean(axis=1, keepdims=True)
    return _Prepared(DeterministicData(ud, yd, sig.input_names, sig.output_names),
                     {"lowest_excited_hz": sig.fs / n_samp})


def _periodic_data(sig: _Signals, i: int, settings: IdentifySettings) -> _Prepared:
    """Step 2, periodic: the averaged steady-state period at its excited lines."""
    E, period, m, l = sig.n_experiments, sig.period, sig.n_inputs, sig.n_outputs
    if period < 2 * (2 * i):
        raise IdentificationError(
            f"horizon: a period of {period} samples is too short for horizon {i} (needs period >= {4 * i})"
        )
    if E * period < 2 * 2 * i * (m + l):
        raise IdentificationError(
            f"horizon: {E} period(s) of {period} samples give fewer Hankel columns than twice the "
            f"{2 * i * (m + l)} rows needed by horizon {i}"
        )
    transient_periods = settings.transient_periods
    if transient_periods is None:
        tp = sig.metadata.get("transient_periods")
        if isinstance(tp, (int, np.integer)) and 0 <= tp < sig.n_samples // period:
            transient_periods = int(tp)
    proj = project_periodic(sig.r, sig.u, sig.y, period, transient_periods)
    excited = ExcitedLines(lines=proj.lines, period=period, U=proj.U, Y=proj.Y, noise=proj.noise)
    diagnostics = {**proj.info, "lowest_excited_hz": proj.lines[0] * sig.fs / period}
    spread = period_spread(sig.r, period)
    if spread > 1e-9:
        diagnostics["r_spread"] = spread
        diagnostics["spread_note"] = (f"r repeats within its noise (spread between periods {spread:.2g} of its rms): "
                                      f"its periods are averaged")
    return _Prepared(DeterministicData(proj.u, proj.y, sig.input_names, sig.output_names, excited), diagnostics)


def _projected_data(sig: _Signals, i: int, settings: IdentifySettings) -> _Prepared:
    """Step 2, any exogenous ``r``: the FIR projection of ``u``, ``y`` onto the past of ``r``."""
    E, n_samp, m, l = sig.n_experiments, sig.n_samples, sig.n_inputs, sig.n_outputs
    if settings.past is None:
        p = max(1, min(int(round(PAST_SECONDS * sig.fs)), n_samp // 8))
    else:
        p = settings.past
    if 2 * p >= n_samp:
        raise IdentificationError(f"past: expected fewer than half the {n_samp} samples per experiment, got {p}")
    cols = n_samp - p - 2 * i + 1
    if cols < 1 or E * cols < 2 * 2 * i * (m + l):
        raise IdentificationError(
            f"horizon: {E} record(s) of {n_samp} samples (minus the {p}-sample projection window) are too "
            f"short for horizon {i}: need at least {2 * 2 * i * (m + l)} Hankel columns, got {max(E * cols, 0)}"
        )
    rc = sig.r - sig.r.mean(axis=1, keepdims=True)
    zh, info = project_onto_excitation(rc, np.concatenate([sig.u, sig.y], axis=2), p)
    diagnostics = {**info, "lowest_excited_hz": sig.fs / n_samp}  # resolution of one record
    return _Prepared(DeterministicData(zh[:, p:, :m], zh[:, p:, m:], sig.input_names, sig.output_names),
                     diagnostics)


def _identified(fit: SubspaceFit, horizon: int, settings: IdentifySettings, method: str, seconds: float,
                diagnostics: dict) -> Identified:
    if fit.order_note:
        diagnostics = {**diagnostics, "order_note": fit.order_note}
    fit_warning = _fit_warning(fit.fit_percent, method, fit.model.output_names)
    if fit_warning:
        diagnostics = {**diagnostics, "fit_warning": fit_warning}
    notes = [diagnostics[k] for k in ("spread_note", "horizon_note", "order_note", "fit_warning")
             if diagnostics.get(k)]
    if notes:
        diagnostics = {**diagnostics, "notes": notes}
    return Identified(model=fit.model, singular_values=fit.singular_values, order=fit.order, horizon=horizon,
                      weighting=settings.weighting, method=method, order_auto=fit.order_auto,
                      fit_percent=fit.fit_percent, seconds=seconds, diagnostics=diagnostics, settings=settings)


def _fit_warning(fit_percent, method: str, names=None) -> str:
    """A warning when the simulation VAF of an output is below :data:`FIT_WARNING_PERCENT` ("" if none)."""
    vaf = np.asarray(fit_percent, float).reshape(-1)
    bad = np.flatnonzero(~(vaf >= FIT_WARNING_PERCENT))
    if not bad.size:
        return ""
    names = list(names) if names is not None and len(names) == vaf.size else [f"y{k + 1}" for k in range(vaf.size)]
    shown = ", ".join(f"{names[k]} {vaf[k]:.4g} %" for k in bad)
    hint = ("; a record that repeats is better identified with its period (--period)" if method == "projection"
            else "")
    return (f"warning: simulation fit below {FIT_WARNING_PERCENT:g} % ({shown}): the model simulates the data "
            f"it was estimated from worse than their mean; do not use it without checking (order, method, "
            f"excitation){hint}")


def _subspace_options(settings: IdentifySettings) -> dict:
    """The keyword arguments of :func:`subspace_step` that come from the settings."""
    return dict(order=settings.order, max_order=settings.max_order, weighting=settings.weighting,
                feedthrough=settings.feedthrough, progress=settings.progress,
                noise_compensation=bool(settings.noise_compensation))


def _max_horizon(n_samples: int, n_exp: int, m: int, l: int) -> int:
    """The largest horizon ``i`` whose Hankel matrices of ``n_exp`` records of ``n_samples``
    samples have at least twice as many columns as rows (``n_exp (n - 2 i + 1) >= 4 (m + l) i``)."""
    return (n_exp * (n_samples + 1)) // (2 * n_exp + 4 * (m + l))


def _estimate(prepared: _Prepared, fs: float, i: int, settings: IdentifySettings,
              extra: dict) -> tuple[SubspaceFit, OrderSelection | None]:
    """The subspace step with the order chosen by what predicts when none is given.

    Open-loop non-periodic records (a stable structure):
    :func:`~workbench.identify._order.order_by_validation` (the order whose estimates on part of
    the record simulate the held-out parts best), then the estimate on the whole record
    (:func:`~workbench.identify._order.reestimate_stable`: unstable poles lower the order unless
    their reflection simulates no worse). Periodic data: the noise compensation decided from the
    data (:func:`_compensation_decision`) and the singular-value rule of :func:`subspace_step`, as
    for closed-loop projected records and records too short to hold a part out.
    """
    data = prepared.data
    opts = _subspace_options(settings)
    bd_weighting = extra.get("bd_weighting", "relative")
    stable = extra.get("stable_beyond_hz")
    if data.excited is not None and settings.noise_compensation is None:
        fit, note = _compensation_decision(prepared, fs, i, settings, extra)
        if fit is None:
            fit = _fixed_order(data, fs, i, dataclasses.replace(settings, noise_compensation=False), extra)
        return (dataclasses.replace(fit, order_note="; ".join(x for x in (fit.order_note, note) if x)), None)
    if settings.order is not None or data.excited is not None or stable is None:
        return _fixed_order(data, fs, i, settings, extra), None
    E, _, m = data.u.shape
    l = data.y.shape[2]
    selection = order_by_validation(data, fs=fs, horizon=i, max_order=settings.max_order,
                                    weighting=settings.weighting, feedthrough=settings.feedthrough,
                                    bd_weighting=bd_weighting, stable_beyond_hz=stable,
                                    horizon_for=lambda n: _max_horizon(n, E, m, l))
    if selection is None:
        return subspace_step(data, fs=fs, horizon=i, **opts, **extra), None
    svd = subspace_svd(data, fs=fs, horizon=i, weighting=settings.weighting, progress=settings.progress)
    n = min(selection.estimated_order or selection.order, svd.n_max)
    est, n_used, note = reestimate_stable(svd, n, feedthrough=settings.feedthrough, bd_weighting=bd_weighting,
                                          stable_beyond_hz=stable, tolerance=selection.details["tolerance"])
    cap = "" if n == (selection.estimated_order or selection.order) else (
        f"order: the validated order {selection.estimated_order} is capped at {n}, the most the whole record's "
        f"horizon {i} supports")
    model, fit_percent, order = est.model, est.fit_percent, n_used
    if selection.order < n_used:
        k = selection.order
        truncated = balanced_truncations(est.model, [k])
        if truncated is not None and k in truncated[0]:
            model, order = truncated[0][k], k
            fit_percent = simulation_vaf(model, data.u, data.y)
        direct, n_direct, note_direct = reestimate_stable(svd, k, feedthrough=settings.feedthrough,
                                                          bd_weighting=bd_weighting, stable_beyond_hz=stable,
                                                          tolerance=selection.details["tolerance"])
        if order != k or np.mean(direct.fit_percent) > np.mean(fit_percent):
            # the direct estimate of as many states simulates the whole record better than the truncation
            model, fit_percent, order = direct.model, direct.fit_percent, n_direct
            note = "; ".join(x for x in (f"order: the order-{k} estimate on the whole record simulates it better "
                                         f"(VAF {np.mean(direct.fit_percent):.2f} %) than the truncation of the "
                                         f"order-{n_used} estimate; it is kept", note_direct) if x)
    fit = SubspaceFit(model=model, singular_values=svd.s, order=order, order_auto=selection.order,
                      fit_percent=fit_percent, order_note="; ".join(x for x in (selection.note, cap, note) if x))
    return fit, selection


#: The subspace step's noise compensation is applied by default when the noise left in the
#: averaged period holds at least this fraction of the averaged data's power (mean over the
#: channels): below it the correction changes nothing that matters (the paper stage's default
#: experiment: 3e-6), the realistic full-multisine conditions are near 1e-2.
NOISE_COMPENSATION_MIN_RATIO = 1e-4


def _noise_ratio(data: DeterministicData) -> float:
    """The power of the noise left in the averaged period relative to the averaged data's power,
    mean over the channels (Parseval on the excited lines: ``(2 / T^2) sum_k C_k,cc``)."""
    ex = data.excited
    T = ex.period
    power = np.concatenate([np.mean(data.u**2, axis=(0, 1)), np.mean(data.y**2, axis=(0, 1))])
    noise = 2.0 / T**2 * np.real(np.einsum("kcc->c", ex.noise))
    return float(np.mean(noise / np.maximum(power, 1e-300)))


def _rigid_poles(model, tol_hz: float) -> int:
    """Poles of a discrete model within ``tol_hz`` of ``s = 0``."""
    z = model.poles().astype(complex)
    with np.errstate(divide="ignore"):
        return int(np.sum(np.abs(np.log(np.where(z == 0, 1e-300, z))) / model.dt < 2 * np.pi * tol_hz))


def _compensation_decision(prepared: _Prepared, fs: float, i: int, settings: IdentifySettings,
                           extra: dict) -> tuple[SubspaceFit | None, str]:
    """The periodic estimate with the noise compensation decided from the data, and the note.

    Returns ``(fit, note)``, ``fit`` None when the default (uncompensated) estimate is to be made."""
    data = prepared.data
    ex = data.excited
    if ex is None or ex.noise is None:
        return None, ""
    if settings.weighting != "moesp":
        return None, (f"noise: not compensated in the subspace step (the default compensation is for the MOESP "
                      f"weighting; with {settings.weighting!r} ask for it with noise_compensation=True)")
    m, l = data.u.shape[2], data.y.shape[2]
    nu = ex.U.shape[0] * (int(prepared.diagnostics.get("periods_averaged", 1)) - 1)
    ratio = _noise_ratio(data)
    if ratio < NOISE_COMPENSATION_MIN_RATIO:
        return None, (f"noise: not compensated in the subspace step (the noise left in the averaged period is "
                      f"{ratio:.2g} of its power, below {NOISE_COMPENSATION_MIN_RATIO:g})")
    if nu < m + l:
        return None, (f"noise: not compensated in the subspace step (its covariance has {nu} degrees of freedom, "
                      f"fewer than the {m + l} channels; more periods or experiments would give it)")
    opts = {**_subspace_options(settings), **extra}
    on = subspace_step(data, fs=fs, horizon=i, **{**opts, "noise_compensation": True})
    off = subspace_step(data, fs=fs, horizon=i, **{**opts, "noise_compensation": False})
    f_lo = float(prepared.diagnostics.get("lowest_excited_hz", 0.0) or 0.0)
    tol = settings.rigid_tol_hz if settings.rigid_tol_hz is not None else \
        max(min(RIGID_TOLERANCE_HZ, RIGID_TOLERANCE_FS_FRACTION * fs), RIGID_TOLERANCE_LINES * f_lo)
    r_on, r_off = _rigid_poles(on.model, tol), _rigid_poles(off.model, tol)
    if on.order != off.order or r_on != r_off:
        change = (f"the order from {off.order} to {on.order}" if on.order != off.order
                  else f"the rigid-body poles from {r_off} to {r_on}")
        return off, (f"noise: not compensated in the subspace step although the noise is {ratio:.2g} of the averaged "
                     f"period's power: compensating would change {change}")
    return on, (f"noise: compensated in the subspace step (the noise left in the averaged period is {ratio:.2g} of "
                f"its power, covariance from {nu} degrees of freedom)")


def _fixed_order(data: DeterministicData, fs: float, i: int, settings: IdentifySettings,
                 extra: dict) -> SubspaceFit:
    """The subspace step at the given order (or the singular-value rule); on a stable structure a
    reflected estimate is compared with the highest lower order that is stable as estimated, and
    the note says which simulates better."""
    fit = subspace_step(data, fs=fs, horizon=i, **_subspace_options(settings), **extra)
    stable = extra.get("stable_beyond_hz")
    if stable is None or "stability:" not in fit.order_note:
        return fit
    svd = subspace_svd(data, fs=fs, horizon=i, weighting=settings.weighting)
    kw = dict(feedthrough=settings.feedthrough, bd_weighting=extra.get("bd_weighting", "relative"),
              stable_beyond_hz=stable, reflect=False)
    for n in range(fit.order - 1, 0, -1):
        cand = model_of_order(svd, n, **kw)
        if not cand.unstable:
            ours, theirs = float(np.mean(fit.fit_percent)), float(np.mean(cand.fit_percent))
            verdict = "worse" if ours < theirs else "no worse"
            note = (f"stability: the reflected order-{fit.order} model simulates the data {verdict} than the "
                    f"order-{n} estimate, stable as estimated (VAF {ours:.2f} % against {theirs:.2f} %)")
            return dataclasses.replace(fit, order_note=f"{fit.order_note}; {note}")
    return fit


# ---------------------------------------------------------------------------------------------
# public entry points
# ---------------------------------------------------------------------------------------------
def identify_ort(data, order: int | None = None, *, settings: IdentifySettings | None = None,
                 **options) -> Identified:
    """Closed-loop subspace identification by orthogonal decomposition.

    Parameters
    ----------
    data : Dataset
        Any object with ``fs`` (Hz), ``r``, ``u``, ``y`` shaped ``(n_exp, n_samples, n)``,
        ``period`` (samples, 0 if not periodic) and optionally ``input_names``,
        ``output_names`` and ``metadata`` (a :class:`workbench.data.Dataset`).
    order : int, optional
        Model order; default: automatic (:func:`select_order`). Overrides ``settings.order``.
    settings : IdentifySettings, optional
        All settings (see :class:`IdentifySettings` for every field and its default).
    **options
        Fields of :class:`IdentifySettings` as keywords (``weighting="n4sid"``,
        ``horizon=20``, ``method="projection"``, ``past=...``, ``max_order=...``,
        ``feedthrough=False``, ``transient_periods=...``, ``rigid_tol_hz=...``,
        ``progress=True``); they override those of ``settings``.

    Returns
    -------
    Identified

    Raises
    ------
    IdentificationError
        Missing or non-exciting ``r``, NaN/Inf data, data too short for the horizon, an
        order the data cannot support, or invalid settings (named).

    Notes
    -----
    The steps: read and check the data, choose the projection (:class:`IdentifySettings`
    ``method``), project onto ``r`` (periodic average at the excited lines, FIR projection
    onto the past of ``r``, or none), then the deterministic subspace step. On open-loop data
    (``r`` is ``u``, ``diagnostics["open_loop"]``) the plant is taken to be stable: ``B`` and
    ``D`` minimise the simulation error, and a pole of the estimate outside the unit circle
    is reflected into it (``z -> 1 / conj(z)``: same frequency, mirrored decay) before ``B``
    and ``D`` are estimated; a note in ``notes`` says when that happened.
    """
    t0 = time.perf_counter()
    settings = _resolve_settings(order, settings, options)
    sig = _read(data, need_r=True)
    _check_excitation(sig.r, sig.n_inputs)
    _check_experiments_differ(sig.r, sig.n_inputs, sig.period)
    open_loop = _is_open_loop(sig.r, sig.u)
    method = _method_for(settings, sig, open_loop)
    i, horizon_note = (settings.horizon, "") if settings.horizon is not None else _horizon_for(sig, method, settings)
    if method == "periodic":
        prepared = _periodic_data(sig, i, settings)
    elif method == "projection":
        prepared = _projected_data(sig, i, settings)
    else:
        prepared = _raw_data(sig, i)
    extra = _open_loop_options() if method == "raw" and open_loop else {}
    fit, selection = _estimate(prepared, sig.fs, i, settings, extra)
    diagnostics: dict[str, Any] = {"n_experiments": sig.n_experiments, "fs": sig.fs,
                                   "open_loop": open_loop, **prepared.diagnostics}
    if selection is not None:
        diagnostics["order_selection"] = selection.to_dict()
    if horizon_note:
        diagnostics["horizon_note"] = horizon_note
    if method != "periodic" and getattr(data, "period", 0):
        # periodic data identified without the period average: the lowest excited line, not the
        # record's resolution, is where the data start (the rigid tolerance is relative to it)
        from ..frf import excited_band_hz

        band = excited_band_hz(data)
        if band is not None:
            diagnostics["lowest_excited_hz"] = band[0]
    return _identified(fit, i, settings, method, time.perf_counter() - t0, diagnostics)


def _horizon_for(sig: _Signals, method: str, settings: IdentifySettings) -> tuple[int, str]:
    """The default horizon (:func:`default_horizon`), reduced to what the record holds, and a note
    when it was reduced."""
    i0 = default_horizon(sig.n_outputs)
    E, N, m, l = sig.n_experiments, sig.n_samples, sig.n_inputs, sig.n_outputs
    k = 4 * (m + l)  # Hankel columns needed per block row
    if method == "periodic":
        i_max = min(sig.period // 4, E * sig.period // k)
    else:
        p = 0
        if method == "projection":
            p = settings.past if settings.past is not None else max(1, min(int(round(PAST_SECONDS * sig.fs)), N // 8))
        n = N - p  # E (n - 2 i + 1) >= k i
        i_max = (E * (n + 1)) // (2 * E + k)
    if i_max >= i0:
        return i0, ""
    i_min = max(MIN_HORIZON, (settings.order // l + 1) if settings.order else 0)
    if i_max < i_min:
        if method == "periodic":
            need, have, what = max(4 * i_min, -(-k * i_min // E)), sig.period, "samples per period"
        else:
            need, have, what = p + -(-k * i_min // E) + 2 * i_min - 1, N, "samples per experiment"
        why = f"order {settings.order}" if settings.order and i_min > MIN_HORIZON else "the subspace step"
        raise IdentificationError(
            f"samples: expected at least {need} {what} for {why} ({i_min} block rows of {l} outputs and {m} "
            f"inputs, {E} experiment(s)), got {have}; a longer record (or more periods' worth of samples) is needed"
        )
    i = i_max
    return i, (f"horizon: the default {i0} block rows need a longer record; using {i}, the most the "
               f"{E} record(s) of {sig.period if method == 'periodic' else N} samples support")


#: The settings :func:`identify_open_loop` takes (it has no projection).
_OPEN_LOOP_SETTINGS = ("order", "max_order", "horizon", "weighting", "feedthrough", "rigid_tol_hz", "progress")


def identify_open_loop(data, order: int | None = None, *, experiments: Sequence[int] | None = None,
                       settings: IdentifySettings | None = None, **options) -> Identified:
    """Open-loop subspace identification on the raw ``u``, ``y`` (no projection onto r).

    The same deterministic subspace step as :func:`identify_ort`, applied directly to the
    measured signals. On closed-loop data the noise that feedback feeds into ``u`` biases
    it; it exists as a reference to show what the projection removes. As for open-loop data
    in :func:`identify_ort` (``method="raw"`` with ``r = u``), ``B`` and ``D`` minimise the
    simulation error and poles outside the unit circle are reflected into it (with a note in
    ``notes``). The default horizon is reduced to what a short record holds (with a note).

    Parameters
    ----------
    data : Dataset
        As for :func:`identify_ort` (``r`` not needed).
    order : int, optional
        As for :func:`identify_ort`.
    experiments : sequence of int, optional
        Experiments to use (default all).
    settings : IdentifySettings, optional
        As for :func:`identify_ort`; ``method``, ``past`` and ``transient_periods`` are not
        used.
    **options
        ``weighting``, ``horizon``, ``max_order``, ``feedthrough``, ``rigid_tol_hz``,
        ``progress`` (fields of :class:`IdentifySettings`).
    """
    t0 = time.perf_counter()
    settings = _resolve_settings(order, settings, options, allowed=_OPEN_LOOP_SETTINGS)
    sig = _read(data, need_r=False)
    if experiments is not None:
        idx = np.asarray(list(experiments), int)
        if idx.size == 0 or np.any(idx < 0) or np.any(idx >= sig.n_experiments):
            raise IdentificationError(f"experiments: expected indices in 0..{sig.n_experiments - 1}, "
                                      f"got {idx.tolist()}")
        sig = dataclasses.replace(sig, u=sig.u[idx], y=sig.y[idx], r=None if sig.r is None else sig.r[idx])
    i, horizon_note = (settings.horizon, "") if settings.horizon is not None else _horizon_for(sig, "raw", settings)
    prepared = _raw_data(sig, i)
    fit, selection = _estimate(prepared, sig.fs, i, settings, _open_loop_options())
    diagnostics = {"n_experiments": sig.n_experiments, "fs": sig.fs, **prepared.diagnostics}
    if selection is not None:
        diagnostics["order_selection"] = selection.to_dict()
    if horizon_note:
        diagnostics["horizon_note"] = horizon_note
    return _identified(fit, i, settings, "raw", time.perf_counter() - t0, diagnostics)


def _is_open_loop(r: np.ndarray, u: np.ndarray) -> bool:
    """Whether the excitation is the plant input itself (same shape, equal up to rounding)."""
    if r.shape != u.shape:
        return False
    scale = max(float(np.max(np.abs(u))), 1e-300)
    return bool(np.max(np.abs(r - u)) <= 1e-12 * scale)


def rigid_tolerance(model: StateSpaceModel, f_lo_hz: float, fs: float) -> tuple[float, str]:
    """The rigid-body tolerance (Hz) of an estimate from data excited from ``f_lo_hz`` up, and why.

    A double integrator estimated from data that start at ``f_lo`` scatters into poles of up
    to a few ``f_lo`` (the square-root sensitivity of a Jordan block), which the data cannot
    tell from ``s = 0``: the tolerance is at most :data:`RIGID_TOLERANCE_LINES` ``x f_lo``
    (and at least the floor ``min(RIGID_TOLERANCE_HZ, RIGID_TOLERANCE_FS_FRACTION fs)``). A
    lightly damped pole pair (damping ratio at most :data:`RESONANCE_DAMPING`) at or above
    ``f_lo`` is a resonance the data show, not scatter: when the lowest one lies
    below that cap, the tolerance is the geometric mean of it and the largest pole below it
    (the near-zero cluster; the floor when there is none), so the resonances stay flexible.

    Examples
    --------
    >>> import numpy as np
    >>> from workbench.models import StateSpaceModel
    >>> w, z = 2 * np.pi * 3.9, 0.01                      # one resonance at 3.9 Hz, excited from 2 Hz
    >>> A = np.array([[0.0, 1.0], [-w**2, -2 * z * w]])
    >>> ss = StateSpaceModel(A, np.array([[0.0], [1.0]]), np.eye(2)[:1], np.zeros((1, 1)))
    >>> round(rigid_tolerance(ss, 2.0, 400.0)[0], 3)      # not 5 x 2 Hz = 10 Hz
    0.279
    """
    floor = min(RIGID_TOLERANCE_HZ, RIGID_TOLERANCE_FS_FRACTION * fs)
    cap = max(floor, RIGID_TOLERANCE_LINES * f_lo_hz)
    why = (f"rigid tolerance {cap:.3g} Hz: {RIGID_TOLERANCE_LINES:g} x the lowest excited line {f_lo_hz:.3g} Hz"
           if cap > floor else f"rigid tolerance {cap:.3g} Hz: the floor min({RIGID_TOLERANCE_HZ:g} Hz, "
                               f"{RIGID_TOLERANCE_FS_FRACTION:g} fs)")
    p = model.poles().astype(complex)
    if model.is_discrete:
        p = p[p != 0]
        p = np.log(p) / model.dt
    f = np.abs(p) / (2 * np.pi)
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = np.where(np.abs(p) > 0, -p.real / np.abs(p), 1.0)
    pair = np.abs(p.imag) > 1e-9 * np.abs(p)
    resonant = pair & (zeta > 0) & (zeta <= RESONANCE_DAMPING) & (f >= f_lo_hz) & (f < cap)
    if not np.any(resonant):
        return cap, why
    f_res = float(f[resonant].min())
    below = f[(f < f_res) & ~resonant]
    near = max(float(below.max()) if below.size else 0.0, floor)
    tol = max(floor, float(np.sqrt(near * f_res)))
    return tol, (f"rigid tolerance {tol:.3g} Hz: between the poles near zero (up to {near:.3g} Hz) and the lowest "
                 f"lightly damped resonance the data show, {f_res:.4g} Hz (above the lowest excited line "
                 f"{f_lo_hz:.3g} Hz; {RIGID_TOLERANCE_LINES:g} x that line would be {cap:.3g} Hz)")


def modes_from_poles(model: StateSpaceModel, rigid_tol_hz: float = RIGID_TOLERANCE_HZ) -> list[dict]:
    """Mode summary from the continuous-time poles.

    Discrete models are converted with the exact inverse ZOH map ``s = ln(z) / dt`` applied to
    the poles. A pole with ``|s| < 2 pi rigid_tol_hz`` (default 0.5 Hz) is *rigid*; rigid poles
    are reported in pairs (a double integrator per rigid-body mode) with ``frequency_hz`` the
    geometric mean ``sqrt(|s1 s2|) / 2 pi`` and ``damping_ratio`` None. Each remaining complex
    pair is one *flexible* mode, ``frequency_hz = |s| / 2 pi`` and ``damping_ratio = -Re(s)/|s|``;
    each remaining real pole is a *real* mode with ``frequency_hz = |s| / 2 pi`` and
    ``damping_ratio = +1`` (stable) or ``-1`` (unstable). A negative real discrete pole
    (``ln z`` then has the imaginary part ``pi / dt``, with no conjugate: no continuous-time
    oscillation) is a *real* pole too, never a flexible mode. Sorted by kind (rigid first),
    then frequency.

    Examples
    --------
    >>> A = np.diag([-0.6, 0.9])
    >>> disc = StateSpaceModel(A, np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)), 1.0)
    >>> [m["kind"] for m in modes_from_poles(disc, rigid_tol_hz=0.0)]
    ['real', 'real']

    Parameters
    ----------
    model : StateSpaceModel
        Discrete or continuous model.
    rigid_tol_hz : float
        Rigid-body tolerance in Hz.

    Returns
    -------
    list of dict
        ``{"kind", "frequency_hz", "damping_ratio"}`` per mode.
    """
    if not isinstance(model, StateSpaceModel):
        raise ModelError(f"model: expected a StateSpaceModel, got {type(model).__name__}")
    if not rigid_tol_hz >= 0:
        raise ModelError(f"rigid_tol_hz: expected a tolerance >= 0 Hz, got {rigid_tol_hz}")
    p = model.poles().astype(complex)
    negative_real = np.zeros(0, complex)
    if model.is_discrete:
        if np.any(p == 0):
            raise ModelError("model: a pole at z = 0 has no continuous-time equivalent")
        neg = (np.abs(p.imag) <= 1e-9 * np.abs(p)) & (p.real < 0)
        negative_real = np.log(p[neg]) / model.dt
        p = np.log(p[~neg]) / model.dt
    tol = 2 * np.pi * rigid_tol_hz
    rigid = p[np.abs(p) < tol]
    rest = p[np.abs(p) >= tol]
    out: list[dict] = []
    rigid = sorted(rigid, key=lambda s: (abs(s), s.imag))
    for k in range(0, len(rigid), 2):
        pair = rigid[k : k + 2]
        w = float(np.sqrt(np.abs(np.prod(pair)))) if len(pair) == 2 else float(abs(pair[0]))
        out.append({"kind": "rigid", "frequency_hz": w / (2 * np.pi), "damping_ratio": None})
    flex = rest[rest.imag > 1e-9 * np.abs(rest)]
    real = rest[np.abs(rest.imag) <= 1e-9 * np.abs(rest)]
    modes = [{"kind": "flexible", "frequency_hz": float(abs(s)) / (2 * np.pi), "damping_ratio": float(-s.real / abs(s))}
             for s in flex]
    modes += [{"kind": "real", "frequency_hz": float(abs(s)) / (2 * np.pi),
               "damping_ratio": 1.0 if s.real < 0 else -1.0} for s in real]
    modes += [{"kind": "real", "frequency_hz": float(abs(s)) / (2 * np.pi),
               "damping_ratio": 1.0 if s.real < 0 else -1.0} for s in negative_real]
    out += sorted(modes, key=lambda d: (d["kind"] != "flexible", d["frequency_hz"]))
    return out


def load_identified(path) -> Identified:
    """The :class:`Identified` result stored by ``workbench identify`` (a ``workbench.model/1``
    file with the discrete model, ``extra.singular_values`` and the metadata of the run).

    The recorded rigid tolerance (``metadata["rigid_tol_hz"]``) is kept as the result's
    ``rigid_tol_hz``, so the modal conversion and the fit see the same rigid modes as the
    identification did. A model file without that metadata (any discrete ``workbench.model/1``
    file) gives an estimate with the defaults.

    Raises
    ------
    IdentificationError
        The file's model is not discrete (an estimate has ``dt = 1/fs``).
    """
    from ..modelfile import load_model_file

    model, extras, meta = load_model_file(path)
    meta = meta or {}
    if not model.is_discrete:
        raise IdentificationError(f"{path}: expected a discrete subspace estimate (dt = 1/fs > 0), got a "
                                  f"continuous model")
    tol = meta.get("rigid_tol_hz")
    tol = float(tol) if isinstance(tol, (int, float)) and not isinstance(tol, bool) and tol >= 0 else None
    sv = np.asarray(extras.get("singular_values", np.zeros(0)), float).reshape(-1)
    order = int(meta.get("order", model.n_states) or model.n_states)
    weighting = meta.get("weighting", "moesp")
    settings = IdentifySettings(rigid_tol_hz=tol, weighting=weighting if weighting in _WEIGHTINGS else "moesp")
    diagnostics = dict(meta.get("diagnostics") or {})
    diagnostics.setdefault("fs", 1.0 / model.dt)
    return Identified(model=model, singular_values=sv, order=order, horizon=int(meta.get("horizon", 0) or 0),
                      weighting=settings.weighting, method=str(meta.get("method", "unknown")),
                      order_auto=int(meta.get("order_auto", order) or order),
                      fit_percent=np.asarray(meta.get("fit_percent", []), float), seconds=0.0,
                      diagnostics=diagnostics, settings=settings)
