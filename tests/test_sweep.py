"""Scenario sweeps: the file's checks, stable ids, the store, the two back ends, a killed and
resumed sweep, and the closed-loop bandwidth regressions as a sweep."""

from __future__ import annotations

import copy
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from workbench.cli import main
from workbench.sweep import (
    ResultStore,
    ScenarioError,
    load_spec,
    parse_spec,
    run_sweep,
    scenario_id,
    target_failures,
    write_summary,
)
from workbench.sweep.store import COLUMNS

ROOT = Path(__file__).resolve().parent.parent
REGRESSION = ROOT / "scenarios" / "bandwidth_regression.toml"

#: Four tiny scenarios (4 kHz, 0.25 s periods; about 2 s each): two run, two fail in the design.
TINY = """
[sweep]
name = "tiny"
[base]
design = "baseline"
targets = { crossover_hz = 60.0 }
[base.experiment]
fs = 4000.0
period = 1000
n_periods = 4
n_transient = 1
band = [2.0, 1600.0]
[base.validation]
robust_shift = 0.0
[axes]
payload = [1.0, 0.8]
targets.crossover_hz = [60.0, -1.0]
"""


def _numbers_equal(a, b, path="") -> None:
    """Equal JSON values, floats within 1e-9 relative."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            _numbers_equal(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _numbers_equal(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-300), path
    else:
        assert a == b, path


def _same_results(rows_a, rows_b) -> None:
    a = {r.scenario_id: r for r in rows_a}
    b = {r.scenario_id: r for r in rows_b}
    assert set(a) == set(b)
    for sid in a:
        assert a[sid].status == b[sid].status, sid
        assert a[sid].error == b[sid].error, sid
        assert a[sid].params == b[sid].params, sid
        _numbers_equal(a[sid].metrics, b[sid].metrics, sid)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny file and its uninterrupted run on the local pool (2 workers)."""
    d = tmp_path_factory.mktemp("tiny")
    path = d / "tiny.toml"
    path.write_text(TINY)
    spec = load_spec(path)
    store = d / "pool.sqlite"
    outcome = run_sweep(spec, store, workers=2, progress=False)
    with ResultStore(store) as db:
        rows = db.rows(spec.ids)
    return path, spec, outcome, rows


# -- the file's checks ----------------------------------------------------------------------------
BASE = {"base": {"design": "baseline", "targets": {"crossover_hz": 60.0}},
        "axes": {"payload": [1.0, 0.8], "delay_s": [0.0, 1e-4]}}


def _with(change) -> dict:
    doc = copy.deepcopy(BASE)
    change(doc)
    return doc


@pytest.mark.parametrize("change, key, words", [
    (lambda d: d.update(extra={}), "file", ["unknown key 'extra'", "sweep, base, axes"]),
    (lambda d: d["base"].update(payloadd=1.0), "base", ["unknown key 'payloadd'", "payload", "delay_s", "design"]),
    (lambda d: d["base"].update(experiment={"periods": 3}), "base.experiment",
     ["unknown key 'periods'", "n_periods", "period"]),
    (lambda d: d["axes"].update(modes={"m1": {"freq": [1.0]}}), "axes.modes.m1", ["unknown key 'freq'",
                                                                                 "frequency_scale"]),
    (lambda d: d.update(sweep={"samplng": "grid"}), "sweep", ["unknown key 'samplng'", "sampling"]),
    (lambda d: d["base"].update(validation={"s_max": 6.0}), "base.validation", ["unknown key 's_max'", "s_max_db"]),
    (lambda d: d["base"].update({"modes.m2.damping": 2.0}), "base.modes.m2", ["unknown key 'damping'",
                                                                               "damping_scale"]),
    (lambda d: d["base"].update(fit={"refine": "lm"}), "base.fit.refine", ["expected one of auto, sml, frf", "'lm'"]),
    (lambda d: d["base"].update(experiment={"shaping": 1}), "base.experiment.shaping", ["expected true or false"]),
    (lambda d: d["base"].update(payload="heavy"), "base.payload", ["expected a number > 0", "'heavy'"]),
    (lambda d: d["base"].update(experiment={"period": 2.5}), "base.experiment.period", ["expected an integer"]),
    (lambda d: d["axes"].update(delay_s=[0.0, "1e-4"]), "axes.delay_s[1]", ["expected a number >= 0"]),
    (lambda d: d["axes"].update(payload=1.0), "axes.payload", ["expected a list of values"]),
    (lambda d: d["axes"].update(payload=[]), "axes.payload", ["non-empty list"]),
    (lambda d: d["base"].update(design="designs/no_such_design.py"), "base.design", ["no_such_design.py"]),
    (lambda d: d["axes"].update(design=["baseline", "lqg"]), "axes.design", ["'lqg'", "built-in design"]),
    (lambda d: d["base"].update(effects=["warp:speed=9"]), "base.effects[0]", ["effect: expected one of",
                                                                               "'warp'"]),
    (lambda d: d["axes"].update(hidden_effect=["", "delay:secs=1"]), "axes.hidden_effect[1]",
     ["unknown parameter", "seconds"]),
    (lambda d: d["axes"].update(modes={"m7": {"frequency_scale": [1.0, 0.9]}}), "axes.modes.m7.frequency_scale",
     ["unknown flexible mode 'm7'", "m1"]),
    (lambda d: (d.update(sweep={"sampling": "zip"}), d["axes"].update(delay_s=[0.0, 1e-4, 2e-4])), "axes",
     ["equal length", "payload=2, delay_s=3"]),
    (lambda d: d["axes"].update(payload={"min": 0.5, "max": 1.0}), "axes.payload", ["sampling = \"random\""]),
    (lambda d: d.update(sweep={"map": ["payload", "noise"]}), "sweep.map", ["unknown axis 'noise'"]),
    (lambda d: d["base"].update(validation={"crossover_axes": ["x", "q"]}), "base.validation",
     ["crossover_axes", "'q'", "thz"]),
    (lambda d: d["base"].update(after_fit=["payload", "mass"]), "base.after_fit", ["drift", "'mass'"]),
])
def test_bad_files_are_refused_naming_the_key(change, key, words):
    with pytest.raises(ScenarioError) as exc:
        parse_spec(_with(change))
    text = str(exc.value)
    assert text.startswith(key + ":") or f"{key}:" in text.split(" (scenario")[0] + ":", text
    for w in words:
        assert w in text, text


def test_bad_file_on_the_command_line_is_one_line_before_anything_runs(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('[base]\ndesign = "baseline"\n[axes]\npayload = []\n')
    assert main(["sweep", str(path), "--store", str(tmp_path / "s.sqlite")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("workbench sweep: error: axes.payload: expected a non-empty list")
    assert not (tmp_path / "s.sqlite").exists()


def test_robust_design_targets_pass_through_to_the_design():
    """The robust option: the scenario file's own variants and delay range as design targets."""
    from workbench.specification import Specification, Variant

    doc = copy.deepcopy(BASE)
    doc["base"]["design"] = "pole_placement"
    doc["base"]["targets"] = {"delay_samples": [1.0, 2.5], "robust_shift": 0.06,
                              "variants": [{"name": "heavy", "payload": 0.8}]}
    spec = parse_spec(doc, name="robust")
    targets = spec.scenarios[0].params["targets"]
    rec = Specification(**{k: v for k, v in targets.items()})
    assert rec.variants == (Variant(name="heavy", payload=0.8),) and rec.delay_samples == (1.0, 2.5)
    assert [v.name for v in rec.all_variants()] == ["modes x0.94", "modes x1.06", "delay 2.5 samples", "heavy"]


def test_random_sampling_is_seeded_and_checked():
    doc = {"sweep": {"sampling": "random", "samples": 5, "seed": 3},
           "axes": {"payload": {"min": 0.5, "max": 1.0}, "design": ["baseline", "pole_placement"]}}
    a, b = parse_spec(doc), parse_spec(copy.deepcopy(doc))
    assert a.ids == b.ids and len(a.scenarios) == 5
    assert all(0.5 <= s.params["payload"] <= 1.0 for s in a.scenarios)
    doc["sweep"]["seed"] = 4
    assert parse_spec(doc).ids != a.ids


# -- ids ------------------------------------------------------------------------------------------
def test_ids_are_stable_and_change_only_with_their_parameters():
    a = parse_spec(BASE)
    b = parse_spec(copy.deepcopy(BASE))
    assert a.ids == b.ids and len(set(a.ids)) == 4
    assert all(len(i) == 12 and int(i, 16) >= 0 for i in a.ids)
    assert [scenario_id(s.params) for s in a.scenarios] == list(a.ids)
    # the same scenario written another way (an int for a float, keys in another order) keeps its id
    other = {"axes": {"delay_s": [0, 1e-4], "payload": [1, 0.8]},
             "base": {"targets": {"crossover_hz": 60.0}, "design": "baseline", "modes": {"m2": {"frequency_scale": 1}}}}
    assert set(parse_spec(other).ids) == set(a.ids)
    # one axis value changed: only the scenarios with it get new ids
    edited = _with(lambda d: d["axes"].update(payload=[1.0, 0.7]))
    c = parse_spec(edited)
    old = {tuple(sorted(s.swept.items())): s.id for s in a.scenarios}
    new = {tuple(sorted(s.swept.items())): s.id for s in c.scenarios}
    for key, sid in new.items():
        if dict(key)["payload"] == 1.0:
            assert old[key] == sid
        else:
            assert sid not in old.values()
    # a new axis whose values include the base value keeps the scenarios at that value
    wider = parse_spec(_with(lambda d: d["axes"].update(lowpass_hz=[0.0, 2000.0])))
    assert set(a.ids) < set(wider.ids) and len(wider.ids) == 8
    drift = parse_spec(_with(lambda d: d["axes"].update(modes={"m1": {"frequency_scale": [1.0, 0.97]}})))
    assert set(a.ids) < set(drift.ids) and len(drift.ids) == 8


def test_help_names_every_option(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for option in ("--workers", "--dask", "--store", "--resume", "--list", "--report", "--check"):
        assert option in text


def test_list_prints_the_ids_without_running(tmp_path, capsys):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    assert main(["sweep", str(path), "--list"]) == 0
    out = capsys.readouterr().out.split()
    assert out == list(load_spec(path).ids) and len(out) == 4
    assert not list(tmp_path.glob("*.sqlite"))


# -- running: store, failures, back ends, resume -----------------------------------------------------
def test_pool_run_stores_every_scenario_and_records_failures(tiny):
    path, spec, outcome, rows = tiny
    assert (outcome.total, outcome.ran, outcome.ok, outcome.failed) == (4, 4, 2, 2)
    con = sqlite3.connect(path.parent / "pool.sqlite")
    assert tuple(r[1] for r in con.execute("PRAGMA table_info(results)")) == COLUMNS
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    con.close()
    by = {r.scenario_id: r for r in rows}
    for s in spec.scenarios:
        r = by[s.id]
        assert r.params == json.loads(json.dumps(s.params)) and r.seconds > 0 and r.finished_at
        if s.params["targets"]["crossover_hz"] < 0:
            assert r.status == "failed" and r.metrics is None and "crossover_hz" in r.error
        else:
            m = r.metrics
            assert r.status == "ok" and r.error is None
            assert m["crossover_min_hz"] == pytest.approx(60.0, rel=0.03)
            assert m["crossover_mean_hz"] >= m["crossover_min_hz"]
            assert m["S_peak"] == pytest.approx(10 ** (m["S_peak_db"] / 20))
            assert m["stable"] and m["fit_converged"] and m["fit_consistent"] is True
            assert {t["target"] for t in m["targets"]} == {"crossover_hz", "s_max_db"}
            assert set(m["crossover_hz"]) == {"x", "y", "z", "thx", "thy", "thz"}


def test_dask_local_gives_the_same_results_as_the_pool(tiny, tmp_path):
    path, spec, _, rows = tiny
    store = tmp_path / "dask.sqlite"
    outcome = run_sweep(spec, store, workers=2, dask="local", progress=False)
    assert outcome.ran == 4 and outcome.backend.startswith("Dask LocalCluster")
    with ResultStore(store) as db:
        _same_results(db.rows(), rows)


def test_an_edited_file_reruns_only_what_changed(tiny, tmp_path):
    path, spec, _, rows = tiny
    store = tmp_path / "copy.sqlite"
    with ResultStore(store) as db:
        for r in rows:
            db.put(r.scenario_id, r.params, {"status": r.status, "metrics": r.metrics, "error": r.error,
                                             "seconds": r.seconds})
    edited = tmp_path / "tiny.toml"
    edited.write_text(TINY.replace("payload = [1.0, 0.8]", "payload = [1.0, 0.7]"))
    outcome = run_sweep(load_spec(edited), store, workers=0, resume=True, progress=False)
    assert (outcome.total, outcome.skipped, outcome.ran) == (4, 2, 2)
    # the failed scenarios again, nothing else
    outcome = run_sweep(load_spec(edited), store, workers=0, resume=True, retry_failed=True, progress=False)
    assert (outcome.skipped, outcome.ran, outcome.failed) == (2, 2, 2)


def test_killed_sweep_resumes_to_the_uninterrupted_results(tiny, tmp_path):
    path, spec, _, rows = tiny
    store = tmp_path / "killed.sqlite"
    cmd = [sys.executable, "-m", "workbench", "sweep", str(path), "--workers", "1", "--store", str(store),
           "--no-summary", "--quiet"]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    n = 0
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if store.exists():
                try:
                    with sqlite3.connect(store, timeout=5) as con:
                        n = con.execute("SELECT COUNT(*) FROM results").fetchone()[0]
                except sqlite3.OperationalError:
                    n = 0
                if n >= 1:
                    break
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the sweep ended before it could be killed"
    with ResultStore(store) as db:
        kept = db.count()
    assert 1 <= kept < 4
    assert main(["sweep", str(path), "--resume", "--workers", "2", "--store", str(store), "--out",
                 str(tmp_path / "summary"), "--quiet"]) == 0
    with ResultStore(store) as db:
        again = db.rows()
        assert db.count() == 4
    assert sorted(r.scenario_id for r in again) == sorted(spec.ids)   # each exactly once
    _same_results(again, rows)
    # the summary again from the store alone
    for p in (tmp_path / "summary").iterdir():
        p.unlink()
    assert main(["sweep", str(path), "--report", "--store", str(store), "--out", str(tmp_path / "summary")]) == 0
    csv = (tmp_path / "summary" / "summary.csv").read_text().splitlines()
    assert len(csv) == 5 and csv[0].startswith("scenario_id,status,payload,targets.crossover_hz,crossover_min_hz")
    md = (tmp_path / "summary" / "index.md").read_text()
    assert "Scenario sweep" in md and "pass_fail_payload_targets_crossover_hz.png" in md
    assert (tmp_path / "summary" / "metrics_vs_payload.png").is_file()


# -- the bandwidth regressions ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def regression(tmp_path_factory):
    spec = load_spec(REGRESSION)
    store = tmp_path_factory.mktemp("regression") / "regression.sqlite"
    run_sweep(spec, store, workers=2, progress=False)
    with ResultStore(store) as db:
        return spec, db.rows(spec.ids)


def test_bandwidth_regression_keeps_crossover_and_sensitivity(regression):
    spec, rows = regression
    assert 8 <= len(spec.scenarios) <= 16 and len(rows) == len(spec.scenarios)
    assert {"payload", "delay_s", "modes.m1.frequency_scale"} <= set(spec.axis_names)
    failures = target_failures(rows, ("crossover_hz", "s_max_db"))
    assert not failures, "closed-loop bandwidth regressions:\n" + "\n".join(failures)


def test_a_lower_bandwidth_fails_the_regression_naming_the_scenario(regression, tmp_path):
    doc = tomllib.loads(REGRESSION.read_text())
    doc["base"]["targets"]["crossover_hz"] = 120.0         # a design change that lowers the bandwidth
    doc["axes"] = {"payload": [0.8]}
    doc["sweep"].pop("map")
    spec = parse_spec(doc, name="lowered")
    store = tmp_path / "lowered.sqlite"
    run_sweep(spec, store, workers=0, progress=False)
    with ResultStore(store) as db:
        rows = db.rows()
    failures = target_failures(rows + regression[1][:1], ("crossover_hz", "s_max_db"))
    assert len(failures) == 1, failures
    sid = spec.ids[0]
    assert failures[0].startswith(f"scenario {sid} (") and "targets.crossover_hz=120.0" in failures[0]
    assert "crossover_hz not met (required >= 142.5 Hz" in failures[0]


def test_shipped_scenario_files_are_valid():
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        spec = load_spec(path)
        assert spec.scenarios and len(set(spec.ids)) == len(spec.ids), path


def test_the_examples_of_the_docs_are_valid_files():
    text = (ROOT / "docs" / "scenarios.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```toml\n")[1:]]
    assert len(blocks) >= 3
    for block in blocks:
        assert parse_spec(tomllib.loads(block)).scenarios, block


def test_summary_needs_results(tmp_path):
    spec = parse_spec(BASE)
    with ResultStore(tmp_path / "empty.sqlite"):
        pass
    with pytest.raises(ScenarioError, match="--store: expected results of this sweep"):
        write_summary(spec, tmp_path / "empty.sqlite", tmp_path / "out")
    with pytest.raises(ScenarioError, match="no such file"):
        write_summary(spec, tmp_path / "missing.sqlite", tmp_path / "out")


# -- the schema ------------------------------------------------------------------------------------
def test_schema_page_is_generated_from_the_models(capsys):
    from workbench.sweep.schema import schema_markdown

    page = (ROOT / "docs" / "scenario-schema.md").read_text(encoding="utf-8")
    assert page == schema_markdown(), "docs/scenario-schema.md is stale: workbench sweep --schema > it"
    assert main(["sweep", "--schema"]) == 0
    assert capsys.readouterr().out == page
    rows = [line.split(" | ") for line in page.splitlines() if line.startswith("| `")]
    assert len(rows) >= 40 and all(len(r) == 4 and r[3].strip(" |") for r in rows), "a key without its meaning"
    from workbench.sweep.schema import ExperimentTable

    assert ExperimentTable.model_fields["entry"].description.startswith("Where the excitation enters")


def test_experiment_table_is_experiment_config():
    """The ``[base.experiment]`` keys and defaults are ExperimentConfig's fields, and its own checks
    reach the file: a band above fs/2 that only two axes together make names both axes."""
    import dataclasses

    from workbench.experiment import ExperimentConfig

    spec = parse_spec(BASE)
    fields = {f.name: f.default for f in dataclasses.fields(ExperimentConfig)}
    got = spec.base["experiment"]
    assert list(got) == list(fields)
    assert {k: tuple(v) if isinstance(v, list) else v for k, v in got.items()} == fields
    doc = _with(lambda d: (d["base"].update(experiment={"band": [2.0, 1000.0]}),
                           d["axes"].update({"experiment.fs": [10000.0, 4000.0],
                                             "experiment.band": [[2.0, 1000.0], [2.0, 3000.0]]})))
    with pytest.raises(ScenarioError) as exc:
        parse_spec(doc)
    text = str(exc.value)
    assert text.startswith("axes.experiment.fs, axes.experiment.band (scenario "), text
    assert "band: expected 0 < f_lo <= f_hi < fs/2 = 2000 Hz" in text, text
    with pytest.raises(ScenarioError, match=r"^base.experiment: noise: expected a number >= 0, got -0.5"):
        parse_spec(_with(lambda d: d["base"].update(experiment={"noise": -0.5})))


def test_scenarios_that_differ_after_the_fit_share_one_design(tmp_path, monkeypatch):
    """Two payloads applied after the fit: one experiment, fit and design for both (the worker
    keeps it), each validated on its own true stage, with the numbers of running both alone."""
    import workbench.fit as wf
    from workbench.sweep import run as R

    doc = TINY.replace("[base]\n", '[base]\nafter_fit = ["payload"]\n').replace(
        "targets.crossover_hz = [60.0, -1.0]\n", "")
    path = tmp_path / "shared.toml"
    path.write_text(doc)
    spec = load_spec(path)
    assert len(spec.scenarios) == 2
    calls = []
    real = wf.fit_dataset
    monkeypatch.setattr(wf, "fit_dataset", lambda *a, **k: calls.append(1) or real(*a, **k))
    R._designs.clear()
    shared = [R.run_scenario(s.params, str(tmp_path)) for s in spec.scenarios]
    assert len(calls) == 1 and all(r["status"] == "ok" for r in shared)
    alone = []
    for s in spec.scenarios:
        R._designs.clear()
        alone.append(R.run_scenario(s.params, str(tmp_path)))
    assert len(calls) == 3
    for a, b in zip(shared, alone):
        _numbers_equal(a["metrics"], b["metrics"])
    # the heavier payload is on the true stage only: the same controller, a lower crossover
    assert shared[0]["metrics"]["controller"] == shared[1]["metrics"]["controller"]
    assert shared[1]["metrics"]["crossover_min_hz"] < shared[0]["metrics"]["crossover_min_hz"]
    R._designs.clear()
