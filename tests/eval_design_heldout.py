"""Held-out-style evaluation of the searched designs (run by hand, not collected by pytest).

A closed-loop experiment on the true stage unlike the default one (8 kHz, a 40 Hz baseline
loop instead of 30 Hz, 2 % measurement noise, another seed), the default ``workbench fit``
on it, then each design on the fitted model and its loop closed on the true stage (ZOH, one
sample of computation delay); the same at 10 kHz on the demo's experiment (seed 0). Prints
one table row per design (wall and CPU seconds of each design: the CPU time is what an idle
machine would take) and writes ``out/eval_design_heldout.json``::

    PYTHONPATH=. python tests/eval_design_heldout.py            # the held-out table
    PYTHONPATH=. python tests/eval_design_heldout.py --robust   # the robust specification

``--robust`` designs for the loop delay 1-2.5 samples and the model uncertain by 100 % above
1.2 kHz (:data:`ROBUST`), then closes each loop on the true stage with 2.5 samples of delay and
an unmodelled 1400 Hz mode (``out/eval_design_robust.json``).
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from workbench.analysis import closed_loop_response, loop_metrics, loop_response, shifted_plant
from workbench.designs import mpc_modal
from workbench.designs import pole_placement as pp
from workbench.experiment import ExperimentConfig, run_experiment
from workbench.fit import fit_dataset
from workbench.models import LinearController
from workbench.servo import simulate_scan
from workbench.stage import Stage


def row(name: str, stage, K, fs: float, seconds: float | None, cpu_s: float | None = None, model=None) -> dict:
    """The loop's numbers on ``stage``; with the design ``model`` also the default scan's MA / MSD."""
    m = loop_metrics(stage, K, fs)
    resp = loop_response(stage, K, fs)
    sT = np.linalg.svd(resp.T, compute_uv=False)[:, 0]
    noise = {"T_peak_db": round(float(20 * np.log10(sT.max())), 2),
             "T_above_1200_hz_db": round(float(20 * np.log10(sT[resp.f_hz >= 1200.0].max())), 2),
             "KS_peak_db": round(float(20 * np.log10(np.linalg.svd(resp.r2_u, compute_uv=False)[:, 0].max())), 1)}
    if model is not None:   # an MPC scans as its unconstrained linear equivalent (no QP)
        lin = LinearController(K.Ak, K.Bk, K.Ck, K.Dk, K.dt, K.input_names, K.output_names, name=K.name)
        scan = simulate_scan(stage, lin, model, rng=0)
        noise.update(scan_ma_max=float(f"{scan.ma_max:.3g}"), scan_msd_max=float(f"{scan.msd_max:.3g}"))
    xo = np.asarray(m.crossover_hz)
    s10 = closed_loop_response(stage, K, [10.0], fs=fs).S[0]
    out = {"design": name, "crossover_xyz_hz": xo[:3].round(1).tolist(), "crossover_rot_hz": xo[3:].round(1).tolist(),
           "S_peak_db": round(m.S_peak_db, 2), "stable": m.stable,
           "sigma_S_10hz_db": round(float(20 * np.log10(np.linalg.svd(s10, compute_uv=False)[0])), 1),
           "flexible_damping": round(m.min_flexible_damping, 3),
           "design_s": None if seconds is None else round(seconds, 1),
           "design_cpu_s": None if cpu_s is None else round(cpu_s, 1)}
    for s in (0.97, 1.03):
        ms = loop_metrics(shifted_plant(stage, s), K, fs)
        out[f"S_peak_db_x{s}"] = round(ms.S_peak_db, 2) if ms.stable else "UNSTABLE"
    done = (min(xo[:3]) >= 230 and min(xo[3:]) >= 120 and out["sigma_S_10hz_db"] <= -35 and m.S_peak_db <= 6
            and m.min_flexible_damping >= 0.1 and all(isinstance(out[f"S_peak_db_x{s}"], float)
                                                       and out[f"S_peak_db_x{s}"] <= 7.5 for s in (0.97, 1.03)))
    out["done_when_met"] = bool(done)
    out.update(noise)
    return out


def evaluate(label: str, cfg: ExperimentConfig, seed: int) -> list[dict]:
    stage = Stage()
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = fit_dataset(run_experiment(stage, cfg, rng=seed, progress=False)).result.model
    print(f"[{label}] fit {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    fs = cfg.fs
    rows = []
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rep = pp.design_report(model, fs=fs)
    r = row(f"{label}: pole placement (searched, defaults)", stage, rep["controller"], fs, time.perf_counter() - t0,
            time.process_time() - c0, model)
    r["design_model_missed"] = [v.target for v in rep["verdicts"] if v.met is False]
    r["warnings"] = [str(w.message) for w in caught if "misses" in str(w.message)]
    r["evaluations"] = rep["search"].n_evaluations
    rows.append(r)
    t0, c0 = time.perf_counter(), time.process_time()
    K = pp.design(model, fs=fs, **{**pp.TARGETS, "delay_pole_hz": pp.TARGETS["delay_pole_hz"] / 1e4 * fs})
    rows.append(row(f"{label}: pole placement, TARGETS (hand-tuned)", stage, K, fs, time.perf_counter() - t0,
                    time.process_time() - c0, model))
    t0, c0 = time.perf_counter(), time.process_time()
    K = mpc_modal.design(model, fs=fs)
    rows.append(row(f"{label}: mpc_modal, unconstrained equivalent (TARGETS)", stage, K, fs,
                    time.perf_counter() - t0, time.process_time() - c0, model))
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rep = mpc_modal.design_report(model, fs=fs, search=True)
    r = row(f"{label}: mpc_modal, weights searched (search=true)", stage, rep["controller"], fs,
            time.perf_counter() - t0, time.process_time() - c0, model)
    r["design_model_missed"] = [v.target for v in rep["verdicts"] if v.met is False]
    r["evaluations"] = rep["search"].n_evaluations
    rows.append(r)
    for r in rows:
        print(json.dumps(r), flush=True)
    return rows


#: The robust specification: the loop delay 1-2.5 samples, the model uncertain by 100 % (0 dB) above 1.2 kHz.
ROBUST = dict(delay_samples=[1.0, 2.5], uncertainty_hz=1200.0, uncertainty_db=0.0)

#: The stage's unmodelled, weakly controllable 1400 Hz mode (as in tests/test_validate.py).
EXTRA_1400 = dict(frequency_hz=1400.0, damping=0.01, b=[2e4, -1e4, 3e4, 2e4, -4e4, 1e4],
                  c_q=[0.05, -0.1, 0.3, 0.2, -0.4, 0.1])


def robust(label: str, cfg: ExperimentConfig, seed: int) -> list[dict]:
    """Designed for :data:`ROBUST` on the fitted model, closed on the true stage with 2.5 samples of
    loop delay and the 1400 Hz mode (and on the nominal stage)."""
    from workbench.effects import ExtraMode, InputDelay

    stage = Stage()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = fit_dataset(run_experiment(stage, cfg, rng=seed, progress=False)).result.model
    fs = cfg.fs
    hard = Stage(effects=(InputDelay(1.5 / fs), ExtraMode(**EXTRA_1400)))
    rows = []
    designs = [("pole placement, robust spec", lambda: pp.design_report(model, fs=fs, **ROBUST)),
               ("mpc_modal searched, robust spec",
                lambda: mpc_modal.design_report(model, fs=fs, search=True, **ROBUST)),
               ("pole placement, TARGETS (hand-tuned)", lambda: {"controller": pp.design(
                   model, fs=fs, **{**pp.TARGETS, "delay_pole_hz": pp.TARGETS["delay_pole_hz"] / 1e4 * fs})}),
               ("pole placement, nominal spec", lambda: pp.design_report(model, fs=fs))]
    for name, make in designs:
        t0, c0 = time.perf_counter(), time.process_time()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            rep = make()
        r = row(f"{label}: {name}", stage, rep["controller"], fs, time.perf_counter() - t0, time.process_time() - c0,
                model)
        mh = loop_metrics(hard, rep["controller"], fs)
        r["hard_stage_2.5_samples_1400_hz"] = {"stable": mh.stable, "S_peak_db": round(mh.S_peak_db, 2),
                                               "met_7.5_db": bool(mh.stable and mh.S_peak_db <= 7.5)}
        r["design_model_missed"] = [v.target for v in rep.get("verdicts", ()) if v.met is False]
        r["warnings"] = [str(w.message) for w in caught if "misses" in str(w.message)]
        print(json.dumps(r), flush=True)
        rows.append(r)
    return rows


if __name__ == "__main__":
    if sys.argv[1:] == ["--robust"]:
        rows = robust("10 kHz demo data", ExperimentConfig(), seed=0)
        path = Path("out") / "eval_design_robust.json"
        path.parent.mkdir(exist_ok=True)
        path.write_text(json.dumps(rows, indent=1) + "\n")
        print(f"wrote {path}", file=sys.stderr)
        sys.exit(0)
    out = []
    out += evaluate("8 kHz held-out", ExperimentConfig(fs=8000.0, period=8000, band=(1.0, 3500.0), bandwidth_hz=40.0,
                                                       noise=0.02), seed=7)
    out += evaluate("10 kHz demo data", ExperimentConfig(), seed=0)
    path = Path("out") / "eval_design_heldout.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}", file=sys.stderr)
