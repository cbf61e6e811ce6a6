"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def robot_arm_csv() -> Path:
    """The DaISy robot-arm CSV (``../shared/data`` beside the project root, or
    ``$WORKBENCH_ROBOT_ARM_CSV``); the test is skipped, saying where it looked, if it is absent."""
    from bench.datasets import ROBOT_ARM_ENV, robot_arm_csv

    path = robot_arm_csv()
    if not path.is_file():
        pytest.skip(f"DaISy robot-arm data not present at {path} (set {ROBOT_ARM_ENV} to its path)")
    return path
