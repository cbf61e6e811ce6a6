"""The whole command line on systems that are not the paper's stage, from CSV files.

Three plants, each built as a :class:`workbench.models.ModalModel`, simulated exactly (the
periodic steady state of the zero-order-hold plant, in or out of a loop closed with
:func:`workbench.baseline.baseline_controller`), written as CSV and run through
``workbench identify -> modal -> fit -> design -> validate --plant`` (the true plant) with
:func:`workbench.cli.main`:

* ``open2x3``: a 2-input 3-output structure on springs, three flexible modes, no rigid mode,
  open loop at 2 kHz, one CSV file per experiment with no header lines;
* ``siso``: a mass with one flexible mode (one rigid, one flexible), closed loop at 5 kHz;
* ``stage3``: a 3x3 stage with 2 rigid and 2 flexible modes, closed loop at 2 kHz, the three
  experiments in one CSV file with an ``experiment`` column.

The other tests show each new behaviour on its own (rigid modes from the data and their
override, the rate stored in model files, the CSV options, the messages).
"""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest
from cli_run import run

from workbench.baseline import baseline_controller
from workbench.cli import single_threaded_blas
from workbench.data import load_dataset
from workbench.errors import DatasetError
from workbench.excitation import line_grid, orthogonal_multisine
from workbench.models import LinearController, ModalModel
from workbench.simulate import closed_loop_matrix


# -- the plants and their data ---------------------------------------------------------------
def modal(f_hz, zeta, b, c_q, c_v=None, **names) -> ModalModel:
    c_q = np.asarray(c_q, float)
    return ModalModel(2 * np.pi * np.asarray(f_hz, float), np.asarray(zeta, float), np.asarray(b, float), c_q,
                      np.zeros_like(c_q) if c_v is None else c_v, **names)


def periodic_data(model: ModalModel, fs: float, period: int, n_periods: int, band, *, K=None,
                  noise: float = 0.005, seed: int = 0, delay_samples: float = 0.0):
    """``r, u, y`` ``(m, n_periods * period, .)`` of the orthogonal multisine experiments: the exact
    periodic steady state of the ZOH plant, open loop (``u = r``) or with ``u[k+1] = K y[k] + r``,
    white noise of ``noise`` x the output rms on ``y``."""
    rng = np.random.default_rng(seed)
    m, l = model.n_inputs, model.n_outputs
    grid = line_grid(fs, period, band, "random-odd", rng=seed)
    N = period * n_periods
    r = np.tile(orthogonal_multisine(grid, m, rng=seed), (1, n_periods, 1))
    plant = model.to_statespace()
    if delay_samples:
        plant = dataclasses.replace(plant, input_delay=np.full(m, delay_samples / fs))
    f = np.fft.rfftfreq(N, 1 / fs)[1:]
    z = np.exp(2j * np.pi * f / fs)[:, None, None]
    G = plant.c2d(1 / fs).frequency_response(f)
    R = np.fft.rfft(r, axis=1)[:, 1:]
    y0 = np.fft.irfft(np.pad(np.einsum("fij,efj->efi", G, R), ((0, 0), (1, 0), (0, 0))), n=N, axis=1)
    n = noise * np.sqrt(np.mean(y0**2, axis=(0, 1))) * rng.standard_normal((m, N, l))
    Nf = np.fft.rfft(n, axis=1)[:, 1:]
    if K is None:
        U = R
    else:
        L = K.frequency_response(f) / z  # the controller's output applied one sample later
        S = np.linalg.inv(np.eye(m)[None] - L @ G)
        U = np.einsum("fij,efj->efi", S, R + np.einsum("fij,efj->efi", L, Nf))
    Y = np.einsum("fij,efj->efi", G, U) + Nf

    def time(X):
        return np.fft.irfft(np.pad(X, ((0, 0), (1, 0), (0, 0))), n=N, axis=1)

    return r, time(U), time(Y)


def write_csv(path, columns: dict, header: dict | None = None):
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], float) for k in names])
    with open(path, "w") as fh:
        for k, v in (header or {}).items():
            fh.write(f"# {k}: {json.dumps(v)}\n")
        fh.write(",".join(names) + "\n")
        np.savetxt(fh, data, fmt="%.17g", delimiter=",")
    return str(path)




def run_json(*argv, codes=(0,)) -> dict:
    code, out, err = run(*argv, "--json")
    assert code in codes, err
    return json.loads(out)


OPEN = modal([53.4, 102.8, 310.0], [0.02, 0.015, 0.03], [[1.0, 0.5], [0.3, -1.0], [2.0, 1.5]],
             [[1.0, 0.4, 0.2], [0.5, -0.8, 0.6], [0.2, 0.3, -0.9]],
             input_names=["F1", "F2"], output_names=["x1", "x2", "x3"])
SISO = modal([0.0, 180.0], [0.0, 0.012], [[1.0], [0.8]], [[1.0, 0.6]], input_names=["force"],
             output_names=["pos"])
STAGE3 = modal([0.0, 0.0, 240.0, 410.0], [0.0, 0.0, 0.01, 0.02],
               [[1.0, 0.2, 0.1], [-0.1, 0.8, 0.3], [0.6, -0.4, 1.0], [0.3, 0.9, -0.5]],
               [[1.0, 0.0, 0.4, 0.2], [0.0, 1.0, -0.3, 0.5], [0.0, 0.0, 0.8, -0.6]],
               input_names=["u1", "u2", "u3"], output_names=["x", "y", "z"])


def siso_controller(fs: float) -> LinearController:
    return baseline_controller(SISO, fs, bandwidth_hz=20.0)


def stage3_controller(fs: float) -> LinearController:
    """The baseline law on the two rigid axes (x, y from u1, u2); z and u3 open."""
    rig = STAGE3.select(STAGE3.indices("rigid"))
    two = ModalModel(rig.omega, rig.zeta, rig.b[:, :2], rig.c_q[:2], rig.c_v[:2], input_names=["u1", "u2"],
                     output_names=["x", "y"])
    K2 = baseline_controller(two, fs, bandwidth_hz=15.0)
    n = K2.n_states
    Bk, Ck, Dk = np.zeros((n, 3)), np.zeros((3, n)), np.zeros((3, 3))
    Bk[:, :2], Ck[:2], Dk[:2, :2] = K2.Bk, K2.Ck, K2.Dk
    return LinearController(K2.Ak, Bk, Ck, Dk, 1 / fs, ["x", "y", "z"], ["u1", "u2", "u3"], name="stage3 baseline")


@pytest.fixture(scope="module")
def open2x3(tmp_path_factory):
    """Two CSV files (one per input excited), columns ``t,F1,F2,x1,x2,x3``, no header lines."""
    d = tmp_path_factory.mktemp("open2x3")
    fs, period = 2000.0, 1000
    _, u, y = periodic_data(OPEN, fs, period, 5, (1.0, 800.0), seed=1)
    t = np.arange(u.shape[1]) / fs
    files = [write_csv(d / f"run{e + 1}.csv", dict(t=t, F1=u[e, :, 0], F2=u[e, :, 1], x1=y[e, :, 0],
                                                     x2=y[e, :, 1], x3=y[e, :, 2])) for e in range(2)]
    return d, files, ["--open-loop", "--inputs", "F1,F2", "--outputs", "x1,x2,x3", "--period", str(period)]


@pytest.fixture(scope="module")
def siso(tmp_path_factory):
    d = tmp_path_factory.mktemp("siso")
    fs, period = 5000.0, 2500
    K = siso_controller(fs)
    assert np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(SISO, K, fs)))) < 1
    r, u, y = periodic_data(SISO, fs, period, 6, (2.0, 1500.0), K=K, seed=2, noise=2e-4)
    path = write_csv(d / "mass.csv", dict(t=np.arange(u.shape[1]) / fs, exc=r[0, :, 0], force=u[0, :, 0],
                                           pos=y[0, :, 0]),
                     dict(fs=fs, period=period, r_entry="input", references=["exc"], inputs=["force"],
                          outputs=["pos"]))
    return d, path


@pytest.fixture(scope="module")
def stage3(tmp_path_factory):
    """One CSV file, the three experiments one after the other, numbered in an ``experiment`` column."""
    d = tmp_path_factory.mktemp("stage3")
    fs, period = 2000.0, 1000
    K = stage3_controller(fs)
    assert np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(STAGE3, K, fs)))) < 1
    r, u, y = periodic_data(STAGE3, fs, period, 4, (1.0, 800.0), K=K, seed=3)
    n = u.shape[1]
    cols = {"experiment": np.repeat([1, 2, 3], n), "t": np.tile(np.arange(n) / fs, 3)}
    for j in range(3):
        cols[f"r{j + 1}"] = r[:, :, j].ravel()
    for j, nm in enumerate(("u1", "u2", "u3")):
        cols[nm] = u[:, :, j].ravel()
    for j, nm in enumerate(("x", "y", "z")):
        cols[nm] = y[:, :, j].ravel()
    path = write_csv(d / "stage3.csv", cols, dict(period=period, r_entry="input", references=["r1", "r2", "r3"],
                                                  inputs=["u1", "u2", "u3"], outputs=["x", "y", "z"]))
    return d, path


def _check_modes(fit: dict, truth: ModalModel) -> None:
    """Flexible modes within 0.01 % in frequency and 2 % in damping; as many rigid modes as the truth."""
    flex = [m for m in fit["modes"] if m["kind"] == "flexible"]
    rigid = [m for m in fit["modes"] if m["kind"] == "rigid"]
    fl = truth.indices("flexible")
    assert len(rigid) == truth.indices("rigid").size, fit["start_notes"]
    assert len(flex) == fl.size, [m["frequency_hz"] for m in flex]
    f = np.array([m["frequency_hz"] for m in flex])
    z = np.array([m["damping_ratio"] for m in flex])
    np.testing.assert_allclose(f, truth.frequency_hz[fl], rtol=1e-4)
    np.testing.assert_allclose(z, truth.zeta[fl], rtol=0.02)
    assert [m["name"] for m in flex] == [f"m{k + 1}" for k in range(fl.size)]


# -- the three systems, identify -> modal -> fit from CSV ----------------------------------------
def _cli_chain(d, files, opts=(), *, from_identified=True):
    """``workbench identify -> modal -> fit`` on ``files``: ``(dir, identified, modal, fit)`` JSON.

    ``from_identified=False`` lets ``fit`` identify again instead of starting from the file.
    """
    ident = run_json("identify", *files, *opts, "--out", d / "identified.npz")
    mod = run_json("modal", d / "identified.npz")
    start = ("--from", d / "identified.npz") if from_identified else ()
    fit = run_json("fit", *files, *opts, *start, "--out", d / "fitted.npz")
    return d, ident, mod, fit


@pytest.fixture(scope="module")
def open2x3_fit(open2x3):
    """The chain on the 2x3 open-loop data (two CSV files)."""
    d, files, opts = open2x3
    return _cli_chain(d, files, opts)


@pytest.fixture(scope="module")
def siso_fit(siso):
    d, path = siso
    return _cli_chain(d, [path], from_identified=False)


@pytest.fixture(scope="module")
def stage3_fit(stage3):
    d, path = stage3
    return _cli_chain(d, [path])


def test_open_loop_2x3_without_rigid_modes(open2x3_fit):
    d, ident, mod, fit = open2x3_fit
    assert ident["method"] == "periodic"
    assert ident["fs"] == 2000.0 and not [m for m in ident["modes"] if m["kind"] == "rigid"]
    assert [m["kind"] for m in mod["modes"]] == ["flexible"] * 3 and mod["conversion_error"] < 0.05, mod["conversion"]
    _check_modes(fit, OPEN)
    assert fit["start_notes"][0].startswith("rigid modes: 0 from the data: 0 poles of the estimate within")
    assert fit["rigid_evidence"]["poles_within"] == 0 and fit["rigid_b"] == []
    assert fit["order"] == ident["order"] and fit["fs"] == 2000.0
    # the names of the modal analysis are the fit's
    assert [m["name"] for m in mod["modes"]] == [m["name"] for m in fit["modes"]]
    from workbench.modelfile import model_fs

    assert model_fs(d / "identified.npz") == 2000.0 and model_fs(d / "fitted.npz") == 2000.0


def test_siso_mass_with_one_rigid_and_one_flexible_mode(siso, siso_fit):
    d, ident, mod, fit = siso_fit
    assert [m["kind"] for m in ident["modes"]].count("rigid") == 1
    assert [m["kind"] for m in mod["modes"]] == ["rigid", "flexible"]
    _check_modes(fit, SISO)
    assert fit["start_notes"][0].startswith("rigid modes: 1 from the data: 2 poles of the estimate within")
    np.testing.assert_allclose(fit["rigid_b"], SISO.b[:1] * SISO.c_q[0, 0], rtol=0.01)
    code, text, _ = run("fit", siso[1], "--out", d / "fitted_text.npz", "--quiet")
    assert code == 0 and "start: rigid modes: 1 from the data" in text


def test_3x3_closed_loop_stage_with_two_rigid_and_two_flexible_modes(stage3, stage3_fit):
    d, ident, mod, fit = stage3_fit
    ds = load_dataset(stage3[1])
    assert (ds.n_experiments, ds.n_inputs, ds.n_outputs, ds.fs) == (3, 3, 3, 2000.0)
    assert [m["kind"] for m in mod["modes"]] == ["rigid", "rigid", "flexible", "flexible"]
    _check_modes(fit, STAGE3)
    assert fit["start_notes"][0].startswith("rigid modes: 2 from the data: 4 poles of the estimate within")
    assert any("rigid_outputs='fixed'" in n for n in fit["start_notes"])
    assert [m["name"] for m in fit["modes"] if m["kind"] == "rigid"] == ["x", "y"]


# -- the whole path: CSV -> identify -> modal -> fit -> design -> validate on the true plant -------
SYSTEMS = {"open2x3": (OPEN, 2000.0), "siso": (SISO, 5000.0), "stage3": (STAGE3, 2000.0)}


@pytest.mark.parametrize("name", list(SYSTEMS))
def test_design_on_the_fitted_model_meets_its_targets_on_the_true_plant(name, request):
    """The built-in pole placement designed on the fitted model file (at the data's rate), then
    ``validate --plant TRUE.npz --check`` on the true plant (a ``workbench.model/1`` file):
    every target stored in the controller is met and the check passes."""
    from workbench.controllers.files import load_controller_file
    from workbench.fit import save_model

    truth, fs = SYSTEMS[name]
    d, _, _, fit = request.getfixturevalue(f"{name}_fit")
    _check_modes(fit, truth)   # modes within 0.01 % / 2 %, no invented rigid modes
    design = run_json("design", "pole_placement", "--model", d / "fitted.npz", "--out", d / "pp.npz")
    assert design["fs"] == fs and load_controller_file(d / "pp.npz")[1]["fs"] == fs
    true = save_model(d / "true.npz", truth, fs=fs)
    out = run_json("validate", d / "pp.npz", "--plant", true, "--check")
    assert out["stable"] and out["targets_met"] and out["S_peak_db"] <= 6.0
    # a crossover target where the plant has rigid modes (the loop's bandwidth), none where it
    # only damps flexible modes (open2x3)
    expected = {"s_max_db", "robustness"} | ({"crossover_hz"} if truth.indices("rigid").size else set())
    assert {t["target"] for t in out["targets"]} >= expected, out["targets"]
    assert all(t["met"] for t in out["targets"]), out["targets"]


def test_validate_check_fails_on_a_true_plant_where_the_target_cannot_be_met(siso_fit):
    """The same controller on a mass twice as heavy: stable, but its crossover target is missed
    (the loop gain halves); ``--check`` exits 1."""
    from workbench.fit import save_model

    d, _, _, _ = siso_fit
    if not (d / "pp.npz").exists():
        assert run("design", "pole_placement", "--model", d / "fitted.npz", "--out", d / "pp.npz")[0] == 0
    heavy = save_model(d / "heavy.npz", dataclasses.replace(SISO, b=SISO.b * 0.5), fs=5000.0)
    out = run_json("validate", d / "pp.npz", "--plant", heavy, "--check", codes=(1,))
    assert not out["targets_met"]
    assert "crossover_hz" in {t["target"] for t in out["targets"] if t["met"] is False}
    assert run("validate", d / "pp.npz", "--plant", heavy)[0] == 0   # without --check: reported only


def readme_own_data_commands() -> list[list[str]]:
    """The ``sh`` block of the README's "Your own data" section, one argument list per command."""
    import re
    import shlex
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("\n## Your own data\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"^```sh\n(.*?)^```", section, flags=re.S | re.M)
    assert len(blocks) == 1, "README.md, Your own data: expected one ```sh block"
    return [shlex.split(line, comments=True) for line in blocks[0].splitlines() if line.strip()]


def test_readme_own_data_path_in_five_commands(siso, tmp_path, monkeypatch):
    """The README's own-data path (CSV -> identify -> modal -> fit -> design -> validate) runs as
    written on a generated CSV file."""
    import shutil

    commands = readme_own_data_commands()
    assert len(commands) == 5 and all(c[0] == "workbench" for c in commands)
    assert [c[1] for c in commands] == ["identify", "modal", "fit", "design", "validate"]
    csv = {a for c in commands for a in c if a.endswith(".csv")}
    assert len(csv) == 1
    shutil.copy(siso[1], tmp_path / csv.pop())
    monkeypatch.chdir(tmp_path)
    for argv in commands:
        code, out, err = run(*argv[1:])
        assert code == 0, (argv, out[-2000:], err[-2000:])
    assert "s_max_db: met" in out and "NOT MET" not in out


# -- row by row ---------------------------------------------------------------------------------
def test_rigid_modes_overridden_on_the_command_line_and_in_python(open2x3, siso):
    """Row 1: the number of rigid modes comes from the data, ``--rigid N`` / ``--rigid none`` override it."""
    d, files, opts = open2x3
    fit = run_json("fit", *files, *opts, "--rigid", "1", "--out", d / "rigid1.npz")
    assert [m["kind"] for m in fit["modes"]].count("rigid") == 1
    assert fit["start_notes"][0].startswith("rigid modes: 1 as given (rigid=1); the conversion has 0")
    d2, path = siso
    fit = run_json("fit", path, "--rigid", "none", "--out", d2 / "rigid0.npz", "--max-iter", "5", codes=(0, 1))
    assert "rigid" not in [m["kind"] for m in fit["modes"]] and fit["rigid_b"] == []
    assert fit["start_notes"][0].startswith("rigid modes: 0 as given (rigid=none); the conversion has 1")
    from workbench.fit import fit_dataset

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = fit_dataset(load_dataset(files, **_csv_kw(opts)), rigid=2, settings=_few_iterations())
    assert out.model.indices("rigid").size == 2 and out.rigid_evidence["poles_within"] == 0
    code, _, err = run("fit", *files, *opts, "--rigid", "3", "--out", d / "bad.npz")
    assert code == 2 and "rigid: expected at most min(outputs, inputs) = 2 rigid modes" in err


def _csv_kw(opts):
    return dict(open_loop=True, inputs=opts[2].split(","), outputs=opts[4].split(","), period=int(opts[6]))


def _few_iterations():
    from workbench.fit import FitSettings

    return FitSettings(max_iter=5)


def test_sample_rate_is_stored_in_model_files(tmp_path, siso):
    """Row 3: fs is in the identified and the fitted model file (and any model written with it)."""
    from workbench.errors import ModelError
    from workbench.fit import load_model, save_model
    from workbench.modelfile import load_model_file, model_fs
    from workbench.modelfile import save_model as save_state_space

    d, path = siso
    run_json("identify", path, "--out", d / "id.npz")
    run_json("fit", path, "--from", d / "id.npz", "--out", d / "fit.npz")
    assert model_fs(d / "id.npz") == 5000.0 and model_fs(d / "fit.npz") == 5000.0
    assert load_model_file(d / "fit.npz")[2]["fs"] == 5000.0 and load_model(d / "fit.npz").n_modes == 2
    save_model(tmp_path / "m.npz", SISO, fs=2000.0)
    assert model_fs(tmp_path / "m.npz") == 2000.0
    save_model(tmp_path / "c.npz", SISO)  # a continuous model given no rate has none
    assert model_fs(tmp_path / "c.npz") is None
    with pytest.raises(ModelError, match=r"fs: expected 1/dt = 2000 Hz for a discrete model, got 5000"):
        save_state_space(tmp_path / "x.npz", SISO.to_statespace().c2d(1 / 2000), fs=5000.0)
    with pytest.raises(ModelError, match="fs: expected a sample rate > 0 Hz, got -1"):
        save_model(tmp_path / "y.npz", SISO, fs=-1)


def test_several_experiments_from_csv(tmp_path, open2x3, stage3):
    """Row 4: several CSV files, or an ``experiment`` column, hold the experiments of one dataset."""
    d, files, opts = open2x3
    ds = load_dataset(files, **_csv_kw(opts))
    assert (ds.n_experiments, ds.n_inputs, ds.n_outputs, ds.r_entry) == (2, 2, 3, "input")
    assert ds.metadata["files"] == files
    _, path = stage3
    text = open(path).read()
    body = text.splitlines()
    head = [ln for ln in body if ln.startswith("#")]
    rows = [ln for ln in body if not ln.startswith("#")]
    bad = tmp_path / "short.csv"
    bad.write_text("\n".join(head + rows[:-1]) + "\n")  # one row less in the last experiment
    with pytest.raises(DatasetError, match=r"experiment: expected the same number of rows in every experiment"):
        load_dataset(bad)
    mixed = tmp_path / "mixed.csv"
    n = (len(rows) - 1) // 3  # rows[0] holds the column names
    mixed.write_text("\n".join(head + [rows[0], rows[1 + n]] + rows[1:1 + n] + rows[2 + n:]) + "\n")
    with pytest.raises(DatasetError, match="experiment: expected the rows of each experiment together"):
        load_dataset(mixed)
    fast = tmp_path / "fast.csv"
    fast.write_text("# fs: 4000\n" + open(files[1]).read().replace("t,", "sample,", 1))
    with pytest.raises(DatasetError, match=r"fs: expected the same in every file \(2000.0 in .*got 4000.0"):
        load_dataset([files[0], fast], **_csv_kw(opts))


def test_open_loop_csv_header_key_and_writer(tmp_path):
    """Row 5: ``# open_loop: true`` (or ``--open-loop``) for data without excitation columns; the
    writer uses it for open-loop datasets."""
    from workbench.data import Dataset, save_dataset

    u = np.random.default_rng(0).standard_normal((40, 2))
    ds = Dataset.open_loop(100.0, u, 2 * u[:, :1], period=20, input_names=["F1", "F2"], output_names=["x"])
    path = save_dataset(tmp_path / "ol.csv", ds)
    text = path.read_text()
    assert "# open_loop: true" in text and "\nt,F1,F2,x\n" in text and "references" not in text
    back = load_dataset(path)
    assert back.r_entry == "input" and back.reference_names == ("F1", "F2")
    np.testing.assert_array_equal(back.r, ds.u)
    plain = tmp_path / "plain.csv"
    plain.write_text("t,u1,u2,x1\n" + "\n".join(f"{k / 100},{k},{-k},{2 * k}" for k in range(40)) + "\n")
    code, _, err = run("identify", plain, "--inputs", "u1,u2", "--outputs", "x1", "--out", tmp_path / "m.npz")
    assert code == 2 and "--open-loop" in err and "# open_loop: true" in err
    with pytest.raises(DatasetError, match="open_loop: expected true or false"):
        (tmp_path / "b.csv").write_text("# open_loop: maybe\n" + plain.read_text())
        load_dataset(tmp_path / "b.csv", inputs=["u1"], outputs=["x1"])


def test_structure_switches_on_the_command_line(tmp_path, siso):
    """Row 6: ``--fit-delay [SECONDS]``, ``--fit-feedthrough`` and ``--parasitic-stiffness`` reach the
    fit; a 1.5-sample input delay is recovered (the fit follows the delay into the next sample
    interval, or starts where it is told)."""
    from workbench.fit import load_model

    fs, period = 5000.0, 2500
    r, u, y = periodic_data(SISO, fs, period, 6, (2.0, 1500.0), K=siso_controller(fs), seed=2, noise=2e-4,
                            delay_samples=1.5)
    path = write_csv(tmp_path / "delayed.csv", dict(t=np.arange(u.shape[1]) / fs, exc=r[0, :, 0],
                                                    force=u[0, :, 0], pos=y[0, :, 0]),
                     dict(fs=fs, period=period, r_entry="input", references=["exc"], inputs=["force"],
                          outputs=["pos"]))
    plain = run_json("fit", path, "--out", tmp_path / "plain.npz")
    assert abs(plain["modes"][1]["frequency_hz"] / 180.0 - 1) > 1e-4  # the delay biases the mode
    walked = run_json("fit", path, "--fit-delay", "--out", tmp_path / "walked.npz")
    assert any(n.startswith("input delay: the fit ended at 1 samples") for n in walked["start_notes"])
    assert walked["delay_note"] is None
    # within 3 standard deviations: the fit reports 0.0022 samples on these 6 periods (all used: the first
    # is no transient)
    np.testing.assert_allclose(load_model(tmp_path / "walked.npz").input_delay * fs, [1.5], atol=3 * 0.0022)
    _check_modes(walked, SISO)
    delayed = run_json("fit", path, "--fit-delay", "2.7e-4", "--out", tmp_path / "delay.npz", codes=(0, 1))
    assert delayed["fits"][0]["n_params"] == plain["fits"][0]["n_params"] + 1
    assert any("input delay of the start: 0.00027 s (1.35 samples)" in n for n in delayed["start_notes"])
    np.testing.assert_allclose(load_model(tmp_path / "delay.npz").input_delay * fs, [1.5], atol=3 * 0.0022)
    _check_modes(delayed, SISO)
    d, path = siso
    more = run_json("fit", path, "--fit-feedthrough", "--parasitic-stiffness", "--out", d / "more.npz",
                    "--max-iter", "3", codes=(0, 1))
    # D (1) + parasitic stiffness and damping of the rigid mode (2)
    base = run_json("fit", path, "--out", d / "base.npz", "--max-iter", "3", codes=(0, 1))
    assert more["fits"][0]["n_params"] == base["fits"][0]["n_params"] + 3
    named = run_json("fit", path, "--parasitic-stiffness", "pos", "--out", d / "named.npz", "--max-iter", "3",
                     codes=(0, 1))
    assert named["fits"][0]["n_params"] == base["fits"][0]["n_params"] + 2


def test_fit_error_bands_follow_the_data(open2x3_fit, siso, siso_fit):
    """Row 9: the nominal FRF-error bands are capped below Nyquist and named by their edges (2 kHz
    data: 1-20 Hz and 20 Hz-1 kHz; at 10 kHz 1-20 Hz and 20 Hz-3 kHz); the command's bands follow the
    excited band of the data (issue 19)."""
    from workbench.fit.dataset import band_lines, error_bands

    assert list(error_bands(10_000.0)) == ["rigid_1_20hz", "band_20hz_3khz"]
    assert [b["hz"] for b in error_bands(10_000.0).values()] == [(1.0, 20.0), (20.0, 3000.0)]
    assert [b["label"] for b in error_bands(2000.0).values()] == ["1-20 Hz", "20 Hz-1 kHz"]
    assert band_lines([999.0, 1000.0], error_bands(2000.0)["band_20hz_1khz"]).tolist() == [True, False]
    assert band_lines([3000.0], error_bands(10_000.0)["band_20hz_3khz"]).tolist() == [True]
    fit = open2x3_fit[3]
    for errors in (fit["frf_errors"]["start"], fit["frf_errors"]["refined"]):
        # the command's bands follow the excited band (2-794 Hz): its first 20 x 2 Hz, then the rest
        assert list(errors) == ["band_2hz_40hz", "band_40hz_794hz"] and all(np.isfinite(list(errors.values())))
    assert fit["frf_errors"]["refined"]["band_40hz_794hz"] < 0.05
    keys = list(siso_fit[3]["frf_errors"]["refined"])
    assert keys and all(k.startswith("band_") for k in keys), keys  # named by the band, never "rigid"
    code, text, _ = run("fit", siso[1], "--out", siso_fit[0] / "bands.npz", "--quiet", "--max-iter", "3")
    line = next(t for t in text.splitlines() if t.startswith("FRF error against the measured FRF (median, "))
    # the bands are named by their edges; a band is shown only where the FRF is the plant's response
    assert "1-20 Hz" not in line and " Hz-" in line, line


def test_paper_stage_with_a_fractional_input_delay_fitted_with_fit_delay(tmp_path):
    """Row 6 on the paper's stage: a 1.5-sample input delay (the ``delay`` effect), short periods
    (0.2 s, 2 kept per experiment), identified and fitted by ``workbench fit --fit-delay``: six
    rigid modes, the two flexible modes right, no spurious (unstable or overdamped) poles kept
    as modes, the delay recovered, both fits converged (the first one stops at the end of the
    sample interval it searches and is restarted in the next one, a note says so)."""
    from workbench.data import save_dataset
    from workbench.effects import InputDelay
    from workbench.experiment import ExperimentConfig, run_experiment
    from workbench.fit import load_model
    from workbench.models import paper_model
    from workbench.stage import Stage

    fs = 10_000.0
    config = ExperimentConfig(fs=fs, period=2000, n_periods=4, band=(5.0, 4000.0))
    path = save_dataset(tmp_path / "delayed.npz", run_experiment(Stage(effects=(InputDelay(1.5 / fs),)), config, rng=0))
    fit = run_json("fit", path, "--fit-delay", "--max-iter", "30", "--out", tmp_path / "fit.npz", codes=(0,))
    assert fit["converged"] and [f["converged"] for f in fit["fits"]] == [True, True], fit["fits"]
    assert any("both fits restarted" in n for n in fit["start_notes"]), fit["start_notes"]
    truth = paper_model()
    assert [m["kind"] for m in fit["modes"]] == ["rigid"] * 6 + ["flexible"] * 2
    assert [m["name"] for m in fit["modes"]] == list(truth.mode_names)
    flex = [m for m in fit["modes"] if m["kind"] == "flexible"]
    fl = truth.indices("flexible")
    np.testing.assert_allclose([m["frequency_hz"] for m in flex], truth.frequency_hz[fl], rtol=1e-4)
    np.testing.assert_allclose([m["damping_ratio"] for m in flex], truth.zeta[fl], rtol=0.02)
    model = load_model(tmp_path / "fit.npz")
    np.testing.assert_allclose(model.input_delay * fs, 1.5, rtol=0.02)
    poles = model.to_statespace().poles()
    assert np.all(poles.real <= 1e-9 * np.maximum(np.abs(poles), 1.0)), poles[poles.real > 0]
    assert fit["delay_note"] is None


def test_automatic_order_and_horizon_fit_the_data(tmp_path):
    """Row 10: the automatic order never exceeds what the data support, the default horizon what
    the record holds; both are said."""
    from workbench.data import Dataset
    from workbench.identify import identify_ort, select_order
    from workbench.identify._subspace import _choose_order

    # ten values of signal and noise, then rank the data cannot have (rounding level)
    s = np.concatenate([np.geomspace(1.0, 1e-3, 4), np.geomspace(1e-4, 5e-5, 6), np.full(30, 1e-14),
                        np.full(56, 1e-30)])
    assert select_order(s) == 4
    for weighting in ("moesp", "n4sid"):
        chosen = _choose_order(s, weighting, 96, 1, None, None)
        assert chosen.order <= 10 and chosen.order_auto <= 10
    one = modal([53.4, 102.8], [0.02, 0.015], [[1.0], [0.3]], [[1.0, 0.5]])
    _, u, y = periodic_data(one, 2000.0, 200, 6, (10.0, 600.0), seed=4, noise=1e-3)
    res = identify_ort(Dataset.open_loop(2000.0, u, y, period=200))
    assert res.horizon == 25 and res.order == 4
    assert "horizon: the default 96 block rows need a longer record; using 25" in res.diagnostics["notes"][0]


def test_fit_starts_from_an_identified_file(open2x3):
    """Row 11: ``fit --from identified.npz`` uses that estimate; identification options on ``fit``."""
    d, files, opts = open2x3
    run_json("identify", *files, *opts, "--horizon", "12", "--weighting", "n4sid", "--out", d / "id12.npz")
    fit = run_json("fit", *files, *opts, "--from", d / "id12.npz", "--out", d / "from12.npz")
    assert fit["identified"] == dict(order=6, horizon=12, weighting="n4sid", method="periodic")
    again = run_json("fit", *files, *opts, "--horizon", "10", "--method", "periodic", "--weighting", "cva",
                     "--out", d / "h10.npz")
    assert again["identified"] == dict(order=6, horizon=10, weighting="cva", method="periodic")
    _check_modes(again, OPEN)
    code, _, err = run("fit", *files, *opts, "--from", d / "id8.npz", "--order", "6", "--out", d / "x.npz")
    assert code == 2 and "--order: expected no identification option with --from" in err


def test_modal_messages_for_a_siso_model(tmp_path):
    """Row 12: the SISO paper-criteria verdict is explained beside PBH, an exact model converts
    with a tiny error (also when badly scaled), the H2 band is explained."""
    from workbench.fit import save_model
    from workbench.modal import modal_criteria, to_modal

    two = modal([0.0, 53.4, 102.8], [0.0, 0.02, 0.015], [[1.0], [0.5], [0.3]], [[1.0, 0.4, -0.7]])
    T = np.random.default_rng(1).standard_normal((6, 6))
    for model in (two.to_statespace().transform(T), two.to_statespace().c2d(1 / 2000).transform(T)):
        conv = to_modal(model, warn=False)
        assert conv.modal.kinds == ("rigid", "flexible", "flexible") and conv.conversion_error < 1e-6, conv.warnings
        np.testing.assert_allclose(conv.modal.frequency_hz[1:], [53.4, 102.8], rtol=1e-7)
    crit = modal_criteria(conv.modal)
    assert not crit.paper_verdict["controllable"] and crit.controllable
    save_model(tmp_path / "two.npz", two, fs=2000.0)
    code, text, _ = run("modal", tmp_path / "two.npz")
    assert code == 0 and "Lemma 1 assumes the flexible input rows b_i linearly independent" in text
    assert "with 1 input and 2 flexible modes the rows cannot be independent" in text
    assert "Band of the H2 norms: 1-53.4 Hz, from 1 Hz up to the lowest non-rigid mode" in text
    assert "(exact: the model is in the modal class)" in text
    out = run_json("modal", tmp_path / "two.npz", "--band-hz", "2", "40")
    assert out["band_hz"] == [2.0, 40.0] and out["verdict_notes"] and "band H2" in out["band_note"]


def test_csv_error_names_the_missing_column(tmp_path):
    """Row 13: a renamed column is named as missing (not a repeated one blamed)."""
    from workbench.data import Dataset, save_dataset

    rng = np.random.default_rng(0)
    ds = Dataset(fs=100.0, r=rng.standard_normal((40, 1)), u=rng.standard_normal((40, 1)),
                 y=rng.standard_normal((40, 1)), reference_names=["force"], input_names=["force"],
                 output_names=["pos"])
    path = save_dataset(tmp_path / "d.csv", ds)
    path.write_text(path.read_text().replace("t,force,force,pos", "t,force,force,position"))
    with pytest.raises(DatasetError, match=r"^outputs: column 'pos' not found in .*columns are \['t', 'force', "
                                           r"'force', 'position'\]"):
        load_dataset(path)


def test_command_runs_single_threaded_blas_unless_told():
    """Row 14: ``workbench`` sets one BLAS thread unless a thread variable is set."""
    env: dict = {}
    assert single_threaded_blas(env) and env["OPENBLAS_NUM_THREADS"] == "1" and env["OMP_NUM_THREADS"] == "1"
    env = {"OMP_NUM_THREADS": "4"}
    assert not single_threaded_blas(env) and env == {"OMP_NUM_THREADS": "4"}


def test_start_folds_poles_of_an_estimate_on_the_negative_real_axis():
    """An estimate with a pole at z = -0.48 (noise at Nyquist, no continuous equivalent) still
    gives a start: the pole is folded into D, which is noted."""
    from workbench.fit import default_start
    from workbench.models import StateSpaceModel

    G = OPEN.to_statespace().c2d(1 / 2000)
    n = G.n_states
    A = np.block([[G.A, np.zeros((n, 1))], [np.zeros((1, n)), np.array([[-0.48]])]])
    est = StateSpaceModel(A, np.vstack([G.B, 1e-3 * np.ones((1, 2))]), np.hstack([G.C, 1e-3 * np.ones((3, 1))]),
                          G.D, 1 / 2000)
    start, notes, _ = default_start(est)
    np.testing.assert_allclose(start.frequency_hz, OPEN.frequency_hz, rtol=1e-9)
    assert any(n.startswith("estimate: 1 pole(s) on the negative real axis") for n in notes)


def test_a_resonance_at_the_rigid_tolerance_is_a_fragment_of_the_cluster():
    """A square plant with fewer rigid pole pairs than inputs and a 'resonance' within twice the
    rigid tolerance: the resonance is a fragment of the rigid cluster (dropped, counted as a
    rigid mode), and the modes after it are numbered from m1 again."""
    from workbench.fit import starting_model

    truth = modal([0.0, 0.0, 300.0], [0.0, 0.0, 0.01], [[1.0, 0.2], [0.1, 0.9], [0.5, 0.5]],
                  [[1.0, 0.0, 0.3], [0.0, 1.0, -0.4]], output_names=["x", "y"])
    conv = modal([0.0, 13.0, 300.0], [0.0, 0.03, 0.01], [[1.0, 0.2], [0.05, 0.4], [0.5, 0.5]],
                 [[1.0, 0.1, 0.3], [0.0, 0.8, -0.4]], output_names=["x", "y"], mode_names=["x", "m1", "m2"])

    class Lines:
        f_hz = np.geomspace(1.0, 800.0, 60)
        G = truth.to_statespace().c2d(1 / 2000).frequency_response(f_hz)

    evidence = dict(tol_hz=10.0, poles_within=2, max_within_hz=0.1, lowest_other_hz=13.0, conversion=1)
    start, notes = starting_model(conv, Lines, 2000.0, evidence=evidence)
    assert start.kinds == ("rigid", "rigid", "flexible") and start.mode_names == ("x", "y", "m1")
    assert notes[0].startswith("rigid modes: 2 from the data: 2 poles of the estimate within the rigid tolerance 10 Hz")
    assert "modes renumbered after the dropped fragment: m2 -> m1" in notes
    np.testing.assert_allclose(start.c_q[:, :2] @ start.b[:2], truth.c_q[:, :2] @ truth.b[:2], rtol=0.05, atol=0.02)
