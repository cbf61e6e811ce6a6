"""Amplitude-dependent effects: two excitation levels compared (``workbench gap LOW --compare HIGH``),
and a clearance seen on the bins outside a band-limited full multisine. The data come from
:mod:`duffing` (a Runge-Kutta integration of the oscillator's ODE at 16 steps per sample, its own
multisine), the reference from the physics' statistical linearisation."""

from __future__ import annotations

import json

import duffing as D
import numpy as np
import pytest
from cli_run import run

from workbench.data import Dataset, save_dataset
from workbench.errors import ConfigError, DatasetError
from workbench.fit.files import save_model
from workbench.frf import estimate_frf
from workbench.gap import compare_levels, stage_response
from workbench.gap.nonlinear import band_distortion

K3 = 40.0            # at the low level (force rms 1) the cubic spring adds ~4 % stiffness, at 2.5x ~25 %


@pytest.fixture(scope="module")
def duffing_levels():
    return D.simulate(1.0, K3, 10), D.simulate(2.5, K3, 11)


def test_the_generator_agrees_with_the_exact_zoh_when_linear():
    """The Runge-Kutta integration of the linear oscillator against the modal ZOH response."""
    r = D.simulate(1.0, 0.0, 3, realizations=1, noise=0.0)
    frf = estimate_frf(r.dataset)
    G = stage_response(D.nominal_model(), (), frf.f_hz, 1 / D.FS)
    assert np.max(np.abs(frf.G - G) / np.abs(G)) < 1e-6


def test_a_duffing_oscillator_at_two_levels_is_a_hardening_stiffness(duffing_levels):
    low, high = duffing_levels
    res = compare_levels(low.dataset, high.dataset, D.nominal_model())
    assert res.effect == "nonlinear_stiffness", res.candidates
    p = res.parameters
    assert p["kind"] == "hardening"
    true_shift = high.resonance_hz() - low.resonance_hz()          # the statistical linearisation's
    assert true_shift > 1.0
    assert abs(p["shift_hz"] - true_shift) <= 0.2 * true_shift, (p, true_shift)
    assert abs(p["frequency_hz_low"] - low.resonance_hz()) < 0.02 * low.resonance_hz()


def test_the_linear_oscillator_does_not_move_with_the_level():
    low, high = D.simulate(1.0, 0.0, 12), D.simulate(2.5, 0.0, 13)
    res = compare_levels(low.dataset, high.dataset, D.nominal_model())
    assert res.effect == "none", res.candidates
    assert all(c["p_value"] > 1e-3 for c in res.candidates)


def test_compare_on_the_command_line(duffing_levels, tmp_path):
    low, high = duffing_levels
    save_dataset(tmp_path / "low.npz", low.dataset)
    save_dataset(tmp_path / "high.npz", high.dataset)
    save_model(tmp_path / "model.npz", D.nominal_model())
    code, out, err = run("gap", tmp_path / "low.npz", "--compare", tmp_path / "high.npz", "--model",
                         tmp_path / "model.npz", "--effects", "gain_error", "--max-effects", "1", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["level_effect"] == "nonlinear_stiffness" and d["levels"]["parameters"]["kind"] == "hardening"
    assert abs(d["levels"]["levels"]["ratio"] - 2.5) < 1e-6
    code, out, err = run("gap", tmp_path / "low.npz", "--compare", tmp_path / "missing.npz", "--model",
                         tmp_path / "model.npz", "--effects", "gain_error", "--max-effects", "1")
    assert code == 2 and "missing.npz" in err


def test_compare_refuses_a_different_plant(duffing_levels):
    low, high = duffing_levels
    h = high.dataset
    other = Dataset.open_loop(D.FS, h.u, np.concatenate([h.y, h.y], axis=2), period=D.PERIOD,
                              metadata={"transient_periods": 1})
    with pytest.raises(DatasetError, match="expected 1 outputs"):
        compare_levels(low.dataset, other, D.nominal_model())
    with pytest.raises(ConfigError, match="alpha"):
        compare_levels(low.dataset, h, D.nominal_model(), alpha=2.0)


def test_a_clearance_distorts_the_bins_above_a_band_limited_full_multisine():
    """A spring that engages beyond a gap of about 0.7 of the rms motion, 20 % of the structure's
    own stiffness, under a 2-40 Hz full multisine (no detection lines): the harmonics above the band
    carry its distortion; the same structure without the clearance shows nothing."""
    w2 = (2 * np.pi * D.F0_HZ) ** 2
    kw = dict(realizations=1, n_periods=4, band_hz=(2.0, 40.0))
    lin = D.simulate(1.0, 0.0, 5, **kw).dataset
    rows, distorted = band_distortion(lin, estimate_frf(lin), 0.001)
    assert rows and not distorted
    clr = D.simulate(1.0, 0.0, 5, clearance=(0.2 * w2, 2.0), **kw).dataset
    rows, distorted = band_distortion(clr, estimate_frf(clr), 0.001)
    assert distorted
    assert any(r["significant"] and r["where"] == "above" for r in rows)


def test_a_fit_at_a_bound_of_its_search_is_not_accepted():
    """The same strong likelihood ratio, once with the optimum inside the search range and once
    beyond its upper bound (the fit stops at the bound): only the first is significant."""
    from types import SimpleNamespace

    from workbench.gap import Candidate
    from workbench.gap.search import fit_candidate

    rng = np.random.default_rng(0)
    noise = rng.normal(size=200)

    class Lines:
        n_real = 200
        lr_scale = 1.0
        covariance_factor = 1.0

        def residual(self, G):
            return G - 2.0 - noise                    # the data want x = 2 (+ noise)

        def normalised_from_cost(self, cost, n_params=0):
            return 2 * cost / self.n_real

    ctx = SimpleNamespace(lines=Lines(), G=np.zeros(200))

    def cand(upper):
        return Candidate("gain_error", "u1", ("g",), np.array([0.0]), np.array([upper]), (np.array([0.5]),),
                         lambda x: None, lambda x: {"gain": float(x[0])}, lambda x, G: G + x[0])

    cost0 = 0.5 * float(np.sum(Lines().residual(np.zeros(200)) ** 2))
    inside = fit_candidate(ctx, cand(3.0), cost0, level=1e-3)
    at_bound = fit_candidate(ctx, cand(1.0), cost0, level=1e-3)
    assert inside.significant and not inside.implausible and abs(inside.x[0] - 2.0) < 0.3
    assert at_bound.lr > 100 and not at_bound.significant
    assert "upper bound" in at_bound.implausible[0]
    # a structure chosen among 30 (the sparse crosstalk's entries): its p-value carries the choice
    import dataclasses

    import scipy.stats

    weak = dataclasses.replace(cand(3.0), selection=30)
    lines_weak = Lines()
    ctx_weak = SimpleNamespace(lines=lines_weak, G=np.full(200, 2.0 - 0.25))
    cost_w = 0.5 * float(np.sum(lines_weak.residual(ctx_weak.G) ** 2))
    one = fit_candidate(ctx_weak, dataclasses.replace(weak, selection=1), cost_w, level=1e-3)
    many = fit_candidate(ctx_weak, weak, cost_w, level=1e-3)
    assert np.isclose(one.p_value, scipy.stats.chi2.sf(one.lr, 1))
    assert np.isclose(many.p_value, min(1.0, 30 * one.p_value))
