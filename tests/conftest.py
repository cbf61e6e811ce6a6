"""Shared test fixtures.

The default closed-loop experiment (``run_experiment(rng=0)``) and the model fitted to it
(the ``workbench fit`` pipeline) are made once per test run: once per process, and, under
pytest-xdist, once for all workers (the first worker to need the fit writes it to the run's
shared temporary directory, under a file lock; the others read that model file).
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest


@contextlib.contextmanager
def no_unexpected_warnings(*expected: type[Warning]) -> Iterator[list[warnings.WarningMessage]]:
    """Record every warning inside the block and fail on any that is not one of ``expected``
    (the recorded list is returned for further checks)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught
    unexpected = [w for w in caught if not issubclass(w.category, expected or ())]
    assert not unexpected, "unexpected warnings:\n" + "\n".join(
        f"  {w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})" for w in unexpected)


#: The test files by their cost, the dearest first (the gap statistics, the demo, the fits;
#: update it from ``pytest --durations=0`` when a file's cost changes). ``make test`` hands whole
#: files to its workers in this order (``--dist loadfile --no-loadscope-reorder``; xdist's own
#: order is by the number of tests, which starts the 98 quick tests of test_data.py first and a
#: four-test gap file last): the long files start first and the short ones fill the gaps, so the
#: run ends at about the total over the workers. Files not listed and the doctests run after them.
COST_ORDER: tuple[str, ...] = (
    "test_gap_linear.py", "test_gap_mixed.py", "test_gap.py", "test_demo_regression.py", "test_fit.py",
    "test_sml.py", "test_identify.py", "test_own_data.py", "test_validate.py", "test_sweep.py", "test_mpc.py",
    "test_designs.py", "test_analysis.py", "test_identify_real.py", "test_identify_full_multisine.py",
    "test_frontdoor.py", "test_interop.py", "test_frf_snr.py", "test_stage.py", "test_controllers.py",
    "test_cli.py", "test_bench_fit.py", "test_experiment.py", "test_frf.py", "test_modal.py",
)


def pytest_collection_modifyitems(config, items) -> None:
    rank = {name: i for i, name in enumerate(COST_ORDER)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))   # a stable sort: the order within a file stays


def _shared_dir(tmp_path_factory, worker_id: str) -> Path:
    """A directory of this test run that every xdist worker sees (the run's own under xdist,
    this process's otherwise: never one left by an earlier run)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if worker_id != "master" else base


@pytest.fixture(scope="session")
def worker_id(request) -> str:
    """The xdist worker's id, ``"master"`` without xdist (as pytest-xdist's own fixture)."""
    return getattr(request.config, "workerinput", {}).get("workerid", "master")


@pytest.fixture(scope="session")
def default_fit(tmp_path_factory, worker_id) -> tuple:
    """``(model, path)``: the modal model fitted by ``fit_dataset(run_experiment(rng=0))`` and its
    model file. The fit must converge without a warning."""
    from filelock import FileLock

    from workbench.experiment import run_experiment
    from workbench.fit import fit_dataset, load_fitted_model, save_fitted_model

    path = _shared_dir(tmp_path_factory, worker_id) / "default_fit.npz"
    with FileLock(str(path) + ".lock"):
        if not path.is_file():
            with no_unexpected_warnings():
                res = fit_dataset(run_experiment(rng=0)).result
            assert res.converged, [r.status for r in res.reports]
            save_fitted_model(path, res)
    return load_fitted_model(path), path


@pytest.fixture
def robot_arm_csv() -> Path:
    """The DaISy robot-arm CSV (``../shared/data`` beside the project root, or
    ``$WORKBENCH_ROBOT_ARM_CSV``); the test is skipped, saying where it looked, if it is absent."""
    from bench.datasets import ROBOT_ARM_ENV, robot_arm_csv

    path = robot_arm_csv()
    if not path.is_file():
        pytest.skip(f"DaISy robot-arm data not present at {path} (set {ROBOT_ARM_ENV} to its path)")
    return path
