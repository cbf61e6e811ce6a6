"""The python-control conversion of the model layer: names, delays, ``control.StateSpace`` in and out.

python-control rejects ``'.'`` in signal names (:func:`control_name`) and has no transport
delay in a state space: :func:`to_control` makes the delays states (exactly for a discrete
model, by a Pade approximation on request for a continuous one) and records the original names
on the system, which :func:`system_parts` reads back. The model classes call these
(:meth:`StateSpaceModel.to_control <workbench.models.StateSpaceModel.to_control>`,
:meth:`~workbench.models.StateSpaceModel.from_control`); :mod:`workbench.interop` is the
public front. python-control is imported only when a conversion is asked for.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._checks import integer
from ..errors import ModelError, WorkbenchError

__all__ = ["control_name", "control_names", "recorded_names", "to_control", "system_parts"]


def control_name(name: str) -> str:
    """A name python-control accepts: every ``'.'`` replaced by ``'_'`` (nothing else changes).

    >>> control_name("baseline 88.125 Hz")
    'baseline 88_125 Hz'
    """
    return str(name).replace(".", "_")


def control_names(names: Sequence[str], what: str, error: type[WorkbenchError]) -> list[str]:
    """``names`` made acceptable to python-control (:func:`control_name`); clashes raise ``error`` naming ``what``."""
    out = [control_name(s) for s in names]
    if len(set(out)) != len(out):
        dup = sorted({s for s in out if out.count(s) > 1})
        raise error(f"{what}: expected names that stay distinct for python-control ('.' -> '_'), "
                    f"got {list(names)} (clashing: {dup})")
    return out


def recorded_names(sys) -> dict | None:
    """The workbench names recorded on ``sys`` by ``to_control``, if its labels are still the recorded ones."""
    rec = getattr(sys, "workbench_names", None)
    if (isinstance(rec, dict) and tuple(sys.input_labels) == tuple(rec.get("control_inputs", ()))
            and tuple(sys.output_labels) == tuple(rec.get("control_outputs", ()))):
        return rec
    return None


def _pade_inputs(model: Any, order: Any) -> Any:
    """``model`` (continuous) with each delayed input preceded by an order-``order`` Pade approximation."""
    import control as ct
    import scipy.signal

    order = integer(order, "pade_order", ModelError, low=1)
    n, m = model.n_states, model.n_inputs
    blocks = []
    Dp = np.eye(m)
    for j, tau in enumerate(model.input_delay):
        if tau > 0:
            num, den = ct.pade(float(tau), int(order))
            a, b, c, d = scipy.signal.tf2ss(num, den)
            blocks.append((j, a, b[:, 0], c[0], float(d[0, 0])))
    npd = sum(blk[1].shape[0] for blk in blocks)
    Ap, Bp, Cp = np.zeros((npd, npd)), np.zeros((npd, m)), np.zeros((m, npd))
    i = 0
    for j, a, b, c, d in blocks:
        k = a.shape[0]
        Ap[i:i + k, i:i + k], Bp[i:i + k, j], Cp[j, i:i + k] = a, b, c
        Dp[j, j] = d
        i += k
    A = np.block([[model.A, model.B @ Cp], [np.zeros((npd, n)), Ap]])
    B = np.vstack([model.B @ Dp, Bp])
    C = np.hstack([model.C, model.D @ Cp])
    return dataclasses.replace(model, A=A, B=B, C=C, D=model.D @ Dp, dt=0.0, input_delay=None)



def to_control(model: Any, *, pade_order: int | None = None, label: str | None = None,
               error: type[WorkbenchError] = ModelError) -> Any:
    """``model`` (a :class:`~workbench.models.StateSpaceModel`) as a ``control.StateSpace``.

    Input delays become states: exactly for a discrete model (``delays_as_states``), by the
    order-``pade_order`` Pade approximation for a continuous one (refused without it). Names go
    through :func:`control_name`, clashes raise ``error``; the originals are recorded on the
    result as ``workbench_names`` (a controller's with its ``label``).
    """
    import control as ct

    inputs = control_names(model.input_names, "input_names", error)
    outputs = control_names(model.output_names, "output_names", error)
    plain = model
    if np.any(model.input_delay):
        if model.is_discrete:
            plain = model.delays_as_states()
        elif pade_order is None:
            raise ModelError(
                f"input_delay: a continuous model with input delays {model.input_delay.tolist()} s has no "
                f"delay-free python-control state space; pass pade_order=N for a Pade approximation, "
                f"or sample it first (c2d(dt) makes the delays exact states)")
        else:
            plain = _pade_inputs(model, pade_order)
    sys = ct.ss(plain.A, plain.B, plain.C, plain.D, plain.dt if plain.is_discrete else 0,
                inputs=inputs, outputs=outputs, name=None if label is None else control_name(label))
    sys.workbench_names = {
        "kind": "model" if label is None else "controller", "name": label,
        "inputs": tuple(model.input_names), "outputs": tuple(model.output_names),
        "control_inputs": tuple(inputs), "control_outputs": tuple(outputs),
    }
    return sys


def system_parts(sys: Any, input_names: Sequence[str] | None = None,
                 output_names: Sequence[str] | None = None) -> tuple[Any, ...]:
    """``(A, B, C, D, dt, input_names, output_names, recorded, sys)`` of a python-control system.

    ``sys`` is a ``control.StateSpace`` or anything ``control.ss`` converts (returned as the
    state space); ``dt`` is ``0.0`` for continuous time (``True``, an unspecified sample time,
    is refused). Names default to the originals recorded by :func:`to_control` (while the
    labels are still the sanitised ones, ``recorded`` is that record), else to the labels.
    """
    import control as ct

    if not isinstance(sys, ct.StateSpace):
        try:
            sys = ct.ss(sys)
        except Exception as exc:  # python-control raises several types for what it cannot convert
            raise ModelError(f"sys: expected a python-control StateSpace, "
                             f"got {type(sys).__name__} ({exc})") from exc
    rec = recorded_names(sys)
    dt = sys.dt
    if dt is True or (dt is not None and not isinstance(dt, (int, float, np.integer, np.floating))):
        raise ModelError(f"sys.dt: expected 0 (continuous) or a sample time > 0 s, got {dt!r} (unspecified)")
    dt = 0.0 if dt is None else float(dt)
    inputs = input_names if input_names is not None else (rec["inputs"] if rec else list(sys.input_labels))
    outputs = output_names if output_names is not None else (rec["outputs"] if rec else list(sys.output_labels))
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    return A, B, C, D, dt, inputs, outputs, rec, sys
