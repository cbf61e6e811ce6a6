"""The one orchestration (workbench.case): a case is the steps run by hand, the sweep's scenario
is a case, and bad cases are refused naming the argument.

The cases are not the demo's: an 8 kHz experiment with 6.25 Hz lines and 2 % noise on the stage
with a 0.8 payload, validated on the stage with its flexible modes 3 % lower.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench import effects as fx
from workbench.case import Case, run_case, specification_of, validate
from workbench.errors import ConfigError
from workbench.experiment import ExperimentConfig
from workbench.models import paper_model
from workbench.stage import Stage

CFG = ExperimentConfig(fs=8000.0, period=1280, n_periods=4, n_transient=1, band=(2.0, 3000.0), noise=0.02)
STAGE = Stage(effects=(fx.Payload(0.8),))
TRUE = STAGE.with_effects(fx.ModeShift("m1", frequency_scale=0.97), fx.ModeShift("m2", frequency_scale=0.97))


@pytest.fixture(scope="module")
def case_result():
    case = Case(STAGE, experiment=CFG, seed=11, fit={"refine": "frf"}, design="baseline",
                targets={"bandwidth_hz": 70.0}, validate_on=TRUE, validation={"s_max_db": 7.0})
    return case, run_case(case)


def test_a_case_is_its_steps_run_by_hand(case_result):
    """Experiment -> fit -> design -> validation by hand, with the same seed: the same data, model,
    controller and metrics (the orchestration adds nothing and drops nothing)."""
    from workbench.designs import load_design
    from workbench.experiment import run_experiment
    from workbench.fit import fit_dataset

    case, res = case_result
    ds = run_experiment(STAGE, CFG, rng=11)
    np.testing.assert_array_equal(res.dataset.y, ds.y)
    fitted = fit_dataset(ds, refine="frf")
    np.testing.assert_array_equal(res.model.omega, fitted.result.model.omega)
    K = load_design("baseline").design(fitted.result.model, fs=8000.0, bandwidth_hz=70.0)
    np.testing.assert_array_equal(res.controller.Ak, K.Ak)
    spec = specification_of(res.design, {"s_max_db": 7.0})
    assert spec.s_max_db == 7.0
    assert validate(TRUE, K, 8000.0, spec) == res.metrics
    assert list(res.seconds) == ["experiment", "fit", "design", "validation"]
    # the validation is on the drifted stage, not the experiment's: its damping poles moved 3 %
    nominal = validate(STAGE, K, 8000.0, spec)
    f_true = [p["frequency_hz"] for p in res.metrics["flexible_poles"]]
    f_nom = [p["frequency_hz"] for p in nominal["flexible_poles"]]
    assert f_true and np.all(np.abs(np.array(f_true) / np.array(f_nom) - 0.97) < 0.01)


def test_steps_stop_where_asked_and_a_dataset_or_model_skips_the_experiment(case_result):
    case, res = case_result
    fit_only = run_case(dataclasses.replace(case, dataset=res.dataset), until="fit")
    assert "experiment" not in fit_only.seconds and fit_only.design is None and fit_only.metrics is None
    np.testing.assert_array_equal(fit_only.model.omega, res.model.omega)
    on_model = run_case(Case(model=paper_model(), fs=8000.0, design="baseline", targets={"bandwidth_hz": 70.0},
                             validate_on=Stage()))
    assert on_model.dataset is None and on_model.fitted is None and on_model.metrics["stable"]


def test_a_sweep_scenario_is_a_case(tmp_path):
    """The sweep stores what the case gives: one scenario of a file and the case built from the
    same settings (the sweep fits the delay by default) have the same metrics (crossovers,
    ||S||inf, verdicts)."""
    from workbench.sweep import load_spec, run_sweep
    from workbench.sweep.store import ResultStore

    (tmp_path / "one.toml").write_text("""
[sweep]
name = "one case"
[base]
seed = 5
design = "baseline"
targets = { bandwidth_hz = 70.0 }
payload = 0.8
after_fit = ["drift"]
frequency_scale = 0.97
[base.experiment]
fs = 8000.0
period = 1280
n_periods = 4
n_transient = 1
band = [2.0, 3000.0]
noise = 0.02
[base.validation]
s_max_db = 7.0
""")
    spec = load_spec(tmp_path / "one.toml")
    run_sweep(spec, tmp_path / "one.sqlite", workers=1, progress=False)
    with ResultStore(tmp_path / "one.sqlite") as db:
        (row,) = db.rows(spec.ids)
    assert row.status == "ok", row.error
    stored = row.metrics
    case = Case(STAGE, experiment=CFG, seed=5, fit={"order": None, "fit_delay": True, "refine": "auto"},
                design="baseline", targets={"bandwidth_hz": 70.0}, validate_on=TRUE,
                validation={"s_max_db": 7.0})
    metrics = run_case(case).metrics
    for key in ("crossover_hz", "S_peak_db", "stable", "flexible_damping_min", "targets", "targets_met"):
        assert stored[key] == metrics[key], key


@pytest.mark.parametrize("kwargs, until, match", [
    ({"model": paper_model()}, "validation", "fs: expected the controller rate"),
    ({"stage": paper_model()}, "validation", "stage: expected a Stage"),
    ({"validation": {"s_max": 6.0}}, "validation", "validation: unknown key 's_max'"),
    ({}, "design_and_more", "until: expected one of experiment, fit, design, validation"),
    ({"model": paper_model(), "fs": -1.0}, "validation", "fs: expected a rate > 0 Hz"),
])
def test_bad_cases_are_refused_naming_the_argument(kwargs, until, match):
    with pytest.raises(ConfigError, match=match):
        run_case(Case(**kwargs), until=until)
