"""Closed-loop test data for the gap workflow made outside the workbench's stage and simulator.

The plant is written down here as physics: the paper's modal parameters (``omega``, ``zeta``,
``b``, ``c_q``, ``c_v``: the data of :func:`workbench.models.paper_model`, not its code) as
second-order ODEs, with the effect put into them (a filter state on one input, a spring force
``k3 q^3`` on a mode, an amplifier's saturation, a second-order sensor, ...). The continuous
system is integrated at ``n_sub`` sub-steps per sample (``scipy.linalg.expm`` of the whole
augmented system at the sub-step, the nonlinear forces held over a sub-step), sampled at
``fs``, and closed with the baseline controller (its output one sample after the measurement,
as on a real servo). Nothing on this path is shared with the gap candidates
(``Stage(model, effects).linear_model()``, the mode-by-mode ZOH response): another
discretisation, another state order, delays at sub-step resolution on any single input.

Conditions: ``"a"`` 8 kHz random-odd multisine, 40 Hz loop, measurement noise 1e-3 of each
output's rms; ``"b"`` 12 kHz full multisine, 60 Hz loop, noise 5e-4; ``"c"`` as ``"a"`` with a
band-limited full multisine (2 Hz-1 kHz: the harmonics above it free); both with the first-order
20 Hz force disturbance of :mod:`tests.realistic` (std 1e-4 input units) and the short periods
of :data:`tests.realistic.SHORT_PERIODS` (5 periods, the first a transient).

:func:`true_response` is the sampled response of the linear physics (the fine discretisation
lifted to the sample rate, delays included exactly), for the FRF gap to the truth.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.signal

from workbench.baseline import baseline_controller
from workbench.data import Dataset
from workbench.experiment import ExperimentConfig, design_excitation
from workbench.models import paper_model
from workbench.stage import Stage

CONDITIONS = {
    "a": dict(fs=8000.0, period=2000, band=(2.0, 3500.0), grid="random-odd", bandwidth_hz=40.0, noise=1e-3),
    "b": dict(fs=12000.0, period=1500, band=(2.0, 4000.0), grid="full", bandwidth_hz=60.0, noise=5e-4),
    "c": dict(fs=8000.0, period=2000, band=(2.0, 1000.0), grid="full", bandwidth_hz=40.0, noise=1e-3),
}
DISTURBANCE_STD = 1e-4
DISTURBANCE_HZ = 20.0
N_SUB = 8
#: Rms of the x and y rigid coordinates in the nominal runs (stage units), per condition.
Q_RMS = {"a": (0.034, 0.0087), "b": (0.011, 0.0037), "c": (0.034, 0.0087)}


@dataclass(frozen=True, eq=False)
class Physics:
    """The true plant: modes, input and output chains, nonlinear forces (see the module).

    ``input_filters`` / ``output_filters``: ``(channel, num, den)`` continuous transfer functions
    (``num``, ``den`` in descending powers of ``s``); ``delay_sub``: delay of each input in
    sub-steps; ``input_map``: a static map of the command (saturation, dead zone), vectorised;
    ``forces``: ``(mode index, kind, a, b)`` with kind ``"cubic"`` (force ``-a q^3``),
    ``"friction"`` (``-a tanh(v / b)``) or ``"clearance"`` (a spring ``a`` that engages beyond a
    gap ``b``: ``-a sign(q) max(|q| - b, 0)``), modal accelerations.
    """

    omega: np.ndarray
    zeta: np.ndarray
    b: np.ndarray
    c_q: np.ndarray
    c_v: np.ndarray
    input_gain: np.ndarray
    output_matrix: np.ndarray
    delay_sub: np.ndarray
    input_filters: tuple = ()
    output_filters: tuple = ()
    input_map: object = None
    forces: tuple = ()
    label: str = "none"
    linear: bool = True
    notes: dict = field(default_factory=dict)

    @classmethod
    def nominal(cls) -> Physics:
        m = paper_model()
        return cls(np.array(m.omega, float), np.array(m.zeta, float), np.array(m.b, float), np.array(m.c_q, float),
                   np.array(m.c_v, float), np.ones(m.n_inputs), np.eye(m.n_outputs), np.zeros(m.n_inputs, int))

    @property
    def n_modes(self) -> int:
        return self.omega.size

    def replace(self, **kw) -> Physics:
        return dataclasses.replace(self, **kw)


# -- the linear system -----------------------------------------------------------------------------
def _ss(num, den):
    A, B, C, D = scipy.signal.tf2ss(num, den)
    return np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C), np.atleast_2d(D)


def continuous(ph: Physics):
    """``(A, B_u, B_d, B_f, C)``: states ``[q, q', input filters, output filters]``; inputs the
    command after the static map (``B_u``), the disturbance force (``B_d``, at the plant input
    after the input chain) and the modal forces (``B_f``)."""
    n, m, l = ph.n_modes, ph.b.shape[1], ph.c_q.shape[0]
    W2, Z2 = np.diag(ph.omega**2), np.diag(2 * ph.zeta * ph.omega)
    # input chain: per input, gain then filters in series -> (Ai, Bi, Ci, Di) from u (m) to plant force (m)
    blocks = []
    for j in range(m):
        Aj, Bj, Cj, Dj = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[ph.input_gain[j]]])
        for ch, num, den in ph.input_filters:
            if ch != j:
                continue
            Af, Bf, Cf, Df = _ss(num, den)
            nj = Aj.shape[0]
            Aj = np.block([[Aj, np.zeros((nj, Af.shape[0]))], [Bf @ Cj, Af]])
            Bj = np.vstack([Bj, Bf @ Dj])
            Cj = np.hstack([Df @ Cj, Cf])
            Dj = Df @ Dj
        blocks.append((Aj, Bj, Cj, Dj))
    ni = sum(b[0].shape[0] for b in blocks)
    Ai, Bi, Ci, Di = np.zeros((ni, ni)), np.zeros((ni, m)), np.zeros((m, ni)), np.zeros((m, m))
    s = 0
    for j, (Aj, Bj, Cj, Dj) in enumerate(blocks):
        k = Aj.shape[0]
        Ai[s:s + k, s:s + k], Bi[s:s + k, j], Ci[j, s:s + k], Di[j, j] = Aj, Bj[:, 0], Cj[0], Dj[0, 0]
        s += k
    # output filters on the continuous outputs y_c = c_q q + c_v q'
    Cy = np.hstack([ph.c_q, ph.c_v])
    outs = []
    for ch, num, den in ph.output_filters:
        outs.append((ch,) + _ss(num, den))
    no = sum(o[1].shape[0] for o in outs)
    nx = 2 * n + ni + no
    A = np.zeros((nx, nx))
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n, :n], A[n:2 * n, n:2 * n] = -W2, -Z2
    A[n:2 * n, 2 * n:2 * n + ni] = ph.b @ Ci
    A[2 * n:2 * n + ni, 2 * n:2 * n + ni] = Ai
    Bu = np.zeros((nx, m))
    Bu[n:2 * n] = ph.b @ Di
    Bu[2 * n:2 * n + ni] = Bi
    Bd = np.zeros((nx, m))
    Bd[n:2 * n] = ph.b
    Bf = np.zeros((nx, n))
    Bf[n:2 * n] = np.eye(n)
    C = np.zeros((l, nx))
    C[:, :2 * n] = Cy
    s = 2 * n + ni
    for ch, Ao, Bo, Co, Do in outs:
        k = Ao.shape[0]
        A[s:s + k, :2 * n] = Bo @ Cy[ch:ch + 1]
        A[s:s + k, s:s + k] = Ao
        C[ch] = 0.0
        C[ch, :2 * n] = Do[0, 0] * Cy[ch]
        C[ch, s:s + k] = Co[0]
        s += k
    return A, Bu, Bd, Bf, ph.output_matrix @ C


def _discrete(A, B, h):
    nx, nb = A.shape[0], B.shape[1]
    M = np.zeros((nx + nb, nx + nb))
    M[:nx, :nx], M[:nx, nx:] = A * h, B * h
    E = scipy.linalg.expm(M)
    return E[:nx, :nx], E[:nx, nx:]


# -- the closed-loop run ---------------------------------------------------------------------------
def _forces(ph: Physics, x: np.ndarray) -> np.ndarray:
    n = ph.n_modes
    f = np.zeros((x.shape[0], n))
    for i, kind, a, b in ph.forces:
        if kind == "cubic":
            f[:, i] -= a * x[:, i] ** 3
        elif kind == "friction":
            f[:, i] -= a * np.tanh(x[:, n + i] / b)
        elif kind == "clearance":
            q = x[:, i]
            f[:, i] -= a * np.sign(q) * np.maximum(np.abs(q) - b, 0.0)
        else:
            raise KeyError(kind)
    return f


def config(kind: str) -> ExperimentConfig:
    c = CONDITIONS[kind]
    return ExperimentConfig(fs=c["fs"], period=c["period"], band=c["band"], grid=c["grid"],
                            bandwidth_hz=c["bandwidth_hz"], n_periods=5, n_transient=1, noise=c["noise"])


def simulate(ph: Physics, kind: str, seed: int, *, disturbance: float = DISTURBANCE_STD,
             quantization: np.ndarray | None = None, level: float = 1.0) -> Dataset:
    """The closed-loop multisine experiment of condition ``kind`` on the physics ``ph``; ``level``
    scales the excitation (the noise and the disturbance stay as they are)."""
    cfg = config(kind)
    fs, N, P = cfg.fs, cfg.period, cfg.n_periods
    rng = np.random.default_rng(seed)
    design_rng, noise_rng = rng.spawn(2)
    nominal = paper_model()
    K = baseline_controller(nominal, fs, cfg.bandwidth_hz)       # the experimenter's controller
    exc = design_excitation(Stage(nominal), K, cfg, design_rng)   # and excitation, designed on the nominal model
    r1 = level * np.tile(exc.r1, (1, P, 1))
    n_exp, n_s, m = r1.shape
    noise_std = cfg.noise * exc.y_rms
    A, Bu, Bd, Bf, C = continuous(ph)
    h = 1.0 / (fs * N_SUB)
    Phi, Gam = _discrete(A, np.hstack([Bu, Bd, Bf]), h)
    step = np.vstack([Phi.T, Gam.T])                              # z = [x, u, d, f] @ step
    l = C.shape[0]
    # disturbance: white noise through a first-order 20 Hz low-pass at the sample rate, held
    a_d = np.exp(-2 * np.pi * DISTURBANCE_HZ / fs)
    w = noise_rng.normal(0.0, disturbance * np.sqrt(1 - a_d**2), (n_exp, n_s, m))
    d = scipy.signal.lfilter([1.0], [1.0, -a_d], w, axis=1)
    v = noise_rng.normal(0.0, 1.0, (n_exp, n_s, l)) * noise_std
    x = np.zeros((n_exp, A.shape[0]))
    xk = K.reset(n_exp)
    uc = np.zeros((n_exp, m))
    u_hist = np.zeros((n_exp, n_s, m))
    y = np.zeros((n_exp, n_s, l))
    delay = np.asarray(ph.delay_sub, int)
    cols = np.arange(m)
    imap = ph.input_map
    nl = bool(ph.forces)
    for k in range(n_s):
        yk = x @ C.T + v[:, k]
        if quantization is not None:
            yk = quantization * np.round(yk / quantization)
        y[:, k] = yk
        u_hist[:, k] = uc + r1[:, k]
        xk, uc = K.step(xk, yk)
        for s in range(N_SUB):
            g = k * N_SUB + s - delay
            idx = np.where(g >= 0, g // N_SUB, -1)
            us = np.where(idx >= 0, u_hist[:, np.maximum(idx, 0), cols], 0.0)
            if imap is not None:
                us = imap(us)
            f = _forces(ph, x) if nl else np.zeros((n_exp, ph.n_modes))
            x = np.concatenate([x, us, d[:, k], f], axis=1) @ step
    meta = {"kind": "closed-loop multisine experiment (independent physics)", "config": cfg.to_dict(),
            "transient_periods": 1, "seed": int(seed), "effect": ph.label, "noise_std": noise_std.tolist(),
            "level": float(level)}
    return Dataset(fs=fs, r=r1, u=u_hist, y=y, period=N, input_names=nominal.input_names,
                   output_names=nominal.output_names, reference_names=[f"r1.{s}" for s in nominal.input_names],
                   r_entry="input", metadata=meta)


def true_response(ph: Physics, f_hz, fs: float) -> np.ndarray:
    """Sampled response ``(n_f, l, m)`` of the linear physics (held input, delays at sub-steps)."""
    A, Bu, _, _, C = continuous(ph)
    h = 1.0 / (fs * N_SUB)
    Phi, Gam = _discrete(A, Bu, h)
    powers = [np.eye(A.shape[0])]
    for _ in range(N_SUB):
        powers.append(Phi @ powers[-1])
    PhiT = powers[N_SUB]
    z = np.exp(2j * np.pi * np.asarray(f_hz, float) / fs)
    nx, m = A.shape[0], Bu.shape[1]
    G1, G0, nj = np.zeros((nx, m)), np.zeros((nx, m)), np.zeros(m, int)
    for j in range(m):
        nj[j], r = divmod(int(ph.delay_sub[j]), N_SUB)
        for s in range(N_SUB):
            term = powers[N_SUB - 1 - s] @ Gam[:, j]
            if s >= r:
                G1[:, j] += term
            else:
                G0[:, j] += term
    out = np.empty((z.size, C.shape[0], m), complex)
    eye = np.eye(nx)
    for k, zk in enumerate(z):
        X = np.linalg.solve(zk * eye - PhiT, G1 + G0 / zk)
        out[k] = (C @ X) * zk ** (-nj.astype(float))[None, :]
    return out


# -- the effects, in the physics ---------------------------------------------------------------------
def _lowpass(fc):
    w = 2 * np.pi * fc
    return [w], [1.0, w]


def _second_order(f0, zeta):
    w = 2 * np.pi * f0
    return [w * w], [1.0, 2 * zeta * w, w * w]


def _notch(f0, depth, zeta):
    w = 2 * np.pi * f0
    return [1.0, 2 * zeta * depth * w, w * w], [1.0, 2 * zeta * w, w * w]


def effect(name: str, rng: np.random.Generator, kind: str) -> Physics:
    """The nominal physics with effect ``name`` in it, parameters drawn from ``rng`` (milder than the
    library tests': delays of 1-2 samples, gains of 5-12 %, crosstalk of 3-5 %, mode shifts of 2-5 %)."""
    ph = Physics.nominal()
    fs = CONDITIONS[kind]["fs"]
    m, l = ph.b.shape[1], ph.c_q.shape[0]
    j = int(rng.integers(m))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    if name == "none":
        return ph
    if name == "time_delay":
        dsub = int(rng.integers(N_SUB, 2 * N_SUB + 1) // (N_SUB // 2) * (N_SUB // 2))   # 1, 1.5 or 2 samples
        return ph.replace(delay_sub=np.full(m, dsub), label=name, notes={"samples": dsub / N_SUB})
    if name == "actuator_lag":
        fc = rng.uniform(1500.0, 5000.0)
        return ph.replace(input_filters=tuple((i,) + tuple(_lowpass(fc)) for i in range(m)), label=name,
                          notes={"cutoff_hz": fc})
    if name == "gain_error":
        g = np.ones(m)
        g[j] = 1 + sign * rng.uniform(0.05, 0.12)
        return ph.replace(input_gain=g, label=name, notes={"input": j, "gain": g[j]})
    if name == "sensor_crosstalk":
        X = np.zeros((l, l))
        a, b = rng.choice(l, 2, replace=False)
        X[a, b] = sign * rng.uniform(0.03, 0.05)
        return ph.replace(output_matrix=np.eye(l) + X, label=name, notes={"entry": [int(a), int(b)], "value": X[a, b]})
    if name == "mode_shift":
        i = 6 + int(rng.integers(2))
        om = ph.omega.copy()
        om[i] *= 1 + sign * rng.uniform(0.02, 0.05)
        return ph.replace(omega=om, label=name, notes={"mode": i, "scale": om[i] / ph.omega[i]})
    if name == "parasitic_stiffness":
        i = int(rng.integers(6))
        f0, z0 = rng.uniform(10.0, 25.0), rng.uniform(0.02, 0.2)
        om, ze = ph.omega.copy(), ph.zeta.copy()
        om[i], ze[i] = 2 * np.pi * f0, z0
        return ph.replace(omega=om, zeta=ze, label=name, notes={"axis": i, "frequency_hz": f0})
    if name == "extra_mode":
        f0 = rng.uniform(1300.0, 2700.0)
        return ph.replace(omega=np.append(ph.omega, 2 * np.pi * f0),
                          zeta=np.append(ph.zeta, rng.uniform(0.005, 0.03)), b=np.vstack([ph.b, rng.normal(0, 1e5, m)]),
                          c_q=np.hstack([ph.c_q, rng.normal(0, 0.5, (l, 1))]),
                          c_v=np.hstack([ph.c_v, np.zeros((l, 1))]), label=name, notes={"frequency_hz": f0})
    # -- outside the library
    if name == "input_notch":
        f0 = rng.uniform(400.0, 1500.0)
        return ph.replace(input_filters=((j,) + tuple(_notch(f0, 0.05, 0.1)),), label=name,
                          notes={"input": j, "frequency_hz": f0})
    if name == "input_lowpass":
        fc = rng.uniform(800.0, 2500.0)
        return ph.replace(input_filters=((j,) + tuple(_lowpass(fc)),), label=name, notes={"input": j, "cutoff_hz": fc})
    if name == "input_delay_one":
        dsub = int(rng.integers(1, 3)) * N_SUB
        dl = np.zeros(m, int)
        dl[j] = dsub
        return ph.replace(delay_sub=dl, label=name, notes={"input": j, "samples": dsub / N_SUB})
    if name == "output_gain":
        a = int(rng.integers(l))
        M = np.eye(l)
        M[a, a] = 1 + sign * rng.uniform(0.05, 0.12)
        return ph.replace(output_matrix=M, label=name, notes={"output": a, "gain": M[a, a]})
    if name == "sensor_resonance":
        a = int(rng.integers(l))
        f0 = rng.uniform(2700.0, 3100.0)
        return ph.replace(output_filters=((a,) + tuple(_second_order(f0, 0.05)),), label=name,
                          notes={"output": a, "frequency_hz": f0})
    if name == "cubic_spring":
        # x or y rigid axis, hardening about the origin: at the axis' rms motion (Q_RMS) the spring's
        # secant stiffness is that of a 5-15 Hz suspension
        i = int(rng.integers(2))
        f_nl = rng.uniform(5.0, 15.0)
        k3 = (2 * np.pi * f_nl) ** 2 / Q_RMS[kind][i] ** 2
        return ph.replace(forces=((i, "cubic", float(k3), 0.0),), label=name, linear=False,
                          notes={"axis": i, "secant_hz": f_nl, "k3": k3})
    if name == "friction":
        i = int(rng.integers(6))
        level = rng.uniform(0.005, 0.02) * ph.b[i, i]
        return ph.replace(forces=((i, "friction", float(level), float(20 * level / (fs * N_SUB))),), label=name,
                          linear=False, notes={"axis": i, "level": level})
    if name in ("saturation", "dead_zone"):
        lvl = float(rng.uniform(0.6, 0.8) if name == "saturation" else rng.uniform(0.05, 0.1))
        return ph.replace(input_map=_static(name, j, lvl), label=name, linear=False,
                          notes={"input": j, "fraction_of_peak": lvl})
    raise KeyError(name)


@dataclass(frozen=True)
class _Static:
    kind: str
    j: int
    fraction: float
    scale: float = 0.0

    def __call__(self, u):
        if self.scale == 0.0:
            return u
        out = u.copy()
        c = u[:, self.j]
        t = self.fraction * self.scale
        out[:, self.j] = np.clip(c, -t, t) if self.kind == "saturation" else np.sign(c) * np.maximum(np.abs(c) - t, 0)
        return out


def _static(kind, j, fraction):
    return _Static(kind, j, fraction)


LIBRARY = ("time_delay", "actuator_lag", "gain_error", "sensor_crosstalk", "mode_shift", "parasitic_stiffness",
           "extra_mode")
OUTSIDE = ("input_notch", "input_lowpass", "input_delay_one", "output_gain", "sensor_resonance", "cubic_spring",
           "saturation", "dead_zone")


def case(effects: tuple[str, ...], seed: int, kind: str) -> tuple[Dataset, Physics]:
    """``(dataset, physics)`` with ``effects`` in the physics (``()``: none), fresh draws per seed."""
    ph = physics(effects, seed, kind)
    return simulate(ph, kind, seed), ph


def physics(effects: tuple[str, ...], seed: int, kind: str) -> Physics:
    """The physics of :func:`case` (``effects`` drawn for ``seed``), not yet simulated."""
    rng = np.random.default_rng(50_000 + seed)
    ph = Physics.nominal()
    for e in effects:
        one = effect(e, rng, kind)
        ph = _merge(ph, one)
    if isinstance(ph.input_map, _Static):
        # the static map's level: a fraction of the command's peak (from the peak of the excitation)
        exc_peak = float(np.max(np.abs(design_excitation(Stage(paper_model()), baseline_controller(
            paper_model(), CONDITIONS[kind]["fs"], CONDITIONS[kind]["bandwidth_hz"]), config(kind),
            np.random.default_rng(seed).spawn(2)[0]).r1[..., ph.input_map.j])))
        ph = ph.replace(input_map=dataclasses.replace(ph.input_map, scale=exc_peak))
    return ph


def _merge(a: Physics, b: Physics) -> Physics:
    """``b``'s effect added to ``a`` (``b`` made from the nominal physics)."""
    nom = Physics.nominal()
    n0 = nom.n_modes
    om, ze = a.omega.copy(), a.zeta.copy()
    ch = b.omega[:n0] != nom.omega
    om[:n0][ch], ze[:n0][b.zeta[:n0] != nom.zeta] = b.omega[:n0][ch], b.zeta[:n0][b.zeta[:n0] != nom.zeta]
    extra = slice(n0, None)
    return a.replace(omega=np.concatenate([om, b.omega[extra]]), zeta=np.concatenate([ze, b.zeta[extra]]),
                     b=np.vstack([a.b, b.b[extra]]), c_q=np.hstack([a.c_q, b.c_q[:, extra]]),
                     c_v=np.hstack([a.c_v, b.c_v[:, extra]]), input_gain=a.input_gain * b.input_gain,
                     output_matrix=b.output_matrix @ a.output_matrix, delay_sub=a.delay_sub + b.delay_sub,
                     input_filters=a.input_filters + b.input_filters,
                     output_filters=a.output_filters + b.output_filters,
                     input_map=b.input_map if b.input_map is not None else a.input_map, forces=a.forces + b.forces,
                     label=b.label if a.label == "none" else f"{a.label}+{b.label}", linear=a.linear and b.linear,
                     notes={**a.notes, **{f"{b.label}.{k}": v for k, v in b.notes.items()}})
