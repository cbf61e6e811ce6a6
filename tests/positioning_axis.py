"""A closed-loop positioning axis, simulated without the workbench (scipy only).

A mass ``MASS`` with viscous friction ``DAMPING`` (``m x'' + c x' = F + d``; the real pole at
``c / m`` = ``POLE_HZ`` Hz, e.g. a ball-screw axis), under a PID position controller at 1 kHz
(Tustin-discretised, output held between samples), following a setpoint of point-to-point
moves (S-curve segments with dwells) that repeats every ``PERIOD`` samples, ``N_SAMPLES``
samples in all (3.98 periods), the position read by an encoder with ``RESOLUTION`` steps and a
small random force disturbance. The plant is integrated with the matrix exponential at
``SUBSTEPS`` substeps per controller sample (an independent, finer-step path: the force
disturbance changes at every substep), started ``LEAD_IN`` samples before the record (the
loop in its periodic regime, as a record taken from a running machine).

The record is written as a CSV file with only ``t, setpoint, force, position`` columns and no
period: what a data logger gives.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.linalg
import scipy.signal

FS = 1000.0
MASS = 95.0             # kg
POLE_HZ = 0.34          # the viscous pole c / m (Hz)
DAMPING = MASS * 2 * np.pi * POLE_HZ   # N s / m
PERIOD = 6240           # samples of one setpoint cycle
N_SAMPLES = 24_841      # 3.98 periods
RESOLUTION = 1e-6       # m per encoder count
FORCE_NOISE = 2.0       # N rms per substep
SUBSTEPS = 10
LEAD_IN = 2 * PERIOD
CROSSOVER_HZ = 12.0


def setpoint(period: int = PERIOD, fs: float = FS) -> np.ndarray:
    """One period of point-to-point moves (m): S-curve (cosine-acceleration) moves with dwells."""
    stops = [0.0, 0.20, 0.05, 0.25, 0.10, 0.0]
    move_s = [0.55, 0.45, 0.60, 0.50, 0.40]
    t = np.arange(period) / fs
    x = np.zeros(period)
    n_moves = len(move_s)
    slot = period / fs / n_moves
    for k in range(n_moves):
        t0 = k * slot + 0.3
        tau = np.clip((t - t0) / move_s[k], 0.0, 1.0)
        shape = tau - np.sin(2 * np.pi * tau) / (2 * np.pi)  # zero velocity and acceleration at both ends
        x += (stops[k + 1] - stops[k]) * shape
    return x


def controller(fs: float = FS, crossover_hz: float = CROSSOVER_HZ, mass: float = MASS):
    """A PID (lead + integrator + low-pass) for the mass: discrete (A, B, C, D) from Tustin."""
    wc = 2 * np.pi * crossover_hz
    wz, wp, wi, wl = wc / 3, 3 * wc, wc / 8, 6 * wc
    k = mass * wc**2 / 3
    num = k * np.polymul(np.polymul([1 / wz, 1], [1, wi]), [1])
    den = np.polymul(np.polymul([1 / wp, 1], [1, 0]), [1 / wl, 1])
    sys_d = scipy.signal.cont2discrete(scipy.signal.tf2ss(num, den), 1 / fs, method="bilinear")
    return sys_d[:4]


def simulate(seed: int = 0, n_samples: int = N_SAMPLES, *, mass: float = MASS, damping: float = DAMPING,
             resolution: float = RESOLUTION, force_noise: float = FORCE_NOISE, lead_in: int = LEAD_IN):
    """``(r, u, y)`` of the record, each ``(n_samples,)``: setpoint, controller force, encoder position."""
    rng = np.random.default_rng(seed)
    Ak, Bk, Ck, Dk = controller()
    h = 1 / FS / SUBSTEPS
    Ap = np.array([[0.0, 1.0], [0.0, -damping / mass]])
    Bp = np.array([[0.0], [1.0 / mass]])
    M = scipy.linalg.expm(np.block([[Ap, Bp], [np.zeros((1, 3))]]) * h)
    Phi, Gam = M[:2, :2], M[:2, 2]
    # one controller sample = SUBSTEPS exact steps with the force held and the disturbance changing
    W = np.stack([np.linalg.matrix_power(Phi, SUBSTEPS - 1 - j) @ Gam for j in range(SUBSTEPS)], axis=1)
    Phi_k, Gam_k = np.linalg.matrix_power(Phi, SUBSTEPS), W.sum(axis=1)
    total = lead_in + n_samples
    sp = np.tile(setpoint(), total // PERIOD + 2)[:total]
    x = np.zeros(2)
    xk = np.zeros(Ak.shape[0])
    r, u, y = np.empty(total), np.empty(total), np.empty(total)
    dist = (force_noise * rng.standard_normal((total, SUBSTEPS))) @ W.T  # (total, 2)
    Ck0, Dk0, Bk0 = Ck[0], Dk[0, 0], Bk[:, 0]
    for k in range(total):
        yk = resolution * np.floor(x[0] / resolution + 0.5)
        e = sp[k] - yk
        uk = Ck0 @ xk + Dk0 * e
        xk = Ak @ xk + Bk0 * e
        r[k], u[k], y[k] = sp[k], uk, yk
        x = Phi_k @ x + Gam_k * uk + dist[k]
    return r[lead_in:], u[lead_in:], y[lead_in:]


def write_csv(path: str | Path, seed: int = 0, **kw) -> Path:
    """The record as a logger's CSV: ``t, setpoint, force, position``, no header lines."""
    r, u, y = simulate(seed, **kw)
    path = Path(path)
    t = np.arange(r.size) / FS
    np.savetxt(path, np.c_[t, r, u, y], delimiter=",", header="t,setpoint,force,position", comments="",
               fmt="%.10g")
    return path
