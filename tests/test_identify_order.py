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
from workbench.identify._order import error_tolerance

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
    # the evaluation measured 86-96 % for both; 7 of 8 is what a 90 % rate gives in 81 % of samples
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
        chosen = sel["values"][sel["orders"].index(sel["order"])]
        best = max(v for v in sel["values"] if v is not None)
        assert chosen is not None and chosen <= best + 1e-12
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
