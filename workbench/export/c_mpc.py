"""C99 source of a bounded modal MPC with an embedded exact QP solver.

The exported step is the law of :meth:`ModalMPC.step <workbench.controllers.mpc.ModalMPC.step>`:
the current estimator of ``[x, d]``, the LQR move ``v = -K z0``, the bound vectors of the
condensed QP (:class:`~workbench.controllers.mpc_qp.CondensedQP`: identity Hessian, no
linear term, rows scaled by their bounds) and the LQR skip path (no QP when the LQR
prediction respects every bound). When a bound is active the QP is solved exactly by a dense
dual active-set method (Goldfarb-Idnani for the identity Hessian): the Gram matrix
``G G'`` is formed once in ``init``, the active set's Cholesky factor is grown row by row,
the residuals of all rows are updated with one column of the Gram matrix per active row, and
the previous sample's active set, shifted by one step, is the warm start. An iteration cap
bounds every solve; when it is reached or the bounds contradict, the LQR move clipped to the
first step's bounds is applied and the step returns ``-1`` (``0``: no QP, ``1``: QP solved).
The solver's text is :data:`~workbench.controllers.qp_native.QP_CORE_C`, the one the Python
MPC runs as its native solver.

    void P_init(void);  void P_reset(const double u0[P_N_OUT]);
    int  P_step(const double y[P_N_IN], double u[P_N_OUT]);                 no feedforward
    int  P_step_ff(const double y[P_N_IN], const double ff[(P_HORIZON + 1) * P_N_OUT], double u[P_N_OUT]);
    void P_state(double x[P_N_STATES]);   the state [xhat(k+1|k), dhat, u_a] (as ModalMPC's)
    float entry points P_init_f, P_reset_f, P_step_f, P_state_f convert and call the double code.

``ff`` is the feedforward ``r1`` the loop adds at the plant input at samples ``k .. k + N``
(row-major, the last value held beyond a schedule): the bounds hold for the total ``u + r1``.
"""

from __future__ import annotations

import json

import numpy as np

from ..controllers.mpc import ModalMPC
from ..controllers.mpc_qp import Bounds
from ..controllers.qp_native import MAX_ITER, QP_CORE_C
from ..errors import ControllerError
from .c_linear import _names_block, c_array, c_header_comment, c_identifier
from .realization import _reset_map

__all__ = ["mpc_c_sources", "mpc_arrays", "MAX_ITER"]

def mpc_arrays(mpc: ModalMPC) -> dict[str, np.ndarray]:
    """The matrices the C step needs, read from the MPC's design and QP (public members)."""
    if not isinstance(mpc, ModalMPC) or not mpc.bounded:
        raise ControllerError("controller: expected a bounded ModalMPC")
    qp, d = mpc.qp, mpc.design
    if qp.n_soft:
        raise ControllerError("y_max: the C export supports input and slew bounds; expected no soft output bounds "
                              f"(y_max = inf), got {qp.n_soft} soft-bounded outputs")
    n, m, N = d.n_states, d.n_inputs, mpc.targets.horizon
    nz = n + m
    zero = np.zeros((N, m))
    one = np.ones((N, m))
    # the bound vectors are affine in z0 and in the bounds: l = bounds * inv_scale - Fs z0 (CondensedQP.vectors)
    base, _ = qp.vectors(np.zeros(nz), Bounds(zero, zero, zero, zero))
    Fs = np.column_stack([-(qp.vectors(np.eye(nz)[j], Bounds(zero, zero, zero, zero))[0] - base) for j in range(nz)])
    inv_scale = qp.vectors(np.zeros(nz), Bounds(one, one, one, one))[0]
    G = qp.qp.A
    nv = N * m
    if G.shape[1] != nv:
        raise ControllerError(f"qp: expected {nv} variables (no slacks), got {G.shape[1]}")
    return dict(n=n, m=m, l=d.n_outputs, N=N, rows=G.shape[0], nv=nv, rate=int(qp.rate), Ad=d.Ad, Bd=d.Bd, C=d.C,
                Mx=d.M[:n], Md=d.M[n:], Fv0=qp.Fv[:m], Fs=Fs, inv_scale=inv_scale, G=G, Gv0=qp.Gv[:m],
                u_max=mpc.u_max, du=mpc.du_max * mpc.dt, R=_reset_map(mpc.Ak, mpc.Ck))


_MPC_BODY = r"""
#define NX {n}
#define NM {m}
#define NL {l}
#define NZ (NX + NM)
#define NH {N}
#define NR {rows}
#define NV {nv}
#define RATE {rate}
#define MAXIT {maxit}
#define TOL 1e-9

static double xh[NX], dh[NM], ua[NM];          /* estimator state and applied input */
static double Mg[NR * NR], W0[NR * NM];        /* Gram matrix G G', first-move map (G Gv0')' */
static double Lc[NV * NV], yv[NV], rr[NR], lv[NV], wv[NV], dr[NR];
static int act[NV], sg[NV], na, isact[NR];
static int pact[NV], psg[NV], pna;             /* the previous active set (warm start) */
static int ready;

static void mvd(int r, int c, const double *M, const double *v, double *out, int add)
{{
    int i, j;
    for (i = 0; i < r; ++i) {{
        double acc = add ? out[i] : 0.0;
        for (j = 0; j < c; ++j) acc += M[i * c + j] * v[j];
        out[i] = acc;
    }}
}}

void {p}_init(void)
{{
    int i, j, k;
    if (!ready) {{
        for (i = 0; i < NR; ++i)
            for (j = 0; j <= i; ++j) {{
                double acc = 0.0;
                for (k = 0; k < NV; ++k) acc += G[i * NV + k] * G[j * NV + k];
                Mg[i * NR + j] = Mg[j * NR + i] = acc;
            }}
        for (i = 0; i < NR; ++i)
            for (j = 0; j < NM; ++j) {{
                double acc = 0.0;
                for (k = 0; k < NV; ++k) acc += Gv0[j * NV + k] * G[i * NV + k];
                W0[i * NM + j] = acc;
            }}
        ready = 1;
    }}
    for (i = 0; i < NX; ++i) xh[i] = 0.0;
    for (i = 0; i < NM; ++i) dh[i] = ua[i] = 0.0;
    pna = 0;
}}

void {p}_reset(const double u0[NM])
{{
    int i, j;
    {p}_init();
    for (i = 0; i < NX + 2 * NM; ++i) {{
        double acc = 0.0;
        for (j = 0; j < NM; ++j) acc += Rr[i * NM + j] * u0[j];
        if (i < NX) xh[i] = acc; else if (i < NX + NM) dh[i - NX] = acc; else ua[i - NX - NM] = acc;
    }}
}}

{qp_core}
int {p}_iterations;   /* active-set iterations of the last step */

int {p}_step_ff(const double y[NL], const double ff[(NH + 1) * NM], double u[NM])
{{
    double e[NL], nu[NL], z0[NZ], dc[NM], v[NM], off[NR], lo[NR], hi[NR], xn[NX];
    int i, j, status = 0, skip = 1;
    mvd(NL, NL, Ty, y, e, 0);
    /* current estimator of [x, d] */
    for (i = 0; i < NL; ++i) {{
        double acc = e[i];
        for (j = 0; j < NX; ++j) acc -= Cm[i * NX + j] * xh[j];
        nu[i] = acc;
    }}
    for (i = 0; i < NX; ++i) z0[i] = xh[i];
    mvd(NX, NL, Mx, nu, z0, 1);
    for (i = 0; i < NM; ++i) dc[i] = dh[i];
    mvd(NM, NL, Md, nu, dc, 1);
    for (i = 0; i < NM; ++i) z0[NX + i] = ua[i] + dc[i];
    /* the LQR move and the bound vectors of the condensed QP */
    mvd(NM, NZ, Fv0, z0, v, 0);
    mvd(NR, NZ, Fs, z0, off, 0);
    for (i = 0; i < NH; ++i)
        for (j = 0; j < NM; ++j) {{
            int r = i * NM + j;
            double fut = ff[(i + 1) * NM + j], sh = dc[j] - fut;
            lo[r] = (sh - umax[j]) * iscale[r] - off[r];
            hi[r] = (sh + umax[j]) * iscale[r] - off[r];
            if (RATE) {{
                double dff = ff[(i + 1) * NM + j] - ff[i * NM + j];
                int q = NH * NM + r;
                if (q < NR) {{
                    lo[q] = (-dumax[j] - dff) * iscale[q] - off[q];
                    hi[q] = (dumax[j] - dff) * iscale[q] - off[q];
                }}
            }}
        }}
    for (i = 0; i < NR; ++i)
        if (lo[i] > 1e-12 || hi[i] < -1e-12) {{ skip = 0; break; }}
    {p}_iterations = 0;
    if (!skip) {{
        int it = 0, k;
        status = qp_run(lo, hi, &it);
        {p}_iterations = it;
        if (status == 1) {{
            for (k = 0; k < na; ++k) {{
                const double *w = W0 + act[k] * NM;
                for (j = 0; j < NM; ++j) v[j] -= yv[k] * w[j];
            }}
        }} else {{                              /* fallback: the LQR move clipped to the first step's bounds */
            for (j = 0; j < NM; ++j) {{
                double fut = ff[NM + j], dff = ff[NM + j] - ff[j];
                double l0 = dc[j] - fut - umax[j], h0 = dc[j] - fut + umax[j];
                if (RATE) {{
                    double l1 = -dumax[j] - dff + z0[NX + j], h1 = dumax[j] - dff + z0[NX + j];
                    if (l1 > l0) l0 = l1;
                    if (h1 < h0) h0 = h1;
                }}
                if (l0 > h0) l0 = h0;
                if (v[j] < l0) v[j] = l0;
                if (v[j] > h0) v[j] = h0;
            }}
            status = -1;
        }}
    }} else {{
        pna = 0;
    }}
    for (j = 0; j < NM; ++j) u[j] = v[j] - dc[j];
    /* next state: xhat(k+1|k), dhat, the applied input */
    mvd(NX, NX, Ad, z0, xn, 0);
    mvd(NX, NM, Bd, z0 + NX, xn, 1);
    for (i = 0; i < NX; ++i) xh[i] = xn[i];
    for (j = 0; j < NM; ++j) {{ dh[j] = dc[j]; ua[j] = u[j]; }}
    return status;
}}

int {p}_step(const double y[NL], double u[NM])
{{
    static const double zero[(NH + 1) * NM];
    return {p}_step_ff(y, zero, u);
}}

void {p}_state(double x[NX + 2 * NM])
{{
    int i;
    for (i = 0; i < NX; ++i) x[i] = xh[i];
    for (i = 0; i < NM; ++i) {{ x[NX + i] = dh[i]; x[NX + NM + i] = ua[i]; }}
}}

void {p}_state_f(float x[NX + 2 * NM])
{{
    double d[NX + 2 * NM];
    int i;
    {p}_state(d);
    for (i = 0; i < NX + 2 * NM; ++i) x[i] = (float)d[i];
}}

void {p}_init_f(void) {{ {p}_init(); }}

void {p}_reset_f(const float u0[NM])
{{
    double d[NM];
    int j;
    for (j = 0; j < NM; ++j) d[j] = u0[j];
    {p}_reset(d);
}}

int {p}_step_f(const float y[NL], float u[NM])
{{
    double yd[NL], ud[NM];
    int j, s;
    for (j = 0; j < NL; ++j) yd[j] = y[j];
    s = {p}_step(yd, ud);
    for (j = 0; j < NM; ++j) u[j] = (float)ud[j];
    return s;
}}
"""


def mpc_c_sources(mpc: ModalMPC, prefix: str, info: dict, *, output_transform=None) -> tuple[str, str]:
    """``(header, source)`` of the bounded MPC ``mpc`` with function prefix ``prefix``."""
    p = c_identifier(prefix)
    P = p.upper()
    a = mpc_arrays(mpc)
    l, m, N = a["l"], a["m"], a["N"]
    Ty = np.eye(l) if output_transform is None else np.asarray(output_transform, float)
    if Ty.shape != (l, l):
        raise ControllerError(f"output_transform: expected a ({l}, {l}) matrix, got shape {Ty.shape}")
    info = dict(info)
    info["MPC"] = {k: v for k, v in mpc.info().items() if k not in ("solver", "eps")}
    info["QP"] = (f"{a['nv']} variables, {a['rows']} rows; dense dual active set, iteration cap {MAX_ITER}, "
                  "warm start from the previous active set; LQR skip path")
    spec = json.dumps(info.get("specification", {}), default=str)
    decl, defs = _names_block(p, mpc.input_names, mpc.output_names, spec)
    head = c_header_comment(f"{mpc.name}: modal MPC exported by workbench (C99, no allocation, libm only)", info)
    header = (head + f"#ifndef {P}_H\n#define {P}_H\n\n"
              f"#define {P}_N_IN {l}\n#define {P}_N_OUT {m}\n#define {P}_N_STATES {a['n'] + 2 * m}\n"
              f"#define {P}_HORIZON {N}\n#define {P}_MAX_ITER {MAX_ITER}\n"
              f"#define {P}_SAMPLE_RATE_HZ {1.0 / mpc.dt!r}\n#define {P}_SAMPLE_TIME_S {mpc.dt!r}\n\n" + decl +
              f"extern int {p}_iterations;\n"
              f"\nvoid {p}_init(void);\nvoid {p}_reset(const double u0[{P}_N_OUT]);\n"
              f"int {p}_step(const double y[{P}_N_IN], double u[{P}_N_OUT]);\n"
              f"int {p}_step_ff(const double y[{P}_N_IN], const double ff[({P}_HORIZON + 1) * {P}_N_OUT], "
              f"double u[{P}_N_OUT]);\n"
              f"void {p}_init_f(void);\nvoid {p}_reset_f(const float u0[{P}_N_OUT]);\n"
              f"int {p}_step_f(const float y[{P}_N_IN], float u[{P}_N_OUT]);\n"
              f"void {p}_state(double x[{P}_N_STATES]);\nvoid {p}_state_f(float x[{P}_N_STATES]);\n\n#endif\n")
    src = [head, f'#include <math.h>\n#include "{p}.h"\n\n', defs, "\n"]
    for name, key in (("Ad", "Ad"), ("Bd", "Bd"), ("Cm", "C"), ("Mx", "Mx"), ("Md", "Md"), ("Fv0", "Fv0"),
                      ("Fs", "Fs"), ("iscale", "inv_scale"), ("G", "G"), ("Gv0", "Gv0"), ("umax", "u_max"),
                      ("dumax", "du"), ("Rr", "R")):
        src.append(c_array(name, a[key]))
    src.append(c_array("Ty", Ty))
    src.append(_MPC_BODY.format(p=p, n=a["n"], m=m, l=l, N=N, rows=a["rows"], nv=a["nv"], rate=a["rate"],
                                maxit=MAX_ITER, qp_core=QP_CORE_C))
    return header, "".join(src)
