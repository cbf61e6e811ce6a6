"""Closed-loop simulation, multisine excitation and the experiment runner."""

from __future__ import annotations

import numpy as np
import pytest

from workbench import Stage
from workbench.controllers import baseline_controller
from workbench.errors import ConfigError, WorkbenchError
from workbench.excitation import line_grid, multisine, orthogonal_multisine, rotation_matrix, shape_amplitudes
from workbench.experiment import ExperimentConfig, design_excitation, run_experiment
from workbench.simulate import closed_loop_response, simulate_closed_loop

FS = 10_000.0


@pytest.fixture(scope="module")
def loop():
    stage = Stage()
    return stage, baseline_controller(stage.model, FS)


# -- simulation ---------------------------------------------------------------------------
@pytest.mark.parametrize("entry", ["r1", "r2"])
def test_simulation_matches_predicted_closed_loop_response(loop, entry):
    """A steady-state sine through the simulated loop equals the frequency-domain prediction,
    which checks the one-sample computation delay and the signs of r1 and r2."""
    stage, K = loop
    N, k_bin = 1000, 37  # 370 Hz, period 0.1 s
    n_per = 30           # the slow closed-loop poles (about 3.5 Hz) need about 2 s to settle
    f = k_bin * FS / N
    n = N * n_per
    t = np.arange(n)
    sig = np.zeros((1, n, 6))
    sig[0, :, 2] = np.cos(2 * np.pi * k_bin * t / N)
    res = simulate_closed_loop(stage, K, n, **{entry: sig})
    Y = np.fft.fft(res.y[0, -N:], axis=0)[k_bin] * 2 / N   # complex amplitude per output
    U = np.fft.fft(res.u[0, -N:], axis=0)[k_bin] * 2 / N
    cl = closed_loop_response(stage, K, [f])
    Ty, Tu = (cl.r1_y, cl.r1_u) if entry == "r1" else (cl.r2_y, cl.r2_u)
    np.testing.assert_allclose(Y, Ty[0, :, 2], rtol=1e-7, atol=1e-9 * np.abs(Ty[0, :, 2]).max())
    np.testing.assert_allclose(U, Tu[0, :, 2], rtol=1e-7, atol=1e-9 * np.abs(Tu[0, :, 2]).max())
    # the plant input is the controller output plus r1, the error is r2 - y
    np.testing.assert_allclose(res.u, res.uc + res.r1)
    np.testing.assert_allclose(res.e, res.r2 - res.y)


def test_computation_delay_of_one_sample(loop):
    """The controller output reacts to a setpoint step one sample after the measurement."""
    stage, K = loop
    r2 = np.zeros((2, 10, 6))
    r2[:, 3:, 0] = 1e-6
    res = simulate_closed_loop(stage, K, 10, r2=r2)
    assert np.all(res.uc[:, :4] == 0)          # error seen at k=3, applied from k=4
    np.testing.assert_allclose(res.uc[0, 4], K.Dk @ np.r_[-1e-6, 0, 0, 0, 0, 0])  # fed y - r2
    assert np.all(res.y[:, :5] == 0)           # the plant moves after the first applied force
    assert np.any(res.y[:, 5] != 0)


def test_setpoint_step_is_tracked(loop):
    stage, K = loop
    n = 4000
    r2 = np.zeros((1, n, 6))
    r2[0, 10:, 3] = 2e-6
    res = simulate_closed_loop(stage, K, n, r2=r2)
    np.testing.assert_allclose(res.y[0, -1], [0, 0, 0, 2e-6, 0, 0], atol=2e-8)


def test_simulation_input_errors(loop):
    stage, K = loop
    with pytest.raises(ConfigError, match="r1: expected shape"):
        simulate_closed_loop(stage, K, 10, r1=np.zeros((1, 9, 6)))
    with pytest.raises(ConfigError, match="r1, r2: expected the same number of experiments"):
        simulate_closed_loop(stage, K, 10, r1=np.zeros((2, 10, 6)), r2=np.zeros((3, 10, 6)))
    with pytest.raises(ConfigError, match="fs: expected the controller's rate"):
        simulate_closed_loop(stage, K, 10, fs=5000.0)
    with pytest.raises(ConfigError, match="n_samples"):
        simulate_closed_loop(stage, K, 0)


# -- excitation ---------------------------------------------------------------------------
def test_random_odd_grid():
    g = line_grid(FS, 10_000, (1.0, 4000.0), rng=3)
    odd = np.arange(1, 4000, 2)
    assert np.all(g.excited % 2 == 1) and np.all(g.detection % 2 == 1)
    np.testing.assert_array_equal(np.union1d(g.excited, g.detection), odd)
    # exactly one detection line in every group of four consecutive odd lines
    groups = np.searchsorted(odd, g.detection) // 4
    np.testing.assert_array_equal(groups, np.arange(odd.size // 4))
    again = line_grid(FS, 10_000, (1.0, 4000.0), rng=3)
    np.testing.assert_array_equal(g.excited, again.excited)
    other = line_grid(FS, 10_000, (1.0, 4000.0), rng=4)
    assert not np.array_equal(g.detection, other.detection)
    np.testing.assert_array_equal(g.even, np.arange(2, 4001, 2))


def test_grid_errors():
    with pytest.raises(ConfigError, match="band"):
        line_grid(FS, 10_000, (1.0, 6000.0))
    with pytest.raises(ConfigError, match="kind"):
        line_grid(FS, 10_000, (1.0, 100.0), kind="even")


def test_multisine_spectrum_is_exact():
    rng = np.random.default_rng(0)
    lines = np.array([3, 7, 11, 40])
    a = rng.uniform(0.5, 2.0, (4, 2))
    ph = rng.uniform(0, 2 * np.pi, (4, 2))
    x = multisine(128, lines, a, ph)
    X = np.fft.rfft(x, axis=0) * 2 / 128
    np.testing.assert_allclose(X[lines], a * np.exp(1j * ph), atol=1e-12)
    mask = np.ones(X.shape[0], bool)
    mask[lines] = False
    assert np.abs(X[mask]).max() < 1e-12


@pytest.mark.parametrize("pattern,m", [("dft", 6), ("dft", 3), ("hadamard", 4)])
def test_orthogonal_design_is_perfectly_conditioned(pattern, m):
    """At every excited line the experiments' input spectra form a scaled unitary matrix."""
    T = rotation_matrix(m, pattern)
    np.testing.assert_allclose(T.conj().T @ T, np.eye(m), atol=1e-12)
    g = line_grid(1000.0, 500, (2.0, 300.0), rng=1)
    a = np.linspace(1, 3, g.excited.size)
    r = orthogonal_multisine(g, m, a, pattern=pattern, rng=2)
    assert r.shape == (m, 500, m)
    R = np.fft.rfft(r, axis=1)[:, g.excited, :].transpose(1, 2, 0)  # (line, input, experiment)
    s = np.linalg.svd(R, compute_uv=False)
    np.testing.assert_allclose(s[:, 0] / s[:, -1], 1.0, atol=1e-9)
    np.testing.assert_allclose(s[:, 0], 250 * a * np.sqrt(m), rtol=1e-9)


def test_shape_amplitudes_inverts_gain_within_bound():
    gain = np.array([100.0, 10.0, 1.0, 1e-3])   # the last line is nearly unobservable
    a = shape_amplitudes(gain, max_ratio=1e3)
    np.testing.assert_allclose(a, [1e-3, 1e-2, 0.1, 1.0])  # 1/gain, capped at 1e3 x the smallest
    with pytest.raises(ConfigError, match="gain"):
        shape_amplitudes([1.0, 0.0])


# -- experiment -----------------------------------------------------------------------------
SHORT = dict(period=1000, n_periods=3, n_transient=1, band=(10.0, 4000.0))  # 10 Hz lines, 0.3 s
# the slow closed-loop poles (about 3.5 Hz) need about 2 s to settle to 1e-9
SETTLED = dict(period=1000, n_periods=23, n_transient=20, band=(10.0, 4000.0))


def test_experiment_is_reproducible_and_recorded():
    cfg = ExperimentConfig(**SHORT)
    a = run_experiment(config=cfg, rng=5)
    b = run_experiment(config=cfg, rng=5)
    c = run_experiment(config=cfg, rng=6)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.allclose(a.y, c.y)
    assert a.n_experiments == 6 and a.n_periods == 3 and a.period == 1000 and a.r_entry == "input"
    md = a.metadata
    assert md["seed"] == 5 and md["transient_periods"] == 1 and md["config"]["period"] == 1000
    assert md["controller"].startswith("baseline")
    np.testing.assert_allclose(md["noise_std"], 0.01 * np.asarray(md["predicted_y_rms"]))
    # the excitation is periodic and has the requested rms on every channel
    per = a.periods()
    np.testing.assert_allclose(per.r[:, 1:], per.r[:, :-1], atol=1e-12)
    np.testing.assert_allclose(np.sqrt(np.mean(a.r**2, axis=(0, 1))), 1.0, rtol=1e-9)


def test_predicted_output_rms_matches_simulation():
    for entry in ("input", "reference", "both"):
        cfg = ExperimentConfig(**SETTLED, noise=0.0, entry=entry)
        ds = run_experiment(config=cfg, rng=1)
        steady = ds.y[:, cfg.n_transient * cfg.period:]
        np.testing.assert_allclose(np.sqrt(np.mean(steady**2, axis=(0, 1))), ds.metadata["predicted_y_rms"],
                                   rtol=1e-6)
        assert ds.r.shape[2] == (12 if entry == "both" else 6)


def test_shaping_makes_output_level_even(loop):
    """With shaping the output power per line varies far less than without."""
    stage, K = loop
    spread = {}
    for shaping in (True, False):
        cfg = ExperimentConfig(period=1000, noise=0.0, shaping=shaping, band=(10.0, 2000.0))
        exc = design_excitation(stage, K, cfg, rng=0)
        cl = closed_loop_response(stage, K, exc.grid.f_hz)
        R = np.fft.rfft(exc.r1, axis=1)[:, exc.grid.excited, :]
        Y = np.einsum("kab,jkb->jka", cl.r1_y, R)
        p = np.sum(np.abs(Y) ** 2, axis=(0, 2))
        spread[shaping] = p.max() / p.min()
    assert spread[True] < 10 and spread[False] > 1e3


def test_config_errors():
    with pytest.raises(ConfigError, match="period: expected an integer"):
        ExperimentConfig(period=10.5)
    with pytest.raises(ConfigError, match="n_periods: expected at least"):
        ExperimentConfig(n_periods=3, n_transient=2)
    with pytest.raises(ConfigError, match="entry: expected one of"):
        ExperimentConfig(entry="output")
    with pytest.raises(ConfigError, match="noise: expected a number >= 0"):
        ExperimentConfig(noise=-1)
    with pytest.raises(ConfigError, match="band"):
        ExperimentConfig(band=(1.0, 6000.0))
    with pytest.raises(TypeError):
        ExperimentConfig(10_000.0)  # keyword-only
    with pytest.raises(WorkbenchError, match="config: expected an ExperimentConfig"):
        run_experiment(config={"fs": 1000})


def test_docstring_examples_run():
    import doctest

    import workbench.excitation
    import workbench.report
    import workbench.simulate

    for mod in (workbench.excitation, workbench.report, workbench.simulate):
        res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
        assert res.attempted > 0 and res.failed == 0, mod.__name__
