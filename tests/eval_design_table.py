"""The design table: classical, pole placement and the searched MPC, nominal and robust (run by hand).

Not collected by pytest. The demo's data (``run_experiment(rng=0)``: 10 kHz, the 30 Hz
baseline loop), the default ``workbench fit`` on it (the model the tests share as
``default_fit``), then on that model each design with the default specification (nominal) and
with the robust one (:data:`eval_design_heldout.ROBUST`: the loop delay 1-2.5 samples, the
model uncertain by 100 % above 1.2 kHz). Nominal designs are closed on the true stage with one
sample of computation delay, robust ones on the true stage with 2.5 samples of delay and the
unmodelled 1400 Hz mode (:data:`eval_design_heldout.EXTRA_1400`). One design at a time::

    PYTHONPATH=. python tests/eval_design_table.py    # writes out/eval_design_table.json

Per row (on the stage the case closes the loop on, and the same loop on the other one in
``other_stage``): the lowest crossover of x, y, z and of the rotations, ``||S||inf``, ``||T||inf``,
``sigma_max(T)`` at 2 kHz (the roll-off), the default scan's largest MA / MSD
(:func:`workbench.servo.simulate_scan`), the design's wall and CPU seconds, the targets its own
check on the design model missed and those :func:`~workbench.specification.check_targets` finds
missed on the stage it is closed on (by how much).
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from eval_design_heldout import EXTRA_1400, ROBUST, row

from workbench.analysis import closed_loop_response
from workbench.designs import classical, mpc_modal
from workbench.designs import pole_placement as pp
from workbench.effects import ExtraMode, InputDelay
from workbench.experiment import ExperimentConfig, run_experiment
from workbench.fit import fit_dataset
from workbench.io import atomic_write_text
from workbench.specification import check_targets
from workbench.stage import Stage

DESIGNS = (
    ("classical", lambda model, fs, **spec: classical.design_report(model, fs=fs, **spec)),
    ("pole_placement", lambda model, fs, **spec: pp.design_report(model, fs=fs, **spec)),
    ("mpc_modal, search=true", lambda model, fs, **spec: mpc_modal.design_report(model, fs=fs, search=True, **spec)),
)


def _t_at(stage, K, fs: float, f_hz: float) -> float:
    """``sigma_max(T)`` at ``f_hz`` in dB."""
    T = closed_loop_response(stage, K, [f_hz], fs=fs).T[0]
    return round(float(20 * np.log10(np.linalg.svd(T, compute_uv=False)[0])), 2)


def main() -> list[dict]:
    cfg = ExperimentConfig()
    fs = cfg.fs
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = fit_dataset(run_experiment(Stage(), cfg, rng=0, progress=False)).result.model
    print(f"fit {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    nominal = Stage()
    hard = Stage(effects=(InputDelay(1.5 / fs), ExtraMode(**EXTRA_1400)))
    rows = []
    for case, spec, stage in (("nominal", {}, nominal), ("robust", ROBUST, hard)):
        for name, make in DESIGNS:
            t0, c0 = time.perf_counter(), time.process_time()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                rep = make(model, fs, **spec)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            K = rep["controller"]
            r = row(f"{name}, {case}", stage, K, fs, wall, cpu, model)
            r["T_2000_hz_db"] = _t_at(stage, K, fs, 2000.0)
            r["closed_on"] = "stage, 1 sample" if stage is nominal else "stage, 2.5 samples + 1400 Hz mode"
            other = hard if stage is nominal else nominal   # the same loop on the other stage
            o = row(name, other, K, fs, None, None, model)
            r["other_stage"] = {k: o[k] for k in ("crossover_xyz_hz", "crossover_rot_hz", "S_peak_db", "stable",
                                                  "T_peak_db", "scan_ma_max", "scan_msd_max")}
            r["other_stage"]["T_2000_hz_db"] = _t_at(other, K, fs, 2000.0)
            r["design_model_missed"] = {v.target: round(float(v.missed_by), 3) for v in rep["verdicts"]
                                        if v.met is False}
            r["stage_missed"] = {v.target: round(float(v.missed_by), 3)
                                 for v in check_targets(stage, K, fs, rep["specification"]) if v.met is False}
            r["warnings"] = [str(w.message) for w in caught if "misses" in str(w.message)]
            r["evaluations"] = rep["search"].n_evaluations
            print(json.dumps(r), flush=True)
            rows.append(r)
    return rows


if __name__ == "__main__":
    out = main()
    path = Path("out") / "eval_design_table.json"
    path.parent.mkdir(exist_ok=True)
    atomic_write_text(path, json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}", file=sys.stderr)
