"""Controller designs: exact pole placement, separation, decoupling, controller files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.analysis import closed_loop_poles, loop_response
from workbench.controllers import (
    LinearController,
    baseline_controller,
    load_controller,
    load_controller_file,
    pole_placement,
    pole_placement_design,
    save_controller,
)
from workbench.controllers.baseline import rigid_gain
from workbench.controllers.files import SCHEMA
from workbench.controllers.pole_placement import PolePattern
from workbench.errors import ControllerError
from workbench.models import paper_model

FS = 1e4
OPTS = dict(bandwidth_hz=170.0, rigid_damping=0.9, observer_ratio=3.5, integral_ratio=8.0, delay_pole_hz=3000.0,
            flexible_damping=0.25, observer_damping=0.3)


@pytest.fixture(scope="module")
def design():
    return pole_placement_design(paper_model(), FS, **OPTS)


def _match_error(got, want):
    from scipy.optimize import linear_sum_assignment

    cost = np.abs(np.asarray(want)[:, None] - np.asarray(got)[None, :])
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


def test_state_feedback_poles_are_the_requested_ones(design):
    got = np.linalg.eigvals(design.A - design.B @ design.F)
    assert got.size == design.feedback_poles.size == 16 + 6 + 6
    assert _match_error(got, design.feedback_poles) < 1e-8


def test_observer_poles_are_the_requested_ones(design):
    got = np.linalg.eigvals(design.Ad - design.Ad @ design.M @ design.C)
    assert _match_error(got, design.observer_poles) < 1e-8


def test_requested_poles_have_the_targets_frequency_and_damping(design):
    from workbench.analysis import pole_damping

    f, z = pole_damping(design.feedback_poles, FS)
    fl = paper_model().frequency_hz[paper_model().indices("flexible")]
    for fm in fl:  # each flexible pair keeps its frequency and gets the damping target
        i = np.argmin(np.abs(f - fm))
        assert abs(f[i] - fm) < 1e-6 * fm and abs(z[i] - OPTS["flexible_damping"]) < 1e-9
    f_o, z_o = pole_damping(design.observer_poles, FS)
    for fm in fl:
        i = np.argmin(np.abs(f_o - fm))
        assert abs(z_o[i] - OPTS["observer_damping"]) < 1e-9


def test_separation_closed_loop_on_the_design_model(design):
    """Closed on its own design model, the loop's poles are feedback poles plus observer poles
    (plus one z = 0 per input: the loop's delay states duplicate the controller's copy)."""
    z = closed_loop_poles(paper_model(), design.controller, FS)
    expected = np.concatenate([design.feedback_poles, design.observer_poles, np.zeros(6)])
    assert z.size == expected.size
    assert _match_error(z, expected) < 1e-6


def test_integral_action_rejects_a_constant_force():
    """Integral action puts a zero at DC in the force-to-position response S G (|SG| ~ f);
    without it S G tends to a constant (the static compliance of the loop)."""
    f = [1e-4, 1e-3]
    for ratio, slope in ((OPTS["integral_ratio"], 10.0), (0.0, 1.0)):
        d = pole_placement_design(paper_model(), FS, **{**OPTS, "integral_ratio": ratio})
        sg = np.abs(loop_response(paper_model(), d.controller, FS, f_hz=f).SG)
        big = sg[0] > 1e-3 * sg[0].max()
        assert np.allclose(sg[1][big] / sg[0][big], slope, rtol=0.02)


def test_without_integral_action_the_placement_is_still_exact():
    d = pole_placement_design(paper_model(), FS, **{**OPTS, "integral_ratio": 0.0})
    got = np.linalg.eigvals(d.A - d.B @ d.F)
    assert got.size == 16 + 6
    assert _match_error(got, d.feedback_poles) < 1e-8


def test_design_rejects_bad_targets():
    pm = paper_model()
    with pytest.raises(ControllerError, match="bandwidth_hz"):
        pole_placement_design(pm, FS, bandwidth_hz=5000.0)
    with pytest.raises(ControllerError, match="flexible_damping"):
        pole_placement_design(pm, FS, bandwidth_hz=150.0, flexible_damping=1.5)
    with pytest.raises(ControllerError, match="flexible_damping"):
        pole_placement_design(pm, FS, bandwidth_hz=150.0, flexible_damping=[0.2, 0.2, 0.2])
    with pytest.raises(ControllerError, match="model"):
        pole_placement_design(pm.to_statespace(), FS, bandwidth_hz=150.0)
    # a model without rigid modes gets a loop that only damps its flexible modes; more rigid
    # modes than inputs cannot be decoupled
    flex = pole_placement_design(pm.select(pm.indices("flexible")), FS, bandwidth_hz=150.0)
    assert flex.feedback_poles.size == 4 + pm.n_inputs
    one_input = dataclasses.replace(pm, b=pm.b[:, :1], input_delay=np.zeros(1), D=pm.D[:, :1],
                                    input_names=["u1"])
    with pytest.raises(ControllerError, match="rigid"):
        pole_placement_design(one_input, FS, bandwidth_hz=150.0)


def test_targets_object_keywords_and_overrides_give_the_same_design(design):
    targets = PolePattern(**OPTS)
    assert design.targets == targets
    for d in (pole_placement_design(paper_model(), FS, targets), pole_placement_design(paper_model(), FS, dict(OPTS)),
              pole_placement_design(paper_model(), FS, PolePattern(**{**OPTS, "bandwidth_hz": 99.0}),
                                    bandwidth_hz=OPTS["bandwidth_hz"])):
        for a in ("A", "F", "M", "feedback_poles", "observer_poles"):
            np.testing.assert_array_equal(getattr(d, a), getattr(design, a))
    K = pole_placement(paper_model(), FS, targets)
    np.testing.assert_array_equal(K.Ak, design.controller.Ak)
    assert PolePattern.fields()[0] == "bandwidth_hz"
    assert PolePattern(bandwidth_hz=100, flexible_damping=[0.2, 0.3]).flexible_damping == (0.2, 0.3)


def test_targets_errors_name_the_field():
    with pytest.raises(ControllerError, match="bandwidth_hz: expected a number, got 'abc'"):
        PolePattern(bandwidth_hz="abc")
    with pytest.raises(ControllerError, match="rigid_damping: expected a number, got True"):
        PolePattern(bandwidth_hz=100.0, rigid_damping=True)
    with pytest.raises(ControllerError, match="observer_damping: expected one damping ratio in"):
        PolePattern(bandwidth_hz=100.0, observer_damping=[0.2, 1.0])
    with pytest.raises(ControllerError, match="axis_bandwidth_scale: expected positive factors"):
        PolePattern(bandwidth_hz=100.0, axis_bandwidth_scale=[1.0, 0.0])
    with pytest.raises(ControllerError, match="axis_bandwidth_scale: expected 6 positive factors"):
        pole_placement_design(paper_model(), FS, bandwidth_hz=100.0, axis_bandwidth_scale=[1.0, 1.0])
    with pytest.raises(ControllerError, match="bandwith_hz: not a pole-placement target"):
        pole_placement_design(paper_model(), FS, bandwith_hz=100.0)
    with pytest.raises(ControllerError, match="bandwidth_hz: expected the rigid poles' natural frequency"):
        pole_placement_design(paper_model(), FS)
    with pytest.raises(ControllerError, match="fs: expected a sample rate"):
        pole_placement_design(paper_model(), "fast", bandwidth_hz=100.0)


def test_baseline_decouples_and_crosses_over_at_its_bandwidth():
    pm = paper_model()
    K = baseline_controller(pm.select(pm.indices("rigid")), FS, 40.0)
    r = loop_response(pm.select(pm.indices("rigid")), K, FS, f_hz=[2.0, 40.0])
    L = r.L
    off = L - np.diagonal(L, axis1=1, axis2=2)[..., None] * np.eye(6)[None]
    assert np.abs(off).max() < 1e-9 * np.abs(L).max()          # rigid plant: diagonal loop
    assert np.allclose(np.abs(np.diagonal(L[1])), 1.0, atol=0.08)  # |L_ii| = 1 at 40 Hz
    assert rigid_gain(pm).shape == (6, 6)


def test_controller_file_round_trip(tmp_path):
    K = pole_placement_design(paper_model(), FS, **OPTS).controller
    p = save_controller(tmp_path / "k.npz", K, {"note": "x"})
    K2, meta = load_controller_file(p)
    for a in ("Ak", "Bk", "Ck", "Dk"):
        assert np.array_equal(getattr(K, a), getattr(K2, a))
    assert K2.dt == K.dt and K2.name == K.name and K2.input_names == K.input_names
    assert meta == {"note": "x"}
    f = [10.0, 918.4]
    assert np.allclose(K.frequency_response(f), load_controller(p).frequency_response(f))


def test_controller_file_errors(tmp_path):
    with pytest.raises(ControllerError, match="no such file"):
        load_controller(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ControllerError, match="could not read"):
        load_controller(bad)
    other = tmp_path / "other.npz"
    np.savez(other, schema=np.array("workbench.model/1"), A=np.eye(2))
    with pytest.raises(ControllerError, match=SCHEMA.replace(".", r"\.")):
        load_controller(other)
    part = tmp_path / "part.npz"
    np.savez(part, schema=np.array(SCHEMA), Ak=np.eye(2), dt=np.array(1e-4))
    with pytest.raises(ControllerError, match="missing arrays"):
        load_controller(part)
    shape = tmp_path / "shape.npz"
    np.savez(shape, schema=np.array(SCHEMA), Ak=np.eye(2), Bk=np.ones((3, 1)), Ck=np.ones((1, 2)),
             Dk=np.zeros((1, 1)), dt=np.array(1e-4))
    with pytest.raises(ControllerError, match="Bk"):
        load_controller(shape)
    with pytest.raises(ControllerError, match="LinearController"):
        save_controller(tmp_path / "x.npz", "not a controller")


def test_linear_controller_step_matches_frequency_response():
    """The time-domain step of the controller reproduces K(z) on a sinusoid (steady state)."""
    K = baseline_controller(paper_model(), FS, 50.0, integral_ratio=0.0)  # no pole at z = 1
    f0, n = 200.0, 4000
    k = np.arange(n)
    y = np.zeros((n, 6))
    y[:, 0] = np.cos(2 * np.pi * f0 * k / FS)
    x = K.initial_state(1)
    u = np.zeros((n, 6))
    for i in range(n):
        x, ui = K.step(x, y[i:i + 1])
        u[i] = ui[0]
    H = K.frequency_response([f0])[0][:, 0]
    pred = np.real(H[None, :] * np.exp(2j * np.pi * f0 * k / FS)[:, None])
    assert np.abs(u[-500:] - pred[-500:]).max() < 1e-6 * np.abs(pred).max()
    assert isinstance(K, LinearController)


def test_docstring_examples_run():
    import doctest
    import importlib

    for name in ("workbench.controllers.files", "workbench.controllers.pole_placement", "workbench.servo"):
        mod = importlib.import_module(name)
        res = doctest.testmod(mod)
        assert res.failed == 0 and res.attempted > 0, mod.__name__


def test_design_with_a_model_input_delay():
    """A 1.5-sample input delay in the design model: past inputs become known states; the
    placement stays exact, separation holds, and the loop on a stage with that delay is stable."""
    import dataclasses

    from workbench.analysis import loop_metrics
    from workbench.effects import InputDelay
    from workbench.stage import Stage

    tau = 1.5 / FS
    pm = dataclasses.replace(paper_model(), input_delay=tau)
    d = pole_placement_design(pm, FS, **OPTS)
    n_past = 2 * 6                                   # u[k-2], u[k-3] (1.5 samples after u_a)
    assert d.A.shape[0] == 16 + n_past + 6 + 6
    got = np.linalg.eigvals(d.A - d.B @ d.F)
    assert _match_error(got, d.feedback_poles) < 1e-6
    z = closed_loop_poles(pm, d.controller, FS)
    expected = np.concatenate([d.feedback_poles, d.observer_poles, np.zeros(z.size - d.feedback_poles.size
                                                                              - d.observer_poles.size)])
    assert _match_error(z, expected) < 1e-5
    m = loop_metrics(Stage(effects=(InputDelay(tau),)), d.controller, FS)
    assert m.stable and m.min_flexible_damping >= 0.2
