"""``workbench fit DATA --out MODEL.npz``: identify, convert to modal form, fit, save
(:func:`workbench.fit.fit_dataset`, the same orchestration as the demo); ``DATA`` may be one
FRF file instead (:func:`workbench.fit.from_frf.fit_frf`)."""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

from ..io import dumps_json, jsonable
from ._data_options import HelpFormatter, add_data_arguments, data_notes, exit_codes_epilog, load


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fit",
        epilog=exit_codes_epilog((0, 1, 2)), formatter_class=HelpFormatter,
        help="fit the modal model (CasADi) to a dataset: identify, modal conversion, two fits",
        description=(
            "Identify a subspace model (ORT) from DATA, convert it to the paper's modal form, fit the "
            "symbolic modal structure to the estimate's response, then refine it on the measured data: "
            "the nonparametric FRF weighted by its inverse variance (--refine frf) or the sample "
            "maximum-likelihood fit on the period means with the joint (y, u) noise covariance "
            "(--refine sml; consistent when u's SNR is low, e.g. under a force disturbance in closed loop). "
            "Either way the fit checks itself: its SML cost against the cost's distribution for a right "
            "model (consistent, cost per degree of freedom, p-value; docs/fit.md). Writes the "
            "continuous-time fitted model (workbench.model/1) with the modal parameters and their "
            "standard deviations as extras. DATA may instead be one FRF file (workbench.frf/1 .npz, .mat, "
            ".csv or .uff; 'workbench frf' or an analyser's): the start is then the subspace estimate of its "
            "noise-free periodic equivalent and the fits run on the FRF (SML with its noise covariance, else "
            "weighted by its variance; without a variance the sigmas are not available)."
        ),
    )
    add_data_arguments(p)
    p.add_argument("--out", required=True, help="output model file (.npz)")
    p.add_argument("--json", action="store_true", help="print modes, rigid_b and fit diagnostics as JSON")
    p.add_argument("--plots", metavar="DIR", help="write the Bode overlay and error figures (PNG) to DIR")
    g = p.add_argument_group("the subspace estimate (identified here unless --from gives one)")
    g.add_argument("--from", dest="estimate", metavar="IDENTIFIED.npz",
                   help="start from this estimate of DATA (the file of 'workbench identify') instead of identifying")
    g.add_argument("--order", type=int, default=None,
                   help="subspace model order (default: automatic, at most what the data support)")
    g.add_argument("--method", choices=("auto", "periodic", "projection", "raw"), default=None,
                   help="projection onto r, as 'workbench identify --method' (default auto)")
    g.add_argument("--horizon", type=int, default=None, metavar="I", help="block rows of past and future")
    g.add_argument("--weighting", choices=("n4sid", "moesp", "cva"), default=None,
                   help="subspace weighting (default moesp)")
    g = p.add_argument_group("the starting model and the structure")
    g.add_argument("--rigid", default=None, metavar="N|none",
                   help="number of rigid-body modes (default: from the data, the estimate's poles within its "
                        "rigid tolerance; 'none' for a plant without rigid modes)")
    g.add_argument("--rigid-tol-hz", type=float, default=None, dest="rigid_tol_hz", metavar="HZ",
                   help="poles below this |s|/2pi are rigid (default: the estimate's tolerance)")
    g.add_argument("--fit-delay", nargs="?", type=float, const=0.0, default=None, dest="fit_delay", metavar="SECONDS",
                   help="fit one input delay common to all inputs (e.g. a computation or amplifier delay), "
                        "starting at SECONDS (default 0; the fit stays within the sample interval that holds it)")
    g.add_argument("--fit-feedthrough", action="store_true", dest="fit_feedthrough",
                   help="fit the feedthrough D (held at zero otherwise: a force-driven plant is strictly proper; "
                        "fitted for acceleration outputs)")
    g.add_argument("--output-kind", choices=("displacement", "velocity", "acceleration"), default=None,
                   dest="output_kind",
                   help="what the outputs measure (default: from the units of the CSV columns, e.g. 'acc1 [m/s^2]', "
                        "else displacement): velocities and accelerations have no rigid mode, accelerations a "
                        "fitted feedthrough")
    g.add_argument("--parasitic-stiffness", nargs="?", const="all", default=None, dest="parasitic",
                   metavar="MODE,...",
                   help="fit a parasitic stiffness and damping on every rigid mode, or on the named ones "
                        "(e.g. a cable slab)")
    p.add_argument("--solver", choices=("gauss-newton", "ipopt"), default="gauss-newton",
                   help="nonlinear least-squares solver (default: gauss-newton)")
    p.add_argument("--max-iter", type=int, default=100, help="iteration limit of each fit (default 100)")
    p.add_argument("--refine", choices=("auto", "sml", "frf"), default="auto",
                   help="refinement: sample maximum likelihood (auto: whenever the data have the periods "
                        "for its noise covariance) or output error on the FRF")
    p.add_argument("--rigid-outputs", choices=("unit", "fixed", "free"), default="unit",
                   help="rigid output columns: unit vectors (default), as converted, or fitted")
    p.add_argument("--quiet", "--no-progress", dest="no_progress", action="store_true",
                   help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import WorkbenchError
    from ..fit import FitSettings, FitWarning, StructureOptions, fit_dataset, fit_summary, frf_errors, save_fitted_model
    from ..fit.dataset import error_bands
    from ..fit.files import modal_std_arrays
    from ..fit.from_frf import fit_frf
    from ..fit.sml import SMLSettings

    t0 = time.perf_counter()
    frf_input = frf_argument(args)
    ds = load(args) if frf_input is None else None
    fs = ds.fs if ds is not None else frf_input.fs
    settings = FitSettings(method=args.solver, max_iter=args.max_iter)
    options = StructureOptions(rigid_outputs=args.rigid_outputs, fit_delay=args.fit_delay is not None,
                               fit_feedthrough=args.fit_feedthrough, parasitic=_parasitic(args.parasitic))
    start_kw = _start_options(args)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FitWarning)
        common = dict(order=args.order, options=options, settings=settings, **start_kw,
                      progress=not args.no_progress and not args.json, refine=args.refine,
                      sml_settings=SMLSettings(max_iter=args.max_iter) if args.refine != "frf" else None)
        try:
            if frf_input is not None:
                out = fit_frf(frf_input, **common)
            else:
                out = fit_dataset(ds, frf=_dataset_frf(ds), output_kind=args.output_kind, **common)
        except WorkbenchError as exc:
            raise _stopped(exc, args, fs) from exc
        res = out.result
        check, check_note = _self_check(res, out.frf, fs)
    bands = error_bands(fs, out.frf.f_hz)  # over the excited band
    errors = {"start": frf_errors(res.start, out.frf, fs, bands=bands)}
    if len(res.history) > 1:
        errors["subspace_fit"] = frf_errors(res.history[0], out.frf, fs, bands=bands)
    errors["refined"] = frf_errors(res.model, out.frf, fs, bands=bands)
    low_snr = out.frf.low_snr_bands_hz() if hasattr(out.frf, "low_snr_bands_hz") else ()
    trusted = _trusted_lines(out.frf)
    if trusted is not None:  # bands without such lines: None
        errors["refined_snr_ok"] = frf_errors(res.model, trusted, fs, bands=bands)
    else:
        errors["refined_snr_ok"] = None
    meta = {"source": args.data[0] if len(args.data) == 1 else list(args.data), "order": int(out.identified.order),
            "frf_errors": errors, "start_notes": list(out.start_notes), "rigid_evidence": out.rigid_evidence,
            "data_notes": data_notes(ds),
            "estimate": args.estimate, "excited_hz": [float(out.frf.f_hz.min()), float(out.frf.f_hz.max())]}
    if check is not None:
        meta["self_check"] = check.as_dict()
    save_fitted_model(args.out, res, metadata=jsonable(meta))
    if args.plots:
        _plots(Path(args.plots), res, out.frf)
    seconds = dict(out.timings, wall=time.perf_counter() - t0)
    for w in caught:
        print(f"workbench fit: warning: {w.message}", file=sys.stderr)
    delay_note = _delay_note(res, fs) if options.fit_delay else ""
    if delay_note:
        print(f"workbench fit: warning: {delay_note}", file=sys.stderr)
    if args.json:
        summary = fit_summary(res)
        summary.update(order=int(out.identified.order), frf_errors=errors, seconds=seconds, out=str(args.out),
                       fs=float(fs), start_notes=list(out.start_notes), rigid_evidence=out.rigid_evidence,
                       identify_notes=_identify_notes(out.identified), delay_note=delay_note or None,
                       data_notes=data_notes(ds),
                       identified={k: getattr(out.identified, k, None) for k in ("order", "horizon", "weighting",
                                                                                "method")})
        summary.update(status=_status(res), iteration_limit=[r.step for r in res.reports if _at_limit(r)],
                       exit_code=0 if res.converged else 1)
        summary.update(consistent=None if check is None else bool(check.consistent),
                       cost_per_dof=None if check is None else float(check.cost_per_dof),
                       p_value=None if check is None else float(check.p_value),
                       self_check=None if check is None else check.as_dict(),
                       low_snr_bands_hz=[list(b) for b in low_snr])
        if check_note:
            summary["self_check_note"] = check_note
        print(dumps_json(summary, indent=2))
    else:
        for note in data_notes(ds):
            print(f"data: {note}")
        for note in _identify_notes(out.identified) + list(out.start_notes):
            print(f"start: {note}")
        b_std = modal_std_arrays(res)["b"]
        for row in res.parameter_table():
            if row["kind"] == "viscous":
                i = res.model.mode_names.index(row["mode"])
                b, sb = res.model.b[i], b_std[i]
                inertia = (f", b {b[0]:.5g} +- {sb[0]:.2g} (1/b {1 / b[0]:.5g} +- {sb[0] / b[0] ** 2:.2g}: the mass "
                           f"for a unit output column)" if b.size == 1 and b[0] != 0 else "")
                print(f"{row['mode']}: rigid with viscous damping, real pole at {row['frequency_hz']:.4g} +- "
                      f"{row['frequency_hz_std']:.2g} Hz{inertia}")
                continue
            print(f"{row['mode']}: {row['frequency_hz']:.3f} +- {row['frequency_hz_std']:.2g} Hz, "
                  f"zeta {row['damping_ratio']:.5f} +- {row['damping_ratio_std']:.2g}")
        labels = {k: b["label"] for k, b in bands.items()}
        # relative errors only where G_hat is the plant's response (u's SNR >= 3), when known
        shown, where = ((errors["refined_snr_ok"], "lines with u SNR >= 3") if errors.get("refined_snr_ok")
                        else (errors["refined"], "all lines"))
        parts = [f"{labels[k]} {v:.2e}" for k, v in shown.items() if v is not None]
        if parts:
            print(f"FRF error against the measured FRF (median, {where}): " + ", ".join(parts))
        status = {"converged": "converged", "iteration_limit": "NOT CONVERGED (stopped at its iteration limit "
                  f"--max-iter {args.max_iter})"}.get(_status(res), "NOT CONVERGED")
        if check is not None:
            quality = (f"self-check {check.summary()}; normalised residual {check.normalised_residual:.3g} "
                       "(1 expected)")
        else:
            quality = f"self-check unavailable ({check_note})"
        print(f"fit {status}; {quality}; {seconds['wall']:.1f} s; wrote {args.out}")
    return 0 if res.converged else 1


#: Solver statuses of a fit that stopped at its iteration limit (Gauss-Newton, SML trust region, IPOPT).
ITERATION_LIMIT = ("max_iter", "Maximum_Iterations_Exceeded")


def _at_limit(report) -> bool:
    return not report.converged and report.status in ITERATION_LIMIT


def _status(res) -> str:
    """``converged``, ``iteration_limit`` (a fit stopped at ``--max-iter``) or ``not_converged``."""
    if res.converged:
        return "converged"
    return "iteration_limit" if any(_at_limit(r) for r in res.reports) else "not_converged"


def _stopped(exc, args: argparse.Namespace, fs: float):
    """The error of a fit that stopped at a step, saying which; the identified model is kept
    (beside ``--out``, as ``NAME.identified.npz``) when the identification was done."""
    step = getattr(exc, "step", None)
    if step is None:
        return exc
    kept = ""
    identified = getattr(exc, "partial", {}).get("identified")
    if identified is not None and args.estimate is None and hasattr(identified, "model"):
        from ..modelfile import save_model

        path = Path(args.out).with_suffix(".identified.npz")
        meta = {"kind": "identified (ORT)", "order": int(identified.order), "rigid_tol_hz": identified.rigid_tol_hz,
                "method": identified.method, "weighting": identified.weighting, "notes": list(identified.notes),
                "dataset": args.data[0] if len(args.data) == 1 else list(args.data)}
        save_model(path, identified.model, extras={"singular_values": identified.singular_values},
                   metadata=jsonable(meta), fs=fs)
        kept = f"; the identified model (order {identified.order}) is kept in {path} (fit from it with --from {path})"
    return type(exc)(f"step '{step}' stopped: {exc}{kept}")


def _dataset_frf(ds):
    """The FRF the fit refines on when periodic averaging cannot give one (a non-periodic record, r
    not exactly periodic, fewer than two periods after the transient):
    :func:`workbench.frf_methods.estimate_frf_auto`, with its note on stderr; None (the periodic
    FRF of :func:`workbench.fit.fit_dataset`) otherwise
    (:func:`~workbench.frf_methods.choose_frf_method` with ``for_fit=True``)."""
    from ..frf_methods import choose_frf_method, estimate_frf_auto

    method, why = choose_frf_method(ds, for_fit=True)
    if method == "periodic":
        return None
    print(f"workbench fit: note: {why}", file=sys.stderr)
    return estimate_frf_auto(ds)


def frf_argument(args: argparse.Namespace):
    """The FRF of ``DATA`` when it is one FRF file (:func:`workbench.frf_files.is_frf_file`), else None.

    ``--fs`` sets (or overrides) its sample rate; the other CSV options do not apply to it.
    """
    from ..errors import DatasetError
    from ..frf_files import is_frf_file, load_frf

    paths = list(args.data)
    if len(paths) != 1 or not is_frf_file(paths[0]):
        if any(is_frf_file(p) for p in paths):
            raise DatasetError(f"DATA: expected one FRF file or dataset files, got {paths}")
        return None
    given = [k for k in ("period", "inputs", "outputs", "references", "r_entry") if getattr(args, k, None)]
    if given or getattr(args, "open_loop", False):
        name = given[0] if given else "open_loop"
        raise DatasetError(f"--{name.replace('_', '-')}: applies to dataset CSV files, not to the FRF file "
                           f"{paths[0]}")
    return load_frf(paths[0], fs=args.fs)


def _parasitic(text):
    """``--parasitic-stiffness``: None (off), "all" (every rigid mode) or mode names."""
    if text is None:
        return False
    if text.strip().lower() == "all":
        return True
    return tuple(t.strip() for t in text.split(",") if t.strip())


def _start_options(args: argparse.Namespace) -> dict:
    """``fit_dataset``'s keywords for the estimate and the start (``--from``, ``--rigid``, ...)."""
    from ..errors import ConfigError

    kw: dict = {"rigid": args.rigid, "rigid_tol_hz": args.rigid_tol_hz}
    if args.fit_delay:
        kw["start_delay"] = args.fit_delay
    ident = {k: getattr(args, k) for k in ("method", "horizon", "weighting") if getattr(args, k) is not None}
    if args.estimate is not None:
        from ..identify import load_identified

        given = [f"--{k}" for k in ident] + (["--order"] if args.order is not None else [])
        if given:
            raise ConfigError(f"{given[0]}: expected no identification option with --from {args.estimate} (the "
                              f"estimate is made already), got {given}")
        kw["identified"] = load_identified(args.estimate)
    elif ident:
        kw["identify_options"] = ident
    return kw


def _delay_note(res, fs: float) -> str:
    """A fitted delay at an end of its sample interval: the start was in the wrong interval."""
    import numpy as np

    tau = float(np.mean(res.model.input_delay)) * fs
    start = float(np.mean(res.start.input_delay)) * fs
    lo = np.floor(start + 1e-9)
    if min(abs(tau - lo), abs(tau - lo - 1)) > 1e-3 or (abs(tau) <= 1e-3 and lo == 0 and start <= 1e-3):
        return ""
    return (f"the fitted input delay {tau:.4g} samples is at an end of the sample interval [{lo:g}, {lo + 1:g}] the "
            f"fit may search from its start; start it nearer the delay, e.g. --fit-delay {(tau + 0.5) / fs:.3g} "
            f"(seconds) if it is longer")


def _identify_notes(identified) -> list[str]:
    """What the identification decided on its own (horizon, order cap), for the printed notes."""
    return list((getattr(identified, "diagnostics", None) or {}).get("notes", []))


def _self_check(res, frf, fs):
    """The fit's self-check (its own after an SML refinement), or None and why not."""
    from ..errors import FitError
    from ..fit.sml import check_fit

    if getattr(res, "check", None) is not None:  # an SML refinement (which has warned already)
        return res.check, ""
    try:
        return check_fit(res, frf, fs=fs, warn=True), ""
    except FitError as exc:
        return None, str(exc)


def _trusted_lines(frf):
    """The FRF restricted to lines where u's SNR makes ``Y U^-1`` meaningful (None if none)."""
    import types

    import numpy as np

    snr = getattr(frf, "u_snr", None)
    if snr is None:
        return frf
    from ..frf import U_SNR_MIN

    keep = np.asarray(snr) >= U_SNR_MIN
    if not np.any(keep):
        return None
    return types.SimpleNamespace(f_hz=np.asarray(frf.f_hz)[keep], G=np.asarray(frf.G)[keep], fs=frf.fs)


def _plots(out_dir: Path, res, frf) -> None:
    from ..plots import save_figure
    from ..sections import fit_figures

    for name, fig in fit_figures(res, frf, titles=False).items():
        save_figure(fig, out_dir / name)
