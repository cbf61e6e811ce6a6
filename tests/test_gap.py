"""The gap workflow's parts: the noise model, the tests, the errors, the CLI and the report."""

from __future__ import annotations

import json
import subprocess
import sys

import gap_cases as C
import numpy as np
import pytest
import realistic

from workbench import effects as fx
from workbench.data import save_dataset
from workbench.errors import ConfigError, DatasetError, WorkbenchError
from workbench.frf import estimate_frf
from workbench.gap import EFFECT_NAMES, GapLines, GapSettings, find_gap, lattice_step, stage_response
from workbench.gap.nonlinear import distortion_test
from workbench.models import paper_model


@pytest.fixture(scope="module")
def clean():
    return realistic.dataset("a", 7, period=C.PERIODS["a"])


@pytest.fixture(scope="module")
def delayed():
    return realistic.dataset("b", 8, fx.InputDelay(1.5 / 12000.0), fx.ModeShift("m2", frequency_scale=0.97),
                             period=C.PERIODS["b"])


def test_true_model_is_consistent_and_a_wrong_one_is_not(clean):
    """The noise model: the true stage's normalised residual is about 1, a 3 % mode shift is far off."""
    lines = GapLines(estimate_frf(clean))
    G_true = stage_response(paper_model(), (), lines.f_hz, 1 / lines.fs)
    G_wrong = stage_response(paper_model(), (fx.ModeShift("m1", frequency_scale=0.97),), lines.f_hz, 1 / lines.fs)
    assert 0.85 < lines.normalised(G_true) < 1.15
    assert lines.consistency(G_true) > 0.001
    assert lines.normalised(G_wrong) > 3
    assert lines.consistency(G_wrong) < 1e-6


def test_lattice_and_distortion_tests_are_silent_on_linear_data(clean):
    assert all(np.isnan(lattice_step(clean.y[..., a])) for a in range(clean.n_outputs))
    rows, distorted = distortion_test(estimate_frf(clean), 0.01)
    assert rows and not distorted
    q = fx.Quantization(3e-4)
    ds = realistic.dataset("a", 7, q, period=C.PERIODS["a"])
    assert lattice_step(ds.y[..., 0]) == pytest.approx(3e-4, rel=1e-9)


def test_two_effects_one_after_the_other_with_json_augmented_model_and_plots(tmp_path, delayed):
    """The CLI on a 12 kHz full multisine with a 1.5-sample delay and a 3 % shift of m2: both named,
    the augmented model written, read back and closer to the true plant than the nominal one."""
    data = save_dataset(tmp_path / "d.npz", delayed)
    out = tmp_path / "aug.npz"
    proc = subprocess.run([sys.executable, "-m", "workbench", "gap", str(data), "--json", "--out", str(out),
                           "--plots", str(tmp_path / "figs")], capture_output=True, text=True, check=True)
    res = json.loads(proc.stdout)
    assert set(res) >= {"effect", "parameters", "parameter_std", "effects", "gap_before", "gap_after", "candidates"}
    assert res["effect"] in EFFECT_NAMES
    named = [e["effect"] for e in res["effects"]]
    assert set(named) == {"time_delay", "mode_shift"}
    delay = next(e for e in res["effects"] if e["effect"] == "time_delay")
    assert delay["parameters"]["seconds"] == pytest.approx(1.5 / 12000, abs=4 * delay["parameter_std"]["seconds"]
                                                           + 1e-7)
    assert res["gap_after"]["normalised_residual"] < 1.3 < 10 < res["gap_before"]["normalised_residual"]
    assert all({"effect", "score", "p_value"} <= set(c) for c in res["candidates"])
    assert {p.name for p in (tmp_path / "figs").iterdir()} == {"gap_lines.png", "gap_cells.png",
                                                               "gap_candidates.png"}
    from workbench.fit.files import load_model

    model = load_model(out)
    f = np.arange(10.0, 3000.0, 10.0)
    hidden = tuple(fx.parse_effect(e) for e in ("delay:seconds=0.000125", "mode_shift:mode=m2,frequency_scale=0.97"))
    truth = C.true_response(hidden, f, 12000.0)
    ss = model.to_statespace() if hasattr(model, "to_statespace") else model
    G_aug = ss.c2d(1 / 12000.0).frequency_response(f)
    G_nom = paper_model().to_statespace().c2d(1 / 12000.0).frequency_response(f)
    assert C.frf_gap(G_aug, truth, f) < 0.05 * C.frf_gap(G_nom, truth, f)


def test_bad_input_is_refused_with_the_argument_named(clean):
    with pytest.raises(ConfigError, match="alpha"):
        GapSettings(alpha=2.0)
    with pytest.raises(ConfigError, match="effects: expected names"):
        GapSettings(effects=("delay",))
    with pytest.raises(ConfigError, match="max_effects"):
        GapSettings(max_effects=0)
    with pytest.raises(ConfigError, match="model: expected a ModalModel"):
        find_gap(clean, paper_model().to_statespace())
    with pytest.raises(DatasetError, match="outputs"):
        find_gap(clean, paper_model().select([0, 1, 2]).__class__(
            omega=[0.0], zeta=[0.0], b=np.ones((1, 6)), c_q=np.ones((2, 1)), c_v=np.zeros((2, 1))))
    with pytest.raises(WorkbenchError, match="period"):
        find_gap(clean.replace(period=0))


def test_report_section_renders(tmp_path, delayed):
    from workbench.report import Report
    from workbench.sections import add_gap_section

    res = find_gap(delayed, settings=GapSettings(max_effects=1))
    assert res.effects == ("time_delay",)          # one round only: the larger effect first
    rep = Report("gap")
    add_gap_section(rep, res)
    path = rep.write(tmp_path)
    text = path.read_text() if path.is_file() else (tmp_path / "report.md").read_text()
    assert "time_delay" in text
    assert len(list(tmp_path.rglob("*.png"))) == 3


def test_the_extra_mode_candidate_s_fast_response_is_the_stage_s(clean):
    """The extra mode's response reuses one basis per frequency and damping (it is bilinear in
    ``b`` and ``c_q``): at its starts and at perturbed points, the same response as the stage
    built with the mode, behind a chain of a fractional delay, a low-pass and a gain error."""
    from workbench.gap.candidates import Context, linear_candidates
    from workbench.gap.workflow import measured_lines

    model, lines, _ = measured_lines(clean)
    found = (fx.InputDelay(0.7 / lines.fs), fx.ActuatorLowpass(3000.0, inputs=(2,)),
             fx.ActuatorGainError([1.0, 1.05, 1.0, 0.97, 1.0, 1.0]))
    ctx = Context(lines, model, found, stage_response(model, found, lines.f_hz, 1.0 / lines.fs))
    (cand,) = linear_candidates(ctx, effects=("extra_mode",))
    assert cand.starts
    rng = np.random.default_rng(3)
    for x0 in cand.starts:
        for x in (x0, x0 + 0.05 * rng.standard_normal(x0.size)):
            fast, full = cand.response(ctx, x), ctx.response((cand.build(x),))
            assert np.abs(fast - full).max() <= 1e-9 * np.abs(full - ctx.G).max()
