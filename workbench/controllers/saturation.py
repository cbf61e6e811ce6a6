"""Actuator bounds in the closed loop: clipping, anti-windup and the saturated scan.

The plant input is bounded, ``|u + r1| <= u_max`` and ``|(u + r1)[k+1] - (u + r1)[k]| <=
du_max dt`` per input (``r1`` the feedforward the loop adds). A linear controller respects
them only by clipping its output: :class:`BoundedController` clips (rate first, then
amplitude) and, with ``antiwindup=True``, feeds the clipped command back into the controller
states that hold its last output (the observer-based anti-windup of a state-space
controller: its estimator sees the input that was applied, not the one it asked for). A
:class:`~workbench.controllers.mpc.ModalMPC` with the same bounds respects them by
construction. :func:`saturated_scans` runs one scan with each and summarises MA, MSD, the
saturated fraction and whether the bounds held.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..baseline import rigid_gain
from ..errors import ConfigError, ControllerError
from ..models import LinearController, ModalModel
from ..servo import ScanResult, Setpoint, feedforward, scan_setpoint, simulate_scan

__all__ = ["BoundedController", "SaturatedScan", "saturated_scans", "applied_input_states", "aggressive_setpoint",
           "AGGRESSIVE_SCAN"]

#: The aggressive scan: a short move with a fast jerk and snap (acceleration set by the bound).
AGGRESSIVE_SCAN = dict(distance=0.02, velocity=0.25, jerk=2e4, snap=1e8, pre_s=0.002, post_s=0.03)


def _per(value, n: int, name: str) -> np.ndarray:
    v = np.atleast_1d(np.asarray(value, float))
    v = np.full(n, v[0]) if v.size == 1 else v
    if v.shape != (n,) or np.any(np.isnan(v)) or np.any(v <= 0):
        raise ConfigError(f"{name}: expected one bound > 0 or {n} (one per input; inf for none), got {v.tolist()}")
    return v


def applied_input_states(K: LinearController) -> np.ndarray:
    """``L`` (n_states, n_outputs): the states of ``K`` that store its own last output.

    A state ``i`` whose update row equals output row ``j`` (``Ak[i] = Ck[j]``, ``Bk[i] = Dk[j]``)
    holds ``u_j`` of the previous sample; ``L[i, j] = 1`` for those.
    """
    L = np.zeros((K.n_states, K.n_outputs))
    scale = max(np.abs(K.Ck).max(initial=0.0), np.abs(K.Dk).max(initial=0.0), 1e-300)
    for j in range(K.n_outputs):
        d = np.abs(K.Ak - K.Ck[j]).max(axis=1) + np.abs(K.Bk - K.Dk[j]).max(axis=1)
        L[d <= 1e-12 * scale, j] = 1.0
    return L


@dataclass(eq=False)
class _BoundedState:
    x: np.ndarray
    prev: np.ndarray   # total input applied at the current sample
    k: int = 0


@dataclass(frozen=True, eq=False, init=False)
class BoundedController:
    """A :class:`~workbench.models.LinearController` whose output is clipped to the plant's bounds.

    Parameters
    ----------
    controller : LinearController
    u_max : float or array_like
        Bound of the total plant input ``|u + r1|`` per input (``inf``: none).
    du_max : float or array_like
        Bound of its rate per input, units per second (``inf``: none).
    antiwindup : bool
        Feed the clipped command into the states that hold the controller's last output
        (:func:`applied_input_states`); the integrators are left as they are.
    feedforward : ndarray, optional
        ``r1`` ``(n_samples, m)`` or ``(n_exp, n_samples, m)``; see :meth:`with_feedforward`.
    name : str, optional

    Examples
    --------
    >>> from workbench.controllers import pole_placement
    >>> from workbench.models import paper_model
    >>> K = BoundedController(pole_placement(paper_model(), 1e4, bandwidth_hz=150.0), 1e-5, antiwindup=True)
    >>> s = K.reset(1)
    >>> s, u = K.step(s, np.full((1, 6), 1e-4))
    >>> float(np.abs(u).max()) <= 1e-5
    True
    """

    # the fields ``dataclasses.replace`` passes back to ``__init__``
    controller: LinearController
    u_max: np.ndarray
    du_max: np.ndarray
    antiwindup: bool
    feedforward: np.ndarray | None
    name: str

    def __init__(self, controller: LinearController, u_max, du_max=float("inf"), *, antiwindup: bool = False,
                 feedforward=None, name: str | None = None):
        if not isinstance(controller, LinearController):
            raise ControllerError(f"controller: expected a LinearController, got {type(controller).__name__}")
        m = controller.n_outputs
        L = applied_input_states(controller) if antiwindup else None
        if L is not None and not L.any():
            raise ControllerError(f"controller: expected states that hold its last output for the anti-windup, "
                                  f"found none in {controller.name!r}")
        ff = None
        if feedforward is not None:
            ff = np.asarray(feedforward, float)
            ff = ff[None] if ff.ndim == 2 else ff
            if ff.ndim != 3 or ff.shape[2] != m:
                raise ControllerError(f"feedforward: expected shape (n_samples, {m}) or (n_exp, n_samples, {m}), "
                                      f"got {np.shape(feedforward)}")
        for key, value in dict(controller=controller, u_max=_per(u_max, m, "u_max"), du_max=_per(du_max, m, "du_max"),
                               antiwindup=bool(antiwindup), dt=controller.dt,
                               input_names=tuple(controller.input_names), output_names=tuple(controller.output_names),
                               name=name or f"{controller.name} ({'anti-windup' if antiwindup else 'clipped'})",
                               _L=L, feedforward=ff).items():
            object.__setattr__(self, key, value)

    def with_feedforward(self, r1) -> BoundedController:
        """The same clipping for a loop that adds ``r1`` at the plant input."""
        return BoundedController(self.controller, self.u_max, self.du_max, antiwindup=self.antiwindup,
                                 feedforward=r1, name=self.name)

    def _ff(self, k: int, n_batch: int) -> np.ndarray:
        if self.feedforward is None:
            return np.zeros((n_batch, len(self.output_names)))
        f = self.feedforward
        k = min(k, f.shape[1] - 1)
        return np.broadcast_to(f[:, k], (n_batch, f.shape[2]))

    def reset(self, n_batch: int = 1) -> _BoundedState:
        return _BoundedState(self.controller.reset(n_batch), self._ff(0, n_batch).copy())

    def step(self, state: _BoundedState, e: np.ndarray):
        K = self.controller
        e = np.asarray(e, float)
        raw = state.x @ K.Ck.T + e @ K.Dk.T
        x_next = state.x @ K.Ak.T + e @ K.Bk.T
        ff = self._ff(state.k + 1, e.shape[0])
        du = self.du_max * self.dt
        total = np.clip(raw + ff, state.prev - du, state.prev + du)
        total = np.clip(total, -self.u_max, self.u_max)
        u = total - ff
        if self._L is not None:
            x_next = x_next + (u - raw) @ self._L.T
        state.x, state.prev, state.k = x_next, total, state.k + 1
        return state, u


def aggressive_setpoint(model, fs: float, u_max, *, axis: int = 1, **options) -> Setpoint:
    """A scan whose acceleration feedforward reaches the force bound exactly.

    The acceleration is chosen so that the largest feedforward force (through the rigid-gain
    inverse of ``model``, on ``axis``) equals the smallest finite ``u_max`` (the sampled
    profile is scaled to it exactly, distance and velocity with it, within 1 %): during the
    acceleration plateau the feedforward leaves the feedback no headroom, so feedforward plus
    feedback exceed the bound whenever the feedback pushes the same way. Other options
    (default :data:`AGGRESSIVE_SCAN`) go to :func:`workbench.servo.scan_setpoint`.

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> sp = aggressive_setpoint(paper_model(), 1e4, 4e-5)
    >>> bool(abs(np.abs(feedforward(paper_model(), sp, 1)).max() / 4e-5 - 1) < 1e-6)
    True
    """
    um = np.atleast_1d(np.asarray(u_max, float))
    if not np.any(np.isfinite(um)) or np.any(um <= 0):
        raise ConfigError(f"u_max: expected finite bounds > 0, got {um.tolist()}")
    target = float(np.min(um[np.isfinite(um)]))
    opts = {**AGGRESSIVE_SCAN, **options}
    G0 = rigid_gain(model) if isinstance(model, ModalModel) else np.asarray(model, float)
    opts["acceleration"] = target / float(np.abs(np.linalg.pinv(G0)[:, axis]).max())
    sp = scan_setpoint(fs, **opts)
    c = target / float(np.abs(feedforward(G0, sp, axis)).max())   # the sampled profile is within 1 % of its
    limits = {k: (v * c if k in ("distance", "velocity", "acceleration") else v) for k, v in sp.limits.items()}
    return dataclasses.replace(sp, p=sp.p * c, v=sp.v * c, a=sp.a * c, limits=limits)  # limits: scale it exactly


class _Recorded:
    """Delegates to a controller and keeps the state of its last run (step times of an MPC)."""

    def __init__(self, inner, log: list):
        self.inner, self.log = inner, log
        self.dt, self.input_names, self.output_names = inner.dt, tuple(inner.input_names), tuple(inner.output_names)

    def with_feedforward(self, r1):
        f = getattr(self.inner, "with_feedforward", None)
        return _Recorded(f(r1) if callable(f) else self.inner, self.log)

    def reset(self, n_batch: int = 1):
        s = self.inner.reset(n_batch)
        self.log.append(s)
        return s

    def step(self, state, e):
        return self.inner.step(state, e)


@dataclass(frozen=True, eq=False)
class SaturatedScan:
    """One scan with bounded inputs.

    Attributes
    ----------
    scan : ScanResult
    u_max, du_max : ndarray
        The bounds (per input; ``du_max`` per second).
    saturated_fraction : float
        Fraction of the acceleration phases' samples in which some input is at a bound.
    max_u_ratio, max_rate_ratio : float
        ``max |u| / u_max`` and ``max |du| / (du_max dt)`` over the scan (1 at the bound).
    within_bounds : bool
        Both ratios <= 1 (+1e-9).
    stable : bool
        Finite and the servo error settled (its peak over the last 5 ms below 10 % of its
        overall peak).
    state : object
        The controller state after the run (an MPC's step times, solved QPs).
    """

    scan: ScanResult
    u_max: np.ndarray
    du_max: np.ndarray
    saturated_fraction: float
    max_u_ratio: float
    max_rate_ratio: float
    within_bounds: bool
    stable: bool
    state: object = field(default=None, repr=False)

    @property
    def msd(self) -> float:
        return self.scan.msd_max

    @property
    def ma(self) -> float:
        return self.scan.ma_max

    def to_dict(self) -> dict:
        return {"msd": float(self.msd), "ma": float(self.ma), "saturated_fraction": float(self.saturated_fraction),
                "stable": bool(self.stable), "within_bounds": bool(self.within_bounds),
                "max_u_ratio": float(self.max_u_ratio), "max_rate_ratio": float(self.max_rate_ratio)}


def saturated_scans(stage, controllers: dict, model, *, u_max, du_max=float("inf"), axis="y", rng=0,
                    setpoint=None, **setpoint_options) -> dict[str, SaturatedScan]:
    """Run one bounded scan per controller (:func:`workbench.servo.simulate_scan`).

    Parameters
    ----------
    stage : Stage
    controllers : dict
        Name -> controller: a :class:`BoundedController`, a
        :class:`~workbench.controllers.mpc.ModalMPC` or any controller with these bounds.
    model : ModalModel
        Design model of the feedforward.
    u_max, du_max : float or array_like
        The bounds every controller is checked against (``du_max`` per second).
    axis, rng, setpoint, **setpoint_options
        As for :func:`workbench.servo.simulate_scan`.

    Returns
    -------
    dict
        Name -> :class:`SaturatedScan`.
    """
    out = {}
    for name, K in controllers.items():
        m = len(K.output_names)
        um, dm = _per(u_max, m, "u_max"), _per(du_max, m, "du_max")
        sp = setpoint if setpoint is not None else scan_setpoint(1.0 / K.dt, **setpoint_options)
        log: list = []
        scan = simulate_scan(stage, _Recorded(K, log), model, axis=axis, setpoint=sp, rng=rng)
        u = scan.u
        du = np.diff(u, axis=0)
        tol = 1e-9
        at_u = np.abs(u) >= um * (1 - 1e-6)
        at_du = np.zeros_like(at_u)
        at_du[1:] = np.abs(du) >= dm * K.dt * (1 - 1e-6)
        acc = np.abs(sp.a) > 0
        sat = float(np.mean(np.any(at_u | at_du, axis=1)[acc])) if acc.any() else 0.0
        ru = float(np.max(np.abs(u) / um))
        rd = float(np.max(np.abs(du) / (dm * K.dt))) if du.size else 0.0
        e = scan.e
        tail = int(round(5e-3 / K.dt))
        finite = bool(np.all(np.isfinite(e)))
        peak = float(np.max(np.abs(e))) if finite else float("inf")
        stable = finite and float(np.max(np.abs(e[-tail:]))) <= 0.1 * peak
        out[name] = SaturatedScan(scan, um, dm, sat, ru, rd, ru <= 1 + tol and rd <= 1 + tol, stable,
                                  log[-1] if log else None)
    return out
