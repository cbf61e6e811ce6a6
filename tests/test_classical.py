"""The classical design: decoupling, per-axis PID + lead + low-pass and notches, searched for the specification.

One searched design of the paper's stage (a reduced budget) is checked against its
specification on the true stage; the notches against the modes the stage's own frequency
response shows on each decoupled axis (python-control); the discrete filters and the
assembled controller against python-control's discretisation of the continuous filters.
"""

from __future__ import annotations

import importlib.util
import json
import warnings
from pathlib import Path

import control as ct
import numpy as np
import pytest

from workbench.controllers.classical import Notch, classical_controller, derived_notches
from workbench.controllers.pole_placement import DesignWarning
from workbench.designs import classical
from workbench.errors import ControllerError
from workbench.interop import to_control
from workbench.models import paper_model
from workbench.specification import check_targets, missed
from workbench.stage import Stage

FS = 1e4
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def searched():
    """The classical design of the paper's stage, default specification, 120 evaluations (~4 s).

    At this budget with the notches at -6 dB (five: the default -12 dB adds x at 1031 Hz and y at
    918 Hz, whose search needs the full budget to leave its start)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rep = classical.design_report(paper_model(), fs=FS, max_evaluations=120, notch_threshold_db=-6.0)
    return rep, [w for w in caught if issubclass(w.category, DesignWarning)]


def _axis_response(K, model, f_hz) -> np.ndarray:
    """``(n_freq, n_axes)``: the controller's filter per decoupled axis, ``diag(-C_r B_r K(z))``,
    and the largest off-diagonal magnitude (0 for a decoupling controller)."""
    G0 = model.c_q[:, model.integrating()] @ model.b[model.integrating()]
    Kd = -G0[None] @ K.frequency_response(f_hz)
    off = np.abs(Kd - np.eye(G0.shape[0])[None] * Kd).max()
    return np.diagonal(Kd, axis1=1, axis2=2), off


def test_searched_design_meets_its_specification_on_the_true_stage(searched):
    rep, caught = searched
    K, spec = rep["controller"], rep["specification"]
    assert rep["search"].feasible and rep["search"].n_evaluations == 120
    verdicts = check_targets(Stage(), K, FS, spec)
    # a notch leaves the modes at their own damping (0.009): the one target this structure cannot meet
    assert [v.target for v in missed(verdicts)] == ["flexible_damping"]
    damping = next(v for v in verdicts if v.target == "flexible_damping")
    assert damping.value < 0.02
    assert [str(w.message).split(":")[0] for w in caught] == ["flexible_damping"]
    assert "misses the target by 0.09" in str(caught[0].message)
    # the stored crossover is reached on the stage: above the baseline's edge (~88 Hz without notches)
    assert spec.crossover_hz >= 100.0
    xo = np.array([v.value for v in verdicts if v.target == "crossover_hz"])
    assert xo >= 0.95 * spec.crossover_hz
    # without its notches the same loop is unstable on the stage
    loop = {**rep["targets"], "notches": ()}
    plain = classical_controller(paper_model(), FS, **{k: v for k, v in loop.items() if k != "notch_threshold_db"})
    bare = [v for v in check_targets(Stage(), plain, FS, spec) if v.target == "s_max_db"][0]
    assert not bare.met and "UNSTABLE" in bare.measured


def test_notches_sit_at_the_modes_each_axis_sees_and_cut_the_gain_there(searched):
    model = paper_model()
    # the modes each decoupled axis sees at -6 dB, from the stage's frequency response (python-control)
    sys = to_control(model)
    G0 = model.c_q[:, :6] @ model.b[:6]
    seen, seen_12 = set(), set()
    for k in model.indices("flexible"):
        f = float(model.frequency_hz[k])
        w = 2 * np.pi * f
        P = np.asarray(sys(1j * w)) @ np.linalg.inv(G0)            # decoupled plant at the mode
        flex_db = 20 * np.log10(np.abs(np.diagonal(P) + 1 / w**2) * w**2)   # its flexible part over the rigid line
        seen |= {(i, int(k)) for i in range(6) if flex_db[i] >= -6.0}
        seen_12 |= {(i, int(k)) for i in range(6) if flex_db[i] >= -12.0}
    assert {(n.axis, n.mode) for n in derived_notches(model, FS)} == seen_12      # the default threshold, -12 dB
    rep, _ = searched
    notches = [Notch(**n) for n in rep["targets"]["notches"]]
    assert {(n.axis, n.mode) for n in notches} == seen == {(2, 6), (2, 7), (3, 6), (3, 7), (4, 7)}
    K = rep["controller"]
    loop = {k: v for k, v in rep["targets"].items() if k not in ("notches", "notch_threshold_db")}
    plain = classical_controller(model, FS, **loop)
    for n in notches:
        fm = float(model.frequency_hz[n.mode])
        f = np.linspace(0.8 * fm, 1.2 * fm, 801)
        with_notch, off = _axis_response(K, model, f)
        assert off < 1e-9 * np.abs(with_notch).max()             # the controller decouples: diagonal filters
        without, _ = _axis_response(plain, model, f)
        cut_db = 20 * np.log10(np.abs(with_notch[:, n.axis]) / np.abs(without[:, n.axis]))
        # the axis's gain at the mode is cut by >= 10 dB, and the notch's own deepest point is within 5 % of it
        assert np.interp(fm, f, cut_db) <= -10.0
        z = np.exp(2j * np.pi * f / FS)
        num, den = n.discrete(FS)
        assert abs(f[np.argmin(np.abs(np.polyval(num, z) / np.polyval(den, z)))] / fm - 1) <= 0.05
    # axes that see no mode keep the plain loop's gain there
    f = np.array([918.4, 1031.5])
    a, _ = _axis_response(K, model, f)
    b, _ = _axis_response(plain, model, f)
    np.testing.assert_allclose(a[:, [0, 1, 5]], b[:, [0, 1, 5]], rtol=1e-9)


def test_discrete_notch_and_controller_match_python_control():
    dt = 1 / FS
    n = Notch(axis=0, mode=6, frequency_hz=900.0, zero_damping=0.01, pole_damping=0.2, pole_frequency_hz=980.0)
    w0 = 2 * np.pi * 900.0
    ref = ct.sample_system(ct.tf(*n.continuous()), dt, method="bilinear", prewarp_frequency=w0)
    f = np.geomspace(1.0, 4900.0, 400)
    z = np.exp(2j * np.pi * f * dt)
    num, den = n.discrete(FS)
    np.testing.assert_allclose(np.polyval(num, z) / np.polyval(den, z), ref(z), rtol=1e-8)
    # pre-warped: exact at the notch frequency; the continuous notch's depth there (zeta_z / zeta_p, skewed)
    s0 = 1j * w0
    cont = np.polyval(*[n.continuous()[0]], s0) / np.polyval(n.continuous()[1], s0)
    z0 = np.exp(1j * w0 * dt)
    assert np.polyval(num, z0) / np.polyval(den, z0) == pytest.approx(cont, rel=1e-9)
    # the assembled controller: -(C_r B_r)^-1 diag(C_i(z)), each C_i from the continuous filters written here
    model = paper_model()
    xo = np.array([80.0, 90.0, 100.0, 70.0, 75.0, 85.0])
    shape = dict(lead_ratio=3.0, integral_ratio=6.0, lowpass_ratio=7.0, lowpass_damping=0.5)
    notches = (n, Notch(axis=2, mode=6, frequency_hz=918.4, zero_damping=0.009, pole_damping=0.3),
               Notch(axis=2, mode=7, frequency_hz=1031.5, zero_damping=0.02, pole_damping=0.1))
    K = classical_controller(model, FS, xo, notches=notches, **shape)
    s = ct.tf("s")
    C = []
    for i, fc in enumerate(xo):
        wc = 2 * np.pi * fc
        a, wi, wl, zl = shape["lead_ratio"], wc / shape["integral_ratio"], shape["lowpass_ratio"] * wc, 0.5
        lead = wc**2 / a * (s * a / wc + 1) / (s / (a * wc) + 1)
        pid = lead * (s + wi) / s * wl**2 / (s**2 + 2 * zl * wl * s + wl**2)
        Ci = ct.sample_system(pid, dt, method="tustin")
        for m in notches:
            if m.axis == i:
                Ci = Ci * ct.sample_system(ct.tf(*m.continuous()), dt, method="bilinear",
                                           prewarp_frequency=2 * np.pi * m.frequency_hz)
        C.append(Ci(z))
    G0 = model.c_q[:, :6] @ model.b[:6]
    ref = -np.linalg.inv(G0)[None] * np.array(C).T[:, None, :]
    got = K.frequency_response(f)
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-9 * np.abs(ref).max())
    assert K.input_names == model.output_names and K.output_names == model.input_names and K.dt == dt


def test_cli_design_check_and_validate(tmp_path):
    from workbench.cli import main
    from workbench.controllers.files import load_controller_file

    out = tmp_path / "c.npz"
    # an explicit loop (no search): the notches cannot damp the modes, so --check names flexible_damping
    assert main(["design", "classical", "--model", "paper", "--out", str(out), "--target", "bandwidth_hz=70",
                 "--target", "s_max_db=7", "--target", "low_frequency_s_db=-22", "--check"]) == 1
    K, meta = load_controller_file(out)
    assert K.name == "classical 70 Hz" and meta["script"] == "classical"
    assert [(n["axis"], n["mode"]) for n in meta["targets"]["notches"]] == [(0, 7), (1, 6), (2, 6), (2, 7), (3, 6),
                                                                            (3, 7), (4, 7)]
    assert [v["target"] for v in meta["design_verdicts"] if v["met"] is False] == ["flexible_damping"]
    assert main(["validate", str(out), "--check", "--no-scan"]) == 1
    # without the damping target every stored target holds on the design model
    assert main(["design", "classical", "--model", "paper", "--out", str(out), "--target", "bandwidth_hz=70",
                 "--target", "s_max_db=7", "--target", "low_frequency_s_db=-22", "--target", "flexible_damping=null",
                 "--check"]) == 0
    assert main(["design", "classical", "--model", "paper", "--out", str(tmp_path / "x.npz"), "--target",
                 "lead_ratio=0.5"]) == 2
    assert not (tmp_path / "x.npz").exists()


def test_bad_input_is_named():
    m = paper_model()
    with pytest.raises(ControllerError, match="lead_ratio: expected a value >= 1, got 0.5"):
        classical.design_report(m, lead_ratio=0.5)
    with pytest.raises(TypeError, match="nonsense: not a classical target"):
        classical.design_report(m, nonsense=1)
    with pytest.raises(ControllerError, match="notches.axis: expected an index >= 0, got -1"):
        Notch(axis=-1, mode=6, frequency_hz=900.0, zero_damping=0.01, pole_damping=0.2)
    with pytest.raises(ControllerError, match="crossover_hz: expected one value or one per axis"):
        classical_controller(m, FS, [50.0, 60.0])
    with pytest.raises(ControllerError, match="notches.frequency_hz: expected below fs/2"):
        classical_controller(m, FS, 50.0, notches=[Notch(axis=0, mode=6, frequency_hz=6000.0, zero_damping=0.0,
                                                         pole_damping=0.2)])
    with pytest.raises(ControllerError, match="model: expected rigid-body modes"):
        classical.design_report(m.select(m.indices("flexible")), bandwidth_hz=50.0)
    assert derived_notches(m, 2000.0) == ()     # modes above 0.45 fs are not notched


def test_example_script_writes_the_design_out(tmp_path):
    spec = importlib.util.spec_from_file_location("design_classical", ROOT / "designs" / "classical.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rep = script.design_report(paper_model(), fs=FS, max_evaluations=20)
    s = rep["specification"]
    assert [v.name for v in s.variants] == ["payload +10 %"]
    # what the design predicted on its model holds on the true stage (the payload variant included)
    on_stage = check_targets(Stage(), rep["controller"], FS, s)
    assert {v.target for v in missed(on_stage)} == {v.target for v in missed(rep["verdicts"])}
    assert "flexible_damping" in {v.target for v in missed(on_stage)}
    assert {str(w.message).split(":")[0] for w in caught if issubclass(w.category, DesignWarning)} == \
        {v.target for v in missed(rep["verdicts"])}
    json.dumps(rep["targets"])
