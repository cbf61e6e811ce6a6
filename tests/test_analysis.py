"""Loop analysis: exact ZOH with delays, loop responses against the closed-loop simulation,
pole damping, metrics, the bandwidth search and the scan setpoint."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.analysis import (
    closed_loop_matrix,
    frequency_grid,
    loop_metrics,
    loop_response,
    pole_damping,
    search_bandwidth,
)
from workbench.controllers import baseline_controller
from workbench.effects import InputDelay
from workbench.errors import ConfigError, ControllerError
from workbench.models import paper_model, zoh
from workbench.servo import moving_average_std, scan_setpoint
from workbench.simulate import closed_loop_response, simulate_closed_loop
from workbench.stage import Stage

FS = 1e4


def test_c2d_without_delay_is_the_zoh():
    lin = paper_model().to_statespace()
    d = lin.c2d(1 / FS)
    Ad, Bd = zoh(lin.A, lin.B, 1 / FS)
    assert np.array_equal(d.A, Ad) and np.array_equal(d.B, Bd) and d.n_states == lin.n_states


@pytest.mark.parametrize("tau", [2e-4, 1.5e-4, 0.3e-4])
def test_discretize_with_delay_matches_the_stage_simulator(tau):
    """Impulse response of the delay-augmented discrete model = the stage simulator's."""
    stage = Stage(effects=(InputDelay(tau),))
    d = stage.linear_model().c2d(1 / FS)
    n = 40
    sim = stage.simulator(FS, 1, 0)
    x = np.zeros(d.n_states)
    for k in range(n):
        u = np.zeros(6)
        if k == 0:
            u[1] = 1.0
        y_sim = sim.output()[0]
        y_d = d.C @ x
        assert np.allclose(y_d, y_sim, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(y_sim).max()))
        sim.step(u[None])
        x = d.A @ x + d.B @ u


def test_integer_delay_is_a_pure_shift_in_frequency():
    lin = paper_model().to_statespace()
    d2 = Stage(effects=(InputDelay(2 / FS),)).linear_model().c2d(1 / FS)
    f = np.array([5.0, 300.0, 1031.5])
    z = np.exp(2j * np.pi * f / FS)[:, None, None]
    assert np.allclose(d2.frequency_response(f), lin.c2d(1 / FS).frequency_response(f) / z**2, rtol=1e-9)


def test_loop_response_is_the_simulation_modules_loop():
    """One evaluation of the loop: loop_response is simulate.closed_loop_response at fs, and
    its r1/r2 views are the simulator's formulas y = (I - z^-1 G K)^-1 (G r1 - z^-1 G K r2)."""
    K = baseline_controller(paper_model(), FS, 60.0)
    f = np.array([3.0, 60.0, 400.0, 918.4, 1031.5])
    r = loop_response(Stage(), K, FS, f)
    c = closed_loop_response(Stage(), K, f)
    for key in ("G", "K", "L", "S", "T", "SG"):
        assert np.array_equal(getattr(r, key), getattr(c, key)), key
    So = np.linalg.inv(np.eye(6)[None] - c.G @ c.K)
    assert np.allclose(c.r1_y, So @ c.G, rtol=1e-8, atol=1e-14)
    assert np.allclose(c.r2_y, -So @ c.G @ c.K, rtol=1e-8, atol=1e-12)
    with pytest.raises(ControllerError, match="dt"):
        loop_response(Stage(), K, 2 * FS, f)


def test_closed_loop_matrix_reproduces_the_time_simulation():
    """Free response of the closed-loop state matrix = simulate_closed_loop with an r1 pulse."""
    K = baseline_controller(paper_model(), FS, 60.0)
    n = 300
    r1 = np.zeros((1, n, 6))
    r1[0, 0, 2] = 1e-3
    res = simulate_closed_loop(Stage(), K, n, r1=r1)
    Acl = closed_loop_matrix(Stage(), K, FS)
    d = Stage().linear_model().c2d(1 / FS)
    x = np.zeros(Acl.shape[0])
    x[:d.n_states] = d.B @ r1[0, 0]   # the pulse acts over the first sample
    y = [np.zeros(6)]
    for _ in range(n - 1):
        y.append(d.C @ x[:d.n_states])
        x = Acl @ x
    assert np.allclose(np.array(y), res.y[0], atol=1e-9 * np.abs(res.y).max())


def test_pole_damping_recovers_a_continuous_pair():
    f0, z0 = 918.4, 0.15
    w = 2 * np.pi * f0
    s = -z0 * w + 1j * w * np.sqrt(1 - z0**2)
    f, zeta = pole_damping(np.exp(np.array([s, np.conj(s)]) / FS), FS)
    assert np.allclose(f, f0) and np.allclose(zeta, z0)


def test_metrics_of_the_baseline_on_the_stage():
    """Crossover at the design bandwidth; T's -3 dB bandwidth above it; open-loop flexible
    damping (the baseline does not act on the modes); S G peaks at the modes."""
    m = loop_metrics(Stage(), baseline_controller(paper_model(), FS, 50.0), FS)
    assert m.stable and m.spectral_radius < 1
    assert np.allclose(m.crossover_hz, 50.0, rtol=0.03)
    assert np.all(m.bandwidth_hz > 1.5 * m.crossover_hz)
    assert m.sensitivity_bandwidth_hz < m.crossover_hz.min()
    assert 0.005 < m.min_flexible_damping < 0.0096
    assert np.allclose(m.flexible_mode_hz, [918.4, 1031.5])
    assert np.all(m.SG_peak_db > 0)
    d = m.to_dict()
    assert set(d["crossover_hz"]) == {"x", "y", "z", "thx", "thy", "thz"} and d["stable"] is True


def test_unstable_loop_is_reported():
    m = loop_metrics(Stage(), baseline_controller(paper_model(), FS, 150.0), FS)
    assert not m.stable and m.spectral_radius > 1


def test_search_bandwidth_finds_the_edge():
    pm = paper_model()
    f = frequency_grid(FS, n=800, dense=[918.4, 1031.5])
    res = search_bandwidth(lambda bw: baseline_controller(pm, FS, bw, lead_ratio=4.0, integral_ratio=10.0),
                           Stage(), FS, lo=40.0, step=20.0, tol=1.0, f_hz=f)
    assert res.metrics.stable and res.metrics.S_peak_db <= 6.0
    above = loop_metrics(Stage(), baseline_controller(pm, FS, res.parameter + 1.0, lead_ratio=4.0,
                                                      integral_ratio=10.0), FS, f_hz=f)
    assert not (above.stable and above.S_peak_db <= 6.0)
    with pytest.raises(ControllerError, match="lo"):
        search_bandwidth(lambda bw: baseline_controller(pm, FS, bw), Stage(), FS, lo=150.0, f_hz=f)


def test_scan_setpoint_respects_its_limits():
    lim = dict(distance=0.05, velocity=0.25, acceleration=10.0, jerk=2000.0, snap=1e6)
    sp = scan_setpoint(FS, **lim)
    dt = 1 / FS
    jerk = np.diff(sp.a) / dt
    snap = np.diff(sp.a, 2) / dt**2
    assert abs(sp.p[-1] - lim["distance"]) < 1e-12 and abs(sp.v[-1]) < 1e-12
    assert sp.v.max() <= lim["velocity"] * (1 + 1e-9)
    assert np.abs(sp.a).max() <= lim["acceleration"] * (1 + 1e-9)
    assert np.abs(jerk).max() <= lim["jerk"] * (1 + 1e-6)
    assert np.abs(snap).max() <= lim["snap"] * (1 + 1e-6)
    cv = sp.v[sp.constant_velocity]
    assert np.allclose(cv, cv[0]) and cv[0] > 0.99 * lim["velocity"]
    # exact ZOH integration: the position is the double sum of the held acceleration
    v = np.concatenate([[0.0], np.cumsum(sp.a) * dt])[:-1]
    assert np.allclose(np.diff(sp.p), v[:-1] * dt + sp.a[:-1] * dt * dt / 2, atol=1e-15)
    with pytest.raises(ConfigError, match="distance"):
        scan_setpoint(FS, distance=1e-3)
    with pytest.raises(ConfigError, match="velocity"):
        scan_setpoint(FS, velocity=-1.0)


def test_moving_average_and_std_of_a_sine():
    """Over whole periods a sine's moving average is 0 and its moving std amplitude/sqrt(2)."""
    n, period = 2000, 50
    e = 3.0 + 2.0 * np.sin(2 * np.pi * np.arange(n) / period)
    idx, ma, msd = moving_average_std(e, 100, slice(200, 1800))
    assert idx[0] == 250 and idx[-1] == 1750
    assert np.allclose(ma, 3.0) and np.allclose(msd, 2.0 / np.sqrt(2))


def test_control_report_section(tmp_path):
    """The demo report's control section: a table row per controller and four figures."""
    import matplotlib

    matplotlib.use("Agg")
    from workbench.analysis import compare_controllers
    from workbench.plots.control import add_control_section
    from workbench.report import Report

    pm = paper_model()
    ctrl = {"baseline 40 Hz": baseline_controller(pm, FS, 40.0), "baseline 60 Hz": baseline_controller(pm, FS, 60.0)}
    designs, scans = compare_controllers(Stage(), ctrl, FS, scan_model=pm)
    rep = Report("t")
    sec = add_control_section(rep, designs, scans=scans)
    assert len(sec.rows) == 2 and len(sec.figures) == 5   # with the loop-shaping view of the first
    rep.write(tmp_path)
    assert len(list(tmp_path.glob("*.png"))) == 5
    md = (tmp_path / "index.md").read_text()
    assert "baseline 60 Hz" in md and "S peak [dB]" in md


def test_simulation_accepts_any_controller_protocol():
    """A controller that only implements reset/step (here: a saturated wrapper) closes the
    same loop; with a limit that is never reached it reproduces the linear controller."""
    from workbench.models import Controller

    K = baseline_controller(paper_model(), FS, 60.0)

    class Saturated:
        def __init__(self, K, limit):
            self.K, self.limit = K, limit
            self.dt, self.input_names, self.output_names = K.dt, K.input_names, K.output_names

        def reset(self, n_batch=1):
            return self.K.reset(n_batch)

        def step(self, state, e):
            x, u = self.K.step(state, e)
            return x, np.clip(u, -self.limit, self.limit)

    assert isinstance(Saturated(K, 1.0), Controller)
    r2 = np.zeros((2, 300, 6))
    r2[:, 20:, 0] = [[1e-6], [2e-6]]
    ref = simulate_closed_loop(Stage(), K, 300, r2=r2)
    free = simulate_closed_loop(Stage(), Saturated(K, 1e9), 300, r2=r2)
    np.testing.assert_allclose(free.y, ref.y, rtol=1e-10, atol=1e-12 * np.abs(ref.y).max())
    limit = 0.3 * np.abs(ref.uc).max()
    sat = simulate_closed_loop(Stage(), Saturated(K, limit), 300, r2=r2)
    assert np.abs(sat.uc).max() == pytest.approx(limit) and not np.allclose(sat.y, ref.y)
    with pytest.raises(ConfigError, match="controller: expected a Controller"):
        simulate_closed_loop(Stage(), object(), 10)


def test_loop_margins_match_python_control():
    """Per-loop gain / phase margins (loop at a time) and the disk margin: on a SISO loop they
    are the classical margins python-control finds on the same frequency response."""
    import control as ct

    from workbench.models import ModalModel

    plant = ModalModel([0.0], [0.0], [[2.0]], [[1.0]], [[0.0]])
    K = baseline_controller(plant, FS, 80.0)
    f = frequency_grid(FS, n=20000)
    m = loop_metrics(plant, K, FS, f_hz=f)
    L = loop_response(plant, K, FS, f_hz=f).L[:, 0, 0]
    gm, pm, _, _, _, _ = ct.stability_margins(ct.frd(L, 2 * np.pi * f))
    assert m.phase_margin_deg[0] == pytest.approx(pm, abs=0.05)
    assert abs(m.gain_margin_db[0]) == pytest.approx(abs(20 * np.log10(gm)), abs=0.05)
    S = 1 / (1 + L)
    assert m.disk_margin[0] == pytest.approx(1 / np.max(np.abs(S - 0.5)), rel=1e-9)
    assert m.disk_margin_mimo == pytest.approx(m.disk_margin[0], rel=1e-9)   # one loop: the same


def test_flexible_bands_come_from_the_plants_own_modes():
    from workbench.analysis import flexible_bands, flexible_modes_hz
    from workbench.effects import ExtraMode

    stage = Stage(effects=(ExtraMode(1400.0, 0.01, b=[1e4] * 6, c_q=[0.1] * 6),))
    assert flexible_modes_hz(stage) == pytest.approx([918.4, 1031.5, 1400.0])
    assert np.allclose(flexible_bands(flexible_modes_hz(stage)), [(918.4 * 0.8, 1680.0)])
    K = baseline_controller(paper_model(), FS, 50.0)
    m = loop_metrics(stage, K, FS)
    assert np.allclose(m.flexible_bands_hz, [(918.4 * 0.8, 1680.0)])
    assert np.any(np.abs(m.flexible_frequency_hz - 1400.0) < 5.0)   # the extra mode's pole is looked at
    one = loop_metrics(stage, K, FS, flexible_band_hz=(750.0, 1250.0))
    assert one.flexible_bands_hz == ((750.0, 1250.0),) and one.flexible_frequency_hz.max() < 1250.0
    # a plain state-space model: the modes from its poles
    assert flexible_modes_hz(paper_model().to_statespace().c2d(1 / FS)) == pytest.approx([918.4, 1031.5])
    with pytest.raises(ControllerError, match="margin"):
        flexible_bands([100.0], margin=1.5)


def test_relative_gain_array_and_gershgorin_ratio_against_their_definitions():
    """The 2x2 RGA against Bristol's closed form ``1 / (1 - g12 g21 / (g11 g22))``, rows and
    columns summing to 1 for any square plant; the Gershgorin ratio against a loop over the
    entries, 0 for a diagonal loop, and on the decoupled stage with the baseline below 1 near
    the crossover (the loops interact only near the flexible modes)."""
    from workbench.analysis import gershgorin_ratio, loop_response, relative_gain_array

    rng = np.random.default_rng(3)
    G = rng.standard_normal((20, 2, 2)) + 1j * rng.standard_normal((20, 2, 2))
    lam = relative_gain_array(G)
    closed = 1.0 / (1.0 - G[:, 0, 1] * G[:, 1, 0] / (G[:, 0, 0] * G[:, 1, 1]))
    np.testing.assert_allclose(lam[:, 0, 0], closed, rtol=1e-10)
    G4 = rng.standard_normal((7, 4, 4)) + 1j * rng.standard_normal((7, 4, 4))
    lam4 = relative_gain_array(G4)
    np.testing.assert_allclose(lam4.sum(axis=1), 1.0, atol=1e-10)
    np.testing.assert_allclose(lam4.sum(axis=2), 1.0, atol=1e-10)
    L = rng.standard_normal((5, 3, 3)) + 1j * rng.standard_normal((5, 3, 3))
    ref = np.array([[sum(abs(L[k, i, j]) for j in range(3) if j != i) / abs(1 + L[k, i, i]) for i in range(3)]
                    for k in range(5)])
    np.testing.assert_allclose(gershgorin_ratio(L), ref, rtol=1e-12)
    assert np.all(gershgorin_ratio(np.eye(3)[None] * (1 + 2j)) == 0)
    with pytest.raises(ControllerError, match="L: expected a square loop gain"):
        gershgorin_ratio(np.zeros((4, 2, 3)))
    r = loop_response(Stage(), baseline_controller(paper_model(), FS, 60.0), FS)
    near = (r.f_hz > 20) & (r.f_hz < 200)
    assert gershgorin_ratio(r.L)[near].max() < 0.5
