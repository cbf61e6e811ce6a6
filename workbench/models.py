"""The workbench's two model types: :class:`StateSpaceModel` and :class:`ModalModel`.

Both are frozen dataclasses of numpy arrays plus names. Models are continuous-time unless
``dt > 0``. Frequency responses are arrays shaped ``(n_freq, n_outputs, n_inputs)`` and take
frequencies in Hz. Units are the paper's consistent "stage units" (inputs in actuator units,
outputs in position units, time in seconds).

``StateSpaceModel`` is what identification produces and what model files
(``workbench.model/1``, see ``docs/model.md``) hold. ``ModalModel`` is the paper's
modal-decomposition-dependent model (eqs. (5)-(8)): every mode ``i`` is a 2x2 block
``A_i = [[0, 1], [-w_i^2, -2 zeta_i w_i]]``, ``B_i = [[0...0], [b_i]]``,
``C_i = [c_qi, c_vi]``; rigid-body modes have ``w_i = 0``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from importlib import resources
from typing import Literal, Sequence

import numpy as np
import scipy.linalg

from ._checks import as_real_array, check_shape, names as _names
from .errors import ModelError

__all__ = ["StateSpaceModel", "ModalModel", "ModeKind", "paper_model"]

ModeKind = Literal["rigid", "flexible", "real"]


def _delay_vector(value, m: int, error=ModelError) -> np.ndarray:
    tau = as_real_array(0.0 if value is None else value, "input_delay", (0, 1), error)
    tau = np.broadcast_to(tau, (m,)).astype(float).copy() if tau.ndim == 0 else tau
    if tau.shape != (m,):
        raise error(f"input_delay: expected a scalar or {m} values (one per input), got shape {tau.shape}")
    if np.any(tau < 0):
        raise error(f"input_delay: expected delays >= 0 s, got {tau.tolist()}")
    return tau


@dataclass(frozen=True, eq=False)
class StateSpaceModel:
    """A linear state-space model ``x' = A x + B u``, ``y = C x + D u``.

    Parameters
    ----------
    A, B, C, D : array_like
        System matrices, shapes ``(n, n)``, ``(n, m)``, ``(l, n)``, ``(l, m)``.
    dt : float
        Sample time in seconds; ``0`` means continuous time.
    input_delay : float or array_like, optional
        Transport delay of each input in seconds (scalar or ``(m,)``).
    input_names, output_names : sequence of str, optional
        Signal names; default ``u1..um`` and ``y1..yl``.

    Examples
    --------
    >>> m = StateSpaceModel([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
    >>> abs(m.frequency_response([1.0])[0, 0, 0] * (2 * np.pi) ** 2)  # 1/s^2 at 1 Hz
    1.0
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
        A = as_real_array(self.A, "A", 2, ModelError)
        n = A.shape[0]
        check_shape(A, (n, n), "A", ModelError)
        B = as_real_array(self.B, "B", 2, ModelError)
        check_shape(B, (n, None), "B", ModelError)
        m = B.shape[1]
        C = as_real_array(self.C, "C", 2, ModelError)
        check_shape(C, (None, n), "C", ModelError)
        l = C.shape[0]
        D = as_real_array(self.D, "D", 2, ModelError)
        check_shape(D, (l, m), "D", ModelError)
        dt = float(self.dt)
        if not np.isfinite(dt) or dt < 0:
            raise ModelError(f"dt: expected 0 (continuous) or a sample time > 0 s, got {self.dt}")
        for k, v in dict(A=A, B=B, C=C, D=D, dt=dt).items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "input_delay", _delay_vector(self.input_delay, m))
        object.__setattr__(self, "input_names", _names(self.input_names, m, "u", "input_names", ModelError))
        object.__setattr__(self, "output_names", _names(self.output_names, l, "y", "output_names", ModelError))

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

        Includes the input delays. Discrete models are evaluated at ``z = exp(j w dt)``.
        """
        f = as_real_array(f_hz, "f_hz", (0, 1), ModelError).reshape(-1)
        w = 2 * np.pi * f
        s = np.exp(1j * w * self.dt) if self.is_discrete else 1j * w
        n = self.n_states
        if n == 0:
            G = np.broadcast_to(self.D, (f.size,) + self.D.shape).astype(complex)
        else:
            # Solve in the Hessenberg-free way: eigen-decomposition is fragile for defective
            # A (double integrators), so use batched linear solves.
            M = s[:, None, None] * np.eye(n)[None] - self.A[None]
            X = np.linalg.solve(M, np.broadcast_to(self.B, (f.size, n, self.n_inputs)))
            G = self.C[None] @ X + self.D[None]
        if np.any(self.input_delay):
            G = G * np.exp(-1j * w[:, None, None] * self.input_delay[None, None, :])
        return G

    # -- conversions ---------------------------------------------------------------------
    def c2d(self, dt: float) -> "StateSpaceModel":
        """Zero-order-hold discretization at sample time ``dt`` (input delays carried along)."""
        if self.is_discrete:
            raise ModelError("c2d: the model is already discrete (dt > 0)")
        if not dt > 0:
            raise ModelError(f"dt: expected a sample time > 0 s, got {dt}")
        n, m = self.n_states, self.n_inputs
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = self.A, self.B
        E = scipy.linalg.expm(M * dt)
        return dataclasses.replace(self, A=E[:n, :n], B=E[:n, n:], dt=float(dt))

    def d2c(self) -> "StateSpaceModel":
        """Exact inverse of the zero-order hold (matrix logarithm).

        Raises :class:`ModelError` for a pole on the closed negative real axis of the
        z-plane, which has no real continuous-time equivalent.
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
        return dataclasses.replace(self, A=L[:n, :n], B=L[:n, n:], dt=0.0)

    def to_control(self):
        """The model as a ``control.StateSpace`` (input delays are not represented)."""
        import control as ct

        return ct.ss(self.A, self.B, self.C, self.D, self.dt if self.is_discrete else 0,
                     inputs=list(self.input_names), outputs=list(self.output_names))

    def transform(self, T) -> "StateSpaceModel":
        """Similarity transform ``x = T z``: returns ``(T^-1 A T, T^-1 B, C T, D)``."""
        T = as_real_array(T, "T", 2, ModelError)
        check_shape(T, (self.n_states, self.n_states), "T", ModelError)
        Ti = np.linalg.inv(T)
        return dataclasses.replace(self, A=Ti @ self.A @ T, B=Ti @ self.B, C=self.C @ T)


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
        object.__setattr__(self, "mode_names", _names(self.mode_names or default_modes, k, "mode", "mode_names", ModelError))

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

    def select(self, index) -> "ModalModel":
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
    def paper(cls) -> "ModalModel":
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
