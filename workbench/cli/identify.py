"""``workbench identify DATA --out MODEL.npz``: closed-loop subspace identification (ORT)."""

from __future__ import annotations

import argparse
import json
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "identify",
        help="identify a discrete state-space model from closed-loop data (orthogonal decomposition)",
        description=(
            "Project u and y onto the exogenous excitation r (period average for periodic r, "
            "least-squares projection on the past of r otherwise), then run a deterministic "
            "subspace step (N4SID, MOESP or CVA weighting). Writes a workbench.model/1 file with "
            "the discrete model (dt = 1/fs)."
        ),
    )
    p.add_argument("data", metavar="DATA", help="dataset file (workbench.dataset/1: .npz, .mat or .csv)")
    p.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write")
    p.add_argument("--order", type=int, default=None, metavar="N", help="model order (default: automatic)")
    p.add_argument("--weighting", choices=("n4sid", "moesp", "cva"), default="moesp",
                   help="subspace weighting (default moesp)")
    p.add_argument("--horizon", type=int, default=None, metavar="I", help="block rows of past and future")
    p.add_argument("--method", choices=("auto", "periodic", "projection", "raw"), default="auto",
                   help="projection onto r (default auto: periodic when r is periodic, raw when r is u, "
                        "i.e. open-loop data, else projection)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object: order, singular_values, seconds, modes")
    p.add_argument("--plots", metavar="DIR", default=None, help="write singular_values.png and poles.png to DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..data import load_dataset
    from ..identify import identify_ort
    from ..modelfile import save_model

    data = load_dataset(args.data)
    res = identify_ort(data, args.order, weighting=args.weighting, horizon=args.horizon, method=args.method,
                       progress=not (args.quiet or args.json))
    modes = res.modes()
    meta = {
        "kind": "identified (ORT)", "dataset": str(args.data), "order": res.order, "order_auto": res.order_auto,
        "horizon": res.horizon, "weighting": res.weighting, "method": res.method, "seconds": res.seconds,
        "fit_percent": res.fit_percent.tolist(), "modes": modes, "rigid_tol_hz": res.rigid_tol_hz,
        "diagnostics": res.diagnostics,
    }
    save_model(args.out, res.model, extras={"singular_values": res.singular_values}, metadata=meta)
    if args.plots:
        from pathlib import Path

        from ..plots import save_figure
        from ..plots.identify import poles, singular_values

        out = Path(args.plots)
        for name, fig in (("singular_values.png", singular_values(res)), ("poles.png", poles(res))):
            save_figure(fig, out / name)
    if args.json:
        print(json.dumps({"order": res.order, "singular_values": res.singular_values.tolist(),
                          "seconds": res.seconds, "rigid_tol_hz": res.rigid_tol_hz, "modes": modes}))
    else:
        flex = [m for m in modes if m["kind"] == "flexible"]
        print(f"order {res.order} ({res.weighting}, {res.method}), {res.seconds:.2f} s -> {args.out}", file=sys.stderr)
        for m in flex:
            print(f"  flexible {m['frequency_hz']:.2f} Hz  zeta {m['damping_ratio']:.4f}", file=sys.stderr)
    return 0
