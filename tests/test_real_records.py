"""Real records through every command (issue 19, items 1, 2, 5, 6, 7): CSV files as instruments
write them, sample ranges, defaults taken from the data, nothing that crashes, short records
refused, and the ground-vibration record of ``tests/gvt_record.py`` (simulated without the
workbench) through ``identify -> modal -> fit -> gap`` with default options.

Each test names the friction point of the issue it covers. The heavier evaluation of both
ground-vibration records (linear and with a cubic mount) is ``tests/eval_gvt_record.py``.
"""

from __future__ import annotations

import contextlib
import io
import json
import math

import gvt_record
import numpy as np
import pytest
import scipy.signal
from cli_run import run

from workbench.cli import main
from workbench.data import Dataset, load_dataset, output_kind
from workbench.errors import DatasetError, IdentificationError, ModalError
from workbench.frf import estimate_frf, excited_lines
from workbench.io import dumps_json, jsonable
from workbench.models import StateSpaceModel

# -- a small structure simulated with scipy (two modes, one force, two displacements) ---------
FS, PERIOD = 1000.0, 500
F_SMALL, Z_SMALL = np.array([31.0, 87.0]), np.array([0.02, 0.01])


def small_record(n_periods: int = 6, seed: int = 0, noise: float = 1e-3):
    """``u (n, 1), y (n, 2)``: a full multisine 5-200 Hz through two modes (exact ZOH), from rest."""
    rng = np.random.default_rng(seed)
    w = 2 * np.pi * F_SMALL
    A = np.zeros((4, 4))
    A[[0, 1], [2, 3]] = 1.0
    A[2:, :2], A[2:, 2:] = -np.diag(w**2), -np.diag(2 * Z_SMALL * w)
    B = np.array([[0.0], [0.0], [1.0], [0.7]])
    C = np.array([[1.0, 0.5, 0.0, 0.0], [0.4, -1.0, 0.0, 0.0]])
    k = np.arange(3, 101)
    X = np.zeros(PERIOD // 2 + 1, complex)
    X[k] = np.exp(2j * np.pi * rng.uniform(size=k.size))
    u = np.tile(np.fft.irfft(X, n=PERIOD), n_periods)
    u /= np.std(u)
    _, y, _ = scipy.signal.dlsim(scipy.signal.cont2discrete((A, B, C, np.zeros((2, 1))), 1 / FS, method="zoh"), u)
    y = y + noise * np.std(y, axis=0) * rng.standard_normal(y.shape)
    return u[:, None], y


def write_small_csv(path, n_periods: int = 6, sep: str = ",") -> str:
    u, y = small_record(n_periods)
    lines = [sep.join(["t [s]", "force [N]", "x1 [um]", "x2 [um]", "note", ""])]
    for i in range(u.shape[0]):
        lines.append(sep.join([f"{i / FS:.6f}", f"{u[i, 0]:.12g}", f"{y[i, 0]:.12g}", f"{y[i, 1]:.12g}",
                               "" if i % 3 else "x", ""]))
    path.write_text("\n".join(lines) + "\n")
    return str(path)


SMALL = ["--open-loop", "--inputs", "force", "--outputs", "x1,x2", "--period", str(PERIOD)]


# -- item 5: CSV as instruments write it ---------------------------------------------------------
def test_logger_csv_trailing_comma_units_half_empty_fs_and_unused_columns(tmp_path):
    """'load the CSV: refused: expected a number, got '' on line 2': a trailing comma (an empty
    column name), unit-suffixed names, a blank-celled column nobody asked for, an ``Fs`` column
    filled on the first rows only."""
    rec = gvt_record.record(1, seed=1)
    rec = {k: v[:1000] for k, v in rec.items()}
    path = gvt_record.write_csv(tmp_path / "gvt.csv", rec)
    assert path.read_text().splitlines()[0].endswith(",") and ",400,\n" in path.read_text()
    ds = load_dataset(path, inputs=["force"], outputs=["acc1", "acc2 [m/s^2]", "acc3"], open_loop=True)
    assert ds.fs == 400.0 and ds.input_names == ("force",) and ds.output_names == ("acc1", "acc2", "acc3")
    np.testing.assert_allclose(ds.y[0], rec["acc"], rtol=1e-8)
    assert ds.metadata["units"] == {"force": "N", "acc1": "m/s^2", "acc2": "m/s^2", "acc3": "m/s^2"}
    assert output_kind(ds)[0] == "acceleration"


def test_semicolon_separator_with_decimal_comma_and_unused_text_column(tmp_path):
    text = "time [s];u;y;comment;\n" + "".join(f"{k / 10:.1f};{k},5;{2 * k};{'ok' if k % 2 else ''};\n"
                                                for k in range(8)).replace(".", ",")
    path = tmp_path / "semi.csv"
    path.write_text(text)
    ds = load_dataset(path, inputs=["u"], outputs=["y"], open_loop=True)
    assert ds.fs == pytest.approx(10.0) and ds.u[0, :3, 0].tolist() == [0.5, 1.5, 2.5]


@pytest.mark.parametrize("edit, field, where", [
    (lambda t: t.replace(",400,\n", ",401,\n", 2), "Fs", "line 4"),              # two sample rates
    (lambda t: t.replace("\n0.005,", "\n0.005x,", 1), "time [s]", "line 4"),     # a bad time cell
    (lambda t: t.replace("\n0.0075,", "\n0.0075,,", 1), "path", "line 5"),        # a row too long
])
def test_csv_refusals_name_column_and_line(tmp_path, edit, field, where):
    rec = {k: v[:50] for k, v in gvt_record.record(1, seed=1).items()}
    path = gvt_record.write_csv(tmp_path / "gvt.csv", rec)
    path.write_text(edit(path.read_text()))
    with pytest.raises(DatasetError) as info:
        load_dataset(path, inputs=["force"], outputs=["acc1"], open_loop=True)
    msg = str(info.value)
    assert msg.startswith(f"{field}:") and where in msg, msg


def test_fs_column_must_agree_with_the_given_rate(tmp_path):
    rec = {k: v[:50] for k, v in gvt_record.record(1, seed=1).items()}
    path = gvt_record.write_csv(tmp_path / "gvt.csv", rec)
    with pytest.raises(DatasetError, match=r"^Fs: expected the sample rate given \(500 Hz\), got 400 on line 2"):
        load_dataset(path, inputs=["force"], outputs=["acc1"], open_loop=True, fs=500.0)


# -- item 6: records as experiments are run --------------------------------------------------------
def test_samples_ranges_cut_and_split_experiments():
    r = np.arange(40.0)[:, None]
    ds = Dataset.open_loop(10.0, r, 2 * r, period=4)
    cut = ds.samples([(8, None)])
    assert cut.n_samples == 32 and cut.u[0, 0, 0] == 8.0 and cut.metadata["samples"] == [[8, 40]]
    two = ds.samples([(0, 8), (-8, None)])
    assert two.n_experiments == 2 and two.u[1, :, 0].tolist() == list(range(32, 40))
    per = two.samples([[(0, 4)], [(4, 8)]])                     # each experiment its own range
    assert per.u[:, :, 0].tolist() == [[0.0, 1.0, 2.0, 3.0], [36.0, 37.0, 38.0, 39.0]]
    for ranges, text in (([(0, 50)], "0 <= START < STOP <= 40"), ([(0, 8), (8, 20)], "lengths [8, 12]"),
                         ([(0, 10)], "whole number of periods of 4 samples")):
        with pytest.raises(DatasetError, match="^samples: expected") as info:
            ds.samples(ranges)
        assert text in str(info.value)


def test_samples_option_on_identify_fit_and_gap(tmp_path):
    """'the CLI has no way to select a sample range': --samples on every command that reads data."""
    path = write_small_csv(tmp_path / "small.csv", n_periods=7)
    code, out, err = run("identify", path, *SMALL, "--samples", f"{PERIOD}:", "--out", tmp_path / "id.npz", "--json")
    assert code == 0, err
    for cmd in ("identify", "fit", "gap"):
        code, _, err = run(cmd, path, *SMALL, "--samples", "0:700", "--out", tmp_path / "x.npz")
        assert code == 2 and "samples: expected a whole number of periods of 500 samples, got 700" in err, err
        with pytest.raises(SystemExit) as info, contextlib.redirect_stderr(io.StringIO()) as err:
            main([cmd, path, *SMALL, "--samples", "1-2", "--out", str(tmp_path / "x.npz")])
        assert info.value.code == 2 and "expected START:STOP" in err.getvalue()


def test_realizations_of_one_period_each_are_experiments_of_one_input(tmp_path):
    """'ten realizations of an odd random-phase multisine, each one period after a lead-in: fit and
    gap refuse it (period: expected at least 2 periods, got 1)': --samples START:STOP,... makes each
    realization (after its lead-in) an experiment; the FRF's noise is their spread (a note says that it
    holds the nonlinear distortion too)."""
    n_real, lead = 6, 3 * PERIOD
    u = np.concatenate([np.tile(small_record(1, seed=10 + i, noise=0.0)[0][:, 0], 4) for i in range(n_real)])
    w = 2 * np.pi * F_SMALL
    A = np.zeros((4, 4))
    A[[0, 1], [2, 3]] = 1.0
    A[2:, :2], A[2:, 2:] = -np.diag(w**2), -np.diag(2 * Z_SMALL * w)
    C = np.array([[1.0, 0.5, 0.0, 0.0], [0.4, -1.0, 0.0, 0.0]])
    sys_d = scipy.signal.cont2discrete((A, np.array([[0.0], [0.0], [1.0], [0.7]]), C, np.zeros((2, 1))), 1 / FS)
    _, y, _ = scipy.signal.dlsim(sys_d, u)
    y = y + 2e-3 * np.std(y, axis=0) * np.random.default_rng(3).standard_normal(y.shape)
    path = tmp_path / "real.csv"
    path.write_text("t,force,x1,x2\n" + "\n".join(f"{i / FS},{u[i]:.12g},{y[i, 0]:.12g},{y[i, 1]:.12g}"
                                                  for i in range(u.size)) + "\n")
    starts = [i * 4 * PERIOD + lead for i in range(n_real)]
    ranges = ",".join(f"{a}:{a + PERIOD}" for a in starts)
    cols = ["--open-loop", "--inputs", "force", "--outputs", "x1,x2", "--period", str(PERIOD)]
    code, out, err = run("fit", path, *cols, "--samples", ranges, "--out", tmp_path / "f.npz", "--json", "--quiet")
    assert code == 0, err
    fit = json.loads(out)
    # the robust best linear approximation over the realizations (the FRF layer's choice for them):
    # its note says the spread holds the nonlinear distortion (the nonlinear variance)
    assert any("6 realizations" in n and "nonlinear" in n for n in fit["start_notes"]), fit["start_notes"]
    flex = sorted(m["frequency_hz"] for m in fit["modes"] if m["kind"] == "flexible")
    np.testing.assert_allclose(flex, F_SMALL, rtol=1e-3)


def test_exit_codes_in_help_and_iteration_limit_in_json(tmp_path, capsys):
    """'fit exits 1 at its iteration limit, undocumented'."""
    for cmd in ("identify", "fit", "gap"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = capsys.readouterr().out
        assert "exit codes:" in text and "  2  bad input" in text
        assert ("  1  fit only" in text) == (cmd == "fit")
    path = write_small_csv(tmp_path / "small.csv")
    code, out, err = run("fit", path, *SMALL, "--out", tmp_path / "f.npz", "--json", "--max-iter", "1",
                         "--refine", "frf")
    fit = json.loads(out)
    assert code == 1 and fit["exit_code"] == 1 and fit["converged"] is False
    assert fit["status"] == "iteration_limit" and fit["iteration_limit"], fit["status"]


# -- item 1: nothing crashes ----------------------------------------------------------------------
def test_start_at_its_damping_bound_is_moved_inside():
    """'damping of mode m6 (0.999...) does not match its kind 'flexible'': a first fit ended at its bound."""
    from workbench.fit.structure import ZETA_BOUNDS, ModalStructure
    from workbench.models import ModalModel

    for zeta, kind in ((0.9990000000000004, "flexible"), (1e-5, "flexible"), (1.0001, "real"), (2e3, "real")):
        m = ModalModel(np.array([2 * np.pi * 5.0]), np.array([zeta]), np.array([[1.0]]), np.array([[1.0]]),
                       np.array([[0.0]]), kinds=(kind,))
        block = next(b for b in ModalStructure.from_model(m, dt=1e-3).blocks if b.name.endswith(".zeta"))
        lo, hi = ZETA_BOUNDS[kind]
        assert block.lower[0] < 0 < block.upper[0] and lo < block.start[0] < hi, (zeta, kind)


def test_a_resonance_estimated_just_unstable_starts_mirrored_not_dropped():
    """The 7.32 Hz mode of the record with a cubic mount came out of the subspace step with damping
    -0.0004 and was dropped from the fit's start (one mode fewer, 11 % off): a resonance no more
    unstable than the lightest mode is stable starts with its damping mirrored, with a note; one
    far more unstable (-0.05 here) and one below the lowest resonance are still dropped."""
    from workbench.fit.start import starting_model
    from workbench.models import ModalModel

    f = np.array([2.0, 3.9, 7.32, 8.0, 9.18])
    zeta = np.array([-0.001, 0.01, -0.0004, -0.05, 0.0035])
    m = ModalModel(2 * np.pi * f, zeta, np.ones((5, 1)), np.ones((1, 5)), np.zeros((1, 5)),
                   kinds=("flexible",) * 5)

    class Lines:
        f_hz = np.linspace(2.0, 15.0, 50)
        G = np.zeros((50, 1, 1), complex)

    start, notes = starting_model(m, Lines, 400.0, rigid="none")
    kept = sorted(start.frequency_hz)
    np.testing.assert_allclose(kept, [3.9, 7.32, 9.18])
    i = int(np.argmin(np.abs(start.frequency_hz - 7.32)))
    assert start.zeta[i] == pytest.approx(0.0004)
    assert any("7.32 Hz) estimated with damping -0.0004 (just unstable)" in n for n in notes), notes
    assert sum(n.startswith("dropped mode") for n in notes) == 2, notes


def test_every_json_number_finite_or_null():
    """'Out of range float values are not JSON compliant': NaN of a band without lines."""
    from workbench.fit.dataset import error_bands

    assert jsonable({"a": [1.0, math.nan, np.float64(np.inf)], "b": (np.int64(3),)}) == {"a": [1.0, None, None],
                                                                                         "b": [3]}
    assert "NaN" not in dumps_json({"x": math.nan}) and json.loads(dumps_json({"x": math.nan})) == {"x": None}
    bands = error_bands(400.0, np.linspace(2.0, 15.0, 50))
    assert list(bands) == ["band_2hz_15hz"]          # the excited band, not the stage's 1-20 Hz "rigid"
    assert list(error_bands(10_000.0, np.linspace(1.0, 3000.0, 9))) == ["band_1hz_20hz", "band_20hz_3khz"]


def test_a_step_that_stops_names_it_and_keeps_the_identified_model(tmp_path):
    path = write_small_csv(tmp_path / "small.csv")
    code, _, err = run("fit", path, *SMALL, "--rigid", "3", "--out", tmp_path / "f.npz", "--quiet")
    assert code == 2 and "step 'modal' stopped: rigid: expected at most" in err, err
    kept = tmp_path / "f.identified.npz"
    assert kept.is_file() and f"kept in {kept}" in err
    code, out, err = run("fit", path, *SMALL, "--from", kept, "--out", tmp_path / "g.npz", "--quiet", "--json",
                         "--fit-feedthrough")
    assert code == 0, err
    notes = json.loads(out)["start_notes"]     # 'the note still says the feedthrough was "set to 0"'
    assert any(n.startswith("feedthrough: fitted") for n in notes) and not any("set to 0" in n for n in notes)


# -- item 2: defaults from the data -----------------------------------------------------------------
def _resonances(f_hz, zeta, dt=None) -> StateSpaceModel:
    w = 2 * np.pi * np.asarray(f_hz)
    blocks = [np.array([[0.0, 1.0], [-wi**2, -2 * z * wi]]) for wi, z in zip(w, zeta)]
    n = 2 * len(blocks)
    A = np.zeros((n, n))
    for i, b in enumerate(blocks):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = b
    ss = StateSpaceModel(A, np.ones((n, 1)), np.ones((1, n)), np.zeros((1, 1)))
    return ss if dt is None else ss.c2d(dt)


def test_rigid_tolerance_from_the_poles_the_data_show():
    """'5 x the lowest excited line = 10 Hz: every mode from 3.9 to 9.2 Hz is called rigid'."""
    from workbench.identify import modes_from_poles, rigid_tolerance

    ss = _resonances(gvt_record.F_HZ, gvt_record.ZETA, dt=1 / 400.0)
    tol, why = rigid_tolerance(ss, 2.0, 400.0)
    assert tol < 2.0 and "lowest lightly damped resonance the data show, 3.9 Hz" in why
    assert [m["kind"] for m in modes_from_poles(ss, tol)] == ["flexible"] * 6
    # a scattered rigid cluster (poles of a few f_lo, heavily damped) below the resonances stays rigid
    A = np.diag([-2 * np.pi * 1.5, -2 * np.pi * 4.0])
    cluster = StateSpaceModel(np.block([[A, np.zeros((2, 2))], [np.zeros((2, 2)), _resonances([200.0], [0.01]).A]]),
                              np.ones((4, 1)), np.ones((1, 4)), np.zeros((1, 1)))
    tol, _ = rigid_tolerance(cluster, 1.0, 10_000.0)
    assert tol == 5.0 and [m["kind"] for m in modes_from_poles(cluster, tol)] == ["rigid", "flexible"]


def test_excited_lines_relative_to_the_excitation_own_noise():
    """'excited lines found with an absolute threshold of 1e-8: all 4095 lines, 0-200 Hz'."""
    u, y = small_record(6)
    noisy = u + 1e-3 * np.random.default_rng(5).standard_normal(u.shape)
    ds = Dataset.open_loop(FS, noisy, y, period=PERIOD)
    frf = estimate_frf(ds)
    assert frf.lines.tolist() == list(range(3, 101))
    R = np.fft.rfft(noisy[PERIOD:].reshape(5, PERIOD, 1), axis=1)[None]
    assert excited_lines(R.mean(axis=1)).size == PERIOD // 2        # the old rule: every bin
    banded = estimate_frf(ds.replace(metadata={**ds.metadata, "excited_lines": {"band_hz": [10.0, 50.0]}}))
    assert banded.f_hz.min() == 10.0 and banded.f_hz.max() == 50.0


def test_modal_default_band_and_its_error_point_to_band_hz():
    """'modal default band: band_hz ... got (1.0, 0.27) with no pointer to --band-hz'."""
    from workbench.modal import modal_criteria, to_modal

    modal = to_modal(_resonances([0.27, 3.0], [0.05, 0.01])).modal
    crit = modal_criteria(modal)
    assert crit.band_hz[1] == pytest.approx(0.27) and crit.band_hz[0] < 0.27
    assert modal_criteria(modal, low_hz=0.1).band_hz[0] == pytest.approx(0.1)
    with pytest.raises(ModalError, match="--band-hz LO HI"):
        modal_criteria(modal, band_hz=(1.0, 0.27))


# -- item 7: bad input stays refused ------------------------------------------------------------------
def test_a_record_too_short_is_refused_naming_samples():
    """'40 samples of a 6 x 6 closed-loop record (two 20-sample periods) return a model, exit 0'."""
    from workbench.identify import identify_ort

    rng = np.random.default_rng(0)
    r = np.tile(rng.standard_normal((6, 20, 6)), (1, 2, 1))
    ds = Dataset(fs=1000.0, r=r, u=r + 0.01 * rng.standard_normal(r.shape), y=rng.standard_normal((6, 40, 6)),
                 period=20, r_entry="input")
    with pytest.raises(IdentificationError, match=r"^samples: expected at least 32 samples per period .* got 20"):
        identify_ort(ds)


# -- the acceptance record: identify -> modal -> fit -> gap with default options ----------------------
@pytest.fixture(scope="module")
def gvt_chain(tmp_path_factory):
    d = tmp_path_factory.mktemp("gvt")
    csv = gvt_record.write_csv(d / "record.csv", gvt_record.record(7, seed=0))  # 1 transient + 6 for SML
    cols = ["--open-loop", "--inputs", "force", "--outputs", "acc1,acc2,acc3", "--period", str(gvt_record.PERIOD)]
    out = {}
    for name, argv in (("identify", ["identify", csv, *cols, "--out", d / "id.npz"]),
                       ("modal", ["modal", d / "id.npz"]),
                       ("fit", ["fit", csv, *cols, "--out", d / "fit.npz", "--quiet"]),
                       ("gap", ["gap", csv, *cols, "--model", d / "fit.npz"])):
        code, text, err = run(*argv, *(["--json"] if name != "modal" else []))
        out[name] = (code, json.loads(text) if name != "modal" and code in (0, 1) else text, err)
    return out


def test_gvt_record_goes_through_every_command(gvt_chain):
    """Done when: exit 0 everywhere; six modes within 0.5 % frequency and 20 % damping; no rigid
    mode; the fit converged and self-consistent (the structure is linear)."""
    for name, (code, _, err) in gvt_chain.items():
        assert code == 0, (name, err)
    fit = gvt_chain["fit"][1]
    assert fit["status"] == "converged" and fit["consistent"] is True
    assert not [m for m in fit["modes"] if m["kind"] == "rigid"]
    flex = [m for m in fit["modes"] if m["kind"] == "flexible"]
    assert len(flex) == 6
    for (f0, z0), m in zip(gvt_record.true_modes(), sorted(flex, key=lambda m: m["frequency_hz"])):
        assert abs(m["frequency_hz"] / f0 - 1) < 0.005 and abs(m["damping_ratio"] / z0 - 1) < 0.2, (f0, z0, m)
    assert list(fit["frf_errors"]["refined"]) == ["band_2hz_15hz"]
    assert any("outputs: acceleration" in n for n in fit["start_notes"])
    assert gvt_chain["gap"][1]["effects"] == []
    assert "rigid modes: 0" in gvt_chain["modal"][1]


# -- the same record with a cubic spring at one mount -------------------------------------------------
#: The cubic mount's stiffness of the fast check (N/m^3): the steady-state accelerations differ
#: from the linear structure's by 2.0 % rms (noise-free), the distortion on the excited lines is
#: 380 times the noise left after averaging six periods: a percent-level distortion, as a
#: hardening mount shows at a test's upper excitation levels, far above the record's noise.
#: ``tests/eval_gvt_cubic.py`` scans 1e2-1e5 (docs/fit.md: where the check holds and where not).
CUBIC_MOUNT = 1e3


@pytest.fixture(scope="module")
def gvt_cubic_chain(tmp_path_factory):
    d = tmp_path_factory.mktemp("gvt_cubic")
    csv = gvt_record.write_csv(d / "record.csv", gvt_record.record(7, cubic=CUBIC_MOUNT, seed=0))
    cols = ["--open-loop", "--inputs", "force", "--outputs", "acc1,acc2,acc3", "--period", str(gvt_record.PERIOD)]
    code, text, err = run("fit", csv, *cols, "--out", d / "fit.npz", "--quiet", "--json")
    return code, json.loads(text) if code in (0, 1) else None, err


def test_gvt_record_with_a_cubic_mount_same_modes_and_not_consistent(gvt_cubic_chain):
    """Done when: the record with a cubic spring at one mount gives the same modes within 1 % and
    a fit that says it is NOT consistent, without crashing (``fit`` with default options, which
    identifies first; identify, modal and gap on such records: ``tests/eval_gvt_cubic.py`` and
    ``tests/eval_gvt_record.py``)."""
    code, fit, err = gvt_cubic_chain
    assert code == 0, err
    assert fit["status"] == "converged" and fit["consistent"] is False and fit["cost_per_dof"] > 3.0
    flex = sorted((m for m in fit["modes"] if m["kind"] == "flexible"), key=lambda m: m["frequency_hz"])
    assert len(flex) == 6 and not [m for m in fit["modes"] if m["kind"] == "rigid"]
    for (f0, _), m in zip(gvt_record.true_modes(), flex):
        assert abs(m["frequency_hz"] / f0 - 1) < 0.01, (f0, m)
