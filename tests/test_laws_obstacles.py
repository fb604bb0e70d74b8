"""Obstacle-induced virtual agents (Lemma 4.3) and the obstacle APF (4.33)."""

from __future__ import annotations

import numpy as np

from fleetctl.laws.obstacles import virtual_agent_reference, virtual_agents
from fleetctl.laws.potentials import ObstacleAPF


def test_virtual_agents_equal_lemma_4_3_and_are_projections():
    rng = np.random.default_rng(0)
    for _ in range(30):
        N, n = int(rng.integers(1, 12)), int(rng.integers(1, 4))
        c, rad = rng.normal(size=n), float(rng.uniform(0.3, 2))
        a = rng.normal(size=n)
        a /= np.linalg.norm(a)
        y = rng.normal(size=n)
        p = rng.normal(size=(N, n)) * 4
        v = rng.normal(size=(N, n))
        reach = float(rng.uniform(0.5, 5))
        va = virtual_agents(p, v, [(c, rad)], [(y, a)], reach)
        for k in range(va.size):
            i, ob = int(va.agent[k]), int(va.obstacle[k])
            kind, spec = ("sphere", (c, rad)) if ob == 0 else ("wall", (y, a))
            pv, vv = virtual_agent_reference(p[i], v[i], spec, kind)
            np.testing.assert_allclose(va.p[k], pv, atol=1e-10)
            np.testing.assert_allclose(va.v[k], vv, atol=1e-10)
            # the virtual agent sits on the surface; its velocity is tangent (⊥ p_i − p̌_ik)
            if kind == "sphere":
                assert abs(np.linalg.norm(pv - c) - rad) < 1e-9
                assert abs(va.s[k] - (np.linalg.norm(p[i] - c) - rad)) < 1e-9
            else:
                assert abs((pv - y) @ a) < 1e-9
                assert abs(va.s[k] - (p[i] - y) @ a) < 1e-9
            assert abs(np.dot(vv, va.normal[k])) < 1e-9
            assert va.s[k] <= reach
        # every agent within reach is listed, none outside
        s_sphere = np.linalg.norm(p - c, axis=1) - rad
        s_wall = (p - y) @ a
        assert set(va.agent[va.obstacle == 0].tolist()) == set(np.nonzero(s_sphere <= reach)[0].tolist())
        assert set(va.agent[va.obstacle == 1].tolist()) == set(np.nonzero(s_wall <= reach)[0].tolist())


def test_obstacle_apf_properties():
    apf = ObstacleAPF(r=1.5, psi_max=2.0)
    s = np.linspace(0, 1.5, 1001)
    psi, phi = apf.psi(s), apf.phi(s)
    assert abs(psi[0] - 2.0) < 1e-12 and abs(psi[-1]) < 1e-12 and np.all(np.diff(psi) <= 0)
    assert np.all(phi <= 0) and abs(phi[-1]) < 1e-12 and np.max(np.abs(phi)) <= apf.phi_hat + 1e-12
    np.testing.assert_allclose(np.gradient(psi, s)[1:-1], phi[1:-1], atol=1e-5)
    assert apf.psi(np.array([3.0]))[0] == 0.0 and apf.psi(np.array([-1.0]))[0] == 2.0
