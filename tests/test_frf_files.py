"""FRF files: workbench.frf/1, MATLAB arrays, complex CSV, UFF 58 -- round trips and refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.io

from workbench.data import Dataset
from workbench.errors import DatasetError
from workbench.frf import estimate_frf
from workbench.frf_files import load_frf, make_frf, save_frf


def _frf(rng, n=40, l=2, m=3, fs=1000.0):
    f = np.sort(rng.uniform(1.0, 0.45 * fs, n))
    G = rng.standard_normal((n, l, m)) + 1j * rng.standard_normal((n, l, m))
    var = rng.uniform(0.1, 1.0, (n, l, m)) * 1e-3
    return make_frf(f, G, var=var, fs=fs, input_names=["fx", "fy", "rz"][:m], output_names=["x", "y"][:l],
                    units="m/N")


@pytest.mark.parametrize("ext", ["npz", "mat", "csv"])
def test_round_trip_is_exact(tmp_path, ext):
    frf = _frf(np.random.default_rng(0))
    back = load_frf(save_frf(tmp_path / f"a.{ext}", frf))
    np.testing.assert_array_equal(back.f_hz, frf.f_hz)
    np.testing.assert_array_equal(back.G, frf.G)
    np.testing.assert_array_equal(back.var, frf.var)
    assert back.fs == frf.fs and back.input_names == frf.input_names and back.output_names == frf.output_names
    assert back.units == "m/N"


def test_uff_round_trip_to_the_formats_precision(tmp_path):
    frf = _frf(np.random.default_rng(1))
    back = load_frf(save_frf(tmp_path / "a.uff", frf))
    # dataset 58 writes an uneven abscissa as E13.5 (six significant digits), the data as E20.11
    np.testing.assert_allclose(back.f_hz, frf.f_hz, rtol=6e-6)
    np.testing.assert_allclose(back.G, frf.G, rtol=1e-10, atol=1e-10)
    assert back.fs == frf.fs and back.input_names == frf.input_names and back.output_names == frf.output_names
    assert not np.isfinite(back.var).any()          # UFF 58 has no variance
    assert load_frf(tmp_path / "a.uff", fs=0.0).fs == 0.0


def test_npz_keeps_every_field_of_an_estimate(tmp_path):
    rng = np.random.default_rng(2)
    N, P = 64, 4
    r = np.zeros((2, N, 2))
    for j in range(2):
        spec = np.zeros(N // 2 + 1, complex)
        spec[1:20] = np.exp(2j * np.pi * rng.random(19))
        r[j, :, j] = np.fft.irfft(spec, n=N)
    r = np.tile(r, (1, P, 1))
    y = np.stack([r[..., 0] + 0.3 * r[..., 1], -r[..., 1]], axis=2) + 1e-3 * rng.standard_normal((2, N * P, 2))
    frf = estimate_frf(Dataset.open_loop(1000.0, r, y, period=N, metadata={"transient_periods": 0}),
                       full_covariance=True)
    back = load_frf(save_frf(tmp_path / "e.npz", frf))
    for f in dataclasses.fields(frf):
        a, b = getattr(frf, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert tuple(a) == tuple(b) if isinstance(a, (tuple, list)) else a == b, f.name


def test_matlab_frd_fields_in_rad_s_with_idfrd_covariance(tmp_path):
    """The fields of an idfrd saved as a struct: rad/s, (l, m, n) response, (l, m, 2, 2, n) covariance."""
    rng = np.random.default_rng(3)
    f_hz = np.linspace(1, 100, 30)
    H = rng.standard_normal((1, 2, 30)) + 1j * rng.standard_normal((1, 2, 30))
    C = np.zeros((1, 2, 2, 2, 30))
    C[:, :, 0, 0], C[:, :, 1, 1] = 0.01, 0.03
    s = {"Frequency": 2 * np.pi * f_hz, "ResponseData": H, "Ts": 1e-3, "CovarianceData": C,
         "InputName": np.array(["a", "b"], dtype=object).reshape(2, 1), "OutputName": np.array(["q"], dtype=object)}
    scipy.io.savemat(tmp_path / "s.mat", {"sys": s})          # a struct variable holding the fields
    frf = load_frf(tmp_path / "s.mat")
    np.testing.assert_allclose(frf.f_hz, f_hz, rtol=1e-14)
    np.testing.assert_array_equal(frf.G, H.transpose(2, 0, 1))
    np.testing.assert_allclose(frf.var, 0.04)
    assert frf.fs == 1000.0 and frf.input_names == ("a", "b") and frf.output_names == ("q",)


def test_csv_magnitude_and_phase(tmp_path):
    p = tmp_path / "mp.csv"
    p.write_text("# fs: 2000\nfrequency_hz,y/u:mag,y/u:phase_deg\n10,2.0,90\n20,1.0,-180\n")
    frf = load_frf(p)
    np.testing.assert_allclose(frf.G[:, 0, 0], [2j, -1.0], atol=1e-15)
    assert frf.fs == 2000.0 and frf.output_names == ("y",) and not np.isfinite(frf.var).any()


@pytest.mark.parametrize("text, field", [
    ("frequency_hz,y/u:re\n1,2\n", "columns"),
    ("f,y/u:re,y/u:im\n1,2,3\n", "frequency_hz"),
    ("frequency_hz,y/u:re,y/u:im\n2,1,0\n1,1,0\n", "frequency"),
    ("frequency_hz,y/u:re,y/u:im\n1,x,0\n", "values"),
])
def test_bad_csv_refused_naming_the_field(tmp_path, text, field):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(DatasetError, match=rf"^{field}:"):
        load_frf(p)


def test_bad_files_refused(tmp_path):
    scipy.io.savemat(tmp_path / "n.mat", {"w": np.arange(1.0, 4.0)})
    with pytest.raises(DatasetError, match=r"^ResponseData: missing"):
        load_frf(tmp_path / "n.mat")
    scipy.io.savemat(tmp_path / "s.mat", {"w": np.arange(1.0, 4.0), "ResponseData": np.ones((1, 1, 4)), "Ts": 0.0})
    with pytest.raises(DatasetError, match=r"^ResponseData: expected shape"):
        load_frf(tmp_path / "s.mat")
    scipy.io.savemat(tmp_path / "t.mat", {"w": np.arange(1.0, 4.0), "ResponseData": np.ones((1, 1, 3)), "Ts": -1.0})
    with pytest.raises(DatasetError, match=r"^Ts:"):
        load_frf(tmp_path / "t.mat")
    with pytest.raises(DatasetError, match=r"^path: expected an FRF file"):
        load_frf(tmp_path / "x.txt")
    with pytest.raises(DatasetError, match=r"^path: no FRF file"):
        load_frf(tmp_path / "missing.npz")
    with pytest.raises(DatasetError, match=r"^frequency: expected frequencies below the Nyquist"):
        make_frf([1.0, 600.0], [1.0, 1.0], fs=1000.0)
    with pytest.raises(DatasetError, match=r"^variance: expected shape"):
        make_frf([1.0, 2.0], [1.0, 1.0], var=[1.0])
