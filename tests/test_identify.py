"""Closed-loop ORT identification: physics checks on simulated closed-loop data."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout
from types import SimpleNamespace

import numpy as np
import pytest

from workbench.controllers import baseline_controller
from workbench.data import Dataset, save_dataset
from workbench.effects import ForceDisturbance, MeasurementNoise
from workbench.errors import IdentificationError
from workbench.experiment import ExperimentConfig, run_experiment
from workbench.identify import IdentifySettings, identify_open_loop, identify_ort, modes_from_poles
from workbench.models import paper_model
from workbench.simulate import simulate_closed_loop
from workbench.stage import Stage

TRUE_F = np.array([918.4, 1031.5])
TRUE_Z = np.array([0.0091, 0.0095])


def flexible(model_or_result, above_hz=500.0):
    modes = model_or_result.modes() if hasattr(model_or_result, "modes") else modes_from_poles(model_or_result)
    fl = [m for m in modes if m["kind"] == "flexible" and m["frequency_hz"] > above_hz]
    return np.array([m["frequency_hz"] for m in fl]), np.array([m["damping_ratio"] for m in fl])


def assert_paper_modes(result, f_tol=2e-4, z_tol=0.05):
    f, z = flexible(result)
    assert f.size == 2, f"expected the two flexible modes, got {f}"
    np.testing.assert_allclose(f, TRUE_F, rtol=f_tol)
    np.testing.assert_allclose(z, TRUE_Z, rtol=z_tol)


@pytest.fixture(scope="module")
def default_data():
    return run_experiment(rng=0)


@pytest.fixture(scope="module")
def noisy_data():
    # measurement noise a sixth of the output rms plus a low-frequency force disturbance
    stage = Stage(effects=(ForceDisturbance(1e-4, 10.0),))
    return run_experiment(stage, ExperimentConfig(noise=1 / 6), rng=1)


@pytest.fixture(scope="module")
def default_result(default_data):
    return identify_ort(default_data)


def test_default_experiment_gives_order_16_and_the_flexible_modes(default_result):
    res = default_result
    assert res.order == 16 and res.order_auto == 16 and res.method == "periodic"
    assert res.model.dt == pytest.approx(1e-4) and res.model.n_states == 16
    assert res.model.input_names == paper_model().input_names
    assert_paper_modes(res)
    # 12 poles near z = 1 (the six double integrators), all inside |z - 1| < 0.01
    z = res.model.poles()
    assert np.sum(np.abs(z - 1) < 1e-2) == 12
    # the deterministic part is reproduced
    assert np.all(res.fit_percent > 90)


def test_default_experiment_frf_above_the_rigid_band(default_result):
    # B, D weighted by the residual level per band: the 20 Hz-3 kHz response within 0.1 %
    # of the true stage (unweighted: 0.26 %; PARSIM-K on one raw record: 0.08 %)
    f = np.arange(20.0, 3000.0, 0.5)
    assert frf_rel_error(default_result.model, f) < 1e-3


def test_exact_d2c_of_the_estimate_keeps_the_modes(default_result):
    cont = default_result.model.d2c()
    f, z = flexible(cont)
    np.testing.assert_allclose(f, TRUE_F, rtol=2e-4)
    np.testing.assert_allclose(z, TRUE_Z, rtol=0.05)


@pytest.mark.slow
def test_noisy_closed_loop_data_still_give_16_and_the_modes(noisy_data):
    res = identify_ort(noisy_data)
    assert res.order == 16
    assert_paper_modes(res)


@pytest.mark.slow
def test_raw_closed_loop_record_biases_an_open_loop_method(noisy_data):
    # same N4SID subspace step with and without the projection onto r (measured: raw N4SID
    # on one record gives zeta ~0.026 at ~925 Hz; the raw MOESP step happens to be nearly
    # unbiased at 918 Hz on these data)
    ort = identify_ort(noisy_data, 16, weighting="n4sid")
    raw = identify_open_loop(noisy_data, 16, experiments=[0], weighting="n4sid")
    f_o, z_o = flexible(ort)
    err_ort = abs(z_o[0] - TRUE_Z[0]) / TRUE_Z[0]
    f_r, z_r = flexible(raw)
    near = np.argmin(np.abs(f_r - TRUE_F[0])) if f_r.size else None
    err_raw = np.inf if near is None else abs(z_r[near] - TRUE_Z[0]) / TRUE_Z[0]
    assert err_ort < 0.05
    assert err_raw > 0.15 and err_raw > 4 * err_ort


@pytest.mark.slow
def test_all_three_weightings_agree_on_the_flexible_modes(default_data, default_result):
    ref_f, ref_z = flexible(default_result)
    for w in ("n4sid", "cva"):
        res = identify_ort(default_data, 16, weighting=w)
        f, z = flexible(res)
        np.testing.assert_allclose(f, ref_f, rtol=2e-4, err_msg=w)
        np.testing.assert_allclose(z, ref_z, rtol=0.05, err_msg=w)
    assert identify_ort(default_data, weighting="cva").order == 16


def test_projection_path_on_white_reference_excitation_at_5_khz():
    # far from the defaults: 5 kHz, 50 Hz loop, white non-periodic r at the setpoint
    fs, n, n_exp = 5000.0, 20000, 2
    rng = np.random.default_rng(3)
    stage = Stage(effects=(MeasurementNoise(2e-6),))
    controller = baseline_controller(stage.model, fs, 50.0)
    r2 = 1e-3 * rng.standard_normal((n_exp, n, 6))
    sim = simulate_closed_loop(stage, controller, n, r2=r2, fs=fs, rng=rng)
    data = Dataset(fs=fs, r=r2, u=sim.u, y=sim.y, period=0, r_entry="reference")
    res = identify_ort(data)
    assert res.method == "projection" and res.order == 16
    assert res.diagnostics["fir_tail"] < 1e-3
    assert res.model.dt == pytest.approx(1 / fs)
    assert_paper_modes(res, f_tol=1e-3, z_tol=0.1)


def test_open_loop_data_skip_the_projection():
    """r = u (open loop): "auto" runs the subspace step on the raw data; a short FIR window
    would truncate the memory of a lightly damped plant (time constant 300 samples here)."""
    rng = np.random.default_rng(11)
    n = 4000
    poles = []
    for f, zeta in ((0.06, 0.01), (0.13, 0.02)):
        s = 2 * np.pi * f * (-zeta + 1j * np.sqrt(1 - zeta**2))
        poles += [np.exp(s), np.exp(s.conjugate())]
    A = np.zeros((4, 4))
    for k in (0, 2):
        p = poles[k]
        A[k : k + 2, k : k + 2] = [[p.real, p.imag], [-p.imag, p.real]]
    B, C = np.array([[1.0], [0.0], [1.0], [0.5]]), np.array([[0.3, 1.0, -0.4, 0.7]])
    u = rng.standard_normal((1, n, 1))
    x = np.zeros(4)
    y = np.empty((1, n, 1))
    for t in range(n):
        y[0, t] = C @ x
        x = A @ x + B[:, 0] * u[0, t, 0]
    y += 0.01 * np.std(y) * rng.standard_normal(y.shape)
    data = Dataset(fs=1.0, r=u, u=u, y=y, period=0)
    res = identify_ort(data, horizon=20)
    assert res.method == "raw" and res.diagnostics["open_loop"] and res.order == 4
    f, z = flexible(res, above_hz=0.0)
    np.testing.assert_allclose(f, [0.06, 0.13], rtol=1e-3)
    np.testing.assert_allclose(z, [0.01, 0.02], rtol=0.1)
    # the projection onto the past of u with a 128-sample window loses the slow tail
    proj = identify_ort(data, 4, horizon=20, method="projection", past=128)
    assert proj.method == "projection"
    fp, zp = flexible(proj, above_hz=0.0)
    assert fp.size < 2 or np.max(np.abs(zp / [0.01, 0.02] - 1)) > np.max(np.abs(z / [0.01, 0.02] - 1))
    # a closed-loop record (r is not u) keeps the projection
    assert identify_ort(Dataset(fs=1.0, r=u, u=u + 0.1 * y, y=y, period=0), 4, horizon=20).method == "projection"


def test_modes_from_poles_classifies_the_paper_stage():
    disc = paper_model().to_statespace().c2d(1e-4)
    modes = modes_from_poles(disc)
    assert [m["kind"] for m in modes] == ["rigid"] * 6 + ["flexible"] * 2
    f = [m["frequency_hz"] for m in modes if m["kind"] == "flexible"]
    np.testing.assert_allclose(f, TRUE_F, rtol=1e-9)


def test_cli_identify_json(tmp_path, default_data):
    from workbench.cli import main
    from workbench.modelfile import load_model_file

    path = tmp_path / "data.npz"
    save_dataset(path, default_data)
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["identify", str(path), "--out", str(tmp_path / "m.npz"), "--json",
                     "--plots", str(tmp_path / "figs")]) == 0
    out = json.loads(buf.getvalue())
    assert out["order"] == 16 and len(out["singular_values"]) >= 16 and out["seconds"] > 0
    fl = [m for m in out["modes"] if m["kind"] == "flexible" and m["frequency_hz"] > 500]
    np.testing.assert_allclose([m["frequency_hz"] for m in fl], TRUE_F, rtol=2e-4)
    model, extras, meta = load_model_file(tmp_path / "m.npz")
    assert model.dt == pytest.approx(1e-4) and meta["order"] == 16 and "singular_values" in extras
    assert (tmp_path / "figs" / "singular_values.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["identify", str(path), "--out", str(tmp_path / "x.npz"), "--order", "500"]) == 2


# -- clear errors ------------------------------------------------------------------------------
def small(r=None, n=4000, period=0, y=None):
    rng = np.random.default_rng(0)
    u = rng.standard_normal((2, n, 6))
    y = rng.standard_normal((2, n, 6)) if y is None else y
    return SimpleNamespace(fs=1000.0, r=u.copy() if r is None else r, u=u, y=y, period=period)


def test_errors_for_missing_or_non_exciting_r():
    d = small()
    with pytest.raises(IdentificationError, match="r: the orthogonal"):
        identify_ort(SimpleNamespace(fs=1000.0, r=None, u=d.u, y=d.y, period=0))
    with pytest.raises(IdentificationError, match="identically zero"):
        identify_ort(small(r=np.zeros((2, 4000, 6))))
    with pytest.raises(IdentificationError, match="constant"):
        identify_ort(small(r=np.ones((2, 4000, 6))))
    one = np.random.default_rng(1).standard_normal((2, 4000, 1))
    with pytest.raises(IdentificationError, match=r"spans only 1 independent direction"):
        identify_ort(small(r=np.repeat(one, 6, axis=2)))


def test_errors_for_nan_short_data_and_too_high_order():
    d = small()
    y = d.y.copy()
    y[0, 10, 2] = np.nan
    with pytest.raises(IdentificationError, match="y: expected finite values"):
        identify_ort(small(y=y))
    with pytest.raises(IdentificationError, match="too short for horizon"):
        identify_ort(small(n=300), horizon=16)
    with pytest.raises(IdentificationError, match="order: expected at most"):
        identify_ort(small(), 200, horizon=10)
    with pytest.raises(IdentificationError, match="weighting: expected one of"):
        identify_ort(small(), weighting="pem")
    with pytest.raises(IdentificationError, match="method: 'periodic' needs"):
        identify_ort(small(), method="periodic")


def test_settings_object_and_keywords_are_the_same_identification(default_data, default_result):
    """IdentifySettings carries every option; keywords and a positional order override it."""
    res = identify_ort(default_data, settings=IdentifySettings(order=16, weighting="moesp"))
    assert res.settings == IdentifySettings(order=16) and res.order == default_result.order
    for a in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(getattr(res.model, a), getattr(default_result.model, a))
    np.testing.assert_array_equal(res.singular_values, default_result.singular_values)
    assert default_result.settings == IdentifySettings()
    # a given rigid tolerance is what the estimate reports (and what the modes use)
    fixed = identify_ort(default_data, 16, rigid_tol_hz=2.0)
    assert fixed.rigid_tol_hz == 2.0 and fixed.settings.order == 16
    assert default_result.rigid_tol_hz != 2.0
    assert fixed.modes() == modes_from_poles(fixed.model, 2.0)


def test_settings_errors_name_the_field():
    with pytest.raises(IdentificationError, match="order: expected an integer >= 1, got 'x'"):
        IdentifySettings(order="x")
    with pytest.raises(IdentificationError, match="horizon: expected an integer >= 2, got 1"):
        IdentifySettings(horizon=1)
    with pytest.raises(IdentificationError, match="feedthrough: expected True or False, got 'no'"):
        IdentifySettings(feedthrough="no")
    with pytest.raises(IdentificationError, match="rigid_tol_hz: expected a tolerance >= 0 Hz"):
        IdentifySettings(rigid_tol_hz=-1.0)
    with pytest.raises(IdentificationError, match="method: expected one of"):
        IdentifySettings(method="magic")
    with pytest.raises(IdentificationError, match="horizn: not an identification setting"):
        identify_ort(small(), horizn=10)
    with pytest.raises(IdentificationError, match="method: not an identification setting"):
        identify_open_loop(small(), method="periodic")
    with pytest.raises(IdentificationError, match="settings: expected IdentifySettings"):
        identify_ort(small(), settings={"order": 4})


# -- white (non-periodic) excitation at the plant input: the projection path -------------------
def frf_rel_error(model, f_hz):
    """Mean relative FRF error against the zero-order-hold discretization of the true stage."""
    true = Stage().linear_model().c2d(model.dt)
    G, Gt = model.frequency_response(f_hz), true.frequency_response(f_hz)
    return float(np.mean(np.linalg.norm(G - Gt, axis=(1, 2)) / np.linalg.norm(Gt, axis=(1, 2))))


@pytest.fixture(scope="module")
def white_data():
    # white Gaussian r at the plant input, 30 Hz baseline loop, noise 1 % of the output rms
    fs, n, n_exp = 10_000.0, 20_000, 6
    rng = np.random.default_rng(7)
    stage = Stage()
    ctrl = baseline_controller(stage.model, fs, 30.0)
    r1 = rng.standard_normal((n_exp, n, 6))
    clean = simulate_closed_loop(stage, ctrl, n, r1=r1, fs=fs, rng=rng)
    std = 0.01 * np.sqrt(np.mean(clean.y**2, axis=(0, 1)))
    sim = simulate_closed_loop(stage.with_effects(MeasurementNoise(std)), ctrl, n, r1=r1, fs=fs, rng=rng)
    return Dataset(fs=fs, r=r1, u=sim.u, y=sim.y, period=0, r_entry="input")


def test_white_excitation_frf_above_the_rigid_band(white_data):
    # The FIR window must cover the slow closed-loop poles (~3.5 Hz) and the B, D least
    # squares must weight the lines (relative to the output, then by the residual level):
    # with a 0.1 s window and unweighted lines the 20 Hz-3 kHz error was above 1000 % (a
    # large spurious D). Open-loop N4SID on one raw 20000-sample record of such data: ~6 %.
    res = identify_ort(white_data, 16)
    assert res.method == "projection" and res.diagnostics["fir_tail"] < 1e-4
    f = np.arange(20.0, 3000.0, 0.5)
    assert frf_rel_error(res.model, f) < 0.06
    # the same data with the old 0.1 s window: the truncated closed-loop tail shows
    short = identify_ort(white_data, 16, past=1000)
    assert frf_rel_error(short.model, f) > 2 * frf_rel_error(res.model, f)
    assert_paper_modes(res, f_tol=1e-3, z_tol=0.1)
