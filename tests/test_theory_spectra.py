"""Ξ = M⁻¹L spectra, the left eigenvector γ (Lemma 3.1) and the gain threshold (3.14)
(fleetctl.theory.spectra, on adjacency matrices of random rooted digraphs)."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.graph import Neighbours, laplacian
from fleetctl.theory.spectra import gain_threshold, left_eigenvector, xi_eigenvalues, xi_matrix


def _rooted_digraph(rng, N):
    # a random directed spanning tree plus random extra edges
    src, dst = [], []
    order = rng.permutation(N)
    for k in range(1, N):
        src.append(order[rng.integers(k)])
        dst.append(order[k])
    for _ in range(int(rng.integers(0, N))):
        a, b = rng.integers(N, size=2)
        if a != b:
            src.append(a)
            dst.append(b)
    pairs = sorted(set(zip(src, dst)))
    s, d = zip(*pairs)
    return Neighbours.from_pairs(N, s, d, rng.uniform(0.5, 2, len(pairs))).adjacency()


def test_gamma_is_the_normalised_left_null_vector_and_weighs_the_consensus():
    rng = np.random.default_rng(0)
    for _ in range(30):
        N = int(rng.integers(2, 9))
        A = _rooted_digraph(rng, N)
        m = rng.uniform(0.5, 5, N)
        g = left_eigenvector(A, m)
        X = xi_matrix(A, m)
        np.testing.assert_allclose(g @ X, 0, atol=1e-10)
        assert abs(g.sum() - 1) < 1e-12 and np.all(g >= -1e-12)
        w = xi_eigenvalues(A, m)
        assert abs(w[0]) < 1e-9 and np.all(w[1:].real > 1e-9)  # Prop. 2.1: simple zero, Re > 0
        # Lemma 3.1: with gains above (3.14) the velocities converge to Σ γ_j v_j(0)
        thr = gain_threshold(w)
        k1 = 1.0
        k2 = np.sqrt(2.0 * thr * k1) + 0.5
        L = np.diag(A.sum(axis=1)) - A
        A = np.block([[np.zeros((N, N)), np.eye(N)], [-k1 * L / m[:, None], -k2 * L / m[:, None]]])
        ev = np.linalg.eigvals(A)
        assert np.sum(np.abs(ev) < 1e-7) == 2 and np.all(ev[np.abs(ev) >= 1e-7].real < 0)
        from scipy.linalg import expm

        v0 = rng.normal(size=N)
        rate = float(-ev[np.abs(ev) >= 1e-7].real.max())
        x = expm(A * (40.0 / rate)) @ np.r_[np.zeros(N), v0]
        np.testing.assert_allclose(x[N:], g @ v0, atol=1e-5)


def test_threshold_is_the_hurwitz_boundary():
    rng = np.random.default_rng(1)
    tested = 0
    while tested < 10:
        N = int(rng.integers(3, 8))
        A = _rooted_digraph(rng, N)
        m = rng.uniform(0.5, 5, N)
        w = xi_eigenvalues(A, m)
        thr = gain_threshold(w)
        if thr < 1e-6:
            continue
        tested += 1
        L = np.diag(A.sum(axis=1)) - A
        for factor, hurwitz in ((1.05, True), (0.95, False)):
            k1 = 1.0
            k2 = np.sqrt(factor * thr * k1)
            A = np.block([[np.zeros((N, N)), np.eye(N)], [-k1 * L / m[:, None], -k2 * L / m[:, None]]])
            ev = np.linalg.eigvals(A)
            nz = ev[np.abs(ev) > 1e-7]
            assert bool(np.all(nz.real < 0)) == hurwitz


def test_gamma_rejects_graphs_without_spanning_tree():
    nb = Neighbours.from_pairs(3, [0], [1])  # agent 2 isolated
    with pytest.raises(ValueError):
        left_eigenvector(nb.adjacency(), np.ones(3))
    assert np.array_equal(laplacian(nb), np.diag(nb.adjacency().sum(axis=1)) - nb.adjacency())
    assert gain_threshold(np.array([0.0, 1.0, 2.0])) == 0.0
    assert gain_threshold(np.array([0.0, -1.0])) == float("inf")
