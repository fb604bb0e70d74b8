"""Runtime monitors: each breach kind is detected at its onset, reported once, and counted."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleetctl.graph import Neighbours, proximity_neighbours
from fleetctl.state import FleetState
from fleetctl.theory import Monitor


@dataclass(frozen=True)
class Topo:
    neighbours: Neighbours


def line(n, spacing=1.0, dim=2):
    p = np.zeros((n, dim))
    p[:, 0] = spacing * np.arange(n)
    return p


def st(p, t=0.0, v=None):
    return FleetState(t=t, p=np.asarray(p, float), v=np.zeros_like(p) if v is None else v)


def test_quiet_run_has_no_breach():
    rng = np.random.default_rng(0)
    p = line(10)
    topo = Topo(proximity_neighbours(p, 1.5))
    mon = Monitor(10, min_separation=0.3, input_bounds=np.full(10, 2.0), energy=lambda s, t: 5.0 - s.t)
    for k in range(50):
        assert mon.update(st(p + 0.01 * rng.standard_normal(p.shape), t=0.05 * k), topo,
                          rng.uniform(-1, 1, (10, 2))) == []
    s = mon.summary()
    assert s["ok"] and s["ticks"] == 50 and s["edges_lost"] == 0
    assert 0.9 < s["min_pair_distance"] < 1.1
    assert s["max_input_ratio"] <= 1.0


def test_separation_breach_onset_once_then_counted_then_cleared():
    p = line(4)
    topo = Topo(proximity_neighbours(p, 1.5))
    mon = Monitor(4, min_separation=0.5)
    assert mon.update(st(p), topo) == []
    q = p.copy()
    q[2, 0] = 1.2  # agents 2 and 3 (1-based) 0.2 m apart
    b = mon.update(st(q, 0.1), topo)
    assert [x.kind for x in b] == ["separation"]
    assert set(b[0].agents) == {2, 3} and abs(b[0].value - 0.2) < 1e-12
    assert mon.update(st(q, 0.2), topo) == []  # persists: not reported again
    assert mon.counts["separation"] == 2
    assert mon.update(st(p, 0.3), topo) == []
    q[2, 0] = 1.1
    assert [x.kind for x in mon.update(st(q, 0.4), topo)] == ["separation"]  # a new onset
    assert mon.summary()["worst"]["separation"] == 0.1 or abs(mon.summary()["worst"]["separation"] - 0.1) < 1e-12


def test_collision_with_zero_threshold():
    p = line(3)
    topo = Topo(proximity_neighbours(p, 1.5))
    mon = Monitor(3, min_separation=0.0)
    q = p.copy()
    q[1] = q[0]
    assert [x.kind for x in mon.update(st(q), topo)] == ["separation"]


def test_edge_loss_and_disconnection():
    p = line(5)
    nb0 = proximity_neighbours(p, 1.5)
    mon = Monitor(5)
    assert mon.update(st(p), Topo(nb0)) == []
    # add an edge (allowed), then lose an initial one (0-1)
    keep = [(a, b) for a, b in zip(nb0.src, nb0.dst)]
    nb1 = Neighbours.from_pairs(5, [a for a, _ in keep] + [0, 2], [b for _, b in keep] + [2, 0])
    assert mon.update(st(p, 0.1), Topo(nb1)) == []
    lost = [(a, b) for a, b in keep + [(0, 2), (2, 0)] if {a, b} != {0, 1}]
    nb2 = Neighbours.from_pairs(5, [a for a, _ in lost], [b for _, b in lost])
    kinds = [x.kind for x in mon.update(st(p, 0.2), Topo(nb2))]
    assert kinds == ["edge_lost"]  # still connected through 0-2
    assert mon.edges_lost == 2 and mon.initial_edges_lost == 2
    # now cut 3-4: disconnected
    cut = [(a, b) for a, b in lost if {a, b} != {3, 4}]
    nb3 = Neighbours.from_pairs(5, [a for a, _ in cut], [b for _, b in cut])
    kinds = sorted(x.kind for x in mon.update(st(p, 0.3), Topo(nb3)))
    assert kinds == ["connectivity", "edge_lost"]
    assert mon.switches == 3 and not mon.ok


def test_directed_monitor_uses_strong_connectivity():
    nb = Neighbours.from_pairs(3, [0, 1], [1, 2])  # a path 1 -> 2 -> 3: weakly, not strongly
    mon = Monitor(3, directed=True, check_edges=False)
    assert [x.kind for x in mon.update(st(line(3)), Topo(nb))] == ["connectivity"]
    mon2 = Monitor(3, directed=False, check_edges=False)
    assert mon2.update(st(line(3)), Topo(nb)) == []


def test_input_bound_breach_names_agents():
    p = line(4)
    topo = Topo(proximity_neighbours(p, 1.5))
    mon = Monitor(4, input_bounds=[1.0, 2.0, 3.0, 4.0])
    u = np.zeros((4, 2))
    u[:, 0] = [1.0, 2.0, 3.0, 4.0]  # exactly at the bounds: fine
    assert mon.update(st(p), topo, u) == []
    u[2, 1] = 1.0
    b = mon.update(st(p, 0.1), topo, u)
    assert [x.kind for x in b] == ["input_bound"] and b[0].agents == (3,)
    assert abs(mon.max_input_ratio - np.hypot(3, 1) / 3) < 1e-12


def test_energy_increase_only_between_switches():
    p = line(4)
    nbA = proximity_neighbours(p, 1.5)
    nbB = proximity_neighbours(p, 2.5)
    E = iter([3.0, 2.0, 1.9, 5.0, 4.0, 4.5])
    mon = Monitor(4, energy=lambda s, t: next(E))
    topoA, topoB = Topo(nbA), Topo(nbB)
    assert mon.update(st(p, 0.0), topoA) == []
    assert mon.update(st(p, 0.1), topoA) == []
    assert mon.update(st(p, 0.2), topoA) == []
    assert mon.update(st(p, 0.3), topoB) == []  # jump at a switch: allowed
    assert mon.update(st(p, 0.4), topoB) == []
    b = mon.update(st(p, 0.5), topoB)  # 4.0 -> 4.5 within a fixed topology
    assert [x.kind for x in b] == ["energy_increase"] and abs(b[0].value - 0.5) < 1e-12


def test_same_topology_object_is_cheap_path_and_equal_new_object_is_no_switch():
    p = line(6)
    nb = proximity_neighbours(p, 1.5)
    mon = Monitor(6, energy=lambda s, t: 1.0)
    mon.update(st(p), Topo(nb))
    mon.update(st(p, 0.1), Topo(proximity_neighbours(p, 1.5)))  # equal edges, new object
    assert mon.switches == 0


def test_obstacle_clearance_sphere_and_wall():
    p = line(3)
    topo = Topo(proximity_neighbours(p, 1.5))
    mon = Monitor(3, spheres=[([1.0, 3.0], 1.0)], walls=[([0.0, -1.0], [0.0, 1.0])], obstacle_clearance=0.5)
    assert mon.update(st(p), topo) == []
    q = p.copy()
    q[1, 1] = 1.6  # 0.4 m from the sphere surface
    b = mon.update(st(q, 0.1), topo)
    assert [x.kind for x in b] == ["obstacle"] and b[0].agents == (2,) and abs(b[0].value - 0.4) < 1e-12
    q = p.copy()
    q[2, 1] = -1.2  # behind the wall (inside the obstacle half-space)
    mon2 = Monitor(3, walls=[([0.0, -1.0], [0.0, 1.0])])
    b = mon2.update(st(q), topo)
    assert [x.kind for x in b] == ["obstacle"] and b[0].value < 0
    assert mon2.summary()["min_obstacle_clearance"] < 0


def test_fast_connected_agrees_with_scipy_components():
    from fleetctl.graph import is_connected, is_strongly_connected
    from fleetctl.theory.monitors import fast_connected

    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(2, 30))
        e = int(rng.integers(0, 3 * n))
        src = rng.integers(0, n, e)
        dst = rng.integers(0, n, e)
        keep = src != dst
        nb = Neighbours.from_pairs(n, src[keep], dst[keep])
        assert fast_connected(nb) == is_connected(nb)
        assert fast_connected(nb, strong=True) == is_strongly_connected(nb)


def test_monitor_matches_a_naive_reference_on_random_runs():
    """Separation, lost edges (all and initial), connectivity and input ratio agree with plain
    Python loops over random sequences of states and proximity topologies."""
    rng = np.random.default_rng(11)
    for _ in range(20):
        n = int(rng.integers(3, 12))
        ub = rng.uniform(0.5, 2.0, n)
        mon = Monitor(n, min_separation=0.4, input_bounds=ub)
        p = rng.uniform(0, 3, (n, 2))
        edges0 = prev = None
        lost_all = lost_init = 0
        dmin = np.inf
        ratio = 0.0
        for k in range(15):
            p = p + 0.3 * rng.standard_normal(p.shape)
            nb = proximity_neighbours(p, 1.5)
            u = rng.uniform(-2, 2, (n, 2))
            mon.update(st(p, 0.1 * k), Topo(nb), u)
            now = set(zip(nb.src.tolist(), nb.dst.tolist()))
            if prev is None:
                edges0 = now
            else:
                gone = prev - now
                lost_all += len(gone)
                lost_init += len(gone & edges0)
            prev = now
            dmin = min(dmin, min(np.linalg.norm(p[i] - p[j]) for i in range(n) for j in range(i + 1, n)))
            ratio = max(ratio, max(np.linalg.norm(u[i]) / ub[i] for i in range(n)))
        s = mon.summary()
        assert s["edges_lost"] == lost_all and s["initial_edges_lost"] == lost_init
        assert abs(s["min_pair_distance"] - dmin) < 1e-12
        assert abs(s["max_input_ratio"] - ratio) < 1e-12
        assert (s["breach_ticks"]["separation"] > 0) == (dmin < 0.4)


def test_from_controller_digraph_watches_separation_and_inputs_only():
    from fleetctl.laws import build_controller
    from fleetctl.mission import mission_from_dict

    m = mission_from_dict({"name": "dg", "law": "consensus-digraph", "dim": 2, "duration": 1.0,
                           "agents": {"count": 3, "input_bound": 1.0},
                           "graph": {"edges": [[1, 2], [2, 3], [3, 1]]}})
    ctrl = build_controller(m)
    mon = Monitor.from_controller(ctrl, m)
    p = line(3)
    s0 = st(p)
    topo = ctrl.init_topology(s0)
    u0 = ctrl.inputs(s0, topo, None)
    assert mon.update(s0, topo, 0.4 * u0 / np.abs(u0).max()) == []
    u = np.array([[2.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert [b.kind for b in mon.update(st(p, 0.1), topo, u)] == ["input_bound"]
    assert mon.summary()["max_energy_increase"] is None
