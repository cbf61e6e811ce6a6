"""Nonparametric MIMO FRF from closed-loop multisine experiments, checked against the model."""

from __future__ import annotations

import numpy as np
import pytest

from workbench import Stage, paper_model
from workbench.data import Dataset
from workbench.effects import ActuatorLowpass, InputDelay, ModeShift, SensorCrosstalk
from workbench.errors import DatasetError
from workbench.experiment import ExperimentConfig, run_experiment
from workbench.frf import estimate_frf

FS = 10_000.0


def zoh_response(model, f_hz):
    return model.c2d(1.0 / FS).frequency_response(f_hz)


def line_error(frf, G_model):
    """Per-line relative error ``||G - G_model||_F / ||G_model||_F``."""
    return np.linalg.norm(frf.G - G_model, axis=(1, 2)) / np.linalg.norm(G_model, axis=(1, 2))


def z_rms(frf, G_model):
    """Rms over lines and elements of |error| / sigma (about 1 if sigma is right)."""
    return float(np.sqrt(np.mean(np.abs(frf.G - G_model) ** 2 / frf.var)))


@pytest.fixture(scope="module")
def noiseless_data():
    return run_experiment(config=ExperimentConfig(noise=0.0), rng=0)


@pytest.fixture(scope="module")
def noiseless(noiseless_data):
    return estimate_frf(noiseless_data)


@pytest.fixture(scope="module")
def noisy():
    return estimate_frf(run_experiment(rng=1))  # the default experiment, default noise


def test_noiseless_frf_equals_zoh_model(noiseless):
    frf = noiseless
    assert frf.lines.size == 1500 and frf.n_periods == 5
    assert frf.f_hz.min() <= 3.0 and frf.f_hz.max() <= 4000.0 and np.all(frf.lines % 2 == 1)
    G = zoh_response(paper_model().to_statespace(), frf.f_hz)
    err = line_error(frf, G)
    assert err.max() < 1e-8, f"max relative error {err.max():.3g} at {frf.f_hz[err.argmax()]} Hz"
    # the continuous model differs from the ZOH one by far more than that: the test can fail
    G_c = paper_model().frequency_response(frf.f_hz)
    assert line_error(frf, G_c).max() > 1e-2


def test_noiseless_detection_lines_are_empty(noiseless_data, noiseless):
    frf = noiseless
    assert frf.detection_lines.size in (499, 500) and np.all(frf.detection_lines % 2 == 1)
    assert not np.intersect1d(frf.detection_lines, frf.lines).size
    Y = np.fft.rfft(noiseless_data.periods().y[:, 2:], axis=2).mean(axis=1)
    signal = np.mean(np.abs(Y[:, frf.lines]) ** 2)
    assert frf.detection_level.max() < 1e-15 * signal


def test_default_noise_frf_within_one_percent(noisy):
    frf = noisy
    G = zoh_response(paper_model().to_statespace(), frf.f_hz)
    err = line_error(frf, G)
    band = (frf.f_hz >= 2.0) & (frf.f_hz <= 3000.0)
    frac = np.mean(err[band] < 0.01)
    assert frac >= 0.9, f"only {frac:.1%} of the lines within 1 %"


def test_default_noise_sigma_matches_actual_error(noisy):
    frf = noisy
    G = zoh_response(paper_model().to_statespace(), frf.f_hz)
    z = z_rms(frf, G)
    assert 0.8 <= z <= 1.2, f"rms z-score {z:.3f}"
    # per line, aggregated over the 36 elements, too
    z_line = np.sqrt(np.mean(np.sum(np.abs(frf.G - G) ** 2, axis=(1, 2)) / np.sum(frf.var, axis=(1, 2))))
    assert 0.8 <= z_line <= 1.2
    # and the noise is really there: sigma is not negligible against the error
    assert np.median(frf.std / np.abs(G)) > 1e-4


def test_detection_lines_at_noise_floor_without_nonlinearity(noisy):
    frf = noisy
    for even in (False, True):
        ratio = frf.distortion_ratio(even)
        level = frf.even_level if even else frf.detection_level
        floor = frf.even_floor if even else frf.detection_floor
        assert 0.85 <= level.mean() / floor.mean() <= 1.15
        assert np.mean(ratio > 10) < 0.005  # exponential tail: exp(-10) ~ 5e-5


def test_linear_effects_leave_detection_lines_at_noise_floor():
    """Delay, actuator low-pass, crosstalk and a shifted mode change G but stay linear: the FRF
    matches the stage's own linear model and the detection lines show only noise."""
    stage = Stage(effects=(InputDelay(2e-4), ActuatorLowpass(3000.0), SensorCrosstalk.random(0.02, rng=3),
                           ModeShift("m1", frequency_scale=0.95)))
    cfg = ExperimentConfig(band=(1.0, 2000.0), noise=0.02)
    frf = estimate_frf(run_experiment(stage, cfg, rng=2))
    G = zoh_response(stage.linear_model(), frf.f_hz)
    z = z_rms(frf, G)
    assert 0.8 <= z <= 1.2
    G_nominal = zoh_response(paper_model().to_statespace(), frf.f_hz)
    assert z_rms(frf, G_nominal) > 10  # the effects are visible against the nominal model
    assert 0.85 <= frf.detection_level.mean() / frf.detection_floor.mean() <= 1.15
    assert np.mean(frf.distortion_ratio() > 10) < 0.005


def test_reference_entry_gives_the_same_plant():
    """Exciting at the setpoint (r2) instead of the plant input identifies the same plant."""
    cfg = ExperimentConfig(period=2000, n_periods=14, n_transient=10, band=(5.0, 3000.0), entry="reference",
                           noise=0.0)
    ds = run_experiment(config=cfg, rng=4)
    assert ds.r_entry == "reference"
    frf = estimate_frf(ds)
    G = zoh_response(paper_model().to_statespace(), frf.f_hz)
    assert line_error(frf, G).max() < 1e-7


def test_full_covariance_diagonal_is_var():
    cfg = ExperimentConfig(period=1000, n_periods=4, n_transient=1, band=(10.0, 1000.0))
    frf = estimate_frf(run_experiment(config=cfg, rng=7), full_covariance=True)
    l, m = frf.G.shape[1:]
    diag = np.real(np.diagonal(frf.cov, axis1=1, axis2=2)).reshape(-1, l, m)
    np.testing.assert_allclose(diag, frf.var, rtol=1e-10)
    # Hermitian positive semidefinite
    np.testing.assert_allclose(frf.cov, np.conj(np.swapaxes(frf.cov, 1, 2)), atol=1e-12 * np.abs(frf.cov).max())


def test_works_on_any_periodic_dataset():
    """A hand-made open-loop dataset (r = u, full grid, two inputs) through a known static
    plant: lines are found from r's spectrum and G is recovered."""
    rng = np.random.default_rng(0)
    N, P = 64, 3
    t = np.arange(N)
    u = np.zeros((2, N, 2))
    for j in range(2):
        for i in range(2):
            for k in (3, 5, 9):
                u[j, :, i] += np.cos(2 * np.pi * k * t / N + rng.uniform(0, 2 * np.pi))
    u = np.tile(u, (1, P, 1))
    Gs = np.array([[1.0, 0.5], [-0.2, 2.0], [0.3, 0.0]])
    ds = Dataset.open_loop(100.0, u, u @ Gs.T, period=N)
    frf = estimate_frf(ds, n_transient=0)
    np.testing.assert_array_equal(frf.lines, [3, 5, 9])
    np.testing.assert_allclose(frf.G, np.broadcast_to(Gs, (3, 3, 2)), atol=1e-12)
    np.testing.assert_array_equal(frf.detection_lines, [7])


def test_frf_errors():
    u = np.random.default_rng(0).standard_normal((1, 400, 2))
    with pytest.raises(DatasetError, match="period"):
        estimate_frf(Dataset.open_loop(100.0, u, u))
    with pytest.raises(DatasetError, match="n_experiments: expected at least as many experiments as inputs"):
        estimate_frf(Dataset.open_loop(100.0, u, u, period=100), n_transient=0)
    with pytest.raises(DatasetError, match="n_periods: expected at least"):
        estimate_frf(Dataset.open_loop(100.0, u, u, period=200), n_transient=1)
    same = np.tile(np.cos(2 * np.pi * 3 * np.arange(100) / 100)[None, :, None], (2, 2, 2))
    with pytest.raises(DatasetError, match="dependent"):
        estimate_frf(Dataset.open_loop(100.0, same, same, period=100), n_transient=0)
