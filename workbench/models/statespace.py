"""The linear state-space model of the package (plants; controllers are its subclass)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .._checks import as_real_array, check_shape
from .._checks import names as _names
from ..errors import ModelError
from .conversion import system_parts, to_control
from .lti import _checked_matrices, _delay_states, _delay_vector, _response, _split_delay, zoh, zoh_delayed

__all__ = ["StateSpaceModel"]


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
        if not np.any(self.input_delay):
            Ad, Bd = zoh(self.A, self.B, h)
            return self._replace(A=Ad, B=Bd, dt=h)
        Ad, N, theta, late, early = zoh_delayed(self.A, self.B, h, self.input_delay)
        A, B, C, D = _delay_states(Ad, late, early, N, N + (theta > 0), self.C, self.D)
        return self._replace(A=A, B=B, C=C, D=D, dt=h, input_delay=None)

    def with_computation_delay(self) -> StateSpaceModel:
        """The discrete model behind one sample of computation delay: state ``[x, u_a]``.

        The input ``u`` is applied one sample later, ``u_a+ = u``: ``[x; u_a]+ = [[A, B], [0, 0]]
        [x; u_a] + [0; I] u`` and ``y = [C, D] [x; u_a]`` (no feedthrough left). The one such
        augmentation of the package: the closed-loop matrix, the pole-placement and MPC design
        models. Input delays must already be states (:meth:`delays_as_states`).

        Examples
        --------
        >>> g = StateSpaceModel([[0.5]], [[1.0]], [[1.0]], [[2.0]], dt=1.0).with_computation_delay()
        >>> g.A.tolist(), g.B.ravel().tolist(), g.C.tolist(), g.D.tolist()
        ([[0.5, 1.0], [0.0, 0.0]], [0.0, 1.0], [[1.0, 2.0]], [[0.0]])
        """
        if not self.is_discrete or np.any(self.input_delay):
            raise ModelError(f"with_computation_delay: expected a discrete model without input delay, got dt = "
                             f"{self.dt:g} s, input_delay {self.input_delay.tolist()} s")
        n, m = self.n_states, self.n_inputs
        A = np.block([[self.A, self.B], [np.zeros((m, n + m))]])
        B = np.vstack([np.zeros((n, m)), np.eye(m)])
        return StateSpaceModel(A, B, np.hstack([self.C, self.D]), np.zeros_like(self.D), self.dt, None,
                               self.input_names, self.output_names)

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
        return to_control(self, pade_order=pade_order)

    @classmethod
    def from_control(cls, sys, *, input_names: Sequence[str] | None = None,
                     output_names: Sequence[str] | None = None, name: str | None = None) -> StateSpaceModel:
        """A model (a controller for :meth:`LinearController.from_control
        <workbench.models.LinearController.from_control>`) from a python-control system.

        ``sys`` is a ``control.StateSpace`` or anything ``control.ss`` converts; ``sys.dt``
        must be ``0`` / ``None`` (continuous) or a sample time > 0 (``True``, an unspecified
        sample time, is refused). Signal names default to the originals recorded by
        :meth:`to_control` (while the system's labels are still the sanitised ones), else
        to the system's labels; a controller's ``name`` to the recorded one, else the
        system's name. The result has no input delay.
        """
        A, B, C, D, dt, inputs, outputs, _, _ = system_parts(sys, input_names, output_names)
        return StateSpaceModel(A, B, C, D, dt, None, inputs, outputs)

    def transform(self, T) -> StateSpaceModel:
        """Similarity transform ``x = T z``: returns ``(T^-1 A T, T^-1 B, C T, D)``."""
        T = as_real_array(T, "T", 2, ModelError)
        check_shape(T, (self.n_states, self.n_states), "T", ModelError)
        Ti = np.linalg.inv(T)
        return self._replace(A=Ti @ self.A @ T, B=Ti @ self.B, C=self.C @ T)

