"""The library of linear candidate effects: named augmentations of the modal model.

Each candidate is one effect of :mod:`workbench.effects` with its physical parameters free and
everything else fixed: the nominal modal model and the effects found before it. The augmented
model is the stage's own linear model, ``Stage(model, effects).linear_model()``, sampled with
the exact zero-order hold (fractional delays and actuator states included), so a candidate
describes the data the way the simulated stage produces them.

=====================  ===========================  ==========================================
library name           effect                        free parameters (scaled)
=====================  ===========================  ==========================================
``time_delay``         :class:`InputDelay`           the delay in samples (all inputs)
``actuator_lag``       :class:`ActuatorLowpass`      log10 of the cut-off (all inputs)
``gain_error``         :class:`ActuatorGainError`    one input's gain - 1 (one candidate per input)
``sensor_crosstalk``   :class:`SensorCrosstalk`      the off-diagonal entries of X, ``y = (I + X) y``
``mode_shift``         :class:`ModeShift`            log frequency and damping scale (per flexible mode)
``parasitic_stiffness``:class:`ParasiticStiffness`  log frequency and damping (per rigid mode)
``extra_mode``         :class:`ExtraMode`            log frequency, log damping, ``b``, ``c_q``
``input_delay``        :class:`InputDelay`           one input's delay in samples (per input)
``input_lag``          :class:`ActuatorLowpass`      log10 of one input's cut-off (per input)
``sensor_gain``        :class:`SensorCrosstalk`      one output's gain - 1 (diagonal ``X``, per output)
=====================  ===========================  ==========================================

The crosstalk is sparse: its entries are chosen one after the other by the likelihood-ratio gain
of the linearised fit, while the next entry's gain passes the level (at least one entry); its
p-value is Bonferroni-corrected for that choice (times the number of entry sets of its size).

Starting values come from the residual: a scan over the one nonlinear parameter (delay,
cut-off, frequency) of each candidate, and for an extra mode the peaks of the per-line
residual with a rank-one fit of ``G_hat - G`` there.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import effects as fx
from ..models import ModalModel
from ..stage import Stage
from .lines import GapLines

__all__ = ["Candidate", "Context", "linear_candidates", "stage_response", "LINEAR_EFFECTS"]

#: The linear effects of the library, in the order they are tried.
_STRUCTURE = (fx.ExtraMode, fx.ParasiticStiffness, fx.ModeShift)

LINEAR_EFFECTS = ("time_delay", "actuator_lag", "gain_error", "sensor_crosstalk", "mode_shift",
                  "parasitic_stiffness", "extra_mode", "input_delay", "input_lag", "sensor_gain")


def stage_response(model: ModalModel, effects, f_hz: np.ndarray, dt: float) -> np.ndarray:
    """ZOH response at ``f_hz`` of the stage ``model`` with the linear ``effects`` applied."""
    lin = tuple(e for e in effects if e.group in ("modal", "actuator"))
    stage = Stage(model, lin)
    if any(isinstance(e, fx.ActuatorLowpass) for e in lin):
        return stage.linear_model().c2d(dt).frequency_response(f_hz)
    return stage.linear_modal().zoh_response(f_hz, dt)       # the same, mode by mode


@dataclass(frozen=True, eq=False)
class Context:
    """What a candidate is built on: the lines, the nominal model and the effects found so far."""

    lines: GapLines
    model: ModalModel
    found: tuple
    G: np.ndarray                      # response of model + found at the lines

    @property
    def dt(self) -> float:
        return 1.0 / self.lines.fs

    def response(self, extra) -> np.ndarray:
        return stage_response(self.model, self.found + tuple(extra), self.lines.f_hz, self.dt)

    def current_modal(self) -> ModalModel:
        """The nominal modal model with the modal-form effects found so far (for names, modes)."""
        return Stage(self.model, tuple(e for e in self.found if e.group == "modal")).linear_modal()

    def structural(self) -> ModalModel:
        """The nominal modes with the mode changes found so far (extra modes, stiffness, shifts),
        before the input and output chains (delay, low-pass, gains, crosstalk)."""
        return Stage(self.model, tuple(e for e in self.found if isinstance(e, _STRUCTURE))).linear_modal()

    def mode_response(self, mode: ModalModel) -> np.ndarray:
        """Response of the modes ``mode`` through the input and output chains found so far.

        The stage's response is a sum over its modes with a common chain, so changing or
        adding a mode changes the response by the difference of two such terms.
        """
        chain = tuple(e for e in self.found if e.group in ("modal", "actuator") and not isinstance(e, _STRUCTURE))
        return stage_response(mode, chain, self.lines.f_hz, self.dt)


@dataclass(frozen=True, eq=False)
class Candidate:
    """One candidate effect with its free parameters (see the module docstring).

    ``build(x)`` gives the effect for the scaled parameters ``x``; ``physical(x)`` the named
    physical values reported; ``fast(x, G)``, when set, the response from the current one
    without rebuilding the stage (exact for effects that multiply the response by constant
    matrices).
    """

    effect: str
    target: str
    labels: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    starts: tuple[np.ndarray, ...]
    build: Callable[[np.ndarray], fx.Effect]
    physical: Callable[[np.ndarray], dict]
    fast: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    #: How many structures of this size the candidate was chosen among (its p-value is multiplied
    #: by it: a sparse crosstalk's entries picked as the best of ``l (l - 1)``).
    selection: int = 1

    @property
    def n_params(self) -> int:
        return len(self.labels)

    @property
    def title(self) -> str:
        return f"{self.effect}({self.target})" if self.target else self.effect

    def response(self, ctx: Context, x: np.ndarray) -> np.ndarray:
        if self.fast is not None:
            return self.fast(x, ctx.G)
        return ctx.response((self.build(x),))


def _scan(ctx: Context, build, grid, fixed=()) -> np.ndarray:
    """Cost of ``build(x)`` for each ``x`` of ``grid`` (an invalid point costs inf)."""
    out = np.full(len(grid), np.inf)
    for i, x in enumerate(grid):
        try:
            out[i] = ctx.lines.cost(ctx.response(tuple(fixed) + (build(np.atleast_1d(x)),)))
        except Exception:  # noqa: BLE001 - a scan point outside an effect's domain is skipped
            continue
    return out


def _best(grid, costs, n: int = 2) -> list:
    """The ``n`` lowest local minima of a scan."""
    c = np.asarray(costs)
    idx = [i for i in range(len(c)) if np.isfinite(c[i]) and (i == 0 or c[i] <= c[i - 1])
           and (i == len(c) - 1 or c[i] <= c[i + 1])]
    idx = sorted(idx, key=lambda i: c[i])[:n]
    return [np.atleast_1d(np.asarray(grid[i], float)) for i in idx]


# -- the candidates ---------------------------------------------------------------------------------
def _delay(ctx: Context, max_samples: float) -> Candidate:
    fs, m = ctx.lines.fs, ctx.lines.m

    def build(x):
        return fx.InputDelay(float(x[0]) / fs)

    grid = np.arange(0.0, max_samples + 1e-9, 0.25)
    starts = _best(grid, _scan(ctx, build, grid))
    return Candidate("time_delay", "", ("delay_samples",), np.array([0.0]), np.array([max_samples]),
                     tuple(starts), build, lambda x: {"seconds": float(x[0]) / fs, "samples": float(x[0]),
                                                       "inputs": m})


def _lag(ctx: Context) -> Candidate:
    f_top = float(ctx.lines.f_hz.max())
    lo, hi = np.log10(0.1 * f_top), np.log10(30.0 * f_top)

    def build(x):
        return fx.ActuatorLowpass(float(10.0 ** x[0]))

    grid = np.linspace(lo, hi, 24)
    starts = _best(grid, _scan(ctx, build, grid))
    return Candidate("actuator_lag", "", ("log10_cutoff_hz",), np.array([lo]), np.array([hi]), tuple(starts),
                     build, lambda x: {"cutoff_hz": float(10.0 ** x[0])})


def _gain(ctx: Context, j: int) -> Candidate:
    m, name = ctx.lines.m, ctx.lines.input_names[j]

    def gains(x):
        g = np.ones(m)
        g[j] = 1.0 + float(x[0])
        return g

    def fast(x, G):
        return G * gains(x)[None, None, :]

    return Candidate("gain_error", name, (f"gain_{name}-1",), np.array([-0.8]), np.array([3.0]),
                     (np.zeros(1),), lambda x: fx.ActuatorGainError(gains(x)),
                     lambda x: {"input": name, "gain": 1.0 + float(x[0])}, fast)


def _crosstalk(ctx: Context, level: float) -> Candidate:
    import scipy.stats

    l, lines = ctx.lines.l, ctx.lines
    names = lines.output_names
    pairs = [(a, b) for a in range(l) for b in range(l) if a != b]
    r0 = lines.residual(ctx.G)
    h = 1e-4
    J = np.empty((r0.size, len(pairs)))
    for i, (a, b) in enumerate(pairs):
        Gp = ctx.G.copy()
        Gp[:, a, :] += h * ctx.G[:, b, :]
        J[:, i] = (lines.residual(Gp) - r0) / h

    def rss(cols):
        if not cols:
            return float(r0 @ r0)
        A = J[:, cols]
        x, *_ = np.linalg.lstsq(A, -r0, rcond=None)
        e = r0 + A @ x
        return float(e @ e)

    threshold = max(float(scipy.stats.chi2.isf(level, 1)), float(np.log(lines.n_real)))
    chosen: list[int] = []
    current = rss(chosen)
    while len(chosen) < len(pairs):
        trial = [(rss(chosen + [i]), i) for i in range(len(pairs)) if i not in chosen]
        best, i = min(trial)
        if chosen and (current - best) * lines.lr_scale < threshold:
            break
        chosen.append(i)
        current = best
    sel = [pairs[i] for i in chosen]
    labels = tuple(f"X[{names[a]},{names[b]}]" for a, b in sel)

    def matrix(x):
        X = np.zeros((l, l))
        for (a, b), v in zip(sel, x):
            X[a, b] = v
        return X

    def fast(x, G):
        return (np.eye(l) + matrix(x)) @ G

    A = J[:, chosen]
    x0, *_ = np.linalg.lstsq(A, -r0, rcond=None)
    k = len(labels)
    return Candidate("sensor_crosstalk", "", labels, np.full(k, -0.5), np.full(k, 0.5),
                     (np.clip(x0, -0.4, 0.4), np.zeros(k)), lambda x: fx.SensorCrosstalk(matrix(x)),
                     lambda x: {"matrix": matrix(x).tolist(),
                                "entries": [[names[a], names[b], float(v)] for (a, b), v in zip(sel, x)]}, fast,
                     selection=math.comb(len(pairs), k))


def _sensor_gain(ctx: Context, a: int) -> Candidate:
    l, name = ctx.lines.l, ctx.lines.output_names[a]

    def X(x):
        out = np.zeros((l, l))
        out[a, a] = float(x[0])
        return out

    def fast(x, G):
        out = G.copy()
        out[:, a, :] *= 1.0 + float(x[0])
        return out

    return Candidate("sensor_gain", name, (f"gain_{name}-1",), np.array([-0.8]), np.array([3.0]), (np.zeros(1),),
                     lambda x: fx.SensorCrosstalk(X(x)), lambda x: {"output": name, "gain": 1.0 + float(x[0])}, fast)


def _input_delay(ctx: Context, j: int, max_samples: float) -> Candidate:
    fs, m, name = ctx.lines.fs, ctx.lines.m, ctx.lines.input_names[j]

    def build(x):
        tau = np.zeros(m)
        tau[j] = float(x[0]) / fs
        return fx.InputDelay(tau)

    grid = np.arange(0.0, max_samples + 1e-9, 0.5)
    starts = _best(grid, _scan(ctx, build, grid))
    return Candidate("input_delay", name, (f"delay_samples_{name}",), np.array([0.0]), np.array([max_samples]),
                     tuple(starts), build, lambda x: {"input": name, "seconds": float(x[0]) / fs,
                                                       "samples": float(x[0])})


def _input_lag(ctx: Context, j: int) -> Candidate:
    f_top = float(ctx.lines.f_hz.max())
    name = ctx.lines.input_names[j]
    lo, hi = np.log10(0.1 * f_top), np.log10(30.0 * f_top)

    def build(x):
        return fx.ActuatorLowpass(float(10.0 ** x[0]), inputs=(name,))

    grid = np.linspace(lo, hi, 12)
    starts = _best(grid, _scan(ctx, build, grid))
    return Candidate("input_lag", name, (f"log10_cutoff_hz_{name}",), np.array([lo]), np.array([hi]), tuple(starts),
                     build, lambda x: {"input": name, "cutoff_hz": float(10.0 ** x[0])})


def _mode_shift(ctx: Context, name: str, max_shift: float) -> Candidate:
    lo = np.array([np.log(1 - max_shift), np.log(0.1)])
    hi = np.array([np.log(1 + max_shift), np.log(10.0)])

    def build(x):
        return fx.ModeShift(name, frequency_scale=float(np.exp(x[0])), damping_scale=float(np.exp(x[1])))

    modal = ctx.structural()
    i = modal.mode_names.index(name)
    one = modal.select([i])
    base = ctx.mode_response(one)

    def fast(x, G):
        new = dataclasses.replace(one, omega=one.omega * np.exp(x[0]), zeta=one.zeta * np.exp(x[1]))
        return G - base + ctx.mode_response(new)

    zeta = max(float(modal.zeta[i]), 1e-4)
    step = min(zeta, max_shift / 20)
    grid_f = np.arange(lo[0], hi[0] + 1e-12, step)
    grid = [np.array([g, 0.0]) for g in grid_f]
    starts = _best(grid, [ctx.lines.cost(fast(x, ctx.G)) for x in grid], n=3)
    return Candidate("mode_shift", name, (f"log_frequency_scale_{name}", f"log_damping_scale_{name}"), lo, hi,
                     tuple(starts), build,
                     lambda x: {"mode": name, "frequency_scale": float(np.exp(x[0])),
                                "damping_scale": float(np.exp(x[1])),
                                "frequency_hz": float(np.exp(x[0]) * modal.frequency_hz[i]),
                                "damping": float(np.exp(x[1]) * modal.zeta[i])}, fast)


def _parasitic(ctx: Context, axis: str, f_lo: float, f_hi: float) -> Candidate:
    lo = np.array([np.log(f_lo), np.log(1e-3)])
    hi = np.array([np.log(f_hi), np.log(2.0)])

    def build(x):
        return fx.ParasiticStiffness(axis, float(np.exp(x[0])), float(np.exp(x[1])))

    modal = ctx.structural()
    one = modal.select([modal.mode_names.index(axis)])
    base = ctx.mode_response(one)

    def fast(x, G):
        w = 2 * np.pi * np.exp(x[0])
        new = dataclasses.replace(one, omega=np.array([w]), zeta=np.array([np.exp(x[1])]))
        return G - base + ctx.mode_response(new)

    grid = [np.array([g, np.log(0.05)]) for g in np.linspace(lo[0], hi[0], 18)]
    starts = _best(grid, [ctx.lines.cost(fast(x, ctx.G)) for x in grid])
    return Candidate("parasitic_stiffness", axis, (f"log_frequency_hz_{axis}", f"log_damping_{axis}"), lo, hi,
                     tuple(starts), build,
                     lambda x: {"axis": axis, "frequency_hz": float(np.exp(x[0])),
                                "damping": float(np.exp(x[1]))}, fast)


def _zoh_mode(f_hz: np.ndarray, w0: float, zeta: float, dt: float) -> np.ndarray:
    """ZOH response of ``1 / (s^2 + 2 zeta w0 s + w0^2)`` at ``f_hz``."""
    from ..models import zoh

    A = np.array([[0.0, 1.0], [-w0 * w0, -2 * zeta * w0]])
    Ad, Bd = zoh(A, np.array([[0.0], [1.0]]), dt)
    z = np.exp(2j * np.pi * f_hz * dt)
    out = np.empty(f_hz.size, complex)
    for k, zk in enumerate(z):
        out[k] = np.linalg.solve(zk * np.eye(2) - Ad, Bd)[0, 0]
    return out


def _extra_mode_starts(ctx: Context, n_peaks: int = 3) -> list[tuple[float, float, np.ndarray, np.ndarray]]:
    """Peaks of the per-line residual and a rank-one mode fitted to ``G_hat - G`` at each."""
    lines = ctx.lines
    f, dt = lines.f_hz, ctx.dt
    z = lines.line_cost(ctx.G) / lines.line_mean
    kernel = np.ones(3) / 3
    zs = np.convolve(z, kernel, mode="same")
    order = np.argsort(zs)[::-1]
    peaks: list[float] = []
    for k in order:
        if len(peaks) >= n_peaks or zs[k] < 2.0:
            break
        if all(abs(f[k] - p) > 0.05 * p for p in peaks):
            peaks.append(float(f[k]))
    out = []
    D = lines.G_hat - ctx.G
    for fp in peaks:
        sel = np.abs(f - fp) <= max(0.08 * fp, 3 * (f[1] - f[0]) if f.size > 1 else 1.0)
        best = None
        for zeta in (0.003, 0.01, 0.03, 0.1):
            for scale in (0.98, 1.0, 1.02):
                w0 = 2 * np.pi * fp * scale
                h = _zoh_mode(f[sel], w0, zeta, dt)
                R = np.einsum("k,kab->ab", h.conj(), D[sel]) / np.sum(np.abs(h) ** 2)
                U, s, Vh = np.linalg.svd(R.real)
                c, b = U[:, 0] * np.sqrt(s[0]), Vh[0] * np.sqrt(s[0])
                res = np.sum(np.abs(D[sel] - h[:, None, None] * np.outer(c, b)[None]) ** 2)
                if best is None or res < best[0]:
                    best = (res, w0 / (2 * np.pi), zeta, b, c)
        out.append(best[1:])
    return out


def _extra_mode(ctx: Context, f_lo: float, f_hi: float) -> Candidate | None:
    starts_raw = _extra_mode_starts(ctx)
    if not starts_raw:
        return None
    l, m = ctx.lines.l, ctx.lines.m
    # scale: the first start's rms; the largest |c_q| entry is fixed (b c^T is what is identifiable)
    f0, z0, b0, c0 = starts_raw[0]
    ref = int(np.argmax(np.abs(c0)))
    free_c = [a for a in range(l) if a != ref]
    c_ref = float(c0[ref])
    sb = max(float(np.sqrt(np.mean(b0**2))), 1e-300)
    sc = max(abs(c_ref), 1e-300)

    def unpack(x):
        b = x[2:2 + m] * sb
        c = np.empty(l)
        c[ref] = c_ref
        c[free_c] = x[2 + m:] * sc
        return float(np.exp(x[0])), float(np.exp(x[1])), b, c

    def build(x):
        fh, zeta, b, c = unpack(x)
        return fx.ExtraMode(fh, zeta, b, c)

    starts = []
    for fh, zeta, b, c in starts_raw:
        # rescale so that c[ref] keeps its fixed value (b c^T unchanged)
        if abs(c[ref]) < 1e-12 * max(np.max(np.abs(c)), 1e-300):
            continue
        k = c[ref] / c_ref
        b, c = b * k, c / k
        starts.append(np.concatenate([[np.log(fh), np.log(zeta)], b / sb, c[free_c] / sc]))
    labels = ("log_frequency_hz", "log_damping") + tuple(f"b_{n}" for n in ctx.lines.input_names) + tuple(
        f"c_q_{ctx.lines.output_names[a]}" for a in free_c)
    k = len(labels)
    lo = np.concatenate([[np.log(f_lo), np.log(1e-4)], np.full(k - 2, -np.inf)])
    hi = np.concatenate([[np.log(f_hi), np.log(0.9)], np.full(k - 2, np.inf)])

    def physical(x):
        fh, zeta, b, c = unpack(x)
        return {"frequency_hz": fh, "damping": zeta, "b": b.tolist(), "c_q": c.tolist()}

    nominal = ctx.structural()
    basis_of: dict[tuple[float, float], np.ndarray] = {}

    def basis(fh: float, zeta: float) -> np.ndarray:
        """``Q[f, j, :]``: the chained response of the mode with ``b = e_j`` and one unit output.

        The mode's response is bilinear in ``b`` and ``c_q`` (the chains are linear), so a
        finite-difference step in ``b`` or ``c_q`` reuses the basis of its frequency and damping.
        """
        key = (fh, zeta)
        if key not in basis_of:
            if len(basis_of) > 64:
                basis_of.clear()
            modes = ModalModel(np.full(m, 2 * np.pi * fh), np.full(m, zeta), np.eye(m), np.eye(m),
                               np.zeros((m, m)), input_delay=nominal.input_delay,
                               input_names=nominal.input_names,
                               output_names=tuple(f"basis_{j}" for j in range(m)))
            basis_of[key] = ctx.mode_response(modes)
        return basis_of[key]

    def fast(x, G):
        fh, zeta, b, c = unpack(x)
        return G + np.einsum("a,j,fjk->fak", c, b, basis(fh, zeta))

    return Candidate("extra_mode", "", labels, lo, hi, tuple(starts), build, physical, fast)


def linear_candidates(ctx: Context, *, effects=LINEAR_EFFECTS, max_delay_samples: float = 8.0,
                      max_mode_shift: float = 0.15, max_parasitic_hz: float = 100.0,
                      alpha: float = 0.001) -> list[Candidate]:
    """Every linear candidate of ``effects`` on ``ctx`` (per input / mode / axis variants)."""
    out: list[Candidate] = []
    modal = ctx.current_modal()
    f = ctx.lines.f_hz
    for name in effects:
        if name == "time_delay":
            out.append(_delay(ctx, max_delay_samples))
        elif name == "actuator_lag":
            out.append(_lag(ctx))
        elif name == "gain_error":
            out.extend(_gain(ctx, j) for j in range(ctx.lines.m))
        elif name == "sensor_crosstalk" and ctx.lines.l > 1:
            out.append(_crosstalk(ctx, alpha / (ctx.lines.l * (ctx.lines.l - 1))))
        elif name == "sensor_gain":
            out.extend(_sensor_gain(ctx, a) for a in range(ctx.lines.l))
        elif name == "input_delay" and ctx.lines.m > 1:
            out.extend(_input_delay(ctx, j, max_delay_samples) for j in range(ctx.lines.m))
        elif name == "input_lag" and ctx.lines.m > 1:
            out.extend(_input_lag(ctx, j) for j in range(ctx.lines.m))
        elif name == "mode_shift":
            out.extend(_mode_shift(ctx, modal.mode_names[i], max_mode_shift) for i in modal.indices("flexible"))
        elif name == "parasitic_stiffness":
            lo = max(0.25 * float(f.min()), 0.05)
            out.extend(_parasitic(ctx, modal.mode_names[i], lo, max_parasitic_hz)
                       for i in modal.indices("rigid") if modal.omega[i] == 0)
        elif name == "extra_mode":
            cand = _extra_mode(ctx, max(0.5 * float(f.min()), 0.1), 0.5 * ctx.lines.fs)
            if cand is not None:
                out.append(cand)
    return out
