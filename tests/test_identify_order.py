"""The automatic order chosen by what predicts, on short records made without the package's code.

A fast subset of ``tests/eval_order_selection.py`` (50 SISO and 50 2 x 2 draws there) with seeds
the evaluation does not use: random lightly damped structures (``tests/order_cases.py``,
``scipy.signal.dlsim``), identified on the first half of the record, simulated on the second.
"""

from __future__ import annotations

import json

import numpy as np
import order_cases
import pytest

from workbench.data import Dataset, save_dataset
from workbench.identify import identify_ort, simulation_vaf
from workbench.identify._order import balanced_truncations, error_tolerance, paired_error_se
from workbench.models import StateSpaceModel

#: Seeds of this test (the evaluation uses 100000 + k and 200000 + k, k < 50).
SEEDS = [(1, 910_000 + k) for k in range(4)] + [(2, 920_000 + k) for k in range(4)]


def _first_half(rec):
    h = rec.u.shape[0] // 2
    return Dataset(fs=1.0, r=rec.u[:h], u=rec.u[:h], y=rec.y[:h], r_entry="input"), h


@pytest.fixture(scope="module")
def draws():
    rows = []
    for n_io, seed in SEEDS:
        rec = order_cases.draw(seed, n_in=n_io, n_out=n_io)
        data, h = _first_half(rec)
        auto = identify_ort(data)
        true = identify_ort(data, rec.order)
        rows.append({"rec": rec, "auto": auto,
                     "vaf": float(np.mean(simulation_vaf(auto.model, rec.u[None, h:], rec.y[None, h:]))),
                     "vaf_true": float(np.mean(simulation_vaf(true.model, rec.u[None, h:], rec.y[None, h:])))})
    return rows


def test_automatic_order_near_the_true_one_and_predicts_as_well(draws):
    near = [abs(r["auto"].order - r["rec"].order) <= 2 for r in draws]
    close = [r["vaf"] >= r["vaf_true"] - 1.0 for r in draws]
    # the evaluation measured 92-100 % for both on fresh seeds; 7 of 8 is what a 90 % rate gives in 81 % of
    # samples
    assert sum(near) >= 7, [(r["auto"].order, r["rec"].order) for r in draws]
    assert sum(close) >= 7, [(round(r["vaf"], 2), round(r["vaf_true"], 2)) for r in draws]


def test_never_an_unstable_model_of_a_stable_plant(draws):
    for r in draws:
        assert np.max(np.abs(r["auto"].model.poles())) < 1.0


def test_the_choice_and_its_evidence_are_in_the_notes(draws):
    for r in draws:
        sel = r["auto"].diagnostics["order_selection"]
        assert sel["criterion"] == "validation" and sel["order"] == r["auto"].order_auto
        assert len(sel["orders"]) == len(sel["values"]) and r["auto"].order_auto in sel["orders"]
        # the chosen size's held-out VAF: of the direct estimate or of the best estimate's truncation
        if sel["route"] == "truncation":
            assert sel["estimated_order"] > sel["order"]
            chosen = sel["reduced_values"][sel["order"] - 1]
        else:
            chosen = sel["values"][sel["orders"].index(sel["order"])]
        best = max(v for v in sel["values"] + sel["reduced_values"] if v is not None)
        assert chosen is not None and chosen <= best + 1e-12
        assert len(sel["reduced_values"]) == sel["best_order"]
        assert any(note.startswith("order: ") and "validation" in note for note in r["auto"].notes)


def test_cli_json_carries_the_order_selection(tmp_path, capsys):
    from workbench.cli import main

    rec = order_cases.draw(930_000, n_in=1, n_out=1, n_samples=400)
    path = save_dataset(tmp_path / "short.npz", Dataset(fs=1.0, r=rec.u, u=rec.u, y=rec.y, r_entry="input"))
    assert main(["identify", str(path), "--out", str(tmp_path / "m.npz"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    sel = out["order_selection"]
    assert sel["criterion"] == "validation" and sel["order"] == out["order_auto"]
    assert all(v is None or np.isfinite(v) for v in sel["values"])


def test_error_tolerance_grows_for_a_narrow_band_residual():
    rng = np.random.default_rng(3)
    white = rng.standard_normal((1, 2000, 1))
    t = np.arange(2000)
    narrow = (np.sin(0.05 * t) * (1 + 0.1 * rng.standard_normal(2000)))[None, :, None]
    tw, tn = error_tolerance(white), error_tolerance(narrow)
    assert tw == pytest.approx(2 * np.sqrt(2 / 2000), rel=0.3)  # white: two standard errors of a mean square
    assert tn > 3 * tw


def test_balanced_truncation_within_its_error_bound():
    """A random stable discrete system of 10 states: the truncation to k states differs from it by
    at most twice the sum of the discarded Hankel singular values at every frequency (the bound
    of balanced truncation), the Hankel singular values are those of the Gramians
    (``sqrt(eig(P Q))``, by scipy), and the full-order balanced realization is the system."""
    import scipy.linalg

    rng = np.random.default_rng(5)
    n = 10
    z = rng.uniform(0.3, 0.97, n // 2) * np.exp(1j * rng.uniform(0.1, 3.0, n // 2))
    A = scipy.linalg.block_diag(*[np.array([[p.real, p.imag], [-p.imag, p.real]]) for p in z])
    T = rng.standard_normal((n, n))
    sys = StateSpaceModel(np.linalg.solve(T, A @ T), rng.standard_normal((n, 2)), rng.standard_normal((2, n)),
                          np.zeros((2, 2)), 1.0)
    tr, hsv = balanced_truncations(sys, range(1, n + 1))
    P = scipy.linalg.solve_discrete_lyapunov(sys.A, sys.B @ sys.B.T)
    Q = scipy.linalg.solve_discrete_lyapunov(sys.A.T, sys.C.T @ sys.C)
    np.testing.assert_allclose(hsv, np.sort(np.sqrt(np.linalg.eigvals(P @ Q).real))[::-1], rtol=1e-6)
    f = np.linspace(0.0, 0.5, 400)
    G = sys.frequency_response(f)
    np.testing.assert_allclose(tr[n].frequency_response(f), G, atol=1e-9 * np.abs(G).max())
    for k in range(1, n):
        err = np.max(np.linalg.norm(tr[k].frequency_response(f) - G, ord=2, axis=(1, 2)))
        assert err <= 2 * hsv[k:].sum() * (1 + 1e-9), (k, err, 2 * hsv[k:].sum())
    assert balanced_truncations(StateSpaceModel([[1.01]], [[1.0]], [[1.0]], [[0.0]], 1.0), [1]) is None


def test_paired_standard_error_cancels_the_common_residual():
    """Two models' residuals sharing a narrow-band component (what neither explains) and differing
    by white noise of known power: the paired standard error is that of the white difference (its
    variance known; the lag-window estimate of one record is noisy, so its square is averaged over
    20 records), far below the standard error of either error alone."""
    rng = np.random.default_rng(11)
    N, s = 2000, 0.05
    t = np.arange(N)
    var, ratio = [], []
    for _ in range(20):
        y = rng.standard_normal((1, N, 1))
        common = (2.0 * np.sin(0.05 * t) * (1 + 0.1 * rng.standard_normal(N)))[None, :, None]
        a, b = s * rng.standard_normal((1, N, 1)), s * rng.standard_normal((1, N, 1))
        se = paired_error_se([common + a], [common + b], [y])
        P = float(np.mean((y - y.mean()) ** 2))
        # d = ((c + a)^2 - (c + b)^2) / P = (2 c (a - b) + a^2 - b^2) / P: variance (8 c^2 s^2 + 4 s^4) / P^2
        var.append(se**2 / ((8 * float(np.mean(common**2)) * s**2 + 4 * s**4) / N / P**2))
        ratio.append(se / (error_tolerance(common + a) / 2 * float(np.mean((common + a) ** 2)) / P))
    assert np.mean(var) == pytest.approx(1.0, abs=0.25)
    assert max(ratio) < 0.1
