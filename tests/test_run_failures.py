"""`fleetctl run` failures: one clear line, vehicles left safe, non-zero exit, no traceback."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

from pymavlink.dialects.v20 import common as mavlink

from conftest import free_udp_ports
from test_link_mavlink import Peer
from test_run_e2e import FLOCK, HOME, run_cmd, start_fleet, write_mission


def cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "fleetctl", "run", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def one_error_line(r) -> str:
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert "Traceback" not in r.stderr + r.stdout
    errs = [l for l in lines if l.startswith("error:")]
    assert len(errs) == 1, r.stderr
    return errs[0]


def test_missing_vehicles_named(tmp_path):
    m = write_mission(tmp_path, FLOCK)
    ports = free_udp_ports(3)
    args = [m, "--out", tmp_path / "o", "--wait", "1.5", "--live", "off"]
    for p in ports:
        args += ["--connect", f"udpin://127.0.0.1:{p}"]
    r = cli(*args)
    assert r.returncode == 1
    line = one_error_line(r)
    assert "waited 1.5 s for 3 vehicles, heard 0" in line
    assert f"udpin://127.0.0.1:{ports[0]}" in line and f"udpin://127.0.0.1:{ports[2]}" in line


def test_bad_link_and_bad_mission(tmp_path):
    m = write_mission(tmp_path, FLOCK)
    r = cli(m, "--connect", "udp:/nowhere", "--live", "off", "--out", tmp_path / "o")
    assert r.returncode == 1 and "--connect udp:/nowhere: unknown link form" in one_error_line(r)
    r = cli(tmp_path / "nope.yaml", "--live", "off")
    assert r.returncode == 2 and "nope.yaml: file not found" in one_error_line(r)
    bad = dict(FLOCK, flight={"rate_hz": -1})
    r = cli(write_mission(tmp_path, dict(bad, name="bad")), "--live", "off")
    assert r.returncode == 2 and "flight.rate_hz" in one_error_line(r)


def _gcs_set_mode(fleet, i, main, sub):
    """Put mock vehicle i into a mode from a second ground station on its GCS link."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    try:
        for _ in range(20):
            msg = mav.command_long_encode(fleet.cfg.sysid(i), 1, 176, 0, 1, main, sub, 0, 0, 0, 0)
            s.sendto(msg.pack(mav), ("127.0.0.1", fleet.cfg.gcs_local_base_port + i))
            time.sleep(0.1)
            if fleet.truth(i)["mode"] == "LAND":
                return
    finally:
        s.close()
    raise AssertionError("could not set the mode")


def test_vehicle_left_in_land_is_put_in_hold_and_the_fleet_flies(tmp_path):
    """Vehicle 2 sits disarmed in Land (PX4 denies arming there and clears its prearm bit, and so
    does the mock): preflight puts it in Hold first, as on PX4 SIH (test_px4_safety), and the
    fleet flies. The record still starts with its header (the Hold event came before it) and
    replays."""
    fleet = start_fleet(FLOCK)
    try:
        fleet.wait_sim_time(1.0)
        _gcs_set_mode(fleet, 1, 4, 6)
        m = write_mission(tmp_path, FLOCK)
        r = subprocess.run(run_cmd(m, fleet, tmp_path / "o", "--live", "off", "--no-figures"), capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        s = json.loads((tmp_path / "o" / "summary.json").read_text())
        hold = [e for e in s["events"] if e["what"] == "not armable in its mode: to Hold first"]
        assert len(hold) == 1 and hold[0]["detail"] == {"2": "LAND"}, s["events"][:6]
        first = json.loads((tmp_path / "o" / "record.jsonl").read_text().splitlines()[0])
        assert first["kind"] == "header"
        rp = subprocess.run([sys.executable, "-m", "fleetctl", "replay", str(tmp_path / "o" / "record.jsonl"),
                             "--out", str(tmp_path / "rp"), "--no-figures"], capture_output=True, text=True, timeout=120)
        assert rp.returncode == 0, rp.stderr
        time.sleep(0.5)
        for i in range(3):
            t = fleet.truth(i)
            assert not t["armed"] and t["landed"]
    finally:
        fleet.stop()


def test_vehicle_refusing_to_arm(tmp_path):
    """Vehicle 2 denies the ARM with its prearm bit never cleared (arming checks that fail only
    when asked): nobody takes off, every vehicle is disarmed, one line names it."""
    r, _, peers = fly_two_peers(tmp_path, lambda ports: [FlyingPeer(1, ports[0], pos=(0, 0, 0)),
                                                         FlyingPeer(2, ports[1], pos=(0, 3, 0), refuse_arm=True)])
    assert r.returncode == 1, r.stderr
    line = one_error_line(r)
    assert "arming refused by vehicle 2 (TEMPORARILY_REJECTED" in line and "all vehicles disarmed" in line
    assert not peers[0].armed and not peers[1].armed
    assert not [c for c in peers[0].commands if c[0] == 22]    # nobody took off
    assert (tmp_path / "o" / "summary.json").exists()


class FlyingPeer(Peer):
    """Peer that also takes off (to param7 AMSL, origin at 488 m) and lands (NAV_LAND / Land)."""

    def handle(self, m):
        if m.get_type() == "COMMAND_LONG":
            if m.command == 22 and self.armed:
                self.pos[2] = -(m.param7 - 488.0)
                self.custom_mode = (4 << 16) | (3 << 24)
            elif m.command == 21 or (m.command == 176 and (int(m.param2), int(m.param3)) == (4, 6)):
                self.pos[2] = 0.0
                self.armed = False
        super().handle(m)


TWO = {"name": "two", "law": "flocking", "dim": 2, "duration": 3, "agents": {
    "count": 2, "input_bound": 1.0, "sensing_radius": 4.0,
    "initial": {"position": [[0, 0], [3, 0]]}}, "flight": {"altitude": 2.5}}


def fly_two(tmp_path, ports):
    """``fleetctl run`` of the 2-vehicle mission TWO against two peers on ``ports``."""
    m = write_mission(tmp_path, TWO)
    return cli(m, "--connect", f"udpin://127.0.0.1:{ports[0]}", "--connect", f"udpin://127.0.0.1:{ports[1]}",
               "--origin", ",".join(map(str, HOME)), "--live", "off", "--out", tmp_path / "o", "--wait", "10")


def fly_two_peers(tmp_path, make_peers):
    """Start the peers ``make_peers(ports)`` on two free ports, fly TWO against them, stop them:
    (CompletedProcess, wall seconds, peers)."""
    ports = free_udp_ports(2)
    peers = make_peers(ports)
    for p in peers:
        p.start()
    try:
        t0 = time.monotonic()
        r = fly_two(tmp_path, ports)
        return r, time.monotonic() - t0, peers
    finally:
        for p in peers:
            p.stop()


class DisarmingPeer(FlyingPeer):
    """Accepts the take-off, then disarms on the ground with PX4's STATUSTEXT (as PX4 does when
    COM_DISARM_PRFLT runs out before the vehicle leaves the ground)."""

    def handle(self, m):
        if m.get_type() == "COMMAND_LONG" and m.command == 22 and self.armed:
            self.commands.append((m.command, m.confirmation, m.param1, m.param2, m.param3))
            self.send(self.mav.command_ack_encode(22, 0))
            self.armed = False
            self.send(self.mav.statustext_encode(6, b"Disarmed by auto preflight disarming"))
            return
        super().handle(m)


def test_vehicle_disarming_during_take_off_stops_at_once(tmp_path):
    """A vehicle that disarms on its way up ends the take-off within seconds (not the 120 s
    take-off timeout), one line naming it and PX4's reason; the fleet is landed."""
    r, took, peers = fly_two_peers(tmp_path, lambda ports: [FlyingPeer(1, ports[0], pos=(0, 0, 0)),
                                                            DisarmingPeer(2, ports[1], pos=(0, 3, 0))])
    assert r.returncode == 1, r.stderr
    line = one_error_line(r)
    assert "take-off: vehicle(s) 2 disarmed before reaching altitude" in line, line
    assert "auto preflight disarming" in line and "the fleet was landed" in line
    assert took < 60, took
    assert not peers[0].armed and peers[0].pos[2] == 0
    assert [c for c in peers[0].commands if c[0] == 22] and [c for c in peers[1].commands if c[0] == 22]


class FailsafePeer(FlyingPeer):
    """Accepts the take-off, then stays on the ground in a failsafe's Land, armed, with PX4's
    STATUSTEXTs (PX4 SITL booting beside six others on 2 cores, 25 Dec: "Preflight Fail: No valid
    data from Baro 0", "Failsafe activated", AUTO.LAND)."""

    def handle(self, m):
        if m.get_type() == "COMMAND_LONG" and m.command == 22 and self.armed:
            self.commands.append((m.command, m.confirmation, m.param1, m.param2, m.param3))
            self.send(self.mav.command_ack_encode(22, 0))
            self.send(self.mav.statustext_encode(3, b"Preflight Fail: No valid data from Baro 0"))
            self.send(self.mav.statustext_encode(2, b"Failsafe activated"))
            self.custom_mode = (4 << 16) | (6 << 24)
            return
        super().handle(m)


def test_a_failsafe_during_take_off_stops_it_at_once(tmp_path):
    """A vehicle a failsafe takes to Land on its way up ends the take-off within seconds (not the
    take-off timeout): one line naming it, the mode and PX4's reason; the fleet is landed."""
    r, took, peers = fly_two_peers(tmp_path, lambda ports: [FlyingPeer(1, ports[0], pos=(0, 0, 0)),
                                                            FailsafePeer(2, ports[1], pos=(0, 3, 0))])
    assert r.returncode == 1, r.stderr
    line = one_error_line(r)
    assert "take-off: vehicle(s) 2 switched to LAND before reaching altitude (a failsafe: " in line, line
    assert "Failsafe activated" in line and "the fleet was landed" in line
    assert took < 30, took
    assert not peers[0].armed and peers[0].pos[2] == 0
    assert not peers[1].armed   # NAV_LAND of the fleet's landing: on the ground, disarmed


def test_offboard_rejected_lands_the_fleet(tmp_path):
    r, _, peers = fly_two_peers(tmp_path, lambda ports: [FlyingPeer(1, ports[0], pos=(0, 0, 0)),
                                                         FlyingPeer(2, ports[1], pos=(0, 3, 0), reject_modes={(6, 0)})])
    assert r.returncode == 1, r.stderr
    line = one_error_line(r)
    assert "switch to OFFBOARD rejected: vehicle 2 (mode OFFBOARD TEMPORARILY_REJECTED)" in line
    assert "the fleet was landed" in line
    assert not peers[0].armed and not peers[1].armed
    assert peers[0].pos[2] == 0 and peers[1].pos[2] == 0
    # they had taken off to the mission altitude first
    takeoffs = [c for c in peers[0].commands if c[0] == 22]
    assert takeoffs
