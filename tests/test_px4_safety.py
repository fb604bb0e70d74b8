"""Safety of ``fleetctl run`` on real PX4 SITL (SIH quadrotors): Ctrl-C, a PX4 instance killed,
fleetctl itself killed.

Each test takes a fleet of 3 PX4 SIH instances from the ``px4`` fixture (booted once, reused
while it is healthy), flies :data:`SAFETY` (3 quadrotors flocking 5 m apart at 2.5 m, drifting
east at 0.4 m/s) with ``fleetctl run`` in a subprocess, breaks something a few seconds into the
outer loop and checks from PX4's own telemetry (the flight's tlog and a ground station on the
vehicles' ports afterwards) what the vehicles did. These are tests of the safety behaviour, not
of flight quality: breaches are only logged (``on_breach: continue``), so a drifting vehicle
cannot end the flight before the fault it is meant to meet.

Both estimator tunings are flown: ``tuned`` (EKF2 matched to SIH's noise: fleetctl killed, PX4's
failsafe lands, then the fleet flies again and Ctrl-C lands it) and ``px4-default`` (PX4 out of
the box, the drifting stress case: a shipped mission must end safe; a PX4 instance killed).
Tests are ordered so that one boot serves each tuning (the formation of test_px4_flights.py
flies on the tuned fleet before them; the instance-kill test comes last: its fleet is
restarted after it). :func:`fleetctl_killed_case` also checks PX4's Hold failsafe
(COM_OBL_RC_ACT = 5) when a fleet is booted with it (measured: Hold 1.2 s after the kill,
height kept within 1 m for 4 s); the suite flies PX4's default (Position mode, which without a
remote control descends and lands) to stay within CI's time.
"""

from __future__ import annotations

import signal
import time

import pytest
import yaml

from conftest import MISSIONS
from px4sitl import IN_AIR, Observer, flight_line, fly_mission, start_mission, tlog_heartbeats

pytestmark = [pytest.mark.px4, pytest.mark.xdist_group("px4")]

SAFETY = {
    "name": "px4-safety-3", "law": "flocking", "dim": 2, "duration": 60.0, "dt": 0.02, "seed": 1,
    "agents": {"count": 3, "kind": "quad", "mass": 1.0, "input_bound": 1.5, "sensing_radius": 8.0,
               "initial": {"position": [[0.0, 0.0], [5.0, 0.0], [2.5, 4.33]],
                           "velocity": [[0.4, 0.0], [0.4, 0.0], [0.4, 0.0]]}},
    "hysteresis": 3.0,
    "potential": {"kind": "flocking", "desired_distance": 5.0, "psi_max": 1.0},
    "gains": {"velocity_gain": 1.0},
    "flight": {"rate_hz": 20, "altitude": 2.5, "layer_gap": 0.5, "end_action": "land", "on_lost": "hold-all",
               "on_breach": "continue", "min_separation": 1.0,
               "geofence": {"box": [[-40, 80], [-40, 40]], "z_max": 20.0}},
}
DEFAULT = {"tuning": "px4-default", "params": {}}
INTO_LOOP_S = 2.5          # the fault comes this long after the outer loop's first status line
LOOP_TIMEOUT_S = 150.0     # preflight + take-off + form-up until the outer loop flies
END_TIMEOUT_S = 120.0      # the fault until fleetctl has exited
FAILSAFE_MODE = {0: "POSCTL", 1: "ALTCTL", 2: "STABILIZED", 3: "RTL", 4: "LAND", 5: "HOLD"}  # COM_OBL_RC_ACT
HEARTBEAT_S = 1.0          # PX4's heartbeat period: mode changes are seen this late at most
FAILSAFE_LAND_S = 25.0     # kill -> disarmed when PX4's failsafe lands from 2.5-3 m (measured 8.5-13 s)


def mission_file(tmp_path, **flight):
    d = dict(SAFETY, flight=dict(SAFETY["flight"], **flight))
    p = tmp_path / "px4_safety_3.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def fly_until_loop(fleet, tmp_path, out="out"):
    """Start the flight; return (run, time.monotonic() of the outer loop's first line)."""
    run = start_mission(fleet, mission_file(tmp_path), tmp_path / out)
    t = run.wait_for_line("[flying]", LOOP_TIMEOUT_S)
    return run, t


def observe_safe(fleet, which, timeout):
    """A ground station on the ports: every instance in ``which`` disarmed on the ground."""
    with Observer(fleet) as o:
        ok = o.wait(lambda: all(o.v[i].heartbeat_t > 0 and o.v[i].landed_state is not None and o.safe(i)
                                for i in which), timeout)
        return ok, [(o.v[i].mode, o.v[i].armed, o.v[i].landed_state) for i in range(fleet.n)]


def assert_ended_disarmed(tlog, sysids):
    hb = tlog_heartbeats(tlog)
    for s in sysids:
        assert hb.get(s) and hb[s][-1][2] is False, (s, hb.get(s, [])[-3:])
    return hb


def sigint_case(fleet, tmp_path, out="out"):
    """Ctrl-C a few seconds into the outer loop: exit 130, every vehicle landed and disarmed
    (from fleetctl's events, PX4's heartbeats in the tlog and a ground station afterwards).
    Returns the Flight."""
    run, _ = fly_until_loop(fleet, tmp_path, out)
    try:
        time.sleep(INTO_LOOP_S)
        t_int = run.signal(signal.SIGINT)
        f = run.wait(END_TIMEOUT_S)
    finally:
        run.stop()
    print(flight_line(f))
    assert f.rc == 130, f.output[-3000:]
    assert "Traceback" not in f.output
    s = f.summary
    assert s["exit"] == "interrupted" and s["message"] == "interrupted by SIGINT"
    assert s["lost_vehicles"] == [] and s["steps"] > 20 * INTO_LOOP_S * 0.8   # it was flying the law
    what = [e["what"] for e in s["events"]]
    assert what.index("landing") < what.index("landed and disarmed"), what
    assert f.record[-1]["kind"] == "end" and f.record[-1]["exit"] == "interrupted"
    # confirmed from PX4's telemetry: its last heartbeats in the tlog and a ground station now
    hb = assert_ended_disarmed(f.out / "flight.tlog", [1, 2, 3])
    assert all("LAND" in {m for _, m, _ in hb[sysid]} for sysid in (1, 2, 3))
    ok, state = observe_safe(fleet, range(3), 10.0)
    assert ok, state
    land = f.event("landed and disarmed")["t"] - f.event("landing")["t"]
    print(f"SIGINT -> exit {f.wall_s - (t_int - run.t0):.1f} s; LAND -> all disarmed {land:.1f} s")
    return f


def fleetctl_killed_case(fleet, tmp_path, fly_again: bool):
    """SIGKILL fleetctl mid-flight: PX4 leaves OFFBOARD after COM_OF_LOSS_T and takes
    COM_OBL_RC_ACT. ``fly_again``: then a new ``fleetctl run`` must arm the fleet (PX4 sits
    disarmed in OFFBOARD after such a landing, where it cannot arm: preflight puts it in Hold
    first)."""
    run, _ = fly_until_loop(fleet, tmp_path)
    time.sleep(INTO_LOOP_S)
    run.proc.kill()
    t_kill, t_kill_wall = time.monotonic(), time.time()
    run.proc.wait(10)
    run.stop()
    # OFFBOARD up to the kill, from fleetctl's own tlog (its flushes lose at most the last 0.5 s;
    # PX4 sends HEARTBEAT at 1 Hz): nothing fleetctl did moved a vehicle out of it
    hb = tlog_heartbeats(tmp_path / "out" / "flight.tlog")
    for sysid in (1, 2, 3):
        t_last, mode, armed = hb[sysid][-1]
        assert mode == "OFFBOARD" and armed and t_kill_wall - t_last < 2.5, (sysid, hb[sysid][-3:], t_kill_wall)
    with Observer(fleet) as o:
        loss_t = [o.param(i, "COM_OF_LOSS_T") for i in range(3)]
        act = [o.param(i, "COM_OBL_RC_ACT") for i in range(3)]
        assert None not in loss_t + act, (loss_t, act)
        want = FAILSAFE_MODE[act[0]]
        left = lambda i: o.v[i].first("mode", lambda m: m != "OFFBOARD", after=t_kill)  # noqa: E731
        assert o.wait(lambda: all(left(i) for i in range(3)), max(loss_t) + 0.5 + HEARTBEAT_S + 1.0), \
            [o.v[i].changes for i in range(3)]
        for i in range(3):
            v = o.v[i]
            t_fs = next((t for t, x in v.text if "Failsafe activated" in x and t > t_kill), None)
            assert t_fs is not None, v.text
            # still OFFBOARD after the kill, if a heartbeat came before PX4's failsafe (at 1 Hz
            # it may not: the ground station opens after the kill, the failsafe is 1 s later;
            # a CI run once saw instance 2's first heartbeat 1.07 s after the kill, in POSCTL)
            t_hb = v.first("mode", lambda m: True, after=t_kill)
            if t_hb is not None and t_hb < t_fs:
                assert v.first("mode", lambda m: m == "OFFBOARD", after=t_kill) == t_hb, v.changes
            assert loss_t[i] - 0.2 <= t_fs - t_kill <= loss_t[i] + 0.5, (t_fs - t_kill, loss_t[i])
            assert left(i) - t_kill <= loss_t[i] + 0.5 + HEARTBEAT_S
            assert v.first("mode", lambda m: m != "OFFBOARD", after=t_kill) == v.first("mode", lambda m: m == want,
                                                                                      after=t_kill), v.changes
            print(f"instance {fleet.instance(i)}: 'Failsafe activated' {t_fs - t_kill:.2f} s after the kill, "
                  f"heartbeat {want} at {left(i) - t_kill:.2f} s (COM_OF_LOSS_T {loss_t[i]:g})")
        if want == "HOLD":
            # Hold: PX4 hovers where it was until told otherwise
            t_hold = max(left(i) for i in range(3))
            o.wait(lambda: False, 1.0)
            z0 = [o.v[i].ned[2] for i in range(3)]
            o.wait(lambda: time.monotonic() > t_hold + 4.0, 10.0)
            for i in range(3):
                v = o.v[i]
                assert v.mode == "HOLD" and v.armed and v.landed_state == IN_AIR, (v.mode, v.armed, v.landed_state)
                assert abs(v.ned[2] - z0[i]) < 1.0 and -v.ned[2] > 1.5, (z0[i], v.ned)
            print(f"held {time.monotonic() - t_hold:.1f} s at {[round(-z, 1) for z in z0]} m; landing them")
            assert all(o.command(i, 21) == 0 for i in range(3))
            t_land = time.monotonic()
            assert o.wait(lambda: all(o.safe(i) for i in range(3)), FAILSAFE_LAND_S), \
                [(o.v[i].mode, o.v[i].armed, o.v[i].landed_state) for i in range(3)]
            print(f"LAND -> all disarmed {time.monotonic() - t_land:.1f} s")
        else:
            # PX4's "Position mode" fallback without a remote control descends and lands
            assert o.wait(lambda: all(o.safe(i) for i in range(3)), FAILSAFE_LAND_S - (time.monotonic() - t_kill)), \
                [(o.v[i].mode, o.v[i].armed, o.v[i].landed_state) for i in range(3)]
            t_down = [o.v[i].first("armed", lambda a: a is False, after=t_kill) for i in range(3)]
            print(f"disarmed by PX4 {[round(t - t_kill, 1) for t in t_down]} s after the kill")
    if not fly_again:
        return
    # the fleet flies again: a new run arms it (PX4 sat disarmed in OFFBOARD: Hold first), flies,
    # and Ctrl-C mid-flight lands it
    f = sigint_case(fleet, tmp_path, "again")
    assert f.event("not armable in its mode: to Hold first") is not None, f.summary["events"][:10]


# ---------------------------------------------------------------- tuned estimator
def test_fleetctl_killed_px4_failsafe_lands_then_ctrl_c_mid_flight_lands_all_tuned(px4, tmp_path):
    """PX4's defaults: COM_OF_LOSS_T 1 s, COM_OBL_RC_ACT 0 (Position mode; no RC: it lands).
    Then the fleet flies again and Ctrl-C mid-flight lands and disarms every vehicle."""
    fleetctl_killed_case(px4(3, "tuned"), tmp_path, fly_again=True)


# ---------------------------------------------------------------- PX4's default estimator tuning
def test_flock_3_on_default_px4_tuning_ends_safe(px4, tmp_path):
    """The stress case: missions/flock_3.yaml with PX4's default EKF2 tuning (vehicles drift
    metres while their estimates do not). The run may end early, but only by a named safety
    decision or abort (measured: the 7-vehicle quickstart on this tuning aborts with "form-up did
    not converge"), then Land, and every vehicle ends disarmed on the ground."""
    fleet = px4(3, **DEFAULT)
    f = fly_mission(fleet, MISSIONS / "flock_3.yaml", tmp_path / "out", duration=12, args=["--force"], timeout=240)
    print(flight_line(f))
    s = f.summary
    assert s is not None and "Traceback" not in f.output, f.output[-3000:]
    assert (f.rc, s["exit"]) in ((0, "success"), (3, "aborted")), f.output[-3000:]
    what = [e["what"] for e in s["events"]]
    if f.rc == 3:  # a safety policy (named breach) or an abort (e.g. a form-up that does not converge)
        why = "policy" if "policy" in what else "abort"
        assert s["message"] and why in what and what.index(why) < what.index("landing"), (s["message"], what)
    assert s["lost_vehicles"] == [] and "landed and disarmed" in what, what[-10:]
    assert_ended_disarmed(f.out / "flight.tlog", [1, 2, 3])
    ok, state = observe_safe(fleet, range(3), 10.0)
    assert ok, state


def test_px4_instance_killed_mid_flight_watchdog_and_hold_all(px4, tmp_path):
    """SIGKILL one PX4 instance: fleetctl marks it lost within 2 s (lost_timeout_s 1.5 s) and
    applies on_lost hold-all (docs/run.md: Hold 3 s, then land): the two others hold, then land
    and disarm; the dead one is neither waited for nor retried."""
    fleet = px4(3, **DEFAULT)
    run, _ = fly_until_loop(fleet, tmp_path)
    try:
        time.sleep(INTO_LOOP_S)
        t_kill = fleet.kill(1)
        f = run.wait(END_TIMEOUT_S)
    finally:
        run.stop()
    print(flight_line(f))
    s = f.summary
    assert f.rc == 3 and s["exit"] == "aborted", f.output[-3000:]
    assert "vehicle(s) 2 lost: policy hold-all" in s["message"] and s["lost_vehicles"] == ["2"]
    lost = f.event("vehicle lost")
    assert lost["vehicle"] == 2 and lost["detail"].startswith("no telemetry for"), lost
    t_lost = run.line_time("vehicle lost vehicle 2")
    assert 1.5 - 0.1 <= t_lost - t_kill <= 2.0, t_lost - t_kill
    # hold-all: Hold for 3 s, then land the others (and only they are waited for)
    t_pol, t_land = f.event("policy")["t"], f.event("landing")["t"]
    assert 3.0 <= t_land - t_pol <= 3.0 + HEARTBEAT_S + 1.5, (t_pol, t_land)
    assert f.event("hold not confirmed") is None and f.event("land command not accepted") is None, s["events"]
    assert f.event("landed and disarmed") is not None
    hb = assert_ended_disarmed(f.out / "flight.tlog", [1, 3])
    for sysid in (1, 3):
        after = [m for t, m, a in hb[sysid] if a]
        assert "HOLD" in after and "LAND" in after and after.index("HOLD") < after.index("LAND"), after
    ok, state = observe_safe(fleet, [0, 2], 10.0)
    assert ok and not fleet.alive(1), state
    print(f"lost {t_lost - t_kill:.2f} s after the kill ({lost['detail']}); Hold -> LAND {t_land - t_pol:.1f} s; "
          f"LAND -> disarmed {f.event('landed and disarmed')['t'] - t_land:.1f} s")
