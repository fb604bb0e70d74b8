"""The simulator with the real control laws: against exact solutions and the theorems' invariants."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from fleetctl.mission import mission_from_dict
from fleetctl.sim import simulate
from fleetctl.state import FleetState


def _digraph(n, edges, mass, k1, k2, duration=4.0, dt=0.01, dim=2):
    return mission_from_dict({
        "name": "lin", "law": "consensus-digraph", "dim": dim, "duration": duration, "dt": dt,
        "agents": {"count": n, "mass": list(mass)}, "graph": {"edges": edges},
        "gains": {"kappa1": k1, "kappa2": k2}})


def test_fixed_digraph_consensus_matches_the_exact_linear_flow():
    # (3.3) closed loop: ẋ = (Θ ⊗ I_n) x with Θ = [[0, I], [-κ1 Ξ, -κ2 Ξ]], Ξ = M⁻¹L (3.8)-(3.12)
    rng = np.random.default_rng(7)
    for trial in range(6):
        n = int(rng.integers(3, 7))
        edges = [[k + 1, (k + 1) % n + 1] for k in range(n)]  # directed ring
        extra = rng.integers(1, n + 1, size=(3, 2))
        for a, b in extra:
            if a != b and [int(a), int(b)] not in edges:
                edges.append([int(a), int(b)])
        mass = rng.uniform(0.5, 4.0, n)
        k1, k2 = rng.uniform(0.5, 3.0), rng.uniform(1.0, 3.0)
        m = _digraph(n, edges, mass, k1, k2)
        p0, v0 = rng.normal(size=(n, 2)), rng.normal(size=(n, 2))
        r = simulate(m, state=FleetState(t=0.0, p=p0, v=v0), record_every=50)
        A = np.zeros((n, n))
        for j, i in edges:
            A[i - 1, j - 1] = 1.0
        L = np.diag(A.sum(1)) - A
        Xi = L / mass[:, None]
        Th = np.block([[np.zeros((n, n)), np.eye(n)], [-k1 * Xi, -k2 * Xi]])
        for k, t in enumerate(r.t):
            x = expm(Th * t) @ np.vstack([p0, v0])
            assert np.allclose(r.p[k], x[:n], atol=1e-6), (trial, t)
            assert np.allclose(r.v[k], x[n:], atol=1e-6), (trial, t)


def test_proximity_consensus_energy_never_increases_between_switches():
    # Theorem 3.4 / (3.39): V (3.36) is non-increasing over every interval of fixed topology,
    # whatever the initial state (the energy argument needs no precondition).
    rng = np.random.default_rng(3)
    for trial in range(4):
        n = 8
        m = mission_from_dict({
            "name": "prox", "law": "consensus-proximity", "dim": 2, "duration": 6.0, "dt": 0.01,
            "agents": {"count": n, "mass": list(rng.uniform(1, 5, n)), "sensing_radius": 3.0},
            "hysteresis": 0.5, "potential": {"psi_max": 50.0}})
        p0 = rng.uniform(0, 5, (n, 2))
        v0 = rng.uniform(-0.5, 0.5, (n, 2))
        r = simulate(m, state=FleetState(t=0.0, p=p0, v=v0), record_every=1)
        s = r.summary
        assert s["energy_increase_max"] <= 1e-6 * s["energy_initial"], s
        # the recorded energy between consecutive switches is non-increasing too
        cuts = np.searchsorted(r.t, r.switch_times, side="left")
        for seg in np.split(r.energy, cuts):
            if seg.size > 1:
                assert np.all(np.diff(seg) <= 1e-6 * s["energy_initial"])


def test_flocking_under_theorem_4_1_keeps_every_guarantee_for_random_draws():
    # ε = r − d, connected chain at d, small velocity spread: Theorem 4.1's conditions hold;
    # the simulation must then lose no edge, never clamp, stay within bounds, align velocities.
    rng = np.random.default_rng(11)
    base = {"name": "t41", "law": "flocking", "dim": 2, "duration": 6.0, "dt": 0.02,
            "agents": {"count": 6, "sensing_radius": 2.0,
                       "initial": {"position": [[k * 1.0, 0.0] for k in range(6)]}},
            "hysteresis": 1.0, "potential": {"desired_distance": 1.0, "psi_max": 1.0}}
    done = 0
    for trial in range(30):
        ub = np.sort(rng.uniform(0.5, 4.0, 6))
        d = dict(base)
        d["agents"] = dict(base["agents"], input_bound=ub.tolist())
        m = mission_from_dict(d)
        v0 = rng.uniform(-0.03, 0.03, (6, 2)) + np.array([0.2, 0.0])
        st = FleetState(t=0.0, p=np.array(base["agents"]["initial"]["position"], float), v=v0)
        from fleetctl.theory import check_mission

        if not check_mission(m, st).all_hold:
            continue
        r = simulate(m, state=st)
        s = r.summary
        assert s["edges_lost"] == 0 and s["connected_throughout"]
        assert s["clamp_engaged_steps"] == 0 and s["max_input_ratio"] <= 1
        assert s["min_pair_distance"] > 0 and s["min_sigma"] > 0
        assert s["energy_increase_max"] <= 1e-8 * max(1.0, s["energy_initial"])
        done += 1
        if done == 5:
            break
    assert done == 5
