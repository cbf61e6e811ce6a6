"""The identification benchmark: ORT against SIPPY and nfoursid on the same datasets.

For every simulated closed-loop dataset (:func:`bench.datasets.simulated_datasets`) every
available method identifies a model of the true order 16 and is scored against the
zero-order-hold discretization of the true stage:

- the frequency and damping of each flexible mode (identified modes matched to 918.4 and
  1031.5 Hz by nearest frequency), as signed relative errors;
- the relative FRF error (:func:`bench.metrics.frf_error`) in the rigid band 1-20 Hz and in
  20 Hz-3 kHz;
- wall time of the fit and peak memory, each method in a fresh process.

ORT gets the whole dataset (all experiments and periods, and ``r``). The open-loop peers
take one contiguous record (they have no multi-experiment input), capped per method
(:class:`Budgets`) so slow or memory-hungry peers stay tractable; the caps are recorded in
the results. On the DaISy robot arm (open loop, SISO) each method chooses its order (ORT's
singular-value rule, SIPPY's AIC; nfoursid, which has no rule, takes ORT's order) and is scored
by the simulation VAF on the record and its resonance frequencies.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import sys
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from importlib import metadata as _md

import numpy as np

from .datasets import BenchDataset, projected_record, raw_record, robot_arm, simulated_datasets, transient_samples
from .methods import METHODS, available, run_method
from .metrics import continuous_modes, frf_discrete, frf_error, match_modes, simulation_vaf

__all__ = ["Budgets", "BenchConfig", "payload_for", "score_closed_loop", "score_robot_arm", "benchmark",
           "targets", "SCHEMA", "BANDS"]

SCHEMA = "workbench.bench.identification/1"

#: Frequency bands (Hz) of the FRF error and the grid step in each.
BANDS = {"rigid_1_20hz": (1.0, 20.0, 0.25), "flex_20_3000hz": (20.0, 3000.0, 0.5)}

#: Sub-bands (Hz) of the 20 Hz-3 kHz error reported as a breakdown.
SUBBANDS = ((20.0, 100.0), (100.0, 800.0), (800.0, 1200.0), (1200.0, 3000.0))

#: Open-loop SIPPY methods compared against ORT's FRF error (the "best open-loop SIPPY method").
OPEN_LOOP_SIPPY = ("sippy-n4sid", "sippy-moesp", "sippy-cva")


@dataclass(frozen=True)
class Budgets:
    """Longest record (samples) each kind of peer is given; ``None`` means no cap.

    ``olsims`` caps SIPPY N4SID/MOESP/CVA (time and memory grow linearly, about 0.5 s and
    25 MB per 1000 samples of a 6x6 record at horizon 20); ``parsim`` caps PARSIM-K (its
    time grows faster than linearly: about 23 s for 5000 samples, 72 s for 10000);
    ``nfoursid`` caps nfoursid (its full SVD holds an ``N x N`` matrix: 3.2 GB at 20000).
    """

    olsims: int | None = 20_000
    parsim: int | None = 10_000
    nfoursid: int | None = 10_000
    ort: int | None = None


@dataclass(frozen=True)
class BenchConfig:
    """Settings of one benchmark run (all explicit; recorded in the results)."""

    order: int = 16
    horizon: int = 20
    budgets: Budgets = field(default_factory=Budgets)
    methods: tuple[str, ...] = tuple(METHODS)
    datasets: tuple[str, ...] = ("default", "noisy", "white", "robot_arm")
    seed: int = 0
    isolate: bool = True
    timeout_s: float = 1800.0
    repeats: int = 5
    robot_orders: tuple[int, int] = (1, 20)


def payload_for(name: str, ds: BenchDataset, budgets: Budgets) -> tuple[dict, dict]:
    """The arrays method ``name`` is given for ``ds``, and a description of them."""
    spec = METHODS[name]
    if spec.data == "dataset":
        pay = dict(fs=ds.fs, r=ds.r, u=ds.u, y=ds.y, period=ds.period,
                   transient_periods=transient_samples(ds) // ds.period if ds.period else 0,
                   r_entry="input")
        info = dict(samples=int(ds.n_experiments * ds.n_samples), experiments=ds.n_experiments,
                    per_experiment=ds.n_samples, input="all experiments, r, u, y")
        return pay, info
    cap = getattr(budgets, spec.budget)
    if spec.data == "raw":
        u, y, info = raw_record(ds, cap)
        info["input"] = "raw closed-loop u, y of experiment 0"
    else:
        u, y, info = projected_record(ds, cap)
        info["input"] = "period-averaged u, y of experiment 0 (ORT projection), repeated"
    info["cap"] = cap
    return dict(fs=ds.fs, u=u, y=y), info


def _grids() -> dict[str, np.ndarray]:
    return {k: np.arange(lo, hi + step / 2, step) for k, (lo, hi, step) in BANDS.items()}


def score_closed_loop(res: dict, ds: BenchDataset, true_hz, true_zeta) -> dict:
    """Mode and FRF errors of an identified discrete model against ``ds.truth`` (ZOH)."""
    dt = 1.0 / ds.fs
    A, B, C, D = res["A"], res["B"], res["C"], res["D"]
    truth = ds.truth.c2d(dt)
    modes = match_modes(continuous_modes(A, dt, min_hz=50.0), true_hz, true_zeta)
    out = dict(modes=modes)
    fe = [abs(m["frequency_error"]) for m in modes if m["frequency_error"] is not None]
    de = [abs(m["damping_error"]) for m in modes if m["damping_error"] is not None]
    found = len(fe) == len(modes)
    out["max_frequency_error"] = max(fe) if found else None
    out["max_damping_error"] = max(de) if found else None
    for band, f in _grids().items():
        G = frf_discrete(A, B, C, D, dt, f)
        G0 = truth.frequency_response(f)
        ok = bool(np.all(np.isfinite(G)))
        out[f"frf_error_{band}"] = frf_error(G, G0) if ok else None
        if band == "flex_20_3000hz" and ok:
            out["frf_error_subbands"] = {
                f"{lo:g}-{hi:g}": frf_error(G[(f >= lo) & (f <= hi)], G0[(f >= lo) & (f <= hi)]) for lo, hi in SUBBANDS
            }
    out["stable"] = bool(np.max(np.abs(np.linalg.eigvals(A))) < 1.0 + 1e-9)
    return out


def score_robot_arm(res: dict, ds: BenchDataset) -> dict:
    """Order, simulation VAF (%) on the record and the resonances (normalised frequency)."""
    A, B, C, D = res["A"], res["B"], res["C"], res["D"]
    vaf, _ = simulation_vaf(A, B, C, D, ds.u[0], ds.y[0])
    modes = continuous_modes(A, 1.0 / ds.fs)
    stable = bool(np.max(np.abs(np.linalg.eigvals(A))) < 1.0)
    return dict(order=int(A.shape[0]), vaf_percent=vaf if np.isfinite(vaf) and vaf > -1e3 else None, stable=stable,
                resonances=[dict(frequency=round(m["frequency_hz"], 6), damping_ratio=round(m["damping_ratio"], 6))
                            for m in modes if m["damping_ratio"] < 0.5])


def _keep(models: dict | None, ds_name: str, method: str, res: dict) -> None:
    if models is not None:
        for k in "ABCD":
            models[f"{ds_name}/{method}/{k}"] = np.asarray(res[k], float)


def _strip(res: dict) -> dict:
    return {k: v for k, v in res.items() if k not in ("A", "B", "C", "D")}


def _versions() -> dict:
    out = {}
    for pkg in ("numpy", "scipy", "sippy_unipi", "nfoursid", "workbench"):
        try:
            out[pkg] = _md.version(pkg)
        except _md.PackageNotFoundError:
            out[pkg] = None
    return out


def _options(name: str, ds: BenchDataset, cfg: BenchConfig) -> dict:
    if name == "ort":
        return dict(horizon=cfg.horizon) if ds.name == "robot_arm" else {}
    opts = dict(horizon=cfg.horizon)
    if ds.name == "robot_arm":
        opts["orders"] = list(cfg.robot_orders)
    return opts


def _run(name: str, ds: BenchDataset, order: int | None, cfg: BenchConfig) -> dict:
    pay, info = payload_for(name, ds, cfg.budgets)
    res = run_method(name, pay, order, _options(name, ds, cfg), isolate=cfg.isolate, timeout=cfg.timeout_s,
                     repeats=cfg.repeats)
    res["record"] = info
    res["label"] = METHODS[name].label
    return res


def _needs_period(name: str, ds, entry: dict) -> bool:
    """Record (and report) that a method on period-averaged data cannot run on ``ds``."""
    if METHODS[name].data == "projected" and not ds.period:
        entry["results"][name] = dict(label=METHODS[name].label, error=None,
                                      skipped="needs periodic data (period averaging)")
        return True
    return False


def benchmark(cfg: BenchConfig = BenchConfig(), *, datasets: Iterable[BenchDataset] | None = None,
              progress: Callable[[str], None] | None = None, models: dict | None = None) -> dict:
    """Run every available method of ``cfg.methods`` on every dataset; return the results.

    ``datasets`` overrides the generated ones (the smoke tests pass small ones).
    ``progress(text)`` is called before each fit. If ``models`` is a dict, the identified
    matrices are stored in it as ``"<dataset>/<method>/A"`` (and ``B``, ``C``, ``D``).
    """
    from workbench.models import paper_model

    pm = paper_model()
    flex = pm.indices("flexible")
    true_hz, true_zeta = pm.frequency_hz[flex], pm.zeta[flex]
    if datasets is None:
        sims = [n for n in cfg.datasets if n != "robot_arm"]
        datasets = list(simulated_datasets(cfg.seed, names=tuple(sims))) if sims else []
        if "robot_arm" in cfg.datasets:
            try:
                datasets.append(robot_arm())
            except FileNotFoundError as exc:  # measured reference data, not shipped with the project
                print(f"robot_arm dataset skipped: {exc}", file=sys.stderr)
    methods = [m for m in cfg.methods if m in METHODS]
    doc = dict(schema=SCHEMA, created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
               machine=dict(platform=platform.platform(), python=platform.python_version(),
                            processor=platform.processor() or platform.machine(), versions=_versions()),
               settings=dict(asdict(cfg), bands=BANDS, true_modes=dict(frequency_hz=true_hz.tolist(),
                                                                        damping_ratio=true_zeta.tolist())),
               unavailable=[m for m in methods if not available(m)], datasets=[])
    for ds in datasets:
        entry = dict(ds.summary(), results={})
        if ds.closed_loop and ds.truth is not None:
            for name in methods:
                if not available(name):
                    continue
                if _needs_period(name, ds, entry):
                    continue
                if progress:
                    progress(f"{ds.name}: {name}")
                res = _run(name, ds, cfg.order, cfg)
                if res.get("error") is None:
                    res.update(score_closed_loop(res, ds, true_hz, true_zeta))
                    _keep(models, ds.name, name, res)
                entry["results"][name] = _strip(res)
        else:
            chosen = None
            for name in sorted(methods, key=lambda n: n == "nfoursid"):  # nfoursid last: takes ORT's order
                if not available(name):
                    continue
                if _needs_period(name, ds, entry):
                    continue
                order = None
                if name == "nfoursid":
                    order = chosen if chosen is not None else entry["results"].get("sippy-n4sid", {}).get("order")
                    if order is None:
                        continue
                if progress:
                    progress(f"{ds.name}: {name}")
                res = _run(name, ds, order, cfg)
                if res.get("error") is None:
                    res.update(score_robot_arm(res, ds))
                    _keep(models, ds.name, name, res)
                    if name == "ort":
                        chosen = res["order"]
                entry["results"][name] = _strip(res)
        doc["datasets"].append(entry)
    doc["targets"] = targets(doc)
    return doc


def _get(doc_ds: dict, method: str, key: str):
    r = doc_ds["results"].get(method)
    return None if r is None or r.get("error") else r.get(key)


def targets(doc: dict) -> dict:
    """The issue's acceptance quantities per closed-loop dataset, as measured ratios.

    ``flex_frf_error_vs_best_open_loop_sippy``: ORT's 20 Hz-3 kHz FRF error divided by the
    smallest of SIPPY N4SID/MOESP/CVA on raw data (target <= 0.5);
    ``flex_frf_error_vs_parsim_k``: divided by PARSIM-K's (target <= 1);
    ``parsim_k_time_over_ort``: PARSIM-K's wall time over ORT's (target >= 10; PARSIM-K runs
    on a shorter record, see ``record``).
    """
    out = {}
    key = "frf_error_flex_20_3000hz"
    for d in doc["datasets"]:
        if not d.get("closed_loop"):
            continue
        ort = _get(d, "ort", key)
        ol = [(m, _get(d, m, key)) for m in OPEN_LOOP_SIPPY]
        ol = [(m, v) for m, v in ol if v is not None]
        best = min(ol, key=lambda mv: mv[1]) if ol else (None, None)
        pk = _get(d, "sippy-parsim-k", key)
        t_ort, t_pk = _get(d, "ort", "seconds"), _get(d, "sippy-parsim-k", "seconds")
        t = dict(ort_flex_frf_error=ort, best_open_loop_sippy=best[0], best_open_loop_sippy_error=best[1],
                 parsim_k_flex_frf_error=pk,
                 flex_frf_error_vs_best_open_loop_sippy=None if ort is None or not best[1] else ort / best[1],
                 flex_frf_error_vs_parsim_k=None if ort is None or not pk else ort / pk,
                 parsim_k_time_over_ort=None if not t_ort or t_pk is None else t_pk / t_ort)
        t["met_half_of_best_open_loop"] = None if t["flex_frf_error_vs_best_open_loop_sippy"] is None else \
            bool(t["flex_frf_error_vs_best_open_loop_sippy"] <= 0.5)
        t["met_no_worse_than_parsim_k"] = None if t["flex_frf_error_vs_parsim_k"] is None else \
            bool(t["flex_frf_error_vs_parsim_k"] <= 1.0)
        t["met_10x_faster_than_parsim_k"] = None if t["parsim_k_time_over_ort"] is None else \
            bool(t["parsim_k_time_over_ort"] >= 10.0)
        out[d["name"]] = t
    return out


def to_json(doc: dict) -> str:
    """The results document as JSON text (NaN/inf written as null)."""
    def clean(x):
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, (np.floating, float)):
            return float(x) if np.isfinite(x) else None
        if isinstance(x, np.integer):
            return int(x)
        if isinstance(x, np.ndarray):
            return clean(x.tolist())
        return x
    return json.dumps(clean(doc), indent=1)
