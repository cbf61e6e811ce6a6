"""``workbench design DESIGN --model MODEL.npz --out CONTROLLER.npz``: run a design.

``DESIGN`` is a built-in design (``baseline``, ``pole_placement``: :mod:`workbench.designs`) or
the path of a design script (``designs/*.py``).
"""

from __future__ import annotations

import argparse
import json


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "design",
        help="design a controller (a built-in design or a design script) from a model file",
        description=(
            "Load the design DESIGN (a built-in name: baseline, pole_placement; or a design script "
            "by path, e.g. designs/pole_placement.py), call its design(model, **targets) with the model "
            "from --model (a fitted model file written by 'workbench fit', or 'paper' for the paper's "
            "stage) and write the controller (workbench.controller/1, see docs/controller.md)."
        ),
    )
    p.add_argument("script", metavar="DESIGN",
                   help="built-in design (baseline, pole_placement) or design script, e.g. designs/pole_placement.py")
    p.add_argument("--model", required=True, help="fitted model file (.npz) or 'paper'")
    p.add_argument("--out", required=True, help="controller file to write (.npz)")
    p.add_argument("--target", action="append", default=[], metavar="KEY=VALUE",
                   help="design target passed to design() (repeatable; values parsed as JSON), "
                        "e.g. --target bandwidth_hz=200")
    p.add_argument("--json", action="store_true", help="print a JSON summary of the designed controller")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..controllers.scripts import load_design_model, parse_targets, write_design
    from ..designs import load_design
    from ..errors import ControllerError

    module = load_design(args.script)
    model = load_design_model(args.model)
    targets = parse_targets(args.target)
    try:
        K = module.design(model, **targets)
    except TypeError as exc:
        raise ControllerError(f"--target: the design's design() rejected the targets {sorted(targets)} "
                              f"({exc})") from exc
    write_design(args.out, K, model, script=args.script, model_spec=args.model, targets=targets)
    summary = dict(name=K.name, n_states=K.n_states, dt=K.dt, inputs=list(K.input_names),
                   outputs=list(K.output_names), out=str(args.out), script=str(args.script), model=str(args.model))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"{K.name}: {K.n_states} states at {1 / K.dt:g} Hz; wrote {args.out}")
    return 0
