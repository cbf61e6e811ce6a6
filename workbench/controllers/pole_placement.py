"""Pole-placement modal controller: modal state feedback plus a modal observer.

Design model (discrete, ``dt = 1/fs``)
--------------------------------------
The modal model's state space (``ModalModel.to_statespace``: ``[q_i, q_i']`` per mode) is
discretized by zero-order hold, ``x+ = Ad x + Bd u_a``, ``y = C x``; a model input delay
(also fractional) adds the past applied inputs ``s`` as known states
(:meth:`workbench.models.StateSpaceModel.c2d`). The loop convention
puts one sample of computation delay between the controller and the plant, so the applied
input is a state, ``u_a+ = u``. Integral action on the rigid axes adds
``xi+ = xi + dt * E y`` where ``E`` maps the measured outputs onto the rigid-body
coordinates (``E = (C_r)^+``, the identity for the paper's unit output columns). The design
model has the state ``z = [x, u_a, xi]`` and the input ``u`` (the command computed now).

State feedback ``u = -F z`` places, for every rigid axis, a pair at the target bandwidth
(damping ``rigid_damping``), an integrator pole at ``bandwidth / integral_ratio`` and the
delay state at ``delay_pole``; each flexible pair keeps its natural frequency and gets the
damping ``flexible_damping``. Everything is mapped to the z-plane by ``z = exp(s dt)``.

Observer
--------
A current estimator of the modal states ``x`` from the outputs,
``x(k|k) = x(k|k-1) + M (y_k - C x(k|k-1))``, ``x(k+1|k) = Ad x(k|k) + Bd u_a``, with the
error poles ``eig(Ad - Ad M C)`` placed: rigid pairs at ``observer_ratio`` times the bandwidth
(damping ``observer_rigid_damping``) and flexible pairs at their frequency with
``observer_damping``. ``u_a`` and ``xi`` are known to the controller and need no estimation.
Separation: the nominal closed-loop poles are the feedback poles plus the observer poles.

How the poles are placed
------------------------
With 6 inputs the placement is not unique; the eigenvectors decide the loop's robustness.
The design therefore fixes them physically and then solves exactly:

1. every rigid axis is designed as a single-input chain ``[q, q', v_a, xi]`` in the
   decoupled input ``v = B_r u`` (unique; the observer likewise per axis from
   ``E y``);
2. every flexible pair's closed-loop eigenvector is driven through the force pattern that
   actuates the mode with the least rigid-body acceleration, ``g = (B_r^T B_r)^-1 b_i^T``
   (for the observer: the mode's output shape ``c_q + j w c_v``);
3. the parametric (Sylvester) method, ``A X - X Lam = B G``, ``F = G X^-1``, then gives the
   exact requested poles with these directions and the decoupled rigid eigenvectors, which
   removes the small couplings the steps above neglect (flexible motion seen by the
   integrators, a fitted model's rigid velocity columns).

Robustness to mode-frequency error
----------------------------------
The flexible observer pairs are damped at least as much as the feedback target (0.30 and
0.27 in ``designs/pole_placement.py``), so the observer's modal filters are broad: a mode a
few percent away from the design frequency is still estimated with about the right phase and
stays damped (checked on the stage with the flexible frequencies shifted by +/-3 %).
Placement needs simple poles: repeated rigid targets are spread by 1 % per axis.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg
import scipy.signal

from .._checks import real_number
from ..errors import ControllerError
from ..models import ModalModel, StateSpaceModel
from .base import LinearController

__all__ = ["pole_placement", "PolePlacementDesign", "PolePattern", "pole_placement_design",
           "DesignWarning", "controllability_weights", "controllability_damping", "TARGET_HELP"]


class DesignWarning(UserWarning):
    """A design was made but its own design model predicts that a target is missed."""


@dataclasses.dataclass(frozen=True, eq=False)
class PolePlacementDesign:
    """The pieces of a pole-placement design (for inspection and tests).

    Attributes
    ----------
    controller : LinearController
        The controller (input: the measured outputs, output: the command).
    A, B : ndarray
        Design model ``z+ = A z + B u`` with the state ``z = [x, s, u_a, xi]`` (modal states,
        past inputs of a model input delay, applied input, rigid-axis integrators).
    F : ndarray
        State feedback ``u = -F z``.
    feedback_poles : ndarray
        Requested z-plane poles of ``A - B F``.
    Ad, Bd, C : ndarray
        The discrete modal model (``x+ = Ad x + Bd u_a + ...``, ``y = C x``).
    M : ndarray
        Current-estimator gain.
    observer_poles : ndarray
        Requested poles of ``Ad - Ad M C``.
    model : ModalModel
        The design model.
    targets : PolePattern or None
        The targets the design was made for.
    """

    controller: LinearController
    A: np.ndarray
    B: np.ndarray
    F: np.ndarray
    feedback_poles: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    M: np.ndarray
    observer_poles: np.ndarray
    model: ModalModel
    targets: PolePattern | None = None


def _pair(f_hz: float, zeta: float, dt: float) -> list[complex]:
    w = 2 * np.pi * f_hz
    s = complex(-zeta * w, w * np.sqrt(max(1.0 - zeta**2, 0.0)))
    if zeta >= 1.0:
        r = np.sqrt(zeta**2 - 1.0)
        return [np.exp((-zeta + r) * w * dt), np.exp((-zeta - r) * w * dt)]
    z = np.exp(s * dt)
    return [z, np.conj(z)]


def _per_mode(value, n: int, name: str) -> np.ndarray:
    v = np.asarray(value, float).reshape(-1)
    v = np.full(n, v[0]) if v.size == 1 else v
    if v.shape != (n,) or np.any(~np.isfinite(v)) or np.any((v <= 0) | (v >= 1)):
        raise ControllerError(f"{name}: expected one damping ratio in (0, 1) or {n} (one per flexible mode), "
                              f"got {np.asarray(value).tolist()}")
    return v


def _least_rigid(b_i: np.ndarray, Br: np.ndarray) -> np.ndarray:
    """Force pattern ``g`` that drives a mode (``b_i g = const``) with the least rigid-body
    acceleration ``|B_r g|``: ``g ~ (B_r^T B_r)^-1 b_i^T``; with fewer rigid modes than inputs
    (or none) the part of ``b_i`` that moves no rigid mode, ``(I - B_r^+ B_r) b_i^T``."""
    m = b_i.size
    if Br.shape[0] >= m and np.linalg.matrix_rank(Br) == m:
        return np.linalg.solve(Br.T @ Br, b_i)
    g = b_i - (np.linalg.pinv(Br) @ (Br @ b_i) if Br.size else 0.0)
    return g if np.linalg.norm(g) > 1e-9 * max(np.linalg.norm(b_i), 1e-300) else b_i


def _place_siso(A: np.ndarray, b: np.ndarray, poles, what: str) -> np.ndarray:
    """Unique single-input placement: Ackermann's formula ``k = e_n^T W^-1 phi(A)`` (``W`` the
    controllability matrix, ``phi`` the requested characteristic polynomial), checked against the
    requested poles; ``scipy.signal.place_poles`` when that check fails."""
    poles = np.asarray(poles, complex)
    n = A.shape[0]
    b = np.asarray(b, float).reshape(-1)
    W = np.empty((n, n))
    W[:, 0] = b
    for j in range(1, n):
        W[:, j] = A @ W[:, j - 1]
    coef = np.real(np.poly(poles))
    phi = np.zeros((n, n))
    for c in coef:
        phi = phi @ A + c * np.eye(n)
    try:
        k = np.linalg.solve(W.T, np.eye(n)[-1]) @ phi
        got = np.linalg.eigvals(A - np.outer(b, k))
        if np.max(np.abs(got[_match(got, poles)] - poles)) < 1e-9:
            return k.reshape(1, -1)
    except np.linalg.LinAlgError:
        pass
    try:
        return scipy.signal.place_poles(A, b.reshape(-1, 1), np.asarray(poles)).gain_matrix
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ControllerError(f"{what}: pole placement failed ({exc})") from exc


def _exact(A: np.ndarray, B: np.ndarray, F: np.ndarray, targets: np.ndarray, what: str,
           directions: dict | None = None) -> np.ndarray:
    """Exact placement near an approximate design (the parametric Sylvester method).

    With ``Lam`` the real block-diagonal matrix of the targets and ``X0`` the matching real
    eigenvectors of ``A - B F``, ``G = F X0``; solving ``A X - X Lam = B G`` gives
    ``A - B G X^-1 = X Lam X^-1`` exactly, and ``G X^-1 = F`` when ``F`` was already exact.
    """
    targets = np.asarray(targets, complex)
    N, m = B.shape
    # balance the states (modal coordinates span many orders of magnitude)
    H = np.zeros((N + m, N + m))
    H[:N, :N], H[:N, N:] = A, B
    _, (sc, _) = scipy.linalg.matrix_balance(H, permute=False, separate=True)
    ts = sc[:N] / sc[N:].mean()
    A, B, F = A * (1 / ts)[:, None] * ts[None, :], B / ts[:, None], F * ts[None, :]
    w, V = np.linalg.eig(A - B @ F)
    order = _match(w, targets)
    Lam = np.zeros((N, N))
    X0 = np.zeros((N, N))
    i = 0
    while i < N:
        t = targets[i]
        v = V[:, order[i]]
        if abs(t.imag) > 0:
            if w[order[i]].imag * t.imag < 0:
                v = v.conj()
            Lam[i:i + 2, i:i + 2] = [[t.real, t.imag], [-t.imag, t.real]]
            X0[:, i], X0[:, i + 1] = v.real, v.imag
            i += 2
        else:
            Lam[i, i] = t.real
            X0[:, i] = v.real if np.linalg.norm(v.real) > 1e-8 else v.imag
            i += 1
    norms = np.linalg.norm(X0, axis=0)
    if np.any(norms < 1e-12):
        raise ControllerError(f"{what}: the starting design is too far from the requested poles "
                              "(an eigenvector pair could not be matched)")
    X0 = X0 / norms[None, :]
    G = F @ X0
    for i, g in (directions or {}).items():   # chosen input directions
        g = np.asarray(g, complex)
        if abs(targets[i].imag) > 0:
            G[:, i], G[:, i + 1] = g.real, g.imag
        else:
            G[:, i] = g.real
    X = scipy.linalg.solve_sylvester(A, -Lam, B @ G)
    cn = np.linalg.norm(X, axis=0)
    X, G = X / cn, G / cn
    if np.linalg.cond(X) > 1e13:
        raise ControllerError(f"{what}: the eigenvector matrix is singular; choose distinct poles")
    F_new = np.real(G @ np.linalg.inv(X))
    got = np.linalg.eigvals(A - B @ F_new)
    err = np.max(np.abs(got[_match(got, targets)] - targets))
    if err > 1e-5:
        raise ControllerError(f"{what}: pole placement did not reach the requested poles (max error {err:.1e})")
    return F_new / ts[None, :]


def _match(w: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Permutation of ``w`` closest to ``targets`` (Hungarian assignment)."""
    from scipy.optimize import linear_sum_assignment

    cost = np.abs(targets[:, None] - w[None, :])
    _, col = linear_sum_assignment(cost)
    return col


# ---------------------------------------------------------------------------------------------
# targets
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, kw_only=True)
class PolePattern:
    """The pole pattern of a pole-placement design (the targets of :func:`pole_placement_design`).

    Every frequency is in Hz and is mapped to the z-plane by ``z = exp(s dt)``, ``dt = 1/fs``.
    Values are checked when the targets are made (a :class:`~workbench.errors.ControllerError`
    names the field); what depends on the model (one value per flexible mode or rigid axis)
    and on the sample rate (``bandwidth_hz < fs / 8``) is checked by the design.

    Attributes
    ----------
    bandwidth_hz : float
        Required unless ``rigid_poles`` is given. Natural frequency (Hz) of the placed
        rigid-body pole pairs of the state feedback, i.e. ``|s| / 2 pi`` of each rigid pair, not
        the loop crossover (which lands near ``1.1 - 1.5`` times this, depending on
        ``rigid_damping``). Must be below ``fs / 8``.
    flexible_damping : float or tuple of float
        Damping ratio in (0, 1) of each placed flexible pair (state feedback; the pair keeps
        the mode's natural frequency): one value for all flexible modes or one per flexible
        mode, in the model's order. Default 0.15.
    rigid_damping : float
        Damping ratio in (0, 2] of the rigid-body pairs of the state feedback. Default 0.7.
    integral_ratio : float
        Integral action on the rigid axes: the integrator pole of an axis is at
        ``bandwidth / integral_ratio`` (Hz); 0 drops integral action. Default 4.0.
    delay_pole_hz : float
        Real pole (Hz, ``s = -2 pi delay_pole_hz``, > 0) of every delayed-input state: the
        applied input (one sample of computation delay) and the past inputs a model input
        delay adds. Default 2000.0.
    observer_ratio : float
        Rigid observer pairs at ``observer_ratio`` times the axis bandwidth (> 0). Default 3.0.
    observer_damping : float or tuple of float or None
        Damping ratio in (0, 1) of the flexible observer pairs (at the modes' frequencies),
        one value or one per flexible mode. Default None: ``flexible_damping``.
    observer_rigid_damping : float or None
        Damping ratio in (0, 2] of the rigid observer pairs. Default None: ``rigid_damping``.
    axis_bandwidth_scale : tuple of float or None
        Per rigid axis factor (> 0) on ``bandwidth_hz``, one per rigid mode in the model's
        order. Default None: all ones.
    rigid_poles : sequence of (float, float) or None
        Explicit state-feedback pair of every rigid axis as ``(frequency_hz, damping)``, one per
        rigid mode in the model's order; replaces ``bandwidth_hz`` x ``axis_bandwidth_scale``
        and ``rigid_damping`` (the integrator and the rigid observer pair follow each axis's
        frequency). Default None.
    flexible_poles : sequence of (float, float) or None
        Explicit state-feedback pair of every flexible mode as ``(frequency_hz, damping)``, in
        the model's order; replaces ``flexible_damping`` (and may move the frequency). Default
        None.
    observer_poles : sequence of (float, float) or None
        Explicit observer pair of every flexible mode as ``(frequency_hz, damping)``; replaces
        ``observer_damping``. Default None.

    Examples
    --------
    >>> t = PolePattern(bandwidth_hz=150.0, flexible_damping=[0.2, 0.25])
    >>> t.flexible_damping, t.rigid_damping
    ((0.2, 0.25), 0.7)
    >>> PolePattern(bandwidth_hz="abc")
    Traceback (most recent call last):
    ...
    workbench.errors.ControllerError: bandwidth_hz: expected a number, got 'abc'
    >>> PolePattern(rigid_poles=[(150, 0.8), (160, 0.8)]).bandwidth_hz
    150.0
    """

    bandwidth_hz: float | None = None
    flexible_damping: float | tuple[float, ...] = 0.15
    rigid_damping: float = 0.7
    integral_ratio: float = 4.0
    delay_pole_hz: float = 2000.0
    observer_ratio: float = 3.0
    observer_damping: float | tuple[float, ...] | None = None
    observer_rigid_damping: float | None = None
    axis_bandwidth_scale: tuple[float, ...] | None = None
    rigid_poles: tuple[tuple[float, float], ...] | None = None
    flexible_poles: tuple[tuple[float, float], ...] | None = None
    observer_poles: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        for name, zmax in (("rigid_poles", 2.0), ("flexible_poles", 1.0), ("observer_poles", 1.0)):
            if getattr(self, name) is not None:
                put(name, _pole_pairs(getattr(self, name), name, zmax))
        if self.bandwidth_hz is None:
            if self.rigid_poles is None:
                raise ControllerError("bandwidth_hz: expected the rigid poles' natural frequency in Hz, got nothing")
            put("bandwidth_hz", min(f for f, _ in self.rigid_poles))
        put("bandwidth_hz", _number(self.bandwidth_hz, "bandwidth_hz"))
        if not self.bandwidth_hz > 0:
            raise ControllerError(f"bandwidth_hz: expected a frequency > 0 Hz, got {self.bandwidth_hz}")
        for name in ("flexible_damping", "observer_damping"):
            value = getattr(self, name)
            if value is not None or name == "flexible_damping":
                put(name, _ratios(value, name))
        for name in ("rigid_damping", "observer_rigid_damping"):
            value = getattr(self, name)
            if value is not None or name == "rigid_damping":
                v = _number(value, name)
                if not 0 < v <= 2:
                    raise ControllerError(f"{name}: expected a damping ratio in (0, 2], got {v}")
                put(name, v)
        for name in ("delay_pole_hz", "observer_ratio"):
            v = _number(getattr(self, name), name)
            if not v > 0:
                raise ControllerError(f"{name}: expected a value > 0, got {v}")
            put(name, v)
        put("integral_ratio", _number(self.integral_ratio, "integral_ratio"))
        if self.integral_ratio < 0:
            raise ControllerError(f"integral_ratio: expected >= 0 (0: no integral action), got {self.integral_ratio}")
        if self.axis_bandwidth_scale is not None:
            scale, _ = _numbers(self.axis_bandwidth_scale, "axis_bandwidth_scale")
            if not scale or any(v <= 0 for v in scale):
                raise ControllerError(f"axis_bandwidth_scale: expected positive factors (one per rigid axis), "
                                      f"got {list(scale)}")
            put("axis_bandwidth_scale", scale)

    @classmethod
    def fields(cls) -> tuple[str, ...]:
        """The names of the targets, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))


def _number(value, name: str) -> float:
    """A finite real number (not a bool), or a :class:`ControllerError` naming ``name``."""
    return real_number(value, name, ControllerError)


def _numbers(value, name: str) -> tuple[tuple[float, ...], bool]:
    """The numbers of a scalar or a sequence, and whether it was a sequence."""
    many = not isinstance(value, (str, bytes)) and hasattr(value, "__iter__")
    values = tuple(np.asarray(value, dtype=object).reshape(-1)) if many else (value,)
    return tuple(_number(v, name) for v in values), many


def _pole_pairs(value, name: str, zeta_max: float) -> tuple[tuple[float, float], ...]:
    """``[(frequency_hz, damping), ...]`` checked: frequencies > 0, damping in (0, zeta_max)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ControllerError(f"{name}: expected a list of [frequency_hz, damping] pairs, got {value!r}")
    out = []
    for item in value:
        if isinstance(item, (str, bytes)) or not hasattr(item, "__len__") or len(item) != 2:
            raise ControllerError(f"{name}: expected a list of [frequency_hz, damping] pairs, got the item {item!r}")
        f, z = _number(item[0], name), _number(item[1], name)
        if not f > 0 or not 0 < z < zeta_max + (1e-12 if zeta_max == 2.0 else 0.0):
            raise ControllerError(f"{name}: expected frequency_hz > 0 and damping in (0, {zeta_max:g}"
                                  f"{']' if zeta_max == 2.0 else ')'}, got {[f, z]}")
        out.append((f, z))
    if not out:
        raise ControllerError(f"{name}: expected at least one [frequency_hz, damping] pair, got none")
    return tuple(out)


def _ratios(value, name: str) -> float | tuple[float, ...]:
    """One damping ratio in (0, 1) (a float) or several (a tuple); counts are checked by the design."""
    out, many = _numbers(value, name)
    if not out or any(not 0 < v < 1 for v in out):
        raise ControllerError(f"{name}: expected one damping ratio in (0, 1) or one per flexible mode, "
                              f"got {list(out) if many else out[0]}")
    return out if many else out[0]


def _resolve_targets(targets, overrides: dict) -> PolePattern:
    """``targets`` (a :class:`PolePattern`, a dict or None) with the keywords ``overrides`` applied."""
    if isinstance(targets, PolePattern):
        if not overrides:
            return targets
        base = {name: getattr(targets, name) for name in PolePattern.fields()}
    elif targets is None or isinstance(targets, dict):
        base = dict(targets or {})
    else:
        raise ControllerError(f"targets: expected PolePattern or a dict, got {type(targets).__name__}")
    merged = {**base, **overrides}
    known = PolePattern.fields()
    unknown = sorted(set(merged) - set(known))
    if unknown:
        raise ControllerError(f"{unknown[0]}: not a pole-placement target; expected one of {', '.join(known)}")
    if merged.get("bandwidth_hz") is None and merged.get("rigid_poles") is None:
        raise ControllerError("bandwidth_hz: expected the rigid poles' natural frequency in Hz, got nothing")
    return PolePattern(**merged)


# ---------------------------------------------------------------------------------------------
# records passed between the steps of pole_placement_design
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class _DesignPlant:
    """The discrete design model ``z+ = A z + B u`` with ``z = [x, s, u_a, xi]``.

    ``x`` are the modal states, ``s`` the past applied inputs a model input delay needs (none
    without delay), ``u_a`` the applied input (one sample of computation delay) and ``xi`` the
    rigid-axis integrators (none without integral action).
    """

    dt: float
    Ad: np.ndarray  # x+ = Ad x + A_past s + Bd u_a
    A_past: np.ndarray
    Bd: np.ndarray
    A_shift: np.ndarray  # s+ = A_shift s + B_shift u_a
    B_shift: np.ndarray
    C: np.ndarray  # y = C x
    to_rigid: np.ndarray  # E: measured outputs -> rigid coordinates (xi+ = xi + dt E y)
    A: np.ndarray
    B: np.ndarray

    @property
    def n_modal(self) -> int:
        return self.Ad.shape[0]

    @property
    def n_past(self) -> int:
        return self.A_shift.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.Bd.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def past(self) -> slice:
        return slice(self.n_modal, self.n_modal + self.n_past)

    @property
    def applied(self) -> slice:
        return slice(self.past.stop, self.past.stop + self.n_inputs)

    @property
    def integrators(self) -> slice:
        return slice(self.applied.stop, self.n_states)

    @property
    def n_integrators(self) -> int:
        return self.n_states - self.applied.stop


@dataclasses.dataclass(frozen=True, eq=False)
class _AxisChain:
    """One decoupled rigid axis ``[q, q', past v, v_a, xi]`` driven by ``v`` (``q'' = v``)."""

    A: np.ndarray
    b: np.ndarray
    n_axis: int  # states of the discretised double integrator, with its past inputs
    n_lags: int  # past inputs of the chain that exist in the full design model


@dataclasses.dataclass(frozen=True, eq=False)
class _RigidPlacement:
    """The rigid axes' single-input designs, in the decoupled input ``v = B_r u``."""

    feedback_gain: np.ndarray  # (n_rigid, n_states): v = -feedback_gain z
    observer_gain: np.ndarray  # (n_modal, n_rigid): from the rigid coordinates E y
    feedback_poles: tuple
    observer_poles: tuple


@dataclasses.dataclass(frozen=True, eq=False)
class _FlexibleDamping:
    """Damping ratio of each flexible pair (model order): state feedback and observer."""

    feedback: np.ndarray
    observer: np.ndarray


class _PoleList:
    """Requested poles in placement order, with the input direction chosen for some of them."""

    def __init__(self, poles=()):
        self.poles: list = list(poles)
        self.directions: dict[int, np.ndarray] = {}

    def add(self, poles, direction=None) -> None:
        if direction is not None:
            self.directions[len(self.poles)] = direction
        self.poles += list(poles)

    def array(self) -> np.ndarray:
        return np.array(self.poles)


# ---------------------------------------------------------------------------------------------
# steps
# ---------------------------------------------------------------------------------------------
def _check_design_inputs(model, fs, targets: PolePattern) -> None:
    """Raise :class:`ControllerError` unless ``model`` and ``fs`` fit the targets."""
    if not isinstance(model, ModalModel):
        raise ControllerError(f"model: expected a ModalModel, got {type(model).__name__}")
    if isinstance(fs, (bool, np.bool_)) or not isinstance(fs, (int, float, np.integer, np.floating)) or not fs > 0:
        raise ControllerError(f"fs: expected a sample rate > 0 Hz, got {fs!r}")
    if not targets.bandwidth_hz < fs / 8:
        raise ControllerError(f"bandwidth_hz: expected 0 < bandwidth < fs/8 = {fs / 8:g} Hz, "
                              f"got {targets.bandwidth_hz}")
    if model.indices("real").size:
        raise ControllerError("model: real (overdamped) modes are not supported by the modal design")
    n_rigid = model.integrating().size
    if n_rigid > model.n_inputs:
        raise ControllerError(f"model: expected at most {model.n_inputs} rigid-body modes (one per input), "
                              f"got {n_rigid}")
    scale = targets.axis_bandwidth_scale
    if scale is not None and len(scale) != n_rigid:
        raise ControllerError(f"axis_bandwidth_scale: expected {n_rigid} positive factors (one per rigid axis), "
                              f"got {list(scale)}")
    if np.any(model.D):
        raise ControllerError("model: expected a strictly proper model (D = 0)")
    n_flex = model.indices("flexible").size
    for name, n in (("rigid_poles", n_rigid), ("flexible_poles", n_flex), ("observer_poles", n_flex)):
        pairs = getattr(targets, name)
        if pairs is None:
            continue
        if len(pairs) != n:
            raise ControllerError(f"{name}: expected {n} [frequency_hz, damping] pairs (one per "
                                  f"{'rigid' if name == 'rigid_poles' else 'flexible'} mode), got {len(pairs)}")
        top = max(f for f, _ in pairs)
        limit = fs / 8 if name == "rigid_poles" else fs / 2
        if not top < limit:
            raise ControllerError(f"{name}: expected frequencies below {limit:g} Hz "
                                  f"({'fs/8' if name == 'rigid_poles' else 'Nyquist'}), got {top:g} Hz")


def _flexible_damping(model: ModalModel, targets: PolePattern) -> _FlexibleDamping:
    n_flex = model.indices("flexible").size
    feedback = _per_mode(targets.flexible_damping, n_flex, "flexible_damping")
    observer = feedback if targets.observer_damping is None else _per_mode(targets.observer_damping, n_flex,
                                                                           "observer_damping")
    return _FlexibleDamping(feedback, observer)


def _design_plant(model: ModalModel, dt: float, integral: bool) -> _DesignPlant:
    """Step 1: the design model ``[x, s, u_a, xi]`` (see the module docstring)."""
    P = model.to_statespace().c2d(dt)
    n = 2 * model.n_modes
    m = P.n_inputs
    rigid = model.integrating()
    Ad, C = P.A[:n, :n], P.C[:, :n]
    Bx, Axs = P.B[:n], P.A[:n, n:]
    Ass, Bs = P.A[n:, n:], P.B[n:]
    E = np.linalg.pinv(C[:, 2 * rigid])  # outputs -> rigid coordinates
    ni = rigid.size if integral else 0
    ii = P.n_states + m  # z = [x, s | u_a | xi]
    Pa = P.with_computation_delay()
    A = np.zeros((ii + ni, ii + ni))
    B = np.zeros((ii + ni, m))
    A[:ii, :ii], B[:ii] = Pa.A, Pa.B
    if ni:
        A[ii:, :n] = dt * E @ C
        A[ii:, ii:] = np.eye(ni)
    return _DesignPlant(dt=dt, Ad=Ad, A_past=Axs, Bd=Bx, A_shift=Ass, B_shift=Bs, C=C, to_rigid=E, A=A, B=B)


def _axis_chain(model: ModalModel, plant: _DesignPlant) -> _AxisChain:
    """The single-input chain of one rigid axis (a double integrator with the model's mean delay)."""
    dt = plant.dt
    axis = StateSpaceModel([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]], 0.0,
                           float(np.mean(model.input_delay))).c2d(dt)
    na = axis.n_states
    integral = plant.n_integrators > 0
    chain = np.zeros((na + 1 + (1 if integral else 0),) * 2)
    chain[:na, :na], chain[:na, na] = axis.A, axis.B[:, 0]
    if integral:
        chain[-1, 0], chain[-1, -1] = dt, 1.0
    return _AxisChain(A=chain, b=np.eye(chain.shape[0])[na], n_axis=na,
                      n_lags=min(na - 2, plant.n_past // plant.n_inputs))


def _delay_poles(targets: PolePattern, plant: _DesignPlant, chain: _AxisChain, n_rigid: int) -> np.ndarray:
    """The real z-plane poles of the delayed-input states, spread by 1 % each (simple poles)."""
    count = max(plant.n_inputs + plant.n_past, n_rigid * (chain.n_axis - 1))
    return np.exp(-2 * np.pi * targets.delay_pole_hz * (1.0 + 1e-2 * np.arange(count)) * plant.dt)


def _axis_bandwidths(targets: PolePattern, n_rigid: int) -> np.ndarray:
    """Per rigid axis bandwidth (Hz), repeated targets spread by 1 % per axis (simple poles)."""
    if targets.rigid_poles is not None:
        f = np.array([p[0] for p in targets.rigid_poles], float)
        # a repeated pair is spread by 1 % per earlier repetition of the same requested value (simple poles)
        same = np.isclose(f[:, None], f[None, :])
        return f * (1.0 + 1e-2 * np.tril(same, -1).sum(axis=1))
    scale = np.ones(n_rigid) if targets.axis_bandwidth_scale is None else np.asarray(targets.axis_bandwidth_scale)
    return targets.bandwidth_hz * scale * (1.0 + 1e-2 * np.arange(n_rigid))


def _place_rigid_axes(model: ModalModel, plant: _DesignPlant, chain: _AxisChain, targets: PolePattern,
                      delay_poles: np.ndarray) -> _RigidPlacement:
    """Step 2: every rigid axis as a single-input chain (a unique placement), feedback and observer.

    The chain ``[q, q', past v, v_a, xi]`` is exact for equal input delays (the mean delay
    otherwise); its gains act on the full design state through the axis's input row ``B_r[k]``.
    """
    dt, n, m = plant.dt, plant.n_modal, plant.n_inputs
    rigid = model.integrating()
    Br = model.b[rigid]
    na, per_axis = chain.n_axis, chain.n_axis - 1  # delay poles per axis: past inputs and v_a
    obs_damping = targets.rigid_damping if targets.observer_rigid_damping is None else targets.observer_rigid_damping
    Fv = np.zeros((rigid.size, plant.n_states))
    Lr = np.zeros((n, rigid.size))
    fb, ob = [], []
    zr = ([p[1] for p in targets.rigid_poles] if targets.rigid_poles is not None
          else [targets.rigid_damping] * rigid.size)
    for k, (i, wb) in enumerate(zip(rigid, _axis_bandwidths(targets, rigid.size))):
        pk = _pair(wb, zr[k], dt) + list(delay_poles[k * per_axis:(k + 1) * per_axis])
        if plant.n_integrators:
            pk.append(np.exp(-2 * np.pi * wb / targets.integral_ratio * dt))
        f = _place_siso(chain.A, chain.b, pk, "state feedback")[0]
        Fv[k, 2 * i], Fv[k, 2 * i + 1] = f[0], f[1]
        for lag in range(1, chain.n_lags + 1):
            Fv[k, n + (lag - 1) * m:n + lag * m] = f[1 + lag] * Br[k]
        Fv[k, plant.applied] = f[na] * Br[k]
        if plant.n_integrators:
            Fv[k, plant.integrators.start + k] = f[na + 1]
        fb += pk
        po = _pair(targets.observer_ratio * wb, obs_damping, dt)
        lo = _place_siso(np.array([[1.0, dt], [0.0, 1.0]]).T, np.array([1.0, 0.0]), po, "observer")[0]
        Lr[2 * i, k], Lr[2 * i + 1, k] = lo[0], lo[1]
        ob += po
    return _RigidPlacement(feedback_gain=Fv, observer_gain=Lr, feedback_poles=tuple(fb), observer_poles=tuple(ob))


def _add_remaining_delay_states(feedback: _PoleList, plant: _DesignPlant, chain: _AxisChain, n_rigid: int,
                                delay_poles: np.ndarray) -> None:
    """Delayed-input states outside the rigid chains (inputs beyond the rigid axes, unequal
    delays), each driven through one input."""
    m = plant.n_inputs
    for j in range(n_rigid * (chain.n_axis - 1), m + plant.n_past):
        feedback.add([delay_poles[j]], np.eye(m)[j % m])


def _add_flexible_pairs(feedback: _PoleList, observer: _PoleList, model: ModalModel, damping: _FlexibleDamping,
                        dt: float, targets: PolePattern | None = None) -> None:
    """Step 3: each flexible pair at its frequency (or the explicit pair), with a chosen eigenvector
    direction: the force pattern with the least rigid-body acceleration (feedback) and the output
    shape (observer)."""
    Br = model.b[model.integrating()]
    fp = getattr(targets, "flexible_poles", None)
    op = getattr(targets, "observer_poles", None)
    for j, i in enumerate(model.indices("flexible")):
        f_i = model.frequency_hz[i]
        f_fb, z_fb = fp[j] if fp is not None else (f_i, damping.feedback[j])
        f_ob, z_ob = op[j] if op is not None else (f_i, damping.observer[j])
        feedback.add(_pair(f_fb, z_fb, dt), _least_rigid(model.b[i], Br))
        observer.add(_pair(f_ob, z_ob, dt), model.c_q[:, i] + 1j * model.omega[i] * model.c_v[:, i])


def _controller(plant: _DesignPlant, F: np.ndarray, M: np.ndarray, model: ModalModel, name: str) -> LinearController:
    """Step 5: the controller, state ``[xhat(k|k-1), s, u_a, xi]``, input ``y_k``, output ``u_k``.

    ``xc = xhat + M (y - C xhat)``, ``u = -F [xc, s, u_a, xi]``; ``xhat+ = Ad xc + A_past s +
    Bd u_a``, ``s+ = A_shift s + B_shift u_a``, ``u_a+ = u``, ``xi+ = xi + dt E y``.
    """
    n, N, l = plant.n_modal, plant.n_states, plant.n_outputs
    past, applied, integ = plant.past, plant.applied, plant.integrators
    Fx = F[:, :n]
    IMC = np.eye(n) - M @ plant.C
    Ak = np.zeros((N, N))
    Bk = np.zeros((N, l))
    Ck = -F.copy()
    Ck[:, :n] = -Fx @ IMC
    Dk = -Fx @ M
    Ak[:n, :n], Ak[:n, past], Ak[:n, applied] = plant.Ad @ IMC, plant.A_past, plant.Bd
    Bk[:n] = plant.Ad @ M
    Ak[past, past], Ak[past, applied] = plant.A_shift, plant.B_shift
    Ak[applied] = Ck  # u_a(k+1) = u(k)
    Bk[applied] = Dk
    if plant.n_integrators:
        Ak[integ, integ] = np.eye(plant.n_integrators)
        Bk[integ] = plant.dt * plant.to_rigid
    return LinearController(Ak, Bk, Ck, Dk, plant.dt, model.output_names, model.input_names, name=name)


def pole_placement_design(model: ModalModel, fs: float, targets: PolePattern | dict | None = None,
                          **kwargs) -> PolePlacementDesign:
    """Design the modal controller and return it with its design pieces.

    Parameters
    ----------
    model : ModalModel
        Design model (paper model or a fitted one); rigid modes with ``omega = 0``, no real
        modes, ``D = 0``.
    fs : float
        Sample rate of the controller in Hz.
    targets : PolePattern or dict, optional
        The pole pattern (see :class:`PolePattern` for every field, its unit and
        default).
    **kwargs
        Fields of :class:`PolePattern` given as keywords (``bandwidth_hz=150.0``, ...);
        they override those of ``targets``.

    Returns
    -------
    PolePlacementDesign

    Raises
    ------
    ControllerError
        An invalid target (named), a model the design does not cover, or a placement that
        cannot reach the requested poles.

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> d = pole_placement_design(paper_model(), 1e4, PolePattern(bandwidth_hz=150.0))
    >>> d.feedback_poles.size, d.observer_poles.size
    (28, 16)
    """
    targets = _resolve_targets(targets, kwargs)
    _check_design_inputs(model, fs, targets)
    damping = _flexible_damping(model, targets)
    n_rigid = model.integrating().size
    plant = _design_plant(model, 1.0 / fs, integral=bool(targets.integral_ratio))
    chain = _axis_chain(model, plant)
    delay_poles = _delay_poles(targets, plant, chain, n_rigid)
    rigid = _place_rigid_axes(model, plant, chain, targets, delay_poles)
    feedback, observer = _PoleList(rigid.feedback_poles), _PoleList(rigid.observer_poles)
    _add_remaining_delay_states(feedback, plant, chain, n_rigid, delay_poles)
    _add_flexible_pairs(feedback, observer, model, damping, plant.dt, targets)
    # Step 4: exact placement of everything together, starting from the decoupled rigid design
    # (parametric Sylvester method), which removes the small couplings the steps above neglect.
    Br = model.b[model.integrating()]
    F = _exact(plant.A, plant.B, np.linalg.pinv(Br) @ rigid.feedback_gain, feedback.array(), "state feedback",
               feedback.directions)
    Lt = _exact(plant.Ad.T, plant.C.T, (rigid.observer_gain @ plant.to_rigid).T, observer.array(), "observer",
                observer.directions)  # dual gain: eig(Ad^T - C^T Lt) = eig(Ad - L C), L = Lt^T
    M = np.linalg.solve(plant.Ad, Lt.T)
    K = _controller(plant, F, M, model, name=f"pole placement {targets.bandwidth_hz:g} Hz")
    return PolePlacementDesign(controller=K, A=plant.A, B=plant.B, F=F, feedback_poles=feedback.array(),
                               Ad=plant.Ad, Bd=plant.Bd, C=plant.C, M=M, observer_poles=observer.array(),
                               model=model, targets=targets)


def pole_placement(model: ModalModel, fs: float, targets: PolePattern | dict | None = None,
                   **kwargs) -> LinearController:
    """Modal pole-placement controller (see :func:`pole_placement_design` for the arguments).

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> K = pole_placement(paper_model(), 1e4, bandwidth_hz=150.0)
    >>> K.n_inputs, K.n_outputs
    (6, 6)
    """
    return pole_placement_design(model, fs, targets, **kwargs).controller


# ---------------------------------------------------------------------------------------------
# a pole pattern derived from the model
# ---------------------------------------------------------------------------------------------
#: A flexible mode whose controllability weight is at least this gets the full requested damping.
FULL_WEIGHT = 0.25


def controllability_weights(model: ModalModel) -> np.ndarray:
    """Per flexible mode (model order): its Hankel measure over the largest flexible mode's, in (0, 1].

    The Hankel measure is the approximate Hankel singular value of
    :func:`workbench.modal.modal_criteria` (``||b_i|| sqrt(||c_qi||^2 / w_i^2 + ||c_vi||^2) /
    (4 zeta_i w_i)``): how strongly the loop can drive and see the mode.

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> [round(float(w), 3) for w in controllability_weights(paper_model())]
    [0.856, 1.0]
    """
    from ..modal import modal_criteria

    fl = model.indices("flexible")
    if fl.size == 0:
        return np.zeros(0)
    h = np.asarray(modal_criteria(model).hankel, float)[fl]
    h = np.where(np.isfinite(h) & (h > 0), h, 0.0)
    top = h.max()
    return h / top if top > 0 else np.ones(fl.size)


def controllability_damping(model: ModalModel, damping: float, *, full_weight: float = FULL_WEIGHT) -> tuple:
    """Per flexible mode, the requested ``damping`` scaled by the mode's controllability.

    ``zeta_i = zeta0_i + (damping - zeta0_i) min(1, w_i / full_weight)`` with ``zeta0_i`` the
    mode's own (open-loop) damping and ``w_i`` its weight (:func:`controllability_weights`):
    the modes the loop drives and sees well get the full damping, a weakly controllable one
    proportionally less (damping it fully would take large gains for little effect). Never
    less than the mode's own damping.

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> controllability_damping(paper_model(), 0.27)
    (0.27, 0.27)
    """
    d = _number(damping, "flexible_damping")
    if not 0 < d < 1:
        raise ControllerError(f"flexible_damping: expected a damping ratio in (0, 1), got {d}")
    fl = model.indices("flexible")
    w = controllability_weights(model)
    z0 = np.asarray(model.zeta, float)[fl]
    out = z0 + (d - z0) * np.minimum(1.0, w / full_weight)
    out = np.clip(np.maximum(out, z0), 1e-4, 0.99)
    return tuple(round(float(v), 12) for v in out)


#: Every pole-placement target: (unit, default, meaning), for ``workbench design --list-targets``.
TARGET_HELP = {
    "bandwidth_hz": ("Hz", "required (or rigid_poles)", "natural frequency of the rigid-body pole pairs (not the "
                     "crossover); < fs/8"),
    "flexible_damping": ("1", "0.15", "damping ratio of each flexible pair of the state feedback: one value or one "
                         "per flexible mode"),
    "rigid_damping": ("1", "0.7", "damping ratio of the rigid-body pairs, in (0, 2]"),
    "integral_ratio": ("1", "4.0", "integrator pole at bandwidth / integral_ratio; 0: no integral action"),
    "delay_pole_hz": ("Hz", "2000.0", "real pole of every delayed-input state (computation delay, input delay)"),
    "observer_ratio": ("1", "3.0", "rigid observer pairs at observer_ratio x bandwidth"),
    "observer_damping": ("1", "flexible_damping", "damping ratio of the flexible observer pairs: one value or one "
                         "per flexible mode"),
    "observer_rigid_damping": ("1", "rigid_damping", "damping ratio of the rigid observer pairs, in (0, 2]"),
    "axis_bandwidth_scale": ("1", "all 1", "per rigid axis factor on bandwidth_hz (one per rigid mode)"),
    "rigid_poles": ("[Hz, 1]", "none", "explicit [frequency_hz, damping] of every rigid axis's pair"),
    "flexible_poles": ("[Hz, 1]", "none", "explicit [frequency_hz, damping] of every flexible mode's feedback pair"),
    "observer_poles": ("[Hz, 1]", "none", "explicit [frequency_hz, damping] of every flexible mode's observer pair"),
}
