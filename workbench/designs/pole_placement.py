"""Pole-placement modal controller designed from what an engineer specifies.

``design(model, crossover_hz=..., s_max_db=6, flexible_damping=...)`` returns the controller;
run as a module::

    python -m workbench.designs.pole_placement --model MODEL.npz --out pp.npz [--target crossover_hz=150]

The pole pattern is derived from the design model, not tuned on one stage:

- **Flexible modes**: each gets ``flexible_damping`` (default 0.2) scaled by its
  controllability (:func:`workbench.controllers.pole_placement.controllability_damping`: the
  mode's Hankel measure over the strongest flexible mode's; a mode below a quarter of it gets
  proportionally less added damping and keeps at least its own). The observer pairs are damped
  10 % more (at most 0.95), so a mode a few percent off is still estimated with about the right
  phase.
- **Rigid axes**: pairs with damping 0.8, the integrator pole below the pair frequency
  (``integral_ratio`` 8: at ``bandwidth / 8``), rigid observer pairs at 5 x (damping 0.9),
  delayed-input states at ``0.39 fs``.
- **Bandwidth**: with ``crossover_hz`` the rigid pairs' frequency is solved (secant steps)
  so that the lowest per-axis crossover *on the design model* is ``crossover_hz``; without
  it, the highest bandwidth whose loop on the design model is stable with ``||S||inf <=
  s_max_db - design_margin_db`` (a scan and bisection on the design model, :func:`_search`).
- When the design model predicts ``||S||inf`` above ``s_max_db`` the design warns
  (:class:`~workbench.controllers.pole_placement.DesignWarning`).

Any field of :class:`~workbench.controllers.pole_placement.PolePlacementTargets` can be given
(``flexible_poles``, ``observer_ratio``, ...): the given ones replace the derived ones. With
``bandwidth_hz`` or ``rigid_poles`` the pattern is explicit: it is used as given (the
fields' own defaults for the rest, ``flexible_damping`` not scaled), exactly
:func:`~workbench.controllers.pole_placement.pole_placement`. ``TARGETS`` is the pattern
tuned once on the paper's stage (a local search for the smallest ``||S||inf`` with
crossovers >= 205 Hz on x, y, z); the demo passes it explicitly, ``design(model,
**TARGETS)``. See ``docs/controller.md``.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable

import numpy as np

from .._checks import real_number
from ..controllers.base import LinearController
from ..controllers.pole_placement import (
    TARGET_HELP,
    DesignWarning,
    PolePlacementTargets,
    controllability_damping,
    pole_placement,
)
from ..controllers.scripts import script_main
from ..errors import ControllerError
from ..io import jsonable
from ..models import ModalModel

__all__ = ["TARGETS", "SPECIFICATION", "PATTERN", "DERIVED_DEFAULTS", "design", "specification", "design_report",
           "main"]

#: Pole pattern tuned once on the paper's stage (see :func:`pole_placement_design`).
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

#: What the design is asked for: (unit, default, meaning).
SPECIFICATION = {
    "fs": ("Hz", "the model's rate, else 10000", "controller sample rate"),
    "crossover_hz": ("Hz", "none: highest that meets s_max_db",
                     "lowest per-axis crossover |L_ii| = 1 on the design model"),
    "s_max_db": ("dB", "6.0", "||S||inf limit (the bandwidth search's and the validation target)"),
    "flexible_damping": ("1", "0.2 (explicit pattern: 0.15, not scaled)",
                         "closed-loop damping of the flexible modes, scaled per mode by its controllability; a list "
                         "(one per flexible mode) is used as given"),
    "design_margin_db": ("dB", "0.5", "the bandwidth search aims at s_max_db - design_margin_db on the model"),
    "robust_shift": ("1", "0.03", "validation target: flexible frequencies scaled by 1 +/- robust_shift"),
    "robust_s_max_db": ("dB", "s_max_db + 1.5", "validation target: ||S||inf of the shifted plants"),
}

#: The generic rigid-axis pattern of the derived design (fractions of the rigid pairs' frequency).
PATTERN = dict(rigid_damping=0.8, integral_ratio=8.0, observer_ratio=5.0, observer_rigid_damping=0.9)

#: The defaults of the pattern fields in the derived design (``workbench design --list-targets``).
DERIVED_DEFAULTS = {
    "bandwidth_hz": "from crossover_hz, or the search",
    "rigid_damping": "0.8", "integral_ratio": "8.0", "observer_ratio": "5.0", "observer_rigid_damping": "0.9",
    "delay_pole_hz": "0.39 fs", "observer_damping": "1.1 x flexible_damping (at most 0.95)",
}

DESCRIPTION = "pole placement (modal state feedback + observer) from crossover_hz, s_max_db, flexible_damping"

_SPEC_KEYS = ("crossover_hz", "s_max_db", "design_margin_db", "robust_shift", "robust_s_max_db")


def _spec_number(value, name: str, low: float = 0.0) -> float:
    return real_number(value, name, ControllerError, low=low, strict=True)


def _pattern(model: ModalModel, fs: float, flexible_damping, given: dict) -> dict:
    """The derived pattern with the explicitly given targets on top."""
    out = dict(PATTERN, delay_pole_hz=0.39 * fs)
    if "flexible_poles" not in given and "flexible_damping" not in given:
        d = 0.2 if flexible_damping is None else flexible_damping
        if isinstance(d, (list, tuple, np.ndarray)):
            fb = tuple(float(v) for v in d)
        else:
            fb = controllability_damping(model, d)
        out["flexible_damping"] = fb if len(fb) else 0.2
        if "observer_damping" not in given and "observer_poles" not in given and len(fb):
            out["observer_damping"] = tuple(min(0.95, 1.1 * v) for v in fb)
    out.update(given)
    return out


def _metrics(model, K, fs):
    from ..analysis import _flexible_hz, frequency_grid, loop_metrics

    return loop_metrics(model, K, fs, f_hz=frequency_grid(fs, n=1200, dense=_flexible_hz(model)))


def _solve_crossover(model, fs, pattern, crossover_hz):
    """Rigid pairs' frequency that puts the lowest per-axis crossover on the model at ``crossover_hz``."""
    top = 0.999 * fs / 8
    bw = min(crossover_hz / 1.15, top)
    for _ in range(6):
        K = pole_placement(model, fs, **{**pattern, "bandwidth_hz": bw})
        m = _metrics(model, K, fs)
        xo = float(np.nanmin(m.crossover_hz)) if np.any(np.isfinite(m.crossover_hz)) else float("nan")
        if not np.isfinite(xo) or abs(xo / crossover_hz - 1) < 2e-3:
            break
        new = min(bw * crossover_hz / xo, top)
        if new == bw:
            break
        bw = new
    return bw


def _search_grid(model, fs: float) -> np.ndarray:
    """A lighter grid for the search: 600 log points and 120 points within +/-8 % of each mode."""
    from ..analysis import _flexible_hz

    f = [np.geomspace(1.0, 0.499 * fs, 600)]
    for fm in _flexible_hz(model):
        if fm < 0.5 * fs:
            f.append(np.linspace(0.92 * fm, min(1.08 * fm, 0.499 * fs), 120))
    return np.unique(np.concatenate(f))


def _s_peak(model, K, fs: float, f_hz) -> float:
    """``||S||inf`` in dB on ``f_hz``, ``inf`` for an unstable loop."""
    from ..simulate import closed_loop_matrix, closed_loop_response

    if np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(model, K, fs)))) >= 1.0:
        return float("inf")
    S = closed_loop_response(model, K, f_hz, fs=fs).S
    return float(20 * np.log10(np.max(np.linalg.svd(S, compute_uv=False)[:, 0])))


def _search(model, fs, pattern, limit_db, s_max_db):
    """Highest rigid-pair frequency whose loop on the design model is stable with ``||S||inf <= limit_db``.

    A geometric scan (factor 1.15) from ``min(10 Hz, fs/400)`` up to ``fs/8``: ``||S||inf`` is not
    monotonic in the bandwidth (too low a bandwidth against strongly damped flexible modes
    fails too), so the scan goes on past early failures and stops at the first failure after
    a pass (or, with no pass yet, once ``||S||inf`` has risen for four steps 3 dB above its
    lowest value); the edge is then bisected to 0.5 %.
    """
    f_hz = _search_grid(model, fs)

    def peak(bw):
        try:
            K = pole_placement(model, fs, **{**pattern, "bandwidth_hz": bw})
        except ControllerError:
            return float("inf")
        return _s_peak(model, K, fs, f_hz)

    top = 0.999 * fs / 8
    bw, good, bad = min(10.0, fs / 400), None, None
    lowest, rising = float("inf"), 0
    while bw <= top:
        sp = peak(bw)
        if sp <= limit_db:
            good = bw
        elif good is not None:
            bad = bw
            break
        rising = rising + 1 if sp > lowest + 3.0 else 0
        lowest = min(lowest, sp)
        if good is None and rising >= 4:
            break
        bw *= 1.15
    if good is None:
        raise ControllerError(f"s_max_db: expected a target the design model can meet, got {s_max_db:g} dB "
                              f"(no rigid bandwidth up to fs/8 = {fs / 8:g} Hz keeps ||S||inf <= {limit_db:g} dB "
                              f"on the design model, lowest {lowest:.2f} dB; lower flexible_damping or raise "
                              f"s_max_db)")
    if bad is not None:
        while bad / good - 1 > 5e-3:
            mid = np.sqrt(good * bad)
            good, bad = (mid, bad) if peak(mid) <= limit_db else (good, mid)
    return float(good)


def design_report(model: ModalModel, *, fs: float | None = None, crossover_hz: float | None = None,
                  s_max_db: float = 6.0, flexible_damping=None, design_margin_db: float = 0.5,
                  robust_shift: float = 0.03, robust_s_max_db: float | None = None, **targets) -> dict:
    """The design and what it was made for: ``{"controller", "targets", "specification",
    "predicted"}`` (the pole pattern used, the verifiable targets, the design model's metrics).

    See :func:`design` for the arguments.
    """
    fs = 10_000.0 if fs is None else _spec_number(fs, "fs")
    s_max_db = _spec_number(s_max_db, "s_max_db", low=-np.inf)
    design_margin_db = _spec_number(design_margin_db, "design_margin_db", low=-np.inf)
    if crossover_hz is not None:
        crossover_hz = _spec_number(crossover_hz, "crossover_hz")
    if not isinstance(model, ModalModel):
        raise ControllerError(f"model: expected a ModalModel, got {type(model).__name__}")
    unknown = sorted(set(targets) - set(PolePlacementTargets.fields()))
    if unknown:
        raise TypeError(f"{unknown[0]}: not a pole-placement target; expected one of "
                        f"{', '.join(list(SPECIFICATION) + list(TARGET_HELP))}")
    if targets.get("bandwidth_hz") is not None or targets.get("rigid_poles") is not None:
        # an explicit pole pattern: used as given (PolePlacementTargets' defaults for the rest)
        pattern = dict(targets)
        if flexible_damping is not None:
            pattern["flexible_damping"] = flexible_damping
    else:
        pattern = _pattern(model, fs, flexible_damping, targets)
    if pattern.get("bandwidth_hz") is None and pattern.get("rigid_poles") is None:
        if not model.integrating().size:   # no rigid axes: the loop only damps the flexible modes
            pattern["bandwidth_hz"] = fs / 100
        elif crossover_hz is not None:
            pattern["bandwidth_hz"] = _solve_crossover(model, fs, pattern, crossover_hz)
        else:
            pattern["bandwidth_hz"] = _search(model, fs, pattern, s_max_db - design_margin_db, s_max_db)
    K = pole_placement(model, fs, **pattern)
    m = _metrics(model, K, fs)
    predicted = m.to_dict()
    if not m.stable or m.S_peak_db > s_max_db + 1e-9:
        warnings.warn(f"s_max_db: the design model predicts ||S||inf = {m.S_peak_db:.2f} dB "
                      f"({'stable' if m.stable else 'UNSTABLE'}) above the target {s_max_db:g} dB", DesignWarning,
                      stacklevel=3)
    xo = float(np.nanmin(m.crossover_hz)) if np.any(np.isfinite(m.crossover_hz)) else None
    fb = pattern.get("flexible_damping")
    fb = (min(fb) if isinstance(fb, tuple) else fb) if fb is not None else None
    if pattern.get("flexible_poles") is not None:
        fb = min(z for _, z in pattern["flexible_poles"])
    spec = {
        "fs": fs,
        "crossover_hz": crossover_hz if crossover_hz is not None else xo,
        "crossover_tolerance": 0.05,
        "s_max_db": s_max_db,
        "flexible_damping": None if fb is None or not model.indices("flexible").size else 0.9 * float(fb),
        "robust_shift": float(robust_shift),
        "robust_s_max_db": float(s_max_db + 1.5 if robust_s_max_db is None else robust_s_max_db),
    }
    return {"controller": K, "targets": jsonable(pattern), "specification": spec, "predicted": predicted}


def design(model: ModalModel, *, fs: float | None = None, crossover_hz: float | None = None, s_max_db: float = 6.0,
           flexible_damping=None, **targets) -> LinearController:
    """Modal pole-placement controller for ``model`` at ``fs`` from the engineer's targets.

    Parameters
    ----------
    model : ModalModel
        The design model (rigid modes with ``omega = 0``).
    fs : float, optional
        Controller rate in Hz (default 10 kHz; ``workbench design`` passes the model file's rate).
    crossover_hz : float, optional
        Lowest per-axis crossover on the design model; default the highest bandwidth that keeps
        ``||S||inf <= s_max_db - design_margin_db`` on the design model.
    s_max_db : float
        ``||S||inf`` limit in dB (default 6).
    flexible_damping : float or sequence of float, optional
        Damping of the flexible modes (default 0.2), scaled per mode by its controllability; a
        sequence (one per flexible mode) is used as given.
    **targets
        ``design_margin_db``, ``robust_shift``, ``robust_s_max_db`` (see :data:`SPECIFICATION`)
        or any field of :class:`~workbench.controllers.pole_placement.PolePlacementTargets`
        (replacing the derived one), e.g. ``**TARGETS`` for the pattern tuned on the paper's stage.

    Returns
    -------
    LinearController

    Examples
    --------
    >>> from workbench.models import paper_model
    >>> K = design(paper_model(), crossover_hz=150.0)
    >>> K.n_inputs, K.n_outputs
    (6, 6)
    >>> design(paper_model(), crossover_hz="fast")
    Traceback (most recent call last):
    ...
    workbench.errors.ControllerError: crossover_hz: expected a number, got 'fast'
    """
    return design_report(model, fs=fs, crossover_hz=crossover_hz, s_max_db=s_max_db,
                         flexible_damping=flexible_damping, **targets)["controller"]


def specification(model: ModalModel, **targets) -> dict:
    """The verifiable targets (for the controller file) of ``design(model, **targets)``."""
    return design_report(model, **targets)["specification"]


def main(argv=None, *, design: Callable[..., LinearController] = design, script: str = __file__,
         design_report: Callable[..., dict] | None = design_report) -> int:
    """Design and save: ``--model MODEL.npz --out C.npz [--target K=V ...]``."""
    return script_main(design, DESCRIPTION, argv, script=script, design_report=design_report)


if __name__ == "__main__":
    sys.exit(main())
