"""Conversion of any state-space model to the paper's modal model (Section 3, eqs. (10)-(15)).

The algorithm, for a continuous model (a discrete one is first taken through the exact
inverse zero-order hold :meth:`StateSpaceModel.d2c`):

0. **Fast poles of a discrete model** (``|z| < fast_pole_tol``, e.g. the states a fractional
   input delay or a fast actuator adds; often on the negative real axis, where no ZOH
   continuous-time equivalent exists) are split off by an ordered real Schur form plus a
   Sylvester equation, ``G(z) = G_slow(z) + C_f (zI - A_f)^-1 B_f``, and represented by their
   DC value ``C_f (I - A_f)^-1 B_f``, folded into ``D``. Only the slow part goes through
   ``d2c``. What this loses at higher frequencies is in ``conversion_error``, which for a
   discrete input is measured against the discrete model's own response.

1. **Split off the rigid-body cluster** (poles with ``|s| <= rigid_tol``, i.e. ``z`` near 1 for a
   discrete input) by an ordered real Schur form plus a Sylvester equation. This is
   well-conditioned even though the cluster is a set of defective (Jordan) double integrators,
   whose eigenvectors are never used.
2. **Rigid modes.** A double-integrator cluster has the response ``M2 / s^2 + M1 / s`` with
   ``M2 = C_r A_r B_r`` and ``M1 = C_r B_r``. In ``[q; q']`` coordinates (``A_r = [[0, I], [0, 0]]``,
   ``B_r = [0; b]``, ``C_r = [C_q, C_v]``) this reads ``M2 = C_q b``, ``M1 = C_v b``: ``b`` spans the
   joint row space of ``M2`` and ``M1`` (one rigid mode per dimension) and the output columns are
   chosen as unit vectors of eq. (20) (``C_q = I`` on the best-conditioned outputs) where the data
   allow it. Terms ``C_r A_r^k B_r`` with ``k >= 2`` (an identified cluster whose poles are only
   near 0) are outside the class: the projection drops them and the resulting error is reported
   as ``rigid_error``.
3. **Complex pairs** become companion blocks ``[[0, 1], [-w^2, -2 zeta w]]`` with ``B_i = [0; b_i]``.
   The residue ``c beta`` of the pole is rank one; the paper form needs the input row ``beta`` to
   be real up to a complex factor. The best such factor (best phase rotation of the modal
   coordinate) is the leading singular pair of ``[Re beta; Im beta]``, which also minimises the
   Frobenius error of the residue; the ratio of the two singular values is the mode's
   **complexity index** (0: exactly expressible, i.e. proportional damping / real mode shape).
4. **Real poles** are paired into overdamped blocks (kind ``"real"``, ``|zeta| >= 1``) when two of
   the same sign share the input direction (complexity below ``real_pair_tol``). Any real pole
   left over is represented **exactly** by a critically damped block with a cancelled pole:
   ``w = |p|``, ``zeta = -sign(p)``, ``c_q = -p c_v``, so ``(c_q + s c_v) / (s - p)^2 = c_v / (s - p)``.
   That block has one unobservable state (the model is not minimal there), which the
   conversion's warnings and :func:`workbench.modal.modal_criteria` both report.

The conversion is exact (FRF preserved to rounding) whenever the model is in the modal class,
and otherwise the best approximation described above with its error stated
(``conversion_error``, the largest relative Frobenius FRF error over the grid ``f_hz``).
"""

from __future__ import annotations

import dataclasses
import warnings as _warnings
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg

from .._checks import as_real_array
from ..errors import ModalError, ModelError
from ..models import ModalModel, StateSpaceModel

__all__ = ["ModalConversion", "ModalWarning", "to_modal", "default_grid"]

Normalization = Literal["output", "input"]


class ModalWarning(UserWarning):
    """A model was converted, but part of it is unusual (unstable, non-minimal, approximated)."""


@dataclass(frozen=True, eq=False)
class ModalConversion:
    """Result of :func:`to_modal`.

    Attributes
    ----------
    modal : ModalModel
        The modal model: rigid modes first (ordered by the output they are unit vectors of), then
        flexible and real modes by increasing frequency.
    complexity : ndarray, shape (n_modes,)
        Per-mode complexity index in ``[0, 1]``: the part of the mode's input row that the
        paper's real ``b_i`` cannot express (0 = exactly expressible; 0 for rigid modes, whose
        approximation error is ``rigid_error``).
    conversion_error : float
        ``max_f ||G_modal(f) - G(f)||_F / ||G(f)||_F`` over ``f_hz`` against the continuous-time
        model that was converted; for a discrete input the larger of that and the same measure
        of the modal model re-discretised (ZOH at the input's ``dt``) against the discrete
        input model itself, which includes what folding fast poles into ``D`` lost.
    rigid_error : float
        The same measure for the rigid cluster alone (its projection on exact double integrators).
    f_hz : ndarray
        The frequency grid (Hz) of both error measures.
    continuous : StateSpaceModel
        The continuous-time model that was converted.
    source_dt : float
        Sample time of the input model (0 for a continuous input).
    rigid_tol_hz : float
        The rigid-cluster threshold used: poles with ``|s| / 2 pi`` at or below it are rigid.
    warnings : tuple of str
        Everything the conversion had to approximate or found unusual (also issued as
        :class:`ModalWarning`).
    fast_poles : ndarray of complex
        The z-plane poles of a discrete input with ``|z| < fast_pole_tol`` that were folded into
        ``D`` (empty for a continuous input or when there were none).
    """

    modal: ModalModel
    complexity: np.ndarray
    conversion_error: float
    rigid_error: float
    f_hz: np.ndarray
    continuous: StateSpaceModel
    source_dt: float
    rigid_tol_hz: float
    warnings: tuple[str, ...] = ()
    fast_poles: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, complex))

    @property
    def exact(self) -> bool:
        """Whether the model was in the modal class (error at rounding level, ``<= 1e-9``)."""
        return self.conversion_error <= 1e-9

    def to_dict(self) -> dict:
        """A JSON-ready summary (the modal parameters are in :func:`workbench.modal.modal_dict`)."""
        return {
            "conversion_error": float(self.conversion_error),
            "rigid_error": float(self.rigid_error),
            "exact": bool(self.exact),
            "source_dt": float(self.source_dt),
            "rigid_tol_hz": float(self.rigid_tol_hz),
            "complexity": [float(c) for c in self.complexity],
            "f_hz_range": [float(self.f_hz.min()), float(self.f_hz.max())] if self.f_hz.size else [],
            "warnings": list(self.warnings),
            "fast_poles": [[float(z.real), float(z.imag)] for z in np.asarray(self.fast_poles)],
        }


# ---------------------------------------------------------------------------------------------
def default_grid(poles: np.ndarray, dt: float = 0.0, n: int = 400, f_min: float = 0.0) -> np.ndarray:
    """A log grid (Hz) covering a model's non-rigid poles, densified at every resonance.

    From ``max(f_min, min(1, f_low / 10))`` to ``max(100, 10 f_high)`` (capped below Nyquist for
    ``dt > 0``), plus, for each pole pair, the points ``f (1 + k zeta)`` for ``k`` in ``-2..2``.
    Rigid poles (``|s|`` near 0) should be left out of ``poles``; ``f_min`` keeps the grid well
    above them.
    """
    p = np.asarray(poles, complex).reshape(-1)
    w = np.abs(p)
    nz = w[w > 0]
    f_lo = min(1.0, nz.min() / (2 * np.pi) / 10) if nz.size else 1.0
    f_lo = max(f_lo, f_min)
    f_hi = max(100.0, 10 * nz.max() / (2 * np.pi)) if nz.size else 100.0
    if dt > 0:
        f_hi = min(f_hi, 0.999 / (2 * dt))
        f_lo = min(f_lo, f_hi / 100)
    f = np.logspace(np.log10(f_lo), np.log10(f_hi), n)
    extra = []
    for pk in p[(w > 0) & (p.imag > 0)]:
        fk, zk = abs(pk) / (2 * np.pi), -pk.real / abs(pk)
        extra.extend(fk * (1 + k * max(abs(zk), 1e-6)) for k in (-2, -1, 0, 1, 2))
    f = np.concatenate([f, np.asarray(extra, float)])
    f = f[(f > 0) & (f <= f_hi)]
    return np.unique(f)


def _rel_error(G: np.ndarray, G_ref: np.ndarray) -> float:
    if G.size == 0:
        return 0.0
    num = np.linalg.norm(G - G_ref, axis=(1, 2))
    den = np.linalg.norm(G_ref, axis=(1, 2))
    scale = max(float(den.max()), np.finfo(float).tiny)
    return float(np.max(num / np.maximum(den, 1e-300 + 1e-14 * scale)))


def _split_rigid(A: np.ndarray, tol: float, first=None):
    """Ordered real Schur + Sylvester: ``V^-1 A V = blockdiag(A_r, A_f)``; returns (V, Vinv, T, nr).

    The leading block holds the poles with ``|p| <= tol`` (or those ``first(re, im)`` selects).
    """
    n = A.shape[0]
    sel = first if first is not None else (lambda re, im: np.hypot(re, im) <= tol)
    T, Z, nr = scipy.linalg.schur(A, output="real", sort=sel)
    nr = int(nr)
    if nr in (0, n):
        return Z, Z.T, T, nr
    X = scipy.linalg.solve_sylvester(T[:nr, :nr], -T[nr:, nr:], -T[:nr, nr:])
    E = np.eye(n)
    E[:nr, nr:] = X
    Einv = np.eye(n)
    Einv[:nr, nr:] = -X
    Tb = T.copy()
    Tb[:nr, nr:] = 0.0
    return Z @ E, Einv @ Z.T, Tb, nr


def _fold_fast(model: StateSpaceModel, fast_pole_tol: float):
    """Split a discrete model's poles with ``|z| < fast_pole_tol`` off and fold their DC value into D.

    Returns ``(slow_model, fast_poles)``; ``slow_model`` is ``model`` itself when there are none.
    """
    z = model.poles()
    fast = np.abs(z) < fast_pole_tol
    if not np.any(fast):
        return model, np.zeros(0, complex)
    V, Vinv, T, ns = _split_rigid(model.A, 0.0, first=lambda re, im: np.hypot(re, im) >= fast_pole_tol)
    Bt, Ct = Vinv @ model.B, model.C @ V
    Af, Bf, Cf = T[ns:, ns:], Bt[ns:], Ct[:, ns:]
    D_fast = Cf @ np.linalg.solve(np.eye(Af.shape[0]) - Af, Bf)
    slow = dataclasses.replace(model, A=T[:ns, :ns], B=Bt[:ns], C=Ct[:, :ns], D=model.D + D_fast)
    zf = np.linalg.eigvals(Af)
    return slow, zf[np.lexsort((zf.imag, zf.real))]


def _rigid_modes(Ar, Br, Cr, rank_tol, w_ref):
    """Rigid-mode parameters from the cluster's Markov terms (see the module docstring).

    The number of rigid modes is the rank of ``[M2; w_ref M1]`` (the two terms compared at the
    reference frequency ``w_ref``, rad/s).
    """
    l, m = Cr.shape[0], Br.shape[1]
    if Ar.shape[0] == 0:
        return np.zeros((0, m)), np.zeros((l, 0)), np.zeros((l, 0)), []
    M1 = Cr @ Br
    M2 = Cr @ Ar @ Br
    stack = np.vstack([M2, w_ref * M1])
    if not np.any(stack):
        return np.zeros((0, m)), np.zeros((l, 0)), np.zeros((l, 0)), []
    _, s, Vt = np.linalg.svd(stack, full_matrices=False)
    r = int(np.sum(s > rank_tol * s[0]))
    b0 = Vt[:r]  # orthonormal basis of the joint row space (r, m)
    Cq0, Cv0 = M2 @ b0.T, M1 @ b0.T
    rows: list[int | None] = [None] * r
    # Unit output columns (eq. (20)) on the r best-conditioned outputs, where possible.
    if r <= l and np.linalg.matrix_rank(Cq0, tol=rank_tol * max(np.linalg.norm(Cq0, 2), 1e-300)) == r:
        _, _, piv = scipy.linalg.qr(Cq0.T, pivoting=True, mode="economic")
        sel = np.sort(piv[:r])
        Mt = np.linalg.inv(Cq0[sel])
        rows = [int(k) for k in sel]
    else:  # unobservable positions: keep the orthonormal input basis, unit-norm position columns
        nq = np.linalg.norm(Cq0, axis=0)
        Mt = np.diag(np.where(nq > rank_tol * max(nq.max(), 1e-300), 1.0 / np.where(nq > 0, nq, 1), 1.0))
    b = np.linalg.solve(Mt, b0)
    Cq, Cv = Cq0 @ Mt, Cv0 @ Mt
    if rows[0] is not None:
        Cq[np.abs(Cq) < 1e-13] = 0.0  # exact zeros off the selected unit vectors
        Cq[sel] = np.eye(r)
    return b, Cq, Cv, rows


def _best_real_row(beta_rows: np.ndarray):
    """Best real direction ``v`` and factors ``gamma_k`` with ``beta_k ~ gamma_k v`` (SVD)."""
    M = np.vstack([beta_rows.real, beta_rows.imag]) if np.iscomplexobj(beta_rows) else beta_rows
    _, s, Vt = np.linalg.svd(M, full_matrices=False)
    v = Vt[0]
    complexity = float(s[1] / s[0]) if s.size > 1 and s[0] > 0 else 0.0
    return v, complexity


def _normalize(b, cq, cv, omega, how: Normalization):
    """Scale a mode coordinate: unit output size (``||c_q||^2 + w^2 ||c_v||^2 = 1``) or unit ``||b||``.

    ``b -> b / s`` and ``c -> c s`` keep every product ``c b``; the sign makes the largest entry
    of ``b`` positive.
    """
    out = float(np.sqrt(np.sum(cq**2) + omega**2 * np.sum(cv**2)))
    nb = float(np.linalg.norm(b))
    s = (1.0 / out if out > 0 else nb) if how == "output" else nb
    if s == 0:
        s = 1.0
    b, cq, cv = b / s, cq * s, cv * s
    k = int(np.argmax(np.abs(b))) if b.size else 0
    if b.size and b[k] < 0:
        b, cq, cv = -b, -cq, -cv
    return b, cq, cv


def to_modal(
    model: StateSpaceModel | ModalModel,
    *,
    rigid_tol_hz: float | None = None,
    rank_tol: float = 1e-9,
    real_pair_tol: float = 1e-8,
    normalize: Normalization = "output",
    f_hz=None,
    warn: bool = True,
    fast_pole_tol: float = 0.05,
    fast_poles: Literal["fold", "raise"] = "fold",
) -> ModalConversion:
    """Convert a state-space model to the paper's modal model (eqs. (7), (14)-(15)).

    Parameters
    ----------
    model : StateSpaceModel or ModalModel
        Continuous or discrete (``dt > 0``, converted through the exact ``d2c``). A
        ``ModalModel`` is converted through its block form.
    rigid_tol_hz : float, optional
        Poles with ``|s| / 2 pi`` at or below this (Hz) form the rigid-body cluster. Default:
        ``1e-3`` times the largest pole magnitude, at least ``1e-6 ||A_bal||_1`` (``A``
        balanced by diagonal scaling), above the ``sqrt(eps)`` spread of numerically
        perturbed double-integrator Jordan blocks.
    rank_tol : float
        Relative singular-value threshold for the number of rigid modes.
    real_pair_tol : float
        Two real poles are paired into one overdamped mode when their input directions agree to
        this complexity index; otherwise each is represented exactly on its own (see module doc).
    normalize : {"output", "input"}
        Scale of each non-rigid modal coordinate: ``||c_q||^2 + w^2 ||c_v||^2 = 1`` or
        ``||b_i|| = 1``. The products ``c_q b`` and ``c_v b`` do not depend on it.
    f_hz : array_like, optional
        Grid (Hz) for the error measures; default :func:`default_grid`.
    warn : bool
        Issue each entry of ``warnings`` as a :class:`ModalWarning`.
    fast_pole_tol : float
        Discrete input only: poles with ``|z| <`` this (default 0.05, i.e. decaying faster than
        ``-ln(0.05) / (2 pi dt)``, about ``0.48 fs``, in Hz) are "fast": beyond the data's band,
        e.g. the states of a fractional input delay. They are split off and their DC value is
        folded into ``D`` (see the module docstring); 0 disables this.
    fast_poles : {"fold", "raise"}
        What to do with fast poles: fold them into ``D`` (named in ``warnings``) or raise a
        :class:`ModalError`.

    Returns
    -------
    ModalConversion

    Examples
    --------
    >>> from workbench import paper_model
    >>> conv = to_modal(paper_model().to_statespace().c2d(1e-4))
    >>> [round(float(f), 1) for f in conv.modal.frequency_hz[6:]]
    [918.4, 1031.5]
    """
    if isinstance(model, ModalModel):
        model = model.to_statespace()
    if not isinstance(model, StateSpaceModel):
        raise ModalError(f"model: expected a StateSpaceModel or ModalModel, got {type(model).__name__}")
    if normalize not in ("output", "input"):
        raise ModalError(f"normalize: expected 'output' or 'input', got {normalize!r}")
    for name, val in dict(rank_tol=rank_tol, real_pair_tol=real_pair_tol).items():
        if not (np.isfinite(val) and 0 < val < 1):
            raise ModalError(f"{name}: expected a number in (0, 1), got {val}")
    if rigid_tol_hz is not None and not (np.isfinite(rigid_tol_hz) and rigid_tol_hz >= 0):
        raise ModalError(f"rigid_tol_hz: expected a frequency >= 0 Hz, got {rigid_tol_hz}")
    if model.n_inputs == 0 or model.n_outputs == 0:
        raise ModalError(f"model: expected at least one input and one output, got "
                         f"{model.n_inputs} inputs and {model.n_outputs} outputs")
    if not (np.isfinite(fast_pole_tol) and 0 <= fast_pole_tol < 1):
        raise ModalError(f"fast_pole_tol: expected a |z| threshold in [0, 1), got {fast_pole_tol}")
    if fast_poles not in ("fold", "raise"):
        raise ModalError(f"fast_poles: expected 'fold' or 'raise', got {fast_poles!r}")
    source_dt = model.dt
    notes: list[str] = []
    z_fast = np.zeros(0, complex)
    slow = model
    if model.is_discrete:
        slow, z_fast = _fold_fast(model, fast_pole_tol)
        f_fast = -np.log(fast_pole_tol) / (2 * np.pi * model.dt) if fast_pole_tol > 0 else np.inf
        shown = np.round(z_fast, 4).tolist()
        if z_fast.size and fast_poles == "raise":
            raise ModalError(f"model: {z_fast.size} poles with |z| < fast_pole_tol = {fast_pole_tol:g} "
                             f"(faster than {f_fast:.4g} Hz, e.g. an input delay): {shown}; "
                             f"fast_poles='fold' folds them into D")
        fold_note = (f"{z_fast.size} poles with |z| < {fast_pole_tol:g} (faster than {f_fast:.4g} Hz, "
                     f"e.g. an input delay) folded into D: {shown}") if z_fast.size else ""
        try:
            cont = slow.d2c()
        except ModelError as exc:
            raise ModalError(f"model: {exc}; only poles with |z| < fast_pole_tol = {fast_pole_tol:g} are "
                             f"folded into D (raise fast_pole_tol to include these)") from exc
    else:
        cont = model
    A, B, C, D = cont.A, cont.B, cont.C, cont.D
    n, m, l = cont.n_states, cont.n_inputs, cont.n_outputs

    poles = np.linalg.eigvals(A) if n else np.zeros(0, complex)
    a_bal = 0.0
    if rigid_tol_hz is None:
        scale = float(np.abs(poles).max()) if n else 0.0
        a_bal = np.linalg.norm(scipy.linalg.matrix_balance(A, permute=False)[0], 1) if n else 0.0
        tol = max(1e-3 * scale, 1e-6 * a_bal)
    else:
        tol = 2 * np.pi * float(rigid_tol_hz)

    if n:
        V, Vinv, T, nr = _split_rigid(A, tol)
    else:
        V = Vinv = T = np.zeros((0, 0))
        nr = 0
    Bt, Ct = Vinv @ B, C @ V
    Ar, Br, Cr = T[:nr, :nr], Bt[:nr], Ct[:, :nr]
    Af, Bf, Cf = T[nr:, nr:], Bt[nr:], Ct[:, nr:]

    # -- rigid cluster -----------------------------------------------------------------------
    far = np.abs(poles[np.abs(poles) > tol])
    w_ref = float(far.max()) if far.size else max(a_bal if rigid_tol_hz is None else 0.0, tol, 1.0)
    b_r, cq_r, cv_r, rows = _rigid_modes(Ar, Br, Cr, rank_tol, w_ref)
    n_r = b_r.shape[0]
    if rows and rows[0] is not None:
        order = np.argsort(rows)
        b_r, cq_r, cv_r = b_r[order], cq_r[:, order], cv_r[:, order]
        rigid_names = [cont.output_names[rows[k]] for k in order]
    else:
        rigid_names = [f"rigid{k + 1}" for k in range(n_r)]
    if nr != 2 * n_r:
        notes.append(f"rigid cluster: {nr} states near s = 0 give {n_r} rigid modes "
                     f"({2 * n_r} states); the remaining states are not controllable/observable "
                     f"as double integrators and were dropped")

    # -- non-rigid part -----------------------------------------------------------------------
    flex: list[tuple] = []  # (omega, zeta, kind, b, cq, cv, complexity)
    nf = Af.shape[0]
    if nf:
        lam, VR = scipy.linalg.eig(Af)
        cond = np.linalg.cond(VR)
        if not np.isfinite(cond) or cond > 1e12:
            raise ModalError(
                f"model: the non-rigid part has repeated, defective poles (eigenvector condition "
                f"number {cond:.1e}) near {np.round(lam[np.argsort(np.abs(lam))][:4], 3).tolist()} rad/s; "
                f"such a model is not in the modal class"
            )
        W = np.linalg.inv(VR)
        cvec = Cf @ VR  # (l, nf)
        beta = W @ Bf  # (nf, m)
        cpx = np.flatnonzero(lam.imag > 0)
        for k in cpx:
            lk = lam[k]
            v, comp = _best_real_row(beta[k][None, :])
            gamma = beta[k] @ v
            g = 2j * lk.imag * cvec[:, k] * gamma
            cv = g.imag / lk.imag
            cq = g.real - lk.real * cv
            w = abs(lk)
            b, cq, cv = _normalize(v, cq, cv, w, normalize)
            flex.append((w, -lk.real / w, "flexible", b, cq, cv, comp))
        real = list(np.flatnonzero(lam.imag == 0))
        weighted = {k: np.linalg.norm(cvec[:, k].real) * beta[k].real for k in real}
        pairs = []
        cand = []
        for i, ki in enumerate(real):
            for kj in real[i + 1:]:
                pi, pj = lam[ki].real, lam[kj].real
                if pi * pj > 0 and pi != pj:
                    _, comp = _best_real_row(np.vstack([weighted[ki], weighted[kj]]))
                    if comp <= real_pair_tol:
                        cand.append((comp, ki, kj))
        used: set[int] = set()
        for comp, ki, kj in sorted(cand):
            if ki not in used and kj not in used:
                pairs.append((ki, kj, comp))
                used |= {ki, kj}
        for ki, kj, comp in pairs:
            p1, p2 = lam[ki].real, lam[kj].real
            v, _ = _best_real_row(np.vstack([weighted[ki], weighted[kj]]))
            g1 = cvec[:, ki].real * (beta[ki].real @ v) * (p1 - p2)
            g2 = cvec[:, kj].real * (beta[kj].real @ v) * (p2 - p1)
            cv = (g1 - g2) / (p1 - p2)  # c_q + p1 c_v = g1, c_q + p2 c_v = g2
            cq = g1 - p1 * cv
            w = np.sqrt(p1 * p2)
            b, cq, cv = _normalize(v, cq, cv, w, normalize)
            flex.append((w, -(p1 + p2) / (2 * w), "real", b, cq, cv, comp))
        for k in real:
            if k in used:
                continue
            p = lam[k].real
            nb = np.linalg.norm(beta[k].real)
            v = beta[k].real / nb if nb > 0 else beta[k].real
            cv = cvec[:, k].real * nb
            cq = -p * cv
            b, cq, cv = _normalize(v, cq, cv, abs(p), normalize)
            flex.append((abs(p), -np.sign(p), "real", b, cq, cv, 0.0))
            notes.append(f"real pole at {p:.6g} rad/s ({abs(p) / (2 * np.pi):.4g} Hz) has no partner "
                         f"with the same input direction: represented exactly by a critically damped "
                         f"block with a cancelled pole (one unobservable state)")
    flex.sort(key=lambda t: (t[0], t[1]))
    names_nr, i_f, i_re = [], 0, 0
    for t in flex:
        if t[2] == "flexible":
            i_f += 1
            names_nr.append(f"m{i_f}")
        else:
            i_re += 1
            names_nr.append(f"r{i_re}")
    for name, t in zip(names_nr, flex):
        if t[1] < 0:
            notes.append(f"mode {name} is unstable ({t[2]}, {t[0] / (2 * np.pi):.6g} Hz, "
                         f"zeta {t[1]:.4g} < 0)")
        if t[2] == "flexible" and t[6] > 1e-6:
            notes.append(f"mode {name} has a complex input shape (complexity {t[6]:.3g}): "
                         f"approximated by the best real b_i")

    k_tot = n_r + len(flex)
    omega = np.concatenate([np.zeros(n_r), [t[0] for t in flex]]) if k_tot else np.zeros(0)
    zeta = np.concatenate([np.zeros(n_r), [t[1] for t in flex]]) if k_tot else np.zeros(0)
    b = np.vstack([b_r] + [t[3][None, :] for t in flex]) if k_tot else np.zeros((0, m))
    c_q = np.hstack([cq_r] + [t[4][:, None] for t in flex]) if k_tot else np.zeros((l, 0))
    c_v = np.hstack([cv_r] + [t[5][:, None] for t in flex]) if k_tot else np.zeros((l, 0))
    modal = ModalModel(
        omega, zeta, b, c_q, c_v, D=D, input_delay=cont.input_delay,
        kinds=["rigid"] * n_r + [t[2] for t in flex],
        input_names=cont.input_names, output_names=cont.output_names,
        mode_names=rigid_names + names_nr,
    )
    complexity = np.concatenate([np.zeros(n_r), [t[6] for t in flex]]) if k_tot else np.zeros(0)

    # -- errors -------------------------------------------------------------------------------
    if f_hz is None:
        spread = float(np.abs(poles[np.abs(poles) <= tol]).max()) if nr else 0.0
        grid = default_grid(poles[np.abs(poles) > tol], source_dt, f_min=100 * spread / (2 * np.pi))
    else:
        grid = as_real_array(f_hz, "f_hz", 1, ModalError)
        if grid.size == 0 or np.any(grid <= 0):
            raise ModalError(f"f_hz: expected a non-empty grid of frequencies > 0 Hz, got {grid.size} "
                             f"values (min {grid.min() if grid.size else 'n/a'})")
    G_ref = cont.frequency_response(grid)
    conversion_error = _rel_error(modal.frequency_response(grid), G_ref)
    if source_dt > 0:  # against the discrete input's own response (includes the folded poles)
        G_in = model.frequency_response(grid)
        G_d = modal.to_statespace().c2d(source_dt).frequency_response(grid)
        conversion_error = max(conversion_error, _rel_error(G_d, G_in))
        if z_fast.size:
            e_f = np.linalg.norm(slow.frequency_response(grid) - G_in, axis=(1, 2)) / np.maximum(
                np.linalg.norm(G_in, axis=(1, 2)), 1e-300)
            k = int(np.argmax(e_f))
            notes.insert(0, f"{fold_note}; relative FRF error of the fold up to {e_f[k]:.3g} "
                            f"(at {grid[k]:.4g} Hz)")
    if nr:
        rig_ref = StateSpaceModel(Ar, Br, Cr, np.zeros((l, m))).frequency_response(grid)
        rig = modal.select(modal.indices("rigid")).mode_contributions(grid).sum(axis=0) if n_r else 0 * rig_ref
        if np.any(cont.input_delay):
            rig = rig * np.exp(2j * np.pi * grid[:, None, None] * cont.input_delay[None, None, :])
        rigid_error = _rel_error(rig, rig_ref)
    else:
        rigid_error = 0.0
    if rigid_error > 1e-6:
        notes.append(f"rigid cluster is not exactly a set of double integrators (poles up to "
                     f"{np.abs(np.linalg.eigvals(Ar)).max():.3g} rad/s): projected, relative error "
                     f"{rigid_error:.3g}")
    if conversion_error > 1e-6:
        notes.append(f"the model is not exactly in the modal class: relative FRF error "
                     f"{conversion_error:.3g} over {grid.min():.3g}-{grid.max():.3g} Hz")
    if warn:
        for msg in notes:
            _warnings.warn(msg, ModalWarning, stacklevel=2)
    return ModalConversion(
        modal=modal, complexity=complexity, conversion_error=conversion_error, rigid_error=rigid_error,
        f_hz=grid, continuous=cont, source_dt=float(source_dt), rigid_tol_hz=tol / (2 * np.pi),
        warnings=tuple(notes), fast_poles=z_fast,
    )
