"""Measured excitation and rigid modes with viscous damping (records of real machines).

* the period of a repeating reference found from the data (a partial last period dropped), a
  transient first period found, a reference periodic only within its noise accepted;
* a rigid mode with viscous damping (an integrator with a real pole) as a mode kind of its own,
  against scipy's zero-order hold and python-control's responses;
* a closed-loop positioning axis simulated without the workbench (``tests/positioning_axis.py``:
  scipy, 10 substeps per sample, encoder quantization, 3.98 periods of a point-to-point setpoint)
  through ``workbench identify -> fit`` with default options: the period detected, the viscous
  pole kept, the mass within 5 % and within 3 of its standard deviations (their honesty over
  seeds: ``tests/eval_viscous_axis.py``, ``docs/fit.md``);
* a simulation fit far below 0 % is a warning.
"""

from __future__ import annotations

import json

import numpy as np
import positioning_axis as axis
import pytest
import scipy.signal
from cli_run import run

from workbench.data import Dataset
from workbench.fit.files import load_model, save_model
from workbench.fit.structure import ModalStructure, StructureOptions
from workbench.identify import identify_ort
from workbench.modal import to_modal
from workbench.models import ModalModel, StateSpaceModel
from workbench.periodicity import detect_period, detect_transient, period_spread, prepare_periodic


# -- the period, its spread, a transient ------------------------------------------------------
def test_period_of_a_setpoint_profile_is_found_and_the_partial_period_reported():
    one = axis.setpoint()
    x = np.tile(one, 4)[: axis.N_SAMPLES]
    found = detect_period(x)
    assert (found.period, found.n_periods, found.partial) == (axis.PERIOD, 3, axis.N_SAMPLES - 3 * axis.PERIOD)
    assert found.spread < 1e-12
    # a slow profile is close to itself at small lags: not taken for its period; nor twice the period
    assert found.period == axis.PERIOD
    # within its noise: a measured drive voltage with 1.5e-4 period-to-period spread
    rng = np.random.default_rng(3)
    t = np.arange(9 * 512)
    v = np.sin(2 * np.pi * 7 * t / 512) + 0.5 * np.sin(2 * np.pi * 23 * t / 512 + 1.0)
    noisy = v + 1.5e-4 * np.std(v) * rng.standard_normal(t.size)
    found = detect_period(noisy)
    assert found.period == 512 and found.partial == 0
    assert 1.2e-4 < found.spread < 1.8e-4
    assert period_spread(noisy, 512) == pytest.approx(found.spread)


def test_records_that_do_not_repeat_have_no_period():
    rng = np.random.default_rng(0)
    assert detect_period(rng.standard_normal(3000)) is None
    assert detect_period(np.cumsum(rng.standard_normal(3000))) is None  # a random walk: slow, never repeats
    assert detect_period(np.linspace(0, 1, 3000)) is None
    x = np.tile(rng.standard_normal(1000), 3) + 0.2 * rng.standard_normal(3000)  # 20 % spread: too noisy
    assert detect_period(x) is None
    assert detect_period(x, max_spread=0.3).period == 1000


def test_a_transient_first_period_is_detected_and_dropped():
    rng = np.random.default_rng(2)
    period, n_per = 200, 4
    t = np.arange(period * n_per)
    r = np.sin(2 * np.pi * 3 * t / period)[:, None]
    y = np.sin(2 * np.pi * 3 * t / period - 0.4)[:, None] + 0.01 * rng.standard_normal((t.size, 1))
    u = r + 0.01 * rng.standard_normal((t.size, 1))
    steady = Dataset(fs=100.0, r=r, u=u, y=y)
    ds, notes = prepare_periodic(steady)
    assert ds.period == period and ds.metadata["transient_periods"] == 0
    assert any("none detected" in n for n in notes), notes
    y_tr = y.copy()
    y_tr[:period, 0] += 0.2 * np.exp(-t[:period] / 30.0)  # the loop settling in the first period
    check = detect_transient(u, y_tr, period)
    assert check.transient and check.ratio > 10
    ds, notes = prepare_periodic(steady.replace(y=y_tr))
    assert ds.metadata["transient_periods"] == 1 and any("dropped" in n for n in notes)
    # a record that says how many periods to drop keeps its word; fewer than 3 periods: no test
    told = steady.replace(metadata={"transient_periods": 1})
    assert prepare_periodic(told)[0].metadata["transient_periods"] == 1
    assert detect_transient(u[: 2 * period], y[: 2 * period], period) is None


def test_a_reference_periodic_within_its_noise_is_identified_periodically():
    """The measured drive voltage (1.5e-4 spread) is r: 'periodic' accepted, the spread noted."""
    rng = np.random.default_rng(5)
    fs, period, n_per = 400.0, 256, 5
    sys_d = scipy.signal.cont2discrete(scipy.signal.tf2ss([400.0], [1.0, 2 * 0.02 * 60.0, 60.0**2]), 1 / fs)
    t = np.arange(period * n_per)
    k = np.arange(1, 60)
    drive = sum(np.cos(2 * np.pi * kk * t / period + rng.uniform(0, 2 * np.pi)) for kk in k)
    _, y, _ = scipy.signal.dlsim(sys_d, drive)
    voltage = drive + 1.5e-4 * np.std(drive) * rng.standard_normal(t.size)
    ds = Dataset(fs=fs, r=voltage[:, None], u=drive[:, None], y=y + 1e-4 * np.std(y) * rng.standard_normal(y.shape),
                 period=period, r_entry="input", metadata={"transient_periods": 1})
    res = identify_ort(ds, 2, method="periodic")
    assert res.method == "periodic"
    assert any("within its noise" in n for n in res.notes), res.notes
    f = [m["frequency_hz"] for m in res.modes() if m["kind"] == "flexible"]
    assert f == [pytest.approx(60.0 / (2 * np.pi), rel=2e-3)]


# -- the viscous mode kind ----------------------------------------------------------------------
def _viscous_axis(mass=95.0, pole_hz=0.34):
    return ModalModel([2 * np.pi * pole_hz], [0.0], [[1.0 / mass]], [[1.0]], [[0.0]], kinds=["viscous"],
                      input_names=["force"], output_names=["position"], mode_names=["position"])


def test_viscous_mode_responses_match_scipy_and_python_control():
    m = _viscous_axis()
    a = 2 * np.pi * 0.34
    f = np.array([0.05, 0.34, 3.0, 40.0, 300.0])
    s = 2j * np.pi * f
    G_true = 1 / (95.0 * s * (s + a))
    assert np.allclose(m.frequency_response(f)[:, 0, 0], G_true, rtol=1e-12)
    assert np.allclose(np.sort(m.poles().real), [-a, 0.0])
    fs = 1000.0
    num, den, _ = scipy.signal.cont2discrete(([1 / 95.0], [1.0, a, 0.0]), 1 / fs, method="zoh")
    z = np.exp(s / fs)
    G_zoh = np.polyval(num.ravel(), z) / np.polyval(den, z)
    assert np.allclose(m.zoh_response(f, 1 / fs)[:, 0, 0], G_zoh, rtol=1e-8)
    ctl = m.to_statespace().to_control()
    assert np.allclose(np.asarray(ctl(s)).reshape(-1), G_true, rtol=1e-10)
    # the CasADi structure: exact ZOH (Taylor form) and the rate among its parameters
    st = ModalStructure.from_model(m, StructureOptions(), dt=1 / fs)
    assert np.allclose(st.frequency_response(st.p0, f)[:, 0, 0], G_zoh, rtol=1e-8)
    assert "rigid.damping" in st.labels and st.n_params == 2
    back = st.to_modal(st.p0)
    assert back.kinds == ("viscous",) and back.omega[0] == pytest.approx(a)


def test_conversion_chooses_the_viscous_kind_from_the_pole(tmp_path):
    m = _viscous_axis()
    disc = m.to_statespace().c2d(1e-3)
    conv = to_modal(disc, rigid_tol_hz=0.8, viscous_min_hz=0.16, warn=False)
    assert conv.modal.kinds == ("viscous",)
    assert conv.modal.frequency_hz[0] == pytest.approx(0.34, rel=1e-6)
    assert 1 / conv.modal.b[0, 0] == pytest.approx(95.0, rel=1e-6)
    assert conv.rigid_error < 1e-6
    # without viscous_min_hz (or a pole the lines do not resolve) it is a double integrator, as before
    assert to_modal(disc, rigid_tol_hz=0.8, warn=False).modal.kinds == ("rigid",)
    assert to_modal(disc, rigid_tol_hz=0.8, viscous_min_hz=1.0, warn=False).modal.kinds == ("rigid",)
    # a double integrator never becomes viscous
    rigid = ModalModel([0.0], [0.0], [[0.01]], [[1.0]], [[0.0]]).to_statespace().c2d(1e-3)
    assert to_modal(rigid, rigid_tol_hz=0.8, viscous_min_hz=0.01, warn=False).modal.kinds == ("rigid",)
    # a cluster of one rigid and one viscous axis, under a random similarity transform: exact, each its kind
    two = ModalModel([0.0, 2 * np.pi * 0.5, 2 * np.pi * 40], [0.0, 0.0, 0.02],
                     [[0.02, 0.005], [0.003, 0.01], [0.5, 0.2]], [[1, 0, 0.3], [0, 1, -0.4]], np.zeros((2, 3)),
                     kinds=["rigid", "viscous", "flexible"], output_names=["x", "y"])
    d2 = two.to_statespace().c2d(1e-3)
    T = np.random.default_rng(0).standard_normal((6, 6))
    mixed = StateSpaceModel(np.linalg.solve(T, d2.A @ T), np.linalg.solve(T, d2.B), d2.C @ T, d2.D, 1e-3)
    conv = to_modal(mixed, rigid_tol_hz=2.0, viscous_min_hz=0.2, warn=False)
    assert conv.modal.kinds == ("rigid", "viscous", "flexible")
    assert conv.modal.frequency_hz[1] == pytest.approx(0.5, rel=1e-8)
    assert np.allclose(conv.modal.b[:2], two.b[:2], rtol=1e-7) and conv.conversion_error < 1e-8
    # model files keep the kind
    path = save_model(tmp_path / "axis.npz", m)
    back = load_model(path)
    assert back.kinds == ("viscous",) and np.allclose(back.frequency_response([1.0]), m.frequency_response([1.0]))


# -- the positioning axis through the command line -------------------------------------------
@pytest.fixture(scope="module")
def axis_csv(tmp_path_factory):
    return axis.write_csv(tmp_path_factory.mktemp("axis") / "axis.csv", seed=0)


CSV_ARGS = ("--inputs", "force", "--outputs", "position", "--references", "setpoint", "--r-entry", "reference")


def test_positioning_axis_identify_then_fit_with_defaults(axis_csv, tmp_path):
    """3.98 periods, no period given: detected, the viscous pole kept, the mass within 5 %."""
    code, out, err = run("identify", axis_csv, *CSV_ARGS, "--out", tmp_path / "id.npz", "--json")
    assert code == 0, err
    ident = json.loads(out)
    assert ident["method"] == "periodic"
    assert any(f"period: {axis.PERIOD} samples" in n and "partial last period" in n for n in ident["notes"])
    code, out, err = run("fit", axis_csv, *CSV_ARGS, "--from", tmp_path / "id.npz", "--out", tmp_path / "fit.npz",
                         "--json")
    assert code == 0, err
    fit = json.loads(out)
    assert fit["converged"]
    assert [m["kind"] for m in fit["modes"]] == ["viscous"]
    mode = fit["modes"][0]
    assert mode["frequency_hz"] == pytest.approx(axis.POLE_HZ, rel=0.05)
    b, b_std = fit["rigid_b"][0][0], fit["rigid_b_std"][0][0]
    mass, mass_std = 1 / b, b_std / b**2
    assert mass == pytest.approx(axis.MASS, rel=0.05)
    assert 0 < mass_std < 0.05 * axis.MASS
    assert abs(mass - axis.MASS) <= 3 * mass_std, (mass, mass_std)
    assert abs(mode["frequency_hz"] - axis.POLE_HZ) <= 3 * mode["frequency_hz_std"]
    # the SML refinement needs more noise degrees of freedom than 3 periods of one output give: said so
    assert any("not SML" in n for n in fit["start_notes"]), fit["start_notes"]
    assert any("viscous damping" in n for n in fit["start_notes"])
    assert any("transient" in n for n in fit["data_notes"])


def test_an_absurd_simulation_fit_is_a_warning(axis_csv, tmp_path):
    """As not periodic (--period 0) the projection method's model simulates the record far below 0 %
    (the first 6 s of the record: -3e19 %, the whole record -9e77 %)."""
    short = tmp_path / "short.csv"
    short.write_text("\n".join(axis_csv.read_text().splitlines()[:6001]) + "\n")
    code, out, err = run("identify", short, *CSV_ARGS, "--period", "0", "--out", tmp_path / "id.npz", "--json")
    assert code == 0
    res = json.loads(out)
    assert res["method"] == "projection" and min(res["fit_percent"]) < 0
    assert any(n.startswith("warning: simulation fit below 0 %") for n in res["notes"])
    assert "warning: simulation fit below 0 %" in err


def test_pole_placement_on_a_viscous_axis_places_the_poles_of_the_damped_plant():
    """The viscous mode is a rigid axis of the design; the placement is exact on its own A."""
    from workbench.controllers.pole_placement import pole_placement_design

    m = _viscous_axis()
    d = pole_placement_design(m, 1000.0, {"bandwidth_hz": 20.0})
    got = np.sort_complex(np.linalg.eigvals(d.A - d.B @ d.F))
    want = np.sort_complex(np.asarray(d.feedback_poles, complex))
    assert np.allclose(got, want, atol=1e-8)
    got_o = np.sort_complex(np.linalg.eigvals(d.Ad - d.Ad @ d.M @ d.C))
    assert np.allclose(got_o, np.sort_complex(np.asarray(d.observer_poles, complex)), atol=1e-8)
    assert np.allclose(d.Ad, m.to_statespace().c2d(1e-3).A[:2, :2])  # the damped plant, not 1/s^2


def test_the_frf_of_a_record_without_its_period_names_the_period_it_repeats_with():
    from workbench.errors import DatasetError
    from workbench.frf import estimate_frf

    r, u, y = axis.simulate(0, n_samples=3 * axis.PERIOD + 500, lead_in=axis.PERIOD)
    ds = Dataset(fs=axis.FS, r=r[:, None], u=u[:, None], y=y[:, None], r_entry="reference")
    with pytest.raises(DatasetError, match=f"r repeats every {axis.PERIOD} samples .3 whole periods, 500 samples"):
        estimate_frf(ds)
    ready, notes = prepare_periodic(ds)
    assert ready.period == axis.PERIOD and ready.n_samples == 3 * axis.PERIOD
    assert estimate_frf(ready).n_periods == 3 - ready.metadata["transient_periods"]
