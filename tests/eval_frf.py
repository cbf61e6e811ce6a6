"""Measured FRFs first-class: the numbers behind docs/frf.md (not collected by pytest; a few minutes).

Run: ``PYTHONPATH=. python tests/eval_frf.py [--seeds 3]``. Every record is simulated by the
workbench's closed-loop simulator of the stage (the time-domain path; the estimators under
test work on its records only), the references are the stage's exact ZOH response and its
true modal parameters.

A. A closed-loop stage excited by non-periodic filtered noise, 20 s at 8 kHz (six independent
   channels, a double lead 20 Hz -> 2 kHz that undoes the rigid body's 1/f^2, measurement noise
   1 % of the output rms): the LPM (three-point) FRF against the periodic FRF of the same stage
   (the built-in multisine experiment at 8 kHz) at the lines both have, ``|dG|^2 / (var_lpm +
   var_periodic)``; then the fit from the LPM FRF: its flexible modes against the truth, in
   relative terms and in its own sigmas, over ``--seeds`` records.
B. Three periods with one transient period (the built-in experiment, 6 experiments, 0.5 s
   periods): the fit and the gap workflow on its LPM FRF (periodic averaging leaves 6 noise
   degrees of freedom; the gap needs more than l + 1 = 7); the fit on the stage, the gap on the
   stage with a 0.25-sample input delay for it to find.
C. The rig path: ``workbench excitation`` files played on the stage, read back, fitted, against
   the built-in experiment with the same seed (a different noise stream), at 4 kHz.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.signal as sig

from workbench.baseline import baseline_controller
from workbench.data import Dataset, load_dataset
from workbench.effects import MeasurementNoise, parse_effect
from workbench.experiment import ExperimentConfig, run_experiment
from workbench.fit import fit_dataset
from workbench.fit.from_frf import fit_frf
from workbench.frf import estimate_frf
from workbench.frf_lpm import lpm_frf
from workbench.frf_methods import estimate_frf_auto
from workbench.simulate import simulate_closed_loop
from workbench.stage import Stage

FS = 8000.0


def noise_record(seed: int, seconds: float = 20.0) -> Dataset:
    st = Stage()
    K = baseline_controller(st.model, FS, 30.0)
    rng = np.random.default_rng(seed)
    N = int(seconds * FS)
    w1, w2 = 2 * np.pi * 20, 2 * np.pi * 2000
    b, a = sig.bilinear(np.polymul([1 / w1, 1], [1 / w1, 1]), np.polymul([1 / w2, 1], [1 / w2, 1]), FS)
    r = sig.lfilter(b, a, rng.standard_normal((1, N, 6)), axis=1)
    r /= r.std(axis=1, keepdims=True)
    clean = simulate_closed_loop(st, K, N, r1=r, rng=rng.spawn(1)[0])
    std = 0.01 * clean.y.std(axis=(0, 1))
    res = simulate_closed_loop(st.with_effects(MeasurementNoise(std)), K, N, r1=r, rng=rng.spawn(1)[0])
    return Dataset(fs=FS, r=res.r1, u=res.u, y=res.y, input_names=st.input_names, output_names=st.output_names,
                   r_entry="input")


def modes_table(result, truth) -> list[dict]:
    fl = truth.indices("flexible")
    rows = []
    for row, f0, z0 in zip(result.parameter_table(), truth.frequency_hz[fl], truth.zeta[fl]):
        rows.append(dict(mode=row["mode"], f_rel=(row["frequency_hz"] - f0) / f0,
                         f_sigmas=(row["frequency_hz"] - f0) / row["frequency_hz_std"],
                         zeta_rel=(row["damping_ratio"] - z0) / z0,
                         zeta_sigmas=(row["damping_ratio"] - z0) / row["damping_ratio_std"]))
    return rows


def part_a(seeds: int) -> dict:
    truth = Stage().model
    per = estimate_frf(run_experiment(None, ExperimentConfig(fs=FS, period=8000, band=(1.0, 3200.0)), 0))
    out = {"agreement": [], "fits": []}
    for seed in range(seeds):
        t0 = time.perf_counter()
        ds = noise_record(seed)
        dense = lpm_frf(ds, step=1)
        k = np.searchsorted(dense.f_hz, per.f_hz)
        ok = (k < dense.f_hz.size) & (np.abs(dense.f_hz[np.minimum(k, dense.f_hz.size - 1)] - per.f_hz) < 1e-9)
        d = np.abs(dense.G[k[ok]] - per.G[ok]) ** 2 / (dense.var[k[ok]] + per.var[ok])
        q = dense.noise_dof
        out["agreement"].append(dict(seed=seed, lines=int(ok.sum()), mean=float(d.mean()), median=float(np.median(d)),
                                     expected=q / (q - 1), frac_above_3=float(np.mean(d > 3))))
        frf = lpm_frf(ds)
        fit = fit_frf(frf)
        chk = fit.result.check
        out["fits"].append(dict(seed=seed, lines=int(frf.f_hz.size), noise_dof=int(frf.noise_dof),
                                modes=modes_table(fit.result, truth), consistent=bool(chk.consistent),
                                cost_per_dof=float(chk.cost_per_dof), p_value=float(chk.p_value),
                                seconds=time.perf_counter() - t0))
        print(json.dumps(out["agreement"][-1]), json.dumps(out["fits"][-1]), flush=True)
    return out


def part_b() -> dict:
    cfg = ExperimentConfig(fs=FS, period=4000, n_periods=3, n_transient=1, band=(1.0, 3200.0))
    ds = run_experiment(None, cfg, 1)
    frf = estimate_frf_auto(ds)
    t0 = time.perf_counter()
    fit = fit_dataset(ds, frf=frf)
    t_fit = time.perf_counter() - t0
    stage = Stage(effects=(parse_effect(f"delay:seconds={0.25 / FS}"),))
    frf = estimate_frf_auto(run_experiment(stage, cfg, 2))
    from workbench.gap import find_gap

    t0 = time.perf_counter()
    gap = find_gap(frf)
    t_gap = time.perf_counter() - t0
    return dict(method=frf.method, note=frf.notes[0], noise_dof=int(frf.noise_dof), lines=int(frf.f_hz.size),
                fit_modes=modes_table(fit.result, Stage().model), fit_seconds=t_fit,
                sml=None if fit.result.check is None else fit.result.check.summary(),
                gap_effects=list(gap.effects), gap_findings=[f.effect.to_text() for f in gap.findings],
                gap_before=gap.gap_before["normalised_residual"], gap_after=gap.gap_after["normalised_residual"],
                gap_seconds=t_gap)


def part_c() -> dict:
    from workbench.excitation_files import rig_excitation, write_excitation_files

    cfg = ExperimentConfig(fs=4000.0, period=4000, n_periods=7, band=(1.0, 1600.0))
    built = run_experiment(None, cfg, 3)
    exc = rig_excitation(cfg, crest_tries=1, rng=3)
    d = Path(tempfile.mkdtemp())
    files = write_excitation_files(d / "r.csv", exc)
    st = Stage().with_effects(MeasurementNoise(np.asarray(built.metadata["noise_std"])))
    K = baseline_controller(Stage().model, cfg.fs, 30.0)
    rec = []
    for j, f in enumerate(files):
        lines = f.read_text().splitlines()
        header = [ln for ln in lines if ln.startswith("#")]
        data = np.loadtxt(f, delimiter=",", comments="#", skiprows=len(header) + 1)
        res = simulate_closed_loop(st, K, data.shape[0], r1=data[None, :, 1:], rng=100 + j)
        out = f.with_name(f.stem + "_rec.csv")
        with open(out, "w") as fh:
            fh.write("\n".join(header) + "\n" + lines[len(header)] + "," + ",".join(exc.input_names + exc.output_names)
                     + "\n")
            np.savetxt(fh, np.column_stack([data, res.u[0], res.y[0]]), fmt="%.17g", delimiter=",")
        rec.append(out)
    a = fit_dataset(load_dataset(rec)).result
    b = fit_dataset(built).result
    rows = []
    for ra, rb in zip(a.parameter_table(), b.parameter_table()):
        rows.append(dict(mode=ra["mode"], files_hz=ra["frequency_hz"], built_in_hz=rb["frequency_hz"],
                         f_diff_sigmas=(ra["frequency_hz"] - rb["frequency_hz"])
                         / np.hypot(ra["frequency_hz_std"], rb["frequency_hz_std"]),
                         zeta_diff_sigmas=(ra["damping_ratio"] - rb["damping_ratio"])
                         / np.hypot(ra["damping_ratio_std"], rb["damping_ratio_std"])))
    return dict(modes=rows)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--parts", default="abc")
    args = ap.parse_args()
    res = {}
    if "a" in args.parts:
        res["A"] = part_a(args.seeds)
    if "b" in args.parts:
        res["B"] = part_b()
        print(json.dumps(res["B"]), flush=True)
    if "c" in args.parts:
        res["C"] = part_c()
        print(json.dumps(res["C"]), flush=True)
    print(json.dumps(res, indent=1, default=float))


if __name__ == "__main__":
    main()
