"""``workbench experiment --out FILE``: run a closed-loop multisine experiment, write the dataset."""

from __future__ import annotations

import argparse
import sys
import time


def register(subparsers) -> None:
    from ..effects import describe_effects

    p = subparsers.add_parser(
        "experiment",
        help="run a closed-loop identification experiment on the simulated stage",
        description=(
            "Close the loop around the simulated stage with the baseline controller, excite it "
            "with orthogonal random-odd multisines (one experiment per input) and write the "
            "periodic dataset (.npz, .mat; .csv holds one experiment only)."
        ),
        epilog="effects (--effect NAME:key=value,...; lists separated by ';'):\n" + describe_effects(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="FILE", help="dataset file to write (.npz or .mat)")
    p.add_argument("--effect", action="append", default=[], metavar="NAME:key=value,...",
                   help="add a stage non-ideality (repeatable), e.g. delay:seconds=1e-4")
    p.add_argument("--noise", type=float, default=None, metavar="X",
                   help="measurement-noise std as a fraction of each output's rms (default 0.01; 0 = off)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--fs", type=float, default=None, metavar="HZ",
                   help="sample rate in Hz (default 10000; the period stays 1 s)")
    p.add_argument("--entry", choices=("input", "reference", "both"), default="input",
                   help="where the excitation enters the loop (default input)")
    p.add_argument("--periods", type=int, default=None, metavar="N",
                   help="periods per experiment, including the 2 transient ones (default 7)")
    p.add_argument("--bandwidth", type=float, default=None, metavar="HZ",
                   help="crossover of the baseline controller in Hz (default 30)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..data import save_dataset
    from ..effects import parse_effect
    from ..experiment import ExperimentConfig, run_experiment
    from ..stage import Stage

    effects = tuple(parse_effect(text) for text in args.effect)
    stage = Stage(effects=effects)
    kw: dict = {"entry": args.entry}
    if args.noise is not None:
        kw["noise"] = args.noise
    if args.fs is not None:
        kw["fs"] = args.fs
        kw["period"] = int(round(args.fs))
        if kw["period"] != args.fs:
            from ..errors import ConfigError

            raise ConfigError(f"--fs: expected a whole number of Hz (1 s periods), got {args.fs:g}")
        kw["band"] = (1.0, min(4000.0, 0.4 * args.fs))
    if args.periods is not None:
        kw["n_periods"] = args.periods
    if args.bandwidth is not None:
        kw["bandwidth_hz"] = args.bandwidth
    config = ExperimentConfig(**kw)
    t0 = time.perf_counter()
    ds = run_experiment(stage, config, args.seed, progress=not args.quiet)
    path = save_dataset(args.out, ds)
    print(f"wrote {path}: {ds.n_experiments} experiments x {ds.n_samples} samples at {ds.fs:g} Hz, "
          f"{ds.metadata['n_excited_lines']} excited lines ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0
