"""Controllers: the :class:`Controller` protocol that closes a loop and its linear implementation."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .._checks import names as _names
from ..errors import ControllerError
from .conversion import system_parts, to_control
from .lti import _checked_matrices
from .statespace import StateSpaceModel

__all__ = ["Controller", "LinearController"]


@runtime_checkable
class Controller(Protocol):
    """What closes a loop: a discrete controller from measured outputs to plant inputs.

    The loop convention (``docs/controller.md``): at sample ``k`` the controller is fed
    ``e[k] = y[k] - r[k]`` (feedback sign inside: a positive error makes a restoring force)
    and the ``u`` it returns is applied from sample ``k + 1`` (one sample of computation
    delay, held by the zero-order hold). ``n_batch`` loops run in parallel, so signals are
    ``(n_batch, n)`` arrays.

    The controller itself is immutable; its memory is the ``state`` object that
    :meth:`reset` creates and :meth:`step` returns updated. For :class:`LinearController`
    that is the ``(n_batch, n_states)`` state array; a constrained controller may keep
    anything there (an estimator state, the previous solution as a warm start, ...).

    Attributes
    ----------
    dt : float
        Sample time in seconds.
    input_names : tuple of str
        The measured outputs it reads (``n_in`` of them).
    output_names : tuple of str
        The plant inputs it drives (``n_out``).
    """

    dt: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]

    def reset(self, n_batch: int = 1) -> Any:
        """The state of ``n_batch`` parallel loops before the first sample."""
        ...

    def step(self, state: Any, e: np.ndarray) -> tuple[Any, np.ndarray]:
        """One sample: ``e`` ``(n_batch, n_in)`` -> ``(next state, u (n_batch, n_out))``."""
        ...


@dataclass(frozen=True, eq=False, init=False)
class LinearController(StateSpaceModel):
    """A discrete linear controller ``x+ = Ak x + Bk e``, ``u = Ck x + Dk e`` (a :class:`Controller`).

    A discrete :class:`StateSpaceModel` (``A = Ak`` ... ``D = Dk``, no input delay) from the
    measured outputs (``e = y - r``, feedback sign inside) to the plant inputs, with a
    ``name``. Its frequency response is ``K(z)`` without the loop's one-sample computation
    delay.

    Parameters
    ----------
    Ak, Bk, Ck, Dk : array_like
        Matrices ``(n, n)``, ``(n, l)``, ``(m, n)``, ``(m, l)``.
    dt : float
        Sample time in seconds (> 0).
    input_names : sequence of str, optional
        The measured outputs it reads (default ``y1..yl``).
    output_names : sequence of str, optional
        The plant inputs it drives (default ``u1..um``).
    name : str
        A label.

    Examples
    --------
    >>> K = LinearController([[1.0]], [[1e-4]], [[2.0]], [[5.0]], 1e-4, ["x"], ["u1"], name="PI")
    >>> x = K.reset(2)                                 # two parallel loops
    >>> x, u = K.step(x, np.array([[1.0], [0.5]]))
    >>> u.ravel().tolist(), isinstance(K, Controller)
    ([5.0, 2.5], True)
    """

    name: str = "controller"

    def __init__(self, Ak=None, Bk=None, Ck=None, Dk=None, dt: float | None = None,
                 input_names: Sequence[str] | None = None, output_names: Sequence[str] | None = None,
                 name: str = "controller", *, A=None, B=None, C=None, D=None, input_delay=None) -> None:
        # ``A`` ... ``D`` and ``input_delay`` (the field names) are what ``dataclasses.replace`` passes.
        given = {}
        for short, long_, value, alias in (("A", "Ak", Ak, A), ("B", "Bk", Bk, B), ("C", "Ck", Ck, C),
                                           ("D", "Dk", Dk, D)):
            if (value is None) == (alias is None):
                got = "both" if value is not None else "neither"
                raise ControllerError(f"{long_}: expected the matrix as {long_} or {short} (one of them), got {got}")
            given[long_] = value if value is not None else alias
        if dt is None:
            raise ControllerError("dt: expected a sample time > 0 s, got None")
        if input_delay is not None and np.any(np.asarray(input_delay, dtype=float) != 0):
            raise ControllerError(f"input_delay: expected none (a LinearController has no input delay), got "
                                  f"{np.asarray(input_delay).tolist()}")
        A, B, C, D = _checked_matrices(given["Ak"], given["Bk"], given["Ck"], given["Dk"], ("Ak", "Bk", "Ck", "Dk"),
                                       ControllerError)
        try:
            h = float(dt)
        except (TypeError, ValueError):
            h = float("nan")
        if not (np.isfinite(h) and h > 0):
            raise ControllerError(f"dt: expected a sample time > 0 s, got {dt}")
        for k, v in dict(A=A, B=B, C=C, D=D, dt=h, input_delay=np.zeros(B.shape[1]), name=str(name)).items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "input_names", _names(input_names, B.shape[1], "y", "input_names", ControllerError))
        object.__setattr__(self, "output_names", _names(output_names, C.shape[0], "u", "output_names", ControllerError))

    def _replace(self, **changes) -> StateSpaceModel:
        kw = {f.name: getattr(self, f.name) for f in dataclasses.fields(StateSpaceModel)}
        kw.update(changes)
        if kw["dt"] > 0 and not np.any(kw["input_delay"] if kw["input_delay"] is not None else 0.0):
            return LinearController(kw["A"], kw["B"], kw["C"], kw["D"], kw["dt"], kw["input_names"],
                                    kw["output_names"], self.name)
        return StateSpaceModel(**kw)  # continuous (d2c) or delayed: a plain model

    @property
    def Ak(self) -> np.ndarray:
        return self.A

    @property
    def Bk(self) -> np.ndarray:
        return self.B

    @property
    def Ck(self) -> np.ndarray:
        return self.C

    @property
    def Dk(self) -> np.ndarray:
        return self.D

    # -- python-control ------------------------------------------------------------------
    def to_control(self, *, pade_order: int | None = None):
        """The controller as a ``control.StateSpace`` named after it (see :meth:`StateSpaceModel.to_control
        <workbench.models.StateSpaceModel.to_control>`)."""
        return to_control(self, pade_order=pade_order, label=self.name, error=ControllerError)

    @classmethod
    def from_control(cls, sys, *, input_names: Sequence[str] | None = None,
                     output_names: Sequence[str] | None = None, name: str | None = None) -> LinearController:
        """A controller from a discrete python-control system (see :meth:`StateSpaceModel.from_control
        <workbench.models.StateSpaceModel.from_control>`); ``name`` defaults to the recorded one, else the
        system's name."""
        A, B, C, D, dt, inputs, outputs, rec, sys = system_parts(sys, input_names, output_names)
        if not dt > 0:
            raise ControllerError(f"sys.dt: expected a discrete system (dt > 0) for a controller, got {dt!r}")
        if name is None:
            name = rec["name"] if rec and rec.get("name") is not None else (
                "controller" if re.fullmatch(r"sys\[\d*\]", str(sys.name)) else str(sys.name))
        return LinearController(A, B, C, D, dt, inputs, outputs, name=name)

    # -- the Controller protocol ---------------------------------------------------------
    def reset(self, n_batch: int = 1) -> np.ndarray:
        """Zero state of ``n_batch`` parallel loops, shape ``(n_batch, n_states)``."""
        return np.zeros((n_batch, self.n_states))

    def initial_state(self, n_batch: int = 1) -> np.ndarray:
        """Same as :meth:`reset`."""
        return self.reset(n_batch)

    def step(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One sample for ``n_batch`` parallel loops: returns ``(x_next, u)``; shapes (n_batch, .)."""
        u = x @ self.Ck.T + y @ self.Dk.T
        return x @ self.Ak.T + y @ self.Bk.T, u

