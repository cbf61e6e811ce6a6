"""The nonlinear effects of the library: detected on the detection lines and in the time domain.

* ``quantization``: the measured outputs lie on a lattice ``k * resolution`` (an encoder's
  counts); found from the sample values themselves, the resolution being the lattice step.
* ``friction`` and ``force_ripple``: a nonlinear force on a rigid-body mode puts output power on
  the non-excited lines of a random-odd (or odd) multisine. The gate is an F-test of that power
  against the noise floor (:attr:`workbench.frf.FRF.detection_level` over
  :attr:`~workbench.frf.FRF.detection_floor`, per output, Bonferroni over outputs and line sets).
  Past the gate, the force is named by regression in the time domain, on the period means: the
  output the nominal model cannot explain from the measured input, ``E = Y - G_0 U`` at every
  bin, is regressed on the response ``h_a(z) F(z)`` of a modal force on rigid mode ``a`` with
  ``F`` the spectrum of a feature of that mode's motion: ``-tanh(v / v_s)`` (friction, one level
  per velocity scale of a scan) or ``sin, cos(2 pi q / p)`` (ripple, per pitch of a scan). The
  motion comes from the data: ``q_r = C_r^+ (Y - G_flex U)`` (a force on a rigid mode does not
  enter the flexible ones), ``v = j w q`` within the excited band. The feature with the best
  information-criterion gain names the effect. A friction's level and velocity scale are then
  fitted by simulation: the rigid mode driven by the measured input (period means) with the
  candidate friction, its force's response compared with ``E`` (output error). Velocity scales
  below ``level / fs`` cannot be told apart (the simulator limits the force to ``|v| fs`` first);
  the result then says ``velocity_scale_resolved: false`` and the scale is an upper bound.

A full multisine has no detection lines: friction and ripple cannot be told from a linear
effect there, and are not named (a note says so).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.stats

from .. import effects as fx
from ..io import jsonable
from ..models import ModalModel, StateSpaceModel

__all__ = ["NONLINEAR_EFFECTS", "NonlinearFinding", "NonlinearAnalysis", "nonlinear_analysis", "lattice_step",
           "distortion_test", "band_distortion"]

NONLINEAR_EFFECTS = ("friction", "force_ripple", "quantization")


@dataclass(frozen=True, eq=False)
class NonlinearFinding:
    name: str
    effect: fx.Effect
    parameters: dict
    parameter_std: dict
    statistic: float
    p_value: float


@dataclass(frozen=True, eq=False)
class NonlinearAnalysis:
    """Detection-line distortion per output, the lattice test, the force regressions."""

    distortion: tuple[dict, ...]
    distorted: bool
    lattice: tuple[float, ...]
    findings: tuple[NonlinearFinding, ...]
    candidates: tuple[dict, ...]
    notes: tuple[str, ...] = field(default=())
    bands: tuple[dict, ...] = field(default=())
    band_distorted: bool = False

    def as_dict(self) -> dict:
        return {"distortion": list(self.distortion), "distorted": self.distorted,
                "lattice_step": jsonable(self.lattice),
                "findings": [f.name for f in self.findings], "candidates": list(self.candidates),
                "notes": list(self.notes), "band_distorted": self.band_distorted,
                "distorted_bands": [b for b in self.bands if b["significant"]]}


# -- quantization ---------------------------------------------------------------------------------
def lattice_step(x: np.ndarray, *, min_share: float = 0.999) -> float:
    """The step ``d`` of the lattice ``k * d`` the values ``x`` lie on (NaN if none).

    The candidate step is the smallest gap between distinct values (robust to float rounding);
    it is accepted when ``x / d`` is within ``1e-6`` of an integer for ``min_share`` of the
    samples and the values take fewer distinct levels than a quarter of the samples.

    Examples
    --------
    >>> round(lattice_step(0.5 * np.round(np.random.default_rng(0).normal(0, 10, 1000) / 0.5)), 6)
    0.5
    >>> bool(np.isnan(lattice_step(np.random.default_rng(0).normal(0, 1, 1000))))
    True
    """
    x = np.asarray(x, float).reshape(-1)
    x = x[np.isfinite(x)]
    if x.size < 16:
        return float("nan")
    u = np.unique(x)
    if u.size > x.size / 4 or u.size < 2:
        return float("nan")
    gaps = np.diff(u)
    scale = np.max(np.abs(u))
    gaps = gaps[gaps > 1e-9 * scale]
    if gaps.size == 0:
        return float("nan")
    d = float(np.min(gaps))
    k = x / d
    share = float(np.mean(np.abs(k - np.round(k)) < 1e-6 * np.maximum(1.0, np.abs(k))))
    return d if share >= min_share else float("nan")


# -- the detection-line gate ------------------------------------------------------------------------
def _ratio_test(ratio: np.ndarray, d1: int, d2: int) -> tuple[float, float, int, float]:
    """The distortion test of one output on ``n`` bins' power ratios ``ratio`` ``(n,)`` (each F(d1,
    d2) without distortion): their mean as a z-score against the F law's mean and variance over
    ``n``, and the largest ratio as an F variable with a Bonferroni factor ``n``. Returns the
    mean, its z, the index of the largest ratio and the p-value (twice the smaller of the two)."""
    n = ratio.size
    mu = d2 / (d2 - 2)
    var = 2 * d2**2 * (d1 + d2 - 2) / (d1 * (d2 - 2) ** 2 * (d2 - 4))
    r = float(np.mean(ratio))
    z = (r - mu) / np.sqrt(var / n)
    k = int(np.argmax(ratio))
    p_line = min(1.0, n * float(scipy.stats.f.sf(ratio[k], d1, d2)))
    return r, float(z), k, min(1.0, 2 * min(float(scipy.stats.norm.sf(z)), p_line))


def distortion_test(frf, alpha: float) -> tuple[list[dict], bool]:
    """Per output and line set (odd detection / even), the mean over the lines of the output
    power over its noise floor, and a one-sided test of it.

    For a linear system a line's ratio is ``F(2 n_exp, 2 n_exp (P - 1))``-distributed (the
    power of the mean of ``n_exp`` experiments over the variance estimated from ``P`` periods),
    so the mean of ``n`` lines has mean ``d2 / (d2 - 2)`` and the variance of the F law over
    ``n`` (the mean of the ratios, not the ratio of the sums, keeps the noisiest lines, e.g. the
    leakage of a low-frequency disturbance, from deciding); distortion confined to a few lines
    (a force at low frequency) is caught by the largest ratio, tested as an F variable with a
    Bonferroni factor ``n``. A set's p-value is twice the smaller of the two; ``True`` when any
    is significant at ``alpha`` (Bonferroni over the sets and outputs).
    """
    rows = []
    n_exp = 1 if frf.Y_lines is None else frf.Y_lines.shape[2]
    P = int(frf.n_periods)
    d1, d2 = 2 * n_exp, 2 * n_exp * (P - 1)
    if d2 <= 4:
        return rows, False
    tests = []
    for kind, level, floor, lines in (("odd", frf.detection_level, frf.detection_floor, frf.detection_lines),
                                      ("even", frf.even_level, frf.even_floor, frf.even_lines)):
        n = int(np.size(lines))
        if n < 4:
            continue
        ratio = np.asarray(level) / np.maximum(np.asarray(floor), 1e-300)
        f = np.asarray(lines) * frf.fs / frf.period
        for a, name in enumerate(frf.output_names):
            r, z, k, p = _ratio_test(ratio[:, a], d1, d2)
            tests.append(p)
            rows.append({"lines": kind, "output": name, "n_lines": n, "ratio": r, "z": z,
                         "worst_line_hz": float(f[k]), "worst_ratio": float(ratio[k, a]), "p_value": p})
    level = alpha / max(len(tests), 1)
    return rows, bool(tests) and min(tests) < level


def band_distortion(dataset, frf, alpha: float, *, bands_hz=None) -> tuple[list[dict], bool]:
    """Distortion per band and output on every non-excited bin of the period means (any multisine).

    The bins of one period that hold no excitation (the detection lines of a random-odd grid,
    the harmonics above the excited band up to the Nyquist frequency, the lines below it) carry
    only noise for a linear system; a nonlinearity puts its periodic distortion there. Per band
    (``bands_hz``; default: below the excited band, the check bands of :mod:`workbench.fit.sml`
    inside it, and octaves above it) and output, the mean of the ratios of the mean's power to
    the floor (F law per bin, as :func:`distortion_test`; the floor from the whole record's DFT
    on the ``2 (P - 1)`` bins either side of the bin, which hold noise and leakage as the mean
    does) is tested one-sided, and so is its largest ratio (Bonferroni over the bins); the level
    ``alpha`` is split over all.
    The 0 Hz bin and the bins next to the excited lines' lowest are left out (the transient).
    """
    from ..fit.sml import CHECK_BANDS_HZ

    n_tr = frf.n_transient
    per = dataset.periods()
    Yp = np.fft.rfft(np.asarray(per.y[:, n_tr:], float), axis=2)         # (n_exp, P, n_bins, l)
    n_exp, P = Yp.shape[:2]
    # the floor from the whole record's bins on either side of each bin (noise and leakage as in the
    # period mean; the period spread overstates it under a leaking disturbance)
    d1, d2 = 2 * n_exp, 4 * n_exp * (P - 1)
    if P < 2:
        return [], False
    N = dataset.period
    nb = Yp.shape[2]
    y_rec = np.asarray(per.y[:, n_tr:], float)
    Yf = np.fft.rfft(y_rec.reshape(n_exp, P * N, -1), axis=1) / P
    f = np.arange(nb) * dataset.fs / N
    excited = np.zeros(nb, bool)
    excited[np.asarray(frf.lines)] = True
    use = ~excited & (np.arange(nb) > 0) & (np.arange(nb) < N / 2)
    Ym = Yp.mean(axis=1)
    level = np.mean(np.abs(Ym) ** 2, axis=0)                              # (n_bins, l)
    side = np.concatenate([np.arange(1, P), -np.arange(1, P)])
    idx = np.clip(np.arange(nb)[:, None] * P + side[None, :], 1, Yf.shape[1] - 1)   # (n_bins, 2 (P - 1))
    floor = np.mean(np.abs(Yf[:, idx]) ** 2, axis=(0, 2))                            # (n_bins, l)
    ratio = level / np.maximum(floor, 1e-300)
    f_lo, f_hi = float(np.min(frf.f_hz)), float(np.max(frf.f_hz))
    if bands_hz is None:
        edges = [e for e in CHECK_BANDS_HZ if f_lo < e < f_hi]
        inside = list(zip([f_lo] + edges, edges + [f_hi]))
        above, e = [], f_hi
        while e < dataset.fs / 2 - 1e-9:
            above.append((e, min(2 * e, dataset.fs / 2)))
            e = 2 * e
        bands_hz = [(0.0, f_lo)] + inside + above
    rows, tests = [], []
    for lo, hi in bands_hz:
        sel = use & (f > lo) & (f <= hi)
        n = int(np.count_nonzero(sel))
        if n < 4:
            continue
        r_b = ratio[sel]
        for a, name in enumerate(frf.output_names):
            r, _, k, p = _ratio_test(r_b[:, a], d1, d2)
            tests.append(p)
            rows.append({"band_hz": [float(lo), float(hi)], "output": name, "n_bins": n, "ratio": r,
                         "worst_hz": float(f[sel][k]), "worst_ratio": float(r_b[k, a]), "p_value": p,
                         "where": "inside" if lo >= f_lo and hi <= f_hi else ("below" if hi <= f_lo else "above")})
    lev = alpha / max(len(tests), 1)
    for r in rows:
        r["significant"] = bool(r["p_value"] < lev)
    return rows, bool(rows) and min(tests) < lev


# -- the force regression ---------------------------------------------------------------------------
def _force_response(model: ModalModel, i: int, f_hz: np.ndarray, dt: float) -> np.ndarray:
    """ZOH response (l,) per bin from a modal acceleration held per sample on mode ``i``."""
    ss = dataclasses.replace(model, input_delay=None).to_statespace()
    B = np.zeros((ss.n_states, 1))
    B[2 * i + 1, 0] = 1.0
    one = StateSpaceModel(ss.A, B, ss.C, np.zeros((ss.n_outputs, 1)), 0.0)
    return one.c2d(dt).frequency_response(f_hz)[:, :, 0]


def _friction_shape(v: np.ndarray, vs: float, level: float, fs: float) -> np.ndarray:
    """Friction force over its level: ``-tanh(v / vs)``, limited as the simulator limits it
    (``|f| <= |v| fs``, what stops the motion within one sample) once the level is known."""
    mag = np.tanh(np.abs(v) / vs)
    if level > 0:
        mag = np.minimum(mag, np.abs(v) * fs / level)
    return -np.sign(v) * mag


def _period_spectra(dataset, n_transient: int):
    per = dataset.periods()
    Yp = np.fft.rfft(per.y[:, n_transient:], axis=2)                 # (n_exp, P, n_bins, l)
    Up = np.fft.rfft(per.u[:, n_transient:], axis=2)
    return Yp, Up


def _features_fit(E, H, Phi, w, n_nuisance: int):
    """Weighted least squares of ``E`` (n_exp, nb, l) on ``H Phi_j`` (Phi (n_exp, nb, k)); the
    first ``n_nuisance`` features are linear terms (not counted in the gain)."""
    def design(Ph):
        X = H[None, :, :, None] * Ph[:, :, None, :]                  # (n_exp, nb, l, k)
        A = (X * np.sqrt(w)[None, :, :, None]).reshape(-1, Ph.shape[2])
        return np.concatenate([A.real, A.imag])

    b = (E * np.sqrt(w)[None]).reshape(-1)
    b = np.concatenate([b.real, b.imag])
    A0 = design(Phi[:, :, :n_nuisance])
    t0, *_ = np.linalg.lstsq(A0, b, rcond=None)
    r0 = b - A0 @ t0
    A = design(Phi)
    theta, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = b - A @ theta
    cov = np.linalg.pinv(A.T @ A)
    k = n_nuisance
    return theta[k:], float(r0 @ r0), float(r @ r), cov[k:, k:]


def _simulated_friction_force(a_t: np.ndarray, level: float, vs: float, fs: float, n_warm: int = 2) -> np.ndarray:
    """Friction force on one rigid mode driven by the modal acceleration ``a_t`` (n_exp, N) of one
    period, repeated ``n_warm + 1`` times from rest, as the simulator computes it (evaluated at
    the start of each sample and held, limited to ``|v| fs``); the last period's force."""
    h = 1.0 / fs
    n_exp, N = a_t.shape
    v = np.zeros(n_exp)
    out = np.empty((n_exp, N))
    for rep in range(n_warm + 1):
        for k in range(N):
            f = -np.sign(v) * np.minimum(level * np.tanh(np.abs(v) / vs), np.abs(v) * fs)
            if rep == n_warm:
                out[:, k] = f
            v = v + h * (a_t[:, k] + f)
    return out


def _refine_friction(prep: dict, r: int, level0: float, vs0: float, fs: float) -> tuple[float, float, np.ndarray]:
    """Friction level and velocity scale fitted by simulating the rigid mode on the measured input
    (output error of the force's response against ``E``); returns them and their covariance
    (of ``log level``, ``log vs``)."""
    E, w, H, use = prep["E"], prep["w"], prep["H"][r], prep["use"]
    a_t = prep["a_t"][:, :, r]
    sw = np.sqrt(w)[None]

    def resid(x):
        f = _simulated_friction_force(a_t, float(np.exp(x[0])), float(np.exp(x[1])), fs)
        pred = H[None] * np.fft.rfft(f, axis=1)[:, use, None]
        d = (E - pred) * sw
        return np.concatenate([d.real.reshape(-1), d.imag.reshape(-1)])

    best = None
    for vs in (vs0, 1e-3 * vs0, 1e-2 * prep["v_rms"][r]):
        try:
            sol = scipy.optimize.least_squares(resid, [np.log(level0), np.log(vs)], method="trf", x_scale=1.0,
                                               diff_step=1e-3, max_nfev=30)
        except ValueError:
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    J = best.jac
    cov = np.linalg.pinv(J.T @ J)
    return float(np.exp(best.x[0])), float(np.exp(best.x[1])), cov


def _regressions(dataset, frf, model: ModalModel, n_transient: int) -> list[dict]:
    N, fs = dataset.period, dataset.fs
    Yp, Up = _period_spectra(dataset, n_transient)
    Y, U = Yp.mean(axis=1), Up.mean(axis=1)                          # (n_exp, n_bins, .)
    P = Yp.shape[1]
    nb = Y.shape[1]
    bins = np.arange(nb)
    f = bins * fs / N
    f_top = float(np.max(frf.f_hz))
    use = (bins > 0) & (f <= f_top) & (bins < N / 2)
    dt = 1.0 / fs
    G0 = model.to_statespace().c2d(dt).frequency_response(f[use])
    flex = model.indices("flexible")
    rig = [int(i) for i in model.indices("rigid") if model.omega[i] == 0]
    if not rig:
        return []
    Gflex = model.select(flex).to_statespace().c2d(dt).frequency_response(f[use]) if flex.size else 0.0
    Yu, Uu = Y[:, use], U[:, use]
    E = Yu - np.einsum("kab,jkb->jka", G0, Uu)
    # weights: the variance of E's period mean from the period spread of Y_p - G_0 U_p
    Ep = Yp[:, :, use] - np.einsum("kab,jpkb->jpka", G0, Up[:, :, use])
    var = (np.sum(np.abs(Ep - E[:, None]) ** 2, axis=1) / ((P - 1) * P)).mean(axis=0)   # (nb_use, l)
    w = 1.0 / np.maximum(var, 1e-300)
    # rigid coordinates from the data
    Cr = model.c_q[:, rig]
    pinv = np.linalg.pinv(Cr)
    Yr = Y.copy()
    Yr[:, use] = Yu - (np.einsum("kab,jkb->jka", Gflex, Uu) if flex.size else 0.0)
    Yr[:, ~use] = 0.0
    Yr[:, 0] = Y[:, 0]
    Qr = np.einsum("ra,jka->jkr", pinv, Yr)                           # (n_exp, nb, n_rig)
    q_t = np.fft.irfft(Qr, n=N, axis=1)
    v_t = np.fft.irfft(Qr * (2j * np.pi * f)[None, :, None], n=N, axis=1)
    u_t = np.fft.irfft(U, n=N, axis=1)                                # period-mean measured input
    prep = {"E": E, "w": w, "use": use, "N": N, "a_t": np.einsum("jkb,rb->jkr", u_t, model.b[rig]),
            "H": [_force_response(model, i, f[use], dt) for i in rig],
            "v_rms": [float(np.sqrt(np.mean(v_t[:, :, r] ** 2))) for r in range(len(rig))]}
    out = []
    n_real = 2 * E.size
    for r, i in enumerate(rig):
        H = prep["H"][r]
        q, v = q_t[:, :, r], v_t[:, :, r]
        v_rms = float(np.sqrt(np.mean(v**2))) or 1e-300
        lin = np.fft.rfft(np.stack([q, v], axis=2), axis=1)[:, use]     # stiffness and damping terms
        best = None
        for vs in v_rms * np.logspace(-5, -0.5, 10):
            level = 0.0
            for _ in range(4):           # the simulator holds |f| <= |v| fs: the feature depends on the level
                Phi = np.concatenate([lin, np.fft.rfft(_friction_shape(v, vs, level, fs), axis=1)[:, use, None]],
                                     axis=2)
                theta, rss0, rss1, cov = _features_fit(E, H, Phi, w, 2)
                if theta[0] <= 0:
                    break
                level = float(theta[0])
            if theta[0] <= 0:
                continue
            if best is None or rss1 < best[2]:
                best = (vs, theta, rss1, rss0, cov)
        if best is not None:
            vs, theta, rss1, rss0, cov = best
            gain = rss0 - rss1
            out.append({"effect": "friction", "axis": model.mode_names[i], "statistic": gain, "n_params": 2,
                        "score": gain - 2 * np.log(n_real), "p_value": float(scipy.stats.chi2.sf(gain, 2)),
                        "parameters": {"axis": model.mode_names[i], "force": float(theta[0]),
                                       "velocity_scale": float(vs)},
                        "parameter_std": {"force": float(np.sqrt(cov[0, 0]))}, "_refine": (prep, r)})
        span = float(np.ptp(q)) or 1e-300
        best = None
        for pitch in span * np.logspace(-2.5, np.log10(0.5), 36):
            ang = 2 * np.pi * q / pitch
            Phi = np.concatenate([lin, np.fft.rfft(np.stack([np.sin(ang), np.cos(ang)], axis=2), axis=1)[:, use]],
                                 axis=2)
            theta, rss0, rss1, cov = _features_fit(E, H, Phi, w, 2)
            if best is None or rss1 < best[2]:
                best = (pitch, theta, rss1, rss0, cov)
        pitch, theta, rss1, rss0, cov = best
        gain = rss0 - rss1
        amp = float(np.hypot(theta[0], theta[1]))
        g = np.array([theta[0], theta[1]]) / max(amp, 1e-300)
        out.append({"effect": "force_ripple", "axis": model.mode_names[i], "statistic": gain, "n_params": 3,
                    "score": gain - 3 * np.log(n_real), "p_value": float(scipy.stats.chi2.sf(gain, 3)),
                    "parameters": {"axis": model.mode_names[i], "amplitude": amp, "pitch": float(pitch),
                                   "phase_rad": float(np.arctan2(theta[1], theta[0]))},
                    "parameter_std": {"amplitude": float(np.sqrt(max(g @ cov @ g, 0.0)))}})
    return out


def nonlinear_analysis(frf, dataset, model: ModalModel, *, alpha: float = 0.001,
                       effects=NONLINEAR_EFFECTS) -> NonlinearAnalysis:
    """Detect and name the nonlinear effects of the library (see the module docstring)."""
    notes: list[str] = []
    findings: list[NonlinearFinding] = []
    candidates: list[dict] = []
    lattice = ()
    if dataset is not None and "quantization" in effects:
        lattice = tuple(lattice_step(dataset.y[..., a]) for a in range(dataset.n_outputs))
        if any(np.isfinite(d) for d in lattice):
            res = np.array([d if np.isfinite(d) else 0.0 for d in lattice])
            if np.all(res > 0):
                eff = fx.Quantization(res if np.ptp(res) > 0 else float(res[0]))
                params = {"resolution": res.tolist(), "outputs": list(frf.output_names)}
                n = int(dataset.y[..., 0].size)
                findings.append(NonlinearFinding("quantization", eff, params, {"resolution": [0.0] * res.size},
                                                 float(n), 0.0))
                candidates.append({"effect": "quantization", "score": float(n), "p_value": 0.0, "n_params": res.size,
                                   "significant": True, "parameters": params,
                                   "note": f"all {n} samples of every output on the lattice"})
            else:
                notes.append("quantization: only some outputs lie on a lattice "
                             f"({[n for n, d in zip(frf.output_names, lattice) if np.isfinite(d)]})")
    rows, distorted = distortion_test(frf, alpha)
    if not rows:
        notes.append("the data have no detection lines (a full multisine): friction and force ripple "
                     "cannot be told from a linear effect and were not tested")
    wanted = [e for e in ("friction", "force_ripple") if e in effects]
    if distorted and wanted and dataset is not None and not findings:
        regs = [r for r in _regressions(dataset, frf, model, frf.n_transient) if r["effect"] in wanted]
        level = alpha / max(len(regs), 1)
        for r in regs:
            r["significant"] = bool(r["p_value"] < level and r["score"] > 0)
        candidates.extend(sorted(regs, key=lambda r: -r["score"]))
        sig = [r for r in regs if r["significant"]]
        if sig:
            w = max(sig, key=lambda r: r["score"])
            p = w["parameters"]
            if w["effect"] == "friction":
                prep, r = w["_refine"]
                level, vs, cov = _refine_friction(prep, r, p["force"], p["velocity_scale"], dataset.fs)
                # below |v| = level / fs the simulator's limit acts before tanh: smaller scales look the same
                resolved = bool(vs > 2.0 * level / dataset.fs)
                p = {"axis": p["axis"], "force": level, "velocity_scale": vs, "velocity_scale_resolved": resolved}
                w["parameters"] = p
                w["parameter_std"] = {"force": level * float(np.sqrt(max(cov[0, 0], 0.0))),
                                      "velocity_scale": vs * float(np.sqrt(max(cov[1, 1], 0.0))) if resolved else None}
                eff = fx.CoulombFriction(p["axis"], p["force"], p["velocity_scale"])
            else:
                eff = fx.ForceRipple(p["axis"], p["amplitude"], p["pitch"])
            findings.append(NonlinearFinding(w["effect"], eff, p, w["parameter_std"], float(w["statistic"]),
                                             float(w["p_value"])))
        else:
            notes.append("nonlinear distortion on the detection lines that neither friction nor force ripple "
                         "on a rigid-body mode explains")
    elif distorted and findings:
        notes.append("distortion on the detection lines, explained by the quantization found")
    candidates = [{k: v for k, v in c.items() if not k.startswith("_")} for c in candidates]
    bands, band_distorted = band_distortion(dataset, frf, alpha) if dataset is not None else ([], False)
    if band_distorted:
        sig = [b for b in bands if b["significant"]]
        notes.append("distortion on the non-excited bins: " + "; ".join(
            f"{b['output']} {b['band_hz'][0]:.0f}-{b['band_hz'][1]:.0f} Hz ({b['where']}, x{b['ratio']:.3g})"
            for b in sig[:8]))
    return NonlinearAnalysis(tuple(rows), bool(distorted), lattice, tuple(findings), tuple(candidates), tuple(notes),
                             tuple(bands), bool(band_distorted))
