"""Report sections of the computational results: the modal analysis and the structured fit.

Presentation layer (with :mod:`workbench.plots` and :mod:`workbench.report`): these functions
draw the figures of a result and add them, with its tables, to a
:class:`workbench.report.Report`. The numbers come from the layers below (the modal table
columns from :mod:`workbench.modal.table`, the fit summary from :mod:`workbench.fit.dataset`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .fit.dataset import band_lines, error_bands, fit_summary
from .fit.fitting import FitResult
from .frf import relative_error
from .modal import Criteria, ModalConversion, modal_criteria, mode_columns
from .plots import save_figure

__all__ = ["add_modal_section", "add_fit_section", "fit_figures", "fit_responses", "add_gap_section", "gap_figures"]


def _yn(x) -> str:
    return "yes" if bool(x) else "no"


def add_modal_section(report, conversion: ModalConversion, criteria: Criteria | None = None,
                      frf=None, out_dir: str | os.PathLike = ".", *, output: str | int = "y",
                      title: str = "Modal analysis"):
    """Add the modal analysis to a :class:`workbench.report.Report`.

    Three sections: the mode table (Table 1 with Hankel / band-H2 measures, complexity and both
    verdicts) with the mode-superposition figure and the pole map (and, with ``frf``, the Bode
    grid of the modal model over the measured FRF, :func:`workbench.plots.frf.bode_grid`); the
    input rows ``b_i`` (eq. (24)); the output columns (eqs. (20), (25)). Figures are written as
    PNG files into ``out_dir``; their paths are returned.
    """
    import matplotlib.pyplot as plt

    from .plots import modal as mplots
    from .plots.frf import bode_grid

    modal = conversion.modal
    crit = criteria if criteria is not None else modal_criteria(modal)
    out_dir = Path(out_dir)
    figs = {"modal_superposition.png": (mplots.mode_superposition(modal, output=output),
                                        "Mode superposition of one DOF (rigid + flexible modes and their sum)"),
            "modal_poles.png": (mplots.pole_map(modal, reference=conversion.continuous.poles()),
                                "Poles of the modal model over those of the converted model")}
    if frf is not None:
        figs["modal_bode.png"] = (bode_grid(frf, model=modal, model_label="modal model"),
                                  "Modal model over the measured FRF, magnitude (noise-dominated band shaded)")
    paths = []
    for name, (fig, _) in figs.items():
        paths.append(save_figure(fig, out_dir / name))
        plt.close(fig)
    text = (f"Conversion to the paper's modal form: relative FRF error "
            f"{conversion.conversion_error:.3g} (rigid cluster {conversion.rigid_error:.3g}). "
            f"Paper criteria (Lemmas 1, 2): controllable {_yn(crit.paper_verdict['controllable'])}, "
            f"observable {_yn(crit.paper_verdict['observable'])}. Exact PBH test: controllable "
            f"{_yn(crit.controllable)}, observable {_yn(crit.observable)}. Band of the H2 norms: "
            f"{crit.band_hz[0]:.4g}-{crit.band_hz[1]:.4g} Hz.")
    extra = list(conversion.warnings) + list(crit.notes)
    if extra:
        text += "\n\n" + "\n".join(f"- {w}" for w in extra)
    report.add_section(title, text=text, table=mode_columns(modal, crit, conversion.complexity),
                       figures=tuple(paths), captions=tuple(c for _, c in figs.values()))
    b_cols = {"mode": list(modal.mode_names)}
    b_cols.update({f"{u} [output units / (input units s^2)]": [f"{v:.4g}" for v in modal.b[:, j]]
                   for j, u in enumerate(modal.input_names)})
    report.add_section(f"{title}: modal input rows b_i (eq. (24))", table=b_cols)
    c_cols = {"output": list(modal.output_names)}
    for i, name in enumerate(modal.mode_names):
        c_cols[f"c_q {name} [1]"] = [f"{v:.4g}" for v in modal.c_q[:, i]]
        c_cols[f"c_v {name} [s]"] = [f"{v:.4g}" for v in modal.c_v[:, i]]
    report.add_section(f"{title}: modal output columns (eqs. (20), (25))", table=c_cols)
    return paths


def fit_responses(result: FitResult, frf, *, start=None, first=None) -> dict[str, np.ndarray]:
    """ZOH responses at the FRF's lines of the models a fit went through: the modal conversion
    it started from, the fit to the subspace estimate and the refined model."""
    f, fs = np.asarray(frf.f_hz, float), float(frf.fs)
    models = {"modal conversion": start if start is not None else result.start}
    if first is None and len(result.history) > 1:
        first = result.history[0]
    if first is not None:
        models["fit to subspace model"] = first
    models["refined on FRF"] = result.model
    return {k: m.to_statespace().c2d(1 / fs).frequency_response(f) for k, m in models.items()}


def fit_figures(result: FitResult, frf, *, start=None, first=None, titles: bool = True,
                responses: dict | None = None) -> dict:
    """The Bode overlay and the relative-error figure of a fit, keyed by their file names
    (``fit_bode.png``, ``fit_error.png``); ``responses`` as from :func:`fit_responses`."""
    from .plots.fit import fit_error_plot, fit_overlay

    f, G = np.asarray(frf.f_hz, float), np.asarray(frf.G)
    resp = responses if responses is not None else fit_responses(result, frf, start=start, first=first)
    errs = {k: relative_error(R, G) for k, R in resp.items()}
    every = G.shape[1] * G.shape[2] <= 64
    over = dict(title=("Every element" if every else "Diagonal elements") + ": measured vs models") if titles else {}
    err = dict(title="Relative FRF error per line") if titles else {}
    shade = frf.low_snr_bands_hz() if callable(getattr(frf, "low_snr_bands_hz", None)) else None
    return {"fit_bode.png": fit_overlay(f, G, resp, output_names=list(result.model.output_names),
                                        input_names=list(result.model.input_names), pairs="all" if every else None,
                                        shade=shade, **over),
            "fit_error.png": fit_error_plot(f, errs, **err)}


def add_fit_section(report, result: FitResult, frf, out_dir=None, *, start=None, first=None):
    """Append the structured-fit section to ``report`` (a :class:`workbench.report.Report`).

    Parameters
    ----------
    report : workbench.report.Report
    result : FitResult
        The refined fit (its ``start`` is the modal conversion it began from).
    frf : FRF
        The measured FRF (``f_hz``, ``G``, ``fs``).
    out_dir : path, optional
        Unused by the section itself (figures are written by ``report.write``); kept so the
        demo can pass its output directory uniformly.
    start, first : ModalModel, optional
        Models to compare (default: ``result.start`` and the first fit of ``result.history``).

    Returns
    -------
    The report's new section.
    """
    f, G = np.asarray(frf.f_hz, float), np.asarray(frf.G)
    resp = fit_responses(result, frf, start=start, first=first)
    errs = {k: relative_error(R, G) for k, R in resp.items()}
    bands = {b["label"]: band_lines(f, b) for b in error_bands(frf.fs).values()}
    err_lines = []
    for k, e in errs.items():
        parts = [f"{b} {np.median(e[s]):.2e}" for b, s in bands.items() if np.any(s)]
        err_lines.append(f"- {k}: median error " + ", ".join(parts))
    summary = fit_summary(result)
    lines = ["Modal structure fitted with CasADi: first to the subspace estimate's response "
             "(relative weights per line), then to the measured FRF weighted by its inverse variance.",
             "", "Errors are `||G_model - G_meas||_F / ||G_meas||_F` per line against the measured FRF "
             "(which itself carries noise).", ""]
    for r in result.reports:
        lines.append(f"- fit `{r.step}`: {r.solver}, status `{r.status}`, {r.iterations} iterations, "
                     f"{r.seconds:.2f} s, cost {r.cost_start:.4g} -> {r.cost:.4g}, chi2/dof {r.chi2_per_dof:.3g}")
    if not result.converged:
        lines.append("")
        lines.append("**The fit did not converge; the model shown is the best found, flagged unconverged.**")
    table = [["mode", "kind", "frequency [Hz]", "frequency std [Hz]", "damping ratio [1]", "damping std [1]"]]
    for mode in summary["modes"]:
        if mode["kind"] == "rigid":
            continue
        table.append([mode["name"], mode["kind"], f"{mode['frequency_hz']:.4f}", f"{mode['frequency_hz_std']:.2g}",
                      f"{mode['damping_ratio']:.5f}", f"{mode['damping_ratio_std']:.2g}"])
    text = "\n".join(lines) + "\n\n" + "\n".join(err_lines)
    figs = fit_figures(result, frf, responses=resp)
    return report.add_section("Structured modal fit", text=text, table=table, figures=list(figs.values()),
                              captions=["Bode overlay, magnitude and phase, every element (noise-dominated band "
                                        "shaded)", "Relative FRF error before/after the fits"])


def _fmt_params(d: dict) -> str:
    parts = []
    for k, v in d.items():
        if k == "matrix":
            X = np.asarray(v, float)
            parts.append(f"max |X| {np.max(np.abs(X)):.3g}")
        elif isinstance(v, float):
            parts.append(f"{k} {v:.4g}")
        elif isinstance(v, list) and v and isinstance(v[0], float):
            parts.append(f"{k} [" + ", ".join(f"{x:.3g}" for x in v) + "]")
        else:
            parts.append(f"{k} {v}")
    return ", ".join(parts)


def gap_figures(result) -> dict:
    """The gap result's figures: residual per line and per channel/band, before and after, and the
    first round's candidate scores."""
    from .plots.gap import candidate_scores, residual_cells, residual_lines

    figs = {"gap_lines": residual_lines(result.lines.f_hz, result.before.line_z, result.after.line_z),
            "gap_cells": residual_cells(result.before.channels, result.after.channels)}
    linear = [r for r in result.rounds if r and "lr" in r[0]]
    if linear:
        figs["gap_candidates"] = candidate_scores(linear[0])
    return figs


def add_gap_section(report, result, *, title: str = "Gap: simulation against measurement", intro: str = ""):
    """Append the gap workflow's section (:class:`workbench.gap.GapResult`) to ``report``."""
    b, a = result.gap_before, result.gap_after
    lines = [intro, ""] if intro else []
    lines += [f"Effect named first: **{result.effect}**; all effects found, in order: "
              f"{', '.join(result.effects) or 'none'} (significance level {result.settings.alpha:g} per round, "
              "Bonferroni over the candidates).", "",
              f"- normalised residual (1 for a right model): {b['normalised_residual']:.4g} -> "
              f"{a['normalised_residual']:.4g} (p-value {b['p_value']:.2g} -> {a['p_value']:.2g})",
              f"- relative FRF error against the measured FRF (lines with u SNR >= 3): {b['frf_error']:.3g} -> "
              f"{a['frf_error']:.3g}"]
    for f in result.findings:
        lines.append(f"- `{f.name}`: {_fmt_params(f.parameters)}; std {_fmt_params(f.parameter_std)}")
    for n in result.notes:
        lines.append(f"- note: {n}")
    table = [["round [1]", "candidate", "free parameters [1]", "score [1]", "p-value [1]", "significant"]]
    for k, rnd in enumerate(result.rounds):
        for c in list(rnd)[:6]:
            name = c["effect"] + (f"({c['target']})" if c.get("target") else "")
            table.append([str(k + 1), name, str(c.get("n_params", "-")), f"{float(c['score']):.4g}",
                          f"{float(c['p_value']):.2g}", _yn(bool(c.get("significant")))])
    figs = gap_figures(result)
    captions = {"gap_lines": "Normalised residual per line, nominal model and with the effects found",
                "gap_cells": "Normalised residual per output and band, before and after",
                "gap_candidates": "Candidates of the first linear round, scored (likelihood ratio minus BIC penalty)"}
    return report.add_section(title, text="\n".join(lines), table=table, figures=list(figs.values()),
                              captions=[captions[k] for k in figs])
