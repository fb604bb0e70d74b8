"""The shipped flight missions on real PX4 SITL (SIH quadrotors) with the harness of tests/px4sitl.py.

``fly_mission`` runs ``fleetctl run MISSION --connect px4-sitl:N@PORT`` against a fleet from
the ``px4`` fixture and returns exit code, summary.json and record; ``flight_line`` prints one
line per run, so repeated flights compare as distributions (PX4's runs differ run to run: see
docs/px4_reference.md).

The targets of a mission meant for flight, on PX4 with the tuned estimator (EKF2 matched to
SIH's noise), measured against ``fleetctl sim`` from the same initial state (summary.json's
``ideal`` block): exit 0 at its end, no safety policy or abort, nobody lost, connected
throughout, edges lost <= ideal + 1, min separation within 25 % of the ideal run's, every
vehicle landed and disarmed. With PX4's default EKF2 tuning (the stress case: estimates that
drift metres) the flight may abort, but only cleanly: a named reason, Hold then Land, every
vehicle disarmed on the ground (tests/test_px4_safety.py, on the fleet its default-tuning
tests share).

Durations are cut (``--duration``) to keep the suite within CI's time; the README table
(benchmarks/px4/fly.py) flies the full missions several times. The formation flies on the
3-vehicle tuned fleet tests/test_px4_safety.py uses next (one boot for both).
"""

from __future__ import annotations

import pytest

from conftest import MISSIONS
from px4sitl import Observer, fly_mission, flight_line

pytestmark = [pytest.mark.px4, pytest.mark.xdist_group("px4")]


def assert_landed(fleet, f, n):
    assert f.event("landed and disarmed") is not None, f.summary["events"][-10:]
    with Observer(fleet) as o:
        assert o.wait(lambda: all(o.v[i].landed_state is not None and o.safe(i) for i in range(n)), 10.0), \
            [(o.v[i].mode, o.v[i].armed, o.v[i].landed_state) for i in range(n)]


def assert_flew_like_ideal(fleet, f, n, duration):
    """The targets above (tuned estimator)."""
    print(flight_line(f))
    s = f.summary
    assert s is not None, f.output[-3000:]
    assert f.rc == 0 and s["exit"] == "success", f.output[-3000:]
    assert f.event("policy") is None and f.event("abort") is None, s["events"]
    assert s["lost_vehicles"] == [] and all(lk["alive"] for lk in s["links"])
    assert s["connected_throughout"] is True
    fv = s["ideal"]["flown_vs_ideal"]
    print("flown vs ideal:", {k: (v["flown"], v["ideal"]) for k, v in fv.items()})
    assert fv["edges_lost"]["ideal"] is not None and s["edges_lost"] <= fv["edges_lost"]["ideal"] + 1, fv
    ms = fv["min_pair_distance"]
    assert ms["flown"] == s["min_pair_distance"] and ms["ratio"] >= 0.75, ms
    # PX4 SIH sends its ground truth: the true separation is measured too, and held
    assert s["truth_vehicles"] == n and s["min_true_separation"] >= 1.0, s["min_true_separation"]
    assert s["ideal"]["true_distance_rms_m"] is not None
    if s["ended_by"] == "duration":
        assert s["duration_s"] == pytest.approx(duration, abs=0.3)
    assert_landed(fleet, f, n)


def test_quickstart_flies_like_the_ideal_model_on_tuned_px4(px4, tmp_path):
    """The README quick start (7 quadrotors, 4 m spacing, every precondition of Theorem 4.1)."""
    fleet = px4(7, "tuned")
    f = fly_mission(fleet, MISSIONS / "quickstart.yaml", tmp_path / "out", duration=15, timeout=300)
    assert_flew_like_ideal(fleet, f, 7, 15)
    assert f.summary["ended_by"] == "duration"


def test_leader_flock_flies_like_the_ideal_model_on_tuned_px4(px4, tmp_path):
    """missions/leader_flock_5.yaml: 5 followers at rest, one informed agent, the leader at 0.4 m/s
    (``--force``: the energy bound (4.14) fails for this start, its header says why). The flock
    picks up the leader's velocity. (At 1 m/s with r = 12 m, the mission until 24 Dec, agent 1's
    links peaked 0.33 m short of r in the ideal run and this test's CI flight lost one: hold-all.)"""
    fleet = px4(5, "tuned")
    f = fly_mission(fleet, MISSIONS / "leader_flock_5.yaml", tmp_path / "out", duration=20, args=["--force"],
                    timeout=300)
    assert_flew_like_ideal(fleet, f, 5, 20)
    fv = f.summary["ideal"]["flown_vs_ideal"]
    # the whole flock took up the leader's velocity (as in the ideal run, within the estimates' error)
    assert f.summary["leader_velocity_error_final"] <= fv["leader_velocity_error_final"]["ideal"] + 0.35, fv


# a formation with offsets on the 3-vehicle tuned fleet the safety tests use (no extra boot):
# digraph consensus (3.3) on a ring both ways, offsets δ_i on an equilateral triangle of 5 m
# sides, from a loose triangle at rest; it ends on its goal or at 25 s. Gains formation_6's
# (κ1 = 0.5, κ2 = 1): with twice these (velocity gain 4·κ2 s⁻¹ on the ring's fastest mode against
# PX4's lagging velocity loop) formation_6 on tuned PX4 kept oscillating, its goal never held
TRIANGLE = {
    "name": "px4-triangle-3", "law": "consensus-digraph", "dim": 2, "duration": 25.0, "dt": 0.02, "seed": 3,
    "agents": {"count": 3, "kind": "quad", "mass": 1.0, "sensing_radius": 10.0,
               "initial": {"position": [[0.0, 0.0], [6.0, 1.0], [2.0, 5.5]], "velocity": [[0.0, 0.0]] * 3}},
    "offsets": [[0.0, 0.0], [5.0, 0.0], [2.5, 4.33]],
    "graph": {"edges": [[1, 2], [2, 1], [2, 3], [3, 2], [3, 1], [1, 3]]},
    "gains": {"kappa1": 0.5, "kappa2": 1.0},
    "goal": {"position_spread": 0.5, "velocity_spread": 0.3, "hold_s": 2.0},
    "flight": {"rate_hz": 20, "altitude": 2.5, "layer_gap": 0.5, "end_action": "land", "min_separation": 1.0,
               "formup_tolerance": 0.5, "geofence": {"box": [[-30, 40], [-30, 40]], "z_max": 20.0}},
}


def formation_error(f, offsets, last_s=3.0):
    """Largest pairwise distance of p_i − δ_i [m] (the law's states), max over the last ``last_s``."""
    import numpy as np

    ticks = f.ticks()
    t_end = ticks[-1]["t"]
    off = np.asarray(offsets, float)
    worst = 0.0
    for r in ticks:
        if r["t"] >= t_end - last_s:
            q = np.asarray(r["p"], float) - off
            worst = max(worst, float(np.max(np.linalg.norm(q[:, None] - q[None], axis=2))))
    return worst


def test_formation_with_offsets_takes_its_shape_on_tuned_px4(px4, tmp_path):
    """Digraph consensus with offsets (a 5 m triangle): the fleet agrees on p_i − δ_i within
    0.5 m (its goal; GPS-grade estimates err by ~0.1 m) or, at the latest at 25 s, within 1 m,
    and flies like the ideal model otherwise."""
    import yaml

    fleet = px4(3, "tuned")
    m = tmp_path / "triangle.yaml"
    m.write_text(yaml.safe_dump(TRIANGLE))
    f = fly_mission(fleet, m, tmp_path / "out", timeout=240)
    assert_flew_like_ideal(fleet, f, 3, 25.0)
    err = formation_error(f, TRIANGLE["offsets"])
    print(f"formation error over the last 3 s {err:.2f} m; ended by {f.summary['ended_by']} "
          f"at {f.summary['duration_s']:.1f} s")
    if f.summary["ended_by"] == "goal":
        assert f.summary["goal_reached_t"] is not None and err < 0.7
    else:
        assert err < 1.0
