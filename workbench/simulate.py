"""The closed loop of a stage and a discrete controller, in time and in frequency.

The loop (the paper's Figure 3), for ``n_exp`` parallel experiments::

    y_k   = sim.output()                    measured plant output at sample k
    e_k   = y_k - r2_k                      what the controller is fed (setpoint r2)
    u_k   = uc_k + r1_k                     plant input: controller output + r1
    sim.step(u_k)                           u_k held over [k, k+1)
    uc_{k+1} = K(e_0 .. e_k)                computed at k, applied from k+1

so the controller's output reaches the plant one sample after the measurement it was
computed from (one sample of computation delay; ``uc_0 = 0``). :func:`simulate_closed_loop`
runs it with any :class:`~workbench.models.Controller` (``reset`` / ``step``).

The same loop in the frequency domain, with ``z = exp(j 2 pi f / fs)``, ``G(z)`` the exact
zero-order-hold plant (:func:`plant_model`: input delays, fractional ones included, as
states) and ``K(z)`` a :class:`~workbench.models.LinearController`, is evaluated once, by
:func:`closed_loop_response`::

    L = -G z^-1 K     S = (I + L)^-1     T = I - S     (output loop gain, sensitivities)
    y = S G r1 + T r2                   (S G: process sensitivity)

:func:`closed_loop_matrix` is its state matrix. The loop analysis
(:mod:`workbench.analysis`) and the experiment design use these. All time signals are
``(n_exp, n_samples, n)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._checks import integer
from .errors import ConfigError, ControllerError, ModelError
from .models import Controller, LinearController, ModalModel, StateSpaceModel

__all__ = ["ClosedLoopResult", "LoopResponse", "ClosedLoopResponse", "simulate_closed_loop", "plant_model",
           "closed_loop_response", "measured_loop_response", "closed_loop_matrix"]


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """Time-domain signals of a closed-loop simulation.

    Attributes
    ----------
    t : ndarray, shape (n_samples,)
        Sample times in seconds.
    r1 : ndarray, shape (n_exp, n_samples, m)
        Signal added at the plant input (feedforward force or excitation).
    r2 : ndarray, shape (n_exp, n_samples, l)
        Setpoint (reference) of the measured outputs.
    u : ndarray, shape (n_exp, n_samples, m)
        Plant input actually applied over ``[k, k+1)``: ``uc + r1``.
    uc : ndarray, shape (n_exp, n_samples, m)
        Controller output applied at sample ``k`` (computed at ``k - 1``).
    y : ndarray, shape (n_exp, n_samples, l)
        Measured plant output.
    e : ndarray, shape (n_exp, n_samples, l)
        Servo error ``r2 - y`` (the controller is fed ``-e``).
    fs : float
        Sample rate in Hz.
    """

    t: np.ndarray
    r1: np.ndarray
    r2: np.ndarray
    u: np.ndarray
    uc: np.ndarray
    y: np.ndarray
    e: np.ndarray
    fs: float

    @property
    def n_experiments(self) -> int:
        return self.y.shape[0]

    @property
    def n_samples(self) -> int:
        return self.y.shape[1]


def _signal(value, name: str, n_channels: int, n_samples: int | None) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[2] != n_channels or (n_samples is not None and arr.shape[1] != n_samples):
        want = f"(n_exp, {n_samples if n_samples is not None else 'n_samples'}, {n_channels})"
        raise ConfigError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: expected finite values, found NaN/Inf")
    return arr


def simulate_closed_loop(
    stage,
    controller,
    n_samples: int,
    *,
    r1=None,
    r2=None,
    fs: float | None = None,
    rng: np.random.Generator | int | None = None,
    progress: bool = False,
) -> ClosedLoopResult:
    """Simulate ``stage`` in closed loop with ``controller`` (see the module docstring).

    Parameters
    ----------
    stage : Stage
        Anything with ``simulator(fs, n_batch, rng)``, ``input_names`` and ``output_names``.
    controller : Controller
        Discrete controller from measured ``y - r2`` to plant input (a
        :class:`~workbench.models.LinearController` or anything implementing the
        :class:`~workbench.models.Controller` protocol); its ``dt`` sets the rate.
    n_samples : int
        Number of samples to simulate.
    r1 : array_like, shape (n_exp, n_samples, m), optional
        Added at the plant input. A 2-D array is one experiment.
    r2 : array_like, shape (n_exp, n_samples, l), optional
        Setpoint of the outputs.
    fs : float, optional
        Sample rate in Hz; must equal ``1 / controller.dt`` if given.
    rng : Generator or int, optional
        Passed to the stage simulator (noise, disturbances).
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    ClosedLoopResult

    Examples
    --------
    >>> from workbench.baseline import baseline_controller
    >>> from workbench.stage import Stage
    >>> st = Stage()
    >>> K = baseline_controller(st.model, 10_000.0)
    >>> r2 = np.zeros((1, 2000, 6)); r2[0, 100:, 0] = 1e-6
    >>> res = simulate_closed_loop(st, K, 2000, r2=r2)
    >>> bool(abs(res.y[0, -1, 0] - 1e-6) < 2e-7)
    True
    """
    m, l = len(stage.input_names), len(stage.output_names)
    n = integer(n_samples, "n_samples", ConfigError, low=1)
    if not isinstance(controller, Controller):
        raise ConfigError(f"controller: expected a Controller (dt, input_names, output_names, reset, step), "
                          f"got {type(controller).__name__}")
    n_in, n_out = len(controller.input_names), len(controller.output_names)
    if n_in != l or n_out != m:
        raise ConfigError(
            f"controller: expected {l} inputs (measured outputs) and {m} outputs (plant inputs), "
            f"got {n_in} and {n_out}"
        )
    fs_k = 1.0 / controller.dt
    if fs is not None and not np.isclose(float(fs), fs_k, rtol=1e-9):
        raise ConfigError(f"fs: expected the controller's rate {fs_k:g} Hz, got {fs}")
    r1a = _signal(r1, "r1", m, n)
    r2a = _signal(r2, "r2", l, n)
    sizes = {a.shape[0] for a in (r1a, r2a) if a is not None}
    if len(sizes) > 1:
        raise ConfigError(f"r1, r2: expected the same number of experiments, got {r1a.shape[0]} and {r2a.shape[0]}")
    n_exp = sizes.pop() if sizes else 1
    r1a = np.zeros((n_exp, n, m)) if r1a is None else r1a
    r2a = np.zeros((n_exp, n, l)) if r2a is None else r2a

    sim = stage.simulator(fs_k, n_exp, rng)
    r1t = np.ascontiguousarray(r1a.transpose(1, 0, 2))
    r2t = np.ascontiguousarray(r2a.transpose(1, 0, 2))
    linear = isinstance(controller, LinearController) and type(controller).step is LinearController.step
    if linear and getattr(sim, "is_linear", False):
        y, uc = _linear_loop(sim, controller, r1t, r2t, progress)
        return ClosedLoopResult(t=np.arange(n) / fs_k, r1=r1a, r2=r2a, u=uc + r1a, uc=uc, y=y, e=r2a - y, fs=fs_k)
    y = np.empty((n, n_exp, l))
    uc = np.empty((n, n_exp, m))
    # a LinearController's own step, unrolled with pre-transposed matrices for speed; a subclass
    # with its own step (e.g. a constrained controller that is also its linear equivalent) runs it
    if linear:
        AkT, BkT, CkT, DkT = (np.ascontiguousarray(M.T) for M in (controller.Ak, controller.Bk, controller.Ck,
                                                                   controller.Dk))
        xk = np.zeros((n_exp, controller.n_states))
    else:
        xk = controller.reset(n_exp)
    uc_k = np.zeros((n_exp, m))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc="closed loop", unit="sample", unit_scale=True, leave=False)
    chunk = max(1, n // 100)
    for k in range(n):
        yk = sim.output()
        y[k] = yk
        uc[k] = uc_k
        sim.step(uc_k + r1t[k])
        ek = yk - r2t[k]
        if linear:
            uc_k = xk @ CkT + ek @ DkT
            xk = xk @ AkT + ek @ BkT
        else:
            xk, uc_k = controller.step(xk, ek)
            uc_k = np.asarray(uc_k, dtype=float)
            if uc_k.shape != (n_exp, m):
                raise ConfigError(f"controller: step must return u of shape ({n_exp}, {m}), got {uc_k.shape}")
        if bar is not None and (k + 1) % chunk == 0:
            bar.update(chunk)
    if bar is not None:
        bar.update(n - bar.n)
        bar.close()
    y = y.transpose(1, 0, 2)
    uc = uc.transpose(1, 0, 2)
    return ClosedLoopResult(t=np.arange(n) / fs_k, r1=r1a, r2=r2a, u=uc + r1a, uc=uc, y=y, e=r2a - y, fs=fs_k)



def _linear_loop(sim, K: LinearController, r1t: np.ndarray, r2t: np.ndarray,
                 progress: bool) -> tuple[np.ndarray, np.ndarray]:
    """The sample loop of :func:`simulate_closed_loop` for a linear stage and controller, as one
    linear recursion ``s[k+1] = s[k] F + w[k] G`` of the loop's whole state.

    ``s = [x, x_K, u_c, u[k-1], ..., u[k-D]]``: the plant state, the controller state, the
    controller output held for the next sample (the one-sample computation delay) and the plant
    inputs the input delays still need; ``w = [r1, noise - r2, disturbance]``. Returns ``y`` and
    ``u_c``, each ``(n_exp, n, .)``.
    """
    n, b, m = r1t.shape
    l = r2t.shape[2]
    Ad, late, early, N, C, Bd = sim.linear_step()
    noise, dist = sim.random_inputs(n)
    nx, nk = Ad.shape[0], K.n_states
    has_early = bool(np.any(early))
    D = int(N.max()) + (1 if has_early else 0)               # past inputs the delays reach
    ix, ik, iu = slice(0, nx), slice(nx, nx + nk), slice(nx + nk, nx + nk + m)

    def ih(j):                                                # u[k-j], j = 1..D
        return slice(nx + nk + j * m, nx + nk + (j + 1) * m)

    ns = nx + nk + m + D * m

    def P(j):                                                 # u[k-j] -> x[k+1] (row form)
        return (np.diag((N == j).astype(float)) @ late.T + np.diag((N + 1 == j).astype(float)) @ early.T)

    F = np.zeros((ns, ns))
    F[ix, ix] = Ad.T
    F[ix, ik] = C.T @ K.Bk.T
    F[ix, iu] = C.T @ K.Dk.T
    F[ik, ik] = K.Ak.T
    F[ik, iu] = K.Ck.T
    F[iu, ix] = P(0)                                          # u[k] = u_c[k] + r1[k]
    for j in range(1, D + 1):
        F[ih(j), ix] = P(j)
        if j < D:
            F[ih(j), ih(j + 1)] = np.eye(m)
    if D:
        F[iu, ih(1)] = np.eye(m)
    G1 = np.zeros((m, ns))
    G1[:, ix] = P(0)
    if D:
        G1[:, ih(1)] = np.eye(m)
    Gv = np.zeros((l, ns))
    Gv[:, ik], Gv[:, iu] = K.Bk.T, K.Dk.T
    v = -r2t if noise is None else noise - r2t
    W = r1t @ G1 + v @ Gv
    if dist is not None:
        W[:, :, ix] += dist @ Bd.T
    keep = np.r_[np.arange(nx), np.arange(nx + nk, nx + nk + m)]       # x and u_c: what is returned
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc="closed loop", unit="sample", unit_scale=True, leave=False)
    S = _recursion(F, W, keep, bar)
    if bar is not None:
        bar.update(n - bar.n)
        bar.close()
    y = S[:, :, :nx] @ C.T
    if noise is not None:
        y += noise
    return y.transpose(1, 0, 2), S[:, :, nx:].transpose(1, 0, 2).copy()


_CHUNK = 8192


def _recursion(F: np.ndarray, W: np.ndarray, keep: np.ndarray, bar=None) -> np.ndarray:
    """``s[k][..., keep]`` of ``s[k+1] = s[k] F + W[k]``, ``s[0] = 0``: ``(n, b, keep.size)``."""
    n, b, ns = W.shape
    S = np.empty((n + 1, b, ns))
    S[0] = 0.0
    S[1:] = W
    for k in range(n):
        S[k + 1] += S[k] @ F
        if bar is not None and (k + 1) % _CHUNK == 0:
            bar.update(_CHUNK)
    return S[:n, :, keep]


# -- the loop in the frequency domain ------------------------------------------------------
def plant_model(plant, fs: float) -> StateSpaceModel:
    """The discrete plant seen by the controller: ``Stage``, ``ModalModel`` or ``StateSpaceModel``.

    A ``Stage`` (anything with ``linear_model()``) contributes its linear model with every
    linear effect; a continuous model is discretized exactly by ZOH at ``fs``
    (:meth:`~workbench.models.StateSpaceModel.c2d`, input delays as states); a discrete one
    must already be at ``1 / fs``.
    """
    if hasattr(plant, "linear_model"):
        lin = plant.linear_model()
    elif isinstance(plant, ModalModel):
        lin = plant.to_statespace()
    elif isinstance(plant, StateSpaceModel):
        lin = plant
    else:
        raise ModelError(f"stage_or_model: expected a Stage, ModalModel or StateSpaceModel, got {type(plant).__name__}")
    if not fs > 0:
        raise ControllerError(f"fs: expected a sample rate > 0 Hz, got {fs}")
    dt = 1.0 / fs
    if lin.is_discrete:
        if not np.isclose(lin.dt, dt, rtol=1e-9):
            raise ModelError(f"model: expected a continuous model or dt = {dt}, got dt = {lin.dt}")
        return lin
    return lin.c2d(dt)


def _loop_rate(controller: LinearController, fs: float | None) -> float:
    if not isinstance(controller, LinearController):
        raise ControllerError(f"controller: expected a LinearController, got {type(controller).__name__}")
    if fs is None:
        return 1.0 / controller.dt
    if not fs > 0:
        raise ControllerError(f"fs: expected a sample rate > 0 Hz, got {fs}")
    return float(fs)


def _check_pair(G: StateSpaceModel, K: LinearController) -> None:
    if not np.isclose(G.dt, K.dt, rtol=1e-9):
        raise ControllerError(f"controller: expected dt = {G.dt:g} s (the loop's sample time), got {K.dt:g} s")
    if K.n_inputs != G.n_outputs or K.n_outputs != G.n_inputs:
        raise ControllerError(
            f"controller: expected {G.n_outputs} inputs and {G.n_inputs} outputs to match the plant, "
            f"got {K.n_inputs} inputs and {K.n_outputs} outputs")


@dataclass(frozen=True, eq=False)
class LoopResponse:
    """Frequency responses of the closed loop, each ``(n_freq, ., .)``, frequencies in Hz.

    Attributes
    ----------
    f_hz : ndarray, shape (n_freq,)
    G : ndarray, shape (n_freq, l, m)
        The discrete plant.
    K : ndarray, shape (n_freq, m, l)
        The controller including the one-sample computation delay ``z^-1``.
    L : ndarray, shape (n_freq, l, l)
        Output loop gain ``-G z^-1 K``.
    S, T : ndarray, shape (n_freq, l, l)
        Sensitivity ``(I + L)^-1`` and complementary sensitivity ``I - S``.
    SG : ndarray, shape (n_freq, l, m)
        Process sensitivity (force at the plant input to position).
    output_names : tuple of str

    The simulator's names for the same responses (:func:`simulate_closed_loop`'s ``r1``,
    ``r2`` entries): ``r1_y = S G``, ``r2_y = T``, ``r1_u`` (input sensitivity
    ``(I - z^-1 K G)^-1``) and ``r2_u = -r1_u z^-1 K``.
    """

    f_hz: np.ndarray
    G: np.ndarray
    K: np.ndarray
    L: np.ndarray
    S: np.ndarray
    T: np.ndarray
    SG: np.ndarray
    output_names: tuple[str, ...] = ()

    @property
    def sigma_S(self) -> np.ndarray:
        """Singular values of ``S`` per frequency, ``(n_freq, l)``, largest first."""
        return np.linalg.svd(self.S, compute_uv=False)

    @property
    def r1_y(self) -> np.ndarray:
        """``r1 -> y``: the process sensitivity ``S G``."""
        return self.SG

    @property
    def r2_y(self) -> np.ndarray:
        """``r2 -> y``: the complementary sensitivity ``T``."""
        return self.T

    @property
    def r1_u(self) -> np.ndarray:
        """``r1 -> u``: the input sensitivity ``(I - z^-1 K G)^-1``."""
        m = self.G.shape[2]
        return np.linalg.inv(np.eye(m)[None] - self.K @ self.G)

    @property
    def r2_u(self) -> np.ndarray:
        """``r2 -> u``: ``-(I - z^-1 K G)^-1 z^-1 K``."""
        return -self.r1_u @ self.K


#: The simulator's name for :class:`LoopResponse`.
ClosedLoopResponse = LoopResponse


def closed_loop_response(plant, controller: LinearController, f_hz, *, fs: float | None = None) -> LoopResponse:
    """The closed loop of :func:`simulate_closed_loop` at frequencies ``f_hz`` (Hz).

    The one frequency-domain evaluation of the loop (the module docstring has the formulas).

    Parameters
    ----------
    plant : Stage, ModalModel or StateSpaceModel
        Continuous-time plant (discretized exactly by ZOH, input delays as states, see
        :func:`plant_model`), a discrete one at the loop's rate, or a stage (its
        ``linear_model()``).
    controller : LinearController
    f_hz : array_like
        Frequencies in Hz.
    fs : float, optional
        Sample rate in Hz; default ``1 / controller.dt`` (if given, the controller must run at it).

    Returns
    -------
    LoopResponse

    Examples
    --------
    >>> from workbench.baseline import baseline_controller
    >>> from workbench.stage import Stage
    >>> st = Stage()
    >>> r = closed_loop_response(st, baseline_controller(st.model, 10_000.0), [1.0, 30.0])
    >>> r.S.shape, bool(abs(r.S[0, 0, 0]) < 0.01)        # |S| small well below 30 Hz
    ((2, 6, 6), True)
    """
    fs = _loop_rate(controller, fs)
    G_d = plant_model(plant, fs)
    _check_pair(G_d, controller)
    f = np.asarray(f_hz, float).reshape(-1)
    return _loop(f, G_d.frequency_response(f), controller, fs, tuple(G_d.output_names))


def _loop(f: np.ndarray, G: np.ndarray, controller: LinearController, fs: float, names) -> LoopResponse:
    z = np.exp(2j * np.pi * f / fs)
    K = controller.frequency_response(f) / z[:, None, None]
    L = -G @ K
    eye = np.eye(G.shape[1])[None]
    S = np.linalg.inv(eye + L)
    return LoopResponse(f, G, K, L, S, eye - S, S @ G, tuple(names))


def measured_loop_response(f_hz, G, controller: LinearController, *, output_names=()) -> LoopResponse:
    """The loop of :func:`closed_loop_response` closed on a measured discrete response ``G``.

    Parameters
    ----------
    f_hz : array_like, shape (n_freq,)
        Frequencies in Hz of the measurement.
    G : array_like, shape (n_freq, l, m)
        The measured response from the plant input to the output at the controller's rate
        (a sampled measurement holds the ZOH and any delay already).
    controller : LinearController
    output_names : sequence of str

    Returns
    -------
    LoopResponse
    """
    f = np.asarray(f_hz, float).reshape(-1)
    H = np.asarray(G, complex)
    if H.ndim != 3 or H.shape[0] != f.size:
        raise ModelError(f"G: expected shape (n_freq, l, m) with n_freq = {f.size}, got {H.shape}")
    if controller.n_inputs != H.shape[1] or controller.n_outputs != H.shape[2]:
        raise ControllerError(f"controller: expected {H.shape[1]} inputs and {H.shape[2]} outputs to match the "
                              f"measured plant, got {controller.n_inputs} inputs and {controller.n_outputs} outputs")
    return _loop(f, H, controller, 1.0 / controller.dt, tuple(output_names))


def closed_loop_matrix(plant, controller: LinearController, fs: float | None = None) -> np.ndarray:
    """State matrix of the loop, state ``[x_plant, u_applied, x_controller]``.

    ``x+ = Ad x + Bd u_a``, ``y = C x + D u_a``, ``u_a+ = Ck xk + Dk y``, ``xk+ = Ak xk + Bk y``
    (the plant from :func:`plant_model`). The controller's output is applied one sample later,
    so a plant feedthrough ``D`` (an identified model) makes no algebraic loop.
    """
    fs = _loop_rate(controller, fs)
    G = plant_model(plant, fs)
    _check_pair(G, controller)
    P, K = G.delays_as_states().with_computation_delay(), controller   # state [x, (past inputs,) u_a]
    return np.block([[P.A + P.B @ K.Dk @ P.C, P.B @ K.Ck], [K.Bk @ P.C, K.Ak]])
