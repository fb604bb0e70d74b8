"""`fleetctl run` safety against sitl_mock: lost vehicle + policies, SIGINT, SIGKILL.

As in test_run_e2e, the mock runs in this process and ``fleetctl run`` in a subprocess.
Times compared with the mock are on its simulated clock (the run's vehicle clock).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import pytest

from test_run_e2e import FLOCK, assert_landed, read_record, run_cmd, start_fleet, tlog_counts, write_mission


def popen(tmp_path, d, fleet, *extra):
    mission = write_mission(tmp_path, d)
    out = tmp_path / "out"
    p = subprocess.Popen(run_cmd(mission, fleet, out, *extra), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    return p, out


def wait_offboard(fleet, p, timeout=90.0):
    """Wait (wall) until every vehicle is in OFFBOARD, i.e. the outer loop is flying."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if p.poll() is not None:
            raise AssertionError("fleetctl exited early:\n" + p.stdout.read()[-3000:])
        if all(fleet.truth(i)["mode"] == "OFFBOARD" for i in range(fleet.n)):
            return fleet.sim_time
        time.sleep(0.05)
    raise AssertionError("never reached OFFBOARD")


def flying_flock(tmp_path, name):
    """The 3-vehicle flock (60 s) flown by a ``fleetctl run`` subprocess, 2 s (sim) into its
    outer loop: (fleet, process, out). The caller stops the fleet."""
    d = json.loads(json.dumps(FLOCK))
    d["name"] = name
    d["duration"] = 60.0
    fleet = start_fleet(d)
    try:
        p, out = popen(tmp_path, d, fleet)
        wait_offboard(fleet, p)
        fleet.wait_sim_time(fleet.sim_time + 2.0, timeout=20)
    except BaseException:
        fleet.stop()
        raise
    return fleet, p, out


def finish(p, timeout=120.0):
    try:
        text, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        raise
    return p.returncode, text


def summary(out):
    return json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("policy", ["continue", "land-all"])
def test_vehicle_stops_answering(tmp_path, policy):
    d = json.loads(json.dumps(FLOCK))
    d["name"] = f"lost-{policy}"
    d["duration"] = 7.0
    d["flight"]["on_lost"] = policy
    fleet = start_fleet(d)
    try:
        p, out = popen(tmp_path, d, fleet)
        t_fly = wait_offboard(fleet, p)
        silent_at = t_fly + 2.0
        fleet.inject(vehicle=1, silent_from=silent_at)
        rc, text = finish(p)
        s = summary(out)
        ev = {e["what"]: e for e in s["events"]}
        lost = ev["vehicle lost"]
        assert lost["vehicle"] == 2 and s["lost_vehicles"] == ["2"]
        t0 = ev["outer loop started"]["detail"]["clock_t0"]
        delay = t0 + lost["t"] - silent_at
        assert 0 < delay <= 2.0, (delay, text[-2000:])
        # the silent vehicle's own offboard failsafe took over (it hears nobody any more)
        assert fleet.truth(1)["mode"] != "OFFBOARD"
        others = [0, 2]
        if policy == "continue":
            assert rc == 0 and s["exit"] == "success", text[-2000:]
            ticks = [x for x in read_record(out) if x["kind"] == "tick"]
            after = [x for x in ticks if x["t"] > lost["t"] + 0.1]
            assert len(after) > 20 and all(x["alive"] == [True, False, True] for x in after)
            # the rest kept flying the law (their velocities keep being commanded)
            assert all(x["u"][1] == [None, None] and x["u"][0][0] is not None for x in after)
            assert "graph reduced" in ev
            assert s["min_physical_separation"] > 0.3
        else:
            assert rc == 3 and s["exit"] == "aborted", text[-2000:]
            assert "policy land-all" in s["message"]
        end = time.monotonic() + 30
        while time.monotonic() < end and not all(fleet.truth(i)["landed"] and not fleet.truth(i)["armed"] for i in others):
            time.sleep(0.1)
        assert all(fleet.truth(i)["landed"] and not fleet.truth(i)["armed"] for i in others)
    finally:
        fleet.stop()


def test_a_stalled_fleetctl_says_so_and_names_the_failsafe_it_caused(tmp_path):
    """fleetctl itself stops for 2.5 s wall mid-flight (SIGSTOP: what CPU starvation, swap or a
    debugger do). PX4's offboard-loss failsafe holds every vehicle meanwhile; on resume the loop
    reads all that queued before judging anyone (the budgeted drain alone left most sockets
    unread and called the vehicles silent), says it stalled, and ends the flight on the modes
    the failsafe left, with PX4's words; the fleet lands. Flown on PX4 SITL the same stall read
    "vehicle(s) 1, 2, 3, 4, 5, 7 lost" before."""
    fleet, p, out = flying_flock(tmp_path, "stall")
    try:
        os.kill(p.pid, signal.SIGSTOP)
        time.sleep(2.5)
        assert all(fleet.truth(i)["mode"] != "OFFBOARD" for i in range(fleet.n))  # the failsafe
        os.kill(p.pid, signal.SIGCONT)
        rc, text = finish(p)
        s = summary(out)
        assert rc == 3 and s["exit"] == "aborted", text[-2000:]
        assert s["message"].startswith("after fleetctl stalled "), s["message"]
        assert "left OFFBOARD (now POSCTL: Failsafe activated)" in s["message"] and " lost" not in s["message"], s["message"]
        ev = [e["what"] for e in s["events"]]
        assert "outer loop stalled" in ev and "vehicle lost" not in ev
        assert_landed(fleet, timeout=30)
    finally:
        fleet.stop()


def test_sigint_lands_everyone_and_tlog_has_the_whole_flight(tmp_path):
    fleet, p, out = flying_flock(tmp_path, "sigint")
    try:
        p.send_signal(signal.SIGINT)
        rc, text = finish(p)
        assert rc == 130, text[-2000:]
        assert "interrupted" in text and "Traceback" not in text
        assert_landed(fleet, timeout=5)  # fleetctl confirmed it before exiting
        s = summary(out)
        assert s["exit"] == "interrupted" and "landed and disarmed" in [e["what"] for e in s["events"]]
        rec = read_record(out)
        assert rec[-1]["kind"] == "end" and rec[-1]["exit"] == "interrupted"
        # the tlog opens in pymavlink and holds the flight from the first heartbeat to disarmed
        from pymavlink import mavutil

        m = mavutil.mavlink_connection(str(out / "flight.tlog"))
        cmds, last_hb, first_type = [], {}, None
        while True:
            msg = m.recv_match()
            if msg is None:
                break
            first_type = first_type or msg.get_type()
            if msg.get_type() == "COMMAND_LONG":
                cmds.append(msg.command)
            if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() in (1, 2, 3):
                last_hb[msg.get_srcSystem()] = msg
        assert first_type == "HEARTBEAT"
        assert 400 in cmds and 22 in cmds and 176 in cmds and 21 in cmds  # arm, takeoff, mode, land
        assert cmds.index(400) < cmds.index(22) < cmds.index(21)
        assert all(not hb.base_mode & 128 for hb in last_hb.values()) and len(last_hb) == 3
    finally:
        fleet.stop()


def test_sigkill_offboard_failsafe_takes_over(tmp_path):
    """If fleetctl dies, PX4's (the mock's) offboard failsafe holds/lands within COM_OF_LOSS_T."""
    d = json.loads(json.dumps(FLOCK))
    d["name"] = "sigkill"
    d["duration"] = 60.0
    fleet = start_fleet(d, params={"COM_OF_LOSS_T": 1.0})
    try:
        p, out = popen(tmp_path, d, fleet)
        t_fly = wait_offboard(fleet, p)
        fleet.wait_sim_time(fleet.sim_time + 5.0, timeout=20)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        t_kill = fleet.sim_time
        end = time.monotonic() + 20
        while time.monotonic() < end and any(fleet.truth(i)["mode"] == "OFFBOARD" for i in range(fleet.n)):
            time.sleep(0.01)
        t_out = fleet.sim_time
        modes = [fleet.truth(i)["mode"] for i in range(fleet.n)]
        assert all(m in ("POSCTL", "HOLD", "LAND", "RTL") for m in modes), modes  # PX4: POSCTL (COM_OBL_RC_ACT 0)
        assert t_out - t_kill <= 1.0 + 0.3, (t_kill, t_out)
        assert all(fleet.truth(i)["failsafe"] for i in range(fleet.n))
        # logs written so far are intact: at most the last flush interval is lost
        c = tlog_counts(out / "flight.tlog")
        assert c.get(("SET_POSITION_TARGET_LOCAL_NED", 245), 0) > 3 * 20
        ticks = [json.loads(line) for line in (out / "record.jsonl").read_text().splitlines()[1:]
                 if '"kind":"tick"' in line]
        # flushed at least every 0.5 s of wall time = 0.5·speed s of mission time (+ 1 s margin)
        assert len(ticks) >= 20 * (t_kill - t_fly - 0.5 * fleet.cfg.speed - 1.0), (len(ticks), t_kill - t_fly)
    finally:
        fleet.stop()


@pytest.mark.parametrize("act", ["default", "log-only"])
def test_geofence_breach_acts_only_when_listed_in_act_on(tmp_path, act):
    """The flock drifts east east at 0.6 m/s out of a box ending at x = 4 m (vehicle 2 starts at 2.5 m): with the default flight.act_on the
    breach triggers on_breach (hold-all, exit 3, landed); without "geofence" in act_on it is
    logged and the flight goes on to its duration."""
    fl = dict(FLOCK["flight"], geofence={"box": [[-5.0, 4.0], [-5.0, 5.0]]})
    if act == "log-only":
        fl["act_on"] = ["separation", "connectivity", "input_bound"]
    agents = dict(FLOCK["agents"], initial=dict(FLOCK["agents"]["initial"], velocity=[[0.6, 0.0]] * 3))
    d = dict(FLOCK, name=f"fence-{act}", flight=fl, agents=agents)
    fleet = start_fleet(d)
    try:
        p, out = popen(tmp_path, d, fleet)
        rc, text = finish(p)
        s = summary(out)
        ev = [e["what"] for e in s["events"]]
        assert "geofence breach" in ev, ev
        if act == "default":
            assert rc == 3 and s["exit"] == "aborted", text[-2000:]
            assert "safety breach: geofence: policy hold-all" in s["message"]
            assert s["duration_s"] < FLOCK["duration"] - 0.5
        else:
            assert rc == 0 and s["exit"] == "success", text[-2000:]
            assert s["duration_s"] == pytest.approx(FLOCK["duration"], abs=0.1)
        assert_landed(fleet)
    finally:
        fleet.stop()
