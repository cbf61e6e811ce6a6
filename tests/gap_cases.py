"""Datasets with a hidden effect, for the gap workflow's tests: the project's own stage, effects
drawn at random over ranges where they matter but do not dominate.

Conditions (from :mod:`tests.realistic`, short periods): ``"a"`` 8 kHz random-odd multisine,
40 Hz loop; ``"b"`` 12 kHz full multisine, 60 Hz loop; both with 9 % measurement noise and the
20 Hz force disturbance. Friction and force ripple are hidden only in ``"a"`` data: a full
multisine has no detection lines to show them. A position ripple acts below about 100 Hz, where
the 20 Hz force disturbance sets the noise floor; it is hidden in data without that disturbance
(a ripple strong enough to show through it locks the stage into its wells and makes the motion
aperiodic).

Ranges (``b_ax`` is the rigid axis' diagonal input gain, a modal acceleration per input unit):

============================  ============================================================
time_delay                    0.5-3 samples (a two-sample delay included)
actuator_lag                  first-order, cut-off 1.5-6 kHz (well above the 918/1031 Hz modes)
gain_error                    one random actuator, gain 0.90-0.97 or 1.03-1.10
sensor_crosstalk              random off-diagonal X, entries normal, std 1-4 %
mode_shift                    one flexible mode, frequency 2-6 % up or down, damping x 0.7-1.5
parasitic_stiffness           one rigid axis, suspension 8-25 Hz, damping 0.02-0.2
extra_mode                    1.2-2.8 kHz, damping 0.005-0.03, b and c_q random (|b| ~ the flexible modes')
friction                      one rigid axis, level 0.3-2 % of b_ax, velocity scale 1e-4-1e-3
force_ripple                  x or y axis, amplitude 2-5e-4 b_ax, pitch 4-7e-3 (stage units)
quantization                  resolution 0.5-2 x the measurement noise std of each output
============================  ============================================================
"""

from __future__ import annotations

import numpy as np
import realistic

from workbench import effects as fx
from workbench.models import paper_model

PERIODS = realistic.SHORT_PERIODS
LINEAR = ("time_delay", "actuator_lag", "gain_error", "sensor_crosstalk", "mode_shift", "parasitic_stiffness",
          "extra_mode")
NONLINEAR = ("friction", "force_ripple", "quantization")


def _sign(rng) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


def draw(effect: str, rng: np.random.Generator, kind: str) -> fx.Effect:
    """One hidden effect of the library, parameters drawn over the ranges of the module docstring."""
    model = paper_model()
    fs = realistic.CONFIGS[kind]["fs"]
    rigid = list(model.mode_names[:6])
    if effect == "time_delay":
        return fx.InputDelay(rng.uniform(0.5, 3.0) / fs)
    if effect == "actuator_lag":
        return fx.ActuatorLowpass(rng.uniform(1500.0, 6000.0))
    if effect == "gain_error":
        g = np.ones(6)
        g[rng.integers(6)] = 1.0 + _sign(rng) * rng.uniform(0.03, 0.10)
        return fx.ActuatorGainError(g)
    if effect == "sensor_crosstalk":
        return fx.SensorCrosstalk.random(rng.uniform(0.01, 0.04), rng)
    if effect == "mode_shift":
        return fx.ModeShift(str(rng.choice(["m1", "m2"])), frequency_scale=1.0 + _sign(rng) * rng.uniform(0.02, 0.06),
                            damping_scale=rng.uniform(0.7, 1.5))
    if effect == "parasitic_stiffness":
        return fx.ParasiticStiffness(str(rng.choice(rigid)), rng.uniform(8.0, 25.0), rng.uniform(0.02, 0.2))
    if effect == "extra_mode":
        b = rng.normal(0.0, 1.0, 6) * 1.0e5
        c = rng.normal(0.0, 1.0, 6) * 0.5
        return fx.ExtraMode(rng.uniform(1200.0, 2800.0), rng.uniform(0.005, 0.03), b, c)
    if effect == "friction":
        i = int(rng.integers(6))
        return fx.CoulombFriction(rigid[i], rng.uniform(0.003, 0.02) * model.b[i, i],
                                  float(10 ** rng.uniform(-4, -3)))
    if effect == "force_ripple":
        i = int(rng.integers(2))
        return fx.ForceRipple(rigid[i], rng.uniform(2e-4, 5e-4) * model.b[i, i], rng.uniform(4e-3, 7e-3))
    raise KeyError(effect)


def quantization(rng: np.random.Generator, kind: str, seed: int) -> fx.Effect:
    """Quantization 0.5-2 x each output's measurement-noise std (from a clean run's metadata)."""
    ds = realistic.dataset(kind, seed, period=PERIODS[kind])
    std = np.asarray(ds.metadata["noise_std"], float)
    return fx.Quantization(float(rng.uniform(0.5, 2.0)) * std)


def case(effects: tuple[str, ...], seed: int, kind: str):
    """``(dataset, hidden effects)``: the stage with ``effects`` hidden (``()`` for none)."""
    rng = np.random.default_rng(1000 + seed)
    hidden = []
    for e in effects:
        hidden.append(quantization(rng, kind, seed) if e == "quantization" else draw(e, rng, kind))
    quiet = "force_ripple" in effects    # a position ripple is masked by the 20 Hz disturbance (see above)
    ds = realistic.dataset(kind, seed, *hidden, period=PERIODS[kind],
                           disturbance=0.0 if quiet else realistic.DISTURBANCE_STD)
    return ds, tuple(hidden)


def true_response(hidden, f_hz, fs: float) -> np.ndarray:
    """ZOH response of the true (linear part of the) stage with ``hidden`` effects."""
    from workbench.stage import Stage

    lin = tuple(e for e in hidden if e.group in ("modal", "actuator"))
    return Stage().with_effects(*lin).linear_model().c2d(1.0 / fs).frequency_response(np.asarray(f_hz, float))


def frf_gap(G_model, G_true, f_hz, band=(1.0, 3000.0)) -> float:
    """Rms over the lines in ``band`` of ``||G_model - G_true||_F / ||G_true||_F``."""
    f = np.asarray(f_hz)
    sel = (f >= band[0]) & (f <= band[1])
    e = np.linalg.norm(G_model[sel] - G_true[sel], axis=(1, 2)) / np.linalg.norm(G_true[sel], axis=(1, 2))
    return float(np.sqrt(np.mean(e**2)))
