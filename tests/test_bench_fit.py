"""Smoke tests of the structured-fit benchmark (bench.fit) on a short closed-loop experiment."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from bench.datasets import BenchDataset, closed_loop_experiment, multisine
from bench.fit import FitBenchConfig, fit_benchmark, peer_rows, render_fit_markdown, rigid_b_error, score_modal, to_json
from workbench.models import paper_model
from workbench.stage import Stage

FS = 10_000.0


@pytest.fixture(scope="module")
def short_dataset() -> BenchDataset:
    """6 experiments x 4 periods of 1000 samples (10 Hz lines), 0.1 % measurement noise."""
    rng = np.random.default_rng(3)
    r = np.tile(multisine(6, 1000, 6, FS, (1.0, 4000.0), rng), (1, 4, 1))
    u, y = closed_loop_experiment(r, FS, rng=rng)
    y = y + 1e-3 * np.sqrt(np.mean(y**2, axis=(0, 1))) * rng.standard_normal(y.shape)
    return BenchDataset("short", FS, r, u, y, 1000, "short test experiment", truth=Stage().linear_model())


@pytest.fixture(scope="module")
def doc(short_dataset) -> dict:
    fake_peers = {"created": "then", "datasets": [dict(
        name="short", n_samples=short_dataset.n_samples, n_experiments=short_dataset.n_experiments,
        period=short_dataset.period, description=short_dataset.description,
        results={"ort": dict(label="ORT"), "peer-x": dict(label="Peer X", record=dict(samples=100), modes=[],
                                                          frf_error_rigid_1_20hz=0.5, frf_error_flex_20_3000hz=0.25,
                                                          seconds=1.0, error=None)})]}
    d = fit_benchmark(FitBenchConfig(), datasets=[short_dataset], identification_doc=fake_peers)
    return json.loads(to_json(d))


def test_rigid_b_error_is_the_worst_relative_row():
    pm = paper_model()
    assert rigid_b_error(pm, pm) == 0.0
    rig = pm.indices("rigid")
    b = pm.b.copy()
    b[rig[2]] *= 1.1
    b[rig[4]] *= 0.97
    assert rigid_b_error(dataclasses.replace(pm, b=b), pm) == pytest.approx(0.1, rel=1e-12)
    assert rigid_b_error(pm.select(pm.indices("flexible")), pm) is None


def test_the_true_model_scores_zero(short_dataset):
    pm = paper_model()
    fl = pm.indices("flexible")
    s = score_modal(pm, short_dataset, pm, pm.frequency_hz[fl], pm.zeta[fl])
    assert s["frf_error_rigid_1_20hz"] < 1e-9 and s["frf_error_flex_20_3000hz"] < 1e-9
    assert s["max_frequency_error"] < 1e-9 and s["max_damping_error"] < 1e-6 and s["rigid_b_error"] == 0.0


def test_chain_recovers_the_stage_and_the_refinement_improves_on_ort(doc):
    d = doc["datasets"][0]
    rows = d["rows"]
    assert list(rows) == ["ort", "modal", "fit_1", "fit_2"]
    assert rows["ort"]["rigid_b_error"] is None and rows["modal"]["rigid_b_error"] is not None
    ref = rows["fit_2"]
    assert ref["max_frequency_error"] < 1e-3 and ref["max_damping_error"] < 0.05
    assert ref["rigid_b_error"] < 0.05 and ref["n_rigid"] == 6
    for band in ("frf_error_rigid_1_20hz", "frf_error_flex_20_3000hz"):
        assert ref[band] < rows["ort"][band]
    assert d["converged"] and set(d["seconds"]) >= {"frf", "identify", "modal", "fit_1", "fit_2"}
    assert all(v > 0 for k, v in d["seconds"].items() if k != "start")
    for u, m in zip(d["uncertainty"], ref["modes"]):  # the reported std next to the actual error
        assert u["frequency_hz_std"] > 0 and u["damping_ratio_std"] > 0
        assert u["frequency_error_hz"] == pytest.approx(u["frequency_hz"] - u["true_hz"])
        assert u["frequency_hz"] == pytest.approx(m["frequency_hz"])


def test_peer_rows_are_copied_and_rendered(doc):
    d = doc["datasets"][0]
    assert list(d["peers"]) == ["peer-x"] and d["peers_from"]["same_dataset"]
    assert peer_rows(None, "short") == {}
    md = render_fit_markdown(doc)
    assert "Dataset `short` (fit)" in md and "Peer X (peer, 100 samples)" in md and "| 50 | 25 | 1 |" in md
    assert "`white`" in md  # the out-of-scope datasets are named


def test_render_composes_both_sections(tmp_path, doc):
    from bench.identification import BenchConfig, benchmark
    from bench.identification import to_json as id_json
    from bench.report import render_markdown
    from bench.run import main

    ds = BenchDataset("tiny", FS, np.zeros((1, 20, 6)), np.zeros((1, 20, 6)), np.zeros((1, 20, 6)), 0, "tiny")
    idoc = benchmark(BenchConfig(methods=(), isolate=False), datasets=[ds])
    js, md = tmp_path / "identification.json", tmp_path / "b.md"
    js.write_text(id_json(idoc))
    (tmp_path / "fit.json").write_text(to_json(doc))
    assert main(["--render", "--out", str(js), "--markdown", str(md)]) == 0
    text = md.read_text()
    assert text == render_markdown(json.loads(js.read_text())) + "\n" + render_fit_markdown(doc)
