"""Watching a flight, end to end: ``fleetctl run --mirror udpout://127.0.0.1:PORT --foxglove PORT2``
flies five sitl_mock vehicles (in this process, real UDP, free ports) while

- a pymavlink ground station listens on PORT (not the mock's own GCS port, so what arrives came
  through the mirror) and, mid-flight, sends mode and land commands that must not be executed;
- a Foxglove WebSocket client subscribes to every vehicle's position channel.

Then: every vehicle's HEARTBEAT and GLOBAL_POSITION_INT reached the station while it flew
OFFBOARD, the commands were dropped and counted (summary.json), the client received every
vehicle's positions, the run drew its figures, and ``replay --export`` of the run gives an MCAP
whose positions are the tlog's.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import yaml

from conftest import free_udp_ports
from sitl_mock import MockConfig, MockFleet

import foxglove  # noqa: E402,F401  (a dependency: a broken install fails here, never skips)

HOME = (47.397742, 8.545594, 488.0)
SPEED = 1.5
N = 5
MISSION = {
    "name": "watch5-e2e", "law": "flocking", "dim": 2, "duration": 12.0,
    "agents": {"count": N, "input_bound": 1.0, "sensing_radius": 4.0,
               "initial": {"position": [[0, 0], [2.5, 0], [1.2, 2.0], [3.7, 2.0], [2.4, 4.0]],
                           "velocity": [[0.3, 0], [0, 0.3], [0, 0], [0.2, 0.1], [0.1, 0.2]]}},
    "hysteresis": 0.3,
    "flight": {"altitude": 2.5},
}
OFFBOARD = 6


def free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Station(threading.Thread):
    """pymavlink ground station on 127.0.0.1:port (udpin: the mirror sends here first). Records
    (wall time, sysid, type, main mode for HEARTBEAT) of everything; once every vehicle flies
    OFFBOARD it sends DO_SET_MODE LAND to vehicle 1 and NAV_LAND to vehicle 2 (and repeats
    them, as a ground station would)."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                               dialect="common")
        self.log: list = []
        self.sent_at = None
        self.halt = threading.Event()

    def run(self):
        offboard: set = set()
        next_hb = 0.0
        while not self.halt.is_set():
            if self.log and time.monotonic() > next_hb:  # a ground station's 1 Hz heartbeat
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 4)
                next_hb = time.monotonic() + 1.0
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None or m.get_type() == "BAD_DATA":
                continue
            now = time.monotonic()
            s, t = m.get_srcSystem(), m.get_type()
            mode = ((m.custom_mode >> 16) & 0xFF) if t == "HEARTBEAT" else None
            self.log.append((now, s, t, mode))
            if t == "HEARTBEAT" and mode == OFFBOARD and 1 <= s <= N:
                offboard.add(s)
            if len(offboard) == N and (self.sent_at is None or (now - self.sent_at[-1] > 0.5 and len(self.sent_at) < 4)):
                self.conn.mav.command_long_send(1, 1, 176, 0, 1, 4, 6, 0, 0, 0, 0)  # DO_SET_MODE AUTO.LAND
                self.conn.mav.command_long_send(2, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0)   # NAV_LAND
                self.sent_at = (self.sent_at or []) + [now]

    def stop(self):
        self.halt.set()
        self.join(3)
        self.conn.close()


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    from foxglove_client import WsClient

    tmp = tmp_path_factory.mktemp("watch")
    mission = tmp / "watch5.yaml"
    mission.write_text(yaml.safe_dump(MISSION))
    spawn = [(x, y, 0.0) for x, y in MISSION["agents"]["initial"]["position"]]
    cfg = MockConfig(estimator="ideal", n_quads=N, spawn_enu=spawn, speed=SPEED, home=HOME, params={"COM_OF_LOSS_T": 1.0}).with_free_ports()
    fleet = MockFleet(cfg).start()
    (gport,) = free_udp_ports(1)
    assert gport not in (cfg.gcs_port,) and gport not in [cfg.api_port(i) for i in range(N)]
    fport = free_tcp_port()
    station = Station(gport)
    station.start()
    client = WsClient(f"ws://127.0.0.1:{fport}", lambda t: t.endswith("/location") or t == "/fleet/scene",
                      connect_timeout=180)
    client.start()
    out = tmp / "out"
    cmd = [sys.executable, "-m", "fleetctl", "run", str(mission), "--out", str(out), "--live", "plain",
           "--clock", "vehicle", "--speed", str(SPEED), "--origin", ",".join(map(str, HOME)), "--wait", "60",
           "--force", "--mirror", f"udpout://127.0.0.1:{gport}", "--foxglove", str(fport)]
    for i in range(N):
        cmd += ["--connect", f"udpin://127.0.0.1:{cfg.api_port(i)}"]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=420, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    finally:
        time.sleep(0.5)
        client.stop()
        station.stop()
        fleet.stop()
    summ = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return r, summ, out, station, client


def test_the_flight_succeeds_with_a_mirror_and_foxglove(watched):
    r, summ, out, station, client = watched
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert summ["exit"] == "success" and summ["ended_by"] == "duration"
    assert summ["monitors"]["breach_ticks"]["separation"] == 0


def test_the_station_sees_every_vehicle_during_the_flight(watched):
    r, summ, out, station, client = watched
    log = station.log
    for s in range(1, N + 1):
        off = [t for t, sid, typ, mode in log if sid == s and typ == "HEARTBEAT" and mode == OFFBOARD]
        assert len(off) >= 3, s
        t0, t1 = off[0], off[-1]
        during = {typ for t, sid, typ, _ in log if sid == s and t0 <= t <= t1}
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"} <= during, (s, during)
    # fleetctl's own traffic too: its heartbeat and the setpoints it sends
    assert any(sid == 245 and typ == "SET_POSITION_TARGET_LOCAL_NED" for _, sid, typ, _ in log)
    m = summ["mirror"][0]
    assert m["url"].startswith("udpout://127.0.0.1:") and m["commands"] == "dropped"
    assert m["tx_packets"] > 1000 and m["stations"] == ["255/190"]


def test_the_stations_commands_were_dropped_counted_and_not_executed(watched):
    r, summ, out, station, client = watched
    assert station.sent_at, "the station never saw all vehicles in OFFBOARD"
    m = summ["mirror"][0]
    assert m["dropped"].get("COMMAND_LONG:MAV_CMD_DO_SET_MODE", 0) == len(station.sent_at)
    assert m["dropped"].get("COMMAND_LONG:MAV_CMD_NAV_LAND", 0) == len(station.sent_at)
    assert m["dropped_total"] == 2 * len(station.sent_at) and m["ignored"] >= 1   # its heartbeats
    sent = station.sent_at[0]

    def left_offboard(s):
        return next(t for t, sid, typ, mode in station.log if sid == s and typ == "HEARTBEAT"
                    and mode is not None and mode != OFFBOARD and t > sent)

    # vehicles 1 and 2 stayed in OFFBOARD after the commands, and left it with the others when
    # fleetctl ended the flight
    ends = [left_offboard(s) for s in range(1, N + 1)]
    assert min(ends[0], ends[1]) - sent > 2.0 / SPEED
    assert max(ends) - min(ends) < 2.0, ends
    # the commands are not in the tlog (never sent to a vehicle)
    from pymavlink import mavutil

    t = mavutil.mavlink_connection(str(out / "flight.tlog"))
    while (msg := t.recv_match(type="COMMAND_LONG")) is not None:
        assert msg.get_srcSystem() == 245


def test_foxglove_client_received_every_vehicles_positions(watched):
    r, summ, out, station, client = watched
    from fleetctl.link import frames

    assert client.error is None, client.error
    home = frames.GeoPoint(*HOME)
    for k in range(1, N + 1):
        fixes = client.got.get(f"/vehicle/{k}/location", [])
        assert len(fixes) >= 20, (k, {t: len(v) for t, v in client.got.items()})
        p = np.array([frames.ned_to_enu(frames.geo_to_ned(home, f.latitude, f.longitude, f.altitude)) for _, f in fixes])
        x0, y0 = MISSION["agents"]["initial"]["position"][k - 1]
        assert np.linalg.norm(p[0, :2] - [x0, y0]) < 1.0 and abs(p[:, 2].mean() - 2.5) < 0.5
    assert client.got.get("/fleet/scene")
    fx = summ["foxglove"]
    assert fx["clients"] >= 1 and fx["published_ticks"] > 20 and fx["error"] is None


def test_the_run_drew_its_figures(watched):
    r, summ, out, station, client = watched
    fig = summ["figures"]
    assert fig["files"] == ["trajectories.png", "inputs.png", "separation.png", "ideal.png"], fig
    for f in fig["files"]:
        assert (out / f).stat().st_size > 20000
    assert any(e["what"] == "figures written" for e in summ["events"])


def test_mcap_round_trip_positions_equal_the_tlogs(watched, tmp_path):
    from fleetctl.link import frames
    from fleetctl.logs.replay import replay
    from foxglove_client import read_mcap
    from pymavlink import mavutil

    r, summ, out, station, client = watched
    res = replay(out, out=tmp_path / "replay", figures=False, export=tmp_path / "flight.mcap")
    got = read_mcap(tmp_path / "flight.mcap")
    header = json.loads((out / "record.jsonl").read_text().splitlines()[0])
    org = {v["sysid"]: np.asarray(v["origin_enu"], float) for v in header["vehicles"]}
    t = mavutil.mavlink_connection(str(out / "flight.tlog"))
    want: dict = {}
    while (msg := t.recv_match(type="LOCAL_POSITION_NED")) is not None:
        s = msg.get_srcSystem()
        want.setdefault(s, []).append(frames.local_to_mission(np.array([msg.x, msg.y, msg.z]), org[s]))
    assert sorted(want) == list(range(1, N + 1))
    for s, rows in want.items():
        poses = got[f"/vehicle/{s}/pose"]
        assert len(poses) == len(rows) > 100
        p = np.array([[x.pose.position.x, x.pose.position.y, x.pose.position.z] for _, x in poses])
        assert np.abs(p - np.array(rows)).max() < 1e-9
        fixes = got[f"/vehicle/{s}/location"]
        lat, lon, alt = frames.mission_to_geo(frames.GeoPoint(*header["reference"]), np.array(rows))
        assert np.abs(np.array([f.latitude for _, f in fixes]) - lat).max() < 1e-12
    assert res.summary["export"]["positions"] == sum(len(v) for v in want.values())
