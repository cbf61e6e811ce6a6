"""The raw ORT estimate on full multisines (no detection lines) with realistic noise.

Condition (b) of ``tests/realistic.py`` (12 kHz, full multisine, 6000-sample periods, 60 Hz
loop, a 20 Hz force disturbance) with more measurement noise (20 % of the output rms), which
puts the per-line SNR near the 918 Hz mode where data measured on a stage put it. The noise
left in the averaged period biases the deterministic subspace step (damping up, frequency
down, in proportion to the noise power per line); removing its expected contribution from the
Gram matrix (``noise_compensation``, the noise covariance from the period-to-period spread)
removes the bias.
"""

from __future__ import annotations

import numpy as np
import pytest
import realistic as R

from workbench.identify import identify_ort
from workbench.identify._hankel import _circulant_hankel_gram, _noise_hankel_gram
from workbench.identify._projection import project_periodic

TRUE_F = np.array([918.4, 1031.5])
TRUE_Z = np.array([0.0091, 0.0095])


def _mode_errors(res):
    flex = [m for m in res.modes() if m["kind"] == "flexible" and m["frequency_hz"] > 500]
    f = np.array([m["frequency_hz"] for m in flex])
    z = np.array([m["damping_ratio"] for m in flex])
    assert f.size == 2
    return np.abs(f / TRUE_F - 1), np.abs(z / TRUE_Z - 1)


@pytest.fixture(scope="module")
def full_multisine():
    return R.dataset("b", seed=0, noise=0.2)


def test_noise_compensation_removes_the_bias_on_a_full_multisine(full_multisine):
    res = identify_ort(full_multisine, noise_compensation=True)
    assert res.order == 16 and res.method == "periodic"
    df, dz = _mode_errors(res)
    assert np.all(df < 2e-4) and np.all(dz < 0.05), (df, dz)


def test_without_compensation_the_noise_biases_the_modes(full_multisine):
    res = identify_ort(full_multisine, noise_compensation=False)
    flex = sorted((m for m in res.modes() if m["kind"] == "flexible" and m["frequency_hz"] > 500),
                  key=lambda m: m["frequency_hz"])
    f = np.array([m["frequency_hz"] for m in flex])
    z = np.array([m["damping_ratio"] for m in flex])
    assert np.all(f < TRUE_F) and np.all(z > 1.05 * TRUE_Z)  # frequency down, damping up


def test_compensation_keeps_the_random_odd_estimate():
    ds = R.dataset("a", seed=0)
    on = _mode_errors(identify_ort(ds, noise_compensation=True))
    off = _mode_errors(identify_ort(ds, noise_compensation=False))
    for a, b, tol in ((on[0], off[0], 2e-5), (on[1], off[1], 5e-3)):
        assert np.all(a <= b + tol)
    assert np.all(on[0] < 1.5e-4) and np.all(on[1] < 0.05)


def test_averaged_noise_covariance_matches_white_noise():
    rng = np.random.default_rng(1)
    E, P, T, sigma = 3, 6, 64, 0.3
    r = np.tile(rng.standard_normal((E, 1, T, 1)), (1, P, 1, 1)).reshape(E, P * T, 1)
    u = r + sigma * rng.standard_normal(r.shape)
    y = 2 * r + sigma * rng.standard_normal(r.shape)
    proj = project_periodic(r, u, y, T, 0)
    # white noise of variance s^2: each DFT line of one period has E|N|^2 = T s^2, the mean of P periods 1/P of it
    want = T * sigma**2 / P
    got = np.real(np.einsum("kaa->ka", proj.noise)).mean(axis=0)
    np.testing.assert_allclose(got, want, rtol=0.1)
    # and its Gram contribution is what white noise of that variance adds to a circulant Hankel Gram
    G = _noise_hankel_gram(np.tile(np.eye(2) * want, (proj.lines.size, 1, 1)).astype(complex), proj.lines, T, 3,
                           np.ones(2))
    x = rng.standard_normal((200000 // T * T, 2))
    emp = np.zeros_like(G)
    keep = np.isin(np.arange(T // 2 + 1), proj.lines)[:, None]
    for k in range(x.shape[0] // T):
        seg = np.fft.irfft(np.fft.rfft(x[k * T:(k + 1) * T], axis=0) * keep, n=T, axis=0) * np.sqrt(want / T)
        emp += _circulant_hankel_gram(seg, 3)
    np.testing.assert_allclose(emp / (x.shape[0] // T), G, atol=0.05 * np.abs(G).max())


def test_noise_free_periodic_data_are_unchanged_by_compensation():
    ds = R.dataset("a", seed=0, noise=0.0, disturbance=0.0)
    on = identify_ort(ds, noise_compensation=True)
    off = identify_ort(ds, noise_compensation=False)
    np.testing.assert_allclose(np.sort(np.abs(on.model.poles())), np.sort(np.abs(off.model.poles())), rtol=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_default_raw_estimate_on_a_full_multisine_at_realistic_noise(seed):
    """Condition (b) at its own noise (about 9 % of the output rms), default settings: the raw
    ORT estimate holds the two flexible modes within 0.02 % in frequency and 5 % in damping."""
    res = identify_ort(R.dataset("b", seed=seed))
    df, dz = _mode_errors(res)
    assert np.all(df < 2e-4) and np.all(dz < 0.05), (df, dz)
