"""The gap workflow names hidden linear effects and shrinks the FRF gap to the true plant.

Cases from :mod:`gap_cases`: each linear effect of the library hidden in the project's stage,
parameters drawn at random over ranges where it matters but does not dominate, two seeds,
alternately on 8 kHz random-odd and 12 kHz full multisine data (other loops and rates than the
defaults), at the noise conditions of the consistent fit. Targets: the right effect named first
in >= 95 % of the cases, the FRF gap to the truth (1 Hz-3 kHz) shrinking by >= 80 % (median),
under 60 s per dataset. ``python tests/gap_confusion.py N`` runs N seeds of every case.
"""

from __future__ import annotations

import gap_cases as C
import numpy as np
import pytest
from gap_confusion import correct, run_case, table

#: confusion rates over many generated cases: a statistical check (make test runs it, make quick does not)
pytestmark = pytest.mark.slow

SEEDS = (0, 1)


@pytest.fixture(scope="module")
def rows():
    return [run_case((e,), s) for e in C.LINEAR for s in SEEDS]


def test_linear_effects_are_named(rows):
    ok = [correct(r) for r in rows]
    wrong = [(r["hidden"], r["seed"], r["named"]) for r in rows if not correct(r)]
    assert np.mean(ok) >= 0.95, f"named right in {np.mean(ok):.0%} of {len(ok)}; wrong: {wrong}\n{table(rows)}"


def test_no_effect_named_beyond_the_hidden_one(rows):
    extra = [(r["hidden"], r["seed"], r["named"]) for r in rows if len(r["named"]) > 1]
    assert len(extra) <= 0.05 * len(rows), extra


def test_the_frf_gap_to_the_truth_shrinks(rows):
    shrink = [r["shrink"] for r in rows]
    assert np.median(shrink) >= 0.8, table(rows)
    assert min(shrink) > 0.3, [(r["hidden"], r["seed"], r["shrink"]) for r in rows]
