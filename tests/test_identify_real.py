"""Open-loop identification of real and simulated lightly damped structures.

The DaISy robot arm (measured, SISO, 1024 samples) and simulated structures of 2-4 modes
(``ModalModel`` + ZOH, a few hundred to a few thousand samples, white or swept input, white or
coloured output noise): the automatic order gives a stable model whose simulation VAF
(``fit_percent``, a time-domain simulation from a fitted initial state) is high on the data
and on data it has not seen.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal

from workbench.data import Dataset, save_dataset
from workbench.identify import identify_open_loop, identify_ort, modes_from_poles, simulation_vaf
from workbench.identify._subspace import _reflect_unstable
from workbench.models import ModalModel, StateSpaceModel


def _robot_arm():
    from bench.datasets import robot_arm

    ds = robot_arm()
    u = ds.u[0] - ds.u[0].mean(axis=0)
    y = ds.y[0] - ds.y[0].mean(axis=0)
    return u, y


def _open_loop(u, y, fs=1.0):
    return Dataset(fs=fs, r=u, u=u, y=y, r_entry="input")


def _max_pole(res) -> float:
    return float(np.max(np.abs(res.model.poles())))


# ---------------------------------------------------------------------------------------------
# DaISy robot arm
# ---------------------------------------------------------------------------------------------
def test_robot_arm_full_record_stable_low_order_high_vaf(robot_arm_csv):
    u, y = _robot_arm()
    res = identify_ort(_open_loop(u, y))
    assert res.method == "raw" and res.diagnostics["open_loop"]
    assert res.diagnostics["order_selection"]["criterion"] == "validation"
    assert res.order <= 8
    assert _max_pole(res) < 1.0
    assert res.fit_percent[0] >= 99.8
    # fit_percent is the time-domain simulation VAF on the data given
    np.testing.assert_allclose(res.fit_percent, simulation_vaf(res.model, u[None], y[None]), rtol=1e-9)
    assert not [m for m in res.modes() if m["kind"] == "flexible" and m["frequency_hz"] > 0.45]


def test_robot_arm_first_half_predicts_the_second(robot_arm_csv):
    u, y = _robot_arm()
    for ident in (identify_ort, identify_open_loop):
        res = ident(_open_loop(u[:512], y[:512]))  # the default horizon adapts to 512 samples
        assert res.order <= 8 and _max_pole(res) < 1.0
        assert simulation_vaf(res.model, u[None, 512:], y[None, 512:])[0] >= 99.0


def test_cli_identify_json_reports_the_simulation_vaf(robot_arm_csv, tmp_path, capsys):
    from workbench.cli import main

    u, y = _robot_arm()
    path = save_dataset(tmp_path / "arm.npz", _open_loop(u, y))
    assert main(["identify", str(path), "--out", str(tmp_path / "arm_model.npz"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    res = identify_ort(_open_loop(u, y))
    assert out["order"] == res.order <= 8
    np.testing.assert_allclose(out["fit_percent"], simulation_vaf(res.model, u[None], y[None]), rtol=1e-9)
    assert out["fit_percent"][0] >= 99.8


# ---------------------------------------------------------------------------------------------
# simulated lightly damped structures
# ---------------------------------------------------------------------------------------------
def _structure(seed: int, n_modes: int, fs: float, n: int, noise: float, colour: float = 0.0,
               excitation: str = "white", output: str = "velocity"):
    """A lightly damped structure driven in open loop: ``(u, y, y_clean, model, f_hz, zeta)``."""
    rng = np.random.default_rng(seed)
    f = np.sort(rng.uniform(0.02, 0.3, n_modes)) * fs
    zeta = 10 ** rng.uniform(-2.6, -1.7, n_modes)
    w = 2 * np.pi * f
    b = rng.uniform(0.5, 2.0, (n_modes, 1)) * rng.choice([-1.0, 1.0], (n_modes, 1))
    gain = rng.uniform(0.5, 1.5, (1, n_modes))
    if output == "position":
        c_q, c_v = gain * w**2 / w[0] ** 2, np.zeros((1, n_modes))
    else:
        c_q, c_v = np.zeros((1, n_modes)), gain * w / w[0]
    model = ModalModel(omega=w, zeta=zeta, b=b, c_q=c_q, c_v=c_v).to_statespace().c2d(1.0 / fs)
    if excitation == "white":
        u = rng.standard_normal((n, 1))
    else:
        t = np.arange(n)
        u = np.sin(2 * np.pi * (0.005 * t + 0.45 * t**2 / (2 * n)))[:, None]
    warm = 3000  # start from a state the record does not know
    uw = np.concatenate([rng.standard_normal((warm, 1)) * u.std(), u])
    x = np.zeros(model.n_states)
    yw = np.empty((uw.shape[0], 1))
    for k in range(uw.shape[0]):
        yw[k] = model.C @ x + model.D @ uw[k]
        x = model.A @ x + model.B @ uw[k]
    y_clean = yw[warm:]
    e = scipy.signal.lfilter([1 - colour], [1, -colour], rng.standard_normal(n + 200))[200:, None]
    y = y_clean + noise * y_clean.std() * e / e.std()
    return u, y, y_clean, model, f, zeta


STRUCTURES = [  # seed, modes, fs, samples, noise, colour, excitation, output
    (1, 2, 1.0, 300, 0.05, 0.0, "white", "velocity"),
    (2, 3, 2000.0, 600, 0.03, 0.9, "sweep", "position"),
    (3, 4, 500.0, 2000, 0.1, 0.0, "white", "velocity"),
    (4, 4, 10000.0, 3000, 0.02, 0.98, "sweep", "position"),
    (5, 3, 1.0, 1000, 0.05, 0.9, "white", "position"),
]


@pytest.mark.parametrize("case", STRUCTURES, ids=lambda c: f"{c[1]}modes-{c[3]}samples-{c[2]:g}Hz")
def test_simulated_structures_stable_accurate_and_predictive(case):
    seed, n_modes, fs, n, noise, colour, excitation, output = case
    u, y, y_clean, _, f_true, z_true = _structure(seed, n_modes, fs, n, noise, colour, excitation, output)
    res = identify_ort(_open_loop(u, y, fs))
    assert _max_pole(res) < 1.0
    assert res.order <= 2 * n_modes + 4
    # the model explains the noise-free output (its own record and a fresh one)
    assert simulation_vaf(res.model, u[None], y_clean[None])[0] >= 99.0
    u2, _, y2, _, _, _ = _structure(seed, n_modes, fs, n, noise, colour, "white", output)
    assert simulation_vaf(res.model, u2[None], y2[None])[0] >= 98.0
    flex = [m for m in res.modes() if m["kind"] == "flexible"]
    for ft, zt in zip(f_true, z_true):
        near = min(flex, key=lambda m: abs(m["frequency_hz"] - ft))
        assert abs(near["frequency_hz"] / ft - 1) < 2e-3
        assert abs(near["damping_ratio"] / zt - 1) < 0.3


@pytest.mark.parametrize("n", [200, 300])
def test_records_of_a_few_hundred_samples_are_identifiable_with_the_defaults(n):
    u, y, y_clean, *_ = _structure(7, 3, 1.0, n, 0.05)
    for ident in (identify_ort, identify_open_loop):
        res = ident(_open_loop(u, y))
        assert any(note.startswith("horizon:") for note in res.notes)
        assert _max_pole(res) < 1.0
        assert simulation_vaf(res.model, u[None], y_clean[None])[0] > 95.0


def test_unstable_poles_of_an_open_loop_estimate_are_reflected_and_noted():
    # coloured output noise (an AR(1) pole at 0.98) makes the order-6 estimate of this
    # structure put a drift pole just outside the unit circle
    u, y, y_clean, *_ = _structure(4, 4, 10000.0, 3000, 0.02, 0.98, "sweep", "position")
    found = False
    for order in range(6, 13):
        res = identify_ort(_open_loop(u, y, 10000.0), order)
        assert _max_pole(res) < 1.0
        if any("stability:" in note for note in res.notes):
            found = True
            assert simulation_vaf(res.model, u[None], y_clean[None])[0] > 99.0
            # a reflected model is compared with the highest lower order stable as estimated
            assert any("simulates the data" in note and "stable as estimated" in note for note in res.notes)
    assert found


def test_reflection_keeps_the_frequencies_and_mirrors_the_decay():
    rng = np.random.default_rng(0)
    lam = np.array([1.02 * np.exp(0.3j), 1.02 * np.exp(-0.3j), 0.9 * np.exp(1.1j), 0.9 * np.exp(-1.1j), -1.05, 0.5])
    blocks = [np.array([[z.real, z.imag], [-z.imag, z.real]]) for z in lam[[0, 2]]] + [np.diag(lam[4:].real)]
    A0 = np.zeros((6, 6))
    A0[:2, :2], A0[2:4, 2:4], A0[4:, 4:] = blocks
    Q = np.linalg.qr(rng.standard_normal((6, 6)))[0]
    A, moved, rho = _reflect_unstable(Q @ A0 @ Q.T, 1.0, 0.0)
    assert moved == 3 and rho == pytest.approx(1.05)
    got = np.sort_complex(np.linalg.eigvals(A))
    want = np.sort_complex(np.where(np.abs(lam) > 1, 1 / lam.conj(), lam))
    np.testing.assert_allclose(got, want, atol=1e-12)
    # poles close to z = 1 (rigid-body poles) are kept when asked
    B = np.diag([1.0001, 0.5])
    assert _reflect_unstable(B, 1000.0, 1.0)[1] == 0


def test_negative_real_poles_are_real_poles_not_flexible_modes():
    z = np.array([-0.2, -0.9, 0.7, 0.99 * np.exp(0.4j), 0.99 * np.exp(-0.4j)])
    A = np.diag(z.real[:3])
    A = np.block([[A, np.zeros((3, 2))],
                  [np.zeros((2, 3)), np.array([[z[3].real, z[3].imag], [-z[3].imag, z[3].real]])]])
    model = StateSpaceModel(A, np.ones((5, 1)), np.ones((1, 5)), np.zeros((1, 1)), 1.0)
    modes = modes_from_poles(model, rigid_tol_hz=0.0)
    kinds = [m["kind"] for m in modes]
    assert kinds.count("flexible") == 1 and kinds.count("real") == 3
    flex = [m for m in modes if m["kind"] == "flexible"][0]
    assert flex["frequency_hz"] == pytest.approx(np.abs(np.log(z[3])) / (2 * np.pi))
