"""``workbench excitation --out r.csv``: the experiment's multisines as files for a real rig."""

from __future__ import annotations

import argparse

from ..io import dumps_json


def _band(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(t) for t in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH in Hz, got {text!r}") from exc
    return lo, hi


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "excitation",
        help="write the orthogonal random-odd multisines as files for a rig, one per experiment",
        description=(
            "Design the closed-loop experiment's excitation (orthogonal random-odd multisines, amplitudes "
            "shaped by the predicted closed loop of the stage or of --model, the lowest crest factor of "
            "--crest-tries phase draws, scaled down to --force-limit on the plant input and --error-limit on "
            "the output) and write one file per experiment (OUT_1.csv, OUT_2.csv, ... or .mat) with the "
            "measurement protocol in its metadata. Record u and y while playing r and append them as the "
            "columns the header names: the file is then a dataset for identify / fit / frf."
        ),
    )
    p.add_argument("--out", required=True, help="file name pattern (.csv or .mat); _1, _2, ... are added")
    p.add_argument("--model", metavar="MODEL.npz", help="modal model for the shaping and the predictions "
                   "(default: the simulated stage)")
    p.add_argument("--fs", type=float, default=None, metavar="HZ", help="sample rate (default 10000)")
    p.add_argument("--period", type=int, default=None, metavar="N", help="samples per period (default fs: 1 s)")
    p.add_argument("--periods", type=int, default=None, metavar="N",
                   help="periods per experiment including the transient ones (default 7)")
    p.add_argument("--transient", type=int, default=None, metavar="N", help="transient periods (default 2)")
    p.add_argument("--band", type=_band, default=None, metavar="LOW,HIGH", help="excited band in Hz")
    p.add_argument("--entry", choices=("input", "reference", "both"), default="input",
                   help="where r enters the loop (default input)")
    p.add_argument("--amplitude", type=float, default=None, help="rms of each excitation channel (default 1)")
    p.add_argument("--bandwidth", type=float, default=None, metavar="HZ",
                   help="crossover of the loop the design assumes (default 30)")
    p.add_argument("--realizations", type=int, default=1, help="phase realizations (robust BLA; default 1)")
    p.add_argument("--crest-tries", type=int, default=8, dest="crest_tries",
                   help="phase draws per realization, the lowest crest factor kept (default 8; 1: as "
                        "'workbench experiment' with the same seed)")
    p.add_argument("--force-limit", type=float, default=None, dest="force_limit", metavar="F",
                   help="largest predicted |u| at the plant input")
    p.add_argument("--error-limit", type=float, default=None, dest="error_limit", metavar="E",
                   help="largest predicted |y| (the servo error with r at the input)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--json", action="store_true", help="print the files and the predictions as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..excitation_files import rig_excitation, write_excitation_files
    from ..experiment import ExperimentConfig

    kw: dict = {"entry": args.entry}
    if args.fs is not None:
        kw["fs"] = args.fs
        kw["period"] = int(round(args.fs)) if args.period is None else args.period
        kw["band"] = (1.0, min(4000.0, 0.4 * args.fs))
    elif args.period is not None:
        kw["period"] = args.period
    for key, name in (("n_periods", "periods"), ("n_transient", "transient"), ("band", "band"),
                      ("amplitude", "amplitude"), ("bandwidth_hz", "bandwidth")):
        if getattr(args, name) is not None:
            kw[key] = getattr(args, name)
    config = ExperimentConfig(**kw)
    model = None
    if args.model:
        from .gap import _nominal

        model = _nominal(args.model)
    exc = rig_excitation(config, model=model, realizations=args.realizations, crest_tries=args.crest_tries,
                         force_limit=args.force_limit, error_limit=args.error_limit, rng=args.seed)
    paths = write_excitation_files(args.out, exc)
    summary = {"files": [str(p) for p in paths], "fs": config.fs, "period": config.period,
               "periods": config.n_periods, "transient_periods": config.n_transient, "r_entry": exc.r_entry,
               "scale": exc.scale, "peak_u": exc.peak_u.tolist(), "peak_y": exc.peak_y.tolist(),
               "crest_factor": exc.crest.tolist(), "notes": list(exc.notes)}
    if args.json:
        print(dumps_json(summary, indent=2))
    else:
        print(f"wrote {len(paths)} excitation files ({paths[0]} ...): {config.n_periods} periods of {config.period} "
              f"samples at {config.fs:g} Hz ({config.n_transient} transient), r {exc.r_entry or 'both'}; predicted "
              f"peaks |u| {exc.peak_u.max():.3g}, |y| {exc.peak_y.max():.3g}, crest factor up to {exc.crest.max():.2f}")
        for n in exc.notes:
            print(f"  note: {n}")
    return 0
