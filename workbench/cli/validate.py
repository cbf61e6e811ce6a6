"""``workbench validate CONTROLLER.npz``: close the controller on the simulated stage."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers) -> None:
    from ..effects import describe_effects

    p = subparsers.add_parser(
        "validate",
        help="loop metrics and a scan of a controller on the simulated stage",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Close CONTROLLER on the simulated stage (ZOH at the controller's rate, one sample of "
            "computation delay, the stage's effects) and report per-axis crossover and -3 dB "
            "bandwidth, ||S||inf, stability, the damping of the closed-loop poles in 750-1250 Hz, the "
            "process sensitivity S*G at the flexible modes, and the scan error's MA / MSD "
            "(docs/controller.md).\n\neffects (--effect NAME:key=value,...):\n" + describe_effects()
        ),
    )
    p.add_argument("controller", help="controller file (workbench.controller/1, .npz)")
    p.add_argument("--effect", action="append", default=[], metavar="SPEC",
                   help="stage effect, e.g. mode_shift:mode=m1,frequency_scale=0.97 (repeatable)")
    p.add_argument("--model", default=None,
                   help="model for the scan's feedforward (default: the rigid gain stored with the controller)")
    p.add_argument("--json", action="store_true",
                   help="print crossover_hz, bandwidth_hz, S_peak_db, stable, flexible_damping, SG_peak_db, "
                        "ma, msd as JSON")
    p.add_argument("--plots", metavar="DIR", help="write Bode (L, S, T), sigma(S), pole map and scan figures")
    p.add_argument("--no-scan", action="store_true", help="skip the scan simulation (ma, msd = null)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..analysis import closed_loop_poles, loop_metrics, loop_response
    from ..controllers.files import load_controller_file
    from ..controllers.scripts import load_design_model
    from ..effects import parse_effect
    from ..stage import Stage

    K, meta = load_controller_file(args.controller)
    fs = 1.0 / K.dt
    stage = Stage(effects=tuple(parse_effect(e) for e in args.effect))
    resp = loop_response(stage, K, fs)
    m = loop_metrics(stage, K, fs, response=resp)
    out = m.to_dict()
    scan = None
    if not args.no_scan and m.stable:
        from ..servo import simulate_scan

        if args.model:
            ff = load_design_model(args.model)
        elif "rigid_gain" in meta:
            ff = np.asarray(meta["rigid_gain"], float)
        else:
            ff = stage.model
        scan = simulate_scan(stage, K, ff, rng=0)
        out["ma"], out["msd"] = scan.ma_max, scan.msd_max
    else:
        out["ma"] = out["msd"] = None
    out["controller"] = K.name
    out["effects"] = list(args.effect)
    if args.plots:
        _plots(Path(args.plots), resp, closed_loop_poles(stage, K, fs), fs, m, scan)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        xo = ", ".join(f"{a} {v:.0f}" if v is not None else f"{a} -" for a, v in out["crossover_hz"].items())
        print(f"{K.name}: {'stable' if m.stable else 'UNSTABLE'} (spectral radius {m.spectral_radius:.6f})")
        print(f"  crossover [Hz]: {xo}")
        print(f"  ||S||inf {m.S_peak_db:.2f} dB at {m.S_peak_hz:.0f} Hz; flexible damping (750-1250 Hz) "
              f"{m.min_flexible_damping:.3f}")
        print("  S*G peaks: " + ", ".join(f"{f:.0f} Hz {v:.1f} dB" for f, v in zip(m.flexible_mode_hz, m.SG_peak_db)))
        if scan is not None:
            print(f"  scan ({scan.axis_name}): MA {scan.ma_max:.3g}, MSD {scan.msd_max:.3g} "
                  f"(window {scan.window} samples)")
    return 0 if m.stable else 1


def _plots(out_dir: Path, resp, poles, fs, metrics, scan) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import control as pc
    from ..plots import save_figure

    figs = {"loop_bode.png": pc.loop_bode(resp), "sensitivity_sigma.png": pc.sensitivity_sigma(resp),
            "pole_map.png": pc.damping_map(poles, fs, band_hz=metrics.flexible_band_hz)}
    if scan is not None:
        figs["scan_error.png"] = pc.scan_error(scan)
    for name, fig in figs.items():
        save_figure(fig, out_dir / name)
        plt.close(fig)
