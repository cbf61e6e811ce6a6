"""Excitation files for a real rig: the experiment's multisines, one file per experiment.

:func:`rig_excitation` designs what :func:`workbench.experiment.run_experiment` plays into the
simulated loop (:func:`workbench.experiment.design_excitation`: orthogonal random-odd
multisines, amplitudes shaped by the predicted closed loop of a model), optionally in several
phase realizations (for the robust BLA), with the lowest crest factor of ``crest_tries`` phase
draws, and scaled so that the predicted plant input stays within a force limit and the
predicted output (the servo error for ``entry="input"``) within an error limit.
:func:`write_excitation_files` writes one dataset-style file per experiment (``.csv`` or
``.mat``): ``t`` and the excitation columns, the dataset header (``fs``, ``period``,
``r_entry``, the names of ``r``, ``u`` and ``y``) and the measurement protocol in its
``metadata``. The rig plays ``r`` (all periods, the transient ones first), records ``u`` and
``y`` at ``fs`` from the first sample, and appends them as columns named as the header's
``inputs`` and ``outputs`` (``.mat``: variables ``u`` and ``y``): the file is then a dataset
(:func:`workbench.data.load_dataset`) without editing.
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._checks import integer
from .baseline import baseline_controller
from .errors import ConfigError
from .experiment import ExperimentConfig, design_excitation
from .io import atomic_write, to_json
from .simulate import closed_loop_response

__all__ = ["RigExcitation", "rig_excitation", "write_excitation_files", "crest_factor"]


def crest_factor(x: np.ndarray, axis: int = 1) -> np.ndarray:
    """Peak over rms along ``axis``."""
    return np.max(np.abs(x), axis=axis) / np.sqrt(np.mean(x**2, axis=axis))


@dataclass(frozen=True, eq=False)
class RigExcitation:
    """What :func:`rig_excitation` designed.

    Attributes
    ----------
    config : ExperimentConfig
    r : ndarray, shape (n_exp, n_periods * period, n_r)
        The whole record to play per experiment (``n_exp = realizations * n_r``).
    reference_names, input_names, output_names : tuple of str
    r_entry : str
    scale : float
        Factor applied to the design's amplitude for the limits (1 without limits).
    peak_u, peak_y : ndarray, shape (n_exp,)
        Predicted steady-state peaks of the plant input and of the output per experiment.
    crest : ndarray, shape (n_exp,)
        Largest crest factor of the experiment's excitation channels.
    notes : tuple of str
    """

    config: ExperimentConfig
    r: np.ndarray
    reference_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    r_entry: str
    scale: float
    peak_u: np.ndarray
    peak_y: np.ndarray
    crest: np.ndarray
    notes: tuple[str, ...] = ()


def _predicted(plant, controller, exc, config) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state peaks of ``u`` and ``y`` per experiment from the closed loop at the lines."""
    grid = exc.grid
    cl = closed_loop_response(plant, controller, grid.f_hz)
    N = config.period
    n_bins = N // 2 + 1
    U = np.zeros((exc.r1.shape[0] if exc.r1 is not None else exc.r2.shape[0], n_bins, cl.G.shape[2]), complex)
    Y = np.zeros(U.shape[:2] + (cl.G.shape[1],), complex)
    for r, Tu, Ty in ((exc.r1, cl.r1_u, cl.r1_y), (exc.r2, cl.r2_u, cl.r2_y)):
        if r is None:
            continue
        R = np.fft.rfft(r, axis=1)[:, grid.excited, :]
        U[:, grid.excited] += np.einsum("kab,jkb->jka", Tu, R)
        Y[:, grid.excited] += np.einsum("kab,jkb->jka", Ty, R)
    u = np.fft.irfft(U, n=N, axis=1)
    y = np.fft.irfft(Y, n=N, axis=1)
    return np.max(np.abs(u), axis=(1, 2)), np.max(np.abs(y), axis=(1, 2))


def rig_excitation(config: ExperimentConfig | None = None, *, model=None, realizations: int = 1,
                   crest_tries: int = 8, force_limit: float | None = None, error_limit: float | None = None,
                   rng: np.random.Generator | int | None = 0) -> RigExcitation:
    """Design the excitation files' signals (see the module docstring).

    Parameters
    ----------
    config : ExperimentConfig, optional
        Band, lines, periods, entry, amplitude (rms of each channel before the limits),
        shaping and the baseline loop's crossover (default ``ExperimentConfig()``).
    model : Stage or ModalModel, optional
        The plant the shaping and the predictions use (default the simulated stage).
    realizations : int
        Phase realizations of the whole orthogonal design (``realizations * m`` experiments).
    crest_tries : int
        Phase draws per realization; the one with the lowest crest factor is kept (1: the
        draw of :func:`workbench.experiment.run_experiment` with the same ``rng``).
    force_limit, error_limit : float, optional
        Largest predicted ``|u|`` (plant input) and ``|y|`` (output) allowed; the amplitude is
        scaled down to meet both (never up).
    rng : Generator or int
        Seeds the lines and phases (the same as ``run_experiment`` for ``crest_tries=1``).

    Returns
    -------
    RigExcitation
    """
    from .stage import Stage

    config = ExperimentConfig() if config is None else config
    plant = Stage() if model is None else model
    for name, v in (("realizations", realizations), ("crest_tries", crest_tries)):
        integer(v, name, ConfigError, low=1)
    for name, v in (("force_limit", force_limit), ("error_limit", error_limit)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise ConfigError(f"{name}: expected a limit > 0 (stage units), got {v!r}")
    g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    design_rng, _ = g.spawn(2)     # as run_experiment: the design's stream, then the simulation's
    n_draws = int(realizations) * int(crest_tries)
    controller = baseline_controller(plant.model if hasattr(plant, "simulator") else plant, config.fs,
                                     config.bandwidth_hz)
    rngs = [design_rng] + (list(g.spawn(n_draws - 1)) if n_draws > 1 else [])
    blocks, peaks_u, peaks_y, crests = [], [], [], []
    for i in range(int(realizations)):
        best = None
        for t in range(int(crest_tries)):
            exc = design_excitation(plant, controller, config, rngs[i * int(crest_tries) + t])
            r = exc.r1 if exc.r2 is None else (exc.r2 if exc.r1 is None else np.concatenate([exc.r1, exc.r2], 2))
            cf = float(np.max(crest_factor(r)))
            if best is None or cf < best[0]:
                best = (cf, exc, r)
        cf, exc, r = best
        pu, py = _predicted(plant, controller, exc, config)
        blocks.append(r)
        peaks_u.append(pu)
        peaks_y.append(py)
        crests.append(np.max(crest_factor(r), axis=1))
    r = np.concatenate(blocks, axis=0)
    peak_u, peak_y = np.concatenate(peaks_u), np.concatenate(peaks_y)
    scale, notes = 1.0, []
    if force_limit is not None and peak_u.max() > force_limit:
        scale = min(scale, force_limit / peak_u.max())
        notes.append(f"amplitude scaled by {force_limit / peak_u.max():.3g} for the force limit {force_limit:g}")
    if error_limit is not None and peak_y.max() > error_limit:
        s = error_limit / peak_y.max()
        if s < scale:
            notes.append(f"amplitude scaled by {s:.3g} for the error limit {error_limit:g}")
        scale = min(scale, s)
    entry = config.entry
    m_names = tuple(plant.input_names)
    l_names = tuple(plant.output_names)
    refs = {"input": [f"r1.{s}" for s in m_names], "reference": [f"r2.{s}" for s in l_names]}
    ref_names = tuple(refs.get(entry, refs["input"] + refs["reference"]))
    full = np.tile(r * scale, (1, config.n_periods, 1))
    return RigExcitation(config, full, ref_names, m_names, l_names, entry if entry != "both" else None, scale,
                         peak_u * scale, peak_y * scale, np.concatenate(crests), tuple(notes))


def _protocol(exc: RigExcitation, j: int) -> dict:
    c = exc.config
    m = len(exc.input_names) if exc.r_entry != "reference" else len(exc.output_names)
    where = {"input": "added to the plant input (r1: the force command after the controller)",
             "reference": "added to the setpoint (r2: the controller sees y - r2)"}.get(
                 exc.r_entry, "r1 at the plant input and r2 at the setpoint")
    return {"kind": "excitation for a rig experiment", "experiment": j + 1, "n_experiments": int(exc.r.shape[0]),
            "realization": j // m + 1, "periods": c.n_periods, "transient_periods": c.n_transient,
            "samples_per_period": c.period, "band_hz": list(c.band), "grid": c.grid, "r_entry": exc.r_entry,
            "where_r_enters": where, "controller": f"a stabilising loop (the design assumed the baseline at "
                                                     f"{c.bandwidth_hz:g} Hz)",
            "record": "play all periods from sample 0 (the first transient_periods settle); record u and y at fs "
                      "from the same sample; append them as the columns named in inputs / outputs",
            "predicted_peak_u": float(exc.peak_u[j]), "predicted_peak_y": float(exc.peak_y[j]),
            "crest_factor": float(exc.crest[j]), "scale": exc.scale, "notes": list(exc.notes)}


def write_excitation_files(path: str | os.PathLike, exc: RigExcitation) -> list[Path]:
    """One file per experiment: ``r.csv`` -> ``r_1.csv``, ``r_2.csv``, ... (or ``.mat``), atomically.

    Returns the paths written.
    """
    path = Path(path)
    fmt = path.suffix.lower()
    if fmt not in (".csv", ".mat"):
        raise ConfigError(f"--out: expected an excitation file ending in .csv or .mat, got {str(path)!r}")
    c = exc.config
    out = []
    width = len(str(exc.r.shape[0]))
    for j in range(exc.r.shape[0]):
        target = path.with_name(f"{path.stem}_{j + 1:0{width}d}{path.suffix}")
        meta = {"protocol": _protocol(exc, j), "transient_periods": c.n_transient}
        if fmt == ".csv":
            buf = io.StringIO()
            header = {"schema": "workbench.dataset/1", "fs": float(c.fs), "period": int(c.period),
                      "r_entry": exc.r_entry, "references": list(exc.reference_names),
                      "inputs": list(exc.input_names), "outputs": list(exc.output_names)}
            for k, v in header.items():
                buf.write(f"# {k}: {json.dumps(v)}\n")
            buf.write(f"# metadata: {to_json(meta, error=ConfigError)}\n")
            buf.write(",".join(("t",) + exc.reference_names) + "\n")
            t = np.arange(exc.r.shape[1]) / c.fs
            np.savetxt(buf, np.column_stack([t, exc.r[j]]), fmt="%.17g", delimiter=",")
            text = buf.getvalue()
            atomic_write(target, lambda fh, text=text: fh.write(text.encode("utf-8")))
        else:
            import scipy.io

            fields = {"schema": "workbench.dataset/1", "fs": float(c.fs), "period": int(c.period),
                      "r": exc.r[j], "r_entry": exc.r_entry or "",
                      "reference_names": np.array(list(exc.reference_names), dtype=object),
                      "input_names": np.array(list(exc.input_names), dtype=object),
                      "output_names": np.array(list(exc.output_names), dtype=object),
                      "metadata": to_json(meta, error=ConfigError)}
            atomic_write(target, lambda fh, fields=fields: scipy.io.savemat(fh, fields))
        out.append(target)
    return out

