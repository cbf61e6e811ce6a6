"""The simulated stage: a modal model plus switchable non-idealities (:mod:`workbench.effects`).

``Stage()`` is the paper's identified wafer stage with every effect off. Linear effects
change :meth:`Stage.linear_model` (used for frequency responses) and, where they keep the
paper's modal form, :meth:`Stage.linear_modal`; nonlinear and random ones act only in
time-domain simulation through :meth:`Stage.simulator`.

The simulator protocol, used by experiments and closed-loop validation alike::

    sim = stage.simulator(fs, n_batch, rng)   # zero-order hold at fs, n_batch parallel runs
    for k in range(n):
        y = sim.output()                       # (n_batch, l) measured outputs at sample k
        sim.step(u)                            # u (n_batch, m) held over [k, k+1)

Signal chain in the simulator (and, for the linear parts, in :meth:`Stage.linear_model`)::

    u -> input delay -> actuator low-pass -> (+ force disturbance) -> actuator gain -> plant modes
      (+ friction / ripple forces on rigid modes) -> crosstalk (I + X) -> + noise -> quantization

Linear effects are applied in a fixed order, whatever their order in ``effects``: first the
changes to the modes (extra modes, parasitic stiffness, mode shifts, in the order given), then
payloads, actuator gains, sensor crosstalk and delays (which commute). Several delays add, gains and
crosstalk matrices multiply, low-passes cascade.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from . import effects as fx
from ._checks import integer
from ._effect_params import per_channel as _per_channel
from .errors import ConfigError
from .models import ModalModel, StateSpaceModel, paper_model, zoh_delayed
from .models import zoh as _zoh

__all__ = ["Stage", "StageSimulator"]

_STRUCTURE = (fx.ExtraMode, fx.ParasiticStiffness, fx.ModeShift)
_MODAL_IO = (fx.Payload, fx.ActuatorGainError, fx.SensorCrosstalk, fx.InputDelay)


@dataclass(frozen=True, eq=False)
class Stage:
    """A simulated precision stage (default: the paper's 6-DOF wafer stage).

    Parameters
    ----------
    model : ModalModel
        The nominal plant (default :func:`workbench.models.paper_model`).
    effects : tuple of Effect
        Non-idealities switched on (see :mod:`workbench.effects`).

    Examples
    --------
    >>> from workbench.effects import InputDelay, ModeShift
    >>> stage = Stage().with_effects(InputDelay(1e-4), ModeShift("m1", frequency_scale=0.97))
    >>> round(float(stage.linear_modal().frequency_hz[6]), 2)
    890.85
    """

    model: ModalModel = field(default_factory=paper_model)
    effects: tuple = ()

    def __post_init__(self) -> None:
        if not isinstance(self.model, ModalModel):
            raise ConfigError(f"model: expected a ModalModel, got {type(self.model).__name__}")
        effects = (self.effects,) if isinstance(self.effects, fx.Effect) else tuple(self.effects)
        for i, e in enumerate(effects):
            if not isinstance(e, fx.Effect):
                raise ConfigError(f"effects[{i}]: expected an effect from workbench.effects, got {type(e).__name__}")
        object.__setattr__(self, "effects", effects)
        self._linear_parts()  # validates every effect against the model (axes, sizes)
        for e in self.of_type(fx.CoulombFriction, fx.ForceRipple):
            fx.resolve_rigid_axis(self._modal(), e.axis, f"{e.name}.axis")

    # -- composition -----------------------------------------------------------------------
    @property
    def input_names(self) -> tuple[str, ...]:
        return self.model.input_names

    @property
    def output_names(self) -> tuple[str, ...]:
        return self.model.output_names

    def with_effects(self, *effects: fx.Effect) -> Stage:
        """A new stage with ``effects`` added to the current ones."""
        return dataclasses.replace(self, effects=self.effects + tuple(effects))

    def of_type(self, *types: type) -> tuple:
        """The effects that are instances of ``types``, in order."""
        return tuple(e for e in self.effects if isinstance(e, types))

    @property
    def is_linear(self) -> bool:
        """``True`` when no nonlinear or random effect is on."""
        return not self.of_type(fx.CoulombFriction, fx.ForceRipple, fx.Quantization,
                                fx.MeasurementNoise, fx.ForceDisturbance)

    def _modal(self) -> ModalModel:
        model = self.model
        for e in self.of_type(*_STRUCTURE):
            model = e.apply_modal(model)
        for e in self.of_type(*_MODAL_IO):
            model = e.apply_modal(model)
        return model

    def _actuator(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Actuator low-pass chains as ``(Aa, Ba, Ca, Da)`` from u (m) to plant input (m)."""
        m = self.model.n_inputs
        chains = [[] for _ in range(m)]
        for e in self.of_type(fx.ActuatorLowpass):
            for j, fc in enumerate(e.cutoffs(self.input_names)):
                if np.isfinite(fc):
                    chains[j].append(2 * np.pi * fc)
        na = sum(len(c) for c in chains)
        Aa, Ba, Ca, Da = np.zeros((na, na)), np.zeros((na, m)), np.zeros((m, na)), np.eye(m)
        s = 0
        for j, ws in enumerate(chains):
            for r, w in enumerate(ws):
                Aa[s + r, s + r] = -w
                if r == 0:
                    Ba[s, j] = w
                else:
                    Aa[s + r, s + r - 1] = w
            if ws:
                Ca[j, s + len(ws) - 1], Da[j, j] = 1.0, 0.0
            s += len(ws)
        return Aa, Ba, Ca, Da

    def _linear_parts(self) -> tuple[ModalModel, StateSpaceModel]:
        """The modal part (with delays) and the undelayed plant + actuator state space."""
        modal = self._modal()
        plant = dataclasses.replace(modal, input_delay=None).to_statespace()
        Aa, Ba, Ca, Da = self._actuator()
        if Aa.shape[0] == 0:
            return modal, plant
        n, na = plant.n_states, Aa.shape[0]
        A = np.block([[plant.A, plant.B @ Ca], [np.zeros((na, n)), Aa]])
        B = np.vstack([plant.B @ Da, Ba])
        C = np.hstack([plant.C, plant.D @ Ca])
        ss = StateSpaceModel(A, B, C, plant.D @ Da, 0.0, None, plant.input_names, plant.output_names)
        return modal, ss

    # -- linear views ----------------------------------------------------------------------
    def linear_modal(self) -> ModalModel:
        """The modal model with every linear effect applied (input delay included).

        Raises :class:`ConfigError` if an :class:`~workbench.effects.ActuatorLowpass` is on:
        its states are not modes of the paper's form; use :meth:`linear_model` then.
        """
        if self.of_type(fx.ActuatorLowpass):
            raise ConfigError("linear_modal: expected only modal-form effects, got ActuatorLowpass "
                              "(it adds non-modal states); use linear_model()")
        return self._modal()

    def linear_model(self) -> StateSpaceModel:
        """Continuous-time LTI model with every linear effect applied (delay as ``input_delay``).

        States: the modal blocks ``[q_1, q_1', q_2, q_2', ...]`` (paper order, extra modes
        last), then one state per actuator low-pass stage.
        """
        modal, ss = self._linear_parts()
        return dataclasses.replace(ss, input_delay=modal.input_delay)

    def simulator(self, fs: float, n_batch: int = 1, rng: np.random.Generator | int | None = None) -> StageSimulator:
        """A vectorised discrete-time simulator with a zero-order hold at ``fs`` Hz."""
        try:
            fs_ok = float(fs) > 0 and np.isfinite(float(fs))
        except (TypeError, ValueError):
            fs_ok = False
        if not fs_ok:
            raise ConfigError(f"fs: expected a sample rate > 0 Hz, got {fs!r}")
        n_batch = integer(n_batch, "n_batch", ConfigError, low=1)
        return StageSimulator(self, float(fs), n_batch, np.random.default_rng(rng))


class StageSimulator:
    """Steps ``n_batch`` copies of a stage in discrete time (see the module docstring).

    Attributes
    ----------
    x : ndarray, shape (n_batch, n_states)
        The continuous plant state at the current sample (order of :meth:`Stage.linear_model`).
    k : int
        Number of samples stepped since construction or :meth:`reset`.
    disturbance : ndarray, shape (n_batch, m)
        Force disturbance held over the current sample (zeros without ForceDisturbance).
    """

    _BLOCK = 1024  # random samples drawn at a time

    def __init__(self, stage: Stage, fs: float, n_batch: int, rng: np.random.Generator) -> None:
        modal, lin = stage._linear_parts()
        if np.any(lin.D):
            raise ConfigError("stage: the simulator needs a strictly proper plant (D = 0)")
        T = 1.0 / fs
        self.stage, self.fs, self.n_batch, self.rng = stage, fs, n_batch, rng
        n, m, l = lin.n_states, lin.n_inputs, lin.n_outputs
        self.n_states, self.n_inputs, self.n_outputs = n, m, l
        A, B = lin.A, lin.B
        # input delay: integer part by a ring buffer, fractional part by a split ZOH
        Ad, d, theta, B0, B1 = zoh_delayed(A, B, T, modal.input_delay)
        self._Ad = Ad.T.copy()
        self._C = lin.C.T.copy()
        self._d = d
        self._has_old = bool(np.any(theta > 0))
        self._B0, self._B1 = B0.T.copy(), B1.T.copy()
        self._delayed = bool(np.any(d > 0) or self._has_old)
        self._uniform = bool(np.all(d == d[0]))
        self._L = int(d.max()) + 2
        self._cols = np.arange(m)

        # nonlinear forces on rigid modes: modal acceleration enters the velocity state
        self._forces = []
        for e in stage.of_type(fx.CoulombFriction, fx.ForceRipple):
            i = fx.resolve_rigid_axis(modal, e.axis, f"{e.name}.axis")
            Bf = np.zeros((n, 1))
            Bf[2 * i + 1, 0] = 1.0
            self._forces.append((e, 2 * i, 2 * i + 1, _zoh(A, Bf, T)[1][:, 0].copy()))

        # force disturbance at the actuator output (enters the plant states only)
        self._dist = []
        if stage.of_type(fx.ForceDisturbance):
            Bp = np.zeros((n, m))
            k2 = 2 * modal.n_modes
            Bp[:k2] = dataclasses.replace(modal, input_delay=None).to_statespace().B
            self._Bdist = _zoh(A, Bp, T)[1].T.copy()
            for e in stage.of_type(fx.ForceDisturbance):
                std = _per_channel(e.std, m, "disturbance.std", "input")
                a = float(np.exp(-2 * np.pi * e.cutoff_hz * T))
                self._dist.append((a, std * np.sqrt(1 - a * a), std, np.random.default_rng(rng.integers(2**63))))

        # sensor: white noise (independent effects add in variance), then quantizers in order
        noise = [_per_channel(e.std, l, "noise.std", "output") for e in stage.of_type(fx.MeasurementNoise)]
        self._noise_std = np.sqrt(sum(s**2 for s in noise)) if noise else None
        self._noise_rng = np.random.default_rng(rng.integers(2**63)) if noise else None
        self._quant = [_per_channel(e.resolution, l, "quantization.resolution", "output")
                       for e in stage.of_type(fx.Quantization)]
        self.reset()

    # -- the linear sample map -----------------------------------------------------------------
    @property
    def is_linear(self) -> bool:
        """No friction, ripple or quantization: one sample is a linear map of the state, the
        inputs and the random streams (:meth:`linear_step`, :meth:`random_inputs`)."""
        return not self._forces and not self._quant

    def linear_step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """``(Ad, late, early, N, C, Bdist)`` of one sample of the linear simulator:
        ``x[k+1] = Ad x[k] + late u_N[k] + early u_N+1[k] + Bdist w[k]`` (``u_N[k]``: each input
        ``N_j`` samples late, ``w``: the force disturbance) and ``y[k] = C x[k] + noise[k]``."""
        Bd = self._Bdist.T.copy() if self._dist else None
        return self._Ad.T.copy(), self._B0.T.copy(), self._B1.T.copy(), self._d.copy(), self._C.T.copy(), Bd

    def random_inputs(self, n_samples: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The measurement noise ``(n, n_batch, l)`` and force disturbance ``(n, n_batch, m)`` of
        the first ``n_samples`` samples (None without that effect), drawn from the random streams
        exactly as ``n_samples`` calls of :meth:`output` and :meth:`step` draw them; for a
        simulator run outside the step protocol (the linear closed loop of
        :func:`~workbench.simulate.simulate_closed_loop`), which is not stepped afterwards."""
        if self.k != 0 or self._y is not None or self._noise_block is not None:
            raise ConfigError("simulator: random_inputs needs a simulator that has not been stepped")
        n = integer(n_samples, "n_samples", ConfigError, low=1)
        blocks = -(-n // self._BLOCK)
        noise = None
        if self._noise_std is not None:
            shape = (self._BLOCK, self.n_batch, self.n_outputs)
            draws = [self._noise_rng.standard_normal(shape) for _ in range(blocks)]
            noise = self._noise_std * np.concatenate(draws)[:n]
        dist = None
        if self._dist:
            from scipy.signal import lfilter

            dist = np.zeros((n, self.n_batch, self.n_inputs))
            for (a, gain, _, g), s0 in zip(self._dist, self._dist_state):
                w = np.concatenate([g.standard_normal((self._BLOCK, self.n_batch, self.n_inputs))
                                    for _ in range(blocks)])[:n]
                x = np.empty_like(w)
                x[0], x[1:] = s0, gain[None, None] * w[:-1]       # s[k] = a s[k-1] + gain w[k-1], s[0] = s0
                dist += lfilter([1.0], [1.0, -a], x, axis=0)
        return noise, dist

    # -- state -------------------------------------------------------------------------------
    def reset(self, x0: np.ndarray | None = None) -> None:
        """Zero (or set) the plant state and clear the input history; random streams continue."""
        self.x = np.zeros((self.n_batch, self.n_states))
        if x0 is not None:
            self.state = x0
        self.k = 0
        self._hist = np.zeros((self._L, self.n_batch, self.n_inputs))
        self._y = None
        self._noise_block, self._noise_pos = None, 0
        self.disturbance = np.zeros((self.n_batch, self.n_inputs))
        self._dist_state = [std[None] * g.standard_normal((self.n_batch, self.n_inputs))
                            for (_, _, std, g) in self._dist]
        self._dist_blocks = [None] * len(self._dist)
        self._dist_pos = 0
        self._update_disturbance()

    @property
    def state(self) -> np.ndarray:
        """A copy of the plant state, shape ``(n_batch, n_states)``."""
        return self.x.copy()

    @state.setter
    def state(self, x0) -> None:
        x0 = np.asarray(x0, dtype=float)
        if x0.shape == (self.n_states,):
            x0 = np.broadcast_to(x0, (self.n_batch, self.n_states))
        if x0.shape != (self.n_batch, self.n_states) or not np.all(np.isfinite(x0)):
            raise ConfigError(f"state: expected finite values of shape ({self.n_states},) or "
                              f"({self.n_batch}, {self.n_states}), got {x0.shape}")
        self.x = x0.copy()
        self._y = None

    # -- protocol ----------------------------------------------------------------------------
    def noise_free_output(self) -> np.ndarray:
        """Outputs at the current sample after crosstalk, without noise and quantization."""
        return self.x @ self._C

    def output(self) -> np.ndarray:
        """Measured outputs at the current sample, shape ``(n_batch, l)`` (same within a sample)."""
        if self._y is None:
            y = self.x @ self._C
            if self._noise_std is not None:
                if self._noise_block is None or self._noise_pos >= self._BLOCK:
                    self._noise_block = self._noise_rng.standard_normal((self._BLOCK, self.n_batch, self.n_outputs))
                    self._noise_pos = 0
                y = y + self._noise_std * self._noise_block[self._noise_pos]
                self._noise_pos += 1
            for res in self._quant:
                y = res * np.round(y / res)
            self._y = y
        return self._y.copy()

    def step(self, u: np.ndarray) -> None:
        """Advance one sample with inputs ``u`` (n_batch, m) held constant."""
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n_batch, self.n_inputs):
            raise ConfigError(f"u: expected shape ({self.n_batch}, {self.n_inputs}), got {u.shape}")
        if self._y is None and self._noise_std is not None:
            self.output()  # keep the noise sequence aligned with samples even if output() was skipped
        x = self.x
        if not self._delayed:
            x_next = x @ self._Ad + u @ self._B0
        else:
            L, k = self._L, self.k
            self._hist[k % L] = u
            if self._uniform:
                u_new = self._hist[(k - self._d[0]) % L]
                u_old = self._hist[(k - self._d[0] - 1) % L]
            else:
                u_new = self._hist[(k - self._d) % L, :, self._cols].T
                u_old = self._hist[(k - self._d - 1) % L, :, self._cols].T
            if self._has_old:
                x_next = x @ self._Ad + u_new @ self._B0 + u_old @ self._B1
            else:
                x_next = x @ self._Ad + u_new @ self._B0
        for e, iq, iv, bf in self._forces:
            f = e.modal_force(x[:, iq], x[:, iv], 1.0 / self.fs)
            x_next += f[:, None] * bf[None]
        if self._dist:
            x_next += self.disturbance @ self._Bdist
        self.x = x_next
        self.k += 1
        self._y = None
        if self._dist:
            self._advance_disturbance()

    # -- random force --------------------------------------------------------------------------
    def _update_disturbance(self) -> None:
        if self._dist:
            self.disturbance = self._dist_state[0] if len(self._dist) == 1 else sum(self._dist_state)

    def _advance_disturbance(self) -> None:
        if self._dist_pos >= self._BLOCK or self._dist_blocks[0] is None:
            self._dist_blocks = [g.standard_normal((self._BLOCK, self.n_batch, self.n_inputs))
                                 for (_, _, _, g) in self._dist]
            self._dist_pos = 0
        for i, (a, gain, _, _) in enumerate(self._dist):
            self._dist_state[i] = a * self._dist_state[i] + gain[None] * self._dist_blocks[i][self._dist_pos]
        self._dist_pos += 1
        self._update_disturbance()
