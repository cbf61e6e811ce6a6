"""The deployment form of a linear controller: transformation stages, a block-diagonal core,
a shift register for the delay states, saturation and anti-windup.

A :class:`~workbench.models.LinearController` ``x+ = Ak x + Bk e``, ``u = Ck x + Dk e`` is
rewritten, exactly while no input saturates, as

    e_t = Ty e                                   output (sensor) transformation
    w   = Cx xi + Ds s + De e_t                  core output, decoupled units
    u   = Tu w,   u_sat = clip(u, -u_max, u_max)  input transformation (decoupling), saturation
    xi+ = Lam xi + Bs s + Be e_t + Law (u_sat - u)
    s+  = shift(u_sat)                           delay states: the last applied inputs

- ``s`` are the controller's states that hold its own past outputs (a state whose update row
  equals an output row: the applied input of the one-sample computation delay; then the
  states that copy another such state: the past inputs of a model input delay). They are a
  shift register fed with the *saturated* input: the observer-based anti-windup of an
  estimator-based controller.
- ``Lam`` is block diagonal: the rest of ``Ak`` in real Schur form, split into blocks by
  Sylvester equations (eigenvalue clusters whose separation would be ill-conditioned stay
  together), each complex pair as ``[[sigma, omega], [-omega, sigma]]``. A pole's
  sensitivity to coefficient rounding is then its own, not that of a characteristic
  polynomial: safe in float.
- ``Law``: the integrator blocks (eigenvalues at ``z = 1``) are pulled back while the input
  saturates (back-calculation with the pole ``exp(-2 pi antiwindup_hz dt)``); zero without
  integrators or with ``antiwindup_hz = 0``.
- ``Tu`` is the decoupling the design stored (the inverse of the design model's rigid gain,
  ``rigid_gain`` in the controller file's metadata), ``Ty`` the identity: both are separate
  stages a user may replace by calibrated versions of the same geometry.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import ControllerError
from ..models import LinearController

__all__ = ["Realization", "deployment_realization", "block_diagonal", "shift_states"]


@dataclass(frozen=True, eq=False)
class Realization:
    """A controller in its deployment form (module docstring); arrays in double precision.

    Attributes
    ----------
    Ty : ndarray (l, l)
    Tu : ndarray (m, m)
    Lam : ndarray (n_x, n_x)
        Block diagonal (``blocks``).
    blocks : tuple of (int, int)
        ``(start, size)`` of each diagonal block of ``Lam``.
    integrator : tuple of int
        Per block: how many of its eigenvalues lie at ``z = 1`` (its first rows).
    Be, Bs, Cx, Ds, De : ndarray
        ``(n_x, l)``, ``(n_x, n_s)``, ``(m, n_x)``, ``(m, n_s)``, ``(m, l)``.
    Law : ndarray (n_x, m)
        Anti-windup gain on ``u_sat - u`` (actuator units).
    shift_source : tuple of (str, int)
        Per shift state: ``("u", j)`` (the saturated input ``j``) or ``("s", i)`` (shift state ``i``).
    u_max : ndarray (m,)
        Saturation per input (``inf``: none).
    R : ndarray (n_x + n_s, m)
        Bumpless reset: the state ``[xi, s] = R u0`` gives the output ``u0`` at zero error and
        is as stationary as the controller allows.
    T : ndarray (n_x + n_s, n)
        ``[xi, s] = T x`` maps the original state to this one.
    dt : float
    input_names, output_names : tuple of str
    name : str
    """

    Ty: np.ndarray
    Tu: np.ndarray
    Lam: np.ndarray
    blocks: tuple
    integrator: tuple
    Be: np.ndarray
    Bs: np.ndarray
    Cx: np.ndarray
    Ds: np.ndarray
    De: np.ndarray
    Law: np.ndarray
    shift_source: tuple
    u_max: np.ndarray
    R: np.ndarray
    T: np.ndarray
    dt: float
    input_names: tuple
    output_names: tuple
    name: str

    @property
    def n_x(self) -> int:
        return self.Lam.shape[0]

    @property
    def n_s(self) -> int:
        return len(self.shift_source)

    @property
    def n_in(self) -> int:
        return self.Ty.shape[0]

    @property
    def n_out(self) -> int:
        return self.Tu.shape[0]

    def shift_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Ss, Su)``: ``s+ = Ss s + Su u_sat``."""
        Ss = np.zeros((self.n_s, self.n_s))
        Su = np.zeros((self.n_s, self.n_out))
        for i, (kind, j) in enumerate(self.shift_source):
            (Su if kind == "u" else Ss)[i, j] = 1.0
        return Ss, Su

    def to_controller(self, dtype=np.float64) -> LinearController:
        """The unsaturated realization as one dense :class:`LinearController` (state ``[xi, s]``),
        its coefficients first rounded to ``dtype`` (``np.float32``: what the float variant runs)."""
        r = {k: np.asarray(getattr(self, k), dtype).astype(float)
             for k in ("Ty", "Tu", "Lam", "Be", "Bs", "Cx", "Ds", "De")}
        Ss, Su = self.shift_matrices()
        C = r["Tu"] @ np.hstack([r["Cx"], r["Ds"]])
        D = r["Tu"] @ r["De"] @ r["Ty"]
        A = np.block([[r["Lam"], r["Bs"]], [Su @ C[:, :self.n_x], Ss + Su @ C[:, self.n_x:]]])
        B = np.vstack([r["Be"] @ r["Ty"], Su @ D])
        return LinearController(A, B, C, D, self.dt, self.input_names, self.output_names, self.name)


def shift_states(K: LinearController, tol: float = 1e-12) -> dict[int, tuple[str, int]]:
    """The states of ``K`` that hold past outputs: ``{state: ("u", output) | ("s", state)}``.

    A state whose row of ``[Ak Bk]`` equals output row ``j`` of ``[Ck Dk]`` holds ``u_j`` of
    the previous sample; a state whose row is the unit vector of such a state copies it (a
    shift register, e.g. the past inputs of a model input delay).
    """
    A, B, C, D = K.Ak, K.Bk, K.Ck, K.Dk
    n = A.shape[0]
    scale = max(np.abs(C).max(initial=0.0), np.abs(D).max(initial=0.0), 1e-300)
    AB = np.hstack([A, B])
    out: dict[int, tuple[str, int]] = {}
    for j in range(C.shape[0]):
        d = np.abs(AB - np.concatenate([C[j], D[j]])).max(axis=1)
        for i in np.flatnonzero(d <= tol * scale):
            out.setdefault(int(i), ("u", j))
    grown = True
    while grown:
        grown = False
        for i in range(n):
            if i in out:
                continue
            row = AB[i]
            nz = np.flatnonzero(row)
            if nz.size == 1 and nz[0] < n and int(nz[0]) in out and row[nz[0]] == 1.0:
                out[i] = ("s", int(nz[0]))
                grown = True
    return out


def _rotation_block(S: np.ndarray) -> np.ndarray:
    """``V`` with ``V^-1 S V = [[sigma, omega], [-omega, sigma]]`` for a 2x2 block with a complex pair."""
    w, v = np.linalg.eig(S)
    k = int(np.argmax(w.imag))
    x = v[:, k]
    a, b = x.real, x.imag
    th = 0.5 * np.arctan2(-2 * (a @ b), a @ a - b @ b)
    x = x * np.exp(1j * th)
    V = np.column_stack([x.real, -x.imag])
    return V / np.sqrt(abs(np.linalg.det(V)))


def _at_one(re, im) -> bool:
    return abs(complex(re, im) - 1.0) <= 1e-7


def block_diagonal(A: np.ndarray, *, cluster: float = 1e-8, y_max: float = 1e2) -> tuple[np.ndarray, np.ndarray,
                                                                                          tuple]:
    """``(Lam, X, blocks)`` with ``A = X Lam X^-1`` and ``Lam`` block diagonal, each block quasi
    upper triangular (its eigenvalues are those of its 1x1 and 2x2 diagonal entries: rounding
    the coefficients moves a pole only by the rounding of its own entries).

    ``A`` is balanced (a diagonal similarity), brought to real Schur form, and one eigenvalue
    (or pair, or cluster within ``cluster`` relative; the integrators at ``z = 1`` first) after
    the other is moved to the top and decoupled from the rest by a Sylvester equation; when the
    decoupling transformation would exceed ``y_max`` the next nearest eigenvalue joins the block.
    A complex pair alone in a block gets the rotation form ``[[sigma, omega], [-omega, sigma]]``;
    within a larger block the eigenvalues at ``z = 1`` come first.
    """
    n = A.shape[0]
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 0)), ()
    A = np.asarray(A, float)
    n_comp, label = connected_components(sp.csr_matrix((A != 0) | (A.T != 0)), directed=False)
    if n_comp > 1:       # decoupled parts (e.g. one filter per axis): each on its own
        Lam, X, blocks, start = np.zeros((n, n)), np.zeros((n, n)), [], 0
        for c in range(n_comp):
            idx = np.flatnonzero(label == c)
            Lc, Xc, bc = _block_diagonal(A[np.ix_(idx, idx)], cluster, y_max)
            k = idx.size
            Lam[start:start + k, start:start + k] = Lc
            X[np.ix_(idx, np.arange(start, start + k))] = Xc
            blocks += [(start + s0, kk) for s0, kk in bc]
            start += k
        return Lam, X, tuple(blocks)
    return _block_diagonal(A, cluster, y_max)


def _block_diagonal(A: np.ndarray, cluster: float, y_max: float) -> tuple[np.ndarray, np.ndarray, tuple]:
    n = A.shape[0]
    Ab, (sc, _) = scipy.linalg.matrix_balance(np.asarray(A, float), permute=False, separate=True)
    S, X = scipy.linalg.schur(Ab, output="real")
    X = sc[:, None] * X                     # A = X S X^-1 with X = D Z
    blocks = []
    start = 0

    def key(z):
        return complex(z.real, abs(z.imag))   # conjugates together

    while start < n:
        sub = S[start:, start:]
        ev = scipy.linalg.eigvals(sub)
        rest = n - start
        at1 = np.abs(ev - 1.0) <= 1e-7
        lam0 = 1.0 + 0j if at1.any() else ev[0]
        dist = np.array([abs(key(z) - key(lam0)) for z in ev]) / max(1.0, abs(lam0))
        radius = max(cluster, 1e-7) if at1.any() else cluster
        while True:
            def chosen(re, im, r=radius, z0=lam0):
                return abs(complex(re, abs(im)) - key(z0)) / max(1.0, abs(z0)) <= r

            if rest == 1:
                Z, k, Sz = np.eye(1), 1, sub
            else:
                Sz, Z, k = scipy.linalg.schur(sub, output="real", sort=chosen)
            if k == 0:     # round-off at the boundary: a wider neighbourhood
                radius = max(radius * 10, 1e-12)
                continue
            if k == rest:
                Y = np.zeros((k, 0))
                break
            S11, S12, S22 = Sz[:k, :k], Sz[:k, k:], Sz[k:, k:]
            Y = scipy.linalg.solve_sylvester(S11, -S22, -S12)
            if np.abs(Y).max(initial=0.0) <= y_max:
                break
            outside = np.sort(dist[dist > radius])
            radius = float(outside[0]) * (1 + 1e-9) if outside.size else np.inf
        Q = np.eye(rest)
        Q[:k, k:] = Y
        Qi = np.eye(rest)
        Qi[:k, k:] = -Y
        Sn = Qi @ Sz @ Q
        Sn[:k, k:] = 0.0
        Sn[k:, :k] = 0.0
        blk = Sn[:k, :k]
        if k == 2 and abs(scipy.linalg.eigvals(blk).imag).max() > 0:
            V = _rotation_block(blk)
            R = np.linalg.solve(V, blk @ V)
            s, o = 0.5 * (R[0, 0] + R[1, 1]), 0.5 * (R[0, 1] - R[1, 0])
            new_blk = np.array([[s, o], [-o, s]])
        elif k > 2:
            new_blk, V, _ = scipy.linalg.schur(blk, output="real", sort=_at_one)
        else:
            new_blk, V = blk, np.eye(k)
        W = np.eye(rest)
        W[:k, :k] = V
        Sn[:k, :k] = new_blk
        S = S.copy()
        S[start:, start:] = Sn
        X = X.copy()
        X[:, start:] = X[:, start:] @ Z @ Q @ W
        blocks.append((start, k))
        start += k
    return S, X, tuple(blocks)


def _per_input(value, m: int, name: str) -> np.ndarray:
    v = np.atleast_1d(np.asarray(value if value is not None else np.inf, float))
    if v.size == 1:
        v = np.full(m, v[0])
    if v.shape != (m,) or np.any(np.isnan(v)) or np.any(v <= 0):
        raise ControllerError(f"{name}: expected one bound > 0 or {m} (one per input; inf for none), "
                              f"got {np.asarray(value).tolist()}")
    return v


def _reset_map(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``R`` (n, m): ``x = R u0`` meets ``C x = u0`` and minimises ``|(I - A) x|`` (then ``|x|``)."""
    n = A.shape[0]
    Cp = np.linalg.pinv(C)
    N = scipy.linalg.null_space(C)
    if N.size == 0:
        return Cp
    E = np.eye(n) - A
    R = Cp - N @ np.linalg.pinv(E @ N, rcond=1e-10) @ E @ Cp
    for _ in range(2):      # refine C R = I (the constraint) to round-off
        R = R + Cp @ (np.eye(C.shape[0]) - C @ R)
    return R


def deployment_realization(K: LinearController, *, rigid_gain=None, u_max=None, antiwindup_hz: float = 100.0,
                           output_transform=None) -> Realization:
    """The deployment form of ``K`` (module docstring).

    Parameters
    ----------
    K : LinearController
    rigid_gain : array_like (m, m), optional
        The design model's rigid gain ``C_r B_r``; the input transformation is its inverse
        (default: none, ``Tu = I``).
    u_max : float or array_like, optional
        Saturation of each plant input (default none).
    antiwindup_hz : float
        Back-calculation pole of the integrator blocks while saturated (``0``: none).
    output_transform : array_like (l, l), optional
        The sensor transformation ``Ty`` (default the identity; ``Ty`` is factored out of the
        controller, so ``K`` is unchanged).

    Examples
    --------
    >>> from workbench.controllers import baseline_controller
    >>> from workbench.models import paper_model
    >>> K = baseline_controller(paper_model(), 1e4)
    >>> r = deployment_realization(K)
    >>> bool(np.allclose(r.to_controller().frequency_response([10.0]), K.frequency_response([10.0])))
    True
    """
    if not isinstance(K, LinearController):
        raise ControllerError(f"controller: expected a LinearController, got {type(K).__name__}")
    n, l, m = K.n_states, K.n_inputs, K.n_outputs
    if rigid_gain is None:
        Tu = np.eye(m)
    else:
        G = np.asarray(rigid_gain, float)
        if G.shape != (m, m) or not np.all(np.isfinite(G)) or np.linalg.cond(G) > 1e12:
            raise ControllerError(f"rigid_gain: expected an invertible ({m}, {m}) matrix, got shape {G.shape}")
        Tu = np.linalg.inv(G)
    Ty = np.eye(l) if output_transform is None else np.asarray(output_transform, float)
    if Ty.shape != (l, l) or np.linalg.cond(Ty) > 1e12:
        raise ControllerError(f"output_transform: expected an invertible ({l}, {l}) matrix, got shape {Ty.shape}")
    if not (np.isfinite(antiwindup_hz) and 0 <= antiwindup_hz < 0.5 / K.dt):
        raise ControllerError(f"antiwindup_hz: expected 0 <= value < Nyquist ({0.5 / K.dt:g} Hz), got {antiwindup_hz}")
    umax = _per_input(u_max, m, "u_max")
    shift = shift_states(K)
    s_idx = sorted(shift)
    c_idx = [i for i in range(n) if i not in shift]
    pos = {i: k for k, i in enumerate(s_idx)}
    sources = tuple((kind, j if kind == "u" else pos[j]) for kind, j in (shift[i] for i in s_idx))
    A, B, C, D = K.Ak, K.Bk, K.Ck, K.Dk
    Tyi = np.linalg.inv(Ty)
    Tui = np.linalg.inv(Tu)
    Acc, Acs = A[np.ix_(c_idx, c_idx)], A[np.ix_(c_idx, s_idx)]
    Bc = B[c_idx] @ Tyi
    Cc, Cs = Tui @ C[:, c_idx], Tui @ C[:, s_idx]
    De = Tui @ D @ Tyi
    Lam, X, blocks = block_diagonal(Acc)
    # balance every block: its input and output gains of equal size
    Xi = np.linalg.inv(X) if X.size else X
    Bx, Bsx, Cx = Xi @ Bc, Xi @ Acs, Cc @ X
    scale = np.ones(len(c_idx))
    for s0, k in blocks:
        sl = slice(s0, s0 + k)
        nb = np.linalg.norm(np.hstack([Bx[sl], Bsx[sl]]))
        nc = np.linalg.norm(Cx[:, sl])
        if nb > 0 and nc > 0:
            scale[sl] = np.sqrt(nc / nb)
    X = X * scale[None, :]
    Xi = Xi / scale[:, None]
    Bx, Bsx, Cx = Xi @ Bc, Xi @ Acs, Cc @ X
    # the integrators of each block are its first rows (block_diagonal orders them so)
    integ = tuple(int(np.sum(np.abs(scipy.linalg.eigvals(Lam[s0:s0 + k, s0:s0 + k]) - 1.0) <= 1e-7))
                  for s0, k in blocks)
    Law = np.zeros((len(c_idx), m))
    gamma = 1.0 - np.exp(-2 * np.pi * antiwindup_hz * K.dt)
    rows = np.concatenate([np.arange(s0, s0 + g) for (s0, _), g in zip(blocks, integ)] or [np.zeros(0, int)])
    if gamma > 0 and rows.size:
        CI = Cx[:, rows]
        if np.linalg.matrix_rank(CI) == rows.size:    # pulled back to (1 - gamma) while saturated
            Law[rows] = gamma * np.linalg.pinv(CI) @ Tui
    # the map from the original state and the bumpless reset
    T = np.zeros((n, n))
    T[:len(c_idx), c_idx] = Xi
    T[len(c_idx) + np.arange(len(s_idx)), s_idx] = 1.0
    r = Realization(Ty=Ty, Tu=Tu, Lam=Lam, blocks=blocks, integrator=integ, Be=Bx, Bs=Bsx, Cx=Cx, Ds=Cs, De=De,
                       Law=Law, shift_source=sources, u_max=umax, R=np.zeros((n, m)), T=T, dt=float(K.dt),
                       input_names=tuple(K.input_names), output_names=tuple(K.output_names), name=K.name)
    Ke = r.to_controller()      # the reset in the exported coordinates (well scaled there)
    return dataclasses.replace(r, R=_reset_map(Ke.Ak, Ke.Ck))
