"""Controllability and observability of a modal model, per mode (Section 4, Lemmas 1 and 2).

Three views, side by side:

* **The paper's criteria.** Lemma 1: the rigid input rows ``b_i`` are nonzero and linearly
  independent, every flexible ``b_i`` is nonzero and the flexible rows are linearly independent.
  Eight rows in R^6 (the paper's own eq. (24)) cannot be jointly independent, so the flexible
  condition is read pairwise (no two flexible rows parallel). Lemma 2: the columns of
  ``C_i = [c_qi, c_vi]`` are not all zero.
* **The exact PBH test** on the block form: ``rank [lambda I - A, B] = n`` and
  ``rank [C; lambda I - A] = n`` for every eigenvalue ``lambda``. A left (right) null vector marks
  the modes it lives on as uncontrollable (unobservable). PBH needs independence only among modes
  that share an eigenvalue, so for distinct flexible modes the paper's criterion is stricter than
  necessary (two distinct modes with parallel ``b`` are controllable); rigid modes need
  ``c_qi != 0`` (a velocity-only output leaves the position unobservable), which Lemma 2 misses.
  Both are reported; ``notes`` says where they differ.
* **Quantitative measures.** Per stable flexible mode the approximate Hankel singular value
  ``gamma_i = ||b_i|| sqrt(||c_qi||^2 / w_i^2 + ||c_vi||^2) / (4 zeta_i w_i)``, checked against the
  exact Gramians of the mode's own block and of the whole stable non-rigid subsystem. Rigid modes
  have no Gramians; they are ranked by the band-limited H2 norm
  ``(1/pi int_band ||G_i(j w)||_F^2 dw)^(1/2)`` over ``band_hz`` (computed for every mode).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import ModalError
from ..models import ModalModel

__all__ = ["Criteria", "modal_criteria", "pbh_tests"]


@dataclass(frozen=True, eq=False)
class Criteria:
    """Per-mode controllability/observability verdicts and measures (see the module docstring).

    Boolean arrays have one entry per mode (order of ``modal``). ``hankel*`` are NaN for rigid
    and unstable modes. ``pbh`` lists one record per distinct eigenvalue.
    """

    mode_names: tuple[str, ...]
    kinds: tuple[str, ...]
    paper_controllable: np.ndarray
    paper_observable: np.ndarray
    pbh_controllable: np.ndarray
    pbh_observable: np.ndarray
    hankel: np.ndarray
    hankel_block: np.ndarray
    hankel_subsystem: np.ndarray
    h2_band: np.ndarray
    band_hz: tuple[float, float]
    pbh: tuple[dict, ...]
    notes: tuple[str, ...]

    @property
    def controllable(self) -> bool:
        """Whole model controllable by the exact PBH test."""
        return bool(np.all(self.pbh_controllable))

    @property
    def observable(self) -> bool:
        """Whole model observable by the exact PBH test."""
        return bool(np.all(self.pbh_observable))

    @property
    def paper_verdict(self) -> dict:
        return {"controllable": bool(np.all(self.paper_controllable)),
                "observable": bool(np.all(self.paper_observable))}

    @property
    def pbh_verdict(self) -> dict:
        return {"controllable": self.controllable, "observable": self.observable}

    def to_dict(self) -> dict:
        def f(x):
            return None if not np.isfinite(x) else float(x)

        return {
            "band_hz": list(self.band_hz),
            "paper_criteria": self.paper_verdict,
            "pbh": self.pbh_verdict,
            "modes": [
                {"name": n, "kind": k,
                 "paper": {"controllable": bool(pc), "observable": bool(po)},
                 "pbh": {"controllable": bool(c), "observable": bool(o)},
                 "hankel": f(h), "hankel_block": f(hb), "hankel_subsystem": f(hs), "h2_band": f(h2)}
                for n, k, pc, po, c, o, h, hb, hs, h2 in zip(
                    self.mode_names, self.kinds, self.paper_controllable, self.paper_observable,
                    self.pbh_controllable, self.pbh_observable, self.hankel, self.hankel_block,
                    self.hankel_subsystem, self.h2_band)
            ],
            "pbh_tests": [dict(r) for r in self.pbh],
            "notes": list(self.notes),
        }


def _mode_scaling(modal: ModalModel) -> np.ndarray:
    """State scaling ``x = S x~`` that balances each block: ``[q, q' / w]`` (``w_ref`` for rigid)."""
    w = modal.omega
    w_ref = float(np.exp(np.mean(np.log(w[w > 0])))) if np.any(w > 0) else 1.0
    s = np.ones(2 * modal.n_modes)
    s[1::2] = np.where(w > 0, w, w_ref)
    return s


def pbh_tests(modal: ModalModel, rank_tol: float = 1e-9):
    """Exact PBH rank tests of the block form, one record per distinct eigenvalue.

    Returns ``(records, uncontrollable, unobservable)``: the records (eigenvalue, n, ranks,
    relative smallest singular values, modes involved) and per-mode boolean flags.
    The tests run on a balanced but equivalent realization (state, input and output scaling
    leave both ranks unchanged) so that ``rank_tol`` is a relative threshold.
    """
    ss = modal.to_statespace()
    n = ss.n_states
    s = _mode_scaling(modal)
    A = ss.A * s[None, :] / s[:, None]
    B, C = ss.B / s[:, None], ss.C * s[None, :]
    a_scale = max(np.linalg.norm(A, 2), 1.0)
    B = B * (a_scale / max(np.linalg.norm(B, 2), 1e-300))
    C = C * (a_scale / max(np.linalg.norm(C, 2), 1e-300))
    lam_all = modal.poles()
    lam_all = lam_all[lam_all.imag >= 0]
    distinct: list[complex] = []
    for lam in sorted(lam_all, key=lambda z: (abs(z), z.imag)):
        if not any(abs(lam - d) <= 1e-9 * max(abs(lam), 1.0) for d in distinct):
            distinct.append(complex(lam))
    unc = np.zeros(modal.n_modes, bool)
    uno = np.zeros(modal.n_modes, bool)
    records = []
    mode_of_state = np.repeat(np.arange(modal.n_modes), 2)
    mode_poles = modal.poles().reshape(-1, 2) if modal.n_modes else np.zeros((0, 2))
    for lam in distinct:
        K = np.hstack([lam * np.eye(n) - A, B])
        U, sv, _ = np.linalg.svd(K)
        null_c = sv / sv[0] <= rank_tol
        r_c = int(n - np.sum(null_c))
        O = np.vstack([C, lam * np.eye(n) - A])
        _, so, Vh = np.linalg.svd(O)
        so_full = np.concatenate([so, np.zeros(n - so.size)]) if so.size < n else so
        null_o = so_full / so_full[0] <= rank_tol
        r_o = int(n - np.sum(null_o))
        for vec in U[:, n - np.sum(null_c):n].T if np.any(null_c) else []:
            per = np.bincount(mode_of_state, weights=np.abs(vec) ** 2, minlength=modal.n_modes)
            unc |= per > 0.05 * per.max()
        for vec in Vh[n - np.sum(null_o):n].conj() if np.any(null_o) else []:
            per = np.bincount(mode_of_state, weights=np.abs(vec) ** 2, minlength=modal.n_modes)
            uno |= per > 0.05 * per.max()
        modes_here = [modal.mode_names[i] for i in range(modal.n_modes)
                      if np.min(np.abs(mode_poles[i] - lam)) <= 1e-9 * max(abs(lam), 1.0)]
        records.append({
            "eigenvalue": [float(lam.real), float(lam.imag)], "n": n,
            "rank_controllability": r_c, "rank_observability": r_o,
            "sigma_min_controllability": float(sv[-1] / sv[0]),
            "sigma_min_observability": float(so_full[-1] / so_full[0]),
            "modes": modes_here,
        })
    return records, unc, uno


def _gramian_hsv(A, B, C) -> np.ndarray:
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    Q = scipy.linalg.solve_continuous_lyapunov(A.T, -C.T @ C)
    ev = np.linalg.eigvals(P @ Q)
    return np.sort(np.sqrt(np.abs(ev.real)))[::-1]


def _block(modal: ModalModel, idx) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ss = modal.select(idx).to_statespace()
    s = _mode_scaling(modal.select(idx))
    return ss.A * s[None, :] / s[:, None], ss.B / s[:, None], ss.C * s[None, :]


def _band_h2(modal: ModalModel, i: int, band_hz: tuple[float, float]) -> float:
    f1, f2 = band_hz
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2
    nb = float(np.sum(modal.b[i] ** 2))
    cq, cv = float(np.sum(modal.c_q[:, i] ** 2)), float(np.sum(modal.c_v[:, i] ** 2))
    if modal.kinds[i] == "rigid":  # ||G_i||_F^2 = ||b||^2 (||c_q||^2 / w^4 + ||c_v||^2 / w^2)
        return float(np.sqrt(nb * (cq * (w1**-3 - w2**-3) / 3 + cv * (1 / w1 - 1 / w2)) / np.pi))
    wi, zi = modal.omega[i], modal.zeta[i]
    grid = np.geomspace(w1, w2, 4000)
    if w1 < wi < w2:
        hw = max(abs(zi), 1e-4) * wi
        grid = np.union1d(grid, np.linspace(max(w1, wi - 20 * hw), min(w2, wi + 20 * hw), 2001))
    s = 1j * grid
    mag2 = nb * (cq + np.abs(s) ** 2 * cv) / np.abs(s**2 + 2 * zi * wi * s + wi**2) ** 2
    return float(np.sqrt(np.trapezoid(mag2, grid) / np.pi))


def modal_criteria(modal: ModalModel, *, band_hz: tuple[float, float] | None = None,
                   tol: float = 1e-9, low_hz: float | None = None) -> Criteria:
    """Paper criteria, exact PBH tests and Hankel / band-H2 measures of every mode.

    Parameters
    ----------
    modal : ModalModel
    band_hz : (float, float), optional
        Band of the H2 norms; default from ``low_hz`` to the first non-rigid frequency (1 kHz
        if there is none), or the decade below that frequency when it is not above ``low_hz``.
    low_hz : float, optional
        Lower edge of the default band: the lowest excited line of the data the model came from
        (default 1 Hz).
    tol : float
        Relative threshold for "zero" vectors, parallel rows and numerical rank.

    Examples
    --------
    >>> from workbench import paper_model
    >>> crit = modal_criteria(paper_model())
    >>> crit.paper_verdict, crit.pbh_verdict
    ({'controllable': True, 'observable': True}, {'controllable': True, 'observable': True})
    """
    if not isinstance(modal, ModalModel):
        raise ModalError(f"modal: expected a ModalModel, got {type(modal).__name__}")
    if not (0 < tol < 1):
        raise ModalError(f"tol: expected a number in (0, 1), got {tol}")
    k = modal.n_modes
    nonrigid = modal.omega[modal.omega > 0]
    if band_hz is None:
        hi = float(nonrigid.min() / (2 * np.pi)) if nonrigid.size else 1000.0
        lo = 1.0 if low_hz is None or not (np.isfinite(low_hz) and low_hz > 0) else float(low_hz)
        band_hz = (lo if lo < hi else hi / 10, hi)
    try:
        band = tuple(float(x) for x in band_hz)
    except (TypeError, ValueError):
        band = ()
    if len(band) != 2 or not (0 < band[0] < band[1] < np.inf):
        raise ModalError(f"band_hz: expected (f_low, f_high) in Hz with 0 < f_low < f_high, got {band_hz}; give "
                         "the band of the per-mode H2 norms with modal_criteria(band_hz=...) or workbench modal "
                         "--band-hz LO HI")

    b, cq, cv = modal.b, modal.c_q, modal.c_v
    nb = np.linalg.norm(b, axis=1)
    b_scale = max(nb.max() if k else 0.0, 1e-300)
    nonzero_b = nb > tol * b_scale
    rigid = modal.indices("rigid")
    paper_c = nonzero_b.copy()
    if rigid.size:
        Br = b[rigid]
        full = np.linalg.matrix_rank(Br, tol=tol * b_scale)
        for j, i in enumerate(rigid):  # b_i must not lie in the span of the other rigid rows
            others = np.delete(Br, j, axis=0)
            r_o = np.linalg.matrix_rank(others, tol=tol * b_scale) if others.size else 0
            paper_c[i] &= bool(full > r_o)
    flex = np.array([i for i in range(k) if modal.kinds[i] != "rigid"], int)
    parallel_pairs = []
    for a_ in range(flex.size):
        for c_ in range(a_ + 1, flex.size):
            i, j = flex[a_], flex[c_]
            if nonzero_b[i] and nonzero_b[j]:
                cos = abs(b[i] @ b[j]) / (nb[i] * nb[j])
                if cos >= 1 - tol:
                    paper_c[i] = paper_c[j] = False
                    parallel_pairs.append((i, j))
    ncol = np.linalg.norm(cq, axis=0) + np.linalg.norm(cv, axis=0) * np.where(modal.omega > 0, modal.omega, 1.0)
    paper_o = ncol > tol * max(ncol.max() if k else 0.0, 1e-300)

    records, unc, uno = pbh_tests(modal, rank_tol=tol)
    pbh_c, pbh_o = ~unc, ~uno

    # Hankel measures
    hankel = np.full(k, np.nan)
    hblock = np.full(k, np.nan)
    hsub = np.full(k, np.nan)
    stable = [i for i in range(k) if modal.kinds[i] != "rigid" and modal.zeta[i] > 0 and modal.omega[i] > 0]
    for i in stable:
        w, z = modal.omega[i], modal.zeta[i]
        if modal.kinds[i] == "flexible":
            hankel[i] = nb[i] * np.sqrt(np.sum(cq[:, i] ** 2) / w**2 + np.sum(cv[:, i] ** 2)) / (4 * z * w)
        hblock[i] = _gramian_hsv(*_block(modal, [i]))[0]
    if stable:
        hsv = _gramian_hsv(*_block(modal, stable))
        ranked = sorted(stable, key=lambda i: -hblock[i])
        for r, i in enumerate(ranked):
            hsub[i] = hsv[2 * r]
    h2 = np.array([_band_h2(modal, i, band) for i in range(k)])

    notes = []
    for i, j in parallel_pairs:
        same = abs(modal.omega[i] - modal.omega[j]) <= tol * max(modal.omega[i], 1.0) and \
            abs(modal.zeta[i] - modal.zeta[j]) <= tol * max(abs(modal.zeta[i]), 1e-12)
        if not same:
            notes.append(f"modes {modal.mode_names[i]} and {modal.mode_names[j]} have parallel b rows: the "
                         f"paper's criterion says not controllable, but their eigenvalues differ, so PBH "
                         f"(exact) says controllable; the paper's criterion is stricter than needed")
    for i in range(k):
        if paper_o[i] and not pbh_o[i]:
            notes.append(f"mode {modal.mode_names[i]}: the paper's observability criterion holds but PBH "
                         f"finds an unobservable state (e.g. rigid mode without position output, or a "
                         f"block with a cancelled pole)")
        if paper_c[i] and not pbh_c[i]:
            notes.append(f"mode {modal.mode_names[i]}: the paper's controllability criterion holds but PBH "
                         f"finds an uncontrollable state")
    return Criteria(
        mode_names=tuple(modal.mode_names), kinds=tuple(modal.kinds),
        paper_controllable=paper_c, paper_observable=paper_o,
        pbh_controllable=pbh_c, pbh_observable=pbh_o,
        hankel=hankel, hankel_block=hblock, hankel_subsystem=hsub, h2_band=h2, band_hz=band,
        pbh=tuple(records), notes=tuple(notes),
    )
