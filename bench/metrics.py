"""Quality measures of an identified discrete-time model.

All functions take plain matrices ``A, B, C, D`` of a discrete model with sample time
``dt`` (the form every peer returns) and numpy arrays; nothing here imports a peer.

- :func:`continuous_modes`: every complex pole pair as frequency (Hz) and damping ratio,
  from ``s = log(z) / dt`` (the exact zero-order-hold map of each pole).
- :func:`match_modes`: the identified mode nearest in frequency to each true mode.
- :func:`frf_error`: mean over a frequency band of ``||G_id(f) - G_true(f)||_F / ||G_true(f)||_F``.
- :func:`simulation_vaf`: variance accounted for (%) of a free-run simulation from the
  least-squares initial state.
"""

from __future__ import annotations

import numpy as np

__all__ = ["continuous_modes", "match_modes", "frf_discrete", "frf_error", "simulate", "simulation_vaf"]


def continuous_modes(A: np.ndarray, dt: float, min_hz: float = 0.0) -> list[dict]:
    """Complex pole pairs of a discrete ``A`` as ``{"frequency_hz", "damping_ratio"}``.

    Only poles with positive imaginary part of ``s = log(z) / dt`` are kept (one per pair),
    with undamped frequency ``|s| / 2 pi`` above ``min_hz``, sorted by frequency.
    """
    z = np.linalg.eigvals(np.asarray(A, float)).astype(complex)
    z = z[np.abs(z) > 0]
    s = np.log(z) / dt
    keep = s.imag > 1e-9 * np.maximum(1.0, np.abs(s))
    w = np.abs(s[keep])
    out = [dict(frequency_hz=float(wi / (2 * np.pi)), damping_ratio=float(-si.real / wi))
           for si, wi in zip(s[keep], w) if wi / (2 * np.pi) > min_hz]
    return sorted(out, key=lambda d: d["frequency_hz"])


def match_modes(identified: list[dict], true_hz, true_zeta, max_rel: float = 0.1) -> list[dict]:
    """For each true mode, the nearest identified mode in frequency (each used once).

    Returns one dict per true mode with ``true_hz``, ``true_zeta``, ``frequency_hz``,
    ``damping_ratio``, ``frequency_error`` and ``damping_error`` (signed relative errors),
    or ``None`` values when no identified mode lies within ``max_rel`` of the true frequency.
    """
    used: set[int] = set()
    out = []
    for f0, z0 in zip(true_hz, true_zeta):
        best, dist = None, np.inf
        for j, md in enumerate(identified):
            d = abs(md["frequency_hz"] - f0) / f0
            if j not in used and d < dist:
                best, dist = j, d
        if best is None or dist > max_rel:
            out.append(dict(true_hz=float(f0), true_zeta=float(z0), frequency_hz=None, damping_ratio=None,
                            frequency_error=None, damping_error=None))
            continue
        used.add(best)
        md = identified[best]
        out.append(dict(true_hz=float(f0), true_zeta=float(z0), frequency_hz=md["frequency_hz"],
                        damping_ratio=md["damping_ratio"],
                        frequency_error=(md["frequency_hz"] - f0) / f0,
                        damping_error=(md["damping_ratio"] - z0) / z0))
    return out


def frf_discrete(A, B, C, D, dt: float, f_hz) -> np.ndarray:
    """``C (zI - A)^-1 B + D`` at ``z = exp(j 2 pi f dt)``, shape ``(n_freq, l, m)``."""
    A, B, C, D = (np.asarray(x, float) for x in (A, B, C, D))
    f = np.asarray(f_hz, float).reshape(-1)
    z = np.exp(2j * np.pi * f * dt)
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B, (f.size,) + B.shape))
    return C[None] @ X + D[None]


def frf_error(G: np.ndarray, G_true: np.ndarray) -> float:
    """Mean over frequency of ``||G - G_true||_F / ||G_true||_F`` (a fraction)."""
    num = np.linalg.norm(G - G_true, axis=(1, 2))
    den = np.linalg.norm(G_true, axis=(1, 2))
    return float(np.mean(num / den))


def simulate(A, B, C, D, u: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
    """Free-run response ``(n_samples, l)`` of the discrete model to ``u`` ``(n_samples, m)``."""
    A, B, C, D = (np.asarray(x, float) for x in (A, B, C, D))
    x = np.zeros(A.shape[0]) if x0 is None else np.asarray(x0, float)
    y = np.empty((u.shape[0], C.shape[0]))
    for k in range(u.shape[0]):
        y[k] = C @ x + D @ u[k]
        x = A @ x + B @ u[k]
    return y


def simulation_vaf(A, B, C, D, u: np.ndarray, y: np.ndarray) -> tuple[float, np.ndarray]:
    """VAF ``100 (1 - var(y - y_sim) / var(y))`` (%, mean over outputs) and the simulation.

    The initial state is the least-squares fit ``y - y_sim(x0 = 0) = O x0`` with the
    free-response matrix ``O``, the same for every method.
    """
    A, B, C, D = (np.asarray(x, float) for x in (A, B, C, D))
    u = np.asarray(u, float).reshape(len(u), -1)
    y = np.asarray(y, float).reshape(len(y), -1)
    y0 = simulate(A, B, C, D, u)
    n, N = A.shape[0], len(u)
    O = np.empty((N, C.shape[0], n))
    P = np.eye(n)
    for k in range(N):
        O[k] = C @ P
        P = A @ P
        if not np.all(np.isfinite(P)):
            O[k + 1:] = np.nan
            break
    Of = O.reshape(N * C.shape[0], n)
    ok = np.all(np.isfinite(Of), axis=1)
    if ok.sum() > n and np.all(np.isfinite(y0)):
        x0 = np.linalg.lstsq(Of[ok], (y - y0).reshape(-1)[ok], rcond=None)[0]
        ysim = simulate(A, B, C, D, u, x0)
    else:
        ysim = y0
    if not np.all(np.isfinite(ysim)):
        return float("-inf"), ysim
    vaf = 100 * (1 - np.var(y - ysim, axis=0) / np.var(y, axis=0))
    return float(np.mean(vaf)), ysim
