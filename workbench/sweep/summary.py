"""A sweep's results from the store: the summary table and CSV, the figures, the report
section, and the regression check.

Everything here reads only the store (:class:`~workbench.sweep.store.ResultStore`), so
``workbench sweep FILE --report`` re-renders it without running a scenario. The swept
parameters of a table are the parameters that differ between its scenarios (dotted paths,
e.g. ``payload``, ``modes.m1.frequency_scale``).
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from ..io import atomic_write_text
from .spec import ScenarioError, SweepSpec
from .store import ResultStore, Row

__all__ = ["METRIC_COLUMNS", "default_paths", "varying_parameters", "summary_table", "summary_csv",
           "target_failures", "add_sweep_section", "write_summary"]

#: The metrics in the summary table and CSV, in order.
METRIC_COLUMNS = ("crossover_min_hz", "crossover_mean_hz", "S_peak_db", "S_peak", "flexible_damping_min",
                  "disk_margin_mimo", "stable", "targets_met", "fit_consistent", "fit_cost_per_dof")

#: The metrics drawn against every swept parameter.
PLOTTED = ("crossover_min_hz", "crossover_mean_hz", "S_peak_db", "flexible_damping_min")


def default_paths(path: str | os.PathLike) -> tuple[Path, Path]:
    """The default store and summary folder of a scenario file: ``NAME.results.sqlite`` and
    ``NAME.results/`` beside it."""
    p = Path(path)
    return p.with_name(p.stem + ".results.sqlite"), p.with_name(p.stem + ".results")


def _flat(params: Mapping, prefix: str = "") -> dict:
    out = {}
    for k, v in params.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping) and v:
            out.update(_flat(v, key))
        else:
            out[key] = json.dumps(v) if isinstance(v, (list, dict)) else v
    return out


def varying_parameters(rows: Sequence[Row], order: Sequence[str] = ()) -> list[str]:
    """The parameters (dotted paths) that differ between ``rows``; ``order`` first (a file's axes)."""
    flats = [_flat(r.params) for r in rows]
    keys: list[str] = []
    for f in flats:
        keys += [k for k in f if k not in keys]
    varying = [k for k in keys if len({json.dumps(f.get(k), sort_keys=True) for f in flats}) > 1]
    return [k for k in order if k in varying] + [k for k in varying if k not in order]


def summary_table(rows: Sequence[Row], parameters: Sequence[str] | None = None) -> list[dict]:
    """One record per scenario: ``scenario_id``, ``status``, the swept ``parameters`` (default
    :func:`varying_parameters`), :data:`METRIC_COLUMNS`, ``targets_not_met``, ``seconds``, ``error``."""
    params = list(varying_parameters(rows) if parameters is None else parameters)
    out = []
    for r in rows:
        flat = _flat(r.params)
        rec = {"scenario_id": r.scenario_id, "status": r.status}
        rec.update({p: flat.get(p) for p in params})
        m = r.metrics or {}
        rec.update({k: m.get(k) for k in METRIC_COLUMNS})
        rec["targets_not_met"] = "; ".join(t["target"] for t in m.get("targets", ()) if t.get("met") is False)
        rec["seconds"] = r.seconds
        rec["error"] = r.error or ""
        out.append(rec)
    return out


def summary_csv(records: Sequence[Mapping]) -> str:
    """The summary records as CSV text (header: the keys of the first record)."""
    buf = io.StringIO()
    if records:
        w = csv.DictWriter(buf, fieldnames=list(records[0]), lineterminator="\n")
        w.writeheader()
        for r in records:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    return buf.getvalue()


def _describe(params: Mapping, keys: Iterable[str]) -> str:
    flat = _flat(params)
    return ", ".join(f"{k}={flat.get(k)!r}" for k in keys)


def target_failures(rows: Sequence[Row], targets: Sequence[str] = ("crossover_hz", "s_max_db"),
                    parameters: Sequence[str] | None = None) -> list[str]:
    """The scenarios that do not keep ``targets`` (names of :func:`workbench.specification.check_targets`
    rows): one line each naming the scenario id, its swept parameters and what was missed. A
    failed scenario, or one whose target was not checked, is listed too. Empty when all keep them.

    Examples
    --------
    >>> ok = Row("a1", {"payload": 1.0}, "ok", {"targets": [
    ...     {"target": "crossover_hz", "met": True, "required": ">= 142.5 Hz", "measured": "150.1 Hz"},
    ...     {"target": "s_max_db", "met": True, "required": "<= 6 dB", "measured": "5.2 dB"}]}, None, 1.0, "")
    >>> low = Row("b2", {"payload": 0.5}, "ok", {"targets": [
    ...     {"target": "crossover_hz", "met": False, "required": ">= 142.5 Hz", "measured": "101.0 Hz"},
    ...     {"target": "s_max_db", "met": True, "required": "<= 6 dB", "measured": "5.2 dB"}]}, None, 1.0, "")
    >>> target_failures([ok, low])
    ['scenario b2 (payload=0.5): crossover_hz not met (required >= 142.5 Hz, measured 101.0 Hz)']
    """
    keys = list(varying_parameters(rows) if parameters is None else parameters)
    out = []
    for r in rows:
        where = f"scenario {r.scenario_id} ({_describe(r.params, keys)})"
        if r.status != "ok":
            out.append(f"{where}: failed: {r.error}")
            continue
        found = {t["target"]: t for t in (r.metrics or {}).get("targets", ())}
        for name in targets:
            t = found.get(name)
            if t is None:
                out.append(f"{where}: {name} not checked (no such target in the design's specification or the "
                           "scenario's validation)")
            elif t.get("met") is not True:
                out.append(f"{where}: {name} not met (required {t['required']}, measured {t['measured']})")
    return out


def _fmt(v, spec: str = ".4g") -> str:
    if v is None or v == "":
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    if isinstance(v, float):
        return f"{v:{spec}}"
    return str(v)


def _range(records, key: str, unit: str, spec: str = ".1f") -> str:
    vals = [r[key] for r in records if r.get(key) is not None]
    if not vals:
        return "-"
    return f"{min(vals):{spec}} to {max(vals):{spec}} {unit}".strip()


def headline(records: Sequence[Mapping]) -> str:
    """One paragraph: scenarios ok / failed / meeting the targets, the crossover and ``||S||inf`` ranges."""
    ok = [r for r in records if r["status"] == "ok"]
    met = sum(1 for r in ok if r.get("targets_met"))
    return (f"{len(records)} scenarios: {len(ok)} ran, {len(records) - len(ok)} failed; {met} of {len(ok)} meet "
            f"their targets. Lowest crossover per scenario {_range(ok, 'crossover_min_hz', 'Hz')}, mean crossover "
            f"{_range(ok, 'crossover_mean_hz', 'Hz')}, ||S||inf {_range(ok, 'S_peak_db', 'dB', '.2f')}, least "
            f"flexible damping {_range(ok, 'flexible_damping_min', '', '.3f')}.")


def add_sweep_section(report, records: Sequence[Mapping], parameters: Sequence[str], *, title: str,
                      description: str = "", figures=(), captions=()):
    """Add the sweep's section to a :class:`workbench.report.Report`: the headline, a table of
    every scenario and the figures."""
    cols = ["scenario_id", "status", *parameters, "crossover_min_hz", "S_peak_db", "flexible_damping_min",
            "targets_met", "targets_not_met"]
    names = {"scenario_id": "scenario", "crossover_min_hz": "lowest crossover [Hz]", "S_peak_db": "‖S‖∞ [dB]",
             "flexible_damping_min": "least flexible damping [1]", "targets_met": "targets met",
             "targets_not_met": "not met"}
    table = {names.get(c, c): [_fmt(r.get(c)) if c != "status" or r["status"] == "ok" else f"failed: {r['error']}"
                                for r in records] for c in cols}
    text = (description.strip() + "\n\n" if description.strip() else "") + headline(records)
    text += (" ||S||inf is the peak of the largest singular value of S over frequency, in dB; crossovers are "
             "the first |L_ii| = 1 crossing per loop on the true stage.")
    return report.add_section(title, text, table=table, figures=list(figures), captions=list(captions))


def _map_axes(spec: SweepSpec | None, records, parameters) -> tuple[str, str] | None:
    if spec is not None and spec.map_axes:
        return spec.map_axes[0], spec.map_axes[1]
    from ..plots.sweep import axis_values

    numeric = [p for p in parameters
               if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in axis_values(records, p))]
    pick = numeric[:2] if len(numeric) >= 2 else list(parameters[:2])
    return (pick[0], pick[1]) if len(pick) == 2 else None


def write_summary(spec: SweepSpec | None, store: str | os.PathLike, out_dir: str | os.PathLike, *,
                  title: str | None = None) -> dict[str, Path]:
    """Write ``summary.csv``, the figures and ``index.md`` / ``index.html`` (the report with the
    sweep's section) to ``out_dir`` from the store alone.

    Parameters
    ----------
    spec : SweepSpec, optional
        The scenario file: only its scenarios are summarized, its axes come first and its
        ``map`` picks the pass/fail map's axes. ``None``: every row of the store.
    store : path
        The results store.
    out_dir : path
        Folder for the summary (created).
    title : str, optional
        Report title (default: the sweep's name).

    Returns
    -------
    dict
        ``"csv"``, ``"report"`` and one path per figure (by its file stem).
    """
    import matplotlib

    matplotlib.use("Agg")
    from ..plots import save_figure
    from ..plots.sweep import metric_map, metric_vs_parameter, overview, pass_fail_map
    from ..report import Report

    with ResultStore(store, readonly=True) as db:
        rows = db.rows(spec.ids if spec is not None else None)
    if not rows:
        raise ScenarioError(f"--store: expected results of this sweep in {str(store)!r}, got none (run it first)")
    order = spec.axis_names if spec is not None else ()
    parameters = varying_parameters(rows, order)
    records = summary_table(rows, parameters)
    out = Path(out_dir)
    paths = {"csv": atomic_write_text(out / "summary.csv", summary_csv(records))}
    name = title or (spec.name if spec is not None else Path(store).stem)
    figures, captions = [], []

    def add(fig, file: str, caption: str) -> None:
        path = save_figure(fig, out / file)
        paths[file.removesuffix(".png")] = path
        figures.append(path)
        captions.append(caption)

    ok = [r for r in records if r["status"] == "ok"]
    for p in parameters if ok else ():
        add(metric_vs_parameter(records, p, PLOTTED), f"metrics_vs_{_file_name(p)}.png",
            f"Metrics against {p} (dots: targets met; crosses: not met; line: mean over the other parameters)")
    pair = _map_axes(spec, records, parameters)
    if pair is not None:
        stem = f"{_file_name(pair[0])}_{_file_name(pair[1])}"
        if ok:
            add(overview(records, *pair, title=name), f"overview_{stem}.png",
                f"Over {pair[0]} and {pair[1]}: mean lowest crossover, mean ||S||inf (other parameters averaged) "
                "and the share meeting the targets")
        add(pass_fail_map(records, *pair), f"pass_fail_{stem}.png",
            f"Share of scenarios meeting their targets over {pair[0]} and {pair[1]} (other parameters pooled)")
        for metric in ("crossover_min_hz", "S_peak_db") if ok else ():
            add(metric_map(records, *pair, metric), f"{metric}_{stem}.png",
                f"Mean {metric} over {pair[0]} and {pair[1]} (other parameters averaged)")
    report = Report(f"Scenario sweep: {name}",
                    header={"store": str(store), "scenarios": str(len(rows)),
                            "swept": ", ".join(parameters) or "nothing"})
    add_sweep_section(report, records, parameters, title="Scenario sweep",
                      description=spec.description if spec is not None else "", figures=figures, captions=captions)
    paths["report"] = report.write(out)
    return paths


def _file_name(parameter: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in parameter)
