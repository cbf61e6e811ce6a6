"""Switchable non-idealities of the simulated stage.

Every effect is a frozen dataclass with named, validated parameters. Combine them as
``Stage(effects=(...))`` or ``stage.with_effects(...)``. There are three groups:

* **Linear** effects change :meth:`workbench.stage.Stage.linear_model` and hence every
  frequency response: :class:`InputDelay`, :class:`ActuatorLowpass`, :class:`ExtraMode`,
  :class:`ParasiticStiffness`, :class:`SensorCrosstalk`, :class:`ActuatorGainError`,
  :class:`ModeShift`, :class:`Payload`. All but the low-pass keep the paper's modal form
  (:meth:`~workbench.stage.Stage.linear_modal`).
* **Nonlinear** effects act only in time-domain simulation: :class:`CoulombFriction`,
  :class:`ForceRipple` (forces on a rigid-body mode) and :class:`Quantization` (of the
  measured outputs).
* **Random** effects draw from the simulator's generator, reproducible by seed:
  :class:`MeasurementNoise`, :class:`ForceDisturbance`.

Forces of the nonlinear effects are expressed as **modal accelerations** of the rigid-body
mode they act on (stage units / s^2): the force ``f`` enters as ``q'' = b u + f`` for that
mode. For the paper's stage, ``b[axis, axis]`` (about 7.5e5 for x) converts: one unit of
actuator input along an axis gives roughly that modal acceleration.

:func:`parse_effect` turns command-line text such as ``delay:seconds=1e-4`` into an effect;
:data:`EFFECTS` lists every name for ``--help``.

Examples
--------
>>> parse_effect("mode_shift:mode=m1,frequency_scale=0.97")
ModeShift(mode='m1', frequency_scale=0.97, damping_scale=1.0)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ._effect_params import (
    check_label,
    check_scalar,
    check_vector,
    per_channel,
    resolve_flexible_mode,
    resolve_rigid_axis,
)
from .errors import ConfigError
from .models import ModalModel

__all__ = [
    "Effect", "InputDelay", "ActuatorLowpass", "ExtraMode", "ParasiticStiffness", "SensorCrosstalk",
    "ActuatorGainError", "ModeShift", "Payload", "CoulombFriction", "ForceRipple", "MeasurementNoise",
    "ForceDisturbance", "Quantization", "EFFECTS", "parse_effect", "describe_effects",
]


# -- base -----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, repr=False)
class Effect:
    """Base class of the stage's non-idealities.

    ``group`` says where the effect acts: ``"modal"`` (changes the modal model),
    ``"actuator"`` (adds actuator states), ``"force"`` (nonlinear force on a rigid mode),
    ``"sensor"`` or ``"random"`` (simulation only).
    """

    name: ClassVar[str] = ""
    group: ClassVar[str] = ""
    summary: ClassVar[str] = ""

    def apply_modal(self, model: ModalModel) -> ModalModel:
        """The modal model with this (linear, modal) effect applied; others return it unchanged."""
        return model

    def __eq__(self, other) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(np.array_equal(np.asarray(getattr(self, f.name), dtype=object),
                                  np.asarray(getattr(other, f.name), dtype=object))
                   for f in dataclasses.fields(self))

    __hash__ = None  # type: ignore[assignment]

    def _items(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is not None:
                yield f.name, v

    def __repr__(self) -> str:
        def fmt(v):
            if isinstance(v, np.ndarray):
                return repr(float(v)) if v.ndim == 0 else repr(v.tolist())
            return repr(v)

        return f"{type(self).__name__}({', '.join(f'{k}={fmt(v)}' for k, v in self._items())})"

    def to_text(self) -> str:
        """The effect in :func:`parse_effect` syntax (exact round trip)."""
        def fmt(v):
            if isinstance(v, (tuple, list)):
                return ";".join(str(x) for x in v)
            if isinstance(v, np.ndarray):
                return ";".join(repr(float(x)) for x in v.reshape(-1))
            return repr(float(v)) if isinstance(v, float) else str(v)

        return f"{self.name}:" + ",".join(f"{k}={fmt(v)}" for k, v in self._items())


# -- linear effects -------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, repr=False)
class InputDelay(Effect):
    """Transport / computation delay of the plant inputs.

    Parameters
    ----------
    seconds : float or sequence of float
        Delay in seconds, one value for every input or one per input (>= 0). Several
        delays add. In simulation fractional samples are exact (split zero-order hold).
    """

    seconds: float | np.ndarray
    name: ClassVar[str] = "delay"
    group: ClassVar[str] = "modal"
    summary: ClassVar[str] = "input delay; seconds=S (scalar or one per input, ';'-separated)"

    def __post_init__(self) -> None:
        object.__setattr__(self, "seconds", check_vector(self.seconds, "delay.seconds", low=0.0))

    def apply_modal(self, model: ModalModel) -> ModalModel:
        tau = per_channel(self.seconds, model.n_inputs, "delay.seconds", "input")
        return dataclasses.replace(model, input_delay=model.input_delay + tau)


@dataclass(frozen=True, eq=False, repr=False)
class ActuatorLowpass(Effect):
    """First-order low-pass ``1 / (1 + s / (2 pi f_c))`` on actuator inputs (adds one state each).

    Parameters
    ----------
    cutoff_hz : float or sequence of float
        -3 dB frequency in Hz (> 0); a scalar or one value per selected input.
    inputs : sequence of str or int, optional
        The filtered inputs (names or 0-based indices); all inputs by default.
    """

    cutoff_hz: float | np.ndarray
    inputs: tuple | None = None
    name: ClassVar[str] = "lowpass"
    group: ClassVar[str] = "actuator"
    summary: ClassVar[str] = "first-order actuator low-pass; cutoff_hz=F[,inputs=u1;u3]"

    def __post_init__(self) -> None:
        object.__setattr__(self, "cutoff_hz", check_vector(self.cutoff_hz, "lowpass.cutoff_hz", low=0.0, strict=True))
        if self.inputs is not None:
            raw = (self.inputs,) if isinstance(self.inputs, (str, int, np.integer)) else tuple(self.inputs)
            if not raw:
                raise ConfigError("lowpass.inputs: expected at least one input name or index, got none")
            object.__setattr__(self, "inputs", tuple(check_label(v, "lowpass.inputs") for v in raw))

    def cutoffs(self, input_names) -> np.ndarray:
        """Cut-off in Hz per plant input (``inf`` where not filtered)."""
        names = list(input_names)
        m = len(names)
        if self.inputs is None:
            idx = list(range(m))
        else:
            idx = []
            for v in self.inputs:
                if isinstance(v, int) and 0 <= v < m:
                    idx.append(v)
                elif isinstance(v, str) and v in names:
                    idx.append(names.index(v))
                else:
                    raise ConfigError(f"lowpass.inputs: expected input names {names} or indices 0..{m - 1}, got {v!r}")
            if len(set(idx)) != len(idx):
                raise ConfigError(f"lowpass.inputs: expected distinct inputs, got {list(self.inputs)}")
        fc = per_channel(self.cutoff_hz, len(idx), "lowpass.cutoff_hz", "selected input")
        out = np.full(m, np.inf)
        out[idx] = fc
        return out


@dataclass(frozen=True, eq=False, repr=False)
class ExtraMode(Effect):
    """An additional flexible mode ``q'' + 2 zeta w q' + w^2 q = b u``, ``y += c_q q + c_v q'``.

    Parameters
    ----------
    frequency_hz : float
        Natural frequency in Hz (> 0).
    damping : float
        Damping ratio (> 0).
    b : sequence of float, shape (m,)
        Modal input row.
    c_q : sequence of float, shape (l,)
        Position output column.
    c_v : sequence of float, shape (l,), optional
        Velocity output column (zero by default).
    mode_name : str, optional
        Name of the new mode (default ``extra<k>``).
    """

    frequency_hz: float
    damping: float
    b: np.ndarray
    c_q: np.ndarray
    c_v: np.ndarray | None = None
    mode_name: str | None = None
    name: ClassVar[str] = "extra_mode"
    group: ClassVar[str] = "modal"
    summary: ClassVar[str] = "additional flexible mode; frequency_hz=F,damping=Z,b=..;..,c_q=..;..[,c_v=..]"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "frequency_hz", check_scalar(self.frequency_hz, "extra_mode.frequency_hz", low=0.0, strict=True))
        object.__setattr__(self, "damping", check_scalar(self.damping, "extra_mode.damping", low=0.0, strict=True))
        for key in ("b", "c_q") + (("c_v",) if self.c_v is not None else ()):
            arr = check_vector(getattr(self, key), f"extra_mode.{key}")
            if arr.ndim != 1:
                raise ConfigError(f"extra_mode.{key}: expected a 1-D sequence of numbers, got a scalar")
            object.__setattr__(self, key, arr)
        if self.c_v is not None and self.c_v.shape != self.c_q.shape:
            raise ConfigError(f"extra_mode.c_v: expected {self.c_q.size} values like c_q, got {self.c_v.size}")
        if self.mode_name is not None:
            object.__setattr__(self, "mode_name", str(self.mode_name))

    def apply_modal(self, model: ModalModel) -> ModalModel:
        m, l = model.n_inputs, model.n_outputs
        if self.b.shape != (m,):
            raise ConfigError(f"extra_mode.b: expected {m} values (one per input), got {self.b.size}")
        if self.c_q.shape != (l,):
            raise ConfigError(f"extra_mode.c_q: expected {l} values (one per output), got {self.c_q.size}")
        c_v = np.zeros(l) if self.c_v is None else self.c_v
        name = self.mode_name or f"extra{1 + sum(n.startswith('extra') for n in model.mode_names)}"
        if name in model.mode_names:
            raise ConfigError(f"extra_mode.mode_name: expected a new mode name, got {name!r} (already used)")
        return dataclasses.replace(
            model,
            omega=np.append(model.omega, 2 * np.pi * self.frequency_hz),
            zeta=np.append(model.zeta, self.damping),
            b=np.vstack([model.b, self.b[None]]),
            c_q=np.hstack([model.c_q, self.c_q[:, None]]),
            c_v=np.hstack([model.c_v, c_v[:, None]]),
            kinds=list(model.kinds) + ["flexible" if self.damping < 1 else "real"],
            mode_names=list(model.mode_names) + [name],
        )


@dataclass(frozen=True, eq=False, repr=False)
class ParasiticStiffness(Effect):
    """Parasitic stiffness (e.g. a cable slab) on a rigid-body mode.

    The mode becomes ``q'' + 2 zeta w q' + w^2 q = b u``: below ``frequency_hz`` its response
    is a plateau ``b / w^2`` instead of the double integrator's ``1 / w^2`` growth. The mode
    keeps its name and its kind ``"rigid"`` (it is the suspended rigid body).

    Parameters
    ----------
    axis : str or int
        Rigid-body mode, by name (``"y"``) or 0-based index among the rigid modes.
    frequency_hz : float
        Suspension frequency in Hz (> 0).
    damping : float
        Damping ratio (>= 0).
    """

    axis: str | int
    frequency_hz: float
    damping: float
    name: ClassVar[str] = "parasitic"
    group: ClassVar[str] = "modal"
    summary: ClassVar[str] = "cable-slab stiffness on a rigid axis; axis=y,frequency_hz=F,damping=Z"

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", check_label(self.axis, "parasitic.axis"))
        object.__setattr__(
            self, "frequency_hz", check_scalar(self.frequency_hz, "parasitic.frequency_hz", low=0.0, strict=True))
        object.__setattr__(self, "damping", check_scalar(self.damping, "parasitic.damping", low=0.0))

    def apply_modal(self, model: ModalModel) -> ModalModel:
        i = resolve_rigid_axis(model, self.axis, "parasitic.axis")
        omega, zeta = model.omega.copy(), model.zeta.copy()
        omega[i], zeta[i] = 2 * np.pi * self.frequency_hz, self.damping
        return dataclasses.replace(model, omega=omega, zeta=zeta, kinds=list(model.kinds))


@dataclass(frozen=True, eq=False, repr=False)
class SensorCrosstalk(Effect):
    """Sensor crosstalk ``y_meas = (I + X) y``.

    Parameters
    ----------
    matrix : array_like, shape (l, l)
        The crosstalk matrix ``X`` (usually small, zero diagonal).
    """

    matrix: np.ndarray
    name: ClassVar[str] = "crosstalk"
    group: ClassVar[str] = "modal"
    summary: ClassVar[str] = "sensor crosstalk y=(I+X)y; level=L[,seed=S] (random X) or matrix=row-major ';' list"

    def __post_init__(self) -> None:
        try:
            X = np.array(self.matrix, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"crosstalk.matrix: expected a square real matrix, got {self.matrix!r}") from None
        if X.ndim != 2 or X.shape[0] != X.shape[1] or X.size == 0:
            raise ConfigError(f"crosstalk.matrix: expected a square (l, l) matrix, got shape {X.shape}")
        if not np.all(np.isfinite(X)):
            raise ConfigError("crosstalk.matrix: expected finite values")
        if abs(np.linalg.det(np.eye(X.shape[0]) + X)) < 1e-12:
            raise ConfigError("crosstalk.matrix: expected I + X to be invertible, got a singular I + X")
        X.setflags(write=False)
        object.__setattr__(self, "matrix", X)

    @classmethod
    def random(cls, level: float, rng: np.random.Generator | int | None = None, n_outputs: int = 6) -> SensorCrosstalk:
        """Random off-diagonal crosstalk, entries normal with standard deviation ``level``."""
        level = check_scalar(level, "crosstalk.level", low=0.0)
        n = int(check_scalar(n_outputs, "crosstalk.n_outputs", low=1))
        X = np.random.default_rng(rng).normal(0.0, level, (n, n))
        np.fill_diagonal(X, 0.0)
        return cls(X)

    def apply_modal(self, model: ModalModel) -> ModalModel:
        l = model.n_outputs
        if self.matrix.shape != (l, l):
            raise ConfigError(f"crosstalk.matrix: expected shape ({l}, {l}) for {l} outputs, got {self.matrix.shape}")
        M = np.eye(l) + self.matrix
        return dataclasses.replace(model, c_q=M @ model.c_q, c_v=M @ model.c_v, D=M @ model.D)


@dataclass(frozen=True, eq=False, repr=False)
class ActuatorGainError(Effect):
    """Actuator gain error: input ``j`` acts as ``gains[j] * u_j``.

    Parameters
    ----------
    gains : float or sequence of float
        Gain factor for every input or one per input (> 0; 1 is nominal).
    """

    gains: float | np.ndarray
    name: ClassVar[str] = "gain"
    group: ClassVar[str] = "modal"
    summary: ClassVar[str] = "actuator gain error; gains=G (scalar or one per input, ';'-separated)"

    def __post_init__(self) -> None:
        object.__setattr__(self, "gains", check_vector(self.gains, "gain.gains", low=0.0, strict=True))

    def apply_modal(self, model: ModalModel) -> ModalModel:
        g = per_channel(self.gains, model.n_inputs, "gain.gains", "input")
        return dataclasses.replace(model, b=model.b * g[None], D=model.D * g[None])


@dataclass(frozen=True, eq=False, repr=False)
class ModeShift(Effect):
    """Shift of a flexible mode (e.g. a payload change): ``w -> s_f w``, ``zeta -> s_d zeta``.

    Parameters
    ----------
    mode : str or int
        The flexible mode, by name (``"m1"``) or 0-based index among the flexible modes.
    frequency_scale, damping_scale : float
        Factors on the natural frequency and the damping ratio (> 0).
    """

    mode: str | int
    frequency_scale: float = 1.0
    damping_scale: float = 1.0
    name: ClassVar[str] = "mode_shift"
    group: ClassVar[str] = "modal"
    summary: ClassVar[str] = "flexible-mode shift; mode=m1,frequency_scale=S[,damping_scale=S]"

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", check_label(self.mode, "mode_shift.mode"))
        object.__setattr__(
            self, "frequency_scale",
            check_scalar(self.frequency_scale, "mode_shift.frequency_scale", low=0.0, strict=True))
        object.__setattr__(
            self, "damping_scale", check_scalar(self.damping_scale, "mode_shift.damping_scale", low=0.0, strict=True))

    @classmethod
    def every(cls, model: ModalModel, frequency_scale: float = 1.0, damping_scale: float = 1.0
              ) -> tuple[ModeShift, ...]:
        """One shift per flexible mode of ``model``, all by the same factors: the one way the
        package scales every flexible mode (robustness checks, the demo's shifted stages).

        Examples
        --------
        >>> from workbench.models import paper_model
        >>> [e.mode for e in ModeShift.every(paper_model(), 0.97)]
        [0, 1]
        """
        return tuple(cls(i, frequency_scale, damping_scale) for i in range(model.indices("flexible").size))

    def apply_modal(self, model: ModalModel) -> ModalModel:
        i = resolve_flexible_mode(model, self.mode, "mode_shift.mode")
        omega, zeta = model.omega.copy(), model.zeta.copy()
        omega[i] *= self.frequency_scale
        zeta[i] *= self.damping_scale
        return dataclasses.replace(model, omega=omega, zeta=zeta, kinds=list(model.kinds))


@dataclass(frozen=True, eq=False, repr=False)
class Payload(Effect):
    """A payload on the moving body: every rigid-body mode's ``b`` row scaled by ``scale``.

    The rigid ``b`` rows are the inverse (modal) mass times the actuator geometry, so a payload
    that makes the moving mass ``k`` times heavier is ``scale = 1 / k`` (``0.8``: 25 % heavier).
    The flexible modes are left as they are (shift them with :class:`ModeShift`).

    Parameters
    ----------
    scale : float
        Factor on the rigid ``b`` rows (> 0; 1 is nominal).

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> m = Payload(0.8).apply_modal(paper_model())
    >>> r = m.indices("rigid")
    >>> bool(abs(m.b[r[0], 0] / paper_model().b[r[0], 0] - 0.8) < 1e-12)
    True
    """

    scale: float
    name: ClassVar[str] = "payload"
    group: ClassVar[str] = "modal"
    summary: ClassVar[str] = "payload on the moving body: rigid-mode b rows x scale; scale=S (0.8: 25 % heavier)"

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", check_scalar(self.scale, "payload.scale", low=0.0, strict=True))

    def apply_modal(self, model: ModalModel) -> ModalModel:
        b = model.b.copy()
        b[model.indices("rigid")] *= self.scale
        return dataclasses.replace(model, b=b)


# -- nonlinear forces on a rigid-body mode ----------------------------------------------------
@dataclass(frozen=True, eq=False, repr=False)
class CoulombFriction(Effect):
    """Smooth Coulomb friction ``f = -force * tanh(v / velocity_scale)`` on a rigid-body mode.

    ``force`` is a modal acceleration of that mode (stage units / s^2, see the module
    docstring) and ``v`` its modal velocity (stage units / s). In simulation the force is
    evaluated at the start of each sample and held; its magnitude is limited to ``|v| fs``
    (what stops the motion within one sample), so friction never reverses the motion and a
    steep ``tanh`` (small ``velocity_scale``) does not chatter. Time domain only.

    Parameters
    ----------
    axis : str or int
        Rigid-body mode, by name or 0-based index among the rigid modes.
    force : float
        Saturation level of the friction (>= 0), modal acceleration.
    velocity_scale : float
        Velocity at which ``tanh`` reaches 76 % of saturation (> 0).
    """

    axis: str | int
    force: float
    velocity_scale: float
    name: ClassVar[str] = "friction"
    group: ClassVar[str] = "force"
    summary: ClassVar[str] = ("smooth Coulomb friction -F tanh(v/vs) (modal acceleration); "
                              "axis=y,force=F,velocity_scale=VS")

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", check_label(self.axis, "friction.axis"))
        object.__setattr__(self, "force", check_scalar(self.force, "friction.force", low=0.0))
        object.__setattr__(
            self, "velocity_scale", check_scalar(self.velocity_scale, "friction.velocity_scale", low=0.0, strict=True))

    def modal_force(self, q: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """Force held over one sample of ``dt`` seconds for positions ``q`` and velocities ``v``."""
        f = self.force * np.tanh(v / self.velocity_scale)
        return -np.sign(v) * np.minimum(np.abs(f), np.abs(v) / dt)


@dataclass(frozen=True, eq=False, repr=False)
class ForceRipple(Effect):
    """Position-periodic force ``f = amplitude * sin(2 pi q / pitch)`` on a rigid-body mode.

    Models magnet-pitch force ripple (cogging); ``amplitude`` is a modal acceleration (see the
    module docstring), ``q`` the modal position. Time domain only.

    Parameters
    ----------
    axis : str or int
        Rigid-body mode, by name or 0-based index among the rigid modes.
    amplitude : float
        Ripple amplitude (modal acceleration).
    pitch : float
        Spatial period in stage units (> 0).
    """

    axis: str | int
    amplitude: float
    pitch: float
    name: ClassVar[str] = "ripple"
    group: ClassVar[str] = "force"
    summary: ClassVar[str] = "position-periodic force A sin(2 pi q/pitch); axis=x,amplitude=A,pitch=P"

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", check_label(self.axis, "ripple.axis"))
        object.__setattr__(self, "amplitude", check_scalar(self.amplitude, "ripple.amplitude"))
        object.__setattr__(self, "pitch", check_scalar(self.pitch, "ripple.pitch", low=0.0, strict=True))

    def modal_force(self, q: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """Force held over one sample for positions ``q`` (velocity unused)."""
        return self.amplitude * np.sin(2 * np.pi * q / self.pitch)


# -- sensor and random effects ---------------------------------------------------------------
@dataclass(frozen=True, eq=False, repr=False)
class MeasurementNoise(Effect):
    """White Gaussian noise on the measured outputs (after crosstalk, before quantization).

    Parameters
    ----------
    std : float or sequence of float
        Standard deviation in stage units, for every output or one per output (>= 0).
    """

    std: float | np.ndarray
    name: ClassVar[str] = "noise"
    group: ClassVar[str] = "random"
    summary: ClassVar[str] = "white measurement noise; std=S (scalar or one per output)"

    def __post_init__(self) -> None:
        object.__setattr__(self, "std", check_vector(self.std, "noise.std", low=0.0))


@dataclass(frozen=True, eq=False, repr=False)
class ForceDisturbance(Effect):
    """Low-pass filtered random force at the plant input.

    A first-order discrete low-pass of white noise (pole ``exp(-2 pi cutoff_hz / fs)``),
    scaled so its stationary standard deviation is ``std``; it is added to the actuator
    output (after delay and low-pass, in input units) and held over each sample.

    Parameters
    ----------
    std : float or sequence of float
        Stationary standard deviation in input units, for every input or one per input (>= 0).
    cutoff_hz : float
        Corner frequency of the filter in Hz (> 0).
    """

    std: float | np.ndarray
    cutoff_hz: float
    name: ClassVar[str] = "disturbance"
    group: ClassVar[str] = "random"
    summary: ClassVar[str] = "low-pass random input force; std=S,cutoff_hz=F"

    def __post_init__(self) -> None:
        object.__setattr__(self, "std", check_vector(self.std, "disturbance.std", low=0.0))
        object.__setattr__(
            self, "cutoff_hz", check_scalar(self.cutoff_hz, "disturbance.cutoff_hz", low=0.0, strict=True))


@dataclass(frozen=True, eq=False, repr=False)
class Quantization(Effect):
    """Encoder quantization of the measured outputs: ``y -> resolution * round(y / resolution)``.

    Parameters
    ----------
    resolution : float or sequence of float
        Quantization step in stage units, for every output or one per output (> 0).
    """

    resolution: float | np.ndarray
    name: ClassVar[str] = "quantization"
    group: ClassVar[str] = "sensor"
    summary: ClassVar[str] = "encoder quantization of the outputs; resolution=R"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "resolution", check_vector(self.resolution, "quantization.resolution", low=0.0, strict=True))


# -- registry and parsing ----------------------------------------------------------------------
EFFECTS: dict[str, type[Effect]] = {
    cls.name: cls for cls in (
        InputDelay, ActuatorLowpass, ExtraMode, ParasiticStiffness, SensorCrosstalk, ActuatorGainError,
        ModeShift, Payload, CoulombFriction, ForceRipple, MeasurementNoise, ForceDisturbance, Quantization,
    )
}
"""Every effect by its command-line name."""

_LIST_KEYS = {"seconds", "cutoff_hz", "b", "c_q", "c_v", "gains", "std", "resolution", "matrix"}


def describe_effects() -> str:
    """One line per effect (``name: summary``), for ``--help`` texts."""
    return "\n".join(f"  {name}: {cls.summary}" for name, cls in EFFECTS.items())


def _value(text: str, key: str):
    text = text.strip()
    if key in ("axis", "mode", "inputs"):
        items = [t.strip() for t in text.split(";") if t.strip()]
        vals = [int(t) if t.lstrip("-").isdigit() else t for t in items]
        if key == "inputs":
            return tuple(vals)
        if len(vals) != 1:
            raise ConfigError(f"{key}: expected one name or index, got {text!r}")
        return vals[0]
    if key == "mode_name":
        return text
    parts = [t for t in text.split(";") if t.strip()]
    try:
        nums = [float(t) for t in parts]
    except ValueError:
        listed = " or a ;-separated list" if key in _LIST_KEYS else ""
        raise ConfigError(f"{key}: expected a number{listed}, got {text!r}") from None
    if not nums:
        raise ConfigError(f"{key}: expected a value, got an empty string")
    if len(nums) > 1 and key not in _LIST_KEYS:
        raise ConfigError(f"{key}: expected a single number, got {text!r}")
    return nums[0] if len(nums) == 1 else nums


def parse_effect(text: str) -> Effect:
    """Build an effect from ``"name:key=value,key=value"`` (lists separated by ``;``).

    Examples: ``delay:seconds=1e-4``, ``friction:axis=y,force=200,velocity_scale=1e-4``,
    ``mode_shift:mode=m1,frequency_scale=0.97``, ``crosstalk:level=0.01,seed=3``,
    ``gain:gains=1;1;1.05;1;1;1``, ``lowpass:cutoff_hz=2000,inputs=u1;u3``.
    Unknown names or keys raise :class:`ConfigError` listing the valid ones.
    """
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"effect: expected 'name:key=value,...', got {text!r}")
    name, _, rest = text.strip().partition(":")
    name = name.strip()
    if name not in EFFECTS:
        raise ConfigError(f"effect: expected one of {', '.join(EFFECTS)}, got {name!r}")
    cls = EFFECTS[name]
    allowed = [f.name for f in dataclasses.fields(cls)]
    if cls is SensorCrosstalk:
        allowed = ["matrix", "level", "seed"]
    kwargs: dict = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, val = item.partition("=")
        key = key.strip()
        if not eq:
            raise ConfigError(f"{name}: expected key=value, got {item!r}")
        if key not in allowed:
            raise ConfigError(f"{name}.{key}: unknown parameter; expected one of {', '.join(allowed)}")
        if key in kwargs:
            raise ConfigError(f"{name}.{key}: given twice")
        kwargs[key] = _value(val, f"{name}.{key}".split(".")[-1]) if key != "seed" else val.strip()
    if cls is SensorCrosstalk:
        if "matrix" in kwargs:
            if set(kwargs) != {"matrix"}:
                raise ConfigError("crosstalk: expected either matrix=... or level=...[,seed=...], got both")
            vals = np.atleast_1d(np.asarray(kwargs["matrix"], float))
            n = int(round(np.sqrt(vals.size)))
            if n * n != vals.size:
                raise ConfigError(f"crosstalk.matrix: expected n*n values (row-major), got {vals.size}")
            return SensorCrosstalk(vals.reshape(n, n))
        if "level" not in kwargs:
            raise ConfigError("crosstalk: expected matrix=... or level=...[,seed=...]")
        seed = kwargs.get("seed")
        if seed is not None:
            if not seed.isdigit():
                raise ConfigError(f"crosstalk.seed: expected a non-negative integer, got {seed!r}")
            seed = int(seed)
        return SensorCrosstalk.random(kwargs["level"], seed)
    required = [f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING]
    missing = [k for k in required if k not in kwargs]
    if missing:
        raise ConfigError(f"{name}: missing parameter(s) {', '.join(missing)}")
    return cls(**kwargs)
