"""The demo pipeline: a sequence of small steps that share one :class:`DemoState`.

Each step is a function ``step(state) -> None`` that reads what earlier steps left in the
state, adds its results (and a report section) and returns. :data:`DEMO_STEPS` lists them in
order; the last one writes the report. Later stages (identification, modal analysis, fit,
controllers) insert their own steps before :func:`step_write_report`::

    steps = DEMO_STEPS[:-1] + (my_step,) + DEMO_STEPS[-1:]
    run_demo("out/demo", steps=steps)
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .experiment import ExperimentConfig, run_experiment
from .report import Report
from .stage import Stage

__all__ = ["DemoState", "DEMO_STEPS", "run_demo", "step_experiment", "step_frf", "step_write_report",
           "frf_quality"]


@dataclass
class DemoState:
    """What the demo steps share: settings, intermediate results and the report."""

    out_dir: Path
    rng: np.random.Generator
    progress: bool = True
    stage: Stage = field(default_factory=Stage)
    config: ExperimentConfig = field(default_factory=ExperimentConfig)
    report: Report = field(default_factory=lambda: Report("Workbench demo: 6-DOF wafer stage"))
    results: dict[str, Any] = field(default_factory=dict)   # step name -> its outputs
    timings: dict[str, float] = field(default_factory=dict)


def frf_quality(frf, G_model: np.ndarray, band: tuple[float, float] = (2.0, 3000.0)) -> dict[str, float]:
    """Agreement of a measured FRF with a model response at the same lines.

    Returns the median and maximum per-line relative error ``||G - G_m||_F / ||G_m||_F``,
    the fraction of lines in ``band`` within 1 %, and the rms z-score ``|G - G_m| / sigma``
    over all lines and elements.
    """
    err = np.linalg.norm(frf.G - G_model, axis=(1, 2)) / np.linalg.norm(G_model, axis=(1, 2))
    sel = (frf.f_hz >= band[0]) & (frf.f_hz <= band[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        z2 = np.abs(frf.G - G_model) ** 2 / frf.var
    finite = np.isfinite(z2)
    return {
        "median_rel_error": float(np.median(err)),
        "max_rel_error": float(err.max()),
        "fraction_within_1pct": float(np.mean(err[sel] < 0.01)) if sel.any() else float("nan"),
        "z_rms": float(np.sqrt(np.mean(z2[finite]))) if finite.any() else float("nan"),
    }


def step_experiment(state: DemoState) -> None:
    """Run the default closed-loop experiment and save it as ``dataset.npz``."""
    from .data import save_dataset

    t0 = time.perf_counter()
    ds = run_experiment(state.stage, state.config, state.rng, progress=state.progress)
    elapsed = time.perf_counter() - t0
    path = save_dataset(state.out_dir / "dataset.npz", ds)
    state.results["experiment"] = {"dataset": ds, "path": path, "runtime_s": elapsed}
    cfg = state.config
    md = ds.metadata
    state.report.add_section(
        "Closed-loop experiment",
        f"The stage runs in closed loop with the `{md['controller']}` controller. "
        f"{ds.n_experiments} experiments with an orthogonal random-odd multisine added at the "
        f"{cfg.entry} (`r_entry = {ds.r_entry}`), {cfg.n_periods} periods of {cfg.period} samples "
        f"at {cfg.fs:g} Hz (the first {cfg.n_transient} hold the transient). Measurement noise "
        f"{cfg.noise:g} x the output rms. Data: `{path.name}`.",
        table={
            "setting": ["band [Hz]", "excited lines", "detection lines", "amplitude (rms per channel)",
                        "predicted output rms", "runtime [s]"],
            "value": [f"{cfg.band[0]:g} - {cfg.band[1]:g}", md["n_excited_lines"], md["n_detection_lines"],
                      f"{cfg.amplitude:g}", ", ".join(f"{v:.3g}" for v in md["predicted_y_rms"]),
                      f"{elapsed:.2f}"],
        },
    )


def step_frf(state: DemoState) -> None:
    """Estimate the nonparametric FRF and compare it with the stage's ZOH model."""
    from .frf import estimate_frf
    from .plots.frf import bode_grid, distortion_plot

    ds = state.results["experiment"]["dataset"]
    frf = estimate_frf(ds)
    model = state.stage.linear_model().c2d(1.0 / ds.fs)
    G_model = model.frequency_response(frf.f_hz)
    q = frf_quality(frf, G_model)
    ratio = frf.detection_level.mean() / max(frf.detection_floor.mean(), np.finfo(float).tiny)
    q["detection_over_floor"] = float(ratio)
    state.results["frf"] = {"frf": frf, "quality": q}
    fig = bode_grid(frf, model=G_model, title="Measured FRF (band: +-2 sigma) over the ZOH model")
    fig2 = distortion_plot(frf, title="Output level on the non-excited lines against the noise floor")
    state.report.add_section(
        "Nonparametric FRF",
        f"`G = Y U^-1` at the {frf.lines.size} excited lines, averaged over {frf.n_periods} "
        "periods, with the element variances from the period-to-period spread. The model is the "
        "stage's linear model discretized with a zero-order hold.",
        table={
            "quantity": ["median relative error", "max relative error", "lines within 1 % (2 Hz - 3 kHz)",
                         "rms z-score", "detection level / noise floor"],
            "value": [f"{q['median_rel_error']:.3g}", f"{q['max_rel_error']:.3g}",
                      f"{q['fraction_within_1pct']:.1%}", f"{q['z_rms']:.3f}", f"{ratio:.3f}"],
        },
        figures=[fig, fig2],
        captions=["6x6 Bode magnitude: measured FRF over the model", "Nonlinear-distortion detection lines"],
    )


def step_write_report(state: DemoState) -> None:
    """Write ``index.md`` / ``index.html`` and the figures to the output directory."""
    state.results["report"] = {"path": state.report.write(state.out_dir)}


DEMO_STEPS: tuple[Callable[[DemoState], None], ...] = (step_experiment, step_frf, step_write_report)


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
