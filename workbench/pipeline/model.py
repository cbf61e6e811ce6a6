"""The demo's model steps: the experiment, the fit (the steps of :func:`workbench.case.run_case`) and
one report step for each part the fit produced (the FRF, the ORT estimate, the modal form, the fit)."""

from __future__ import annotations

import numpy as np

from ..case import Case, run_case
from .state import DemoState, _truth_rows, frf_quality

__all__ = ["step_experiment", "step_fit_dataset", "step_frf", "step_identify", "step_modal", "step_fit"]


def step_experiment(state: DemoState) -> None:
    """Run the default closed-loop experiment and save it as ``dataset.npz``."""
    from ..data import save_dataset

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
    from ..plots.frf import bode_grid, distortion_plot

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


def step_identify(state: DemoState) -> None:
    """Closed-loop subspace identification (ORT) of the experiment; singular-value plot."""
    from ..modelfile import save_model
    from ..plots.identify import singular_values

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
    from ..modal import modal_criteria
    from ..sections import add_modal_section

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
    from ..fit import frf_errors, save_fitted_model
    from ..sections import add_fit_section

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
