"""The MPC's quadratic programs: the condensed formulation in the perturbation of the LQR
law, the plain sparse one, and the solvers behind one small interface.

Prediction model and cost (see :mod:`workbench.controllers.mpc`): ``z+ = A z + B v`` with
the stage cost ``z'Q z + 2 z'S v + v'R v`` and the terminal cost ``z_N' P z_N``, ``P`` the
solution of the DARE and ``K`` its gain.

Condensed, change of variables (:class:`CondensedQP`)
-----------------------------------------------------
Every predicted input is written as the LQR law plus a perturbation, ``v_i = -K z_i + c_i``.
With the DARE's ``P`` the cost is then exactly ``z_0'P z_0 + sum_i c_i' W c_i`` with
``W = R + B'P B`` (completing the squares stage by stage), so with ``c_i = sigma L^-T chat_i``
(``W = L L'``) the Hessian is the identity: the condition number is 1 by construction, the
linear term is zero and the unconstrained optimum is ``chat = 0``, i.e. the LQR law. The
predicted inputs, their increments and the predicted outputs are affine in ``chat``
(``G chat + F z_0``, dense lower block-triangular ``G``), every row scaled by its bound.
Only the bound vectors change from one sample to the next, so a solver's factorization is
reused. The shifted previous solution with a zero last block (the LQR tail) is the warm start.

Plain sparse (:class:`SparseQP`)
--------------------------------
The textbook formulation: states and inputs as variables in physical units, the dynamics as
equality constraints, the same cost and bounds. Benchmarks compare the two at equal accuracy.

Solvers
-------
:class:`OSQPSolver` (OSQP, factorization kept across steps, warm started) and the exact
reference :class:`DAQPSolver` (dual active set, optional dependency ``daqp``) solve a
:class:`QPData` through the same ``solve(l, u, warm=None, z0=None) -> x`` interface;
:class:`CondensedOSQP`, the MPC's solver, runs OSQP on the scaled-input form of a
:class:`CondensedQP` and makes its solution exact by an active-set step certified by the KKT
conditions (:meth:`CondensedQP.refine`).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.linalg.lapack import dposv as _posv

from ..errors import ConfigError, ControllerError

__all__ = ["QPData", "Bounds", "CondensedQP", "SparseQP", "OSQPSolver", "CondensedOSQP", "DAQPSolver", "have_daqp",
           "make_solver"]


def have_daqp() -> bool:
    """``True`` when the exact reference solver ``daqp`` is installed."""
    return importlib.util.find_spec("daqp") is not None


@dataclass(frozen=True, eq=False)
class QPData:
    """``min 1/2 x'P x + q'x`` subject to ``l <= A x <= u`` (``l``, ``u`` given per solve).

    Attributes
    ----------
    P : ndarray (n, n)
        Hessian (dense; stored sparse for OSQP).
    q : ndarray (n,)
        Linear term (constant from step to step).
    A : ndarray (n_con, n)
        Constraint matrix.
    """

    P: np.ndarray
    q: np.ndarray
    A: np.ndarray

    @property
    def n_variables(self) -> int:
        return self.P.shape[0]

    @property
    def n_constraints(self) -> int:
        return self.A.shape[0]


@dataclass(frozen=True, eq=False)
class Bounds:
    """The bounds of one sample, in the prediction's input units (``v``), per predicted step.

    ``v_lo``, ``v_hi`` ``(N, m)`` bound ``v_i``; ``dv_lo``, ``dv_hi`` ``(N, m)`` bound
    ``v_i - v_{i-1}``; ``y_lo``, ``y_hi`` ``(n_soft,)`` bound the soft outputs at every step.
    """

    v_lo: np.ndarray
    v_hi: np.ndarray
    dv_lo: np.ndarray
    dv_hi: np.ndarray


def _powers(Phi: np.ndarray, N: int) -> list[np.ndarray]:
    out = [np.eye(Phi.shape[0])]
    for _ in range(N):
        out.append(Phi @ out[-1])
    return out


class CondensedQP:
    """The condensed QP in the scaled perturbation ``chat`` of the LQR law (module docstring).

    Parameters
    ----------
    A, B : ndarray
        Prediction model ``z+ = A z + B v`` (``B = [0; I]``: the last ``m`` states are the
        applied input).
    K : ndarray (m, n_z)
        The LQR gain of the cost (``v = -K z`` unconstrained).
    W : ndarray (m, m)
        ``R + B'P B``.
    horizon : int
    u_scale : ndarray (m,)
        Input magnitude the rows and variables are scaled by (e.g. the input bound).
    rate : bool
        Rows for the input increments.
    C_soft : ndarray (n_soft, n_z), optional
        Outputs with soft bounds (one slack each, shared over the horizon).
    y_scale : ndarray (n_soft,)
    slack_weight : float
        Quadratic and linear weight of each (scaled) slack.
    """

    def __init__(self, A, B, K, W, horizon: int, u_scale, *, rate: bool = True, C_soft=None, y_scale=None,
                 slack_weight: float = 1e3):
        N = int(horizon)
        nz, m = B.shape
        self.horizon, self.n_inputs = N, m
        self.u_scale = np.asarray(u_scale, float)
        L = np.linalg.cholesky(W)
        # c_i = T chat_i with T = sigma L^-T, sigma such that chat ~ v / u_scale
        Tinv = np.linalg.inv(L.T)
        sigma = float(np.mean(self.u_scale) * np.sqrt(np.mean(np.diag(W))))
        T = sigma * Tinv
        self.T = T
        Phi = A - B @ K
        Pw = _powers(Phi, N)
        # v_i = -K Phi^i z0 + sum_{j<i} -K Phi^{i-1-j} B c_j + c_i
        Gv = np.zeros((N * m, N * m))
        Fv = np.zeros((N * m, nz))
        KPB = [-K @ Pw[k] @ B for k in range(N)]
        for i in range(N):
            Fv[i * m:(i + 1) * m] = -K @ Pw[i]
            Gv[i * m:(i + 1) * m, i * m:(i + 1) * m] = np.eye(m)
            for j in range(i):
                Gv[i * m:(i + 1) * m, j * m:(j + 1) * m] = KPB[i - 1 - j]
        blockT = np.kron(np.eye(N), T)
        Gv = Gv @ blockT
        self.Gv, self.Fv = Gv, Fv
        rows, offs, scales = [Gv], [Fv], [np.tile(self.u_scale, N)]
        self.rate = bool(rate)
        if rate:
            D = np.eye(N * m) - np.eye(N * m, k=-m)
            Ew = np.zeros((N * m, nz))
            Ew[:m, nz - m:] = np.eye(m)  # v_{-1} = the applied input (last block of z)
            rows.append(D @ Gv)
            offs.append(D @ Fv - Ew)
            scales.append(np.tile(self.u_scale, N))
        self.n_soft = 0 if C_soft is None else np.atleast_2d(C_soft).shape[0]
        nv = N * m
        if self.n_soft:
            Cs = np.atleast_2d(np.asarray(C_soft, float))
            ys = np.asarray(y_scale, float)
            # z_i = Phi^i z0 + sum_{j<i} Phi^{i-1-j} B c_j, i = 1..N
            Gy = np.zeros((N * self.n_soft, nv))
            Fy = np.zeros((N * self.n_soft, nz))
            PB = [Pw[k] @ B for k in range(N)]
            for i in range(1, N + 1):
                r = slice((i - 1) * self.n_soft, i * self.n_soft)
                Fy[r] = Cs @ Pw[i]
                for j in range(i):
                    Gy[r, j * m:(j + 1) * m] = Cs @ PB[i - 1 - j] @ T
            rows.append(Gy)
            offs.append(Fy)
            scales.append(np.tile(ys, N))
        self._F = np.vstack(offs)
        scale = np.concatenate(scales)
        self._row_scale = scale
        G = np.vstack(rows) / scale[:, None]
        F = self._F / scale[:, None]
        self._Fs = F
        self.n_rows_hard = N * m * (2 if rate else 1)
        self._inv_scale_h = 1.0 / scale[:self.n_rows_hard]
        n = nv + self.n_soft
        P = np.eye(n)
        q = np.zeros(n)
        if self.n_soft:
            ns = self.n_soft
            P[nv:, nv:] *= slack_weight
            q[nv:] = slack_weight
            Ny = N * ns
            sel = np.kron(np.ones((N, 1)), np.eye(ns))
            Ga = np.vstack([G[:self.n_rows_hard], G[self.n_rows_hard:], G[self.n_rows_hard:]])
            Amat = np.zeros((self.n_rows_hard + 2 * Ny + ns, n))
            Amat[:self.n_rows_hard + 2 * Ny, :nv] = Ga
            Amat[self.n_rows_hard:self.n_rows_hard + Ny, nv:] = -sel   # y - s <= hi
            Amat[self.n_rows_hard + Ny:self.n_rows_hard + 2 * Ny, nv:] = sel  # y + s >= lo
            Amat[-ns:, nv:] = np.eye(ns)   # s >= 0
        else:
            Amat = G
        self.qp = QPData(P, q, Amat)
        self._Pi = 1.0 / np.diag(P)
        self._plain = bool(np.all(self._Pi == 1.0) and not np.any(q))
        # the same QP in the scaled inputs vt = v / u_scale (for OSQP): chat = Ms (vt - f), f = Fv z0 / u_scale
        sc_v = np.tile(self.u_scale, N)
        self._sc_v = sc_v
        self.Ms = np.linalg.solve(self.Gv, np.diag(sc_v))
        self.Ms_inv = self.Gv / sc_v[:, None]
        Pv = P.copy()
        Pv[:nv, :nv] = self.Ms.T @ self.Ms
        Av = Amat.copy()
        Av[:, :nv] = Amat[:, :nv] @ self.Ms
        Av[np.abs(Av) < 1e-12 * np.abs(Av).max()] = 0.0
        self.qp_v = QPData(0.5 * (Pv + Pv.T), q, Av)
        self._Av_inputs = sp.csr_matrix(Av[:, :nv])   # box and increment rows are sparse (identity, difference)
        self._Pvv = np.ascontiguousarray(self.qp_v.P[:nv, :nv])

    @property
    def n_variables(self) -> int:
        return self.qp.n_variables

    # -- the scaled-input form ----------------------------------------------------------------
    def offset_v(self, z0: np.ndarray) -> np.ndarray:
        """``f = Fv z0 / u_scale``: the LQR prediction's inputs, scaled."""
        return self.Fv @ z0 / self._sc_v

    def to_v(self, f: np.ndarray, l: np.ndarray, u: np.ndarray, x_c: np.ndarray | None = None):
        """``(q, l, u, x)`` of the scaled-input form at the offset ``f`` (``x`` from a c-form ``x_c``)."""
        nv = self.horizon * self.n_inputs
        sh = self._Av_inputs @ f
        q = self.qp.q.copy()
        q[:nv] = -(self._Pvv @ f)
        x = None
        if x_c is not None:
            x = x_c.copy()
            x[:nv] = self.Ms_inv @ x_c[:nv] + f
        return q, l + sh, u + sh, x

    def from_v(self, f: np.ndarray, x_v: np.ndarray) -> np.ndarray:
        """The c-form solution of a scaled-input solution."""
        nv = self.horizon * self.n_inputs
        x = x_v.copy()
        x[:nv] = self.Ms @ (x_v[:nv] - f)
        return x

    def refine(self, y: np.ndarray, l: np.ndarray, u: np.ndarray, x0: np.ndarray | None = None, *,
               near: float = 1e-2, tol: float = 1e-9, max_rounds: int = 6) -> tuple[np.ndarray, bool]:
        """The exact solution on the active set that the duals ``y`` suggest (c-form, diagonal Hessian).

        Solves the equality-constrained QP on the guessed active set, then checks the KKT
        conditions (primal feasibility of every row, dual signs). A row is guessed active when
        its dual has the bound's sign and, if the approximate solution ``x0`` is given, the row
        is within ``near`` (rows are scaled by their bounds) of that bound. Rows that violate them are
        added or dropped and the solve repeated. Returns ``(x, certified)``: ``certified`` when
        the KKT conditions hold to ``tol`` (then ``x`` is the exact optimum up to round-off).
        """
        G, q, Pi = self.qp.A, self.qp.q, self._Pi
        ymax = max(float(np.max(np.abs(y))) if y.size else 0.0, 1e-30)
        upper = y > 1e-6 * ymax
        lower = y < -1e-6 * ymax
        if x0 is not None:
            cand = np.flatnonzero(upper | lower)
            r0 = G[cand] @ x0
            upper[cand] &= (u[cand] - r0) < near
            lower[cand] &= (r0 - l[cand]) < near
        tol_u = tol * (1.0 + np.abs(np.where(np.isfinite(u), u, 0.0)))
        tol_l = tol * (1.0 + np.abs(np.where(np.isfinite(l), l, 0.0)))
        plain = self._plain   # identity Hessian, no linear term (no soft outputs): x = -Ga' mu
        for _ in range(max_rounds):
            idx = np.flatnonzero(upper | lower)
            if idx.size == 0:
                x = -Pi * q
                mu = np.zeros(0)
            else:
                up = upper[idx]
                b = np.where(up, u[idx], l[idx])
                Ga = G[idx]
                if plain:
                    H, rhs = Ga @ Ga.T, b
                else:
                    GP = Ga * Pi
                    H, rhs = GP @ Ga.T, b + GP @ q
                _, sol, info = _posv(H, rhs)
                mu = -sol if info == 0 else -np.linalg.lstsq(H, rhs, rcond=None)[0]   # dependent active rows
                x = -(mu @ Ga) if plain else -Pi * (q + mu @ Ga)
            r = G @ x
            over = (r - u) > tol_u
            under = (l - r) > tol_l
            bad = np.zeros(0, bool) if idx.size == 0 else (l[idx] != u[idx]) & np.where(up, mu < -tol * ymax,
                                                                                        mu > tol * ymax)
            if not (bad.any() or over.any() or under.any()):
                return x, True
            if bad.any():
                upper[idx[bad]] = False
                lower[idx[bad]] = False
            upper |= over
            lower |= under
        return x, False

    def first_move(self, x: np.ndarray, z0: np.ndarray) -> np.ndarray:
        """``v_0`` for the solution ``x`` at the state ``z0``."""
        m = self.n_inputs
        return self.Fv[:m] @ z0 + self.Gv[:m] @ x[:self.horizon * m]

    def moves(self, x: np.ndarray, z0: np.ndarray) -> np.ndarray:
        """All predicted ``v_i``, shape ``(N, m)``."""
        return (self.Fv @ z0 + self.Gv @ x[:self.horizon * self.n_inputs]).reshape(self.horizon, self.n_inputs)

    def vectors(self, z0: np.ndarray, b: Bounds, y_lo=None, y_hi=None) -> tuple[np.ndarray, np.ndarray]:
        """The bound vectors ``(l, u)`` of the QP at the state ``z0``."""
        off = self._Fs @ z0
        sc = self._row_scale
        nh, N = self.n_rows_hard, self.horizon
        if self.rate:
            lo_h = np.concatenate((b.v_lo.ravel(), b.dv_lo.ravel()))
            hi_h = np.concatenate((b.v_hi.ravel(), b.dv_hi.ravel()))
        else:
            lo_h, hi_h = b.v_lo.ravel(), b.v_hi.ravel()
        lo_h = lo_h * self._inv_scale_h - off[:nh]
        hi_h = hi_h * self._inv_scale_h - off[:nh]
        if not self.n_soft:
            return lo_h, hi_h
        Ny = N * self.n_soft
        ys = sc[nh:]
        oy = off[nh:]
        inf = np.full(Ny, np.inf)
        l = np.concatenate([lo_h, -inf, np.tile(y_lo, N) / ys - oy, np.zeros(self.n_soft)])
        u = np.concatenate([hi_h, np.tile(y_hi, N) / ys - oy, inf, np.full(self.n_soft, np.inf)])
        return l, u

    def shift(self, x: np.ndarray) -> np.ndarray:
        """The warm start of the next sample: the solution shifted by one step, LQR tail (zero)."""
        m, nv = self.n_inputs, self.horizon * self.n_inputs
        out = np.zeros_like(x)
        out[:nv - m] = x[m:nv]
        out[nv:] = x[nv:]
        return out


class SparseQP:
    """The plain sparse formulation of the same problem (states and inputs as variables).

    Variables ``[z_1 .. z_N, v_0 .. v_{N-1}]`` in the prediction's own units; equality rows
    ``z_{i+1} = A z_i + B v_i`` (``z_0`` in the bound vector); rows ``v_i`` and
    ``v_i - v_{i-1}`` carry the input and rate bounds. Cost ``sum z'Qz + 2z'Sv + v'Rv`` plus
    ``z_N'P z_N``. No soft outputs.
    """

    def __init__(self, A, B, Q, R, S, P, horizon: int, *, rate: bool = True):
        N = int(horizon)
        nz, m = B.shape
        self.horizon, self.n_inputs, self.n_states = N, m, nz
        nzv, nvv = N * nz, N * m
        H = np.zeros((nzv + nvv, nzv + nvv))
        for i in range(N):            # stage i = 0..N-1: z_i, v_i; z_0 is data
            vi = slice(nzv + i * m, nzv + (i + 1) * m)
            H[vi, vi] = 2 * R
            if i > 0:
                zi = slice((i - 1) * nz, i * nz)
                H[zi, zi] = 2 * Q
                H[zi, vi] = 2 * S
                H[vi, zi] = 2 * S.T
        zN = slice((N - 1) * nz, N * nz)
        H[zN, zN] = 2 * P
        self.Q, self.S = Q, S
        Aeq = np.zeros((nzv, nzv + nvv))
        for i in range(N):
            Aeq[i * nz:(i + 1) * nz, i * nz:(i + 1) * nz] = -np.eye(nz)
            Aeq[i * nz:(i + 1) * nz, nzv + i * m:nzv + (i + 1) * m] = B
            if i > 0:
                Aeq[i * nz:(i + 1) * nz, (i - 1) * nz:i * nz] = A
        rows = [Aeq, np.hstack([np.zeros((nvv, nzv)), np.eye(nvv)])]
        self.rate = bool(rate)
        if rate:
            D = np.eye(nvv) - np.eye(nvv, k=-m)
            rows.append(np.hstack([np.zeros((nvv, nzv)), D]))
        self.A_model = A
        self.qp = QPData(H, np.zeros(nzv + nvv), np.vstack(rows))
        self.n_eq = nzv

    @property
    def n_variables(self) -> int:
        return self.qp.n_variables

    def linear_term(self, z0: np.ndarray) -> np.ndarray:
        """The cost's linear term at ``z0`` (the cross term ``2 z_0'S v_0``)."""
        q = np.zeros(self.qp.n_variables)
        nzv, m = self.horizon * self.n_states, self.n_inputs
        q[nzv:nzv + m] = 2 * self.S.T @ z0
        return q

    def vectors(self, z0: np.ndarray, b: Bounds) -> tuple[np.ndarray, np.ndarray]:
        nz, m, N = self.n_states, self.n_inputs, self.horizon
        beq = np.zeros(N * nz)
        beq[:nz] = -self.A_model @ z0
        lo = [beq, b.v_lo.reshape(-1)]
        hi = [beq, b.v_hi.reshape(-1)]
        if self.rate:
            w = z0[nz - m:]
            dl, dh = b.dv_lo.reshape(-1).copy(), b.dv_hi.reshape(-1).copy()
            dl[:m] += w
            dh[:m] += w
            lo.append(dl)
            hi.append(dh)
        return np.concatenate(lo), np.concatenate(hi)

    def first_move(self, x: np.ndarray, z0: np.ndarray) -> np.ndarray:
        nzv = self.horizon * self.n_states
        return x[nzv:nzv + self.n_inputs]

    def shift(self, x: np.ndarray) -> np.ndarray:
        nz, m, N = self.n_states, self.n_inputs, self.horizon
        out = x.copy()
        z, v = x[:N * nz], x[N * nz:]
        out[:(N - 1) * nz] = z[nz:]
        out[N * nz:N * nz + (N - 1) * m] = v[m:]
        return out


class OSQPSolver:
    """OSQP on a :class:`QPData`: set up (and factorized) once, then only ``l``, ``u``
    (and optionally ``q``) change; warm started from a given primal guess or the last solution.

    Parameters
    ----------
    qp : QPData
    eps : float
        ``eps_abs = eps_rel``.
    polish : bool
        OSQP's solution polishing (an active-set refinement).
    **settings
        Other OSQP settings.
    """

    name = "osqp"

    def __init__(self, qp: QPData, *, eps: float = 1e-5, polish: bool = False, **settings):
        import osqp

        self.qp = qp
        l = np.full(qp.n_constraints, -np.inf)
        u = np.full(qp.n_constraints, np.inf)
        opts = dict(eps_abs=eps, eps_rel=eps, polishing=polish, verbose=False, warm_starting=True,
                    max_iter=4000, check_termination=5, adaptive_rho=True)
        opts.update(settings)
        self._s = osqp.OSQP()
        self._s.setup(sp.csc_matrix(np.triu(qp.P)), qp.q, sp.csc_matrix(qp.A), l, u, **opts)
        # OSQP >= 1 keeps its compiled solver here: updating, warm starting and solving through it
        # skips the wrapper's per-call bookkeeping (tens of microseconds); older versions use the wrapper
        self._raw = getattr(self._s, "_solver", None)
        self._inf = float(self._s.constant("OSQP_INFTY")) if self._raw is not None else np.inf
        self.iterations = 0
        self.status = ""

    def solve(self, l: np.ndarray, u: np.ndarray, warm: np.ndarray | None = None, q: np.ndarray | None = None,
              warm_dual: np.ndarray | None = None, z0=None) -> np.ndarray:
        if self._raw is not None:
            raw = self._raw
            raw.update_data_vec(q=q, l=np.maximum(l, -self._inf), u=np.minimum(u, self._inf))
            if warm is not None:
                raw.warm_start(warm, warm_dual)
            raw.solve()
            info, sol = raw.info, raw.solution
            self.iterations, self.status = int(info.iter), str(info.status)
            x, self.y = np.array(sol.x), np.array(sol.y)
            if not np.all(np.isfinite(x)) or "infeasible" in self.status:
                raise ControllerError(f"qp: expected a solution from OSQP, got status {self.status!r}")
            return x
        kw = dict(l=l, u=u)
        if q is not None:
            kw["q"] = q
        self._s.update(**kw)
        if warm is not None:
            self._s.warm_start(x=warm, y=warm_dual)
        r = self._s.solve(raise_error=False)
        self.iterations = int(r.info.iter)
        self.status = str(r.info.status)
        self.y = r.y
        if r.x is None or not np.all(np.isfinite(r.x)) or "infeasible" in self.status:
            raise ControllerError(f"qp: expected a solution from OSQP, got status {r.info.status!r}")
        return r.x


class CondensedOSQP:
    """OSQP on the scaled-input form of a :class:`CondensedQP`, made exact by an active-set check.

    OSQP (factorized once, warm started from the shifted previous solution) solves the QP in
    the scaled inputs (box and increment rows: sparse, a dense Hessian of small condition
    number) to ``eps``; :meth:`CondensedQP.refine` then solves the equality-constrained QP on
    the active set that OSQP's duals indicate and certifies it by the KKT conditions. If the
    certificate fails, OSQP continues from its last iterate at ``eps / 100`` and the check is
    repeated; ``certified`` tells whether the returned solution passed it.
    """

    name = "osqp"

    def __init__(self, cqp: CondensedQP, *, eps: float = 1e-3, **settings):
        self.cqp = cqp
        opts = dict(polish=False, rho=0.3, adaptive_rho=False, check_termination=1)
        opts.update(settings)
        self.eps = float(eps)
        self._osqp = OSQPSolver(cqp.qp_v, eps=eps, **opts)
        self.iterations = 0
        self.certified = True
        self.status = ""
        self._y = None

    def solve(self, l: np.ndarray, u: np.ndarray, warm: np.ndarray | None = None, q=None, warm_dual=None,
              z0: np.ndarray | None = None) -> np.ndarray:
        cq = self.cqp
        f = cq.offset_v(z0)
        qv, lv, uv, xw = cq.to_v(f, l, u, warm)
        x_v = self._osqp.solve(lv, uv, warm=xw, q=qv, warm_dual=self._y if warm is not None else None)
        its = self._osqp.iterations
        x, ok = cq.refine(self._osqp.y, l, u, cq.from_v(f, x_v), near=10 * self.eps)
        if not ok:
            self._osqp._s.update_settings(eps_abs=self.eps * 1e-2, eps_rel=self.eps * 1e-2)
            x_v = self._osqp.solve(lv, uv, warm=x_v, q=qv, warm_dual=self._osqp.y)
            self._osqp._s.update_settings(eps_abs=self.eps, eps_rel=self.eps)
            its += self._osqp.iterations
            x, ok = cq.refine(self._osqp.y, l, u, cq.from_v(f, x_v), near=0.1 * self.eps)
            if not ok:
                x = cq.from_v(f, x_v)
        self._y = self._osqp.y
        self.iterations, self.certified, self.status = its, ok, self._osqp.status
        return x


class DAQPSolver:
    """The exact reference: DAQP (a dual active-set solver) on the dense :class:`QPData`.

    Needs the optional package ``daqp`` (``pip install daqp``).
    """

    name = "daqp"

    def __init__(self, qp: QPData, **settings):
        if not have_daqp():
            raise ConfigError("solver: expected the optional package 'daqp' for the exact reference "
                              "(pip install daqp), got it missing")
        import daqp

        self.qp = qp
        self._H = np.ascontiguousarray(qp.P, float)
        self._f = np.ascontiguousarray(qp.q, float)
        self._A = np.ascontiguousarray(qp.A, float)
        self._m = daqp.Model()
        nc = qp.n_constraints
        self._sense = np.zeros(nc, dtype=np.int32)
        big = 1e30
        self._m.setup(self._H, self._f, self._A, np.full(nc, big), np.full(nc, -big), self._sense)
        if settings:
            self._m.settings = settings
        self.iterations = 0
        self.status = ""

    def solve(self, l: np.ndarray, u: np.ndarray, warm: np.ndarray | None = None, q: np.ndarray | None = None,
              warm_dual=None, z0=None) -> np.ndarray:
        big = 1e30
        lo = np.ascontiguousarray(np.where(np.isfinite(l), l, -big), float)
        hi = np.ascontiguousarray(np.where(np.isfinite(u), u, big), float)
        kw = dict(bupper=hi, blower=lo)
        if q is not None:
            kw["f"] = np.ascontiguousarray(q, float)
        self._m.update(**kw)
        x, _, flag, info = self._m.solve()
        self.iterations = int(info.get("iterations", 0))
        self.status = str(flag)
        if flag < 1:
            raise ControllerError(f"qp: expected an optimal solution from DAQP, got exit flag {flag}")
        return np.asarray(x, float)


def make_solver(name: str, qp: QPData, **settings):
    """``"osqp"`` or ``"daqp"`` (the exact reference) on ``qp``."""
    if name == "osqp":
        return OSQPSolver(qp, **settings)
    if name == "daqp":
        return DAQPSolver(qp, **settings)
    raise ConfigError(f"solver: expected 'osqp' or 'daqp', got {name!r}")
