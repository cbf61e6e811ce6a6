"""The demo, run once: the files and the report it writes, and its numbers against the truth.

The stage it runs on is the paper's model (``workbench/data/paper_model.json``), so what the demo
identifies, fits and designs is compared with that model and with the same designs made on it,
each within a tolerance argued below (not against the demo's own earlier output).
The pole placement is searched on the fitted model (what it reaches depends on the search), so
it is not compared with a design on the truth: it must meet, on the true stage, every target it
stored (:func:`workbench.specification.check_targets`).
"""

from __future__ import annotations

import numpy as np
import pytest

FS = 1e4

#: A fitted parameter is within Z_MAX of its standard deviation of the truth: the SML fit's
#: standard deviations are calibrated (tests/test_sml.py), and for a normal error P(|z| > 5) is
#: 6e-7, so the about 40 parameters checked here fail together with probability < 3e-5.
Z_MAX = 5.0

#: the whole demo pipeline (about 50 s of one CPU): make test runs it, make quick does not
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    """The demo run once for this module's tests: its output directory and its state."""
    from workbench.pipeline import run_demo

    out = tmp_path_factory.mktemp("demo")
    return out, run_demo(out, rng=0, progress=False)


@pytest.fixture(scope="module")
def truth():
    from workbench.models import paper_model

    return paper_model()


def test_the_identified_modes_are_the_stage_s(demo_dir, truth):
    """The ORT estimate's flexible modes: the frequencies within 0.1 %, the damping within 10 %.
    The estimate is a 16-state model of a 16-state plant from 1 % noise: its poles are off by
    about the inverse SNR of the resonance lines, orders of magnitude below these bounds, which
    only catch a wrong mode or a lost one."""
    est = demo_dir[1].results["identify"]["identified"]
    flex = [m for m in est.modes() if m["kind"] == "flexible"]   # above the estimate's rigid tolerance
    fl = truth.indices("flexible")
    assert est.order == 16 and len(flex) == fl.size
    np.testing.assert_allclose([m["frequency_hz"] for m in flex], truth.frequency_hz[fl], rtol=1e-3)
    np.testing.assert_allclose([m["damping_ratio"] for m in flex], truth.zeta[fl], rtol=0.1)


def test_the_fitted_model_is_the_stage_within_its_standard_deviations(demo_dir, truth):
    from workbench.fit import modal_std_arrays

    res = demo_dir[1].results["fit"]["result"]
    assert res.converged
    std = modal_std_arrays(res)
    fl, rig = truth.indices("flexible"), truth.indices("rigid")
    m = res.model
    assert m.mode_names == truth.mode_names and m.kinds == truth.kinds
    for name, got, want, sd in (("omega", m.omega[fl], truth.omega[fl], std["omega"][fl]),
                                ("zeta", m.zeta[fl], truth.zeta[fl], std["zeta"][fl]),
                                ("rigid b", m.b[rig], truth.b[rig], std["b"][rig])):
        assert np.all(sd > 0), name
        z = (got - want) / sd
        assert np.max(np.abs(z)) <= Z_MAX, f"{name}: (fit - truth) / std = {np.round(z, 2).tolist()}"
    # and the standard deviations are those of a precise fit: frequencies to 1e-5, b to 1e-3
    assert np.all(std["omega"][fl] < 1e-5 * truth.omega[fl])
    assert np.all(std["b"][rig] < 1e-3 * np.abs(truth.b[rig]).max(axis=1, keepdims=True))


@pytest.fixture(scope="module")
def designed_on_the_truth(demo_dir, truth):
    """The demo's baseline made on the true model instead of the fitted one, at the demo's own
    edge bandwidth (the searched pole placement is checked against its specification instead)."""
    from workbench.analysis import loop_metrics
    from workbench.designs import load_design
    from workbench.stage import Stage

    control = demo_dir[1].results["control"]
    base = load_design("baseline")
    K = {"baseline": base.design(truth, fs=FS, bandwidth_hz=control["baseline_edge"].parameter)}
    return {name: loop_metrics(Stage(), k, FS) for name, k in K.items()}


def test_the_baseline_behaves_as_if_designed_on_the_truth(demo_dir, designed_on_the_truth):
    """The fitted model differs from the truth by about 1e-5 in frequency and 1e-4 in ``b``, so a
    design made on it must close the same loop on the stage as the design made on the truth: the
    designs are smooth maps of the model (the edge search is avoided by using the demo's edge),
    and these loop metrics move by about the same relative amount. The bounds (1e-3 relative on
    the crossovers, 0.05 dB on ||S||inf and the S*G peaks, 1 % on the closed-loop damping) are
    ten times and more that, and far below what separates the two controllers."""
    metrics = designed_on_the_truth
    control = demo_dir[1].results["control"]
    for name, true in metrics.items():
        got = control["designs"][name][2]
        assert got.stable and true.stable, name
        np.testing.assert_allclose(got.crossover_hz, true.crossover_hz, rtol=1e-3, err_msg=name)
        assert abs(got.S_peak_db - true.S_peak_db) <= 0.05, (name, got.S_peak_db, true.S_peak_db)
        np.testing.assert_allclose(got.SG_peak_db, true.SG_peak_db, atol=0.05, err_msg=name)
        assert got.min_flexible_damping == pytest.approx(true.min_flexible_damping, rel=1e-2), name


def test_the_demo_pole_placement_meets_its_specification_on_the_stage(demo_dir):
    """The default (searched) design, closed on the true stage: every target it stored is met
    (the crossover within its stored 5 % of what the design model predicted), and the
    +/-3 % mode shifts stay stable."""
    control = demo_dir[1].results["control"]
    verdicts = control["stage_verdicts"]["pole placement"]
    assert {v.target for v in verdicts} >= {"crossover_hz", "s_max_db", "flexible_damping", "robustness"}
    assert [str(v) for v in verdicts if v.met is False] == []
    assert all(m.stable for m in control["shifted"].values())


def test_the_baseline_edge_is_the_edge_of_the_truth(demo_dir, truth):
    """The edge search on the stage bisects to 0.25 Hz; designed on the truth, the same loop
    shape one search step above the demo's edge fails and the demo's edge passes."""
    from workbench.analysis import loop_metrics
    from workbench.designs import load_design
    from workbench.stage import Stage

    edge = demo_dir[1].results["control"]["baseline_edge"].parameter
    base = load_design("baseline")
    at = loop_metrics(Stage(), base.design(truth, fs=FS, bandwidth_hz=edge - 0.25), FS)
    above = loop_metrics(Stage(), base.design(truth, fs=FS, bandwidth_hz=edge + 0.5), FS)
    assert at.stable and at.S_peak_db <= 6.0
    assert not (above.stable and above.S_peak_db <= 6.0)


def test_the_demo_writes_its_files_and_report(demo_dir):
    """What ``workbench demo`` writes (the command is ``run_demo``, tests/test_cli.py)."""
    import re

    from workbench.data import load_dataset

    out = demo_dir[0]
    for name in ("dataset.npz", "identified_model.npz", "fitted_model.npz", "index.md", "index.html"):
        assert (out / name).is_file()
    md = (out / "index.md").read_text()
    for section in ("Closed-loop experiment", "Nonparametric FRF", "Closed-loop subspace identification (ORT)",
                    "Modal analysis of the identified model", "Structured modal fit", "Fitted model against the stage",
                    "Controllers designed on the fitted model, closed on the simulated stage"):
        assert f"## {section}\n" in md, section
    figs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(figs) >= 8
    for f in figs:
        data = (out / f).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    html = (out / "index.html").read_text()
    assert html.count("<img ") == len(figs) and "<table>" in html
    # the report's own numbers: the default experiment meets the FRF targets, the automatic
    # order is the stage's 16, both verdicts appear and the paper's criteria agree with PBH
    frac = float(re.search(r"lines within 1 % \(2 Hz - 3 kHz\) \| ([0-9.]+)%", md).group(1))
    assert frac >= 90.0
    assert "Automatic order **16**" in md
    assert "Paper criteria (Lemmas 1, 2): controllable yes, observable yes" in md
    assert "Exact PBH test: controllable yes, observable yes" in md
    assert "Paper criteria and exact PBH rank tests agree" in md
    assert load_dataset(out / "dataset.npz").n_experiments == 6
    # the controllers, designed on the fitted model, meet every control target on the stage
    def section(title):
        start = md.index(f"## {title}")
        end = md.find("\n## ", start + 1)
        return md[start:end if end > 0 else None]

    met = re.findall(r"\| (yes|NO) \|", section("Control targets on the simulated stage"))
    assert len(met) == 7 and "NO" not in met, met
    # the MPC's unconstrained equivalent meets the same targets; the bounded scan holds its bounds
    met = re.findall(r"\| (yes|NO) \|", section("MPC designed on the fitted model: linear equivalent"))
    assert len(met) == 6 and "NO" not in met, met   # the pole placement's specification, one row per target
    assert "NO" not in section("MPC designed on the fitted model: bounded scan")
    for name in ("controller_baseline.npz", "controller_pole_placement.npz", "controller_mpc.npz"):
        assert (out / name).is_file()
    # the fitted model file round-trips into a modal model with the stage's flexible modes
    from workbench.fit import load_fitted_model

    fitted = load_fitted_model(out / "fitted_model.npz")
    f = np.sort(fitted.frequency_hz[fitted.indices("flexible")])
    np.testing.assert_allclose(f, [918.4, 1031.5], rtol=1e-4)


#: Table columns of the report that hold names, verdicts or free text (every other column is
#: a quantity and names its unit in brackets, ``[1]`` when it has none).
NOT_QUANTITIES = {"mode", "kind", "controller", "output", "setting", "quantity", "value", "target",
                  "target (linear equivalent on the stage)", "measured", "required", "met", "not met", "targets met",
                  "stable",
                  "within bounds", "controllable (paper / PBH)", "observable (paper / PBH)", "candidate",
                  "significant"}


def table_headers(markdown: str) -> list[str]:
    """Every column header of the Markdown tables in ``markdown``."""
    import re

    lines = markdown.splitlines()
    rule = re.compile(r"^\|(\s*:?-+:?\s*\|)+$")
    return [c.strip() for head, below in zip(lines, lines[1:]) if head.startswith("|") and rule.match(below)
            for c in head.strip().strip("|").split("|")]


def test_every_table_column_of_the_report_has_a_unit(demo_dir):
    heads = table_headers((demo_dir[0] / "index.md").read_text())
    assert {"norm b [output units / (input units s^2)]", "MSD [stage units]", "MA [stage units]",
            "complexity [1]"} <= set(heads)
    missing = sorted({h for h in heads if "[" not in h} - NOT_QUANTITIES)
    assert not missing, f"table columns without a unit: {missing}"


def test_the_demo_gap_step_names_the_hidden_lowpass(demo_dir):
    """The report's gap section: the hidden 1.5 kHz amplifier low-pass is named and its cut-off
    recovered (the summary line carries the fitted effect)."""
    import re

    text = (demo_dir[0] / "index.md").read_text()
    m = re.search(r"named `(\w+)` \(lowpass:cutoff_hz=([0-9.]+)\)", text)
    assert m and m.group(1) == "actuator_lag", text[:2000]
    assert abs(float(m.group(2)) - 1500.0) < 15.0


def test_the_report_validate_and_the_sweep_show_the_same_verdicts(demo_dir, capsys):
    """One record, one check: the demo's verdicts for its pole placement on the stage (its
    report's table), ``workbench validate --json`` on the controller file it wrote, and the
    sweep's per-scenario metrics of the same controller (what the store keeps: the validation
    step of workbench.case) are the same rows, numbers included."""
    import json

    from workbench.case import validate
    from workbench.cli import main
    from workbench.controllers.files import load_controller
    from workbench.stage import Stage

    out, state = demo_dir
    ctl = state.results["control"]
    demo = [v.to_dict() for v in ctl["stage_verdicts"]["pole placement"]]
    path = ctl["paths"]["pole placement"]
    assert main(["validate", str(path), "--json", "--no-scan"]) == 0
    cli = json.loads(capsys.readouterr().out)["targets"]
    K = load_controller(path)
    sweep = validate(Stage(), K, FS, ctl["specifications"]["pole placement"].to_dict())["targets"]
    assert [r["target"] for r in demo] == [r["target"] for r in cli] == [r["target"] for r in sweep]
    for a, b, c in zip(demo, cli, sweep):
        assert a["met"] == b["met"] == c["met"], a["target"]
        assert a["required"] == b["required"] == c["required"]
        assert a["measured"] == b["measured"] == c["measured"], (a, b, c)
    # the report's table lists the same rows
    index = (out / "index.md").read_text()
    for r in demo:
        assert r["target"] in index
