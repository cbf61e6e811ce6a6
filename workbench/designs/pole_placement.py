"""Pole-placement modal controller designed by optimisation on the design model.

``design(model, **targets)`` returns the controller; run as a module::

    python -m workbench.designs.pole_placement --model MODEL.npz --out pp.npz [--target s_max_db=6]

The engineer gives a :class:`~workbench.specification.Specification` (its fields as
keywords: ``crossover_hz`` or none for "as high as possible", ``s_max_db``,
``flexible_damping``, ``robust_shift`` with ``robust_s_max_db``, ``low_frequency_s_db``,
``delay_samples``, ``variants``, ...; defaults :func:`~workbench.specification.default_specification`).
The design then searches the pole pattern (:class:`~workbench.controllers.pole_placement.PolePattern`)
for the highest lowest crossover that meets every target on the design model and on every
variant (:func:`workbench.designs.search.optimise_design`, COBYLA): per rigid axis the pair's
frequency, the rigid damping, the integrator and observer ratios, the rigid observer
damping, per flexible mode the feedback and the observer damping, and the delayed-input pole.
The search starts from the pattern derived from the model (:func:`derived_pattern`) and, on a
model with six rigid axes, from ``TARGETS``, the pattern once tuned by hand on the paper's
stage (an explicit pattern kept for reference; nothing uses it by default).

The result is checked with :func:`~workbench.specification.check_targets` on the design model
(the grid ``workbench validate`` uses) before it is stored; a missed target is a
:class:`~workbench.controllers.pole_placement.DesignWarning` naming it and by how much, and
``workbench design --check`` exits 1. With ``bandwidth_hz`` or ``rigid_poles`` the pattern is
explicit and used as given (no search), its targets checked the same way. See
``docs/controller.md``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np

from .._checks import real_number
from ..controllers.base import LinearController
from ..controllers.pole_placement import (
    TARGET_HELP,
    PolePattern,
    controllability_damping,
    pole_placement,
)
from ..controllers.scripts import script_main
from ..errors import ControllerError
from ..io import jsonable
from ..models import ModalModel
from ..specification import (
    SPECIFICATION_HELP,
    Specification,
    default_specification,
)
from .search import checked_design, optimise_design, scan_bandwidth

__all__ = ["TARGETS", "SPECIFICATION", "PATTERN", "DERIVED_DEFAULTS", "design", "specification", "design_report",
           "derived_pattern", "pattern_parameters", "PatternSpace", "DAMPED_PATTERN", "main"]

#: The pole pattern tuned once by hand on the paper's stage (an explicit pattern, for reference
#: and as one start of the search).
TARGETS = dict(
    bandwidth_hz=182.5,            # rigid pairs' natural frequency (crossover ~205-212 Hz on x, y, z)
    rigid_damping=0.867,
    integral_ratio=9.55,           # integrator pole at bandwidth / 9.55
    delay_pole_hz=3905.0,          # pole of each delayed-input state
    observer_ratio=3.644,          # rigid observer pairs at 3.644 x bandwidth
    observer_rigid_damping=0.910,
    flexible_damping=0.272,        # state feedback: 918 / 1031 Hz pairs to zeta 0.27
    observer_damping=0.299,        # observer pairs at the modes, zeta 0.30 (robust to +/-3 %)
    axis_bandwidth_scale=(1.0, 1.0, 1.0, 1.052, 0.583, 1.100),  # x, y, z, thx, thy, thz
)

#: What the design is asked for: (unit, default, meaning) -- the specification's fields and the rate.
SPECIFICATION = {"fs": ("Hz", "the model's rate, else 10000", "controller sample rate"), **SPECIFICATION_HELP,
                 "max_evaluations": ("1", "900", "design evaluations of the search (over all starts; its only "
                                     "budget: the same model and specification give the same design)")}

#: The generic rigid-axis pattern of the derived start (fractions of the rigid pairs' frequency).
PATTERN = dict(rigid_damping=0.8, integral_ratio=8.0, observer_ratio=5.0, observer_rigid_damping=0.9)

#: A second derived start: more damped rigid pairs, a faster rigid observer, slower delay poles.
DAMPED_PATTERN = dict(rigid_damping=0.95, integral_ratio=6.0, observer_ratio=6.0, observer_rigid_damping=0.95)

#: The defaults of the pattern fields in the searched design (``workbench design --list-targets``).
DERIVED_DEFAULTS = {
    "bandwidth_hz": "searched per axis",
    "rigid_damping": "searched from 0.8", "integral_ratio": "searched from 8.0", "observer_ratio": "searched from 5.0",
    "observer_rigid_damping": "searched from 0.9", "delay_pole_hz": "searched from 0.39 fs",
    "flexible_damping": "searched per mode from 0.2 x controllability",
    "observer_damping": "searched per mode from 1.1 x flexible_damping",
}

DESCRIPTION = ("pole placement (modal state feedback + observer) searched for the highest crossover meeting "
               "s_max_db, flexible_damping, robustness and the other specification fields")

#: Pattern fields given as a fixed value (not searched) when passed to :func:`design`.
_FIXABLE = ("rigid_damping", "integral_ratio", "observer_ratio", "observer_rigid_damping", "delay_pole_hz",
            "flexible_damping", "observer_damping")


def _spec_number(value, name: str, low: float = 0.0) -> float:
    return real_number(value, name, ControllerError, low=low, strict=True)


def derived_pattern(model: ModalModel, fs: float, bandwidth_hz: float) -> dict:
    """The pattern derived from the model: :data:`PATTERN` for the rigid axes at ``bandwidth_hz``,
    the delayed-input poles at ``0.39 fs``, flexible damping 0.2 scaled per mode by its
    controllability (:func:`~workbench.controllers.pole_placement.controllability_damping`) and
    observer damping 10 % above it (at most 0.95)."""
    out = dict(PATTERN, delay_pole_hz=0.39 * fs, bandwidth_hz=float(bandwidth_hz))
    if model.indices("flexible").size:
        fb = controllability_damping(model, 0.2)
        out["flexible_damping"] = fb
        out["observer_damping"] = tuple(min(0.95, 1.1 * v) for v in fb)
    return out


class PatternSpace:
    """The box the search moves in (``lower``, ``upper``, ``log``); ``vector(pattern)`` and
    ``pattern(vector)`` convert. The vector: ``[f_rigid (per axis), rigid_damping,
    integral_ratio, observer_ratio, observer_rigid_damping, flexible_damping (per mode),
    observer_damping (per mode), delay_pole_hz, feedback and observer pair frequency factors
    (per mode)]``, the rigid part absent on a model without rigid modes."""

    def __init__(self, model: ModalModel, fs: float, spec: Specification, fixed: dict):
        self.nr, self.nf, self.fs = model.indices("rigid").size, model.indices("flexible").size, fs
        z0 = np.asarray(model.zeta, float)[model.indices("flexible")]
        ztar = 0.0 if spec.flexible_damping is None else spec.flexible_damping + spec.design_margin_damping
        lo, hi, logs = [], [], []
        if self.nr:
            lo += [max(1.0, fs / 1000)] * self.nr + [0.4, 2.0, 1.5, 0.4]
            hi += [0.999 * fs / 8] * self.nr + [1.6, 300.0, 8.0, 1.6]
            logs += [True] * self.nr + [False, True, True, False]
        zlo = list(np.clip(np.maximum(z0 * 1.01, min(ztar, 0.6)), 0.005, 0.6))   # observer poles count too
        lo += zlo + zlo + [0.1 * fs]
        hi += [0.7] * self.nf + [0.9] * self.nf + [0.48 * fs]
        logs += [False] * (2 * self.nf) + [True]
        # frequency factors of the flexible feedback and observer pairs (on the modes' own frequencies)
        self.f_flex = np.asarray(model.frequency_hz, float)[model.indices("flexible")]
        lo += [0.9] * self.nf + [0.9] * self.nf
        hi += [1.25] * self.nf + [1.1] * self.nf
        logs += [False] * (2 * self.nf)
        self.lower, self.upper, self.log = np.array(lo), np.array(hi), np.array(logs)
        self.fixed = dict(fixed)
        for name, value in self.fixed.items():
            for i in self._index(name):
                v = np.asarray(value, float).reshape(-1)
                self.lower[i] = self.upper[i] = float(v[0] if v.size == 1 else v[i - self._index(name)[0]])

    def _index(self, name: str) -> list[int]:
        nr, nf = self.nr, self.nf
        r0 = nr + 4 if nr else 0
        table = {"integral_ratio": [nr + 1], "observer_ratio": [nr + 2], "observer_rigid_damping": [nr + 3],
                 "rigid_damping": [nr]} if nr else {}
        table.update({"flexible_damping": list(range(r0, r0 + nf)),
                      "observer_damping": list(range(r0 + nf, r0 + 2 * nf)), "delay_pole_hz": [r0 + 2 * nf]})
        return table.get(name, [])

    def vector(self, pattern: dict) -> np.ndarray:
        nr, nf = self.nr, self.nf
        p = []
        if nr:
            scale = pattern.get("axis_bandwidth_scale") or (1.0,) * nr
            p += [pattern["bandwidth_hz"] * k for k in scale]
            p += [pattern["rigid_damping"], pattern["integral_ratio"], pattern["observer_ratio"],
                  pattern["observer_rigid_damping"]]
        fb = np.broadcast_to(np.asarray(pattern.get("flexible_damping", 0.2), float).reshape(-1), (nf,)) if nf else []
        ob = np.broadcast_to(np.asarray(pattern.get("observer_damping", fb), float).reshape(-1), (nf,)) if nf else []
        p += list(fb) + list(ob) + [pattern["delay_pole_hz"]] + [1.0] * (2 * nf)
        return np.clip(np.array(p, float), self.lower, self.upper)

    def pattern(self, p: np.ndarray) -> dict:
        nr, nf = self.nr, self.nf
        out: dict = {}
        if nr:
            zr = float(p[nr])
            out.update(rigid_poles=tuple((float(f), zr) for f in p[:nr]), rigid_damping=zr,
                       integral_ratio=float(p[nr + 1]), observer_ratio=float(p[nr + 2]),
                       observer_rigid_damping=float(p[nr + 3]))
            r0 = nr + 4
        else:
            out["bandwidth_hz"] = self.fs / 100
            r0 = 0
        if nf:
            zf, zo = p[r0:r0 + nf], p[r0 + nf:r0 + 2 * nf]
            kf, ko = p[r0 + 2 * nf + 1:r0 + 3 * nf + 1], p[r0 + 3 * nf + 1:r0 + 4 * nf + 1]
            out["flexible_damping"] = tuple(float(v) for v in zf)
            out["observer_damping"] = tuple(float(v) for v in zo)
            out["flexible_poles"] = tuple((float(k * f), float(z)) for k, f, z in zip(kf, self.f_flex, zf))
            out["observer_poles"] = tuple((float(k * f), float(z)) for k, f, z in zip(ko, self.f_flex, zo))
        out["delay_pole_hz"] = float(p[r0 + 2 * nf])
        return out


def pattern_parameters(model: ModalModel, fs: float, pattern: dict, spec: Specification | None = None) -> np.ndarray:
    """The search vector of ``pattern`` (see :class:`PatternSpace`), for starting a search elsewhere."""
    return PatternSpace(model, fs, spec or Specification(), {}).vector(pattern)


def _is_explicit(targets: dict) -> bool:
    return targets.get("bandwidth_hz") is not None or targets.get("rigid_poles") is not None


def design_report(model: ModalModel, *, fs: float | None = None, max_evaluations: int = 900,
                  **targets) -> dict:
    """The design and what it was made for: ``{"controller", "pattern", "targets", "specification",
    "verdicts", "predicted", "search"}``.

    ``specification`` is the :class:`~workbench.specification.Specification` stored with the
    controller (a crossover "as high as possible" filled in with the lowest crossover the design
    reached on its model), ``verdicts`` its :func:`~workbench.specification.check_targets` on
    the design model, ``pattern`` the :class:`PolePattern` used (``targets`` the same as a dict
    for the controller file), ``search`` the :class:`~workbench.designs.search.SearchResult`
    (None for an explicit pattern). See :func:`design` for the arguments.
    """
    fs = 10_000.0 if fs is None else _spec_number(fs, "fs")
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, (int, float, np.integer, np.floating)) \
            or not float(max_evaluations).is_integer() or max_evaluations < 1:
        raise ControllerError(f"max_evaluations: expected an integer >= 1, got {max_evaluations!r}")
    if not isinstance(model, ModalModel):
        raise ControllerError(f"model: expected a ModalModel, got {type(model).__name__}")
    spec_keys = set(Specification.fields())
    pattern_keys = set(PolePattern.fields())
    unknown = sorted(set(targets) - spec_keys - pattern_keys)
    if unknown:
        raise TypeError(f"{unknown[0]}: not a pole-placement target; expected one of "
                        f"{', '.join(list(SPECIFICATION) + list(TARGET_HELP))}")
    explicit = _is_explicit(targets)
    given_pattern = {k: v for k, v in targets.items() if k in pattern_keys and (explicit or k not in spec_keys)}
    spec_args = {k: v for k, v in targets.items() if k in spec_keys and not (explicit and k in pattern_keys)}
    for key in ("crossover_hz", "s_max_db"):
        if key in spec_args and spec_args[key] is not None:
            spec_args[key] = _spec_number(spec_args[key], key, low=0.0 if key == "crossover_hz" else -np.inf)
    spec = default_specification(model, **spec_args)
    search = None
    if explicit:
        pattern = dict(given_pattern)
        K = pole_placement(model, fs, **pattern)
    else:
        fixed = {k: v for k, v in given_pattern.items() if k in _FIXABLE}
        layout = PatternSpace(model, fs, spec, fixed)
        extra = {k: v for k, v in given_pattern.items() if k not in _FIXABLE}

        def make(p):
            return pole_placement(model, fs, **{**layout.pattern(p), **extra})

        starts = []
        if layout.nr:
            bw = scan_bandwidth(lambda b: make(layout.vector(derived_pattern(model, fs, b))), model, fs, spec)
            starts.append(layout.vector({**derived_pattern(model, fs, bw), **given_pattern}))
            starts.append(layout.vector({**derived_pattern(model, fs, bw / 1.1), **DAMPED_PATTERN,
                                         "delay_pole_hz": 0.3 * fs, **given_pattern}))
            if layout.nr == len(TARGETS["axis_bandwidth_scale"]):
                tuned = {**TARGETS, "delay_pole_hz": TARGETS["delay_pole_hz"] / 1e4 * fs, **given_pattern}
                starts.append(layout.vector(tuned))
        else:
            starts.append(layout.vector({**derived_pattern(model, fs, fs / 100), **given_pattern}))
        search = optimise_design(make, starts, layout.lower, layout.upper, model, fs, spec, log_scale=layout.log,
                                 maximise_crossover=bool(layout.nr), max_evaluations=int(max_evaluations))
        pattern = {**layout.pattern(search.parameters), **extra}
        K = search.controller
    spec, verdicts, m = checked_design(model, K, fs, spec, stacklevel=4)
    return {"controller": K, "pattern": PolePattern(**pattern), "targets": jsonable(pattern),
            "specification": spec, "verdicts": verdicts, "predicted": m.to_dict(), "search": search}


def design(model: ModalModel, *, fs: float | None = None, **targets) -> LinearController:
    """Modal pole-placement controller for ``model`` at ``fs`` from the engineer's specification.

    Parameters
    ----------
    model : ModalModel
        The design model (rigid modes with ``omega = 0``).
    fs : float, optional
        Controller rate in Hz (default 10 kHz; ``workbench design`` passes the model file's rate).
    **targets
        Fields of :class:`~workbench.specification.Specification` (``crossover_hz``,
        ``s_max_db``, ``flexible_damping``, ``robust_shift``, ``low_frequency_s_db``,
        ``delay_samples``, ``variants``, ...; defaults
        :func:`~workbench.specification.default_specification`), and pattern fields of
        :class:`~workbench.controllers.pole_placement.PolePattern` held fixed in the search
        (``rigid_damping``, ``integral_ratio``, ...). With ``bandwidth_hz`` or ``rigid_poles`` the
        pattern is explicit (``**TARGETS``: the pattern tuned on the paper's stage) and
        ``flexible_damping`` / ``observer_damping`` are its placed damping ratios.

    Returns
    -------
    LinearController

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> K = design(paper_model(), **TARGETS)
    >>> K.n_inputs, K.n_outputs
    (6, 6)
    >>> design(paper_model(), crossover_hz="fast")
    Traceback (most recent call last):
    ...
    workbench.errors.ControllerError: crossover_hz: expected a number, got 'fast'
    """
    return design_report(model, fs=fs, **targets)["controller"]


def specification(model: ModalModel, **targets) -> Specification:
    """The specification (for the controller file) of ``design(model, **targets)``."""
    return design_report(model, **targets)["specification"]


def main(argv=None, *, design: Callable[..., LinearController] = design, script: str = __file__,
         design_report: Callable[..., dict] | None = design_report) -> int:
    """Design and save: ``--model MODEL.npz --out C.npz [--target K=V ...]``."""
    return script_main(design, DESCRIPTION, argv, script=script, design_report=design_report)


if __name__ == "__main__":
    sys.exit(main())
