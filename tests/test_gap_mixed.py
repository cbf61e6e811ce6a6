"""The gap workflow on nonlinear, none and two-effect cases.

* friction, force ripple (8 kHz random-odd data: detection lines) and quantization (both
  conditions): named first in >= 95 % of the cases;
* ``none`` (the stage exactly as the nominal model): ``none`` named, false alarms <= 5 %;
* two hidden effects: both named in >= 80 % of the cases (found one after the other).
"""

from __future__ import annotations

import gap_cases as C
import numpy as np
import pytest
from gap_confusion import correct, run_case, table

from workbench import effects as fx

#: confusion rates over many generated cases: a statistical check (make test runs it, make quick does not)
pytestmark = pytest.mark.slow

PAIRS = (("time_delay", "mode_shift"), ("gain_error", "extra_mode"), ("sensor_crosstalk", "actuator_lag"))


@pytest.fixture(scope="module")
def rows():
    out = [run_case((e,), s) for e in C.NONLINEAR for s in (0, 1)]
    out += [run_case((), s) for s in range(4)]
    out += [run_case(p, s) for s, p in enumerate(PAIRS)]
    return out


def test_nonlinear_effects_are_named(rows):
    nl = [r for r in rows if len(r["hidden"]) == 1]
    assert np.mean([correct(r) for r in nl]) >= 0.95, table(nl)


def test_friction_level_fitted_by_simulation(rows):
    """The friction level comes back within 10 % (the velocity scale is below what the data resolve)."""
    fr = [r for r in rows if r["hidden"] == ("friction",) and r["first"] == "friction"]
    assert fr
    for r in fr:
        true = fx.parse_effect(r["truth"][0]).force
        got = fx.parse_effect(r["params"][0]).force
        assert abs(got - true) < 0.1 * true, (r["truth"], r["params"])


def test_no_false_alarm_when_nothing_is_hidden(rows):
    none = [r for r in rows if not r["hidden"]]
    alarms = [(r["seed"], r["named"]) for r in none if not correct(r)]
    assert len(alarms) / len(none) <= 0.05, alarms


def test_two_effects_both_named(rows):
    two = [r for r in rows if len(r["hidden"]) == 2]
    assert np.mean([correct(r) for r in two]) >= 0.8, [(r["hidden"], r["named"]) for r in two]
    assert all(len(r["named"]) == 2 for r in two), [(r["hidden"], r["named"]) for r in two]   # no third
