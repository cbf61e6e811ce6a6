"""``workbench gap DATA``: where the simulation and the measurement disagree, which effect is
missing, and the model with it added (:func:`workbench.gap.find_gap`, ``docs/gap.md``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..io import dumps_json, jsonable
from ._data_options import HelpFormatter, add_data_arguments, exit_codes_epilog, load


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "gap",
        epilog=exit_codes_epilog((0, 2)), formatter_class=HelpFormatter,
        help="find the effect the model misses in a dataset, name it, add it and show the gap shrink",
        description=(
            "Compare a nominal model (default: the simulation's, the paper's stage without effects) with "
            "periodic measured data: residuals normalised by the consistent (SML) noise model, per line, band "
            "and channel; candidate effects (time_delay, actuator_lag, gain_error, sensor_crosstalk, mode_shift, "
            "parasitic_stiffness, extra_mode; friction and force_ripple from the detection lines and the time "
            "domain; quantization from the sample values) each fitted with only its own parameters free and "
            "tested by a likelihood ratio; the winner is added and the search repeats until none is "
            "significant. See docs/gap.md."
        ),
    )
    add_data_arguments(p)
    p.add_argument("--model", metavar="MODEL.npz",
                   help="nominal modal model (a fitted-model file of 'workbench fit'; default: the paper's stage)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--out", metavar="AUGMENTED.npz", help="write the augmented model (workbench.model/1)")
    p.add_argument("--plots", metavar="DIR", help="write the residual and candidate figures (PNG) to DIR")
    p.add_argument("--alpha", type=float, default=0.001, help="significance level per round (default 0.001)")
    p.add_argument("--max-effects", type=int, default=3, dest="max_effects", help="effects found at most (default 3)")
    p.add_argument("--effects", default=None, metavar="NAME,...", help="candidate effects tried (default: all)")
    p.add_argument("--compare", metavar="HIGH", default=None,
                   help="the same experiment at a higher excitation level: compare the best linear approximations "
                        "of DATA (the low level) and HIGH; one that moves with the level names nonlinear_stiffness "
                        "(hardening or softening, the shift per level), saturation or dead_zone")
    p.set_defaults(func=run)


def _nominal(path):
    from ..errors import ConfigError
    from ..fit.files import load_model
    from ..models import ModalModel

    model = load_model(path)
    if not isinstance(model, ModalModel):
        raise ConfigError(f"--model: expected a modal model file (from 'workbench fit'), got a "
                          f"{type(model).__name__} in {path}")
    return model


def gap_data(args: argparse.Namespace):
    """``(data, fs)`` for :func:`find_gap`: a periodic dataset as it is; an FRF file, or a dataset
    the periodic FRF cannot take (non-periodic, too few periods), as its FRF
    (:func:`workbench.frf_methods.estimate_frf_auto`, a note on stderr)."""
    from ..errors import DatasetError
    from ..frf_methods import choose_frf_method, estimate_frf_auto
    from .fit import frf_argument

    frf = frf_argument(args)
    if frf is None:
        ds = load(args)
        method, why = choose_frf_method(ds)
        n_tr = min(int(ds.metadata.get("transient_periods", 1)), max(ds.n_periods - 1, 0))
        steady = ds.n_periods - n_tr
        if method == "periodic" or (method == "robust-bla" and steady >= 2
                                    and ds.n_experiments * (steady - 1) >= ds.n_outputs + 2):
            # several realizations of two or more steady periods each: the periodic lines hold them all
            # (the realizations' spread is what the level comparison weights by)
            return ds, ds.fs
        print(f"workbench gap: note: {why}; the time-domain checks of the nonlinear effects need periodic data",
              file=sys.stderr)
        frf = estimate_frf_auto(ds)
    if frf.Y_lines is None or frf.noise_cov is None or not frf.noise_dof:
        raise DatasetError(f"DATA: expected an FRF with its line spectra and noise covariance (a workbench.frf/1 "
                           f"file of 'workbench frf'), got a {frf.method} FRF without them; estimate it from the "
                           "time record with 'workbench frf'")
    return frf, frf.fs


def run(args: argparse.Namespace) -> int:
    from ..fit.files import save_model
    from ..gap import GapSettings, find_gap

    data, fs = gap_data(args)
    model = _nominal(args.model) if args.model else None
    kw = {}
    if args.effects:
        kw["effects"] = tuple(e.strip() for e in args.effects.split(",") if e.strip())
    settings = GapSettings(alpha=args.alpha, max_effects=args.max_effects, **kw)
    res = find_gap(data, model, settings=settings, progress=sys.stderr.isatty() and not args.json)
    levels = None
    if args.compare:
        from ..gap import compare_levels

        high, fs_high = gap_data(argparse.Namespace(**{**vars(args), "data": [args.compare]}))
        if abs(fs_high - fs) > 1e-9 * fs:
            from ..errors import DatasetError

            raise DatasetError(f"--compare: expected the sample rate of DATA ({fs} Hz), got {fs_high} Hz")
        levels = compare_levels(data, high, model, found=tuple(f.effect for f in res.findings), alpha=args.alpha)
    if args.out:
        meta = {"kind": "gap-augmented model", "effects": [f.as_dict() for f in res.findings],
                "explained": res.explained, "check": None if res.check is None else res.check.as_dict(),
                "nominal": args.model or "paper stage", "data": [str(p) for p in args.data]}
        nl = [f for f in res.findings if f.name in ("friction", "force_ripple", "quantization")]
        if nl:
            meta["nonlinear"] = [{"effect": f.name, "stage_effect": f.effect.to_text(), "parameters": f.parameters}
                                 for f in nl]
        if levels is not None:
            meta["levels"] = levels.as_dict()
        save_model(args.out, res.augmented_modal() or res.augmented_model(), metadata=jsonable(meta), fs=fs)
    if args.plots:
        from ..plots import save_figure
        from ..sections import gap_figures

        out = Path(args.plots)
        out.mkdir(parents=True, exist_ok=True)
        for name, fig in gap_figures(res).items():
            save_figure(fig, out / f"{name}.png")
    if args.json:
        out_json = res.as_dict()
        if levels is not None:
            out_json["levels"] = levels.as_dict()
            out_json["level_effect"] = levels.effect
        print(dumps_json(out_json, indent=2))
    else:
        b, a = res.gap_before, res.gap_after
        print(f"effect: {res.effect}  (found: {', '.join(res.effects) or 'none'}); normalised residual "
              f"{b['normalised_residual']:.4g} -> {a['normalised_residual']:.4g}, FRF error {b['frf_error']:.3g} -> "
              f"{a['frf_error']:.3g}  [{res.seconds:.1f} s]")
        print(f"explained: {res.explained}")
        for f in res.findings:
            print(f"  {f.name}: {f.effect.to_text()}")
        for n in res.notes:
            print(f"  note: {n}")
        if levels is not None:
            p = levels.parameters
            what = ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in p.items())
            print(f"level comparison (rms ratio {levels.levels['ratio']:.3g}): {levels.effect}" + (f"  ({what})" if p
                                                                                                 else ""))
            for n in levels.notes:
                print(f"  note: {n}")
    return 0
