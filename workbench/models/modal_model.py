"""The paper's modal-decomposition-dependent model and the paper's stage."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Literal

import numpy as np

from .._checks import as_real_array, check_shape
from .._checks import names as _names
from ..errors import ModelError
from .lti import _delay_vector, zoh_delayed
from .statespace import StateSpaceModel

__all__ = ["ModalModel", "ModeKind", "MODE_KINDS", "INTEGRATING_KINDS", "paper_model"]

ModeKind = Literal["rigid", "flexible", "real", "viscous"]
#: Every mode kind (:data:`ModeKind`).
MODE_KINDS = ("rigid", "flexible", "real", "viscous")
#: The kinds with a pole at ``s = 0`` (an integrator): a rigid mode, with or without viscous damping.
INTEGRATING_KINDS = ("rigid", "viscous")


@dataclass(frozen=True, eq=False)
class ModalModel:
    """The paper's modal-decomposition-dependent model (eqs. (5)-(8)).

    Parameters
    ----------
    omega : array_like, shape (n_modes,)
        Undamped natural frequencies in rad/s (``0`` for a rigid-body mode; for a ``"viscous"``
        mode the rate of its real pole ``s = -omega``, i.e. viscous damping over mass).
    zeta : array_like, shape (n_modes,)
        Damping ratios (ignored for rigid and viscous modes, kept as given).
    b : array_like, shape (n_modes, m)
        Modal input rows ``b_i``.
    c_q, c_v : array_like, shape (l, n_modes)
        Modal output columns (position and velocity).
    D : array_like, shape (l, m), optional
        Feedthrough; zero by default.
    input_delay : float or array_like, optional
        Input transport delay in seconds.
    kinds : sequence of {"rigid", "flexible", "real", "viscous"}, optional
        Mode kinds; by default ``rigid`` where ``omega == 0``, ``real`` where ``zeta >= 1``
        and ``flexible`` otherwise (``viscous`` only when given).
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
            if len(kinds) != k or not set(kinds) <= set(MODE_KINDS):
                raise ModelError(f"kinds: expected {k} of {', '.join(map(repr, MODE_KINDS))}, got {list(kinds)}")
        for key, v in dict(omega=omega, zeta=zeta, b=b, c_q=c_q, c_v=c_v, D=D, kinds=kinds).items():
            object.__setattr__(self, key, v)
        object.__setattr__(self, "input_delay", _delay_vector(self.input_delay, m))
        object.__setattr__(self, "input_names", _names(self.input_names, m, "u", "input_names", ModelError))
        object.__setattr__(self, "output_names", _names(self.output_names, l, "y", "output_names", ModelError))
        default_modes = [f"rigid{i + 1}" if kd in INTEGRATING_KINDS else f"m{i + 1}" for i, kd in enumerate(kinds)]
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

    def integrating(self) -> np.ndarray:
        """Indices of the modes with a pole at ``s = 0``: rigid and viscous (:data:`INTEGRATING_KINDS`)."""
        return np.array([i for i, k in enumerate(self.kinds) if k in INTEGRATING_KINDS], dtype=int)

    def block_coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness ``k_i`` and damping ``c_i`` of every mode block ``[[0, 1], [-k_i, -c_i]]``.

        ``k = w^2``, ``c = 2 zeta w``, except a viscous mode: ``k = 0``, ``c = w`` (its real pole's rate).

        Examples
        --------
        >>> m = ModalModel([0.0, 2.0, 10.0], [0.0, 0.0, 0.1], np.ones((3, 1)), np.ones((1, 3)), np.zeros((1, 3)),
        ...                kinds=["rigid", "viscous", "flexible"])
        >>> [v.tolist() for v in m.block_coefficients()]
        [[0.0, 0.0, 100.0], [0.0, 2.0, 2.0]]
        """
        viscous = np.array([k == "viscous" for k in self.kinds], bool)
        k = np.where(viscous, 0.0, self.omega**2)
        c = np.where(viscous, self.omega, 2 * self.zeta * self.omega)
        return k, c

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
        kk, cc = self.block_coefficients()
        den = s[None, :] ** 2 + cc[:, None] * s[None, :] + kk[:, None]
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
        l, m, k = self.n_outputs, self.n_inputs, self.n_modes
        G = np.zeros((f.size, l, m), complex) + self.D[None]
        if k == 0:
            return G
        kk, cc = self.block_coefficients()
        A = np.zeros((k, 2, 2))                   # every mode's block, stacked: one exponential each
        A[:, 0, 1], A[:, 1, 0], A[:, 1, 1] = 1.0, -kk, -cc
        e = np.zeros((k, 2, m))
        e[:, 1] = 1.0                             # the modal force enters the velocity, one column per input
        Phi, N, _, late, early = zoh_delayed(A, e, dt, self.input_delay)
        a, b, c, d = (Phi[:, i, j][:, None, None] for i, j in ((0, 0), (0, 1), (1, 0), (1, 1)))
        zz = z[None, :, None]
        g0 = late[:, None, 0] + early[:, None, 0] / zz                   # (k, n_f, m)
        g1 = late[:, None, 1] + early[:, None, 1] / zz
        w = zz ** (-N[None, None, :]) * self.b[:, None, :] / ((zz - a) * (zz - d) - b * c)
        h0 = ((zz - d) * g0 + b * g1) * w                                  # (zI - Phi)^-1 = adj / det
        h1 = (c * g0 + (zz - a) * g1) * w
        H = np.concatenate([h0, h1]).reshape(2 * k, -1)                    # sum over the modes: one product
        G += (np.hstack([self.c_q, self.c_v]) @ H).reshape(l, f.size, m).transpose(1, 0, 2)
        return G

    def to_statespace(self) -> StateSpaceModel:
        """The paper's block form (eqs. (7)-(8)): state ``[q_1, q_1', q_2, q_2', ...]``."""
        k, m, l = self.n_modes, self.n_inputs, self.n_outputs
        A = np.zeros((2 * k, 2 * k))
        B = np.zeros((2 * k, m))
        C = np.zeros((l, 2 * k))
        kk, cc = self.block_coefficients()
        for i in range(k):
            A[2 * i, 2 * i + 1] = 1.0
            A[2 * i + 1, 2 * i] = -kk[i]
            A[2 * i + 1, 2 * i + 1] = -cc[i]
            B[2 * i + 1] = self.b[i]
            C[:, 2 * i] = self.c_q[:, i]
            C[:, 2 * i + 1] = self.c_v[:, i]
        return StateSpaceModel(A, B, C, self.D, 0.0, self.input_delay, self.input_names, self.output_names)

    def poles(self) -> np.ndarray:
        """Continuous-time poles of every mode, two per mode."""
        kk, cc = self.block_coefficients()
        return np.concatenate([np.roots([1.0, c, k]) if (k > 0 or c > 0) else np.zeros(2)
                               for k, c in zip(kk, cc)]) if self.n_modes else np.zeros(0)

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
