"""``workbench fit DATA --out MODEL.npz``: identify, convert to modal form, fit, save
(:func:`workbench.fit.fit_dataset`, the same orchestration as the demo)."""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fit",
        help="fit the modal model (CasADi) to a dataset: identify, modal conversion, two fits",
        description=(
            "Identify a subspace model (ORT) from DATA, convert it to the paper's modal form, fit the "
            "symbolic modal structure to the estimate's response, then refine it on the nonparametric "
            "FRF weighted by its inverse variance. Writes the continuous-time fitted model "
            "(workbench.model/1) with the modal parameters and their standard deviations as extras."
        ),
    )
    p.add_argument("data", help="dataset file (workbench.dataset/1: .npz, .mat or .csv)")
    p.add_argument("--out", required=True, help="output model file (.npz)")
    p.add_argument("--json", action="store_true", help="print modes, rigid_b and fit diagnostics as JSON")
    p.add_argument("--plots", metavar="DIR", help="write the Bode overlay and error figures (PNG) to DIR")
    p.add_argument("--order", type=int, default=None, help="subspace model order (default: automatic)")
    p.add_argument("--solver", choices=("gauss-newton", "ipopt"), default="gauss-newton",
                   help="nonlinear least-squares solver (default: gauss-newton)")
    p.add_argument("--max-iter", type=int, default=100, help="iteration limit of each fit (default 100)")
    p.add_argument("--rigid-outputs", choices=("unit", "fixed", "free"), default="unit",
                   help="rigid output columns: unit vectors (default), as converted, or fitted")
    p.add_argument("--quiet", "--no-progress", dest="no_progress", action="store_true",
                   help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..data import load_dataset
    from ..fit import FitSettings, FitWarning, StructureOptions, fit_dataset, fit_summary, frf_errors, save_fitted_model

    t0 = time.perf_counter()
    ds = load_dataset(args.data)
    settings = FitSettings(method=args.solver, max_iter=args.max_iter)
    options = StructureOptions(rigid_outputs=args.rigid_outputs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FitWarning)
        out = fit_dataset(ds, order=args.order, options=options, settings=settings,
                          progress=not args.no_progress and not args.json)
    res = out.result
    errors = {"start": frf_errors(res.start, out.frf, ds.fs)}
    if len(res.history) > 1:
        errors["subspace_fit"] = frf_errors(res.history[0], out.frf, ds.fs)
    errors["refined"] = frf_errors(res.model, out.frf, ds.fs)
    meta = {"source": str(args.data), "order": int(out.identified.order), "frf_errors": errors}
    save_fitted_model(args.out, res, metadata=meta)
    if args.plots:
        _plots(Path(args.plots), res, out.frf)
    seconds = dict(out.timings, wall=time.perf_counter() - t0)
    for w in caught:
        print(f"workbench fit: warning: {w.message}", file=sys.stderr)
    if args.json:
        summary = fit_summary(res)
        summary.update(order=int(out.identified.order), frf_errors=errors, seconds=seconds, out=str(args.out))
        print(json.dumps(summary, indent=2))
    else:
        for row in res.parameter_table():
            print(f"{row['mode']}: {row['frequency_hz']:.3f} +- {row['frequency_hz_std']:.2g} Hz, "
                  f"zeta {row['damping_ratio']:.5f} +- {row['damping_ratio_std']:.2g}")
        status = "converged" if res.converged else "NOT CONVERGED"
        print(f"fit {status}; FRF error (median, 20 Hz-3 kHz) {errors['refined']['band_20hz_3khz']:.2e}; "
              f"{seconds['wall']:.1f} s; wrote {args.out}")
    return 0 if res.converged else 1


def _plots(out_dir: Path, res, frf) -> None:
    from ..plots import save_figure
    from ..sections import fit_figures

    for name, fig in fit_figures(res, frf, titles=False).items():
        save_figure(fig, out_dir / name)
