"""Every law against a slow per-agent reference (a direct transcription of the thesis equation
with Python loops), on many random states; plus shape, translation invariance, permutation
equivariance and locality.

The references compute φ = ∂ψ/∂s of the APFs independently, by the complex-step derivative of
ψ (exact to round-off for these rational functions), so they also check the closed-form φ.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleetctl.laws import consensus as C
from fleetctl.laws import flocking as F
from fleetctl.laws.obstacles import virtual_agent_reference
from fleetctl.laws.potentials import BoundedAPF, FlockingAPF, ObstacleAPF
from fleetctl.state import LeaderState

N_CASES = 40


def cstep(fun, s: float) -> float:
    """dψ/ds by the complex step (machine precision, no cancellation)."""
    h = 1e-30
    return float(fun(complex(s, h)).imag / h)


def psi_bounded(r, psi_max):
    return lambda s: psi_max * s * s / (psi_max * (r - s) + s * s)  # (3.31)


def psi_flocking(r, d, psi_max):
    return lambda s: psi_max * (d - s) ** 2 / (r * (r - s) * s + (d - s) ** 2)  # (4.18)


def psi_obstacle(r, psi_max):
    return lambda s: psi_max * (r - s) ** 2 / r**2  # (4.33)


# ------------------------------------------------------------------ references (loops)


def ref_digraph(p, v, A, k1, k2, delta, h, leader):
    """(3.3) / (3.17): loops over i and its in-neighbours j (A[i, j] = a_ij)."""
    N, n = p.shape
    u = np.zeros((N, n))
    for i in range(N):
        for j in range(N):
            if A[i, j] > 0:
                pij = p[i] - p[j]
                dij = delta[i] - delta[j]
                u[i] += -k1 * A[i, j] * (pij - dij) - k2 * A[i, j] * (v[i] - v[j])
        if leader is not None and h[i] > 0:
            u[i] += -h[i] * (k1 * (p[i] - leader.p - delta[i]) + k2 * (v[i] - leader.v))
    return u


def ref_digraph_accel(p, v, acc, A, m, k1, k2, delta, h, leader):
    """(3.24)-(3.26) with the neighbours' accelerations ``acc``."""
    N, n = p.shape
    u = np.zeros((N, n))
    for i in range(N):
        eta = (h[i] + sum(A[i, j] for j in range(N))) / m[i]
        if eta == 0:
            continue
        tot = np.zeros(n)
        for j in range(N):
            if A[i, j] > 0:
                tot += -k1 * A[i, j] * (p[i] - p[j] - (delta[i] - delta[j])) - k2 * A[i, j] * (v[i] - v[j])
                tot += A[i, j] * acc[j]
        if h[i] > 0:
            tot += -h[i] * (k1 * (p[i] - leader.p - delta[i]) + k2 * (v[i] - leader.v) - leader.a)
        u[i] = tot / eta
    return u


def ref_proximity(p, v, nbrs, a, r, psi_max, h, leader, k1=1.0, k2=1.0, acc=None, m=None):
    """(3.32) / (3.43) and, with ``acc``, (3.49) (a = constant edge weight a_ij)."""
    N, n = p.shape
    psi = psi_bounded(r, psi_max)
    u = np.zeros((N, n))
    for i in range(N):
        tot = np.zeros(n)
        for j in nbrs[i]:
            pij = p[i] - p[j]
            s = float(np.linalg.norm(pij))
            tot -= cstep(psi, s) * pij / s
            tot -= a * (v[i] - v[j])
            if acc is not None:
                tot += a * acc[j]
        if leader is not None and h[i] > 0:
            tot -= h[i] * (k1 * (p[i] - leader.p) + k2 * (v[i] - leader.v) - (leader.a if acc is not None else 0.0))
        if acc is not None:
            eta = (h[i] + a * len(nbrs[i])) / m[i]
            tot = tot / eta if eta > 0 else np.zeros(n)
        u[i] = tot
    return u


def ref_flocking(p, v, nbrs, prm: F.FlockingParams, leader=None):
    """(4.4) / (4.22) / (4.28) term by term, obstacles via the Lemma 4.3 projection matrices."""
    N, n = p.shape
    apf = prm.apf
    psi = psi_flocking(apf.r, apf.d, apf.psi_max)
    u = np.zeros((N, n))
    for i in range(N):
        k = prm.kappa[i]
        for j in nbrs[i]:
            pij = p[i] - p[j]
            s = float(np.linalg.norm(pij))
            grad = cstep(psi, s) * pij / s
            theta = np.array([prm.vel_gain * math.tanh((v[i][c] - v[j][c]) / prm.vel_scale) for c in range(n)])
            u[i] -= k * (grad + theta)
        if prm.has_obstacles:
            psi_o = psi_obstacle(prm.obstacle_apf.r, prm.obstacle_apf.psi_max)
            for ob in [("sphere", o) for o in prm.spheres] + [("wall", o) for o in prm.walls]:
                pv, vv = virtual_agent_reference(p[i], v[i], ob[1], ob[0])
                pik = p[i] - pv
                s = float(np.linalg.norm(pik))
                if s > prm.obstacle_apf.r:
                    continue
                vik = v[i] - vv
                nv = float(np.linalg.norm(vik))
                theta = prm.ob_gain * math.tanh(nv / prm.vel_scale) * vik / nv if nv > 0 else np.zeros(n)
                u[i] -= prm.kappa_ob[i] * (cstep(psi_o, s) * pik / s + theta)
        if leader is not None and prm.h is not None and prm.h[i] > 0:
            xi = np.array([prm.xi_gain * math.tanh((p[i][c] - leader.p[c]) / prm.xi_scale) for c in range(n)])
            nu = np.array([prm.nu_gain * math.tanh((v[i][c] - leader.v[c]) / prm.vel_scale) for c in range(n)])
            u[i] -= prm.h[i] * (xi + nu)
    return u


# ------------------------------------------------------------------ random states


def rand_digraph(rng, N, dens=0.4):
    A = (rng.random((N, N)) < dens) * rng.uniform(0.5, 2.0, (N, N))
    np.fill_diagonal(A, 0.0)
    dst, src = np.nonzero(A)
    return A, src.astype(np.int64), dst.astype(np.int64), A[dst, src]


def rand_proximity(rng, N, n, r):
    """Positions in a box sized so that some but not all pairs are within r, and the edge list."""
    L = r * max(1.0, N ** (1.0 / n) * 0.6)
    p = rng.uniform(0, L, (N, n))
    src, dst = [], []
    nbrs = [[] for _ in range(N)]
    for i in range(N):
        for j in range(N):
            if i != j and np.linalg.norm(p[i] - p[j]) < r:
                src.append(j)
                dst.append(i)
                nbrs[i].append(j)
    return p, np.array(src, dtype=np.int64), np.array(dst, dtype=np.int64), nbrs


def proximity_lists(p, r):
    N = p.shape[0]
    src, dst, nbrs = [], [], [[] for _ in range(N)]
    for i in range(N):
        for j in range(N):
            if i != j and np.linalg.norm(p[i] - p[j]) < r:
                src.append(j)
                dst.append(i)
                nbrs[i].append(j)
    return np.array(src, dtype=np.int64), np.array(dst, dtype=np.int64), nbrs


def rand_leader(rng, n):
    return LeaderState(rng.normal(size=n), rng.normal(size=n), rng.normal(size=n))


def rand_h(rng, N):
    h = np.where(rng.random(N) < 0.4, rng.uniform(0.2, 2.0, N), 0.0)
    h[rng.integers(N)] = rng.uniform(0.2, 2.0)
    return h


def flock_params(rng, N, n, r, leader=False, obstacles=False):
    d = rng.uniform(0.3, 0.7) * r
    apf = FlockingAPF(r=r, d=d, psi_max=rng.uniform(0.5, 3.0))
    u_hat = rng.uniform(0.5, 3.0, N)
    vg, vs = rng.uniform(0.3, 2.0), rng.uniform(0.3, 2.0)
    h = rand_h(rng, N) * 0.2 if leader else None
    spheres, walls, oapf = (), (), None
    if obstacles:
        c = rng.uniform(-3, 3, n)
        spheres = ((c, 0.5),)
        a = rng.normal(size=n)
        walls = ((rng.uniform(-5, -4, n), a / np.linalg.norm(a)),)
        oapf = ObstacleAPF(r=rng.uniform(0.5, 1.5) * r, psi_max=rng.uniform(0.5, 2.0))
    des = F.design_gains(u_hat, n, apf, vg, h=h, xi_gain=0.2, nu_gain=0.2, degree_bound=N - 1,
                         n_obstacles=len(spheres) + len(walls), obstacle_apf=oapf, ob_gain=0.7)
    return F.FlockingParams(apf=apf, kappa=des["kappa"], omega=des["omega"], mass=rng.uniform(0.5, 2, N),
                            vel_gain=vg, vel_scale=vs, h=h, xi_gain=0.2, xi_scale=rng.uniform(0.5, 2), nu_gain=0.2,
                            obstacle_apf=oapf, kappa_ob=des["kappa_ob"], ob_gain=0.7, spheres=spheres, walls=walls)


def outside_obstacles(p, prm, margin=0.05):
    ok = np.ones(p.shape[0], bool)
    for c, rad in prm.spheres:
        ok &= np.linalg.norm(p - c, axis=1) > rad + margin
    for y, a in prm.walls:
        ok &= (p - y) @ a > margin
    return ok


# ------------------------------------------------------------------ equality with the references


@pytest.mark.parametrize("with_leader", [False, True])
def test_consensus_digraph_equals_reference(with_leader):
    rng = np.random.default_rng(1)
    for _ in range(N_CASES):
        N, n = int(rng.integers(2, 9)), int(rng.integers(1, 4))
        A, src, dst, w = rand_digraph(rng, N)
        p, v, delta = rng.normal(size=(N, n)), rng.normal(size=(N, n)), rng.normal(size=(N, n))
        k1, k2 = rng.uniform(0.1, 3, 2)
        h = rand_h(rng, N) if with_leader else None
        L = rand_leader(rng, n) if with_leader else None
        u = C.consensus_digraph(p, v, src, dst, w, k1, k2, delta, h, L)
        assert u.shape == (N, n)
        np.testing.assert_allclose(u, ref_digraph(p, v, A, k1, k2, delta, h if h is not None else np.zeros(N), L),
                                   rtol=1e-12, atol=1e-12)


def test_consensus_digraph_accel_equals_reference_and_exact_solves_implicit_law():
    rng = np.random.default_rng(2)
    for _ in range(N_CASES):
        N, n = int(rng.integers(2, 9)), int(rng.integers(1, 4))
        A, src, dst, w = rand_digraph(rng, N)
        m = rng.uniform(0.5, 4, N)
        p, v, delta, acc = (rng.normal(size=(N, n)) for _ in range(4))
        k1, k2 = rng.uniform(0.1, 3, 2)
        h = rand_h(rng, N)
        L = rand_leader(rng, n)
        R, eta = C.consensus_digraph_accel_terms(p, v, src, dst, w, m, k1, k2, delta, h, L)
        u = C.accel_law_shared(R, eta, src, dst, w, acc)
        np.testing.assert_allclose(u, ref_digraph_accel(p, v, acc, A, m, k1, k2, delta, h, L), rtol=1e-11, atol=1e-11)
        # exact: the applied accelerations u/m are a fixed point of the law (3.24)-(3.26)
        ue = C.accel_law_exact(R, eta, src, dst, w, m)
        if np.linalg.cond(np.diag(h + A.sum(1)) - A) < 1e8:
            np.testing.assert_allclose(ref_digraph_accel(p, v, ue / m[:, None], A, m, k1, k2, delta, h, L), ue,
                                       rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("variant", ["3.32", "3.43", "3.49"])
def test_consensus_proximity_equals_reference(variant):
    rng = np.random.default_rng(3)
    for _ in range(N_CASES):
        N, n = int(rng.integers(2, 10)), int(rng.integers(1, 4))
        r = rng.uniform(1, 5)
        p, src, dst, nbrs = rand_proximity(rng, N, n, r)
        v = rng.normal(size=(N, n))
        apf = BoundedAPF(r=r, psi_max=rng.uniform(1, 1000))
        a = rng.uniform(0.2, 3)
        w = np.full(src.shape[0], a)
        k1, k2 = rng.uniform(0.2, 2, 2)
        if variant == "3.32":
            u = C.consensus_proximity(p, v, src, dst, w, apf)
            ref = ref_proximity(p, v, nbrs, a, r, apf.psi_max, np.zeros(N), None)
        elif variant == "3.43":
            h, L = rand_h(rng, N), rand_leader(rng, n)
            u = C.consensus_proximity(p, v, src, dst, w, apf, h, L, k1, k2)
            ref = ref_proximity(p, v, nbrs, a, r, apf.psi_max, h, L, k1, k2)
        else:
            h, L, m, acc = rand_h(rng, N), rand_leader(rng, n), rng.uniform(0.5, 3, N), rng.normal(size=(N, n))
            R, eta = C.consensus_proximity_accel_terms(p, v, src, dst, w, m, apf, h, L, k1, k2)
            u = C.accel_law_shared(R, eta, src, dst, w, acc)
            ref = ref_proximity(p, v, nbrs, a, r, apf.psi_max, h, L, k1, k2, acc=acc, m=m)
        assert u.shape == (N, n)
        np.testing.assert_allclose(u, ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("kind", ["4.4", "4.22", "4.28", "4.22+4.28"])
@pytest.mark.parametrize("compiled", [False, True])
def test_flocking_equals_reference(kind, compiled):
    from fleetctl.laws import _kernels as K

    rng = np.random.default_rng(4)
    for _ in range(N_CASES // 2):
        N, n = int(rng.integers(2, 10)), int(rng.integers(1, 4))
        r = rng.uniform(1, 4)
        p, src, dst, nbrs = rand_proximity(rng, N, n, r)
        prm = flock_params(rng, N, n, r, leader="4.22" in kind, obstacles="4.28" in kind)
        if prm.has_obstacles:  # keep the agents outside the obstacles (Lemma 4.3 needs p_i ∉ o_k)
            keep = outside_obstacles(p, prm)
            if keep.sum() < 2:
                continue
            p = p[keep]
            N = p.shape[0]
            src, dst, nbrs = proximity_lists(p, r)
            q = flock_params(rng, N, n, r, leader="4.22" in kind, obstacles=True)
            prm = F.FlockingParams(**{**q.__dict__, "spheres": prm.spheres, "walls": prm.walls,
                                      "obstacle_apf": prm.obstacle_apf})
        v = rng.normal(size=(N, n))
        L = rand_leader(rng, n) if "4.22" in kind else None
        S = K.flocking_pair_sum_fast(p, v, src, dst, None, prm.apf, prm.vel_gain, prm.vel_scale) if compiled else None
        u = F.flocking_inputs(p, v, src, dst, prm, L, pair_sum=S)
        assert u.shape == (N, n)
        np.testing.assert_allclose(u, ref_flocking(p, v, nbrs, prm, L), rtol=1e-9, atol=1e-10)


# ------------------------------------------------------------------ invariances and locality


def _laws(rng, N, n):
    """(name, f(p, v, src, dst, perm-aware params) -> u) closures for the invariance tests."""
    r = 3.0
    apf_b = BoundedAPF(r=r, psi_max=50.0)
    m = rng.uniform(0.5, 3, N)
    h = rand_h(rng, N)
    delta = rng.normal(size=(N, n))
    prm = flock_params(rng, N, n, r, leader=True)
    prm_ob = flock_params(rng, N, n, r, leader=True, obstacles=True)
    acc = rng.normal(size=(N, n))

    def mk(name):
        def f(p, v, src, dst, w, perm, L, shift=0.0):
            P = perm
            if name == "3.3":
                return C.consensus_digraph(p, v, src, dst, w, 1.3, 0.7, delta[P])
            if name == "3.17":
                return C.consensus_digraph(p, v, src, dst, w, 1.3, 0.7, delta[P], h[P], L)
            if name == "3.24":
                R, eta = C.consensus_digraph_accel_terms(p, v, src, dst, w, m[P], 1.3, 0.7, delta[P], h[P], L)
                return C.accel_law_shared(R, eta, src, dst, w, acc[P])
            if name == "3.32":
                return C.consensus_proximity(p, v, src, dst, w, apf_b)
            if name == "3.43":
                return C.consensus_proximity(p, v, src, dst, w, apf_b, h[P], L, 0.8, 1.2)
            if name == "3.49":
                R, eta = C.consensus_proximity_accel_terms(p, v, src, dst, w, m[P], apf_b, h[P], L)
                return C.accel_law_shared(R, eta, src, dst, w, acc[P])
            base = prm_ob if name == "4.28" else prm
            q = F.FlockingParams(**{**base.__dict__, "kappa": base.kappa[P], "omega": base.omega[P],
                                   "mass": base.mass[P], "h": base.h[P], "kappa_ob": base.kappa_ob[P]})
            if name == "4.28":  # obstacles move with a translation of the whole scene
                q = F.FlockingParams(**{**q.__dict__,
                                       "spheres": tuple((c + shift, rr) for c, rr in q.spheres),
                                       "walls": tuple((y + shift, a) for y, a in q.walls)})
            return F.flocking_inputs(p, v, src, dst, q, None if name == "4.4" else L)

        return f

    return [(k, mk(k)) for k in ("3.3", "3.17", "3.24", "3.32", "3.43", "3.49", "4.4", "4.22", "4.28")]


def test_translation_invariance_permutation_equivariance_and_locality():
    rng = np.random.default_rng(5)
    for case in range(12):
        N, n = int(rng.integers(3, 9)), int(rng.integers(1, 4))
        p, src, dst, nbrs = rand_proximity(rng, N, n, 3.0)
        w = rng.uniform(0.5, 2, src.shape[0])
        v = rng.normal(size=(N, n))
        L = rand_leader(rng, n)
        ident = np.arange(N)
        for name, f in _laws(rng, N, n):
            u = f(p, v, src, dst, w, ident, L)
            assert u.shape == (N, n) and np.all(np.isfinite(u)), name
            # translation: shift every position (and the leader's) by the same vector
            c = rng.normal(size=n) * 10
            Lc = LeaderState(L.p + c, L.v, L.a)
            np.testing.assert_allclose(f(p + c, v, src, dst, w, ident, Lc, c), u, rtol=1e-9, atol=1e-9, err_msg=name)
            # permutation: relabel agents k -> inv[k]; inputs relabel the same way
            P = rng.permutation(N)
            inv = np.argsort(P)
            up = f(p[P], v[P], inv[src], inv[dst], w, P, L)
            np.testing.assert_allclose(up, u[P], rtol=1e-9, atol=1e-9, err_msg=name)
            # locality: change an agent that is not an in-neighbour of i (nor i) -> u_i unchanged
            # (for (4.28) the obstacles are the environment, fixed; each agent sees its own p̌_ik)
            for i in range(N):
                others = [k for k in range(N) if k != i and k not in set(src[dst == i].tolist())]
                if not others:
                    continue
                k = others[int(rng.integers(len(others)))]
                p2, v2 = p.copy(), v.copy()
                p2[k] += rng.normal(size=n) * 0.3
                v2[k] += rng.normal(size=n)
                # keep the same edge list (a law evaluation over a given neighbour structure)
                u2 = f(p2, v2, src, dst, w, ident, L)
                np.testing.assert_allclose(u2[i], u[i], rtol=1e-12, atol=1e-12, err_msg=f"{name} agent {i}")
