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

In the code, :func:`to_modal` runs these steps in turn, each handing a small frozen record to
the next: ``_continuous_input`` (step 0, with ``_fold_fast_poles``), ``_split_rigid_cluster``
(step 1; both splits use ``_split_poles``), ``_rigid_modes`` (step 2), ``_non_rigid_modes``
(steps 3 and 4), then ``_assemble`` (the modal model), ``_error_grid`` and
``_measure_errors`` (the error measures).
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

__all__ = ["ModalConversion", "ModalWarning", "to_modal", "default_grid", "LIGHT_DAMPING"]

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


# ---------------------------------------------------------------------------------------------
# records passed between the steps of to_modal
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Part:
    """One diagonal block of a split system: the ``A``, ``B``, ``C`` of its states."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    @property
    def n_states(self) -> int:
        return self.A.shape[0]


@dataclass(frozen=True, eq=False)
class _SplitSystem:
    """A system in coordinates where ``A`` is ``blockdiag(lead.A, rest.A)``."""

    lead: _Part
    rest: _Part


@dataclass(frozen=True, eq=False)
class _ContinuousInput:
    """The continuous-time model to convert and how it was obtained from the input."""

    continuous: StateSpaceModel  # the model converted (the input itself if it is continuous)
    slow: StateSpaceModel  # the input with its fast poles folded into D (the input itself without)
    fast_poles: np.ndarray  # z-plane poles folded into D
    fold_note: str  # what was folded ("" if nothing)


@dataclass(frozen=True, eq=False)
class _RigidSplit:
    """The continuous model split into its rigid-body cluster and the rest."""

    poles: np.ndarray  # continuous-time poles of the whole model
    tol: float  # rigid threshold on |s| (rad/s)
    w_ref: float  # frequency (rad/s) at which the two rigid Markov terms are compared
    rigid: _Part
    rest: _Part


@dataclass(frozen=True, eq=False)
class _RigidBasis:
    """Rigid modes from the cluster's Markov terms, before ordering."""

    b: np.ndarray  # (n_rigid, m)
    c_q: np.ndarray  # (l, n_rigid)
    c_v: np.ndarray  # (l, n_rigid)
    rows: tuple[int, ...] | None  # outputs the position columns are unit vectors of (None: not possible)


@dataclass(frozen=True, eq=False)
class _RigidModes:
    """The rigid modes of the conversion, ordered, named, with what was dropped."""

    b: np.ndarray
    c_q: np.ndarray
    c_v: np.ndarray
    names: tuple[str, ...]
    notes: tuple[str, ...]

    @property
    def n_modes(self) -> int:
        return self.b.shape[0]


@dataclass(frozen=True, eq=False)
class _Mode:
    """One non-rigid mode: a companion block ``[[0, 1], [-w^2, -2 zeta w]]`` and its vectors."""

    omega: float
    zeta: float
    kind: str  # "flexible" or "real"
    b: np.ndarray  # (m,)
    c_q: np.ndarray  # (l,)
    c_v: np.ndarray  # (l,)
    complexity: float


@dataclass(frozen=True, eq=False)
class _EigenCoordinates:
    """The non-rigid block in eigen-coordinates: ``G = sum_k outputs[:, k] inputs[k] / (s - poles[k])``."""

    poles: np.ndarray  # (nf,)
    outputs: np.ndarray  # C V, (l, nf)
    inputs: np.ndarray  # V^-1 B, (nf, m)


@dataclass(frozen=True, eq=False)
class _RealPair:
    """Two real poles that share an input direction: one overdamped mode."""

    first: int  # indices into the eigen-coordinates
    second: int
    direction: np.ndarray  # the common real input row
    complexity: float


@dataclass(frozen=True, eq=False)
class _NonRigidModes:
    """The flexible and real modes (by increasing frequency) and their notes."""

    modes: tuple[_Mode, ...]
    notes: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class _Errors:
    """The conversion's error measures over the grid."""

    conversion: float
    rigid: float
    fold: float | None  # largest relative FRF error of folding the fast poles (None: nothing folded)
    fold_hz: float | None  # where it occurs


# ---------------------------------------------------------------------------------------------
# steps
# ---------------------------------------------------------------------------------------------
def _split_poles(A: np.ndarray, B: np.ndarray, C: np.ndarray, lead) -> _SplitSystem:
    """Split a system by its poles (ordered real Schur form plus a Sylvester equation).

    Finds ``V`` with ``V^-1 A V = blockdiag(A_lead, A_rest)``, the leading block holding the
    poles for which ``lead(re, im)`` is true, and returns both blocks with ``V^-1 B`` and
    ``C V``. Well-conditioned for clusters of defective poles (no eigenvectors are used).
    """
    n = A.shape[0]
    if n:
        T, Z, nl = scipy.linalg.schur(A, output="real", sort=lead)
        nl = int(nl)
        V, Vinv = Z, Z.T
        if nl not in (0, n):
            X = scipy.linalg.solve_sylvester(T[:nl, :nl], -T[nl:, nl:], -T[:nl, nl:])
            E = np.eye(n)
            E[:nl, nl:] = X
            Einv = np.eye(n)
            Einv[:nl, nl:] = -X
            T = T.copy()
            T[:nl, nl:] = 0.0
            V, Vinv = Z @ E, Einv @ Z.T
    else:
        V = Vinv = T = np.zeros((0, 0))
        nl = 0
    Bt, Ct = Vinv @ B, C @ V
    return _SplitSystem(lead=_Part(T[:nl, :nl], Bt[:nl], Ct[:, :nl]), rest=_Part(T[nl:, nl:], Bt[nl:], Ct[:, nl:]))


def _check_options(model, normalize, rank_tol, real_pair_tol, rigid_tol_hz, fast_pole_tol,
                   fast_poles) -> StateSpaceModel:
    """The model as a :class:`StateSpaceModel`; raise :class:`ModalError` on an invalid option."""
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
    return model


def _fold_fast_poles(model: StateSpaceModel, fast_pole_tol: float) -> tuple[StateSpaceModel, np.ndarray]:
    """Split a discrete model's poles with ``|z| < fast_pole_tol`` off and fold their DC value into D.

    Returns the slow model (``model`` itself when there are no fast poles) and the fast poles.
    """
    fast = np.abs(model.poles()) < fast_pole_tol
    if not np.any(fast):
        return model, np.zeros(0, complex)
    split = _split_poles(model.A, model.B, model.C, lambda re, im: np.hypot(re, im) >= fast_pole_tol)
    f = split.rest
    D_fast = f.C @ np.linalg.solve(np.eye(f.n_states) - f.A, f.B)
    slow = dataclasses.replace(model, A=split.lead.A, B=split.lead.B, C=split.lead.C, D=model.D + D_fast)
    zf = np.linalg.eigvals(f.A)
    return slow, zf[np.lexsort((zf.imag, zf.real))]


def _continuous_input(model: StateSpaceModel, fast_pole_tol: float, fast_poles: str) -> _ContinuousInput:
    """Step 0: the continuous-time model to convert (fast poles folded, then ``d2c``)."""
    if not model.is_discrete:
        return _ContinuousInput(model, model, np.zeros(0, complex), "")
    slow, z_fast = _fold_fast_poles(model, fast_pole_tol)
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
    return _ContinuousInput(cont, slow, z_fast, fold_note)


def _split_rigid_cluster(cont: StateSpaceModel, rigid_tol_hz: float | None) -> _RigidSplit:
    """Step 1: the rigid threshold (default or given) and the split at it."""
    A, n = cont.A, cont.n_states
    poles = np.linalg.eigvals(A) if n else np.zeros(0, complex)
    a_bal = 0.0
    if rigid_tol_hz is None:
        scale = float(np.abs(poles).max()) if n else 0.0
        a_bal = np.linalg.norm(scipy.linalg.matrix_balance(A, permute=False)[0], 1) if n else 0.0
        tol = max(1e-3 * scale, 1e-6 * a_bal)
        w = np.sort(np.abs(poles))
        floor_only = w[(w > 1e-3 * scale) & (w <= tol)]
        if floor_only.size:  # a badly scaled A inflates the floor: never let it swallow a separate pole group
            inside = w[w <= tol]
            ratio = inside[1:] / np.maximum(inside[:-1], np.finfo(float).tiny)
            k = int(np.argmax(ratio)) if ratio.size else -1
            if k >= 0 and ratio[k] > 1e3:
                tol = float(np.sqrt(max(inside[k], np.finfo(float).tiny) * inside[k + 1]))
    else:
        tol = 2 * np.pi * float(rigid_tol_hz)
    split = _split_poles(A, cont.B, cont.C, lambda re, im: np.hypot(re, im) <= tol)
    far = np.abs(poles[np.abs(poles) > tol])
    w_ref = float(far.max()) if far.size else max(a_bal, tol, 1.0)
    return _RigidSplit(poles=poles, tol=tol, w_ref=w_ref, rigid=split.lead, rest=split.rest)


def _rigid_basis(cluster: _Part, rank_tol: float, w_ref: float) -> _RigidBasis:
    """Rigid-mode parameters from the cluster's Markov terms (see the module docstring).

    The number of rigid modes is the rank of ``[M2; w_ref M1]`` (the two terms compared at the
    reference frequency ``w_ref``, rad/s), at most half the cluster's states.
    """
    Ar, Br, Cr = cluster.A, cluster.B, cluster.C
    l, m = Cr.shape[0], Br.shape[1]
    none = _RigidBasis(np.zeros((0, m)), np.zeros((l, 0)), np.zeros((l, 0)), None)
    if Ar.shape[0] == 0:
        return none
    M1 = Cr @ Br
    M2 = Cr @ Ar @ Br
    stack = np.vstack([M2, w_ref * M1])
    if not np.any(stack):
        return none
    _, s, Vt = np.linalg.svd(stack, full_matrices=False)
    r_all = int(np.sum(s > rank_tol * s[0]))
    r = min(r_all, Ar.shape[0] // 2)  # a rigid mode takes two states
    if r < r_all:  # an identified cluster's velocity term is partly noise: take the rows of the position term
        Vt = np.linalg.svd(M2, full_matrices=False)[2]
    b0 = Vt[:r]  # orthonormal basis of the joint row space (r, m)
    Cq0, Cv0 = M2 @ b0.T, M1 @ b0.T
    rows = None
    # Unit output columns (eq. (20)) on the r best-conditioned outputs, where possible.
    if r <= l and np.linalg.matrix_rank(Cq0, tol=rank_tol * max(np.linalg.norm(Cq0, 2), 1e-300)) == r:
        _, _, piv = scipy.linalg.qr(Cq0.T, pivoting=True, mode="economic")
        sel = np.sort(piv[:r])
        Mt = np.linalg.inv(Cq0[sel])
        rows = tuple(int(k) for k in sel)
    else:  # unobservable positions: keep the orthonormal input basis, unit-norm position columns
        nq = np.linalg.norm(Cq0, axis=0)
        Mt = np.diag(np.where(nq > rank_tol * max(nq.max(), 1e-300), 1.0 / np.where(nq > 0, nq, 1), 1.0))
    b = np.linalg.solve(Mt, b0)
    Cq, Cv = Cq0 @ Mt, Cv0 @ Mt
    if rows is not None:
        Cq[np.abs(Cq) < 1e-13] = 0.0  # exact zeros off the selected unit vectors
        Cq[sel] = np.eye(r)
    return _RigidBasis(b, Cq, Cv, rows)


def _rigid_modes(split: _RigidSplit, output_names, rank_tol: float) -> _RigidModes:
    """Step 2: the rigid modes, ordered and named by the output they are unit vectors of."""
    basis = _rigid_basis(split.rigid, rank_tol, split.w_ref)
    b, c_q, c_v = basis.b, basis.c_q, basis.c_v
    n_r = b.shape[0]
    if basis.rows is not None:
        order = np.argsort(basis.rows)
        b, c_q, c_v = b[order], c_q[:, order], c_v[:, order]
        names = tuple(output_names[basis.rows[k]] for k in order)
    else:
        names = tuple(f"rigid{k + 1}" for k in range(n_r))
    nr = split.rigid.n_states
    notes = () if nr == 2 * n_r else (
        f"rigid cluster: {nr} states near s = 0 give {n_r} rigid modes "
        f"({2 * n_r} states); the remaining states are not controllable/observable "
        f"as double integrators and were dropped",)
    return _RigidModes(b, c_q, c_v, names, notes)


def _best_real_row(beta_rows: np.ndarray):
    """Best real direction ``v`` and factors ``gamma_k`` with ``beta_k ~ gamma_k v`` (SVD)."""
    M = np.vstack([beta_rows.real, beta_rows.imag]) if np.iscomplexobj(beta_rows) else beta_rows
    _, s, Vt = np.linalg.svd(M, full_matrices=False)
    v = Vt[0]
    complexity = float(s[1] / s[0]) if s.size > 1 and s[0] > 0 else 0.0
    return v, complexity


def _normalized_mode(kind: str, omega, zeta, b, cq, cv, complexity: float, how: Normalization) -> _Mode:
    """A mode with its coordinate scaled: unit output size (``||c_q||^2 + w^2 ||c_v||^2 = 1``) or unit ``||b||``.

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
    return _Mode(omega=omega, zeta=zeta, kind=kind, b=b, c_q=cq, c_v=cv, complexity=complexity)


def _eigen_coordinates(rest: _Part) -> _EigenCoordinates:
    """The non-rigid block diagonalised; a defective block is outside the modal class."""
    lam, VR = scipy.linalg.eig(rest.A)
    cond = np.linalg.cond(VR)
    if not np.isfinite(cond) or cond > 1e12:
        raise ModalError(
            f"model: the non-rigid part has repeated, defective poles (eigenvector condition "
            f"number {cond:.1e}) near {np.round(lam[np.argsort(np.abs(lam))][:4], 3).tolist()} rad/s; "
            f"such a model is not in the modal class"
        )
    return _EigenCoordinates(poles=lam, outputs=rest.C @ VR, inputs=np.linalg.inv(VR) @ rest.B)


def _complex_pair_modes(eig: _EigenCoordinates, how: Normalization) -> list[_Mode]:
    """Step 3: one flexible mode per complex pair, with the best real input row."""
    modes = []
    for k in np.flatnonzero(eig.poles.imag > 0):
        lk = eig.poles[k]
        v, comp = _best_real_row(eig.inputs[k][None, :])
        gamma = eig.inputs[k] @ v
        g = 2j * lk.imag * eig.outputs[:, k] * gamma
        cv = g.imag / lk.imag
        cq = g.real - lk.real * cv
        w = abs(lk)
        modes.append(_normalized_mode("flexible", w, -lk.real / w, v, cq, cv, comp, how))
    return modes


def _real_pole_weights(eig: _EigenCoordinates, real) -> dict:
    """Input rows of the real poles weighted by their output size (for pairing)."""
    return {k: np.linalg.norm(eig.outputs[:, k].real) * eig.inputs[k].real for k in real}


def _pair_real_poles(eig: _EigenCoordinates, real, real_pair_tol: float) -> list[_RealPair]:
    """Real poles of the same sign whose input directions agree, paired greedily (best first)."""
    weighted = _real_pole_weights(eig, real)
    cand = []
    for i, ki in enumerate(real):
        for kj in real[i + 1:]:
            pi, pj = eig.poles[ki].real, eig.poles[kj].real
            if pi * pj > 0 and pi != pj:
                v, comp = _best_real_row(np.vstack([weighted[ki], weighted[kj]]))
                if comp <= real_pair_tol:
                    cand.append(_RealPair(ki, kj, v, comp))
    pairs: list[_RealPair] = []
    used: set[int] = set()
    for pair in sorted(cand, key=lambda p: (p.complexity, p.first, p.second)):
        if pair.first not in used and pair.second not in used:
            pairs.append(pair)
            used |= {pair.first, pair.second}
    return pairs


def _real_pair_mode(eig: _EigenCoordinates, pair: _RealPair, how: Normalization) -> _Mode:
    """One overdamped mode (``|zeta| >= 1``) from two real poles with a common input row."""
    ki, kj, v = pair.first, pair.second, pair.direction
    p1, p2 = eig.poles[ki].real, eig.poles[kj].real
    g1 = eig.outputs[:, ki].real * (eig.inputs[ki].real @ v) * (p1 - p2)
    g2 = eig.outputs[:, kj].real * (eig.inputs[kj].real @ v) * (p2 - p1)
    cv = (g1 - g2) / (p1 - p2)  # c_q + p1 c_v = g1, c_q + p2 c_v = g2
    cq = g1 - p1 * cv
    w = np.sqrt(p1 * p2)
    return _normalized_mode("real", w, -(p1 + p2) / (2 * w), v, cq, cv, pair.complexity, how)


def _single_real_mode(eig: _EigenCoordinates, k: int, how: Normalization) -> _Mode:
    """A lone real pole, exactly: a critically damped block with a cancelled pole."""
    p = eig.poles[k].real
    nb = np.linalg.norm(eig.inputs[k].real)
    v = eig.inputs[k].real / nb if nb > 0 else eig.inputs[k].real
    cv = eig.outputs[:, k].real * nb
    cq = -p * cv
    return _normalized_mode("real", abs(p), -np.sign(p), v, cq, cv, 0.0, how)


def _non_rigid_modes(rest: _Part, how: Normalization, real_pair_tol: float) -> _NonRigidModes:
    """Steps 3 and 4: complex pairs, paired real poles, lone real poles; by frequency."""
    if rest.n_states == 0:
        return _NonRigidModes((), ())
    eig = _eigen_coordinates(rest)
    modes = _complex_pair_modes(eig, how)
    real = list(np.flatnonzero(eig.poles.imag == 0))
    pairs = _pair_real_poles(eig, real, real_pair_tol)
    modes += [_real_pair_mode(eig, pair, how) for pair in pairs]
    paired = {k for pair in pairs for k in (pair.first, pair.second)}
    notes = []
    for k in real:
        if k in paired:
            continue
        modes.append(_single_real_mode(eig, k, how))
        p = eig.poles[k].real
        notes.append(f"real pole at {p:.6g} rad/s ({abs(p) / (2 * np.pi):.4g} Hz) has no partner "
                     f"with the same input direction: represented exactly by a critically damped "
                     f"block with a cancelled pole (one unobservable state)")
    modes.sort(key=lambda mode: (mode.omega, mode.zeta))
    return _NonRigidModes(tuple(modes), tuple(notes))


#: Flexible modes with ``0 < zeta <=`` this are the lightly damped resonances named ``m1, m2, ...``
#: (the modes a fit starts from, :func:`workbench.fit.start.starting_model`); the others
#: (unstable or heavily damped, typically fragments of a badly identified cluster) are
#: ``s1, s2, ...``, so that they do not shift the numbers of the physical modes.
LIGHT_DAMPING = 0.2


def _mode_names(modes, taken=()) -> list[str]:
    """``m1, m2, ...`` for lightly damped flexible modes (``0 < zeta <=`` :data:`LIGHT_DAMPING`),
    ``s1, s2, ...`` for the other flexible modes and ``r1, r2, ...`` for real ones, in order;
    a name already ``taken`` (by a rigid mode named after an output) gets a ``mode_`` prefix."""
    names, count = [], {"m": 0, "s": 0, "r": 0}
    for mode in modes:
        if mode.kind == "flexible":
            key = "m" if 0 < mode.zeta <= LIGHT_DAMPING else "s"
        else:
            key = "r"
        count[key] += 1
        name = f"{key}{count[key]}"
        names.append(f"mode_{name}" if name in taken else name)
    return names


def _mode_notes(names, modes) -> list[str]:
    """Unstable modes and flexible modes with a complex input shape."""
    notes = []
    for name, mode in zip(names, modes):
        if mode.zeta < 0:
            notes.append(f"mode {name} is unstable ({mode.kind}, {mode.omega / (2 * np.pi):.6g} Hz, "
                         f"zeta {mode.zeta:.4g} < 0)")
        if mode.kind == "flexible" and mode.complexity > 1e-6:
            notes.append(f"mode {name} has a complex input shape (complexity {mode.complexity:.3g}): "
                         f"approximated by the best real b_i")
    return notes


def _assemble(cont: StateSpaceModel, rigid: _RigidModes, modes, names) -> ModalModel:
    """The modal model: rigid modes first, then the non-rigid ones."""
    n_r, m, l = rigid.n_modes, cont.n_inputs, cont.n_outputs
    k_tot = n_r + len(modes)
    omega = np.concatenate([np.zeros(n_r), [t.omega for t in modes]]) if k_tot else np.zeros(0)
    zeta = np.concatenate([np.zeros(n_r), [t.zeta for t in modes]]) if k_tot else np.zeros(0)
    b = np.vstack([rigid.b] + [t.b[None, :] for t in modes]) if k_tot else np.zeros((0, m))
    c_q = np.hstack([rigid.c_q] + [t.c_q[:, None] for t in modes]) if k_tot else np.zeros((l, 0))
    c_v = np.hstack([rigid.c_v] + [t.c_v[:, None] for t in modes]) if k_tot else np.zeros((l, 0))
    return ModalModel(
        omega, zeta, b, c_q, c_v, D=cont.D, input_delay=cont.input_delay,
        kinds=["rigid"] * n_r + [t.kind for t in modes],
        input_names=cont.input_names, output_names=cont.output_names,
        mode_names=list(rigid.names) + list(names),
    )


def _error_grid(f_hz, split: _RigidSplit, source_dt: float) -> np.ndarray:
    """The grid of the error measures: given, or :func:`default_grid` above the rigid cluster."""
    poles, tol = split.poles, split.tol
    if f_hz is None:
        spread = float(np.abs(poles[np.abs(poles) <= tol]).max()) if split.rigid.n_states else 0.0
        return default_grid(poles[np.abs(poles) > tol], source_dt, f_min=100 * spread / (2 * np.pi))
    grid = as_real_array(f_hz, "f_hz", 1, ModalError)
    if grid.size == 0 or np.any(grid <= 0):
        raise ModalError(f"f_hz: expected a non-empty grid of frequencies > 0 Hz, got {grid.size} "
                         f"values (min {grid.min() if grid.size else 'n/a'})")
    return grid


def _measure_errors(model: StateSpaceModel, inp: _ContinuousInput, split: _RigidSplit, modal: ModalModel,
                    grid: np.ndarray) -> _Errors:
    """Step 5: conversion, rigid-cluster and fold errors (relative Frobenius FRF errors)."""
    cont = inp.continuous
    conversion = _rel_error(modal.frequency_response(grid), cont.frequency_response(grid))
    fold = fold_hz = None
    if model.dt > 0:  # against the discrete input's own response (includes the folded poles)
        # a fractional input delay of a discrete model means the ZOH of the delayed continuous
        # input (delays_as_states), which is what the modal model re-discretised is compared with
        ref = model.delays_as_states() if np.any(model.input_delay) else model
        G_in = ref.frequency_response(grid)
        G_d = modal.to_statespace().c2d(model.dt).frequency_response(grid)
        conversion = max(conversion, _rel_error(G_d, G_in))
        if inp.fast_poles.size:
            G_own = model.frequency_response(grid)  # the slow part carries the same delay attribute
            e_f = np.linalg.norm(inp.slow.frequency_response(grid) - G_own, axis=(1, 2)) / np.maximum(
                np.linalg.norm(G_own, axis=(1, 2)), 1e-300)
            k = int(np.argmax(e_f))
            fold, fold_hz = e_f[k], grid[k]
    rigid = 0.0
    if split.rigid.n_states:
        r = split.rigid
        l, m = cont.n_outputs, cont.n_inputs
        rig_ref = StateSpaceModel(r.A, r.B, r.C, np.zeros((l, m))).frequency_response(grid)
        n_r = len(modal.indices("rigid"))
        rig = modal.select(modal.indices("rigid")).mode_contributions(grid).sum(axis=0) if n_r else 0 * rig_ref
        if np.any(cont.input_delay):
            rig = rig * np.exp(2j * np.pi * grid[:, None, None] * cont.input_delay[None, None, :])
        rigid = _rel_error(rig, rig_ref)
    return _Errors(conversion=conversion, rigid=rigid, fold=fold, fold_hz=fold_hz)


def _fold_notes(inp: _ContinuousInput, errors: _Errors) -> list[str]:
    """What folding fast poles into ``D`` did and what it cost (empty if nothing was folded)."""
    if errors.fold is None:
        return []
    return [f"{inp.fold_note}; relative FRF error of the fold up to {errors.fold:.3g} (at {errors.fold_hz:.4g} Hz)"]


def _error_notes(split: _RigidSplit, errors: _Errors, grid: np.ndarray) -> list[str]:
    """Notes on rigid and conversion errors above the rounding level."""
    notes = []
    if errors.rigid > 1e-6:
        notes.append(f"rigid cluster is not exactly a set of double integrators (poles up to "
                     f"{np.abs(np.linalg.eigvals(split.rigid.A)).max():.3g} rad/s): projected, relative error "
                     f"{errors.rigid:.3g}")
    if errors.conversion > 1e-6:
        notes.append(f"the model is not exactly in the modal class: relative FRF error "
                     f"{errors.conversion:.3g} over {grid.min():.3g}-{grid.max():.3g} Hz")
    return notes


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
    >>> from workbench.models import paper_model
    >>> conv = to_modal(paper_model().to_statespace().c2d(1e-4))
    >>> [round(float(f), 1) for f in conv.modal.frequency_hz[6:]]
    [918.4, 1031.5]
    """
    model = _check_options(model, normalize, rank_tol, real_pair_tol, rigid_tol_hz, fast_pole_tol, fast_poles)
    inp = _continuous_input(model, fast_pole_tol, fast_poles)
    cont = inp.continuous
    split = _split_rigid_cluster(cont, rigid_tol_hz)
    rigid = _rigid_modes(split, cont.output_names, rank_tol)
    non_rigid = _non_rigid_modes(split.rest, normalize, real_pair_tol)
    names = _mode_names(non_rigid.modes, rigid.names)
    modal = _assemble(cont, rigid, non_rigid.modes, names)
    complexity = np.concatenate([np.zeros(rigid.n_modes), [t.complexity for t in non_rigid.modes]]) \
        if modal.n_modes else np.zeros(0)
    grid = _error_grid(f_hz, split, model.dt)
    errors = _measure_errors(model, inp, split, modal, grid)
    notes = [*_fold_notes(inp, errors), *rigid.notes, *non_rigid.notes, *_mode_notes(names, non_rigid.modes),
             *_error_notes(split, errors, grid)]
    if warn:
        for msg in notes:
            _warnings.warn(msg, ModalWarning, stacklevel=2)
    return ModalConversion(
        modal=modal, complexity=complexity, conversion_error=errors.conversion, rigid_error=errors.rigid,
        f_hz=grid, continuous=cont, source_dt=float(model.dt), rigid_tol_hz=split.tol / (2 * np.pi),
        warnings=tuple(notes), fast_poles=inp.fast_poles,
    )
