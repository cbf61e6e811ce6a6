"""The linear-systems maths of the model layer: zero-order holds, fractional input delays as states.

:func:`zoh` (one augmented matrix exponential) and :func:`zoh_delayed` (the one
fractional-delay split of the package) are used by :meth:`StateSpaceModel.c2d
<workbench.models.StateSpaceModel.c2d>`, :meth:`ModalModel.zoh_response
<workbench.models.ModalModel.zoh_response>` and the stage's simulator; the private helpers
(a frequency response by one Schur form and triangular solves, the delay shift register, the
matrix checks) are the model classes' own.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import scipy.linalg

from .._checks import as_real_array, check_shape
from ..errors import ModelError, WorkbenchError

__all__ = ["zoh", "zoh_delayed", "DelayedZOH"]


def _delay_vector(value, m: int, error=ModelError) -> np.ndarray:
    tau = as_real_array(0.0 if value is None else value, "input_delay", (0, 1), error)
    tau = np.broadcast_to(tau, (m,)).astype(float).copy() if tau.ndim == 0 else tau
    if tau.shape != (m,):
        raise error(f"input_delay: expected a scalar or {m} values (one per input), got shape {tau.shape}")
    if np.any(tau < 0):
        raise error(f"input_delay: expected delays >= 0 s, got {tau.tolist()}")
    return tau


# -- the linear-systems maths -----------------------------------------------------------------
def zoh(A, B, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold over ``h`` seconds: ``(exp(A h), int_0^h exp(A s) ds B)``.

    One augmented matrix exponential, ``expm([[A, B], [0, 0]] h)``. ``A`` and ``B`` may be
    stacks, ``(..., n, n)`` and ``(..., n, m)``: one exponential per system, computed together.

    Examples
    --------
    >>> Ad, Bd = zoh([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 0.1)  # double integrator
    >>> Bd.ravel().round(6).tolist()
    [0.005, 0.1]
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, m = B.shape[-2:]
    M = np.zeros(B.shape[:-2] + (n + m, n + m))
    M[..., :n, :n], M[..., :n, n:] = A, B
    E = scipy.linalg.expm(M * h)
    return E[..., :n, :n], E[..., :n, n:]


def _response(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``C (s I - A)^-1 B + D`` at every ``s``, shape ``(n_s, l, m)``.

    One complex Schur form ``A = Z T Z^H`` (of ``A`` balanced) for all points, then a triangular
    substitution per point, vectorised over the points: ``O(n^2)`` per point instead of a dense solve's
    ``O(n^3)``, and, unlike an eigen-decomposition, exact for defective ``A`` (double
    integrators). The substitution runs on the side with fewer signals (inputs or outputs).
    """
    n = A.shape[0]
    if n == 0:
        return np.broadcast_to(D, (s.size,) + D.shape).astype(complex)
    # balanced (a permutation and a diagonal scaling, the scaling kept within 1e-3..1e3: a badly
    # scaled A loses digits in the Schur form, an unbounded scaling of a near-nilpotent A more)
    _, (scale, perm) = scipy.linalg.matrix_balance(A, separate=True)
    scale = np.clip(scale, 1e-3, 1e3)
    Ap = A[np.ix_(perm, perm)]
    T, Z = scipy.linalg.schur(Ap * (1.0 / scale)[:, None] * scale[None, :], output="complex")
    Bt, Ct = Z.conj().T @ (B[perm] / scale[:, None]), (C[:, perm] * scale[None, :]) @ Z
    gap = s[None, :] - np.diag(T)[:, None]                               # (n, n_s)
    if not np.all(gap):
        raise np.linalg.LinAlgError("Singular matrix: a frequency point is a pole of the model")
    inv = 1.0 / gap
    l, m = C.shape[0], B.shape[1]
    if m <= l:   # X = (s I - T)^-1 Bt, back substitution: row i from rows i+1..n-1
        X = np.empty((n, s.size, m), complex)
        for i in range(n - 1, -1, -1):
            acc = Bt[i][None, :] + np.tensordot(T[i, i + 1:], X[i + 1:], axes=1) if i < n - 1 else \
                np.broadcast_to(Bt[i], (s.size, m))
            X[i] = acc * inv[i][:, None]
        return np.einsum("ln,nsm->slm", Ct, X) + D[None]
    # Y = Ct (s I - T)^-1, forward substitution: column j from columns 0..j-1
    Y = np.empty((n, s.size, l), complex)
    for j in range(n):
        acc = Ct[:, j][None, :] + np.tensordot(T[:j, j], Y[:j], axes=1) if j else \
            np.broadcast_to(Ct[:, 0], (s.size, l))
        Y[j] = acc * inv[j][:, None]
    return np.einsum("nsl,nm->slm", Y, Bt) + D[None]


def _split_delay(tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``tau = N dt + theta`` per input with integer ``N`` and ``0 <= theta < dt`` (1e-9 sample tolerance)."""
    tau = np.asarray(tau, float)
    N = np.floor(tau / dt + 1e-9).astype(int)
    theta = np.clip(tau - N * dt, 0.0, None)
    theta[theta < 1e-9 * dt] = 0.0
    return N, theta


class DelayedZOH(NamedTuple):
    """The zero-order hold of ``x' = A x + B u(t - tau)`` over one sample (:func:`zoh_delayed`)."""

    Ad: np.ndarray      #: ``exp(A dt)``
    N: np.ndarray       #: whole samples of each input's delay, ``(m,)``
    theta: np.ndarray   #: the fractional rest in seconds, ``0 <= theta < dt``, ``(m,)``
    late: np.ndarray    #: ``(n, m)``: input matrix of ``u[k - N]``, ``Gamma(dt - theta)``
    early: np.ndarray   #: ``(n, m)``: input matrix of ``u[k - N - 1]``, ``Phi(dt - theta) Gamma(theta)``


def zoh_delayed(A, B, dt: float, tau) -> DelayedZOH:
    """The exact zero-order hold of ``x' = A x + B u(t - tau)`` at sample time ``dt``.

    The one fractional-delay split of the package (:meth:`StateSpaceModel.c2d`,
    :meth:`ModalModel.zoh_response`, the stage's simulator): with ``tau = N dt + theta`` the
    input held over ``[k, k+1)`` is ``u[k-N-1]`` for the first ``theta`` seconds and ``u[k-N]``
    for the rest, so ``x[k+1] = Ad x[k] + late u[k-N] + early u[k-N-1]``. Inputs without a
    fractional part have ``late = Gamma(dt)``, ``early = 0``.

    Parameters
    ----------
    A, B : array_like
        ``(n, n)`` and ``(n, m)``, or stacks of them, ``(..., n, n)`` and ``(..., n, m)``.
    dt : float
        Sample time in seconds.
    tau : float or array_like
        Input delays in seconds, scalar or ``(m,)``.

    Examples
    --------
    >>> z = zoh_delayed([[0.0]], [[1.0]], 1.0, 2.25)          # an integrator, 2.25 samples late
    >>> int(z.N[0]), float(z.theta[0]), float(z.late[0, 0]), float(z.early[0, 0])
    (2, 0.25, 0.75, 0.25)
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    N, theta = _split_delay(np.broadcast_to(np.asarray(tau, float), (B.shape[-1],)).copy(), dt)
    Ad, Bd = zoh(A, B, dt)
    late, early = Bd.copy(), np.zeros_like(Bd)
    for th in np.unique(theta[theta > 0]):
        cols = theta == th
        Phi_late, G_late = zoh(A, B[..., cols], dt - th)  # second part of the sample: u[k-N]
        _, G_early = zoh(A, B[..., cols], th)             # first part: u[k-N-1]
        late[..., cols], early[..., cols] = G_late, Phi_late @ G_early
    return DelayedZOH(Ad, N, theta, late, early)


def _delay_states(Ad: np.ndarray, late: np.ndarray, early: np.ndarray, N: np.ndarray, lag_D: np.ndarray,
                  C: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, ...]:
    """A delay-free discrete realization of ``x+ = Ad x + sum_j late_j u_j[k-N_j] + early_j u_j[k-N_j-1]``,
    ``y = C x + sum_j D_j u_j[k - lag_D_j]``: the past inputs ``u[k-1] .. u[k-depth]`` become states
    (a shift register appended to ``x``)."""
    n, m = late.shape
    depth = int(lag_D.max()) if m else 0  # lag_D_j = N_j + (theta_j > 0): the deepest past input used
    nx = n + depth * m
    A = np.zeros((nx, nx))
    B = np.zeros((nx, m))
    A[:n, :n] = Ad
    for j in range(m):
        for lag, col in ((N[j], late[:, j]), (N[j] + 1, early[:, j])):
            if not np.any(col):
                continue
            if lag == 0:
                B[:n, j] += col
            else:
                A[:n, n + (lag - 1) * m + j] += col
    if depth:
        B[n:n + m] = np.eye(m)  # s_1 <- u[k], s_i <- s_{i-1}
        for i in range(1, depth):
            A[n + i * m:n + (i + 1) * m, n + (i - 1) * m:n + i * m] = np.eye(m)
    Cx = np.hstack([C, np.zeros((C.shape[0], depth * m))])
    Dx = D.copy()
    for jd in np.nonzero(lag_D > 0)[0]:
        Cx[:, n + (lag_D[jd] - 1) * m + jd] = D[:, jd]
        Dx[:, jd] = 0.0
    return A, B, Cx, Dx


def _checked_matrices(A, B, C, D, labels: Sequence[str], error: type[WorkbenchError]) -> tuple[np.ndarray, ...]:
    a, b, c, d = labels
    A = as_real_array(A, a, 2, error)
    n = A.shape[0]
    check_shape(A, (n, n), a, error)
    B = as_real_array(B, b, 2, error)
    check_shape(B, (n, None), b, error)
    C = as_real_array(C, c, 2, error)
    check_shape(C, (None, n), c, error)
    D = as_real_array(D, d, 2, error)
    check_shape(D, (C.shape[0], B.shape[1]), d, error)
    return A, B, C, D

