"""Stage non-idealities: each effect does what physics says, in the FRF or in the time response."""


import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from workbench.effects import (
    EFFECTS,
    ActuatorGainError,
    ActuatorLowpass,
    CoulombFriction,
    ExtraMode,
    ForceDisturbance,
    ForceRipple,
    InputDelay,
    MeasurementNoise,
    ModeShift,
    ParasiticStiffness,
    Quantization,
    SensorCrosstalk,
    parse_effect,
)
from workbench.errors import ConfigError
from workbench.stage import Stage

FS = 10_000.0
F = np.logspace(0, np.log10(4000), 120)


def frf(*effects, f=F):
    return Stage(effects=effects).linear_model().frequency_response(f)


G0 = frf()


# -- linear effects in the frequency response ------------------------------------------------------
def test_delay_is_pure_phase():
    tau = 2.37e-4
    ratio = frf(InputDelay(tau)) / G0
    np.testing.assert_allclose(np.abs(ratio), 1.0, rtol=1e-12)
    want = np.broadcast_to(np.exp(-2j * np.pi * F * tau)[:, None, None], ratio.shape)
    np.testing.assert_allclose(ratio, want, atol=1e-10)
    # per-input delays and several delays add
    per = np.array([0, 1e-4, 0, 0, 3e-4, 0])
    ratio = frf(InputDelay(per), InputDelay(5e-5)) / G0
    expected = np.exp(-2j * np.pi * F[:, None] * (per + 5e-5)[None])
    np.testing.assert_allclose(ratio, np.broadcast_to(expected[:, None, :], ratio.shape), atol=1e-10)


def test_lowpass_rolls_off_its_column_only():
    fc = 800.0
    G = frf(ActuatorLowpass(fc, inputs=("u3",)))
    np.testing.assert_allclose(G[:, :, [0, 1, 3, 4, 5]], G0[:, :, [0, 1, 3, 4, 5]], rtol=1e-9)
    lp = 1 / (1 + 1j * F / fc)
    np.testing.assert_allclose(G[:, :, 2] / G0[:, :, 2], np.broadcast_to(lp[:, None], (F.size, 6)), rtol=1e-8)
    # -3 dB and -45 degrees at the cut-off, -20 dB/decade well above it
    r = frf(ActuatorLowpass(fc, inputs=(2,)), f=[fc, 10 * fc])[:, 0, 2] / frf(f=[fc, 10 * fc])[:, 0, 2]
    assert abs(20 * np.log10(abs(r[0])) + 3.0103) < 1e-3 and abs(np.angle(r[0], deg=True) + 45) < 1e-6
    assert abs(20 * np.log10(abs(r[1])) + 20.043) < 1e-2
    # two stages cascade
    G2 = frf(ActuatorLowpass(fc), ActuatorLowpass(2 * fc, inputs=("u3",)))
    want = (lp / (1 + 1j * F / (2 * fc)))[:, None] * np.ones(6)
    np.testing.assert_allclose(G2[:, :, 2] / G0[:, :, 2], want, rtol=1e-8)
    with pytest.raises(ConfigError, match="linear_modal"):
        Stage(effects=(ActuatorLowpass(fc),)).linear_modal()


def test_crosstalk_mixes_rows():
    X = np.zeros((6, 6))
    X[0, 1], X[3, 5] = 0.02, -0.01
    G = frf(SensorCrosstalk(X))
    np.testing.assert_allclose(G[:, 0], G0[:, 0] + 0.02 * G0[:, 1], rtol=1e-10)
    np.testing.assert_allclose(G[:, 3], G0[:, 3] - 0.01 * G0[:, 5], rtol=1e-10)
    np.testing.assert_allclose(G[:, [1, 2, 4, 5]], G0[:, [1, 2, 4, 5]], rtol=1e-12)
    Xr = SensorCrosstalk.random(0.01, rng=3).matrix
    assert np.all(np.diag(Xr) == 0) and 0.003 < Xr[~np.eye(6, dtype=bool)].std() < 0.02
    np.testing.assert_allclose(frf(SensorCrosstalk(Xr)), (np.eye(6) + Xr)[None] @ G0, rtol=1e-10)


def test_gain_error_scales_columns():
    g = np.array([1.0, 0.95, 1.0, 1.1, 1.0, 1.0])
    np.testing.assert_allclose(frf(ActuatorGainError(g)), G0 * g[None, None, :], rtol=1e-12)
    np.testing.assert_allclose(frf(ActuatorGainError(1.05), ActuatorGainError(2.0)), G0 * 2.1, rtol=1e-12)


def test_parasitic_stiffness_gives_low_frequency_plateau():
    f0 = 4.0
    fl = np.array([0.02, 0.05, 0.2])
    G = frf(ParasiticStiffness("y", f0, 0.05), f=fl)[:, 1, 1]
    Gr = frf(f=fl)[:, 1, 1]
    b = Stage().model.b[1, 1]
    # the y mode is now a plateau b/w0^2 (plus the tiny static flexible part) instead of -b/w^2
    np.testing.assert_allclose(G.real, b / (2 * np.pi * f0) ** 2, rtol=5e-3)
    assert abs(G[0]) / abs(G[2]) < 1.01 and abs(Gr[0]) / abs(Gr[2]) > 99
    # well above f0 the double integrator is back, and other axes are untouched
    fh = np.array([60.0, 100.0])
    Gh, G0h = frf(ParasiticStiffness(1, f0, 0.05), f=fh), frf(f=fh)
    np.testing.assert_allclose(Gh[:, 1, 1], G0h[:, 1, 1], rtol=((f0 / 60) ** 2 + 2 * 0.05 * f0 / 60) * 1.1)
    w, w0 = 2 * np.pi * fh, 2 * np.pi * f0
    change = b * (1 / (w0**2 - w**2 + 2j * 0.05 * w0 * w) + 1 / w**2)  # new minus old y-mode response
    np.testing.assert_allclose(Gh[:, 1, 1] - G0h[:, 1, 1], change, rtol=1e-8)
    np.testing.assert_allclose(Gh[:, [0, 2, 3, 4, 5]], G0h[:, [0, 2, 3, 4, 5]], rtol=1e-12)
    poles = Stage(effects=(ParasiticStiffness("y", f0, 0.05),)).linear_model().poles()
    assert np.min(np.abs(np.abs(poles) - 2 * np.pi * f0)) < 1e-6 * 2 * np.pi * f0


def _peak_hz(G, f):
    i = int(np.argmax(np.abs(G)))
    return f[i]


def test_mode_shift_moves_the_peak():
    f = np.arange(850.0, 950.0, 0.01)
    p0 = _peak_hz(frf(f=f)[:, 3, 3], f)
    p1 = _peak_hz(frf(ModeShift("m1", frequency_scale=0.97), f=f)[:, 3, 3], f)
    assert abs(p0 - 918.4) < 1.0
    assert abs(p1 / p0 - 0.97) < 2e-4
    # doubled damping halves the resonance peak (rigid background is small here)
    h0 = np.abs(frf(f=f)[:, 3, 3]).max()
    h2 = np.abs(frf(ModeShift(0, damping_scale=2.0), f=f)[:, 3, 3]).max()
    assert 0.45 < h2 / h0 < 0.56
    m = Stage(effects=(ModeShift("m2", 1.02, 1.5),)).linear_modal()
    np.testing.assert_allclose(m.frequency_hz[6:], [918.4, 1031.5 * 1.02])
    np.testing.assert_allclose(m.zeta[6:], [0.0091, 0.0095 * 1.5])
    with pytest.raises(ConfigError, match="mode_shift.mode: expected a flexible mode"):
        Stage(effects=(ModeShift("y", 0.9),))


def test_extra_mode_adds_a_peak():
    fe, ze = 1500.0, 0.01
    b = np.array([0, 2e5, 0, 0, 0, 0.0])
    c = np.array([0, 0.5, 0, 0, 0, 0.0])
    f = np.arange(1400.0, 1600.0, 0.05)
    G = frf(ExtraMode(fe, ze, b, c), f=f)[:, 1, 1]
    Gn = frf(f=f)[:, 1, 1]
    assert abs(_peak_hz(G, f) - fe) < 3e-3 * fe  # the new resonance, pulled slightly by the background
    w, w0 = 2 * np.pi * f, 2 * np.pi * fe
    np.testing.assert_allclose(G - Gn, 0.5 * 2e5 / (w0**2 - w**2 + 2j * ze * w0 * w), rtol=1e-8)
    peak = 0.5 * 2e5 / (2 * ze * (2 * np.pi * fe) ** 2)
    np.testing.assert_allclose(np.abs(G).max(), peak, rtol=0.05)
    assert np.abs(G).max() > 5 * np.abs(Gn).max()
    m = Stage(effects=(ExtraMode(fe, ze, b, c, mode_name="cable"),)).linear_modal()
    assert m.mode_names[-1] == "cable" and m.kinds[-1] == "flexible"
    with pytest.raises(ConfigError, match="extra_mode.b: expected 6 values"):
        Stage(effects=(ExtraMode(fe, ze, b[:5], c),))


def test_linear_modal_matches_linear_model():
    effects = (ExtraMode(1500, 0.02, np.ones(6) * 1e4, np.ones(6) * 0.1), ParasiticStiffness("z", 3, 0.1),
               ModeShift("m2", 0.98), ActuatorGainError([1, 1.1, 1, 1, 0.9, 1]),
               SensorCrosstalk.random(0.01, 1), InputDelay(1e-4))
    st = Stage(effects=effects)
    np.testing.assert_allclose(st.linear_modal().frequency_response(F), st.linear_model().frequency_response(F),
                               rtol=1e-9)
    # order of the effects tuple does not matter for linear effects
    np.testing.assert_allclose(Stage(effects=effects[::-1]).linear_model().frequency_response(F),
                               st.linear_model().frequency_response(F), rtol=1e-10)


# -- simulator against the ZOH discretisation -----------------------------------------------------
def test_fractional_delay_step_response_is_exact():
    tau = np.array([0.0, 0.37, 1.0, 2.62, 0.5, 4.0]) / FS
    st = Stage(effects=(InputDelay(tau),))
    lin = Stage().linear_model()
    sim = st.simulator(FS, 6)
    n = 80
    y = np.empty((n, 6, 6))
    for k in range(n):
        y[k] = sim.output()
        sim.step(np.eye(6))  # experiment j: unit step on input j from t = 0
    # continuous step response of the undelayed plant, shifted by tau: C int_0^(t - tau) e^(As) ds B
    nx = lin.n_states
    M = np.zeros((nx + 1, nx + 1))
    for j in range(6):
        M[:nx, :nx], M[:nx, nx] = lin.A, lin.B[:, j]
        for k in (1, 3, 7, 20, 79):
            h = k / FS - tau[j]
            ref = lin.C @ scipy.linalg.expm(M * h)[:nx, nx] if h > 0 else np.zeros(6)
            np.testing.assert_allclose(y[k, j], ref, rtol=1e-8, atol=1e-12 * np.abs(ref).max() + 1e-300)


@pytest.mark.parametrize("delay_samples", [0.25, 1.0, 2.25, [0, 0.75, 3.5, 1.0, 0.25, 0]])
def test_delay_and_lowpass_match_upsampled_zoh(delay_samples):
    """Fractional delay + low-pass at fs == undelayed plant at 4 fs with integer input shifts."""
    tau, up, n = np.broadcast_to(np.asarray(delay_samples, float), (6,)) / FS, 4, 60
    effects = (ActuatorLowpass(1500.0, inputs=("u1", "u4")),)
    st = Stage(effects=effects + (InputDelay(tau),))
    rng = np.random.default_rng(0)
    u = rng.standard_normal((n, 2, 6))
    sim = st.simulator(FS, 2)
    y = np.empty((n, 2, 6))
    for k in range(n):
        y[k] = sim.output()
        sim.step(u[k])
    lin = Stage(effects=effects).linear_model()
    Ad, Bd, Cd, _, _ = scipy.signal.cont2discrete((lin.A, lin.B, lin.C, lin.D), 1 / (up * FS), method="zoh")
    uf = np.repeat(u, up, axis=0)
    for j, shift in enumerate(np.round(tau * up * FS).astype(int)):
        uf[:, :, j] = np.concatenate([np.zeros((shift, 2)), uf[:, :, j]])[: n * up]
    x = np.zeros((2, lin.n_states))
    ref = np.empty((n, 2, 6))
    for k in range(n * up):
        if k % up == 0:
            ref[k // up] = x @ Cd.T
        x = x @ Ad.T + uf[k] @ Bd.T
    np.testing.assert_allclose(y, ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())


def test_linear_effects_simulate_like_discrete_model():
    effects = (ExtraMode(1500, 0.02, np.ones(6) * 1e4, np.ones(6) * 0.1), ParasiticStiffness("z", 3, 0.1),
               ActuatorGainError(1.1), SensorCrosstalk.random(0.02, 5), ActuatorLowpass(3000.0))
    st = Stage(effects=effects)
    lin = st.linear_model()
    u = np.random.default_rng(1).standard_normal((200, 6))
    sysd = scipy.signal.cont2discrete((lin.A, lin.B, lin.C, lin.D), 1 / FS, method="zoh")
    _, ref, _ = scipy.signal.dlsim(scipy.signal.dlti(*sysd[:4], dt=1 / FS), u)
    sim = st.simulator(FS, 1)
    y = np.empty_like(ref)
    for k in range(200):
        y[k] = sim.output()[0]
        sim.step(u[k][None])
    np.testing.assert_allclose(y, ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())


# -- nonlinear effects in the time response ----------------------------------------------------
def _rigid_state(axis_index):
    return 2 * axis_index, 2 * axis_index + 1


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_friction_decelerates_saturates_and_stops(sign):
    Ff, vs = 5.0, 1e-4
    st = Stage(effects=(CoulombFriction("y", force=Ff, velocity_scale=vs),))
    iq, iv = _rigid_state(1)
    sim = st.simulator(FS, 1)
    x0 = np.zeros(sim.n_states)
    v0 = sign * 0.02  # 200 vs: deep in saturation
    x0[iv] = v0
    sim.reset(x0)
    v = [v0]
    for _ in range(70):
        sim.step(np.zeros((1, 6)))
        v.append(sim.state[0, iv])
    v = np.array(v)
    dv = np.diff(v[:30]) * FS
    np.testing.assert_allclose(dv, -sign * Ff * np.tanh(np.abs(v[:29]) / vs), rtol=1e-9)
    np.testing.assert_allclose(dv, -sign * Ff, rtol=1e-6)  # saturated: constant deceleration
    stop = int(np.ceil(abs(v0) * FS / Ff))
    assert np.all(sign * v[: stop - 1] > 0) and np.all(sign * v >= 0)  # never reverses
    assert np.all(np.abs(v[stop + 5:]) < 1e-3 * vs)  # and comes to rest
    # other modes untouched by a force on the y rigid mode
    others = np.delete(np.arange(sim.n_states), [iq, iv])
    assert np.all(sim.state[0, others] == 0)


def test_friction_tanh_region():
    Ff, vs = 1.0, 1e-3  # F/fs << vs: the explicit update resolves the tanh
    st = Stage(effects=(CoulombFriction(0, force=Ff, velocity_scale=vs),))
    sim = st.simulator(FS, 3)
    x0 = np.zeros((3, sim.n_states))
    x0[:, 1] = [vs, 0.5 * vs, -2 * vs]
    sim.reset(x0)
    sim.step(np.zeros((3, 6)))
    dv = (sim.state[:, 1] - x0[:, 1]) * FS
    np.testing.assert_allclose(dv, -Ff * np.tanh(x0[:, 1] / vs), rtol=1e-9)


def test_force_ripple_follows_position():
    A, pitch = 3.0, 1e-3
    st = Stage(effects=(ForceRipple("x", A, pitch),))
    sim = st.simulator(FS, 3)
    x0 = np.zeros((3, sim.n_states))
    x0[:, 0] = [pitch / 4, pitch / 2, 3 * pitch / 4 + 7 * pitch]
    sim.reset(x0)
    sim.step(np.zeros((3, 6)))
    dv = sim.state[:, 1] * FS
    np.testing.assert_allclose(dv, [A, 0.0, -A], atol=1e-9 * A)
    np.testing.assert_allclose(sim.state[:, 0] - x0[:, 0], np.array([A, 0, -A]) / (2 * FS**2), atol=1e-15)


def test_quantization_error_bounded():
    res = np.array([1e-3, 1e-3, 2e-3, 1e-4, 1e-4, 1e-4])
    st = Stage(effects=(Quantization(res),))
    sim = st.simulator(FS, 4)
    u = np.random.default_rng(2).standard_normal((300, 4, 6)) * 1e-2
    errs = []
    for k in range(300):
        y, y0 = sim.output(), sim.noise_free_output()
        np.testing.assert_allclose(y / res, np.round(y / res), atol=1e-6)
        errs.append(y - y0)
        sim.step(u[k])
    e = np.abs(np.array(errs))
    assert np.all(e <= res / 2 * (1 + 1e-9))
    assert np.all(e.max(axis=(0, 1)) > 0.4 * res)  # the bound is reached, not vacuous


# -- random effects ---------------------------------------------------------------------------
def _record(stage, n, seed, n_batch=2, attr="output"):
    sim = stage.simulator(FS, n_batch, seed)
    out = []
    for _ in range(n):
        out.append(getattr(sim, attr)() if attr == "output" else getattr(sim, attr).copy())
        sim.step(np.zeros((n_batch, 6)))
    return np.array(out)


def test_measurement_noise_reproducible_and_calibrated():
    std = np.array([1e-6, 2e-6, 1e-6, 1e-7, 1e-7, 5e-7])
    st = Stage(effects=(MeasurementNoise(std),))
    a, b, c = _record(st, 3000, 7), _record(st, 3000, 7), _record(st, 3000, 8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    est = a.reshape(-1, 6).std(axis=0)
    np.testing.assert_allclose(est, std, rtol=0.06)  # 6000 samples: sigma of the std estimate ~1 %
    assert abs(np.corrcoef(a[1:, 0, 0], a[:-1, 0, 0])[0, 1]) < 0.06  # white
    sim = st.simulator(FS, 1, 0)
    np.testing.assert_array_equal(sim.output(), sim.output())  # fixed within a sample


def test_force_disturbance_lowpass_statistics():
    std, fc = np.array([1.0, 2.0, 0.5, 1.0, 1.0, 1.0]), 50.0
    st = Stage(effects=(ForceDisturbance(std, fc),))
    d = _record(st, 20000, 3, n_batch=4, attr="disturbance")
    np.testing.assert_array_equal(d, _record(st, 20000, 3, n_batch=4, attr="disturbance"))
    a = np.exp(-2 * np.pi * fc / FS)
    np.testing.assert_allclose(d.reshape(-1, 6).std(axis=0), std, rtol=0.08)
    r1 = np.mean([np.corrcoef(d[1:, i, 0], d[:-1, i, 0])[0, 1] for i in range(4)])
    assert abs(r1 - a) < 0.01
    # it moves the stage: the output of a disturbed simulation differs from the clean one
    y = _record(st, 200, 3)
    assert np.abs(y).max() > 0


# -- configuration and parsing ----------------------------------------------------------------
def test_parse_effect_round_trips():
    assert parse_effect("delay:seconds=1e-4") == InputDelay(1e-4)
    assert parse_effect("mode_shift:mode=m1,frequency_scale=0.97") == ModeShift("m1", 0.97)
    assert parse_effect("mode_shift:mode=1,damping_scale=2") == ModeShift(1, 1.0, 2.0)
    assert parse_effect("friction:axis=y,force=200,velocity_scale=1e-4") == CoulombFriction("y", 200, 1e-4)
    assert parse_effect("gain:gains=1;1;1.05;1;1;1") == ActuatorGainError([1, 1, 1.05, 1, 1, 1])
    assert parse_effect("lowpass:cutoff_hz=2000,inputs=u1;u3") == ActuatorLowpass(2000, ("u1", "u3"))
    assert parse_effect("crosstalk:level=0.01,seed=3") == SensorCrosstalk.random(0.01, 3)
    assert parse_effect("parasitic:axis=thz,frequency_hz=2,damping=0.05") == ParasiticStiffness("thz", 2, 0.05)
    assert parse_effect("noise:std=1e-6") == MeasurementNoise(1e-6)
    assert parse_effect("disturbance:std=0.01,cutoff_hz=30") == ForceDisturbance(0.01, 30)
    assert parse_effect("quantization:resolution=1e-9") == Quantization(1e-9)
    assert parse_effect("ripple:axis=x,amplitude=2,pitch=0.01") == ForceRipple("x", 2, 0.01)
    e = parse_effect("extra_mode:frequency_hz=1500,damping=0.01,b=1;2;3;4;5;6,c_q=0;0;1;0;0;0")
    assert e == ExtraMode(1500, 0.01, [1, 2, 3, 4, 5, 6], [0, 0, 1, 0, 0, 0])
    assert set(EFFECTS) == {"delay", "lowpass", "extra_mode", "parasitic", "crosstalk", "gain", "mode_shift",
                            "payload", "friction", "ripple", "noise", "disturbance", "quantization"}


@pytest.mark.parametrize("effect", [
    InputDelay([0, 1.234e-4, 0, 0, 3e-5, 0]), ActuatorLowpass([2000.0, 1500.0], inputs=("u1", 3)),
    ExtraMode(1500, 0.01, np.arange(6.0), np.ones(6) / 3, mode_name="cable"), SensorCrosstalk.random(0.01, 2),
    ModeShift("m1", 0.97), CoulombFriction("y", 1e4, 1e-5), ForceRipple(0, 1.5, 0.01), MeasurementNoise(1e-6),
    ForceDisturbance([0.1, 0.2, 0.1, 0.1, 0.1, 0.3], 30), Quantization(1e-9), ActuatorGainError(1.05),
    ParasiticStiffness("z", 3, 0.1),
], ids=lambda e: e.name)
def test_to_text_round_trips(effect):
    back = parse_effect(effect.to_text())
    assert back == effect and repr(back) == repr(effect)
    f = np.array([2.0, 900.0])
    np.testing.assert_array_equal(Stage(effects=(back,)).linear_model().frequency_response(f),
                                  Stage(effects=(effect,)).linear_model().frequency_response(f))


@pytest.mark.parametrize("text, match", [
    ("wobble:x=1", "effect: expected one of delay"),
    ("delay:sec=1", r"delay.sec: unknown parameter; expected one of seconds"),
    ("delay:seconds=abc", "seconds: expected a number"),
    ("delay:seconds=-1e-4", r"delay.seconds: expected values >= 0"),
    ("friction:axis=y,force=1", "friction: missing parameter.*velocity_scale"),
    ("mode_shift:mode=m1,frequency_scale=0", r"mode_shift.frequency_scale: expected a value > 0, got 0"),
    ("crosstalk:matrix=1;2;3", "crosstalk.matrix: expected n\\*n values"),
    ("noise", "noise: missing parameter"),
    ("delay:seconds", "delay: expected key=value"),
])
def test_parse_effect_errors(text, match):
    with pytest.raises(ConfigError, match=match):
        parse_effect(text)


def test_bad_configuration_is_reported():
    with pytest.raises(ConfigError, match="effects\\[0\\]: expected an effect"):
        Stage(effects=("delay",))
    with pytest.raises(ConfigError, match="parasitic.axis: expected a rigid-body mode"):
        Stage(effects=(ParasiticStiffness("m1", 2, 0.1),))
    with pytest.raises(ConfigError, match="friction.axis"):
        Stage(effects=(CoulombFriction("w", 1, 1),))
    with pytest.raises(ConfigError, match="gain.gains: expected a scalar or 6 values"):
        Stage(effects=(ActuatorGainError([1, 1]),))
    with pytest.raises(ConfigError, match="lowpass.inputs"):
        Stage(effects=(ActuatorLowpass(100, inputs=("u9",)),))
    with pytest.raises(ConfigError, match="crosstalk.matrix: expected shape \\(6, 6\\)"):
        Stage(effects=(SensorCrosstalk(np.zeros((3, 3))),))
    with pytest.raises(ConfigError, match="noise.std: expected a scalar or 6 values"):
        Stage(effects=(MeasurementNoise([1, 2]),)).simulator(FS)
    with pytest.raises(ConfigError, match="fs: expected"):
        Stage().simulator(0)
    with pytest.raises(ConfigError, match="u: expected shape \\(2, 6\\)"):
        Stage().simulator(FS, 2).step(np.zeros((6,)))
    st = Stage().with_effects(InputDelay(1e-4)).with_effects(MeasurementNoise(1e-6))
    assert [type(e) for e in st.effects] == [InputDelay, MeasurementNoise] and not st.is_linear


# -- nonlinear distortion seen by the closed-loop multisine experiment ------------------------------
def _distortion(stage):
    from workbench.experiment import ExperimentConfig, run_experiment
    from workbench.frf import estimate_frf

    cfg = ExperimentConfig(period=2000, n_periods=5, n_transient=1)  # 5 Hz lines, 1 % output noise
    return estimate_frf(run_experiment(stage, cfg, rng=1))


def test_friction_shows_on_detection_lines_linear_effects_do_not():
    fr = _distortion(Stage(effects=(CoulombFriction("y", force=1e4, velocity_scale=1e-5),)))
    ratio_db = 10 * np.log10(fr.distortion_ratio())
    low = fr.detection_f_hz < 500
    assert low.sum() >= 8
    assert np.median(ratio_db[low, 1]) > 20.0  # y: friction distortion >= 20 dB over the noise floor
    linear = Stage(effects=(InputDelay(1.3e-4), ModeShift("m1", 0.97), SensorCrosstalk.random(0.01, 1),
                            ParasiticStiffness("z", 3.0, 0.1), ActuatorGainError(1.05), ActuatorLowpass(3000.0)))
    fl = _distortion(linear)
    mean = fl.distortion_ratio().mean(axis=0)  # ~1 on pure noise (exponential, mean over lines)
    assert np.all((mean > 0.75) & (mean < 1.3)), mean


@pytest.mark.parametrize("effects", [
    (),
    (InputDelay([0.0, 1.4e-4, 2.0e-4, 0.0, 3.7e-4, 1.0e-4]), ActuatorLowpass(2500.0, inputs=(0, 5)),
     MeasurementNoise(1e-9), ForceDisturbance(std=0.05, cutoff_hz=20.0)),
], ids=["plain", "delays_lowpass_noise_disturbance"])
def test_the_linear_closed_loop_is_the_sample_by_sample_loop(effects):
    """simulate_closed_loop runs a linear stage and controller as one recursion of the loop's
    state, with the noise and disturbance drawn ahead: the same outputs, inputs and random draws
    as the simulator's own step protocol (run through a controller subclass with its own step),
    to the loop's rounding (both are ~3e-11 of the peak from an extended-precision loop)."""
    import dataclasses

    from workbench.baseline import baseline_controller
    from workbench.models import LinearController
    from workbench.simulate import simulate_closed_loop

    class Stepped(LinearController):
        def step(self, x, y):
            return super().step(x, y)

    st = Stage(effects=effects)
    K = baseline_controller(st.model, FS)
    stepped = Stepped.__new__(Stepped)
    for f in dataclasses.fields(K):
        object.__setattr__(stepped, f.name, getattr(K, f.name))
    rng = np.random.default_rng(4)
    n = 3000
    r1, r2 = 1e-2 * rng.standard_normal((2, n, 6)), 1e-7 * rng.standard_normal((2, n, 6))
    fast = simulate_closed_loop(st, K, n, r1=r1, r2=r2, rng=7)
    slow = simulate_closed_loop(st, stepped, n, r1=r1, r2=r2, rng=7)
    for a, b in ((fast.y, slow.y), (fast.uc, slow.uc)):
        assert np.abs(a - b).max() <= 1e-8 * np.abs(b).max()
    assert np.abs(slow.y).max() > 0 and not np.allclose(fast.y[0], fast.y[1])
