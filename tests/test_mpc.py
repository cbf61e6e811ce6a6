"""The modal MPC: its unconstrained linear equivalent on the stage, the QP against the exact
reference, and the bounded scan against pole placement with clipping / anti-windup."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.analysis import loop_metrics
from workbench.controllers import LinearController, load_controller, pole_placement, save_controller
from workbench.controllers.mpc import ModalMPC, MPCWeights, load_mpc, modal_mpc, mpc_design
from workbench.controllers.mpc_qp import DAQPSolver, SparseQP, have_daqp
from workbench.controllers.qp_native import NativeSolver, have_native
from workbench.controllers.saturation import (
    BoundedController,
    aggressive_setpoint,
    applied_input_states,
    saturated_scans,
)
from workbench.designs import mpc_modal
from workbench.effects import ModeShift
from workbench.errors import ConfigError, ControllerError
from workbench.models import paper_model
from workbench.servo import feedforward
from workbench.stage import Stage

FS = 1e4
ROOT = Path(__file__).resolve().parents[1]
#: The pole-placement pattern tuned on the stage (crossovers >= 205 Hz on x, y, z, ||S||inf <= 6 dB).
PP_TARGETS = dict(bandwidth_hz=182.5, rigid_damping=0.867, integral_ratio=9.55, delay_pole_hz=3905.0,
                  observer_ratio=3.644, observer_rigid_damping=0.910, flexible_damping=0.272, observer_damping=0.299,
                  axis_bandwidth_scale=(1.0, 1.0, 1.0, 1.052, 0.583, 1.100))
needs_daqp = pytest.mark.skipif(not have_daqp(), reason="the exact reference solver 'daqp' is not installed "
                                                        "(pip install daqp; it is in the test extra)")


@pytest.fixture(scope="module")
def fitted(default_fit):
    """The model fitted to a simulated closed-loop experiment (the ``workbench fit`` pipeline)."""
    return default_fit[0]


@pytest.fixture(scope="module")
def mpc(fitted):
    return mpc_modal.design(fitted)


def test_unconstrained_equivalent_meets_the_targets_on_the_stage(mpc):
    assert isinstance(mpc, LinearController) and mpc.bounded
    m = loop_metrics(Stage(), mpc, FS)
    assert m.stable
    assert np.all(m.crossover_hz[:3] >= 200.0)      # x, y, z
    assert m.S_peak_db <= 6.0
    assert m.flexible_frequency_hz.size >= 2
    assert m.min_flexible_damping >= 0.1


@pytest.mark.parametrize("scale", [0.97, 1.03])
def test_unconstrained_equivalent_is_robust_to_shifted_modes(mpc, scale):
    m = loop_metrics(Stage(effects=(ModeShift("m1", scale), ModeShift("m2", scale))), mpc, FS)
    assert m.stable and m.S_peak_db <= 7.5


def test_unbounded_steps_are_the_linear_equivalent():
    """Without active bounds the MPC's step is the LTI controller Ak, Bk, Ck, Dk."""
    rng = np.random.default_rng(1)
    for K in (modal_mpc(paper_model(), FS, horizon=5), modal_mpc(paper_model(), FS, horizon=5, u_max=1.0)):
        s = K.reset(2)
        x = np.zeros((2, K.n_states))
        for _ in range(30):
            e = rng.normal(size=(2, 6)) * 1e-7
            s, u = K.step(s, e)
            x, ul = x @ K.Ak.T + e @ K.Bk.T, x @ K.Ck.T + e @ K.Dk.T
            np.testing.assert_allclose(u, ul, rtol=1e-9, atol=1e-22)
        assert s.qp_solved == 0


def test_lqr_law_is_the_exact_unconstrained_optimum_of_the_horizon_problem():
    """The terminal cost is the DARE's: the finite-horizon unconstrained optimum (the plain sparse
    QP solved by its KKT system) is the LQR law, so the linear equivalent is exact."""
    d = mpc_design(paper_model(), FS, horizon=8, input_rate_weight=0.5)
    sq = SparseQP(d.A, d.B, d.Q, d.R, d.S, d.P, 8, rate=False)
    qp = sq.qp
    Aeq = qp.A[:sq.n_eq]
    rng = np.random.default_rng(2)
    z0 = rng.normal(size=d.A.shape[0]) * np.where(np.arange(d.A.shape[0]) < d.Ad.shape[0], 1e-6, 1e-6)
    beq = np.zeros(sq.n_eq)
    beq[:d.A.shape[0]] = -d.A @ z0
    n = qp.n_variables
    kkt = np.block([[qp.P, Aeq.T], [Aeq, np.zeros((sq.n_eq, sq.n_eq))]])
    x = np.linalg.solve(kkt, np.concatenate([-sq.linear_term(z0), beq]))[:n]
    v0 = sq.first_move(x, z0)
    np.testing.assert_allclose(v0, -d.K @ z0, rtol=1e-7, atol=1e-9 * np.abs(d.K @ z0).max())


def test_condensed_qp_is_well_conditioned_by_construction(mpc):
    qp = mpc.qp
    nv = qp.horizon * qp.n_inputs
    np.testing.assert_allclose(qp.qp.P[:nv, :nv], np.eye(nv), atol=1e-12)   # identity Hessian
    assert np.all(qp.qp.q == 0)
    assert np.linalg.cond(qp.Gv) < 1e3
    assert np.linalg.cond(qp.qp_v.P[:nv, :nv]) < 1e5                          # OSQP's scaled-input form


def _closed_loop(stage, K, sp, model, n=None, reference=None):
    """The aggressive scan in closed loop by hand: ``(state, max first-move error / input range)``."""
    r1 = feedforward(model, sp, 1)
    r2 = np.zeros((sp.n_samples, 6))
    r2[:, 1] = sp.p
    K = K.with_feedforward(r1)
    sim = stage.simulator(FS, 1, 0)
    s, uc, worst = K.reset(1), np.zeros((1, 6)), 0.0
    rng_ = 2 * K.u_max
    for k in range(n or sp.n_samples):
        y = sim.output()
        sim.step(uc + r1[k])
        e = y - r2[k]
        if reference is not None:
            u_ref = K.first_move(s, e[0], 0, reference(K))
        s, uc = K.step(s, e)
        if reference is not None:
            worst = max(worst, float(np.max(np.abs(uc[0] - u_ref) / rng_)))
    return s, worst


@needs_daqp
@pytest.mark.parametrize("solver", ["osqp", "native"])
def test_first_move_agrees_with_the_exact_reference_at_every_step(mpc, fitted, solver):
    if solver == "native" and not have_native():
        pytest.skip("no C compiler for the native QP solver")
    K = mpc.with_solver(solver)
    sp = aggressive_setpoint(fitted, FS, mpc.u_max, post_s=0.005)
    cache = {}

    def ref(K):
        return cache.setdefault("daqp", DAQPSolver(K.qp.qp))

    s, worst = _closed_loop(Stage(), K, sp, fitted, reference=ref)
    assert s.qp_solved >= 100          # the bounds were active
    assert s.uncertified == 0 and s.failed == 0
    assert worst <= (1e-4 if solver == "osqp" else 1e-6)     # measured: 6.7e-9 both (the reference's own)
    assert len({id(x) for x in s.solvers}) == 1   # one solver, set up (factorized) once
    assert type(s.solvers[0]).__name__ == {"osqp": "CondensedOSQP", "native": "NativeSolver"}[solver]


@pytest.mark.skipif(not have_native(), reason="no C compiler for the native QP solver")
def test_native_solver_is_the_default_and_reports_contradicting_bounds():
    """``auto`` runs the native solver (the C export's QP) unless an output bound is soft; bounds
    that contradict raise (the MPC then applies its clipped LQR move and counts a failure)."""
    K = mpc_modal.design(paper_model(), horizon=10)
    assert K.targets.solver == "auto" and K.solver == "native"
    soft = modal_mpc(paper_model(), FS, horizon=5, u_max=1.0, y_max=1e-6)
    assert soft.solver == "osqp"
    sol = NativeSolver(K.qp)
    l, u = np.full(K.qp.qp.n_constraints, -1.0), np.full(K.qp.qp.n_constraints, 1.0)
    l[0], u[0] = 0.5, 0.6                  # the first input's row, and its slew row (the same function) at 0
    l[K.qp.horizon * 6] = u[K.qp.horizon * 6] = 0.0
    with pytest.raises(ControllerError, match="qp: expected a solution from the native solver, got contradicting"):
        sol.solve(l, u)
    l[0], u[0] = 0.5, 0.6                  # feasible: an active first row
    l[K.qp.horizon * 6], u[K.qp.horizon * 6] = -1.0, 1.0
    x = sol.solve(l, u)                    # the same solver again: its state was reset by the failure
    x_ref = DAQPSolver(K.qp.qp).solve(l, u) if have_daqp() else x
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-9 * np.abs(x_ref).max())
    with pytest.raises(ControllerError, match="solver: the native solver expects the plain condensed QP"):
        NativeSolver(soft.qp)


def test_native_library_is_compiled_once_into_the_cache(tmp_path, monkeypatch):
    from workbench.controllers import qp_native

    if qp_native.find_compiler() is None:
        pytest.skip("no C compiler")
    lib = qp_native.native_library(tmp_path)
    files = list(tmp_path.iterdir())
    assert len(files) == 1 and files[0].suffix == ".so"     # no temporary left behind
    mtime = files[0].stat().st_mtime_ns
    assert qp_native.native_library(tmp_path) is lib and files[0].stat().st_mtime_ns == mtime
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(ConfigError, match="solver: expected a C compiler"):
        qp_native.native_library(tmp_path)
    from workbench.controllers import mpc as mpc_module

    monkeypatch.setattr(mpc_module, "have_native", lambda: False)     # 'auto' without a compiler: OSQP, a warning
    mpc_module._warn_no_native.cache_clear()
    with pytest.warns(RuntimeWarning, match="solver: 'auto' found no C compiler"):
        assert mpc_modal.design(paper_model(), horizon=5).solver == "osqp"


@needs_daqp
def test_soft_output_bounds_agree_with_the_reference():
    pm = paper_model()
    K = modal_mpc(pm, FS, **{**mpc_modal.TARGETS, "horizon": 10, "y_max": [1e-7, 2e-8, 1e-7, 1e-6, 1e-6, 1e-6]})
    assert K.qp.n_soft == 6 and K.qp.n_variables == 10 * 6 + 6
    sp = aggressive_setpoint(pm, FS, K.u_max, post_s=0.005)
    ref = {}
    s, worst = _closed_loop(Stage(), K, sp, pm, n=400, reference=lambda K: ref.setdefault(0, DAQPSolver(K.qp.qp)))
    assert s.qp_solved > 0 and worst <= 1e-4


def test_bounded_scan_mpc_beats_pole_placement_clipped_and_antiwindup(mpc, fitted):
    pp = pole_placement(fitted, FS, **PP_TARGETS)
    um, dm = mpc.u_max, mpc.du_max
    sp = aggressive_setpoint(fitted, FS, um)
    res = saturated_scans(Stage(), {"mpc": mpc, "pole_placement_clipped": BoundedController(pp, um, dm),
                                    "pole_placement_antiwindup": BoundedController(pp, um, dm, antiwindup=True)},
                          fitted, u_max=um, du_max=dm, setpoint=sp)
    m, c, a = res["mpc"], res["pole_placement_clipped"], res["pole_placement_antiwindup"]
    assert c.saturated_fraction >= 0.3 and a.saturated_fraction >= 0.3   # the scan is aggressive
    assert m.stable and m.within_bounds
    assert c.within_bounds and a.within_bounds                            # clipping holds them too
    assert m.msd < c.msd and m.msd < a.msd
    assert m.ma < c.ma and m.ma < a.ma
    assert m.state.qp_solved > 0 and m.state.uncertified == 0


def test_slew_bound_below_the_feedforward_slew(mpc, fitted):
    """With the slew bound below what the feedforward needs, clipped pole placement loses the scan
    (it diverges); the MPC stays stable within both bounds."""
    tight = mpc_modal.design(fitted, du_max=0.02)
    pp = pole_placement(fitted, FS, **PP_TARGETS)
    um, dm = tight.u_max, tight.du_max
    sp = aggressive_setpoint(fitted, FS, um)
    res = saturated_scans(Stage(), {"mpc": tight, "pole_placement_clipped": BoundedController(pp, um, dm)}, fitted,
                          u_max=um, du_max=dm, setpoint=sp)
    m, c = res["mpc"], res["pole_placement_clipped"]
    assert m.max_rate_ratio == pytest.approx(1.0) and m.within_bounds and m.stable
    assert not c.stable
    assert m.msd < 1e-2 * c.msd and m.ma < 1e-2 * c.ma


def test_closed_loop_simulator_runs_the_constrained_law_with_effects():
    """simulate_closed_loop runs the MPC's own step (not its linear equivalent's), friction and
    quantization on; a step that asks for more than the bound stays within it and settles."""
    from workbench.effects import CoulombFriction, Quantization
    from workbench.simulate import simulate_closed_loop

    K = modal_mpc(paper_model(), FS, **{**mpc_modal.TARGETS, "horizon": 10, "u_max": 2e-6})
    stage = Stage(effects=(CoulombFriction("y", 0.05, 1e-4), Quantization(1e-9)))
    r2 = np.zeros((1, 400, 6))
    r2[0, 10:, 1] = 2e-6
    res = simulate_closed_loop(stage, K, 400, r2=r2)
    assert np.abs(res.u).max() <= 2e-6 * (1 + 1e-9)
    linear = simulate_closed_loop(stage, LinearController(K.Ak, K.Bk, K.Ck, K.Dk, K.dt), 400, r2=r2)
    assert np.abs(linear.u).max() > 2e-6           # the unconstrained equivalent would exceed it
    assert abs(res.e[0, -1, 1]) < 1e-8


def test_python_control_export_of_the_linear_equivalent(mpc):
    import workbench as wb

    sys_ = wb.to_control(mpc)
    assert sys_.dt == mpc.dt and sys_.nstates == mpc.n_states


def test_antiwindup_finds_the_applied_input_states():
    K = pole_placement(paper_model(), FS, bandwidth_hz=150.0)
    L = applied_input_states(K)
    assert L.sum() == 6 and np.all(L.sum(axis=0) == 1)
    with pytest.raises(ControllerError, match="controller: expected a LinearController"):
        BoundedController("K", 1.0)


def test_targets_and_errors_name_the_field():
    t = MPCWeights(flexible_weight=[1.0, 2.0], u_max=3.0)
    assert t.flexible_weight == (1.0, 2.0) and t.u_max == 3.0
    with pytest.raises(ControllerError, match="horizon: expected an integer >= 1, got 0"):
        MPCWeights(horizon=0)
    with pytest.raises(ControllerError, match="u_max: expected a value > 0, got -1"):
        MPCWeights(u_max=-1)
    with pytest.raises(ControllerError, match="solver: expected one of 'auto', 'native', 'osqp', 'daqp', got 'ipopt'"):
        MPCWeights(solver="ipopt")
    with pytest.raises(ControllerError, match="horizn: not an MPC target"):
        modal_mpc(paper_model(), FS, horizn=3)
    with pytest.raises(ControllerError, match="flexible_weight: expected one value or 2"):
        modal_mpc(paper_model(), FS, flexible_weight=[1.0, 2.0, 3.0])
    with pytest.raises(ControllerError, match="model: expected a ModalModel"):
        modal_mpc(paper_model().to_statespace(), FS)
    with pytest.raises(ControllerError, match="feedforward: expected finite values of shape"):
        modal_mpc(paper_model(), FS).with_feedforward(np.zeros((5, 3)))


def test_controller_file_holds_the_equivalent_and_the_mpc(tmp_path):
    K = modal_mpc(paper_model(), FS, **mpc_modal.TARGETS)
    path = save_controller(tmp_path / "mpc.npz", K)
    L = load_controller(path)
    assert type(L) is LinearController
    np.testing.assert_array_equal(L.Ak, K.Ak)
    M = load_mpc(path)
    assert isinstance(M, ModalMPC) and M.targets == K.targets
    np.testing.assert_allclose(M.Ak, K.Ak, rtol=1e-12, atol=0)
    save_controller(tmp_path / "pp.npz", pole_placement(paper_model(), FS, bandwidth_hz=150.0))
    with pytest.raises(ControllerError, match="expected the arrays of an MPC"):
        load_mpc(tmp_path / "pp.npz")


def test_shipped_design_lists_its_targets(capsys):
    from workbench.cli import main

    assert main(["design", "mpc_modal", "--list-targets"]) == 0
    out = capsys.readouterr().out
    for key in mpc_modal.TARGETS:
        assert key in out
    assert set(mpc_modal.TARGET_HELP) - {"fs"} == set(MPCWeights.fields())


def test_design_script_is_the_shipped_design_and_runs(tmp_path):
    import importlib.util

    from workbench.cli import main
    from workbench.designs import design

    spec = importlib.util.spec_from_file_location("design_mpc_modal", ROOT / "designs" / "mpc_modal.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    a, b = script.design(paper_model(), horizon=10), design("mpc_modal", paper_model(), horizon=10)
    np.testing.assert_array_equal(a.Ak, b.Ak)
    assert a.targets == b.targets
    assert main(["design", str(ROOT / "designs" / "mpc_modal.py"), "--model", "paper", "--out",
                 str(tmp_path / "m.npz"), "--target", "horizon=10"]) == 0
    assert load_mpc(tmp_path / "m.npz").targets.horizon == 10
    r = subprocess.run([sys.executable, str(ROOT / "designs" / "mpc_modal.py"), "--help"], check=True,
                       capture_output=True, text=True)
    for key in ("bandwidth_hz", "flexible_weight", "u_max", "du_max", "horizon", "y_max"):
        assert key in r.stdout


def test_benchmark_results_follow_the_schema():
    """``bench/results/mpc.json`` (``python -m bench.run --only mpc``) and its Markdown section."""
    import json

    from bench.mpc import render_mpc_markdown

    doc = json.loads((ROOT / "bench" / "results" / "mpc.json").read_text())
    tools = {(r["tool"], r["horizon"]) for r in doc["rows"]}
    for tool in ("workbench", "osqp-sparse", "do-mpc", "daqp"):
        assert {(tool, 10), (tool, 20)} <= tools
    for r in doc["rows"]:
        assert {"tool", "horizon", "median_us", "p99_us", "max_us", "first_move_error"} <= set(r)
    assert set(doc["scan"]) == {"mpc", "pole_placement_clipped", "pole_placement_antiwindup"}
    for s in doc["scan"].values():
        assert {"msd", "ma", "saturated_fraction", "stable"} <= set(s)
    text = render_mpc_markdown(doc)
    assert "| workbench | 20 |" in text and "| pole_placement_antiwindup |" in text


def test_searched_weights_meet_the_specification_on_the_design_model():
    """``search=True``: the weights found for a 60 Hz crossover on a mass with a 310 Hz mode
    (2 kHz) meet every target when the MPC is rebuilt from the stored weights and its loop
    closed here; the default weights at that bandwidth do not (their crossover is elsewhere)."""
    import warnings

    from workbench.controllers.pole_placement import DesignWarning
    from workbench.models import ModalModel

    axis = ModalModel([0.0, 2 * np.pi * 310.0], [0.0, 0.01], [[1.0], [0.6]], [[1.0, 0.5]], [[0.0, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error", DesignWarning)
        rep = mpc_modal.design_report(axis, fs=2000.0, search=True, max_evaluations=40, crossover_hz=60.0)
    assert all(v.met for v in rep["verdicts"]), [str(v) for v in rep["verdicts"]]
    m = loop_metrics(axis, modal_mpc(axis, 2000.0, **rep["targets"]), 2000.0)
    assert m.stable and m.S_peak_db <= 6.0 and 0.95 * 60.0 <= m.crossover_hz[0] <= 1.05 * 60.0
    plain = loop_metrics(axis, modal_mpc(axis, 2000.0, bandwidth_hz=60.0), 2000.0)
    assert not (plain.stable and plain.S_peak_db <= 6.0 and abs(plain.crossover_hz[0] / 60.0 - 1) <= 0.05)
    with pytest.raises(TypeError, match="s_max_db: a specification field is a target of the weight search only"):
        mpc_modal.design_report(axis, fs=2000.0, s_max_db=6.0)
