"""Classical design: decoupling, per-axis PID + lead + low-pass and notches, searched on the design model.

``design(model, **targets)`` returns the controller; run as a module::

    python -m workbench.designs.classical --model MODEL.npz --out classical.npz [--target s_max_db=6]

What a stage engineer tunes by hand today (:mod:`workbench.controllers.classical`): the
baseline's rigid-body decoupling and per-axis PID-lead with a second-order low-pass, plus one
skewed notch per flexible mode that the axis's loop sees (the mode's peak on that decoupled
axis at least ``notch_threshold_db`` relative to the rigid line,
:func:`~workbench.controllers.classical.derived_notches`). The free parameters (per axis the
crossover; the shared lead, integrator and low-pass ratios and the low-pass damping; per notch
its frequency ratio on the mode, its width (pole damping), its depth (zero over pole damping)
and its skew (pole over zero frequency)) are searched by
:func:`workbench.designs.search.optimise_design`, as the pole placement's, for the highest
lowest crossover of ``crossover_axes`` meeting every target of the
:class:`~workbench.specification.Specification` on the design model and its variants. The
starts: the baseline's :data:`~workbench.designs.baseline.SHAPE` with the inverse-resonance
notches (zeros at the modes' frequencies and damping, poles damped 0.3), and
:data:`DERIVED_SHAPE` with narrower notches, each at the highest crossover a scan finds
meeting ``s_max_db`` on the nominal model, and :data:`DERIVED_SHAPE` again below that
(:data:`START_STEPS`).

A notch leaves the flexible mode it cuts at about its open-loop damping (0.009 on the paper's
stage): this structure does not place the flexible poles, so the search does not constrain
``flexible_damping`` (a constraint no parameter moves leaves the search minimising that
violation instead of raising the crossover). The target stays in the specification and is
checked like every other: :func:`~workbench.specification.check_targets` on the design model
before the design is stored, a :class:`~workbench.controllers.pole_placement.DesignWarning`
naming each missed target and by how much, and ``workbench design --check`` exits 1. Give
``flexible_damping=null`` for a specification without it. With ``bandwidth_hz`` the loop is
explicit (that crossover on every axis, the shape given or :data:`SHAPE`, the derived
notches; no search), its targets checked the same way. See ``docs/controller.md``.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .._checks import real_number
from ..controllers.base import LinearController
from ..controllers.classical import NOTCH_THRESHOLD_DB, Notch, classical_controller, derived_notches
from ..controllers.scripts import script_main
from ..errors import ControllerError
from ..io import jsonable
from ..models import ModalModel
from ..specification import SPECIFICATION_HELP, Specification, default_specification
from .baseline import SHAPE
from .search import checked_design, optimise_design, scan_bandwidth

__all__ = ["SHAPE", "DERIVED_SHAPE", "START_STEPS", "SPECIFICATION", "ClassicalSpace", "integral_ratio_for", "design",
           "design_report", "main"]

#: The second start's loop shape: a higher, less damped low-pass and narrower notches; its integrator
#: is derived from the specification at each scanned crossover (:func:`integral_ratio_for`).
DERIVED_SHAPE = dict(lead_ratio=4.0, integral_ratio=None, lowpass_ratio=8.0, lowpass_damping=0.4,
                     notch_pole_damping=0.12)

#: The derived shape also starts at the scanned crossover over these factors (the scan meets ``s_max_db``
#: on the nominal plant only; a start that also holds on the shifted modes is one the search can raise).
START_STEPS = (1.15, 1.3, 1.5, 1.7)

#: What the design is asked for: (unit, default, meaning) -- the rate, the loop's own fields, the specification's.
SPECIFICATION = {
    "fs": ("Hz", "the model's rate, else 10000", "controller sample rate"),
    "bandwidth_hz": ("Hz", "none: searched per axis", "an explicit loop: this crossover on every axis, no search"),
    "lead_ratio": ("1", "searched from 4.0", "lead zero at crossover / lead_ratio, pole at crossover x lead_ratio "
                   "(given: held fixed)"),
    "integral_ratio": ("1", "searched from 10.0", "integrator corner at crossover / integral_ratio (given: fixed)"),
    "lowpass_ratio": ("1", "searched from 6.0", "second-order low-pass at lowpass_ratio x crossover (given: fixed)"),
    "lowpass_damping": ("1", "searched from 0.7", "damping of the low-pass (given: fixed)"),
    "notch_threshold_db": ("dB", f"{NOTCH_THRESHOLD_DB:g}", "a notch on an axis for each flexible mode whose peak on "
                           "that decoupled axis "
                           "is at least this relative to the rigid line"),
    **SPECIFICATION_HELP,
    "max_evaluations": ("1", "900", "design evaluations of the search (over all starts; its only budget)"),
}

DESCRIPTION = ("classical (decoupling + per-axis PID-lead + low-pass + notches at the modes) searched for the "
               "highest crossover meeting the specification")


class ClassicalSpace:
    """The box the search moves in (``lower``, ``upper``, ``log``); ``vector(shape)`` and
    ``loop(vector)`` convert. The vector: ``[crossover (per axis, Hz), lead_ratio,
    integral_ratio, lowpass_ratio, lowpass_damping]`` then per notch ``[frequency ratio on its
    mode, pole damping, depth (zero over pole damping), skew (pole over zero frequency)]``.
    ``fixed`` (shape fields) are held at their values."""

    SHAPE_FIELDS = ("lead_ratio", "integral_ratio", "lowpass_ratio", "lowpass_damping")

    def __init__(self, n_axes: int, fs: float, notches: Sequence[Notch], fixed: dict):
        self.n, self.fs, self.notches = n_axes, float(fs), tuple(notches)
        n = self.n
        lo = [max(1.0, fs / 1000)] * n + [1.5, 2.0, 1.5, 0.2]
        hi = [0.999 * fs / 8] * n + [10.0, 100.0, 20.0, 1.5]
        logs = [True] * n + [True, True, True, False]
        for nt in self.notches:
            lo += [0.85, 0.02, 1e-3, 0.7]
            hi += [min(1.15, 0.49 * fs / nt.frequency_hz), 1.0, 1.0, min(1.4, 0.49 * fs / nt.frequency_hz)]
            logs += [False, True, True, True]
        self.lower, self.upper, self.log = np.array(lo), np.array(hi), np.array(logs)
        for name, value in fixed.items():
            i = n + self.SHAPE_FIELDS.index(name)
            self.lower[i] = self.upper[i] = float(value)

    def vector(self, shape: dict, crossover_hz: float | Sequence[float],
               spec: Specification | None = None) -> np.ndarray:
        """The vector of ``shape`` (the shape fields, ``notch_pole_damping`` for every notch, or
        ``notches``: Notch records in this space's order) at ``crossover_hz``; an
        ``integral_ratio`` of None is derived from ``spec`` (:func:`integral_ratio_for`, at the
        lowest crossover)."""
        p = list(np.broadcast_to(np.asarray(crossover_hz, float).reshape(-1), (self.n,)))
        if shape.get("integral_ratio") is None:
            shape = {**shape, "integral_ratio": integral_ratio_for(spec or Specification(), min(p),
                                                                   float(shape["lead_ratio"]))}
        p += [float(shape[k]) for k in self.SHAPE_FIELDS]
        given = shape.get("notches")
        for j, nt in enumerate(self.notches):
            if given is not None:
                g = given[j]
                p += [g.frequency_hz / nt.frequency_hz, g.pole_damping, g.zero_damping / g.pole_damping,
                      float(g.pole_frequency_hz or g.frequency_hz) / g.frequency_hz]
            else:
                zp = float(shape.get("notch_pole_damping", nt.pole_damping))
                p += [1.0, zp, nt.zero_damping / zp, 1.0]
        return np.clip(np.array(p, float), self.lower, self.upper)

    def loop(self, p: np.ndarray) -> dict:
        """The keywords of :func:`~workbench.controllers.classical.classical_controller` at ``p``."""
        n = self.n
        out: dict = {"crossover_hz": tuple(float(v) for v in p[:n])}
        out.update({k: float(p[n + i]) for i, k in enumerate(self.SHAPE_FIELDS)})
        notches = []
        for j, nt in enumerate(self.notches):
            r, zp, depth, skew = (float(v) for v in p[n + 4 + 4 * j:n + 8 + 4 * j])
            f = r * nt.frequency_hz
            notches.append(Notch(axis=nt.axis, mode=nt.mode, frequency_hz=f, zero_damping=depth * zp,
                                 pole_damping=zp, pole_frequency_hz=skew * f))
        out["notches"] = tuple(notches)
        return out


def integral_ratio_for(spec: Specification, crossover_hz: float, lead_ratio: float) -> float:
    """The integrator ratio whose rigid-axis loop meets ``low_frequency_s_db`` (less the design
    margin) at ``low_frequency_hz``: below the lead, ``|L(j w)| = (w_c / w)^2 / a sqrt(1 + (w_i / w)^2)``
    and ``|S| ~ 1 / |L|``; clipped to the search box ``[2, 100]`` (the baseline's 10 without that target)."""
    if spec.low_frequency_s_db is None:
        return float(SHAPE["integral_ratio"])
    need = 10 ** (-(spec.low_frequency_s_db - spec.design_margin_db) / 20) + 1.0
    w, wc = spec.low_frequency_hz, float(crossover_hz)
    k = (wc / w) ** 2 / lead_ratio
    wi = w * np.sqrt(max((need / k) ** 2 - 1.0, 0.0))
    return float(np.clip(wc / max(wi, 1e-9), 2.0, 100.0))


def _number(value, name: str, low: float = 0.0, strict: bool = True) -> float:
    return real_number(value, name, ControllerError, low=low, strict=strict)


def design_report(model: ModalModel, *, fs: float | None = None, max_evaluations: int = 900,
                  notch_threshold_db: float = NOTCH_THRESHOLD_DB, bandwidth_hz: float | None = None, **targets) -> dict:
    """The design and what it was made for: ``{"controller", "targets", "specification",
    "verdicts", "predicted", "search"}`` (as :func:`workbench.designs.pole_placement.design_report`;
    ``targets`` the loop used: per-axis crossovers, shape and notches; ``search`` None for an
    explicit loop). See :func:`design` for the arguments.
    """
    fs = 10_000.0 if fs is None else _number(fs, "fs")
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, (int, float, np.integer, np.floating)) \
            or not float(max_evaluations).is_integer() or max_evaluations < 1:
        raise ControllerError(f"max_evaluations: expected an integer >= 1, got {max_evaluations!r}")
    if not isinstance(model, ModalModel):
        raise ControllerError(f"model: expected a ModalModel, got {type(model).__name__}")
    threshold = real_number(notch_threshold_db, "notch_threshold_db", ControllerError)
    shape_keys = set(ClassicalSpace.SHAPE_FIELDS)
    unknown = sorted(set(targets) - shape_keys - set(Specification.fields()))
    if unknown:
        raise TypeError(f"{unknown[0]}: not a classical target; expected one of {', '.join(SPECIFICATION)}")
    low = {"lead_ratio": (1.0, False), "integral_ratio": (0.0, True), "lowpass_ratio": (0.0, True),
           "lowpass_damping": (0.0, True)}
    fixed = {k: _number(v, k, *low[k]) for k, v in targets.items() if k in shape_keys}
    spec_args = {k: v for k, v in targets.items() if k not in shape_keys}
    spec = default_specification(model, **spec_args)
    if not model.integrating().size:
        raise ControllerError("model: expected rigid-body modes to decouple (the classical loop closes each rigid "
                              "axis), found none")
    notches = derived_notches(model, fs, threshold)
    n_axes = model.integrating().size
    space = ClassicalSpace(n_axes, fs, notches, fixed)
    search = None
    loop: dict[str, Any]
    if bandwidth_hz is not None:
        loop = {"crossover_hz": _number(bandwidth_hz, "bandwidth_hz"), **SHAPE, **fixed, "notches": notches}
        K = classical_controller(model, fs, **loop)
    else:
        def make(p: np.ndarray) -> LinearController:
            return classical_controller(model, fs, **space.loop(p))

        def make_at(shape: dict, b: float) -> LinearController:
            return make(space.vector(shape, b, spec))

        starts = []
        for shape in ({**SHAPE, **fixed}, {**DERIVED_SHAPE, **fixed}):
            bw = scan_bandwidth(functools.partial(make_at, shape), model, fs, spec)
            starts.append(space.vector(shape, bw, spec))
        # the scan meets s_max_db on the nominal plant only: lower starts for the shifted modes and the variants
        starts += [space.vector({**DERIVED_SHAPE, **fixed}, bw / k, spec) for k in START_STEPS]
        # the structure does not place the flexible poles: their damping is checked, not searched (module docstring)
        search = optimise_design(make, starts, space.lower, space.upper, model, fs,
                                 spec.replace(flexible_damping=None), log_scale=space.log,
                                 max_evaluations=int(max_evaluations))
        loop = space.loop(search.parameters)
        K = search.controller
    spec, verdicts, m = checked_design(model, K, fs, spec, stacklevel=4)
    record = {**loop, "notches": [nt.to_dict() for nt in loop["notches"]], "notch_threshold_db": threshold}
    return {"controller": K, "targets": jsonable(record), "specification": spec, "verdicts": verdicts,
            "predicted": m.to_dict(), "search": search}


def design(model: ModalModel, *, fs: float | None = None, **targets) -> LinearController:
    """Classical controller for ``model`` at ``fs`` from the engineer's specification.

    Parameters
    ----------
    model : ModalModel
        The design model (rigid modes with ``omega = 0``, ``C_r B_r`` square and invertible).
    fs : float, optional
        Controller rate in Hz (default 10 kHz; ``workbench design`` passes the model file's rate).
    **targets
        Fields of :class:`~workbench.specification.Specification` (defaults
        :func:`~workbench.specification.default_specification`), the loop's shape fields held
        fixed in the search (``lead_ratio``, ``integral_ratio``, ``lowpass_ratio``,
        ``lowpass_damping``), ``notch_threshold_db``, ``max_evaluations``, or ``bandwidth_hz``
        for an explicit loop (no search).

    Returns
    -------
    LinearController

    Examples
    --------
    ``design(paper_model())`` searches (about 35 s); an explicit loop warns what it misses:

    >>> import warnings
    >>> from workbench.models import paper_model
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     K = design(paper_model(), bandwidth_hz=60.0, robust_shift=0.0)
    >>> K.name, sorted(str(w.message).split(":")[0] for w in caught)
    ('classical 60 Hz', ['flexible_damping', 'low_frequency', 's_max_db'])
    """
    return design_report(model, fs=fs, **targets)["controller"]


def main(argv=None, *, design: Callable[..., LinearController] = design, script: str = __file__,
         design_report: Callable[..., dict] | None = design_report) -> int:
    """Design and save: ``--model MODEL.npz --out C.npz [--target K=V ...]``."""
    return script_main(design, DESCRIPTION, argv, script=script, design_report=design_report)


if __name__ == "__main__":
    sys.exit(main())
