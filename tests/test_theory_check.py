"""check_mission: values, bounds and honesty of the theorem conditions (no simulation)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fleetctl.mission import mission_from_dict
from fleetctl.state import FleetState
from fleetctl.theory import check_mission, spectra

RING6 = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1]]


def digraph_mission(edges=RING6, n=6, k1=4.0, k2=3.0, mass=None, leader=None):
    d = {"name": "dg", "law": "consensus-digraph", "dim": 2, "duration": 1.0,
         "agents": {"count": n, "mass": mass or list(range(1, n + 1))},
         "graph": {"edges": edges}, "gains": {"kappa1": k1, "kappa2": k2}}
    if leader:
        d["leader"] = leader
    return mission_from_dict(d)


def proximity_mission(n=15, psi_max=100.0, r=5.0, eps=1.0, leader=None, initial=None):
    d = {"name": "px", "law": "consensus-proximity", "dim": 2, "duration": 1.0,
         "agents": {"count": n, "mass": list(range(1, n + 1)), "sensing_radius": r,
                    "initial": initial or {"position": {"box": [[0, 10], [0, 10]]},
                                           "velocity": {"box": [[0, 1], [0, 1]]}}},
         "hysteresis": eps, "potential": {"psi_max": psi_max}}
    if leader:
        d["leader"] = leader
    return mission_from_dict(d)


def flocking_mission(eps=0.1, positions=None, velocity=None, n=7, obstacles=None, leader=None):
    pos = positions if positions is not None else [[float(k), 0.0] for k in range(n)]
    vel = velocity if velocity is not None else {"box": [[-1.5, 1.5], [-1.5, 1.5]]}
    d = {"name": "fl", "law": "flocking", "dim": 2, "duration": 1.0,
         "agents": {"count": n, "input_bound": [float(k + 1) for k in range(n)], "sensing_radius": 2.0,
                    "initial": {"position": pos, "velocity": vel}},
         "hysteresis": eps, "potential": {"psi_max": 1.0, "desired_distance": 1.0}}
    if obstacles:
        d["obstacles"] = obstacles
    if leader:
        d["leader"] = leader
    return mission_from_dict(d)


# ------------------------------------------------------------------- Theorem 3.1 / 3.2 numbers


def test_threshold_reproduces_thesis_example_3_1_from_its_eigenvalues():
    # Example 3.1 lists the non-zero eigenvalues of Ξ and the bound κ2²/κ1 > 0.338
    lam = np.array([0.267 + 0.084j, 0.267 - 0.084j, 0.5, 0.666, 3.082, 0.0])
    assert spectra.gain_threshold(lam) == pytest.approx(0.338, abs=2e-3)


def test_threshold_of_example_3_2_eigenvalues():
    # Example 3.2 lists {0.667, 0.5, 4.062, 0.027, 0.263 ± 0.077i}; (3.23) gives κ2²/κ1 > 0.300
    lam = np.array([0.667, 0.5, 4.062, 0.027, 0.263 + 0.077j, 0.263 - 0.077j])
    assert spectra.gain_threshold(lam, include_zero=True) == pytest.approx(0.300, abs=2e-3)


def _random_st_digraph(rng, n):
    """Random weighted digraph with a directed spanning tree (a random tree plus extra edges)."""
    order = rng.permutation(n)
    edges = {}
    for k in range(1, n):
        parent = order[rng.integers(0, k)]
        edges[(int(parent), int(order[k]))] = rng.uniform(0.2, 2.0)
    for _ in range(rng.integers(0, 2 * n)):
        j, i = rng.choice(n, 2, replace=False)
        edges[(int(j), int(i))] = rng.uniform(0.2, 2.0)
    A = np.zeros((n, n))
    for (j, i), w in edges.items():
        A[i, j] = w
    return A


@settings(max_examples=150, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 9), factor=st.sampled_from([0.9, 1.1]))
def test_gain_threshold_is_the_hurwitz_boundary_of_theta(seed, n, factor):
    """(3.14) is necessary and sufficient: Θ = [[0, I], [−κ1Ξ, −κ2Ξ]] has all non-zero eigenvalues
    in the open left half-plane iff κ2²/κ1 > threshold (checked on the 2N×2N matrix itself)."""
    rng = np.random.default_rng(seed)
    A = _random_st_digraph(rng, n)
    mass = rng.uniform(0.5, 5.0, n)
    Xi = spectra.xi_matrix(A, mass)
    thr = spectra.gain_threshold(np.linalg.eigvals(Xi))
    if thr < 1e-6:  # real spectrum: every positive gain pair works
        thr_ok = True
        k1, k2 = 1.0, 0.05
        factor = 1.1
    else:
        thr_ok = False
        k1 = float(rng.uniform(0.2, 5.0))
        k2 = float(np.sqrt(factor * thr * k1))
    Theta = np.block([[np.zeros((n, n)), np.eye(n)], [-k1 * Xi, -k2 * Xi]])
    mu = np.linalg.eigvals(Theta)
    mu = mu[np.argsort(np.abs(mu))][2:]  # drop the double zero eigenvalue (λ = 0 of Ξ)
    if factor > 1 or thr_ok:
        assert mu.real.max() < 0
    else:
        assert mu.real.max() > 0


def test_digraph_report_shape_and_json():
    r = check_mission(digraph_mission())
    d = r.to_dict()
    json.dumps(d)
    assert set(d) >= {"mission", "law", "all_hold", "conditions", "gain_condition", "spectrum"}
    g = d["gain_condition"]
    assert g["value"] == pytest.approx(9 / 4)
    assert g["holds"] is (g["value"] > g["threshold"]) is d["all_hold"]
    for c in d["conditions"]:
        assert set(c) >= {"name", "theorem", "value", "bound", "holds", "detail"}
    assert len(d["spectrum"]) == 6


def test_gains_below_threshold_fail_and_above_hold():
    thr = check_mission(digraph_mission()).gain_condition["threshold"]
    lo = check_mission(digraph_mission(k1=1.0, k2=float(np.sqrt(0.95 * thr))))
    hi = check_mission(digraph_mission(k1=1.0, k2=float(np.sqrt(1.05 * thr))))
    assert not lo.all_hold and not lo.condition("(3.14)").holds
    assert hi.all_hold


def test_no_spanning_tree_fails():
    # two disjoint rings: no node reaches all others
    edges = [[1, 2], [2, 3], [3, 1], [4, 5], [5, 6], [6, 4]]
    r = check_mission(digraph_mission(edges=edges, k1=1, k2=10))
    assert not r.all_hold
    assert not r.condition("spanning tree").holds


def test_leader_must_root_a_spanning_tree():
    # agent 1 informed but nobody receives from 1's component: edges only among 2..6
    edges = [[2, 3], [3, 4], [4, 5], [5, 6], [6, 2]]
    lead = {"position": [0, 0], "informed": [1], "gain": 1.0}
    r = check_mission(digraph_mission(edges=edges, k1=1, k2=10, leader=lead))
    assert r.theorem == "3.2" and not r.all_hold
    assert not r.condition("rooted at the leader").holds
    ok = check_mission(digraph_mission(edges=RING6, k1=1, k2=10, leader=lead))
    assert ok.all_hold and ok.theorem == "3.2"


def test_accelerating_leader_is_theorem_3_3_any_positive_gains():
    lead = {"position": [0, 1], "velocity": [-1, 0], "acceleration": {"kind": "turn", "angular_rate": 1.0},
            "informed": [1], "gain": 1.0}
    r = check_mission(digraph_mission(k1=1.0, k2=0.01, leader=lead))
    assert r.theorem == "3.3" and r.all_hold
    assert not r.condition("exponential").holds and not r.condition("exponential").required


# ------------------------------------------------------------------- Theorems 3.4-3.6


def test_example_3_5_omega_is_empty_and_says_so():
    m = proximity_mission()
    r = check_mission(m)
    assert r.theorem == "3.4" and r.state_source == "draw"
    om = r.condition("Ω")
    assert not om.holds and om.bound == 100.0
    # N(N-1)/2 ψ(r-ε) alone exceeds ψ̂ = 100 for N = 15, r = 5, ε = 1
    assert om.value > 105 * 100 * 16 / (100 + 16) - 1e-9
    assert "empty" in om.detail and any("empty" in n for n in r.notes)
    assert r.condition("energy bound of the proof").required


def test_omega_as_stated_does_not_cover_long_initial_edges():
    """(3.37) and (3.38) hold but the proof's V(t0) + q·ψ(r−ε) < ψ̂ does not: with ψ̂ = 1710
    (Example 3.6's fleet) box draws whose initial edges are longer than r − ε carry more than
    ψ(r − ε) each, so V̄ of (3.37) undercounts the energy the proof adds up. Such a state is not
    certified (the proof's row is required)."""
    from fleetctl.laws import build_controller
    from fleetctl.state import FleetState

    lead = {"position": [5, 5], "velocity": [0.3, 0.2], "informed": [1, 8, 15], "gain": 1.0}
    m = proximity_mission(psi_max=1710.0, leader=lead)
    ctrl = build_controller(m)
    found = 0
    for seed in range(400):
        st = m.draw_state(np.random.default_rng(seed))
        r = check_mission(m, st)
        if not (r.condition("connected").holds and r.condition("(3.37)").holds and r.condition("Ω").holds):
            continue
        row = r.condition("energy bound of the proof")
        topo = ctrl.init_topology(st)
        q = 105 - topo.neighbours.n_edges // 2
        V0 = ctrl.energy(FleetState(0.0, st.p, st.v), topo, ctrl.leader(0.0))
        assert row.value == pytest.approx(V0 + q * float(ctrl.apf.psi(4.0)), rel=1e-12)
        assert row.bound == 1710.0 and row.holds == (row.value < 1710.0)
        if not row.holds:
            found += 1
            assert not r.all_hold and "longer than r − ε" in row.detail
    assert found >= 3


def test_proximity_small_fleet_can_meet_omega():
    pos = [[0, 0], [2, 0], [4, 0], [2, 2]]
    vel = [[0.1, 0], [0, 0.1], [0, 0], [0.05, 0.05]]
    m = proximity_mission(n=4, psi_max=1000.0, initial={"position": pos, "velocity": vel})
    r = check_mission(m)
    assert r.state_source == "explicit"
    assert r.all_hold, [c for c in r.failed]


def test_proximity_leader_variants():
    lead = {"position": [1, 1], "velocity": [0.1, 0], "informed": [1, 2], "gain": 1.0}
    assert check_mission(proximity_mission(leader=lead)).theorem == "3.5"
    lead["acceleration"] = {"kind": "turn", "angular_rate": 1.0}
    assert check_mission(proximity_mission(leader=lead)).theorem == "3.6"


def test_long_initial_edge_breaks_V_le_Vbar():
    # one initial edge at 4.9 m (> r - ε = 4): its potential exceeds ψ(r - ε), so V(t0) > V̄ for N = 2
    m = proximity_mission(n=2, psi_max=1000.0, initial={"position": [[0, 0], [4.9, 0]], "velocity": [[0, 0], [0, 0]]})
    r = check_mission(m)
    assert not r.condition("(3.37)").holds


# ------------------------------------------------------------------- Theorems 4.1-4.4


def test_example_4_1_energy_condition_cannot_hold_and_says_why():
    r = check_mission(flocking_mission(eps=0.1))
    assert r.theorem == "4.1"
    c = r.condition("(4.14)")
    assert not c.holds and "cannot hold" in c.detail
    assert r.condition("input condition").holds
    assert r.condition("(4.11)").holds


def test_flocking_with_eps_r_minus_d_near_lattice_holds():
    n = 7
    pos = [[1.0 * k, 0.0] for k in range(n)]
    vel = [[0.02, 0.0]] * n
    r = check_mission(flocking_mission(eps=1.0, positions=pos, velocity=vel))
    assert r.all_hold, r.failed
    # with velocities large, the same positions fail (kinetic energy alone above V̂)
    fast = [[1.5 * (-1) ** k, 1.5] for k in range(n)]
    assert not check_mission(flocking_mission(eps=1.0, positions=pos, velocity=fast)).condition("(4.14)").holds


def test_flocking_obstacles_literal_bound_never_holds_refined_can():
    n = 4
    pos = [[1.0 * k, 0.0] for k in range(n)]
    vel = [[0.0, 0.0]] * n
    obs = [{"sphere": {"center": [1.5, 10.0], "radius": 1.0}}]
    r = check_mission(flocking_mission(eps=1.0, positions=pos, velocity=vel, n=n, obstacles=obs))
    assert r.theorem == "4.3"
    lit = r.condition("Q̄")
    assert not lit.holds and "never" in lit.detail
    ref = r.condition("refined")
    assert not ref.required and ref.holds


def test_flocking_leader_h_range():
    n = 4
    pos = [[1.0 * k, 0.0] for k in range(n)]
    lead = {"position": [0, 0], "velocity": [0.1, 0], "informed": [4], "gain": 0.5}
    r = check_mission(flocking_mission(eps=1.0, positions=pos, velocity=[[0, 0]] * n, n=n, leader=lead))
    assert r.theorem == "4.2"
    assert r.condition("h_i").holds


def test_given_state_overrides_mission_state():
    m = flocking_mission(eps=1.0)
    far = FleetState(t=0.0, p=np.array([[5.0 * k, 0.0] for k in range(7)]), v=np.zeros((7, 2)))
    r = check_mission(m, far)
    assert r.state_source == "given"
    assert not r.condition("connected").holds


def test_feedforward_off_with_accelerating_leader_is_not_covered():
    # Example 3.3: law (3.17) with a leader on a circle -> Theorem 3.2 does not apply
    lead = {"position": [0, 1], "velocity": [-1, 0], "acceleration": {"kind": "turn", "angular_rate": 1.0},
            "informed": [1], "gain": 1.0, "feedforward": False}
    r = check_mission(digraph_mission(k1=1.0, k2=1.0, leader=lead))
    assert r.theorem == "3.2" and not r.all_hold
    assert not r.condition("constant-velocity leader").holds


def test_report_energy_matches_the_law_energy():
    """V(x(t0)) in the (3.37) row is the controller's own energy (3.36)."""
    from fleetctl.laws import build_controller

    pos = [[0, 0], [2, 0], [4, 0], [2, 2]]
    vel = [[0.1, 0], [0, 0.1], [0, 0], [0.05, 0.05]]
    m = proximity_mission(n=4, psi_max=1000.0, initial={"position": pos, "velocity": vel})
    ctrl = build_controller(m)
    s0 = FleetState(t=0.0, p=np.asarray(pos, float), v=np.asarray(vel, float))
    E = ctrl.energy(s0, ctrl.init_topology(s0), None)
    assert check_mission(m).condition("(3.37)").value == pytest.approx(E, rel=1e-12)


def test_leader_gain_outside_range_is_a_failed_condition_not_a_crash():
    n = 4
    pos = [[1.0 * k, 0.0] for k in range(n)]
    lead = {"position": [0, 0], "velocity": [0.1, 0], "informed": [1], "gain": 5.0}
    r = check_mission(flocking_mission(eps=1.0, positions=pos, velocity=[[0, 0]] * n, n=n, leader=lead))
    assert not r.all_hold and r.theorem == "4.2"
    assert "agent 1" in r.condition("h_i").detail


def test_xi_is_the_linearisation_of_the_flown_law():
    """Ξ = M⁻¹L used by (3.14) equals −(1/κ1) ∂(u/m)/∂p of the controller that sim/run use."""
    from fleetctl.laws import build_controller

    rng = np.random.default_rng(4)
    for _ in range(5):
        n = 5
        A = _random_st_digraph(rng, n)
        j_, i_ = np.nonzero(A.T)
        edges = [[int(j) + 1, int(i) + 1] for j, i in zip(j_, i_)]
        w = [float(A[i, j]) for j, i in zip(j_, i_)]
        mass = rng.uniform(0.5, 4.0, n).tolist()
        m = mission_from_dict({"name": "lin", "law": "consensus-digraph", "dim": 1, "duration": 1.0,
                               "agents": {"count": n, "mass": mass},
                               "graph": {"edges": edges, "weights": w}, "gains": {"kappa1": 2.0, "kappa2": 1.0}})
        ctrl = build_controller(m)
        z = np.zeros((n, 1))
        topo = ctrl.init_topology(FleetState(t=0.0, p=z, v=z))
        J = np.empty((n, n))
        for k in range(n):
            e = np.zeros((n, 1))
            e[k] = 1.0
            J[:, k] = ctrl.inputs(FleetState(t=0.0, p=e, v=z), topo, None)[:, 0] / np.asarray(mass)
        np.testing.assert_allclose(-J / 2.0, spectra.xi_matrix(A, np.asarray(mass)), atol=1e-12)
