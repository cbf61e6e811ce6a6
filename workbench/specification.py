"""What a controller is designed for, and the one check of it: :class:`Specification`, :func:`check_targets`.

Layer 10 (analysis). A design makes a :class:`Specification` from what the engineer asks
(crossover or "as high as possible", ``||S||inf`` limit, flexible damping, robustness to a
relative shift of the flexible modes with its own ``||S||inf`` limit, low-frequency
rejection, the loop delay as a range, model variants), stores it in the controller file
(``specification`` in the metadata, :meth:`Specification.to_dict`), and checks it on its own
design model before storing. ``workbench validate``, the sweep, the demo and the report read
the same record back (:meth:`Specification.from_dict`) and call the same
:func:`check_targets`, which returns one :class:`Verdict` record per target, always on the
default grid of :func:`workbench.analysis.loop_metrics`. Every allowance is a named field
(``crossover_tolerance``, ``design_margin_db``); there is no other.

The plants a specification asks about: the plant itself (nominal, one sample of
computation delay), the plant with every flexible frequency scaled by ``1 -/+
robust_shift``, the plant with the largest loop delay of ``delay_samples`` and each of
``variants`` (:func:`variant_plants`).

:class:`LoopEvaluator` is the design search's cheap evaluation of the same quantities
(the plants' responses computed once, the controller's by its eigenvalues, a lighter
grid); the final check is always :func:`check_targets`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ._checks import real_number
from .analysis import flexible_bands, flexible_modes_hz, loop_metrics, loop_response, pole_damping, shifted_plant
from .errors import ControllerError, WorkbenchError
from .models import LinearController, ModalModel
from .simulate import closed_loop_response, plant_model

__all__ = ["Variant", "Specification", "Verdict", "variant_plants", "check_targets", "LoopEvaluator",
           "Evaluation", "missed", "SPECIFICATION_HELP", "STAGE_AXES", "default_specification"]


def _num(value, name: str, *, low: float | None = None, high: float | None = None, strict: bool = False,
         none: bool = False) -> float | None:
    """:func:`workbench._checks.real_number` as a :class:`ControllerError`, ``None`` passed if ``none``."""
    if value is None and none:
        return None
    return real_number(value, name, ControllerError, low=low, high=high, strict=strict)


@dataclass(frozen=True, kw_only=True)
class Variant:
    """One model variant a design must also hold on (stable, ``||S||inf <= robust_s_max_db``).

    Attributes
    ----------
    name : str
        Its name in the verdicts.
    mode_scale : float
        Factor on every flexible frequency (> 0; 1: nominal).
    payload : float
        Factor on the rigid-mode ``b`` rows (:class:`~workbench.effects.Payload`; 0.8: 25 % heavier).
    extra_delay_samples : float
        Loop delay added to the one sample of computation delay, in samples (>= 0).

    Examples
    --------
    >>> Variant(name="heavy", payload=0.8).payload
    0.8
    """

    name: str
    mode_scale: float = 1.0
    payload: float = 1.0
    extra_delay_samples: float = 0.0

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ControllerError(f"variants.name: expected a non-empty string, got {self.name!r}")
        object.__setattr__(self, "mode_scale", _num(self.mode_scale, "variants.mode_scale", low=0.0, strict=True))
        object.__setattr__(self, "payload", _num(self.payload, "variants.payload", low=0.0, strict=True))
        object.__setattr__(self, "extra_delay_samples",
                           _num(self.extra_delay_samples, "variants.extra_delay_samples", low=0.0))

    def effects(self, n_flexible: int, fs: float) -> tuple:
        """The stage effects of this variant (:mod:`workbench.effects`)."""
        from .effects import InputDelay, ModeShift, Payload

        out = []
        if self.mode_scale != 1.0:
            out += [ModeShift(i, frequency_scale=self.mode_scale) for i in range(n_flexible)]
        if self.payload != 1.0:
            out.append(Payload(self.payload))
        if self.extra_delay_samples:
            out.append(InputDelay(self.extra_delay_samples / fs))
        return tuple(out)

    def apply(self, plant, fs: float):
        """``plant`` (a stage or a :class:`ModalModel`) with this variant; ``None`` for a plain
        state-space model with a mode scale or a payload (its modes are not separable)."""
        if hasattr(plant, "with_effects") and hasattr(plant, "model"):
            return plant.with_effects(*self.effects(plant.model.indices("flexible").size, fs))
        if isinstance(plant, ModalModel):
            out = plant
            for e in self.effects(plant.indices("flexible").size, fs):
                out = e.apply_modal(out)
            return out
        if self.mode_scale != 1.0 or self.payload != 1.0:
            return None
        tau = np.asarray(getattr(plant, "input_delay", 0.0), float) + self.extra_delay_samples / fs
        return dataclasses.replace(plant, input_delay=tau) if not getattr(plant, "dt", 0.0) else None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


#: Every field of :class:`Specification`: (unit, default, meaning), for ``--list-targets`` and the docs.
SPECIFICATION_HELP = {
    "crossover_hz": ("Hz", "none: as high as possible",
                     "lowest crossover |L_ii| = 1 of the crossover_axes; none: the design maximises it and stores "
                     "what it reached on its model"),
    "crossover_axes": ("-", "all loops", "the loops whose lowest crossover is the design's objective and target"),
    "crossover_tolerance": ("1", "0.05", "a measured crossover may be this fraction below crossover_hz"),
    "other_crossover_ratio": ("1", "none", "every loop outside crossover_axes crosses over at >= this x "
                              "crossover_hz (what is not for sale)"),
    "min_crossover_hz": ("Hz", "none", "every loop crosses over at >= this"),
    "s_max_db": ("dB", "6.0", "||S||inf limit: stable and ||S||inf <= s_max_db on the nominal plant"),
    "flexible_damping": ("1", "0.1", "every closed-loop pole in the flexible bands damped >= this"),
    "robust_shift": ("1", "0.03", "flexible frequencies x (1 -/+ robust_shift): stable, ||S||inf <= "
                     "robust_s_max_db (0: not checked)"),
    "robust_s_max_db": ("dB", "7.5", "||S||inf limit of every variant (shifted modes, largest delay, variants)"),
    "robust_damping": ("1", "none", "every closed-loop pole in the flexible bands of every variant damped >= this "
                       "(a mode that drifted keeps its damping; none: not checked)"),
    "low_frequency_hz": ("Hz", "10.0", "frequency of the low-frequency rejection target"),
    "t_max_db": ("dB", "none", "||T||inf <= this on the nominal plant (T = I - S: sensor noise to position; "
                 "none: not checked)"),
    "ks_max_db": ("dB", "none", "||K S||inf <= this on the nominal plant (sensor noise to the plant input, input "
                  "units per output unit; none: not checked)"),
    "uncertainty_hz": ("Hz", "none", "above this frequency the model is uncertain by uncertainty_db (a multiplicative "
                       "output uncertainty weight); robust stability: sigma_max(T) < -uncertainty_db there"),
    "uncertainty_db": ("dB", "0", "relative size of the unmodelled dynamics above uncertainty_hz (0 dB: as large "
                       "as the model itself)"),
    "scan_ma_max": ("stage units", "none", "largest |MA| of the default scan's servo error (scan_axis, 2 ms window, "
                    "acceleration feedforward) on the plant as given, its noise and disturbance effects included; "
                    "checked, not searched (none: not checked)"),
    "scan_msd_max": ("stage units", "none", "largest MSD of the same scan (none: not checked)"),
    "scan_axis": ("-", "y", "the scan's axis (a loop name) for scan_ma_max and scan_msd_max"),
    "low_frequency_s_db": ("dB", "-35 with rigid modes, none without",
                           "sigma_max(S) at low_frequency_hz <= this (none: not checked)"),
    "delay_samples": ("samples", "[1, 1]", "loop delay range (1: the computation delay only); the largest is "
                      "checked as a variant"),
    "variants": ("-", "[]", "model variants [{name, mode_scale, payload, extra_delay_samples}], each stable with "
                 "||S||inf <= robust_s_max_db"),
    "design_margin_db": ("dB", "0.1", "the design aims this below every ||S||inf limit on its model (the check "
                         "uses the limits themselves); covers the search grid, which agrees with the check's "
                         "within 0.1 dB"),
    "design_margin_damping": ("1", "0.02", "the design aims this above flexible_damping on its model"),
}

#: The stage's six loops (``docs/stage.md``): translations first.
STAGE_AXES = ("x", "y", "z", "thx", "thy", "thz")


def default_specification(model, **targets) -> Specification:
    """The specification a design makes when the engineer gives only ``targets``.

    Every loop's crossover is the objective, except on a model with the stage's six loops
    (:data:`STAGE_AXES`): there the translations x, y, z are the objective, the rotations
    must keep 55 % of their crossover (``other_crossover_ratio = 0.55``) and ``sigma_max(S)`` at
    10 Hz must stay <= -35 dB (``low_frequency_s_db``), what a higher translation crossover may
    not buy. ``targets`` (fields of :class:`Specification`) replace any default.

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> s = default_specification(paper_model())
    >>> s.crossover_axes, s.other_crossover_ratio, s.low_frequency_s_db
    (('x', 'y', 'z'), 0.55, -35.0)
    """
    unknown = sorted(set(targets) - set(Specification.fields()))
    if unknown:
        raise ControllerError(f"{unknown[0]}: not a specification field; expected one of "
                              f"{', '.join(Specification.fields())}")
    base: dict = {}
    names = tuple(getattr(model, "output_names", ()) or ())
    if names == STAGE_AXES:
        base = dict(crossover_axes=STAGE_AXES[:3], other_crossover_ratio=0.55, low_frequency_s_db=-35.0)
    return Specification(**{**base, **targets})


@dataclass(frozen=True, kw_only=True)
class Specification:
    """What a controller must do (see the module docstring and :data:`SPECIFICATION_HELP`).

    Examples
    --------
    >>> s = Specification(crossover_hz=150.0)
    >>> s.s_max_db, s.robust_s_max_db
    (6.0, 7.5)
    >>> Specification.from_dict(s.to_dict()) == s
    True
    >>> Specification(s_max_db="low")
    Traceback (most recent call last):
    ...
    workbench.errors.ControllerError: s_max_db: expected a number, got 'low'
    """

    crossover_hz: float | None = None
    crossover_axes: tuple[str, ...] | None = None
    crossover_tolerance: float = 0.05
    other_crossover_ratio: float | None = None
    min_crossover_hz: float | None = None
    s_max_db: float = 6.0
    flexible_damping: float | None = 0.1
    robust_shift: float = 0.03
    robust_s_max_db: float = 7.5
    robust_damping: float | None = None
    low_frequency_hz: float = 10.0
    low_frequency_s_db: float | None = None
    t_max_db: float | None = None
    ks_max_db: float | None = None
    uncertainty_hz: float | None = None
    uncertainty_db: float = 0.0
    scan_ma_max: float | None = None
    scan_msd_max: float | None = None
    scan_axis: str = "y"
    delay_samples: tuple[float, float] = (1.0, 1.0)
    variants: tuple[Variant, ...] = ()
    design_margin_db: float = 0.1
    design_margin_damping: float = 0.02

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        put("crossover_hz", _num(self.crossover_hz, "crossover_hz", low=0.0, strict=True, none=True))
        if self.crossover_axes is not None:
            axes = self.crossover_axes
            if isinstance(axes, str) or not isinstance(axes, Sequence) or not axes \
                    or not all(isinstance(a, str) for a in axes):
                raise ControllerError(f"crossover_axes: expected a list of loop names, got {axes!r}")
            put("crossover_axes", tuple(axes))
        put("crossover_tolerance", _num(self.crossover_tolerance, "crossover_tolerance", low=0.0, high=0.99))
        put("other_crossover_ratio", _num(self.other_crossover_ratio, "other_crossover_ratio", low=0.0, strict=True,
                                          none=True))
        put("min_crossover_hz", _num(self.min_crossover_hz, "min_crossover_hz", low=0.0, strict=True, none=True))
        put("s_max_db", _num(self.s_max_db, "s_max_db"))
        put("flexible_damping", _num(self.flexible_damping, "flexible_damping", low=0.0, high=1.0, none=True))
        put("robust_shift", _num(self.robust_shift, "robust_shift", low=0.0, high=0.5))
        put("robust_s_max_db", _num(self.robust_s_max_db, "robust_s_max_db"))
        put("robust_damping", _num(self.robust_damping, "robust_damping", low=0.0, high=1.0, none=True))
        put("low_frequency_hz", _num(self.low_frequency_hz, "low_frequency_hz", low=0.0, strict=True))
        put("low_frequency_s_db", _num(self.low_frequency_s_db, "low_frequency_s_db", none=True))
        put("t_max_db", _num(self.t_max_db, "t_max_db", none=True))
        put("ks_max_db", _num(self.ks_max_db, "ks_max_db", none=True))
        put("uncertainty_hz", _num(self.uncertainty_hz, "uncertainty_hz", low=0.0, strict=True, none=True))
        put("uncertainty_db", _num(self.uncertainty_db, "uncertainty_db"))
        put("scan_ma_max", _num(self.scan_ma_max, "scan_ma_max", low=0.0, strict=True, none=True))
        put("scan_msd_max", _num(self.scan_msd_max, "scan_msd_max", low=0.0, strict=True, none=True))
        if not isinstance(self.scan_axis, str) or not self.scan_axis:
            raise ControllerError(f"scan_axis: expected a loop name, got {self.scan_axis!r}")
        d = self.delay_samples
        if isinstance(d, (int, float)) and not isinstance(d, bool):
            d = (d, d)
        if not isinstance(d, Sequence) or isinstance(d, str) or len(d) != 2:
            raise ControllerError(f"delay_samples: expected [low, high] in samples, got {self.delay_samples!r}")
        lo, hi = (_num(v, "delay_samples", low=1.0) for v in d)
        if hi < lo:
            raise ControllerError(f"delay_samples: expected low <= high, got {list(d)}")
        put("delay_samples", (lo, hi))
        vs = []
        for v in self.variants or ():
            if isinstance(v, Mapping):
                unknown = sorted(set(v) - {f.name for f in dataclasses.fields(Variant)})
                if unknown:
                    raise ControllerError(f"variants: unknown field {unknown[0]!r}; expected name, mode_scale, "
                                          "payload, extra_delay_samples")
                v = Variant(**v)
            if not isinstance(v, Variant):
                raise ControllerError(f"variants: expected Variant records or dicts, got {type(v).__name__}")
            vs.append(v)
        put("variants", tuple(vs))
        put("design_margin_db", _num(self.design_margin_db, "design_margin_db", low=0.0))
        put("design_margin_damping", _num(self.design_margin_damping, "design_margin_damping", low=0.0, high=0.5))

    @classmethod
    def fields(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes) -> Specification:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-ready (the controller file's ``specification``)."""
        d = {f: getattr(self, f) for f in self.fields()}
        d["crossover_axes"] = None if self.crossover_axes is None else list(self.crossover_axes)
        d["delay_samples"] = list(self.delay_samples)
        d["variants"] = [v.to_dict() for v in self.variants]
        return d

    @classmethod
    def from_dict(cls, data: Mapping | Specification | None) -> Specification:
        """The record from its dict (a controller file's ``specification``); unknown keys are an error."""
        if isinstance(data, Specification):
            return data
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise ControllerError(f"specification: expected a mapping, got {type(data).__name__}")
        data = {k: v for k, v in data.items() if k != "fs"}   # the rate is the controller file's own
        unknown = sorted(set(data) - set(cls.fields()))
        if unknown:
            raise ControllerError(f"specification: unknown target {unknown[0]!r}; expected one of "
                                  f"{', '.join(cls.fields())}")
        return cls(**dict(data))

    def all_variants(self) -> tuple[Variant, ...]:
        """The robust shift pair, the largest loop delay and the explicit variants."""
        out = []
        if self.robust_shift:
            out += [Variant(name=f"modes x{1 - self.robust_shift:.2f}", mode_scale=1 - self.robust_shift),
                    Variant(name=f"modes x{1 + self.robust_shift:.2f}", mode_scale=1 + self.robust_shift)]
        if self.delay_samples[1] > 1.0:
            out.append(Variant(name=f"delay {self.delay_samples[1]:g} samples",
                               extra_delay_samples=self.delay_samples[1] - 1.0))
        return tuple(out) + self.variants


@dataclass(frozen=True)
class Verdict:
    """One target measured on a plant: ``met`` is ``None`` when it cannot be evaluated there.

    ``value`` and ``limit`` are the numbers compared (``missed_by``: how far ``value`` is on the
    wrong side of ``limit``, in the target's unit, 0 when met).
    """

    target: str
    required: str
    measured: str
    met: bool | None
    value: float | None = None
    limit: float | None = None
    missed_by: float = 0.0

    def to_dict(self) -> dict:
        """JSON-ready (non-finite numbers as ``None``)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in dataclasses.asdict(self).items()}

    def __str__(self) -> str:
        verdict = {True: "met", False: "NOT MET", None: "not evaluated"}[self.met]
        return f"{self.target}: {verdict} (required {self.required}; measured {self.measured})"


def missed(verdicts: Sequence[Verdict]) -> list[Verdict]:
    """The verdicts that are not met (``met is False``)."""
    return [v for v in verdicts if v.met is False]


def variant_plants(plant, spec: Specification, fs: float) -> list[tuple[Variant, object]]:
    """``(variant, plant with it)`` for every variant of ``spec`` (``None``: not evaluable on this plant)."""
    out: list[tuple[Variant, object]] = []
    for v in spec.all_variants():
        if plant is None or (v.mode_scale != 1.0 and not flexible_modes_hz(plant)):
            out.append((v, None))
            continue
        if v.mode_scale != 1.0 and v.payload == 1.0 and not v.extra_delay_samples:
            out.append((v, shifted_plant(plant, v.mode_scale)))
        else:
            out.append((v, v.apply(plant, fs)))
    return out


def _lowest(values) -> float:
    v = np.asarray(values, float)
    return float(np.nanmin(v)) if np.any(np.isfinite(v)) else float("nan")


def _axis_index(axes: Sequence[str], wanted, what: str) -> list[int]:
    wanted = list(axes) if wanted is None else list(wanted)
    unknown = [a for a in wanted if a not in axes]
    if unknown:
        raise ControllerError(f"{what}: expected loops among {list(axes)}, got {unknown}")
    return [list(axes).index(a) for a in wanted]


def check_targets(plant, controller: LinearController, fs: float, specification: Specification | Mapping | None,
                  metrics=None, response=None, scan_model=None) -> tuple[Verdict, ...]:
    """Every target of ``specification`` measured on ``plant`` (and its variants): one :class:`Verdict` each.

    The one check of a specification: the design checks its own model with it before storing,
    ``workbench validate``, the sweep and the demo check the true plant with it. Metrics come
    from :func:`~workbench.analysis.loop_metrics` on its default grid (``metrics`` may pass
    those of the nominal plant already computed on that grid). ``plant = None`` checks a loop
    closed on a measured response (``metrics`` from it, and its ``response``, a
    :class:`~workbench.simulate.LoopResponse`): stability and the variants are then not
    evaluated (``met = None``), the low-frequency rejection is read at the measured line
    nearest ``low_frequency_hz`` (within 20 %).

    Targets (names of the verdicts): ``crossover_hz`` (lowest crossover of ``crossover_axes``
    at least ``(1 - crossover_tolerance) crossover_hz``), ``other_crossover`` (every other loop
    at least ``other_crossover_ratio (1 - crossover_tolerance) crossover_hz``),
    ``min_crossover_hz``, ``s_max_db`` (stable, ``||S||inf <= s_max_db``), ``flexible_damping``,
    ``low_frequency`` (``sigma_max(S)`` at ``low_frequency_hz``), ``t_max_db`` and ``ks_max_db``
    (``||T||inf`` and ``||K S||inf`` of the nominal loop, on the same grid), and ``robustness``: every
    variant (:meth:`Specification.all_variants`) stable with ``||S||inf <= robust_s_max_db``;
    ``scan_ma`` and ``scan_msd``: the default scan (:func:`workbench.servo.simulate_scan`, seed 0)
    simulated on the plant as given (a :class:`~workbench.stage.Stage` with its noise and
    disturbance, or a modal model), with the feedforward of ``scan_model`` (default: the plant's
    own model, a perfect feedforward; give the design model to include its mismatch).

    Examples
    --------
    >>> from workbench.baseline import baseline_controller
    >>> from workbench.models import paper_model
    >>> K = baseline_controller(paper_model(), 1e4, 30.0)
    >>> spec = Specification(crossover_hz=30.0, s_max_db=6.0, flexible_damping=None, robust_shift=0.0)
    >>> [(v.target, v.met) for v in check_targets(paper_model(), K, 1e4, spec)]
    [('crossover_hz', True), ('s_max_db', False)]
    """
    spec = Specification.from_dict(specification)
    if plant is not None and metrics is None and _needs_response(spec):
        response = loop_response(plant, controller, fs)   # one response for the metrics and the noise bounds
        metrics = loop_metrics(plant, controller, fs, response=response)
    m = metrics if metrics is not None else loop_metrics(plant, controller, fs)
    axes = list(m.axes)
    out: list[Verdict] = []
    tol = spec.crossover_tolerance
    primary = _axis_index(axes, spec.crossover_axes, "crossover_axes")
    if spec.crossover_hz is not None:
        got = _lowest(m.crossover_hz[primary])
        need = (1 - tol) * spec.crossover_hz
        which = "lowest loop" if len(primary) == len(axes) else "lowest of " + ", ".join(axes[i] for i in primary)
        ok = bool(np.isfinite(got) and got >= need)
        out.append(Verdict("crossover_hz", f">= {need:.1f} Hz ({spec.crossover_hz:.1f} Hz - {tol:.0%})",
                           f"{got:.1f} Hz ({which})", ok, got, need, 0.0 if ok else need - (got if np.isfinite(got)
                                                                                           else 0.0)))
        others = [i for i in range(len(axes)) if i not in primary]
        if spec.other_crossover_ratio is not None and others:
            need_o = spec.other_crossover_ratio * need
            got_o = _lowest(m.crossover_hz[others])
            ok = bool(np.isfinite(got_o) and got_o >= need_o)
            out.append(Verdict("other_crossover", f">= {need_o:.1f} Hz ({spec.other_crossover_ratio:g} x the "
                               "crossover target)", f"{got_o:.1f} Hz (lowest of " + ", ".join(axes[i] for i in others)
                               + ")", ok, got_o, need_o, 0.0 if ok else need_o - np.nan_to_num(got_o)))
    if spec.min_crossover_hz is not None:
        got = _lowest(m.crossover_hz)
        ok = bool(np.isfinite(got) and got >= spec.min_crossover_hz)
        out.append(Verdict("min_crossover_hz", f">= {spec.min_crossover_hz:.1f} Hz on every loop",
                           f"{got:.1f} Hz", ok, got, spec.min_crossover_hz,
                           0.0 if ok else spec.min_crossover_hz - np.nan_to_num(got)))
    ok = bool(m.stable is not False and m.S_peak_db <= spec.s_max_db + 1e-9)
    stab = {True: "stable", False: "UNSTABLE", None: "stability not determined (a measured response)"}[m.stable]
    out.append(Verdict("s_max_db", f"stable, ||S||inf <= {spec.s_max_db:.2f} dB",
                       f"{stab}, {m.S_peak_db:.2f} dB", ok, m.S_peak_db,
                       spec.s_max_db, 0.0 if ok else (max(m.S_peak_db - spec.s_max_db, 0.0) if m.stable
                                                      else float("inf"))))
    if spec.flexible_damping is not None and m.flexible_mode_hz.size:
        got = m.min_flexible_damping
        fin = bool(np.isfinite(got))
        ok = bool(got >= spec.flexible_damping) if fin else None
        out.append(Verdict("flexible_damping", f">= {spec.flexible_damping:.3f} in the flexible bands",
                           f"{got:.3f}" if fin else "no poles in the bands", ok, got if fin else None,
                           spec.flexible_damping, max(spec.flexible_damping - got, 0.0) if fin else 0.0))
    if spec.low_frequency_s_db is not None:
        required = f"sigma_max(S) at {spec.low_frequency_hz:g} Hz <= {spec.low_frequency_s_db:.1f} dB"
        S0, where = None, ""
        if plant is not None:
            S0 = closed_loop_response(plant, controller, [spec.low_frequency_hz], fs=fs).S[0]
        elif response is not None and np.size(response.f_hz):
            i = int(np.argmin(np.abs(np.asarray(response.f_hz) - spec.low_frequency_hz)))
            if abs(response.f_hz[i] - spec.low_frequency_hz) <= 0.2 * spec.low_frequency_hz:
                S0, where = response.S[i], f" (measured line {response.f_hz[i]:.4g} Hz)"
        if S0 is None:
            out.append(Verdict("low_frequency", required, "not evaluated (no measured line near it)", None))
        else:
            got = float(20 * np.log10(np.linalg.svd(S0, compute_uv=False)[0]))
            ok = bool(got <= spec.low_frequency_s_db + 1e-9)
            out.append(Verdict("low_frequency", required, f"{got:.1f} dB{where}", ok, got, spec.low_frequency_s_db,
                               max(got - spec.low_frequency_s_db, 0.0)))
    out += _noise_verdicts(plant, controller, fs, spec, response)
    out += _scan_verdicts(plant, controller, spec, scan_model)
    variants = variant_plants(plant, spec, fs)
    if variants:
        parts, ok, worst, short = [], True, -np.inf, 0.0
        for v, other in variants:
            if other is None:
                parts.append(f"{v.name}: not evaluated (no separable flexible modes)")
                ok = None if ok is True else ok
                continue
            ms = loop_metrics(other, controller, fs)
            text = f"{v.name}: {'stable' if ms.stable else 'UNSTABLE'} {ms.S_peak_db:.2f} dB"
            good = bool(ms.stable and ms.S_peak_db <= spec.robust_s_max_db + 1e-9)
            if spec.robust_damping is not None:
                zmin = ms.min_flexible_damping
                text += f", damping {zmin:.3f}" if np.isfinite(zmin) else ", no poles in the bands"
                good = good and bool(not np.isfinite(zmin) or zmin >= spec.robust_damping)
                if np.isfinite(zmin):
                    short = max(short, spec.robust_damping - zmin)
            parts.append(text)
            worst = max(worst, ms.S_peak_db if ms.stable else np.inf)
            if not good:
                ok = False
        if all(o is None for _, o in variants):
            ok = None
        damp = "" if spec.robust_damping is None else f", flexible damping >= {spec.robust_damping:.3f}"
        out.append(Verdict("robustness", f"{', '.join(v.name for v, _ in variants)}: stable, ||S||inf <= "
                           f"{spec.robust_s_max_db:.2f} dB{damp}", "; ".join(parts), ok,
                           float(worst) if np.isfinite(worst) else None, spec.robust_s_max_db,
                           (max(worst - spec.robust_s_max_db, 0.0) or short) if ok is False else 0.0))
    return tuple(out)


def _peak_db(H: np.ndarray) -> float:
    """``max_f sigma_max(H(f))`` in dB."""
    return float(20 * np.log10(np.max(np.linalg.svd(H, compute_uv=False)[:, 0])))


def _needs_response(spec: Specification) -> bool:
    return spec.t_max_db is not None or spec.ks_max_db is not None or spec.uncertainty_hz is not None


def _noise_verdicts(plant, controller, fs: float, spec: Specification, response=None) -> list[Verdict]:
    """The ``t_max_db``, ``ks_max_db`` and ``uncertainty`` verdicts (the nominal loop on the default
    grid, or the measured one)."""
    if not _needs_response(spec):
        return []
    resp = response if plant is None or response is not None else loop_response(plant, controller, fs)
    items = []
    if spec.t_max_db is not None:
        items.append(("t_max_db", "||T||inf", spec.t_max_db, None if resp is None else resp.T))
    if spec.ks_max_db is not None:
        items.append(("ks_max_db", "||K S||inf", spec.ks_max_db, None if resp is None else resp.r2_u))
    if spec.uncertainty_hz is not None:
        above = None if resp is None else resp.T[np.asarray(resp.f_hz) >= spec.uncertainty_hz]
        items.append(("uncertainty", f"sigma_max(T) above {spec.uncertainty_hz:g} Hz", -spec.uncertainty_db, above))
    out = []
    for name, what, limit, H in items:
        if H is None or not len(H):
            out.append(Verdict(name, f"{what} <= {limit:.2f} dB", "not evaluated (no response there)", None))
            continue
        got = _peak_db(H)
        ok = bool(got <= limit + 1e-9)
        out.append(Verdict(name, f"{what} <= {limit:.2f} dB", f"{got:.2f} dB", ok, got, limit, max(got - limit, 0.0)))
    return out


def _scan_verdicts(plant, controller, spec: Specification, scan_model=None) -> list[Verdict]:
    """The ``scan_ma`` and ``scan_msd`` verdicts (see :func:`check_targets`)."""
    items = [(n, lim) for n, lim in (("scan_ma", spec.scan_ma_max), ("scan_msd", spec.scan_msd_max)) if lim is not None]
    if not items:
        return []
    from .servo import simulate_scan
    from .stage import Stage

    def not_evaluated(why: str) -> list[Verdict]:
        return [Verdict(n, f"scan {spec.scan_axis}: max {'|MA|' if n == 'scan_ma' else 'MSD'} <= {lim:.3g}",
                        f"not evaluated ({why})", None) for n, lim in items]

    stage = plant if hasattr(plant, "simulator") else Stage(plant) if isinstance(plant, ModalModel) else None
    if stage is None:
        return not_evaluated("a scan needs a stage or a modal model")
    if spec.scan_axis not in stage.output_names:
        raise ControllerError(f"scan_axis: expected one of {', '.join(stage.output_names)}, got {spec.scan_axis!r}")
    try:
        scan = simulate_scan(stage, controller, scan_model if scan_model is not None else stage.model,
                             axis=spec.scan_axis, rng=0)
    except WorkbenchError as exc:       # e.g. a model with a feedthrough, which the simulator refuses
        return not_evaluated(str(exc))
    out = []
    for name, lim in items:
        got = scan.ma_max if name == "scan_ma" else scan.msd_max
        what = "|MA|" if name == "scan_ma" else "MSD"
        ok = bool(got <= lim)
        out.append(Verdict(name, f"scan {spec.scan_axis}: max {what} <= {lim:.3g}", f"{got:.3g}", ok, got, lim,
                           max(got - lim, 0.0)))
    return out


# ---------------------------------------------------------------------------------------------
# the design search's evaluation
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Evaluation:
    """The numbers of :meth:`LoopEvaluator.evaluate` (``inf`` dB for an unstable loop)."""

    crossover_hz: np.ndarray          # per loop, nominal plant (0 where |L_ii| never crosses 1)
    s_peak_db: float                  # nominal
    spectral_radius: float
    variant_s_peak_db: np.ndarray     # per evaluable variant
    variant_radius: np.ndarray
    flexible_damping: float           # nominal, lowest in the flexible bands (nan: none there)
    low_frequency_db: float           # sigma_max(S) at low_frequency_hz, nominal
    s_bins_db: np.ndarray | None = None           # nominal: the largest sigma_max(S) (dB) per frequency bin
    t_peak_db: float = float("nan")               # nominal ||T||inf (computed when the specification bounds it)
    ks_peak_db: float = float("nan")              # nominal ||K S||inf (the same)
    t_high_db: float = float("nan")               # nominal sigma_max(T) peak above uncertainty_hz (the same)
    variant_s_bins_db: np.ndarray | None = None   # (n_variants, n_bins), the same per variant
    variant_damping: np.ndarray | None = None     # per variant, lowest damping in the flexible bands (nan: none)


class _Plant:
    def __init__(self, plant, fs: float, f_hz: np.ndarray):
        self.G = plant_model(plant, fs)
        self.Gf = self.G.frequency_response(f_hz)


def _search_grid(fs: float, modes_hz, n: int = 300, n_mode: int = 40) -> np.ndarray:
    f = [np.geomspace(1.0, 0.499 * fs, n)]
    for fm in modes_hz:
        if 0 < fm < 0.5 * fs:
            f.append(np.linspace(0.85 * fm, min(1.15 * fm, 0.499 * fs), n_mode))
    return np.unique(np.concatenate(f))


class LoopEvaluator:
    """Fast loop numbers of many controllers on one plant and the variants of a specification.

    The plants' discrete models and responses are computed once; a controller's response comes
    from its eigenvalues (``K(z) = Ck V (z - lam)^-1 V^-1 Bk + Dk``), stability from the loop's
    state matrix. The grid is lighter than :func:`check_targets`' (300 log points, 40 within
    +/-15 % of each flexible mode of the plant and the shifted ones), so a design aims
    ``design_margin_db`` below the limits and is then checked with :func:`check_targets`.
    Besides the peaks it returns the largest ``sigma_max(S)`` per bin of ``bin_size``
    consecutive grid points (``s_bins_db``): a search constraining every bin sees each local
    peak move separately, where the one peak switches between frequencies (not smooth).
    """

    bin_size = 8

    def __init__(self, plant, fs: float, spec: Specification):
        self.fs, self.spec = float(fs), spec
        modes = flexible_modes_hz(plant)
        s = spec.robust_shift
        self.f_hz = _search_grid(fs, [f * k for f in modes for k in (1.0, 1 - s, 1 + s)] if s else modes)
        self.z = np.exp(2j * np.pi * self.f_hz / fs)
        self.nominal = _Plant(plant, fs, self.f_hz)
        self.variants = [_Plant(p, fs, self.f_hz) for _, p in variant_plants(plant, spec, fs) if p is not None]
        self.bands = flexible_bands(modes)
        self.low = _Plant(plant, fs, np.array([spec.low_frequency_hz]))
        self.axes = tuple(self.nominal.G.output_names)
        self.bin_starts = np.arange(0, self.f_hz.size, self.bin_size)

    def _controller_response(self, K: LinearController, z: np.ndarray) -> np.ndarray:
        lam, V = np.linalg.eig(K.Ak)
        try:
            CV = K.Ck @ V
            VB = np.linalg.solve(V, K.Bk)
        except np.linalg.LinAlgError:
            CV = None
        if CV is None or np.linalg.cond(V) > 1e10:
            eye = np.eye(K.n_states)
            return np.array([K.Ck @ np.linalg.solve(zz * eye - K.Ak, K.Bk) + K.Dk for zz in z])
        return (CV[None] * (1.0 / (z[:, None] - lam[None, :]))[:, None, :]) @ VB + K.Dk[None]

    @staticmethod
    def _radius(G, K: LinearController) -> tuple[float, np.ndarray]:
        n, m, nk = G.n_states, G.n_inputs, K.n_states
        A = np.zeros((n + m + nk, n + m + nk))
        A[:n, :n], A[:n, n:n + m] = G.A, G.B
        A[n:n + m, :n], A[n:n + m, n + m:] = K.Dk @ G.C, K.Ck
        A[n + m:, :n], A[n + m:, n + m:] = K.Bk @ G.C, K.Ak
        z = np.linalg.eigvals(A)
        return float(np.max(np.abs(z))), z

    @staticmethod
    def _sigma_max(S: np.ndarray) -> np.ndarray:
        """Largest singular value per frequency (the largest eigenvalue of ``S^H S``)."""
        H = np.conj(np.swapaxes(S, 1, 2)) @ S
        return np.sqrt(np.maximum(np.linalg.eigvalsh(H)[:, -1], 0.0))

    def _sigma(self, Gf, Kf) -> np.ndarray:
        L = -Gf @ Kf
        S = np.linalg.inv(np.eye(L.shape[1])[None] + L)
        return S, L

    def _least_damping(self, z: np.ndarray) -> float:
        """The least damping of the closed-loop poles ``z`` in the flexible bands (nan: none there)."""
        fn, zeta = pole_damping(z, self.fs)
        sel = np.zeros(z.shape, bool)
        for lo, hi in self.bands:
            sel |= (fn >= lo) & (fn <= hi)
        return float(zeta[sel].min()) if np.any(sel) else float("nan")

    def evaluate(self, K: LinearController) -> Evaluation:
        """The loop numbers of ``K`` on the plant and its variants."""
        Kf = self._controller_response(K, self.z) / self.z[:, None, None]
        S, L = self._sigma(self.nominal.Gf, Kf)
        sv = self._sigma_max(S)
        rho, zc = self._radius(self.nominal.G, K)
        f = self.f_hz
        Ld = np.abs(np.diagonal(L, axis1=1, axis2=2))
        xo = np.zeros(Ld.shape[1])
        for i in range(Ld.shape[1]):
            above = Ld[:, i] > 1.0
            idx = np.nonzero(above[:-1] & ~above[1:])[0]
            if idx.size:
                j = idx[0]
                t = np.log(Ld[j, i]) / (np.log(Ld[j, i]) - np.log(Ld[j + 1, i]))
                xo[i] = float(np.exp(np.log(f[j]) + t * (np.log(f[j + 1]) - np.log(f[j]))))
        zmin = self._least_damping(zc)
        vs, vr, vb, vd = [], [], [], []
        for p in self.variants:
            Sv, _ = self._sigma(p.Gf, Kf)
            sv_db = 20 * np.log10(self._sigma_max(Sv))
            vs.append(sv_db.max())
            vb.append(np.maximum.reduceat(sv_db, self.bin_starts))
            rv, zv = self._radius(p.G, K)
            vr.append(rv)
            if self.spec.robust_damping is not None:
                vd.append(self._least_damping(zv))
        t_pk = ks_pk = t_hi = float("nan")
        if self.spec.t_max_db is not None or self.spec.uncertainty_hz is not None:
            sT = 20 * np.log10(self._sigma_max(np.eye(S.shape[1])[None] - S))
            t_pk = float(sT.max())
            hi = f >= (self.spec.uncertainty_hz or np.inf)
            t_hi = float(sT[hi].max()) if np.any(hi) else float("nan")
        if self.spec.ks_max_db is not None:
            t_ks = Kf @ S
            ks_pk = float(20 * np.log10(self._sigma_max(t_ks).max()))
        zl = np.exp(2j * np.pi * self.spec.low_frequency_hz / self.fs)
        Kl = self._controller_response(K, np.array([zl])) / zl
        Sl, _ = self._sigma(self.low.Gf, Kl)
        low = float(20 * np.log10(np.linalg.svd(Sl[0], compute_uv=False)[0]))
        return Evaluation(crossover_hz=xo, s_peak_db=float(20 * np.log10(sv.max())), spectral_radius=rho,
                          variant_s_peak_db=np.array(vs), variant_radius=np.array(vr), flexible_damping=zmin,
                          low_frequency_db=low, s_bins_db=np.maximum.reduceat(20 * np.log10(sv), self.bin_starts),
                          variant_s_bins_db=np.array(vb).reshape(len(vb), self.bin_starts.size),
                          t_peak_db=t_pk, ks_peak_db=ks_pk, t_high_db=t_hi,
                          variant_damping=np.array(vd) if self.spec.robust_damping is not None else None)
