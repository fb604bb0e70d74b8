"""The mission goal (fleetctl.goal): its quantities, the hold rule, and sim's goal_reached_t."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.goal import GoalTracker, goal_holds, goal_reached_time, goal_time_from_series, goal_values
from fleetctl.mission import mission_from_dict
from fleetctl.mission.schema import Goal
from fleetctl.sim import simulate


def test_quantities_match_their_definitions_on_random_fleets():
    rng = np.random.default_rng(7)
    g = Goal(velocity_spread=1.0, position_spread=1.0, leader_velocity_error=1.0)
    for _ in range(200):
        N, n = rng.integers(1, 12), rng.integers(1, 4)
        p, v, o = rng.normal(size=(3, N, n))
        lv = rng.normal(size=n)
        val = goal_values(g, p, v, offsets=o, leader_v=lv)
        q = p - o
        want_v = 2 * max(np.linalg.norm(v[i] - v.mean(0)) for i in range(N)) if N > 1 else 0.0
        want_p = 2 * max(np.linalg.norm(q[i] - q.mean(0)) for i in range(N)) if N > 1 else 0.0
        want_l = max(np.linalg.norm(v[i] - lv) for i in range(N))
        assert val["velocity_spread"] == pytest.approx(want_v, abs=1e-12)
        assert val["position_spread"] == pytest.approx(want_p, abs=1e-12)
        assert val["leader_velocity_error"] == pytest.approx(want_l, abs=1e-12)
        # an upper bound of the pairwise diameter, within a factor 2
        diam = max((np.linalg.norm(v[i] - v[j]) for i in range(N) for j in range(N)), default=0.0)
        assert diam - 1e-12 <= val["velocity_spread"] <= 2 * diam + 1e-12
    # only the named quantities; a leader error without a leader is never met
    only = Goal(velocity_spread=0.5)
    assert set(goal_values(only, p, v)) == {"velocity_spread"}
    lead = Goal(leader_velocity_error=0.5)
    assert not goal_holds(lead, goal_values(lead, p, v, leader_v=None))


def _series(spread_at, t):
    """Two agents whose velocity spread 2·max‖v_i − v̄‖ is spread_at(t)."""
    s = np.array([spread_at(x) for x in t])
    v = np.zeros((t.size, 2, 2))
    v[:, 0, 0] = s / 2
    v[:, 1, 0] = -s / 2
    return np.zeros_like(v), v, s


def test_hold_rule_counts_an_unbroken_stretch_and_after_s():
    t = np.round(np.arange(0, 20, 0.1), 10)
    # below 0.1 from t = 3 to 5 (2 s, a break), then again from t = 8 on
    p, v, s = _series(lambda x: 0.05 if (3 <= x < 5 or x >= 8) else 1.0, t)
    assert goal_reached_time(Goal(velocity_spread=0.1, hold_s=1.5), t, p, v) == pytest.approx(4.5)
    assert goal_reached_time(Goal(velocity_spread=0.1, hold_s=3.0), t, p, v) == pytest.approx(11.0)
    # after_s: the stretch counts from after_s
    assert goal_reached_time(Goal(velocity_spread=0.1, hold_s=1.5, after_s=9.0), t, p, v) == pytest.approx(10.5)
    assert goal_reached_time(Goal(velocity_spread=0.1, hold_s=0.0), t, p, v) == pytest.approx(3.0)
    assert goal_reached_time(Goal(velocity_spread=0.01), t, p, v) is None
    # brute force over random series: the first k with s < tol on [k0, k] and t_k − max(t_k0, after) >= hold
    rng = np.random.default_rng(3)
    for _ in range(100):
        s = rng.choice([0.05, 1.0], size=t.size, p=[0.8, 0.2])
        v = np.zeros((t.size, 2, 1))
        v[:, 0, 0], v[:, 1, 0] = s / 2, -s / 2
        g = Goal(velocity_spread=0.1, hold_s=float(rng.choice([0.0, 0.3, 1.0])), after_s=float(rng.choice([0.0, 2.0])))
        want, start = None, None
        for k in range(t.size):
            if s[k] >= 0.1:
                start = None
                continue
            start = t[k] if start is None else start
            if t[k] >= g.after_s and t[k] - max(start, g.after_s) >= g.hold_s - 1e-9:
                want = t[k]
                break
        assert goal_reached_time(g, t, np.zeros_like(v), v) == want


def test_tracker_progress_line():
    tr = GoalTracker(Goal(velocity_spread=0.1, hold_s=3.0))
    assert tr.progress(0.0) == ""
    v = np.array([[0.02, 0.0], [-0.02, 0.0]])
    tr.update(1.0, np.zeros((2, 2)), v)
    tr.update(2.2, np.zeros((2, 2)), v)
    assert tr.progress(2.2) == "goal v_spread=0.04/0.1 held 1.2/3s"  # 2·max‖v_i − v̄‖
    tr.update(2.3, np.zeros((2, 2)), 10 * v)  # broken: the count restarts
    assert tr.progress(2.3) == "goal v_spread=0.4/0.1 held 0.0/3s"


def test_tracker_stays_reached():
    tr = GoalTracker(Goal(position_spread=1.0, hold_s=0.0))
    p = np.zeros((3, 2))
    assert tr.update(0.0, p, p) and tr.reached_t == 0.0
    assert tr.update(1.0, p + np.arange(3)[:, None] * 10, p) and tr.reached_t == 0.0


CONSENSUS = {
    "name": "goal-consensus", "law": "consensus-proximity", "dim": 2, "duration": 20.0,
    "agents": {"count": 3, "sensing_radius": 4.0,
               "initial": {"position": [[0, 0], [2.5, 0], [1.0, 2.0]],
                           "velocity": [[0.4, 0], [0, 0.3], [-0.2, 0]]}},
    "hysteresis": 0.3,
    "goal": {"velocity_spread": 0.05, "position_spread": 0.3, "hold_s": 1.0},
}


def test_sim_reports_when_the_goal_would_have_ended_the_flight():
    m = mission_from_dict(CONSENSUS)
    r = simulate(m)
    tg = r.summary["goal_reached_t"]
    assert tg is not None and 1.0 <= tg < 20.0
    k = int(np.searchsorted(r.t, tg))
    # the goal holds on the hold_s before tg and fails just before that stretch
    g = m.model.goal
    win = (r.t >= tg - g.hold_s - 1e-9) & (r.t <= tg + 1e-9)
    for j in np.nonzero(win)[0]:
        assert goal_holds(g, goal_values(g, r.p[j], r.v[j]))
    j0 = np.nonzero(win)[0][0] - 1
    assert not goal_holds(g, goal_values(g, r.p[j0], r.v[j0]))
    assert r.t[k] == pytest.approx(tg)
    # the simulation still ran to the end; no goal: null
    assert r.summary["duration_s"] == pytest.approx(20.0)
    d = dict(CONSENSUS)
    d.pop("goal")
    assert simulate(mission_from_dict(d), duration=1.0).summary["goal_reached_t"] is None


def test_the_series_form_agrees_with_the_tracker():
    rng = np.random.default_rng(11)
    t = np.round(np.arange(0, 10, 0.05), 10)
    for _ in range(100):
        s = rng.choice([0.05, 1.0], size=t.size, p=[0.85, 0.15])
        v = np.zeros((t.size, 2, 1))
        v[:, 0, 0], v[:, 1, 0] = s / 2, -s / 2
        g = Goal(velocity_spread=0.1, hold_s=float(rng.choice([0.0, 0.2, 0.6])), after_s=float(rng.choice([0.0, 1.5])))
        assert goal_time_from_series(g, t, {"velocity_spread": s}) == goal_reached_time(g, t, np.zeros_like(v), v)
    with pytest.raises(ValueError, match="position_spread"):
        goal_time_from_series(Goal(velocity_spread=0.1, position_spread=1.0), t, {"velocity_spread": s})
