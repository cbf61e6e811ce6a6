"""Loop analysis of a discrete controller closed on the (simulated) stage.

The loop follows the controller convention (``docs/controller.md``): the plant is the
zero-order-hold discretization of the stage's linear model at ``fs`` (its input delays
included exactly), the controller ``K(z)`` maps measured ``y`` to plant ``u`` with the
feedback sign inside, and the ``u`` computed at sample ``k`` is applied from ``k + 1``.
With that, the output loop gain, sensitivity and complementary sensitivity are

``L(z) = -G(z) z^-1 K(z)``, ``S = (I + L)^-1``, ``T = I - S``,

and the process sensitivity (disturbance force to position) is ``S G``. They are evaluated
by the closed-loop simulator's module (:func:`workbench.simulate.closed_loop_response`, the
one evaluation of the loop; :func:`loop_response` adds the default frequency grid);
this module turns them into numbers (:func:`loop_metrics`) and searches designs.
Everything is evaluated on the stage, not on a design model.

python-control's ``bandwidth`` only handles SISO continuous systems, so the crossover and
bandwidth searches are done here on a dense frequency grid with log interpolation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ControllerError, WorkbenchError
from .models import LinearController, ModalModel
from .simulate import LoopResponse, closed_loop_matrix, closed_loop_response, plant_model

__all__ = [
    "LoopResponse",
    "LoopMetrics",
    "plant_model",
    "loop_response",
    "closed_loop_matrix",
    "closed_loop_poles",
    "pole_damping",
    "loop_metrics",
    "frequency_grid",
    "BandwidthSearch",
    "search_bandwidth",
    "compare_controllers",
]


# -- frequency domain -------------------------------------------------------------------------
def frequency_grid(fs: float, f_min: float = 1.0, n: int = 2500, dense: Sequence[float] = ()) -> np.ndarray:
    """Log grid from ``f_min`` to just below Nyquist, refined (+/-8 %) around ``dense`` frequencies."""
    f = [np.geomspace(f_min, 0.499 * fs, n)]
    for fd in dense:
        if 0 < fd < 0.5 * fs:
            f.append(np.linspace(0.92 * fd, min(1.08 * fd, 0.499 * fs), 600))
    return np.unique(np.concatenate(f))


def loop_response(stage_or_model, controller: LinearController, fs: float, f_hz=None) -> LoopResponse:
    """``L``, ``S``, ``T`` and ``S G`` of ``controller`` closed on the discrete plant.

    :func:`workbench.simulate.closed_loop_response` at ``fs`` on ``f_hz`` (default: a dense
    log grid refined around the stage's flexible modes, :func:`frequency_grid`).
    """
    if not fs > 0:
        raise ControllerError(f"fs: expected a sample rate > 0 Hz, got {fs}")
    if f_hz is None:
        f_hz = frequency_grid(fs, dense=_flexible_hz(stage_or_model))
    return closed_loop_response(stage_or_model, controller, f_hz, fs=fs)


# -- time domain (state matrix: workbench.simulate.closed_loop_matrix) ----------------------
def closed_loop_poles(stage_or_model, controller: LinearController, fs: float) -> np.ndarray:
    """Closed-loop z-plane poles (see :func:`closed_loop_matrix`)."""
    return np.linalg.eigvals(closed_loop_matrix(stage_or_model, controller, fs))


def pole_damping(z: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequency (Hz) and damping ratio of z-plane poles via ``s = log(z) fs``.

    Poles at ``z = 0`` get frequency ``inf`` and damping 1.
    """
    z = np.asarray(z, complex)
    with np.errstate(divide="ignore"):
        s = np.log(np.where(z == 0, 1e-300, z)) * fs
    wn = np.abs(s)
    zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1.0), 1.0)
    return wn / (2 * np.pi), zeta


# -- metrics ----------------------------------------------------------------------------------
def _first_crossing(f: np.ndarray, mag: np.ndarray, level: float, falling: bool) -> float:
    """First frequency where ``mag`` crosses ``level`` (downwards if ``falling``); log-interpolated."""
    above = mag > level
    idx = np.nonzero(above[:-1] & ~above[1:])[0] if falling else np.nonzero(~above[:-1] & above[1:])[0]
    if idx.size == 0:
        return float("nan")
    i = idx[0]
    x0, x1 = np.log(f[i]), np.log(f[i + 1])
    y0, y1 = np.log(mag[i]), np.log(mag[i + 1])
    t = (np.log(level) - y0) / (y1 - y0) if y1 != y0 else 0.0
    return float(np.exp(x0 + t * (x1 - x0)))


def _flexible_hz(plant) -> list[float]:
    model = None
    if hasattr(plant, "linear_modal"):
        try:
            model = plant.linear_modal()
        except WorkbenchError:  # effects that leave the modal class (e.g. a low-pass)
            model = getattr(plant, "model", None)
    elif hasattr(plant, "model"):
        model = plant.model
    elif isinstance(plant, ModalModel):
        model = plant
    if model is None:
        return []
    return [float(f) for f, k in zip(model.frequency_hz, model.kinds) if k == "flexible"]


@dataclass(frozen=True, eq=False)
class LoopMetrics:
    """Numbers that summarise a loop (see :func:`loop_metrics`)."""

    axes: tuple[str, ...]
    crossover_hz: np.ndarray        # first |L_ii| = 1 crossing per axis
    bandwidth_hz: np.ndarray        # first -3 dB crossing of |T_ii| per axis
    sensitivity_bandwidth_hz: float  # first crossing of sigma_max(S) above -3 dB
    S_peak_db: float                # ||S||inf (inverse modulus margin) in dB
    S_peak_hz: float
    spectral_radius: float
    stable: bool
    flexible_band_hz: tuple[float, float]
    flexible_poles: np.ndarray      # closed-loop z-poles in the band (upper half plane)
    flexible_frequency_hz: np.ndarray
    flexible_damping: np.ndarray
    min_flexible_damping: float
    flexible_mode_hz: np.ndarray    # the stage's flexible frequencies
    SG_peak_db: np.ndarray          # peak sigma_max(S G) within +/-5 % of each of them

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``workbench validate --json`` keys)."""
        def fl(x):
            return None if not np.isfinite(x) else float(x)

        return {
            "crossover_hz": {a: fl(v) for a, v in zip(self.axes, self.crossover_hz)},
            "bandwidth_hz": {a: fl(v) for a, v in zip(self.axes, self.bandwidth_hz)},
            "sensitivity_bandwidth_hz": fl(self.sensitivity_bandwidth_hz),
            "S_peak_db": fl(self.S_peak_db),
            "S_peak_hz": fl(self.S_peak_hz),
            "stable": bool(self.stable),
            "spectral_radius": float(self.spectral_radius),
            "flexible_damping": fl(self.min_flexible_damping),
            "flexible_poles": [{"frequency_hz": float(f), "damping": float(d)}
                               for f, d in zip(self.flexible_frequency_hz, self.flexible_damping)],
            "SG_peak_db": {f"{f:.1f}": fl(v) for f, v in zip(self.flexible_mode_hz, self.SG_peak_db)},
        }


def loop_metrics(stage_or_model, controller: LinearController, fs: float, *,
                 flexible_band_hz: tuple[float, float] = (750.0, 1250.0), f_hz=None,
                 response: LoopResponse | None = None) -> LoopMetrics:
    """Close ``controller`` on the stage at ``fs`` and summarise the loop.

    Parameters
    ----------
    stage_or_model : Stage, ModalModel or StateSpaceModel
        The plant (continuous; discretized by ZOH at ``fs`` with its input delays).
    controller : LinearController
        Discrete controller at ``dt = 1/fs`` (feedback sign inside).
    fs : float
        Sample rate in Hz.
    flexible_band_hz : (float, float)
        Band whose closed-loop poles (observer poles included) must be damped.
    f_hz : array_like, optional
        Frequency grid; default a dense log grid refined around the stage's flexible modes.

    Returns
    -------
    LoopMetrics
    """
    resp = response or loop_response(stage_or_model, controller, fs, f_hz)
    f = resp.f_hz
    l = resp.L.shape[1]
    Ld = np.abs(np.diagonal(resp.L, axis1=1, axis2=2))
    Td = np.abs(np.diagonal(resp.T, axis1=1, axis2=2))
    xo = np.array([_first_crossing(f, Ld[:, i], 1.0, True) for i in range(l)])
    bw = np.array([_first_crossing(f, Td[:, i], 10 ** (-3 / 20), True) for i in range(l)])
    sS = resp.sigma_S[:, 0]
    s_bw = _first_crossing(f, sS, 10 ** (-3 / 20), False)
    i_pk = int(np.argmax(sS))
    z = closed_loop_poles(stage_or_model, controller, fs)
    rho = float(np.max(np.abs(z))) if z.size else 0.0
    fn, zeta = pole_damping(z, fs)
    lo, hi = flexible_band_hz
    sel = (fn >= lo) & (fn <= hi) & (z.imag >= 0)
    order = np.argsort(fn[sel])
    fz, dz = fn[sel][order], zeta[sel][order]
    modes = np.array(_flexible_hz(stage_or_model), float)
    sg = np.linalg.svd(resp.SG, compute_uv=False)[:, 0]
    pk = []
    for fm in modes:
        w = (f >= 0.95 * fm) & (f <= 1.05 * fm)
        pk.append(20 * np.log10(sg[w].max()) if np.any(w) else np.nan)
    return LoopMetrics(
        axes=tuple(resp.output_names) or tuple(f"y{i + 1}" for i in range(l)),
        crossover_hz=xo, bandwidth_hz=bw, sensitivity_bandwidth_hz=s_bw,
        S_peak_db=float(20 * np.log10(sS[i_pk])), S_peak_hz=float(f[i_pk]),
        spectral_radius=rho, stable=bool(rho < 1.0), flexible_band_hz=(float(lo), float(hi)),
        flexible_poles=z[sel][order], flexible_frequency_hz=fz, flexible_damping=dz,
        min_flexible_damping=float(dz.min()) if dz.size else float("nan"),
        flexible_mode_hz=modes, SG_peak_db=np.array(pk, float),
    )


@dataclass(frozen=True, eq=False)
class BandwidthSearch:
    """Result of :func:`search_bandwidth`: the highest passing parameter and its loop."""

    parameter: float
    metrics: LoopMetrics
    tried: tuple[tuple[float, float, bool], ...]   # (parameter, S_peak_db, stable)

    @property
    def crossover_hz(self) -> float:
        """The lowest per-axis crossover of the passing design."""
        return float(np.nanmin(self.metrics.crossover_hz))


def search_bandwidth(make, stage_or_model, fs: float, *, s_max_db: float = 6.0, lo: float = 10.0,
                     hi: float = 400.0, step: float = 10.0, tol: float = 0.5, f_hz=None) -> BandwidthSearch:
    """Highest bandwidth parameter whose loop is stable with ``||S||inf <= s_max_db``.

    Scans ``make(bandwidth) -> LinearController`` upwards from ``lo`` in ``step`` until the
    first failure, then bisects between the last pass and that failure down to ``tol``.
    Raises :class:`ControllerError` if ``lo`` already fails.
    """
    if f_hz is None:
        f_hz = frequency_grid(fs, n=1500, dense=_flexible_hz(stage_or_model))
    tried = []

    def ok(bw: float):
        m = loop_metrics(stage_or_model, make(bw), fs, f_hz=f_hz)
        good = bool(m.stable and m.S_peak_db <= s_max_db)
        tried.append((float(bw), float(m.S_peak_db), bool(m.stable)))
        return good, m

    good, best = ok(lo)
    if not good:
        raise ControllerError(f"lo: expected a passing design at {lo:g}, got ||S||inf = {best.S_peak_db:.2f} dB "
                              f"(stable: {best.stable})")
    a, b = lo, None
    x = lo + step
    while x <= hi:
        g, m = ok(x)
        if not g:
            b = x
            break
        a, best = x, m
        x += step
    if b is not None:
        while b - a > tol:
            mid = 0.5 * (a + b)
            g, m = ok(mid)
            if g:
                a, best = mid, m
            else:
                b = mid
    return BandwidthSearch(float(a), best, tuple(tried))


def compare_controllers(stage_or_model, controllers: dict, fs: float, *, scan_model=None, rng=0):
    """Loop response, metrics and closed-loop poles of several controllers on one plant.

    Returns ``(designs, scans)``: ``designs[name] = (controller, LoopResponse, LoopMetrics,
    z-poles)`` and, when ``scan_model`` (the feedforward's design model) is given and the
    plant is a stage, ``scans[name] = ScanResult`` for every stable loop: the inputs of
    :func:`workbench.plots.control.add_control_section`.
    """
    designs, scans = {}, {}
    for name, K in controllers.items():
        resp = loop_response(stage_or_model, K, fs)
        m = loop_metrics(stage_or_model, K, fs, response=resp)
        designs[name] = (K, resp, m, closed_loop_poles(stage_or_model, K, fs))
        if scan_model is not None and m.stable and hasattr(stage_or_model, "simulator"):
            from .servo import simulate_scan

            scans[name] = simulate_scan(stage_or_model, K, scan_model, rng=rng)
    return designs, scans
