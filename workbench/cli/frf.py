"""``workbench frf DATA --out FRF.npz``: the nonparametric FRF of a dataset, written to a file.

The method follows the data (:func:`workbench.frf_methods.choose_frf_method`) unless
``--method`` names one; the output format follows ``--out``'s suffix (``.npz``, ``.mat``,
``.csv``, ``.uff``; :mod:`workbench.frf_files`).
"""

from __future__ import annotations

import argparse

from ..io import dumps_json
from ._data_options import add_data_arguments, load


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "frf",
        help="nonparametric FRF of a dataset (periodic, local polynomial, robust BLA) to an FRF file",
        description=(
            "Estimate the plant's frequency response from DATA: periodic averaging (exactly periodic r, "
            "enough periods), the local polynomial method (non-periodic records, few periods with a "
            "transient; in closed loop the three-point estimate G_yr G_ur^-1) or the robust best linear "
            "approximation (several realizations: noise and nonlinear distortion variances per line). "
            "The method is chosen from the data unless --method is given, and said in a note. Writes "
            "workbench.frf/1 (.npz, everything the fit and the gap workflow use), or .mat / .csv / .uff."
        ),
    )
    add_data_arguments(p)
    p.add_argument("--out", required=True, help="output FRF file (.npz, .mat, .csv or .uff)")
    p.add_argument("--method", choices=("auto", "periodic", "lpm", "robust-bla"), default="auto",
                   help="estimator (default: chosen from the data)")
    p.add_argument("--degree", type=int, default=None, help="LPM: degree of the local polynomials (default 2)")
    p.add_argument("--dof", type=int, default=None,
                   help="LPM: noise degrees of freedom per window (default l + m + 4; sets the window width)")
    p.add_argument("--json", action="store_true", help="print the method, notes, lines and band as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..errors import ConfigError
    from ..frf_files import save_frf
    from ..frf_methods import choose_frf_method, estimate_frf_auto

    ds = load(args)
    method = args.method if args.method != "auto" else choose_frf_method(ds)[0]
    options = {k: getattr(args, k) for k in ("degree", "dof") if getattr(args, k) is not None}
    if options and method != "lpm":
        raise ConfigError(f"--{next(iter(options))}: expected only with the lpm method, got method {method}")
    frf = estimate_frf_auto(ds, args.method, **options)
    save_frf(args.out, frf, metadata={"source": [str(d) for d in args.data]})
    summary = {"method": frf.method, "notes": list(frf.notes), "n_lines": int(frf.f_hz.size),
               "band_hz": [float(frf.f_hz[0]), float(frf.f_hz[-1])], "noise_dof": int(frf.noise_dof),
               "outputs": list(frf.output_names), "inputs": list(frf.input_names), "out": str(args.out)}
    if frf.var_nonlinear is not None:
        summary["median_var_noise"] = float(np.median(frf.var_noise))
        summary["median_var_nonlinear"] = float(np.median(frf.var_nonlinear))
    low = frf.low_snr_bands_hz()
    summary["low_snr_bands_hz"] = [list(b) for b in low]
    if args.json:
        print(dumps_json(summary, indent=2))
    else:
        for note in frf.notes:
            print(f"note: {note}")
        print(f"{frf.method}: {frf.f_hz.size} lines, {frf.f_hz[0]:.4g}-{frf.f_hz[-1]:.4g} Hz, "
              f"{len(frf.output_names)} x {len(frf.input_names)}, noise degrees of freedom {frf.noise_dof}; "
              f"wrote {args.out}")
        if frf.var_nonlinear is not None:
            print(f"  median variance: noise {summary['median_var_noise']:.3g}, nonlinear distortion "
                  f"{summary['median_var_nonlinear']:.3g}")
        if low:
            print("  u's SNR below 3 (G not the plant's there): "
                  + ", ".join(f"{a:.4g}-{b:.4g} Hz" for a, b in low))
    return 0
