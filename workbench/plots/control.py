"""Control figures: loop Bode (L, S, T per axis), singular values of S, closed-loop poles as
natural frequency vs damping (:func:`damping_map`), scan error with MA / MSD; and the demo
report's control section. The s-plane pole map is :func:`workbench.plots.modal.pole_map`.

Functions take computed data (a :class:`~workbench.analysis.LoopResponse`, poles, a
:class:`~workbench.servo.ScanResult`) and draw; they never design or simulate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from . import save_figure
from ._common import continuous_poles, db, figure_axes, pole_sets

__all__ = ["loop_bode", "sensitivity_sigma", "loop_nyquist", "loop_shaping", "damping_map", "scan_error",
           "add_control_section"]


def _responses(resp):
    return resp if isinstance(resp, (list, tuple)) else [resp]


def _s_limit(limit_db: float | None) -> float:
    """``limit_db``, or the specification's default ``||S||inf`` limit."""
    from ..specification import Specification

    return Specification().s_max_db if limit_db is None else float(limit_db)


def loop_bode(resp, fig=None, *, labels=None, limit_db: float | None = None):
    """Per-axis magnitude of ``L_ii``, ``S_ii`` and ``T_ii`` (one panel per axis).

    ``resp`` is one :class:`~workbench.analysis.LoopResponse` or a list of them (overlaid,
    named by ``labels``).
    """
    rs = _responses(resp)
    lim = _s_limit(limit_db)
    labels = labels or ([""] if len(rs) == 1 else [f"controller {i + 1}" for i in range(len(rs))])
    l = rs[0].L.shape[1]
    fig = fig or Figure(figsize=(11, 6.5))
    fig.clear()
    axes = fig.subplots(2, (l + 1) // 2, sharex=True, squeeze=False).ravel()
    axes[0].set_xscale("log")        # once for the shared axes (semilogx per line re-scales all of them)
    styles = ["-", "--", ":", "-."]
    for k, (r, lab) in enumerate(zip(rs, labels)):
        ls = styles[k % len(styles)]
        for i in range(l):
            ax = axes[i]
            ax.plot(r.f_hz, db(r.L[:, i, i]), ls, color="C0", label=f"L {lab}".strip() if i == 0 else None)
            ax.plot(r.f_hz, db(r.S[:, i, i]), ls, color="C3", label=f"S {lab}".strip() if i == 0 else None)
            ax.plot(r.f_hz, db(r.T[:, i, i]), ls, color="C2", label=f"T {lab}".strip() if i == 0 else None)
    for i in range(l):
        ax = axes[i]
        name = rs[0].output_names[i] if rs[0].output_names else f"y{i + 1}"
        ax.set_title(name)
        ax.axhline(0, color="k", lw=0.5)
        ax.axhline(lim, color="0.6", lw=0.5, ls="--", label=f"{lim:g} dB limit" if i == 0 else None)
        ax.set_ylim(-60, 40)
        ax.grid(True, which="both", lw=0.3)
    for ax in axes[l:]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7, loc="lower left")
    fig.supxlabel("frequency [Hz]")
    fig.supylabel("magnitude [dB]")
    fig.tight_layout()
    return fig


def sensitivity_sigma(resp, ax=None, *, labels=None, limit_db: float | None = None):
    """Singular values of ``S`` over frequency, with the ``limit_db`` line (default: the
    specification's ``||S||inf`` limit)."""
    rs = _responses(resp)
    limit_db = _s_limit(limit_db)
    labels = labels or (["S"] if len(rs) == 1 else [f"controller {i + 1}" for i in range(len(rs))])
    fig, ax = figure_axes(ax)
    for k, (r, lab) in enumerate(zip(rs, labels)):
        sv = r.sigma_S
        ax.semilogx(r.f_hz, db(sv[:, 0]), color=f"C{k}", label=f"{lab} sigma_max")
        ax.semilogx(r.f_hz, db(sv[:, 1:]), color=f"C{k}", lw=0.5, alpha=0.6)
    ax.axhline(limit_db, color="k", ls="--", lw=0.7, label=f"{limit_db:g} dB limit")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("singular values of S [dB]")
    ax.set_ylim(-60, 20)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    return fig


def _limit_circle(ax, limit_db: float | None) -> None:
    """The unit circle around -1 and, for ``limit_db``, the circle ``|1 + L| = 10^(-limit/20)``
    (outside it ``|S| <= limit``)."""
    t = np.linspace(0, 2 * np.pi, 200)
    ax.plot(-1 + np.cos(t), np.sin(t), "k:", lw=0.6)
    if limit_db is not None:
        r = 10 ** (-limit_db / 20)
        ax.plot(-1 + r * np.cos(t), r * np.sin(t), color="C3", lw=0.8, label=f"|S| = {limit_db:g} dB")
    ax.plot([-1], [0], "k+", ms=8)


def loop_nyquist(resp, fig=None, *, radius: float = 3.0, limit_db: float | None = None):
    """Nyquist plots near -1: each loop's ``L_ii`` (left) and the characteristic loci, the
    eigenvalues of ``L`` per frequency (right, the MIMO loop), with the unit circle around -1
    and the circle of ``|S| = limit_db`` (a locus outside it keeps that loop's ``|S|`` below
    the limit; default: the specification's ``||S||inf`` limit)."""
    limit_db = _s_limit(limit_db)
    fig = fig or Figure(figsize=(10, 4.5), layout="constrained")
    axes = fig.subplots(1, 2)
    L = np.asarray(resp.L)
    names = list(resp.output_names) or [f"loop {i + 1}" for i in range(L.shape[1])]
    for i, name in enumerate(names):
        axes[0].plot(L[:, i, i].real, L[:, i, i].imag, lw=0.8, label=name)
    eig = np.linalg.eigvals(L)
    for j in range(eig.shape[1]):
        axes[1].plot(eig[:, j].real, eig[:, j].imag, ".", ms=1.0, color=f"C{j % 10}")
    for ax, title in zip(axes, ("loops L_ii", "characteristic loci (eigenvalues of L)")):
        _limit_circle(ax, limit_db)
        ax.set_xlim(-radius, radius)
        ax.set_ylim(-radius, radius)
        ax.set_aspect("equal")
        ax.grid(True, lw=0.3)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("Re")
    axes[0].set_ylabel("Im")
    axes[0].legend(fontsize=7)
    return fig


def loop_shaping(resp, fig=None, *, limit_db: float | None = None, t_max_db: float | None = None,
                 radius: float = 2.5):
    """The loop-shaping view of one loop (a :class:`~workbench.analysis.LoopResponse`, on a model
    or a measured FRF), six panels: the singular values of ``S`` and ``T`` with their limits; the
    controller's singular values (its roll-off); each loop ``L_ii`` and the characteristic loci
    near -1 with the ``|S| = limit_db`` circle; the Gershgorin ratio of every loop
    (:func:`workbench.analysis.gershgorin_ratio`: below 1, the loops can be judged one at a
    time); the diagonal of the plant's relative gain array (square plants)."""
    from ..analysis import gershgorin_ratio, relative_gain_array

    limit_db = _s_limit(limit_db)
    fig = fig or Figure(figsize=(13, 7.5), layout="constrained")
    fig.clear()
    ax = fig.subplots(2, 3).ravel()
    f = np.asarray(resp.f_hz)
    names = list(resp.output_names) or [f"loop {i + 1}" for i in range(resp.L.shape[1])]
    sS = resp.sigma_S
    sT = np.linalg.svd(resp.T, compute_uv=False)
    ax[0].semilogx(f, db(sS[:, 0]), color="C3", label="sigma_max(S)")
    ax[0].semilogx(f, db(sS[:, -1]), color="C3", lw=0.5)
    ax[0].semilogx(f, db(sT[:, 0]), color="C2", label="sigma_max(T)")
    ax[0].semilogx(f, db(sT[:, -1]), color="C2", lw=0.5)
    ax[0].axhline(limit_db, color="C3", ls="--", lw=0.7, label=f"||S|| limit {limit_db:g} dB")
    if t_max_db is not None:
        ax[0].axhline(t_max_db, color="C2", ls="--", lw=0.7, label=f"||T|| limit {t_max_db:g} dB")
    ax[0].set_ylim(-80, 20)
    ax[0].set_title("closed loop: singular values of S and T", fontsize=9)
    sK = np.linalg.svd(resp.K, compute_uv=False)
    ax[1].semilogx(f, db(sK[:, 0]), color="C0", label="sigma_max(K)")
    ax[1].semilogx(f, db(sK[:, -1]), color="C0", lw=0.5, label="sigma_min(K)")
    ax[1].set_title("controller: singular values (roll-off)", fontsize=9)
    L = np.asarray(resp.L)
    eig = np.linalg.eigvals(L)
    ax[2].plot(eig.real.ravel(), eig.imag.ravel(), ".", ms=0.6, color="0.75", label="characteristic loci")
    for i, name in enumerate(names):
        ax[2].plot(L[:, i, i].real, L[:, i, i].imag, lw=0.8, label=name)
    _limit_circle(ax[2], limit_db)
    ax[2].set_xlim(-radius, radius)
    ax[2].set_ylim(-radius, radius)
    ax[2].set_aspect("equal")
    ax[2].set_title("Nyquist near -1", fontsize=9)
    g = gershgorin_ratio(L)
    for i, name in enumerate(names):
        ax[3].loglog(f, np.maximum(g[:, i], 1e-6), lw=0.8, label=name)
    ax[3].axhline(1.0, color="k", ls="--", lw=0.7)
    ax[3].set_ylim(1e-4, 1e2)
    ax[3].set_title("interaction: Gershgorin ratio of I + L (< 1: loops one at a time)", fontsize=9)
    G = np.asarray(resp.G)
    if G.shape[1] == G.shape[2]:
        try:
            lam = np.abs(np.diagonal(relative_gain_array(G), axis1=1, axis2=2))
            for i, name in enumerate(names):
                ax[4].semilogx(f, lam[:, i], lw=0.8, label=name)
        except np.linalg.LinAlgError:
            ax[4].text(0.5, 0.5, "G singular", transform=ax[4].transAxes, ha="center")
        ax[4].axhline(1.0, color="k", ls="--", lw=0.7)
        ax[4].set_ylim(0, 3)
        ax[4].set_title("plant: |diagonal of the relative gain array|", fontsize=9)
    else:
        ax[4].set_visible(False)
    for i, name in enumerate(names):
        ax[5].semilogx(f, db(L[:, i, i]), lw=0.8, label=name)
    ax[5].axhline(0, color="k", lw=0.5)
    ax[5].set_ylim(-80, 80)
    ax[5].set_title("open loops |L_ii|", fontsize=9)
    for a in (ax[0], ax[1], ax[3], ax[4], ax[5]):
        a.grid(True, which="both", lw=0.3)
        a.set_xlabel("frequency [Hz]")
    ax[2].grid(True, lw=0.3)
    for a in ax:
        if a.get_visible():
            a.legend(fontsize=6)
    return fig


def damping_map(poles, fs: float, ax=None, *, band_hz=(750.0, 1250.0), labels=None, min_damping: float = 0.1):
    """Closed-loop poles as natural frequency (Hz) vs damping, band and damping limit marked.

    ``poles`` are z-plane poles (an array, or a list of arrays overlaid) of a loop sampled at
    ``fs`` Hz, mapped to the s-plane by ``s = fs log z``; poles at ``z = 0`` and conjugates
    with negative imaginary part are left out.
    """
    sets = pole_sets(poles)
    labels = labels or (["closed-loop poles"] if len(sets) == 1 else [f"controller {i + 1}" for i in range(len(sets))])
    fig, ax = figure_axes(ax)
    for k, (z, lab) in enumerate(zip(sets, labels)):
        s = continuous_poles(z[(z.imag >= 0) & (np.abs(z) > 1e-12)], fs)
        wn = np.abs(s)
        zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1.0), 1.0)
        ax.semilogx(wn / (2 * np.pi), zeta, "x" if k == 0 else "+", color=f"C{k}", label=lab)
    bands = () if band_hz is None else (tuple(band_hz) if np.ndim(band_hz) == 2 else (tuple(band_hz),))
    band_label = "flexible band " + ", ".join(f"{a:.0f}-{b:.0f}" for a, b in bands) + " Hz"
    for j, (lo, hi) in enumerate(bands):
        ax.axvspan(lo, hi, color="C1", alpha=0.12, label=band_label if j == 0 else None)
    ax.axhline(min_damping, color="k", ls="--", lw=0.7, label=f"damping limit {min_damping:g}")
    ax.set_xlabel("natural frequency [Hz]")
    ax.set_ylabel("damping ratio")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    return fig


def scan_error(scans, fig=None, *, labels=None):
    """Scan-axis servo error over time with MA and MSD over the constant-velocity part, and the
    cumulative RMS of the error there over frequency (the square root of its cumulative power
    spectrum, :func:`workbench.servo.cumulative_power_spectrum`: which frequencies make the error)."""
    ss = scans if isinstance(scans, (list, tuple)) else [scans]
    labels = labels or [s_.axis_name for s_ in ss]
    fig = fig or Figure(figsize=(9, 8.5))
    fig.clear()
    ax1, ax2, ax3 = fig.subplots(3, 1)
    ax2.sharex(ax1)
    ax3.set_xscale("log")
    for k, (s_, lab) in enumerate(zip(ss, labels)):
        ax1.plot(s_.t, s_.e[:, s_.axis], color=f"C{k}", lw=0.8, label=f"{lab} error")
        t = s_.t[s_.index]
        ax2.plot(t, s_.ma, color=f"C{k}", label=f"{lab} MA (max {s_.ma_max:.2g})")
        ax2.plot(t, s_.msd, "--", color=f"C{k}", label=f"{lab} MSD (max {s_.msd_max:.2g})")
        f, cps = s_.cps
        ax3.plot(f[1:], np.sqrt(cps[1:]), color=f"C{k}", lw=1.0, label=f"{lab} (rms {np.sqrt(cps[-1]):.2g})")
    ax3.set_xlabel("frequency [Hz]")
    ax3.set_ylabel("cumulative rms [stage units]")
    ax3.grid(True, which="both", lw=0.3)
    ax3.legend(fontsize=7)
    sp = ss[0].setpoint
    cv = sp.t[sp.constant_velocity]
    for ax in (ax1, ax2):
        ax.axvspan(cv[0], cv[-1], color="0.9", zorder=0)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7)
    ax1.set_ylabel(f"error {ss[0].axis_name} [stage units]")
    ax2.set_ylabel("MA / MSD")
    ax2.set_xlabel("time [s]")
    ax3.set_title("the error over the constant-velocity part: cumulative rms from low to high frequency", fontsize=9)
    fig.tight_layout()
    return fig


def add_control_section(report, designs: dict, out_dir=None, *, fs: float | None = None, stage=None,
                        title: str = "Control", scans: dict | None = None):
    """Add a section comparing controllers on the stage to a :class:`workbench.report.Report`.

    Parameters
    ----------
    report : workbench.report.Report
    designs : dict of name -> (LinearController, LoopResponse, LoopMetrics, z-poles)
        Computed beforehand (e.g. with :func:`workbench.analysis.loop_response`,
        :func:`~workbench.analysis.loop_metrics`, :func:`~workbench.analysis.closed_loop_poles`).
    out_dir : path, optional
        Where the figures go (default: the report's figure handling).
    scans : dict of name -> ScanResult, optional
        Scan results (MA / MSD) per controller.
    """
    names = list(designs)
    rows = []
    for name in names:
        K, resp, m, _ = designs[name]
        xo = m.crossover_hz
        s = (scans or {}).get(name)
        pm = getattr(m, "phase_margin_deg", None)
        dm = getattr(m, "disk_margin_mimo", float("nan"))
        rows.append([name, f"{np.nanmin(xo[:3]):.0f}", f"{m.S_peak_db:.2f}",
                     f"{np.nanmin(pm):.1f}" if pm is not None else "-", f"{dm:.3f}", "yes" if m.stable else "NO",
                     f"{m.min_flexible_damping:.3f}", ", ".join(f"{v:.1f}" for v in m.SG_peak_db),
                     f"{s.msd_max:.3g}" if s is not None else "-", f"{s.ma_max:.3g}" if s is not None else "-"])
    bands = getattr(designs[names[0]][2], "flexible_bands_hz", None) or (designs[names[0]][2].flexible_band_hz,)
    band_text = ", ".join(f"{lo:.0f}-{hi:.0f}" for lo, hi in bands)
    header = ["controller", "min crossover x,y,z [Hz]", "S peak [dB]", "min phase margin [deg]",
              "disk margin (all loops) [1]", "stable", f"damping {band_text} Hz [1]",
              "S*G peaks [dB]", "scan MSD [stage units]", "scan MA [stage units]"]
    figs = {
        "control_loop_bode": loop_bode([designs[n][1] for n in names], labels=names),
        "control_sigma_S": sensitivity_sigma([designs[n][1] for n in names], labels=names),
        "control_poles": damping_map([designs[n][3] for n in names], fs or 1.0 / designs[names[0]][0].dt,
                                     labels=names, band_hz=bands),
    }
    figs["control_loop_shaping"] = loop_shaping(designs[names[0]][1])
    if scans:
        figs["control_scan"] = scan_error([scans[n] for n in names if n in scans],
                                          labels=[n for n in names if n in scans])
    text = ("Controllers closed on the simulated stage (ZOH, one sample of computation delay). "
            "Crossover: first `|L_ii| = 1`; S peak: `||S||inf`, the largest singular value of S; damping: smallest "
            f"damping ratio of the closed-loop poles in {band_text} Hz (the stage's flexible modes +/- 20 %, "
            "observer poles included); phase margin: loop at a time; disk margin: balanced, all loops at once; "
            "S*G: process sensitivity peaks at the flexible modes; MA / MSD: scan error on y over the "
            "exposure window (docs/controller.md).")
    figures = list(figs.values())
    if out_dir is not None:  # write the PNGs now and hand the report their paths
        figures = [save_figure(fig, Path(out_dir) / f"{name}.png") for name, fig in figs.items()]
    captions = ["|L|, |S|, |T| per axis", "singular values of S", "closed-loop poles: frequency vs damping",
                f"loop shaping of {names[0]}: sigma(S), sigma(T), the controller's roll-off, Nyquist with the "
                f"{_s_limit(None):g} dB circle, interaction (Gershgorin ratio, relative gain array), open loops",
                "scan error, MA and MSD, and the error's cumulative rms over frequency"][:len(figures)]
    return report.add_section(title, text, table=[header] + rows, figures=figures, captions=captions)
