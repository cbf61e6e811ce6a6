"""Scan setpoints, acceleration feedforward and the servo error's MA / MSD.

Setpoint
--------
:func:`scan_setpoint` builds a fourth-order (snap-limited) point-to-point scan on one axis
by the FIR method: a velocity rectangle of height ``v`` and duration ``T0 = distance / v``
is smoothed by three moving averages of durations ``T1 = v / a``, ``T2 = a / j`` and
``T3 = j / s`` (lengthened if needed so that ``T1 >= T2 + T3``, ``T2 >= T3``; that keeps every
derivative within its limit). The resulting sampled acceleration is held over each sample
(as the zero-order hold applies a force) and integrated exactly, so a rigid body driven by
the feedforward force follows the setpoint exactly at the samples. The constant-velocity
part lasts ``T0 - T1 - T2 - T3``.

Defaults (stage units, s): distance 0.05, velocity 0.25, acceleration 10, jerk 2000,
snap 1e6, 20 ms before and 30 ms after the move.

Feedforward
-----------
``u_ff = (C_r B_r)^-1 e_axis a_ref`` with ``C_r B_r`` the rigid-body gain of the *design*
model (:func:`workbench.controllers.baseline.rigid_gain`): the force that gives the rigid
body the setpoint's acceleration on the scan axis only.

MA / MSD
--------
The servo error ``e = r - y`` on the scan axis is averaged over an exposure window of
``window_s`` seconds (default 2 ms, the time one point of the wafer spends under the slit):
``MA(t)`` is the window mean and ``MSD(t)`` the window standard deviation, evaluated at every
sample whose whole (centred) window lies inside the constant-velocity part. The summaries
are ``max |MA|`` and ``max MSD``.

Cumulative power spectrum
-------------------------
:func:`cumulative_power_spectrum` of the error over the constant-velocity part: the variance
of ``e`` in ``[0, f]`` for every frequency ``f`` of its one-sided periodogram (its last value is
the variance of ``e``, by Parseval), so its square root shows which frequencies make the servo
error and how much each band adds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .baseline import rigid_gain
from .errors import ConfigError
from .models import LinearController, ModalModel

__all__ = ["Setpoint", "ScanResult", "scan_setpoint", "feedforward", "moving_average_std", "simulate_scan",
           "cumulative_power_spectrum"]


@dataclass(frozen=True, eq=False)
class Setpoint:
    """A sampled single-axis setpoint: position, velocity, acceleration (each ``(n,)``)."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    fs: float
    constant_velocity: slice   # samples of the constant-velocity part
    limits: dict

    @property
    def n_samples(self) -> int:
        return self.t.size


def _box(n: int) -> np.ndarray:
    return np.full(n, 1.0 / n)


def scan_setpoint(fs: float, *, distance: float = 0.05, velocity: float = 0.25, acceleration: float = 10.0,
                  jerk: float = 2000.0, snap: float = 1e6, pre_s: float = 0.02, post_s: float = 0.03) -> Setpoint:
    """Fourth-order scan setpoint (see the module docstring).

    Examples
    --------
    >>> sp = scan_setpoint(1e4)
    >>> bool(abs(sp.p[-1] - 0.05) < 1e-12 and np.max(np.abs(sp.a)) <= 10.0 + 1e-9)
    True
    """
    for name, val in dict(fs=fs, distance=distance, velocity=velocity, acceleration=acceleration, jerk=jerk,
                          snap=snap).items():
        if not (np.isfinite(val) and val > 0):
            raise ConfigError(f"{name}: expected a finite value > 0, got {val}")
    if pre_s < 0 or post_s < 0:
        raise ConfigError(f"pre_s, post_s: expected >= 0 s, got {pre_s}, {post_s}")
    dt = 1.0 / fs
    n3 = max(1, int(np.ceil(jerk / snap * fs - 1e-9)))
    n2 = max(n3, int(np.ceil(acceleration / jerk * fs - 1e-9)))
    n1 = max(n2 + n3, int(np.ceil(velocity / acceleration * fs - 1e-9)))
    n0 = int(np.ceil(distance / velocity * fs - 1e-9))
    if n0 <= n1 + n2 + n3:
        raise ConfigError(
            f"distance: expected a move long enough for a constant-velocity part "
            f"(> {(n1 + n2 + n3) * dt * velocity:g} at velocity {velocity:g}), got {distance:g}")
    # velocity profile (per sample), then its sampled acceleration held over each sample
    vel = np.convolve(np.convolve(np.convolve(np.ones(n0), _box(n1)), _box(n2)), _box(n3))
    vel = np.concatenate([[0.0], vel, [0.0]])
    acc = np.diff(vel) * fs
    n_pre, n_post = int(round(pre_s * fs)), int(round(post_s * fs))
    acc = np.concatenate([np.zeros(n_pre), acc, np.zeros(n_post)])
    # exact ZOH double integration, then scale to the distance
    v = np.concatenate([[0.0], np.cumsum(acc) * dt])[:-1]
    p = np.concatenate([[0.0], np.cumsum(v * dt + acc * dt * dt / 2)])[:-1]
    total = p[-1] + v[-1] * dt + acc[-1] * dt * dt / 2
    scale = distance / total
    p, v, acc = p * scale, v * scale, acc * scale
    start = n_pre + 1 + n1 + n2 + n3 - 2
    stop = n_pre + 1 + n0 - 1
    vmax = v.max()
    cv = np.nonzero(np.isclose(v, vmax, rtol=1e-9, atol=0))[0]
    sl = slice(int(cv[0]), int(cv[-1]) + 1) if cv.size else slice(start, stop)
    limits = dict(distance=distance, velocity=velocity, acceleration=acceleration, jerk=jerk, snap=snap)
    return Setpoint(np.arange(p.size) * dt, p, v, acc, float(fs), sl, limits)


def feedforward(model: ModalModel | np.ndarray, setpoint: Setpoint, axis: int) -> np.ndarray:
    """Acceleration feedforward force ``(n_samples, m)`` through the rigid-gain inverse.

    ``model`` is the design model or directly its rigid gain ``C_r B_r`` (l x m).
    """
    if isinstance(model, ModalModel):
        G0 = rigid_gain(model)
    else:
        G0 = np.asarray(model, float)
        if G0.ndim != 2 or not np.all(np.isfinite(G0)):
            raise ConfigError(f"model: expected a ModalModel or a finite 2-D rigid gain, got shape {G0.shape}")
    if not 0 <= axis < G0.shape[0]:
        raise ConfigError(f"axis: expected an output index in 0..{G0.shape[0] - 1}, got {axis}")
    direction = np.linalg.pinv(G0)[:, axis]
    return setpoint.a[:, None] * direction[None, :]


def moving_average_std(e: np.ndarray, window: int, valid: slice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centred moving average and moving standard deviation of ``e`` over ``window`` samples.

    Returns ``(index, ma, msd)`` at the samples whose whole window lies inside ``valid``.
    """
    e = np.asarray(e, float)
    if window < 2:
        raise ConfigError(f"window: expected at least 2 samples, got {window}")
    lo, hi = valid.start, valid.stop
    if hi - lo < window:
        raise ConfigError(f"window: expected at most the constant-velocity length ({hi - lo} samples), got {window}")
    seg = e[lo:hi]
    c1 = np.concatenate([[0.0], np.cumsum(seg)])
    c2 = np.concatenate([[0.0], np.cumsum(seg * seg)])
    s1 = c1[window:] - c1[:-window]
    s2 = c2[window:] - c2[:-window]
    ma = s1 / window
    msd = np.sqrt(np.maximum(s2 / window - ma * ma, 0.0))
    idx = lo + np.arange(ma.size) + window // 2
    return idx, ma, msd


def cumulative_power_spectrum(e, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """``(f_hz, cps)``: the variance of ``e`` (mean removed) below each frequency of its one-sided
    periodogram, ``cps[-1] = var(e)``; ``e`` of shape ``(n,)`` or ``(n, k)`` (one column each).

    Examples
    --------
    >>> t = np.arange(1000) / 1000.0
    >>> f, cps = cumulative_power_spectrum(np.sin(2 * np.pi * 50 * t), 1000.0)
    >>> float(cps[f < 49].max()) < 1e-20, round(float(cps[-1]), 6)      # A^2 / 2, all at 50 Hz
    (True, 0.5)
    """
    x = np.asarray(e, float)
    if x.ndim not in (1, 2) or x.shape[0] < 2 or not np.all(np.isfinite(x)):
        raise ConfigError(f"e: expected finite samples of shape (n,) or (n, k), n >= 2, got shape {x.shape}")
    if not fs > 0:
        raise ConfigError(f"fs: expected a sample rate > 0 Hz, got {fs!r}")
    n = x.shape[0]
    X = np.fft.rfft(x - x.mean(axis=0), axis=0)
    p = np.abs(X) ** 2 / n**2
    p[1:(n + 1) // 2] *= 2.0                  # both halves of every line but DC and Nyquist
    return np.fft.rfftfreq(n, 1.0 / fs), np.cumsum(p, axis=0)


@dataclass(frozen=True, eq=False)
class ScanResult:
    """A simulated scan: setpoint, signals and the MA / MSD of the scan axis."""

    setpoint: Setpoint
    axis: int
    axis_name: str
    t: np.ndarray
    e: np.ndarray          # (n_samples, l) servo error r - y
    u: np.ndarray          # (n_samples, m) applied plant input
    window: int            # exposure window in samples
    index: np.ndarray      # samples where ma / msd are evaluated
    ma: np.ndarray
    msd: np.ndarray

    @property
    def ma_max(self) -> float:
        return float(np.max(np.abs(self.ma)))

    @property
    def msd_max(self) -> float:
        return float(np.max(self.msd))

    @property
    def cps(self) -> tuple[np.ndarray, np.ndarray]:
        """:func:`cumulative_power_spectrum` of the scan axis's error over the constant-velocity part."""
        sl = self.setpoint.constant_velocity
        return cumulative_power_spectrum(self.e[sl, self.axis], self.setpoint.fs)


def simulate_scan(stage, controller: LinearController, model: ModalModel | np.ndarray, *, axis: str | int = "y",
                  window_s: float = 2e-3, setpoint: Setpoint | None = None, rng=None,
                  progress: bool = False, **setpoint_options) -> ScanResult:
    """Scan on ``stage`` with ``controller`` plus acceleration feedforward from ``model``.

    Parameters
    ----------
    stage : Stage
        The simulated stage (its effects act in the simulation).
    controller : Controller
        Feedback controller (rate ``1 / dt``): a :class:`~workbench.models.LinearController`
        or any :class:`~workbench.models.Controller`; one with a ``with_feedforward(r1)``
        method (a constrained controller that bounds the total input) is given the feedforward.
    model : ModalModel or ndarray
        Design model (or its rigid gain ``C_r B_r``) that sets the feedforward.
    axis : str or int
        Scanning axis (default ``"y"``).
    window_s : float
        Exposure window for MA / MSD in seconds.
    setpoint : Setpoint, optional
        Default :func:`scan_setpoint` at the controller's rate with ``setpoint_options``.
    """
    from .simulate import simulate_closed_loop

    fs = 1.0 / controller.dt
    names = list(stage.output_names)
    if isinstance(axis, str):
        if axis not in names:
            raise ConfigError(f"axis: expected one of {names}, got {axis!r}")
        ax = names.index(axis)
    else:
        ax = int(axis)
        if not 0 <= ax < len(names):
            raise ConfigError(f"axis: expected an output index in 0..{len(names) - 1}, got {axis}")
    sp = setpoint if setpoint is not None else scan_setpoint(fs, **setpoint_options)
    if not np.isclose(sp.fs, fs):
        raise ConfigError(f"setpoint: expected the controller's rate {fs:g} Hz, got {sp.fs:g} Hz")
    window = int(round(window_s * fs))
    r1 = feedforward(model, sp, ax)
    if callable(getattr(controller, "with_feedforward", None)):  # a controller that bounds u + r1 needs r1
        controller = controller.with_feedforward(r1)
    r2 = np.zeros((sp.n_samples, len(names)))
    r2[:, ax] = sp.p
    res = simulate_closed_loop(stage, controller, sp.n_samples, r1=r1[None], r2=r2[None], rng=rng, progress=progress)
    e = res.e[0]
    idx, ma, msd = moving_average_std(e[:, ax], window, sp.constant_velocity)
    return ScanResult(sp, ax, names[ax], res.t, e, res.u[0], window, idx, ma, msd)
