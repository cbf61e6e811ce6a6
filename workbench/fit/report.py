"""The fit's section of the demo report: FRF errors, parameter table, Bode overlay."""

from __future__ import annotations

import numpy as np

from .fitting import FitResult
from .pipeline import fit_summary

__all__ = ["add_fit_section"]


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
    from ..plots.fit import fit_error_plot, fit_overlay

    f, G, fs = np.asarray(frf.f_hz, float), np.asarray(frf.G), float(frf.fs)
    models = {"modal conversion": start if start is not None else result.start}
    if first is None and len(result.history) > 1:
        first = result.history[0]
    if first is not None:
        models["fit to subspace model"] = first
    models["refined on FRF"] = result.model
    resp = {k: m.to_statespace().c2d(1 / fs).frequency_response(f) for k, m in models.items()}
    errs = {k: np.linalg.norm(R - G, axis=(1, 2)) / np.linalg.norm(G, axis=(1, 2)) for k, R in resp.items()}
    bands = {"1-20 Hz": (f >= 1) & (f <= 20), "20 Hz-3 kHz": (f > 20) & (f <= 3000)}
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
        lines.append(f"- fit `{r.stage}`: {r.solver}, status `{r.status}`, {r.iterations} iterations, "
                     f"{r.seconds:.2f} s, cost {r.cost_start:.4g} -> {r.cost:.4g}, chi2/dof {r.chi2_per_dof:.3g}")
    if not result.converged:
        lines.append("")
        lines.append("**The fit did not converge; the model shown is the best found, flagged unconverged.**")
    table = [["mode", "kind", "frequency [Hz]", "std [Hz]", "damping ratio", "std"]]
    for mode in summary["modes"]:
        if mode["kind"] == "rigid":
            continue
        table.append([mode["name"], mode["kind"], f"{mode['frequency_hz']:.4f}", f"{mode['frequency_hz_std']:.2g}",
                      f"{mode['damping_ratio']:.5f}", f"{mode['damping_ratio_std']:.2g}"])
    text = "\n".join(lines) + "\n\n" + "\n".join(err_lines)
    fig1 = fit_overlay(f, G, resp, output_names=list(result.model.output_names),
                       input_names=list(result.model.input_names), title="Diagonal elements: measured vs models")
    fig2 = fit_error_plot(f, errs, title="Relative FRF error per line")
    return report.add_section("Structured modal fit", text=text, table=table, figures=[fig1, fig2],
                              captions=["Bode overlay (diagonal)", "Relative FRF error before/after the fits"])
