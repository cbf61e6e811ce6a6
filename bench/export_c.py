"""The exported C controllers timed in a C loop (:mod:`workbench.export`), beside the Python rows.

Every controller is exported with ``workbench.export.export_c``, compiled by the machine's C
compiler (``-O3 -march=native``, like the OSQP code generation row; the exported files also
compile with ``-std=c99 -Wall -Wextra -Werror -pedantic``) into the harness of
:func:`workbench.export.build.run_exported`, and fed a recorded closed-loop sequence: per step
``clock_gettime`` around the call, each sequence run ``repeats`` times, a step's time its
fastest. Rows:

- ``c-mpc`` (per horizon): the MPC benchmark's own closed-loop run (its inputs ``y - r`` and
  feedforward windows), every step (observer, bound vectors, LQR skip path, the dual active-set
  QP when a bound is active, the state update); ``first_move_error`` against the exact
  reference (DAQP) at every step, relative to the input range ``2 u_max``;
- ``c-baseline``, ``c-pole_placement`` (and their float variants): the full scan
  (:func:`workbench.servo.scan_setpoint`) of each controller closed on the stage in Python,
  the recorded servo error replayed; ``output_error`` is the double C output against the
  Python controller's, relative to the largest input's range.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from workbench.export import export_c
from workbench.export.build import record_scan, run_exported

__all__ = ["OPTIMIZE", "c_mpc_row", "c_linear_rows"]

OPTIMIZE = ("-O3", "-march=native")


def _stats(t_s: np.ndarray) -> dict:
    t = np.asarray(t_s) * 1e6
    return {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99)), "max_us": float(t.max()),
            "n_steps": int(t.size)}


def c_mpc_row(K, steps, u_ref, *, repeats: int = 3) -> dict:
    """The exported MPC on the benchmark's run: ``K`` the MPC with its feedforward, ``steps`` the
    per-sample records of :func:`bench.mpc._closed_loop` (``e`` among them), ``u_ref`` the exact
    reference's first moves."""
    N = K.targets.horizon
    r1 = K.feedforward[0]
    pad = np.concatenate([r1, np.repeat(r1[-1:], N + 1, axis=0)])
    n = len(steps)
    ff = np.stack([pad[k:k + N + 1] for k in range(n)])
    e = np.array([s["e"] for s in steps])
    d = Path(tempfile.mkdtemp(prefix="bench_c_mpc_"))
    export_c(K, d, prefix="mpc")
    run = run_exported(d, "mpc", e, ff=ff, repeats=repeats, optimize=OPTIMIZE)
    err = np.abs(run.u - u_ref) / (2 * K.u_max)
    qp = run.flags != 0
    row = {"tool": "c-mpc", "horizon": int(N), **_stats(run.times), "first_move_error": float(err.max()),
           "qp_steps": int(qp.sum()), "fallbacks": int(np.sum(run.flags < 0)),
           "scope": "C loop, whole step (observer, bounds, skip path, dual active-set QP)",
           "compiler_flags": " ".join(OPTIMIZE)}
    if qp.any():
        q = run.times[qp] * 1e6
        row.update(median_qp_us=float(np.median(q)), p99_qp_us=float(np.percentile(q, 99)), max_qp_us=float(q.max()))
    return row


def c_linear_rows(controllers: dict, model, setpoint, *, repeats: int = 3) -> list[dict]:
    """``controllers`` ``{name: LinearController}`` exported, timed and checked on the recorded scan."""
    from workbench.baseline import rigid_gain

    rows = []
    meta = {"rigid_gain": np.asarray(rigid_gain(model)).tolist()}
    for name, K in controllers.items():
        rec = record_scan(K, model, setpoint)
        d = Path(tempfile.mkdtemp(prefix=f"bench_c_{name}_"))
        export_c(K, d, prefix="k", metadata=meta)
        run = run_exported(d, "k", rec.e, repeats=repeats, optimize=OPTIMIZE)
        rng = float((rec.u.max(axis=0) - rec.u.min(axis=0)).max())
        rows.append({"tool": f"c-{name}", "n_states": int(K.n_states), **_stats(run.times),
                     "output_error": float(np.abs(run.u - rec.u).max() / rng), "compiler_flags": " ".join(OPTIMIZE)})
        rows.append({"tool": f"c-{name}-float", "n_states": int(K.n_states), **_stats(run.times_float),
                     "output_error": float(np.abs(run.u_float - run.u).max() / rng),
                     "compiler_flags": " ".join(OPTIMIZE), "reference": "the double variant"})
    return rows
