"""``workbench demo [--out DIR]``: the whole pipeline on the paper's stage, with its report."""

from __future__ import annotations

import argparse
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="run the demo pipeline and write its report",
        description=(
            "The main job on the embedded default, the paper's wafer stage: closed-loop "
            "experiment, nonparametric FRF, ORT subspace identification, modal analysis, "
            "structured CasADi fit, controller designs validated on the simulated stage. Writes "
            "the dataset, the model and controller files, index.md, index.html and the figures "
            "to DIR."
        ),
    )
    p.add_argument("--out", default="out/demo", metavar="DIR", help="output directory (default out/demo)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from ..pipeline import run_demo

    state = run_demo(args.out, rng=args.seed, progress=not args.quiet)
    print(f"wrote {state.results['report']['path']}", file=sys.stderr)
    return 0
