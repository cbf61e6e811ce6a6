"""ORT and open-loop identification entry points, their result and input checks."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Literal, Sequence

import numpy as np

from .._checks import names as _names
from ..errors import IdentificationError, ModelError
from ..models import StateSpaceModel
from ._projection import _is_periodic, _project_periodic, project_onto_excitation
from ._subspace import _default_horizon, _freq_data, _subspace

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
        ``100 (1 - ||y_d - y_model|| / ||y_d||)`` per output, on the deterministic data the
        model was estimated from.
    seconds : float
        Wall-clock time of the identification.
    diagnostics : dict
        Method details (lines used, periods averaged, FIR length and its tail energy, ...).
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

    @property
    def rigid_tol_hz(self) -> float:
        """Rigid-body pole tolerance for this estimate (Hz): the larger of
        :data:`RIGID_TOLERANCE_LINES` times the lowest excited frequency of the data
        (``diagnostics["lowest_excited_hz"]``) and a floor, :data:`RIGID_TOLERANCE_HZ` or
        :data:`RIGID_TOLERANCE_FS_FRACTION` times the sample rate if that is less."""
        f_lo = float(self.diagnostics.get("lowest_excited_hz", 0.0) or 0.0)
        fs = float(self.diagnostics.get("fs", 0.0) or 0.0) or 1.0 / self.model.dt
        return max(min(RIGID_TOLERANCE_HZ, RIGID_TOLERANCE_FS_FRACTION * fs), RIGID_TOLERANCE_LINES * f_lo)

    def modes(self, rigid_tol_hz: float | None = None) -> list[dict]:
        """Mode summary of the identified model (see :func:`modes_from_poles`); the rigid
        tolerance defaults to :attr:`rigid_tol_hz`."""
        return modes_from_poles(self.model, self.rigid_tol_hz if rigid_tol_hz is None else rigid_tol_hz)

    def plot(self, ax=None):
        """Singular-value plot (``workbench.plots.identify.singular_values``)."""
        from ..plots.identify import singular_values

        return singular_values(self, ax=ax)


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


def _read(data, need_r: bool = True):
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
            "r, u, y: expected the same (n_experiments, n_samples), got " + ", ".join(f"{k} {v}" for k, v in shapes.items())
        )
    period = int(getattr(data, "period", 0) or 0)
    if period < 0:
        raise IdentificationError(f"period: expected 0 (not periodic) or a positive number of samples, got {period}")
    m, l = u.shape[2], y.shape[2]
    in_names = _names(getattr(data, "input_names", None), m, "u", "input_names", IdentificationError)
    out_names = _names(getattr(data, "output_names", None), l, "y", "output_names", IdentificationError)
    return fs, r, u, y, period, in_names, out_names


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


def _choice(value, allowed, name):
    if value not in allowed:
        raise IdentificationError(f"{name}: expected one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def _check_int(value, name, low):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise IdentificationError(f"{name}: expected an integer >= {low}, got {value!r}")
    return int(value)


# ---------------------------------------------------------------------------------------------
# public entry points
# ---------------------------------------------------------------------------------------------
def identify_ort(
    data,
    order: int | None = None,
    *,
    weighting: Weighting = "moesp",
    horizon: int | None = None,
    method: Method = "auto",
    transient_periods: int | None = None,
    past: int | None = None,
    max_order: int | None = None,
    feedthrough: bool = True,
    progress: bool = False,
) -> Identified:
    """Closed-loop subspace identification by orthogonal decomposition.

    Parameters
    ----------
    data : Dataset
        Any object with ``fs`` (Hz), ``r``, ``u``, ``y`` shaped ``(n_exp, n_samples, n)``,
        ``period`` (samples, 0 if not periodic) and optionally ``input_names`` and
        ``output_names`` (a :class:`workbench.data.Dataset`).
    order : int, optional
        Model order; default: automatic (:func:`select_order`).
    weighting : {"moesp", "n4sid", "cva"}
        Subspace weighting (the paper's Table 2). MOESP is the default: it uses ``L32``
        directly, while N4SID's oblique projection needs ``L22^-1`` (truncated at the noise
        level here) and CVA's canonical correlations of the band-limited residual noise are
        close to one; both are more sensitive to the coloured noise left after projection.
    horizon : int, optional
        Block rows ``i`` of past and future; default ``max(8, ceil(96 / l))`` (16 for six
        outputs, so ``l i = 96`` is several times the expected order).
    method : {"auto", "periodic", "projection", "raw"}
        ``"periodic"`` needs an exactly periodic ``r`` with at least two periods.
        ``"raw"`` skips the projection (the subspace step on the mean-free ``u``, ``y``, as
        :func:`identify_open_loop`). ``"auto"`` uses ``"periodic"`` when possible, else
        ``"raw"`` when ``r`` is the plant input itself (open-loop data: the projection of
        ``u`` onto ``r`` is ``u``, and a finite FIR window could only truncate the plant's
        memory; ``diagnostics["open_loop"]`` says so), else ``"projection"``.
    transient_periods : int, optional
        Leading periods discarded by the periodic method (default: the dataset's
        ``metadata["transient_periods"]`` if present, else 1).
    past : int, optional
        FIR length of the projection method in samples. Default ``round(PAST_SECONDS * fs)``
        (0.4 s), at most an eighth of the record. The window must cover the slowest
        closed-loop dynamics, not only the lightly damped modes: the 30 Hz baseline loop has
        poles near 3.5 Hz (``|z| = 0.9978`` at 10 kHz, time constant 45 ms), whose tail a
        0.1 s window truncates at 10 % of its amplitude; the double integrators then turn
        that mismatch between the projected ``u`` and ``y`` into FRF errors at every
        frequency. 0.4 s is 9 such time constants (``exp(-9) ~ 1e-4``) and 20 of a 900 Hz
        mode with 0.9 % damping. ``diagnostics["fir_tail"]`` reports whether the taps have
        decayed. Long windows are solved by conjugate gradients with FFT products (no
        ``p n_r``-square matrix is formed).
    max_order : int, optional
        Upper bound for the automatic order.
    feedthrough : bool
        Estimate ``D`` (default) or fix it to zero.
    progress : bool
        Show a progress bar (tqdm).

    Returns
    -------
    Identified

    Raises
    ------
    IdentificationError
        Missing or non-exciting ``r``, NaN/Inf data, data too short for the horizon, an
        order the data cannot support, or invalid options.
    """
    t0 = time.perf_counter()
    weighting = _choice(weighting, _WEIGHTINGS, "weighting")
    method = _choice(method, _METHODS, "method")
    order = _check_int(order, "order", 1)
    horizon = _check_int(horizon, "horizon", 2)
    transient_periods = _check_int(transient_periods, "transient_periods", 0)
    past = _check_int(past, "past", 1)
    max_order = _check_int(max_order, "max_order", 1)
    fs, r, u, y, period, in_names, out_names = _read(data, need_r=True)
    E, n_samp, m = u.shape
    l = y.shape[2]
    _check_excitation(r, m)
    i = _default_horizon(l) if horizon is None else horizon
    periodic = _is_periodic(r, period)
    if method == "periodic" and not periodic:
        raise IdentificationError(
            f"method: 'periodic' needs r exactly periodic with period > 0 and at least two periods; "
            f"got period {period} and {n_samp} samples"
            + ("" if period <= 0 or n_samp < 2 * period else " (r differs between periods)")
        )
    use_periodic = method == "periodic" or (method == "auto" and periodic)
    open_loop = _is_open_loop(r, u)
    diag: dict[str, Any] = {"n_experiments": E, "fs": fs, "open_loop": open_loop}
    if method == "raw" or (method == "auto" and not use_periodic and open_loop):
        model, s, n, n_auto, fit = _raw_subspace(u, y, fs, i, order, max_order, weighting, feedthrough, progress,
                                                 (in_names, out_names))
        diag["lowest_excited_hz"] = fs / n_samp
        used = "raw"
    elif use_periodic:
        if period < 2 * (2 * i):
            raise IdentificationError(
                f"horizon: a period of {period} samples is too short for horizon {i} (needs period >= {4 * i})"
            )
        if E * period < 2 * 2 * i * (m + l):
            raise IdentificationError(
                f"horizon: {E} period(s) of {period} samples give fewer Hankel columns than twice the "
                f"{2 * i * (m + l)} rows needed by horizon {i}"
            )
        if transient_periods is None:
            meta = getattr(data, "metadata", None) or {}
            tp = meta.get("transient_periods") if isinstance(meta, dict) else None
            if isinstance(tp, (int, np.integer)) and 0 <= tp < n_samp // period:
                transient_periods = int(tp)
        ud, yd, lines, Uk, Yk, info = _project_periodic(r, u, y, period, transient_periods)
        diag.update(info)
        diag["lowest_excited_hz"] = lines[0] * fs / period

        def freq(su, sy):
            return _freq_data(None, None, lines, Uk / su, Yk / sy, period)

        model, s, n, n_auto, fit = _subspace(ud, yd, fs, i, order, max_order, weighting, True, freq,
                                             feedthrough, progress, (in_names, out_names))
        used = "periodic"
    else:
        p = int(round(PAST_SECONDS * fs)) if past is None else past
        p = max(1, min(p, n_samp // 8)) if past is None else p
        if 2 * p >= n_samp:
            raise IdentificationError(f"past: expected fewer than half the {n_samp} samples per experiment, got {p}")
        cols = n_samp - p - 2 * i + 1
        if cols < 1 or E * cols < 2 * 2 * i * (m + l):
            raise IdentificationError(
                f"horizon: {E} record(s) of {n_samp} samples (minus the {p}-sample projection window) are too "
                f"short for horizon {i}: need at least {2 * 2 * i * (m + l)} Hankel columns, got {max(E * cols, 0)}"
            )
        rc = r - r.mean(axis=1, keepdims=True)
        zh, info = project_onto_excitation(rc, np.concatenate([u, y], axis=2), p)
        diag.update(info)
        diag["lowest_excited_hz"] = fs / n_samp  # resolution of one record
        ud, yd = zh[:, p:, :m], zh[:, p:, m:]
        model, s, n, n_auto, fit = _subspace(ud, yd, fs, i, order, max_order, weighting, False, None,
                                             feedthrough, progress, (in_names, out_names))
        used = "projection"
    return Identified(model, s, n, i, weighting, used, n_auto, fit, time.perf_counter() - t0, diag)


def identify_open_loop(
    data,
    order: int | None = None,
    *,
    weighting: Weighting = "moesp",
    horizon: int | None = None,
    experiments: Sequence[int] | None = None,
    max_order: int | None = None,
    feedthrough: bool = True,
) -> Identified:
    """Open-loop subspace identification on the raw ``u``, ``y`` (no projection onto r).

    The same deterministic subspace step as :func:`identify_ort`, applied directly to the
    measured signals. On closed-loop data the noise that feedback feeds into ``u`` biases
    it; it exists as a reference to show what the projection removes.

    Parameters
    ----------
    data : Dataset
        As for :func:`identify_ort` (``r`` not needed).
    order, weighting, horizon, max_order, feedthrough
        As for :func:`identify_ort`.
    experiments : sequence of int, optional
        Experiments to use (default all).
    """
    t0 = time.perf_counter()
    weighting = _choice(weighting, _WEIGHTINGS, "weighting")
    order = _check_int(order, "order", 1)
    horizon = _check_int(horizon, "horizon", 2)
    max_order = _check_int(max_order, "max_order", 1)
    fs, _, u, y, _, in_names, out_names = _read(data, need_r=False)
    if experiments is not None:
        idx = np.asarray(list(experiments), int)
        if idx.size == 0 or np.any(idx < 0) or np.any(idx >= u.shape[0]):
            raise IdentificationError(f"experiments: expected indices in 0..{u.shape[0] - 1}, got {idx.tolist()}")
        u, y = u[idx], y[idx]
    i = _default_horizon(y.shape[2]) if horizon is None else horizon
    model, s, n, n_auto, fit = _raw_subspace(u, y, fs, i, order, max_order, weighting, feedthrough, False,
                                             (in_names, out_names))
    return Identified(model, s, n, i, weighting, "raw", n_auto, fit, time.perf_counter() - t0,
                      {"n_experiments": u.shape[0], "fs": fs, "lowest_excited_hz": fs / u.shape[1]})


def _is_open_loop(r: np.ndarray, u: np.ndarray) -> bool:
    """Whether the excitation is the plant input itself (same shape, equal up to rounding)."""
    if r.shape != u.shape:
        return False
    scale = max(float(np.max(np.abs(u))), 1e-300)
    return bool(np.max(np.abs(r - u)) <= 1e-12 * scale)


def _raw_subspace(u, y, fs, i, order, max_order, weighting, feedthrough, progress, names):
    """The deterministic subspace step on the mean-free raw signals (no projection)."""
    E, n_samp, m = u.shape
    l = y.shape[2]
    cols = n_samp - 2 * i + 1
    if cols < 1 or E * cols < 2 * 2 * i * (m + l):
        raise IdentificationError(
            f"horizon: {E} record(s) of {n_samp} samples are too short for horizon {i}: need at least "
            f"{2 * 2 * i * (m + l)} Hankel columns, got {max(E * cols, 0)}"
        )
    ud = u - u.mean(axis=1, keepdims=True)
    yd = y - y.mean(axis=1, keepdims=True)
    return _subspace(ud, yd, fs, i, order, max_order, weighting, False, None, feedthrough, progress, names)


def modes_from_poles(model: StateSpaceModel, rigid_tol_hz: float = RIGID_TOLERANCE_HZ) -> list[dict]:
    """Mode summary from the continuous-time poles.

    Discrete models are converted with the exact inverse ZOH map ``s = ln(z) / dt`` applied to
    the poles. A pole with ``|s| < 2 pi rigid_tol_hz`` (default 0.5 Hz) is *rigid*; rigid poles
    are reported in pairs (a double integrator per rigid-body mode) with ``frequency_hz`` the
    geometric mean ``sqrt(|s1 s2|) / 2 pi`` and ``damping_ratio`` None. Each remaining complex
    pair is one *flexible* mode, ``frequency_hz = |s| / 2 pi`` and ``damping_ratio = -Re(s)/|s|``;
    each remaining real pole is a *real* mode with ``frequency_hz = |s| / 2 pi`` and
    ``damping_ratio = +1`` (stable) or ``-1`` (unstable). Sorted by kind (rigid first), then
    frequency.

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
    if model.is_discrete:
        if np.any(p == 0):
            raise ModelError("model: a pole at z = 0 has no continuous-time equivalent")
        p = np.log(p) / model.dt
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
    modes += [{"kind": "real", "frequency_hz": float(abs(s)) / (2 * np.pi), "damping_ratio": 1.0 if s.real < 0 else -1.0}
              for s in real]
    out += sorted(modes, key=lambda d: (d["kind"] != "flexible", d["frequency_hz"]))
    return out
