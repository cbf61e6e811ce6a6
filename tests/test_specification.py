"""The specification record, its one check and the search's fast evaluator.

The evaluator is checked against the loop analysis (``loop_metrics``, ``closed_loop_response``:
an independent evaluation through the full state-space response on a denser grid), the check
against numbers computed here from the loop response directly.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.analysis import closed_loop_response, loop_metrics, shifted_plant
from workbench.controllers.pole_placement import pole_placement
from workbench.designs import pole_placement as pp
from workbench.errors import ControllerError
from workbench.models import paper_model
from workbench.specification import (
    LoopEvaluator,
    Specification,
    Variant,
    Verdict,
    check_targets,
    default_specification,
)

FS = 1e4


@pytest.fixture(scope="module")
def tuned():
    return pole_placement(paper_model(), FS, **pp.TARGETS)


def test_record_round_trip_and_errors_name_the_field():
    s = Specification(crossover_hz=150.0, crossover_axes=["x", "y"], delay_samples=[1, 2.5],
                      variants=[{"name": "heavy", "payload": 0.8}])
    assert s.crossover_axes == ("x", "y") and s.delay_samples == (1.0, 2.5)
    assert s.variants == (Variant(name="heavy", payload=0.8),)
    assert Specification.from_dict(s.to_dict()) == s
    assert [v.name for v in s.all_variants()] == ["modes x0.97", "modes x1.03", "delay 2.5 samples", "heavy"]
    with pytest.raises(ControllerError, match="specification: unknown target 'smax'"):
        Specification.from_dict({"smax": 6})
    with pytest.raises(ControllerError, match="delay_samples: expected low <= high, got"):
        Specification(delay_samples=[2, 1])
    with pytest.raises(ControllerError, match="variants: unknown field 'mass'"):
        Specification(variants=[{"name": "a", "mass": 2}])
    with pytest.raises(ControllerError, match="flexible_damping: expected a value <= 1"):
        Specification(flexible_damping=2.0)
    with pytest.raises(ControllerError, match="s_max: not a specification field"):
        default_specification(paper_model(), s_max=6)


def test_check_targets_against_the_loop_computed_here(tuned):
    model = paper_model()
    spec = default_specification(model, crossover_hz=200.0)
    verdicts = check_targets(model, tuned, FS, spec)
    assert all(isinstance(v, Verdict) for v in verdicts)
    by = {v.target: v for v in verdicts}
    m = loop_metrics(model, tuned, FS)
    assert by["crossover_hz"].value == pytest.approx(min(m.crossover_hz[:3]))
    assert by["other_crossover"].value == pytest.approx(min(m.crossover_hz[3:]))
    assert by["s_max_db"].met == (m.S_peak_db <= 6.0) and by["s_max_db"].value == pytest.approx(m.S_peak_db)
    s10 = closed_loop_response(model, tuned, [10.0], fs=FS).S[0]
    assert by["low_frequency"].value == pytest.approx(20 * np.log10(np.linalg.svd(s10, compute_uv=False)[0]))
    worst = max(loop_metrics(shifted_plant(model, k), tuned, FS).S_peak_db for k in (0.97, 1.03))
    assert by["robustness"].value == pytest.approx(worst) and by["robustness"].met == (worst <= 7.5)
    # a missed target says by how much, in its own unit
    strict = check_targets(model, tuned, FS, spec.replace(s_max_db=5.0), metrics=m)
    miss = [v for v in strict if v.target == "s_max_db"][0]
    assert miss.met is False and miss.missed_by == pytest.approx(m.S_peak_db - 5.0)
    assert "NOT MET" in str(miss) and miss.to_dict()["limit"] == 5.0


def test_fast_evaluator_agrees_with_the_loop_analysis(tuned):
    model = paper_model()
    spec = default_specification(model, delay_samples=[1.0, 2.0])
    ev = LoopEvaluator(model, FS, spec).evaluate(tuned)
    m = loop_metrics(model, tuned, FS)
    np.testing.assert_allclose(ev.crossover_hz, m.crossover_hz, rtol=5e-3)
    assert abs(ev.s_peak_db - m.S_peak_db) < 0.1            # the lighter grid, within the design margin
    assert ev.spectral_radius == pytest.approx(m.spectral_radius, rel=1e-9)
    assert ev.flexible_damping == pytest.approx(m.min_flexible_damping, abs=1e-9)
    plants = [shifted_plant(model, 0.97), shifted_plant(model, 1.03),
              Variant(name="d", extra_delay_samples=1.0).apply(model, FS)]
    want = [loop_metrics(p, tuned, FS).S_peak_db for p in plants]
    np.testing.assert_allclose(ev.variant_s_peak_db, want, atol=0.1)
    # the search's per-bin peaks: every bin its own local maximum, their largest the peak
    assert ev.s_bins_db.max() == pytest.approx(ev.s_peak_db)
    np.testing.assert_allclose(ev.variant_s_bins_db.max(axis=1), ev.variant_s_peak_db)
    resp = closed_loop_response(model, tuned, LoopEvaluator(model, FS, spec).f_hz[:8], fs=FS)
    first = 20 * np.log10(np.linalg.svd(resp.S, compute_uv=False)[:, 0].max())
    assert ev.s_bins_db[0] == pytest.approx(first, abs=1e-6)


def test_searched_design_is_set_by_its_evaluation_budget_not_the_clock(monkeypatch):
    """The same model and specification give the same controller however slow the machine is:
    the search's budget is a count of evaluations (a clock that jumps 100 s per call changes nothing)."""
    import time

    from workbench.models import ModalModel

    axis = ModalModel([0.0, 2 * np.pi * 310.0], [0.0, 0.01], [[1.0], [0.6]], [[1.0, 0.5]], [[0.0, 0.0]])
    kw = dict(fs=2000.0, max_evaluations=40)
    first = pp.design_report(axis, **kw)
    clock = iter(np.arange(0.0, 1e7, 100.0))
    monkeypatch.setattr(time, "perf_counter", lambda: float(next(clock)))
    second = pp.design_report(axis, **kw)
    assert first["search"].n_evaluations == second["search"].n_evaluations == 40
    np.testing.assert_array_equal(first["search"].parameters, second["search"].parameters)
    np.testing.assert_array_equal(first["controller"].Ck, second["controller"].Ck)
    with pytest.raises(ControllerError, match="max_evaluations: expected an integer >= 1, got 0"):
        pp.design_report(axis, fs=2000.0, max_evaluations=0)


def test_noise_bounds_against_python_control(tuned):
    """``t_max_db`` and ``ks_max_db`` are ``||T||inf`` and ``||K S||inf`` of the loop built in
    python-control from the plant's and the controller's state-space matrices (an independent
    closed loop), on the grid of the check; the search's evaluator agrees within its grid."""
    import control as ct

    from workbench.analysis import loop_response
    from workbench.simulate import plant_model

    model = paper_model()
    G, K, dt = plant_model(model, FS), tuned, 1.0 / FS
    n = G.n_outputs
    delay = ct.ss(np.zeros((n, n)), np.eye(n), np.eye(n), np.zeros((n, n)), dt)
    L = -(ct.ss(G.A, G.B, G.C, G.D, dt) * delay * ct.ss(K.Ak, K.Bk, K.Ck, K.Dk, dt))
    S = ct.feedback(ct.ss([], [], [], np.eye(n), dt), L)
    T = ct.feedback(L, np.eye(n))
    KS = delay * ct.ss(K.Ak, K.Bk, K.Ck, K.Dk, dt) * S
    resp = loop_response(model, K, FS)
    f = resp.f_hz
    # every 10th line of the check's grid and the lines around its peaks (a subset: the maximum
    # over it is the check's own peak if the two loops agree)
    keep = set(range(0, f.size, 10))
    above = f >= 1200.0
    for H, w in ((resp.T, None), (resp.r2_u, None), (resp.T, above)):
        sv = np.linalg.svd(H, compute_uv=False)[:, 0]
        i = int(np.argmax(sv if w is None else np.where(w, sv, 0.0)))
        keep |= set(range(max(i - 3, 0), min(i + 4, f.size)))
    f = f[sorted(keep)]

    def peak(sys, f_min=0.0):
        H = np.moveaxis(ct.frequency_response(sys, 2 * np.pi * f, squeeze=False).frdata, -1, 0)
        return 20 * np.log10(np.linalg.svd(H, compute_uv=False)[:, 0][f >= f_min].max())

    want_t, want_ks, want_hi = peak(T), peak(KS), peak(T, 1200.0)
    # the unmodelled dynamics above 1.2 kHz as large as the model (0 dB): robustly stable iff sigma_max(T) < 1 there
    spec = Specification(s_max_db=9.0, flexible_damping=None, robust_shift=0.0, t_max_db=round(want_t, 1),
                         ks_max_db=want_ks + 1.0, uncertainty_hz=1200.0, uncertainty_db=0.0)
    by = {v.target: v for v in check_targets(model, K, FS, spec)}
    assert by["uncertainty"].value == pytest.approx(want_hi, abs=1e-6) and by["uncertainty"].met == (want_hi <= 0.0)
    assert by["t_max_db"].value == pytest.approx(want_t, abs=1e-6)
    assert by["ks_max_db"].value == pytest.approx(want_ks, abs=1e-6) and by["ks_max_db"].met
    assert by["t_max_db"].met == (want_t <= round(want_t, 1))
    ev = LoopEvaluator(model, FS, spec).evaluate(K)
    assert abs(ev.t_peak_db - want_t) < 0.1 and abs(ev.ks_peak_db - want_ks) < 0.1 and abs(ev.t_high_db - want_hi) < 0.1
    with pytest.raises(ControllerError, match="t_max_db: expected a number, got 'low'"):
        Specification(t_max_db="low")


def test_robust_damping_is_checked_on_every_variant_and_searched():
    """``robust_damping``: the robustness verdict names each variant's least flexible damping and
    fails where it is below the limit (the limit set above what the variants give), and a design
    searched with it keeps the shifted modes' damping at the limit on its model."""
    from workbench.designs import pole_placement as pp

    pm = paper_model()
    K = pp.design(pm, fs=FS, **pp.TARGETS)
    base = Specification(robust_shift=0.06)
    loose = check_targets(pm, K, FS, base.replace(robust_damping=0.01))
    rob = {v.target: v for v in loose}["robustness"]
    assert rob.met and "damping" in rob.measured and "flexible damping >= 0.010" in rob.required
    worst = min(float(x.split("damping ")[1].split(";")[0]) for x in rob.measured.split("; "))
    strict = {v.target: v for v in check_targets(pm, K, FS, base.replace(robust_damping=worst + 0.02))}
    assert strict["robustness"].met is False
    with pytest.raises(ControllerError, match="robust_damping: expected"):
        Specification(robust_damping=1.5)
    # searched: the shifted modes keep the damping asked for, where the same search without the
    # target leaves them at about 0.10 (a short search on the paper's model)
    def least(rep):
        got = {v.target: v for v in check_targets(pm, rep["controller"], FS,
                                                  rep["specification"].replace(robust_damping=0.0))}
        return min(float(x.split("damping ")[1]) for x in got["robustness"].measured.split("; "))

    kw = dict(fs=FS, robust_shift=0.06, crossover_hz=150.0, max_evaluations=60)
    from conftest import no_unexpected_warnings

    from workbench.controllers.pole_placement import DesignWarning

    with no_unexpected_warnings(DesignWarning):   # the short search may trade a little ||S||inf, and says so
        asked = pp.design_report(pm, robust_damping=0.15, **kw)
    free = pp.design_report(pm, **kw)
    assert least(asked) >= 0.15 > least(free) + 0.03


def test_the_scan_s_servo_error_is_a_target_under_the_stage_s_own_disturbance():
    """scan_ma_max / scan_msd_max: the verdict is the default scan simulated on the plant as
    given (the same numbers as simulate_scan), it flips at the measured value, and a force
    disturbance on the stage raises the MSD it checks (the stated disturbance is the stage's)."""
    from workbench import effects as fx
    from workbench.baseline import baseline_controller
    from workbench.servo import simulate_scan
    from workbench.stage import Stage

    K = baseline_controller(paper_model(), 10_000.0, 80.0)
    quiet, shaken = Stage(), Stage(effects=(fx.ForceDisturbance(std=0.2, cutoff_hz=200.0),))
    ref = simulate_scan(quiet, K, paper_model(), axis="x", rng=0)

    def verdicts(stage, ma, msd):
        spec = Specification(scan_ma_max=ma, scan_msd_max=msd, scan_axis="x", flexible_damping=None,
                             robust_shift=0.0)
        return {v.target: v for v in check_targets(stage, K, 10_000.0, spec)}

    v = verdicts(quiet, 1.01 * ref.ma_max, 0.99 * ref.msd_max)
    assert v["scan_ma"].met is True and v["scan_msd"].met is False
    assert v["scan_ma"].value == ref.ma_max and v["scan_msd"].value == ref.msd_max
    loud = verdicts(shaken, 1.0, 1.0)["scan_msd"].value
    assert loud > 3 * ref.msd_max
    # a state-space plant cannot be scanned: said, not guessed
    nv = verdicts(paper_model().to_statespace(), 1.0, 1.0)
    assert nv["scan_msd"].met is None and "not evaluated" in nv["scan_msd"].measured
    with pytest.raises(ControllerError, match="scan_axis"):
        Specification(scan_axis="")


def test_the_cumulative_power_spectrum_is_the_periodogram_s_and_sums_to_the_variance():
    """Against scipy's periodogram (one-sided power spectrum, mean removed), summed: the same
    curve, its last value the variance (Parseval), for even and odd lengths."""
    import scipy.signal

    from workbench.servo import cumulative_power_spectrum

    rng = np.random.default_rng(8)
    for n in (1000, 1001):
        e = np.cumsum(rng.standard_normal(n)) * 1e-9 + 3e-9
        f, cps = cumulative_power_spectrum(e, 5000.0)
        fr, p = scipy.signal.periodogram(e, 5000.0, detrend="constant", scaling="spectrum")
        np.testing.assert_allclose(f, fr)
        np.testing.assert_allclose(cps, np.cumsum(p), rtol=1e-10, atol=1e-12 * cps[-1])
        assert abs(cps[-1] - np.var(e)) <= 1e-10 * np.var(e)
