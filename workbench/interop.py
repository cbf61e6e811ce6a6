"""python-control both ways: workbench models, controllers and FRFs as ``control`` systems and back.

* :func:`to_control` turns a :class:`~workbench.models.StateSpaceModel` (continuous or
  discrete), a :class:`~workbench.models.ModalModel`, a
  :class:`~workbench.models.LinearController` or a measured FRF into a ``control.StateSpace``
  (``control.FrequencyResponseData`` for an FRF) with the same ``dt`` and signal names.
* :func:`from_control` turns a python-control system back into a ``StateSpaceModel`` or a
  ``LinearController``. A model without input delays makes the round trip
  ``from_control(to_control(m))`` exactly (same matrices, ``dt`` and names).

The state-space conversions are the model's own methods
(:meth:`workbench.models.StateSpaceModel.to_control` /
:meth:`~workbench.models.StateSpaceModel.from_control`, the same for
:class:`~workbench.models.LinearController`); this module is their front, dispatching on the
type and adding the FRF export.

**Input delays.** python-control state spaces have no transport delay, so a delay becomes
states. For a discrete model that is exact (:meth:`~workbench.models.StateSpaceModel.delays_as_states`:
multiples of ``dt`` as a shift register of past inputs, a fractional part by the ZOH
augmentation of the underlying continuous model). A continuous model with a nonzero
``input_delay`` is refused with a :class:`~workbench.errors.ModelError` unless
``pade_order=N`` is given: each delayed input is then preceded by the order-``N`` Pade
approximation ``control.pade(tau, N)`` (``N`` extra states per delayed input, appended after
the model's states; exact in gain, phase error growing with ``omega tau``). Sampling first
(``model.c2d(dt)``) keeps the delay exact.

**Signal names.** python-control rejects ``'.'`` in signal and system names (e.g. a
controller named ``"baseline 88.125 Hz"``). Names are sanitised by :func:`control_name`
(every ``'.'`` becomes ``'_'``; nothing else changes) and the original names are kept on the
returned system as the attribute ``workbench_names``, a dict with keys ``"kind"``
(``"model"`` or ``"controller"``), ``"name"``, ``"inputs"``, ``"outputs"`` (the workbench
names) and ``"control_inputs"`` / ``"control_outputs"`` (the sanitised ones).
:func:`from_control` restores the originals from it while the system's labels are still the
sanitised ones (python-control operations return new systems without the attribute). Two
names that become equal after sanitising are refused.

Examples
--------
>>> import numpy as np
>>> from workbench.models import LinearController, StateSpaceModel
>>> m = StateSpaceModel([[-1.0]], [[1.0]], [[1.0]], [[0.0]], input_names=["f"], output_names=["x"])
>>> sys = to_control(m)
>>> sys.input_labels, sys.output_labels, sys.dt
(['f'], ['x'], 0)
>>> back = from_control(sys)
>>> bool(np.array_equal(back.A, m.A)), back.input_names
(True, ('f',))
>>> K = LinearController([[0.5]], [[1.0]], [[1.0]], [[2.0]], 1e-4, ["x"], ["f"], name="lead 1.5 kHz")
>>> Kc = to_control(K)
>>> Kc.name, Kc.dt, from_control(Kc).name
('lead 1_5 kHz', 0.0001, 'lead 1.5 kHz')
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import ModelError
from .models import LinearController, ModalModel, StateSpaceModel, control_name, control_names, recorded_names

__all__ = ["to_control", "from_control", "control_name"]


def _frd(frf):
    import control as ct

    G = np.asarray(frf.G)
    if G.ndim != 3:
        raise ModelError(f"frf.G: expected shape (n_freq, n_outputs, n_inputs), got {G.shape}")
    f = np.asarray(frf.f_hz, float).reshape(-1)
    if f.size != G.shape[0]:
        raise ModelError(f"frf.f_hz: expected {G.shape[0]} frequencies (one per line of G), got {f.size}")
    in_names = tuple(getattr(frf, "input_names", None) or [f"u{i + 1}" for i in range(G.shape[2])])
    out_names = tuple(getattr(frf, "output_names", None) or [f"y{i + 1}" for i in range(G.shape[1])])
    inputs = control_names(in_names, "frf.input_names", ModelError)
    outputs = control_names(out_names, "frf.output_names", ModelError)
    # timebase None ("unspecified"): python-control 0.10 cannot evaluate a discrete-time FRD,
    # and None combines with discrete (controller) and continuous systems alike
    sys = ct.frd(np.ascontiguousarray(G.transpose(1, 2, 0)), 2 * np.pi * f, dt=None, inputs=inputs, outputs=outputs)
    sys.workbench_names = {
        "kind": "frf", "fs": getattr(frf, "fs", None), "inputs": in_names, "outputs": out_names,
        "control_inputs": tuple(inputs), "control_outputs": tuple(outputs),
    }
    return sys


def to_control(obj, *, pade_order: int | None = None):
    """A workbench system as a python-control system.

    Parameters
    ----------
    obj : StateSpaceModel, ModalModel, LinearController or FRF
        A model (continuous or discrete), a controller, or a measured frequency response
        (anything with ``f_hz`` in Hz, ``G`` shaped ``(n_freq, n_out, n_in)`` and ``fs``, e.g.
        :class:`workbench.frf.FRF`).
    pade_order : int, optional
        Only for a continuous model with a nonzero ``input_delay``: the order of the Pade
        approximation of each delay (see the module docstring). Without it such a model is
        refused.

    Returns
    -------
    control.StateSpace or control.FrequencyResponseData
        A state space with ``dt`` (``0`` for continuous time), the signal names (sanitised,
        see :func:`control_name`; originals in ``workbench_names``) and, for a controller,
        the sanitised controller name as the system name. An FRF becomes
        ``control.frd(G (n_out, n_in, n_freq), omega = 2 pi f_hz)``: the measured values at
        the lines, with the unspecified timebase ``dt = None`` (python-control 0.10 cannot
        evaluate a discrete-time FRD; ``None`` combines with discrete controllers, which are
        then evaluated at ``z = exp(j omega dt)``); ``workbench_names["fs"]`` keeps ``fs``.

    Raises
    ------
    ModelError
        A continuous model with an input delay and no ``pade_order``; a fractional delay
        on a discrete model that has no continuous equivalent; an unsupported object.
    """
    if isinstance(obj, ModalModel):
        obj = obj.to_statespace()
    if isinstance(obj, StateSpaceModel):
        return obj.to_control(pade_order=pade_order)
    if hasattr(obj, "f_hz") and hasattr(obj, "G"):
        return _frd(obj)
    raise ModelError(f"obj: expected a StateSpaceModel, ModalModel, LinearController or FRF, got {type(obj).__name__}")


def from_control(sys, *, kind: str | None = None, input_names: Sequence[str] | None = None,
                 output_names: Sequence[str] | None = None, name: str | None = None):
    """A python-control system as a workbench model or controller.

    Parameters
    ----------
    sys : control.StateSpace (or anything ``control.ss`` converts, e.g. a TransferFunction)
        ``sys.dt`` must be ``0`` / ``None`` (continuous) or a sample time > 0 (``True``,
        an unspecified sample time, is refused).
    kind : {"model", "controller"}, optional
        What to build. Default: what :func:`to_control` recorded in ``sys.workbench_names``,
        else ``"model"``. A controller must be discrete.
    input_names, output_names : sequence of str, optional
        Signal names. Default: the originals recorded by :func:`to_control` (while the
        system's labels are still the sanitised ones), else the system's labels.
    name : str, optional
        Controller name. Default: the recorded one, else the system's name, else
        ``"controller"``.

    Returns
    -------
    StateSpaceModel or LinearController
        Without input delays (python-control has none).
    """
    if kind is None:
        import control as ct  # imported on use: python-control loads matplotlib

        rec = recorded_names(sys) if isinstance(sys, ct.StateSpace) else None
        kind = rec["kind"] if rec and rec.get("kind") in ("model", "controller") else "model"
    if kind not in ("model", "controller"):
        raise ModelError(f"kind: expected 'model' or 'controller', got {kind!r}")
    cls = LinearController if kind == "controller" else StateSpaceModel
    return cls.from_control(sys, input_names=input_names, output_names=output_names, name=name)
