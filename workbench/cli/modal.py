"""``workbench modal MODEL.npz [--json] [--plots DIR]``: the modal analysis of a model file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

from ..io import dumps_json


def _load(path: str):
    """The model, the rigid tolerance and the excited band its producer recorded (``workbench identify``)."""
    from ..modelfile import load_model_file

    model, _, metadata = load_model_file(path)
    tol = (metadata or {}).get("rigid_tol_hz")
    band = (metadata or {}).get("excited_hz")
    low = float(band[0]) if isinstance(band, list) and band and isinstance(band[0], (int, float)) else None
    return model, (float(tol) if isinstance(tol, (int, float)) else None), low, metadata or {}


def run(args: argparse.Namespace) -> int:
    import warnings

    from ..fit.start import viscous_min_hz
    from ..modal import ModalWarning, modal_criteria, modal_dict, modal_table, to_modal

    model, recorded_tol, low_hz, metadata = _load(args.model)
    tol = args.rigid_tol_hz if args.rigid_tol_hz is not None else recorded_tol
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModalWarning)  # reported below instead
        # viscous rigid modes where the identification's lowest excited line resolves their real pole
        conv = to_modal(model, rigid_tol_hz=tol,
                        viscous_min_hz=viscous_min_hz(SimpleNamespace(diagnostics=metadata.get("diagnostics"))))
    crit = modal_criteria(conv.modal, band_hz=tuple(args.band_hz) if args.band_hz else None, low_hz=low_hz)
    if args.json:
        print(dumps_json(modal_dict(conv.modal, crit, conv), indent=2))
    else:
        how = "exact: the model is in the modal class" if conv.exact else "see the warnings"
        print(f"conversion error (largest relative FRF error over {conv.f_hz.min():.3g}-{conv.f_hz.max():.3g} Hz): "
              f"{conv.conversion_error:.3g} ({how}); rigid modes: {conv.modal.integrating().size} "
              f"(poles within {conv.rigid_tol_hz:.3g} Hz"
              + (f", {conv.modal.indices('viscous').size} with viscous damping" if conv.modal.indices("viscous").size
                 else "") + ")\n")
        print(modal_table(conv.modal, crit, conv.complexity))
        for w in conv.warnings:
            print(f"warning: {w}", file=sys.stderr)
    if args.plots:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..plots import save_figure
        from ..plots.modal import mode_superposition, pole_map

        out = Path(args.plots)
        figs = {"modal_superposition.png": mode_superposition(conv.modal, output=args.output),
                "modal_poles.png": pole_map(conv.modal, reference=conv.continuous.poles())}
        for name, fig in figs.items():
            save_figure(fig, out / name)
            plt.close(fig)
            print(f"wrote {out / name}", file=sys.stderr)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "modal",
        help="convert a model to the paper's modal form; controllability/observability per mode",
        description="Convert a state-space model file (continuous or discrete) to the modal model "
                    "(rigid double integrators + companion-form flexible modes), with per-mode "
                    "complexity, Hankel measures, the paper's criteria and the exact PBH test.",
    )
    p.add_argument("model", metavar="MODEL.npz", help="model file (workbench.model/1)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of Markdown tables")
    p.add_argument("--plots", metavar="DIR", help="write modal_superposition.png and modal_poles.png to DIR")
    p.add_argument("--output", default="y", help="DOF of the mode-superposition figure (default y)")
    p.add_argument("--rigid-tol-hz", type=float, default=None, dest="rigid_tol_hz",
                   help="poles below this |s|/2pi (Hz) are rigid (default: the tolerance recorded by "
                        "'workbench identify' in the model file, else 1e-3 x the largest pole)")
    p.add_argument("--band-hz", type=float, nargs=2, default=None, dest="band_hz", metavar=("LO", "HI"),
                   help="band of the per-mode H2 norms in Hz (default: from the lowest excited line the model file "
                        "records, else 1 Hz, to the lowest non-rigid mode; the decade below that mode if it is lower)")
    p.set_defaults(func=run)
