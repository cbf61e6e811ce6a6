"""Sweep benchmark: one 16-scenario sweep on 1 worker and on 2 workers, in one run.

``python -m bench.run --only sweep`` (or ``python -m bench.sweep``) runs the same 16 scenarios
(payload x input delay, the pole-placement design on the fitted model, validated on the true
stage; each a few seconds of work) through :func:`workbench.sweep.run_sweep` twice, on a local
pool of 1 and of 2 worker processes (fresh stores, pool start-up included), checks that both
runs stored the same metrics, and writes both wall times and their ratio to
``bench/results/sweep.json``; :func:`render_sweep_markdown` is its section of
``docs/benchmarks.md``. Target: at least 1.8x on 2 workers.
"""

from __future__ import annotations

import datetime
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from workbench.sweep import ResultStore, parse_spec, run_sweep

__all__ = ["SPEC", "TARGET_SPEEDUP", "sweep_benchmark", "render_sweep_markdown"]

TARGET_SPEEDUP = 1.8

#: The benchmark's sweep: 4 payloads x 4 delays, the regression's pipeline with 0.4 s periods.
SPEC = {
    "sweep": {"name": "sweep benchmark"},
    "base": {
        "design": "pole_placement",
        "targets": {"crossover_hz": 150.0, "s_max_db": 6.0},
        "experiment": {"fs": 10_000.0, "period": 4000, "n_periods": 4, "n_transient": 1, "band": [2.0, 4000.0],
                       "noise": 0.01},
        "validation": {"robust_shift": 0.0},
    },
    "axes": {"payload": [1.0, 0.9, 0.8, 0.7], "delay_s": [0.0, 3e-5, 6e-5, 9e-5]},
}


def _same(rows_a, rows_b) -> bool:
    a = {r.scenario_id: (r.status, r.metrics) for r in rows_a}
    b = {r.scenario_id: (r.status, r.metrics) for r in rows_b}
    return a == b


def sweep_benchmark(workers=(1, 2), progress=None) -> dict:
    """Run :data:`SPEC` once per worker count; the results document (times, ratio, agreement)."""
    spec = parse_spec(SPEC, name="sweep benchmark")
    runs, rows = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in workers:
            if progress:
                progress(f"sweep benchmark: {len(spec.scenarios)} scenarios on {n} worker(s)")
            store = Path(tmp) / f"w{n}.sqlite"
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            out = run_sweep(spec, store, workers=n, progress=False)
            wall = time.perf_counter() - t0
            with ResultStore(store) as db:
                rows[n] = db.rows(spec.ids)
            seconds = [r.seconds for r in rows[n] if r.seconds is not None]
            runs.append({"workers": n, "wall_s": wall, "ok": out.ok, "failed": out.failed,
                         "load_before": load, "load_after": os.getloadavg()[0],
                         "scenario_s_mean": sum(seconds) / len(seconds), "scenario_s_sum": sum(seconds)})
    first, last = runs[0], runs[-1]
    speedup = first["wall_s"] / last["wall_s"]
    import numpy

    return {
        "run_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.platform()} (Python {platform.python_version()}; numpy {numpy.__version__}; "
                   f"{os.cpu_count()} CPUs)",
        "n_scenarios": len(spec.scenarios),
        "setup": {"axes": {k: list(v) for k, v in spec.axes.items()}, "design": spec.base["design"],
                  "experiment": {k: spec.base["experiment"][k] for k in ("fs", "period", "n_periods")}},
        "runs": runs,
        "speedup": speedup,
        "target_speedup": TARGET_SPEEDUP,
        "met": bool(speedup >= TARGET_SPEEDUP),
        "same_results": _same(rows[workers[0]], rows[workers[-1]]),
    }


def render_sweep_markdown(doc: dict) -> str:
    """The sweep section of ``docs/benchmarks.md``."""
    r1, r2 = doc["runs"][0], doc["runs"][-1]
    s = doc["setup"]
    lines = ["## Scenario sweep: 1 worker against 2", "",
             f"Run {doc['run_at']} on {doc['machine']}. One sweep of {doc['n_scenarios']} scenarios (payload "
             f"{s['axes']['payload']} x input delay {s['axes']['delay_s']} s; each the experiment at "
             f"{s['experiment']['fs']:g} Hz with {s['experiment']['n_periods']} periods of "
             f"{s['experiment']['period']} samples, the fit, the `{s['design']}` design and its validation on the "
             "true stage) run twice with `workbench.sweep.run_sweep` on a local process pool, fresh store each "
             "time, pool start-up included.", "",
             "| workers | wall [s] | scenario mean [s] | ok | failed | 1-min load before / after |",
             "|---|---|---|---|---|---|"]
    for r in doc["runs"]:
        load = (f"{r['load_before']:.2f} / {r['load_after']:.2f}" if "load_before" in r else "-")
        lines.append(f"| {r['workers']} | {r['wall_s']:.1f} | {r['scenario_s_mean']:.2f} | {r['ok']} | "
                     f"{r['failed']} | {load} |")
    lines += ["", f"Speed-up on {r2['workers']} workers: **{doc['speedup']:.2f}x** (target >= "
              f"{doc['target_speedup']:g}x: {'met' if doc['met'] else 'NOT met'}); both runs stored "
              f"{'the same' if doc['same_results'] else 'DIFFERENT'} metrics. "
              f"(1 worker: {r1['wall_s']:.1f} s, {r2['workers']} workers: {r2['wall_s']:.1f} s.) Scenario time "
              f"summed over the workers / wall time: {r1['scenario_s_sum'] / r1['wall_s']:.2f} on 1 worker, "
              f"{r2['scenario_s_sum'] / r2['wall_s']:.2f} on {r2['workers']} (the concurrency reached, whatever "
              "the speed of one scenario). The ratio needs two otherwise idle cores: other load on the machine (the "
              "load column) lowers it.", ""]
    return "\n".join(lines)


def main() -> int:   # pragma: no cover - the benchmark itself
    from .run import main as run_main

    return run_main(["--only", "sweep"] + sys.argv[1:])


if __name__ == "__main__":   # pragma: no cover
    sys.exit(main())
