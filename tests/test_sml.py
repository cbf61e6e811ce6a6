"""The sample maximum-likelihood refinement (``workbench.fit.sml``) on realistic closed-loop data.

Datasets (``tests/realistic.py``): the paper's stage in closed loop with measurement noise of
9 % of the output rms and a 20 Hz force disturbance (per-period SNR of ``y`` below 1 under
20 Hz, of ``u`` far lower), (a) 8 kHz random-odd, 40 Hz loop and (b) 12 kHz full multisine,
60 Hz loop. Built once per module.
"""

from __future__ import annotations

import dataclasses
import re
import warnings

import numpy as np
import pytest
import realistic as R

from workbench.errors import ConfigError, FitError
from workbench.fit import FitWarning, fit_dataset, fit_to_frf, modal_std_arrays
from workbench.fit.sml import SMLProblem, SMLSettings, check_fit, fit_sml, sml_check
from workbench.fit.structure import ModalStructure
from workbench.frf import estimate_frf
from workbench.models import paper_model

#: Targets on the realistic data (rigid b relative to its largest entry, diagonal, modes, FRF).
B_WORST, B_DIAG, F_REL, ZETA_REL, FRF_REL = 0.025, 0.03, 1.5e-4, 0.02, 0.025


def _pipeline(ds):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        return fit_dataset(ds)


@pytest.fixture(scope="module")
def data_a():
    ds = R.dataset("a", seed=1)
    return ds, _pipeline(ds)


@pytest.fixture(scope="module")
def data_b():
    ds = R.dataset("b", seed=1)
    return ds, _pipeline(ds)


def _sml(out, **kw):
    """SML refinement started from the pipeline's fit to the subspace estimate."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FitWarning)
        res = fit_sml(out.result.history[0], out.frf, **kw)
    return res, res.check, [w for w in caught if issubclass(w.category, FitWarning)]


def _meets_targets(m) -> list[str]:
    bad = []
    if m["b_worst"] > B_WORST:
        bad.append(f"rigid b worst entry {m['b_worst']:.3%}")
    if np.max(np.abs(m["b_diag"])) > B_DIAG:
        bad.append(f"rigid b diagonal {np.round(m['b_diag'], 4)}")
    if np.max(np.abs(m["f_err"])) > F_REL or np.max(np.abs(m["zeta_err"])) > ZETA_REL:
        bad.append(f"modes f {m['f_err']}, zeta {m['zeta_err']}")
    if m["frf_1_20"] > FRF_REL or m["frf_20_3k"] > FRF_REL:
        bad.append(f"FRF errors {m['frf_1_20']:.3%} / {m['frf_20_3k']:.3%}")
    return bad


# -- the joint noise covariance -----------------------------------------------------------------
def test_noise_covariance_of_the_frf(data_a):
    ds, out = data_a
    frf = out.frf
    l, m = len(frf.output_names), len(frf.input_names)
    assert frf.Y_lines.shape == (frf.f_hz.size, l, 6) and frf.U_lines.shape == (frf.f_hz.size, m, 6)
    assert frf.noise_dof == 6 * (frf.n_periods - 1)
    C = frf.noise_cov
    np.testing.assert_allclose(C, C.conj().transpose(0, 2, 1), atol=1e-12 * np.abs(C).max())
    assert np.all(np.linalg.eigvalsh(C)[:, 0] > -1e-9 * np.linalg.eigvalsh(C)[:, -1])
    # the y-block is the noise floor noise_y (per period, mean over experiments) times P
    np.testing.assert_allclose(np.real(np.diagonal(C[:, :l, :l], axis1=1, axis2=2)) / frf.n_periods, frf.noise_y,
                               rtol=1e-10)
    # G = Y U^-1 from the kept period means
    np.testing.assert_allclose(frf.Y_lines @ np.linalg.pinv(frf.U_lines), frf.G, rtol=1e-8,
                               atol=1e-12 * np.abs(frf.G).max())
    # closed loop: u's noise is the feedback image of y's (canonical correlation near 1 below 20 Hz)
    rho = []
    for k in np.flatnonzero(frf.f_hz < 20):
        Cyy, Cyu, Cuu = C[k, :l, :l], C[k, :l, l:], C[k, l:, l:]
        Ly, Lu = np.linalg.cholesky(Cyy), np.linalg.cholesky(Cuu)
        rho.append(np.linalg.svd(np.linalg.solve(Ly, Cyu) @ np.linalg.inv(Lu).conj().T, compute_uv=False)[0])
    assert np.median(rho) > 0.95, rho


# -- the cost and its Jacobian -------------------------------------------------------------------
def test_jacobian_includes_the_covariance_dependence(data_a):
    """The whitened residual's Jacobian, including the dependence of C_e on theta, matches
    central differences; without that term it does not (the term is not negligible)."""
    ds, out = data_a
    st = ModalStructure.from_model(out.result.history[0], dt=1 / ds.fs)
    pr = SMLProblem(st, out.frf, band_hz=(1.0, 40.0))
    p = st.p0 + 1e-2 * np.random.default_rng(0).standard_normal(st.n_params)
    J, J0 = pr.jacobian(p), pr.jacobian(p, covariance_term=False)
    h = 1e-6
    Jn = np.column_stack([(pr.residual(p + h * e) - pr.residual(p - h * e)) / (2 * h) for e in np.eye(st.n_params)])
    assert np.linalg.norm(J - Jn) < 1e-6 * np.linalg.norm(Jn)
    assert np.linalg.norm(J0 - Jn) > 0.05 * np.linalg.norm(Jn)
    np.testing.assert_allclose(pr.cost(p), 0.5 * pr.residual(p) @ pr.residual(p))


def test_disturbance_leakage_is_inside_the_covariance(data_a):
    """The non-periodic force disturbance leaks into every period's spectrum; the leakage terms
    of consecutive periods telescope, so the period-to-period spread covers what is left in the
    period mean: at the true model the SML cost is at or below its expectation (consistent),
    and no band is above it by more than its sampling spread."""
    ds, out = data_a
    st = ModalStructure.from_model(paper_model(), dt=1 / ds.fs)
    pr = SMLProblem(st, out.frf)
    check = sml_check(pr, st.p0, n_params=0)
    assert check.consistent and 0.85 < check.cost_per_dof < 1.02, check.summary()
    assert not check.flagged, check.flagged
    r = pr.residual(st.p0).reshape(pr.n_lines, -1)
    per_line = 0.5 * np.sum(r**2, axis=1) / (pr.n_exp * pr.l * pr.nu / (pr.nu - pr.l))
    for lo, hi in ((0, 20), (20, 100), (100, 1000), (1000, 4000)):
        sel = (pr.f_hz >= lo) & (pr.f_hz < hi)
        assert np.mean(per_line[sel]) < 1.15, (lo, hi, np.mean(per_line[sel]))


# -- accuracy on the realistic data ---------------------------------------------------------------
@pytest.mark.parametrize("which", ["a", "b"])
def test_sml_meets_the_targets_on_realistic_data(which, data_a, data_b):
    ds, out = {"a": data_a, "b": data_b}[which]
    res, check, caught = _sml(out)
    assert res.converged and res.report.step == "sml", res.report
    m = R.measure(res.model, modal_std_arrays(res), ds.fs)
    assert not _meets_targets(m), _meets_targets(m)
    # honest standard deviations on this realization
    z = np.concatenate([m["b_diag_z"], m["f_z"], m["zeta_z"]])
    assert np.all(np.abs(z) < 4), z
    # the self-check accepts the model and warns about nothing
    assert check.consistent and 0.8 < check.cost_per_dof < 1.2 and not check.flagged, check
    assert not caught, [str(w.message) for w in caught]


def test_output_error_refinement_is_confidently_wrong_on_b(data_b):
    """The inverse-variance output-error refinement (var at G_hat) on dataset (b): biased rigid b,
    and errors of many reported standard deviations -- what the SML fit removes."""
    ds, out = data_b
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        res = fit_to_frf(out.result.history[0], out.frf)
    m = R.measure(res.model, modal_std_arrays(res), ds.fs)
    assert m["b_worst"] > B_WORST and np.max(np.abs(m["b_diag_z"])) > 10, m
    # ... and the self-check says so, naming the low band
    with pytest.warns(FitWarning, match=r"normalised residuals too large .*NOT consistent.*outputs"):
        check = check_fit(res, out.frf, warn=True)
    assert not check.consistent and check.p_value < 1e-6
    assert any(d["band_hz"][1] <= 100 for d in check.flagged), check.flagged


# -- the self-check ----------------------------------------------------------------------------
def _hidden(effect):
    """SML fit of the paper's structure (which lacks ``effect``) to dataset (a) with ``effect``."""
    ds = R.dataset("a", 1, effect)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", FitWarning)
        check = fit_sml(paper_model(), estimate_frf(ds), settings=SMLSettings(max_iter=10, tol=1e-6)).check
    return check, [str(w.message) for w in caught if issubclass(w.category, FitWarning)]


def test_self_check_rejects_a_hidden_actuator_lowpass():
    from workbench.effects import ActuatorLowpass

    check, msgs = _hidden(ActuatorLowpass(3000.0))
    assert not check.consistent and check.p_value < 1e-6 and check.cost_per_dof > 1.5, check.summary()
    assert check.flagged, check
    assert any("normalised residuals too large" in s and " Hz" in s and "outputs" in s for s in msgs), msgs
    assert check.as_dict()["consistent"] is False


def test_self_check_rejects_a_hidden_extra_mode():
    from workbench.effects import ExtraMode

    mode = ExtraMode(1600.0, 0.01, b=[2e4, -1e4, 3e4, 5e4, -2e4, 1e4], c_q=[0.05, -0.1, 0.3, 0.2, -0.4, 0.1])
    check, msgs = _hidden(mode)
    assert not check.consistent and check.p_value < 1e-6, check.summary()
    bands = {tuple(d["band_hz"]) for d in check.flagged}
    assert any(lo <= 1600.0 <= hi for lo, hi in bands), bands
    assert any(re.search(r"\d+-\d+ Hz: \d+ elements on outputs", s) for s in msgs), msgs


# -- no regression on the project's default experiment ---------------------------------------
def test_default_experiment_keeps_its_accuracy():
    """The default experiment (10 kHz, 1 Hz random-odd, 30 Hz loop, 1 % noise): as accurate as
    the output-error refinement's acceptance test (f 1e-4, zeta 2 %, rigid b 1 %), and consistent."""
    from workbench.experiment import run_experiment

    ds = run_experiment(rng=0)
    out = _pipeline(ds)
    res, check, caught = _sml(out)
    m = R.measure(res.model, modal_std_arrays(res), ds.fs)
    assert res.converged and check.consistent, check.summary()
    assert np.all(np.abs(m["f_err"]) < 1e-4) and np.all(np.abs(m["zeta_err"]) < 0.02) and m["b_worst"] < 0.01, m
    ref = R.measure(out.result.model, None, ds.fs)
    assert m["b_worst"] < 2 * ref["b_worst"] + 1e-3 and m["frf_20_3k"] < 2 * ref["frf_20_3k"] + 1e-3, (m, ref)


# -- input checks --------------------------------------------------------------------------------
def test_sml_needs_the_period_means_and_covariance(data_a):
    ds, out = data_a
    bare = dataclasses.replace(out.frf, Y_lines=None, U_lines=None, noise_cov=None, noise_dof=0)
    with pytest.raises(FitError, match="frf"):
        fit_sml(paper_model(), bare)
    few = dataclasses.replace(out.frf, noise_dof=7)
    with pytest.raises(FitError, match="noise_dof"):
        fit_sml(paper_model(), few)
    with pytest.raises(FitError, match="start"):
        fit_sml("model", out.frf)
    for bad in (dict(alpha=1.5), dict(max_iter=0), dict(band_hz=(10.0, 1.0))):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            SMLSettings(**bad)
    with pytest.raises(ConfigError, match="alpha"):
        sml_check(SMLProblem(ModalStructure.from_model(paper_model(), dt=1 / ds.fs), out.frf), np.zeros(74), alpha=0)


# -- honest standard deviations over realizations ---------------------------------------------
def _conditions(kind: str, seed: int = 100) -> dict:
    """The conditions of a realistic dataset with :data:`realistic.SHORT_PERIODS`: measurement
    noise over the output's rms, per-period SNR of y and of u below 20 Hz, excitation levels."""
    period = R.SHORT_PERIODS[kind]
    noisy = R.dataset(kind, seed, period=period)
    clean = R.dataset(kind, seed, period=period, noise=0.0, disturbance=0.0)
    meas = R.dataset(kind, seed, period=period, disturbance=0.0)
    steady = slice(period, None)
    y0 = clean.y[:, steady]
    noise = np.std(meas.y[:, steady] - y0, axis=(0, 1)) / np.sqrt(np.mean(noisy.y[:, steady] ** 2, axis=(0, 1)))
    frf, frf0 = estimate_frf(noisy), estimate_frf(clean)
    low = frf.f_hz < 20
    snr_y = np.mean(np.abs(frf0.Y_lines) ** 2, axis=2) / frf.noise_y          # per period, (n, l)
    R1 = np.abs(np.fft.rfft(noisy.r[0, :period], axis=0)).max(axis=1)
    f_r = np.arange(R1.size) * noisy.fs / period
    on = R1 > 1e-8 * R1.max()
    level = [np.median(R1[on & (f_r >= lo) & (f_r < hi)]) for lo, hi in ((0, 100), (100, 1000), (1000, 4000))]
    return dict(fs=noisy.fs, spacing=noisy.fs / period, noise=noise, low_lines=frf.f_hz[low],
                snr_y_low=np.median(snr_y[low]), u_snr_low=np.max(frf.u_snr[low]), level=level,
                detection=noisy.metadata["n_detection_lines"], loop=noisy.metadata["config"]["bandwidth_hz"],
                grid=noisy.metadata["config"]["grid"])


@pytest.mark.parametrize("kind", ["a", "b"])
def test_short_realistic_datasets_keep_the_conditions(kind):
    """The shorter periods of the statistics below keep the conditions: fs, loop and grid of the
    dataset; measurement noise 8-10 % of the output rms; per-period SNR of y about 1 and of u
    far below 1 under 20 Hz; the excitation rising with frequency."""
    c = _conditions(kind)
    assert c["fs"] == R.CONFIGS[kind]["fs"] and c["spacing"] == {"a": 4.0, "b": 8.0}[kind], c
    assert c["loop"] == R.CONFIGS[kind]["bandwidth_hz"] and c["grid"] == R.CONFIGS[kind]["grid"], c
    assert np.all((c["noise"] > 0.075) & (c["noise"] < 0.1)), c["noise"]
    assert c["low_lines"].size >= 1 and 0.3 < c["snr_y_low"] < 3, c
    assert c["u_snr_low"] < 1, c
    assert c["level"][0] < 0.1 * c["level"][1] < 0.01 * c["level"][2], c["level"]
    assert (c["detection"] > 0) == (kind == "a"), c


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["a", "b"])
def test_standard_deviations_are_honest_over_10_seeds(kind):
    """Over 10 noise realizations of each dataset condition (full band; periods of
    ``realistic.SHORT_PERIODS``, the conditions checked above), fitted the way ``fit_dataset``
    does it (ORT estimate, modal conversion, fit to the estimate, SML), the normalised errors
    ``z = (estimate - truth) / sigma`` of f and zeta of each flexible mode and of the six diagonal
    entries of rigid b (100 values) behave as standard normal ones:

    * within 2 sigma: at least 88 % of them (95.4 % expected; 88 % is 3.6 binomial standard
      deviations below) and at least 7 of 10 for every parameter;
    * within 1 sigma: at most 85 % (68.3 % expected, 3.6 standard deviations above): sigmas
      inflated by half or more fail here, which a hit rate alone never catches;
    * none beyond 4 sigma (probability 0.6 % for any of the 100).
    """
    zs = []
    for seed in range(100, 110):
        ds = R.dataset(kind, seed, period=R.SHORT_PERIODS[kind])
        res = _pipeline(ds).result
        assert res.report.step == "sml" and res.converged, res.report
        m = R.measure(res.model, modal_std_arrays(res), ds.fs)
        zs.append(np.concatenate([m["f_z"], m["zeta_z"], m["b_diag_z"]]))
    zs = np.abs(np.array(zs))
    assert np.mean(zs < 2) >= 0.88 and np.all(np.sum(zs < 2, axis=0) >= 7), np.round(zs, 2)
    assert np.mean(zs < 1) <= 0.85, np.round(zs, 2)
    assert np.max(zs) < 4, np.round(np.max(zs, axis=0), 2)


# -- the command line ----------------------------------------------------------------------------
def test_cli_reports_the_self_check(data_b, tmp_path, capsys):
    """``workbench fit`` on dataset (b): the output-error refinement is reported inconsistent
    (JSON fields and a warning naming outputs and bands); ``--refine sml`` is consistent."""
    import json

    from workbench.cli import main
    from workbench.data import save_dataset

    ds, _ = data_b
    save_dataset(tmp_path / "b.npz", ds)
    assert main(["fit", str(tmp_path / "b.npz"), "--out", str(tmp_path / "frf.npz"), "--json", "--quiet",
                 "--refine", "frf"]) == 0
    cap = capsys.readouterr()
    js = json.loads(cap.out)
    assert js["consistent"] is False and js["p_value"] < 1e-6 and js["cost_per_dof"] > 1.2, js["self_check"]
    assert js["low_snr_bands_hz"] and js["low_snr_bands_hz"][0][0] == 2.0
    assert "normalised residuals too large" in cap.err and "outputs" in cap.err and " Hz: " in cap.err
    assert main(["fit", str(tmp_path / "b.npz"), "--out", str(tmp_path / "sml.npz"), "--refine", "sml", "--quiet"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("fit converged; self-check consistent (cost/dof ") and "normalised residual" in line, line


def test_fit_modal_and_fit_dataset_refine_by_sml_on_request(data_a):
    from workbench.fit import fit_modal

    ds, out = data_a
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        res = fit_modal(out.identified, out.frf, start=out.start, refine=fit_sml)
        again = fit_dataset(ds, identified=out.identified, refine="sml").result
    assert [r.step for r in res.reports] == ["subspace", "sml"] and res.check.consistent
    assert res.report.chi2_per_dof == res.check.cost_per_dof
    np.testing.assert_allclose(again.p, res.p, rtol=1e-6, atol=1e-9)
    with pytest.raises(ConfigError, match="refine"):
        fit_modal(out.identified, out.frf, start=out.start, refine="sml")
    with pytest.raises(ConfigError, match="refine"):
        fit_dataset(ds, identified=out.identified, refine="ml")
