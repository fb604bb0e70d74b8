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
    ({"kind": "waypoints", "points": [[3.0, 0.0, 1.0], [3.0, 4.0, 0.0], [0.0, 0.0, 2.0]], "speed": 1.0,
      "max_accel": 0.5, "corners": "arc"}, 3),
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


def _arc(pts, p0, speed=1.0, amax=0.5):
    return LeaderTrajectory({"kind": "waypoints", "points": pts, "speed": speed, "max_accel": amax,
                             "corners": "arc"}, p0)


@pytest.mark.parametrize("n", [2, 3])
def test_waypoint_arcs_keep_speed_round_corners_and_bound_acceleration(n):
    """corners: arc: one ramp up and one down, constant speed V between, each inner corner
    passed on the tangent arc of radius R = V²/a_max, i.e. at R (1/cos(θ/2) − 1) from it;
    p and v continuous, ‖a‖ ≤ a_max; random routes, in the plane and in 3-D."""
    rng = np.random.default_rng(n)
    for _ in range(15):
        pts = rng.uniform(-20, 20, size=(rng.integers(2, 6), n))
        p0 = rng.uniform(-20, 20, size=n)
        amax, speed = rng.uniform(0.3, 2.0), rng.uniform(0.5, 3.0)
        tr = _arc(pts.tolist(), p0, speed, amax)
        kinds = [k for _, _, k, _ in tr.pieces]
        assert kinds[0] == "up" and kinds[-1] == "down" and "up" not in kinds[1:] and "down" not in kinds[:-1]
        V = tr.pieces[0][3][2]
        assert V <= speed + 1e-12
        R = V * V / amax
        ts = np.linspace(0, tr.t_end + 1, 10001)
        P, Vv, A = tr.states(ts)
        assert np.all(np.linalg.norm(A, axis=1) <= amax * (1 + 1e-9))
        sp = np.linalg.norm(Vv, axis=1)
        t_r = np.pi * V / (2 * amax)
        mid = (ts > t_r + 1e-6) & (ts < tr.t_end - t_r - 1e-6)
        np.testing.assert_allclose(sp[mid], V, rtol=1e-9)
        dt = ts[1] - ts[0]
        assert np.max(np.linalg.norm(np.diff(P, axis=0), axis=1)) <= V * dt * (1 + 1e-6)  # no jumps in p
        assert np.max(np.linalg.norm(np.diff(Vv, axis=0), axis=1)) <= amax * dt * (1 + 1e-6)  # nor in v
        route = np.vstack([p0, pts])
        arcs = [(t0, dur) for t0, dur, kind, _ in tr.pieces if kind == "arc"]
        assert len(arcs) == len(route) - 2
        for k, (t0, dur) in zip(range(1, len(route) - 1), arcs):
            u_in = route[k] - route[k - 1]
            u_out = route[k + 1] - route[k]
            th = np.arccos(np.clip(u_in @ u_out / np.linalg.norm(u_in) / np.linalg.norm(u_out), -1, 1))
            assert dur == pytest.approx(R * th / V)
            # the arc's middle is its closest point to the corner: R (1/cos(θ/2) − 1) away
            mid_p = tr.state(t0 + dur / 2).p
            assert np.linalg.norm(mid_p - route[k]) == pytest.approx(R * (1 / np.cos(th / 2) - 1), rel=1e-9, abs=1e-9)
            # and the arc leaves along the next segment
            np.testing.assert_allclose(tr.state(t0 + dur).v, V * u_out / np.linalg.norm(u_out), atol=1e-9)
        np.testing.assert_allclose(P[-1], route[-1], atol=1e-9)
        np.testing.assert_allclose(Vv[-1], 0, atol=1e-12)


def test_waypoint_arcs_lower_the_speed_to_fit_and_refuse_a_reversal():
    # a 1 m leg between two right angles: the arcs (tangent R each side) must fit in it
    tr = _arc([[10.0, 0.0], [10.0, 1.0], [0.0, 1.0]], [0.0, 0.0], speed=3.0, amax=0.5)
    V = tr.pieces[0][3][2]
    assert V < 3.0 and 2 * (V * V / 0.5) * np.tan(np.pi / 4) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="reverses at point 1"):
        _arc([[5.0, 0.0], [0.0, 0.0]], [-3.0, 0.0])
