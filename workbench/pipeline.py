"""The demo pipeline: a sequence of small steps that share one :class:`DemoState`.

Layer 15 (above everything it runs, below the command line). Each step is a function
``step(state) -> None`` that reads what earlier steps left in the state, adds its results (and
a report section) and returns. :data:`DEMO_STEPS` lists them in order: the experiment, the fit
(the steps of :func:`workbench.case.run_case`, the orchestration the sweep and the tests run),
one report step per result the fit produced, the controllers (the designs shipped in :mod:`workbench.designs`), the
MPC with its bounded scan and the report. Other steps go before :func:`step_write_report`::

    steps = DEMO_STEPS[:-1] + (my_step,) + DEMO_STEPS[-1:]
    run_demo("out/demo", steps=steps)
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .case import Case, run_case
from .experiment import ExperimentConfig
from .frf import relative_error
from .report import Report
from .stage import Stage

__all__ = ["DemoState", "DEMO_STEPS", "run_demo", "step_experiment", "step_fit_dataset", "step_frf", "step_identify",
           "step_modal", "step_fit", "step_control", "step_mpc", "step_write_report", "frf_quality"]


@dataclass
class DemoState:
    """What the demo steps share: settings, intermediate results and the report."""

    out_dir: Path
    rng: np.random.Generator
    progress: bool = True
    stage: Stage = field(default_factory=Stage)
    config: ExperimentConfig = field(default_factory=ExperimentConfig)
    report: Report = field(default_factory=lambda: Report("Workbench demo: 6-DOF wafer stage"))
    results: dict[str, Any] = field(default_factory=dict)   # step name -> its outputs
    timings: dict[str, float] = field(default_factory=dict)
    designs_dir: Path | None = None   # folder with baseline.py, pole_placement.py (default: the shipped designs)


def frf_quality(frf, G_model: np.ndarray, band: tuple[float, float] = (2.0, 3000.0)) -> dict[str, float]:
    """Agreement of a measured FRF with a model response at the same lines.

    Returns the median and maximum per-line relative error ``||G - G_m||_F / ||G_m||_F``,
    the fraction of lines in ``band`` within 1 %, and the rms z-score ``|G - G_m| / sigma``
    over all lines and elements.
    """
    err = relative_error(frf.G, G_model)
    sel = (frf.f_hz >= band[0]) & (frf.f_hz <= band[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        z2 = np.abs(frf.G - G_model) ** 2 / frf.var
    finite = np.isfinite(z2)
    return {
        "median_rel_error": float(np.median(err)),
        "max_rel_error": float(err.max()),
        "fraction_within_1pct": float(np.mean(err[sel] < 0.01)) if sel.any() else float("nan"),
        "z_rms": float(np.sqrt(np.mean(z2[finite]))) if finite.any() else float("nan"),
    }


def step_experiment(state: DemoState) -> None:
    """Run the default closed-loop experiment and save it as ``dataset.npz``."""
    from .data import save_dataset

    case = run_case(Case(state.stage, experiment=state.config, seed=state.rng), until="experiment",
                    progress=state.progress)
    ds, elapsed = case.dataset, case.seconds["experiment"]
    path = save_dataset(state.out_dir / "dataset.npz", ds)
    state.results["experiment"] = {"dataset": ds, "path": path, "runtime_s": elapsed}
    cfg = state.config
    md = ds.metadata
    state.report.add_section(
        "Closed-loop experiment",
        f"The stage runs in closed loop with the `{md['controller']}` controller. "
        f"{ds.n_experiments} experiments with an orthogonal random-odd multisine added at the "
        f"{cfg.entry} (`r_entry = {ds.r_entry}`), {cfg.n_periods} periods of {cfg.period} samples "
        f"at {cfg.fs:g} Hz (the first {cfg.n_transient} hold the transient). Measurement noise "
        f"{cfg.noise:g} x the output rms. Data: `{path.name}`.",
        table={
            "setting": ["band [Hz]", "excited lines [1]", "detection lines [1]",
                        "amplitude (rms per channel) [input units]", "predicted output rms [output units]",
                        "runtime [s]"],
            "value": [f"{cfg.band[0]:g} - {cfg.band[1]:g}", md["n_excited_lines"], md["n_detection_lines"],
                      f"{cfg.amplitude:g}", ", ".join(f"{v:.3g}" for v in md["predicted_y_rms"]),
                      f"{elapsed:.2f}"],
        },
    )


def step_fit_dataset(state: DemoState) -> None:
    """Identify -> modal -> fit on the experiment: the case's fit step
    (:func:`workbench.fit.fit_dataset`, as ``workbench fit`` runs it). The next steps report its parts."""
    ds = state.results["experiment"]["dataset"]
    state.results["fit_dataset"] = run_case(Case(state.stage, dataset=ds), until="fit").fitted


def step_frf(state: DemoState) -> None:
    """The nonparametric FRF against the stage's ZOH model."""
    from .plots.frf import bode_grid, distortion_plot

    ds = state.results["experiment"]["dataset"]
    frf = state.results["fit_dataset"].frf
    model = state.stage.linear_model().c2d(1.0 / ds.fs)
    G_model = model.frequency_response(frf.f_hz)
    q = frf_quality(frf, G_model)
    ratio = frf.detection_level.mean() / max(frf.detection_floor.mean(), np.finfo(float).tiny)
    q["detection_over_floor"] = float(ratio)
    state.results["frf"] = {"frf": frf, "quality": q}
    fig = bode_grid(frf, model=G_model, phase=True,
                    title="Measured FRF (band: +-2 sigma) over the ZOH model; |G| in dB re 1 output unit / input unit")
    fig2 = distortion_plot(frf, title="Output level on the non-excited lines against the noise floor")
    state.report.add_section(
        "Nonparametric FRF",
        f"`G = Y U^-1` at the {frf.lines.size} excited lines, averaged over {frf.n_periods} "
        "periods, with the element variances from the period-to-period spread. The model is the "
        "stage's linear model discretized with a zero-order hold.",
        table={
            "quantity": ["median relative error [1]", "max relative error [1]", "lines within 1 % (2 Hz - 3 kHz)",
                         "rms z-score [1]", "detection level / noise floor [1]"],
            "value": [f"{q['median_rel_error']:.3g}", f"{q['max_rel_error']:.3g}",
                      f"{q['fraction_within_1pct']:.1%}", f"{q['z_rms']:.3f}", f"{ratio:.3f}"],
        },
        figures=[fig, fig2],
        captions=[f"{frf.G.shape[1]}x{frf.G.shape[2]} Bode magnitude and phase: measured FRF over the model "
                  "(grey: noise-dominated band, u SNR < 3)", "Nonlinear-distortion detection lines"],
    )


def _truth_rows(model, reference) -> dict:
    """Flexible modes of ``model`` next to those of ``reference`` (matched by frequency)."""
    rows = {"mode": [], "f [Hz]": [], "f true [Hz]": [], "f error [1]": [], "zeta [1]": [], "zeta true [1]": [],
            "zeta error [%]": []}
    fr, zr = reference.frequency_hz[reference.indices("flexible")], reference.zeta[reference.indices("flexible")]
    for i in model.indices("flexible"):
        j = int(np.argmin(np.abs(fr - model.frequency_hz[i])))
        rows["mode"].append(model.mode_names[i])
        rows["f [Hz]"].append(f"{model.frequency_hz[i]:.4f}")
        rows["f true [Hz]"].append(f"{fr[j]:.4f}")
        rows["f error [1]"].append(f"{model.frequency_hz[i] / fr[j] - 1:+.2e}")
        rows["zeta [1]"].append(f"{model.zeta[i]:.5f}")
        rows["zeta true [1]"].append(f"{zr[j]:.5f}")
        rows["zeta error [%]"].append(f"{model.zeta[i] / zr[j] - 1:+.2%}")
    return rows


def step_identify(state: DemoState) -> None:
    """Closed-loop subspace identification (ORT) of the experiment; singular-value plot."""
    from .modelfile import save_model
    from .plots.identify import singular_values

    res = state.results["fit_dataset"].identified
    path = save_model(state.out_dir / "identified_model.npz", res.model,
                      extras={"singular_values": res.singular_values},
                      metadata={"kind": "identified (ORT)", "order": res.order, "weighting": res.weighting,
                                "rigid_tol_hz": res.rigid_tol_hz})
    state.results["identify"] = {"identified": res, "path": path}
    modes = res.modes()
    flex = [m for m in modes if m["kind"] == "flexible" and m["frequency_hz"] > 100]
    n_rigid = sum(m["kind"] == "rigid" for m in modes)
    state.report.add_section(
        "Closed-loop subspace identification (ORT)",
        f"u and y projected onto the excitation (period average over the steady-state periods), then "
        f"deterministic subspace identification with {res.weighting.upper()} weighting, horizon "
        f"{res.horizon}. Automatic order **{res.order_auto}** (used: {res.order}); {res.seconds:.2f} s. "
        f"{n_rigid} pole pairs lie within the rigid tolerance of {res.rigid_tol_hz:g} Hz "
        f"({2 * n_rigid} of the {res.order} poles). Model: `{path.name}`.",
        table={"mode": [f"flexible {k + 1}" for k in range(len(flex))],
               "frequency [Hz]": [f"{m['frequency_hz']:.3f}" for m in flex],
               "damping ratio [1]": [f"{m['damping_ratio']:.5f}" for m in flex]},
        figures=[singular_values(res)], captions=["Singular values of the weighted projection"],
    )


def step_modal(state: DemoState) -> None:
    """The identified model in the paper's modal form; per-mode criteria and PBH tests."""
    from .modal import modal_criteria
    from .sections import add_modal_section

    conv = state.results["fit_dataset"].conversion   # its warnings are listed in the report
    crit = modal_criteria(conv.modal)
    agree = (crit.paper_verdict["controllable"] == crit.controllable
             and crit.paper_verdict["observable"] == crit.observable)
    state.results["modal"] = {"conversion": conv, "criteria": crit, "criteria_agree_with_pbh": agree}
    add_modal_section(state.report, conv, crit, frf=state.results["frf"]["frf"], out_dir=state.out_dir,
                      title="Modal analysis of the identified model")
    state.report.add_section(
        "Modal analysis: identified flexible modes against the stage",
        f"Paper criteria and exact PBH rank tests {'agree' if agree else 'DISAGREE'} on this model.",
        table=_truth_rows(conv.modal, state.stage.model),
    )


def step_fit(state: DemoState) -> None:
    """Structured CasADi fit: to the subspace estimate, then refined on the measured FRF."""
    from .fit import frf_errors, save_fitted_model
    from .sections import add_fit_section

    ds = state.results["experiment"]["dataset"]
    fitted = state.results["fit_dataset"]
    frf, start, notes, result = fitted.frf, fitted.start, list(fitted.start_notes), fitted.result
    path = save_fitted_model(state.out_dir / "fitted_model.npz", result, metadata={"dataset": "dataset.npz"})
    truth = state.stage.model
    G_true = state.stage.linear_model().c2d(1.0 / ds.fs).frequency_response(frf.f_hz)
    rig = result.model.indices("rigid")
    b_err = np.linalg.norm(result.model.b[rig] - truth.b[truth.indices("rigid")], axis=1) / np.linalg.norm(
        truth.b[truth.indices("rigid")], axis=1)
    state.results["fit"] = {"result": result, "path": path, "notes": notes,
                            "errors_vs_truth": frf_errors(result.model, frf, ds.fs, G_ref=G_true),
                            "rigid_b_error": b_err}
    add_fit_section(state.report, result, frf, state.out_dir, start=start)
    e = state.results["fit"]["errors_vs_truth"]
    text = (f"Fitted model: `{path.name}` (continuous time, modal parameters and standard deviations "
            f"stored beside A, B, C, D). Against the true stage (ZOH): median relative FRF error "
            f"{e['rigid_1_20hz']:.2e} in 1-20 Hz and {e['band_20hz_3khz']:.2e} in 20 Hz-3 kHz; rigid b rows "
            f"within {b_err.max():.2e} (worst row) of eq. (24).")
    if notes:
        text += "\n\n" + "\n".join(f"- start: {n}" for n in notes)
    table = _truth_rows(result.model, truth)
    fl = result.model.indices("flexible")
    table["f std [Hz]"] = [f"{result.frequency_hz_std[i]:.2e}" for i in fl]
    table["zeta std [1]"] = [f"{result.damping_ratio_std[i]:.2e}" for i in fl]
    state.report.add_section("Fitted model against the stage", text, table=table)


def _designs(state: DemoState) -> dict:
    """The two designs: ``state.designs_dir``'s scripts if set, else the ones shipped in
    :mod:`workbench.designs`; name -> (module, how the controller file records it)."""
    from .controllers.scripts import load_design_script
    from .designs import load_design

    out = {}
    for name in ("baseline", "pole_placement"):
        if state.designs_dir is not None:
            path = Path(state.designs_dir) / f"{name}.py"
            out[name] = (load_design_script(path), _relative(path))
        else:
            module = load_design(name)
            out[name] = (module, module.__name__)
    return out


def step_control(state: DemoState) -> None:
    """Design the baseline and the default pole placement on the fitted model (with the shipped
    designs, or ``state.designs_dir``'s scripts) and validate both on the simulated stage: the
    specification each design stored, checked by :func:`workbench.specification.check_targets`
    (loop metrics, the +/-3 % mode shifts), and the scan servo error."""
    import warnings

    from .analysis import compare_controllers, loop_metrics, search_bandwidth, shifted_plant
    from .controllers.pole_placement import DesignWarning
    from .controllers.scripts import write_design
    from .plots.control import add_control_section
    from .specification import Specification, check_targets

    ds = state.results["experiment"]["dataset"]
    fs = ds.fs
    model = state.results["fit"]["result"].model
    designs_used = _designs(state)
    (base_script, base_ref), (pp_script, pp_ref) = designs_used["baseline"], designs_used["pole_placement"]
    # the baseline at its edge: highest bandwidth with ||S||inf <= s_max_db (the record's default) on the stage
    base_spec = Specification(flexible_damping=None, robust_shift=0.0)
    edge = search_bandwidth(lambda bw: base_script.design(model, fs=fs, bandwidth_hz=bw), state.stage, fs,
                            s_max_db=base_spec.s_max_db, lo=40.0, step=10.0, tol=0.25)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DesignWarning)
        # the default specification, searched: the case's design step
        pp_out = run_case(Case(state.stage, model=model, fs=fs, design=pp_script), until="design").design
    controllers = {"baseline": base_script.design(model, fs=fs, bandwidth_hz=edge.parameter),
                   "pole placement": pp_out["controller"]}
    specs = {"baseline": base_spec,
             "pole placement": Specification.from_dict(pp_out["specification"])}
    paths = {}
    for (name, K), ref in zip(controllers.items(), (base_ref, pp_ref)):
        paths[name] = write_design(state.out_dir / f"controller_{name.replace(' ', '_')}.npz", K, model,
                                   script=ref, model_spec="fitted_model.npz", specification=specs[name],
                                   verdicts=pp_out.get("verdicts") if name == "pole placement" else None)
    designs, scans = compare_controllers(state.stage, controllers, fs, scan_model=model, rng=state.rng)
    shifted = {}
    for scale in (0.97, 1.03):
        shifted[scale] = loop_metrics(shifted_plant(state.stage, scale), controllers["pole placement"], fs)
    verdicts = {name: check_targets(state.stage, K, fs, specs[name], metrics=designs[name][2])
                for name, K in controllers.items()}
    search = pp_out.get("search")
    state.results["control"] = {"controllers": controllers, "designs": designs, "scans": scans,
                                "baseline_edge": edge, "shifted": shifted, "paths": paths,
                                "specifications": specs, "stage_verdicts": verdicts,
                                "design_warnings": [str(w.message) for w in caught],
                                "design_seconds": None if search is None else search.elapsed_s}
    add_control_section(state.report, designs, scans=scans,
                        title="Controllers designed on the fitted model, closed on the simulated stage")
    rows = {"controller": [], "target": [], "required": [], "measured": [], "met": []}
    for name, vs in verdicts.items():
        for v in vs:
            rows["controller"].append(name)
            rows["target"].append(v.target)
            rows["required"].append(v.required)
            rows["measured"].append(v.measured)
            rows["met"].append({True: "yes", False: "NO", None: "-"}[v.met])
    sc = scans
    msd_ok = {"baseline", "pole placement"} <= set(sc) and sc["pole placement"].msd_max < sc["baseline"].msd_max
    state.results["control"]["verdicts"] = [(name, v.target, bool(v.met)) for name, vs in verdicts.items()
                                            for v in vs if v.met is not None] + [
        ("pole placement", "scan MSD below the baseline's", bool(msd_ok))]
    text = ("Both controllers are designed from the fitted model only (designs "
            f"`{base_ref}`, `{pp_ref}`) and evaluated on the stage with one sample of computation delay, "
            "each against the specification stored in its controller file (the same records and check as "
            "`workbench validate --check`). Controller files: " + ", ".join(f"`{p.name}`" for p in paths.values())
            + ".")
    if search is not None:
        text += (f" The pole placement was searched on the fitted model in {search.elapsed_s:.1f} s "
                 f"({search.n_evaluations} evaluations).")
    if caught:
        text += " Design warnings: " + "; ".join(f"`{w.message}`" for w in caught) + "."
    state.report.add_section("Control targets on the simulated stage", text, table=rows)


def _yes(ok: bool) -> str:
    return "yes" if ok else "NO"


#: Evaluations of the demo's MPC weight search (a crossover given: the search holds it and
#: meets the other targets, measured within 150 evaluations on the demo's model).
MPC_SEARCH_EVALUATIONS = 150


def step_mpc(state: DemoState) -> None:
    """The modal MPC (:mod:`workbench.designs.mpc_modal` with its weights searched for the pole
    placement's stored specification, or ``state.designs_dir``'s ``mpc_modal.py`` as it designs)
    on the fitted model: its unconstrained linear equivalent on the stage
    (the pole-placement targets, +/-3 % mode shifts), the bounded aggressive scan beside the
    demo's pole placement clipped and with anti-windup, and the MPC's step times."""
    import inspect
    import warnings

    from .analysis import loop_metrics, shifted_plant
    from .controllers.mpc_qp import have_daqp
    from .controllers.pole_placement import DesignWarning
    from .controllers.saturation import BoundedController, aggressive_setpoint, saturated_scans
    from .controllers.scripts import load_design_script, write_design
    from .designs import load_design
    from .plots.mpc import add_mpc_section
    from .specification import check_targets

    fs = state.results["experiment"]["dataset"].fs
    model = state.results["fit"]["result"].model
    script = Path(state.designs_dir) / "mpc_modal.py" if state.designs_dir is not None else None
    module = load_design_script(script) if script is not None and script.is_file() else load_design("mpc_modal")
    pp_spec = state.results["control"]["specifications"]["pole placement"]
    if "search" in inspect.signature(module.design).parameters:
        # the weights searched for the pole placement's stored specification (its reached crossover held)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DesignWarning)   # the check below reports every target
            mpc = module.design(model, fs=fs, search=True, max_evaluations=MPC_SEARCH_EVALUATIONS,
                                **pp_spec.to_dict())
    else:
        mpc = module.design(model, fs=fs)
    path = write_design(state.out_dir / "controller_mpc.npz", mpc, model,
                        script=str(script) if script is not None and script.is_file() else module.__name__,
                        model_spec="fitted_model.npz")
    metrics = loop_metrics(state.stage, mpc, fs)
    shifted = {}
    for scale in (0.97, 1.03):
        shifted[scale] = loop_metrics(shifted_plant(state.stage, scale), mpc, fs)
    pp = state.results["control"]["controllers"]["pole placement"]
    um, dm = mpc.u_max, mpc.du_max
    sp = aggressive_setpoint(model, fs, um)
    controllers = {"mpc": mpc, "pole_placement_clipped": BoundedController(pp, um, dm),
                   "pole_placement_antiwindup": BoundedController(pp, um, dm, antiwindup=True)}
    scans = saturated_scans(state.stage, controllers, model, u_max=um, du_max=dm, setpoint=sp, rng=0)
    reference_error = None
    if have_daqp():   # the same scan with the exact reference solver: the first moves must coincide
        exact = saturated_scans(state.stage, {"mpc": mpc.with_solver("daqp")}, model, u_max=um, du_max=dm,
                                setpoint=sp, rng=0)["mpc"]
        reference_error = float(np.max(np.abs(exact.scan.u - scans["mpc"].scan.u) / (2 * um)))
    mpc_verdicts = check_targets(state.stage, mpc, fs, pp_spec, metrics=metrics)
    verdicts = [("mpc", v.target, bool(v.met)) for v in mpc_verdicts if v.met is not None]
    if {"mpc", "pole_placement_clipped", "pole_placement_antiwindup"} <= set(scans):
        m = scans["mpc"]
        verdicts.append(("mpc", "bounded scan: stable, within bounds, MSD and MA below both pole-placement variants",
                         bool(m.stable and m.within_bounds and all(
                             m.msd < scans[k].msd and m.ma < scans[k].ma
                             for k in ("pole_placement_clipped", "pole_placement_antiwindup")))))
    state.results["mpc"] = {"controller": mpc, "path": path, "metrics": metrics, "shifted": shifted, "scans": scans,
                            "reference_error": reference_error, "verdicts": verdicts, "stage_verdicts": mpc_verdicts}
    add_mpc_section(state.report, mpc, metrics, mpc_verdicts, scans, state.out_dir, reference_error=reference_error,
                    title="MPC designed on the fitted model")


def _relative(path) -> str:
    """``path`` relative to the working directory when below it, else as given."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(p)


def demo_summary(state: DemoState) -> tuple[str, dict | None]:
    """The report's summary: what was identified, the fitted modes with their standard
    deviations and each controller's targets met / not met (markdown text and a table).

    A step adds its controller's verdicts as ``state.results[step]["verdicts"]``, a list of
    ``(controller, target, met)``; each step may add ``state.results[step]["summary"]``, a
    list of markdown lines.
    """
    lines = []
    ident = state.results.get("identify", {}).get("identified")
    if ident is not None:
        modes = ident.modes()
        n_r = sum(m["kind"] == "rigid" for m in modes)
        n_f = sum(m["kind"] == "flexible" and m["frequency_hz"] > 100 for m in modes)
        lines.append(f"- **Identified** (ORT, closed loop): order {ident.order} (automatic {ident.order_auto}), "
                     f"{n_r} rigid and {n_f} flexible modes above 100 Hz.")
    fit = state.results.get("fit", {}).get("result")
    if fit is not None:
        fl = fit.model.indices("flexible")
        modes = "; ".join(f"{fit.model.mode_names[i]} {fit.model.frequency_hz[i]:.3f} +/- "
                          f"{fit.frequency_hz_std[i]:.1e} Hz, zeta {fit.model.zeta[i]:.5f} +/- "
                          f"{fit.damping_ratio_std[i]:.1e}" for i in fl)
        lines.append(f"- **Fitted modes** (+/- 1 sigma; {'converged' if fit.converged else 'NOT converged'}): "
                     f"{modes}.")
    table = {"controller": [], "targets met": [], "not met": []}
    for res in state.results.values():
        if isinstance(res, dict):
            lines += list(res.get("summary", ()))
            groups: dict[str, list] = {}
            for controller, target, met in res.get("verdicts", ()):
                groups.setdefault(controller, []).append((target, met))
            for controller, items in groups.items():
                table["controller"].append(controller)
                table["targets met"].append(f"{sum(m for _, m in items)} of {len(items)}")
                table["not met"].append("; ".join(t for t, m in items if not m) or "-")
    if table["controller"]:
        lines.append("- **Controllers on the simulated stage** (targets: see *Control targets on the simulated "
                     "stage*):")
    return "\n".join(lines), (table if table["controller"] else None)


def step_write_report(state: DemoState) -> None:
    """Write ``index.md`` / ``index.html`` and the figures to the output directory, with the
    summary (:func:`demo_summary`) at the top."""
    text, table = demo_summary(state)
    if text or table:
        state.report.set_summary(text, table=table)
    state.results["report"] = {"path": state.report.write(state.out_dir)}


#: The effect the demo's gap step hides in the stage (an amplifier low-pass at 1.5 kHz).
GAP_DEMO_EFFECT = "lowpass:cutoff_hz=1500"


def step_gap(state: DemoState) -> None:
    """A hidden effect found and fixed: a short experiment on the stage with an actuator
    low-pass the nominal model does not have, then :func:`workbench.gap.find_gap`."""
    from .effects import parse_effect
    from .gap import find_gap
    from .sections import add_gap_section

    hidden = parse_effect(GAP_DEMO_EFFECT)
    cfg = dataclasses.replace(state.config, period=int(state.config.fs // 4), n_periods=5, n_transient=1)
    seed = int(state.rng.integers(2**31))
    ds = run_case(Case(state.stage.with_effects(hidden), experiment=cfg, seed=seed), until="experiment").dataset
    res = find_gap(ds, progress=state.progress)
    b, a = res.gap_before["normalised_residual"], res.gap_after["normalised_residual"]
    state.results["gap"] = {"hidden": hidden.to_text(), "result": res, "summary": [
        f"- **Gap** (hidden `{hidden.to_text()}`): named `{res.effect}` "
        f"({', '.join(f.effect.to_text() for f in res.findings) or 'nothing'}); normalised residual "
        f"{b:.3g} -> {a:.3g}."]}
    intro = (f"A short experiment ({cfg.period}-sample periods at {cfg.fs:g} Hz, seed {seed}) on the stage with "
             f"`{hidden.to_text()}` hidden; the nominal model is the simulation's (the paper's stage without effects). "
             "The workflow has to find the effect, name it and add it.")
    add_gap_section(state.report, res, title="Gap: a hidden effect found and fixed", intro=intro)


DEMO_STEPS: tuple[Callable[[DemoState], None], ...] = (
    step_experiment, step_fit_dataset, step_frf, step_identify, step_modal, step_fit, step_control, step_mpc,
    step_gap, step_write_report)


def _run_header(state: DemoState, seed) -> dict[str, str]:
    """Date, workbench version, seed, command and the stage's effects for the report's header."""
    import datetime
    import importlib.metadata
    import sys

    try:
        version = importlib.metadata.version("workbench")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    argv = [Path(sys.argv[0]).name] + sys.argv[1:] if sys.argv and sys.argv[0] else []
    if argv and argv[0] == "__main__.py":
        argv[0] = "workbench"
    command = " ".join(argv) if argv and argv[0] in ("workbench", "__main__.py") else (
        f"run_demo({str(state.out_dir)!r}, rng={seed!r})")
    effects = ", ".join(type(e).__name__ for e in state.stage.effects) or "none (the paper's stage)"
    return {"date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "workbench": version, "seed": str(seed if not isinstance(seed, np.random.Generator) else "generator"),
            "command": f"`{command}`", "stage effects": effects}


def run_demo(out_dir="out/demo", rng: np.random.Generator | int | None = 0, progress: bool = True,
             steps: Sequence[Callable[[DemoState], None]] | None = None) -> DemoState:
    """Run the demo pipeline into ``out_dir`` and return its state.

    Parameters
    ----------
    out_dir : path
        Output directory (created): ``dataset.npz``, ``index.md``, ``index.html``, figures.
    rng : Generator or int
        Seed of the whole run.
    progress : bool
        Progress bars on stderr.
    steps : sequence of callables, optional
        The steps to run (default :data:`DEMO_STEPS`).
    """
    state = DemoState(out_dir=Path(out_dir), rng=np.random.default_rng(rng), progress=progress)
    state.out_dir.mkdir(parents=True, exist_ok=True)
    state.report.header.update(_run_header(state, rng))
    steps = DEMO_STEPS if steps is None else tuple(steps)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(steps), desc="demo", unit="step")
    for step in steps:
        if bar is not None:
            bar.set_postfix_str(step.__name__.removeprefix("step_"))
        t0 = time.perf_counter()
        step(state)
        state.timings[step.__name__] = time.perf_counter() - t0
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return state
