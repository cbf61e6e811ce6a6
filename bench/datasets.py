"""The benchmark datasets and the records handed to each kind of method.

Four datasets, all held as :class:`BenchDataset` (plain arrays, shapes as in the workbench's
``Dataset``: ``(n_exp, n_samples, n)``):

``default``
    The default closed-loop multisine experiment on the paper's stage.
``noisy``
    The same with measurement noise of a sixth of each output's rms plus a low-frequency
    force disturbance at the plant input.
``white``
    Non-periodic excitation: white Gaussian ``r`` at the plant input (``period = 0``).
``robot_arm``
    The DaISy flexible robot arm (open loop, SISO, 1024 samples, sample time 1), read from
    ``../shared/data/daisy_robot_arm.csv`` beside the project root (the folder holding
    ``pyproject.toml``) or from the file named by the environment variable
    ``WORKBENCH_ROBOT_ARM_CSV`` (:func:`robot_arm_csv`).

The simulated datasets come from ``workbench.experiment.run_experiment`` when that module is
importable, otherwise from :func:`closed_loop_experiment`, a small stand-in built on
``Stage().simulator`` and ``baseline_controller`` with the same loop convention (the plant
input computed from ``y`` at sample ``k`` is applied from ``k + 1``; ``u`` records the plant
input, controller output plus ``r``).

Open-loop peers take one contiguous record ``(n_samples, m)``, ``(n_samples, l)``:
:func:`raw_record` is one experiment after its transient (capped at ``max_samples``);
:func:`projected_record` is that experiment's period average (the ORT projection of
periodic data onto ``r``), repeated into a contiguous record.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.signal

from workbench.controllers import baseline_controller
from workbench.models import StateSpaceModel
from workbench.stage import Stage

__all__ = [
    "BenchDataset",
    "closed_loop_experiment",
    "multisine",
    "simulated_datasets",
    "robot_arm",
    "raw_record",
    "projected_record",
    "transient_samples",
    "project_root",
    "robot_arm_csv",
    "ROBOT_ARM_ENV",
]

ROBOT_ARM_ENV = "WORKBENCH_ROBOT_ARM_CSV"
_ROBOT_ARM_RELATIVE = Path("..", "shared", "data", "daisy_robot_arm.csv")


def project_root() -> Path:
    """The project root: the nearest folder above this file that holds ``pyproject.toml``."""
    here = Path(__file__).resolve().parent
    for folder in (here, *here.parents):
        if (folder / "pyproject.toml").is_file():
            return folder
    raise FileNotFoundError(f"no pyproject.toml in {here} or any folder above it (not inside the project)")


def robot_arm_csv() -> Path:
    """Where the DaISy robot-arm CSV is expected (it may not exist; :func:`robot_arm` checks).

    ``$WORKBENCH_ROBOT_ARM_CSV`` if set and not empty, else
    ``<project root>/../shared/data/daisy_robot_arm.csv``.
    """
    env = os.environ.get(ROBOT_ARM_ENV, "").strip()
    return Path(env).expanduser() if env else (project_root() / _ROBOT_ARM_RELATIVE).resolve()


@dataclass(frozen=True, eq=False)
class BenchDataset:
    """One benchmark dataset: signals ``(n_exp, n_samples, n)`` plus what is known about it.

    ``truth`` is the continuous-time linear model of the simulated plant (``None`` for
    measured data); ``source`` says which generator produced the data.
    """

    name: str
    fs: float
    r: np.ndarray
    u: np.ndarray
    y: np.ndarray
    period: int
    description: str
    truth: StateSpaceModel | None = None
    closed_loop: bool = True
    source: str = ""
    metadata: dict = field(default_factory=dict)

    @property
    def n_experiments(self) -> int:
        return self.u.shape[0]

    @property
    def n_samples(self) -> int:
        return self.u.shape[1]

    def summary(self) -> dict:
        """JSON-ready description (sizes, settings; no signals)."""
        return dict(name=self.name, description=self.description, fs=self.fs, period=self.period,
                    n_experiments=self.n_experiments, n_samples=self.n_samples,
                    n_inputs=self.u.shape[2], n_outputs=self.y.shape[2], closed_loop=self.closed_loop,
                    source=self.source, metadata=self.metadata)


# ---------------------------------------------------------------------------------------------
# stand-in closed-loop experiment
# ---------------------------------------------------------------------------------------------
def multisine(n_exp: int, period: int, n_inputs: int, fs: float, band_hz: tuple[float, float],
              rng: np.random.Generator, rms: float = 1.0) -> np.ndarray:
    """One period of a flat random-phase multisine per experiment and input.

    Returns ``(n_exp, period, n_inputs)``; every line of ``fs / period`` Hz in ``band_hz`` is
    excited with an independent uniform phase, each signal scaled to ``rms``.
    """
    lines = np.arange(period // 2 + 1) * fs / period
    exc = (lines >= band_hz[0]) & (lines <= band_hz[1])
    spec = np.zeros((n_exp, lines.size, n_inputs), complex)
    phase = rng.uniform(0, 2 * np.pi, (n_exp, int(exc.sum()), n_inputs))
    spec[:, exc, :] = np.exp(1j * phase)
    x = np.fft.irfft(spec, n=period, axis=1)
    return x * (rms / x.std(axis=1, keepdims=True))


def closed_loop_experiment(
    r1: np.ndarray,
    fs: float,
    *,
    stage: Stage | None = None,
    bandwidth_hz: float = 30.0,
    noise_std: np.ndarray | float = 0.0,
    force: np.ndarray | None = None,
    rng: np.random.Generator | int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop run of the stage with the baseline controller and ``r1`` at the plant input.

    Parameters
    ----------
    r1 : ndarray, shape (n_exp, n_samples, m)
        Excitation added to the controller output.
    fs : float
        Sample rate in Hz.
    stage : Stage, optional
        The plant (default ``Stage()``).
    bandwidth_hz : float
        Crossover of the baseline controller.
    noise_std : float or ndarray (l,)
        White measurement noise on ``y`` (seen by the controller and recorded).
    force : ndarray, shape (n_exp, n_samples, m), optional
        Unmeasured force disturbance added at the plant input.
    rng : Generator or seed
        Source of the measurement noise.

    Returns
    -------
    u, y : ndarray
        Recorded plant input (controller output plus ``r1``) and measured output.
    """
    stage = Stage() if stage is None else stage
    rng = np.random.default_rng(rng)
    ctrl = baseline_controller(stage.model, fs, bandwidth_hz)
    n_exp, n, m = r1.shape
    sim = stage.simulator(fs, n_exp, rng)
    l = len(stage.output_names)
    noise = np.broadcast_to(np.asarray(noise_std, float), (l,))
    u_rec = np.empty((n_exp, n, m))
    y_rec = np.empty((n_exp, n, l))
    xk = ctrl.initial_state(n_exp)
    uc = np.zeros((n_exp, m))
    for k in range(n):
        y = sim.output()
        if np.any(noise):
            y = y + rng.standard_normal((n_exp, l)) * noise
        u = uc + r1[:, k]
        u_rec[:, k], y_rec[:, k] = u, y
        sim.step(u if force is None else u + force[:, k])
        xk, uc = ctrl.step(xk, y)
    return u_rec, y_rec


def _lowpass_noise(shape: tuple[int, int, int], fs: float, cutoff_hz: float, std: np.ndarray,
                   rng: np.random.Generator) -> np.ndarray:
    b, a = scipy.signal.butter(2, cutoff_hz / (fs / 2))
    w = scipy.signal.lfilter(b, a, rng.standard_normal(shape), axis=1)
    return w * (std / w.std(axis=1, keepdims=True))


# ---------------------------------------------------------------------------------------------
# the benchmark datasets
# ---------------------------------------------------------------------------------------------
def _experiment_module():
    try:
        from workbench import experiment  # noqa: F401
        from workbench.experiment import run_experiment  # noqa: F401
    except ImportError:
        return None
    return experiment


def simulated_datasets(
    rng: int = 0,
    *,
    fs: float = 10_000.0,
    period: int = 10_000,
    n_periods: int = 6,
    n_experiments: int = 6,
    noise_ratio: float = 1 / 6,
    disturbance_cutoff_hz: float = 10.0,
    disturbance_std: float = 1e-4,
    names: tuple[str, ...] = ("default", "noisy", "white"),
    use_workbench: bool = True,
) -> list[BenchDataset]:
    """The simulated benchmark datasets (see the module docstring), reproducible by ``rng``.

    ``noise_ratio`` sets the measurement noise std as a fraction of each output's rms; the
    force disturbance at the plant input is low-pass filtered white noise
    (``disturbance_cutoff_hz``) with std ``disturbance_std`` (input units; the excitation's
    rms is 1). The defaults are the noisy experiment of the identification tests.
    ``use_workbench=False`` forces the stand-in generator.
    """
    stage = Stage()
    truth = stage.linear_model()
    exp_mod = _experiment_module() if use_workbench else None
    if exp_mod is not None:
        try:
            from .workbench_experiments import workbench_datasets
        except ImportError:
            exp_mod = None
    if exp_mod is not None:
        return workbench_datasets(exp_mod, rng, truth=truth, names=names, noise_ratio=noise_ratio,
                                  disturbance_cutoff_hz=disturbance_cutoff_hz,
                                  disturbance_std=disturbance_std)
    gen = np.random.default_rng(rng)
    m = len(stage.input_names)
    r_per = multisine(n_experiments, period, m, fs, (1.0, 4000.0), gen)
    r = np.tile(r_per, (1, n_periods, 1))
    u0, y0 = closed_loop_experiment(r, fs, stage=stage, rng=gen)
    out = []
    src = "stand-in generator (bench.datasets.closed_loop_experiment)"
    if "default" in names:
        out.append(BenchDataset("default", fs, r, u0, y0, period,
                                f"closed loop, baseline 30 Hz, random-phase multisine 1 Hz-4 kHz at the plant "
                                f"input, {n_experiments} experiments x {n_periods} periods of {period}",
                                truth, source=src))
    if "noisy" in names:
        ss = y0[:, period:].reshape(-1, y0.shape[2])
        noise = noise_ratio * np.sqrt(np.mean(ss**2, axis=0))
        force = _lowpass_noise(r.shape, fs, disturbance_cutoff_hz, disturbance_std, gen)
        u1, y1 = closed_loop_experiment(r, fs, stage=stage, noise_std=noise, force=force, rng=gen)
        out.append(BenchDataset("noisy", fs, r, u1, y1, period,
                                f"default plus measurement noise ({noise_ratio:.3g} x output rms) and a "
                                f"{disturbance_cutoff_hz:g} Hz low-pass force disturbance (std {disturbance_std:g})",
                                truth, source=src,
                                metadata=dict(noise_std=noise.tolist(), disturbance_std=disturbance_std)))
    if "white" in names:
        rw = gen.standard_normal((n_experiments, period * n_periods, m))
        u2, y2 = closed_loop_experiment(rw, fs, stage=stage, rng=gen)
        out.append(BenchDataset("white", fs, rw, u2, y2, 0,
                                f"closed loop, white Gaussian r at the plant input (non-periodic), "
                                f"{n_experiments} experiments x {period * n_periods} samples", truth, source=src))
    return out


def robot_arm(path: str | Path | None = None) -> BenchDataset:
    """The DaISy flexible robot arm (96-009): open loop, SISO, 1024 samples, sample time 1.

    ``r`` is the measured input itself (open loop: the excitation is the input). ``path``
    defaults to :func:`robot_arm_csv`.

    Raises
    ------
    FileNotFoundError
        If the file is absent; the message says where it was looked for and how to point
        ``WORKBENCH_ROBOT_ARM_CSV`` at it.
    """
    path = robot_arm_csv() if path is None else Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"robot_arm: expected the DaISy robot-arm CSV (columns u,y) at {path}, not found; put it at "
            f"../shared/data/daisy_robot_arm.csv beside the project root or set {ROBOT_ARM_ENV}=/path/to/file.csv"
        )
    d = np.loadtxt(path, delimiter=",", skiprows=1)
    u, y = d[None, :, :1], d[None, :, 1:2]
    return BenchDataset("robot_arm", 1.0, u.copy(), u, y, 0,
                        "DaISy 96-009 flexible robot arm: measured torque -> arm acceleration, open loop, "
                        "SISO, 1024 samples, sample time 1 (normalised frequency)",
                        truth=None, closed_loop=False, source=str(path))


# ---------------------------------------------------------------------------------------------
# single records for the open-loop peers
# ---------------------------------------------------------------------------------------------
def transient_samples(ds: BenchDataset) -> int:
    """Leading samples of every experiment that hold the start-up transient.

    ``metadata["transient_periods"]`` periods if recorded, else one period; 0 for
    non-periodic data.
    """
    if not ds.period:
        return 0
    n_tr = int(ds.metadata.get("transient_periods", 1))
    return min(n_tr * ds.period, ds.n_samples - ds.period)


def raw_record(ds: BenchDataset, max_samples: int | None = None,
               experiment: int = 0) -> tuple[np.ndarray, np.ndarray, dict]:
    """Raw closed-loop ``u``, ``y`` of one experiment: the open-loop methods' input.

    The peers take a single contiguous record (concatenating experiments would put state
    jumps into their Hankel matrices), so this is experiment ``experiment`` after its
    transient, its last ``max_samples`` samples if given.
    """
    skip = transient_samples(ds)
    u, y = ds.u[experiment, skip:], ds.y[experiment, skip:]
    if max_samples is not None and u.shape[0] > max_samples:
        u, y = u[-int(max_samples):], y[-int(max_samples):]
    info = dict(samples=int(u.shape[0]), experiments=1, dropped_transient=int(skip))
    return u, y, info


def projected_record(ds: BenchDataset, max_samples: int | None = None,
                     experiment: int = 0) -> tuple[np.ndarray, np.ndarray, dict]:
    """ORT-projected ``u``, ``y`` of one experiment as one record.

    For periodic ``r`` the projection onto ``r`` is the average over the steady-state
    periods. The averaged period is a periodic steady state, so it is repeated (twice, or
    to ``max_samples``) into one contiguous record. Raises ``ValueError`` for non-periodic
    data.
    """
    if not ds.period or ds.n_samples - transient_samples(ds) < 2 * ds.period:
        raise ValueError(f"{ds.name}: period averaging needs periodic data with >= 2 steady-state periods, "
                         f"got period={ds.period}, n_samples={ds.n_samples}")
    P = ds.period
    skip = transient_samples(ds)
    n_avg = (ds.n_samples - skip) // P
    sl = slice(skip, skip + n_avg * P)
    u = ds.u[experiment, sl].reshape(n_avg, P, -1).mean(axis=0)
    y = ds.y[experiment, sl].reshape(n_avg, P, -1).mean(axis=0)
    n_rep = 2 if max_samples is None else max(1, int(max_samples) // P)
    info = dict(samples=int(n_rep * P), experiments=1, periods_averaged=int(n_avg), repeats=int(n_rep))
    return np.tile(u, (n_rep, 1)), np.tile(y, (n_rep, 1)), info


def replace(ds: BenchDataset, **changes) -> BenchDataset:
    """``dataclasses.replace`` for a dataset."""
    return dataclasses.replace(ds, **changes)
