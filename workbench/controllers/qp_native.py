"""The MPC's dual active-set QP solver in C, compiled once into a shared library and called
through :mod:`ctypes`: the native backend of :class:`~workbench.controllers.mpc.ModalMPC`.

:data:`QP_CORE_C` is the solver of the exported MPC (:mod:`workbench.export.c_mpc` embeds the
same text with static arrays): a dense dual active-set method (Goldfarb-Idnani) for the
identity-Hessian condensed QP ``min 1/2 |x|^2`` subject to ``lo <= G x <= hi``
(:class:`~workbench.controllers.mpc_qp.CondensedQP` without soft outputs) on the Gram matrix
``G G'``, the previous active set shifted by one step as the warm start, an iteration cap.
The core is written on the names ``NR`` (rows), ``NV`` (variables), ``NH`` (horizon), ``NM``
(inputs), ``MAXIT``, ``TOL`` and the work arrays; the library (:data:`LIBRARY_C`) binds them to
the buffers of one call, so one compiled library serves every problem size.

:func:`native_library` compiles :data:`LIBRARY_C` with the system C compiler
(``cc -shared -fPIC -O2``) into the user cache directory (``$XDG_CACHE_HOME/workbench`` or
``~/.cache/workbench``; ``$WORKBENCH_CACHE`` overrides it), named by the hash of the source and
the compiler, written atomically; later calls (and processes) load the cached file.
:class:`NativeSolver` holds one solver's buffers (preallocated numpy arrays) and calls it.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..errors import ConfigError, ControllerError

__all__ = ["MAX_ITER", "QP_CORE_C", "LIBRARY_C", "find_compiler", "cache_directory", "native_library", "have_native",
           "NativeSolver"]


def find_compiler() -> str | None:
    """The system C compiler (``$CC``, ``cc`` or ``gcc`` on PATH), or None."""
    import shutil

    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


#: The iteration cap of the active-set solver, per QP (added plus dropped rows), native and exported.
MAX_ITER = 400

#: The dual active-set solver (C99), shared by the exported MPC and the native library.
QP_CORE_C = r"""/* l = L^-1 M[A, p]; returns M_pp - |l|^2 (the Schur complement of p) */
static double chol_col(int p)
{
    int i, k;
    double d2 = Mg[p * NR + p];
    for (i = 0; i < na; ++i) {
        double s = Mg[act[i] * NR + p];
        for (k = 0; k < i; ++k) s -= Lc[i * NV + k] * lv[k];
        lv[i] = s / Lc[i * NV + i];
        d2 -= lv[i] * lv[i];
    }
    return d2;
}

static int chol_add(int p, int s, double y)
{
    int k;
    double d2;
    if (na >= NV) return 0;
    d2 = chol_col(p);
    if (!(d2 > 1e-10 * Mg[p * NR + p])) return 0;
    for (k = 0; k < na; ++k) Lc[na * NV + k] = lv[k];
    Lc[na * NV + na] = sqrt(d2);
    act[na] = p; sg[na] = s; yv[na] = y; isact[p] = 1; ++na;
    return 1;
}

static void chol_rebuild(void)
{
    int i, n0 = na, a[NV], s[NV];
    double y[NV];
    for (i = 0; i < n0; ++i) { a[i] = act[i]; s[i] = sg[i]; y[i] = yv[i]; isact[act[i]] = 0; }
    na = 0;
    for (i = 0; i < n0; ++i) chol_add(a[i], s[i], y[i]);
}

static void remove_at(int k)
{
    int i;
    isact[act[k]] = 0;
    for (i = k; i < na - 1; ++i) { act[i] = act[i + 1]; sg[i] = sg[i + 1]; yv[i] = yv[i + 1]; }
    --na;
    chol_rebuild();
}

/* w = L^-T lv */
static void solve_lt(void)
{
    int i, k;
    for (i = na - 1; i >= 0; --i) {
        double s = lv[i];
        for (k = i + 1; k < na; ++k) s -= Lc[k * NV + i] * wv[k];
        wv[i] = s / Lc[i * NV + i];
    }
}

static void residuals(void)
{
    int i, j;
    for (j = 0; j < NR; ++j) rr[j] = 0.0;
    for (i = 0; i < na; ++i) {
        const double *row = Mg + act[i] * NR;
        double y = yv[i];
        for (j = 0; j < NR; ++j) rr[j] -= y * row[j];
    }
}

/* the equality-constrained solution on the current set: M_AA y = -b_A (signs checked by the caller) */
static void equality_solution(const double *lo, const double *hi)
{
    int i, k;
    for (i = 0; i < na; ++i) {
        double s = -(sg[i] > 0 ? hi[act[i]] : lo[act[i]]);
        for (k = 0; k < i; ++k) s -= Lc[i * NV + k] * lv[k];
        lv[i] = s / Lc[i * NV + i];
    }
    solve_lt();
    for (i = 0; i < na; ++i) yv[i] = wv[i];
}

/* 1: solved, -1: bounds contradict, -2: iteration cap */
static int qp_solve(const double *lo, const double *hi, int *iters)
{
    int i, j, it = 0, round;
    for (j = 0; j < NR; ++j) isact[j] = 0;
    na = 0;
    for (i = 0; i < pna; ++i) {                 /* warm start: the previous active set, one step on */
        int q = pact[i], step = (q % (NH * NM)) / NM;
        double b;
        if (step == 0) continue;
        q -= NM;
        b = psg[i] > 0 ? hi[q] : lo[q];
        if (b > -HUGE_VAL && b < HUGE_VAL && !isact[q]) chol_add(q, psg[i], 0.0);
    }
    for (round = 0; round <= NV && na > 0; ++round) {
        int bad = 0;
        equality_solution(lo, hi);
        for (i = na - 1; i >= 0; --i)
            if (sg[i] * yv[i] < 0.0) { isact[act[i]] = 0; act[i] = -1; bad = 1; }
        if (!bad) break;
        for (i = 0, j = 0; i < na; ++i)
            if (act[i] >= 0) { act[j] = act[i]; sg[j] = sg[i]; ++j; }
        na = j;
        chol_rebuild();
    }
    residuals();
    while (it < MAXIT) {
        int p = -1, sp = 0;
        double vmax = TOL, b, yp = 0.0;
        for (j = 0; j < NR; ++j) {
            double v;
            if (isact[j]) continue;
            v = rr[j] - hi[j];
            if (v > vmax) { vmax = v; p = j; sp = 1; }
            v = lo[j] - rr[j];
            if (v > vmax) { vmax = v; p = j; sp = -1; }
        }
        if (p < 0) { *iters = it; return 1; }
        b = sp > 0 ? hi[p] : lo[p];
        for (;;) {
            double d2, tf, tau, taud = HUGE_VAL, tauf = HUGE_VAL;
            int kd = -1;
            ++it;
            d2 = chol_col(p);
            solve_lt();
            for (j = 0; j < NR; ++j) dr[j] = Mg[p * NR + j];
            for (i = 0; i < na; ++i) {
                const double *row = Mg + act[i] * NR;
                double w = wv[i];
                for (j = 0; j < NR; ++j) dr[j] -= w * row[j];
            }
            if (d2 > 1e-10 * Mg[p * NR + p]) { tf = (rr[p] - b) / d2; tauf = tf * sp; }
            for (i = 0; i < na; ++i) {
                double c = sp * wv[i] * sg[i];
                if (c > 0.0) {
                    double t = sg[i] * yv[i] / c;
                    if (t < taud) { taud = t; kd = i; }
                }
            }
            if (kd < 0 && tauf == HUGE_VAL) { *iters = it; return -1; }
            tau = tauf <= taud ? tauf : taud;
            for (i = 0; i < na; ++i) yv[i] -= sp * tau * wv[i];
            yp += sp * tau;
            for (j = 0; j < NR; ++j) rr[j] -= sp * tau * dr[j];
            if (tauf <= taud) {
                if (!chol_add(p, sp, yp)) { *iters = it; return -1; }
                break;
            }
            remove_at(kd);
            if (it >= MAXIT) { *iters = it; return -2; }
        }
    }
    *iters = it;
    return -2;
}

/* qp_solve, then the warm start of the next sample: the active set if solved, none otherwise */
static int qp_run(const double *lo, const double *hi, int *iters)
{
    int k, status = qp_solve(lo, hi, iters);
    if (status == 1) {
        for (k = 0; k < na; ++k) { pact[k] = act[k]; psg[k] = sg[k]; }
        pna = na;
    } else {
        pna = 0;
    }
    return status;
}
"""

#: The shared library: the core bound to the buffers of one call (``wb_qp_solve``).
LIBRARY_C = r"""/* workbench: the MPC's dual active-set QP (identity Hessian), ctypes entry wb_qp_solve */
#include <math.h>

static int q_nr, q_nv, q_nh, q_nm, q_maxit;
#define NR q_nr
#define NV q_nv
#define NH q_nh
#define NM q_nm
#define MAXIT q_maxit
#define TOL 1e-9

static const double *Mg;
static double *Lc, *yv, *rr, *lv, *wv, *dr;
static int *act, *sg, *isact, *pact, *psg, na, pna;

""" + QP_CORE_C + r"""
typedef struct {
    int nr, nv, nh, nm, maxit, pna, iters, status;
    const double *M, *G, *lo, *hi;
    double *x, *dw;
    int *iw;
} wb_qp_call;

/* dw: Lc (nv nv), yv, lv, wv (nv), rr, dr (nr); iw: act, sg, pact, psg (nv), isact (nr).
   c->pna: the warm start's size (0: cold); on return x = -G_A' y (solved) and c->pna updated. */
int wb_qp_solve(wb_qp_call *c)
{
    int i, j, it = 0, status;
    q_nr = c->nr; q_nv = c->nv; q_nh = c->nh; q_nm = c->nm; q_maxit = c->maxit;
    Mg = c->M;
    Lc = c->dw; yv = Lc + q_nv * q_nv; lv = yv + q_nv; wv = lv + q_nv; rr = wv + q_nv; dr = rr + q_nr;
    act = c->iw; sg = act + q_nv; pact = sg + q_nv; psg = pact + q_nv; isact = psg + q_nv;
    pna = c->pna;
    na = 0;
    status = qp_run(c->lo, c->hi, &it);
    c->pna = pna;
    c->iters = it;
    c->status = status;
    for (j = 0; j < q_nv; ++j) c->x[j] = 0.0;
    if (status == 1)
        for (i = 0; i < na; ++i) {
            const double *g = c->G + act[i] * q_nv;
            double y = yv[i];
            for (j = 0; j < q_nv; ++j) c->x[j] -= y * g[j];
        }
    return status;
}
"""

#: The flags of the shared library.
LIBRARY_FLAGS = ("-std=c99", "-O2", "-shared", "-fPIC")


class _Call(ctypes.Structure):
    _fields_ = [("nr", ctypes.c_int), ("nv", ctypes.c_int), ("nh", ctypes.c_int), ("nm", ctypes.c_int),
                ("maxit", ctypes.c_int), ("pna", ctypes.c_int), ("iters", ctypes.c_int), ("status", ctypes.c_int),
                ("M", ctypes.c_void_p), ("G", ctypes.c_void_p), ("lo", ctypes.c_void_p), ("hi", ctypes.c_void_p),
                ("x", ctypes.c_void_p), ("dw", ctypes.c_void_p), ("iw", ctypes.c_void_p)]


def cache_directory() -> Path:
    """Where compiled libraries are kept: ``$WORKBENCH_CACHE``, else ``$XDG_CACHE_HOME/workbench``,
    else ``~/.cache/workbench``."""
    if os.environ.get("WORKBENCH_CACHE"):
        return Path(os.environ["WORKBENCH_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "workbench"


@functools.cache
def _load(path: str) -> ctypes.PyDLL:
    # PyDLL keeps the interpreter lock during the call: the core's work pointers are file-scope
    lib = ctypes.PyDLL(path)
    lib.wb_qp_solve.argtypes = [ctypes.c_void_p]
    lib.wb_qp_solve.restype = ctypes.c_int
    return lib


def native_library(directory: str | os.PathLike | None = None) -> ctypes.PyDLL:
    """The compiled solver library (compiled on first use, then loaded from the cache).

    Parameters
    ----------
    directory : path, optional
        The cache directory (default :func:`cache_directory`).

    Raises
    ------
    ConfigError
        No C compiler, or the compilation failed (the message holds the compiler's output).
    """
    cc = find_compiler()
    if cc is None:
        raise ConfigError("solver: expected a C compiler ($CC, cc or gcc) on PATH for the native QP solver, "
                          "found none")
    key = hashlib.sha256("\0".join([LIBRARY_C, cc, *LIBRARY_FLAGS]).encode()).hexdigest()[:20]
    d = Path(directory) if directory is not None else cache_directory()
    path = d / f"wb_qp_{key}.so"
    if not path.is_file():
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix="wb_qp_", dir=d) as tmp:
            src = Path(tmp) / "wb_qp.c"
            src.write_text(LIBRARY_C)
            out = Path(tmp) / "wb_qp.so"
            r = subprocess.run([cc, *LIBRARY_FLAGS, str(src), "-o", str(out), "-lm"], capture_output=True, text=True)
            if r.returncode:
                raise ConfigError(f"solver: expected the native QP solver to compile with {cc}, got\n{r.stderr}")
            os.replace(out, path)      # atomic: another process sees the whole library or none
    return _load(str(path))


@functools.lru_cache(maxsize=1)
def have_native() -> bool:
    """``True`` when the native solver library compiles (or is cached) and loads on this machine."""
    try:
        native_library()
    except (ConfigError, OSError):
        return False
    return True


class NativeSolver:
    """The dual active-set solver in C on a plain condensed QP (identity Hessian, no linear term).

    ``solve(l, u, warm=None, z0=None) -> x`` like the other solvers
    (:func:`~workbench.controllers.mpc_qp.make_solver`): ``warm`` not None starts from the
    previous sample's active set shifted by one step (what the exported MPC does), None from
    the empty set. Raises :class:`~workbench.errors.ControllerError` when the bounds contradict
    or the iteration cap is reached (the MPC then applies its clipped LQR move).

    Parameters
    ----------
    cqp : CondensedQP
        Without soft outputs.
    max_iter : int
        Iteration cap (added plus dropped rows) per solve.
    """

    name = "native"

    def __init__(self, cqp, *, max_iter: int = MAX_ITER):
        if cqp.n_soft or not cqp._plain:
            raise ControllerError("solver: the native solver expects the plain condensed QP (no soft output bounds, "
                                  f"y_max = inf), got {cqp.n_soft} soft-bounded outputs")
        lib = native_library()
        G = np.ascontiguousarray(cqp.qp.A, float)
        nr, nv = G.shape
        self._G = G
        self._M = np.ascontiguousarray(G @ G.T)
        self._dw = np.zeros(nv * nv + 3 * nv + 2 * nr)
        self._iw = np.zeros(4 * nv + nr, dtype=np.intc)
        self._lo = np.zeros(nr)
        self._hi = np.zeros(nr)
        self._x = np.zeros(nv)
        c = _Call(nr=nr, nv=nv, nh=cqp.horizon, nm=cqp.n_inputs, maxit=int(max_iter), pna=0)
        for f in ("M", "G", "lo", "hi", "x", "dw", "iw"):
            setattr(c, f, getattr(self, "_" + f).ctypes.data)
        self._call = c
        self._ref = ctypes.byref(c)
        self._fn = lib.wb_qp_solve
        self.iterations = 0
        self.status = ""

    def solve(self, l: np.ndarray, u: np.ndarray, warm: np.ndarray | None = None, q=None, warm_dual=None,
              z0=None) -> np.ndarray:
        self._lo[:] = l
        self._hi[:] = u
        c = self._call
        if warm is None:
            c.pna = 0
        status = self._fn(self._ref)
        self.iterations = c.iters
        if status != 1:
            self.status = "contradicting bounds" if status == -1 else "iteration cap"
            raise ControllerError(f"qp: expected a solution from the native solver, got {self.status} "
                                  f"after {c.iters} iterations")
        self.status = "solved"
        return self._x.copy()
