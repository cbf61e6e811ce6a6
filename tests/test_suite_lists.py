"""The lists ``tests/conftest.py`` steers the suite with name only what exists (a renamed test or
file would silently leave the list)."""

from __future__ import annotations

import re
from pathlib import Path

import conftest

HERE = Path(__file__).parent


def _defined(file: str) -> set[str]:
    return set(re.findall(r"^def (\w+)\(", (HERE / file).read_text(), flags=re.M))


def test_cost_order_names_test_files():
    assert [f for f in conftest.COST_ORDER if not (HERE / f).is_file()] == []


def test_slow_lists_name_existing_tests_and_fixtures():
    for table in (conftest.SLOW_TESTS, conftest.SLOW_FIXTURES):
        missing = [(f, n) for f, names in table.items() for n in names if n not in _defined(f)]
        assert missing == [], missing
