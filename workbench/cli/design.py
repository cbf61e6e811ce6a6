"""``workbench design DESIGN --model MODEL.npz --out CONTROLLER.npz``: run a design.

``DESIGN`` is a built-in design (``baseline``, ``classical``, ``pole_placement``, ``mpc_modal``:
:mod:`workbench.designs`) or
the path of a design script (``designs/*.py``). ``--list-targets`` prints every target the
design takes with its unit, default and meaning.
"""

from __future__ import annotations

import argparse
import json
import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "design",
        help="design a controller (a built-in design or a design script) from a model file",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Load the design DESIGN (a built-in name: baseline, classical, pole_placement, mpc_modal; or a "
            "design script by path, e.g. designs/pole_placement.py), call its design(model, **targets) with the model "
            "from --model (a fitted model file written by 'workbench fit', or 'paper' for the paper's "
            "stage) and write the controller (workbench.controller/1, see docs/controller.md) with the "
            "targets it was made for (checked by 'workbench validate --check'). The controller runs at "
            "the model file's sample rate (its 'fs') unless --target fs=... is given.\n\n"
            "Targets of the built-in designs (workbench design DESIGN --list-targets for all of them, "
            "with their defaults, which are workbench.specification's):\n"
            "  crossover_hz       Hz  lowest per-axis crossover; default: the highest meeting the others\n"
            "  s_max_db           dB  ||S||inf limit\n"
            "  flexible_damping   1   least damping of the closed-loop poles at the flexible modes\n"
            "  robust_damping     1   the same at every variant (shifted modes, delay, payload)\n"
            "  fs                 Hz  controller rate (default: the model file's, else 10000)"
        ),
    )
    p.add_argument("script", metavar="DESIGN",
                   help="built-in design (baseline, classical, pole_placement, mpc_modal) or design script, "
                        "e.g. designs/pole_placement.py")
    p.add_argument("--model", help="fitted model file (.npz) or 'paper'")
    p.add_argument("--out", help="controller file to write (.npz)")
    p.add_argument("--target", action="append", default=[], metavar="KEY=VALUE",
                   help="design target passed to design() (repeatable; values parsed as JSON), "
                        "e.g. --target crossover_hz=150 --target 'rigid_poles=[[150,0.8],...]'")
    p.add_argument("--list-targets", action="store_true",
                   help="list the design's targets (unit, default, meaning) and exit")
    p.add_argument("--json", action="store_true", help="print a JSON summary of the designed controller")
    p.add_argument("--check", action="store_true",
                   help="exit 1 when the design model misses a target of the stored specification (the "
                        "controller is written anyway)")
    p.set_defaults(func=run)


def target_table(module) -> list[tuple[str, str, str, str]]:
    """``(name, unit, default, meaning)`` of every target ``module`` documents (a derived
    design's own defaults first, then the explicit pattern's)."""
    rows = []
    help_table = getattr(module, "TARGET_HELP", None)
    if help_table is None and hasattr(module, "TARGETS") and hasattr(module, "PATTERN"):
        from ..controllers.pole_placement import TARGET_HELP as help_table
    derived = getattr(module, "DERIVED_DEFAULTS", {})
    for table in (getattr(module, "SPECIFICATION", None), help_table):
        for name, (unit, default, meaning) in (table or {}).items():
            if name in {r[0] for r in rows}:
                continue
            if name in derived:
                default = f"{derived[name]} (explicit pattern: {default})"
            rows.append((name, unit, default, meaning))
    return rows


def run(args: argparse.Namespace) -> int:
    import warnings

    from ..controllers.pole_placement import DesignWarning
    from ..controllers.scripts import load_design_model_file, model_rate, parse_targets, run_design, write_design
    from ..designs import load_design
    from ..errors import ConfigError

    module = load_design(args.script)
    if args.list_targets:
        rows = target_table(module)
        if not rows:
            import inspect

            print(f"{args.script}: no target list; design{inspect.signature(module.design)}")
            return 0
        w = max(len(r[0]) for r in rows)
        wu = max(len(r[1]) for r in rows) + 2
        print(f"targets of {args.script} (--target KEY=VALUE; with bandwidth_hz or rigid_poles the pole pattern "
              "is explicit and the pattern fields take their explicit defaults):")
        for name, unit, default, meaning in rows:
            print(f"  {name:<{w}}  {'[' + unit + ']':<{wu}}  {meaning}; default {default}")
        return 0
    for opt in ("model", "out"):
        if not getattr(args, opt):
            raise ConfigError(f"--{opt}: expected a value (required unless --list-targets), got nothing")
    model, meta = load_design_model_file(args.model)
    targets = parse_targets(args.target)
    rate = model_rate(meta)
    if "fs" not in targets and rate:
        targets["fs"] = rate
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DesignWarning)
        out = run_design(module, model, targets)
    for w in caught:
        print(f"workbench design: warning: {w.message}", file=sys.stderr)
    K = out["controller"]
    spec = out.get("specification")
    verdicts = tuple(out.get("verdicts") or ())
    write_design(args.out, K, model, script=args.script, model_spec=args.model, targets=out.get("targets", targets),
                 specification=spec, predicted=out.get("predicted"), verdicts=verdicts)
    summary = dict(name=K.name, n_states=K.n_states, dt=K.dt, fs=1 / K.dt, inputs=list(K.input_names),
                   outputs=list(K.output_names), out=str(args.out), script=str(args.script), model=str(args.model),
                   specification=spec.to_dict() if hasattr(spec, "to_dict") else spec,
                   targets=[v.to_dict() for v in verdicts],
                   targets_met=all(v.met is not False for v in verdicts),
                   warnings=[str(w.message) for w in caught])
    search = out.get("search")
    if search is not None:
        summary["search"] = dict(evaluations=search.n_evaluations, seconds=round(search.elapsed_s, 2),
                                 feasible=search.feasible)
    pred = out.get("predicted") or {}
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print(f"{K.name}: {K.n_states} states at {1 / K.dt:g} Hz; wrote {args.out}")
        if pred:
            xo = [v for v in pred.get("crossover_hz", {}).values() if v is not None]
            print(f"  on the design model: crossover >= {min(xo):.1f} Hz, ||S||inf {pred.get('S_peak_db'):.2f} dB"
                  if xo else f"  on the design model: ||S||inf {pred.get('S_peak_db'):.2f} dB")
        for v in verdicts:
            print(f"  {v}")
    if args.check and not summary["targets_met"]:
        return 1
    return 0
