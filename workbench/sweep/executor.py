"""Running the scenarios of a sweep: a local process pool or a Dask cluster, into the store.

:func:`run_sweep` runs every scenario of a :class:`~workbench.sweep.spec.SweepSpec` (with
``resume``, those not yet in the store) with :func:`~workbench.sweep.run.run_scenario` and
writes each result to the :class:`~workbench.sweep.store.ResultStore` as it finishes, one
transaction each, from this process (the only writer). Two back ends run the same function on
the same parameters, so they give the same metrics:

* ``workers`` processes of a local pool (``spawn`` start method: every worker is a fresh
  interpreter; ``workers=0`` runs in this process);
* ``dask="local"``, a :class:`distributed.LocalCluster` of ``workers`` single-threaded worker
  processes on the loopback interface, or ``dask="tcp://host:8786"``, the scheduler of a
  running cluster (``docs/scenarios.md``). Dask is imported only here, only then.

Worker processes started here run their BLAS single-threaded (the thread variables are set
for them unless the user set one): a scenario is many small factorizations, and two workers
on two cores each with several BLAS threads are slower than one.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import sys
import time
from collections.abc import Iterable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError
from .run import run_scenario
from .spec import Scenario, SweepSpec
from .store import ResultStore

__all__ = ["SweepOutcome", "run_sweep", "THREAD_VARIABLES"]

#: The thread-count variables set to 1 for worker processes (unless one is set already).
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep run did: scenarios in the file, run now, skipped (already stored), ok, failed."""

    total: int
    ran: int
    skipped: int
    ok: int
    failed: int
    seconds: float
    store: Path
    backend: str

    def summary(self) -> str:
        """One line for the terminal."""
        return (f"{self.total} scenarios: ran {self.ran} ({self.ok} ok, {self.failed} failed), skipped "
                f"{self.skipped} already in the store; {self.seconds:.1f} s on {self.backend}")


@contextlib.contextmanager
def _single_threaded_children():
    """Set the BLAS thread variables to 1 while worker processes are started (none set by the user)."""
    if any(os.environ.get(v) for v in THREAD_VARIABLES):
        yield
        return
    old = {v: os.environ.get(v) for v in THREAD_VARIABLES}
    os.environ.update({v: "1" for v in THREAD_VARIABLES})
    try:
        yield
    finally:
        for v, val in old.items():
            if val is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = val


class _Progress:
    """The tqdm bar on stderr: done / failed / remaining, with the ETA."""

    def __init__(self, total: int, name: str, enabled: bool, skipped: int) -> None:
        from tqdm import tqdm

        self.done = self.failed = 0
        self.total = total
        self.skipped = skipped
        self.bar = tqdm(total=total, desc=name, unit="scenario", file=sys.stderr, disable=not enabled,
                        dynamic_ncols=True)
        self._post()

    def _post(self) -> None:
        parts = dict(done=self.done, failed=self.failed, remaining=self.total - self.done - self.failed)
        if self.skipped:
            parts["skipped"] = self.skipped
        self.bar.set_postfix(parts, refresh=False)

    def update(self, status: str) -> None:
        if status == "ok":
            self.done += 1
        else:
            self.failed += 1
        self._post()
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def _failed(text: str) -> dict:
    return {"status": "failed", "metrics": None, "error": text, "seconds": None}


def _local(todo: list[Scenario], root: str, workers: int, record) -> None:
    if workers == 0:
        for s in todo:
            record(s, run_scenario(s.params, root))
        return
    ctx = multiprocessing.get_context("spawn")
    with _single_threaded_children(), ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending = {pool.submit(run_scenario, s.params, root): s for s in todo}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                s = pending.pop(fut)
                try:
                    result = fut.result()
                except Exception as exc:   # the worker died (killed, out of memory): that scenario failed
                    result = _failed(f"{type(exc).__name__}: the worker process ended abruptly ({exc})")
                record(s, result)


def _dask_client(address: str, workers: int):
    """A Dask client: a new LocalCluster for ``"local"``, else the scheduler at ``address``."""
    try:
        import logging

        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise ConfigError(f"--dask: expected dask.distributed to be installed (pip install 'workbench[sweep]'), "
                          f"got {exc}") from exc
    if address == "local":
        with _single_threaded_children():
            cluster = LocalCluster(n_workers=max(1, workers), threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR)
            return Client(cluster), cluster
    try:
        return Client(address, timeout="15s"), None
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--dask: expected the address of a running Dask scheduler (e.g. tcp://host:8786) or "
                          f"'local', got {address!r} ({exc})") from exc


def _dask(todo: list[Scenario], root: str, address: str, workers: int, record) -> None:
    from distributed import as_completed

    client, cluster = _dask_client(address, workers)
    try:
        futures = {client.submit(run_scenario, s.params, root, key=f"scenario-{s.id}", pure=False): s for s in todo}
        for fut in as_completed(list(futures)):
            s = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:   # the worker died or the task was lost
                result = _failed(f"{type(exc).__name__}: the Dask task failed ({exc})")
            record(s, result)
            fut.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_sweep(spec: SweepSpec, store: str | os.PathLike, *, workers: int | None = None, dask: str | None = None,
              resume: bool = False, retry_failed: bool = False, progress: bool = True,
              scenarios: Iterable[Scenario] | None = None) -> SweepOutcome:
    """Run a sweep's scenarios into the store.

    Parameters
    ----------
    spec : SweepSpec
        The checked scenario file (:func:`workbench.sweep.load_spec`).
    store : path
        The SQLite results store (created when missing).
    workers : int, optional
        Worker processes (default: the number of CPUs, at most the number of scenarios; 0 runs
        them in this process, local pool only).
    dask : str, optional
        ``"local"`` or a Dask scheduler address: run on Dask instead of the local pool.
    resume : bool
        Skip the scenarios already in the store (``ok`` or ``failed``).
    retry_failed : bool
        With ``resume``, run the ``failed`` ones again (e.g. after a worker died).
    progress : bool
        The progress bar on stderr.
    scenarios : iterable of Scenario, optional
        Run these instead of all of ``spec``'s.

    Returns
    -------
    SweepOutcome
    """
    todo_all = list(spec.scenarios if scenarios is None else scenarios)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0):
        raise ConfigError(f"--workers: expected an integer >= 0, got {workers!r}")
    if dask is not None and workers == 0:
        raise ConfigError("--workers: expected at least 1 Dask worker with --dask, got 0")
    t0 = time.perf_counter()
    with ResultStore(store) as db:
        done = (db.finished_ids("ok" if retry_failed else None)) if resume else set()
        todo = [s for s in todo_all if s.id not in done]
        n = workers if workers is not None else min(os.cpu_count() or 1, max(1, len(todo)))
        counts = {"ok": 0, "failed": 0}
        bar = _Progress(len(todo), spec.name, progress, len(todo_all) - len(todo))

        def record(s: Scenario, result: dict) -> None:
            db.put(s.id, s.params, result)
            counts[result["status"]] += 1
            bar.update(result["status"])

        try:
            if todo:
                if dask is not None:
                    _dask(todo, str(spec.root), dask, n, record)
                else:
                    _local(todo, str(spec.root), n, record)
        finally:
            bar.close()
    backend = (f"Dask {'LocalCluster, ' + str(n) + ' workers' if dask == 'local' else dask}" if dask is not None
               else "this process" if n == 0 else f"{n} local worker{'s' if n != 1 else ''}")
    return SweepOutcome(total=len(todo_all), ran=len(todo), skipped=len(todo_all) - len(todo), ok=counts["ok"],
                        failed=counts["failed"], seconds=time.perf_counter() - t0, store=Path(store), backend=backend)
