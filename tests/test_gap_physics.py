"""The gap workflow on data from independent physics (:mod:`gap_physics`), realistic noise and the
20 Hz force disturbance: the record's noise model, the final check, plausibility, distortion on
the non-excited bins, and a small subset of the hard set (``tests/eval_gap_hard.py`` runs the
whole set; its results are in ``docs/gap.md``)."""

from __future__ import annotations

from types import SimpleNamespace

import gap_physics as P
import numpy as np
import pytest
from eval_gap_hard import correct, run

from workbench import effects as fx
from workbench.frf import estimate_frf
from workbench.gap import GapLines, final_check, plausibility, stage_response
from workbench.gap.lines import record_noise
from workbench.gap.nonlinear import band_distortion
from workbench.models import paper_model


def _lines(ds):
    lines = GapLines(estimate_frf(ds)).with_reference(ds)
    Ce, nu, E_next = record_noise(ds, lines, lambda f: stage_response(paper_model(), (), f, 1 / lines.fs))
    return lines, lines.with_record_noise(Ce, nu, E_next)


@pytest.fixture(scope="module")
def nominal_b():
    return P.simulate(P.Physics.nominal(), "b", 11)


def test_physics_and_the_stage_agree_on_the_linear_plant():
    """Two independent discretisations of the same plant (sub-step expm lifted to the sample rate
    vs the modal ZOH), also with a 1.5-sample delay on one input only."""
    f = np.linspace(2.0, 5900.0, 60)
    ph = P.Physics.nominal()
    G = stage_response(paper_model(), (), f, 1 / 12000)
    assert np.max(np.abs(P.true_response(ph, f, 12000.0) - G)) < 1e-9 * np.max(np.abs(G))
    d = np.zeros(6, int)
    d[2] = 12
    tau = np.zeros(6)
    tau[2] = 1.5 / 12000
    Gd = stage_response(paper_model(), (fx.InputDelay(tau),), f, 1 / 12000)
    assert np.max(np.abs(P.true_response(ph.replace(delay_sub=d), f, 12000.0) - Gd)) < 1e-9 * np.max(np.abs(Gd))


def test_record_noise_is_right_under_the_leaking_disturbance(nominal_b):
    """The true plant's normalised residual: about 1 with the record's noise, far below 1 with the
    period spread (which the leakage of the 20 Hz disturbance inflates)."""
    spread, rec = _lines(nominal_b)
    G = stage_response(paper_model(), (), rec.f_hz, 1 / rec.fs)
    assert spread.normalised(G) < 0.5
    assert 0.85 < rec.normalised(G) < 1.1
    assert rec.consistency(G) > 1e-3 or rec.normalised(G) < 1


def test_final_check_passes_the_true_plant_and_names_an_output_side_error(nominal_b):
    _, rec = _lines(nominal_b)
    G = stage_response(paper_model(), (), rec.f_hz, 1 / rec.fs)
    windows, n, _ = final_check(rec, G, alpha=0.001)
    assert n > 20 and windows == ()
    rng = np.random.default_rng(3)
    ph = P.effect("output_gain", rng, "b")
    ds = P.simulate(ph, "b", 12)
    _, rec = _lines(ds)
    windows, _, _ = final_check(rec, G, alpha=0.001)
    out = ds.output_names[ph.notes["output"]]
    assert len(windows) >= 0.5 * n
    assert all(w["outputs"] == [out] for w in windows), [(w["band_hz"], w["outputs"]) for w in windows]
    assert sum(w["side"] == "output" for w in windows) >= 0.8 * len(windows)


def test_implausible_effects_are_flagged():
    lines = SimpleNamespace(f_hz=np.array([2.0, 4000.0]), fs=12000.0)

    def fit(effect, x, lo, hi, params):
        cand = SimpleNamespace(effect=effect, title=effect, labels=("p",), lower=np.array([lo]), upper=np.array([hi]))
        return SimpleNamespace(candidate=cand, x=np.array([x]), parameters=params)

    flags = plausibility([fit("parasitic_stiffness", np.log(2.0), np.log(1e-3), np.log(2.0), {}),
                          fit("extra_mode", 0.0, -np.inf, np.inf, {"frequency_hz": 4946.0}),
                          fit("actuator_lag", 0.5, 0.0, 1.0, {"cutoff_hz": 39900.0}),
                          fit("time_delay", 0.0, 0.0, 8.0, {}),
                          fit("gain_error", 0.05, -0.8, 3.0, {})], lines)
    reasons = [f["reason"] for f in flags]
    assert len(flags) == 3, reasons
    assert "upper bound" in reasons[0] and "outside the excited band" in reasons[1] and "Nyquist" in reasons[2]


def test_distortion_on_the_bins_above_a_full_multisine():
    """A cubic spring on a rigid axis (a band-limited full multisine: no detection lines) puts
    power on the harmonics above the excited band; the linear plant does not."""
    ds = P.simulate(P.Physics.nominal(), "c", 14)
    rows, distorted = band_distortion(ds, estimate_frf(ds), 0.001)
    assert rows and not distorted
    k3 = (2 * np.pi * 12.0) ** 2 / P.Q_RMS["c"][0] ** 2          # secant stiffness of a 12 Hz suspension
    ds = P.simulate(P.Physics.nominal().replace(forces=((0, "cubic", k3, 0.0),), linear=False), "c", 13)
    rows, distorted = band_distortion(ds, estimate_frf(ds), 0.001)
    assert distorted
    assert any(r["significant"] and r["where"] == "above" for r in rows)


def test_a_hard_case_outside_the_library():
    """An output-side gain (outside the old library) is named by the new candidate, explained, and
    the true FRF gap shrinks (one case of ``tests/eval_gap_hard.py``; the rest runs there)."""
    row = run(("output_gain",), 2001)
    assert correct(row), row
    assert row["first"] == "sensor_gain" and row["explained"] and row["shrink"] > 0.8, row
    assert row["cpu_seconds"] < 60
