"""The FRF's input-SNR band and its refusal of an excitation that is the same in every experiment."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import realistic as R

from workbench.errors import DatasetError
from workbench.experiment import ExperimentConfig, run_experiment
from workbench.frf import estimate_frf

SMALL = ExperimentConfig(fs=2000.0, period=1000, n_periods=4, band=(1.0, 500.0))


@pytest.fixture(scope="module")
def small():
    return run_experiment(config=SMALL, rng=0)


def test_low_input_snr_band_on_realistic_data():
    """A low-frequency force disturbance in closed loop: u's SNR is far below 1 under 20 Hz,
    and the band where Y U^-1 is biased is reported from the lowest line upward."""
    ds = R.dataset("a", seed=1)
    frf = estimate_frf(ds)
    f = frf.f_hz
    assert frf.u_snr.shape == f.shape and np.median(frf.u_snr[f < 20]) < 1 < np.median(frf.u_snr[f > 100])
    bands = frf.low_snr_bands_hz()
    assert bands and bands[0][0] == f[0] and 20 <= bands[0][1] <= 100, bands
    # there the raw estimate really is biased (diagonal far below the true response)
    Gt = R.true_response(f, ds.fs)
    sel = f <= 20
    ratio = np.real(np.diagonal(frf.G[sel], axis1=1, axis2=2) / np.diagonal(Gt[sel], axis1=1, axis2=2))
    assert np.median(ratio) < 0.5, np.median(ratio)


def test_bode_grid_shades_the_low_snr_band():
    frf = estimate_frf(R.dataset("a", seed=1))
    fig = frf.plot()
    lo, hi = frf.low_snr_bands_hz()[0]
    def extent(p):
        if hasattr(p, "get_width"):  # a Rectangle
            return [p.get_x(), p.get_x() + p.get_width()]
        return list(np.asarray(p.get_xy())[:, 0])

    xs = np.concatenate([extent(p) for p in fig.axes[0].patches])
    assert np.isclose(xs.min(), lo) and np.isclose(xs.max(), hi), (xs.min(), xs.max(), lo, hi)
    assert any("SNR" in t.get_text() for t in fig.legends[0].get_texts())


def test_no_low_snr_band_on_a_clean_experiment(small):
    frf = estimate_frf(small)
    assert frf.low_snr_bands_hz() == () and np.all(frf.u_snr > 10)
    assert frf.low_snr_bands_hz(threshold=1e9)[0] == (frf.f_hz[0], frf.f_hz[-1])
    with pytest.raises(DatasetError, match="threshold"):
        frf.low_snr_bands_hz(threshold=0)


def test_identical_excitation_in_every_experiment_is_refused(small):
    same = dataclasses.replace(small, r=np.repeat(small.r[:1], small.r.shape[0], axis=0))
    with pytest.raises(DatasetError, match=r"^r: .*rank 1 at all \d+ excited lines"):
        estimate_frf(same)


def test_identify_refuses_identical_excitation_in_every_experiment(small, tmp_path, capsys):
    from workbench.cli import main
    from workbench.data import save_dataset
    from workbench.errors import IdentificationError
    from workbench.identify import identify_ort

    same = dataclasses.replace(small, r=np.repeat(small.r[:1], small.r.shape[0], axis=0))
    with pytest.raises(IdentificationError, match=r"^r: .*rank 1 at all \d+ excited lines"):
        identify_ort(same, 16)
    save_dataset(tmp_path / "same.npz", same)
    assert main(["identify", str(tmp_path / "same.npz"), "--out", str(tmp_path / "m.npz")]) == 2
    assert "r: expected excitations that differ" in capsys.readouterr().err
    identify_ort(small, 16)  # the orthogonal design passes
