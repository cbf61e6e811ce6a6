"""MPC benchmark: the workbench's modal MPC against do-mpc, OSQP on the plain sparse
formulation and the exact reference (DAQP), on the same problems, on this machine.

One closed-loop run per horizon (10 and 20): the shipped design ``workbench.designs.mpc_modal``
on the model fitted to the default experiment (``--model paper``: the paper's model), closed
on the simulated stage over the aggressive scan (:func:`workbench.controllers.saturation.
aggressive_setpoint`: the feedforward reaches the force bound, so the bounds are active in
the acceleration phases). The workbench's per-step wall time is that of ``ModalMPC.step`` in
the run (observer, QP vectors, the QP: by default the native dual active-set solver, the C
export's, through ctypes; Python call included); ``workbench-osqp`` is the same run with OSQP
and the exact active-set step. Every
other tool replays the same sequence of problems (state estimate, disturbance estimate and
bounds of every sample) and is timed per step the same way (bound vectors, solve, first move):

- ``osqp-sparse``: OSQP on the textbook sparse formulation (states and inputs as variables,
  dynamics as equalities, the same scaled units as do-mpc) at the workbench's tolerance,
  warm started from the shifted previous solution; ``osqp-sparse-polished``: the same at
  ``eps = 1e-5`` with OSQP's polishing (its accurate setting);
- ``do-mpc``: the same linear model, cost and bounds (time-varying parameters) in do-mpc
  (CasADi + IPOPT, default tolerance), warm started by do-mpc;
- ``daqp``: the exact reference (dual active set) on the workbench's condensed QP;
- ``c-mpc``: the MPC exported to C (:mod:`workbench.export`, its own dual active-set QP), timed
  in a C loop over every step of the same run (:mod:`bench.export_c`; the exported baseline and
  pole placement are timed there too, on a recorded scan);
- ``osqp-codegen``: OSQP's generated C code for the workbench's QP, compiled with the
  machine's C compiler and timed in a C loop over the samples with an active bound (OSQP
  only, at ``eps = 1e-4`` and at the workbench's tolerance; :mod:`bench.mpc_codegen`).

``first_move_error`` is ``max_k max_j |u_j - u_ref,j| / (2 u_max,j)`` over the run (the
reference's first move ``u_ref``). The scan table (horizon 20): MSD, MA, saturated fraction,
bounds and stability of the MPC and of pole placement with clipping and with the
observer-based anti-windup, on the same scan and bounds.
"""

from __future__ import annotations

import platform
import subprocess
import time
import warnings

import numpy as np

from workbench.controllers.mpc_qp import DAQPSolver, OSQPSolver, SparseQP, have_daqp
from workbench.controllers.pole_placement import pole_placement
from workbench.controllers.saturation import BoundedController, aggressive_setpoint, saturated_scans
from workbench.designs import mpc_modal
from workbench.servo import feedforward
from workbench.stage import Stage

__all__ = ["PP_TARGETS", "mpc_benchmark", "render_mpc_markdown"]

FS = 1e4

#: Runs of every C loop (cheap: a step's time is its fastest, which removes the preemptions of a shared machine).
C_REPEATS = 20

#: The baseline at its edge on the stage (docs/controller.md).
BASELINE_HZ = 88.125

#: The pole-placement pattern tuned on the stage (crossovers >= 205 Hz on x, y, z, ||S||inf <= 6 dB).
PP_TARGETS = dict(bandwidth_hz=182.5, rigid_damping=0.867, integral_ratio=9.55, delay_pole_hz=3905.0,
                  observer_ratio=3.644, observer_rigid_damping=0.910, flexible_damping=0.272, observer_damping=0.299,
                  axis_bandwidth_scale=(1.0, 1.0, 1.0, 1.052, 0.583, 1.100))


def _model(kind: str):
    if kind == "paper":
        from workbench.models import paper_model

        return paper_model()
    from workbench.experiment import run_experiment
    from workbench.fit import fit_dataset

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_dataset(run_experiment(rng=0)).result.model


def _closed_loop(mpc, model, sp):
    """The MPC on the stage over ``sp``: per step the problem data and the MPC's first move and time."""
    r1 = feedforward(model, sp, 1)
    r2 = np.zeros((sp.n_samples, 6))
    r2[:, 1] = sp.p
    K = mpc.with_feedforward(r1)
    sim = Stage().simulator(FS, 1, 0)
    s, uc = K.reset(1), np.zeros((1, 6))
    steps = []
    for k in range(sp.n_samples):
        y = sim.output()
        sim.step(uc + r1[k])
        e = y - r2[k]
        z0, dc, l, u = K.problem(s, e[0], 0)
        b = K.bounds(0, s.k, dc)
        s, uc = K.step(s, e)
        steps.append(dict(z0=z0, dc=dc, l=l, u=u, bounds=b, u_mpc=uc[0].copy(), e=e[0].copy()))
    return K, s, steps


def _stats(times_s, errors) -> dict:
    t = np.asarray(times_s) * 1e6
    return {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99)), "max_us": float(t.max()),
            "first_move_error": float(np.max(errors)) if len(errors) else None, "n_steps": int(t.size)}


def _scaled_problem(K, steps):
    """The prediction in scaled units: ``z = Dz zt``, ``v = Du vt``, cost divided by ``Js``."""
    d = K.design
    n, m = d.n_states, d.n_inputs
    Z = np.array([s["z0"] for s in steps])
    Dz = np.maximum(np.abs(Z).max(axis=0), 1e-300)
    Du = d.u_scale
    Dz[n:] = Du                       # the applied input is an input
    Dzi = 1.0 / Dz
    A = d.A * Dzi[:, None] * Dz[None, :]
    B = d.B * Dzi[:, None] * Du[None, :]
    Q = d.Q * Dz[:, None] * Dz[None, :]
    R = d.R * Du[:, None] * Du[None, :]
    S = d.S * Dz[:, None] * Du[None, :]
    P = d.P * Dz[:, None] * Dz[None, :]
    Js = float(max(np.abs(np.diag(Q)).max(), np.abs(np.diag(R)).max(), np.abs(np.diag(P)).max()))
    return dict(A=A, B=B, Q=Q / Js, R=R / Js, S=S / Js, P=P / Js, Dz=Dz, Du=Du, n=n, m=m)


def _errors(u, u_ref, u_max):
    return float(np.max(np.abs(np.asarray(u) - u_ref) / (2 * u_max)))


def _run_reference(K, steps):
    ref = DAQPSolver(K.qp.qp)
    times, moves = [], []
    for s in steps:
        t0 = time.perf_counter()
        b = s["bounds"]
        ys = K.y_max[K._soft]
        l, u = K.qp.vectors(s["z0"], b, -ys, ys)
        x = ref.solve(l, u, z0=s["z0"])
        u0 = K.qp.first_move(x, s["z0"]) - s["dc"]
        times.append(time.perf_counter() - t0)
        moves.append(u0)
    return times, np.array(moves)


def _run_osqp_sparse(K, steps, sc, eps, polish):
    sq = SparseQP(sc["A"], sc["B"], sc["Q"], sc["R"], sc["S"], sc["P"], K.targets.horizon,
                  rate=bool(np.any(np.isfinite(K.du_max))))
    solver = OSQPSolver(sq.qp, eps=eps, polish=polish)
    Du = sc["Du"]
    times, moves, warm = [], [], None
    for s in steps:
        t0 = time.perf_counter()
        zt = s["z0"] / sc["Dz"]
        b = s["bounds"]
        bt = type(b)(b.v_lo / Du, b.v_hi / Du, b.dv_lo / Du, b.dv_hi / Du)
        l, u = sq.vectors(zt, bt)
        x = solver.solve(l, u, warm=warm, q=sq.linear_term(zt))
        warm = sq.shift(x)
        u0 = sq.first_move(x, zt) * Du - s["dc"]
        times.append(time.perf_counter() - t0)
        moves.append(u0)
    return times, np.array(moves)


def _run_do_mpc(K, steps, sc):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import casadi as ca
        import do_mpc
    N, n, m = K.targets.horizon, sc["n"], sc["m"]
    nz = n + m
    model = do_mpc.model.Model("discrete")
    z = model.set_variable("_x", "z", shape=(nz, 1))
    v = model.set_variable("_u", "v", shape=(m, 1))
    names = ("lo", "hi", "dlo", "dhi")
    tv = {k: model.set_variable("_tvp", k, shape=(m, 1)) for k in names}
    model.set_rhs("z", ca.DM(sc["A"]) @ z + ca.DM(sc["B"]) @ v)
    model.setup()
    mpc = do_mpc.controller.MPC(model)
    mpc.settings.n_horizon = N
    mpc.settings.t_step = K.dt
    mpc.settings.n_robust = 0
    mpc.settings.store_full_solution = False
    mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": 0}
    Q, R, S, P = (ca.DM(sc[k]) for k in ("Q", "R", "S", "P"))
    lterm = z.T @ Q @ z + 2 * z.T @ S @ v + v.T @ R @ v
    mterm = z.T @ P @ z
    mpc.set_objective(lterm=lterm, mterm=mterm)
    mpc.set_rterm(v=0.0)
    mpc.set_nl_cons("v_hi", v - tv["hi"], ub=0.0)
    mpc.set_nl_cons("v_lo", tv["lo"] - v, ub=0.0)
    if np.any(np.isfinite(K.du_max)):
        w = z[n:]
        mpc.set_nl_cons("dv_hi", v - w - tv["dhi"], ub=0.0)
        mpc.set_nl_cons("dv_lo", tv["dlo"] - (v - w), ub=0.0)
    tpl = mpc.get_tvp_template()
    current = {"b": steps[0]["bounds"]}

    def tvp_fun(t_now):
        b = current["b"]
        Du = sc["Du"]
        for i in range(N + 1):
            j = min(i, N - 1)
            tpl["_tvp", i, "lo"] = b.v_lo[j] / Du
            tpl["_tvp", i, "hi"] = b.v_hi[j] / Du
            tpl["_tvp", i, "dlo"] = np.where(np.isfinite(b.dv_lo[j]), b.dv_lo[j] / Du, -1e20)
            tpl["_tvp", i, "dhi"] = np.where(np.isfinite(b.dv_hi[j]), b.dv_hi[j] / Du, 1e20)
        return tpl

    mpc.set_tvp_fun(tvp_fun)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mpc.setup()
    times, moves = [], []
    for i, s in enumerate(steps):
        zt = (s["z0"] / sc["Dz"]).reshape(-1, 1)
        current["b"] = s["bounds"]
        if i == 0:
            mpc.x0 = zt
            mpc.set_initial_guess()
        t0 = time.perf_counter()
        vt = np.asarray(mpc.make_step(zt)).reshape(-1)
        u0 = vt * sc["Du"] - s["dc"]
        times.append(time.perf_counter() - t0)
        moves.append(u0)
    return times, np.array(moves)


def _formulations(K, steps, u_ref, repeats: int = 1) -> list[dict]:
    """The condensed QP's formulations on the samples with an active bound, each OSQP-solved and
    warm started: the identity-Hessian form (dense constraint rows) and the scaled-input form
    (box and increment rows, dense Hessian), polished at ``eps = 1e-4``; the scaled-input form
    at the workbench's ``eps`` followed by the exact active-set step (what the MPC runs)."""
    from workbench.controllers.mpc_qp import CondensedOSQP

    cq = K.qp
    act = [i for i, s in enumerate(steps) if not (np.all(s["l"] <= 1e-12) and np.all(s["u"] >= -1e-12))]
    out = []
    cases = (("identity Hessian, polished", "c", dict(eps=1e-4, polish=True)),
             ("scaled inputs, polished", "v", dict(eps=1e-4, polish=True)),
             ("scaled inputs + exact active-set step", "a", dict(eps=K.targets.eps)))
    for label, form, opts in cases:
        best = None
        for rep in range(repeats):
            solver = (OSQPSolver(cq.qp, **opts) if form == "c" else OSQPSolver(cq.qp_v, **opts) if form == "v"
                      else CondensedOSQP(cq, **opts))
            times, errs, its, warm = [], [], [], None
            for i in act:
                s = steps[i]
                t0 = time.perf_counter()
                if form == "c":
                    x = solver.solve(s["l"], s["u"], warm=warm)
                elif form == "v":
                    f = cq.offset_v(s["z0"])
                    q, lv, uv, xw = cq.to_v(f, s["l"], s["u"], warm)
                    x = cq.from_v(f, solver.solve(lv, uv, warm=xw, q=q))
                else:
                    x = solver.solve(s["l"], s["u"], warm=warm, z0=s["z0"])
                u0 = cq.first_move(x, s["z0"]) - s["dc"]
                times.append(time.perf_counter() - t0)
                warm = cq.shift(x)
                its.append(solver.iterations)
                if u_ref is not None:
                    errs.append(_errors(u0, u_ref[i], K.u_max))
            best = np.array(times) if best is None else np.minimum(best, times)
            if rep == 0:
                err0, its0 = errs, its
        t = best * 1e6
        out.append({"formulation": label, "horizon": K.targets.horizon, "n_qp": len(act),
                    "median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99)),
                    "iterations_median": float(np.median(its0)),
                    "first_move_error": float(max(err0)) if err0 else None})
    return out


def _fastest(run, args: tuple, repeats: int):
    """``run(*args) -> (times, moves)`` repeated: per step the fastest time (the moves of the first
    run; every run solves the same problems)."""
    times, moves = run(*args)
    best = np.asarray(times, float)
    for _ in range(repeats - 1):
        t, _ = run(*args)
        best = np.minimum(best, np.asarray(t, float))
    return best, moves


def mpc_benchmark(*, model: str = "fitted", horizons=(10, 20), do_mpc_steps: int | None = None,
                  repeats: int = 3, codegen: bool = True, export: bool = True, progress=None) -> dict:
    """The MPC benchmark document (see the module docstring).

    Parameters
    ----------
    model : {"fitted", "paper"}
        Design model: fitted to the default experiment, or the paper's.
    horizons : sequence of int
    do_mpc_steps : int, optional
        Replay only the first ``do_mpc_steps`` samples in do-mpc (its error and times are over those).
    codegen : bool
        Also time OSQP's generated C code in a C loop (:mod:`bench.mpc_codegen`; needs a C compiler).
    export : bool
        Also time the exported C controllers in a C loop (:mod:`bench.export_c`: the MPC on the
        same run, the baseline and pole placement on a recorded scan; needs a C compiler).
    repeats : int
        Every run (the closed loop and each replay) is repeated; a step's time is its fastest
        (the machine is shared: this removes the preemptions by other processes, not the
        solver's own variation, which is the same in every repeat).
    """
    say = progress or (lambda text: None)
    say("design model")
    M = _model(model)
    rows, scan, extra = [], {}, {}
    for N in horizons:
        mpc = mpc_modal.design(M, horizon=int(N))
        sp = aggressive_setpoint(M, FS, mpc.u_max)
        say(f"horizon {N}: workbench closed loop")
        K, state, steps = _closed_loop(mpc, M, sp)
        wb_times = np.asarray(state.times, float)
        for _ in range(repeats - 1):
            wb_times = np.minimum(wb_times, np.asarray(_closed_loop(mpc, M, sp)[1].times, float))
        u_mpc = np.array([s["u_mpc"] for s in steps])
        ref_times, u_ref = (None, None)
        if have_daqp():
            say(f"horizon {N}: daqp")
            ref_times, u_ref = _fastest(_run_reference, (K, steps), repeats)
        err = [_errors(u_mpc[i], u_ref[i], K.u_max) for i in range(len(steps))] if u_ref is not None else []
        row = {"tool": "workbench", "horizon": int(N), **_stats(wb_times, err)}
        qp = wb_times[np.array([not (np.all(s["l"] <= 1e-12) and np.all(s["u"] >= -1e-12))
                                for s in steps])] if steps[0]["l"] is not None else np.zeros(0)
        row.update(qp_steps=int(state.qp_solved), uncertified=int(state.uncertified),
                   median_qp_us=float(np.median(qp) * 1e6) if qp.size else None,
                   p99_qp_us=float(np.percentile(qp, 99) * 1e6) if qp.size else None,
                   osqp_iterations_median=float(np.median(state.iterations)) if state.iterations else None)
        row["solver"] = K.solver
        rows.append(row)
        if K.solver != "osqp":
            say(f"horizon {N}: workbench closed loop, OSQP + exact active-set step")
            mo = mpc.with_solver("osqp")
            _, so, steps_o = _closed_loop(mo, M, sp)
            t_o = np.asarray(so.times, float)
            for _ in range(repeats - 1):
                t_o = np.minimum(t_o, np.asarray(_closed_loop(mo, M, sp)[1].times, float))
            e_o = ([_errors(s_["u_mpc"], u_ref[i], K.u_max) for i, s_ in enumerate(steps_o)]
                   if u_ref is not None and len(steps_o) == len(steps) else [])
            rows.append({"tool": "workbench-osqp", "horizon": int(N), "solver": "osqp", **_stats(t_o, e_o)})
        if u_ref is not None:
            rows.append({"tool": "daqp", "horizon": int(N), **_stats(ref_times, [0.0])})
        if u_ref is not None and export:
            from workbench.export.build import find_compiler

            from .export_c import c_mpc_row

            if find_compiler() is None:
                extra[f"c-mpc h{N}"] = "skipped: no C compiler"
            else:
                say(f"horizon {N}: exported C MPC")
                rows.append(c_mpc_row(K, steps, u_ref, repeats=max(repeats, C_REPEATS)))
        if u_ref is not None and codegen:
            from .mpc_codegen import codegen_benchmark

            for eps in (1e-4, K.targets.eps):
                say(f"horizon {N}: OSQP C code generation (eps {eps:g})")
                try:
                    row = codegen_benchmark(K, steps, u_ref, repeats=repeats, eps=eps)
                except (RuntimeError, OSError, subprocess.CalledProcessError) as exc:
                    extra[f"osqp-codegen h{N}"] = f"skipped: {exc}"
                    break
                row["tool"] = "osqp-codegen" if eps == 1e-4 else f"osqp-codegen-eps{eps:g}"
                rows.append(row)
        sc = _scaled_problem(K, steps)
        for tool, eps, polish in (("osqp-sparse", K.targets.eps, False), ("osqp-sparse-polished", 1e-5, True)):
            say(f"horizon {N}: {tool}")
            t, u = _fastest(_run_osqp_sparse, (K, steps, sc, eps, polish), repeats)
            e = [_errors(u[i], u_ref[i], K.u_max) for i in range(len(steps))] if u_ref is not None else []
            rows.append({"tool": tool, "horizon": int(N), "eps": eps, **_stats(t, e)})
        try:
            say(f"horizon {N}: do-mpc")
            sub = steps if do_mpc_steps is None else steps[:do_mpc_steps]
            t, u = _fastest(_run_do_mpc, (K, sub, sc), repeats)
            e = [_errors(u[i], u_ref[i], K.u_max) for i in range(len(sub))] if u_ref is not None else []
            rows.append({"tool": "do-mpc", "horizon": int(N), **_stats(t, e)})
        except ImportError as exc:  # the bench extra is not installed
            extra[f"do-mpc h{N}"] = f"skipped: {exc}"
        if int(N) == 20 or N == horizons[-1]:
            say(f"horizon {N}: formulations")
            extra["formulations"] = _formulations(K, steps, u_ref, repeats)
            say(f"horizon {N}: bounded scans")
            pp = pole_placement(M, FS, **PP_TARGETS)
            um, dm = mpc.u_max, mpc.du_max
            res = saturated_scans(Stage(), {
                "mpc": mpc, "pole_placement_clipped": BoundedController(pp, um, dm),
                "pole_placement_antiwindup": BoundedController(pp, um, dm, antiwindup=True)},
                M, u_max=um, du_max=dm, setpoint=sp)
            scan = {k: r.to_dict() for k, r in res.items()}
            extra["scan_horizon"] = int(N)
            if export:
                from workbench.designs.baseline import design as baseline_design
                from workbench.export.build import find_compiler
                from workbench.servo import scan_setpoint

                from .export_c import c_linear_rows

                if find_compiler() is not None:
                    say("exported linear controllers in C")
                    extra["c_linear"] = c_linear_rows({"baseline": baseline_design(M, bandwidth_hz=BASELINE_HZ),
                                                       "pole_placement": pp}, M, scan_setpoint(FS),
                                                      repeats=max(repeats, C_REPEATS))
    by = {(r["tool"], r["horizon"]): r for r in rows}
    ratios = {}
    for N in horizons:
        w = by.get(("workbench", int(N)))
        for tool in ("osqp-sparse", "osqp-sparse-polished", "do-mpc", "daqp"):
            o = by.get((tool, int(N)))
            if w and o:
                ratios[f"{tool}/workbench h{N}"] = {k: o[k] / w[k] for k in ("median_us", "p99_us", "max_us")}
    return {"rows": rows, "scan": scan, "ratios": ratios,
            "setup": {"model": model, "fs": FS, "repeats": int(repeats), "u_max": float(mpc.u_max[0]),
                      "du_max_per_s": float(mpc.du_max[0]), "scan_limits": sp.limits, "n_samples": sp.n_samples,
                      "machine": platform.processor() or platform.machine(), "python": platform.python_version(),
                      **extra}}


def _f(x, fmt="{:.0f}"):
    return "-" if x is None else fmt.format(x)


def _us(x):
    return _f(x, "{:.1f}" if x is not None and x < 100 else "{:.0f}")


def render_mpc_markdown(doc: dict) -> str:
    """The MPC section of ``docs/benchmarks.md``: the step-time table and the scan table."""
    lines = ["## MPC: step time and first move, bounded scan", "",
             f"Closed-loop aggressive scan on the simulated stage ({doc['setup']['n_samples']} samples at "
             f"{doc['setup']['fs']:g} Hz, force bound {doc['setup']['u_max']:.3g}, slew bound "
             f"{doc['setup']['du_max_per_s']:.3g}/s, design model: {doc['setup']['model']}). Times per step, "
             f"Python call included, each the fastest of {doc['setup'].get('repeats', 1)} identical runs (the "
             "machine is shared); the first move's error is relative to the input range, against the exact "
             "reference (DAQP).", "",
             "| tool | horizon | median [us] | p99 [us] | max [us] | first move error |",
             "|---|---|---|---|---|---|"]
    for r in doc["rows"]:
        fm = r.get("first_move_error")
        lines.append(f"| {r['tool']} | {r['horizon']} | {_us(r['median_us'])} | {_us(r['p99_us'])} | "
                     f"{_us(r['max_us'])} | {_f(fm, '{:.1e}')} |")
    c = [r for r in doc["rows"] if r["tool"] == "c-mpc"]
    if c:
        lines += ["", "c-mpc rows: the exported MPC (`workbench export --c`, its dense dual active-set QP) in a C loop "
                  f"({c[0].get('compiler_flags', '')}), every step of the same run: " + "; ".join(
                      f"horizon {r['horizon']}: {r['qp_steps']} QP steps, median {_f(r.get('median_qp_us'), '{:.1f}')} "
                      f"us, p99 {_f(r.get('p99_qp_us'), '{:.1f}')} us, max {_f(r.get('max_qp_us'), '{:.1f}')} us, "
                      f"{r['fallbacks']} fallbacks" for r in c) + "."]
    lin = doc.get("setup", {}).get("c_linear")
    if lin:
        lines += ["", "Exported linear controllers (`workbench export --c`) in a C loop over a recorded full scan "
                  "(output error: double against the Python controller, float against the double; relative to the "
                  "largest input's range):", "",
                  "| controller | states | median [us] | p99 [us] | max [us] | output error |",
                  "|---|---|---|---|---|---|"]
        for r in lin:
            lines.append(f"| {r['tool']} | {r['n_states']} | {r['median_us']:.2f} | {r['p99_us']:.2f} | "
                         f"{r['max_us']:.2f} | {r['output_error']:.1e} |")
    if any(r["tool"].startswith("osqp-codegen") for r in doc["rows"]):
        lines += ["", "osqp-codegen rows: OSQP's generated C code in a C loop, over the samples with an active bound "
                  "only (OSQP alone, no exact active-set step; its first-move error is OSQP's at that tolerance)."]
    w = [r for r in doc["rows"] if r["tool"] == "workbench"]
    if w:
        lines += ["", "Workbench, steps with an active bound only (OSQP + the exact active-set step): " + "; ".join(
            f"horizon {r['horizon']}: {r['qp_steps']} of {r['n_steps']} steps, median {_f(r['median_qp_us'])} us, "
            f"p99 {_f(r['p99_qp_us'])} us, {r['uncertified']} uncertified" for r in w) + "."]
    forms = doc.get("setup", {}).get("formulations")
    if forms:
        lines += ["", "The condensed QP's formulations (OSQP, warm started), on the samples with an active bound:", "",
                  "| formulation | horizon | QPs | median [us] | p99 [us] | OSQP iterations | first move error |",
                  "|---|---|---|---|---|---|---|"]
        for f in forms:
            lines.append(f"| {f['formulation']} | {f['horizon']} | {f['n_qp']} | {_f(f['median_us'])} | "
                         f"{_f(f['p99_us'])} | {f['iterations_median']:.0f} | {_f(f['first_move_error'], '{:.1e}')} |")
    if doc.get("scan"):
        lines += ["", "| controller | MSD | MA | saturated fraction | within bounds | stable |",
                  "|---|---|---|---|---|---|"]
        for k, s in doc["scan"].items():
            lines.append(f"| {k} | {s['msd']:.3g} | {s['ma']:.3g} | {s['saturated_fraction']:.2f} | "
                         f"{s.get('within_bounds', '-')} | {s['stable']} |")
    return "\n".join(lines) + "\n"
