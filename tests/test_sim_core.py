"""The integrator itself, on controllers with known answers (independent of fleetctl.laws).

The controllers here are test doubles of the Controller contract (docs/DESIGN.md) whose exact
solutions are known, so the RK4 scheme, the topology bookkeeping, the energy-increase metric, the
clamp and the recording can be checked for what they compute.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from fleetctl.graph import Neighbours, proximity_neighbours
from fleetctl.mission import mission_from_dict
from fleetctl.sim import simulate
from fleetctl.state import LeaderState


@dataclass(frozen=True)
class Topo:
    neighbours: Neighbours


class Spring:
    """u_i = -k p_i (force): each agent is a harmonic oscillator with ω_i = sqrt(k / m_i).

    Topology: plain proximity graph of radius r (no hysteresis), so edges appear and vanish.
    Energy: Σ ½ (k |p_i|² + m_i |v_i|²), conserved by the exact flow.
    """

    law = "test-spring"

    def __init__(self, mass, k=1.0, r=1.0, bounds=None, gain=1.0):
        self.mass = np.asarray(mass, float)
        self.k = k
        self.r = r
        self.input_bounds = bounds
        self.gain = gain
        self.calls = 0

    def init_topology(self, state):
        return Topo(proximity_neighbours(state.p, self.r))

    def update_topology(self, topo, state):
        return Topo(proximity_neighbours(state.p, self.r))

    def inputs(self, state, topo, leader):
        self.calls += 1
        return -self.gain * self.k * state.p

    def energy(self, state, topo, leader):
        return 0.5 * float(self.k * (state.p**2).sum() + (self.mass[:, None] * state.v**2).sum())

    def leader(self, t):
        return None

    def sigma(self, state, topo):
        return None  # no collision indicators (4.19) for this double

    def step_rate(self, state, topo):
        return None  # no stiffness bound: sim steps at dt


def _mission(n=2, dim=2, duration=1.0, dt=0.01, **agents):
    a = {"count": n, "mass": 1.0}
    a.update(agents)
    return mission_from_dict({"name": "t", "law": "flocking", "dim": dim, "duration": duration,
                              "dt": dt, "agents": a})


def _exact(p0, v0, m, k, t):
    w = np.sqrt(k / m)[:, None]
    return p0 * np.cos(w * t) + v0 / w * np.sin(w * t), -p0 * w * np.sin(w * t) + v0 * np.cos(w * t)


def _state(p, v):
    from fleetctl.state import FleetState

    return FleetState(t=0.0, p=np.asarray(p, float), v=np.asarray(v, float))


def test_rk4_matches_the_exact_oscillator_and_converges_at_fourth_order():
    rng = np.random.default_rng(0)
    for trial in range(5):
        n = 4
        m = rng.uniform(0.5, 3.0, n)
        p0 = rng.normal(size=(n, 2)) * 10  # far apart: no edges needed
        p0[:, 0] += np.arange(n) * 100
        v0 = rng.normal(size=(n, 2))
        errs = []
        for dt in (0.04, 0.02):
            mis = _mission(n=n, duration=2.0, dt=dt, mass=m.tolist())
            ctrl = Spring(m, k=2.0, r=0.1)
            res = simulate(mis, controller=ctrl, state=_state(p0, v0), record_every=1, check=_no_check)
            pe, ve = _exact(p0, v0, m, 2.0, res.t[:, None, None])
            scale = np.abs(p0).max() + np.abs(v0).max()
            errs.append(max(np.abs(res.p - pe).max(), np.abs(res.v - ve).max()) / scale)
            assert ctrl.calls == 4 * res.summary["steps"] + 1
        assert errs[0] < 1e-5
        assert 10 < errs[0] / errs[1] < 22  # 2^4 = 16


def _no_check(mission, state):
    class R:
        conditions = []
        all_hold = True

        def to_dict(self):
            return {"mission": mission.model.name, "law": mission.model.law, "all_hold": True, "conditions": []}

    return R()


class StiffSpring(Spring):
    """Spring whose rate bound sim uses to sub-divide the step: ω = sqrt(k/m) (exact)."""

    def step_rate(self, state, topo):
        return float(np.sqrt(self.k / self.mass).max())


def _rk4_oscillator(p0, v0, m, k, h, n):
    """The exact discrete flow of n classical RK4 steps of length h on m_i p̈ = −k p (per agent
    the 2×2 map R(hA) = I + hA + (hA)²/2 + (hA)³/6 + (hA)⁴/24, A = [[0, 1], [−ω_i², 0]])."""
    p, v = np.array(p0, float), np.array(v0, float)
    out = []
    for i, mi in enumerate(m):
        A = np.array([[0.0, 1.0], [-k / mi, 0.0]]) * h
        R = np.eye(2) + A + A @ A / 2 + A @ A @ A / 6 + A @ A @ A @ A / 24
        out.append(np.linalg.matrix_power(R, n) @ np.stack([p[i], v[i]]))
    out = np.array(out)
    return out[:, 0], out[:, 1]


def test_a_stiff_law_is_integrated_in_substeps_that_resolve_it():
    # ω = 100 rad/s with dt = 0.1: h·ω = 10, far outside RK4's stability region (|hλ| < 2.6)
    m = np.array([1.0, 4.0])
    p0, v0 = np.array([[1.0, 0.0], [50.0, 0.5]]), np.array([[0.0, 2.0], [1.0, 0.0]])
    mis = _mission(n=2, duration=1.0, dt=0.1, mass=m.tolist())
    res = simulate(mis, controller=StiffSpring(m, k=1e4, r=0.1), state=_state(p0, v0), record_every=1,
                   check=_no_check)
    s = res.summary
    assert res.substeps == s["steps"] * (10 - 1) and "substeps" not in s  # ceil(h·ω / 1) = 10 sub-steps per step
    # exactly 10 RK4 steps of h/10 per step: the discrete flow of RK4 at hω = 1
    for k in range(1, res.t.size):
        pe, ve = _rk4_oscillator(p0, v0, m, 1e4, 0.01, 10 * k)
        assert np.abs(res.p[k] - pe).max() < 1e-9 * np.abs(p0).max()
        assert np.abs(res.v[k] - ve).max() < 1e-9 * (np.abs(v0).max() + 100 * np.abs(p0).max())
    assert s["energy_increase_max"] < 1e-12 * s["energy_initial"]  # RK4 at hω ≤ 1 dissipates, never pumps
    # the same law without a rate bound: RK4 at hω = 10 amplifies by |R(10i)| ≈ 400 per step
    bres = simulate(mis, controller=Spring(m, k=1e4, r=0.1), state=_state(p0, v0), check=_no_check)
    blown = bres.summary
    assert bres.substeps == 0 and blown["energy_final"] > 1e40 * blown["energy_initial"]


def test_a_step_that_ends_stiffer_than_it_starts_is_taken_again_in_substeps():
    """A soft spring with a stiff wall at x = 1: an agent arriving fast starts its step in the soft
    region (one step looks fine), and the step's stages enter the wall (its end state may even
    have bounced out again); sim takes that step again, divided, so
    the energy the exact flow conserves is not pumped up (no increase), while the step count
    stays that of dt."""

    class Wall(Spring):
        K_WALL = 1e5

        def inputs(self, state, topo, leader):
            x = state.p
            return -self.k * x - self.K_WALL * np.maximum(x - 1.0, 0.0)

        def energy(self, state, topo, leader):
            x = state.p
            wall = 0.5 * self.K_WALL * float((np.maximum(x - 1.0, 0.0) ** 2).sum())
            return 0.5 * float(self.k * (x**2).sum() + (self.mass[:, None] * state.v**2).sum()) + wall

        def step_rate(self, state, topo):
            inside = np.any(state.p > 1.0)
            return float(np.sqrt((self.k + (self.K_WALL if inside else 0.0)) / self.mass.min()))

    mis = _mission(n=1, duration=1.0, dt=0.02)
    st = _state([[0.5, 0.0]], [[5.0, 0.0]])
    res = simulate(mis, controller=Wall([1.0]), state=st, check=_no_check)
    s = res.summary
    assert s["steps"] == 50 and res.substeps > 0
    assert s["energy_increase_max"] <= 1e-6 * s["energy_initial"]
    # RK4 at h·rate ≤ 1 dissipates a little where the exact flow conserves (here 3.5 %)
    assert s["energy_final"] == pytest.approx(s["energy_initial"], rel=0.05)


def test_last_step_is_shortened_to_end_exactly_at_duration():
    mis = _mission(n=1, duration=0.105, dt=0.01)
    res = simulate(mis, controller=Spring([1.0]), state=_state([[1.0, 0]], [[0, 0]]), record_every=1, check=_no_check)
    assert res.summary["steps"] == 11
    assert res.t[-1] == pytest.approx(0.105)
    pe, _ = _exact(np.array([[1.0, 0]]), np.zeros((1, 2)), np.array([1.0]), 1.0, 0.105)
    assert np.allclose(res.p[-1], pe, atol=1e-9)


def test_edges_lost_and_connectivity_are_counted_from_the_topology():
    # two free agents (k = 0) separating at 2 m/s relative speed from 0.5 m: the edge (r = 1)
    # exists until t = 0.25 s and is lost then; a third agent approaches agent 1 and gains an edge.
    p0 = [[0.0, 0.0], [0.5, 0.0], [-3.0, 0.0]]
    v0 = [[-1.0, 0.0], [1.0, 0.0], [4.0, 0.0]]
    mis = _mission(n=3, duration=1.0, dt=0.01)
    res = simulate(mis, controller=Spring([1, 1, 1], k=0.0, r=1.0), state=_state(p0, v0), check=_no_check)
    s = res.summary
    assert s["edges_initial"] == 1
    assert s["edges_lost"] >= 1
    assert s["edges_added"] >= 1
    assert s["connected_throughout"] is False
    assert s["strongly_connected_throughout"] is None  # undirected
    assert res.switch_times[0] == pytest.approx(0.25, abs=0.011)
    # min pair distance is over every step: agents 1 and 3 meet at t = 0.6 s
    assert s["min_pair_distance"] == pytest.approx(0.0, abs=0.06)
    assert s["final_velocity_spread"] == pytest.approx(5.0)


def test_energy_increase_is_zero_for_a_conserving_flow_and_positive_for_a_pumping_one():
    p0 = [[1.0, 0.0]]
    mis = _mission(n=1, duration=3.0, dt=0.01)
    res = simulate(mis, controller=Spring([1.0]), state=_state(p0, [[0, 0.5]]), check=_no_check)
    assert res.summary["energy_increase_max"] < 1e-8
    assert res.summary["energy_initial"] == pytest.approx(res.summary["energy_final"], rel=1e-8)

    class Pump(Spring):
        def inputs(self, state, topo, leader):  # u = +c v pumps energy in: dE/dt = c|v|²
            return -self.k * state.p + 0.2 * state.v

    res = simulate(mis, controller=Pump([1.0]), state=_state(p0, [[0, 0.5]]), check=_no_check)
    s = res.summary
    assert s["energy_increase_max"] == pytest.approx(s["energy_final"] - s["energy_initial"], rel=1e-6)
    assert s["energy_increase_max"] > 0.1


def test_energy_increase_restarts_at_each_switch():
    # energy = number of edges * 10 + tiny decrease: jumps only at switches -> increase 0
    class Jumpy(Spring):
        def energy(self, state, topo, leader):
            return 10.0 * topo.neighbours.n_edges - 1e-3 * state.t

    p0 = [[0.0, 0.0], [3.0, 0.0]]
    v0 = [[1.0, 0.0], [-1.0, 0.0]]  # meet, edge appears (energy jumps up by 20)
    mis = _mission(n=2, duration=2.0, dt=0.01)
    res = simulate(mis, controller=Jumpy([1, 1], k=0.0, r=1.0), state=_state(p0, v0), check=_no_check)
    assert res.summary["n_switches"] >= 1
    assert res.summary["energy_increase_max"] == 0.0
    assert res.energy.max() > 19.9


def test_clamp_is_a_last_guard_that_is_counted_and_respected():
    mis = _mission(n=3, duration=0.5, dt=0.01, input_bound=[0.5, 1.0, 2.0])
    p0 = [[10.0, 0.0], [0.0, 20.0], [30.0, 30.0]]
    ctrl = Spring([1, 1, 1], k=1.0, r=0.1, bounds=np.array([0.5, 1.0, 2.0]))
    res = simulate(mis, controller=ctrl, state=_state(p0, np.zeros((3, 2))), record_every=1, check=_no_check)
    assert res.summary["clamp_engaged_steps"] == res.summary["steps"]
    assert res.summary["max_input_ratio"] > 5
    # applied acceleration (finite difference of v) never beyond the bound
    acc = np.diff(res.v, axis=0) / np.diff(res.t)[:, None, None]
    assert np.all(np.linalg.norm(acc, axis=2) <= np.array([0.5, 1.0, 2.0]) * (1 + 1e-6))
    ctrl = Spring([1, 1, 1], k=1.0, r=0.1, bounds=np.array([50.0, 50.0, 50.0]))
    res = simulate(mis, controller=ctrl, state=_state(p0, np.zeros((3, 2))), check=_no_check)
    assert res.summary["clamp_engaged_steps"] == 0
    assert res.summary["max_input_ratio"] < 1


def test_recording_stride_progress_and_shapes():
    mis = _mission(n=5, dim=3, duration=1.0, dt=0.01)
    calls = []
    rng = np.random.default_rng(1)
    st = _state(rng.normal(size=(5, 3)), rng.normal(size=(5, 3)))
    res = simulate(mis, controller=Spring(np.ones(5)), state=st, record_every=7, check=_no_check,
                   progress=lambda d, t: calls.append((d, t)))
    assert res.t.shape == (len(range(0, 100, 7)) + 1,)
    assert res.p.shape == res.v.shape == res.u.shape == (res.t.shape[0], 5, 3)
    assert res.t[-1] == pytest.approx(1.0) and res.t[1] == pytest.approx(0.07)
    assert calls[-1] == (100, 100)
    assert all(b == 100 for _, b in calls) and [a for a, _ in calls] == sorted(a for a, _ in calls)
    full = simulate(mis, controller=Spring(np.ones(5)), state=st, record_every=1, check=_no_check)
    assert np.array_equal(full.p[::7], res.p[:-1]) and np.array_equal(full.p[-1], res.p[-1])
    # metrics do not depend on the stride
    for key in ("min_pair_distance", "energy_increase_max", "final_velocity_spread"):
        assert full.summary[key] == res.summary[key]


def test_box_draws_are_deterministic_for_a_seed():
    d = {"name": "b", "law": "flocking", "dim": 2, "duration": 0.3, "dt": 0.01,
         "agents": {"count": 6, "initial": {"position": {"box": [[0, 5], [0, 5]]},
                                            "velocity": {"box": [[-1, 1], [-1, 1]]}}}}
    mis = mission_from_dict(d)
    a = simulate(mis, controller=Spring(np.ones(6)), seed=11, check=_no_check)
    b = simulate(mis, controller=Spring(np.ones(6)), seed=11, check=_no_check)
    c = simulate(mis, controller=Spring(np.ones(6)), seed=12, check=_no_check)
    assert np.array_equal(a.p, b.p) and np.array_equal(a.u, b.u)
    assert not np.array_equal(a.p[0], c.p[0])
    assert np.all((a.p[0] >= 0) & (a.p[0] <= 5))
    assert a.summary["seed"] == 11


def test_leader_tracking_error_uses_informed_agents_and_offsets():
    class Follow(Spring):
        def leader(self, t):
            return LeaderState(p=np.array([t, 0.0]), v=np.array([1.0, 0.0]), a=np.zeros(2))

        def inputs(self, state, topo, leader):  # PD onto leader + offset, strong gains
            off = np.array([[0.0, 1.0], [0.0, -1.0]])
            return -25 * (state.p - off - leader.p) - 10 * (state.v - leader.v)

    d = {"name": "l", "law": "consensus-proximity", "dim": 2, "duration": 5.0, "dt": 0.01,
         "agents": {"count": 2}, "offsets": [[0.0, 1.0], [0.0, -1.0]],
         "leader": {"position": [0, 0], "velocity": [1, 0], "informed": [1]}}
    mis = mission_from_dict(d)
    res = simulate(mis, controller=Follow([1, 1]), state=_state([[3, 3], [-2, 0]], np.zeros((2, 2))), check=_no_check)
    assert res.summary["leader_tracking_error_final"] < 1e-3
    assert res.summary["leader_velocity_error_final"] < 1e-3
    assert res.leader_p.shape == (res.t.shape[0], 2)
    assert res.leader_p[-1] == pytest.approx([5.0, 0.0])


def test_automatic_recording_stride_bounds_memory():
    from fleetctl.sim import auto_record_every

    rng = np.random.default_rng(5)
    for _ in range(200):
        steps = int(rng.integers(1, 10**7))
        N = int(rng.integers(1, 100001))
        dim = int(rng.integers(1, 4))
        k = auto_record_every(steps, N, dim)
        frames = len(range(0, steps, k)) + 1
        assert frames <= 20001
        assert frames * 3 * N * dim * 8 <= 256 * 2**20 or frames == 2  # within budget
        if k > 1:  # and not needlessly coarse
            prev = len(range(0, steps, k - 1)) + 1
            assert prev > 20001 or prev * 3 * N * dim * 8 > 256 * 2**20


def test_bad_duration_and_stride_are_usage_errors():
    from fleetctl.errors import UsageError

    mis = _mission(n=1, duration=0.1)
    st = _state([[0.0, 0.0]], [[0.0, 0.0]])
    with pytest.raises(UsageError):
        simulate(mis, controller=Spring([1.0]), state=st, duration=-1.0, check=_no_check)
    with pytest.raises(UsageError):
        simulate(mis, controller=Spring([1.0]), state=st, record_every=-2, check=_no_check)


def test_divergence_is_a_clear_error():
    from fleetctl.sim import SimulationDiverged

    class Blowup(Spring):
        def inputs(self, state, topo, leader):
            return 1e200 * np.ones_like(state.p) * (1 + np.abs(state.v))

    mis = _mission(n=2, duration=5.0, dt=0.1)
    with pytest.raises(SimulationDiverged) as ei, np.errstate(over="ignore", invalid="ignore"):
        simulate(mis, controller=Blowup([1, 1]), state=_state([[0, 0], [1, 1]], np.zeros((2, 2))), check=_no_check)
    assert "diverged at t =" in str(ei.value) and ei.value.exit_code == 1


def test_check_false_skips_the_theorem_conditions():
    mis = _mission(n=2, duration=0.1)
    st = _state([[0.0, 0.0], [0.5, 0.0]], np.zeros((2, 2)))
    r = simulate(mis, controller=Spring([1, 1]), state=st, check=False)
    assert r.summary["theorem_conditions"] is None
    r = simulate(mis, controller=Spring([1, 1]), state=st, check=_no_check)
    assert r.summary["theorem_conditions"]["all_hold"] is True
