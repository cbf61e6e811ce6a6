"""``workbench validate CONTROLLER.npz [--plant MODEL.npz] [--plant-frf FRF]``: close a controller on a plant.

The plant is the simulated stage (default, with ``--effect``) or any model file
(``--plant``: a fitted model, an identified one or a user's own ``workbench.model/1``, any
number of channels), or a measured FRF (``--plant-frf``: the loop's frequency responses on the
measured response, the poles from ``--plant`` when given). The metrics are per loop; the
targets stored in the controller file are printed as met / not met and ``--check`` turns a
missed one into exit status 1.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..io import dumps_json


def register(subparsers) -> None:
    from ..effects import describe_effects

    p = subparsers.add_parser(
        "validate",
        help="loop metrics, targets met / not met and a scan of a controller on the stage or a model",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Close CONTROLLER on the plant (ZOH at the controller's rate, one sample of computation "
            "delay): the simulated stage with its effects (default) or the model in --plant MODEL.npz. "
            "Reports per loop the crossover, -3 dB bandwidth, gain and phase margin (loop at a time) "
            "and disk margin; ||S||inf and the multiloop disk margin; stability; the damping of the "
            "closed-loop poles near the plant's own flexible modes (each mode +/- --band-margin, "
            "default 20 %); S*G at the modes; the scan error's MA / MSD (stage only). Every target "
            "stored in the controller file by 'workbench design' (crossover, ||S||inf, damping, "
            "robustness) is printed as met / not met; --check exits 1 when one is not met "
            "(docs/controller.md). A controller made for another sample rate than the plant "
            "model's is refused.\n\neffects (--effect NAME:key=value,...; stage only):\n" + describe_effects()
        ),
    )
    p.add_argument("controller", help="controller file (workbench.controller/1, .npz)")
    p.add_argument("--plant", default=None, metavar="MODEL.npz",
                   help="plant model file (workbench.model/1: fitted, identified or your own); default the stage")
    p.add_argument("--plant-frf", default=None, dest="plant_frf", metavar="FRF",
                   help="close the loop on a measured FRF (workbench.frf/1 .npz, .mat, .csv or .uff at the "
                        "controller's rate): S, T, margins and ||S||inf on the measured response (--plots adds "
                        "Nyquist plots, per loop and the characteristic loci); the poles (stability, damping) "
                        "from --plant MODEL when given")
    p.add_argument("--fs", type=float, default=None, metavar="HZ",
                   help="sample rate of the --plant-frf file when it has none (UFF 58)")
    p.add_argument("--effect", action="append", default=[], metavar="SPEC",
                   help="stage effect, e.g. mode_shift:mode=m1,frequency_scale=0.97 (repeatable)")
    p.add_argument("--model", default=None,
                   help="model for the scan's feedforward (default: the rigid gain stored with the controller)")
    p.add_argument("--band-margin", type=float, default=None, metavar="R",
                   help="relative half-width of the damping band around each flexible mode (default 0.2)")
    p.add_argument("--scan-axis", default="y", metavar="AXIS", help="scan axis: an output name or index (default y)")
    p.add_argument("--window-ms", type=float, default=2.0, metavar="MS",
                   help="exposure window of MA / MSD in ms (default 2)")
    p.add_argument("--check", action="store_true", help="exit 1 when a stored target is not met")
    p.add_argument("--json", action="store_true",
                   help="print crossover_hz, bandwidth_hz, S_peak_db, stable, flexible_damping, SG_peak_db, "
                        "margins, targets, ma, msd as JSON")
    p.add_argument("--plots", metavar="DIR", help="write Bode (L, S, T), sigma(S), Nyquist, the loop-shaping view "
                   "(sigma(S), sigma(T), the controller's roll-off, Nyquist with the ||S|| circle, interaction), "
                   "pole map and scan figures")
    p.add_argument("--no-scan", action="store_true", help="skip the scan simulation (ma, msd = null)")
    p.set_defaults(func=run)


def load_plant(spec: str):
    """The plant of ``--plant``: a modal model when the file holds modal parameters, else the
    state-space model; with the file's metadata."""
    from ..errors import ModelError
    from ..fit.files import load_model
    from ..modelfile import load_model_file

    path = Path(spec)
    if not path.is_file():
        raise ModelError(f"--plant: expected a model file (workbench.model/1, .npz), no such file {spec!r}")
    meta = load_model_file(path)[2] or {}
    return load_model(path), meta


def _fmt(v, spec=".1f", unit=""):
    if v is None or v != v:   # None or NaN
        return "-"
    if v == float("inf"):
        return "inf"
    return f"{v:{spec}}{unit}"


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..analysis import (
        FLEXIBLE_BAND_MARGIN,
        closed_loop_poles,
        flexible_modes_hz,
        frequency_grid,
        loop_metrics,
        loop_response,
    )
    from ..controllers.files import load_controller_file
    from ..controllers.scripts import load_design_model, model_rate
    from ..effects import parse_effect
    from ..errors import ConfigError, ControllerError
    from ..specification import Specification, check_targets
    from ..stage import Stage

    K, meta = load_controller_file(args.controller)
    fs = 1.0 / K.dt
    stored = meta.get("fs")
    if isinstance(stored, (int, float)) and not np.isclose(stored, fs, rtol=1e-9):
        raise ControllerError(f"{args.controller}: expected dt = 1/fs for its stored fs = {stored:g} Hz, "
                              f"got dt = {K.dt:g} s")
    if args.plant_frf:
        return _run_on_frf(args, K, meta, fs)
    if args.fs is not None:
        raise ConfigError(f"--fs: expected only with --plant-frf (the rate of the FRF file), got {args.fs:g}")
    if args.plant:
        if args.effect:
            raise ConfigError("--effect: expected no stage effects with --plant (they act on the simulated stage), "
                              f"got {args.effect}")
        plant, pmeta = load_plant(args.plant)
        if K.n_inputs != plant.n_outputs or K.n_outputs != plant.n_inputs:
            raise ControllerError(f"controller: expected {plant.n_outputs} inputs and {plant.n_inputs} outputs to "
                                  f"match the plant {args.plant}, got {K.n_inputs} inputs and {K.n_outputs} outputs")
        rate = model_rate(pmeta)
        dt = getattr(plant, "dt", 0.0)
        if dt:
            rate = 1.0 / dt
        if rate and not np.isclose(rate, fs, rtol=1e-6):
            raise ControllerError(f"controller: expected the plant model's sample rate {rate:g} Hz, got a controller "
                                  f"at {fs:g} Hz (design it at the model's rate: workbench design ... --target "
                                  f"fs={rate:g})")
        plant_name = str(args.plant)
    else:
        plant = Stage(effects=tuple(parse_effect(e) for e in args.effect))
        plant_name = "stage" + (f" ({', '.join(args.effect)})" if args.effect else "")
    margin = FLEXIBLE_BAND_MARGIN if args.band_margin is None else args.band_margin
    if not 0 <= margin < 1:
        raise ConfigError(f"--band-margin: expected a relative half-width in [0, 1), got {margin}")
    if not args.window_ms > 0:
        raise ConfigError(f"--window-ms: expected a window > 0 ms, got {args.window_ms}")
    modes = None
    if args.plant and not hasattr(plant, "kinds"):   # a state-space model: modes above its rigid tolerance
        tol = pmeta.get("rigid_tol_hz")
        modes = flexible_modes_hz(plant, min_hz=max(2.0, float(tol))) if isinstance(tol, (int, float)) else None
    f_hz = frequency_grid(fs, dense=modes) if modes is not None else None
    resp = loop_response(plant, K, fs, f_hz)
    m = loop_metrics(plant, K, fs, response=resp, band_margin=margin, modes_hz=modes)
    out = m.to_dict()
    stored = meta.get("specification")
    verdicts = check_targets(plant, K, fs, Specification.from_dict(stored), metrics=m) if stored else ()
    out["specification"] = Specification.from_dict(stored).to_dict() if stored else None
    out["targets"] = [v.to_dict() for v in verdicts]
    out["targets_met"] = all(v.met is not False for v in verdicts)
    scan = None
    if not args.no_scan and m.stable and hasattr(plant, "simulator"):
        from ..servo import simulate_scan

        if args.model:
            ff = load_design_model(args.model)
        elif "rigid_gain" in meta:
            ff = np.asarray(meta["rigid_gain"], float)
        else:
            ff = plant.model
        axis = int(args.scan_axis) if str(args.scan_axis).isdigit() else args.scan_axis
        scan = simulate_scan(plant, K, ff, axis=axis, window_s=args.window_ms * 1e-3, rng=0)
        out["ma"], out["msd"] = scan.ma_max, scan.msd_max
        out["scan_axis"], out["window_samples"] = scan.axis_name, scan.window
    else:
        out["ma"] = out["msd"] = None
    out["controller"] = K.name
    out["plant"] = plant_name
    out["fs"] = fs
    out["effects"] = list(args.effect)
    if args.plots:
        _plots(Path(args.plots), resp, closed_loop_poles(plant, K, fs), fs, m, scan, **_limits(stored))
    if args.json:
        print(dumps_json(out, indent=2))
    else:
        print(f"{K.name} on {plant_name} at {fs:g} Hz: {'stable' if m.stable else 'UNSTABLE'} "
              f"(spectral radius {m.spectral_radius:.6f})")
        w = max(len(a) for a in m.axes)
        print(f"  {'loop':<{w}}  crossover [Hz]  bandwidth [Hz]  gain margin [dB]  phase margin [deg]  disk margin")
        def per_loop(values):   # the arrays themselves: an infinite margin (no crossing) prints as inf
            return [None] * len(m.axes) if values is None else list(values)

        for a, gm, pm, dm in zip(m.axes, per_loop(m.gain_margin_db), per_loop(m.phase_margin_deg),
                                 per_loop(m.disk_margin)):
            print(f"  {a:<{w}}  {_fmt(out['crossover_hz'][a]):>14}  {_fmt(out['bandwidth_hz'][a]):>14}  "
                  f"{_fmt(gm):>16}  {_fmt(pm):>18}  {_fmt(dm, '.3f'):>11}")
        bands = ", ".join(f"{lo:.0f}-{hi:.0f}" for lo, hi in m.flexible_bands_hz) or "none (no flexible modes)"
        print(f"  ||S||inf {m.S_peak_db:.2f} dB at {m.S_peak_hz:.0f} Hz; multiloop disk margin "
              f"{m.disk_margin_mimo:.3f}")
        print(f"  flexible damping (bands {bands} Hz): "
              + (f"{m.min_flexible_damping:.3f}" if np.isfinite(m.min_flexible_damping) else "no poles in the bands"))
        if m.flexible_mode_hz.size:
            print("  S*G peaks: " + ", ".join(f"{f:.0f} Hz {v:.1f} dB"
                                            for f, v in zip(m.flexible_mode_hz, m.SG_peak_db)))
        if scan is not None:
            print(f"  scan ({scan.axis_name}): MA {scan.ma_max:.3g}, MSD {scan.msd_max:.3g} "
                  f"(window {scan.window} samples)")
        if verdicts:
            print("  targets:")
            for v in verdicts:
                print(f"    {v}")
        else:
            print("  targets: none stored in the controller file")
    if args.check and not out["targets_met"]:
        return 1
    return 0 if m.stable else 1


def _run_on_frf(args: argparse.Namespace, K, meta: dict, fs: float) -> int:
    """``--plant-frf``: S, T, margins on the measured response (poles from ``--plant`` if given)."""
    import numpy as np

    from ..analysis import FLEXIBLE_BAND_MARGIN, closed_loop_poles, flexible_modes_hz, loop_metrics
    from ..errors import ConfigError, ControllerError
    from ..frf_files import load_frf
    from ..simulate import measured_loop_response
    from ..specification import Specification, check_targets

    if args.effect:
        raise ConfigError(f"--effect: expected no stage effects with --plant-frf, got {args.effect}")
    frf = load_frf(args.plant_frf, fs=args.fs)
    if not frf.fs:
        raise ControllerError(f"--plant-frf: expected an FRF sampled at the controller's rate {fs:g} Hz, got a "
                              f"continuous-time response in {args.plant_frf} (give its rate: workbench frf / --fs)")
    if not np.isclose(frf.fs, fs, rtol=1e-6):
        raise ControllerError(f"controller: expected the measured FRF's sample rate {frf.fs:g} Hz, got a controller "
                              f"at {fs:g} Hz")
    model = load_plant(args.plant)[0] if args.plant else None
    margin = FLEXIBLE_BAND_MARGIN if args.band_margin is None else args.band_margin
    resp = measured_loop_response(frf.f_hz, frf.G, K, output_names=frf.output_names)
    modes = flexible_modes_hz(model) if model is not None else ()
    m = loop_metrics(model, K, fs, response=resp, band_margin=margin, modes_hz=modes)
    out = m.to_dict()
    stored = meta.get("specification")
    verdicts = check_targets(model, K, fs, Specification.from_dict(stored), metrics=m, response=resp) if stored else ()
    targets = [v.to_dict() for v in verdicts]
    out.update(targets=targets, targets_met=all(v.met is not False for v in verdicts), ma=None, msd=None,
               controller=K.name, plant=f"measured FRF {args.plant_frf}", plant_model=args.plant, fs=fs,
               effects=[], frf_method=frf.method, n_lines=int(frf.f_hz.size))
    if args.plots:
        poles = closed_loop_poles(model, K, fs) if model is not None else np.zeros(0, complex)
        _plots(Path(args.plots), resp, poles, fs, m, None, **_limits(stored))
    if args.json:
        print(dumps_json(out, indent=2))
    else:
        stab = ("stability not determined (no model; give --plant)" if m.stable is None
                else ("stable" if m.stable else "UNSTABLE") + f" (poles of {args.plant})")
        print(f"{K.name} on the measured FRF {args.plant_frf} ({frf.method}, {frf.f_hz.size} lines) at {fs:g} Hz: "
              f"{stab}")
        w = max(len(a) for a in m.axes)
        print(f"  {'loop':<{w}}  crossover [Hz]  bandwidth [Hz]  gain margin [dB]  phase margin [deg]  disk margin")
        for a in m.axes:
            print(f"  {a:<{w}}  {_fmt(out['crossover_hz'][a]):>14}  {_fmt(out['bandwidth_hz'][a]):>14}  "
                  f"{_fmt(out['gain_margin_db'][a]):>16}  {_fmt(out['phase_margin_deg'][a]):>18}  "
                  f"{_fmt(out['disk_margin'][a], '.3f'):>11}")
        print(f"  ||S||inf {m.S_peak_db:.2f} dB at {m.S_peak_hz:.0f} Hz; multiloop disk margin "
              f"{m.disk_margin_mimo:.3f}")
        for v in verdicts:
            print(f"    {v}")
    if args.check and not out["targets_met"]:
        return 1
    return 0 if m.stable is not False else 1


def _limits(stored: dict | None) -> dict:
    """The ``||S||`` and ``||T||`` limits the figures mark: the stored specification's."""
    from ..specification import Specification

    spec = Specification.from_dict(stored) if stored else Specification()
    return {"s_max_db": spec.s_max_db, "t_max_db": spec.t_max_db}


def _plots(out_dir: Path, resp, poles, fs, metrics, scan, *, s_max_db: float | None = None,
           t_max_db: float | None = None) -> None:
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import control as pc
    from ..plots import save_figure

    band = metrics.flexible_bands_hz or None
    figs = {"loop_bode.png": pc.loop_bode(resp, limit_db=s_max_db),
            "sensitivity_sigma.png": pc.sensitivity_sigma(resp, limit_db=s_max_db),
            "nyquist.png": pc.loop_nyquist(resp, limit_db=s_max_db),
            "loop_shaping.png": pc.loop_shaping(resp, limit_db=s_max_db, t_max_db=t_max_db)}
    if np.size(poles):
        figs["pole_map.png"] = pc.damping_map(poles, fs, band_hz=band)
    if scan is not None:
        figs["scan_error.png"] = pc.scan_error(scan)
    for name, fig in figs.items():
        save_figure(fig, out_dir / name)
        plt.close(fig)
