"""Model types: the paper's numbers, block form vs superposition, ZOH round trips."""

import numpy as np
import pytest

from workbench import ModalModel, StateSpaceModel, paper_model
from workbench.errors import ControllerError, ModelError, WorkbenchError


def test_paper_model_numbers():
    m = paper_model()
    assert m.kinds == ("rigid",) * 6 + ("flexible",) * 2
    np.testing.assert_allclose(m.frequency_hz[6:], [918.4, 1031.5])
    np.testing.assert_allclose(m.zeta[6:], [0.0091, 0.0095])
    # eq. (22): stiffness -w^2 and damping -2 zeta w of the flexible blocks
    A = m.to_statespace().A
    np.testing.assert_allclose([A[13, 12], A[15, 14]], [-3.33e7, -4.20e7], rtol=2e-3)
    np.testing.assert_allclose([A[13, 13], A[15, 15]], [-105, -124], rtol=2e-2)
    assert m.output_names == ("x", "y", "z", "thx", "thy", "thz")


def test_block_form_matches_superposition():
    m = paper_model()
    f = np.logspace(0, 3.6, 50)
    np.testing.assert_allclose(m.to_statespace().frequency_response(f), m.frequency_response(f), rtol=1e-10, atol=0)


def test_rigid_mode_is_a_double_integrator():
    m = paper_model()
    f = np.array([0.5, 1.0, 2.0])
    G = m.select(m.indices("rigid")).frequency_response(f)
    w2 = (2 * np.pi * f) ** 2
    np.testing.assert_allclose(-G * w2[:, None, None], np.broadcast_to(m.b[:6], G.shape), rtol=1e-12)


def test_zoh_round_trip_and_delay():
    ss = paper_model().to_statespace()
    back = ss.c2d(1e-4).d2c()
    f = np.logspace(0, 3.6, 40)
    np.testing.assert_allclose(back.frequency_response(f), ss.frequency_response(f), rtol=1e-7)
    delayed = StateSpaceModel(ss.A, ss.B, ss.C, ss.D, input_delay=2e-4)
    ratio = delayed.frequency_response(f) / ss.frequency_response(f)
    np.testing.assert_allclose(np.abs(ratio), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.angle(ratio[:, 0, 0]), np.angle(np.exp(-2j * np.pi * f * 2e-4)), atol=1e-9)


def test_d2c_rejects_negative_real_pole():
    with pytest.raises(ModelError, match="negative real axis"):
        StateSpaceModel([[-0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.1).d2c()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(A=np.ones((2, 3))), "A: expected shape"),
        (dict(B=np.ones((3, 1))), "B: expected shape"),
        (dict(A=[[np.nan, 0], [0, 0]]), "A: expected finite"),
        (dict(dt=-1.0), "dt: expected"),
        (dict(input_delay=[-1.0]), "input_delay"),
    ],
)
def test_state_space_checks(kwargs, match):
    base = dict(A=np.zeros((2, 2)), B=np.ones((2, 1)), C=np.ones((1, 2)), D=np.zeros((1, 1)))
    base.update(kwargs)
    with pytest.raises(WorkbenchError, match=match):
        StateSpaceModel(**base)


def test_modal_checks():
    with pytest.raises(ModelError, match="omega: expected natural frequencies >= 0"):
        ModalModel([-1.0], [0.1], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(ModelError, match="c_v: expected shape"):
        ModalModel([1.0], [0.1], [[1.0]], [[1.0]], [[0.0, 1.0]])


# -- exact ZOH with delays, controllers -------------------------------------------------------
def test_c2d_makes_delays_states_with_feedthrough():
    """y = D u(t - tau): with tau = 1.5 dt the sample k reads u[k-2] (the held input of [k-2, k-1))."""
    dt = 1e-3
    d = StateSpaceModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[2.0]], input_delay=1.5 * dt).c2d(dt)
    assert d.n_states == 2 and not np.any(d.input_delay)
    x, h = np.zeros(2), []
    for k in range(5):
        u = np.array([1.0 if k == 0 else 0.0])
        h.append(float((d.C @ x + d.D @ u)[0]))
        x = d.A @ x + d.B @ u
    assert h == [0.0, 0.0, 2.0, 0.0, 0.0]
    # an integer delay is a pure shift z^-N, D included
    ss = paper_model().to_statespace()
    ss = StateSpaceModel(ss.A, ss.B, ss.C, np.ones_like(ss.D), input_delay=[2 * dt] * 3 + [0.0] * 3)
    f = np.array([1.0, 100.0, 918.4])
    z = np.exp(2j * np.pi * f * dt)[:, None, None]
    plain = StateSpaceModel(ss.A, ss.B, ss.C, ss.D).c2d(dt).frequency_response(f)
    shift = np.r_[[2] * 3, [0] * 3][None, None, :]
    np.testing.assert_allclose(ss.c2d(dt).frequency_response(f), plain / z**shift, rtol=1e-9)
    with pytest.raises(ModelError, match="input_delay"):
        ss.delays_as_states()   # continuous: sample it first


def test_delays_as_states_of_a_discrete_model():
    dt = 1e-4
    d = paper_model().to_statespace().c2d(dt)
    delayed = StateSpaceModel(d.A, d.B, d.C, d.D, dt, [dt, 0, 0, 3 * dt, 0, 0])
    ex = delayed.delays_as_states()
    assert ex.n_states == d.n_states + 3 * 6 and not np.any(ex.input_delay)
    f = np.array([1.0, 918.4, 4000.0])
    np.testing.assert_allclose(ex.frequency_response(f), delayed.frequency_response(f), rtol=1e-9)
    assert d.delays_as_states() is d


def test_linear_controller_is_a_discrete_state_space_model():
    from workbench.models import Controller, LinearController

    K = LinearController([[0.9, 0.1], [0.0, 0.5]], [[1.0], [2.0]], [[1.0, -1.0]], [[0.5]], 1e-4, ["x"], ["u1"],
                         "lead 1.5")
    assert isinstance(K, StateSpaceModel) and isinstance(K, Controller)
    assert K.Ak is K.A and K.Bk is K.B and K.Ck is K.C and K.Dk is K.D and K.is_discrete
    assert K.input_names == ("x",) and K.output_names == ("u1",) and K.name == "lead 1.5"
    f = [10.0, 2000.0]
    T = K.transform([[2.0, 1.0], [0.0, 1.0]])
    assert isinstance(T, LinearController) and T.name == K.name
    np.testing.assert_allclose(T.frequency_response(f), K.frequency_response(f), rtol=1e-12)
    cont = K.d2c()
    assert type(cont) is StateSpaceModel and cont.dt == 0.0
    np.testing.assert_allclose(cont.c2d(1e-4).frequency_response(f), K.frequency_response(f), rtol=1e-9)
    assert np.array_equal(K.reset(3), np.zeros((3, 2))) and np.array_equal(K.initial_state(3), K.reset(3))
    assert "name='lead 1.5'" in repr(K)
    with pytest.raises(ControllerError, match="dt: expected a sample time > 0"):
        LinearController([[1.0]], [[1.0]], [[1.0]], [[0.0]], 0.0)
    with pytest.raises(ControllerError, match="Bk: expected shape"):
        LinearController(np.eye(2), np.ones((3, 1)), np.ones((1, 2)), np.zeros((1, 1)), 1e-4)
    with pytest.raises(ControllerError, match="input_names"):
        LinearController([[1.0]], [[1.0]], [[1.0]], [[0.0]], 1e-4, ["a", "b"])


def test_dataclasses_replace_on_every_model_and_controller():
    """``dataclasses.replace`` returns the same type with the change applied; the checks still run."""
    import dataclasses

    import control as ct

    from workbench.controllers.mpc import modal_mpc
    from workbench.controllers.saturation import BoundedController
    from workbench.designs import design
    from workbench.models import LinearController

    pm = paper_model()
    faster = dataclasses.replace(pm, omega=pm.omega * 1.1)
    assert type(faster) is ModalModel and faster.mode_names == pm.mode_names
    np.testing.assert_allclose(faster.frequency_hz[6:], 1.1 * pm.frequency_hz[6:])
    ss = pm.to_statespace()
    doubled = dataclasses.replace(ss, C=2 * ss.C, D=2 * ss.D)
    np.testing.assert_allclose(doubled.frequency_response([50.0]), 2 * ss.frequency_response([50.0]), rtol=1e-12)
    # an explicit pattern (no search): replace is about the record, not the design
    for K in (design("baseline", pm, bandwidth_hz=60.0), design("pole_placement", pm, fs=1e4, bandwidth_hz=200.0)):
        renamed = dataclasses.replace(K, name="renamed")
        assert type(renamed) is LinearController and renamed.name == "renamed" and renamed.A is K.A
        scaled = dataclasses.replace(K, C=0.5 * K.C, D=0.5 * K.D)
        # python-control as the independent reference of the changed response
        ref = ct.frequency_response(0.5 * ct.ss(K.A, K.B, K.C, K.D, K.dt), [2 * np.pi * 30.0]).complex
        np.testing.assert_allclose(scaled.frequency_response([30.0])[0], ref[:, :, 0], rtol=1e-9)
        with pytest.raises(ControllerError, match="Bk: expected shape"):
            dataclasses.replace(K, A=np.eye(2))     # B no longer fits
        with pytest.raises(ControllerError, match="input_delay: expected none"):
            dataclasses.replace(K, input_delay=1e-4)
    clipped = BoundedController(K, 1e-5, antiwindup=True)     # K: the pole placement
    tighter = dataclasses.replace(clipped, u_max=5e-6)
    assert type(tighter) is BoundedController and tighter.name == clipped.name and tighter.antiwindup
    np.testing.assert_array_equal(tighter.u_max, np.full(6, 5e-6))
    x, u = tighter.step(tighter.reset(1), np.full((1, 6), 1e-3))
    assert np.abs(u).max() <= 5e-6 * (1 + 1e-12)
    mpc = modal_mpc(pm, 1e4, u_max=1e-4)
    again = dataclasses.replace(mpc, name="bounded")
    assert type(again) is type(mpc) and again.name == "bounded" and again.design is mpc.design
    np.testing.assert_array_equal(again.A, mpc.A)
    with pytest.raises(ValueError, match="init=False"):   # its matrices follow from its design
        dataclasses.replace(mpc, A=mpc.A)
    with pytest.raises(ControllerError, match="Ak: expected the matrix as Ak or A"):
        LinearController(Bk=[[1.0]], Ck=[[1.0]], Dk=[[0.0]], dt=1e-4)


@pytest.mark.parametrize("case", ["random", "discrete stage", "rotated rigid cluster", "wide"])
def test_frequency_response_is_python_control_s(case):
    """The Schur-form response against python-control's own evaluation, on systems that break
    shortcuts: a defective A (the stage's double integrators, sampled), a near-nilpotent 12-state
    cluster in random coordinates (an unbounded balancing of it loses three digits), more inputs
    than outputs (the other substitution side). A point on a pole is refused as a dense solve is."""
    import control as ct

    rng = np.random.default_rng(7)
    pm = paper_model()
    if case == "random":
        m = StateSpaceModel(rng.standard_normal((9, 9)), rng.standard_normal((9, 2)), rng.standard_normal((3, 9)),
                            rng.standard_normal((3, 2)))
    elif case == "discrete stage":
        m = pm.to_statespace().c2d(1e-4)
    elif case == "rotated rigid cluster":
        Q = np.linalg.qr(rng.standard_normal((12, 12)))[0]
        r = pm.select(list(range(6))).to_statespace()
        m = StateSpaceModel(Q.T @ r.A @ Q * 1e-3 + Q.T @ r.A @ Q, Q.T @ r.B, r.C @ Q, r.D)
    else:
        m = StateSpaceModel(rng.standard_normal((6, 6)) - 3 * np.eye(6), rng.standard_normal((6, 5)),
                            rng.standard_normal((2, 6)), np.zeros((2, 5)), 0.1)
    f = np.geomspace(0.5, 0.45 / m.dt if m.dt else 3000.0, 200)
    sys = ct.ss(m.A, m.B, m.C, m.D, m.dt if m.dt else 0)
    G_ct = np.moveaxis(sys.frequency_response(2 * np.pi * f).complex, -1, 0).reshape(f.size, m.n_outputs, m.n_inputs)
    np.testing.assert_allclose(m.frequency_response(f), G_ct, rtol=1e-9, atol=1e-12 * np.abs(G_ct).max())
    with pytest.raises(np.linalg.LinAlgError):      # 0 Hz is a pole of an integrator
        StateSpaceModel(np.diag([0.0, -1.0, -2.0]), np.ones((3, 1)), np.ones((1, 3)), [[0.0]]).frequency_response([0.0])


def test_docstring_examples_run():
    import doctest
    import importlib

    for name in ("workbench.models", "workbench.interop", "workbench.controllers.base"):
        mod = importlib.import_module(name)
        res = doctest.testmod(mod)
        assert res.failed == 0, mod.__name__
