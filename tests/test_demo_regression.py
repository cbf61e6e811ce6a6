"""The demo's numbers are pinned: a change in structure must not change what the demo prints.

The pinned values (``tests/data/demo_numbers.json``) are the demo's own output at seed 0:
the identified and fitted modes with their standard deviations and the baseline's loop. The
pole placement is searched on the fitted model (its numbers move with the search), so it is
not pinned: it must meet, on the true stage, the specification it stored (the demo's own
verdicts, :func:`workbench.specification.check_targets`). Regenerate the pinned numbers only
for a change that is meant to alter the demo's results::

    python tests/test_demo_regression.py  # rewrites tests/data/demo_numbers.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

PINNED = Path(__file__).with_name("data") / "demo_numbers.json"
RTOL = 1e-6


def demo_numbers(state) -> dict[str, list[float]]:
    """The numbers the demo report prints, flattened to named lists of floats."""
    out: dict[str, list[float]] = {}
    ident = state.results["identify"]["identified"].model
    out["identified_poles_abs"] = sorted(np.abs(ident.poles()).tolist())
    fit = state.results["fit"]["result"]
    fl = fit.model.indices("flexible")
    out["fit_frequency_hz"] = fit.model.frequency_hz[fl].tolist()
    out["fit_damping"] = fit.model.zeta[fl].tolist()
    out["fit_frequency_hz_std"] = fit.frequency_hz_std[fl].tolist()
    out["fit_damping_std"] = fit.damping_ratio_std[fl].tolist()
    out["fit_rigid_b"] = fit.model.b[fit.model.indices("rigid")].ravel().tolist()
    control = state.results["control"]
    for name, design in control["designs"].items():
        metrics = design[2]
        key = name.replace(" ", "_")
        out[f"{key}_crossover_hz"] = [float(v) for v in metrics.crossover_hz]
        out[f"{key}_S_peak_db"] = [float(metrics.S_peak_db)]
        out[f"{key}_min_flexible_damping"] = [float(metrics.min_flexible_damping)]
        out[f"{key}_SG_peak_db"] = [float(v) for v in metrics.SG_peak_db]
    for scale, metrics in control["shifted"].items():
        out[f"shift_{scale}_S_peak_db"] = [float(metrics.S_peak_db)]
    out["baseline_edge_bandwidth_hz"] = [float(control["baseline_edge"].parameter)]
    for name, scan in control["scans"].items():
        out[f"{name.replace(' ', '_')}_scan_msd_ma"] = [float(scan.msd_max), float(scan.ma_max)]
    out["_verdicts"] = {name: [v.to_dict() for v in vs] for name, vs in control["stage_verdicts"].items()}
    return out


def run(out_dir) -> dict[str, list[float]]:
    from workbench.pipeline import run_demo

    return demo_numbers(run_demo(out_dir, rng=0, progress=False))


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    """The demo's output directory (run once for this module's tests) and its numbers."""
    from workbench.pipeline import run_demo

    out = tmp_path_factory.mktemp("demo")
    return out, demo_numbers(run_demo(out, rng=0, progress=False))


@pytest.fixture(scope="module")
def numbers(demo_dir):
    return {k: v for k, v in demo_dir[1].items() if not k.startswith("_")}


def test_demo_pole_placement_meets_its_specification_on_the_stage(demo_dir):
    """The default (searched) design, closed on the true stage: every target it stored is met
    (the crossover within its stored 5 % of what the design model predicted)."""
    verdicts = demo_dir[1]["_verdicts"]["pole placement"]
    assert {v["target"] for v in verdicts} >= {"crossover_hz", "s_max_db", "flexible_damping", "robustness"}
    assert [v for v in verdicts if v["met"] is False] == []


#: Numbers of the searched pole placement (checked against its specification, not pinned).
SEARCHED = ("pole_placement_", "shift_")


def test_demo_numbers_unchanged(numbers):
    pinned = {k: v for k, v in json.loads(PINNED.read_text()).items() if not k.startswith(SEARCHED)}
    numbers = {k: v for k, v in numbers.items() if not k.startswith(SEARCHED)}
    assert sorted(numbers) == sorted(pinned)
    for key, want in pinned.items():
        got = numbers[key]
        assert len(got) == len(want), key
        np.testing.assert_allclose(got, want, rtol=RTOL, atol=0, err_msg=key)


#: Table columns of the report that hold names, verdicts or free text (every other column is
#: a quantity and names its unit in brackets, ``[1]`` when it has none).
NOT_QUANTITIES = {"mode", "kind", "controller", "output", "setting", "quantity", "value", "target",
                  "target (linear equivalent on the stage)", "measured", "required", "met", "not met", "targets met",
                  "stable",
                  "within bounds", "controllable (paper / PBH)", "observable (paper / PBH)", "candidate",
                  "significant"}


def table_headers(markdown: str) -> list[str]:
    """Every column header of the Markdown tables in ``markdown``."""
    import re

    lines = markdown.splitlines()
    rule = re.compile(r"^\|(\s*:?-+:?\s*\|)+$")
    return [c.strip() for head, below in zip(lines, lines[1:]) if head.startswith("|") and rule.match(below)
            for c in head.strip().strip("|").split("|")]


def test_every_table_column_of_the_report_has_a_unit(demo_dir):
    heads = table_headers((demo_dir[0] / "index.md").read_text())
    assert {"norm b [output units / (input units s^2)]", "MSD [stage units]", "MA [stage units]",
            "complexity [1]"} <= set(heads)
    missing = sorted({h for h in heads if "[" not in h} - NOT_QUANTITIES)
    assert not missing, f"table columns without a unit: {missing}"


def test_the_demo_gap_step_names_the_hidden_lowpass(demo_dir):
    """The report's gap section: the hidden 1.5 kHz amplifier low-pass is named and its cut-off
    recovered (the summary line carries the fitted effect)."""
    import re

    text = (demo_dir[0] / "index.md").read_text()
    m = re.search(r"named `(\w+)` \(lowpass:cutoff_hz=([0-9.]+)\)", text)
    assert m and m.group(1) == "actuator_lag", text[:2000]
    assert abs(float(m.group(2)) - 1500.0) < 15.0


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        PINNED.write_text(json.dumps({k: v for k, v in run(tmp).items() if not k.startswith("_")}, indent=1) + "\n")
    print(f"wrote {PINNED}", file=sys.stderr)
