"""A ground-vibration record as an instrument writes it, made without the workbench.

A six-DOF structure (six modes of 0.35-1 % damping between 3.9 and 9.2 Hz) on mounts, one shaker
force in, three accelerations out, sampled at 400 Hz. The shaker is driven by a DAC (the force is
held over each sample); the drive voltage is recorded as well, with a period-to-period spread of
1e-4 of its rms. The excitation is a full random-phase multisine of every line from 2 to 15 Hz,
8192 samples per period; the record starts from rest, so its first period is a transient.

The simulation is independent of the code under test: the physical model (mass, stiffness and
damping matrices) is integrated either exactly for the held force with scipy's matrix
exponential (:func:`scipy.signal.cont2discrete` and :func:`scipy.signal.dlsim`) or, with a cubic
spring at one mount, at 8 steps per sample: the linear part exactly over each step, the cubic
force held over it at the mean of its values at both ends (predictor-corrector). The CSV has a
trailing comma on every line (an empty last column name) and an ``Fs`` column filled only on
the first rows, as a data logger writes it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.signal

FS = 400.0
PERIOD = 8192
F_HZ = np.array([3.9, 4.6, 5.7, 6.5, 7.32, 9.18])
ZETA = np.array([0.010, 0.008, 0.007, 0.005, 0.0045, 0.0035])
BAND_HZ = (2.0, 15.0)
FORCE_DOF, ACC_DOFS, MOUNT_DOF = 0, (1, 3, 5), 2
COLUMNS = ("time [s]", "drive [V]", "force [N]", "acc1 [m/s^2]", "acc2 [m/s^2]", "acc3 [m/s^2]", "Fs")


def structure(seed: int = 7):
    """``M, C, K`` (6 x 6) with the modes :data:`F_HZ`, :data:`ZETA` (mass-normalised shapes ``Phi``)."""
    rng = np.random.default_rng(seed)
    Phi = np.eye(6) + 0.6 * rng.uniform(-1.0, 1.0, (6, 6))
    Phi /= np.linalg.norm(Phi, axis=0)
    Pinv = np.linalg.inv(Phi)
    w = 2 * np.pi * F_HZ
    M = Pinv.T @ Pinv
    K = Pinv.T @ np.diag(w**2) @ Pinv
    C = Pinv.T @ np.diag(2 * ZETA * w) @ Pinv
    return M, C, K


def multisine(rng: np.random.Generator) -> np.ndarray:
    """One period (:data:`PERIOD` samples) of the full random-phase multisine, unit rms."""
    k = np.arange(int(np.ceil(BAND_HZ[0] * PERIOD / FS)), int(np.floor(BAND_HZ[1] * PERIOD / FS)) + 1)
    X = np.zeros(PERIOD // 2 + 1, complex)
    X[k] = np.exp(2j * np.pi * rng.uniform(size=k.size))
    x = np.fft.irfft(X, n=PERIOD)
    return x / np.sqrt(np.mean(x**2))


def simulate(force: np.ndarray, *, cubic: float = 0.0, substeps: int = 8) -> np.ndarray:
    """Accelerations ``(n, 3)`` of :data:`ACC_DOFS` for the held ``force`` from rest.

    ``cubic``: a cubic spring ``cubic * x**3`` between :data:`MOUNT_DOF` and the ground (then
    ``substeps`` steps per sample; else the exact ZOH discretization).
    """
    M, C, K = structure()
    Mi = np.linalg.inv(M)
    n = 6
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ K, -Mi @ C]])
    B = np.concatenate([np.zeros(n), Mi[:, FORCE_DOF]])[:, None]
    Cy = A[n:][list(ACC_DOFS)]
    Dy = B[n:][list(ACC_DOFS)]
    if cubic == 0.0:
        _, y, _ = scipy.signal.dlsim(scipy.signal.cont2discrete((A, B, Cy, Dy), 1 / FS, method="zoh"), force)
        return y
    # the linear part exactly over each of ``substeps`` steps per sample, the mount's cubic force
    # held over a step at the mean of its values before and after it (predictor-corrector). Only
    # the mount's coordinate enters the cubic force, so the substeps of one sample run on it
    # alone: from the state at the sample, x_j = Phi^j x_0 + S_j g_u f + sum_i Phi^(j-1-i) g_n F_i,
    # and the state at the next sample follows from the forces F_i of the substeps.
    h = 1.0 / (FS * substeps)
    E = np.zeros((2 * n, 2))
    E[:, 0], E[n:, 1] = B[:, 0], -Mi[:, MOUNT_DOF]
    Phi, Gam = scipy.signal.cont2discrete((A, E, np.eye(2 * n), np.zeros((2 * n, 2))), h, method="zoh")[:2]
    g_u, g_n, m = Gam[:, 0], Gam[:, 1], MOUNT_DOF
    q = substeps
    powers = [np.eye(2 * n)]
    for _ in range(q):
        powers.append(Phi @ powers[-1])
    R = np.array([powers[j][m] for j in range(q + 1)])  # e_m^T Phi^j, j = 0..q
    S = np.array([sum((powers[i] @ g_u)[m] for i in range(j)) for j in range(q + 1)])  # e_m^T S_j g_u
    H = np.array([(powers[d] @ g_n)[m] for d in range(q + 1)])  # e_m^T Phi^d g_n
    Phi_q, S_q = powers[q], sum(powers[i] @ g_u for i in range(q))
    G_n = np.column_stack([powers[q - 1 - i] @ g_n for i in range(q)])  # Phi^(q-1-i) g_n
    x = np.zeros(2 * n)
    acc_rows, acc_b, acc_e = A[n:][list(ACC_DOFS)], B[n:, 0][list(ACC_DOFS)], Mi[list(ACC_DOFS), MOUNT_DOF]
    RS = np.column_stack([R, S])  # [e_m^T Phi^j, e_m^T S_j g_u]
    step = np.column_stack([Phi_q, S_q, G_n])  # x_q = [Phi^q, S_q, G_n] [x_0; f; F]
    Hl, gm = H.tolist(), float(g_n[m])
    xs = np.empty((force.size, 2 * n))
    mount = np.empty(force.size)
    z = np.empty(2 * n + 1 + q)
    for i, fi in enumerate(force.tolist()):
        xs[i] = x
        z[: 2 * n] = x
        z[2 * n] = fi
        free = (RS @ z[: 2 * n + 1]).tolist()  # the mount coordinate at substeps 0..q without the cubic force
        xm = free[0]
        mount[i] = xm
        F: list[float] = []
        for j in range(q):
            f0 = cubic * xm**3
            base = free[j + 1]  # e_m^T (Phi x_j + g_u f)
            for k in range(j):
                base += Hl[j - k] * F[k]
            x_pred = base + gm * f0
            F.append(0.5 * (f0 + cubic * x_pred**3))
            xm = base + gm * F[j]
        z[2 * n + 1 :] = F
        x = step @ z
    return xs @ acc_rows.T + np.outer(force, acc_b) - np.outer(cubic * mount**3, acc_e)


def record(n_periods: int = 4, *, cubic: float = 0.0, noise: float = 0.01, seed: int = 0) -> dict:
    """The record's signals: ``t, drive, force, acc (n, 3)`` (``n_periods`` periods, the first transient).

    ``noise``: white noise of this fraction of each acceleration's rms, and 1e-3 of the force's.
    """
    rng = np.random.default_rng(seed)
    period = 20.0 * multisine(rng)  # N
    force = np.tile(period, n_periods)
    acc = simulate(force, cubic=cubic)
    acc = acc + noise * np.sqrt(np.mean(acc**2, axis=0)) * rng.standard_normal(acc.shape)
    measured = force + 1e-3 * 20.0 * rng.standard_normal(force.shape)
    drive = force / 40.0 * (1 + 1e-4 * np.repeat(rng.standard_normal(n_periods), PERIOD))
    return {"t": np.arange(force.size) / FS, "drive": drive, "force": measured, "acc": acc}


def write_csv(path: Path, rec: dict, *, separator: str = ",") -> Path:
    """Write ``rec`` as a logger does: unit-suffixed names, a trailing separator, ``Fs`` on the first rows."""
    rows = [separator.join(COLUMNS) + separator]
    data = np.column_stack([rec["t"], rec["drive"], rec["force"], rec["acc"]])
    for i, row in enumerate(data):
        fs = f"{FS:g}" if i < 3 else ""
        rows.append(separator.join(f"{v:.9g}" for v in row) + separator + fs + separator)
    Path(path).write_text("\n".join(rows) + "\n", encoding="utf-8")
    return Path(path)


def true_modes() -> list[tuple[float, float]]:
    """``(frequency_hz, zeta)`` of the structure from its matrices (not from the constants above)."""
    M, C, K = structure()
    n = 6
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    s = np.linalg.eigvals(A)
    s = s[s.imag > 0]
    order = np.argsort(np.abs(s))
    return [(abs(p) / (2 * np.pi), -p.real / abs(p)) for p in s[order]]
