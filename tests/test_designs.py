"""Regression tests of the designs on the simulated stage.

Each design (shipped in ``workbench.designs``, written out as the example scripts in
``designs/``) designs from the model fitted to a simulated closed-loop experiment (the whole
``workbench fit`` pipeline) and must meet its bandwidth and margin targets on the stage
(ZOH, one sample of computation delay).
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.analysis import loop_metrics
from workbench.effects import ModeShift
from workbench.servo import simulate_scan
from workbench.stage import Stage

FS = 1e4
ROOT = Path(__file__).resolve().parents[1]


def _script(name):
    spec = importlib.util.spec_from_file_location(f"design_{name}", ROOT / "designs" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def fitted(default_fit):
    """Model fitted to a simulated closed-loop experiment (the ``workbench fit`` pipeline:
    ORT identification, modal conversion, CasADi fits), and its model file."""
    return default_fit


@pytest.fixture(scope="module")
def baseline_edge(fitted):
    """The baseline's highest passing bandwidth (||S||inf <= 6 dB, stable) on the stage."""
    return _script("baseline").search(fitted[0])


@pytest.fixture(scope="module")
def pp(fitted):
    """The pole pattern tuned on the paper's stage (``TARGETS``), as the demo uses it."""
    script = _script("pole_placement")
    return script.design(fitted[0], **script.TARGETS)


def test_fit_recovered_the_stage(fitted):
    model = fitted[0]
    assert model.indices("rigid").size == 6
    fl = model.indices("flexible")
    assert np.allclose(model.frequency_hz[fl], [918.4, 1031.5], rtol=2e-3)


def test_baseline_script_meets_its_targets(fitted, baseline_edge):
    bl = _script("baseline")
    m = loop_metrics(Stage(), bl.design(fitted[0]), FS)
    assert m.stable and m.S_peak_db <= 6.0
    assert np.all(m.crossover_hz >= 0.97 * 80.0)
    # the edge: limited by the flexible modes near 90 Hz (its ||S||inf <= 6 dB holds by construction)
    assert 70.0 <= min(baseline_edge["crossover_hz"].values()) <= 110.0
    above = loop_metrics(Stage(), bl.design(fitted[0], bandwidth_hz=baseline_edge["bandwidth_hz"] + 1.0), FS)
    assert not (above.stable and above.S_peak_db <= 6.0)


def test_pole_placement_meets_bandwidth_and_margins(fitted, pp, baseline_edge):
    m = loop_metrics(Stage(), pp, FS)
    assert m.stable
    xo = m.crossover_hz[:3]                   # x, y, z
    assert np.all(xo >= 200.0)
    assert np.all(xo >= 2.0 * min(baseline_edge["crossover_hz"].values()))
    assert m.S_peak_db <= 6.0
    assert m.flexible_frequency_hz.size >= 4  # plant and observer pairs in 750-1250 Hz
    assert m.min_flexible_damping >= 0.1
    sg_baseline = np.array(list(baseline_edge["SG_peak_db"].values()))
    assert np.all(m.SG_peak_db <= sg_baseline - 20.0)


@pytest.mark.parametrize("scale", [0.97, 1.03])
def test_pole_placement_is_robust_to_shifted_modes(pp, scale):
    stage = Stage(effects=(ModeShift("m1", scale), ModeShift("m2", scale)))
    m = loop_metrics(stage, pp, FS)
    assert m.stable and m.S_peak_db <= 7.5


def test_pole_placement_scans_better_than_the_baseline(fitted, pp):
    bl = _script("baseline").design(fitted[0])
    s_pp = simulate_scan(Stage(), pp, fitted[0])
    s_bl = simulate_scan(Stage(), bl, fitted[0])
    assert s_pp.msd_max < s_bl.msd_max
    assert s_pp.ma_max < s_bl.ma_max


def test_scripts_and_cli_run(fitted, tmp_path):
    """Run one design script as a script, the other through `workbench design`, then validate."""
    model_file = str(fitted[1])
    out_pp = tmp_path / "pp.npz"
    tuned = [a for k, v in _script("pole_placement").TARGETS.items() for a in ("--target", f"{k}={json.dumps(v)}")]
    subprocess.run([sys.executable, str(ROOT / "designs" / "pole_placement.py"), "--model", model_file,
                    "--out", str(out_pp), *tuned], check=True, capture_output=True)
    out_bl = tmp_path / "bl.npz"
    from workbench.cli import main

    assert main(["design", str(ROOT / "designs" / "baseline.py"), "--model", model_file, "--out", str(out_bl),
                 "--target", "bandwidth_hz=60"]) == 0
    r = subprocess.run([sys.executable, "-m", "workbench", "validate", str(out_pp), "--json"], check=True,
                       capture_output=True, text=True)
    d = json.loads(r.stdout)
    for key in ("crossover_hz", "bandwidth_hz", "S_peak_db", "stable", "flexible_damping", "SG_peak_db", "ma", "msd"):
        assert key in d
    assert d["stable"] and d["flexible_damping"] >= 0.1 and min(list(d["crossover_hz"].values())[:3]) >= 200
    assert main(["validate", str(out_bl), "--plots", str(tmp_path / "plots"), "--effect",
                 "mode_shift:mode=m1,frequency_scale=0.97"]) == 0
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "loop_bode.png", "loop_shaping.png", "nyquist.png", "pole_map.png", "scan_error.png", "sensitivity_sigma.png"]
    assert main(["design", str(ROOT / "designs" / "baseline.py"), "--model", str(tmp_path / "nope.npz"),
                 "--out", str(out_bl)]) == 2


def test_script_reports_bad_targets(tmp_path):
    pp = _script("pole_placement")
    from workbench.controllers.scripts import script_main

    assert script_main(pp.design, "pp", ["--model", "paper", "--out", str(tmp_path / "k.npz"),
                                         "--target", "nonsense=3"]) == 2
    assert not (tmp_path / "k.npz").exists()


def test_baseline_search_flag_reads_the_model(monkeypatch, capsys):
    """``python -m workbench.designs.baseline --search --model paper`` runs the search on that model."""
    import workbench.designs.baseline as baseline

    monkeypatch.setattr(baseline, "search", lambda model, design: {"n_modes": model.n_modes})
    assert baseline.main(["--search", "--model", "paper"]) == 0
    assert json.loads(capsys.readouterr().out) == {"n_modes": 8}


def test_design_by_name_path_and_errors(tmp_path):
    from workbench.cli import main
    from workbench.controllers.files import load_controller_file
    from workbench.designs import design, load_design
    from workbench.errors import ConfigError, ControllerError
    from workbench.models import paper_model

    assert main(["design", "baseline", "--model", "paper", "--out", str(tmp_path / "b.npz"),
                 "--target", "bandwidth_hz=50"]) == 0
    K, meta = load_controller_file(tmp_path / "b.npz")
    assert K.name == "baseline 50 Hz" and meta["script"] == "baseline"
    assert load_design(ROOT / "designs" / "baseline.py").__name__ == "workbench_design_baseline"
    with pytest.raises(ConfigError, match="design: expected a built-in design name"):
        load_design("nonsense")
    with pytest.raises(ControllerError, match="targets: design 'baseline' rejected the targets"):
        design("baseline", paper_model(), nonsense=1)
    with pytest.raises(ControllerError, match="model: expected a ModalModel"):
        design("baseline", 42)
    assert main(["design", "nonsense", "--model", "paper", "--out", str(tmp_path / "x.npz")]) == 2


def test_shipped_design_runs_as_a_module(tmp_path):
    out = tmp_path / "pp.npz"
    r = subprocess.run([sys.executable, "-m", "workbench.designs.pole_placement", "--model", "paper",
                        "--out", str(out), "--target", "max_evaluations=30"], check=True, capture_output=True,
                       text=True)
    assert out.is_file() and "wrote" in r.stdout


def test_pole_placement_script_searches_with_its_variant():
    """The example script's own search (not the shipped design's): its payload variant is in the
    stored specification, the pattern it stores is plain JSON, and its verdicts are that record
    checked again on the design model (a short search on the paper's model)."""
    from workbench.models import paper_model
    from workbench.specification import check_targets

    mod = _script("pole_placement")
    rep = mod.design_report(paper_model(), fs=FS, max_evaluations=40)
    assert [v.name for v in rep["specification"].variants][-1] == "payload +10 %"
    json.dumps(rep["targets"])
    again = check_targets(paper_model(), rep["controller"], FS, rep["specification"])
    # the stored verdicts are the check of the stored record on the design model
    assert [(v.target, v.met) for v in again] == [(v.target, v.met) for v in rep["verdicts"]]
