"""The exported C controllers, compiled with the system compiler and run on recorded closed loops.

Every controller is designed once per module on the paper's model; its closed loop on the
simulated stage is recorded once (what it read and wrote); the exported C code is compiled
with ``-std=c99 -Wall -Wextra -Werror -pedantic`` and fed the recorded inputs. References:
the Python controllers (``LinearController.step``, ``ModalMPC.step`` with OSQP and the exact
active-set step), and for the baseline an extended-precision (``np.longdouble``) run of its
own matrices.
"""

from __future__ import annotations

import dataclasses
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from bench.mpc import PP_TARGETS
from workbench.analysis import loop_metrics
from workbench.cli import main
from workbench.controllers import baseline_controller, pole_placement, rigid_gain
from workbench.controllers.files import save_controller
from workbench.controllers.saturation import aggressive_setpoint
from workbench.designs import mpc_modal
from workbench.errors import ConfigError
from workbench.export import deployment_realization, export_c
from workbench.export.build import find_compiler, record_scan, run_exported
from workbench.models import LinearController, paper_model
from workbench.servo import scan_setpoint
from workbench.stage import Stage

FS = 1e4
ROOT = Path(__file__).resolve().parents[1]
needs_cc = pytest.mark.skipif(find_compiler() is None, reason="no C compiler ($CC, cc or gcc) on PATH")


@pytest.fixture(scope="module")
def pm():
    return paper_model()


@pytest.fixture(scope="module")
def linear(pm, tmp_path_factory):
    """Baseline and pole placement: controller, recorded full scan, C run of the export."""
    out = {}
    sp = scan_setpoint(FS)
    meta = {"rigid_gain": rigid_gain(pm).tolist()}
    delayed = dataclasses.replace(pm, input_delay=np.full(6, 1.5e-4))    # 1.5 samples: past inputs as states
    designs = {"baseline": (baseline_controller(pm, FS), pm),
               "pole_placement": (pole_placement(pm, FS, **PP_TARGETS), pm),
               "pole_placement_delayed": (pole_placement(delayed, FS, **PP_TARGETS), delayed)}
    for name, (K, model) in designs.items():
        rec = record_scan(K, model, sp)
        d = tmp_path_factory.mktemp(name)
        export_c(K, d, prefix=name, metadata=meta)
        run = run_exported(d, name, rec.e) if find_compiler() else None
        out[name] = (K, rec, run)
    return out


def _range(u):
    return float((u.max(axis=0) - u.min(axis=0)).max())


def _longdouble(K: LinearController, e: np.ndarray) -> np.ndarray:
    L = np.longdouble
    A, B, C, D = (M.astype(L) for M in (K.Ak, K.Bk, K.Ck, K.Dk))
    x, out = np.zeros(K.n_states, L), []
    for ek in e.astype(L):
        out.append(C @ x + D @ ek)
        x = A @ x + B @ ek
    return np.array(out)


@needs_cc
@pytest.mark.parametrize("name", ["pole_placement", "pole_placement_delayed"])
def test_exported_pole_placement_equals_the_python_controller(linear, name):
    K, rec, run = linear[name]
    assert rec.e.shape == (2818, 6) and np.abs(rec.u).max() > 0
    assert np.abs(run.u - rec.u).max() <= 1e-12 * _range(rec.u)    # measured: 1.6e-14, 1.4e-14
    assert not run.flags.any()                      # no saturation configured
    r = deployment_realization(K, rigid_gain=rigid_gain(paper_model()))
    x = rec.x @ r.T.T                               # the Python states in the exported coordinates
    assert (np.abs(run.x - x).max(axis=0) / np.ptp(x, axis=0)).max() <= 1e-12     # measured: 1.9e-14
    depth = 1 if name == "pole_placement" else 3    # the applied input, then the past inputs of the delay
    assert r.n_s == 6 * depth and sum(kind == "s" for kind, _ in r.shift_source) == 6 * (depth - 1)


@needs_cc
def test_exported_baseline_is_closer_to_the_exact_output_than_the_python_double(linear):
    K, rec, run = linear["baseline"]
    exact = _longdouble(K, rec.e)
    rng = _range(rec.u)
    err_c = float(np.abs(run.u - exact).max()) / rng
    err_py = float(np.abs(rec.u - exact).max()) / rng
    assert err_c <= 1e-11 and err_c <= err_py        # measured: 6.8e-12 and 2.7e-11
    assert np.abs(run.u - rec.u).max() <= 1e-10 * rng


def _roundoff_bound(K: LinearController, e: np.ndarray) -> float:
    """A first-order bound of the double round-off in the outputs of ``K`` run on ``e``: every
    update ``A x + B e`` (and output) rounded by at most ``(n + l) eps`` of ``|A||x| + |B||e|``
    per entry, each rounding propagated to the outputs by ``sum_k |C A^k|``."""
    A, B, C, D = K.Ak, K.Bk, K.Ck, K.Dk
    n, l = A.shape[0], e.shape[1]
    g = (n + l) * np.finfo(float).eps
    x, X = np.zeros(n), np.empty((e.shape[0], n))
    for k, ek in enumerate(e):
        X[k] = x
        x = A @ x + B @ ek
    local = ((np.abs(X) @ np.abs(A).T + np.abs(e) @ np.abs(B).T) * g).max(axis=0)
    S, P = np.zeros_like(C), np.eye(n)
    for _ in range(e.shape[0]):
        S += np.abs(C @ P)
        P = A @ P
    out = ((np.abs(X) @ np.abs(C).T + np.abs(e) @ np.abs(D).T) * g).max()
    return float((S @ local).max() + out)


@needs_cc
def test_exported_baseline_equals_its_realization_in_python_and_the_realization_equals_the_design(linear, pm):
    """The C step against the Python step of the same (exported) realization at 1e-12; that
    realization against the designed controller: the same transfer function (a similarity), and
    on the scan outputs within the round-off bound of the two double realizations."""
    K, rec, run = linear["baseline"]
    Kr = deployment_realization(K, rigid_gain=rigid_gain(pm)).to_controller()
    x, ur = Kr.reset(1), []
    for ek in rec.e:
        x, uk = Kr.step(x, ek[None])
        ur.append(uk[0])
    ur = np.array(ur)
    rng = _range(rec.u)
    assert np.abs(run.u - ur).max() <= 1e-12 * rng                     # measured: 1.2e-15
    f = np.geomspace(1.0, 4000.0, 200)
    H, Hr = K.frequency_response(f), Kr.frequency_response(f)
    rel = np.abs(Hr - H).max(axis=(1, 2)) / np.abs(H).max(axis=(1, 2))
    # the evaluation of (zI - A)^-1 near the integrator (z = 1) loses digits as 1/f: measured 3.5e-9 at 1 Hz
    # (the Schur-form evaluation; 1.8e-9 by dense solves), 1.4e-10 at 10 Hz, 1.2e-11 at 100 Hz; both
    # realizations are as far from the design's own polynomials
    assert np.all(rel <= 6e-9 / f) and rel[f >= 10].max() <= 4e-10
    bound = _roundoff_bound(K, rec.e) + _roundoff_bound(Kr, rec.e)     # 4.5e-8 + 1.5e-12 of the range
    err = np.abs(ur - rec.u).max()
    assert err <= bound and _roundoff_bound(Kr, rec.e) <= 1e-11 * rng   # measured: 2.7e-11 of the range


@needs_cc
@pytest.mark.parametrize("name", ["baseline", "pole_placement", "pole_placement_delayed"])
def test_float_variant_follows_the_double_one_and_is_stable(linear, name):
    K, rec, run = linear[name]
    assert np.abs(run.u_float - run.u).max() <= 1e-4 * _range(run.u)          # measured: 1.1e-6 .. 3.2e-6
    state_err = np.abs(run.x_float - run.x).max(axis=0) / np.ptp(run.x, axis=0)
    assert state_err.max() <= 1e-4                                             # measured: <= 3.0e-6 per state
    r = deployment_realization(K)
    Kf = r.to_controller(np.float32)        # the coefficients the float variant runs
    assert np.abs(np.linalg.eigvals(Kf.Ak)).max() <= 1.0 + 1e-12
    assert loop_metrics(Stage(), Kf, FS).stable


def test_dense_float_realization_of_the_baseline_is_not_safe(pm):
    """Why the export does not run Ak .. Dk as they are: rounded to float, the baseline's dense
    realization has a pole outside the unit circle; its block-diagonal form keeps them."""
    K = baseline_controller(pm, FS)
    dense = np.abs(np.linalg.eigvals(K.Ak.astype(np.float32).astype(float))).max()
    blocks = np.abs(np.linalg.eigvals(deployment_realization(K).to_controller(np.float32).Ak)).max()
    assert dense > 1.0001 and blocks <= 1.0 + 1e-12


def test_realization_structure(pm):
    K = pole_placement(pm, FS, **PP_TARGETS)
    r = deployment_realization(K, rigid_gain=rigid_gain(pm))
    assert r.n_s == 6 and all(kind == "u" for kind, _ in r.shift_source)   # the applied inputs
    assert max(k for _, k in r.blocks) <= 2 and sum(r.integrator) == 6
    f = np.geomspace(1.0, 4000.0, 50)
    H, H2 = K.frequency_response(f), r.to_controller().frequency_response(f)
    assert np.abs(H2 - H).max() <= 1e-9 * np.abs(H).max()
    np.testing.assert_allclose(r.Tu @ rigid_gain(pm), np.eye(6), atol=1e-9)


@needs_cc
def test_saturation_antiwindup_and_bumpless_reset(pm, tmp_path):
    K = pole_placement(pm, FS, **PP_TARGETS)
    e = np.zeros((3000, 6))
    e[:1000, 1] = 2e-6                      # a large error on y, then none
    x, free = K.reset(1), []
    for ek in e:
        x, uk = K.step(x, ek[None])
        free.append(uk[0])
    u_max = 0.5 * float(np.abs(free).max())
    runs = {}
    for hz in (0.0, 100.0):
        d = tmp_path / f"aw{hz:g}"
        export_c(K, d, prefix="k", u_max=u_max, antiwindup_hz=hz)
        runs[hz] = run_exported(d, "k", e)
    for run in runs.values():
        assert np.abs(run.u).max() <= u_max * (1 + 1e-12) and run.flags[:1000].any()
    # after the error is gone: with anti-windup the inputs leave the bound sooner
    last = {hz: int(np.flatnonzero(run.flags)[-1]) for hz, run in runs.items()}
    assert last[100.0] < last[0.0]
    # bumpless reset: the first output at zero error is u0
    u0 = np.linspace(-1e-5, 1e-5, 6)
    d = tmp_path / "reset"
    export_c(K, d, prefix="k")
    src = d / "main.c"
    src.write_text('#include <stdio.h>\n#include "k.h"\nint main(void) {\n double u0[6] = {'
                   + ", ".join(repr(float(v)) for v in u0) + '}, y[6] = {0}, u[6]; int i, k;\n k_init(); k_reset(u0);\n'
                   ' for (k = 0; k < 3; ++k) { k_step(y, u); for (i = 0; i < 6; ++i) printf("%.17g ", u[i]); }\n'
                   ' return 0;\n}\n')
    exe = d / "main"
    subprocess.run([find_compiler(), "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", str(d / "k.c"), str(src),
                    "-o", str(exe), "-lm"], check=True, capture_output=True)
    out = np.array(subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split(), float)
    first, later = out[:6], out[6:].reshape(2, 6)
    print("reset: first", np.abs(first - u0).max() / 1e-5, "later", np.abs(later - u0).max() / 1e-5)
    np.testing.assert_allclose(first, u0, rtol=0, atol=1e-12 * 1e-5)
    np.testing.assert_allclose(later, np.tile(u0, (2, 1)), rtol=0, atol=1e-7 * 1e-5)   # and it stays there


@pytest.fixture(scope="module")
def mpc_run(pm, tmp_path_factory):
    mpc = mpc_modal.design(pm)
    sp = aggressive_setpoint(pm, FS, mpc.u_max)
    rec = record_scan(mpc, pm, sp)
    d = tmp_path_factory.mktemp("mpc")
    export_c(mpc, d, prefix="mpc")
    run = run_exported(d, "mpc", rec.e, ff=rec.ff, workdir=d / "harness") if find_compiler() else None
    return mpc, rec, run, d


@needs_cc
def test_exported_mpc_first_move_equals_the_python_mpc_at_every_step(mpc_run):
    mpc, rec, run, _ = mpc_run
    assert rec.state.qp_solved >= 100                       # the bounds were active
    err = np.abs(run.u - rec.u) / (2 * mpc.u_max)
    assert err.max() <= 1e-6                                # measured: 8e-15
    assert int(np.sum(run.flags == 1)) == rec.state.qp_solved and not np.any(run.flags < 0)
    assert (np.abs(run.x - rec.x).max(axis=0) / np.ptp(rec.x, axis=0)).max() <= 1e-9   # the states: 7e-12
    total = run.u + rec.ff[:, 1]                # the bounds hold for u + r1 (u[k] is applied with r1[k + 1])
    assert np.abs(total).max() <= mpc.u_max.max() * (1 + 1e-9)


@needs_cc
def test_exported_mpc_falls_back_to_the_clipped_move_when_the_bounds_contradict(mpc_run):
    mpc, _, _, d = mpc_run
    n, N = 40, mpc.targets.horizon
    ff = np.zeros((n, N + 1, 6))
    # a force step announced only when it is applied: u must jump by 2 u_max to keep |u + r1| <= u_max,
    # the slew bound allows du_max dt (8 % of u_max): the bounds contradict
    ff[19:, :, 0] = 3 * mpc.u_max[0]
    run = run_exported(d, "mpc", np.zeros((n, 6)), ff=ff, workdir=d / "harness")
    assert not run.flags[:19].any() and run.flags[19] == -1 and np.all(np.isfinite(run.u))
    # the fallback: the LQR move clipped to the first step's bounds (the force bound wins over the slew)
    assert np.isclose(run.u[19, 0] + 3 * mpc.u_max[0], mpc.u_max[0], rtol=1e-9)
    assert np.all(np.abs(run.u[19:, 0] + 3 * mpc.u_max[0]) <= mpc.u_max[0] * (1 + 1e-9))


def test_export_errors_name_the_argument(pm, tmp_path):
    K = baseline_controller(pm, FS)
    with pytest.raises(ConfigError, match="prefix: expected a C identifier"):
        export_c(K, tmp_path, prefix="9lives")
    with pytest.raises(Exception, match="u_max: expected one bound > 0 or 6"):
        export_c(K, tmp_path, u_max=[1.0, 2.0])


@needs_cc
def test_cli_export_c_and_mat(pm, tmp_path, capsys):
    K = pole_placement(pm, FS, **PP_TARGETS)
    path = tmp_path / "pp.npz"
    save_controller(path, K, {"model": "paper", "rigid_gain": rigid_gain(pm).tolist(),
                              "specification": {"crossover_hz": 200.0}})
    assert main(["export", str(path), "--c", str(tmp_path / "c"), "--mat", str(tmp_path / "pp.mat"),
                 "--prefix", "pp"]) == 0
    header = (tmp_path / "c" / "pp.h").read_text()
    for text in ("#define PP_SAMPLE_RATE_HZ 10000.0", "int pp_step_f(const float y[PP_N_IN], float u[PP_N_OUT]);",
                 '"crossover_hz": 200.0', "void pp_reset(const double u0[PP_N_OUT]);"):
        assert text in header
    assert '"thy"' in (tmp_path / "c" / "pp.c").read_text()
    v = scipy.io.loadmat(tmp_path / "pp.mat")
    c, p = v["controller"][0, 0], v["plant"][0, 0]
    np.testing.assert_array_equal(c["A"], K.Ak)
    assert float(c["Ts"][0, 0]) == 1e-4 and p["A"].shape == (16, 16)
    assert c["frf"].shape == (v["f_hz"].size, 6, 6)
    assert main(["export", str(path)]) == 2
    assert "--c / --mat: expected at least one output" in capsys.readouterr().err


def test_cli_export_of_an_mpc(tmp_path):
    """The MPC: its own prediction model, weights and bounds in the .mat, its horizon in the header."""
    from workbench.controllers.scripts import write_design

    pm = paper_model()
    path = tmp_path / "mpc.npz"
    write_design(path, mpc_modal.design(pm, horizon=5), pm, script="mpc_modal", model_spec="paper")
    assert main(["export", str(path), "--mat", str(tmp_path / "m.mat"), "--c", str(tmp_path / "c"),
                 "--no-compile"]) == 0
    m = scipy.io.loadmat(tmp_path / "m.mat")["mpc"][0, 0]
    assert float(m["horizon"][0, 0]) == 5 and m["A"].shape == (22, 22) and np.isclose(m["u_max"][0, 0], 4e-5)
    assert "#define CONTROLLER_HORIZON 5" in (tmp_path / "c" / "controller.h").read_text()


def test_mpc_bumpless_reset_state(mpc_run):
    """The MPC's exported reset: the state ``R u0`` of its linear equivalent; stepped by the
    constrained law at zero error it gives ``u0`` and keeps it (the input disturbance takes it over)."""
    from workbench.export.c_mpc import mpc_arrays

    mpc = mpc_run[0]
    R = mpc_arrays(mpc)["R"]
    u0 = np.linspace(-1e-5, 1e-5, 6)
    s = mpc.reset(1)
    s.x[0] = R @ u0
    outs = []
    for _ in range(3):
        s, u = mpc.step(s, np.zeros((1, 6)))
        outs.append(u[0])
    np.testing.assert_allclose(np.array(outs), np.tile(u0, (3, 1)), rtol=0, atol=1e-9 * 1e-5)


def test_benchmark_results_hold_the_c_rows():
    """``bench/results/mpc.json`` (``python -m bench.run --only mpc``): the exported controllers'
    C-loop rows, with the first move of the exported MPC within 1e-6 of the exact reference."""
    import json

    from bench.mpc import render_mpc_markdown

    doc = json.loads((ROOT / "bench" / "results" / "mpc.json").read_text())
    c = {r["horizon"]: r for r in doc["rows"] if r["tool"] == "c-mpc"}
    assert set(c) == {10, 20}
    for r in c.values():
        assert r["first_move_error"] <= 1e-6 and r["fallbacks"] == 0 and r["qp_steps"] > 100
    lin = {r["tool"] for r in doc["setup"]["c_linear"]}
    assert lin == {"c-baseline", "c-baseline-float", "c-pole_placement", "c-pole_placement-float"}
    assert "| c-mpc | 20 |" in render_mpc_markdown(doc)
