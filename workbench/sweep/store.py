"""The results store: one SQLite file, one row per scenario.

Table ``results``:

============== ======= ======================================================================
column         type    content
============== ======= ======================================================================
scenario_id    TEXT    the scenario's stable id (primary key, :func:`~workbench.sweep.spec.scenario_id`)
params         TEXT    the resolved parameters, JSON
status         TEXT    ``ok`` or ``failed``
metrics        TEXT    the metrics, JSON (``null`` when failed; :mod:`workbench.sweep.run`)
error          TEXT    the error's type and message (``NULL`` when ok)
seconds        REAL    wall time of the scenario in its worker
finished_at    TEXT    when the row was written, ISO 8601 UTC
============== ======= ======================================================================

The database runs in WAL mode and every finished scenario is one transaction, so a sweep
killed at any moment loses at most the scenarios still in flight; readers (``--report``, a
second shell) never block the writer.

Examples
--------
>>> import os, tempfile
>>> with ResultStore(os.path.join(tempfile.mkdtemp(), "r.sqlite")) as store:
...     store.put("abc123def456", {"payload": 1.0}, {"status": "ok", "metrics": {"S_peak_db": 5.1},
...               "error": None, "seconds": 2.5})
...     [(r.scenario_id, r.status, r.metrics["S_peak_db"]) for r in store.rows()]
[('abc123def456', 'ok', 5.1)]
"""

from __future__ import annotations

import datetime
import json
import os
import sqlite3
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from .spec import ScenarioError

__all__ = ["ResultStore", "Row", "COLUMNS"]

COLUMNS = ("scenario_id", "params", "status", "metrics", "error", "seconds", "finished_at")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS results (
    scenario_id TEXT PRIMARY KEY,
    params TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    metrics TEXT,
    error TEXT,
    seconds REAL,
    finished_at TEXT NOT NULL
)
"""


@dataclass(frozen=True)
class Row:
    """One stored scenario (JSON columns parsed)."""

    scenario_id: str
    params: dict
    status: str
    metrics: dict | None
    error: str | None
    seconds: float | None
    finished_at: str


class ResultStore:
    """The SQLite results store of a sweep (see the module docstring).

    Parameters
    ----------
    path : path
        The database file (created with its folder when missing).
    readonly : bool
        Open an existing store without creating anything (``--report``); a missing file is an error.
    """

    def __init__(self, path: str | os.PathLike, *, readonly: bool = False) -> None:
        self.path = Path(path)
        if readonly:
            if not self.path.is_file():
                raise ScenarioError(f"--store: expected a results store, no such file {str(self.path)!r} "
                                    "(run the sweep first)")
            self._db = sqlite3.connect(self.path, timeout=30.0)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.path, timeout=30.0)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            with self._db:
                self._db.execute(_SCHEMA)
        self._check_columns()

    def _check_columns(self) -> None:
        cols = tuple(r[1] for r in self._db.execute("PRAGMA table_info(results)"))
        if cols != COLUMNS:
            self._db.close()
            raise ScenarioError(f"--store: expected a table results with the columns {', '.join(COLUMNS)} in "
                                f"{str(self.path)!r}, got {', '.join(cols) or 'no such table'}")

    # -- writing -------------------------------------------------------------------------------
    def put(self, scenario_id: str, params: Mapping, result: Mapping) -> None:
        """Write one finished scenario (``result`` from :func:`~workbench.sweep.run.run_scenario`)
        in its own transaction, replacing an earlier row of the same id."""
        status = result["status"]
        if status not in ("ok", "failed"):
            raise ScenarioError(f"status: expected 'ok' or 'failed', got {status!r}")
        now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        metrics = result.get("metrics")
        with self._db:
            self._db.execute(
                "INSERT OR REPLACE INTO results (scenario_id, params, status, metrics, error, seconds, finished_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?)",
                (scenario_id, json.dumps(params, sort_keys=True), status,
                 None if metrics is None else json.dumps(metrics, sort_keys=True, allow_nan=False),
                 result.get("error"), result.get("seconds"), now))

    # -- reading -------------------------------------------------------------------------------
    def finished_ids(self, status: str | None = None) -> set[str]:
        """Ids of every stored scenario (``ok`` or ``failed``), or of those with ``status``."""
        if status is None:
            return {r[0] for r in self._db.execute("SELECT scenario_id FROM results")}
        return {r[0] for r in self._db.execute("SELECT scenario_id FROM results WHERE status = ?", (status,))}

    def rows(self, ids: Iterable[str] | None = None) -> list[Row]:
        """The stored rows (all, or those of ``ids`` in that order), parsed."""
        cur = self._db.execute(f"SELECT {', '.join(COLUMNS)} FROM results ORDER BY finished_at, scenario_id")
        rows = {r[0]: Row(r[0], json.loads(r[1]), r[2], None if r[3] is None else json.loads(r[3]), r[4], r[5], r[6])
                for r in cur}
        if ids is None:
            return list(rows.values())
        return [rows[i] for i in ids if i in rows]

    def count(self) -> int:
        return int(self._db.execute("SELECT COUNT(*) FROM results").fetchone()[0])

    # -- lifetime ------------------------------------------------------------------------------
    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> ResultStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
