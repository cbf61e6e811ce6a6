"""The local polynomial method, the three-point estimate and the robust BLA against independent simulations.

The data come from scipy (``cont2discrete`` + ``lfilter`` or a state-space loop written here)
and from a Duffing oscillator integrated by RK4 at eight steps per sample, never from the
workbench's own simulator; the references are the exact ZOH responses of the systems.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

from workbench.data import Dataset
from workbench.errors import DatasetError
from workbench.frf_bla import robust_bla
from workbench.frf_lpm import lpm_frf
from workbench.frf_methods import choose_frf_method, estimate_frf_auto

FS = 1000.0
WN, ZETA = 2 * np.pi * 50.0, 0.02
BD, AD, _ = sig.cont2discrete(([WN**2], [1, 2 * ZETA * WN, WN**2]), 1 / FS, method="zoh")
BD = BD.ravel()


def truth(f_hz):
    return sig.freqz(BD, AD, worN=np.asarray(f_hz), fs=FS)[1]


def closed_loop(r, v, K):
    """``y = G u + v``, ``u = r - K y`` sample by sample (the plant strictly proper)."""
    A, B, C, _ = sig.tf2ss(BD[1:], AD)
    x = np.zeros(A.shape[0])
    y, u = np.zeros(r.size), np.zeros(r.size)
    for k in range(r.size):
        y[k] = C[0] @ x + v[k]
        u[k] = r[k] - K * y[k]
        x = A @ x + B[:, 0] * u[k]
    return u, y


def normalised(frf):
    return np.abs(frf.G[:, 0, 0] - truth(frf.f_hz)) ** 2 / frf.var[:, 0, 0]


def test_lpm_open_loop_noise_record_has_honest_variances():
    rng = np.random.default_rng(0)
    N = 20000
    r = sig.lfilter(*sig.butter(2, 0.8), rng.standard_normal(N))
    y = sig.lfilter(BD, AD, r) + 0.02 * rng.standard_normal(N)
    frf = lpm_frf(Dataset.open_loop(FS, r[:, None], y[:, None]))
    q = frf.noise_dof
    e = normalised(frf)
    # |G_hat - G|^2 / var_hat ~ F(2, 2q): mean q / (q - 1); 4 sigma of the mean over the lines
    expected = q / (q - 1)
    assert frf.method == "lpm" and e.size > 400 and abs(e.mean() - expected) < 4 * np.sqrt(2.2 / e.size) + 0.02
    # estimates at non-overlapping windows on the grid of N / step samples
    assert np.all(np.diff(frf.lines) >= frf.lines[0]) and N % frf.lines[0] == 0


def test_lpm_without_noise_has_only_the_polynomial_error():
    rng = np.random.default_rng(1)
    N = 20000
    r = rng.standard_normal(N)
    y = sig.lfilter(BD, AD, r)               # from rest: a transient in the record, no periodicity
    frf = lpm_frf(Dataset.open_loop(FS, r[:, None], y[:, None]))
    rel = np.abs(frf.G[:, 0, 0] - truth(frf.f_hz)) / np.abs(truth(frf.f_hz))
    # exact to rounding where G is smooth on the window (0.6 Hz), 0.2 % at the resonance (2 Hz wide)
    assert np.median(rel) < 1e-8 and np.max(rel) < 5e-3


def test_three_point_estimate_in_closed_loop():
    """The LPM from r to y and u: consistent in closed loop (G from u alone is biased toward -1/K)."""
    rng = np.random.default_rng(2)
    N = 20000
    r = sig.lfilter(*sig.butter(2, 0.8), rng.standard_normal(N))
    u, y = closed_loop(r, 0.05 * rng.standard_normal(N), K=0.03)
    ds = Dataset(fs=FS, r=r[:, None], u=u[:, None], y=y[:, None], r_entry="input")
    frf = lpm_frf(ds)
    assert frf.method == "three-point" and frf.noise_dof >= 3
    ok = frf.u_snr >= 3
    e = normalised(frf)[ok]
    q = frf.noise_dof
    assert ok.mean() > 0.9 and abs(e.mean() - q / (q - 1)) < 0.3
    # the noise model carried for the SML fit: columns with independent noise of covariance noise_cov
    assert frf.Y_lines.shape == (frf.f_hz.size, 1, 1) and frf.noise_cov.shape == (frf.f_hz.size, 2, 2)


def multisine(N, lines, rng):
    X = np.zeros(N // 2 + 1, complex)
    X[lines] = np.exp(2j * np.pi * rng.random(lines.size))
    x = np.fft.irfft(X, n=N)
    return x / x.std()


def test_three_periods_with_a_transient():
    """Three periods from rest, one experiment: periodic averaging has one noise degree of
    freedom; the LPM takes the transient from the non-excited lines and keeps its own."""
    rng = np.random.default_rng(3)
    N, P = 1000, 3
    lines = np.arange(1, 400, 2)
    lines = lines[rng.random(lines.size) > 0.25]        # random odd: a quarter of the odd lines left out
    r = np.tile(multisine(N, lines, rng), P)
    y = sig.lfilter(BD, AD, r) + 0.01 * rng.standard_normal(N * P)
    ds = Dataset.open_loop(FS, r[:, None], y[:, None], period=N, metadata={"transient_periods": 1})
    method, why = choose_frf_method(ds)
    assert method == "lpm" and "noise degrees of freedom" in why
    # the fit's choice: the period means whenever two steady-state periods exist, the same choice otherwise
    assert choose_frf_method(ds, for_fit=True)[0] == "periodic"
    assert choose_frf_method(ds.replace(metadata={"transient_periods": 2}), for_fit=True)[0] == "lpm"
    assert choose_frf_method(ds.replace(period=0), for_fit=True) == choose_frf_method(ds.replace(period=0))
    frf = estimate_frf_auto(ds)
    assert frf.notes[0] == why and frf.noise_dof >= 3
    np.testing.assert_array_equal(frf.lines, lines * P)
    e = normalised(frf)
    assert abs(e.mean() - 1.0) < 0.35, e.mean()       # leverage-corrected noise: mean about 1


def duffing(A, M=10, seed=0, noise=1e-4, cubic=1.0, N=256, n_periods=3, sub=4, transient=None):
    """``x'' + 2 zeta w x' + w^2 (x + cubic x^3) = w^2 f(t)``, f a random-phase odd multisine
    (continuous, sampled exactly), RK4 at ``sub`` steps per sample; ``M`` realizations."""
    fs = float(N)
    lines = np.arange(1, 40, 2)
    rng = np.random.default_rng(seed)
    ph = rng.uniform(0, 2 * np.pi, (M, lines.size))
    w = 2 * np.pi * lines * fs / N
    amp = A / np.sqrt(lines.size / 2)
    wn, z = 2 * np.pi * 12.0, 0.1

    def force(t):
        return amp * np.cos(t * w[None, :] + ph).sum(axis=1)

    def rhs(t, x):
        return np.stack([x[1], wn**2 * (force(t) - x[0] - cubic * x[0] ** 3) - 2 * z * wn * x[1]])

    h = 1 / fs / sub
    x = np.zeros((2, M))
    T = n_periods * N
    y, u = np.zeros((M, T)), np.zeros((M, T))
    for k in range(T):
        t = k / fs
        y[:, k], u[:, k] = x[0], force(t)
        for s in range(sub):
            tt = t + s * h
            k1 = rhs(tt, x)
            k2 = rhs(tt + h / 2, x + h / 2 * k1)
            k3 = rhs(tt + h / 2, x + h / 2 * k2)
            k4 = rhs(tt + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    y = y + noise * rng.standard_normal(y.shape)
    ds = Dataset(fs=fs, r=u[..., None], u=u[..., None], y=y[..., None], period=N, r_entry="input",
                 metadata={"transient_periods": n_periods - 1 if transient is None else transient})
    U = np.fft.rfft(u[:, -N:], axis=1)[:, lines]
    return ds, U, noise**2 * N


@pytest.fixture(scope="module")
def bla_levels():
    out = {}
    for A in (0.02, 0.1, 0.3):
        ds, U, s2 = duffing(A)
        out[A] = (estimate_frf_auto(ds), U, s2)
    return out


def test_robust_bla_separates_noise_and_nonlinear_distortion(bla_levels):
    nl, noise_ratio = [], []
    for frf, U, s2 in bla_levels.values():
        assert frf.method == "robust-bla" and frf.notes[0].startswith("method robust-bla")
        nl.append(np.median(frf.var_nonlinear[:, 0, 0]))
        # the output noise level behind var_noise: M var_noise |U|^2 against the true N sigma^2
        M = U.shape[0]
        noise_ratio.append(np.median(M * frf.var_noise[:, 0, 0] * np.mean(np.abs(U) ** 2, axis=0)) / s2)
        np.testing.assert_allclose(frf.var_nonlinear, np.maximum(frf.var - frf.var_noise, 0), rtol=1e-12, atol=0)
    assert nl[0] < nl[1] < nl[2] and nl[2] > 100 * nl[1] / 25   # about A^4: x 81 from 0.1 to 0.3
    np.testing.assert_allclose(noise_ratio, 1.0, atol=0.3)         # the noise does not rise with the level


@pytest.mark.parametrize("n_periods, transient", [(3, 2), (5, 2)])
def test_robust_bla_of_a_linear_system_has_no_nonlinear_variance(n_periods, transient):
    """One period per realization (noise from the even lines) or three (from the periods)."""
    ds, U, s2 = duffing(0.3, cubic=0.0, seed=4, n_periods=n_periods, transient=transient)
    frf = robust_bla(ds)
    assert frf.n_periods == n_periods - transient
    ratio = np.mean(frf.var[:, 0, 0] / frf.var_noise[:, 0, 0])
    assert 0.6 < ratio < 1.5, ratio                              # total = noise (F-distributed, 9 dof)
    # the noise variance of the BLA: the output noise N sigma^2 / |U|^2 per realization and period, over M P
    P = frf.n_periods
    level = np.median(U.shape[0] * P * frf.var_noise[:, 0, 0] * np.mean(np.abs(U) ** 2, axis=0)) / s2
    assert abs(level - 1) < 0.3, level


def test_estimators_refuse_bad_data():
    r = np.random.default_rng(0).standard_normal((1, 200, 2))
    ds = Dataset(fs=FS, r=r[..., :1], u=r, y=r[..., :1])
    with pytest.raises(DatasetError, match="^r: expected at least as many excitation channels"):
        lpm_frf(ds)
    with pytest.raises(DatasetError, match="^period: the robust BLA needs a periodic"):
        robust_bla(ds)
    with pytest.raises(DatasetError, match="^method: expected one of"):
        estimate_frf_auto(ds, method="h1")
    with pytest.raises(DatasetError, match="^dof: expected an integer"):
        lpm_frf(Dataset.open_loop(FS, r[0, :, :1], r[0, :, :1]), dof=0)
