"""The model layer: linear state space (plants and controllers) and the paper's modal model.

:class:`StateSpaceModel` is one linear system ``x' = A x + B u``, ``y = C x + D u``,
continuous-time (``dt == 0``) or discrete-time (``dt > 0``), with per-input transport delays.
It owns the linear-systems maths of the package: the zero-order hold (:func:`zoh`, one
augmented matrix exponential, also used by the stage simulator), :meth:`~StateSpaceModel.c2d`
with input delays, fractional ones included, as exact extra states, its inverse
:meth:`~StateSpaceModel.d2c`, :meth:`~StateSpaceModel.frequency_response` and the
python-control conversions (:meth:`~StateSpaceModel.to_control`,
:meth:`~StateSpaceModel.from_control`; :mod:`workbench.interop` is the public front for
them, FRFs included). python-control is imported only when a conversion is asked for.

A controller is a discrete state-space model: :class:`LinearController` is a
:class:`StateSpaceModel` from measured outputs to plant inputs (``Ak, Bk, Ck, Dk`` name its
matrices). It is one implementation of the :class:`Controller` protocol (``reset`` /
``step``), which the closed-loop simulator and the experiment accept, so that a controller
that is not linear (e.g. a constrained, optimisation-based one) can close the same loop.

:class:`ModalModel` is the paper's modal-decomposition-dependent model (eqs. (5)-(8)): every
mode ``i`` is a 2x2 block ``A_i = [[0, 1], [-w_i^2, -2 zeta_i w_i]]``, ``B_i = [[0...0], [b_i]]``,
``C_i = [c_qi, c_vi]``; rigid-body modes have ``w_i = 0``.

All are frozen dataclasses of numpy arrays plus names. Frequency responses are arrays shaped
``(n_freq, n_outputs, n_inputs)`` and take frequencies in Hz. Units are the paper's consistent
"stage units" (inputs in actuator units, outputs in position units, time in seconds).
``StateSpaceModel`` is what identification produces and what model files
(``workbench.model/1``, see ``docs/model.md``) hold.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
import scipy.linalg

from ._checks import as_real_array, check_shape
from ._checks import names as _names
from .errors import ControllerError, ModelError, WorkbenchError

__all__ = [
    "StateSpaceModel", "LinearController", "Controller", "ModalModel", "ModeKind", "paper_model", "zoh",
    "control_name", "control_names", "recorded_names",
]

ModeKind = Literal["rigid", "flexible", "real"]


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

    One augmented matrix exponential, ``expm([[A, B], [0, 0]] h)``.

    Examples
    --------
    >>> Ad, Bd = zoh([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 0.1)  # double integrator
    >>> Bd.ravel().round(6).tolist()
    [0.005, 0.1]
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * h)
    return E[:n, :n], E[:n, n:]


def _response(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``C (s I - A)^-1 B + D`` at every ``s``, shape ``(n_s, l, m)``."""
    n = A.shape[0]
    if n == 0:
        return np.broadcast_to(D, (s.size,) + D.shape).astype(complex)
    # batched linear solves: an eigen-decomposition is fragile for defective A (double integrators)
    M = s[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B, (s.size, n, B.shape[1])))
    return C[None] @ X + D[None]


def _split_delay(tau: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``tau = N dt + theta`` per input with integer ``N`` and ``0 <= theta < dt`` (1e-9 sample tolerance)."""
    tau = np.asarray(tau, float)
    N = np.floor(tau / dt + 1e-9).astype(int)
    theta = np.clip(tau - N * dt, 0.0, None)
    theta[theta < 1e-9 * dt] = 0.0
    return N, theta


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
    for j in np.nonzero(lag_D > 0)[0]:
        Cx[:, n + (lag_D[j] - 1) * m + j] = D[:, j]
        Dx[:, j] = 0.0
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


# -- python-control names and delays (StateSpaceModel.to_control / from_control) --------------
def control_name(name: str) -> str:
    """A name python-control accepts: every ``'.'`` replaced by ``'_'`` (nothing else changes).

    >>> control_name("baseline 88.125 Hz")
    'baseline 88_125 Hz'
    """
    return str(name).replace(".", "_")


def control_names(names: Sequence[str], what: str, error: type[WorkbenchError]) -> list[str]:
    """``names`` made acceptable to python-control (:func:`control_name`); clashes raise ``error`` naming ``what``."""
    out = [control_name(s) for s in names]
    if len(set(out)) != len(out):
        dup = sorted({s for s in out if out.count(s) > 1})
        raise error(f"{what}: expected names that stay distinct for python-control ('.' -> '_'), "
                    f"got {list(names)} (clashing: {dup})")
    return out


def recorded_names(sys) -> dict | None:
    """The workbench names recorded on ``sys`` by ``to_control``, if its labels are still the recorded ones."""
    rec = getattr(sys, "workbench_names", None)
    if (isinstance(rec, dict) and tuple(sys.input_labels) == tuple(rec.get("control_inputs", ()))
            and tuple(sys.output_labels) == tuple(rec.get("control_outputs", ()))):
        return rec
    return None


def _pade_inputs(model: StateSpaceModel, order) -> StateSpaceModel:
    """``model`` (continuous) with each delayed input preceded by an order-``order`` Pade approximation."""
    import control as ct
    import scipy.signal

    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1:
        raise ModelError(f"pade_order: expected an integer >= 1, got {order!r}")
    n, m = model.n_states, model.n_inputs
    blocks = []
    Dp = np.eye(m)
    for j, tau in enumerate(model.input_delay):
        if tau > 0:
            num, den = ct.pade(float(tau), int(order))
            a, b, c, d = scipy.signal.tf2ss(num, den)
            blocks.append((j, a, b[:, 0], c[0], float(d[0, 0])))
    npd = sum(blk[1].shape[0] for blk in blocks)
    Ap, Bp, Cp = np.zeros((npd, npd)), np.zeros((npd, m)), np.zeros((m, npd))
    i = 0
    for j, a, b, c, d in blocks:
        k = a.shape[0]
        Ap[i:i + k, i:i + k], Bp[i:i + k, j], Cp[j, i:i + k] = a, b, c
        Dp[j, j] = d
        i += k
    A = np.block([[model.A, model.B @ Cp], [np.zeros((npd, n)), Ap]])
    B = np.vstack([model.B @ Dp, Bp])
    C = np.hstack([model.C, model.D @ Cp])
    return StateSpaceModel(A, B, C, model.D @ Dp, 0.0, None, model.input_names, model.output_names)


@dataclass(frozen=True, eq=False)
class StateSpaceModel:
    """A linear state-space model ``x' = A x + B u``, ``y = C x + D u`` (``x+`` if discrete).

    Parameters
    ----------
    A, B, C, D : array_like
        System matrices, shapes ``(n, n)``, ``(n, m)``, ``(l, n)``, ``(l, m)``.
    dt : float
        Sample time in seconds; ``0`` means continuous time.
    input_delay : float or array_like, optional
        Transport delay of each input in seconds (scalar or ``(m,)``). For a discrete model
        the delay acts on the underlying continuous input: a multiple of ``dt`` is a pure
        shift ``z^-N``; :meth:`c2d` of a continuous model never returns a delay (it makes
        the delays states).
    input_names, output_names : sequence of str, optional
        Signal names; default ``u1..um`` and ``y1..yl``.

    Examples
    --------
    >>> m = StateSpaceModel([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
    >>> G = m.frequency_response([1.0])            # shape (n_freq, l, m)
    >>> round(float(abs(G[0, 0, 0]) * (2 * np.pi) ** 2), 12)  # 1/s^2 at 1 Hz
    1.0
    >>> d = StateSpaceModel([[-1.0]], [[1.0]], [[1.0]], [[0.0]], input_delay=2.5e-3).c2d(1e-3)
    >>> d.n_states, d.dt, d.input_delay.tolist()   # 1 plant state + 3 past inputs
    (4, 0.001, [0.0])
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float = 0.0
    input_delay: np.ndarray | float | None = None
    input_names: Sequence[str] | None = None
    output_names: Sequence[str] | None = None

    def __post_init__(self) -> None:
        A, B, C, D = _checked_matrices(self.A, self.B, self.C, self.D, "ABCD", ModelError)
        try:
            dt = float(self.dt)
        except (TypeError, ValueError):
            dt = float("nan")
        if not np.isfinite(dt) or dt < 0:
            raise ModelError(f"dt: expected 0 (continuous) or a sample time > 0 s, got {self.dt}")
        for k, v in dict(A=A, B=B, C=C, D=D, dt=dt).items():
            object.__setattr__(self, k, v)
        m, l = B.shape[1], C.shape[0]
        object.__setattr__(self, "input_delay", _delay_vector(self.input_delay, m))
        object.__setattr__(self, "input_names", _names(self.input_names, m, "u", "input_names", ModelError))
        object.__setattr__(self, "output_names", _names(self.output_names, l, "y", "output_names", ModelError))

    def _replace(self, **changes) -> StateSpaceModel:
        """A copy with some fields changed (what the conversions return)."""
        return dataclasses.replace(self, **changes)

    # -- sizes ---------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    @property
    def is_discrete(self) -> bool:
        return self.dt > 0

    # -- analysis ------------------------------------------------------------------------
    def poles(self) -> np.ndarray:
        """Eigenvalues of ``A`` (z-plane if discrete)."""
        return np.linalg.eigvals(self.A)

    def frequency_response(self, f_hz) -> np.ndarray:
        """Complex response at frequencies ``f_hz`` (Hz), shape ``(n_freq, l, m)``.

        Includes the input delays (as ``exp(-j w tau)``). Discrete models are evaluated at
        ``z = exp(j w dt)``.
        """
        f = as_real_array(f_hz, "f_hz", (0, 1), ModelError).reshape(-1)
        w = 2 * np.pi * f
        s = np.exp(1j * w * self.dt) if self.is_discrete else 1j * w
        G = _response(self.A, self.B, self.C, self.D, s)
        if np.any(self.input_delay):
            G = G * np.exp(-1j * w[:, None, None] * self.input_delay[None, None, :])
        return G

    # -- conversions ---------------------------------------------------------------------
    def c2d(self, dt: float) -> StateSpaceModel:
        """Exact zero-order-hold discretization at sample time ``dt``, input delays as states.

        For an input delay ``tau = N dt + theta`` (``0 <= theta < dt``) the input held over
        ``[k, k+1)`` is ``u[k-N-1]`` for the first ``theta`` seconds and ``u[k-N]`` after
        that; the past inputs ``u[k-1] .. u[k-depth]`` become extra states (a shift register
        appended to the state), so the result has no ``input_delay``. A delayed feedthrough
        ``D`` reads the register too. Without delays this is the plain ZOH
        ``(exp(A dt), int exp(A s) ds B, C, D)``.

        Parameters
        ----------
        dt : float
            Sample time in seconds.

        Returns
        -------
        StateSpaceModel
            Discrete, delay-free, with the same signal names.
        """
        if self.is_discrete:
            raise ModelError("c2d: the model is already discrete (dt > 0)")
        try:
            h = float(dt)
        except (TypeError, ValueError):
            h = float("nan")
        if not h > 0 or not np.isfinite(h):
            raise ModelError(f"dt: expected a sample time > 0 s, got {dt}")
        Ad, Bd = zoh(self.A, self.B, h)
        if not np.any(self.input_delay):
            return self._replace(A=Ad, B=Bd, dt=h)
        N, theta = _split_delay(self.input_delay, h)
        late, early = Bd.copy(), np.zeros_like(Bd)
        for th in np.unique(theta[theta > 0]):
            cols = theta == th
            Phi_late, G_late = zoh(self.A, self.B, h - th)  # second part of the sample: u[k-N]
            _, G_early = zoh(self.A, self.B, th)             # first part: u[k-N-1]
            for j in np.nonzero(cols)[0]:
                late[:, j] = G_late[:, j]
                early[:, j] = Phi_late @ G_early[:, j]
        A, B, C, D = _delay_states(Ad, late, early, N, N + (theta > 0), self.C, self.D)
        return self._replace(A=A, B=B, C=C, D=D, dt=h, input_delay=None)

    def delays_as_states(self) -> StateSpaceModel:
        """The discrete model with its input delays as exact states (no ``input_delay`` left).

        Multiples of ``dt`` become a shift register of past inputs. A fractional part is the
        zero-order hold of the underlying continuous model (:meth:`d2c`, then :meth:`c2d`
        with the delay), exact for a model that is itself a ZOH discretization. Raises
        :class:`ModelError` for a continuous model (use :meth:`c2d`, or a Pade approximation
        in :func:`workbench.interop.to_control`).
        """
        if not self.is_discrete:
            raise ModelError("input_delay: a continuous model's delays become states only by sampling; "
                             "use c2d(dt)")
        if not np.any(self.input_delay):
            return self
        N, theta = _split_delay(self.input_delay, self.dt)
        if np.any(theta > 0):
            try:
                cont = self._replace(input_delay=None).d2c()
            except ModelError as exc:
                raise ModelError(f"input_delay: fractional delays {self.input_delay.tolist()} s at dt = {self.dt:g} s "
                                 f"need the continuous model, which does not exist ({exc})") from exc
            return cont._replace(input_delay=self.input_delay).c2d(self.dt)
        A, B, C, D = _delay_states(self.A, self.B, np.zeros_like(self.B), N, N, self.C, self.D)
        return self._replace(A=A, B=B, C=C, D=D, input_delay=None)

    def d2c(self) -> StateSpaceModel:
        """Exact inverse of the zero-order hold (matrix logarithm).

        Raises :class:`ModelError` for a pole on the closed negative real axis of the
        z-plane, which has no real continuous-time equivalent. Input delays are kept.
        """
        if not self.is_discrete:
            raise ModelError("d2c: the model is already continuous (dt = 0)")
        n, m = self.n_states, self.n_inputs
        z = self.poles()
        bad = z[(np.abs(z.imag) < 1e-9 * np.maximum(1.0, np.abs(z))) & (z.real <= 0)]
        if bad.size:
            raise ModelError(
                f"d2c: poles on the negative real axis of the z-plane have no continuous-time "
                f"equivalent under the zero-order hold; got {np.round(bad.real, 6).tolist()}"
            )
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = self.A, self.B
        M[n:, n:] = np.eye(m)
        # logm of the real Schur form, rotated back: far smaller back-substitution error than
        # logm of M itself when ||A|| is large (stiff flexible modes at 10 kHz).
        T, Z = scipy.linalg.schur(M, output="real")
        L = Z @ scipy.linalg.logm(T) @ Z.T
        if np.iscomplexobj(L):
            # rounding leaves tiny imaginary parts on clusters of poles at z = 1 (rigid modes)
            if np.linalg.norm(L.imag) > 1e-8 * np.linalg.norm(L.real):
                raise ModelError("d2c: the matrix logarithm is not real; the model has no real ZOH equivalent")
            L = L.real
        L = L / self.dt
        return self._replace(A=L[:n, :n], B=L[:n, n:], dt=0.0)

    def to_control(self, *, pade_order: int | None = None):
        """The model as a ``control.StateSpace`` with the same ``dt`` and signal names.

        python-control state spaces have no transport delay, so input delays become states:
        exactly for a discrete model (:meth:`delays_as_states`); a continuous model with a
        nonzero ``input_delay`` is refused (:class:`ModelError`) unless ``pade_order=N`` is
        given, and then each delayed input is preceded by the order-``N`` Pade approximation
        ``control.pade(tau, N)`` (``N`` states per delayed input appended after the model's;
        exact in gain, phase error growing with ``omega tau``). Sampling first (:meth:`c2d`)
        keeps a delay exact.

        Signal names go through :func:`control_name` (python-control rejects ``'.'``); the
        originals are kept on the result as ``workbench_names`` (see
        :func:`workbench.interop.to_control`) and restored by :meth:`from_control`.
        """
        import control as ct

        controller = isinstance(self, LinearController)
        error = ControllerError if controller else ModelError
        inputs = control_names(self.input_names, "input_names", error)
        outputs = control_names(self.output_names, "output_names", error)
        model = self
        if np.any(self.input_delay):
            if self.is_discrete:
                model = self.delays_as_states()
            elif pade_order is None:
                raise ModelError(
                    f"input_delay: a continuous model with input delays {self.input_delay.tolist()} s has no "
                    f"delay-free python-control state space; pass pade_order=N for a Pade approximation, "
                    f"or sample it first (c2d(dt) makes the delays exact states)")
            else:
                model = _pade_inputs(self, pade_order)
        label = self.name if controller else None
        sys = ct.ss(model.A, model.B, model.C, model.D, model.dt if model.is_discrete else 0,
                    inputs=inputs, outputs=outputs, name=None if label is None else control_name(label))
        sys.workbench_names = {
            "kind": "controller" if controller else "model", "name": label,
            "inputs": tuple(self.input_names), "outputs": tuple(self.output_names),
            "control_inputs": tuple(inputs), "control_outputs": tuple(outputs),
        }
        return sys

    @classmethod
    def from_control(cls, sys, *, input_names: Sequence[str] | None = None,
                     output_names: Sequence[str] | None = None, name: str | None = None) -> StateSpaceModel:
        """A model (a controller for ``LinearController.from_control``) from a python-control system.

        ``sys`` is a ``control.StateSpace`` or anything ``control.ss`` converts; ``sys.dt``
        must be ``0`` / ``None`` (continuous) or a sample time > 0 (``True``, an unspecified
        sample time, is refused). Signal names default to the originals recorded by
        :meth:`to_control` (while the system's labels are still the sanitised ones), else
        to the system's labels; a controller's ``name`` to the recorded one, else the
        system's name. The result has no input delay.
        """
        import control as ct

        if not isinstance(sys, ct.StateSpace):
            try:
                sys = ct.ss(sys)
            except Exception as exc:  # python-control raises several types for what it cannot convert
                raise ModelError(f"sys: expected a python-control StateSpace, "
                                 f"got {type(sys).__name__} ({exc})") from exc
        rec = recorded_names(sys)
        dt = sys.dt
        if dt is True or (dt is not None and not isinstance(dt, (int, float, np.integer, np.floating))):
            raise ModelError(f"sys.dt: expected 0 (continuous) or a sample time > 0 s, got {dt!r} (unspecified)")
        dt = 0.0 if dt is None else float(dt)
        inputs = input_names if input_names is not None else (rec["inputs"] if rec else list(sys.input_labels))
        outputs = output_names if output_names is not None else (rec["outputs"] if rec else list(sys.output_labels))
        A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
        if issubclass(cls, LinearController):
            if not dt > 0:
                raise ControllerError(f"sys.dt: expected a discrete system (dt > 0) for a controller, got {dt!r}")
            if name is None:
                name = rec["name"] if rec and rec.get("name") is not None else (
                    "controller" if re.fullmatch(r"sys\[\d*\]", str(sys.name)) else str(sys.name))
            return LinearController(A, B, C, D, dt, inputs, outputs, name=name)
        return StateSpaceModel(A, B, C, D, dt, None, inputs, outputs)

    def transform(self, T) -> StateSpaceModel:
        """Similarity transform ``x = T z``: returns ``(T^-1 A T, T^-1 B, C T, D)``."""
        T = as_real_array(T, "T", 2, ModelError)
        check_shape(T, (self.n_states, self.n_states), "T", ModelError)
        Ti = np.linalg.inv(T)
        return self._replace(A=Ti @ self.A @ T, B=Ti @ self.B, C=self.C @ T)


# -- controllers ------------------------------------------------------------------------------
@runtime_checkable
class Controller(Protocol):
    """What closes a loop: a discrete controller from measured outputs to plant inputs.

    The loop convention (``docs/controller.md``): at sample ``k`` the controller is fed
    ``e[k] = y[k] - r[k]`` (feedback sign inside: a positive error makes a restoring force)
    and the ``u`` it returns is applied from sample ``k + 1`` (one sample of computation
    delay, held by the zero-order hold). ``n_batch`` loops run in parallel, so signals are
    ``(n_batch, n)`` arrays.

    The controller itself is immutable; its memory is the ``state`` object that
    :meth:`reset` creates and :meth:`step` returns updated. For :class:`LinearController`
    that is the ``(n_batch, n_states)`` state array; a constrained controller may keep
    anything there (an estimator state, the previous solution as a warm start, ...).

    Attributes
    ----------
    dt : float
        Sample time in seconds.
    input_names : tuple of str
        The measured outputs it reads (``n_in`` of them).
    output_names : tuple of str
        The plant inputs it drives (``n_out``).
    """

    dt: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]

    def reset(self, n_batch: int = 1) -> Any:
        """The state of ``n_batch`` parallel loops before the first sample."""
        ...

    def step(self, state: Any, e: np.ndarray) -> tuple[Any, np.ndarray]:
        """One sample: ``e`` ``(n_batch, n_in)`` -> ``(next state, u (n_batch, n_out))``."""
        ...


@dataclass(frozen=True, eq=False, init=False)
class LinearController(StateSpaceModel):
    """A discrete linear controller ``x+ = Ak x + Bk e``, ``u = Ck x + Dk e`` (a :class:`Controller`).

    A discrete :class:`StateSpaceModel` (``A = Ak`` ... ``D = Dk``, no input delay) from the
    measured outputs (``e = y - r``, feedback sign inside) to the plant inputs, with a
    ``name``. Its frequency response is ``K(z)`` without the loop's one-sample computation
    delay.

    Parameters
    ----------
    Ak, Bk, Ck, Dk : array_like
        Matrices ``(n, n)``, ``(n, l)``, ``(m, n)``, ``(m, l)``.
    dt : float
        Sample time in seconds (> 0).
    input_names : sequence of str, optional
        The measured outputs it reads (default ``y1..yl``).
    output_names : sequence of str, optional
        The plant inputs it drives (default ``u1..um``).
    name : str
        A label.

    Examples
    --------
    >>> K = LinearController([[1.0]], [[1e-4]], [[2.0]], [[5.0]], 1e-4, ["x"], ["u1"], name="PI")
    >>> x = K.reset(2)                                 # two parallel loops
    >>> x, u = K.step(x, np.array([[1.0], [0.5]]))
    >>> u.ravel().tolist(), isinstance(K, Controller)
    ([5.0, 2.5], True)
    """

    name: str = "controller"

    def __init__(self, Ak, Bk, Ck, Dk, dt: float, input_names: Sequence[str] | None = None,
                 output_names: Sequence[str] | None = None, name: str = "controller") -> None:
        A, B, C, D = _checked_matrices(Ak, Bk, Ck, Dk, ("Ak", "Bk", "Ck", "Dk"), ControllerError)
        try:
            h = float(dt)
        except (TypeError, ValueError):
            h = float("nan")
        if not (np.isfinite(h) and h > 0):
            raise ControllerError(f"dt: expected a sample time > 0 s, got {dt}")
        for k, v in dict(A=A, B=B, C=C, D=D, dt=h, input_delay=np.zeros(B.shape[1]), name=str(name)).items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "input_names", _names(input_names, B.shape[1], "y", "input_names", ControllerError))
        object.__setattr__(self, "output_names", _names(output_names, C.shape[0], "u", "output_names", ControllerError))

    def _replace(self, **changes) -> StateSpaceModel:
        kw = {f.name: getattr(self, f.name) for f in dataclasses.fields(StateSpaceModel)}
        kw.update(changes)
        if kw["dt"] > 0 and not np.any(kw["input_delay"] if kw["input_delay"] is not None else 0.0):
            return LinearController(kw["A"], kw["B"], kw["C"], kw["D"], kw["dt"], kw["input_names"],
                                    kw["output_names"], self.name)
        return StateSpaceModel(**kw)  # continuous (d2c) or delayed: a plain model

    @property
    def Ak(self) -> np.ndarray:
        return self.A

    @property
    def Bk(self) -> np.ndarray:
        return self.B

    @property
    def Ck(self) -> np.ndarray:
        return self.C

    @property
    def Dk(self) -> np.ndarray:
        return self.D

    # -- the Controller protocol ---------------------------------------------------------
    def reset(self, n_batch: int = 1) -> np.ndarray:
        """Zero state of ``n_batch`` parallel loops, shape ``(n_batch, n_states)``."""
        return np.zeros((n_batch, self.n_states))

    def initial_state(self, n_batch: int = 1) -> np.ndarray:
        """Same as :meth:`reset`."""
        return self.reset(n_batch)

    def step(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One sample for ``n_batch`` parallel loops: returns ``(x_next, u)``; shapes (n_batch, .)."""
        u = x @ self.Ck.T + y @ self.Dk.T
        return x @ self.Ak.T + y @ self.Bk.T, u


@dataclass(frozen=True, eq=False)
class ModalModel:
    """The paper's modal-decomposition-dependent model (eqs. (5)-(8)).

    Parameters
    ----------
    omega : array_like, shape (n_modes,)
        Undamped natural frequencies in rad/s (``0`` for a rigid-body mode).
    zeta : array_like, shape (n_modes,)
        Damping ratios (ignored for rigid modes, kept as given).
    b : array_like, shape (n_modes, m)
        Modal input rows ``b_i``.
    c_q, c_v : array_like, shape (l, n_modes)
        Modal output columns (position and velocity).
    D : array_like, shape (l, m), optional
        Feedthrough; zero by default.
    input_delay : float or array_like, optional
        Input transport delay in seconds.
    kinds : sequence of {"rigid", "flexible", "real"}, optional
        Mode kinds; by default ``rigid`` where ``omega == 0``, ``real`` where ``zeta >= 1``
        and ``flexible`` otherwise.
    input_names, output_names, mode_names : sequence of str, optional
    """

    omega: np.ndarray
    zeta: np.ndarray
    b: np.ndarray
    c_q: np.ndarray
    c_v: np.ndarray
    D: np.ndarray | None = None
    input_delay: np.ndarray | float | None = None
    kinds: Sequence[str] | None = None
    input_names: Sequence[str] | None = None
    output_names: Sequence[str] | None = None
    mode_names: Sequence[str] | None = None

    def __post_init__(self) -> None:
        omega = as_real_array(self.omega, "omega", 1, ModelError)
        k = omega.size
        zeta = as_real_array(self.zeta, "zeta", 1, ModelError)
        check_shape(zeta, (k,), "zeta", ModelError)
        b = as_real_array(self.b, "b", 2, ModelError)
        check_shape(b, (k, None), "b", ModelError)
        m = b.shape[1]
        c_q = as_real_array(self.c_q, "c_q", 2, ModelError)
        check_shape(c_q, (None, k), "c_q", ModelError)
        l = c_q.shape[0]
        c_v = as_real_array(self.c_v, "c_v", 2, ModelError)
        check_shape(c_v, (l, k), "c_v", ModelError)
        D = np.zeros((l, m)) if self.D is None else as_real_array(self.D, "D", 2, ModelError)
        check_shape(D, (l, m), "D", ModelError)
        if np.any(omega < 0):
            raise ModelError(f"omega: expected natural frequencies >= 0 rad/s, got {omega.tolist()}")
        if self.kinds is None:
            kinds = tuple("rigid" if w == 0 else ("real" if z >= 1 else "flexible") for w, z in zip(omega, zeta))
        else:
            kinds = tuple(str(x) for x in self.kinds)
            if len(kinds) != k or not set(kinds) <= {"rigid", "flexible", "real"}:
                raise ModelError(f"kinds: expected {k} of 'rigid', 'flexible', 'real', got {list(kinds)}")
        for key, v in dict(omega=omega, zeta=zeta, b=b, c_q=c_q, c_v=c_v, D=D, kinds=kinds).items():
            object.__setattr__(self, key, v)
        object.__setattr__(self, "input_delay", _delay_vector(self.input_delay, m))
        object.__setattr__(self, "input_names", _names(self.input_names, m, "u", "input_names", ModelError))
        object.__setattr__(self, "output_names", _names(self.output_names, l, "y", "output_names", ModelError))
        default_modes = [f"rigid{i + 1}" if kd == "rigid" else f"m{i + 1}" for i, kd in enumerate(kinds)]
        mode_names = _names(self.mode_names or default_modes, k, "mode", "mode_names", ModelError)
        object.__setattr__(self, "mode_names", mode_names)

    # -- sizes and views -----------------------------------------------------------------
    @property
    def n_modes(self) -> int:
        return self.omega.size

    @property
    def n_inputs(self) -> int:
        return self.b.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.c_q.shape[0]

    @property
    def frequency_hz(self) -> np.ndarray:
        return self.omega / (2 * np.pi)

    def indices(self, kind: ModeKind) -> np.ndarray:
        """Indices of the modes of one kind."""
        return np.array([i for i, k in enumerate(self.kinds) if k == kind], dtype=int)

    def select(self, index) -> ModalModel:
        """A model with only the modes ``index`` (ints or a boolean mask); D kept."""
        idx = np.arange(self.n_modes)[index]
        return dataclasses.replace(
            self, omega=self.omega[idx], zeta=self.zeta[idx], b=self.b[idx], c_q=self.c_q[:, idx],
            c_v=self.c_v[:, idx], kinds=[self.kinds[i] for i in idx],
            mode_names=[self.mode_names[i] for i in idx],
        )

    # -- responses -----------------------------------------------------------------------
    def mode_contributions(self, f_hz) -> np.ndarray:
        """Per-mode responses (mode superposition), shape ``(n_modes, n_freq, l, m)``.

        Excludes ``D``; includes the input delays. ``frequency_response`` is their sum plus D.
        """
        f = as_real_array(f_hz, "f_hz", (0, 1), ModelError).reshape(-1)
        s = 2j * np.pi * f
        den = s[None, :] ** 2 + 2 * (self.zeta * self.omega)[:, None] * s[None, :] + (self.omega**2)[:, None]
        num = self.c_q.T[:, None, :] + s[None, :, None] * self.c_v.T[:, None, :]  # (k, f, l)
        G = (num / den[:, :, None])[..., None] * self.b[:, None, None, :]
        if np.any(self.input_delay):
            G = G * np.exp(-s[None, :, None, None] * self.input_delay[None, None, None, :])
        return G

    def frequency_response(self, f_hz) -> np.ndarray:
        """Complex response at ``f_hz`` (Hz), shape ``(n_freq, l, m)``."""
        f = as_real_array(f_hz, "f_hz", (0, 1), ModelError).reshape(-1)
        G = self.mode_contributions(f).sum(axis=0) + self.D[None]
        if np.any(self.input_delay):
            G = G + (np.exp(-2j * np.pi * f[:, None, None] * self.input_delay[None, None, :]) - 1) * self.D[None]
        return G

    def zoh_response(self, f_hz, dt: float) -> np.ndarray:
        """Exact zero-order-hold response at ``f_hz`` for sample time ``dt``, mode by mode.

        The same as ``self.to_statespace().c2d(dt).frequency_response(f_hz)`` (fractional input
        delays included: a delay ``(d + delta) dt`` gives ``(zI - Phi)^-1 (Gamma((1 - delta) dt) +
        Phi((1 - delta) dt) Gamma(delta dt) z^-1) z^-d`` per 2x2 mode block), at the cost of a few
        2x2 operations per mode and line instead of a solve of the whole state per line.

        Examples
        --------
        >>> m = paper_model()
        >>> f = np.array([10.0, 918.0, 2000.0])
        >>> G = m.zoh_response(f, 1e-4)
        >>> bool(np.allclose(G, m.to_statespace().c2d(1e-4).frequency_response(f), rtol=1e-9, atol=0))
        True
        """
        f = as_real_array(f_hz, "f_hz", (0, 1), ModelError).reshape(-1)
        if not dt > 0:
            raise ModelError(f"dt: expected a sample time > 0 s, got {dt!r}")
        z = np.exp(2j * np.pi * f * dt)
        l, m = self.n_outputs, self.n_inputs
        steps = self.input_delay / dt
        d = np.floor(steps + 1e-9).astype(int)
        frac = steps - d
        frac[frac < 1e-9] = 0.0
        groups = {}
        for j in range(m):
            groups.setdefault((int(d[j]), float(frac[j])), []).append(j)
        G = np.zeros((f.size, l, m), complex) + self.D[None]
        e = np.array([[0.0], [1.0]])
        for i in range(self.n_modes):
            A = np.array([[0.0, 1.0], [-self.omega[i] ** 2, -2 * self.zeta[i] * self.omega[i]]])
            Phi, Gam = zoh(A, e, dt)
            a, b, c, dd = Phi[0, 0], Phi[0, 1], Phi[1, 0], Phi[1, 1]
            det = (z - a) * (z - dd) - b * c                              # (zI - Phi)^-1 = adj / det
            Ci = np.stack([self.c_q[:, i], self.c_v[:, i]], axis=1)      # (l, 2)
            for (dk, fr), cols in groups.items():
                if fr > 0:
                    P1, G1 = zoh(A, e, (1 - fr) * dt)
                    _, G0 = zoh(A, e, fr * dt)
                    g = G1[:, 0][None] + (P1 @ G0)[:, 0][None] / z[:, None]  # (n, 2)
                else:
                    g = np.broadcast_to(Gam[:, 0], (f.size, 2))
                h0 = ((z - dd) * g[:, 0] + b * g[:, 1]) / det
                h1 = (c * g[:, 0] + (z - a) * g[:, 1]) / det
                h = np.stack([h0, h1], axis=1) * z[:, None] ** (-dk)      # (n, 2)
                G[:, :, cols] += (h @ Ci.T)[:, :, None] * self.b[i, cols][None, None, :]
        return G

    def to_statespace(self) -> StateSpaceModel:
        """The paper's block form (eqs. (7)-(8)): state ``[q_1, q_1', q_2, q_2', ...]``."""
        k, m, l = self.n_modes, self.n_inputs, self.n_outputs
        A = np.zeros((2 * k, 2 * k))
        B = np.zeros((2 * k, m))
        C = np.zeros((l, 2 * k))
        for i in range(k):
            A[2 * i, 2 * i + 1] = 1.0
            A[2 * i + 1, 2 * i] = -self.omega[i] ** 2
            A[2 * i + 1, 2 * i + 1] = -2 * self.zeta[i] * self.omega[i]
            B[2 * i + 1] = self.b[i]
            C[:, 2 * i] = self.c_q[:, i]
            C[:, 2 * i + 1] = self.c_v[:, i]
        return StateSpaceModel(A, B, C, self.D, 0.0, self.input_delay, self.input_names, self.output_names)

    def poles(self) -> np.ndarray:
        """Continuous-time poles of every mode, two per mode."""
        return np.concatenate([np.roots([1.0, 2 * z * w, w * w]) if w > 0 else np.zeros(2)
                               for w, z in zip(self.omega, self.zeta)]) if self.n_modes else np.zeros(0)

    @classmethod
    def paper(cls) -> ModalModel:
        """The paper's identified 6-DOF wafer stage (eqs. (19)-(27), Table 1)."""
        return paper_model()


def paper_model() -> ModalModel:
    """Build the paper's stage model from the package data file ``paper_model.json``.

    6 rigid-body modes (x, y, z, thx, thy, thz) whose output columns are unit vectors, and
    flexible modes at 918.4 Hz (zeta 0.0091) and 1031.5 Hz (zeta 0.0095).
    """
    raw = json.loads(resources.files("workbench").joinpath("data/paper_model.json").read_text())
    rigid = raw["rigid_modes"]
    flex = raw["flexible_modes"]
    rows = raw["b_rows_eq24"]
    cols = raw["flexible_output_columns_eq25"]
    n_r, n_f = len(rigid), len(flex["frequency_hz"])
    b = np.array([rows[name] for name in rigid] + [rows[f"m{i + 1}"] for i in range(n_f)], float)
    c_q = np.zeros((6, n_r + n_f))
    c_v = np.zeros((6, n_r + n_f))
    c_q[:, :n_r] = np.eye(6)
    for i in range(n_f):
        c_q[:, n_r + i] = cols[f"c_q{i + 1}"]
        c_v[:, n_r + i] = cols[f"c_v{i + 1}"]
    omega = np.concatenate([np.zeros(n_r), 2 * np.pi * np.asarray(flex["frequency_hz"], float)])
    zeta = np.concatenate([np.zeros(n_r), np.asarray(flex["damping_ratio"], float)])
    return ModalModel(
        omega, zeta, b, c_q, c_v,
        input_names=[f"u{i + 1}" for i in range(6)], output_names=cols["rows"],
        mode_names=list(rigid) + [f"m{i + 1}" for i in range(n_f)],
    )
