"""Validation on any plant and design by what engineers specify.

``workbench design`` on plants that are not the paper's stage (no rigid modes, SISO, 3x3 at
2 kHz), ``workbench validate --plant`` on model files with the targets stored in the
controller, the margins, the damping band taken from the plant's own modes, the scan
options, the target list of ``design``, explicit poles, and the stage with an extra weakly
controllable 1400 Hz mode.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from workbench.analysis import flexible_bands, loop_metrics
from workbench.cli import main
from workbench.controllers.files import load_controller_file
from workbench.controllers.pole_placement import DesignWarning, PolePattern, pole_placement_design
from workbench.designs import pole_placement as pp
from workbench.effects import ExtraMode
from workbench.fit.files import save_model
from workbench.modelfile import save_model as save_statespace
from workbench.models import ModalModel, StateSpaceModel, paper_model
from workbench.specification import check_targets
from workbench.stage import Stage

#: The paper's stage with an extra, weakly controllable mode at 1400 Hz.
EXTRA_1400 = ExtraMode(1400.0, 0.01, b=[2e4, -1e4, 3e4, 2e4, -4e4, 1e4], c_q=[0.05, -0.1, 0.3, 0.2, -0.4, 0.1])


def _modal(f_hz, zeta, b, c_q, kinds):
    c_q = np.asarray(c_q, float)
    return ModalModel(2 * np.pi * np.asarray(f_hz, float), np.asarray(zeta, float), np.asarray(b, float), c_q,
                      np.zeros_like(c_q), kinds=kinds)


#: Three plants that are not the paper's stage, with their sample rates.
PLANTS = {
    # 2 inputs, 3 outputs, three flexible modes, no rigid mode
    "flexible_2x3": (_modal([53.4, 102.8, 240.0], [0.01, 0.015, 0.02], [[1.0, 0.4], [0.5, -1.0], [0.3, 0.8]],
                            [[1e-3, 5e-4, 2e-4], [8e-4, -6e-4, 3e-4], [2e-4, 1e-4, -4e-4]], ["flexible"] * 3), 2000.0),
    # a SISO mass with one flexible mode
    "siso": (_modal([0.0, 300.0], [0.0, 0.01], [[2.0], [1.5]], [[1.0, 0.8]], ["rigid", "flexible"]), 5000.0),
    # 3x3, two rigid and two flexible modes, 2 kHz
    "stage_3x3": (_modal([0.0, 0.0, 150.0, 400.0], [0.0, 0.0, 0.01, 0.02],
                         [[1.0, 0.2, 0.1], [0.1, 1.0, 0.3], [0.5, -0.3, 0.8], [0.2, 0.6, -0.5]],
                         [[1, 0, 0.5, 0.2], [0, 1, -0.4, 0.3], [0.5, 0.5, 0.3, -0.6]],
                         ["rigid", "rigid", "flexible", "flexible"]), 2000.0),
}


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    """Each plant as a model file (with its rate), the default pole placement designed on it
    by `workbench design`, and the controller file."""
    out = {}
    root = tmp_path_factory.mktemp("plants")
    for name, (model, fs) in PLANTS.items():
        plant = save_model(root / f"{name}.npz", model, metadata={"fs": fs})
        ctrl = root / f"{name}_pp.npz"
        code = main(["design", "pole_placement", "--model", str(plant), "--out", str(ctrl), "--check",
                     "--target", "max_evaluations=120"])
        out[name] = (model, fs, plant, ctrl, code)
    return out


@pytest.mark.parametrize("name", list(PLANTS))
def test_design_then_validate_meets_its_own_targets(designed, name, capsys):
    """``design --check`` and ``validate --plant MODEL --check`` agree: exit 0 with every stored
    target met on the design model, or 1 with the missed target named in both."""
    model, fs, plant, ctrl, code = designed[name]
    K, meta = load_controller_file(ctrl)
    assert np.isclose(1 / K.dt, fs) and meta["fs"] == fs            # designed at the model's rate
    spec = meta["specification"]
    assert spec["s_max_db"] == 6.0
    assert (spec["crossover_hz"] or 0) > 0 or not model.indices("rigid").size
    capsys.readouterr()
    assert main(["validate", str(ctrl), "--plant", str(plant), "--check", "--json"]) == code
    d = json.loads(capsys.readouterr().out)
    assert {t["target"] for t in d["targets"]} >= {"s_max_db", "robustness"}
    design_missed = {t["target"] for t in meta["design_verdicts"] if t["met"] is False}
    assert {t["target"] for t in d["targets"] if t["met"] is False} == design_missed
    assert d["targets_met"] == (code == 0) and (code == 0) == (not design_missed)
    assert d["stable"] and d["ma"] is None   # no scan on a model
    assert set(d["gain_margin_db"]) == set(model.output_names) == set(d["disk_margin"])
    assert len(d["flexible_bands_hz"]) >= 1 and 0 < d["disk_margin_mimo"] < 2
    # plain text: one row per loop, every target met / not met
    assert main(["validate", str(ctrl), "--plant", str(plant)]) == 0
    text = capsys.readouterr().out
    assert ("NOT MET" in text) == bool(design_missed)
    assert all(f"  {o} " in text for o in model.output_names)


def test_validate_check_fails_where_the_target_cannot_be_met(designed, tmp_path, capsys):
    import dataclasses

    model, fs, _, ctrl, _ = designed["siso"]
    heavy = save_model(tmp_path / "heavier.npz", dataclasses.replace(model, b=model.b * 0.25), metadata={"fs": fs})
    capsys.readouterr()
    assert main(["validate", str(ctrl), "--plant", str(heavy)]) == 0   # stable: no --check, no failure
    assert "NOT MET" in capsys.readouterr().out
    assert main(["validate", str(ctrl), "--plant", str(heavy), "--check", "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert not d["targets_met"]
    assert {t["target"] for t in d["targets"] if t["met"] is False} >= {"crossover_hz"}


def test_validate_a_users_own_state_space_model_and_rate_checks(designed, tmp_path, capsys):
    model, fs, _, ctrl, _ = designed["flexible_2x3"]
    own = save_statespace(tmp_path / "own.npz", model.to_statespace(), metadata={"fs": fs})
    capsys.readouterr()
    assert main(["validate", str(ctrl), "--plant", str(own), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    # the bands come from the model's own poles: 53.4, 102.8 and 240 Hz, each +/- 20 %
    assert d["flexible_bands_hz"] == [list(b) for b in flexible_bands([53.4, 102.8, 240.0])]
    rob = [t for t in d["targets"] if t["target"] == "robustness"][0]
    assert rob["met"] is None and "not evaluated" in rob["measured"]
    # a discrete model with a feedthrough (as identified models have), recording its rigid tolerance
    ss = model.to_statespace().c2d(1 / fs)
    with_d = StateSpaceModel(ss.A, ss.B, ss.C, np.full(ss.D.shape, 1e-12), ss.dt)
    ident = save_statespace(tmp_path / "ident.npz", with_d, metadata={"rigid_tol_hz": 60.0})
    assert main(["validate", str(ctrl), "--plant", str(ident), "--json"]) == 0
    d2 = json.loads(capsys.readouterr().out)
    assert d2["stable"] and abs(d2["S_peak_db"] - d["S_peak_db"]) < 0.1
    assert d2["flexible_bands_hz"] == [list(b) for b in flexible_bands([102.8, 240.0])]   # 53.4 Hz < 60 Hz
    # a controller made at another rate than the plant model's is refused
    fast = tmp_path / "fast.npz"
    assert main(["design", "pole_placement", "--model", str(designed["flexible_2x3"][2]), "--out", str(fast),
                 "--target", "fs=4000", "--target", "max_evaluations=20"]) == 0
    capsys.readouterr()
    assert main(["validate", str(fast), "--plant", str(own)]) == 2
    err = capsys.readouterr().err
    assert "expected the plant model's sample rate 2000 Hz, got a controller at 4000 Hz" in err
    # channel counts must match; stage effects do not go with a model plant
    assert main(["validate", str(designed["siso"][3]), "--plant", str(own)]) == 2
    assert "expected 3 inputs and 2 outputs" in capsys.readouterr().err
    assert main(["validate", str(ctrl), "--plant", str(own), "--effect", "delay:seconds=1e-4"]) == 2
    assert "--effect: expected no stage effects with --plant" in capsys.readouterr().err


def test_design_lists_its_targets_and_names_bad_values(tmp_path, capsys):
    assert main(["design", "pole_placement", "--list-targets"]) == 0
    text = capsys.readouterr().out
    for name in (*PolePattern.fields(), *pp.SPECIFICATION):
        assert f"  {name} " in text, name
    assert re.search(r"  s_max_db +\[dB\] +\|\|S\|\|inf limit.*; default 6.0", text)
    assert re.search(r"  rigid_damping +\[1\] .*; default searched from 0.8 \(explicit pattern: 0.7\)", text)
    assert main(["design", "baseline", "--list-targets"]) == 0
    assert "crossover_hz" in capsys.readouterr().out
    out = tmp_path / "k.npz"
    assert main(["design", "pole_placement", "--model", "paper", "--out", str(out), "--target",
                 "bandwidth_hz=abc"]) == 2
    assert "bandwidth_hz: expected a number, got 'abc'" in capsys.readouterr().err
    assert main(["design", "pole_placement", "--model", "paper", "--out", str(out), "--target",
                 "crossover_hz=fast"]) == 2
    assert "crossover_hz: expected a number, got 'fast'" in capsys.readouterr().err
    assert main(["design", "pole_placement", "--model", "paper", "--out", str(out), "--target", "nonsense=1"]) == 2
    assert "nonsense: not a pole-placement target" in capsys.readouterr().err
    assert not out.exists()


def test_explicit_poles_are_placed():
    model = paper_model()
    rigid = [(150.0 + 5 * k, 0.8) for k in range(6)]
    flex = [(900.0, 0.3), (1040.0, 0.25)]
    d = pole_placement_design(model, 1e4, rigid_poles=rigid, flexible_poles=flex, observer_poles=[(918.4, 0.3)] * 2)
    s = np.log(d.feedback_poles) * 1e4
    for f, z in rigid + flex:
        w = 2 * np.pi * f
        target = complex(-z * w, w * np.sqrt(1 - z * z))
        assert np.min(np.abs(s - target)) < 1e-6 * w
    assert d.targets.bandwidth_hz == 150.0
    # one pair asked for on every axis: spread by 1 % per earlier repetition, six distinct pairs
    same = pole_placement_design(model, 1e4, rigid_poles=[(100.0, 0.8)] * 6)
    f = np.sort(np.abs(np.log(same.feedback_poles) * 1e4) / (2 * np.pi))
    for k in range(6):
        assert np.min(np.abs(f - 100.0 * (1 + 0.01 * k))) < 1e-6 * 100.0
    with pytest.raises(Exception, match="rigid_poles: expected 6 \\[frequency_hz, damping\\] pairs"):
        pole_placement_design(model, 1e4, rigid_poles=rigid[:2])
    with pytest.raises(Exception, match="flexible_poles: expected a list of \\[frequency_hz, damping\\] pairs"):
        pole_placement_design(model, 1e4, bandwidth_hz=150.0, flexible_poles=[900.0, 0.3])


def test_design_warns_when_its_model_predicts_the_target_missed(tmp_path, capsys):
    """A crossover the model cannot give at 6 dB: the best design is stored, the warning names
    the missed target and by how much, and ``--check`` exits 1 (never an error)."""
    with pytest.warns(DesignWarning, match=r"crossover_hz: the design model misses the target by [0-9.]+"):
        pp.design(paper_model(), crossover_hz=350.0, max_evaluations=40)
    out = tmp_path / "k.npz"
    assert main(["design", "pole_placement", "--model", "paper", "--out", str(out), "--target", "crossover_hz=350",
                 "--target", "max_evaluations=40", "--check"]) == 1
    assert "warning: crossover_hz: the design model misses the target" in capsys.readouterr().err
    assert out.exists()


def test_explicit_pattern_on_the_stage_with_an_extra_1400_hz_mode():
    """The pattern tuned on the paper's stage, designed on a model that has a weakly
    controllable 1400 Hz mode: its own check on that model names what it misses."""
    stage = Stage(effects=(EXTRA_1400,))
    model = stage.linear_modal()
    with pytest.warns(DesignWarning, match="misses the target"):
        rep = pp.design_report(model, **pp.TARGETS)
    bad = {v.target for v in rep["verdicts"] if v.met is False}
    assert "s_max_db" in bad
    tuned = loop_metrics(stage, rep["controller"], 1e4)
    assert tuned.S_peak_db > 15.0
    # the same verdicts on the true stage (the design model is the stage here)
    again = check_targets(stage, rep["controller"], 1e4, rep["specification"])
    assert [v.met for v in again] == [v.met for v in rep["verdicts"]]
    # the 1400 Hz mode lies inside the damping band the metrics use
    assert any(lo <= 1400.0 <= hi for lo, hi in tuned.flexible_bands_hz)


def test_validate_on_the_stage_with_scan_options(tmp_path, capsys):
    ctrl = tmp_path / "bl.npz"
    assert main(["design", "baseline", "--model", "paper", "--out", str(ctrl), "--target", "crossover_hz=60"]) == 0
    capsys.readouterr()
    assert main(["validate", str(ctrl), "--json", "--check", "--scan-axis", "x", "--window-ms", "1",
                 "--effect", "extra_mode:frequency_hz=1400,damping=0.01,b=2e4;-1e4;3e4;2e4;-4e4;1e4,"
                             "c_q=0.05;-0.1;0.3;0.2;-0.4;0.1"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["scan_axis"] == "x" and d["window_samples"] == 10 and d["msd"] > 0
    assert d["flexible_bands_hz"][-1][1] == pytest.approx(1680.0)   # 1400 Hz + 20 %
    assert d["targets_met"] and d["phase_margin_deg"]["x"] > 20
    assert main(["validate", str(ctrl), "--no-scan", "--band-margin", "0.05", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["flexible_bands_hz"] == [[872.48, 964.32], [979.925, 1083.075]]
