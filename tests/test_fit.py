"""Physics tests of the structured modal fits (``workbench.fit``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import no_unexpected_warnings

from workbench.errors import ConfigError, FitError
from workbench.fit import (
    FitSettings,
    FitWarning,
    ModalStructure,
    ResponseProblem,
    StructureOptions,
    fit_modal,
    fit_to_frf,
    fit_to_model,
)
from workbench.fit.fitting import relative_frf_error
from workbench.models import ModalModel, paper_model

FS = 1e4


@dataclasses.dataclass(frozen=True)
class _FRF:
    """Stand-in FRF: f_hz, G, var (variance of the complex estimate), fs."""

    f_hz: np.ndarray
    G: np.ndarray
    var: np.ndarray
    fs: float = FS


def _perturbed(rng, model=None, df=0.004, dz=0.15, dv=0.03) -> ModalModel:
    """The paper model with frequencies off by df, damping by dz and vectors by ~dv."""
    pm = model or paper_model()
    fl = pm.indices("flexible")
    om, ze = pm.omega.copy(), pm.zeta.copy()
    om[fl] *= 1 + df * rng.choice([-1, 1], fl.size)
    ze[fl] *= 1 + dz * rng.choice([-1, 1], fl.size)
    cq, cv = pm.c_q.copy(), pm.c_v.copy()
    cq[:, fl] *= 1 + dv * rng.standard_normal((pm.n_outputs, fl.size))
    cv[:, fl] *= 1 + dv * rng.standard_normal((pm.n_outputs, fl.size))
    b = pm.b * (1 + dv * rng.standard_normal(pm.b.shape))
    return dataclasses.replace(pm, omega=om, zeta=ze, b=b, c_q=cq, c_v=cv)


def _lines(f_max=4000.0):
    f = np.arange(1, f_max, 2.0)
    return f[(np.arange(f.size) % 4) != 3]  # random-odd-like: every fourth odd line left out


def _synthetic_frf(rng, rel_noise=0.01, model=None) -> tuple[_FRF, np.ndarray]:
    """ZOH response of the paper model on odd lines plus circular complex noise of known variance."""
    pm = model or paper_model()
    f = _lines()
    G = pm.to_statespace().c2d(1 / FS).frequency_response(f)
    var = (rel_noise * np.sqrt(np.mean(np.abs(G) ** 2, axis=(1, 2))))[:, None, None] ** 2 * np.ones(G.shape)
    noise = np.sqrt(var / 2) * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape))
    return _FRF(f, G + noise, var), G


def _rel(G, G_ref):
    return np.max(np.abs(G - G_ref)) / np.max(np.abs(G_ref))


F_CHECK = np.array([0.3, 1.0, 10.0, 97.0, 913.0, 918.4, 1031.5, 2500.0, 4999.0, 7300.0])


# -- structure: exact responses -------------------------------------------------------------
def test_zoh_response_is_exact_against_c2d():
    pm = paper_model()
    st = ModalStructure.from_model(pm, dt=1 / FS)
    G = st.frequency_response(st.p0, F_CHECK)
    G_ref = pm.to_statespace().c2d(1 / FS).frequency_response(F_CHECK)
    for k in range(F_CHECK.size):
        assert _rel(G[k], G_ref[k]) < 1e-8


def test_continuous_response_matches_modal_model():
    pm = paper_model()
    st = ModalStructure.from_model(pm, dt=0.0)
    for g, g_ref in zip(st.frequency_response(st.p0, F_CHECK), pm.frequency_response(F_CHECK)):
        assert _rel(g, g_ref) < 1e-10


def test_integer_delay_and_parasitic_stiffness_exact_against_c2d():
    pm = paper_model()
    om, ze = pm.omega.copy(), pm.zeta.copy()
    om[1], ze[1] = 2 * np.pi * 3.0, 0.2  # parasitic stiffness on y: low-frequency mode at 3 Hz
    model = dataclasses.replace(pm, omega=om, zeta=ze, input_delay=2e-4)
    st = ModalStructure.from_model(model, StructureOptions(parasitic=("y",)), dt=1 / FS)
    G = st.frequency_response(st.p0, F_CHECK)
    G_ref = model.to_statespace().c2d(1 / FS).frequency_response(F_CHECK)  # 2 whole samples
    for k in range(F_CHECK.size):
        assert _rel(G[k], G_ref[k]) < 1e-8
    # the plateau instead of 1/w^2: the y column at 0.3 Hz is bounded by the stiffness
    assert abs(G[0, 1, 1]) < abs(G_ref[0, 0, 0]) * 10


def test_fractional_delay_exact_against_oversampled_simulation():
    """Delay 1.25 samples: the ZOH input switches inside the sample. Reference: the model
    sampled 4x faster with a 5-substep delay and the input held over 4 substeps."""
    pm = paper_model().select([6, 7])  # the two flexible modes (decaying impulse response)
    tau, n_sub = 1.25 / FS, 4
    st = ModalStructure.from_model(dataclasses.replace(pm, input_delay=tau), dt=1 / FS)
    fine = pm.to_statespace().c2d(1 / (FS * n_sub))
    n = 8000
    x = np.zeros((fine.n_states, pm.n_inputs))
    h = np.zeros((n, pm.n_outputs, pm.n_inputs))
    delay = 5
    for k in range(n * n_sub):
        h[k // n_sub] = fine.C @ x if k % n_sub == 0 else h[k // n_sub]
        u = 1.0 if delay <= k < delay + n_sub else 0.0
        x = fine.A @ x + fine.B * u
    f = np.array([10.0, 500.0, 918.4, 1031.5, 3000.0])
    z = np.exp(-2j * np.pi * np.outer(f, np.arange(n)) / FS)
    G_ref = np.einsum("fk,kij->fij", z, h)
    G = st.frequency_response(st.p0, f)
    for k in range(f.size):
        assert _rel(G[k], G_ref[k]) < 1e-8


def test_round_trip_and_labels():
    pm = paper_model()
    st = ModalStructure.from_model(pm, dt=1 / FS)
    back = st.to_modal(st.p0)
    for key in ("omega", "zeta", "b", "c_q", "c_v", "D"):
        np.testing.assert_allclose(getattr(back, key), getattr(pm, key), rtol=1e-12, atol=1e-300)
    assert st.n_params == len(st.labels) == 36 + 2 * (2 + 6 + 5 + 6)
    assert "m1.omega" in st.labels and "rigid.b[1,4]" in st.labels
    # rigid outputs "free": the c columns are fitted, the rigid b rows are fixed
    st_free = ModalStructure.from_model(pm, StructureOptions(rigid_outputs="free"), dt=1 / FS)
    assert "rigid.c_q[0,0]" in st_free.labels and not any(x.startswith("rigid.b") for x in st_free.labels)


def test_scale_ambiguity_removed_jacobian_full_rank():
    pm = paper_model()
    st = ModalStructure.from_model(pm, StructureOptions(fit_feedthrough=True, fit_delay=True), dt=1 / FS)
    pb = ResponseProblem(st, _lines())
    G = pm.to_statespace().c2d(1 / FS).frequency_response(pb.f_hz)
    tgt, wgt = pb.pack(G, 1 / np.linalg.norm(G, axis=(1, 2))[:, None, None])
    _, _, H = pb.gauss_newton(st.p0, tgt, wgt)
    d = np.sqrt(np.diag(H))
    assert np.linalg.matrix_rank(H / np.outer(d, d), tol=1e-10) == st.n_params


def test_bad_options_and_inputs():
    pm = paper_model()
    with pytest.raises(ConfigError, match="rigid_outputs"):
        StructureOptions(rigid_outputs="loose")
    with pytest.raises(ConfigError, match="parasitic"):
        ModalStructure.from_model(pm, StructureOptions(parasitic=("q",)), dt=1 / FS)
    with pytest.raises(ConfigError, match="unit"):
        ModalStructure.from_model(pm.select([0, 1, 6, 7]), dt=1 / FS)
    with pytest.raises(ConfigError, match="max_iter"):
        FitSettings(max_iter=0)
    st = ModalStructure.from_model(pm, dt=1 / FS)
    with pytest.raises(FitError, match="p: expected 74"):
        st.frequency_response(np.zeros(3), [1.0])
    frf, _ = _synthetic_frf(np.random.default_rng(0))
    with pytest.raises(FitError, match="frf"):
        fit_to_frf(pm, _FRF(frf.f_hz, frf.G[:-1], frf.var))
    with pytest.raises(FitError, match="band_hz"):
        fit_to_frf(pm, frf, settings=FitSettings(band_hz=(5000.0, 6000.0)))


# -- fits ------------------------------------------------------------------------------------
def test_fit_to_model_recovers_the_model_exactly():
    """Noise-free: fitting the structure to a model it contains returns that model."""
    rng = np.random.default_rng(3)
    truth = _perturbed(rng, df=0.001, dz=0.05, dv=0.01)
    start = _perturbed(rng)
    res = fit_to_model(truth.to_statespace().c2d(1 / FS), start)
    assert res.converged and res.report.status == "converged"
    fl = truth.indices("flexible")
    np.testing.assert_allclose(res.model.omega[fl], truth.omega[fl], rtol=1e-9)
    np.testing.assert_allclose(res.model.zeta[fl], truth.zeta[fl], rtol=1e-7)
    np.testing.assert_allclose(res.model.b[:6], truth.b[:6], rtol=1e-7)
    f = np.array([2.0, 918.0, 1500.0])
    assert relative_frf_error(res.model, truth.to_statespace().c2d(1 / FS).frequency_response(f), f, FS).max() < 1e-8


def test_refinement_on_noisy_frf_and_solvers_agree():
    rng = np.random.default_rng(1)
    pm = paper_model()
    frf, G_true = _synthetic_frf(rng)
    first = fit_to_model(_perturbed(rng, df=5e-4, dz=0.03, dv=0.005).to_statespace().c2d(1 / FS), _perturbed(rng))
    gn = fit_to_frf(first, frf)
    ip = fit_to_frf(first, frf, settings=FitSettings(method="ipopt"))
    assert gn.converged and ip.converged and ip.report.status == "Solve_Succeeded"
    assert [r.step for r in gn.reports] == ["subspace", "frf"]
    np.testing.assert_allclose(gn.model.omega, ip.model.omega, rtol=1e-9)
    np.testing.assert_allclose(gn.model.zeta, ip.model.zeta, rtol=1e-5)
    fl = pm.indices("flexible")
    z_f = (gn.model.frequency_hz[fl] - pm.frequency_hz[fl]) / gn.frequency_hz_std[fl]
    z_z = (gn.model.zeta[fl] - pm.zeta[fl]) / gn.damping_ratio_std[fl]
    assert np.all(np.abs(z_f) < 4) and np.all(np.abs(z_z) < 4)
    assert 0.9 < gn.report.chi2_per_dof < 1.1  # the weights are the true inverse variances
    assert np.median(relative_frf_error(gn.model, G_true, frf.f_hz, FS)) < 1e-3


def test_non_convergence_is_reported():
    rng = np.random.default_rng(2)
    frf, _ = _synthetic_frf(rng)
    start = _perturbed(rng)
    with pytest.warns(FitWarning, match="did not converge"):
        res = fit_to_frf(start, frf, settings=FitSettings(max_iter=1))
    assert not res.converged and not res.report.converged and res.report.status == "max_iter"
    assert res.report.cost < res.report.cost_start  # the best model so far, not the start
    with pytest.warns(FitWarning, match="Maximum_Iterations_Exceeded"):
        res = fit_to_frf(start, frf, settings=FitSettings(max_iter=1, method="ipopt"))
    assert not res.converged


# -- acceptance on simulated closed-loop experiments ---------------------------------------------
def _true_zoh(f, fs):
    return paper_model().to_statespace().c2d(1 / fs).frequency_response(f)


def _errors(model: ModalModel, truth: ModalModel = None):
    """Relative errors of the flexible frequencies and damping ratios, and of the rigid b rows."""
    pm = truth or paper_model()
    fl, rig = pm.indices("flexible"), pm.indices("rigid")
    assert list(model.kinds) == list(pm.kinds)
    ef = np.abs(model.omega[fl] / pm.omega[fl] - 1)
    ez = np.abs(model.zeta[fl] / pm.zeta[fl] - 1)
    eb = np.linalg.norm(model.b[rig] - pm.b[rig], axis=1) / np.linalg.norm(pm.b[rig], axis=1)
    return ef, ez, eb


def _band_errors(model, frf):
    """Median over lines of ||G_fit - G_true||_F / ||G_true||_F in 1-20 Hz and 20 Hz-3 kHz."""
    f = frf.f_hz
    e = relative_frf_error(model, _true_zoh(f, frf.fs), f, frf.fs)
    return np.median(e[(f >= 1) & (f <= 20)]), np.median(e[(f > 20) & (f <= 3000)])


def _standin_fit(ds, frf, seed=5):
    """Both fits from stand-in starting points: a perturbed subspace estimate (0.05 % in
    frequency, 5 % in damping, 1 % in the vectors) and a coarser modal start."""
    estimate = _perturbed(np.random.default_rng(seed), df=5e-4, dz=0.05, dv=0.01).to_statespace().c2d(1 / ds.fs)
    start = _perturbed(np.random.default_rng(seed + 1), df=0.003, dz=0.15, dv=0.03)
    return fit_modal(estimate, frf, start=start)


@pytest.fixture(scope="module")
def default_data():
    from workbench.experiment import run_experiment
    from workbench.frf import estimate_frf

    ds = run_experiment(rng=0)
    return ds, estimate_frf(ds)


def test_acceptance_default_experiment(default_data):
    ds, frf = default_data
    res = _standin_fit(ds, frf)
    assert res.converged and [r.step for r in res.reports] == ["subspace", "frf"]
    ef, ez, eb = _errors(res.model)
    assert np.all(ef < 1e-4) and np.all(ez < 0.02) and np.all(eb < 0.01), (ef, ez, eb)
    rigid, band = _band_errors(res.model, frf)
    assert rigid < 0.01 and band < 0.02, (rigid, band)
    # the refined model is closer to the truth than the raw FRF it was fitted to
    raw = np.linalg.norm(frf.G - _true_zoh(frf.f_hz, frf.fs), axis=(1, 2)) / np.linalg.norm(
        _true_zoh(frf.f_hz, frf.fs), axis=(1, 2))
    assert band < np.median(raw)


@pytest.mark.parametrize("case", ["fs5k", "reference", "bandwidth60_odd"])
def test_other_experiment_settings(case):
    from workbench.experiment import ExperimentConfig, run_experiment
    from workbench.frf import estimate_frf

    cfg = {"fs5k": ExperimentConfig(fs=5000.0, period=5000, band=(1.0, 2000.0), bandwidth_hz=20.0),
           "reference": ExperimentConfig(entry="reference", amplitude=1e-6),
           "bandwidth60_odd": ExperimentConfig(bandwidth_hz=60.0, grid="odd")}[case]
    ds = run_experiment(config=cfg, rng=1)
    res = _standin_fit(ds, estimate_frf(ds))
    ef, ez, eb = _errors(res.model)
    assert res.converged and np.all(ef < 1e-4) and np.all(ez < 0.02) and np.all(eb < 0.01), (ef, ez, eb)


def test_noise_and_force_disturbance():
    """Measurement noise a sixth of each output's rms plus a 5 Hz low-pass force disturbance
    (std 1e-4 input units: its output share is of the order of the noise)."""
    from workbench.effects import ForceDisturbance
    from workbench.experiment import ExperimentConfig, run_experiment
    from workbench.frf import estimate_frf
    from workbench.stage import Stage

    ds = run_experiment(Stage(effects=(ForceDisturbance(1e-4, 5.0),)), ExperimentConfig(noise=1 / 6), rng=1)
    res = _standin_fit(ds, estimate_frf(ds))
    ef, ez, eb = _errors(res.model)
    assert res.converged and np.all(ef < 1e-4) and np.all(ez < 0.02) and np.all(eb < 0.02), (ef, ez, eb)


def test_fit_section_and_figures(default_data, tmp_path):
    from workbench.report import Report
    from workbench.sections import add_fit_section

    ds, frf = default_data
    res = _standin_fit(ds, frf)
    rep = Report("fit")
    add_fit_section(rep, res, frf, tmp_path)
    rep.write(tmp_path)
    text = (tmp_path / "index.md").read_text()
    assert "m1" in text and "refined on FRF" in text and len(list(tmp_path.glob("*.png"))) == 2


@pytest.mark.slow
def test_standard_deviations_are_honest_over_experiments():
    """12 seeded experiments (default settings on an odd grid, so every seed excites the same
    lines), refinement step only (one problem built, reused): the normalised errors of every
    flexible frequency and damping ratio (48 values) behave as standard normal ones: within
    2 sigma at least 85 % of them (95.4 % expected, 3.5 binomial standard deviations below) and
    9 of 12 for each parameter; within 1 sigma at most 88 % (68.3 % expected, 3 standard
    deviations above: inflated sigmas fail); none beyond 4 sigma."""
    from workbench.experiment import ExperimentConfig, run_experiment
    from workbench.frf import estimate_frf

    pm = paper_model()
    fl = pm.indices("flexible")
    start = _perturbed(np.random.default_rng(99), df=0.001, dz=0.05, dv=0.01)
    zs = []
    problem = None
    for seed in range(12):
        frf = estimate_frf(run_experiment(config=ExperimentConfig(grid="odd"), rng=100 + seed))
        if problem is None:
            problem = ResponseProblem(ModalStructure.from_model(start, dt=1 / frf.fs), frf.f_hz)
        res = fit_to_frf(start, frf, problem=problem)
        assert res.converged
        zs.append(np.concatenate([(res.model.frequency_hz[fl] - pm.frequency_hz[fl]) / res.frequency_hz_std[fl],
                                  (res.model.zeta[fl] - pm.zeta[fl]) / res.damping_ratio_std[fl]]))
    zs = np.abs(np.array(zs))
    assert np.mean(zs < 2) >= 0.85 and np.all(np.sum(zs < 2, axis=0) >= 9), np.round(zs, 2)
    assert np.mean(zs < 1) <= 0.88, np.round(zs, 2)
    assert np.max(zs) < 4, np.round(zs, 2)


def test_full_pipeline_on_default_experiment(default_data, tmp_path):
    """identify -> modal conversion -> both fits, then the model file round trip and the CLI."""
    from workbench.fit import fit_dataset, frf_errors

    ds, frf = default_data
    with no_unexpected_warnings():
        out = fit_dataset(ds)
    res = out.result
    ef, ez, eb = _errors(res.model)
    assert res.converged and np.all(ef < 1e-4) and np.all(ez < 0.02) and np.all(eb < 0.01), (
        ef, ez, eb, out.start_notes)
    rigid, band = _band_errors(res.model, frf)
    assert rigid < 0.01 and band < 0.02
    assert frf_errors(res.model, frf)["band_20hz_3khz"] <= frf_errors(res.start, frf)["band_20hz_3khz"]
    import json

    from workbench.cli import main
    from workbench.data import save_dataset
    from workbench.fit import load_fitted_model, save_fitted_model

    save_fitted_model(tmp_path / "m.npz", res)
    back = load_fitted_model(tmp_path / "m.npz")
    np.testing.assert_allclose(back.omega, res.model.omega)
    np.testing.assert_allclose(back.b, res.model.b)
    assert back.kinds == res.model.kinds and back.mode_names == res.model.mode_names
    save_dataset(tmp_path / "d.npz", ds)
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["fit", str(tmp_path / "d.npz"), "--out", str(tmp_path / "cli.npz"), "--json",
                     "--plots", str(tmp_path / "plots")])
    assert code == 0
    summary = json.loads(buf.getvalue())
    flex = [m for m in summary["modes"] if m["kind"] == "flexible"]
    assert len(flex) == 2 and abs(flex[0]["frequency_hz"] / 918.4 - 1) < 1e-4 and flex[0]["frequency_hz_std"] > 0
    assert np.shape(summary["rigid_b"]) == (6, 6) and summary["converged"]
    assert len(list((tmp_path / "plots").glob("*.png"))) == 2
    # periodic data with enough periods: the refinement is the SML fit, which checks itself
    assert [f["step"] for f in summary["fits"]] == ["subspace", "sml"] and summary["consistent"]


def test_default_start_works_on_the_default_experiment_with_noise():
    """``fit_modal(est, frf)`` with its default start on the default stage at noise 0.02: the
    start is the one ``fit_dataset`` uses (the conversion with the estimate's rigid tolerance,
    cleaned by ``starting_model``), so both give the same fit. Converting without the rigid
    tolerance leaves unstable fragments of the rigid cluster that no fit can start from."""
    from workbench.experiment import ExperimentConfig, run_experiment
    from workbench.fit import default_start, fit_dataset
    from workbench.frf import estimate_frf
    from workbench.identify import identify_ort
    from workbench.modal import ModalWarning, to_modal
    from workbench.stage import Stage

    ds = run_experiment(Stage(), ExperimentConfig(noise=0.02), rng=0)
    frf, est = estimate_frf(ds), identify_ort(ds)
    with pytest.warns(ModalWarning) as caught, pytest.raises(ConfigError, match="needs omega > 0 and zeta > 0"):
        fit_modal(est, frf, start=to_modal(est.model).modal)
    assert any("is unstable" in str(w.message) for w in caught)   # the conversion names the fragments
    with no_unexpected_warnings():
        res = fit_modal(est, frf)
    assert res.converged and [r.step for r in res.reports] == ["subspace", "frf"]
    ef, ez, eb = _errors(res.model)
    assert np.all(ef < 1e-4) and np.all(ez < 0.02) and np.all(eb < 0.02), (ef, ez, eb)
    start, notes, conv = default_start(est, frf)
    assert start.indices("rigid").size == 6 and conv.modal.n_modes >= start.n_modes
    np.testing.assert_array_equal(res.start.omega, start.omega)
    np.testing.assert_array_equal(res.p, fit_dataset(ds, refine="frf").result.p)


@pytest.mark.parametrize("settings", [
    dict(fs=5000.0, band=(1.0, 2000.0)),   # another sample rate
    dict(entry="reference"),               # excitation at the setpoint (r2)
    dict(bandwidth_hz=60.0),               # another experiment controller
], ids=["fs5k", "reference", "controller60"])
def test_whole_pipeline_on_other_experiment_settings(settings):
    """identify -> modal conversion -> both fits, with nothing borrowed from the truth."""
    from workbench.experiment import ExperimentConfig, run_experiment
    from workbench.fit import fit_dataset

    with no_unexpected_warnings():
        res = fit_dataset(run_experiment(config=ExperimentConfig(**settings), rng=2)).result
    ef, ez, eb = _errors(res.model)
    assert res.converged and np.all(ef < 1e-4) and np.all(ez < 0.02) and np.all(eb < 0.01), (ef, ez, eb)
