"""Entry point of the benchmarks: ``python -m bench.run`` (``make bench``).

Runs the identification benchmark (:mod:`bench.identification`), writes the results
atomically to ``bench/results/identification.json`` (the identified matrices beside it in
``identification_models.npz``, keys ``"<dataset>/<method>/A"`` ...), then the structured-fit
benchmark (:mod:`bench.fit`, in-process, peers read from the identification results) to
``bench/results/fit.json``, and regenerates ``docs/benchmarks.md`` from both. ``--only fit``
(or ``--only identification``) runs one part and regenerates the Markdown from both files;
``--render`` only regenerates the Markdown from existing JSON files. ``--only mpc`` runs the
MPC benchmark (:mod:`bench.mpc`) alone and writes it to ``--out`` (default
``bench/results/mpc.json``); its section of ``docs/benchmarks.md`` is rendered whenever that
file exists. ``--only sweep`` runs the sweep benchmark (:mod:`bench.sweep`: 16 scenarios on 1
and on 2 workers) into ``bench/results/sweep.json``, rendered the same way.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from workbench.io import atomic_write, atomic_write_text

from .fit import FitBenchConfig, fit_benchmark, render_fit_markdown
from .identification import BenchConfig, Budgets, benchmark, to_json
from .methods import METHODS
from .mpc import mpc_benchmark, render_mpc_markdown
from .report import render_markdown
from .sweep import render_sweep_markdown, sweep_benchmark

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_JSON = ROOT / "bench" / "results" / "identification.json"
DEFAULT_MD = ROOT / "docs" / "benchmarks.md"
DEFAULT_MPC_JSON = ROOT / "bench" / "results" / "mpc.json"
DEFAULT_SWEEP_JSON = ROOT / "bench" / "results" / "sweep.json"
DATASETS = ("default", "noisy", "white", "robot_arm")


def _cap(text: str) -> int | None:
    return None if text.lower() in ("none", "0") else int(text)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m bench.run", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--datasets", nargs="+", choices=DATASETS, default=list(DATASETS), help="datasets to run")
    p.add_argument("--methods", nargs="+", choices=sorted(METHODS), default=list(METHODS), help="methods to run")
    p.add_argument("--order", type=int, default=16, help="model order on the simulated data (default 16)")
    p.add_argument("--horizon", type=int, default=20, help="past/future block rows of the peers (default 20)")
    p.add_argument("--olsims-samples", type=_cap, default=Budgets.olsims,
                   help="record cap of SIPPY N4SID/MOESP/CVA ('none': whole experiment)")
    p.add_argument("--parsim-samples", type=_cap, default=Budgets.parsim, help="record cap of PARSIM-K")
    p.add_argument("--nfoursid-samples", type=_cap, default=Budgets.nfoursid, help="record cap of nfoursid")
    p.add_argument("--quick", action="store_true",
                   help="short records for a fast check (caps 4000/2000/3000; not for reporting)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated experiments")
    p.add_argument("--in-process", action="store_true",
                   help="run fits in this process (tracemalloc memory; no isolation)")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds allowed per fit")
    p.add_argument("--repeats", type=int, default=5,
                   help="time each fit up to this many times (while one takes under a minute); report the fastest")
    p.add_argument("--out", type=Path, default=None,
                   help="results JSON (default bench/results/identification.json; with --only mpc: mpc.json)")
    p.add_argument("--markdown", type=Path, default=DEFAULT_MD, help="generated Markdown tables")
    p.add_argument("--fit-out", type=Path, default=None,
                   help="results JSON of the fit benchmark (default: fit.json beside --out)")
    p.add_argument("--only", choices=("identification", "fit", "mpc", "sweep"), default=None,
                   help="run only this benchmark (the Markdown is regenerated from the results files)")
    p.add_argument("--mpc-model", choices=("fitted", "paper"), default="fitted",
                   help="design model of the MPC benchmark (default: fitted to the default experiment)")
    p.add_argument("--do-mpc-steps", type=_cap, default=None,
                   help="replay only this many samples in do-mpc (default: the whole run)")
    p.add_argument("--mpc-repeats", type=int, default=3,
                   help="MPC benchmark: repeat every run, a step's time is its fastest (default 3)")
    p.add_argument("--render", action="store_true", help="only regenerate the Markdown from --out (and --fit-out)")
    return p


def _load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def compose_markdown(identification_doc: dict | None, fit_doc: dict | None, mpc_doc: dict | None = None,
                     sweep_doc: dict | None = None) -> str:
    """``docs/benchmarks.md``: the identification tables, then the fit, MPC and sweep sections (each if present)."""
    text = render_markdown(identification_doc) if identification_doc else "# Benchmarks\n"
    if fit_doc:
        text += "\n" + render_fit_markdown(fit_doc)
    if mpc_doc:
        text += "\n" + render_mpc_markdown(mpc_doc)
    if sweep_doc:
        text += "\n" + render_sweep_markdown(sweep_doc)
    return text


def run_fit(args, progress=None) -> dict:
    """The fit benchmark on the in-scope datasets of ``args``; writes ``args.fit_out``."""
    names = tuple(n for n in args.datasets if n in ("default", "noisy"))
    if not names:
        print("fit benchmark: no periodic dataset among --datasets (it runs on default and noisy); skipped",
              file=sys.stderr)
        return {}
    doc = fit_benchmark(FitBenchConfig(order=args.order, datasets=names, seed=args.seed),
                        identification_doc=_load(args.out), progress=progress)
    atomic_write_text(args.fit_out, to_json(doc) + "\n")
    print(f"wrote {args.fit_out}")
    for d in doc["datasets"]:
        r = d["rows"]
        print(f"{d['name']}: 20 Hz-3 kHz FRF error ORT {r['ort']['frf_error_flex_20_3000hz']:.3g}, refined fit "
              f"{r['fit_2']['frf_error_flex_20_3000hz']:.3g}; rigid b error (worst row) "
              f"{r['fit_2']['rigid_b_error']:.3g}")
    return doc


def run_mpc(args) -> dict:
    """The MPC benchmark; writes ``args.out``."""
    doc = mpc_benchmark(model=args.mpc_model, do_mpc_steps=args.do_mpc_steps, repeats=args.mpc_repeats,
                        progress=lambda text: print(text, file=sys.stderr))
    atomic_write_text(args.out, to_json(doc) + "\n")
    print(f"wrote {args.out}")
    for r in doc["rows"]:
        fm = r.get("first_move_error")
        print(f"{r['tool']:>22} N={r['horizon']:<3} median {r['median_us']:9.1f} us  p99 {r['p99_us']:9.1f} us  "
              f"max {r['max_us']:9.1f} us  first move error {'-' if fm is None else f'{fm:.1e}'}")
    for r in doc["setup"].get("c_linear", []):
        print(f"{r['tool']:>22}       median {r['median_us']:9.2f} us  p99 {r['p99_us']:9.2f} us  "
              f"max {r['max_us']:9.2f} us  output error {r['output_error']:.1e}")
    for k, s in doc["scan"].items():
        print(f"{k:>26}: MSD {s['msd']:.3g}  MA {s['ma']:.3g}  saturated {s['saturated_fraction']:.2f}  "
              f"within bounds {s['within_bounds']}  stable {s['stable']}")
    return doc


def run_sweep_bench(args) -> dict:
    """The sweep benchmark (1 and 2 workers); writes ``args.out``."""
    doc = sweep_benchmark(progress=lambda text: print(text, file=sys.stderr))
    atomic_write_text(args.out, to_json(doc) + "\n")
    print(f"wrote {args.out}")
    for r in doc["runs"]:
        print(f"{r['workers']} worker(s): {r['wall_s']:.1f} s ({r['ok']} ok, {r['failed']} failed)")
    print(f"speed-up {doc['speedup']:.2f}x (target {doc['target_speedup']:g}x: {'met' if doc['met'] else 'NOT met'}); "
          f"same results: {doc['same_results']}")
    return doc


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    mpc_json = DEFAULT_MPC_JSON
    if args.only in ("mpc", "sweep"):
        default = DEFAULT_MPC_JSON if args.only == "mpc" else DEFAULT_SWEEP_JSON
        args.out = args.out or default
        (run_mpc if args.only == "mpc" else run_sweep_bench)(args)
        if args.out.resolve() == default.resolve():   # the shipped results: refresh the tables
            atomic_write_text(args.markdown, compose_markdown(_load(DEFAULT_JSON), _load(DEFAULT_JSON.with_name(
                "fit.json")), _load(DEFAULT_MPC_JSON), _load(DEFAULT_SWEEP_JSON)))
            print(f"wrote {args.markdown}")
        return 0
    args.out = args.out or DEFAULT_JSON
    if args.fit_out is None:
        args.fit_out = args.out.with_name("fit.json")
    mpc_json = args.out.with_name("mpc.json")
    if args.render:
        doc = json.loads(args.out.read_text())
        atomic_write_text(args.markdown, compose_markdown(doc, _load(args.fit_out), _load(mpc_json),
                                                          _load(args.out.with_name("sweep.json"))))
        print(f"wrote {args.markdown}")
        return 0
    budgets = Budgets(olsims=args.olsims_samples, parsim=args.parsim_samples, nfoursid=args.nfoursid_samples)
    if args.quick:
        budgets = dataclasses.replace(budgets, olsims=4000, parsim=2000, nfoursid=3000)
    cfg = BenchConfig(order=args.order, horizon=args.horizon, budgets=budgets, methods=tuple(args.methods),
                      datasets=tuple(args.datasets), seed=args.seed, isolate=not args.in_process,
                      timeout_s=args.timeout, repeats=args.repeats)
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    bar = tqdm(total=None, unit="fit", file=sys.stderr) if tqdm else None

    def progress(text: str) -> None:
        if bar is not None:
            bar.set_description(text)
            bar.update(1)
        else:
            print(text, file=sys.stderr)

    if args.only != "fit":
        print("generating datasets and running fits (each fit in its own process)...", file=sys.stderr)
        models: dict = {}
        doc = benchmark(cfg, progress=progress, models=models)
        atomic_write_text(args.out, to_json(doc) + "\n")
        models_path = args.out.with_name(args.out.stem + "_models.npz")
        atomic_write(models_path, lambda fh: np.savez_compressed(fh, **models))
        print(f"wrote {args.out} and {models_path}")
        for name, t in doc["targets"].items():
            print(f"{name}: ORT/best open-loop SIPPY FRF error {t['flex_frf_error_vs_best_open_loop_sippy']}, "
                  f"ORT/PARSIM-K {t['flex_frf_error_vs_parsim_k']}, PARSIM-K time / ORT time "
                  f"{t['parsim_k_time_over_ort']}")
    if args.only != "identification":
        print("structured-fit benchmark (in-process)...", file=sys.stderr)
        run_fit(args, progress=progress)
    if bar is not None:
        bar.close()
    atomic_write_text(args.markdown, compose_markdown(_load(args.out), _load(args.fit_out), _load(mpc_json),
                                                      _load(args.out.with_name("sweep.json"))))
    print(f"wrote {args.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
