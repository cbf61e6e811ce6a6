"""Every command on a measured FRF: import -> fit -> design -> validate --plant-frf, and ``workbench frf``.

The FRFs are the exact ZOH response of a mass with one flexible mode (the SISO plant of
``tests/test_own_data.py``) with complex Gaussian noise of known variance, written by the test
itself the way an analyser or MATLAB would (scipy.io, pyuff, a hand-made CSV), not by the
workbench's writers.
"""

from __future__ import annotations

import numpy as np
import pytest
import pyuff
import scipy.io
import scipy.signal
from test_own_data import SISO, run, run_json

from workbench.data import Dataset, save_dataset
from workbench.frf_files import load_frf

FS = 5000.0
F_HZ = np.arange(4.0, 1500.0, 4.0)
REL_STD = 2e-3


@pytest.fixture(scope="module")
def measured():
    G = SISO.to_statespace().c2d(1 / FS).frequency_response(F_HZ)[:, 0, 0]
    var = (REL_STD * np.abs(G)) ** 2
    rng = np.random.default_rng(5)
    Gm = G + np.sqrt(var / 2) * (rng.standard_normal(G.size) + 1j * rng.standard_normal(G.size))
    return Gm, var


def write(fmt: str, path, Gm, var) -> list[str]:
    """The FRF in ``fmt``; the extra command-line options it needs."""
    if fmt == "mat":      # an idfrd's fields: rad/s, (1, 1, n) response, (1, 1, 2, 2, n) covariance
        C = np.zeros((1, 1, 2, 2, F_HZ.size))
        C[0, 0, 0, 0] = C[0, 0, 1, 1] = var / 2
        scipy.io.savemat(path, {"Frequency": 2 * np.pi * F_HZ, "ResponseData": Gm.reshape(1, 1, -1), "Ts": 1 / FS,
                                "CovarianceData": C, "InputName": np.array(["force"], dtype=object),
                                "OutputName": np.array(["pos"], dtype=object)})
        return []
    if fmt == "csv":      # magnitude and phase, no variance: the fit's sigmas are not available
        with open(path, "w") as fh:
            fh.write(f"# fs: {FS}\nfrequency_hz,pos/force:mag,pos/force:phase_deg\n")
            for f, g in zip(F_HZ, Gm):
                fh.write(f"{float(f)!r},{float(abs(g))!r},{float(np.degrees(np.angle(g)))!r}\n")
        return []
    s = pyuff.prepare_58(func_type=4, rsp_node=1, rsp_dir=1, ref_node=1, ref_dir=1, ord_data_type=6,
                         abscissa_spacing=1, abscissa_min=float(F_HZ[0]), abscissa_inc=4.0, data=Gm, x=F_HZ,
                         abscissa_spec_data_type=18, ordinate_spec_data_type=0, orddenom_spec_data_type=0,
                         id1="analyser export")
    pyuff.UFF(str(path)).write_sets([s], mode="overwrite")
    return ["--fs", str(FS)]      # dataset 58 has no sample rate


@pytest.mark.parametrize("fmt", ["mat", "csv", "uff"])
def test_import_fit_design_validate_on_a_measured_frf(tmp_path, measured, fmt):
    Gm, var = measured
    path = tmp_path / f"g.{fmt}"
    extra = write(fmt, path, Gm, var)
    fit = run_json("fit", path, *extra, "--out", tmp_path / "fit.npz")
    flex = [m for m in fit["modes"] if m["kind"] == "flexible"]
    assert len(flex) == 1 and len([m for m in fit["modes"] if m["kind"] == "rigid"]) == 1
    f, z = flex[0]["frequency_hz"], flex[0]["damping_ratio"]
    if fmt != "mat":      # no variance in the file (UFF 58 has none; the CSV here neither)
        assert any("sigmas: not available" in n for n in fit["start_notes"])
        assert flex[0]["frequency_hz_std"] is None or not np.isfinite(flex[0]["frequency_hz_std"])
        assert abs(f / 180.0 - 1) < 1e-4 and abs(z / 0.012 - 1) < 0.02
    else:   # with the variance: within 4 of its own sigmas
        assert abs(f - 180.0) < 4 * flex[0]["frequency_hz_std"] and abs(z - 0.012) < 4 * flex[0]["damping_ratio_std"]
    design = run_json("design", "pole_placement", "--model", tmp_path / "fit.npz", "--out", tmp_path / "pp.npz")
    assert design["fs"] == FS
    out = run_json("validate", tmp_path / "pp.npz", "--plant-frf", path, *extra)
    assert out["stable"] is None and out["S_peak_db"] <= 6.0 + 0.1
    with_model = run_json("validate", tmp_path / "pp.npz", "--plant-frf", path, *extra, "--plant",
                          tmp_path / "fit.npz", "--check", "--plots", tmp_path / "figs")
    assert sorted(p.name for p in (tmp_path / "figs").iterdir()) == [
        "loop_bode.png", "loop_shaping.png", "nyquist.png", "pole_map.png", "sensitivity_sigma.png"]
    assert with_model["stable"] and with_model["targets_met"]
    # the loop on the measured response is the loop on the true plant, to the measurement's error
    true_loop = run_json("validate", tmp_path / "pp.npz", "--plant", SISO_FILE(tmp_path), "--no-scan")
    assert abs(out["S_peak_db"] - true_loop["S_peak_db"]) < 0.05
    xo, xo_true = (next(iter(d["crossover_hz"].values())) for d in (out, true_loop))   # one loop (UFF: node names)
    assert abs(xo - xo_true) < 0.01 * xo_true


def SISO_FILE(d):
    from workbench.fit import save_model

    return save_model(d / "true.npz", SISO, fs=FS)


def test_frf_command_on_a_non_periodic_record(tmp_path):
    """``workbench frf`` picks the LPM for a noise record, writes any format, and fit reads it back."""
    rng = np.random.default_rng(6)
    N = 40000
    r = rng.standard_normal((1, N, 1))
    ss = SISO.to_statespace()
    A, B, C, D, _ = scipy.signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), 1 / FS, method="zoh")
    y = scipy.signal.dlsim((A, B, C, D, 1 / FS), r[0])[1][None]
    ds = Dataset.open_loop(FS, r, y + 1e-3 * np.std(y) * rng.standard_normal(y.shape))
    save_dataset(tmp_path / "noise.npz", ds)
    out = run_json("frf", tmp_path / "noise.npz", "--out", tmp_path / "g.csv")
    assert out["method"] == "lpm" and out["notes"][0].startswith("method lpm: the record is not periodic")
    frf = load_frf(tmp_path / "g.csv")
    assert frf.f_hz.size == out["n_lines"] and np.isfinite(frf.var).all()
    code, _, err = run("frf", tmp_path / "noise.npz", "--out", tmp_path / "g.npz", "--method", "robust-bla")
    assert code == 2 and "period: the robust BLA needs a periodic dataset" in err


def test_gap_refuses_an_analyser_frf_without_its_noise_model(tmp_path, measured):
    """The gap workflow needs the line spectra and the noise covariance (an FRF of 'workbench frf')."""
    Gm, var = measured
    write("csv", tmp_path / "g.csv", Gm, var)
    code, _, err = run("gap", tmp_path / "g.csv")
    assert code == 2 and "DATA: expected an FRF with its line spectra and noise covariance" in err
