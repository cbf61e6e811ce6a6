"""``workbench identify DATA --out MODEL.npz``: closed-loop subspace identification (ORT)."""

from __future__ import annotations

import argparse
import sys

from ..io import dumps_json, jsonable
from ._data_options import HelpFormatter, add_data_arguments, data_notes, exit_codes_epilog, load


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "identify",
        epilog=exit_codes_epilog((0, 2)), formatter_class=HelpFormatter,
        help="identify a discrete state-space model from closed- or open-loop data (orthogonal decomposition)",
        description=(
            "Project u and y onto the exogenous excitation r (period average for periodic r, "
            "least-squares projection on the past of r otherwise), then run a deterministic "
            "subspace step (N4SID, MOESP or CVA weighting). Writes a workbench.model/1 file with "
            "the discrete model (dt = 1/fs)."
        ),
    )
    add_data_arguments(p)
    p.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write")
    p.add_argument("--order", type=int, default=None, metavar="N",
                   help="model order (default: automatic: for a non-periodic record the order whose estimate "
                        "simulates held-out parts of the record best, else from the singular values; at most what "
                        "the data support; the evidence is in the notes and --json)")
    p.add_argument("--weighting", choices=("n4sid", "moesp", "cva"), default="moesp",
                   help="subspace weighting (default moesp)")
    p.add_argument("--horizon", type=int, default=None, metavar="I",
                   help="block rows of past and future (default max(8, ceil(96 / outputs)), "
                        "fewer when the record is too short)")
    p.add_argument("--method", choices=("auto", "periodic", "projection", "raw"), default="auto",
                   help="projection onto r (default auto: periodic when r is periodic, raw when r is u, "
                        "i.e. open-loop data, else projection)")
    p.add_argument("--rigid-tol-hz", type=float, default=None, dest="rigid_tol_hz", metavar="HZ",
                   help="poles below this |s|/2pi are rigid-body modes (default: from the data, between the "
                        "poles near zero and the lowest lightly damped resonance above the lowest excited line, at "
                        "most 5 x that line, at least min(0.5 Hz, 5e-5 fs); the note says which); recorded in the "
                        "model file for 'modal' and 'fit'")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object: order, order_auto, singular_values, seconds, rigid_tol_hz, fs, "
                        "method, notes, modes, fit_percent (simulation VAF per output, on the data identified from), "
                        "order_selection (the automatic order's criterion per candidate order, or null)")
    p.add_argument("--plots", metavar="DIR", default=None, help="write singular_values.png and poles.png to DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..identify import identify_ort
    from ..modelfile import save_model

    data = load(args)
    res = identify_ort(data, args.order, weighting=args.weighting, horizon=args.horizon, method=args.method,
                       rigid_tol_hz=args.rigid_tol_hz, progress=not (args.quiet or args.json))
    modes = res.modes()
    meta = {
        "kind": "identified (ORT)", "dataset": args.data[0] if len(args.data) == 1 else list(args.data),
        "order": res.order, "order_auto": res.order_auto,
        "horizon": res.horizon, "weighting": res.weighting, "method": res.method, "seconds": res.seconds,
        "fit_percent": res.fit_percent.tolist(), "modes": modes, "rigid_tol_hz": res.rigid_tol_hz,
        "diagnostics": res.diagnostics,
    }
    from ..frf import excited_band_hz

    band = excited_band_hz(data)
    meta["excited_hz"] = list(band) if band else None
    notes = data_notes(data) + list(res.diagnostics.get("notes", [])) + [res.rigid_tol_reason]
    meta["notes"] = notes
    save_model(args.out, res.model, extras={"singular_values": res.singular_values}, metadata=jsonable(meta),
               fs=data.fs)
    if args.plots:
        from pathlib import Path

        from ..plots import save_figure
        from ..plots.identify import poles, singular_values

        out = Path(args.plots)
        for name, fig in (("singular_values.png", singular_values(res)), ("poles.png", poles(res))):
            save_figure(fig, out / name)
    if args.json:
        print(dumps_json({"order": res.order, "order_auto": res.order_auto,
                          "singular_values": res.singular_values.tolist(),
                          "seconds": res.seconds, "rigid_tol_hz": res.rigid_tol_hz, "fs": data.fs,
                          "method": res.method, "notes": notes, "modes": modes,
                          "fit_percent": res.fit_percent.tolist(),
                          "order_selection": res.diagnostics.get("order_selection")}))
    else:
        flex = [m for m in modes if m["kind"] == "flexible"]
        n_rigid = sum(m["kind"] == "rigid" for m in modes)
        print(f"order {res.order} ({res.weighting}, {res.method}), {res.seconds:.2f} s -> {args.out}", file=sys.stderr)
        for note in notes:
            print(f"  note: {note}", file=sys.stderr)
        print(f"  rigid {n_rigid} (poles within {res.rigid_tol_hz:.3g} Hz)", file=sys.stderr)
        for m in flex:
            print(f"  flexible {m['frequency_hz']:.2f} Hz  zeta {m['damping_ratio']:.4f}", file=sys.stderr)
    if args.json and res.diagnostics.get("fit_warning"):  # on stderr too: stdout holds the JSON
        print(f"workbench identify: {res.diagnostics['fit_warning']}", file=sys.stderr)
    return 0
