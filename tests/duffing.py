"""A Duffing oscillator measured with a periodic multisine at a given level, made outside the workbench.

One degree of freedom, unit mass: ``q'' + 2 zeta w0 q' + w0^2 q + k3 q^3 = w0^2 u`` (optionally a
clearance: a spring that engages beyond a gap, instead of or beside the cubic one), measured
``y = q + e`` (white noise, ``noise`` times the output's rms). The force ``u`` is a random-phase
full multisine (flat amplitude on the bins of ``band_hz``, its own few lines of numpy, not
:mod:`workbench.excitation`), held over each sample as a DAC holds it, and the ODE is integrated
by a fixed-step fourth-order Runge-Kutta scheme at ``n_sub`` steps per sample in plain Python
(no part of the workbench's discretisation: the candidates use the exact zero-order hold of the
linear model). ``k3 = 0`` gives the linear oscillator, whose sampled response agrees with the
exact ZOH to the integrator's error (about 1e-8 relative at 16 steps per sample).

The reference for the level dependence is the physics' statistical linearisation: under a
near-Gaussian motion of variance ``s^2`` the cubic force acts as a spring ``3 k3 s^2``, so the
best linear approximation's resonance is ``sqrt(w0^2 + 3 k3 s^2) / (2 pi)``, with ``s`` the rms
of the noise-free simulated motion (:attr:`DuffingRun.q_rms`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.data import Dataset
from workbench.models import ModalModel

F0_HZ = 20.0
ZETA = 0.05
FS = 500.0
PERIOD = 1000
BAND_HZ = (2.0, 60.0)


@dataclass(frozen=True)
class DuffingRun:
    dataset: Dataset
    q_rms: float               # rms of the noise-free motion over the steady periods
    k3: float

    def resonance_hz(self, f0_hz: float = F0_HZ) -> float:
        """The resonance of the statistical linearisation at this run's motion."""
        w0 = 2 * np.pi * f0_hz
        return float(np.sqrt(w0**2 + 3 * self.k3 * self.q_rms**2) / (2 * np.pi))


def nominal_model(f0_hz: float = F0_HZ, zeta: float = ZETA) -> ModalModel:
    """The linear oscillator (the nominal model: what a small-signal identification gives)."""
    w0 = 2 * np.pi * f0_hz
    return ModalModel([w0], [zeta], [[w0**2]], [[1.0]], [[0.0]], input_names=["force"], output_names=["q"],
                      mode_names=["mode1"])


def multisine(rng: np.random.Generator, *, period: int = PERIOD, fs: float = FS, band_hz=BAND_HZ) -> np.ndarray:
    """One period of a random-phase full multisine of unit rms on the bins of ``band_hz``."""
    k = np.arange(period // 2 + 1)
    f = k * fs / period
    on = (f >= band_hz[0]) & (f <= band_hz[1])
    X = np.zeros(k.size, complex)
    X[on] = np.exp(2j * np.pi * rng.random(int(on.sum())))
    x = np.fft.irfft(X, n=period)
    return x / np.sqrt(np.mean(x**2))


def _integrate(u: np.ndarray, k3: float, n_sub: int, f0_hz: float, zeta: float,
               clearance: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Sampled motion ``q`` (at the start of every sample) under the force ``u`` held per sample."""
    w0 = 2 * np.pi * f0_hz
    c, kk, g = 2 * zeta * w0, w0 * w0, w0 * w0
    kc, gap = clearance
    h = 1.0 / (FS * n_sub)
    q = v = 0.0
    out = np.empty(u.size)

    def acc(q: float, v: float, f: float) -> float:
        a = f - c * v - kk * q - k3 * q * q * q
        if kc and abs(q) > gap:
            a -= kc * (q - gap if q > 0 else q + gap)
        return a

    for i in range(u.size):
        out[i] = q
        f = g * float(u[i])
        for _ in range(n_sub):
            a1 = acc(q, v, f)
            q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
            a2 = acc(q2, v2, f)
            q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = acc(q3, v3, f)
            q4, v4 = q + h * v3, v + h * a3
            a4 = acc(q4, v4, f)
            q, v = q + h / 6 * (v + 2 * v2 + 2 * v3 + v4), v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    return out


def simulate(level: float, k3: float, seed: int, *, realizations: int = 4, n_periods: int = 3, noise: float = 1e-3,
             n_sub: int = 16, f0_hz: float = F0_HZ, zeta: float = ZETA, band_hz=BAND_HZ,
             clearance: tuple[float, float] = (0.0, 0.0)) -> DuffingRun:
    """The open-loop runs at force rms ``level``: ``realizations`` experiments of independent random
    phases, ``n_periods`` periods each (the first a transient), as one :class:`DuffingRun`;
    ``clearance = (k, gap)`` adds a spring ``k`` (per unit mass) that engages beyond ``|q| > gap``."""
    rng = np.random.default_rng(seed)
    exc_rng, noise_rng = rng.spawn(2)
    u = np.stack([np.tile(level * multisine(exc_rng, band_hz=band_hz), n_periods) for _ in range(realizations)])
    q = np.stack([_integrate(ui, k3, n_sub, f0_hz, zeta, clearance) for ui in u])
    q_rms = float(np.sqrt(np.mean(q[:, PERIOD:] ** 2)))
    y = q + noise * q_rms * noise_rng.normal(size=q.shape)
    ds = Dataset.open_loop(FS, u[:, :, None], y[:, :, None], period=PERIOD, input_names=["force"],
                           output_names=["q"], metadata={"transient_periods": 1, "k3": k3, "level": level})
    return DuffingRun(ds, q_rms, k3)
