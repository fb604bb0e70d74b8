"""Replays of a flight the suite itself records: ``sitl_mock`` vehicles (in this process, free
UDP ports, faster than real time) flown by ``fleetctl run`` (``run_mission``), then
``fleetctl replay`` on its run directory, on its tlog alone, re-evaluated and re-streamed."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.logs.replay import replay
from fleetctl.mission.loader import mission_from_dict

HOME = (47.397742, 8.545594, 488.0)
FLOCK = {
    "name": "flock3-replay", "law": "flocking", "dim": 2, "duration": 4.0,
    "agents": {"count": 3, "input_bound": 1.0, "sensing_radius": 4.0,
               "initial": {"position": [[0, 0], [2.5, 0], [1.2, 2.0]], "velocity": [[0.3, 0], [0, 0.3], [0, 0]]}},
    "hysteresis": 0.3,
    # acceleration setpoints: u_i/m_i is on the wire, so the tlog alone can be re-evaluated
    "flight": {"altitude": 2.5, "setpoint_mode": "acceleration"},
}


#: the mock's and the run's time compression. The tlog-alone re-evaluation rebuilds the state filter
#: on receive times, whose jitter under load scales with it: at 4x a loaded full-suite run (24 Dec)
#: put its relative difference at 0.22 (0.109 before), above the test's 0.15
SPEED = 2.0


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    from sitl_mock import MockConfig, MockFleet  # part of this repo: an import error is a failure

    from fleetctl.runtime.flight import RunOptions, run_mission

    mission = mission_from_dict(FLOCK)
    out = tmp_path_factory.mktemp("run") / "flock3"
    spawn = [(x, y, 0.0) for x, y in FLOCK["agents"]["initial"]["position"]]
    cfg = MockConfig(estimator="ideal", n_quads=3, spawn_enu=spawn, speed=SPEED, home=HOME, params={"COM_OF_LOSS_T": 1.0}).with_free_ports()
    fleet = MockFleet(cfg).start()
    try:
        opts = RunOptions(connect=[f"udpin://127.0.0.1:{fleet.api_port(i)}" for i in range(3)], out=str(out),
                          speed=SPEED, clock="vehicle", origin=HOME, live="off", wait_s=30)
        res = run_mission(mission, opts)
    finally:
        fleet.stop()
    assert res.exit == "success", res.message
    return mission, out, res.summary


def test_run_directory_replays(flown, tmp_path):
    mission, out, run_summary = flown
    res = replay(out, out=tmp_path / "r", animate=True)
    s = res.summary
    assert s["source"]["record"] and s["source"]["tlog"]
    assert [v["sysid"] for v in s["vehicles"]] == [1, 2, 3]
    assert all(o["source"] == "record_header" for o in s["origins"].values())
    for v in s["vehicles"]:
        assert v["samples"] > 50 and v["path_length_m"] > 1.0
        assert "OFFBOARD" in v["modes"] and v["armed_ever"]
        assert v["setpoints_received"] > 0
    # the same fleet as run saw: separation from the tlog's telemetry vs run's own summary
    assert s["min_pair_distance"] == pytest.approx(run_summary["min_pair_distance"], abs=0.3)
    assert s["skipped"]["packets_skipped"] == 0
    # the mock ran at speed 4 (at most: a loaded machine slows it): its clock (time_boot_ms)
    # against the tlog's wall clock
    assert 1.5 < s["time_scale"] <= SPEED * 1.02
    assert all(r == pytest.approx(s["time_scale"], rel=0.03) for r in s["vehicle_clock_rate"].values())
    assert all(v["duration_s"] > mission.model.duration for v in s["vehicles"])   # take-off .. landing
    wall = replay(out, figures=False, time_base="log").summary
    assert wall["time_scale"] == 1.0
    for a, b in zip(s["vehicles"], wall["vehicles"]):
        assert a["duration_s"] == pytest.approx(b["duration_s"] * s["time_scale"], rel=1e-6)
        assert a["samples"] == b["samples"] and a["path_length_m"] == pytest.approx(b["path_length_m"])
    for name in ("trajectories_2d.png", "modes.png", "fleet.png", "fleet.gif"):
        assert (tmp_path / "r" / name).exists()


def test_unchanged_mission_reevaluates_at_numerical_noise(flown):
    mission, out, _ = flown
    r = replay(out, reevaluate=True, figures=False).summary["reevaluation"]
    assert r["source"] == "record" and r["ticks_compared"] > 40
    assert r["max_diff_N"] < 1e-4, r
    changed = mission.with_overrides({"gains.velocity_gain": 3.0})
    r2 = replay(out, mission=changed, reevaluate=True, figures=False).summary["reevaluation"]
    assert r2["max_diff_N"] > 100 * max(r["max_diff_N"], 1e-7)


def test_tlog_alone_of_a_real_run(flown, tmp_path):
    mission, out, _ = flown
    only = tmp_path / "flight.tlog"
    only.write_bytes((out / "flight.tlog").read_bytes())
    res = replay(only, mission=mission, reevaluate=True, figures=False, origin=HOME)
    s = res.summary
    rec = replay(out, figures=False).summary
    for k in range(3):  # origins from the mock's GPS_GLOBAL_ORIGIN / HOME_POSITION = the run's
        np.testing.assert_allclose(s["origins"][str(k + 1)]["origin_enu"], rec["origins"][str(k + 1)]["origin_enu"],
                                   atol=0.05)
    r = s["reevaluation"]
    assert r["source"] == "tlog" and r["ticks_compared"] > 20
    # from the tlog alone the state filter is rebuilt on the telemetry's own receive times, which
    # differ from the loop's ticks by up to a telemetry period: 0.109 was seen in a loaded full-suite
    # run; a wrong re-evaluation (e.g. drag compensation not removed) is off by the whole input
    worst = max(v["max_diff_relative"] or 0 for v in r["vehicles"])
    print(f"tlog-alone re-evaluation: max relative difference {worst:.3f}")
    assert worst < 0.15
