"""``workbench sweep FILE``: run a scenario file's scenarios into a results store.

Each scenario is the whole pipeline (experiment -> fit -> design -> validation on the true
stage); see ``docs/scenarios.md``. The file is checked whole before anything runs;
``--schema`` prints its schema (``docs/scenario-schema.md``, generated from
:mod:`workbench.sweep.schema`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a scenario sweep (scenarios/*.toml) into a resumable SQLite store, with a summary report",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Expand FILE (TOML: [sweep], [base], [axes]; docs/scenarios.md) into scenarios and run each one "
            "through the pipeline: the closed-loop experiment on its stage, identify -> modal -> fit, the design "
            "on the fitted model and its validation on the true stage (crossover per loop, ||S||inf, damping of "
            "the flexible modes, the design's targets met / not met). Every finished scenario is one row of the "
            "table 'results' in the SQLite store (one transaction each), so a killed sweep loses only the "
            "scenarios in flight and --resume goes on. A scenario's id is a hash of its parameters: an edited "
            "file reruns (with --resume) only what changed. Afterwards the summary (summary.csv, figures, "
            "index.md / index.html) is written to --out."
        ),
    )
    p.add_argument("file", metavar="FILE", nargs="?", default=None, help="scenario file (.toml)")
    p.add_argument("--schema", action="store_true",
                   help="print every key of a scenario file (type, default, meaning; Markdown) and stop")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (default: the CPUs, at most the scenarios; 0: in this process) or, with "
                        "--dask local, Dask workers")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on Dask: 'local' (a LocalCluster on loopback) or a scheduler address, e.g. "
                        "tcp://10.0.0.5:8786 (needs the sweep extra: pip install 'workbench[sweep]')")
    p.add_argument("--store", default=None, metavar="PATH",
                   help="SQLite results store (default: FILE's stem + .results.sqlite beside it)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="summary folder (default: FILE's stem + .results/ beside it)")
    p.add_argument("--resume", action="store_true", help="skip the scenarios already in the store")
    p.add_argument("--retry-failed", action="store_true",
                   help="with --resume, run the failed scenarios again (e.g. after a worker died)")
    p.add_argument("--list", action="store_true", help="print the scenarios' ids, one per line, and stop")
    p.add_argument("--report", action="store_true",
                   help="only re-render the summary (CSV, figures, report) from the store")
    p.add_argument("--no-summary", action="store_true", help="do not write the summary after the sweep")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when a scenario failed or missed one of its targets")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError
    from ..sweep import default_paths, load_spec

    if args.schema:
        from ..sweep.schema import schema_markdown

        print(schema_markdown(), end="")
        return 0
    if args.file is None:
        raise ConfigError("FILE: expected a scenario file (.toml) (required unless --schema), got nothing")
    spec = load_spec(args.file)
    if args.list:
        for sid in spec.ids:
            print(sid)
        return 0
    if args.workers is not None and args.workers < 0:
        raise ConfigError(f"--workers: expected an integer >= 0, got {args.workers}")
    if args.retry_failed and not args.resume:
        raise ConfigError("--retry-failed: expected --resume with it (without --resume every scenario runs)")
    if args.report and (args.resume or args.dask or args.workers is not None):
        raise ConfigError("--report: expected no --resume, --dask or --workers (it only reads the store)")
    store_default, out_default = default_paths(args.file)
    store = Path(args.store) if args.store else store_default
    out = Path(args.out) if args.out else out_default
    if args.report:
        paths = _summary(spec, store, out)
        return _status(spec, store, args.check, paths)
    from ..sweep import run_sweep

    outcome = run_sweep(spec, store, workers=args.workers, dask=args.dask, resume=args.resume,
                        retry_failed=args.retry_failed, progress=not args.quiet)
    print(f"workbench sweep: {outcome.summary()}; store {store}", file=sys.stderr)
    paths = None if args.no_summary else _summary(spec, store, out)
    return _status(spec, store, args.check, paths)


def _summary(spec, store: Path, out: Path) -> dict:
    from ..sweep import write_summary

    paths = write_summary(spec, store, out)
    print(f"workbench sweep: wrote {paths['csv']} and {paths['report']}", file=sys.stderr)
    return paths


def _status(spec, store: Path, check: bool, paths) -> int:
    if not check:
        return 0
    from ..sweep import ResultStore

    with ResultStore(store, readonly=True) as db:
        rows = db.rows(spec.ids)
    bad = [r for r in rows if r.status != "ok" or not (r.metrics or {}).get("targets_met")]
    missing = len(spec.ids) - len(rows)
    for r in bad:
        why = r.error if r.status != "ok" else ", ".join(
            t["target"] for t in r.metrics.get("targets", ()) if t.get("met") is False)
        print(f"  {r.scenario_id}: {r.status}: {why}", file=sys.stderr)
    if missing:
        print(f"  {missing} scenarios not in the store", file=sys.stderr)
    return 1 if bad or missing else 0
