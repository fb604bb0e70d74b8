"""`fleetctl run` with rovers: mixed fleets of multicopters and ground rovers over real UDP.

Rovers (MAV_TYPE_GROUND_ROVER) are armed but never take off, fly the same planar law as the
multicopters above them, form up on the ground (refused when their paths would meet) and stop
and disarm at the end; a multicopter never lands on a rover.
"""

from __future__ import annotations

import time

import numpy as np

from sitl_mock import MockConfig, MockFleet
from test_run_e2e import HOME, RELAXED_OF_LOSS, SPEED, assert_landed, fly, read_record, run_cmd, write_mission
from test_run_failures import cli, one_error_line

MIXED = {
    "name": "mixed-e2e", "law": "flocking", "dim": 2, "duration": 8.0, "dt": 0.02,
    "agents": {"count": 4, "kind": ["quad", "rover", "quad", "rover"], "input_bound": 1.0, "sensing_radius": 6.0,
               "initial": {"position": [[0.0, 0.0], [3.0, 0.0], [6.0, 0.0], [1.5, 2.6]],
                           "velocity": [[0.3, 0.0]] * 4}},
    "hysteresis": 3.0,
    "potential": {"kind": "flocking", "desired_distance": 3.0, "psi_max": 1.0},
    "flight": {"altitude": 3.0, "min_separation": 1.0},
}


def start_mixed(d, *, spawn=None, **cfg):
    """The mock numbers quadrotors first, then rovers: spawn each kind at its agents' positions."""
    kinds = d["agents"]["kind"]
    pos = d["agents"]["initial"]["position"] if spawn is None else spawn
    quads = [(x, y, 0.0) for (x, y), k in zip(pos, kinds) if k == "quad"]
    rovers = [(x, y, 0.0) for (x, y), k in zip(pos, kinds) if k == "rover"]
    c = MockConfig(estimator="ideal", n_quads=len(quads), n_rovers=len(rovers), spawn_enu=quads + rovers, speed=SPEED, home=HOME,
                   params=RELAXED_OF_LOSS, **cfg).with_free_ports()
    return MockFleet(c).start()


def test_mixed_fleet_flies_the_planar_law_with_rovers_on_the_ground(tmp_path):
    fleet = start_mixed(MIXED)
    zmax = np.zeros(fleet.n)
    try:
        r, summ, out = fly(tmp_path, MIXED, fleet)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        assert summ["exit"] == "success" and summ["edges_lost"] == 0 and summ["connected_throughout"]
        # agents 1..4 = quad, rover, quad, rover -> mock sysids 1, 3, 2, 4 (quads first)
        assert [lk["sysid"] for lk in summ["links"]] == [1, 3, 2, 4]
        assert "2 rover(s) stay on the ground" in r.stderr
        assert summ["min_physical_separation"] > 1.0 and summ["min_pair_distance"] > 1.5
        # every agent moved with the flock (rovers too), east at about the initial 0.3 m/s
        ticks = [x for x in read_record(out) if x["kind"] == "tick"]
        p0, p1 = np.asarray(ticks[0]["p"]), np.asarray(ticks[-1]["p"])
        dx = p1[:, 0] - p0[:, 0]
        # (all exactly 0 once in a loaded CI run: the mock's offboard-loss failsafe had put the
        # fleet in Hold, which the loop does not watch yet; RELAXED_OF_LOSS above)
        assert np.all(dx > 0.5 * 0.3 * MIXED["duration"]), (dx, len(ticks))
        tr = assert_landed(fleet)
        for i in range(fleet.n):  # rovers (mock vehicles 2, 3) never left the ground
            zmax[i] = abs(tr[i]["position_ned"][2])
        assert np.all(zmax[2:] < 1e-6)
        assert summ["ideal"]["distance_rms_m"] < 1.0, summ["ideal"]
    finally:
        fleet.stop()


MEET = {
    "name": "meet-e2e", "law": "consensus-proximity", "dim": 2, "duration": 10.0,
    "agents": {"count": 2, "kind": ["quad", "rover"], "sensing_radius": 5.0,
               "initial": {"position": [[0.0, 0.0], [3.0, 0.0]]}},
    "hysteresis": 0.5,
    "flight": {"altitude": 3.0, "min_separation": 1.0},
}


def test_a_multicopter_never_lands_on_a_rover(tmp_path):
    """Rendezvous of a quadrotor and a rover: the quadrotor ends right above the rover, so it
    first flies aside (min_separation + 1 m), then lands."""
    fleet = start_mixed(MEET)
    try:
        r, summ, out = fly(tmp_path, MEET, fleet, "--force")
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        assert summ["final_position_spread"] < 0.5  # they met (in the plane)
        assert any(e["what"] == "clearing landing spots above rovers" for e in summ["events"])
        tr = assert_landed(fleet)
        quad, rover = tr[0]["position_ned"], tr[1]["position_ned"]
        assert np.hypot(*(quad[:2] - rover[:2])) > 1.0 + 1.0 - 0.45
    finally:
        fleet.stop()


def test_kinds_must_match_the_vehicles_found(tmp_path):
    d = dict(MIXED, name="mixed-mismatch")
    c = MockConfig(estimator="ideal", n_quads=4, spawn_enu=[(x, y, 0.0) for x, y in d["agents"]["initial"]["position"]], speed=SPEED,
                   home=HOME).with_free_ports()
    fleet = MockFleet(c).start()
    try:
        r = cli(*run_cmd(write_mission(tmp_path, d), fleet, tmp_path / "o")[4:])
        assert r.returncode == 1
        line = one_error_line(r)
        assert "the mission has 2 multicopter(s) and 2 rover(s); the vehicles found are 4 multicopter(s) (sysid 1, 2, 3, 4) and 0 rover(s)" in line
        time.sleep(0.5)
        assert not any(fleet.truth(i)["armed"] for i in range(fleet.n))
    finally:
        fleet.stop()


def test_rover_formup_paths_that_meet_are_refused_before_arming(tmp_path):
    """Two rovers spawned at each other's mission positions would drive through each other."""
    d = dict(MIXED, name="mixed-swap")
    pos = [list(p) for p in d["agents"]["initial"]["position"]]
    pos[1], pos[3] = pos[3], pos[1]
    fleet = start_mixed(d, spawn=pos)
    try:
        r = cli(*run_cmd(write_mission(tmp_path, d), fleet, tmp_path / "o")[4:])
        assert r.returncode == 3, r.stderr
        line = one_error_line(r)
        assert "rover form-up: rovers 3 and 4 would pass within" in line and "--formup skip" in line
        assert not any(fleet.truth(i)["armed"] for i in range(fleet.n))
    finally:
        fleet.stop()


def test_rovers_need_a_planar_mission(tmp_path):
    d = dict(MIXED, name="mixed-3d", dim=3)
    d["agents"] = dict(d["agents"], initial={"position": [[0, 0, 0], [3, 0, 0], [6, 0, 0], [1.5, 2.6, 0]]})
    r = cli(write_mission(tmp_path, d), "--live", "off", "--out", tmp_path / "o")
    assert r.returncode == 2
    assert "agents.kind: rovers drive in the plane: a mission with rovers needs dim 1 or 2" in one_error_line(r)
