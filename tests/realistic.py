"""Closed-loop datasets that look like a real stage's, built with the project's own API.

Two conditions (the paper's stage, 6 orthogonal experiments of 5 periods, the first dropped
as transient):

* ``"a"``: 8 kHz, random-odd multisine, 4000-sample periods (2 Hz lines), 40 Hz loop;
* ``"b"``: 12 kHz, full multisine (no detection lines), 6000-sample periods, 60 Hz loop.

Both add white measurement noise of 9 % of each output's rms and a first-order 20 Hz force
disturbance at the plant input whose level makes the per-period SNR of ``y`` about 1 below
20 Hz (the SNR of ``u`` there is far lower: in closed loop ``u``'s noise is the feedback image
of ``y``'s). The excitation is shaped with the inverse closed-loop gain, so its amplitude
rises with frequency (up to ``max_ratio``).

:func:`measure` compares a fitted model with the true stage (rigid ``b``, flexible modes,
z-scores, FRF errors against the true response in 1-20 Hz and 20 Hz-3 kHz).
"""

from __future__ import annotations

import numpy as np

from workbench.effects import ForceDisturbance
from workbench.experiment import ExperimentConfig, run_experiment
from workbench.stage import Stage

#: Stationary std of the force disturbance (input units) giving a per-period y SNR near 1 below 20 Hz.
DISTURBANCE_STD = 1e-4
DISTURBANCE_HZ = 20.0
NOISE = 0.09

CONFIGS = {
    "a": dict(fs=8000.0, period=4000, band=(2.0, 3500.0), grid="random-odd", bandwidth_hz=40.0),
    "b": dict(fs=12000.0, period=6000, band=(2.0, 4000.0), grid="full", bandwidth_hz=60.0),
}


#: Shorter periods (4 Hz lines on "a", 8 Hz on "b") at the same rates, grids, loops, noise,
#: disturbance and excitation shape: the conditions of ``CONFIGS`` at a fraction of the cost (for
#: statistics over many realizations; ``tests/test_sml.py`` checks that the conditions hold).
SHORT_PERIODS = {"a": 2000, "b": 1500}


def config(kind: str = "a", *, n_periods: int = 5, noise: float = NOISE, period: int | None = None) -> ExperimentConfig:
    """The :class:`ExperimentConfig` of condition ``kind`` (``"a"`` or ``"b"``), optionally with
    another ``period`` (samples)."""
    settings = dict(CONFIGS[kind], **({} if period is None else dict(period=int(period))))
    return ExperimentConfig(n_periods=n_periods, n_transient=1, noise=noise, **settings)


def stage(*effects, disturbance: float = DISTURBANCE_STD) -> Stage:
    """The paper's stage with the force disturbance and any further ``effects``."""
    st = Stage()
    if disturbance > 0:
        st = st.with_effects(ForceDisturbance(std=disturbance, cutoff_hz=DISTURBANCE_HZ))
    return st.with_effects(*effects) if effects else st


def dataset(kind: str = "a", seed: int = 0, *effects, n_periods: int = 5, noise: float = NOISE,
            disturbance: float = DISTURBANCE_STD, period: int | None = None):
    """A realistic closed-loop dataset of condition ``kind`` (see the module docstring)."""
    return run_experiment(stage(*effects, disturbance=disturbance),
                          config(kind, n_periods=n_periods, noise=noise, period=period), rng=seed)


def true_response(f_hz, fs: float, true_stage: Stage | None = None) -> np.ndarray:
    """ZOH response of the true (linear) stage at ``f_hz``."""
    st = Stage() if true_stage is None else true_stage
    return st.linear_model().c2d(1.0 / fs).frequency_response(np.asarray(f_hz, float))


def measure(model, std: dict | None, fs: float, f_hz=None) -> dict:
    """Errors of a fitted :class:`~workbench.models.ModalModel` against the true stage.

    Parameters
    ----------
    model : ModalModel
        Fitted model with unit rigid output columns (the fit's default).
    std : dict or None
        ``modal_std_arrays``-style standard deviations (``b``, ``omega``, ``zeta``).
    fs : float
    f_hz : array_like, optional
        Lines for the FRF errors (default 2 Hz spacing to 3 kHz).

    Returns
    -------
    dict
        ``b_worst`` (worst rigid-b entry error over the largest entry), ``b_diag`` (relative
        errors of the diagonal), ``b_diag_z`` (in standard deviations), ``frf_1_20``,
        ``frf_20_3k`` (median relative FRF error vs the truth), ``f_err``, ``zeta_err``
        (relative, per flexible mode) and ``f_z``, ``zeta_z``.
    """
    from workbench.models import paper_model

    truth = paper_model()
    rig_t, rig = truth.indices("rigid"), model.indices("rigid")
    Bt = truth.c_q[:, rig_t] @ truth.b[rig_t]
    B = model.c_q[:, rig] @ model.b[rig]
    out = dict(b_worst=float(np.max(np.abs(B - Bt)) / np.max(np.abs(Bt))),
               b_diag=(np.diag(B) - np.diag(Bt)) / np.diag(Bt))
    if std is not None:
        sb = np.asarray(std["b"])[rig]
        out["b_diag_z"] = (np.diag(B) - np.diag(Bt)) / np.maximum(np.diag(sb), 1e-300)
    f = np.arange(2.0, 3000.0 + 1, 2.0) if f_hz is None else np.asarray(f_hz, float)
    Gt = true_response(f, fs)
    G = model.to_statespace().c2d(1.0 / fs).frequency_response(f)
    e = np.linalg.norm(G - Gt, axis=(1, 2)) / np.linalg.norm(Gt, axis=(1, 2))
    out["frf_1_20"] = float(np.median(e[(f >= 1) & (f <= 20)]))
    out["frf_20_3k"] = float(np.median(e[(f > 20) & (f <= 3000)]))
    ft, zt = truth.frequency_hz[truth.indices("flexible")], truth.zeta[truth.indices("flexible")]
    fl = model.indices("flexible")
    fm, zm = model.frequency_hz[fl], model.zeta[fl]
    order = [int(np.argmin(np.abs(fm - x))) for x in ft]
    fm, zm = fm[order], zm[order]
    out["f_err"] = (fm - ft) / ft
    out["zeta_err"] = (zm - zt) / zt
    if std is not None:
        sf = np.asarray(std["omega"])[fl][order] / (2 * np.pi)
        sz = np.asarray(std["zeta"])[fl][order]
        out["f_z"] = (fm - ft) / np.maximum(sf, 1e-300)
        out["zeta_z"] = (zm - zt) / np.maximum(sz, 1e-300)
    return out
