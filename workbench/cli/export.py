"""``workbench export CONTROLLER.npz --c DIR [--mat FILE.mat]``: the controller for the target.

``--c DIR`` writes ``DIR/PREFIX.h`` and ``DIR/PREFIX.c`` (C99, no allocation, libm only; see
``docs/export.md``), compiled once with the system compiler as a check when one is found;
``--mat FILE`` the MATLAB file (controller, plant, FRFs, the MPC's prediction model).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export", help="export a designed controller to C99 sources and/or a MATLAB .mat file",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Export CONTROLLER.npz (written by 'workbench design') for the real-time target: --c DIR writes "
            "DIR/PREFIX.h and DIR/PREFIX.c (init, reset, step and a float variant; a linear controller in a "
            "block-diagonal realization with its decoupling as a separate stage, saturation and anti-windup; "
            "an MPC with its exact active-set QP solver), --mat FILE writes the discrete state space of the "
            "controller and of the plant, their FRFs and, for an MPC, its prediction model, weights and bounds. "
            "See docs/export.md."),
    )
    p.add_argument("controller", metavar="CONTROLLER.npz", help="controller file (workbench.controller/1)")
    p.add_argument("--c", dest="c_dir", metavar="DIR", help="directory for PREFIX.h and PREFIX.c")
    p.add_argument("--mat", metavar="FILE.mat", help="MATLAB file to write")
    p.add_argument("--prefix", default="controller", help="C prefix of the exported functions (default controller)")
    p.add_argument("--plant", metavar="MODEL.npz",
                   help="plant for --mat: a fitted model file or 'paper' (default: the design model the controller "
                        "file names, or the MPC's own)")
    p.add_argument("--u-max", metavar="VALUE", default=None,
                   help="linear controllers: saturation of the plant inputs, one value or a JSON list (default none)")
    p.add_argument("--antiwindup-hz", type=float, default=100.0,
                   help="linear controllers: back-calculation pole of the integrators while saturated (default 100)")
    p.add_argument("--no-compile", action="store_true", help="do not compile the exported C as a check")
    p.set_defaults(func=run)


def _u_max(text):
    from ..errors import ConfigError

    if text is None:
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        value = text
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, list) and value and all(isinstance(v, (int, float)) for v in value):
        return [float(v) for v in value]
    raise ConfigError(f"--u-max: expected a number or a JSON list of numbers, got {text!r}")


def load_for_export(path):
    """``(controller, metadata)``: the MPC (:func:`~workbench.controllers.mpc.load_mpc`) when the
    file holds one, else the linear controller."""
    from ..controllers.files import SCHEMA, load_controller_file
    from ..controllers.mpc import load_mpc
    from ..errors import ControllerError
    from ..io import load_npz

    K, meta = load_controller_file(path)
    arrays = load_npz(path, schema=SCHEMA, error=ControllerError, what="controller file").arrays
    if "mpc_targets" in arrays:
        K = load_mpc(path)
    return K, meta


def run(args: argparse.Namespace) -> int:
    from ..controllers.mpc import ModalMPC
    from ..controllers.scripts import load_design_model
    from ..errors import ConfigError
    from ..export import export_c
    from ..export.build import compile_check, find_compiler
    from ..export.mat import export_mat

    if not args.c_dir and not args.mat:
        raise ConfigError("--c / --mat: expected at least one output (--c DIR or --mat FILE.mat), got neither")
    K, meta = load_for_export(args.controller)
    if args.c_dir:
        h, c = export_c(K, args.c_dir, prefix=args.prefix, metadata=meta, u_max=_u_max(args.u_max),
                        antiwindup_hz=args.antiwindup_hz)
        print(f"wrote {h} and {c}")
        if not args.no_compile:
            if find_compiler() is None:
                print("no C compiler found: the exported code was not compiled")
            else:
                compile_check(args.c_dir, args.prefix)
                print("compiled with -std=c99 -Wall -Wextra -Werror -pedantic: ok")
    if args.mat:
        spec = args.plant or (None if isinstance(K, ModalMPC) else meta.get("model"))
        plant = None
        if spec:
            if str(spec) != "paper" and not Path(spec).is_file():
                named = "" if args.plant else " (the design model the controller file names; give --plant)"
                raise ConfigError(f"--plant: expected a fitted model file or 'paper', "
                                  f"no such file {str(spec)!r}{named}")
            plant = load_design_model(spec)
        elif not isinstance(K, ModalMPC):
            raise ConfigError("--plant: expected a model file or 'paper' (the controller file names no design model)")
        print(f"wrote {export_mat(args.mat, K, plant)}")
    return 0
