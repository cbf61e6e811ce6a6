"""The one implementation of each shared piece of numerics, checked against an independent
reference: the JSON sanitiser against the standard library's strict encoder, the relative FRF
error against python-control responses and a per-line loop, the fractional-delay ZOH against a
fine-step simulation by scipy, the computation-delay augmentation and the closed-loop matrix
against python-control's feedback interconnection, the scalar and the integer checks against
the types they must refuse, and the flexible-mode scaling against the modal model's own fields."""

from __future__ import annotations

import json
from pathlib import Path

import control as ct
import numpy as np
import pytest
import scipy.signal

from workbench._checks import integer, real_number
from workbench.effects import ModeShift
from workbench.errors import ConfigError, ModelError, WorkbenchError
from workbench.frf import relative_error
from workbench.io import jsonable
from workbench.models import LinearController, ModalModel, StateSpaceModel, paper_model, zoh_delayed
from workbench.simulate import closed_loop_matrix


def test_jsonable_is_strict_json_with_null_for_non_finite_numbers():
    value = {"a": np.array([1.0, np.inf, -np.inf, np.nan]), 3: (np.int64(2), np.float32(0.5), np.bool_(True)),
             "p": Path("x") / "y", "nested": [{"z": np.float64(np.nan)}], "s": "text", "none": None,
             "scalar": np.array(2.5)}
    text = json.dumps(jsonable(value), allow_nan=False)   # the strict encoder refuses NaN / Infinity
    assert json.loads(text) == {"a": [1.0, None, None, None], "3": [2, 0.5, True], "p": str(Path("x") / "y"),
                                "nested": [{"z": None}], "s": "text", "none": None, "scalar": 2.5}
    assert type(jsonable(np.int64(3))) is int and type(jsonable(np.bool_(False))) is bool


def _random_ss(rng, n, m, l, dt=0.0):
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 1.0) * np.eye(n)      # stable
    return A, rng.standard_normal((n, m)), rng.standard_normal((l, n)), rng.standard_normal((l, m))


def test_relative_error_matches_python_control_responses():
    rng = np.random.default_rng(11)
    f = np.logspace(-1, 1, 7)
    sys_ref = ct.ss(*_random_ss(rng, 4, 2, 3))
    sys_g = ct.ss(*_random_ss(rng, 4, 2, 3))
    G_ref = np.moveaxis(ct.frequency_response(sys_ref, 2 * np.pi * f).complex, -1, 0)
    G = np.moveaxis(ct.frequency_response(sys_g, 2 * np.pi * f).complex, -1, 0)
    expected = [np.linalg.norm(G[k] - G_ref[k], "fro") / np.linalg.norm(G_ref[k], "fro") for k in range(f.size)]
    np.testing.assert_allclose(relative_error(G, G_ref), expected, rtol=1e-13)
    assert np.all(np.isfinite(relative_error(G, np.zeros_like(G))))      # a vanishing reference: no 0/0
    with pytest.raises(WorkbenchError, match="G: expected the shape of G_ref"):
        relative_error(G[:, :2], G_ref)


@pytest.mark.parametrize("tau_samples", [0.0, 1.0, 0.3, 2.25, [0.5, 1.75]])
def test_zoh_delayed_matches_a_fine_step_simulation(tau_samples):
    """The recursion ``x+ = Ad x + late u[k-N] + early u[k-N-1]`` against scipy's exact
    simulation of the continuous system on a grid 20 times finer, with the delayed held input."""
    rng = np.random.default_rng(5)
    dt, sub, n_steps = 1e-3, 20, 40
    A = np.array([[0.0, 1.0], [-(2 * np.pi * 150.0) ** 2, -2 * 0.05 * 2 * np.pi * 150.0]])
    tau = np.atleast_1d(np.asarray(tau_samples, float)) * dt
    m = tau.size
    B = rng.standard_normal((2, m))
    u = rng.standard_normal((n_steps, m))
    z = zoh_delayed(A, B, dt, tau)
    x = np.zeros(2)
    xs = [x]
    def past(k, lag):   # u_j[k - lag_j], zero before the start
        return np.array([u[k - lag[j], j] if k - lag[j] >= 0 else 0.0 for j in range(m)])

    for k in range(n_steps - 1):
        x = z.Ad @ x + z.late @ past(k, z.N) + z.early @ past(k, z.N + 1)
        xs.append(x)
    # the continuous reference: each input held over its sample and shifted by its own delay
    t = np.arange((n_steps - 1) * sub + 1) * dt / sub
    u_fine = np.zeros((t.size, m))
    for j in range(m):
        shift = int(round(tau[j] / dt * sub))
        held = np.repeat(u[:, j], sub)[: t.size]
        u_fine[shift:, j] = held[: t.size - shift]
    _, _, x_ref = scipy.signal.lsim((A, B, np.eye(2), np.zeros((2, m))), u_fine, t, interp=False)
    np.testing.assert_allclose(np.array(xs), x_ref[::sub], rtol=1e-7, atol=1e-9 * np.abs(x_ref).max())


def test_zoh_response_with_a_fractional_delay_matches_the_simulated_pulse_response():
    """``ModalModel.zoh_response`` against the DFT of the discrete pulse response that scipy
    simulates exactly on a 5x finer grid (the delayed input is held on that grid); a well-damped
    mode, so the response has died out within the record."""
    dt, sub, n = 1e-4, 5, 800
    tau = 1.4 * dt
    # one flexible mode with zeta 0.2: 800 samples at 10 kHz cover its response (e^-100)
    model = ModalModel([2 * np.pi * 1000.0], [0.2], [[3.0]], [[1.0]], [[1e-4]], input_delay=tau, kinds=["flexible"],
                       input_names=["u"], output_names=["y"], mode_names=["m"])
    ss = model.to_statespace()
    t = np.arange(n * sub) * dt / sub
    pulse = np.zeros(t.size)
    shift = int(round(tau / dt * sub))
    pulse[shift:shift + sub] = 1.0                                  # u[0] = 1 held over one sample, delayed
    _, y, _ = scipy.signal.lsim((ss.A, ss.B, ss.C, ss.D), pulse, t, interp=False)
    h = y[::sub]
    f = np.array([50.0, 900.0, 1200.0, 3000.0])
    z = np.exp(2j * np.pi * f * dt)
    G_ref = np.array([np.sum(h * zk ** -np.arange(n)) for zk in z])
    np.testing.assert_allclose(model.zoh_response(f, dt)[:, 0, 0], G_ref, rtol=1e-6)


def test_zoh_response_of_several_modes_with_per_input_delays_matches_the_simulated_pulse_responses():
    """All modes at once and a different delay on each input (none, integer, two fractional):
    each input's column against the DFT of its pulse response, simulated by scipy on a 10x finer
    grid as above (two well-damped modes and a velocity output)."""
    dt, sub, n = 1e-4, 10, 800
    tau = np.array([0.0, 2.0, 0.3, 1.7]) * dt
    b = [[3.0, -1.0, 2.0, 0.5], [1.0, 2.0, -1.5, 1.0]]
    c_q, c_v = [[1.0, 0.4], [-0.3, 1.0]], [[1e-4, 0.0], [0.0, 2e-4]]
    model = ModalModel(2 * np.pi * np.array([700.0, 1500.0]), [0.25, 0.3], b, c_q, c_v, input_delay=tau,
                       kinds=["flexible", "flexible"])
    ss = model.to_statespace()
    t = np.arange(n * sub) * dt / sub
    f = np.array([50.0, 690.0, 1490.0, 3000.0, 4900.0])
    z = np.exp(2j * np.pi * f * dt)
    G = model.zoh_response(f, dt)
    for j in range(4):
        pulse = np.zeros(t.size)
        shift = int(round(tau[j] / dt * sub))
        pulse[shift:shift + sub] = 1.0
        _, y, _ = scipy.signal.lsim((ss.A, ss.B[:, [j]], ss.C, ss.D[:, [j]]), pulse, t, interp=False)
        h = y[::sub]                                                   # (n, 2)
        G_ref = np.array([(h * (zk ** -np.arange(n))[:, None]).sum(axis=0) for zk in z])
        np.testing.assert_allclose(G[:, :, j], G_ref, rtol=1e-6, atol=1e-9 * np.abs(G_ref).max())


def test_closed_loop_matrix_matches_python_control_feedback():
    """The loop with one sample of computation delay and a plant feedthrough: the poles of
    python-control's positive feedback of ``z^-1 G`` and the controller (which holds the sign)."""
    rng = np.random.default_rng(3)
    dt = 1e-3
    A, B, C, D = _random_ss(rng, 4, 2, 2)
    G = StateSpaceModel(A * 0.05, B, C, D, 0.0).c2d(dt)
    Ak = 0.5 * np.eye(3) + 0.1 * rng.standard_normal((3, 3))
    K = LinearController(Ak, 0.1 * rng.standard_normal((3, 2)), 0.1 * rng.standard_normal((2, 3)),
                         0.1 * rng.standard_normal((2, 2)), dt)
    delay = ct.ss(np.zeros((2, 2)), np.eye(2), np.eye(2), np.zeros((2, 2)), dt)     # u_a[k+1] = u[k]
    loop = ct.feedback(ct.ss(G.A, G.B, G.C, G.D, dt) * delay, ct.ss(K.A, K.B, K.C, K.D, dt), sign=1)
    ours = np.linalg.eigvals(closed_loop_matrix(G, K))
    ref = np.linalg.eigvals(loop.A)
    assert ours.size == ref.size
    np.testing.assert_allclose(np.sort_complex(np.round(ours, 10)), np.sort_complex(np.round(ref, 10)), atol=1e-8)
    aug = G.with_computation_delay()
    np.testing.assert_allclose(aug.frequency_response([3.0, 90.0]),
                               np.moveaxis((ct.ss(G.A, G.B, G.C, G.D, dt) * delay)(
                                   np.exp(2j * np.pi * np.array([3.0, 90.0]) * dt)), -1, 0), rtol=1e-10)
    with pytest.raises(ModelError, match="with_computation_delay: expected a discrete model"):
        StateSpaceModel(A, B, C, D).with_computation_delay()


@pytest.mark.parametrize("bad", [True, np.bool_(False), "1.5", None, [1.0], np.nan, np.inf])
def test_real_number_refuses_bools_strings_and_non_finite(bad):
    with pytest.raises(ConfigError, match=r"^gain: expected a (finite )?number, got"):
        real_number(bad, "gain", ConfigError)


def test_real_number_bounds_and_the_effects_use_it():
    assert real_number(np.float32(2.5), "g", ConfigError, low=0.0, strict=True) == 2.5
    assert real_number(np.inf, "g", ConfigError, allow_inf=True) == np.inf
    with pytest.raises(ConfigError, match=r"g: expected a value > 0, got 0"):
        real_number(0, "g", ConfigError, low=0.0, strict=True)
    with pytest.raises(ConfigError, match=r"g: expected a value <= 1, got 2"):
        real_number(2, "g", ConfigError, high=1.0)
    with pytest.raises(ConfigError, match="mode_shift.frequency_scale: expected a number, got True"):
        ModeShift("m1", True)
    with pytest.raises(ConfigError, match="mode_shift.frequency_scale: expected a number, got '0.97'"):
        ModeShift("m1", "0.97")


@pytest.mark.parametrize("bad", [True, np.bool_(True), "4", None, 2.5, np.float64(np.nan), [4]])
def test_integer_refuses_bools_strings_fractions_and_non_finite(bad):
    with pytest.raises(ConfigError, match=r"^n: expected an integer >= 1, got"):
        integer(bad, "n", ConfigError, low=1)


def test_integer_accepts_integral_values_and_its_users_share_it():
    assert [integer(v, "n", ConfigError) for v in (4, np.int32(4), 4.0, np.float32(4.0))] == [4] * 4
    assert all(type(integer(v, "n", ConfigError)) is int for v in (np.int64(3), 3.0))
    with pytest.raises(ConfigError, match=r"^n: expected an integer >= 2, got 1"):
        integer(1, "n", ConfigError, low=2)
    from workbench.data import Dataset
    from workbench.errors import DatasetError, IdentificationError
    from workbench.frf_lpm import lpm_frf
    from workbench.identify import IdentifySettings

    rng = np.random.default_rng(0)
    u = rng.standard_normal((1, 64, 1))
    ds = Dataset(r=u, u=u, y=u, fs=100.0)
    for call, error, text in (
            (lambda: Dataset(r=u, u=u, y=u, fs=100.0, period=True), DatasetError, "period: expected an integer"),
            (lambda: ds.experiment(True), DatasetError,
             "i: expected an integer"),
            (lambda: IdentifySettings(order=True), IdentificationError, "order: expected an integer >= 1, got True"),
            (lambda: IdentifySettings(horizon=2.5), IdentificationError, "horizon: expected an integer >= 2"),
            (lambda: lpm_frf(ds, dof=True), DatasetError, "dof: expected an integer >= 1, got True"),
            (lambda: lpm_frf(ds, degree=-1), DatasetError, "degree: expected an integer >= 0, got -1"),
            (lambda: StateSpaceModel([[-1.0]], [[1.0]], [[1.0]], [[0.0]], input_delay=1e-3).to_control(pade_order=0),
             ModelError, "pade_order: expected an integer >= 1, got 0")):
        with pytest.raises(error, match=text):
            call()
    assert IdentifySettings(order=4.0).order == 4


def test_mode_shift_every_scales_each_flexible_mode_and_nothing_else():
    from workbench.analysis import shifted_plant
    from workbench.stage import Stage

    pm = paper_model()
    fl, rig = pm.indices("flexible"), pm.indices("rigid")
    shifted = shifted_plant(pm, 0.97)
    np.testing.assert_allclose(shifted.omega[fl], 0.97 * pm.omega[fl], rtol=1e-15)
    np.testing.assert_array_equal(shifted.omega[rig], pm.omega[rig])
    np.testing.assert_array_equal(shifted.zeta, pm.zeta)
    stage = shifted_plant(Stage(), 1.03)
    np.testing.assert_allclose(stage.linear_modal().omega[fl], 1.03 * pm.omega[fl], rtol=1e-15)
    assert len(ModeShift.every(pm, 1.1, 0.5)) == fl.size
