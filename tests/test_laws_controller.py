"""build_controller on missions: which equation runs, bad combinations (one-line MissionError),
the input conditions holding by construction in every state, the collective energies not
increasing while the topology is fixed, the exact solution of the implicit laws, σ_i (4.19)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleetctl.errors import MissionError
from fleetctl.laws import build_controller
from fleetctl.laws import flocking as F
from fleetctl.mission import mission_from_dict
from fleetctl.state import FleetState


def mission(law="flocking", n=6, dim=2, **kw):
    agents = kw.pop("agents", {})
    base = {"name": "t", "law": law, "dim": dim, "duration": 1.0, "dt": 0.01,
            "agents": {"count": n, "sensing_radius": 2.0, **agents}}
    if law == "consensus-digraph" and "graph" not in kw:
        base["graph"] = {"edges": [[k, k + 1] for k in range(1, n)] + [[n, 1]]}
    base.update(kw)
    return mission_from_dict(base)


CIRCLE = {"position": [0.0, 1.0], "velocity": [-1.0, 0.0], "acceleration": {"kind": "turn", "angular_rate": 1.0},
          "informed": [1]}
STRAIGHT = {"position": [0.0, 0.0], "velocity": [0.3, 0.1], "informed": [1, 2], "gain": [1.0, 0.5]}


@pytest.mark.parametrize("law,leader,variant", [
    ("consensus-digraph", None, "(3.3)"),
    ("consensus-digraph", STRAIGHT, "(3.16)-(3.17)"),
    ("consensus-digraph", CIRCLE, "(3.24)-(3.26)"),
    ("consensus-digraph", {**CIRCLE, "feedforward": False}, "(3.16)-(3.17)"),
    ("consensus-proximity", None, "(3.32)"),
    ("consensus-proximity", STRAIGHT, "(3.42)-(3.43)"),
    ("consensus-proximity", CIRCLE, "(3.47)-(3.49)"),
    ("consensus-proximity", {**STRAIGHT, "feedforward": True}, "(3.47)-(3.49)"),
    ("flocking", None, "(4.4)"),
    ("flocking", {**STRAIGHT, "gain": 0.5}, "(4.22)"),
])
def test_variant_selection(law, leader, variant):
    kw = {} if leader is None else {"leader": leader}
    c = build_controller(mission(law, **kw))
    assert c.variant == variant
    assert (c.leader(0.3) is None) == (leader is None)
    st = FleetState(0.0, np.c_[np.arange(6) * 0.8, np.zeros(6)], np.zeros((6, 2)))
    topo = c.init_topology(st)
    assert c.inputs(st, topo, c.leader(0.0)).shape == (6, 2)
    e = c.energy(st, topo, c.leader(0.0))
    assert c.warm_up() is c
    assert isinstance(e, float) and (math.isnan(e) if law == "consensus-digraph" else e >= 0)


@pytest.mark.parametrize("kw,field", [
    ({"offsets": [[0.0, 0.0]] * 6}, "offsets"),
    ({"agents": {"sensing_radius": [2.0, 2.0, 2.0, 2.0, 2.0, 3.0]}}, "agents.sensing_radius"),
    ({"potential": {"desired_distance": 2.5}}, "potential.desired_distance"),
    ({"potential": {"kind": "bounded"}}, "potential.kind"),
    ({"leader": {**STRAIGHT, "gain": 5.0}, "agents": {"input_bound": 1.0}}, "leader.gain"),
])
def test_bad_combinations_are_one_line_mission_errors(kw, field):
    with pytest.raises(MissionError) as ei:
        build_controller(mission("flocking", **kw))
    msg = str(ei.value)
    assert "\n" not in msg and field in msg and msg.startswith("<dict>")


def _random_state(rng, N, n, r, spread):
    p = rng.uniform(0, spread * r, (N, n))
    v = rng.normal(size=(N, n)) * rng.choice([0.01, 1.0, 100.0])
    return p, v


@pytest.mark.parametrize("with_leader,with_obstacles", [(False, False), (True, False), (False, True), (True, True)])
def test_input_bounds_hold_by_construction_in_every_state(with_leader, with_obstacles):
    """(4.15)/(4.26)/(4.32)/(4.35): ‖u_i‖ ≤ û_i for arbitrary states, up to complete graphs."""
    rng = np.random.default_rng(7)
    for case in range(25):
        N, n = int(rng.integers(2, 12)), int(rng.integers(2, 4))
        r = float(rng.uniform(1, 3))
        ub = rng.uniform(0.2, 3.0, N).tolist()
        kw = {"agents": {"count": N, "sensing_radius": r, "input_bound": ub},
              "gains": {"velocity_gain": float(rng.uniform(0.2, 2)), "tanh_scale": float(rng.uniform(0.2, 2))},
              "potential": {"psi_max": float(rng.uniform(0.1, 10)), "desired_distance": float(rng.uniform(0.2, 0.8) * r)}}
        if with_leader:
            kw["leader"] = {"position": [0.0] * n, "velocity": [1.0] * n, "informed": [1, N],
                            "gain": float(0.9 * min(ub[0], ub[-1]) / (0.5 * math.sqrt(n)))}
        if with_obstacles:
            kw["obstacles"] = [{"sphere": {"center": [r] * n, "radius": 0.5}},
                               {"wall": {"point": [0.0] * n, "normal": [1.0] + [0.0] * (n - 1)}}]
            kw["potential"]["obstacle_psi_max"] = float(rng.uniform(0.1, 10))
        c = build_controller(mission("flocking", n=N, dim=n, **kw))
        for spread in (0.05, 0.3, 1.0, 3.0):  # 0.05: every pair within r (complete graph)
            p, v = _random_state(rng, N, n, r, spread)
            st = FleetState(0.0, p, v)
            topo = c.init_topology(st)
            L = c.leader(float(rng.uniform(0, 10)))
            if L is not None:
                L = type(L)(L.p + rng.normal(size=n) * 50, L.v + rng.normal(size=n) * 20, L.a)
            u = c.inputs(st, topo, L)
            assert np.all(np.linalg.norm(u, axis=1) <= c.input_bounds * (1 + 1e-9)), (case, spread)


def _rk4_fixed(c, p, v, topo, t0, dt, steps):
    """RK4 on m_i v̇ = u_i with the topology held fixed; returns energies along the way."""
    m = c.mass[:, None]
    E = [c.energy(FleetState(t0, p, v), topo, c.leader(t0))]
    t = t0
    for _ in range(steps):
        def acc(tt, pp, vv):
            return c.inputs(FleetState(tt, pp, vv), topo, c.leader(tt)) / m
        a1 = acc(t, p, v)
        p2, v2 = p + 0.5 * dt * v, v + 0.5 * dt * a1
        a2 = acc(t + 0.5 * dt, p2, v2)
        p3, v3 = p + 0.5 * dt * v2, v + 0.5 * dt * a2
        a3 = acc(t + 0.5 * dt, p3, v3)
        p4, v4 = p + dt * v3, v + dt * a3
        a4 = acc(t + dt, p4, v4)
        p = p + dt / 6 * (v + 2 * v2 + 2 * v3 + v4)
        v = v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        t += dt
        E.append(c.energy(FleetState(t, p, v), topo, c.leader(t)))
    return np.array(E), p, v


@pytest.mark.parametrize("law,leader,obstacles", [
    ("consensus-proximity", None, False),
    ("consensus-proximity", STRAIGHT, False),
    ("consensus-proximity", CIRCLE, False),
    ("flocking", None, False),
    ("flocking", {**STRAIGHT, "gain": 0.5}, False),
    ("flocking", None, True),
])
def test_energy_does_not_increase_while_the_topology_is_fixed(law, leader, obstacles):
    """Lemmas 4.1, 4.2, 4.4 and the proofs of Theorems 3.4-3.6 on a fixed graph."""
    rng = np.random.default_rng(8)
    for case in range(3):
        N = 5
        kw = {"agents": {"count": N, "sensing_radius": 2.0, "mass": rng.uniform(0.5, 2, N).tolist(),
                         "input_bound": rng.uniform(0.5, 2, N).tolist()}}
        if leader is not None:
            kw["leader"] = leader
        if obstacles:
            kw["obstacles"] = [{"sphere": {"center": [4.0, 0.5], "radius": 0.7}},
                               {"wall": {"point": [0.0, -1.0], "normal": [0.0, 1.0]}}]
        if law == "flocking":
            kw["potential"] = {"psi_max": 1.0}
        c = build_controller(mission(law, n=N, **kw))
        p = np.c_[np.arange(N) * 0.9, rng.uniform(-0.2, 0.2, N)]
        v = rng.normal(size=(N, 2)) * 0.5 + ([1.0, 0.0] if obstacles else 0.0)
        topo = c.init_topology(FleetState(0.0, p, v))
        E, _, _ = _rk4_fixed(c, p, v, topo, 0.0, 0.01, 150)
        inc = np.diff(E)
        assert inc.max() <= 1e-7 * max(1.0, abs(E[0])), (case, inc.max())
        assert E[-1] < E[0]  # and it does dissipate


def test_exact_implicit_solution_is_the_limit_of_shared_accelerations():
    """(3.49) and (3.24): iterating the distributed form with the shared accelerations (Jacobi on
    L̂ v̇ = R) converges to what accel_mode='exact' returns."""
    rng = np.random.default_rng(9)
    for law in ("consensus-proximity", "consensus-digraph"):
        N = 6
        m = mission(law, n=N, leader=CIRCLE, agents={"count": N, "mass": rng.uniform(0.5, 3, N).tolist()})
        ex, sh = build_controller(m), build_controller(m, accel_mode="shared")
        p = np.c_[np.arange(N) * 0.7, np.zeros(N)]
        v = rng.normal(size=(N, 2))
        topo = ex.init_topology(FleetState(0.0, p, v))
        L = ex.leader(0.7)
        u_exact = ex.inputs(FleetState(0.7, p, v), topo, L)
        # the exact inputs are the fixed point of the distributed law ...
        a_ex = u_exact / ex.mass[:, None]
        np.testing.assert_allclose(sh.inputs(FleetState(0.7, p, v, a_ex), topo, L), u_exact, rtol=1e-9, atol=1e-9)
        # ... and the shared-acceleration iteration contracts towards it
        a = np.zeros((N, 2))
        err0 = np.abs(a - a_ex).max()
        for _ in range(300):
            a = sh.inputs(FleetState(0.7, p, v, a), topo, L) / ex.mass[:, None]
        assert np.abs(a - a_ex).max() < 1e-3 * err0


def test_compiled_and_numpy_flocking_paths_agree():
    rng = np.random.default_rng(10)
    for case in range(10):
        N, n = int(rng.integers(2, 40)), int(rng.integers(1, 4))
        c = build_controller(mission("flocking", n=N, dim=n,
                                     agents={"count": N, "input_bound": rng.uniform(0.5, 2, N).tolist()}))
        p = rng.uniform(0, 2.0 * N ** (1 / n), (N, n))
        v = rng.normal(size=(N, n))
        st = FleetState(0.0, p, v)
        topo = c.init_topology(st)
        c.use_kernels = True
        u1 = c.inputs(st, topo, None)
        c.use_kernels = False
        u2 = c.inputs(st, topo, None)  # numpy, pair layout
        np.testing.assert_allclose(u1, u2, rtol=1e-10, atol=1e-13)
        nb, fp = topo.neighbours, c.fparams
        u3 = F.flocking_inputs(p, v, nb.src, nb.dst, fp)  # numpy, every directed edge
        np.testing.assert_allclose(u1, u3, rtol=1e-10, atol=1e-13)


def test_sigma_is_the_collision_indicator():
    c = build_controller(mission("flocking", n=4))
    p = np.array([[0.0, 0.0], [0.5, 0.0], [0.5, 1.0], [10.0, 10.0]])
    st = FleetState(0.0, p, np.zeros((4, 2)))
    topo = c.init_topology(st)
    s = c.sigma(st, topo)
    nb = [[j for j in range(4) if j != i and np.linalg.norm(p[i] - p[j]) < 2.0] for i in range(4)]
    ref = [math.log(1 + math.prod(float(np.linalg.norm(p[i] - p[j])) for j in nb[i])) for i in range(4)]
    np.testing.assert_allclose(s, ref, rtol=1e-12)
    assert build_controller(mission("consensus-proximity")).sigma(st, topo) is None
    p[1] = p[0]  # a collision: σ = 0
    np.testing.assert_allclose(c.sigma(FleetState(0.0, p, np.zeros((4, 2))), topo)[0], 0.0, atol=1e-300)
