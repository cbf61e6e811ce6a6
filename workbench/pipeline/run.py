"""The demo run: its steps in order, the report's summary and :func:`run_demo`."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .control import step_control, step_gap, step_mpc
from .model import step_experiment, step_fit, step_fit_dataset, step_frf, step_identify, step_modal
from .state import DemoState

__all__ = ["DEMO_STEPS", "run_demo", "demo_summary", "step_write_report"]


def demo_summary(state: DemoState) -> tuple[str, dict | None]:
    """The report's summary: what was identified, the fitted modes with their standard
    deviations and each controller's targets met / not met (markdown text and a table).

    A step adds its controller's verdicts as ``state.results[step]["verdicts"]``, a list of
    ``(controller, target, met)``; each step may add ``state.results[step]["summary"]``, a
    list of markdown lines.
    """
    lines = []
    ident = state.results.get("identify", {}).get("identified")
    if ident is not None:
        modes = ident.modes()
        n_r = sum(m["kind"] == "rigid" for m in modes)
        n_f = sum(m["kind"] == "flexible" and m["frequency_hz"] > 100 for m in modes)
        lines.append(f"- **Identified** (ORT, closed loop): order {ident.order} (automatic {ident.order_auto}), "
                     f"{n_r} rigid and {n_f} flexible modes above 100 Hz.")
    fit = state.results.get("fit", {}).get("result")
    if fit is not None:
        fl = fit.model.indices("flexible")
        modes = "; ".join(f"{fit.model.mode_names[i]} {fit.model.frequency_hz[i]:.3f} +/- "
                          f"{fit.frequency_hz_std[i]:.1e} Hz, zeta {fit.model.zeta[i]:.5f} +/- "
                          f"{fit.damping_ratio_std[i]:.1e}" for i in fl)
        lines.append(f"- **Fitted modes** (+/- 1 sigma; {'converged' if fit.converged else 'NOT converged'}): "
                     f"{modes}.")
    table: dict[str, list] = {"controller": [], "targets met": [], "not met": []}
    for res in state.results.values():
        if isinstance(res, dict):
            lines += list(res.get("summary", ()))
            groups: dict[str, list] = {}
            for controller, target, met in res.get("verdicts", ()):
                groups.setdefault(controller, []).append((target, met))
            for controller, items in groups.items():
                table["controller"].append(controller)
                table["targets met"].append(f"{sum(m for _, m in items)} of {len(items)}")
                table["not met"].append("; ".join(t for t, m in items if not m) or "-")
    if table["controller"]:
        lines.append("- **Controllers on the simulated stage** (targets: see *Control targets on the simulated "
                     "stage*):")
    return "\n".join(lines), (table if table["controller"] else None)


def step_write_report(state: DemoState) -> None:
    """Write ``index.md`` / ``index.html`` and the figures to the output directory, with the
    summary (:func:`demo_summary`) at the top."""
    text, table = demo_summary(state)
    if text or table:
        state.report.set_summary(text, table=table)
    state.results["report"] = {"path": state.report.write(state.out_dir)}


DEMO_STEPS: tuple[Callable[[DemoState], None], ...] = (
    step_experiment, step_fit_dataset, step_frf, step_identify, step_modal, step_fit, step_control, step_mpc,
    step_gap, step_write_report)


def _run_header(state: DemoState, seed) -> dict[str, str]:
    """Date, workbench version, seed, command and the stage's effects for the report's header."""
    import datetime
    import importlib.metadata
    import sys

    try:
        version = importlib.metadata.version("workbench")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    argv = [Path(sys.argv[0]).name] + sys.argv[1:] if sys.argv and sys.argv[0] else []
    if argv and argv[0] == "__main__.py":
        argv[0] = "workbench"
    command = " ".join(argv) if argv and argv[0] in ("workbench", "__main__.py") else (
        f"run_demo({str(state.out_dir)!r}, rng={seed!r})")
    effects = ", ".join(type(e).__name__ for e in state.stage.effects) or "none (the paper's stage)"
    return {"date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "workbench": version, "seed": str(seed if not isinstance(seed, np.random.Generator) else "generator"),
            "command": f"`{command}`", "stage effects": effects}


def run_demo(out_dir="out/demo", rng: np.random.Generator | int | None = 0, progress: bool = True,
             steps: Sequence[Callable[[DemoState], None]] | None = None) -> DemoState:
    """Run the demo pipeline into ``out_dir`` and return its state.

    Parameters
    ----------
    out_dir : path
        Output directory (created): ``dataset.npz``, ``index.md``, ``index.html``, figures.
    rng : Generator or int
        Seed of the whole run.
    progress : bool
        Progress bars on stderr.
    steps : sequence of callables, optional
        The steps to run (default :data:`DEMO_STEPS`).
    """
    state = DemoState(out_dir=Path(out_dir), rng=np.random.default_rng(rng), progress=progress)
    state.out_dir.mkdir(parents=True, exist_ok=True)
    state.report.header.update(_run_header(state, rng))
    steps = DEMO_STEPS if steps is None else tuple(steps)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(steps), desc="demo", unit="step")
    for step in steps:
        if bar is not None:
            bar.set_postfix_str(step.__name__.removeprefix("step_"))
        t0 = time.perf_counter()
        step(state)
        state.timings[step.__name__] = time.perf_counter() - t0
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return state
