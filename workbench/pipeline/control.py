"""The demo's control steps: the baseline and the searched pole placement closed on the stage, the
MPC with its bounded scan, and the gap workflow on a hidden effect."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..case import Case, run_case
from .state import DemoState, _relative

__all__ = ["step_control", "step_mpc", "step_gap", "MPC_SEARCH_EVALUATIONS", "GAP_DEMO_EFFECT"]


def _designs(state: DemoState) -> dict:
    """The two designs: ``state.designs_dir``'s scripts if set, else the ones shipped in
    :mod:`workbench.designs`; name -> (module, how the controller file records it)."""
    from ..controllers.scripts import load_design_script
    from ..designs import load_design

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

    from ..analysis import compare_controllers, loop_metrics, search_bandwidth, shifted_plant
    from ..controllers.pole_placement import DesignWarning
    from ..controllers.scripts import write_design
    from ..plots.control import add_control_section
    from ..specification import Specification, check_targets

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
        pp_out = run_case(Case(state.stage, model=model, fs=fs, design=pp_script), until="design").designed()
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
    rows: dict[str, list] = {"controller": [], "target": [], "required": [], "measured": [], "met": []}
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


#: Evaluations of the demo's MPC weight search (a crossover given: the search holds it and
#: meets the other targets; on the demo's model 150 were enough at the pole placement's 258 Hz,
#: not at 269 Hz, where the best point after 150 had ||S||inf 6.04 dB and after 300 5.81 dB).
MPC_SEARCH_EVALUATIONS = 300


def step_mpc(state: DemoState) -> None:
    """The modal MPC (:mod:`workbench.designs.mpc_modal` with its weights searched for the pole
    placement's stored specification, or ``state.designs_dir``'s ``mpc_modal.py`` as it designs)
    on the fitted model: its unconstrained linear equivalent on the stage
    (the pole-placement targets, +/-3 % mode shifts), the bounded aggressive scan beside the
    demo's pole placement clipped and with anti-windup, and the MPC's step times."""
    import inspect
    import warnings

    from ..analysis import loop_metrics, shifted_plant
    from ..controllers.mpc_qp import have_daqp
    from ..controllers.pole_placement import DesignWarning
    from ..controllers.saturation import BoundedController, aggressive_setpoint, saturated_scans
    from ..controllers.scripts import load_design_script, write_design
    from ..designs import load_design
    from ..plots.mpc import add_mpc_section
    from ..specification import check_targets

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


#: The effect the demo's gap step hides in the stage (an amplifier low-pass at 1.5 kHz).
GAP_DEMO_EFFECT = "lowpass:cutoff_hz=1500"


def step_gap(state: DemoState) -> None:
    """A hidden effect found and fixed: a short experiment on the stage with an actuator
    low-pass the nominal model does not have, then :func:`workbench.gap.find_gap`."""
    from ..effects import parse_effect
    from ..gap import find_gap
    from ..sections import add_gap_section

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
