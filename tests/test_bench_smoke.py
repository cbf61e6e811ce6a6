"""Smoke tests of the benchmark harness's own functions (peers optional: skipped if missing)."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from bench.datasets import (
    ROBOT_ARM_ENV,
    BenchDataset,
    closed_loop_experiment,
    multisine,
    projected_record,
    raw_record,
    robot_arm,
)
from bench.identification import BenchConfig, Budgets, benchmark, score_closed_loop, targets, to_json
from bench.methods import METHODS, run_method
from bench.metrics import continuous_modes, frf_discrete, frf_error, match_modes, simulation_vaf
from bench.report import render_markdown
from workbench.models import paper_model
from workbench.stage import Stage

FS = 10_000.0
HAVE_SIPPY = importlib.util.find_spec("sippy_unipi") is not None


def _true_discrete():
    return Stage().linear_model().c2d(1 / FS)


def test_modes_of_the_discretized_stage_are_the_paper_modes():
    pm = paper_model()
    fl = pm.indices("flexible")
    modes = continuous_modes(_true_discrete().A, 1 / FS, min_hz=50.0)
    matched = match_modes(modes, pm.frequency_hz[fl], pm.zeta[fl])
    for m in matched:  # log(z)/dt inverts the ZOH pole map exactly
        assert abs(m["frequency_error"]) < 1e-9 and abs(m["damping_error"]) < 1e-7


def test_mode_matching_reports_misses_and_uses_each_mode_once():
    ident = [dict(frequency_hz=920.0, damping_ratio=0.01)]
    out = match_modes(ident, [918.4, 1031.5], [0.0091, 0.0095])
    assert out[0]["frequency_hz"] == 920.0 and out[1]["frequency_hz"] is None
    assert out[0]["damping_error"] == pytest.approx(0.01 / 0.0091 - 1)


def test_frf_error_zero_for_truth_and_grows_with_a_mode_shift():
    m = _true_discrete()
    f = np.arange(20.0, 3000.0, 0.5)
    G0 = m.frequency_response(f)
    assert np.allclose(frf_discrete(m.A, m.B, m.C, m.D, m.dt, f), G0)
    assert frf_error(G0, G0) == 0.0
    pm = paper_model()
    shifted = pm.__class__(pm.omega * np.where(pm.omega > 0, 1.01, 1.0), pm.zeta, pm.b, pm.c_q, pm.c_v)
    s = shifted.to_statespace().c2d(1 / FS)
    e1 = frf_error(s.frequency_response(f), G0)
    shifted5 = pm.__class__(pm.omega * np.where(pm.omega > 0, 1.05, 1.0), pm.zeta, pm.b, pm.c_q, pm.c_v)
    e5 = frf_error(shifted5.to_statespace().c2d(1 / FS).frequency_response(f), G0)
    assert 0.01 < e1 < e5


def test_vaf_is_100_for_the_generating_model_from_a_nonzero_initial_state():
    rng = np.random.default_rng(1)
    A = np.array([[0.9, 0.2], [-0.2, 0.9]])
    B, C, D = np.array([[1.0], [0.5]]), np.array([[1.0, 0.0]]), np.zeros((1, 1))
    u = rng.standard_normal((300, 1))
    x = np.array([3.0, -1.0])
    y = np.empty((300, 1))
    for k in range(300):
        y[k] = C @ x
        x = A @ x + B @ u[k]
    vaf, _ = simulation_vaf(A, B, C, D, u, y)
    assert vaf == pytest.approx(100.0, abs=1e-8)
    vaf_bad, _ = simulation_vaf(A * 0.9, B, C, D, u, y)
    assert vaf_bad < 99.0


def test_stand_in_closed_loop_data_follow_the_zoh_model():
    rng = np.random.default_rng(0)
    r = np.tile(multisine(1, 200, 6, FS, (50.0, 4000.0), rng), (1, 3, 1))
    u, y = closed_loop_experiment(r, FS, rng=rng)
    m = _true_discrete()
    x, err = np.zeros(m.n_states), 0.0
    for k in range(u.shape[1]):
        err = max(err, np.abs(m.C @ x - y[0, k]).max())
        x = m.A @ x + m.B @ u[0, k]
    assert err < 1e-9 * max(1.0, np.abs(y).max())
    # the loop acts: u differs from r by the controller output
    assert np.abs(u - r).max() > 1e-3 * np.abs(r).max()


def _small_dataset() -> BenchDataset:
    rng = np.random.default_rng(2)
    r = np.tile(multisine(2, 100, 6, FS, (50.0, 4000.0), rng), (1, 4, 1))
    u, y = closed_loop_experiment(r, FS, rng=rng)
    return BenchDataset("tiny", FS, r, u, y, 100, "tiny", truth=Stage().linear_model())


def test_records_for_the_peers():
    ds = _small_dataset()
    u, y, info = raw_record(ds, max_samples=150)
    assert u.shape == (150, 6) and info["dropped_transient"] == 100
    np.testing.assert_array_equal(y, ds.y[0, -150:])
    up, yp, info = projected_record(ds)
    assert up.shape == (200, 6) and info["periods_averaged"] == 3
    np.testing.assert_allclose(yp[:100], ds.y[0, 100:].reshape(3, 100, 6).mean(axis=0))
    with pytest.raises(ValueError, match="periodic"):
        projected_record(BenchDataset("w", FS, ds.r, ds.u, ds.y, 0, "w"))


def test_robot_arm_loads(robot_arm_csv):
    ds = robot_arm()
    assert ds.u.shape == (1, 1024, 1) and ds.y.shape == (1, 1024, 1) and not ds.closed_loop
    assert ds.source == str(robot_arm_csv)


def test_robot_arm_path_is_relative_to_the_project_and_overridable(tmp_path, monkeypatch):
    from bench.datasets import project_root, robot_arm_csv

    monkeypatch.delenv(ROBOT_ARM_ENV, raising=False)
    assert (project_root() / "pyproject.toml").is_file()
    assert robot_arm_csv() == (project_root().parent / "shared" / "data" / "daisy_robot_arm.csv").resolve()
    csv = tmp_path / "arm.csv"
    csv.write_text("u,y\n" + "".join(f"{k % 3},{k % 5}\n" for k in range(1024)))
    monkeypatch.setenv(ROBOT_ARM_ENV, str(csv))
    assert robot_arm_csv() == csv and robot_arm().y.shape == (1, 1024, 1)
    monkeypatch.setenv(ROBOT_ARM_ENV, str(tmp_path / "absent.csv"))
    with pytest.raises(FileNotFoundError, match=ROBOT_ARM_ENV):
        robot_arm()


@pytest.mark.skipif(not HAVE_SIPPY, reason="peer sippy_unipi not installed (the bench extra)")
def test_isolated_worker_times_and_scores_a_peer():
    ds = _small_dataset()
    u, y, _ = raw_record(ds)
    res = run_method("sippy-n4sid", dict(fs=FS, u=u, y=y), 16, dict(horizon=20), isolate=True, timeout=300)
    assert res["error"] is None and res["A"].shape == (16, 16)
    assert res["seconds"] > 0 and res["peak_rss_mb"] >= res["base_rss_mb"] > 0
    pm = paper_model()
    fl = pm.indices("flexible")
    sc = score_closed_loop(res, ds, pm.frequency_hz[fl], pm.zeta[fl])
    assert set(sc) >= {"modes", "frf_error_rigid_1_20hz", "frf_error_flex_20_3000hz"}


def test_benchmark_document_round_trips_to_markdown():
    ds = _small_dataset()
    methods = tuple(m for m in ("sippy-n4sid", "sippy-n4sid-projected") if m in METHODS)
    cfg = BenchConfig(methods=methods, isolate=False, budgets=Budgets(olsims=300))
    doc = benchmark(cfg, datasets=[ds])
    doc2 = json.loads(to_json(doc))
    md = render_markdown(doc2)
    assert "Dataset `tiny`" in md and doc2["schema"].startswith("workbench.bench.identification/")
    t = targets(doc2)
    assert "tiny" in t and t["tiny"]["ort_flex_frf_error"] is None  # ORT not run here
    if HAVE_SIPPY:  # without the peer the document records it as unavailable (checked above: it renders)
        r = doc2["datasets"][0]["results"]["sippy-n4sid"]
        assert r["record"]["samples"] == 300 and "peak_alloc_mb" in r
    else:
        assert "sippy-n4sid" in doc2["unavailable"]


def test_run_render_writes_markdown_from_json(tmp_path):
    from bench.run import main

    ds = _small_dataset()
    doc = benchmark(BenchConfig(methods=(), isolate=False), datasets=[ds])
    js, md = tmp_path / "r.json", tmp_path / "b.md"
    js.write_text(to_json(doc))
    assert main(["--render", "--out", str(js), "--markdown", str(md)]) == 0
    assert md.read_text() == render_markdown(json.loads(js.read_text()))
