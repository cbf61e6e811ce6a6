"""Closed-loop identification experiments on a simulated stage.

:func:`run_experiment` closes the loop around the stage with the baseline controller
(:mod:`workbench.baseline`, below this layer; designed on the stage's own model), excites
it with the orthogonal random-odd multisine of :mod:`workbench.excitation` at the plant
input (``r1``), at the setpoint (``r2``) or both, and returns a periodic
:class:`~workbench.data.Dataset` with ``m`` experiments of ``n_periods`` periods each.
The first ``n_transient`` periods hold the start-up transient.

The line amplitudes are shaped with the inverse of the predicted closed-loop gain from the
excitation to the output (bounded by ``max_ratio``), so the output's signal-to-noise ratio
is about the same at every excited line. Measurement noise is set relative to the output:
``noise = 0.01`` adds white noise whose standard deviation is 1 % of each output's rms,
which is predicted from the closed-loop response and the multisine's spectrum.

Two transient periods are the default because the slowest closed-loop poles of the 30 Hz
baseline loop (about 3.5 Hz, ``|z| = 0.9978`` at 10 kHz) decay by only ``2e-10`` per second:
after one second the remaining transient still shows at the lowest lines at the ``1e-8``
level, after two it is below ``1e-9``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .baseline import baseline_controller
from .data import Dataset
from .errors import ConfigError
from .excitation import GridKind, LineGrid, line_grid, orthogonal_multisine, shape_amplitudes
from .simulate import closed_loop_response, simulate_closed_loop
from .stage import Stage

__all__ = ["ExperimentConfig", "Entry", "run_experiment", "design_excitation", "Excitation"]

Entry = Literal["input", "reference", "both"]


@dataclass(frozen=True, kw_only=True)
class ExperimentConfig:
    """Settings of a closed-loop multisine experiment (all keyword-only).

    Parameters
    ----------
    fs : float
        Sample rate of the loop and the data in Hz.
    period : int
        Samples per period (``fs / period`` is the line spacing; default 1 Hz).
    n_periods : int
        Periods simulated per experiment, including the transient ones.
    n_transient : int
        Leading periods that hold the start-up transient (dropped by the FRF estimate).
    band : (float, float)
        Excited band in Hz.
    grid : {"random-odd", "odd", "full"}
        Line grid (:func:`workbench.excitation.line_grid`).
    group : int
        Random-odd group size (one detection line per group).
    entry : {"input", "reference", "both"}
        Where the excitation enters: ``r1`` at the plant input, ``r2`` at the setpoint, or
        both (``r`` then holds ``[r1, r2]``).
    amplitude : float
        Rms of every excitation channel of ``r1`` (input units), or of ``r2`` (output
        units) for ``entry="reference"``. With ``"both"``, ``r2`` is scaled so that it
        contributes as much to the output as ``r1``.
    shaping : bool
        Shape the line amplitudes with the inverse closed-loop gain (else flat).
    max_ratio : float
        Largest ratio between line amplitudes of the shaped spectrum.
    pattern : {"dft", "hadamard"}
        Phase rotation across the experiments.
    bandwidth_hz : float
        Crossover of the baseline controller that closes the loop.
    noise : float
        Measurement-noise standard deviation as a fraction of each output's rms (0: off).
    """

    fs: float = 10_000.0
    period: int = 10_000
    n_periods: int = 7
    n_transient: int = 2
    band: tuple[float, float] = (1.0, 4000.0)
    grid: GridKind = "random-odd"
    group: int = 4
    entry: Entry = "input"
    amplitude: float = 1.0
    shaping: bool = True
    max_ratio: float = 1e4
    pattern: Literal["dft", "hadamard"] = "dft"
    bandwidth_hz: float = 30.0
    noise: float = 0.01

    def __post_init__(self) -> None:
        def positive(name, integer=False, low=0.0, strict=True):
            v = getattr(self, name)
            ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and np.isfinite(v)
            if ok and integer:
                ok = float(v) == int(v)
            if not ok or (v <= low if strict else v < low):
                kind = "an integer" if integer else "a number"
                raise ConfigError(f"{name}: expected {kind} {'>' if strict else '>='} {low:g}, got {v!r}")
            object.__setattr__(self, name, int(v) if integer else float(v))

        positive("fs")
        positive("period", integer=True, low=4, strict=False)
        positive("n_periods", integer=True, low=2, strict=False)
        positive("n_transient", integer=True, low=0, strict=False)
        positive("group", integer=True, low=2, strict=False)
        positive("amplitude")
        positive("max_ratio", low=1.0, strict=False)
        positive("bandwidth_hz")
        positive("noise", low=0.0, strict=False)
        if self.n_periods - self.n_transient < 2:
            raise ConfigError(
                f"n_periods: expected at least n_transient + 2 = {self.n_transient + 2} periods "
                f"(two steady-state periods give a variance), got {self.n_periods}"
            )
        try:
            band = tuple(float(b) for b in self.band)
        except (TypeError, ValueError):
            raise ConfigError(f"band: expected (f_lo, f_hi) in Hz, got {self.band!r}") from None
        if len(band) != 2 or not 0 < band[0] <= band[1] < self.fs / 2:
            raise ConfigError(f"band: expected 0 < f_lo <= f_hi < fs/2 = {self.fs / 2:g} Hz, got {self.band!r}")
        object.__setattr__(self, "band", band)
        for name, allowed in (("grid", ("random-odd", "odd", "full")), ("entry", ("input", "reference", "both")),
                              ("pattern", ("dft", "hadamard"))):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name}: expected one of {', '.join(map(repr, allowed))}, "
                                  f"got {getattr(self, name)!r}")
        if not isinstance(self.shaping, (bool, np.bool_)):
            raise ConfigError(f"shaping: expected True or False, got {self.shaping!r}")
        if not self.bandwidth_hz < self.fs / 4:
            raise ConfigError(f"bandwidth_hz: expected < fs/4 = {self.fs / 4:g} Hz, got {self.bandwidth_hz:g}")

    def to_dict(self) -> dict:
        """The settings as a JSON-serialisable dict."""
        d = dataclasses.asdict(self)
        d["band"] = list(self.band)
        return d


@dataclass(frozen=True, eq=False)
class Excitation:
    """A designed experiment: one period of ``r`` per experiment and its predicted effect.

    Attributes
    ----------
    grid : LineGrid
    r1 : ndarray, shape (n_exp, period, m) or None
    r2 : ndarray, shape (n_exp, period, l) or None
    y_rms : ndarray, shape (l,)
        Predicted steady-state rms of each noise-free output (mean over experiments).
    """

    grid: LineGrid
    r1: np.ndarray | None
    r2: np.ndarray | None
    y_rms: np.ndarray


def _rms_gain(T: np.ndarray) -> np.ndarray:
    """Rms singular value of each ``(l, m)`` response: ``||T||_F / sqrt(m)``."""
    return np.sqrt(np.sum(np.abs(T) ** 2, axis=(1, 2)) / T.shape[2])


def _scaled(x: np.ndarray, rms: float) -> np.ndarray:
    return x * (rms / np.sqrt(np.mean(x**2)))


def design_excitation(stage: Stage, controller, config: ExperimentConfig,
                      rng: np.random.Generator | int | None = None) -> Excitation:
    """Choose the lines, shape and phases of the experiment's multisines (one period).

    The prediction uses ``stage.linear_model()`` in closed loop with ``controller``.
    """
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    grid_rng, rng1, rng2 = g.spawn(3)
    grid = line_grid(config.fs, config.period, config.band, config.grid, group=config.group, rng=grid_rng)
    m, l = len(stage.input_names), len(stage.output_names)
    cl = closed_loop_response(stage, controller, grid.f_hz)
    N = config.period

    def one(T, n_in, rng_i, amplitude):
        a = shape_amplitudes(_rms_gain(T), config.max_ratio) if config.shaping else np.ones(grid.excited.size)
        r = orthogonal_multisine(grid, n_in, a, pattern=config.pattern, rng=rng_i)
        return _scaled(r, amplitude)

    def y_spectrum(T, r):
        R = np.fft.rfft(r, axis=1)[:, grid.excited, :]  # (n_exp, n_lines, n_in)
        return np.einsum("kab,jkb->jka", T, R)

    if config.entry == "both" and l != m:
        raise ConfigError(f"entry: 'both' needs as many outputs as inputs (one experiment set), got l={l}, m={m}")
    r1 = r2 = None
    Y = 0.0
    if config.entry in ("input", "both"):
        r1 = one(cl.r1_y, m, rng1, config.amplitude)
        Y = Y + y_spectrum(cl.r1_y, r1)
    if config.entry in ("reference", "both"):
        r2 = one(cl.r2_y, l, rng2, config.amplitude)
        Y2 = y_spectrum(cl.r2_y, r2)
        if r1 is not None:  # equal output share of r1 and r2
            s = np.sqrt(np.sum(np.abs(Y) ** 2) / np.sum(np.abs(Y2) ** 2))
            r2, Y2 = r2 * s, Y2 * s
        Y = Y + Y2
    y_rms = np.sqrt(np.mean(np.sum(2 * np.abs(Y) ** 2, axis=1), axis=0)) / N
    return Excitation(grid, r1, r2, y_rms)


def _with_noise(stage: Stage, std: np.ndarray) -> Stage:
    from .effects import MeasurementNoise

    return stage.with_effects(MeasurementNoise(std))


def run_experiment(
    stage: Stage | None = None,
    config: ExperimentConfig | None = None,
    rng: np.random.Generator | int | None = None,
    *,
    progress: bool = False,
) -> Dataset:
    """Run a closed-loop multisine experiment and return its periodic dataset.

    Parameters
    ----------
    stage : Stage, optional
        The simulated stage (default ``Stage()``, the paper's wafer stage without effects).
    config : ExperimentConfig, optional
        Settings (default ``ExperimentConfig()``: 6 experiments of 7 one-second periods
        (2 transient) at 10 kHz, 1 Hz - 4 kHz random-odd, 30 Hz baseline loop, noise 1 % of the output rms).
    rng : Generator or int, optional
        Seeds the line choice, the phases and the noise; the same seed gives the same data.
    progress : bool
        Show a progress bar for the simulation.

    Returns
    -------
    Dataset
        ``r`` the excitation (``r1`` for ``entry="input"``, ``r2`` for ``"reference"``,
        ``[r1, r2]`` for ``"both"``, with ``r_entry=None``), ``u`` the applied plant input,
        ``y`` the measured output; ``metadata`` records the settings.
    """
    stage = Stage() if stage is None else stage
    config = ExperimentConfig() if config is None else config
    if not isinstance(config, ExperimentConfig):
        raise ConfigError(f"config: expected an ExperimentConfig, got {type(config).__name__}")
    seed = rng if isinstance(rng, (int, np.integer)) else None
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    design_rng, sim_rng = g.spawn(2)
    controller = baseline_controller(stage.model, config.fs, config.bandwidth_hz)
    exc = design_excitation(stage, controller, config, design_rng)
    noise_std = config.noise * exc.y_rms
    run_stage = _with_noise(stage, noise_std) if config.noise > 0 else stage
    n = config.period * config.n_periods
    reps = (1, config.n_periods, 1)
    r1 = None if exc.r1 is None else np.tile(exc.r1, reps)
    r2 = None if exc.r2 is None else np.tile(exc.r2, reps)
    res = simulate_closed_loop(run_stage, controller, n, r1=r1, r2=r2, rng=sim_rng, progress=progress)
    if config.entry == "input":
        r, r_entry, ref_names = res.r1, "input", [f"r1.{s}" for s in stage.input_names]
    elif config.entry == "reference":
        r, r_entry, ref_names = res.r2, "reference", [f"r2.{s}" for s in stage.output_names]
    else:
        r, r_entry = np.concatenate([res.r1, res.r2], axis=2), None
        ref_names = [f"r1.{s}" for s in stage.input_names] + [f"r2.{s}" for s in stage.output_names]
    metadata = {
        "kind": "closed-loop multisine experiment",
        "config": config.to_dict(),
        "entry": config.entry,
        "transient_periods": config.n_transient,
        "seed": None if seed is None else int(seed),
        "controller": controller.name,
        "effects": [e.to_text() if hasattr(e, "to_text") else repr(e) for e in stage.effects],
        "noise_std": noise_std.tolist(),
        "predicted_y_rms": exc.y_rms.tolist(),
        "n_excited_lines": int(exc.grid.excited.size),
        "n_detection_lines": int(exc.grid.detection.size),
    }
    return Dataset(
        fs=config.fs, r=r, u=res.u, y=res.y, period=config.period,
        input_names=stage.input_names, output_names=stage.output_names, reference_names=ref_names,
        r_entry=r_entry, metadata=metadata,
    )
