"""How well a state-space model simulates records: the simulation VAF and residual with the
initial state estimated, and the forced and free responses they use."""

from __future__ import annotations

import numpy as np

from ..models import StateSpaceModel

__all__ = ["simulation_vaf", "simulation_residual", "forced_and_free_response"]


def simulation_vaf(model: StateSpaceModel, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Simulation VAF per output (percent) of ``model`` on records, the initial state estimated.

    Each experiment is simulated from ``u`` ``(n_exp, n_samples, m)`` with its initial state
    chosen by least squares against ``y`` ``(n_exp, n_samples, l)`` (the free response
    ``C A^t x0`` is linear in ``x0``); the result is
    ``100 (1 - sum (y - y_sim)^2 / sum (y - mean y)^2)`` per output over all experiments
    and samples. A model whose simulation diverges scores ``-inf``.

    Examples
    --------
    >>> A, B, C = np.array([[0.9]]), np.array([[1.0]]), np.array([[1.0]])
    >>> model = StateSpaceModel(A, B, C, np.zeros((1, 1)), 1.0)
    >>> u = np.random.default_rng(0).standard_normal((1, 200, 1))
    >>> x, y = 3.0, np.empty((1, 200, 1))
    >>> for t in range(200):
    ...     y[0, t, 0] = x
    ...     x = 0.9 * x + u[0, t, 0]
    >>> bool(abs(simulation_vaf(model, u, y)[0] - 100.0) < 1e-9)
    True
    """
    y = np.asarray(y, float)
    r = simulation_residual(model, u, y)
    if r is None:
        return np.full(model.C.shape[0], -np.inf)
    yc = y - y.mean(axis=(0, 1))
    den = np.maximum(np.einsum("etc,etc->c", yc, yc), 1e-300)
    return 100.0 * (1.0 - np.einsum("etc,etc->c", r, r) / den)


def simulation_residual(model: StateSpaceModel, u: np.ndarray, y: np.ndarray) -> np.ndarray | None:
    """``y`` minus the simulation of ``model`` on ``u`` (both ``(n_exp, n_samples, .)``), each
    experiment from its initial state fitted by least squares; None when the simulation
    overflows (see :func:`simulation_vaf`)."""
    u, y = np.asarray(u, float), np.asarray(y, float)
    l = model.C.shape[0]
    yf, O, ok = forced_and_free_response(model, u)
    if not ok:
        return None
    E, N, _ = u.shape
    n = model.A.shape[0]
    with np.errstate(over="ignore", invalid="ignore"):
        Phi = O.reshape(N * l, n)
        R = (y - yf).transpose(1, 2, 0).reshape(N * l, E)
        x0 = np.linalg.lstsq(Phi, R, rcond=None)[0]
        r = (R - Phi @ x0).reshape(N, l, E).transpose(2, 0, 1)
    return r if np.all(np.isfinite(r)) else None


def forced_and_free_response(model: StateSpaceModel, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """The response of a discrete ``model`` to ``u`` ``(n_exp, n_samples, m)`` from a zero state,
    ``(n_exp, n_samples, l)``, the free response ``C A^t`` ``(n_samples, l, n)`` (the output is
    the first plus the second times the initial state), and whether both are finite."""
    A, B, C, D = model.A, model.B, model.C, model.D
    E, N, _ = u.shape
    l, n = C.shape
    with np.errstate(over="ignore", invalid="ignore"):
        Bu = u @ B.T  # (E, N, n)
        x = np.zeros((E, n))
        xs = np.empty((N, E, n))
        O = np.empty((N, l, n))  # free response C A^t
        Ct = C.copy()
        At = A.T
        for t in range(N):
            xs[t] = x
            x = x @ At + Bu[:, t]
            O[t] = Ct
            Ct = Ct @ A
        yf = xs.transpose(1, 0, 2) @ C.T + u @ D.T
    return yf, O, bool(np.all(np.isfinite(O)) and np.all(np.isfinite(yf)))
