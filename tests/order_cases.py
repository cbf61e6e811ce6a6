"""Short records of random lightly damped structures, made without the package's code.

Each draw is a continuous-time modal system (2-4 modes, damping 0.3-3 %, modes at least 15 %
apart in frequency, rank-one residues, SISO or 2 x 2), discretised by ``scipy.signal.cont2discrete``
(zero-order hold) and simulated by ``scipy.signal.dlsim`` on a white input after a warm-up (the
record starts from a state it does not know); the outputs get white noise of 2-10 % of their
rms. The true order is twice the number of modes. Used by ``tests/eval_order_selection.py`` (50
draws) and ``tests/test_identify_order.py`` (a few fresh draws).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal


@dataclass(frozen=True)
class Record:
    """One draw: the record, its noise-free output and the true order."""

    u: np.ndarray  # (n, m)
    y: np.ndarray  # (n, l)
    y_clean: np.ndarray  # (n, l)
    order: int
    frequencies: np.ndarray  # cycles per sample
    damping: np.ndarray
    noise: float


def _frequencies(rng: np.random.Generator, n_modes: int) -> np.ndarray:
    while True:
        f = np.sort(np.exp(rng.uniform(np.log(0.02), np.log(0.35), n_modes)))
        if n_modes == 1 or np.all(f[1:] / f[:-1] > 1.15):
            return f


def draw(seed: int, *, n_in: int, n_out: int, n_samples: int | None = None) -> Record:
    """One random structure and its record (``n_samples`` default: uniform 400-1000)."""
    rng = np.random.default_rng(seed)
    n_modes = int(rng.integers(2, 5))
    n = int(rng.integers(400, 1001)) if n_samples is None else n_samples
    f = _frequencies(rng, n_modes)
    zeta = np.exp(rng.uniform(np.log(0.003), np.log(0.03), n_modes))
    w = 2 * np.pi * f
    # modal coordinates q_k'' + 2 zeta w q_k' + w^2 q_k = b_k u, output y = sum c_k w_k q_k' (velocity)
    A = np.zeros((2 * n_modes, 2 * n_modes))
    B = np.zeros((2 * n_modes, n_in))
    C = np.zeros((n_out, 2 * n_modes))
    for k in range(n_modes):
        A[2 * k, 2 * k + 1] = 1.0
        A[2 * k + 1, 2 * k] = -w[k] ** 2
        A[2 * k + 1, 2 * k + 1] = -2 * zeta[k] * w[k]
        B[2 * k + 1] = rng.uniform(0.5, 2.0, n_in) * rng.choice([-1.0, 1.0], n_in)
        C[:, 2 * k + 1] = rng.uniform(0.5, 2.0, n_out) * rng.choice([-1.0, 1.0], n_out) * w[k] / w[0]
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, np.zeros((n_out, n_in))), 1.0, method="zoh")
    warm = 2000
    u_all = rng.standard_normal((warm + n, n_in))
    _, y_all, _ = scipy.signal.dlsim((Ad, Bd, Cd, Dd, 1.0), u_all)
    u, y_clean = u_all[warm:], y_all[warm:].reshape(n, n_out)
    noise = float(np.exp(rng.uniform(np.log(0.02), np.log(0.10))))
    y = y_clean + noise * y_clean.std(axis=0) * rng.standard_normal(y_clean.shape)
    return Record(u=u, y=y, y_clean=y_clean, order=2 * n_modes, frequencies=f, damping=zeta, noise=noise)
