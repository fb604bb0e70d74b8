"""`fleetctl run` end to end: the CLI in a subprocess flies sitl_mock vehicles over real UDP.

The mock runs in this process (``MockFleet`` thread, free ports, ``--speed`` > 1 on its
simulated clock); ``fleetctl run --connect udpin://...`` is a separate process, exactly as with
PX4 SITL. The tests check what the issue promises: the same invariants ``fleetctl sim`` shows
(no lost edge, no collision, bounds respected), trajectories close to the ideal simulation,
logs (tlog readable by pymavlink, record.jsonl, summary.json with sim's keys), vehicles landed
and disarmed at the end (ground truth of the mock).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from sitl_mock import MockConfig, MockFleet

HOME = (47.397742, 8.545594, 488.0)
SPEED = 3.0

FLOCK = {
    "name": "flock3-e2e", "law": "flocking", "dim": 2, "duration": 6.0,
    "agents": {"count": 3, "input_bound": 1.0, "sensing_radius": 4.0,
               "initial": {"position": [[0, 0], [2.5, 0], [1.2, 2.0]],
                           "velocity": [[0.3, 0], [0, 0.3], [0, 0]]}},
    "hysteresis": 0.3,
    "flight": {"altitude": 2.5},
}
LEADER = {
    "name": "leader3-e2e", "law": "consensus-proximity", "dim": 2, "duration": 6.0,
    "agents": {"count": 3, "sensing_radius": 4.0,
               "initial": {"position": [[0, 0], [2.0, 0.5], [0.5, 2.0]]}},
    "hysteresis": 0.3,
    "leader": {"position": [0.8, 0.8], "velocity": [0.3, 0.0], "informed": [1]},
    # consensus is rendezvous in the plane: the vehicles fly in altitude layers 1 m apart
    "flight": {"altitude": 2.5, "altitude_stagger": 1.0},
}
CONSENSUS = {
    "name": "consensus3-e2e", "law": "consensus-proximity", "dim": 2, "duration": 6.0,
    "agents": {"count": 3, "sensing_radius": 4.0,
               "initial": {"position": [[0, 0], [2.5, 0], [1.0, 2.0]],
                           "velocity": [[0.4, 0], [0, 0.3], [-0.2, 0]]}},
    "hysteresis": 0.3,
    "flight": {"altitude": 2.5, "altitude_stagger": 1.0, "setpoint_mode": "acceleration"},
}


def write_mission(tmp_path: Path, d: dict) -> Path:
    p = tmp_path / f"{d['name']}.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def spawn_of(d: dict, offset=(0.0, 0.0)) -> list:
    return [(x + offset[0], y + offset[1], 0.0) for x, y in d["agents"]["initial"]["position"]]


#: PX4's offboard-loss time for flights that are not about it: COM_OF_LOSS_T is sim time, so at
#: SPEED 3 the default 1 s is 0.33 s of wall time, which a loaded 2-core CI machine can stall
#: fleetctl for (a CI flight went to Hold that way); 3 s sim is PX4's 1 s of wall time
RELAXED_OF_LOSS = {"COM_OF_LOSS_T": 1.0 * SPEED}


def start_fleet(d: dict, *, offset=(0.0, 0.0), **cfg) -> MockFleet:
    params = {"COM_OF_LOSS_T": 1.0}
    params.update(cfg.pop("params", {}))
    c = MockConfig(estimator="ideal", n_quads=d["agents"]["count"], spawn_enu=spawn_of(d, offset), speed=cfg.pop("speed", SPEED),
                   home=HOME, params=params, **cfg).with_free_ports()
    return MockFleet(c).start()


def run_cmd(mission: Path, fleet: MockFleet, out: Path, *extra) -> list:
    cmd = [sys.executable, "-m", "fleetctl", "run", str(mission), "--out", str(out), "--live", "plain",
           "--clock", "vehicle", "--speed", str(fleet.cfg.speed), "--origin", ",".join(map(str, HOME)),
           "--wait", "30"]
    for i in range(fleet.n):
        cmd += ["--connect", f"udpin://127.0.0.1:{fleet.api_port(i)}"]
    return cmd + list(extra)


def fly(tmp_path, d, fleet, *extra, timeout=180):
    mission = write_mission(tmp_path, d)
    out = tmp_path / "out"
    r = subprocess.run(run_cmd(mission, fleet, out, *extra), capture_output=True, text=True, timeout=timeout,
                       env=dict(os.environ, PYTHONUNBUFFERED="1"))
    summ = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return r, summ, out


def read_record(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "record.jsonl").read_text().splitlines()]


def tlog_counts(path: Path) -> dict:
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path))
    counts: dict = {}
    first = last = None
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        key = (msg.get_type(), msg.get_srcSystem())
        counts[key] = counts.get(key, 0) + 1
        first = first or msg._timestamp
        last = msg._timestamp
    counts["_span_s"] = (last - first) if first else 0.0
    return counts


def assert_landed(fleet: MockFleet, timeout=30.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        tr = [fleet.truth(i) for i in range(fleet.n)]
        if all(t["landed"] and not t["armed"] for t in tr):
            return tr
        time.sleep(0.1)
    raise AssertionError(f"not landed+disarmed: {[(t['mode'], t['armed'], t['landed']) for t in tr]}")


def check_flight(r, summ, out, fleet, d, *, max_ideal_rms=0.6):
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert summ["exit"] == "success"
    n = d["agents"]["count"]
    ms = d.get("flight", {}).get("min_separation", 0.3)
    assert summ["min_physical_separation"] > ms
    if not d.get("flight", {}).get("altitude_stagger"):
        assert summ["min_pair_distance"] > ms
    assert summ["edges_lost"] == 0 and summ["connected_throughout"] is True
    if summ["max_input_ratio"] is not None:
        assert summ["max_input_ratio"] <= 1.0 + 1e-6
    assert summ["monitors"]["breach_ticks"]["separation"] == 0
    assert summ["ideal"]["distance_rms_m"] < max_ideal_rms, summ["ideal"]
    assert summ["loop"]["late_setpoints"] == 0
    # the same keys as fleetctl sim's summary
    from fleetctl.mission import mission_from_dict
    from fleetctl.sim import simulate

    sim_keys = set(simulate(mission_from_dict(d), duration=0.05).summary)
    assert sim_keys <= set(summ), sim_keys - set(summ)
    assert [lk["sysid"] for lk in summ["links"]] == list(range(1, n + 1))
    # mission record: header, ~rate x duration ticks in the mission frame, end
    rec = read_record(out)
    assert rec[0]["kind"] == "header" and rec[0]["frame"] == "ENU" and len(rec[0]["vehicles"]) == n
    ticks = [x for x in rec if x["kind"] == "tick"]
    assert len(ticks) >= 0.8 * d["duration"] * 20
    assert np.asarray(ticks[0]["p"]).shape == (n, d["dim"])
    assert rec[-1] == {"kind": "end", "t": rec[-1]["t"], "exit": "success"}
    # tlog: pymavlink reads it back; both directions, the whole flight
    c = tlog_counts(out / "flight.tlog")
    for s in range(1, n + 1):
        assert c.get(("HEARTBEAT", s), 0) > 3 and c.get(("LOCAL_POSITION_NED", s), 0) > 50
    assert c.get(("SET_POSITION_TARGET_LOCAL_NED", 245), 0) >= n * len(ticks)
    assert c.get(("COMMAND_LONG", 245), 0) >= 3 * n  # arm, takeoff, mode, land ...
    # landed and disarmed (ground truth)
    assert_landed(fleet)


@pytest.mark.parametrize("d", [FLOCK, LEADER, CONSENSUS], ids=["flocking", "leader", "consensus-accel-signed"])
def test_missions_fly_end_to_end(tmp_path, d):
    extra, cfg = [], {}
    if d is CONSENSUS:  # the whole flight with MAVLink 2 signing (vehicles ignore unsigned traffic)
        key = bytes(range(1, 33))
        (tmp_path / "key").write_text(key.hex())
        extra, cfg = ["--signing-key", str(tmp_path / "key")], {"signing_key": key}
    fleet = start_fleet(d, params=RELAXED_OF_LOSS, **cfg)
    try:
        r, summ, out = fly(tmp_path, d, fleet, *extra)
        check_flight(r, summ, out, fleet, d)
        if d is LEADER:
            assert summ["leader_tracking_error_final"] is not None
        if d is CONSENSUS:
            assert all(fleet.truth(i)["rx_bad_signature"] == 0 for i in range(fleet.n))
            assert fleet.counters()["rejected_setpoints"] == 0
    finally:
        fleet.stop()


def test_goal_reached_ends_the_flight_early(tmp_path):
    """A consensus mission with a goal (velocities and positions agreed for 1 s) and a 60 s
    duration: the flight ends when the goal holds, then lands as after the duration."""
    d = dict(CONSENSUS, name="consensus3-goal", duration=60.0,
             goal={"velocity_spread": 0.15, "position_spread": 0.6, "hold_s": 1.0})
    fleet = start_fleet(d)
    try:
        r, summ, out = fly(tmp_path, d, fleet)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        assert summ["exit"] == "success" and summ["ended_by"] == "goal"
        tg = summ["goal_reached_t"]
        assert tg is not None and 1.0 < tg < 30.0 and summ["duration_s"] == pytest.approx(tg, abs=0.06)
        ev = [e for e in summ["events"] if e["what"] == "goal reached"]
        assert len(ev) == 1 and ev[0]["detail"]["velocity_spread"] < 0.15 and ev[0]["detail"]["position_spread"] < 0.6
        assert "goal reached" in r.stderr
        # the flown state at the end meets the goal (from the mission record)
        ticks = [x for x in read_record(out) if x["kind"] == "tick"]
        v = np.asarray(ticks[-1]["v"])
        assert 2 * np.linalg.norm(v - v.mean(0), axis=1).max() < 0.15
        assert summ["edges_lost"] == 0 and summ["min_physical_separation"] > 0.3
        assert_landed(fleet)
    finally:
        fleet.stop()


def test_formup_from_elsewhere_and_packet_loss(tmp_path):
    """Vehicles spawned 3 m away from the mission positions, 20 % packet loss on every link:
    form-up in layers, then the flock: no collision, connected, loss reported."""
    d = dict(FLOCK, name="flock3-loss")
    fleet = start_fleet(d, offset=(3.0, -2.0), loss=0.2, seed=4)
    try:
        r, summ, out = fly(tmp_path, d, fleet)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        assert summ["min_pair_distance"] > 0.3 and summ["connected_throughout"]
        assert summ["edges_lost"] == 0
        loss = [lk["loss_ratio"] for lk in summ["links"]]
        assert all(0.08 < x < 0.35 for x in loss), loss
        ev = [e["what"] for e in summ["events"]]
        assert "formed up" in ev
        rec = read_record(out)
        p0 = np.asarray([x for x in rec if x["kind"] == "tick"][0]["p"])
        assert np.allclose(p0, d["agents"]["initial"]["position"], atol=0.6)
        assert_landed(fleet)
    finally:
        fleet.stop()
