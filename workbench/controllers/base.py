"""The controller protocol: a discrete-time linear controller from measured y to plant u.

``x+ = Ak x + Bk y``, ``u = Ck x + Dk y`` with the feedback sign inside (a positive
measurement error makes a restoring force). The loop convention (``docs/controller.md``):
the ``u`` computed from ``y`` at sample ``k`` is applied from sample ``k + 1`` (one sample
of computation delay, held by the zero-order hold). With a setpoint ``r`` the controller is
fed ``y - r``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .._checks import as_real_array, check_shape, names as _names
from ..errors import ControllerError

__all__ = ["LinearController"]


@dataclass(frozen=True, eq=False)
class LinearController:
    """A discrete-time linear controller (see the module docstring for the convention)."""

    Ak: np.ndarray
    Bk: np.ndarray
    Ck: np.ndarray
    Dk: np.ndarray
    dt: float
    input_names: Sequence[str] | None = None   # measured outputs it reads
    output_names: Sequence[str] | None = None  # plant inputs it drives
    name: str = "controller"

    def __post_init__(self) -> None:
        Ak = as_real_array(self.Ak, "Ak", 2, ControllerError)
        n = Ak.shape[0]
        check_shape(Ak, (n, n), "Ak", ControllerError)
        Bk = as_real_array(self.Bk, "Bk", 2, ControllerError)
        check_shape(Bk, (n, None), "Bk", ControllerError)
        Ck = as_real_array(self.Ck, "Ck", 2, ControllerError)
        check_shape(Ck, (None, n), "Ck", ControllerError)
        Dk = as_real_array(self.Dk, "Dk", 2, ControllerError)
        check_shape(Dk, (Ck.shape[0], Bk.shape[1]), "Dk", ControllerError)
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ControllerError(f"dt: expected a sample time > 0 s, got {self.dt}")
        for k, v in dict(Ak=Ak, Bk=Bk, Ck=Ck, Dk=Dk, dt=float(self.dt)).items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "input_names", _names(self.input_names, Bk.shape[1], "y", "input_names", ControllerError))
        object.__setattr__(self, "output_names", _names(self.output_names, Ck.shape[0], "u", "output_names", ControllerError))

    @property
    def n_states(self) -> int:
        return self.Ak.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.Bk.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.Ck.shape[0]

    def frequency_response(self, f_hz) -> np.ndarray:
        """``K(z)`` at ``z = exp(j 2 pi f dt)``, shape ``(n_freq, n_outputs, n_inputs)``
        (without the loop's one-sample computation delay)."""
        f = np.asarray(f_hz, float).reshape(-1)
        z = np.exp(2j * np.pi * f * self.dt)
        n = self.n_states
        if n == 0:
            return np.broadcast_to(self.Dk, (f.size,) + self.Dk.shape).astype(complex)
        M = z[:, None, None] * np.eye(n)[None] - self.Ak[None]
        X = np.linalg.solve(M, np.broadcast_to(self.Bk, (f.size, n, self.n_inputs)))
        return self.Ck[None] @ X + self.Dk[None]

    def initial_state(self, n_batch: int = 1) -> np.ndarray:
        return np.zeros((n_batch, self.n_states))

    def step(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One sample for ``n_batch`` parallel loops: returns ``(x_next, u)``; shapes (n_batch, .)."""
        u = x @ self.Ck.T + y @ self.Dk.T
        return x @ self.Ak.T + y @ self.Bk.T, u
