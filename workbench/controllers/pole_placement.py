"""Pole-placement modal controller: modal state feedback plus a modal observer.

Design model (discrete, ``dt = 1/fs``)
--------------------------------------
The modal model's state space (``ModalModel.to_statespace``: ``[q_i, q_i']`` per mode) is
discretized by zero-order hold, ``x+ = Ad x + Bd u_a``, ``y = C x``; a model input delay
(also fractional) adds the past applied inputs ``s`` as known states
(:func:`workbench.analysis.discretize`). The loop convention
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
from typing import Sequence

import numpy as np
import scipy.linalg
import scipy.signal

from ..errors import ControllerError
from ..models import ModalModel, StateSpaceModel
from .base import LinearController

__all__ = ["pole_placement", "PolePlacementDesign", "pole_placement_design"]


@dataclasses.dataclass(frozen=True, eq=False)
class PolePlacementDesign:
    """The pieces of a pole-placement design (for inspection and tests)."""

    controller: LinearController
    A: np.ndarray            # design model state matrix [x, u_a, xi]
    B: np.ndarray
    F: np.ndarray            # state feedback u = -F z
    feedback_poles: np.ndarray   # requested z-plane poles of A - B F
    Ad: np.ndarray           # discrete modal model
    Bd: np.ndarray
    C: np.ndarray
    M: np.ndarray            # current-estimator gain
    observer_poles: np.ndarray   # requested poles of Ad - Ad M C
    model: ModalModel        # the design model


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
    acceleration ``|B_r g|``: ``g ~ (B_r^T B_r)^-1 b_i^T``."""
    return np.linalg.solve(Br.T @ Br, b_i)


def _place_siso(A: np.ndarray, b: np.ndarray, poles, what: str) -> np.ndarray:
    """Unique single-input placement (Ackermann via ``place_poles``)."""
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


def pole_placement_design(
    model: ModalModel,
    fs: float,
    *,
    bandwidth_hz: float,
    flexible_damping: float | Sequence[float] = 0.15,
    rigid_damping: float = 0.7,
    integral_ratio: float = 4.0,
    delay_pole_hz: float = 2000.0,
    observer_ratio: float = 3.0,
    observer_damping: float | Sequence[float] | None = None,
    observer_rigid_damping: float | None = None,
    axis_bandwidth_scale=None,
) -> PolePlacementDesign:
    """Design the modal controller and return it with its design pieces.

    Parameters
    ----------
    model : ModalModel
        Design model (paper model or a fitted one); rigid modes with ``omega = 0``.
    fs : float
        Sample rate in Hz.
    bandwidth_hz : float
        Natural frequency of the placed rigid-body pairs (the loop crossover lands near
        ``1.3 - 1.5`` times this for ``rigid_damping = 0.7``).
    flexible_damping : float or sequence of float
        Damping of the placed flexible pairs (state feedback), one value or one per flexible mode.
    rigid_damping : float
        Damping of the rigid-body pairs.
    integral_ratio : float
        Integrator pole at ``bandwidth_hz / integral_ratio``; ``0`` drops integral action.
    delay_pole_hz : float
        Real pole for each delayed-input state (``s = -2 pi delay_pole_hz``).
    observer_ratio : float
        Rigid observer pairs at ``observer_ratio * bandwidth_hz``.
    observer_damping : float or sequence of float, optional
        Damping of the flexible observer pairs (one or one per flexible mode); default
        ``flexible_damping``.
    observer_rigid_damping : float, optional
        Damping of the rigid observer pairs; default ``rigid_damping``.
    axis_bandwidth_scale : array_like, optional
        Per rigid axis factor on ``bandwidth_hz`` (default all ones).
    """
    if not isinstance(model, ModalModel):
        raise ControllerError(f"model: expected a ModalModel, got {type(model).__name__}")
    if not fs > 0:
        raise ControllerError(f"fs: expected a sample rate > 0 Hz, got {fs}")
    if not 0 < bandwidth_hz < fs / 8:
        raise ControllerError(f"bandwidth_hz: expected 0 < bandwidth < fs/8 = {fs / 8:g} Hz, got {bandwidth_hz}")
    if model.indices("real").size:
        raise ControllerError("model: real (overdamped) modes are not supported by the modal design")
    dt = 1.0 / fs
    rigid = model.indices("rigid")
    if rigid.size == 0:
        raise ControllerError("model: expected rigid-body modes, found none")
    n_flex = model.indices("flexible").size
    fb_damp = _per_mode(flexible_damping, n_flex, "flexible_damping")
    obs_damp = fb_damp if observer_damping is None else _per_mode(observer_damping, n_flex, "observer_damping")
    obs_rigid = rigid_damping if observer_rigid_damping is None else float(observer_rigid_damping)
    for name, val in dict(rigid_damping=rigid_damping, observer_rigid_damping=obs_rigid).items():
        if not 0 < val <= 2:
            raise ControllerError(f"{name}: expected a damping ratio in (0, 2], got {val}")
    for name, val in dict(delay_pole_hz=delay_pole_hz, observer_ratio=observer_ratio).items():
        if not val > 0:
            raise ControllerError(f"{name}: expected a value > 0, got {val}")
    if integral_ratio < 0:
        raise ControllerError(f"integral_ratio: expected >= 0 (0: no integral action), got {integral_ratio}")
    scale = np.ones(rigid.size) if axis_bandwidth_scale is None else np.asarray(axis_bandwidth_scale, float)
    if scale.shape != (rigid.size,) or np.any(scale <= 0):
        raise ControllerError(f"axis_bandwidth_scale: expected {rigid.size} positive factors, got {scale.tolist()}")

    from ..analysis import discretize  # lazy: analysis imports the controller protocol

    dm = model
    if np.any(dm.D):
        raise ControllerError("model: expected a strictly proper model (D = 0)")
    # plant x+ = Ad x + Bx u_a + Axs s, s+ = Ass s + Bs u_a: s holds the past applied inputs
    # a model input delay needs (none without delay)
    P = discretize(dm.to_statespace(), dt)
    n = 2 * dm.n_modes
    Ad, C = P.A[:n, :n], P.C[:, :n]
    Bx, Axs = P.B[:n], P.A[:n, n:]
    Ass, Bs = P.A[n:, n:], P.B[n:]
    ds = P.n_states - n
    m, l = P.n_inputs, P.n_outputs
    nr = rigid.size
    rigid_d = dm.indices("rigid")
    Cr = C[:, 2 * rigid_d]  # output columns of the rigid positions
    E = np.linalg.pinv(Cr)  # outputs -> rigid coordinates
    ni = nr if integral_ratio else 0

    # design state z = [x, s, u_a, xi]; known to the controller: s, u_a, xi
    iu, ii = n + ds, n + ds + m
    N = ii + ni
    A = np.zeros((N, N))
    B = np.zeros((N, m))
    A[:n, :n], A[:n, n:iu], A[:n, iu:ii] = Ad, Axs, Bx
    A[n:iu, n:iu], A[n:iu, iu:ii] = Ass, Bs
    B[iu:ii] = np.eye(m)
    if ni:
        A[ii:, :n] = dt * E @ C
        A[ii:, ii:] = np.eye(ni)

    # Rigid axes first, decoupled through the rigid input rows (v = B_r u, q_k'' = v_k): one
    # single-input chain [q, q', past v (model delay), v_a, xi] per axis, whose placement is
    # unique (exact for equal input delays; the mean delay otherwise).
    Br = dm.b[rigid_d]
    Br_inv = np.linalg.pinv(Br)
    fb, ob = [], []
    jitter = 1.0 + 1e-2 * np.arange(nr)   # keeps repeated targets distinct (simple poles)
    delay_poles = iter(np.exp(-2 * np.pi * delay_pole_hz * (1.0 + 1e-2 * np.arange(m + ds)) * dt))
    Fv = np.zeros((nr, N))
    Lr = np.zeros((n, nr))
    axis = discretize(StateSpaceModel([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]], 0.0,
                                      float(np.mean(dm.input_delay))), dt)
    na = axis.n_states
    dc = min(na - 2, ds // m)       # past inputs of the chain that exist in the full model
    chain = np.zeros((na + 1 + (1 if ni else 0),) * 2)
    chain[:na, :na], chain[:na, na] = axis.A, axis.B[:, 0]
    if ni:
        chain[-1, 0], chain[-1, -1] = dt, 1.0
    b_chain = np.eye(chain.shape[0])[na]
    for k, i in enumerate(rigid_d):
        wb = bandwidth_hz * scale[k] * jitter[k]
        pk = _pair(wb, rigid_damping, dt) + [next(delay_poles) for _ in range(na - 2 + 1)]
        if ni:
            pk.append(np.exp(-2 * np.pi * wb / integral_ratio * dt))
        f = _place_siso(chain, b_chain, pk, "state feedback")[0]
        Fv[k, 2 * i], Fv[k, 2 * i + 1] = f[0], f[1]
        for lag in range(1, dc + 1):
            Fv[k, n + (lag - 1) * m:n + lag * m] = f[1 + lag] * Br[k]
        Fv[k, iu:ii] = f[na] * Br[k]
        if ni:
            Fv[k, ii + k] = f[na + 1]
        fb += pk
        po = _pair(observer_ratio * wb, obs_rigid, dt)
        lo = _place_siso(np.array([[1.0, dt], [0.0, 1.0]]).T, np.array([1.0, 0.0]), po, "observer")[0]
        Lr[2 * i, k], Lr[2 * i + 1, k] = lo[0], lo[1]
        ob += po
    # remaining delayed-input states (inputs beyond the rigid axes, unequal delays), each
    # driven through one input
    dir_f = {}
    for j in range(nr * (na - 1), m + ds):
        dir_f[len(fb)] = np.eye(m)[j % m]
        fb.append(next(delay_poles))
    F = Br_inv @ Fv
    Lt = (Lr @ E).T  # dual gain: eig(Ad^T - C^T Lt) = eig(Ad - L C), L = Lt^T
    # Then each flexible pair, with a chosen force (output-injection) direction for its
    # closed-loop eigenvector, solved exactly together with the rigid eigenvectors of the
    # decoupled design (parametric Sylvester method).
    dir_o = {}
    for j, i in enumerate(dm.indices("flexible")):
        f_i = dm.frequency_hz[i]
        tf, to = _pair(f_i, fb_damp[j], dt), _pair(f_i, obs_damp[j], dt)
        dir_f[len(fb)] = _least_rigid(dm.b[i], Br)
        dir_o[len(ob)] = dm.c_q[:, i] + 1j * dm.omega[i] * dm.c_v[:, i]
        fb += tf
        ob += to
    fb, ob = np.array(fb), np.array(ob)
    F = _exact(A, B, F, fb, "state feedback", dir_f)
    Lt = _exact(Ad.T, C.T, Lt, ob, "observer", dir_o)
    M = np.linalg.solve(Ad, Lt.T)

    # controller state xk = [xhat(k|k-1), s, u_a, xi]; input y_k; output u_k
    # xc = xhat + M (y - C xhat);  u = -F [xc, s, u_a, xi]
    # xhat+ = Ad xc + Axs s + Bx u_a;  s+ = Ass s + Bs u_a;  u_a+ = u;  xi+ = xi + dt E y
    Fx = F[:, :n]
    IMC = np.eye(n) - M @ C
    Ak = np.zeros((N, N))
    Bk = np.zeros((N, l))
    Ck = -F.copy()
    Ck[:, :n] = -Fx @ IMC
    Dk = -Fx @ M
    Ak[:n, :n], Ak[:n, n:iu], Ak[:n, iu:ii] = Ad @ IMC, Axs, Bx
    Bk[:n] = Ad @ M
    Ak[n:iu, n:iu], Ak[n:iu, iu:ii] = Ass, Bs
    Ak[iu:ii] = Ck       # u_a(k+1) = u(k)
    Bk[iu:ii] = Dk
    if ni:
        Ak[ii:, ii:] = np.eye(ni)
        Bk[ii:] = dt * E
    K = LinearController(Ak, Bk, Ck, Dk, dt, model.output_names, model.input_names,
                         name=f"pole placement {bandwidth_hz:g} Hz")
    return PolePlacementDesign(K, A, B, F, fb, Ad, Bx, C, M, ob, dm)


def pole_placement(model: ModalModel, fs: float, *, bandwidth_hz: float, flexible_damping=0.15,
                   **options) -> LinearController:
    """Modal pole-placement controller (see :func:`pole_placement_design` for the options).

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> K = pole_placement(paper_model(), 1e4, bandwidth_hz=150.0)
    >>> K.n_inputs, K.n_outputs
    (6, 6)
    """
    return pole_placement_design(model, fs, bandwidth_hz=bandwidth_hz, flexible_damping=flexible_damping,
                                 **options).controller


