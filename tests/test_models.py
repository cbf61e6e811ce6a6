"""Model types: the paper's numbers, block form vs superposition, ZOH round trips."""

import numpy as np
import pytest

from workbench import ModalModel, StateSpaceModel, paper_model
from workbench.errors import ModelError, WorkbenchError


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
