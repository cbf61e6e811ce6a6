"""OSQP's C code generation for the MPC's QP, compiled with the machine's C compiler and timed
in a C loop (the embedded path of a real 10 kHz loop).

The scaled-input form of the workbench's condensed QP (``CondensedQP.qp_v``) is generated
with OSQP's ``codegen`` (embedded mode 1: vectors change, the factorization is fixed), with
the workbench's settings (``eps``, ``rho``, termination check every iteration, warm start).
A small C program reads the sequence of QP vectors of the closed-loop run (``q``, ``l``,
``u`` and the warm start of every sample with an active bound), and per sample updates the
vectors, warm starts, solves and records the wall time (``clock_gettime``), then writes the
solutions. The C loop runs OSQP only (the exact active-set step of the Python MPC is not
part of it): its first-move error is OSQP's own at this tolerance.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import scipy.sparse as sp

__all__ = ["codegen_benchmark"]

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "osqp.h"
#include "mpc_workspace.h"

static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }

int main(int argc, char **argv) {
    FILE *f = fopen(argv[1], "rb");
    int hdr[3];
    if (fread(hdr, sizeof(int), 3, f) != 3) return 1;
    int n = hdr[0], m = hdr[1], steps = hdr[2], repeats = atoi(argv[3]);
    size_t per = (size_t)(2 * n + 3 * m);
    double *data = malloc(sizeof(double) * per * steps);
    if (fread(data, sizeof(double), per * steps, f) != per * steps) return 2;
    fclose(f);
    double *times = malloc(sizeof(double) * steps), *xs = malloc(sizeof(double) * n * steps);
    OSQPInt *iters = malloc(sizeof(OSQPInt) * steps);
    for (int k = 0; k < steps; k++) times[k] = 1e30;
    for (int r = 0; r < repeats; r++) {
        for (int k = 0; k < steps; k++) {
            double *d = data + per * k;
            double t0 = now();
            osqp_update_data_vec(&mpc_solver, d, d + n, d + n + m);
            osqp_warm_start(&mpc_solver, d + n + 2 * m, d + 2 * n + 2 * m);
            osqp_solve(&mpc_solver);
            double t1 = now();
            if (t1 - t0 < times[k]) times[k] = t1 - t0;
            if (r == 0) {
                for (int i = 0; i < n; i++) xs[n * k + i] = mpc_solver.solution->x[i];
                iters[k] = mpc_solver.info->iter;
            }
        }
    }
    FILE *o = fopen(argv[2], "wb");
    fwrite(times, sizeof(double), steps, o);
    fwrite(xs, sizeof(double), (size_t)n * steps, o);
    for (int k = 0; k < steps; k++) { double it = (double)iters[k]; fwrite(&it, sizeof(double), 1, o); }
    fclose(o);
    return 0;
}
"""


def codegen_benchmark(K, steps, u_ref, repeats: int = 3, workdir: str | None = None, eps: float | None = None) -> dict:
    """Generate, compile and time OSQP's C code on the QPs of a closed-loop run.

    ``K`` is the benchmark's MPC (with feedforward), ``steps`` the per-sample problem data of
    its run and ``u_ref`` the exact reference's first moves. Returns a benchmark row (times over
    the samples with an active bound) or raises ``RuntimeError`` when no C compiler is found.
    ``eps`` (default the MPC's) is OSQP's tolerance in the generated code.
    """
    import osqp

    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise RuntimeError("no C compiler (gcc or cc) on PATH")
    cq = K.qp
    qp = cq.qp_v
    eps = K.targets.eps if eps is None else float(eps)
    opts = dict(eps_abs=eps, eps_rel=eps, rho=0.3, adaptive_rho=False, check_termination=1,
                polishing=False, verbose=False, warm_starting=True, max_iter=4000)
    s = osqp.OSQP()
    nc = qp.n_constraints
    s.setup(sp.csc_matrix(np.triu(qp.P)), qp.q, sp.csc_matrix(qp.A), -np.ones(nc), np.ones(nc), **opts)
    work = Path(workdir or tempfile.mkdtemp(prefix="mpc_codegen_"))
    src = work / "osqp_mpc"
    s.codegen(str(src), parameters="vectors", prefix="mpc_", force_rewrite=True, compile=False)
    (src / "driver.c").write_text(DRIVER)
    sources = sorted(str(p) for p in (src / "src").glob("*.c")) + [str(src / "mpc_workspace.c"), str(src / "driver.c")]
    exe = work / "mpc_loop"
    subprocess.run([cc, "-O3", "-march=native", "-o", str(exe), *sources, f"-I{src / 'inc' / 'public'}",
                    f"-I{src / 'inc' / 'private'}", f"-I{src}", "-lm"], check=True, capture_output=True)
    # the QP vectors of the run's samples with an active bound, warm start: the shifted exact solution
    inf = float(s.constant("OSQP_INFTY"))
    act = [i for i, st in enumerate(steps) if not (np.all(st["l"] <= 1e-12) and np.all(st["u"] >= -1e-12))]
    from workbench.controllers.mpc_qp import DAQPSolver

    ref = DAQPSolver(cq.qp)
    rows, prev = [], None
    for i in act:
        st = steps[i]
        f = cq.offset_v(st["z0"])
        warm = None if prev is None or prev[0] != i - 1 else cq.shift(prev[1])
        q, lv, uv, xw = cq.to_v(f, st["l"], st["u"], warm if warm is not None else np.zeros(cq.n_variables))
        rows.append(np.concatenate([q, np.maximum(lv, -inf), np.minimum(uv, inf), xw, np.zeros(nc)]))
        prev = (i, ref.solve(st["l"], st["u"]))
    n = qp.n_variables
    data = work / "vectors.bin"
    with open(data, "wb") as fh:
        fh.write(struct.pack("3i", n, nc, len(rows)))
        fh.write(np.asarray(rows, float).tobytes())
    out = work / "out.bin"
    subprocess.run([str(exe), str(data), str(out), str(int(repeats))], check=True, capture_output=True)
    raw = np.fromfile(out, dtype=float)
    times = raw[:len(rows)]
    xs = raw[len(rows):len(rows) + n * len(rows)].reshape(len(rows), n)
    iters = raw[len(rows) + n * len(rows):]
    m = K.n_outputs
    errs = []
    for j, i in enumerate(act):
        st = steps[i]
        x_c = cq.from_v(cq.offset_v(st["z0"]), xs[j])
        u0 = cq.first_move(x_c, st["z0"]) - st["dc"]
        errs.append(float(np.max(np.abs(u0 - u_ref[i]) / (2 * K.u_max[:m]))))
    t = times * 1e6
    return {"tool": "osqp-codegen", "horizon": int(K.targets.horizon), "median_us": float(np.median(t)),
            "p99_us": float(np.percentile(t, 99)), "max_us": float(t.max()), "first_move_error": float(max(errs)),
            "n_steps": len(rows), "scope": "C loop, OSQP only, samples with an active bound",
            "iterations_median": float(np.median(iters)), "compiler": Path(cc).name, "eps": eps}
