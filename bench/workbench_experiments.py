"""The simulated benchmark datasets made with the workbench's own experiment runner.

Used by :func:`bench.datasets.simulated_datasets` whenever ``workbench.experiment`` is
importable (the stand-in generator in :mod:`bench.datasets` is the fallback).
"""

from __future__ import annotations

import numpy as np

from workbench.controllers import baseline_controller
from workbench.stage import Stage

from .datasets import BenchDataset

__all__ = ["workbench_datasets"]


def _bench(ds, name: str, description: str, truth, source: str, **meta) -> BenchDataset:
    md = dict(getattr(ds, "metadata", {}) or {})
    md.update(meta)
    return BenchDataset(name=name, fs=float(ds.fs), r=np.asarray(ds.r), u=np.asarray(ds.u), y=np.asarray(ds.y),
                        period=int(ds.period), description=description, truth=truth, closed_loop=True,
                        source=source, metadata=md)


def workbench_datasets(exp_mod, rng: int, *, truth, names, noise_ratio: float, disturbance_cutoff_hz: float,
                       disturbance_std: float) -> list[BenchDataset]:
    """Default, noisy and white-noise closed-loop datasets from ``workbench.experiment``."""
    from workbench.effects import ForceDisturbance, MeasurementNoise
    from workbench.simulate import simulate_closed_loop

    cfg0 = exp_mod.ExperimentConfig()
    seeds = [rng, rng + 1, rng + 2]
    src = "workbench.experiment.run_experiment"
    out = []
    if "default" in names:
        ds = exp_mod.run_experiment(Stage(), cfg0, seeds[0])
        out.append(_bench(ds, "default",
                          f"default experiment: {cfg0.n_periods} periods of {cfg0.period} ({cfg0.n_transient} "
                          f"transient) x {ds.u.shape[0]} experiments at {cfg0.fs:g} Hz, random-odd multisine "
                          f"{cfg0.band[0]:g}-{cfg0.band[1]:g} Hz at the plant input, {cfg0.bandwidth_hz:g} Hz "
                          f"baseline loop, noise {cfg0.noise:g} x output rms", truth, src))
    if "noisy" in names:
        cfg = exp_mod.ExperimentConfig(noise=noise_ratio)
        dist = ForceDisturbance(disturbance_std, disturbance_cutoff_hz)
        ds = exp_mod.run_experiment(Stage(effects=(dist,)), cfg, seeds[1])
        out.append(_bench(ds, "noisy",
                          f"default plus measurement noise {noise_ratio:.3g} x output rms and a low-pass force "
                          f"disturbance (std {disturbance_std:g} input units, {disturbance_cutoff_hz:g} Hz; "
                          f"excitation rms {cfg.amplitude:g})",
                          truth, src, disturbance_std=disturbance_std,
                          disturbance_cutoff_hz=disturbance_cutoff_hz))
    if "white" in names:
        g = np.random.default_rng(seeds[2])
        n = cfg0.period * (cfg0.n_periods - cfg0.n_transient)
        stage = Stage()
        ctrl = baseline_controller(stage.model, cfg0.fs, cfg0.bandwidth_hz)
        m = len(stage.input_names)
        r1 = g.standard_normal((m, n, m)) * cfg0.amplitude
        clean = simulate_closed_loop(stage, ctrl, n, r1=r1, rng=g)
        std = cfg0.noise * np.sqrt(np.mean(clean.y ** 2, axis=(0, 1)))
        res = simulate_closed_loop(stage.with_effects(MeasurementNoise(std)), ctrl, n, r1=r1, rng=g)
        out.append(BenchDataset("white", cfg0.fs, res.r1, res.u, res.y, 0,
                                f"closed loop, white Gaussian r at the plant input (rms {cfg0.amplitude:g}, "
                                f"non-periodic), {m} experiments x {n} samples, noise {cfg0.noise:g} x output rms",
                                truth, closed_loop=True, source="workbench.simulate.simulate_closed_loop",
                                metadata=dict(noise_std=std.tolist())))
    return out
