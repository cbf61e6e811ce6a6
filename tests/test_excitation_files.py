"""``workbench excitation`` files played on the simulated stage as if it were the rig, read back as datasets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_own_data import run, run_json

from workbench.baseline import baseline_controller
from workbench.data import load_dataset
from workbench.effects import MeasurementNoise
from workbench.errors import ConfigError
from workbench.excitation_files import crest_factor, rig_excitation
from workbench.experiment import ExperimentConfig, run_experiment
from workbench.simulate import simulate_closed_loop
from workbench.stage import Stage

ARGS = ["--fs", "2000", "--period", "1000", "--periods", "4", "--seed", "3"]


def play_from_file(path, noise_std, sim_rng):
    """The rig: read r from the excitation file (its text, column by column), close the baseline
    loop around the stage, append the recorded u and y to the file as the header asks."""
    lines = open(path).read().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    keys = {ln[2:].split(":", 1)[0]: json.loads(ln.split(":", 1)[1]) for ln in header}
    cols = lines[len(header)].split(",")
    data = np.loadtxt(path, delimiter=",", comments="#", skiprows=len(header) + 1)
    r = data[:, 1:][None]
    stage = Stage().with_effects(MeasurementNoise(np.asarray(noise_std)))
    K = baseline_controller(Stage().model, keys["fs"], 30.0)     # the loop the protocol names
    res = simulate_closed_loop(stage, K, r.shape[1], r1=r, rng=sim_rng)
    out = path.with_name(path.stem + "_recorded.csv")
    with open(out, "w") as fh:
        fh.write("\n".join(header) + "\n" + ",".join(cols + keys["inputs"] + keys["outputs"]) + "\n")
        np.savetxt(fh, np.column_stack([data, res.u[0], res.y[0]]), fmt="%.17g", delimiter=",")
    return out


def test_files_played_as_the_rig_give_the_built_in_experiment(tmp_path):
    built_in = run_experiment(None, ExperimentConfig(fs=2000.0, period=1000, n_periods=4, band=(1.0, 800.0)), 3)
    out = run_json("excitation", "--out", tmp_path / "r.csv", *ARGS, "--crest-tries", "1")
    assert len(out["files"]) == 6 and out["transient_periods"] == 2
    # the built-in experiment's noise stream: the simulation's half of the seed, one child per call
    sim_rng = np.random.default_rng(3).spawn(2)[1]
    recorded = []
    for j, f in enumerate(out["files"]):
        recorded.append(play_from_file(Path(f), built_in.metadata["noise_std"], sim_rng if j == 0 else None))
    ds = load_dataset(recorded)       # the recorded files, read without editing
    assert ds.period == 1000 and ds.n_periods == 4 and ds.r_entry == "input"
    assert ds.metadata["transient_periods"] == 2
    np.testing.assert_array_equal(ds.r, built_in.r)
    # the loop from the files is the built-in loop (noise-free parts; the noise streams differ)
    clean = simulate_closed_loop(Stage(), baseline_controller(Stage().model, 2000.0, 30.0), ds.n_samples,
                                 r1=built_in.r)
    noise = np.asarray(built_in.metadata["noise_std"])
    assert np.max(np.abs(ds.y - clean.y) / noise) < 6 and np.max(np.abs(built_in.y - clean.y) / noise) < 6
    code, text, err = run("frf", *recorded, "--out", tmp_path / "g.npz", "--json")
    # two steady-state periods of six experiments: 6 noise degrees of freedom, the SML needs l + 2 = 8
    assert code == 0 and json.loads(text)["method"] == "lpm", err
    assert "noise degrees of freedom" in json.loads(text)["notes"][0]


def test_limits_realizations_and_crest_factor():
    cfg = ExperimentConfig(fs=2000.0, period=1000, n_periods=4, band=(1.0, 400.0))
    free = rig_excitation(cfg, crest_tries=1, rng=1)
    lim = rig_excitation(cfg, crest_tries=1, rng=1, force_limit=0.5 * free.peak_u.max())
    np.testing.assert_allclose(lim.r, 0.5 * free.r)
    assert lim.peak_u.max() == pytest.approx(0.5 * free.peak_u.max()) and "force limit" in lim.notes[0]
    best = rig_excitation(cfg, crest_tries=6, rng=1)
    assert best.crest.max() <= free.crest.max() + 1e-12
    np.testing.assert_allclose(best.crest, np.max(crest_factor(best.r[:, :cfg.period]), axis=1))
    two = rig_excitation(cfg, crest_tries=1, realizations=2, rng=1)
    assert two.r.shape == (12, 4000, 6) and not np.allclose(two.r[:6], two.r[6:])
    with pytest.raises(ConfigError, match="^force_limit: expected a limit > 0"):
        rig_excitation(cfg, force_limit=-1.0)
    code, _, err = run("excitation", "--out", "r.txt")
    assert code == 2 and "--out: expected an excitation file ending in .csv or .mat" in err
