"""MPC figures and the demo report's MPC section: the bounded scan (servo error, plant input
against its bound) and the tables of the design, its linear metrics, the scans and step times.

Functions take computed data (a :class:`~workbench.controllers.mpc.ModalMPC`, its
:class:`~workbench.analysis.LoopMetrics`, :class:`~workbench.controllers.saturation.SaturatedScan`
results) and draw; they never design or simulate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from . import save_figure

__all__ = ["bounded_scan", "add_mpc_section"]


def bounded_scan(scans: dict, fig=None):
    """Scan-axis servo error and the most loaded plant input against its bound, per controller."""
    fig = fig or Figure(figsize=(9, 6))
    fig.clear()
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for k, (name, r) in enumerate(scans.items()):
        s = r.scan
        ax1.plot(s.t, s.e[:, s.axis], color=f"C{k}", lw=0.8, label=f"{name} (MSD {r.msd:.2g}, MA {r.ma:.2g})")
        j = int(np.argmax(np.max(np.abs(s.u), axis=0) / r.u_max))
        ax2.plot(s.t, s.u[:, j] / r.u_max[j], color=f"C{k}", lw=0.8, label=f"{name}: u{j + 1} / u_max")
    sp = next(iter(scans.values())).scan.setpoint
    cv = sp.t[sp.constant_velocity]
    for ax in (ax1, ax2):
        ax.axvspan(cv[0], cv[-1], color="0.9", zorder=0)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7)
    for lim in (-1.0, 1.0):
        ax2.axhline(lim, color="k", ls="--", lw=0.7)
    ax1.set_ylabel("scan-axis error [stage units]")
    ax2.set_ylabel("plant input / bound")
    ax2.set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def _yes(ok) -> str:
    return "yes" if ok else "NO"


def add_mpc_section(report, mpc, metrics, verdicts, scans: dict, out_dir=None, *, reference_error=None,
                    title: str = "MPC on the fitted model"):
    """Add the MPC's design, linear metrics, bounded scan and step times to a report.

    Parameters
    ----------
    report : workbench.report.Report
    mpc : ModalMPC
    metrics : LoopMetrics
        Of the unconstrained linear equivalent on the stage.
    verdicts : sequence of Verdict
        The linear equivalent's targets on the stage (:func:`workbench.specification.check_targets`).
    scans : dict of name -> SaturatedScan
        The bounded scan per controller (the MPC's ``state`` carries its step times).
    out_dir : path, optional
        Where the figure goes.
    reference_error : float, optional
        Largest first-move error against the exact reference, relative to the input range.
    """
    t = mpc.targets
    design = {
        "setting": ["horizon", "rigid weighting (bandwidth)", "per-axis bandwidth scale",
                    "flexible-mode energy weights", "input-rate weight", "observer", "force bound |u + r1|",
                    "slew bound", "soft output bounds", "QP", "states of the linear equivalent"],
        "value": [f"{t.horizon} samples ({t.horizon * mpc.dt * 1e3:g} ms)", f"{t.bandwidth_hz:g} Hz",
                  ", ".join(f"{v:g}" for v in (t.axis_bandwidth_scale or (1.0,))),
                  ", ".join(f"{v:g}" for v in np.atleast_1d(t.flexible_weight)), f"{t.input_rate_weight:g}",
                  f"Kalman, {t.observer_ratio:g} x bandwidth, input-disturbance states (offset-free)",
                  ", ".join(sorted({f"{v:.3g}" for v in mpc.u_max})),
                  ", ".join(sorted({f"{v:.3g}/s" for v in mpc.du_max})),
                  "none" if not mpc.qp.n_soft else f"{mpc.qp.n_soft} outputs",
                  f"condensed in the LQR perturbation (identity Hessian, {mpc.qp.n_variables} variables, "
                  f"{mpc.qp.qp.n_constraints} rows), OSQP eps {t.eps:g} + exact active-set step",
                  str(mpc.n_states)],
    }
    targets = {"target (linear equivalent on the stage)": [f"{v.target}: {v.required}" for v in verdicts],
               "measured": [v.measured for v in verdicts],
               "met": [{True: "yes", False: "NO", None: "-"}[v.met] for v in verdicts]}
    msd, ma, sat = "MSD [stage units]", "MA [stage units]", "saturated fraction [1]"
    scan_rows = {"controller": [], msd: [], ma: [], sat: [], "within bounds": [], "stable": []}
    for name, r in scans.items():
        scan_rows["controller"].append(name)
        scan_rows[msd].append(f"{r.msd:.3g}")
        scan_rows[ma].append(f"{r.ma:.3g}")
        scan_rows[sat].append(f"{r.saturated_fraction:.2f}")
        scan_rows["within bounds"].append(_yes(r.within_bounds))
        scan_rows["stable"].append(_yes(r.stable))
    state = scans["mpc"].state if "mpc" in scans else None
    times = {"quantity": [], "value": []}
    if state is not None and state.times:
        tt = np.asarray(state.times) * 1e6
        times["quantity"] += ["step time median / p99 / max (closed loop, Python call included)",
                              "samples with an active bound (QP solved)", "OSQP iterations (median)",
                              "QPs not certified exact"]
        times["value"] += [f"{np.median(tt):.0f} / {np.percentile(tt, 99):.0f} / {tt.max():.0f} us",
                           f"{state.qp_solved} of {tt.size}",
                           f"{np.median(state.iterations):.0f}" if state.iterations else "-", str(state.uncertified)]
    if reference_error is not None:
        times["quantity"].append("first move vs the exact reference (DAQP), max over the scan, of the input range")
        times["value"].append(f"{reference_error:.1e}")
    text = (f"`{mpc.name}`: linear MPC on the fitted modal model (ZOH, the one-sample computation delay as a "
            "state), weights in modal coordinates, the DARE's terminal cost, input-disturbance states for "
            "offset-free tracking (docs/mpc.md). While no bound is active it equals its unconstrained linear "
            "equivalent (observer + LQR, stored as `Ak..Dk` in the controller file), whose loop on the stage is "
            "checked against the pole placement's specification. The bounded scan: the feedforward reaches the force "
            "bound in the acceleration phases; pole placement is clipped to the same bounds, without and with an "
            "observer-based anti-windup. Benchmark against do-mpc, OSQP on the sparse formulation and DAQP: "
            "`python -m bench.run --only mpc` (docs/benchmarks.md).")
    fig = bounded_scan(scans)
    figures = [save_figure(fig, Path(out_dir) / "mpc_bounded_scan.png")] if out_dir is not None else [fig]
    report.add_section(title, text, table=design)
    report.add_section(f"{title}: linear equivalent on the stage", "", table=targets)
    report.add_section(f"{title}: bounded scan against pole placement", "", table=scan_rows, figures=figures,
                       captions=["scan-axis error and the most loaded plant input against its bound"])
    return report.add_section(f"{title}: step time", "", table=times)
