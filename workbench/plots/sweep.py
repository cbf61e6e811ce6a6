"""Sweep figures: each metric against one swept parameter, and maps over two parameters.

The functions take the summary records of a sweep (:func:`workbench.sweep.summary_table`:
one dict per scenario with the swept parameters, the metrics, ``status`` and
``targets_met``) and draw; they compute nothing but group means.

Examples
--------
>>> recs = [{"payload": p, "delay_s": d, "status": "ok", "targets_met": p > 0.7,
...          "crossover_min_hz": 150 * p, "S_peak_db": 5 + d * 1e4}
...         for p in (0.6, 0.8, 1.0) for d in (0.0, 1e-4)]
>>> fig = metric_vs_parameter(recs, "payload", ["crossover_min_hz", "S_peak_db"])
>>> len(fig.axes)
2
>>> len(pass_fail_map(recs, "payload", "delay_s").axes) >= 1
True
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["METRIC_LABELS", "metric_vs_parameter", "pass_fail_map", "metric_map", "overview", "axis_values"]

#: Axis labels of the metrics the sweep figures draw.
METRIC_LABELS = {
    "crossover_min_hz": "lowest crossover [Hz]",
    "crossover_mean_hz": "mean crossover [Hz]",
    "S_peak_db": "||S||inf [dB]",
    "flexible_damping_min": "least flexible damping [1]",
    "disk_margin_mimo": "multiloop disk margin [1]",
    "fit_cost_per_dof": "fit cost / dof [1]",
    "seconds": "scenario time [s]",
}


def _key(v):
    return (0, float(v), "") if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, 0.0, str(v))


def axis_values(records, parameter: str) -> list:
    """The distinct values of ``parameter`` over ``records``, numbers ascending, then the rest."""
    seen = []
    for r in records:
        v = r.get(parameter)
        if v not in seen:
            seen.append(v)
    return sorted(seen, key=_key)


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _positions(records, parameter: str):
    values = axis_values(records, parameter)
    if _numeric(values):
        return values, {v: float(v) for v in values}, False
    return values, {v: float(i) for i, v in enumerate(values)}, True


def metric_vs_parameter(records, parameter: str, metrics, fig=None, *, labels=None):
    """One panel per metric: its value in every scenario against ``parameter``.

    Scenarios that meet their targets are dots, the others crosses; the line joins the mean
    over the scenarios at each value (the other axes averaged out). Failed scenarios have no
    metrics and are left out.
    """
    labels = {**METRIC_LABELS, **(labels or {})}
    fig = fig or Figure(figsize=(4.2 * len(metrics), 3.4), layout="constrained")
    fig.clear()
    axes = fig.subplots(1, len(metrics), squeeze=False)[0]
    ok = [r for r in records if r.get("status") == "ok"]
    values, pos, categorical = _positions(ok or records, parameter)
    for ax, metric in zip(axes, metrics):
        for met, style in ((True, dict(marker="o", color="tab:green", label="targets met")),
                           (False, dict(marker="x", color="tab:red", label="targets not met"))):
            xs = [pos[r.get(parameter)] for r in ok if bool(r.get("targets_met")) == met and r.get(metric) is not None]
            ys = [r[metric] for r in ok if bool(r.get("targets_met")) == met and r.get(metric) is not None]
            if xs:
                ax.scatter(xs, ys, s=22, linestyle="none", alpha=0.75, **style)
        mx, my = [], []
        for v in values:
            ys = [r[metric] for r in ok if r.get(parameter) == v and r.get(metric) is not None]
            if ys:
                mx.append(pos[v])
                my.append(float(np.mean(ys)))
        if mx:
            ax.plot(mx, my, "-", color="0.3", lw=1.2, label="mean")
        ax.set_xlabel(parameter)
        ax.set_ylabel(labels.get(metric, metric))
        if categorical:
            ax.set_xticks([pos[v] for v in values], [str(v) for v in values], rotation=20)
        ax.grid(True, alpha=0.3)
    if ok:
        axes[0].legend(fontsize=7)
    return fig


def _grid(records, x: str, y: str):
    xv, xpos, _ = _positions(records, x)
    yv, ypos, _ = _positions(records, y)
    cells: dict = {}
    for r in records:
        cells.setdefault((r.get(x), r.get(y)), []).append(r)
    return xv, yv, cells


def _ticks(ax, xv, yv, x: str, y: str) -> None:
    ax.set_xticks(range(len(xv)), [f"{v:g}" if isinstance(v, float) else str(v) for v in xv], rotation=20)
    ax.set_yticks(range(len(yv)), [f"{v:g}" if isinstance(v, float) else str(v) for v in yv])
    ax.set_xlabel(x)
    ax.set_ylabel(y)


def _map_axes(fig, ax):
    """The axes of a map: ``ax`` and its figure, or a new one on ``fig`` (a new figure if None)."""
    if ax is not None:
        return ax.figure, ax
    fig = fig or Figure(figsize=(5.2, 4.2), layout="constrained")
    fig.clear()
    return fig, fig.subplots()


def pass_fail_map(records, x: str, y: str, fig=None, ax=None):
    """The share of scenarios meeting their targets at each (``x``, ``y``) cell (the other axes
    pooled), annotated ``passed/total``; a failed scenario counts as not passing."""
    fig, ax = _map_axes(fig, ax)
    xv, yv, cells = _grid(records, x, y)
    share = np.full((len(yv), len(xv)), np.nan)
    for (a, b), rs in cells.items():
        i, j = yv.index(b), xv.index(a)
        n_pass = sum(1 for r in rs if r.get("status") == "ok" and r.get("targets_met"))
        share[i, j] = n_pass / len(rs)
        ax.text(j, i, f"{n_pass}/{len(rs)}", ha="center", va="center", fontsize=8)
    im = ax.imshow(share, origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    fig.colorbar(im, ax=ax, label="share meeting the targets")
    _ticks(ax, xv, yv, x, y)
    ax.set_title("targets met", fontsize=9)
    return fig


def metric_map(records, x: str, y: str, metric: str, fig=None, ax=None, *, label=None, cmap="viridis"):
    """The mean of ``metric`` at each (``x``, ``y``) cell over the scenarios that ran (the other
    axes averaged out), annotated with the value."""
    fig, ax = _map_axes(fig, ax)
    xv, yv, cells = _grid(records, x, y)
    mean = np.full((len(yv), len(xv)), np.nan)
    for (a, b), rs in cells.items():
        vals = [r[metric] for r in rs if r.get("status") == "ok" and r.get(metric) is not None]
        if vals:
            mean[yv.index(b), xv.index(a)] = float(np.mean(vals))
    im = ax.imshow(mean, origin="lower", cmap=cmap, aspect="auto")
    for i, j in zip(*np.nonzero(np.isfinite(mean))):
        r, g, b_, _ = im.cmap(im.norm(mean[i, j]))
        ax.text(j, i, f"{mean[i, j]:.3g}", ha="center", va="center", fontsize=8,
                color="k" if 0.299 * r + 0.587 * g + 0.114 * b_ > 0.5 else "w")
    fig.colorbar(im, ax=ax, label=label or METRIC_LABELS.get(metric, metric))
    _ticks(ax, xv, yv, x, y)
    ax.set_title(f"mean {label or METRIC_LABELS.get(metric, metric)}", fontsize=9)
    return fig


def overview(records, x: str, y: str, fig=None, *, title: str = ""):
    """Three maps over (``x``, ``y``): the mean lowest crossover, the mean ``||S||inf`` and the
    share of scenarios meeting their targets (the other axes averaged / pooled)."""
    fig = fig or Figure(figsize=(15.5, 4.4), layout="constrained")
    fig.clear()
    a, b, c = fig.subplots(1, 3)
    metric_map(records, x, y, "crossover_min_hz", ax=a, cmap="viridis")
    metric_map(records, x, y, "S_peak_db", ax=b, cmap="magma_r")
    pass_fail_map(records, x, y, ax=c)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
