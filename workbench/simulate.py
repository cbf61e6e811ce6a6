"""Closed-loop simulation of a stage with a discrete controller, and its predicted response.

The loop (the paper's Figure 3), for ``n_exp`` parallel experiments::

    y_k   = sim.output()                    measured plant output at sample k
    e_k   = y_k - r2_k                      what the controller is fed (setpoint r2)
    u_k   = uc_k + r1_k                     plant input: controller output + r1
    sim.step(u_k)                           u_k held over [k, k+1)
    uc_{k+1} = K(e_0 .. e_k)                computed at k, applied from k+1

so the controller's output reaches the plant one sample after the measurement it was
computed from (one sample of computation delay; ``uc_0 = 0``). The same loop gives, in the
frequency domain with ``z = exp(j 2 pi f / fs)``, ``G`` the zero-order-hold plant and ``K``
the controller,

    y = (I - z^-1 G K)^-1 (G r1 - z^-1 G K r2)

which :func:`closed_loop_response` evaluates. All signals are ``(n_exp, n_samples, n)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError

__all__ = ["ClosedLoopResult", "ClosedLoopResponse", "simulate_closed_loop", "closed_loop_response"]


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
    controller : LinearController
        Discrete controller from measured ``y - r2`` to plant input; its ``dt`` sets the rate.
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
    >>> from workbench import Stage
    >>> from workbench.controllers import baseline_controller
    >>> st = Stage()
    >>> K = baseline_controller(st.model, 10_000.0)
    >>> r2 = np.zeros((1, 2000, 6)); r2[0, 100:, 0] = 1e-6
    >>> res = simulate_closed_loop(st, K, 2000, r2=r2)
    >>> bool(abs(res.y[0, -1, 0] - 1e-6) < 2e-7)
    True
    """
    m, l = len(stage.input_names), len(stage.output_names)
    try:
        n = int(n_samples)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"n_samples: expected a positive integer, got {n_samples!r}") from exc
    if n < 1 or n != n_samples:
        raise ConfigError(f"n_samples: expected a positive integer, got {n_samples!r}")
    if controller.n_inputs != l or controller.n_outputs != m:
        raise ConfigError(
            f"controller: expected {l} inputs (measured outputs) and {m} outputs (plant inputs), "
            f"got {controller.n_inputs} and {controller.n_outputs}"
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
    y = np.empty((n, n_exp, l))
    uc = np.empty((n, n_exp, m))
    r1t = np.ascontiguousarray(r1a.transpose(1, 0, 2))
    r2t = np.ascontiguousarray(r2a.transpose(1, 0, 2))
    # The controller step, unrolled with pre-transposed matrices for speed.
    AkT, BkT, CkT, DkT = (np.ascontiguousarray(M.T) for M in (controller.Ak, controller.Bk, controller.Ck, controller.Dk))
    xk = np.zeros((n_exp, controller.n_states))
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
        uc_k = xk @ CkT + ek @ DkT
        xk = xk @ AkT + ek @ BkT
        if bar is not None and (k + 1) % chunk == 0:
            bar.update(chunk)
    if bar is not None:
        bar.update(n - bar.n)
        bar.close()
    y = y.transpose(1, 0, 2)
    uc = uc.transpose(1, 0, 2)
    return ClosedLoopResult(t=np.arange(n) / fs_k, r1=r1a, r2=r2a, u=uc + r1a, uc=uc, y=y, e=r2a - y, fs=fs_k)


@dataclass(frozen=True, eq=False)
class ClosedLoopResponse:
    """Closed-loop frequency responses, each ``(n_freq, n_out, n_in)``.

    ``r1_y`` (process sensitivity ``S G``), ``r2_y`` (complementary sensitivity), ``r1_u``
    (input sensitivity) and ``r2_u``; ``G`` the discrete plant and ``K`` the controller
    including its one-sample delay ``z^-1``.
    """

    f_hz: np.ndarray
    G: np.ndarray
    K: np.ndarray
    r1_y: np.ndarray
    r2_y: np.ndarray
    r1_u: np.ndarray
    r2_u: np.ndarray


def closed_loop_response(plant, controller, f_hz) -> ClosedLoopResponse:
    """Predicted closed-loop responses of the loop simulated by :func:`simulate_closed_loop`.

    Parameters
    ----------
    plant : StateSpaceModel or ModalModel or Stage
        Continuous-time plant (discretized with a zero-order hold at the controller's rate),
        a discrete one at that rate, or a stage (its ``linear_model()``).
    controller : LinearController
    f_hz : array_like
        Frequencies in Hz.
    """
    from .models import ModalModel, StateSpaceModel

    if hasattr(plant, "linear_model"):
        plant = plant.linear_model()
    if isinstance(plant, ModalModel):
        plant = plant.to_statespace()
    if not isinstance(plant, StateSpaceModel):
        raise ConfigError(f"plant: expected a StateSpaceModel, ModalModel or Stage, got {type(plant).__name__}")
    if plant.is_discrete:
        if not np.isclose(plant.dt, controller.dt, rtol=1e-9):
            raise ConfigError(f"plant: expected dt = {controller.dt:g} s (the controller's), got {plant.dt:g} s")
        disc = plant
    else:
        disc = plant.c2d(controller.dt)
    f = np.asarray(f_hz, dtype=float).reshape(-1)
    G = disc.frequency_response(f)
    z1 = np.exp(-2j * np.pi * f * controller.dt)[:, None, None]
    K = z1 * controller.frequency_response(f)
    l, m = G.shape[1], G.shape[2]
    if K.shape[1:] != (m, l):
        raise ConfigError(f"controller: expected shape ({m}, {l}) to close the loop, got {K.shape[1:]}")
    So = np.linalg.inv(np.eye(l)[None] - G @ K)  # (I - G K)^-1
    r1_y = So @ G
    r2_y = -So @ G @ K
    Si = np.linalg.inv(np.eye(m)[None] - K @ G)
    r1_u = Si
    r2_u = -Si @ K
    return ClosedLoopResponse(f, G, K, r1_y, r2_y, r1_u, r2_u)
