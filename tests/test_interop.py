"""python-control both ways: round trips, delays as states, Pade, controllers, FRF, a closed loop."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from workbench.analysis import frequency_grid, loop_metrics
from workbench.baseline import baseline_controller
from workbench.controllers import pole_placement
from workbench.errors import ControllerError, ModelError
from workbench.frf import FRF
from workbench.interop import control_name, from_control, to_control
from workbench.models import LinearController, StateSpaceModel, paper_model
from workbench.stage import Stage

FS = 10_000.0
DT = 1 / FS


def _random_model(seed: int, n: int = 5, m: int = 2, l: int = 3, dt: float = 0.0, **kw) -> StateSpaceModel:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) - 3 * np.eye(n)
    if dt:
        A = 0.5 * A / np.abs(np.linalg.eigvals(A)).max()
    return StateSpaceModel(A, rng.standard_normal((n, m)), rng.standard_normal((l, n)),
                           rng.standard_normal((l, m)), dt, **kw)


def _ct_response(sys, f_hz) -> np.ndarray:
    """python-control's response as the workbench's (n_freq, n_out, n_in)."""
    resp = ct.frequency_response(sys, 2 * np.pi * np.asarray(f_hz, float), squeeze=False)
    return np.asarray(resp.complex).transpose(2, 0, 1)


def _same(a: StateSpaceModel, b: StateSpaceModel) -> None:
    for key in "ABCD":
        np.testing.assert_allclose(getattr(b, key), getattr(a, key), rtol=1e-12, atol=1e-12)
    assert b.dt == a.dt and b.input_names == a.input_names and b.output_names == a.output_names
    assert not np.any(b.input_delay)


# -- round trips ------------------------------------------------------------------------------
@pytest.mark.parametrize("dt", [0.0, DT])
def test_round_trip_mimo_with_names(dt):
    m = _random_model(1, dt=dt, input_names=["f.x", "f_y"], output_names=["x", "y", "thz"])
    sys = to_control(m)
    assert isinstance(sys, ct.StateSpace) and sys.dt == (dt if dt else 0)
    assert sys.input_labels == ["f_x", "f_y"] and sys.output_labels == ["x", "y", "thz"]
    back = from_control(sys)
    assert type(back) is StateSpaceModel
    _same(m, back)
    assert StateSpaceModel.from_control(sys).input_names == ("f.x", "f_y")
    f = [1.0, 30.0, 0.4 * FS]
    np.testing.assert_allclose(_ct_response(sys, f), m.frequency_response(f), rtol=1e-12)


def test_round_trip_of_the_paper_model():
    m = paper_model().to_statespace()
    _same(m, from_control(to_control(m)))
    d = m.c2d(DT)
    _same(d, from_control(to_control(d)))
    _same(m, from_control(to_control(paper_model())))


def test_foreign_system_and_explicit_names():
    sys = ct.ss([[-2.0]], [[1.0, 0.0]], [[1.0]], [[0.0, 0.5]])   # generic labels u[0], u[1], y[0]
    m = from_control(sys)
    assert m.input_names == ("u[0]", "u[1]") and m.dt == 0.0
    m2 = from_control(sys, input_names=["a", "b"], output_names=["c"])
    assert m2.input_names == ("a", "b") and m2.output_names == ("c",)
    # a python-control operation returns a new system: the recorded names no longer apply
    tf = from_control(ct.tf([1.0], [1.0, 1.0]))
    np.testing.assert_allclose(tf.frequency_response([0.0]), [[[1.0]]])


def test_from_control_errors():
    with pytest.raises(ModelError, match="sys.dt"):
        from_control(ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], True))
    with pytest.raises(ControllerError, match="sys.dt"):
        from_control(ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), kind="controller")
    with pytest.raises(ModelError, match="kind"):
        from_control(ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), kind="plant")
    with pytest.raises(ModelError, match="obj"):
        to_control("not a model")
    with pytest.raises(ModelError, match="clashing"):
        to_control(_random_model(2, input_names=["a.b", "a_b"]))


# -- delays -----------------------------------------------------------------------------------
def test_discrete_delays_become_exact_states():
    """Multiples of dt: a shift register; the python-control system has the workbench response."""
    base = _random_model(3, n=4, m=3, l=2, dt=DT)
    m = StateSpaceModel(base.A, base.B, base.C, base.D, DT, [2 * DT, 0.0, DT])
    sys = to_control(m)
    assert sys.nstates == 4 + 2 * 3
    f = np.array([3.0, 170.0, 1031.5, 4200.0])
    np.testing.assert_allclose(_ct_response(sys, f), m.frequency_response(f), rtol=1e-11)
    # the same states as the model's own conversion
    np.testing.assert_allclose(from_control(sys).A, m.delays_as_states().A, rtol=0, atol=0)


def test_fractional_delays_are_the_exact_zoh():
    """Continuous model with delays 1.3 and 0.5 samples: c2d makes them states exactly; a
    discrete model carrying them converts through the ZOH of its continuous model."""
    pm = paper_model().select([0, 1, 6, 7])
    cont = StateSpaceModel(*(getattr(pm.to_statespace(), k) for k in "ABCD"), 0.0,
                           np.r_[1.3, 0.5, 0.0, 0.0, 0.0, 0.0] * DT)
    exact = cont.c2d(DT)
    assert not np.any(exact.input_delay) and exact.n_states == cont.n_states + 2 * 6
    f = np.array([2.0, 97.0, 918.4, 1031.5, 3000.0])
    G = exact.frequency_response(f)
    np.testing.assert_allclose(_ct_response(to_control(exact), f), G, rtol=1e-10)
    # against the delay as a phase on the sampled model: equal at multiples, close at low f
    shifted = StateSpaceModel(*(getattr(cont, k) for k in "ABCD"), 0.0).c2d(DT)
    carried = StateSpaceModel(shifted.A, shifted.B, shifted.C, shifted.D, DT, cont.input_delay)
    np.testing.assert_allclose(_ct_response(to_control(carried), f), G, rtol=1e-7, atol=1e-9 * np.abs(G).max())
    rel = np.abs(carried.frequency_response(f[:1]) - G[:1]).max() / np.abs(G[:1]).max()
    assert rel < 1e-3


def test_continuous_delay_is_refused_or_pade_approximated():
    pm = paper_model()
    m = StateSpaceModel(*(getattr(pm.to_statespace(), k) for k in "ABCD"), 0.0, [1.5e-4] * 3 + [0.0] * 3)
    with pytest.raises(ModelError, match="input_delay.*pade_order"):
        to_control(m)
    with pytest.raises(ModelError, match="pade_order"):
        to_control(m, pade_order=0)
    sys = m.to_control(pade_order=4)
    assert sys.nstates == m.n_states + 3 * 4 and sys.dt == 0
    f = np.array([1.0, 10.0, 100.0, 918.4])
    H, G = _ct_response(sys, f), m.frequency_response(f)
    np.testing.assert_allclose(np.abs(H), np.abs(G), rtol=1e-9)        # Pade is all-pass
    np.testing.assert_allclose(H[:3], G[:3], rtol=1e-7)                 # and exact at small w tau
    # no delay, no Pade: the order is ignored
    _same(pm.to_statespace(), from_control(to_control(pm.to_statespace(), pade_order=3)))


# -- controllers and FRFs ---------------------------------------------------------------------
def test_controller_export_has_dt_and_valid_names():
    K = baseline_controller(paper_model(), FS, 88.125)
    assert "." in K.name
    Kc = to_control(K)
    assert isinstance(Kc, ct.StateSpace) and Kc.dt == K.dt
    assert Kc.name == control_name(K.name) == "baseline 88_125 Hz"
    assert Kc.input_labels == list(K.input_names) and Kc.output_labels == list(K.output_names)
    f = [1.0, 30.0, 918.4]
    # at 1 Hz the integrator's pole is 6e-4 from z: the response itself is conditioned at ~1e-10
    # there (both solvers differ from 40-digit arithmetic by 6e-11 to 9e-11)
    np.testing.assert_allclose(_ct_response(Kc, f), K.frequency_response(f), rtol=1e-9)
    back = from_control(Kc)
    assert isinstance(back, LinearController) and back.name == K.name
    for key in ("Ak", "Bk", "Ck", "Dk"):
        assert np.array_equal(getattr(back, key), getattr(K, key))
    assert back.input_names == K.input_names and back.output_names == K.output_names and back.dt == K.dt
    assert LinearController.from_control(Kc).name == K.name
    # a model read as a controller
    d = from_control(to_control(_random_model(4, dt=DT)), kind="controller", name="from a model")
    assert isinstance(d, LinearController) and d.name == "from a model"


def test_frf_to_control_values_at_the_lines():
    rng = np.random.default_rng(0)
    n, l, m = 7, 2, 3
    lines = np.arange(1, n + 1) * 3
    period = 1000
    f = lines * FS / period
    G = rng.standard_normal((n, l, m)) + 1j * rng.standard_normal((n, l, m))
    empty = np.zeros(0, int)
    frf = FRF(f, G, np.zeros((n, l, m)), lines, empty, np.zeros((0, l)), np.zeros((0, l)), empty,
              np.zeros((0, l)), np.zeros((0, l)), np.zeros((n, l)), 4, 1, FS, period, ("u1", "u.2", "u3"), ("x", "y"))
    sys = frf.to_control()
    assert isinstance(sys, ct.FrequencyResponseData) and sys.dt is None and sys.workbench_names["fs"] == FS
    np.testing.assert_array_equal(sys.omega, 2 * np.pi * f)
    assert sys.input_labels == ["u1", "u_2", "u3"] and sys.output_labels == ["x", "y"]
    np.testing.assert_array_equal(_ct_response(sys, f), G)
    np.testing.assert_array_equal(sys.eval(2 * np.pi * f[2]), G[2])
    # with a discrete controller: K evaluated at z = exp(j w dt) on the measured lines
    K = LinearController([[0.5]], [[1.0]], [[1.0]], [[0.0]], DT, ["x"], ["u1"])
    loop = ct.series(sys, to_control(K))[0, 0]
    z = np.exp(2j * np.pi * f * DT)
    np.testing.assert_allclose(_ct_response(loop, f)[:, 0, 0], G[:, 0, 0] / (z - 0.5), rtol=1e-12)


# -- a workbench loop closed in python-control ------------------------------------------------
def _first_crossing(f, mag, level):
    """First downward crossing of ``level``, log-interpolated (as the loop metrics define it)."""
    above = mag > level
    i = np.nonzero(above[:-1] & ~above[1:])[0][0]
    x0, x1, y0, y1 = np.log(f[i]), np.log(f[i + 1]), np.log(mag[i]), np.log(mag[i + 1])
    return float(np.exp(x0 + (np.log(level) - y0) / (y1 - y0) * (x1 - x0)))


@pytest.mark.parametrize("design", ["baseline 30 Hz", "pole placement"])
def test_loop_closed_in_python_control_gives_the_loop_metrics(design):
    """``ct.feedback`` with the one-sample computation delay (u computed from y[k] is applied
    from k + 1) gives the same ||S||inf and crossovers as ``loop_metrics``."""
    stage = Stage()
    K = (baseline_controller(stage.model, FS, 30.0) if design.startswith("baseline")
         else pole_placement(paper_model(), FS, bandwidth_hz=170.0, rigid_damping=0.9, observer_ratio=3.5,
                             integral_ratio=8.0, delay_pole_hz=3000.0, flexible_damping=0.25, observer_damping=0.3))
    G = to_control(stage.linear_model().c2d(DT))
    Kc = to_control(K)
    m, l = G.ninputs, G.noutputs
    delay = ct.ss(np.zeros((m, m)), np.eye(m), np.eye(m), np.zeros((m, m)), DT)  # z^-1 on every input
    GKd = ct.series(Kc, delay, G)                                               # G z^-1 K  (l x l)
    S = ct.feedback(ct.ss([], [], [], np.eye(l), DT), GKd, sign=1)               # (I - G z^-1 K)^-1
    SG = ct.feedback(G, ct.series(Kc, delay), sign=1)                            # (I - G z^-1 K)^-1 G
    assert S.dt == DT and S.nstates == G.nstates + m + K.n_states

    f = frequency_grid(FS, dense=[918.4, 1031.5])
    ref = loop_metrics(stage, K, FS, f_hz=f)
    H_S = _ct_response(S, f)
    H_L = -_ct_response(GKd, f)
    sigma = np.linalg.svd(H_S, compute_uv=False)[:, 0]
    # the baseline's integrators sit 1.4e-12 inside z = 1: its response below a few Hz is itself
    # conditioned at ~3e-9 (either solver against 40-digit arithmetic), so 1e-8, not 1e-10
    assert 20 * np.log10(sigma.max()) == pytest.approx(ref.S_peak_db, rel=1e-8)
    assert f[np.argmax(sigma)] == ref.S_peak_hz
    xo = [_first_crossing(f, np.abs(H_L[:, i, i]), 1.0) for i in range(l)]
    np.testing.assert_allclose(xo, ref.crossover_hz, rtol=1e-8)
    # the closed loop's poles are the loop's (stable) and S G is its process sensitivity
    assert np.max(np.abs(S.poles())) == pytest.approx(ref.spectral_radius, rel=1e-6)
    sg = np.linalg.svd(_ct_response(SG, f), compute_uv=False)[:, 0]
    for fm, pk in zip(ref.flexible_mode_hz, ref.SG_peak_db):
        w = (f >= 0.95 * fm) & (f <= 1.05 * fm)
        assert 20 * np.log10(sg[w].max()) == pytest.approx(pk, rel=1e-9)
