"""Modal analysis: recover the paper's modes from arbitrary coordinates, criteria vs PBH, Hankel
approximations vs Gramians, reporting of what the modal class cannot express."""

import io
import json
import warnings
from contextlib import redirect_stdout

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench import ModalModel, StateSpaceModel, paper_model
from workbench.errors import ModalError, ModelError
from workbench.modal import ModalWarning, modal_criteria, modal_dict, modal_table, to_modal
from workbench.modal.criteria import _block, _gramian_hsv
from workbench.sections import add_modal_section


# -- helpers ------------------------------------------------------------------------------------
def balanced_statespace(modal: ModalModel) -> StateSpaceModel:
    """Block form in coordinates [q, q'/w] (w = 2 pi 10 Hz for rigid modes): a well-scaled start."""
    w = np.where(modal.omega > 0, modal.omega, 2 * np.pi * 10.0)
    s = np.ones(2 * modal.n_modes)
    s[1::2] = w
    return modal.to_statespace().transform(np.diag(s))


def random_transform(n: int, rng: np.random.Generator, spread: float = 1.0) -> np.ndarray:
    """Random similarity transform: orthogonal x diagonal (condition <= e^(2 spread)) x orthogonal."""
    q1, _ = np.linalg.qr(rng.standard_normal((n, n)))
    q2, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return q1 @ np.diag(np.exp(rng.uniform(-spread, spread, n))) @ q2


def rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


def frf_rel_error(G, G_ref) -> float:
    return float(np.max(np.linalg.norm(G - G_ref, axis=(1, 2)) / np.linalg.norm(G_ref, axis=(1, 2))))


def check_recovered(conv, truth: ModalModel, tol: float):
    m = conv.modal
    rig_t, rig = truth.indices("rigid"), m.indices("rigid")
    assert rig.size == rig_t.size
    flex_t, flex = truth.indices("flexible"), m.indices("flexible")
    assert flex.size == flex_t.size
    order = np.argsort(truth.omega[flex_t])
    flex_t = flex_t[order]
    np.testing.assert_allclose(m.omega[flex], truth.omega[flex_t], rtol=tol)
    np.testing.assert_allclose(m.zeta[flex], truth.zeta[flex_t], rtol=tol)
    # rigid modes directly: unit output columns, b rows, velocity columns
    for i, j in zip(rig, rig_t):
        np.testing.assert_allclose(m.c_q[:, i], truth.c_q[:, j], atol=tol)
        assert rel(m.b[i], truth.b[j]) < tol
        scale = np.linalg.norm(truth.b[j]) * max(np.linalg.norm(truth.c_v[:, j]), 1e-3 / (2 * np.pi * 10))
        assert np.linalg.norm(np.outer(m.c_v[:, i], m.b[i]) - np.outer(truth.c_v[:, j], truth.b[j])) < tol * scale
    # flexible modes through the scale-free products c_q b and c_v b
    for i, j in zip(flex, flex_t):
        for c, ct in ((m.c_q, truth.c_q), (m.c_v, truth.c_v)):
            assert rel(np.outer(c[:, i], m.b[i]), np.outer(ct[:, j], truth.b[j])) < tol


# -- the paper's model from arbitrary coordinates ----------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_paper_model_back_from_transformed_zoh_model(seed):
    pm = paper_model()
    rng = np.random.default_rng(seed)
    disc = balanced_statespace(pm).transform(random_transform(16, rng)).c2d(1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModalWarning)
        conv = to_modal(disc)
    m = conv.modal
    assert m.kinds == ("rigid",) * 6 + ("flexible",) * 2
    assert m.mode_names == ("x", "y", "z", "thx", "thy", "thz", "m1", "m2")
    # Table 1 and eqs. (24)-(25)
    np.testing.assert_allclose(m.frequency_hz[6:], [918.4, 1031.5], rtol=1e-6)
    np.testing.assert_allclose(m.zeta[6:], [0.0091, 0.0095], rtol=1e-6)
    np.testing.assert_array_equal(m.c_q[:, :6], np.eye(6))
    check_recovered(conv, pm, 1e-6)
    np.testing.assert_allclose(conv.complexity, 0, atol=1e-6)
    f = conv.f_hz
    assert frf_rel_error(m.frequency_response(f), pm.frequency_response(f)) < 1e-8
    assert conv.conversion_error < 1e-8


@pytest.mark.parametrize("seed", [3, 4])
def test_in_class_conversion_preserves_frf(seed):
    pm = paper_model()
    cont = balanced_statespace(pm).transform(random_transform(16, np.random.default_rng(seed)))
    conv = to_modal(cont, warn=False)
    f = np.geomspace(0.5, 2e4, 700)
    assert conv.conversion_error < 1e-9
    assert conv.exact and not conv.warnings
    assert frf_rel_error(conv.modal.frequency_response(f), cont.frequency_response(f)) < 1e-9
    assert frf_rel_error(conv.modal.frequency_response(f), pm.frequency_response(f)) < 1e-9


@st.composite
def modal_models(draw):
    r = draw(st.integers(0, 6))
    l = draw(st.integers(max(r, 1), 6))
    m = draw(st.integers(max(r, 1), 6))
    k_f = draw(st.integers(0 if r else 1, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    # flexible frequencies 20 Hz .. 3 kHz, at least 15 % apart
    f = np.sort(20 * np.exp(rng.uniform(0, np.log(150), k_f)))
    for i in range(1, k_f):
        f[i] = max(f[i], 1.15 * f[i - 1])
    zeta = np.exp(rng.uniform(np.log(2e-3), np.log(0.2), k_f))
    rows = np.sort(rng.choice(l, r, replace=False))
    c_q = np.zeros((l, r + k_f))
    c_q[rows, np.arange(r)] = 1.0
    c_v = np.zeros((l, r + k_f))
    if draw(st.booleans()):
        c_v[:, :r] = 1e-3 * rng.standard_normal((l, r))
    c_q[:, r:] = rng.standard_normal((l, k_f))
    c_v[:, r:] = rng.standard_normal((l, k_f)) / (2 * np.pi * f)
    b = rng.standard_normal((r + k_f, m)) * np.exp(rng.uniform(0, 8, (r + k_f, 1)))
    omega = np.concatenate([np.zeros(r), 2 * np.pi * f])
    zeta_all = np.concatenate([np.zeros(r), zeta])
    return ModalModel(omega, zeta_all, b, c_q, c_v), rng, draw(st.booleans())


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(modal_models())
def test_random_modal_models_round_trip(case):
    truth, rng, discrete = case
    ss = balanced_statespace(truth).transform(random_transform(2 * truth.n_modes, rng))
    conv = to_modal(ss.c2d(1e-4) if discrete else ss, warn=False)
    check_recovered(conv, truth, 1e-6)
    f = conv.f_hz
    err = frf_rel_error(conv.modal.frequency_response(f), truth.frequency_response(f))
    assert err < (1e-8 if discrete else 1e-9)
    if not discrete:
        assert conv.conversion_error < 1e-9


# -- outside the modal class: stated, not hidden -------------------------------------------------
def test_non_proportional_damping_reported_as_complexity():
    M = np.diag([1.0, 2.0])
    K = np.array([[3e4, -1e4], [-1e4, 2e4]])
    Dmp = np.array([[40.0, 0.0], [0.0, 0.5]])  # not a combination of M and K
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ Dmp]])
    B = np.vstack([np.zeros((2, 2)), Mi])
    ss = StateSpaceModel(A, B, np.hstack([np.eye(2), np.zeros((2, 2))]), np.zeros((2, 2)))
    with pytest.warns(ModalWarning, match="complex input shape"):
        conv = to_modal(ss)
    assert np.all(conv.complexity > 1e-3)
    f = conv.f_hz
    actual = frf_rel_error(conv.modal.frequency_response(f), ss.frequency_response(f))
    assert conv.conversion_error == pytest.approx(actual, rel=1e-9)
    assert 1e-4 < conv.conversion_error < 1.0
    # proportional damping (D = a M + b K) is exactly in the class
    ss_p = StateSpaceModel(np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ (2 * M + 1e-3 * K)]]),
                           B, ss.C, ss.D)
    conv_p = to_modal(ss_p, warn=False)
    assert conv_p.conversion_error < 1e-10 and np.all(conv_p.complexity < 1e-8)


def test_unstable_flexible_pole_converted_and_warned():
    truth = ModalModel([0.0, 2 * np.pi * 300], [0.0, -0.02], [[1.0, 0.5], [0.3, 2.0]],
                       [[1.0, 0.2], [0.0, -0.4]], [[0.0, 1e-4], [0.0, 0.0]])
    with pytest.warns(ModalWarning, match="unstable"):
        conv = to_modal(truth.to_statespace())
    assert any("unstable" in w for w in conv.warnings)
    np.testing.assert_allclose(conv.modal.zeta[1], -0.02, rtol=1e-9)
    assert conv.conversion_error < 1e-9


def test_overdamped_pair_and_single_real_pole():
    over = ModalModel([0.0, 2 * np.pi * 50], [0.0, 2.5], [[1.0, 0.0], [0.4, 1.0]],
                      [[1.0, 0.3], [0.0, 1.0]], [[0.0, 0.0], [0.0, 1e-3]], kinds=["rigid", "real"])
    conv = to_modal(over.to_statespace(), warn=False)
    assert conv.modal.kinds == ("rigid", "real")
    np.testing.assert_allclose([conv.modal.omega[1], conv.modal.zeta[1]], [2 * np.pi * 50, 2.5], rtol=1e-9)
    assert conv.conversion_error < 1e-9 and not conv.warnings
    # a first-order lag beside a double integrator: exact, through a cancelled-pole block
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -200.0]])
    ss = StateSpaceModel(A, [[0.0, 0.0], [1.0, 0.5], [0.0, 1.0]], [[1.0, 0.0, 0.0], [0.0, 0.0, 3.0]], np.zeros((2, 2)))
    with pytest.warns(ModalWarning, match="cancelled pole"):
        conv = to_modal(ss)
    assert conv.modal.kinds == ("rigid", "real")
    np.testing.assert_allclose([conv.modal.omega[1], conv.modal.zeta[1]], [200.0, 1.0])
    assert conv.conversion_error < 1e-12
    crit = modal_criteria(conv.modal)
    assert crit.pbh_controllable.all() and not crit.pbh_observable[1] and crit.paper_observable[1]


def test_near_rigid_cluster_projected_with_error():
    pm = paper_model()
    ss = pm.to_statespace()
    A = ss.A.copy()
    for i in range(6):  # parasitic stiffness of 0.05 Hz on every rigid mode (an identified cluster)
        A[2 * i + 1, 2 * i] = -(2 * np.pi * 0.05) ** 2
    near = StateSpaceModel(A, ss.B, ss.C, ss.D)
    with pytest.warns(ModalWarning, match="rigid cluster is not exactly"):
        conv = to_modal(near, rigid_tol_hz=1.0)
    assert conv.modal.kinds.count("rigid") == 6
    f = conv.f_hz
    assert conv.rigid_error == pytest.approx(frf_rel_error(
        conv.modal.select(range(6)).frequency_response(f), StateSpaceModel(
            A[:12, :12], ss.B[:12], ss.C[:, :12], ss.D).frequency_response(f)), rel=1e-6)
    assert 1e-6 < conv.rigid_error < 1e-2  # (0.05 / f_min)^2 at the grid's lower end
    np.testing.assert_allclose(conv.modal.b[:6], pm.b[:6], rtol=1e-9)


# -- errors ---------------------------------------------------------------------------------------
def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ModelError, match="A: expected finite"):
        to_modal(StateSpaceModel([[np.nan]], [[1.0]], [[1.0]], [[0.0]]))
    with pytest.raises(ModelError, match="B: expected shape"):
        to_modal(StateSpaceModel(np.zeros((2, 2)), np.ones((3, 1)), np.ones((1, 2)), [[0.0]]))
    with pytest.raises(ModalError, match="model: expected a StateSpaceModel"):
        to_modal(np.eye(2))
    ss = paper_model().to_statespace()
    with pytest.raises(ModalError, match="f_hz: expected finite"):
        to_modal(ss, f_hz=[1.0, np.nan])
    with pytest.raises(ModalError, match="f_hz: expected a non-empty grid"):
        to_modal(ss, f_hz=[-1.0, 2.0])
    with pytest.raises(ModalError, match="normalize"):
        to_modal(ss, normalize="mass")
    with pytest.raises(ModalError, match="rigid_tol_hz"):
        to_modal(ss, rigid_tol_hz=-1)
    with pytest.raises(ModalError, match="modal: expected a ModalModel"):
        modal_criteria(ss)
    with pytest.raises(ModalError, match="band_hz"):
        modal_criteria(paper_model(), band_hz=(10.0, 1.0))


# -- controllability / observability --------------------------------------------------------------
def kalman_rank(modal: ModalModel, observe: bool = False) -> int:
    A, B, C = _block(modal, list(range(modal.n_modes)))
    n = A.shape[0]
    if observe:
        A, B = A.T, C.T
    blocks, X = [], B / np.linalg.norm(B)
    for _ in range(n):
        blocks.append(X)
        X = A @ X / np.linalg.norm(A, 2)
    return int(np.linalg.matrix_rank(np.hstack(blocks), tol=1e-9 * np.linalg.norm(np.hstack(blocks), 2)))


def test_paper_model_criteria_and_pbh_agree():
    crit = modal_criteria(paper_model())
    assert crit.paper_verdict == {"controllable": True, "observable": True}
    assert crit.pbh_verdict == {"controllable": True, "observable": True}
    assert not crit.notes
    assert all(r["rank_controllability"] == 16 and r["rank_observability"] == 16 for r in crit.pbh)
    assert [r["modes"] for r in crit.pbh] == [["x", "y", "z", "thx", "thy", "thz"], ["m1"], ["m2"]]


def two_flex(b2, f2=120.0, c2=(0.5, 1.0)):
    return ModalModel(2 * np.pi * np.array([100.0, f2]), [0.02, 0.03], [[1.0, 2.0], b2],
                      [[1.0, c2[0]], [0.2, c2[1]]], np.zeros((2, 2)))


def test_parallel_b_distinct_modes_paper_says_no_pbh_says_yes():
    m = two_flex([2.0, 4.0])
    crit = modal_criteria(m)
    assert not crit.paper_controllable.any()
    assert crit.pbh_controllable.all() and crit.controllable
    assert kalman_rank(m) == 4
    assert any("stricter than needed" in n for n in crit.notes)
    # the same two rows on one eigenvalue: both say not controllable
    same = two_flex([2.0, 4.0], f2=100.0)
    same = ModalModel(same.omega, [0.02, 0.02], same.b, same.c_q, same.c_v)
    crit = modal_criteria(same)
    assert not crit.paper_controllable.any() and not crit.pbh_controllable.all()
    assert kalman_rank(same) == 2  # the two modes act as one


def test_zero_vectors_and_velocity_only_rigid_output():
    crit = modal_criteria(two_flex([0.0, 0.0]))
    assert list(crit.paper_controllable) == [True, False] == list(crit.pbh_controllable)
    crit = modal_criteria(two_flex([1.0, 0.0], c2=(0.0, 0.0)))
    assert list(crit.paper_observable) == [True, False] == list(crit.pbh_observable)
    assert kalman_rank(two_flex([1.0, 0.0], c2=(0.0, 0.0)), observe=True) == 2
    # a rigid mode seen only through its velocity: Lemma 2 holds, PBH does not
    rig = ModalModel([0.0, 2 * np.pi * 100], [0.0, 0.02], [[1.0, 0.0], [0.0, 1.0]],
                     [[0.0, 1.0], [0.0, 0.5]], [[1.0, 0.0], [0.0, 0.0]])
    crit = modal_criteria(rig)
    assert crit.paper_observable[0] and not crit.pbh_observable[0] and crit.pbh_observable[1]
    assert kalman_rank(rig, observe=True) == 3
    # dependent rigid rows
    dep = ModalModel([0.0, 0.0], [0.0, 0.0], [[1.0, 2.0], [2.0, 4.0]], np.eye(2), np.zeros((2, 2)))
    crit = modal_criteria(dep)
    assert not crit.paper_controllable.any() and not crit.pbh_controllable.any()


def test_hankel_approximation_against_gramians():
    pm = paper_model()
    crit = modal_criteria(pm)
    for i in (6, 7):
        # gamma_i vs the exact Hankel singular values of the mode's own block
        assert crit.hankel[i] == pytest.approx(crit.hankel_block[i], rel=0.01)
        hsv = _gramian_hsv(*_block(pm, [i]))
        assert hsv[1] <= crit.hankel[i] * 1.01 and crit.hankel[i] <= hsv[0] * 1.01
        # ... and of the flexible subsystem: the two modes couple through shared inputs and
        # outputs (118 Hz apart, bandwidths ~ 17-20 Hz), which moves the values by a few percent
        assert crit.hankel[i] == pytest.approx(crit.hankel_subsystem[i], rel=0.05)
    # exact companion-form controllability Gramian: diag(|b|^2 / (4 zeta w^3), |b|^2 / (4 zeta w))
    import scipy.linalg

    ss = pm.select([6]).to_statespace()
    P = scipy.linalg.solve_continuous_lyapunov(ss.A, -ss.B @ ss.B.T)
    w, z, nb2 = pm.omega[6], pm.zeta[6], np.sum(pm.b[6] ** 2)
    np.testing.assert_allclose(P, np.diag([nb2 / (4 * z * w**3), nb2 / (4 * z * w)]), rtol=1e-9, atol=1e-12 * P.max())


def test_band_h2_matches_direct_integration():
    pm = paper_model()
    crit = modal_criteria(pm, band_hz=(2.0, 2000.0))
    w = 2 * np.pi * np.union1d(np.geomspace(2.0, 2000.0, 20001), np.linspace(880, 1080, 20001))
    G = pm.mode_contributions(w / (2 * np.pi))
    direct = np.sqrt(np.trapezoid(np.sum(np.abs(G) ** 2, axis=(2, 3)), w, axis=1) / np.pi)
    np.testing.assert_allclose(crit.h2_band, direct, rtol=2e-3)


# -- table, JSON, CLI, figures, report ------------------------------------------------------------
def test_table_and_dict():
    pm = paper_model()
    text = modal_table(pm)
    assert "| m1 | flexible | 918.4 | 0.0091 |" in text and "| m2 | flexible | 1032 | 0.0095 |" in text
    assert "7.713e+05" in text  # eq. (24), b_y
    d = modal_dict(pm)
    assert [m["kind"] for m in d["modes"]] == ["rigid"] * 6 + ["flexible"] * 2
    assert d["paper_criteria"] == d["pbh"] == {"controllable": True, "observable": True}
    json.dumps(d)


def test_cli_json_and_plots(tmp_path):
    from workbench.cli import main

    pm = paper_model()
    disc = balanced_statespace(pm).transform(random_transform(16, np.random.default_rng(7))).c2d(1e-4)
    path = tmp_path / "model.npz"
    try:
        from workbench.modelfile import save_model
    except ImportError:
        np.savez(path, A=disc.A, B=disc.B, C=disc.C, D=disc.D, dt=disc.dt)
    else:
        save_model(path, disc)
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["modal", str(path), "--json", "--plots", str(tmp_path / "figs")]) == 0
    out = json.loads(buf.getvalue())
    assert set(out) >= {"modes", "paper_criteria", "pbh", "conversion_error"}
    modes = out["modes"]
    assert set(modes[0]) >= {"kind", "frequency_hz", "damping_ratio", "b", "c_q", "c_v", "complexity",
                             "hankel", "controllable", "observable"}
    flex = [m for m in modes if m["kind"] == "flexible"]
    np.testing.assert_allclose([m["frequency_hz"] for m in flex], [918.4, 1031.5], rtol=1e-6)
    assert out["conversion_error"] < 1e-8 and out["pbh"]["controllable"]
    for name in ("modal_superposition.png", "modal_poles.png"):
        assert (tmp_path / "figs" / name).read_bytes()[:4] == b"\x89PNG"
    assert main(["modal", str(tmp_path / "missing.npz")]) == 2


def test_superposition_figure_and_report_section(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from workbench.plots.modal import mode_superposition, pole_map

    pm = paper_model()
    fig = mode_superposition(pm, output="y")
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert labels == ["y (rigid)", "m1 (flexible, 918.4 Hz)", "m2 (flexible, 1031.5 Hz)", "sum"]
    total = fig.axes[0].get_lines()[-1].get_ydata()
    parts = [ln.get_ydata() for ln in fig.axes[0].get_lines()[:-1]]
    assert np.all(total <= np.sum(parts, axis=0) * (1 + 1e-12))  # |sum| <= sum of |parts|
    assert len(pole_map(pm).axes[0].get_lines()) >= 1

    from workbench.report import Report

    rep = Report("modal")
    conv = to_modal(pm)
    f = np.geomspace(1, 3000, 200)
    frf = (f, pm.to_statespace().frequency_response(f))
    paths = add_modal_section(rep, conv, modal_criteria(conv.modal), frf=frf, out_dir=tmp_path)
    assert len(paths) == 3 and all(p.read_bytes()[:4] == b"\x89PNG" for p in paths)
    rep.write(tmp_path / "report")
    md = (tmp_path / "report" / "index.md").read_text()
    assert "PBH" in md and "918.4" in md and "7.713e+05" in md


# -- discrete models with poles near z = 0 (input delay, fast dynamics) --------------------------
def zoh_with_fractional_delay(modal: ModalModel, dt: float, tau: float) -> StateSpaceModel:
    """Exact ZOH of ``modal`` with a common input delay ``0 < tau < dt``: state augmented by u[k-1]."""
    import scipy.linalg

    ss = modal.to_statespace()
    n, m = ss.n_states, ss.n_inputs

    def phi_gamma(h):
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = ss.A, ss.B
        E = scipy.linalg.expm(M * h)
        return E[:n, :n], E[:n, n:]

    P0, G0 = phi_gamma(dt - tau)  # u[k] acts over the last dt - tau of the sample
    Pt, Gt = phi_gamma(tau)  # u[k-1] over the first tau
    A = np.block([[P0 @ Pt, P0 @ Gt], [np.zeros((m, n + m))]])
    B = np.vstack([G0, np.eye(m)])
    C = np.hstack([ss.C, np.zeros((ss.n_outputs, m))])
    return StateSpaceModel(A, B, C, ss.D, dt)


def test_fast_pole_pair_split_off_and_folded_into_d():
    rng = np.random.default_rng(4)
    truth = paper_model()
    zoh = truth.to_statespace().c2d(1e-4)
    n, m, l = zoh.n_states, zoh.n_inputs, zoh.n_outputs
    Af = np.diag([-0.01, 0.02])
    Bf, Cf = 1e-6 * rng.standard_normal((2, m)), rng.standard_normal((l, 2))
    A = np.block([[zoh.A, np.zeros((n, 2))], [np.zeros((2, n)), Af]])
    T = random_transform(n + 2, rng, 0.5)
    ss = StateSpaceModel(A, np.vstack([zoh.B, Bf]), np.hstack([zoh.C, Cf]), zoh.D, 1e-4).transform(T)
    with pytest.raises(ModelError, match="negative real axis"):
        ss.d2c()
    with pytest.warns(ModalWarning, match=r"2 poles with \|z\| < 0.05 .* folded into D"):
        conv = to_modal(ss)
    np.testing.assert_allclose(np.sort(conv.fast_poles.real), [-0.01, 0.02], atol=1e-9)
    check_recovered(conv, truth, 1e-6)
    # D is the fast pair's DC value (to the rounding of the split, relative to the whole model)
    assert rel(conv.modal.D, Cf @ np.linalg.solve(np.eye(2) - Af, Bf)) < 1e-3
    # the error is measured against the discrete model itself and is what the fold lost
    g = conv.f_hz
    direct = frf_rel_error(conv.modal.to_statespace().c2d(1e-4).frequency_response(g), ss.frequency_response(g))
    assert conv.conversion_error == pytest.approx(direct, rel=1e-6)
    assert conv.conversion_error > 1e-3  # the fast pair is not a constant: not hidden
    with pytest.raises(ModalError, match="2 poles with .* fast_poles='fold'"):
        to_modal(ss, fast_poles="raise", warn=False)
    with pytest.raises(ModalError, match="raise fast_pole_tol"):
        to_modal(ss, fast_pole_tol=0.005, warn=False)
    with pytest.raises(ModalError, match="fast_pole_tol: expected"):
        to_modal(ss, fast_pole_tol=1.5)


def test_fractional_input_delay_zoh_converts():
    truth = paper_model()
    dt = 1e-4
    ss = zoh_with_fractional_delay(truth, dt, 0.5 * dt).transform(random_transform(22, np.random.default_rng(5), 0.3))
    conv = to_modal(ss, warn=False)
    assert conv.fast_poles.size == 6 and np.all(np.abs(conv.fast_poles) < 1e-6)
    assert any("6 poles with |z| < 0.05" in w for w in conv.warnings)
    m = conv.modal
    flex, flex_t = m.indices("flexible"), truth.indices("flexible")
    np.testing.assert_allclose(m.omega[flex], truth.omega[flex_t], rtol=1e-6)
    np.testing.assert_allclose(m.zeta[flex], truth.zeta[flex_t], rtol=1e-6)
    for i, j in zip(m.indices("rigid"), truth.indices("rigid")):
        np.testing.assert_allclose(m.c_q[:, i], truth.c_q[:, j], atol=1e-9)
        assert rel(m.b[i], truth.b[j]) < 1e-3
    # the same model without the delay converts exactly: the delay is what the error reports
    assert to_modal(truth.to_statespace().c2d(dt), warn=False).conversion_error < 1e-8
    assert conv.conversion_error > 1e-3
