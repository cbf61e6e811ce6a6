"""The fast numerics of the identification against their plain definitions.

Each fast path (Hankel Gram from lag correlations, FIR projection by conjugate gradients on
length-2p FFTs, resolvent by eigendecomposition, B/D normal equations from Kronecker sums) is
compared with a second, direct computation of the same quantity.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.errors import IdentificationError
from workbench.identify import _bd, _hankel, _projection
from workbench.identify._projection import project_onto_excitation


def _stacked_hankel(w, m, i, circulant):
    """``[U_f; U_p; Y_p; Y_f]`` formed explicitly, experiments' columns side by side."""
    blocks = []
    for x in w:
        Hu = _hankel._block_hankel(x[:, :m], 2 * i, circulant)
        Hy = _hankel._block_hankel(x[:, m:], 2 * i, circulant)
        mi, li = Hu.shape[0] // 2, Hy.shape[0] // 2
        blocks.append(np.vstack([Hu[mi:], Hu[:mi], Hy[:li], Hy[li:]]))
    return np.hstack(blocks)


@pytest.mark.parametrize("rows,c", [(2, 1), (6, 3), (10, 5)])
def test_circulant_hankel_gram_equals_explicit_product(rows, c):
    x = np.random.default_rng(rows * 10 + c).standard_normal((257, c)) + 3.0
    H = _hankel._block_hankel(x, rows, True)
    G = _hankel._circulant_hankel_gram(x, rows)
    np.testing.assert_allclose(G, H @ H.T, rtol=0, atol=1e-12 * np.abs(H @ H.T).max())


@pytest.mark.parametrize("T,rows", [(256, 7), (257, 7), (40, 2), (41, 12)])
def test_hankel_gram_from_spectra_equals_explicit_products(T, rows):
    """Odd and even record lengths (the Nyquist line counts once for even T); an offset so
    that the wrap-around and edge terms matter."""
    w = np.random.default_rng(T + rows).standard_normal((3, T, 4)) + 2.0
    Wf = np.fft.rfft(w, axis=1)
    G = _hankel._hankel_gram_from_spectra(w, Wf, rows)
    ref = sum(_hankel._block_hankel(x, rows, False) @ _hankel._block_hankel(x, rows, False).T for x in w)
    np.testing.assert_allclose(G, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("circulant", [False, True])
def test_lq_gram_path_and_explicit_hankel_path_agree(monkeypatch, circulant):
    rng = np.random.default_rng(3)
    m, l, i = 2, 3, 4
    u = rng.standard_normal((2, 400, m))
    y = np.cumsum(u @ rng.standard_normal((m, l)), axis=1) * 0.05 + 0.1 * rng.standard_normal((2, 400, l))
    w = np.concatenate([u, y], axis=2)
    H = _stacked_hankel(w, m, i, circulant)
    L_gram = _hankel._lq(w, m, i, circulant, False)
    # force the explicit Hankel path (second Cholesky-QR pass on the formed Hankel matrices)
    monkeypatch.setattr(_hankel, "GRAM_MIN_DIAGONAL_RATIO", 2.0)
    L_qr = _hankel._lq(w, m, i, circulant, False)
    scale = np.abs(H @ H.T).max()
    for L in (L_gram, L_qr):
        assert np.allclose(np.triu(L, 1), 0.0)
        np.testing.assert_allclose(L @ L.T, H @ H.T, rtol=0, atol=1e-11 * scale)
    # same factor up to the signs of its columns
    np.testing.assert_allclose(np.abs(L_gram), np.abs(L_qr), rtol=0, atol=1e-9 * np.sqrt(scale))


def test_lq_falls_back_on_noise_free_data():
    """A rank-deficient Hankel matrix (noise-free y = G u) is factored without the Gram path."""
    rng = np.random.default_rng(4)
    u = rng.standard_normal((1, 600, 1))
    y = np.zeros_like(u)
    for t in range(1, 600):
        y[0, t] = 0.9 * y[0, t - 1] + u[0, t - 1]
    w = np.concatenate([u, y], axis=2)
    H = _stacked_hankel(w, 1, 5, False)
    L = _hankel._lq(w, 1, 5, False, False)
    np.testing.assert_allclose(L @ L.T, H @ H.T, rtol=0, atol=1e-10 * np.abs(H @ H.T).max())


def test_fir_projection_by_conjugate_gradients_equals_the_direct_solve(monkeypatch):
    rng = np.random.default_rng(5)
    E, n, nr, p = 2, 3000, 2, 60
    r = rng.standard_normal((E, n, nr))
    r[:, 1:] += 0.5 * r[:, :-1]  # coloured: the Gram is not a multiple of the identity
    h_true = rng.standard_normal((p, nr, 3)) * np.exp(-np.arange(p) / 15.0)[:, None, None]
    z = np.stack([sum(np.concatenate([np.zeros((a, nr)), r[e, : n - a]]) @ h_true[a] for a in range(p))
                  for e in range(E)])
    z += 0.1 * rng.standard_normal(z.shape)
    direct, info_d = project_onto_excitation(r, z, p)
    assert info_d["cg_iterations"] == 0
    monkeypatch.setattr(_projection, "DIRECT_FIR_PARAMETERS", 0)
    cg, info_cg = project_onto_excitation(r, z, p)
    assert info_cg["cg_iterations"] > 0
    np.testing.assert_allclose(cg, direct, rtol=0, atol=1e-6 * np.abs(direct).max())
    # and the projection is a least-squares one: the residual is orthogonal to the regressors
    res = z - direct
    for a in (0, p // 2, p - 1):
        shifted = np.concatenate([np.zeros((E, a, nr)), r[:, : n - a]], axis=1)
        assert np.abs(np.einsum("eti,etj->ij", shifted, res)).max() < 1e-8 * np.abs(z).max() * n


def test_fir_projection_rejects_an_excitation_without_full_rank(monkeypatch):
    r = np.zeros((1, 2000, 2))
    r[0, :, 0] = np.random.default_rng(6).standard_normal(2000)
    r[0, :, 1] = r[0, :, 0]  # two identical channels
    monkeypatch.setattr(_projection, "DIRECT_FIR_PARAMETERS", 0)
    with pytest.raises(IdentificationError, match="r:"):
        project_onto_excitation(r, r.copy(), 50)


def _clustered_model(rng, n_rigid=3, n_flex=2):
    """Discrete model with near-coincident poles at z ~ 1 and lightly damped pairs."""
    poles = []
    for k in range(n_rigid):
        poles += [np.exp(1e-4 * (-1e-3 + 1j * (k + 1) * 1e-2)), np.exp(1e-4 * (-1e-3 - 1j * (k + 1) * 1e-2))]
    for f in np.linspace(900, 1100, n_flex):
        s = 2 * np.pi * f * (-0.01 + 1j)
        poles += [np.exp(1e-4 * s), np.exp(1e-4 * s.conjugate())]
    n = len(poles)
    # real block-diagonal form, then a random similarity
    blocks = np.zeros((n, n))
    for k in range(0, n, 2):
        p = poles[k]
        blocks[k : k + 2, k : k + 2] = [[p.real, p.imag], [-p.imag, p.real]]
    T = rng.standard_normal((n, n)) + 3 * np.eye(n)
    return np.linalg.solve(T, blocks @ T), rng.standard_normal((4, n))


def test_resolvent_by_eigendecomposition_equals_the_solve(monkeypatch):
    rng = np.random.default_rng(7)
    A, C = _clustered_model(rng)
    z = np.exp(2j * np.pi * np.linspace(1e-4, 0.49, 777))
    fast = _bd._resolvent_rows(A, C, z)
    monkeypatch.setattr(_bd, "RESOLVENT_EIG_MAX_CONDITION", 0.0)
    slow = _bd._resolvent_rows(A, C, z)
    direct = np.stack([C @ np.linalg.inv(zk * np.eye(A.shape[0]) - A) for zk in z[::50]])
    np.testing.assert_allclose(slow[::50], direct, rtol=1e-10, atol=1e-10 * np.abs(direct).max())
    np.testing.assert_allclose(fast, slow, rtol=1e-8, atol=1e-8 * np.abs(slow).max())


@pytest.mark.parametrize("feedthrough", [True, False])
@pytest.mark.parametrize("transient", [0, 1])
def test_bd_normal_equations_equal_the_stacked_least_squares(feedthrough, transient):
    """The Kronecker-sum normal equations give the weighted least-squares solution of the
    stacked complex rows (B, D and the per-experiment transient states)."""
    rng = np.random.default_rng(8 + 2 * transient + feedthrough)
    A, C = _clustered_model(rng, n_rigid=1, n_flex=1)
    n, l, m, E = A.shape[0], C.shape[0], 3, 2
    K = 300
    z = np.exp(2j * np.pi * np.sort(rng.uniform(0.001, 0.49, K)))
    U = rng.standard_normal((E, K, m)) + 1j * rng.standard_normal((E, K, m))
    Y = rng.standard_normal((E, K, l)) + 1j * rng.standard_normal((E, K, l))
    w = rng.uniform(0.5, 2.0, K)
    M = _bd._resolvent_rows(A, C, z)
    B, D, X = _bd._bd_least_squares(M, z, U, Y, w, E if transient else 0, feedthrough)
    # explicit regression: unknowns [vec B (m, n order), vec D (m, l order), X (E, n)]
    nb, nd, nx = n * m, (l * m if feedthrough else 0), (E * n if transient else 0)
    rows, rhs = [], []
    for e in range(E):
        for k in range(K):
            Phi = np.zeros((l, nb + nd + nx), complex)
            Phi[:, :nb] = np.einsum("oi,a->oai", M[k], U[e, k]).reshape(l, nb)
            if feedthrough:
                Phi[:, nb : nb + nd] = np.einsum("op,a->oap", np.eye(l), U[e, k]).reshape(l, nd)
            if transient:
                Phi[:, nb + nd + e * n : nb + nd + (e + 1) * n] = M[k] * z[k]
            rows.append(w[k] * Phi)
            rhs.append(w[k] * Y[e, k])
    Phi, y = np.vstack(rows), np.concatenate(rhs)
    theta = np.linalg.lstsq(np.vstack([Phi.real, Phi.imag]), np.concatenate([y.real, y.imag]), rcond=None)[0]
    np.testing.assert_allclose(B, theta[:nb].reshape(m, n).T, rtol=1e-7, atol=1e-9)
    if feedthrough:
        np.testing.assert_allclose(D, theta[nb : nb + nd].reshape(m, l).T, rtol=1e-7, atol=1e-9)
    else:
        assert np.all(D == 0)
    if transient:
        np.testing.assert_allclose(X, theta[nb + nd :].reshape(E, n), rtol=1e-7, atol=1e-9)
    else:
        assert X is None
