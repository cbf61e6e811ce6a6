"""The gap workflow on nonlinear, none and two-effect cases, one generated dataset each.

* friction and force ripple (8 kHz random-odd data: detection lines) and quantization (12 kHz
  full multisine): named first;
* ``none`` (the stage exactly as the nominal model), in both conditions: ``none`` named;
* two hidden effects: both named, and no third (found one after the other).

The rates over many draws are in ``python tests/gap_confusion.py N`` (see docs/gap.md).
"""

from __future__ import annotations

import pytest
from gap_confusion import correct, run_case, table

from workbench import effects as fx

#: the workflow on eight generated datasets (make test runs it, make quick does not)
pytestmark = pytest.mark.slow

PAIRS = (("time_delay", "mode_shift"), ("gain_error", "extra_mode"), ("sensor_crosstalk", "actuator_lag"))


@pytest.fixture(scope="module")
def rows():
    out = [run_case(("friction",), 0), run_case(("force_ripple",), 0), run_case(("quantization",), 1)]
    out += [run_case((), s) for s in (0, 1)]
    out += [run_case(p, s) for s, p in enumerate(PAIRS)]
    return out


def test_nonlinear_effects_are_named(rows):
    nl = [r for r in rows if len(r["hidden"]) == 1]
    assert all(correct(r) for r in nl), table(nl)


def test_friction_level_fitted_by_simulation(rows):
    """The friction level comes back within 10 % (the velocity scale is below what the data resolve)."""
    fr = [r for r in rows if r["hidden"] == ("friction",)]
    assert [r["first"] for r in fr] == ["friction"], [(r["hidden"], r["named"]) for r in fr]
    true = fx.parse_effect(fr[0]["truth"][0]).force
    got = fx.parse_effect(fr[0]["params"][0]).force
    assert abs(got - true) < 0.1 * true, (fr[0]["truth"], fr[0]["params"])


def test_no_false_alarm_when_nothing_is_hidden(rows):
    alarms = [(r["kind"], r["named"]) for r in rows if not r["hidden"] and not correct(r)]
    assert not alarms, alarms


def test_two_effects_both_named(rows):
    two = [r for r in rows if len(r["hidden"]) == 2]
    assert all(correct(r) for r in two), [(r["hidden"], r["named"]) for r in two]
    assert all(len(r["named"]) == 2 for r in two), [(r["hidden"], r["named"]) for r in two]   # no third
