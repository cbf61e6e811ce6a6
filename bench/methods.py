"""One adapter per identification method, and the isolated worker that times it.

Every adapter maps a *payload* (plain arrays: the whole dataset for ORT, one record for the
open-loop peers) and an order to discrete matrices ``A, B, C, D``. :func:`run_method` runs
one adapter either in a fresh Python process (default: honest wall time and peak resident
memory, ``ru_maxrss``, of that process alone) or in this process (``isolate=False``: peak
Python allocation by ``tracemalloc``, used by the smoke tests).

Peers are imported inside their adapters only, so this module imports without them.

Worker protocol: ``python -m bench.methods IN.npz OUT.json`` where ``IN.npz`` holds
``method``, ``order`` (``-1``: the method's own choice), ``options`` (JSON) and the payload
arrays; ``OUT.json`` gets the matrices, ``seconds`` (the fit alone, fastest of ``repeats``
fits while one takes under a minute), ``peak_rss_mb`` (the
process's high-water mark), ``base_rss_mb`` (the mark before the fit, after loading the data
and importing the method's package) and ``error`` if the fit raised.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

__all__ = ["MethodSpec", "METHODS", "available", "run_method", "fit"]

PayloadKind = Literal["dataset", "raw", "projected"]


@dataclass(frozen=True)
class MethodSpec:
    """A benchmarked method: adapter, the package it needs and the data it is given.

    ``data`` is ``"dataset"`` (all experiments, ``r`` included: ORT), ``"raw"`` (one raw
    closed-loop record) or ``"projected"`` (one period-averaged record). ``budget`` names the
    record-length cap that applies (see :mod:`bench.identification`).
    """

    name: str
    label: str
    package: str
    data: PayloadKind
    budget: str
    adapter: Callable[[dict, int | None, dict], dict]


# ---------------------------------------------------------------------------------------------
# adapters
# ---------------------------------------------------------------------------------------------
def _ort(payload: dict, order: int | None, options: dict) -> dict:
    from workbench.data import Dataset
    from workbench.identify import identify_ort

    ds = Dataset(fs=float(payload["fs"]), r=payload["r"], u=payload["u"], y=payload["y"],
                 period=int(payload["period"]), r_entry=str(payload.get("r_entry", "input")) or None)
    kw = {k: v for k, v in options.items() if k in ("weighting", "horizon", "method", "past", "max_order")}
    tp = int(payload.get("transient_periods", 0))
    if ds.period and tp:
        kw["transient_periods"] = tp
    idf = identify_ort(ds, order, **kw)
    m = idf.model
    return dict(A=m.A, B=m.B, C=m.C, D=m.D, order=int(idf.order),
                extra=dict(order_auto=int(idf.order_auto), horizon=int(idf.horizon), path=str(idf.method),
                           singular_values=np.asarray(idf.singular_values[:40]).tolist(),
                           reported_seconds=float(idf.seconds)))


def _sippy(kind: str):
    def adapter(payload: dict, order: int | None, options: dict) -> dict:
        from sippy_unipi import system_identification

        u, y = np.asarray(payload["u"], float), np.asarray(payload["y"], float)
        f = int(options.get("horizon", 20))
        kw = dict(SS_f=f, SS_p=f, tsample=1.0 / float(payload["fs"]))
        if order is None:
            kw.update(IC=options.get("criterion", "AIC"), SS_orders=list(options.get("orders", [1, 20])))
        else:
            kw.update(SS_fixed_order=int(order))
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mdl = system_identification(y.T.copy(), u.T.copy(), kind, **kw)
        A = np.atleast_2d(np.asarray(mdl.A, float))
        return dict(A=A, B=np.asarray(mdl.B, float).reshape(A.shape[0], -1),
                    C=np.asarray(mdl.C, float).reshape(-1, A.shape[0]),
                    D=np.asarray(mdl.D, float).reshape(y.shape[1], u.shape[1]), order=int(A.shape[0]),
                    extra=dict(horizon=f))
    return adapter


def _nfoursid(payload: dict, order: int | None, options: dict) -> dict:
    import pandas as pd
    from nfoursid.nfoursid import NFourSID

    u, y = np.asarray(payload["u"], float), np.asarray(payload["y"], float)
    f = int(options.get("horizon", 20))
    if order is None:
        raise ValueError("nfoursid has no automatic order selection: give an order")
    uc = [f"u{i}" for i in range(u.shape[1])]
    yc = [f"y{i}" for i in range(y.shape[1])]
    df = pd.DataFrame(np.c_[u, y], columns=uc + yc)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nf = NFourSID(df, output_columns=yc, input_columns=uc, num_block_rows=f)
        nf.subspace_identification()
        ss, _ = nf.system_identification(rank=int(order))
    return dict(A=np.asarray(ss.a), B=np.asarray(ss.b), C=np.asarray(ss.c), D=np.asarray(ss.d),
                order=int(order), extra=dict(horizon=f))


METHODS: dict[str, MethodSpec] = {s.name: s for s in (
    MethodSpec("ort", "ORT (workbench, all experiments)", "workbench.identify", "dataset", "ort", _ort),
    MethodSpec("sippy-n4sid", "SIPPY N4SID, raw", "sippy_unipi", "raw", "olsims", _sippy("N4SID")),
    MethodSpec("sippy-moesp", "SIPPY MOESP, raw", "sippy_unipi", "raw", "olsims", _sippy("MOESP")),
    MethodSpec("sippy-cva", "SIPPY CVA, raw", "sippy_unipi", "raw", "olsims", _sippy("CVA")),
    MethodSpec("sippy-parsim-k", "SIPPY PARSIM-K, raw", "sippy_unipi", "raw", "parsim", _sippy("PARSIM-K")),
    MethodSpec("sippy-n4sid-projected", "SIPPY N4SID, ORT-projected", "sippy_unipi", "projected", "olsims",
               _sippy("N4SID")),
    MethodSpec("nfoursid", "nfoursid (PO-MOESP), raw", "nfoursid", "raw", "nfoursid", _nfoursid),
)}


def available(name: str) -> bool:
    """Whether the package a method needs can be imported (ORT: ``identify_ort`` exists)."""
    spec = METHODS[name]
    try:
        if importlib.util.find_spec(spec.package) is None:
            return False
    except (ImportError, ValueError):
        return False
    if name == "ort":
        try:
            from workbench.identify import identify_ort  # noqa: F401
        except ImportError:
            return False
    return True


def fit(name: str, payload: dict, order: int | None, options: dict | None = None) -> dict:
    """Run one adapter in this process (no timing)."""
    return METHODS[name].adapter(payload, order, dict(options or {}))


# ---------------------------------------------------------------------------------------------
# timing and memory
# ---------------------------------------------------------------------------------------------
def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def _jsonable(res: dict) -> dict:
    out = dict(res)
    for k in ("A", "B", "C", "D"):
        if k in out:
            out[k] = np.asarray(out[k], float).tolist()
    return out


def _import_package(name: str) -> None:
    pkg = METHODS[name].package
    if pkg == "workbench.identify":
        import workbench.data  # noqa: F401
        import workbench.identify  # noqa: F401
    elif pkg == "nfoursid":
        import nfoursid.nfoursid  # noqa: F401
        import pandas  # noqa: F401
    else:
        import sippy_unipi  # noqa: F401
        import sippy_unipi.OLSims_methods  # noqa: F401
        import sippy_unipi.Parsim_methods  # noqa: F401


def _timed(name: str, payload: dict, order: int | None, options: dict, memory: str, repeats: int = 1,
           repeat_below_s: float = 60.0) -> dict:
    """Fit, timed; repeated up to ``repeats`` times while a fit takes under ``repeat_below_s``.

    ``seconds`` is the fastest repetition (the least disturbed by other load on the
    machine), ``all_seconds`` every one. Memory is the high-water mark over all of them,
    which the first run sets.
    """
    _import_package(name)
    base = _rss_mb()
    if memory == "tracemalloc":
        tracemalloc.start()
    times: list[float] = []
    res: dict = {}
    for _ in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        try:
            res = fit(name, payload, order, options)
            res["error"] = None
        except Exception as exc:  # a peer failing is a result, not a crash of the benchmark
            res = dict(error=f"{type(exc).__name__}: {exc}")
        times.append(time.perf_counter() - t0)
        if memory == "tracemalloc":
            res["peak_alloc_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
            break  # tracing slows the fit: time it once
        if res["error"] is not None or times[-1] >= repeat_below_s:
            break
    res["seconds"], res["all_seconds"] = min(times), times
    if memory != "tracemalloc":
        res["base_rss_mb"], res["peak_rss_mb"] = base, _rss_mb()
    return res


def run_method(name: str, payload: dict, order: int | None, options: dict | None = None, *,
               isolate: bool = True, timeout: float = 1800.0, repeats: int = 1) -> dict:
    """Fit ``name`` on ``payload`` and measure it (see the module docstring).

    Returns a dict with ``A, B, C, D`` (numpy arrays, absent on failure), ``order``,
    ``extra``, ``seconds`` (fastest of up to ``repeats`` runs in the same process, see
    :func:`_timed`), ``all_seconds``, memory figures, ``isolated`` and ``error`` (``None`` on
    success; a message if the method raised or timed out).
    """
    options = dict(options or {})
    if name not in METHODS:
        raise KeyError(f"method: expected one of {sorted(METHODS)}, got {name!r}")
    if not isolate:
        res = _timed(name, payload, order, options, "tracemalloc")
    else:
        with tempfile.TemporaryDirectory(prefix="bench-") as tmp:
            inp, outp = Path(tmp) / "in.npz", Path(tmp) / "out.json"
            arrays = {k: np.asarray(v) for k, v in payload.items()}
            np.savez(inp, method=name, order=-1 if order is None else int(order), options=json.dumps(options),
                     repeats=int(repeats),
                     **{f"p_{k}": v for k, v in arrays.items()})
            env = dict(os.environ)
            env.setdefault("MPLBACKEND", "Agg")
            try:
                proc = subprocess.run([sys.executable, "-m", "bench.methods", str(inp), str(outp)],
                                      capture_output=True, text=True, timeout=timeout, env=env,
                                      cwd=Path(__file__).resolve().parent.parent)
            except subprocess.TimeoutExpired:
                return dict(error=f"timeout after {timeout:g} s", seconds=None, isolated=True)
            if proc.returncode != 0 or not outp.exists():
                tail = (proc.stderr or "").strip().splitlines()[-3:]
                return dict(error=f"worker exited with code {proc.returncode}: {' | '.join(tail)}",
                            seconds=None, isolated=True)
            res = json.loads(outp.read_text())
    for k in ("A", "B", "C", "D"):
        if res.get(k) is not None:
            res[k] = np.atleast_2d(np.asarray(res[k], float))
    res["isolated"] = isolate
    return res


def _worker(inp: str, outp: str) -> int:
    with np.load(inp, allow_pickle=False) as z:
        name = str(z["method"])
        order = int(z["order"])
        options = json.loads(str(z["options"]))
        repeats = int(z["repeats"]) if "repeats" in z.files else 1
        payload = {k[2:]: z[k] for k in z.files if k.startswith("p_")}
    payload = {k: (v.item() if v.ndim == 0 else v) for k, v in payload.items()}
    res = _timed(name, payload, None if order < 0 else order, options, "rss", repeats)
    Path(outp).write_text(json.dumps(_jsonable(res)))
    return 0


if __name__ == "__main__":
    sys.exit(_worker(sys.argv[1], sys.argv[2]))
