"""The simulated stage: a modal model plus switchable non-idealities.

``Stage()`` is the paper's identified wafer stage with every effect off. Linear effects
change :meth:`Stage.linear_model` (used for frequency responses); nonlinear ones act only in
time-domain simulation through :meth:`Stage.simulator`.

The simulator protocol, used by experiments and closed-loop validation alike::

    sim = stage.simulator(fs, n_batch, rng)   # zero-order hold at fs, n_batch parallel runs
    for k in range(n):
        y = sim.output()                       # (n_batch, l) measured outputs at sample k
        sim.step(u)                            # u (n_batch, m) held over [k, k+1)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ConfigError
from .models import ModalModel, StateSpaceModel, paper_model

__all__ = ["Stage", "StageSimulator"]


@dataclass(frozen=True, eq=False)
class Stage:
    """A simulated precision stage (default: the paper's 6-DOF wafer stage)."""

    model: ModalModel = field(default_factory=paper_model)
    effects: tuple = ()

    @property
    def input_names(self) -> tuple[str, ...]:
        return self.model.input_names

    @property
    def output_names(self) -> tuple[str, ...]:
        return self.model.output_names

    def linear_model(self) -> StateSpaceModel:
        """Continuous-time LTI model with every linear effect applied."""
        return self.model.to_statespace()

    def simulator(self, fs: float, n_batch: int = 1, rng: np.random.Generator | int | None = None) -> "StageSimulator":
        """A vectorised discrete-time simulator with a zero-order hold at ``fs`` Hz."""
        if not fs > 0:
            raise ConfigError(f"fs: expected a sample rate > 0 Hz, got {fs}")
        return StageSimulator(self, float(fs), int(n_batch), np.random.default_rng(rng))


class StageSimulator:
    """Steps ``n_batch`` copies of a stage in discrete time (see the module docstring)."""

    def __init__(self, stage: Stage, fs: float, n_batch: int, rng: np.random.Generator) -> None:
        lin = stage.linear_model()
        if np.any(lin.D):
            raise ConfigError("stage: the simulator needs a strictly proper plant (D = 0)")
        disc = lin.c2d(1.0 / fs)
        self.stage, self.fs, self.n_batch, self.rng = stage, fs, n_batch, rng
        self._Ad, self._Bd, self._C = disc.A, disc.B, disc.C
        self.x = np.zeros((n_batch, disc.n_states))
        self.k = 0

    def output(self) -> np.ndarray:
        """Measured outputs at the current sample, shape ``(n_batch, l)``."""
        return self.x @ self._C.T

    def step(self, u: np.ndarray) -> None:
        """Advance one sample with inputs ``u`` (n_batch, m) held constant."""
        self.x = self.x @ self._Ad.T + u @ self._Bd.T
        self.k += 1
