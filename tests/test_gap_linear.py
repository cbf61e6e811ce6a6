"""The gap workflow names hidden linear effects and shrinks the FRF gap to the true plant.

Cases from :mod:`gap_cases`: each linear effect of the library hidden in the project's stage,
its parameters drawn at random over ranges where it matters but does not dominate, one draw
per effect, alternately on 8 kHz random-odd and 12 kHz full multisine data (other loops and
rates than the defaults), at the noise conditions of the consistent fit. Each case is a check
of its own: the hidden effect is named first and alone; the FRF gap to the truth (1 Hz-3 kHz)
shrinks by >= 80 % in the median and by more than 30 % in every case.

The rates (named right in >= 95 % of the cases, median shrink >= 80 %) are statistics, and seven
cases cannot show them: ``python tests/gap_confusion.py N`` runs N fresh seeds of every case and
prints the confusion matrix (docs/gap.md gives its numbers with their intervals).
"""

from __future__ import annotations

import gap_cases as C
import numpy as np
import pytest
from gap_confusion import correct, run_case, table

#: the workflow on seven generated datasets (make test runs it, make quick does not)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def rows():
    # seed i % 2: condition "a" (8 kHz random-odd) for even i, "b" (12 kHz full multisine) for odd i
    return [run_case((e,), i % 2) for i, e in enumerate(C.LINEAR)]


def test_each_linear_effect_is_named_first(rows):
    wrong = [(r["hidden"], r["kind"], r["named"]) for r in rows if not correct(r)]
    assert not wrong, f"wrong: {wrong}\n{table(rows)}"


def test_no_effect_named_beyond_the_hidden_one(rows):
    extra = [(r["hidden"], r["kind"], r["named"]) for r in rows if len(r["named"]) > 1]
    assert not extra, extra


def test_the_frf_gap_to_the_truth_shrinks(rows):
    """By >= 80 % in the median, and by more than 30 % in every case: a parasitic stiffness changes
    the response only below about 30 Hz, where the 20 Hz disturbance leaves the lines with an SNR
    near 1, so its fit (not its name) is loose and its shrink ranges 0.23-0.96 over seeds."""
    shrink = [r["shrink"] for r in rows]
    assert np.median(shrink) >= 0.8, table(rows)
    assert min(shrink) > 0.3, [(r["hidden"], r["kind"], round(r["shrink"], 3)) for r in rows]
