"""Analytic leader trajectories: p' = v and v' = a (finite differences), the thesis's circles,
and the waypoint path (reaches every point, ‖a‖ ≤ a_max, continuous, holds at the end)."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.laws.leader import LeaderTrajectory

SPECS = [
    ({"kind": "none"}, 2),
    ({"kind": "constant", "value": [0.3, -0.2, 0.1]}, 3),
    ({"kind": "turn", "angular_rate": 1.0}, 2),
    ({"kind": "turn", "angular_rate": -0.4}, 3),
    ({"kind": "turn", "angular_rate": 1.0}, 1),
    ({"kind": "sinusoid", "amplitude": [5.0, 1.0], "frequency": 1 / (2 * np.pi), "phase": [np.pi, -np.pi / 2]}, 2),
    ({"kind": "sinusoid", "amplitude": [0.5], "frequency": 0.3, "phase": 0.2}, 1),
    ({"kind": "waypoints", "points": [[3.0, 0.0], [3.0, 4.0], [0.0, 0.0]], "speed": 1.0, "max_accel": 0.5}, 2),
]


@pytest.mark.parametrize("spec,n", SPECS)
def test_derivatives_are_consistent(spec, n):
    rng = np.random.default_rng(0)
    spec = dict(spec)
    if "value" in spec:
        spec["value"] = spec["value"][:n]
    tr = LeaderTrajectory(spec, rng.normal(size=n), rng.normal(size=n))
    h = 1e-5
    for t in rng.uniform(0, 20, 40):
        s0, sp, sm = tr.state(t), tr.state(t + h), tr.state(t - h)
        assert s0.p.shape == s0.v.shape == s0.a.shape == (n,)
        np.testing.assert_allclose((sp.p - sm.p) / (2 * h), s0.v, atol=1e-6)
        np.testing.assert_allclose((sp.v - sm.v) / (2 * h), s0.a, atol=1e-5)


def test_thesis_circles():
    # Examples 3.3 / 3.7-like: unit circle, v0(t) = (-cos t, -sin t)
    tr = LeaderTrajectory({"kind": "turn", "angular_rate": 1.0}, [0.0, 1.0], [-1.0, 0.0])
    for t in np.linspace(0, 10, 30):
        s = tr.state(t)
        np.testing.assert_allclose(s.v, [-np.cos(t), -np.sin(t)], atol=1e-12)
        assert abs(np.linalg.norm(s.p) - 1.0) < 1e-12
    # Example 3.4: n = 1, f = -sin t
    tr1 = LeaderTrajectory({"kind": "turn", "angular_rate": 1.0}, [0.0], [1.0])
    for t in np.linspace(0, 10, 30):
        np.testing.assert_allclose(tr1.state(t).a, [-np.sin(t)], atol=1e-12)
    # Example 3.7: f = (-5 sin t, -cos t) as a per-axis sinusoid
    tr7 = LeaderTrajectory({"kind": "sinusoid", "amplitude": [5.0, 1.0], "frequency": 1 / (2 * np.pi),
                            "phase": [np.pi, -np.pi / 2]}, [0.0, 0.0], [5.0, 0.0])
    for t in np.linspace(0, 10, 30):
        np.testing.assert_allclose(tr7.state(t).a, [-5 * np.sin(t), -np.cos(t)], atol=1e-12)


def test_waypoints_reach_points_with_bounded_continuous_acceleration():
    pts = [[3.0, 0.0], [3.0, 4.0], [3.0, 4.1], [0.0, 0.0]]
    amax, V = 0.5, 1.0
    tr = LeaderTrajectory({"kind": "waypoints", "points": pts, "speed": V, "max_accel": amax}, [0.0, 0.0], [9.0, 9.0])
    ts = np.linspace(0, tr.t_end + 5, 20001)
    P, Vv, A = tr.states(ts)
    assert np.all(np.linalg.norm(A, axis=1) <= amax * (1 + 1e-9))
    assert np.all(np.linalg.norm(Vv, axis=1) <= V * (1 + 1e-9))
    assert np.max(np.abs(np.diff(A, axis=0))) < 1e-2  # continuous acceleration
    np.testing.assert_allclose(Vv[0], 0, atol=1e-12)  # starts at rest
    for q in pts:
        assert np.min(np.linalg.norm(P - q, axis=1)) < 1e-3
    np.testing.assert_allclose(P[-1], pts[-1], atol=1e-12)
    np.testing.assert_allclose(Vv[-1], 0, atol=1e-12)


def test_unknown_kind_rejected():
    with pytest.raises(ValueError):
        LeaderTrajectory({"kind": "spiral"}, [0.0], [0.0])
