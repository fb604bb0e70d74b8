"""Section 4.2 math: γ, its exact gradients (group inverse) against finite differences and the
spanning-tree formulas (2.9)/(4.43)-(4.47), α of Lemma 2.9, weights (4.39), measure (4.38),
APF properties (i)-(v), controller (4.53) against a slow per-agent reference, energy (4.57)."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.graph import Neighbours, is_strongly_connected, proximity_neighbours
from fleetctl.graph.eigvec import (
    NotRootedError,
    WeightedDigraph,
    gamma_jacobian,
    generalized_algebraic_connectivity,
    group_inverse,
    left_eigvec,
    rooted_spanning_trees,
    spanning_tree_gamma,
)
from fleetctl.laws.directed import (
    DirectedFlockingController,
    DirectedParams,
    apf,
    connectivity_measure,
    directed_energy,
    directed_inputs,
    disagreement,
    edge_weight,
    evaluate,
    weight_log_slope,
    weighted_digraph,
)
from fleetctl.state import FleetState


def _strong_config(rng, n, box=1.5, dim=2, rmin=1.5, rmax=3.0, min_sep=0.3):
    """A random configuration whose proximity digraph (radii in [rmin, rmax]) is strongly
    connected with every edge weight positive."""
    r = rng.uniform(rmin, rmax, n)
    while True:
        p = rng.uniform(-box, box, (n, dim))
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(n) * 1e9
        if d.min() < min_sep:
            continue
        if is_strongly_connected(proximity_neighbours(p, r)):
            return p, r


def _positive_graph(p, r, rho_ratio=0.6):
    prm = DirectedParams(radius=r, rho=rho_ratio * r)
    nb = proximity_neighbours(p, r)
    g = weighted_digraph(p, nb, prm)
    keep = g.a > 0
    return prm, nb, WeightedDigraph(g.n_agents, g.src[keep], g.dst[keep], g.a[keep], g.da[keep],
                                    g.dist[keep], g.unit[keep])


def _random_laplacian(rng, n, density=0.5):
    A = rng.uniform(0.1, 2.0, (n, n)) * (rng.uniform(size=(n, n)) < density)
    np.fill_diagonal(A, 0)
    return np.diag(A.sum(1)) - A, A


# ------------------------------------------------------------------------------ γ and L#


def test_left_eigvec_properties_on_random_digraphs():
    rng = np.random.default_rng(0)
    seen_strong = seen_weak = 0
    for _ in range(300):
        n = int(rng.integers(2, 9))
        L, A = _random_laplacian(rng, n, density=rng.uniform(0.2, 0.9))
        nb = Neighbours.from_pairs(n, *np.nonzero(A.T))  # A[i, j] > 0: j -> i
        try:
            g = left_eigvec(L)
        except NotRootedError:
            from fleetctl.graph import has_spanning_tree

            assert not has_spanning_tree(nb)
            continue
        assert np.allclose(g @ L, 0, atol=1e-10)
        assert g.sum() == pytest.approx(1.0, abs=1e-12)
        assert g.min() >= 0
        if is_strongly_connected(nb):
            seen_strong += 1
            assert g.min() > 0  # Lemma 2.6
        else:
            seen_weak += 1
            assert g.min() == 0  # Lemma 2.7
    assert seen_strong > 50 and seen_weak > 10


def test_group_inverse_identities():
    rng = np.random.default_rng(1)
    done = 0
    for _ in range(100):
        n = int(rng.integers(2, 9))
        L, _ = _random_laplacian(rng, n, 0.7)
        try:
            g = left_eigvec(L)
        except NotRootedError:
            continue
        G = group_inverse(L, g)
        one = np.ones(n)
        assert np.allclose(L @ G @ L, L, atol=1e-9)
        assert np.allclose(G @ L @ G, G, atol=1e-9)
        assert np.allclose(L @ G, G @ L, atol=1e-9)
        assert np.allclose(L @ G, np.eye(n) - np.outer(one, g), atol=1e-9)
        done += 1
    assert done > 50


def test_spanning_tree_count_matches_matrix_tree_theorem():
    """Unweighted: number of trees rooted at i = det of L with row/column i deleted."""
    rng = np.random.default_rng(2)
    for _ in range(40):
        n = int(rng.integers(3, 7))
        A = (rng.uniform(size=(n, n)) < 0.6).astype(float)
        np.fill_diagonal(A, 0)
        L = np.diag(A.sum(1)) - A
        for root in range(n):
            trees = rooted_spanning_trees(A, root)
            minor = np.delete(np.delete(L, root, 0), root, 1)
            assert len(trees) == round(np.linalg.det(minor))
            for t in trees:  # each non-root picks one in-neighbour
                assert sorted(c for _, c in t) == [i for i in range(n) if i != root]
                assert all(A[c, par] > 0 for par, c in t)


# ------------------------------------------------------------------------------ gradients


def _fd_jacobian(p, nb, prm, h=1e-6):
    n, dim = p.shape
    J = np.zeros((n, n, dim))
    for q in range(n):
        for d in range(dim):
            pp, pm = p.copy(), p.copy()
            pp[q, d] += h
            pm[q, d] -= h
            gp = left_eigvec(weighted_digraph(pp, nb, prm).laplacian())
            gm = left_eigvec(weighted_digraph(pm, nb, prm).laplacian())
            J[q, :, d] = (gp - gm) / (2 * h)
    return J


@pytest.mark.parametrize("dim", [2, 3])
def test_gamma_gradient_matches_finite_differences_and_spanning_trees(dim):
    rng = np.random.default_rng(10 + dim)
    checked = 0
    for trial in range(12):
        n = int(rng.integers(3, 7))
        p, r = _strong_config(rng, n, dim=dim)
        prm, nb, g = _positive_graph(p, r)
        gam, J = gamma_jacobian(g)
        assert gam.min() > 0
        # against finite differences of γ(p)
        Jfd = _fd_jacobian(p, nb, prm)
        assert np.allclose(J, Jfd, atol=1e-7, rtol=1e-5)
        # against Proposition 2.1 / (4.43) and (4.46)-(4.47), by enumerating rooted trees
        if n <= 5 or trial < 3:
            gt, Jt = spanning_tree_gamma(g)
            assert np.allclose(gam, gt, atol=1e-12)
            assert np.allclose(J, Jt, atol=1e-10)
        # columns of J sum to zero over m (1ᵀγ = 1), and γ is translation invariant
        assert np.allclose(J.sum(axis=1), 0, atol=1e-10)
        assert np.allclose(J.sum(axis=0), 0, atol=1e-10)
        checked += 1
    assert checked == 12


def test_gamma_time_derivative_4_45():
    """γ̇_m = Σ_q ∇_{p_q}γ_m · v_q equals d/dt γ(p + t v) by finite differences."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        p, r = _strong_config(rng, 6)
        prm, nb, g = _positive_graph(p, r)
        v = rng.normal(size=p.shape)
        _, J = gamma_jacobian(g)
        gdot = np.einsum("qmd,qd->m", J, v)
        h = 1e-6
        gp = left_eigvec(weighted_digraph(p + h * v, nb, prm).laplacian())
        gm = left_eigvec(weighted_digraph(p - h * v, nb, prm).laplacian())
        assert np.allclose(gdot, (gp - gm) / (2 * h), atol=1e-7)


def test_equal_radii_gamma_uniform_and_gradient_zero():
    """Equal radii: weights are symmetric, L is symmetric, so γ ≡ 1/N and ∇γ ≡ 0: the
    connectivity measure is μ ≡ 2 and the barrier never acts (documented finding)."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        p, r = _strong_config(rng, 6, rmin=2.0, rmax=2.0)
        _, _, g = _positive_graph(p, r)
        gam, J = gamma_jacobian(g)
        assert np.allclose(gam, 1 / 6)
        assert np.abs(J).max() < 1e-10


# ------------------------------------------------------------------------------ α (Lemma 2.9)


def test_generalized_algebraic_connectivity():
    rng = np.random.default_rng(5)
    strong = 0
    for _ in range(120):
        n = int(rng.integers(2, 8))
        L, A = _random_laplacian(rng, n, 0.6)
        nb = Neighbours.from_pairs(n, *np.nonzero(A.T))
        a = generalized_algebraic_connectivity(L)
        if not is_strongly_connected(nb):
            assert a == 0.0
            continue
        strong += 1
        assert a > 0
        g = left_eigvec(L)
        Gm = np.diag(g)
        M = Gm @ L + L.T @ Gm
        # α is the minimum of the Rayleigh quotient over γᵀx = 0: no random x goes below it
        for _ in range(30):
            x = rng.normal(size=n)
            x -= (g @ x) / (g @ g) * g
            assert x @ M @ x / (2 * x @ Gm @ x) >= a - 1e-9
    assert strong > 30
    # balanced graphs: α = λ2((L + Lᵀ)/2)
    for n in range(3, 8):
        A = np.zeros((n, n))
        for i in range(n):  # directed ring plus its reverse with other weights: balanced
            A[(i + 1) % n, i] = 1.0
            A[i, (i + 1) % n] = 0.5
        L = np.diag(A.sum(1)) - A
        lam2 = np.sort(np.linalg.eigvalsh(0.5 * (L + L.T)))[1]
        assert generalized_algebraic_connectivity(L) == pytest.approx(lam2, rel=1e-9)


# ------------------------------------------------------------------------------ weights, μ, APF


def test_edge_weight_4_39():
    rng = np.random.default_rng(6)
    for _ in range(50):
        r = rng.uniform(1.0, 4.0)
        rho = rng.uniform(0.1, 0.95) * r
        s = np.sort(rng.uniform(0, 1.2 * r, 400))
        a, da = edge_weight(s, rho, r)
        assert np.all(a[s < rho] == 1.0) and np.all(a[s > r] == 0.0)
        inside = (s > rho) & (s < r)
        assert np.all(np.diff(a[inside]) < 0)  # strictly decreasing on [ρ, r]
        assert np.all((a >= 0) & (a <= 1))
        h = 1e-7
        ap, _ = edge_weight(s + h, rho, r)
        am, _ = edge_weight(s - h, rho, r)
        ok = (np.abs(s - rho) > 1e-5) & (np.abs(s - r) > 1e-5)
        assert np.allclose(da[ok], ((ap - am) / (2 * h))[ok], atol=1e-5)
        b = weight_log_slope(s[inside], rho, r)
        assert np.allclose(b, da[inside] / a[inside], rtol=1e-8)  # ∂a/∂s = b a (4.39)


def test_connectivity_measure_proposition_4_1():
    rng = np.random.default_rng(7)
    gi, gj = rng.uniform(1e-4, 1, 2000), rng.uniform(1e-4, 1, 2000)
    mu, dmi, dmj = connectivity_measure(gi, gj)
    neq = np.abs(gi - gj) > 1e-6
    assert np.all(np.sign(dmi[neq]) + np.sign(dmj[neq]) == 0)  # (i)
    assert np.allclose(gi * dmi + gj * dmj, 0, atol=1e-9 * mu.max())  # (ii)
    assert np.all(gi * np.abs(dmi) <= mu * (1 + 1e-12)) and np.all(gj * np.abs(dmj) <= mu * (1 + 1e-12))  # (iii)
    assert np.all(mu > 1)  # (iv)
    h = 1e-7
    assert np.allclose(dmi, (connectivity_measure(gi + h, gj)[0] - connectivity_measure(gi - h, gj)[0]) / (2 * h), rtol=1e-4)


def test_apf_properties_i_to_v():
    rng = np.random.default_rng(8)
    for _ in range(30):
        r = rng.uniform(1.0, 4.0)
        prm = DirectedParams(radius=np.array([r]), rho=np.array([0.6 * r]), psi_hat=rng.uniform(0.1, 5),
                             d=rng.uniform(0.1, 2), kappa=rng.uniform(0.1, 5))
        s = rng.uniform(0, r, 500)
        mu = 1 + np.exp(rng.uniform(-10, 10, 500))
        psi, phi, varphi = apf(s, mu, r, prm)
        assert np.all(psi >= 0)  # (i)
        assert np.all(phi < 0)  # (ii)
        assert np.all(varphi > 0)  # (iii)
        assert np.all(np.abs(phi) <= prm.phi_bar)  # (iv)
        assert np.all(np.abs(varphi * mu) <= prm.chi_bar * (1 + 1e-12))  # (v)
        h = 1e-6
        ok = s > 2 * h
        assert np.allclose(phi[ok], ((apf(s + h, mu, r, prm)[0] - apf(s - h, mu, r, prm)[0]) / (2 * h))[ok], rtol=1e-4, atol=1e-8)
        assert np.allclose(varphi, (apf(s, mu + h * mu, r, prm)[0] - apf(s, mu - h * mu, r, prm)[0]) / (2 * h * mu), rtol=1e-4)
        # barrier: ψ grows without bound as μ → ∞
        assert apf(0.5 * r, 1e12, r, prm)[0] > apf(0.5 * r, 1e3, r, prm)[0] + prm.kappa * 20


# ------------------------------------------------------------------------------ law (4.53), V (4.57)


def _psi_ij_of_p(p, i, j, nb, prm):
    """ψ_ij(‖p_ij‖, μ_ij(γ(p))) as a function of all positions (reference for (4.51))."""
    g = weighted_digraph(p, nb, prm)
    gam = left_eigvec(g.laplacian())
    mu = gam[i] / gam[j] + gam[j] / gam[i]
    return float(apf(np.linalg.norm(p[i] - p[j]), mu, prm.radius[i], prm)[0]), gam


def _reference_inputs(p, v, prm):
    """Slow per-agent (4.53): ∇_{p_i}ψ_ij by central differences of ψ_ij(p) in p_i."""
    n, dim = p.shape
    nb = proximity_neighbours(p, prm.radius)
    _, gam = _psi_ij_of_p(p, int(nb.dst[0]), int(nb.src[0]), nb, prm)
    u = np.zeros_like(p)
    h = 1e-6
    for i in range(n):
        for j in nb.src[nb.dst == i]:
            grad = np.zeros(dim)
            for d in range(dim):
                pp, pm = p.copy(), p.copy()
                pp[i, d] += h
                pm[i, d] -= h
                grad[d] = (_psi_ij_of_p(pp, i, j, nb, prm)[0] - _psi_ij_of_p(pm, i, j, nb, prm)[0]) / (2 * h)
            a, _ = edge_weight(np.linalg.norm(p[i] - p[j]), prm.rho[i], prm.radius[i])
            u[i] += -grad / gam[i] - prm.c * a * (v[i] - v[j])
    return u


def test_inputs_match_slow_reference_and_are_equivariant():
    rng = np.random.default_rng(9)
    for _ in range(8):
        n = int(rng.integers(3, 7))
        p, r = _strong_config(rng, n)
        prm = DirectedParams(radius=r, rho=0.6 * r, c=rng.uniform(0.5, 3), psi_hat=1.0, d=0.4, kappa=rng.uniform(0.5, 2))
        v = rng.normal(size=p.shape)
        nb = proximity_neighbours(p, r)
        u = directed_inputs(p, v, nb, prm)
        assert u.shape == p.shape
        assert np.allclose(u, _reference_inputs(p, v, prm), atol=2e-6, rtol=1e-5)
        # translation invariance (positions and velocities)
        shift = rng.normal(size=p.shape[1])
        assert np.allclose(directed_inputs(p + shift, v + shift, proximity_neighbours(p + shift, r), prm), u, atol=1e-9)
        # permutation equivariance
        perm = rng.permutation(n)
        prm_p = DirectedParams(radius=r[perm], rho=0.6 * r[perm], c=prm.c, psi_hat=prm.psi_hat, d=prm.d, kappa=prm.kappa)
        up = directed_inputs(p[perm], v[perm], proximity_neighbours(p[perm], r[perm]), prm_p)
        assert np.allclose(up, u[perm], atol=1e-9)


def test_energy_and_disagreement():
    rng = np.random.default_rng(11)
    for _ in range(20):
        p, r = _strong_config(rng, 6)
        prm = DirectedParams(radius=r, rho=0.6 * r)
        v = rng.normal(size=p.shape)
        nb = proximity_neighbours(p, r)
        ev = evaluate(p, nb, prm)
        delta = disagreement(v, ev.gamma)
        assert np.allclose((ev.gamma[:, None] * delta).sum(0), 0, atol=1e-12)  # Lemma 4.6 ii
        assert np.allclose(disagreement(np.tile(v[0], (6, 1)), ev.gamma), 0)  # Lemma 4.6 i
        vbar = np.linalg.norm(v[:, None] - v[None], axis=-1).max()
        assert np.all(np.linalg.norm(delta, axis=1) <= (1 - ev.gamma) * vbar + 1e-12)  # Lemma 4.6 iv
        V = directed_energy(p, v, nb, prm)
        manual = 0.5 * ev.psi.sum() + 0.5 * float((ev.gamma * (delta**2).sum(1)).sum())
        assert V == pytest.approx(manual) and V >= 0
        # a common velocity adds nothing to V
        assert directed_energy(p, v + 3.0, nb, prm) == pytest.approx(V)
    # not strongly connected: V = inf and the controller flags the degraded law
    p = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]])
    r = np.array([1.5, 1.5, 1.5])
    prm = DirectedParams(radius=r, rho=0.6 * r)
    assert directed_energy(p, np.zeros_like(p), proximity_neighbours(p, r), prm) == float("inf")
    ctrl = DirectedFlockingController(prm)
    st = FleetState(0.0, p, np.zeros_like(p))
    topo = ctrl.init_topology(st)
    assert not topo.strongly_connected
    u = ctrl.inputs(st, topo)
    assert np.all(np.isfinite(u)) and ctrl.last_degraded


def test_gradient_pairs_match_full_jacobian():
    from fleetctl.graph.eigvec import gamma_gradient_pairs

    rng = np.random.default_rng(12)
    for n in (3, 7, 15, 30):
        p, r = _strong_config(rng, n, box=0.45 * np.sqrt(n), dim=3)
        _, _, g = _positive_graph(p, r)
        _, J = gamma_jacobian(g)
        q, m = rng.integers(0, n, 80), rng.integers(0, n, 80)
        assert np.allclose(gamma_gradient_pairs(g, q, m), J[q, m], atol=1e-13)


def test_monitor_values():
    from fleetctl.theory.directed import directed_monitor

    rng = np.random.default_rng(13)
    p, r = _strong_config(rng, 7)
    prm = DirectedParams(radius=r, rho=0.6 * r)
    v = rng.normal(size=p.shape)
    mon = directed_monitor(prm, p, v)
    nb = proximity_neighbours(p, r)
    assert mon["strongly_connected"] and mon["gamma_min"] > 0 and mon["alpha"] > 0
    assert mon["energy"] == pytest.approx(directed_energy(p, v, nb, prm))
    far = p.copy()
    far[0] += 100.0
    mon2 = directed_monitor(prm, far, v)
    assert not mon2["strongly_connected"] and mon2["energy"] == float("inf") and mon2["alpha"] == 0.0
