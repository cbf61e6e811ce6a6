"""Scenario sweeps: many scenarios, each the whole pipeline, into a resumable results store.

Layer 15 (with the demo pipeline it generalizes; below the command line). A scenario file
(``scenarios/*.toml``, ``docs/scenarios.md``) is checked against the pydantic models of
:mod:`~workbench.sweep.schema` (``docs/scenario-schema.md`` is generated from them) and
expanded by :mod:`~workbench.sweep.spec`; :mod:`~workbench.sweep.stages` builds a scenario's
stages, experiment settings and design; each scenario runs experiment -> fit -> design -> validation on
the true stage in :mod:`~workbench.sweep.run`; :mod:`~workbench.sweep.executor` runs them on a
local process pool or a Dask cluster into the SQLite store of :mod:`~workbench.sweep.store`;
:mod:`~workbench.sweep.summary` turns the store into a CSV, figures and a report section, and
checks regression targets (:func:`~workbench.sweep.summary.target_failures`)::

    from workbench.sweep import load_spec, run_sweep, write_summary
    spec = load_spec("scenarios/bandwidth_regression.toml")
    run_sweep(spec, "out/regression.sqlite", workers=2)
    write_summary(spec, "out/regression.sqlite", "out/regression")
"""

from __future__ import annotations

from .executor import SweepOutcome, run_sweep
from .run import run_scenario
from .spec import Scenario, ScenarioError, SweepSpec, load_spec, parse_spec, scenario_id
from .store import ResultStore, Row
from .summary import default_paths, summary_table, target_failures, write_summary

__all__ = ["Scenario", "ScenarioError", "SweepSpec", "load_spec", "parse_spec", "scenario_id", "run_scenario",
           "ResultStore", "Row", "SweepOutcome", "run_sweep", "summary_table", "target_failures", "write_summary",
           "default_paths"]
