"""The theorems' guarantees, in simulation, over random initial conditions that meet their
preconditions (as reported by ``check_mission``).

Each case draws an initial state, keeps it only if every required condition of the covering
theorem holds, simulates a short closed loop with ``fleetctl.sim.simulate`` and asserts the
theorem's conclusions: no edge lost, connectivity, no collision, input bounds never reached
(clamp never engaged), energy non-increasing between topology switches, velocity alignment /
consensus. The runtime ``Monitor`` is replayed on the same trajectories and must stay silent.
Theorem 3.1 is necessary and sufficient: gains 10 % above the threshold converge, 10 % below
diverge, at the rate (3.13) predicts.
"""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl import metrics
from fleetctl.graph import is_connected, proximity_neighbours
from fleetctl.laws import build_controller
from fleetctl.mission import mission_from_dict
from fleetctl.sim import simulate
from fleetctl.theory import Monitor, check_mission, monitor_trajectory, spectra

E_TOL = 1e-9  # relative tolerance on energy increases (RK4 round-off)


def tree_positions(rng, n, d, r, dim, jitter=0.05):
    """Random tree with links d(1 ± jitter); every other pair farther than 1.02 r, so the
    initial proximity graph is exactly that tree (edges at the APF's minimum)."""
    p = np.zeros((n, dim))
    k = 1
    while k < n:
        j = rng.integers(0, k)
        u = rng.standard_normal(dim)
        u /= np.linalg.norm(u)
        q = p[j] + d * (1 + jitter * rng.uniform(-1, 1)) * u
        dist = np.linalg.norm(p[:k] - q, axis=1)
        dist[j] = np.inf
        if dist.min() > 1.02 * r:
            p[k] = q
            k += 1
    return p


def replay_monitor(mission, res, **kw) -> Monitor:
    """Feed a recorded (record_every=1) simulation through the runtime monitor."""
    return monitor_trajectory(mission, res.t, res.p, res.v, res.u, min_separation=0.0, **kw)


def assert_energy_non_increasing(res):
    s = res.summary
    assert s["energy_increase_max"] <= E_TOL * max(abs(s["energy_initial"]), 1.0), s["energy_increase_max"]


# --------------------------------------------------------------------- Theorems 4.1-4.3


def flocking_case(rng, *, leader=False, obstacle=False, vmax=0.05):
    r, d = 2.0, 1.4
    n = int(rng.integers(4, 8))
    dim = int(rng.choice([2, 3]))
    p = tree_positions(rng, n, d, r, dim)
    v0 = np.zeros(dim)
    if leader:
        v0[0] = 0.1
    v = v0 + rng.uniform(-vmax, vmax, (n, dim))
    m = {"name": "guarantee", "law": "flocking", "dim": dim, "duration": 30.0, "dt": 0.05,
         "agents": {"count": n, "input_bound": rng.uniform(0.5, 3.0, n).tolist(), "sensing_radius": r,
                    "initial": {"position": p.tolist(), "velocity": v.tolist()}},
         "potential": {"psi_max": 1.0, "desired_distance": d}}
    if leader:
        k = int(rng.integers(0, n))
        m["agents"]["input_bound"][k] = float(rng.uniform(1.5, 3.0))  # room for h_k(ξ̂ + ν̂)
        m["leader"] = {"position": (p[k] + rng.uniform(-0.1, 0.1, dim)).tolist(), "velocity": v0.tolist(),
                       "informed": [k + 1], "gain": 1.0}
    if obstacle:
        # a sphere or a wall whose surface is 1-1.8 m from the agent farthest along -x (in range r)
        i = int(np.argmin(p[:, 0]))
        gap = rng.uniform(1.0, 1.8)
        if rng.uniform() < 0.5:
            c = p[i].copy()
            rad = 1.0
            c[0] -= rad + gap
            m["obstacles"] = [{"sphere": {"center": c.tolist(), "radius": rad}}]
        else:
            y = p[i].copy()
            y[0] -= gap
            nrm = np.zeros(dim)
            nrm[0] = 1.0
            m["obstacles"] = [{"wall": {"point": y.tolist(), "normal": nrm.tolist()}}]
        m["duration"] = 20.0
    return mission_from_dict(m)


@pytest.mark.parametrize("kind,cases", [("4.1", 5), ("4.2", 3), ("4.3", 4)])
def test_flocking_guarantees(kind, cases):
    rng = np.random.default_rng({"4.1": 11, "4.2": 12, "4.3": 13}[kind])
    done = tried = 0
    while done < cases:
        tried += 1
        assert tried <= 10 * cases, "preconditions almost never hold for this generator"
        m = flocking_case(rng, leader=kind == "4.2", obstacle=kind == "4.3")
        rep = check_mission(m)
        assert rep.theorem == kind
        if kind == "4.3":
            # Q̄ as stated can never hold (see test_theory_check); the proof needs the refined bound
            ok = all(c.holds for c in rep.conditions if c.required and "Q̄" not in c.name) \
                and rep.condition("refined").holds
        else:
            ok = rep.all_hold
        if not ok:
            continue
        done += 1
        res = simulate(m, record_every=1)
        s = res.summary
        assert s["edges_lost"] == 0 and s["connected_throughout"]
        assert s["min_pair_distance"] > 0.2  # no collision (σ_i > 0)
        assert s["min_sigma"] is None or s["min_sigma"] > 0
        assert s["clamp_engaged_steps"] == 0 and s["max_input_ratio"] <= 1.0
        assert_energy_non_increasing(res)
        if kind == "4.3":
            assert s["min_obstacle_clearance"] > 0
        # velocity mismatches stay within the bound of the proof of Theorem 4.1 (ii):
        # ‖ṽ_i‖ ≤ sqrt(2 V̄ / ω_i), ṽ relative to the WCOM / leader / obstacle frame
        Vbar = rep.condition("refined" if kind == "4.3" else "(4.14)").value
        omega = build_controller(m).fparams.omega
        if kind == "4.1":
            wm = omega[None, :, None]
            vt = res.v - (wm * res.v).sum(1, keepdims=True) / omega.sum()
        elif kind == "4.2":
            vt = res.v - res.leader_v[:, None, :]
        else:
            vt = res.v
        assert np.all(np.linalg.norm(vt, axis=2) <= np.sqrt(2 * Vbar / omega)[None, :] * (1 + 1e-9))
        v_init = metrics.velocity_spread(res.v[0])
        # velocities align (slowly: the gains are small so that (4.15) holds in every state)
        assert s["final_velocity_spread"] < (0.8 if kind != "4.3" else 1.0) * v_init
        assert s["energy_final"] < s["energy_initial"]
        if kind == "4.2":
            assert s["leader_velocity_error_final"] < np.abs(res.v[0] - res.leader_v[0]).max() * np.sqrt(3)
        mon = replay_monitor(m, res)
        assert mon.ok, mon.summary()["breaches"][:3]


def test_flocking_monitor_sees_what_the_sim_sees_when_conditions_fail():
    """Example 4.1-like: ε = 0.1 and fast initial velocities; (4.14) fails and edges are lost.
    The monitor replayed on the run counts the same lost links as the simulator."""
    rng = np.random.default_rng(5)
    n = 7
    p = np.array([[1.0 * k, 0.0] for k in range(n)])
    v = rng.uniform(-1.5, 1.5, (n, 2))
    m = mission_from_dict({
        "name": "ex41-like", "law": "flocking", "dim": 2, "duration": 10.0, "dt": 0.05,
        "agents": {"count": n, "input_bound": [1.0 + k for k in range(n)], "sensing_radius": 2.0,
                   "initial": {"position": p.tolist(), "velocity": v.tolist()}},
        "hysteresis": 0.1, "potential": {"psi_max": 1.0, "desired_distance": 1.0}})
    assert not check_mission(m).condition("(4.14)").holds
    res = simulate(m, record_every=1)
    mon = replay_monitor(m, res)
    assert mon.edges_lost == 2 * res.summary["edges_lost"]  # monitor counts both directions
    assert res.summary["edges_lost"] > 0  # the guarantee really is lost without (4.14)
    assert not mon.ok and mon.counts["edge_lost"] > 0
    assert res.summary["clamp_engaged_steps"] == 0  # input bound holds by construction anyway


# --------------------------------------------------------------------- Theorems 3.4-3.6


def proximity_case(rng, variant):
    r = 5.0
    n = int(rng.integers(3, 6))
    while True:
        p = rng.uniform(0, 6, (n, 2))
        if is_connected(proximity_neighbours(p, r)):
            break
    v = rng.uniform(-0.5, 0.5, (n, 2))
    d = {"name": "guarantee", "law": "consensus-proximity", "dim": 2, "duration": 10.0, "dt": 0.05,
         "agents": {"count": n, "mass": rng.uniform(0.5, 3.0, n).tolist(), "sensing_radius": r,
                    "initial": {"position": p.tolist(), "velocity": v.tolist()}},
         "potential": {"psi_max": 1000.0}, "hysteresis": 1.0}
    if variant != "3.4":
        d["leader"] = {"position": p.mean(0).tolist(), "velocity": [0.2, 0.0], "informed": [1], "gain": 1.0}
        if variant == "3.6":
            d["leader"]["acceleration"] = {"kind": "turn", "angular_rate": 0.2}
            d["duration"] = 4.0
    return mission_from_dict(d)


@pytest.mark.parametrize("variant,cases", [("3.4", 4), ("3.5", 3), ("3.6", 2)])
def test_proximity_consensus_guarantees(variant, cases):
    rng = np.random.default_rng({"3.4": 21, "3.5": 22, "3.6": 23}[variant])
    done = tried = 0
    while done < cases:
        tried += 1
        assert tried <= 10 * cases
        m = proximity_case(rng, variant)
        rep = check_mission(m)
        assert rep.theorem == variant
        if not rep.all_hold:
            continue
        done += 1
        res = simulate(m, record_every=1)
        s = res.summary
        assert s["edges_lost"] == 0 and s["connected_throughout"]
        assert_energy_non_increasing(res)
        assert s["energy_final"] < s["energy_initial"]
        if variant != "3.4":
            # proof of Theorem 3.5 (ii): h_i ‖p̃_i‖² ≤ 2 V̄ for informed agents, all along
            Vbar = rep.condition("Ω").value
            err = np.linalg.norm(res.p[:, 0, :] - res.leader_p, axis=1)
            assert err.max() <= np.sqrt(2 * Vbar / 1.0)
        if variant != "3.6":  # (3.6: velocities may first grow while potential is released)
            v0 = metrics.velocity_spread(res.v[0])
            assert s["final_velocity_spread"] < 0.5 * v0  # velocity consensus under way
        mon = replay_monitor(m, res)
        assert mon.edges_lost == 0 and mon.counts["connectivity"] == 0
        assert mon.counts["energy_increase"] == 0


# --------------------------------------------------------------------- Theorems 3.1-3.3

DIGRAPHS = {
    "ring6": [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1]],
    "ring6+chord": [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1], [1, 4]],
    "tree+back": [[1, 2], [1, 3], [2, 4], [3, 5], [5, 6], [6, 2], [4, 1]],
}


def _disagreement(res, gamma):
    """max_i ‖x_i − Σ_j γ_j x_j‖ over positions and velocities, per sample (T,)."""
    pm = np.einsum("j,tjk->tk", gamma, res.p)
    vm = np.einsum("j,tjk->tk", gamma, res.v)
    return np.linalg.norm(res.p - pm[:, None], axis=2).max(1) + np.linalg.norm(res.v - vm[:, None], axis=2).max(1)


@pytest.mark.parametrize("name", list(DIGRAPHS))
def test_theorem_3_1_gain_threshold_is_necessary_and_sufficient(name):
    edges = DIGRAPHS[name]
    mass = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    rng = np.random.default_rng(len(name))
    base = {"name": name, "law": "consensus-digraph", "dim": 2, "duration": 1.0, "dt": 0.2,
            "agents": {"count": 6, "mass": mass,
                       "initial": {"position": rng.uniform(-1, 1, (6, 2)).tolist(),
                                   "velocity": rng.uniform(-0.5, 0.5, (6, 2)).tolist()}},
            "graph": {"edges": edges}, "gains": {"kappa1": 1.0, "kappa2": 1.0}}
    m0 = mission_from_dict(base)
    thr = check_mission(m0).gain_condition["threshold"]
    A = spectra.digraph_adjacency(6, edges)
    Xi = spectra.xi_matrix(A, np.asarray(mass))
    lam = np.linalg.eigvals(Xi)
    lam_nz = lam[np.abs(lam) > 1e-9]
    w, vl = np.linalg.eig(Xi.T)
    gamma = np.real(vl[:, np.argmin(np.abs(w))])
    gamma /= gamma.sum()
    for factor in (1.1, 0.9):
        k2 = float(np.sqrt(factor * thr))
        m = m0.with_overrides({"gains.kappa2": k2})
        rep = check_mission(m)
        assert rep.all_hold is (factor > 1)
        rate = float(spectra.theta_eigenvalues(lam_nz, 1.0, k2).real.max())  # slowest mode (3.13)
        assert (rate < 0) is (factor > 1)
        T = 5.0 / abs(rate)
        res = simulate(m, duration=T, record_every=1)
        e = _disagreement(res, gamma)
        if factor > 1:
            assert e[-1] < 0.2 * e[0], (name, factor, e[0], e[-1])
        else:
            assert e[-1] > 5.0 * e[0], (name, factor, e[0], e[-1])


def test_theorems_3_2_and_3_3_leader_tracking():
    edges = DIGRAPHS["ring6"]
    rng = np.random.default_rng(3)
    base = {"name": "lf", "law": "consensus-digraph", "dim": 2, "duration": 40.0, "dt": 0.05,
            "agents": {"count": 6, "mass": [1, 2, 3, 4, 5, 6],
                       "initial": {"position": rng.uniform(-1, 1, (6, 2)).tolist(),
                                   "velocity": rng.uniform(-0.5, 0.5, (6, 2)).tolist()}},
            "graph": {"edges": edges}, "gains": {"kappa1": 1.0, "kappa2": 3.0},
            "leader": {"position": [0, 1], "velocity": [0.2, 0], "informed": [1], "gain": 1.0}}
    m = mission_from_dict(base)
    rep = check_mission(m)
    assert rep.theorem == "3.2" and rep.all_hold
    lam = np.array([complex(a, b) for a, b in rep.spectrum])  # eigenvalues of Ξ̂ = M⁻¹(L + H)
    rate = float(spectra.theta_eigenvalues(lam, 1.0, 3.0).real.max())
    assert rate < 0
    res = simulate(m.with_overrides({"dt": 0.1}), duration=6.0 / abs(rate))
    assert res.summary["leader_tracking_error_final"] < 0.05
    base["leader"].update(velocity=[-1, 0], acceleration={"kind": "turn", "angular_rate": 1.0})
    base["duration"] = 15.0
    m3 = mission_from_dict(base)
    rep3 = check_mission(m3)
    assert rep3.theorem == "3.3" and rep3.all_hold
    res3 = simulate(m3)
    assert res3.summary["leader_tracking_error_final"] < 0.05
