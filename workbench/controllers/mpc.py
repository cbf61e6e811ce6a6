"""Linear MPC on a modal model: modal weights, input / rate / soft output bounds, offset-free.

Prediction model (discrete, ``dt = 1/fs``)
------------------------------------------
The modal model's state space (``[q_i, q_i']`` per mode, a model input delay as past-input
states) is discretized by zero-order hold, ``x+ = Ad x + Bd w``, ``y = C x``. The loop's one
sample of computation delay makes the applied input a state. Offset-free tracking adds an
input disturbance ``d`` (constant in the prediction): the plant is driven by ``w = u_a + d``.
In the shifted input ``v = u + d`` the prediction is disturbance free,
``z = [x, w_a]``, ``z+ = A z + B v`` with ``w_a+ = v``, and the disturbance only moves the
bounds. The controller is fed ``e = y - r`` (the loop convention, ``docs/controller.md``):
the MPC regulates the servo error, a known feedforward ``r1`` (:meth:`ModalMPC.with_feedforward`)
only enters the bounds of the total plant input ``u + r1``.

Cost (scaled modal coordinates)
-------------------------------
``sum_i z_i'Q z_i + v_i'R v_i + dv_i'R_d dv_i`` plus the DARE's terminal cost ``z_N'P z_N``:

- rigid tracking error per axis: ``(s_k q_k)^4`` on the rigid coordinate ``q_k`` against the
  rigid acceleration cost ``|B_r u|^2 / w_b^4`` (``w_b = 2 pi bandwidth_hz``, ``s_k`` the
  axis's ``axis_bandwidth_scale``): an axis alone is the LQR of a double integrator whose
  poles lie at ``s_k w_b``;
- flexible-mode energy per mode ``i``: ``flexible_weight_i |c_q,i|^2 (q_i^2 + q_i'^2 / w_i^2)``
  (the mode's amplitude at the outputs; "damp the 918 Hz mode" is this weight);
- input rate: ``input_rate_weight |B_r dv|^2 / (w_b^4 (w_b dt)^2)``.

Observer
--------
A current estimator of ``[x, d]`` (Kalman gain, steady state): acceleration noise on the rigid
coordinates and on the flexible modes (``observer_flexible_noise``, relative) and on ``d``,
set by ``observer_ratio`` times the bandwidth, unit measurement noise.

Constrained and unconstrained
-----------------------------
At every sample the first move is ``u = -K z - d`` plus the constrained correction of
:mod:`workbench.controllers.mpc_qp` (condensed in the perturbation of the LQR law, identity
Hessian). While no bound is active the correction is zero: the MPC *is* the LTI controller
``Ak, Bk, Ck, Dk`` (observer + LQR), its unconstrained linear equivalent, which this class
also is (a :class:`~workbench.models.LinearController`: loop metrics, files, python-control).
Its :meth:`~ModalMPC.step` is the constrained law (the :class:`~workbench.models.Controller`
protocol); when the LQR prediction already respects every bound the QP is skipped.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.linalg

from .._checks import integer, real_number
from ..errors import ControllerError
from ..models import LinearController, ModalModel
from .mpc_qp import Bounds, CondensedOSQP, CondensedQP, make_solver
from .qp_native import NativeSolver, have_native

__all__ = ["MPCWeights", "MPCDesign", "ModalMPC", "MPCState", "mpc_design", "modal_mpc", "load_mpc"]


#: The QP solvers of :class:`MPCWeights` (``solver``).
SOLVERS = ("auto", "native", "osqp", "daqp")


@functools.lru_cache(maxsize=1)
def _warn_no_native() -> None:
    warnings.warn("solver: 'auto' found no C compiler (or the native QP solver did not compile); the MPC uses "
                  "OSQP with the exact active-set step", RuntimeWarning, stacklevel=4)


def _number(value, name: str, *, low: float | None = None, positive: bool = False, allow_inf: bool = False) -> float:
    if positive:
        return real_number(value, name, ControllerError, low=0.0, strict=True, allow_inf=allow_inf)
    return real_number(value, name, ControllerError, low=low, allow_inf=allow_inf)


def _values(value, name: str, **kw) -> float | tuple[float, ...]:
    if not isinstance(value, (str, bytes)) and hasattr(value, "__iter__"):
        out = tuple(_number(v, name, **kw) for v in np.asarray(value, dtype=object).reshape(-1))
        if not out:
            raise ControllerError(f"{name}: expected one value or one per channel, got []")
        return out
    return _number(value, name, **kw)


def _per(value, n: int, name: str) -> np.ndarray:
    v = np.atleast_1d(np.asarray(value, float))
    if v.size == 1:
        return np.full(n, v[0])
    if v.shape != (n,):
        raise ControllerError(f"{name}: expected one value or {n}, got {v.tolist()}")
    return v


@dataclass(frozen=True, kw_only=True)
class MPCWeights:
    """Weights, bounds and solver settings of a modal MPC (the targets of :func:`mpc_design`).

    Attributes
    ----------
    bandwidth_hz : float
        Rigid weighting (Hz): position against rigid acceleration cost so that an axis alone
        has its LQR poles at this natural frequency (damping 0.71). Default 220.
    axis_bandwidth_scale : tuple of float or None
        Per rigid axis factor (> 0) on ``bandwidth_hz``, one per rigid mode. Default None (ones).
    rigid_velocity_weight : float
        Extra weight (>= 0) on the rigid velocities, relative (more rigid damping). Default 0.
    flexible_weight : float or tuple of float
        Energy weight (>= 0) of each flexible mode relative to the rigid tracking error, one
        value or one per flexible mode. Default 1.
    input_rate_weight : float
        Weight (>= 0) of the input increments, relative. Default 0.
    observer_ratio : float
        Observer bandwidth as a multiple of ``bandwidth_hz`` (> 0). Default 4.
    observer_flexible_noise : float or tuple of float
        Process noise (> 0) of each flexible mode in the observer, relative to the rigid one:
        larger means broader (more damped) modal filters. Default 1.
    observer_disturbance_noise : float
        Process noise (> 0) of the input disturbance states, relative. Default 1.
    horizon : int
        Prediction horizon in samples (>= 1). Default 20.
    u_max : float or tuple of float
        Bound of the total plant input ``|u + r1|`` per input (> 0; ``inf``: none). Default inf.
    du_max : float or tuple of float
        Bound of its rate ``|(u + r1)[k+1] - (u + r1)[k]| / dt`` per input, units per second
        (> 0; ``inf``: none). Default inf.
    y_max : float or tuple of float
        Soft bound of the servo error ``|e|`` per output (> 0; ``inf``: none), with one slack
        per bounded output. Default inf.
    slack_weight : float
        Weight (> 0) of the output bounds' slacks (quadratic and linear, scaled). Default 1e3.
    solver : {"auto", "native", "osqp", "daqp"}
        ``"native"``: the dual active-set solver of the exported MPC in C
        (:mod:`~workbench.controllers.qp_native`, compiled once with the system compiler;
        no soft output bounds); ``"osqp"``: OSQP, then the exact active-set step; ``"daqp"``:
        the exact reference (optional package). ``"auto"``: native when a C compiler is found
        and no output bound is soft, else osqp (with a warning when the compiler is missing).
        Default ``"auto"``.
    eps : float
        OSQP's absolute and relative tolerance (> 0) before the exact active-set step. Default 1e-3.

    Examples
    --------
    >>> t = MPCWeights(flexible_weight=[300.0, 30.0], u_max=2e-5)
    >>> t.horizon, t.flexible_weight
    (20, (300.0, 30.0))
    >>> MPCWeights(horizon=0)
    Traceback (most recent call last):
    ...
    workbench.errors.ControllerError: horizon: expected an integer >= 1, got 0
    """

    bandwidth_hz: float = 220.0
    axis_bandwidth_scale: tuple[float, ...] | None = None
    rigid_velocity_weight: float = 0.0
    flexible_weight: float | tuple[float, ...] = 1.0
    input_rate_weight: float = 0.0
    observer_ratio: float = 4.0
    observer_flexible_noise: float | tuple[float, ...] = 1.0
    observer_disturbance_noise: float = 1.0
    horizon: int = 20
    u_max: float | tuple[float, ...] = float("inf")
    du_max: float | tuple[float, ...] = float("inf")
    y_max: float | tuple[float, ...] = float("inf")
    slack_weight: float = 1e3
    solver: Literal["auto", "native", "osqp", "daqp"] = "auto"
    eps: float = 1e-3

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        for name in ("bandwidth_hz", "observer_ratio", "observer_disturbance_noise", "slack_weight", "eps"):
            put(name, _number(getattr(self, name), name, positive=True))
        for name in ("rigid_velocity_weight", "input_rate_weight"):
            put(name, _number(getattr(self, name), name, low=0.0))
        put("flexible_weight", _values(self.flexible_weight, "flexible_weight", low=0.0))
        put("observer_flexible_noise", _values(self.observer_flexible_noise, "observer_flexible_noise", positive=True))
        for name in ("u_max", "du_max", "y_max"):
            put(name, _values(getattr(self, name), name, positive=True, allow_inf=True))
        if self.axis_bandwidth_scale is not None:
            v = _values(self.axis_bandwidth_scale, "axis_bandwidth_scale", positive=True)
            put("axis_bandwidth_scale", v if isinstance(v, tuple) else (v,))
        put("horizon", integer(self.horizon, "horizon", ControllerError, low=1))
        if self.solver not in SOLVERS:
            raise ControllerError(f"solver: expected one of {', '.join(map(repr, SOLVERS))}, got {self.solver!r}")

    @classmethod
    def fields(cls) -> tuple[str, ...]:
        """The names of the targets, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))


def _resolve(targets, overrides: dict) -> MPCWeights:
    if isinstance(targets, MPCWeights):
        base = {k: getattr(targets, k) for k in MPCWeights.fields()}
    elif targets is None or isinstance(targets, dict):
        base = dict(targets or {})
    else:
        raise ControllerError(f"targets: expected MPCWeights or a dict, got {type(targets).__name__}")
    merged = {**base, **overrides}
    unknown = sorted(set(merged) - set(MPCWeights.fields()))
    if unknown:
        raise ControllerError(f"{unknown[0]}: not an MPC target; expected one of {', '.join(MPCWeights.fields())}")
    return MPCWeights(**merged)


@dataclass(frozen=True, eq=False)
class MPCDesign:
    """The pieces of an MPC design (prediction model, cost, LQR, observer).

    Attributes
    ----------
    dt : float
    Ad, Bd, C : ndarray
        The discrete modal model ``x+ = Ad x + Bd w``, ``y = C x``.
    A, B : ndarray
        Prediction ``z+ = A z + B v``, ``z = [x, w_a]``.
    Q, R, S : ndarray
        Stage cost ``z'Qz + 2 z'S v + v'R v``.
    P, K : ndarray
        DARE solution (terminal cost) and LQR gain (``v = -K z`` unconstrained).
    W : ndarray
        ``R + B'P B``, the Hessian block of the condensed QP before scaling.
    M : ndarray
        Current-estimator gain of ``[x, d]`` (``(n + m, l)``).
    Ao, Co : ndarray
        The observer's model of ``[x, d]``.
    model : ModalModel
    targets : MPCWeights
    u_scale : ndarray
        Input magnitude the QP is scaled by.
    """

    dt: float
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    P: np.ndarray
    K: np.ndarray
    W: np.ndarray
    M: np.ndarray
    Ao: np.ndarray
    Co: np.ndarray
    model: ModalModel
    targets: MPCWeights
    u_scale: np.ndarray

    @property
    def n_states(self) -> int:
        return self.Ad.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.Bd.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    def feedback_poles(self) -> np.ndarray:
        """``eig(A - B K)``."""
        return np.linalg.eigvals(self.A - self.B @ self.K)

    def observer_poles(self) -> np.ndarray:
        """``eig(Ao - Ao M Co)``."""
        return np.linalg.eigvals(self.Ao - self.Ao @ self.M @ self.Co)


def _balanced_dare(A, B, Q, R, S=None):
    """DARE in diagonally scaled coordinates (modal states span orders of magnitude)."""
    n, m = B.shape
    H = np.zeros((n + m, n + m))
    H[:n, :n], H[:n, n:] = A, B
    _, (sc, _) = scipy.linalg.matrix_balance(H, permute=False, separate=True)
    t = sc[:n] / np.mean(sc[n:])
    Ti = 1.0 / t
    As, Bs = A * Ti[:, None] * t[None, :], B * Ti[:, None]
    Qs = Q * t[:, None] * t[None, :]
    Ss = None if S is None else S * t[:, None]
    Ps = scipy.linalg.solve_discrete_are(As, Bs, Qs, R, s=Ss)
    return Ps * Ti[:, None] * Ti[None, :]


def _check_model(model, fs) -> None:
    if not isinstance(model, ModalModel):
        raise ControllerError(f"model: expected a ModalModel, got {type(model).__name__}")
    if isinstance(fs, (bool, np.bool_)) or not isinstance(fs, (int, float, np.integer, np.floating)) or not fs > 0:
        raise ControllerError(f"fs: expected a sample rate > 0 Hz, got {fs!r}")
    if model.integrating().size == 0:
        raise ControllerError("model: expected rigid-body modes, found none")
    if model.indices("real").size:
        raise ControllerError("model: expected rigid and flexible modes only, got real (overdamped) modes")
    if np.any(model.D):
        raise ControllerError("model: expected a strictly proper model (D = 0)")
    if model.integrating().size != model.n_inputs:
        raise ControllerError(f"model: expected as many rigid modes as inputs ({model.n_inputs}), "
                              f"got {model.integrating().size}")


def mpc_design(model: ModalModel, fs: float, targets: MPCWeights | dict | None = None, **kwargs) -> MPCDesign:
    """Prediction model, cost, LQR and observer of the modal MPC (module docstring).

    Parameters
    ----------
    model : ModalModel
        Design model (rigid modes, one per input, and flexible modes; ``D = 0``).
    fs : float
        Controller rate in Hz.
    targets : MPCWeights or dict, optional
    **kwargs
        Fields of :class:`MPCWeights`, overriding ``targets``.

    Returns
    -------
    MPCDesign

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> d = mpc_design(paper_model(), 1e4)
    >>> d.A.shape, d.K.shape, d.M.shape
    ((22, 22), (6, 22), (22, 6))
    """
    t = _resolve(targets, kwargs)
    _check_model(model, fs)
    dt = 1.0 / float(fs)
    P_ = model.to_statespace().c2d(dt)
    Ad, Bd, C = P_.A, P_.B, P_.C
    n, m = Bd.shape
    l = C.shape[0]
    rig, fl = model.integrating(), model.indices("flexible")
    Br = model.b[rig]
    wb = 2 * np.pi * t.bandwidth_hz
    if not t.bandwidth_hz < fs / 8:
        raise ControllerError(f"bandwidth_hz: expected 0 < bandwidth < fs/8 = {fs / 8:g} Hz, got {t.bandwidth_hz}")
    scale = np.ones(rig.size) if t.axis_bandwidth_scale is None else np.asarray(t.axis_bandwidth_scale)
    if scale.size != rig.size:
        raise ControllerError(f"axis_bandwidth_scale: expected {rig.size} factors (one per rigid axis), "
                              f"got {list(scale)}")
    fw = _per(t.flexible_weight, fl.size, "flexible_weight")
    fn = _per(t.observer_flexible_noise, fl.size, "observer_flexible_noise")
    Nz = n + m
    Pa = P_.with_computation_delay()   # state [x, u_a]
    A, B = Pa.A, Pa.B
    Q = np.zeros((Nz, Nz))
    for k, i in enumerate(rig):
        Q[2 * i, 2 * i] = scale[k] ** 4
        Q[2 * i + 1, 2 * i + 1] = t.rigid_velocity_weight * scale[k] ** 2 / wb ** 2
    for j, i in enumerate(fl):
        g = float(np.sum(model.c_q[:, i] ** 2))
        Q[2 * i, 2 * i] += fw[j] * g
        Q[2 * i + 1, 2 * i + 1] += fw[j] * g / model.omega[i] ** 2
    R0 = Br.T @ Br / wb ** 4
    Rd = t.input_rate_weight * R0 / (wb * dt) ** 2
    Q[n:, n:] += Rd
    S = np.zeros((Nz, m))
    S[n:] = -Rd
    R = R0 + Rd
    P = _balanced_dare(A, B, Q, R, S)
    W = R + B.T @ P @ B
    W = 0.5 * (W + W.T)
    K = np.linalg.solve(W, B.T @ P @ A + S.T)
    # observer of [x, d]
    Ao = np.zeros((n + m, n + m))
    Ao[:n, :n], Ao[:n, n:], Ao[n:, n:] = Ad, Bd, np.eye(m)
    Co = np.hstack([C, np.zeros((l, m))])
    wo = t.observer_ratio * wb
    acc = (wo ** 2 * dt) ** 2
    Wn = np.zeros((n + m, n + m))
    for i in rig:
        Wn[2 * i + 1, 2 * i + 1] = acc
    for j, i in enumerate(fl):
        Wn[2 * i + 1, 2 * i + 1] = fn[j] * acc / float(np.sum(model.c_q[:, i] ** 2))
    Bri = np.linalg.inv(Br)
    Wn[n:, n:] = t.observer_disturbance_noise * acc * (Bri @ Bri.T)
    Pe = _balanced_dare(Ao.T, Co.T, Wn, np.eye(l))
    M = Pe @ Co.T @ np.linalg.inv(Co @ Pe @ Co.T + np.eye(l))
    u_max = _per(t.u_max, m, "u_max")
    ff_scale = np.abs(Bri).max(axis=1) * wb ** 2 * 1e-6    # the force of 1 um at the bandwidth
    u_scale = np.where(np.isfinite(u_max), u_max, ff_scale)
    return MPCDesign(dt=dt, Ad=Ad, Bd=Bd, C=C, A=A, B=B, Q=Q, R=R, S=S, P=P, K=K, W=W, M=M, Ao=Ao, Co=Co,
                     model=model, targets=t, u_scale=u_scale)


def _linear_equivalent(d: MPCDesign):
    """``Ak, Bk, Ck, Dk`` of observer + LQR, state ``[xhat(k|k-1), dhat(k|k-1), u_a]``, input ``e``."""
    n, m = d.n_states, d.n_inputs
    Mx, Md = d.M[:n], d.M[n:]
    Kx, Kw = d.K[:, :n], d.K[:, n:]
    I = np.eye
    Xc = np.hstack([I(n) - Mx @ d.C, np.zeros((n, 2 * m))])   # xhat(k|k) = Xc xk + Mx e
    Dc = np.hstack([-Md @ d.C, I(m), np.zeros((m, m))])       # dhat(k|k) = Dc xk + Md e
    Ua = np.hstack([np.zeros((m, n + m)), I(m)])
    Ck = -Kx @ Xc - Kw @ (Ua + Dc) - Dc
    Dk = -Kx @ Mx - Kw @ Md - Md
    Ak = np.vstack([d.Ad @ Xc + d.Bd @ (Ua + Dc), Dc, Ck])
    Bk = np.vstack([d.Ad @ Mx + d.Bd @ Md, Md, Dk])
    return Ak, Bk, Ck, Dk


@dataclass(eq=False)
class MPCState:
    """The memory of ``n_batch`` parallel MPC loops (what :meth:`ModalMPC.reset` makes).

    Attributes
    ----------
    x : ndarray (n_batch, n_states)
        Controller state ``[xhat(k|k-1), dhat(k|k-1), u_a]`` (as the linear equivalent's).
    k : int
        Samples done.
    solvers : list
        One QP solver per loop (factorization and warm start kept).
    warm : list of ndarray or None
        The shifted previous solution per loop.
    times : list of float
        Wall time of every :meth:`ModalMPC.step` per loop, seconds.
    qp_solved : int
        Loop-samples in which a bound was active (the QP was solved).
    iterations : list of int
        Solver iterations of each solved QP.
    uncertified : int
        Solved QPs whose OSQP solution did not pass the exactness check.
    failed : int
        QPs without a solution (then the LQR move clipped to the first step's bounds is applied).
    """

    x: np.ndarray
    k: int = 0
    solvers: list = field(default_factory=list)
    warm: list = field(default_factory=list)
    times: list = field(default_factory=list)
    qp_solved: int = 0
    iterations: list = field(default_factory=list)
    uncertified: int = 0
    failed: int = 0


@dataclass(frozen=True, eq=False, init=False)
class ModalMPC(LinearController):
    """A constrained modal MPC that is also its unconstrained linear equivalent.

    As a :class:`~workbench.models.LinearController` (``Ak, Bk, Ck, Dk``) it is the observer
    plus LQR the MPC equals while no bound is active (loop metrics, files, python-control);
    :meth:`reset` / :meth:`step` run the constrained law (the
    :class:`~workbench.models.Controller` protocol). Build it with :func:`modal_mpc`.

    Parameters
    ----------
    design : MPCDesign
    feedforward : ndarray, optional
        The force ``r1`` added at the plant input, ``(n_samples, m)`` or
        ``(n_exp, n_samples, m)``: the bounds hold for the total ``u + r1``.
    name : str, optional

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> mpc = modal_mpc(paper_model(), 1e4, u_max=1e-4)
    >>> s = mpc.reset(1)
    >>> s, u = mpc.step(s, np.full((1, 6), 1e-5))      # a 10 um error on every axis
    >>> bool(np.all(np.abs(u) <= 1e-4 + 1e-12)), mpc.n_states
    (True, 28)
    """

    # ``dataclasses.replace`` passes ``design``, ``feedforward`` and ``name``; the linear equivalent follows.
    design: MPCDesign
    feedforward: np.ndarray | None = None
    A: np.ndarray = field(init=False)
    B: np.ndarray = field(init=False)
    C: np.ndarray = field(init=False)
    D: np.ndarray = field(init=False)
    dt: float = field(init=False)
    input_delay: np.ndarray = field(init=False)
    input_names: tuple[str, ...] = field(init=False)
    output_names: tuple[str, ...] = field(init=False)

    def __init__(self, design: MPCDesign, feedforward=None, name: str | None = None):
        Ak, Bk, Ck, Dk = _linear_equivalent(design)
        model, t = design.model, design.targets
        super().__init__(Ak, Bk, Ck, Dk, design.dt, model.output_names, model.input_names,
                         name=name or f"mpc {t.bandwidth_hz:g} Hz N={t.horizon}")
        m, l = design.n_inputs, design.n_outputs
        put = object.__setattr__
        put(self, "design", design)
        put(self, "targets", t)
        put(self, "u_max", _per(t.u_max, m, "u_max"))
        put(self, "du_max", _per(t.du_max, m, "du_max"))
        y_max = _per(t.y_max, l, "y_max")
        put(self, "y_max", y_max)
        soft = np.nonzero(np.isfinite(y_max))[0]
        put(self, "_soft", soft)
        Cs = np.hstack([design.C, np.zeros((l, m))])[soft] if soft.size else None
        rate = bool(np.any(np.isfinite(self.du_max)))
        put(self, "qp", CondensedQP(design.A, design.B, design.K, design.W, t.horizon, design.u_scale, rate=rate,
                                    C_soft=Cs, y_scale=y_max[soft] if soft.size else None,
                                    slack_weight=t.slack_weight))
        put(self, "_bounded", bool(np.any(np.isfinite(self.u_max)) or np.any(np.isfinite(self.du_max)) or soft.size))
        put(self, "feedforward", None if feedforward is None else self._schedule(feedforward))
        # the schedule padded by the horizon (last value held) and its increments, for bounds()
        N = t.horizon
        if self.feedforward is None:
            pad = np.zeros((1, N + 2, m))
        else:
            f = self.feedforward
            pad = np.concatenate([f, np.repeat(f[:, -1:], N + 1, axis=1)], axis=1)
        put(self, "_ff_pad", pad)
        put(self, "_dff_pad", np.diff(pad, axis=1))
        put(self, "_fast", self._step_data() if not soft.size else None)

    def _step_data(self) -> dict[str, Any]:
        """What :meth:`step` reads per sample, formed once: the estimator's gains stacked, the LQR
        move and the QP's bound offsets as one matrix, the bounds and the feedforward scaled by
        the rows' scale (the rows of step ``i`` and input ``j`` are scaled by ``u_scale_j``)."""
        d, qp, N = self.design, self.qp, self.targets.horizon
        m, nv = self.n_outputs, N * self.n_outputs
        iu = 1.0 / qp.u_scale
        a = np.tile(self.u_max * iu, N)
        if qp.rate:
            a = np.concatenate([a, np.tile(self.du_max * self.dt * iu, N)])
        return {"KF": np.ascontiguousarray(np.vstack([-d.K, qp._Fs[:qp.n_rows_hard]])),
                "AB": np.ascontiguousarray(np.hstack([d.Ad, d.Bd])), "iu": iu, "a": a,
                "ff": self._ff_pad * iu, "dff": -self._dff_pad * iu, "s": np.zeros(a.size), "lo": np.zeros(a.size),
                "hi": np.zeros(a.size), "nv": nv, "m": m}

    def _schedule(self, r1) -> np.ndarray:
        a = np.asarray(r1, float)
        if a.ndim == 2:
            a = a[None]
        if a.ndim != 3 or a.shape[2] != self.n_outputs or not np.all(np.isfinite(a)):
            raise ControllerError(f"feedforward: expected finite values of shape (n_samples, {self.n_outputs}) or "
                                  f"(n_exp, n_samples, {self.n_outputs}), got {np.shape(r1)}")
        return a

    @property
    def bounded(self) -> bool:
        """``True`` when any bound is finite (else the MPC is its linear equivalent)."""
        return self._bounded

    def with_feedforward(self, r1) -> ModalMPC:
        """The same MPC knowing the force ``r1`` that the loop adds at the plant input."""
        return ModalMPC(self.design, r1, self.name)

    def with_solver(self, solver: str, eps: float | None = None) -> ModalMPC:
        """The same MPC with another QP solver (:data:`SOLVERS`: ``"native"``, ``"osqp"``, the exact
        ``"daqp"`` or ``"auto"``) or OSQP tolerance."""
        kw = {"solver": solver} if eps is None else {"solver": solver, "eps": eps}
        d = dataclasses.replace(self.design, targets=dataclasses.replace(self.targets, **kw))
        out = ModalMPC(d, None, self.name)
        object.__setattr__(out, "feedforward", self.feedforward)
        return out

    @property
    def solver(self) -> str:
        """The QP solver the steps run: ``"native"``, ``"osqp"`` or ``"daqp"`` (``"auto"`` resolved)."""
        name = self.targets.solver
        if name == "auto":
            if self.qp.n_soft:
                return "osqp"
            if not have_native():
                _warn_no_native()
                return "osqp"
            return "native"
        return name

    def _new_solver(self):
        name = self.solver
        if name == "native":
            return NativeSolver(self.qp)
        if name == "osqp":
            return CondensedOSQP(self.qp, eps=self.targets.eps)
        return make_solver("daqp", self.qp.qp)

    # -- the Controller protocol -------------------------------------------------------------
    def reset(self, n_batch: int = 1) -> MPCState:
        """Zero state of ``n_batch`` parallel loops; each loop's QP solver is set up (factorized) here, once."""
        solvers = [self._new_solver() if self.bounded else None for _ in range(n_batch)]
        return MPCState(x=np.zeros((n_batch, self.n_states)), solvers=solvers, warm=[None] * n_batch)

    def initial_state(self, n_batch: int = 1) -> MPCState:
        return self.reset(n_batch)

    def bounds(self, b: int, k: int, d_hat: np.ndarray) -> Bounds:
        """The bounds on the shifted inputs ``v`` of the QP at sample ``k`` of loop ``b`` (the
        feedforward at samples ``k + 1 .. k + N``, its last value held beyond the schedule)."""
        N = self.targets.horizon
        pad = self._ff_pad[min(b, self._ff_pad.shape[0] - 1)]
        k = min(k, pad.shape[0] - N - 1)
        fut = pad[k + 1:k + N + 1]
        dff = self._dff_pad[min(b, self._dff_pad.shape[0] - 1)][k:k + N]
        du = self.du_max * self.dt
        shift = d_hat - fut
        return Bounds(v_lo=shift - self.u_max, v_hi=shift + self.u_max, dv_lo=-du - dff, dv_hi=du - dff)

    def problem(self, state: MPCState, e: np.ndarray, b: int = 0):
        """The QP data of loop ``b`` at this sample: ``(z0, d_hat, l, u)`` (no state change)."""
        n, m = self.design.n_states, self.n_outputs
        xk = state.x[b]
        M, C = self.design.M, self.design.C
        nu = e - C @ xk[:n]
        xc = xk[:n] + M[:n] @ nu
        dc = xk[n:n + m] + M[n:] @ nu
        z0 = np.concatenate([xc, xk[n + m:] + dc])
        if not self.bounded:
            return z0, dc, None, None
        ys = self.y_max[self._soft]
        l, u = self.qp.vectors(z0, self.bounds(b, state.k, dc), -ys, ys)
        return z0, dc, l, u

    def step(self, state: MPCState, e: np.ndarray) -> tuple[MPCState, np.ndarray]:
        """One constrained sample for every loop: ``e`` ``(n_batch, l)`` -> ``u`` ``(n_batch, m)``."""
        e = np.asarray(e, float).reshape(state.x.shape[0], -1)
        n, m = self.design.n_states, self.n_outputs
        U = np.empty((e.shape[0], m))
        fast = self._fast
        if fast is None:
            for b in range(e.shape[0]):
                t0 = time.perf_counter()
                U[b] = self._step_general(state, e[b], b)
                state.times.append(time.perf_counter() - t0)
            state.k += 1
            return state, U
        # the same law as _step_general without soft bounds, on preformed matrices (what the C export runs)
        C, M, KF, AB, qp = self.design.C, self.design.M, fast["KF"], fast["AB"], self.qp
        nv, N, k = fast["nv"], self.targets.horizon, state.k
        sbuf, lo, hi, a = fast["s"], fast["lo"], fast["hi"], fast["a"]
        rate = qp.rate
        for b in range(e.shape[0]):
            t0 = time.perf_counter()
            xk = state.x[b]
            zd = xk[:n + m] + M @ (e[b] - C @ xk[:n])         # [x(k|k), d(k|k)]: the current estimator
            dc = zd[n:]
            z0 = zd.copy()
            z0[n:] += xk[n + m:]                              # z0 = [x, u_a + d]
            vo = KF @ z0                                      # [-K z0, the bound offsets F z0]
            v0 = vo[:m]
            if self.bounded:
                bi = min(b, self._ff_pad.shape[0] - 1)
                kk = min(k, self._ff_pad.shape[1] - N - 1)
                np.subtract(dc * fast["iu"], fast["ff"][bi, kk + 1:kk + N + 1], out=sbuf[:nv].reshape(N, m))
                if rate:
                    sbuf[nv:] = fast["dff"][bi, kk:kk + N].reshape(-1)
                np.subtract(sbuf, vo[m:], out=sbuf)
                np.subtract(sbuf, a, out=lo)
                np.add(sbuf, a, out=hi)
                if lo.max() > 1e-12 or hi.min() < -1e-12:
                    v0 = self._solve(state, b, lo, hi, z0, dc, v0)
                else:
                    state.warm[b] = None
            uk = v0 - dc
            np.matmul(AB, z0, out=xk[:n])
            xk[n:n + m] = dc
            xk[n + m:] = uk
            U[b] = uk
            state.times.append(time.perf_counter() - t0)
        state.k += 1
        return state, U

    def _solve(self, state: MPCState, b: int, l, u, z0, dc, v0) -> np.ndarray:
        """The first move ``v_0`` with the QP of loop ``b`` (a bound is active)."""
        n = self.design.n_states
        if state.solvers[b] is None:
            state.solvers[b] = self._new_solver()
        sol = state.solvers[b]
        state.qp_solved += 1
        try:
            x = sol.solve(l, u, warm=state.warm[b], z0=z0)
        except ControllerError:   # no solution (e.g. bounds that contradict): the LQR move, clipped
            state.failed += 1
            state.warm[b] = None
            bnd = self.bounds(b, state.k, dc)
            lo = np.maximum(bnd.v_lo[0], bnd.dv_lo[0] + z0[n:])
            hi = np.minimum(bnd.v_hi[0], bnd.dv_hi[0] + z0[n:])
            return np.clip(v0, np.minimum(lo, hi), hi)
        state.warm[b] = self.qp.shift(x)
        state.iterations.append(sol.iterations)
        state.uncertified += not getattr(sol, "certified", True)
        return self.qp.first_move(x, z0)

    def _step_general(self, state: MPCState, e: np.ndarray, b: int) -> np.ndarray:
        """One sample of loop ``b`` through :meth:`problem` (any bounds, soft output bounds included)."""
        n = self.design.n_states
        z0, dc, l, u = self.problem(state, e, b)
        v0 = -self.design.K @ z0
        if l is not None and not (np.all(l <= 1e-12) and np.all(u >= -1e-12)):
            v0 = self._solve(state, b, l, u, z0, dc, v0)
        else:
            state.warm[b] = None
        uk = v0 - dc
        state.x[b] = np.concatenate([self.design.Ad @ z0[:n] + self.design.Bd @ z0[n:], dc, uk])
        return uk

    def first_move(self, state: MPCState, e: np.ndarray, b: int = 0, solver=None) -> np.ndarray:
        """The first move at this sample solved by ``solver`` (a fresh exact solve by default),
        without changing ``state``: what the benchmark and the agreement test compare."""
        z0, dc, l, u = self.problem(state, np.asarray(e, float).reshape(-1), b)
        if l is None or (np.all(l <= 1e-12) and np.all(u >= -1e-12)):
            return -self.design.K @ z0 - dc
        solver = solver or make_solver("daqp", self.qp.qp)
        x = solver.solve(l, u, z0=z0)
        return self.qp.first_move(x, z0) - dc

    def file_arrays(self) -> dict[str, np.ndarray]:
        """The MPC's own data for the controller file (beside ``Ak .. Dk``): its targets
        (weights, bounds, horizon, solver) as JSON, the modal design model and the prediction
        model, cost, LQR and observer matrices (:class:`MPCDesign`)."""
        d, m = self.design, self.design.model
        out = {"mpc_targets": np.array(json.dumps(self.info())), "mpc_model_kinds": np.array(m.kinds, dtype=str),
               "mpc_model_mode_names": np.array(m.mode_names, dtype=str)}
        for k in ("omega", "zeta", "b", "c_q", "c_v", "input_delay"):
            out[f"mpc_model_{k}"] = np.asarray(getattr(m, k), float)
        for k in ("Ad", "Bd", "C", "A", "B", "Q", "R", "S", "P", "K", "W", "M"):
            out[f"mpc_{k}"] = np.asarray(getattr(d, k), float)
        return out

    def info(self) -> dict[str, Any]:
        """The MPC's own data as plain values (weights, bounds, horizon, solver)."""
        t = self.targets
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in
                ((f, getattr(t, f)) for f in MPCWeights.fields())}


def modal_mpc(model: ModalModel, fs: float, targets: MPCWeights | dict | None = None, **kwargs) -> ModalMPC:
    """The modal MPC for ``model`` at ``fs`` (see :func:`mpc_design` for the arguments).

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> K = modal_mpc(paper_model(), 1e4, horizon=10)
    >>> K.n_inputs, K.n_outputs, K.bounded
    (6, 6, False)
    """
    return ModalMPC(mpc_design(model, fs, targets, **kwargs))


def load_mpc(path: str | os.PathLike) -> ModalMPC:
    """The MPC stored in a controller file (:func:`~workbench.controllers.files.save_controller`
    of a :class:`ModalMPC`): designed again from the stored model and targets and checked
    against the stored ``Ak .. Dk``. Plain linear tools read the same file with
    :func:`~workbench.controllers.files.load_controller` (the unconstrained equivalent).
    """
    from ..io import load_npz
    from .files import SCHEMA

    data = load_npz(path, schema=SCHEMA, error=ControllerError, what="controller file").arrays
    if "mpc_targets" not in data:
        raise ControllerError(f"{path}: expected the arrays of an MPC (mpc_targets, mpc_model_*), got a plain "
                              "linear controller (load it with load_controller)")
    g = {k[len("mpc_model_"):]: data[k] for k in data if k.startswith("mpc_model_")}
    model = ModalModel(g["omega"], g["zeta"], g["b"], g["c_q"], g["c_v"], input_delay=g["input_delay"],
                       kinds=[str(x) for x in g["kinds"]], input_names=[str(x) for x in data["output_names"]],
                       output_names=[str(x) for x in data["input_names"]],
                       mode_names=[str(x) for x in g["mode_names"]])
    targets = json.loads(str(data["mpc_targets"]))
    mpc = ModalMPC(mpc_design(model, 1.0 / float(data["dt"]), **targets), name=str(data["name"]))
    if not np.allclose(mpc.Ak, data["Ak"], rtol=1e-8, atol=1e-12 * np.abs(data["Ak"]).max()):
        raise ControllerError(f"{path}: the MPC designed from the stored model and targets does not reproduce "
                              "the stored Ak (the file was changed or written by another version)")
    return mpc
