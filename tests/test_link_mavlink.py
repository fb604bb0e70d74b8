"""The MAVLink fleet link against small pymavlink peers over real UDP on 127.0.0.1.

The peer (``Peer``) behaves like PX4's onboard link as described in PX4_PROTOCOL.md: it sends
first (HEARTBEAT, LOCAL_POSITION_NED, GPS_GLOBAL_ORIGIN), learns our address from our first
packet, answers COMMAND_LONG with COMMAND_ACK, changes mode on DO_SET_MODE (confirmed in its
next heartbeat), honours SET_MESSAGE_INTERVAL and records setpoints. It can be told to refuse
arming, to reject a mode, to drop commands, and to sign.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from conftest import free_udp_ports
from fleetctl.errors import CommandRejected, LinkError
from fleetctl.link.base import mode_name
from fleetctl.link.mavlink import CMD_ARM, MavlinkFleetLink, command_attempts, heartbeat_wait, load_signing_key
from fleetctl.link.transport import parse_link
from fleetctl.logs.tlog import TlogWriter


class Peer(threading.Thread):
    """A tiny PX4-like vehicle: binds ``local_port``, sends to ``gcs_port`` (like PX4 SITL)."""

    def __init__(self, sysid, gcs_port, *, refuse_arm=False, reject_modes=(), drop_commands=0,
                 key=None, lpn_hz=50.0, pos=(1.0, 2.0, -3.0), skip_every=0):
        super().__init__(daemon=True)
        self.skip_every = skip_every  # >0: a sequence number skipped after every k packets (looks like loss)
        self.n_sent = 0
        self.sysid = sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.dest = ("127.0.0.1", gcs_port)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
            self.mav.signing.allow_unsigned_callback = lambda m, i: False
        self.refuse_arm = refuse_arm
        self.reject_modes = set(reject_modes)
        self.drop_commands = drop_commands
        self.custom_mode = (4 << 16) | (3 << 24)
        self.armed = False
        self.pos = np.array(pos, float)
        self.intervals = {}
        self.commands = []
        self.setpoints = []
        self.lpn_hz = lpn_hz
        self.t0 = time.monotonic()
        self.running = True
        self.silent = False

    def send(self, msg):
        if not self.silent:
            self.sock.sendto(msg.pack(self.mav), self.dest)
            self.mav.seq = (self.mav.seq + 1) % 256
            self.n_sent += 1
            if self.skip_every and self.n_sent % self.skip_every == 0:
                self.mav.seq = (self.mav.seq + 1) % 256

    def ms(self):
        return int((time.monotonic() - self.t0) * 1000)

    def run(self):
        next_hb = next_lp = 0.0
        while self.running:
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.2
                base = 1 | (128 if self.armed else 0)
                self.send(self.mav.heartbeat_encode(2, 12, base, self.custom_mode, 4 if self.armed else 3))
                self.send(self.mav.gps_global_origin_encode(473977420, 85455940, 488000))
            if now >= next_lp:
                hz = 1e6 / self.intervals.get(32, 1e6 / self.lpn_hz) if self.intervals.get(32, 1) > 0 else 0
                next_lp = now + (1.0 / hz if hz > 0 else 1.0)
                if hz > 0:
                    self.send(self.mav.local_position_ned_encode(self.ms(), *self.pos, 0.1, 0.2, 0.3))
            try:
                data, addr = self.sock.recvfrom(65535)
            except (socket.timeout, BlockingIOError):
                continue
            for m in self.mav.parse_buffer(data) or []:
                self.handle(m)

    def handle(self, m):
        t = m.get_type()
        if t == "COMMAND_LONG":
            self.commands.append((m.command, m.confirmation, m.param1, m.param2, m.param3))
            if self.drop_commands > 0:
                self.drop_commands -= 1
                return
            res = 0
            if m.command == CMD_ARM:
                if self.refuse_arm:
                    res = 1
                else:
                    self.armed = m.param1 == 1
            elif m.command == 176:
                main, sub = int(m.param2), int(m.param3)
                if (main, sub) in self.reject_modes:
                    res = 1
                else:
                    self.custom_mode = (main << 16) | (sub << 24)
            elif m.command == 511:
                self.intervals[int(m.param1)] = m.param2
            self.send(self.mav.command_ack_encode(m.command, res))
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints.append((m.target_system, m.type_mask, m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz))

    def stop(self):
        self.running = False
        self.join(2)
        self.sock.close()


@pytest.fixture
def peers():
    made = []

    def make(n, **kw):
        ports = free_udp_ports(n)
        ps = [Peer(i + 1, ports[i], **kw) for i in range(n)]
        for p in ps:
            p.start()
        made.extend(ps)
        return ps, [f"udpin://127.0.0.1:{p}" for p in ports]

    yield make
    for p in made:
        p.stop()


def test_parse_link_forms():
    assert [s.port for s in parse_link("px4-sitl:3")] == [14540, 14541, 14542]
    assert parse_link("udpout://10.0.0.2:14550")[0].kind == "udpout"
    assert parse_link("tcp://localhost:5760")[0].host == "localhost"
    s = parse_link("serial:///dev/ttyUSB0:57600")[0]
    assert (s.device, s.baud) == ("/dev/ttyUSB0", 57600)
    for bad in ("udpin://0.0.0.0", "http://x:1", "px4-sitl:0", "udpin://h:99999", "serial:///dev/x"):
        with pytest.raises(LinkError) as e:
            parse_link(bad)
        assert bad in str(e.value) and "\n" not in str(e.value)


def test_port_in_use_is_one_clear_line():
    (port,) = free_udp_ports(1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    try:
        link = MavlinkFleetLink([f"udpin://127.0.0.1:{port}"])
        with pytest.raises(LinkError, match="in use"):
            link.open()
    finally:
        s.close()


def test_serial_missing_device_clear():
    link = MavlinkFleetLink(["serial:///dev/does-not-exist-fleetctl:57600"])
    with pytest.raises(LinkError) as e:
        link.open()
    assert "serial:///dev/does-not-exist-fleetctl:57600" in str(e.value)


def test_discover_commands_modes_setpoints_and_tlog(peers, tmp_path):
    ps, urls = peers(3)
    tlog = TlogWriter(tmp_path / "t.tlog").open()
    with MavlinkFleetLink(urls, tlog=tlog) as link:
        keys = link.discover(3, timeout=10)
        assert [k.sysid for k in keys] == [1, 2, 3]
        assert [k.link for k in keys] == [0, 1, 2]
        assert link.wait_for(lambda: all(link.vehicles[k].position_valid for k in keys), 5)
        t = link.vehicles[keys[0]]
        assert np.allclose(t.pos_ned, [1, 2, -3], atol=1e-6) and np.allclose(t.vel_ned, [0.1, 0.2, 0.3], atol=1e-6)
        assert t.origin() is not None and abs(t.origin().lat - 47.397742) < 1e-6
        res = link.command(keys, CMD_ARM, (1,))
        assert all(r == 0 for r in res.values())
        assert link.wait_for(lambda: all(link.vehicles[k].armed for k in keys), 3)
        out = link.set_mode(keys, "OFFBOARD")
        assert out == {k: "ok" for k in keys}
        assert all(link.vehicles[k].mode == "OFFBOARD" for k in keys)
        vel = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
        acc = np.array([[0.1, 0, 0], [0, 0.2, 0], [0, 0, np.nan]])
        link.send_setpoints(keys, vel=vel, acc=acc)
        link.wait_for(lambda: all(p.setpoints for p in ps), 3)
        for i, p in enumerate(ps):
            sysid, mask, x, y, z, vx, vy, vz, ax, ay, az = p.setpoints[-1]
            assert sysid == i + 1
            assert mask & 7 == 7 and not mask & 56  # position ignored, velocity used
            assert np.allclose([vx, vy, vz], vel[i])
            assert bool(mask & 256) == (i == 2)     # NaN az ignored
    tlog.close()
    # pymavlink reads the tlog back: our commands and their heartbeats/acks are all there
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(tmp_path / "t.tlog"))
    seen = {}
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        seen.setdefault(msg.get_type(), set()).add(msg.get_srcSystem())
    assert {1, 2, 3} <= seen["HEARTBEAT"] and 245 in seen["HEARTBEAT"]
    assert seen["COMMAND_LONG"] == {245} and seen["COMMAND_ACK"] == {1, 2, 3}
    assert seen["SET_POSITION_TARGET_LOCAL_NED"] == {245}


def test_retries_until_answered_and_rejections_named(peers):
    ps, urls = peers(2, drop_commands=2)
    ps[1].refuse_arm = True
    ps[1].reject_modes = {(6, 0)}
    with MavlinkFleetLink(urls) as link:
        keys = link.discover(2, timeout=10)
        res = link.command(keys, CMD_ARM, (1,), retries=3, timeout=0.2)
        assert res[keys[0]] == 0 and res[keys[1]] == 1
        # the first two sends were dropped: the third attempt (confirmation 2) got through
        confirmations = [c for (cmd, c, *_r) in ps[0].commands if cmd == CMD_ARM]
        assert confirmations[:3] == [0, 1, 2]
        with pytest.raises(CommandRejected, match=r"vehicle 2 \(TEMPORARILY_REJECTED\)"):
            link.command_ok(keys, CMD_ARM, (1,), what="arming")
        out = link.set_mode(keys, "OFFBOARD")
        assert out[keys[0]] == "ok" and "TEMPORARILY_REJECTED" in out[keys[1]]


def test_no_answer_is_reported(peers):
    ps, urls = peers(1, drop_commands=100)
    with MavlinkFleetLink(urls) as link:
        keys = link.discover(1, timeout=10)
        t0 = time.monotonic()
        res = link.command(keys, CMD_ARM, (1,), retries=2, timeout=0.1)
        assert res == {keys[0]: None}
        assert len([c for c in ps[0].commands if c[0] == CMD_ARM]) == 3
        assert time.monotonic() - t0 < 3


def test_command_attempts_follow_the_loss():
    """Enough sends that command + ACK all fail with probability <= 1e-4 at independent loss L
    each way, i.e. (1 - (1-L)^2)^n <= 1e-4; MAVSDK's 4 sends on a clean link, at most 12."""
    losses = np.linspace(0.0, 0.6, 61)
    n = [command_attempts(x) for x in losses]
    assert n[0] == 4 and command_attempts(0.2) == 10 and max(n) == 12
    assert all(a <= b for a, b in zip(n, n[1:]))
    for x, k in zip(losses, n):
        if 4 < k < 12:
            q = 1 - (1 - x) ** 2
            assert q ** k <= 1e-4 * (1 + 1e-9) < q ** (k - 1)
    w = [heartbeat_wait(x) for x in losses]
    assert w[0] == 3.0 and heartbeat_wait(0.2) == 7.0 and max(w) == 10.0
    assert all(a <= b for a, b in zip(w, w[1:]))
    assert all(x ** (t - 1) <= 1e-4 * (1 + 1e-9) for x, t in zip(losses, w) if 3.0 < t < 10.0)


def test_default_retries_grow_on_a_lossy_link(peers):
    """A clean link gives a silent vehicle MAVSDK's 4 sends; on a link that loses 20 % of the
    vehicle's packets (sequence gaps), the link keeps sending (10 sends) and gets through."""
    ps, urls = peers(1, drop_commands=4)
    with MavlinkFleetLink(urls) as link:
        keys = link.discover(1, timeout=10)
        assert link.worst_loss(keys) == 0.0
        assert link.command(keys, CMD_ARM, (1,), timeout=0.05) == {keys[0]: None}
        assert len([c for c in ps[0].commands if c[0] == CMD_ARM]) == 4
    ps, urls = peers(1, drop_commands=8, skip_every=4)
    with MavlinkFleetLink(urls) as link:
        keys = link.discover(1, timeout=10)
        link.wait_for(lambda: link.vehicles[keys[0]].rx_packets > 40, 5)
        assert 0.15 < link.worst_loss(keys) < 0.25
        assert link.command(keys, CMD_ARM, (1,), timeout=0.05) == {keys[0]: 0}
        assert [c for (cmd, c, *_r) in ps[0].commands if cmd == CMD_ARM] == list(range(9))


def test_stream_rates_requested(peers):
    ps, urls = peers(1, lpn_hz=5.0)
    with MavlinkFleetLink(urls) as link:
        keys = link.discover(1, timeout=10)
        link.request_streams(keys, {32: 40.0, 31: -1})
        assert ps[0].intervals[32] == pytest.approx(25000.0) and ps[0].intervals[31] == -1
        t = link.vehicles[keys[0]]
        n0 = t.rx_packets
        link.pump(1.0)
        assert t.rx_packets - n0 > 20  # LOCAL_POSITION_NED now at 40 Hz instead of 5


def test_signing(peers, tmp_path):
    key = bytes(range(32))
    kf = tmp_path / "key.txt"
    kf.write_text(key.hex().upper()[:32] + "\n" + key.hex()[32:] + "\n")
    assert load_signing_key(str(kf)) == key
    raw = tmp_path / "key.bin"
    raw.write_bytes(key)
    assert load_signing_key(str(raw)) == key
    bad = tmp_path / "bad.txt"
    bad.write_text("zz")
    with pytest.raises(LinkError, match="64 hexadecimal"):
        load_signing_key(str(bad))
    ps, urls = peers(1, key=key)
    # without the key, the signed vehicle ignores us (commands get no answer)
    with MavlinkFleetLink(urls) as link:
        keys = link.discover(1, timeout=10)
        assert link.command(keys, CMD_ARM, (1,), retries=1, timeout=0.1) == {keys[0]: None}
    with MavlinkFleetLink(urls, signing_key=key) as link:
        keys = link.discover(1, timeout=10)
        assert link.command(keys, CMD_ARM, (1,)) == {keys[0]: 0}


def test_two_vehicles_on_one_link_and_same_sysid_on_two_links(udp_ports):
    """Vehicles are (link, sysid): same sysid on two links = two vehicles; two sysids on one."""
    (p1, p2) = udp_ports(2)
    a = Peer(1, p1)
    b = Peer(2, p1)
    c = Peer(1, p2)
    for p in (a, b, c):
        p.start()
    try:
        with MavlinkFleetLink([f"udpin://127.0.0.1:{p1}", f"udpin://127.0.0.1:{p2}"]) as link:
            keys = link.discover(3, timeout=10)
            assert sorted(keys) == [(0, 1), (0, 2), (1, 1)]
            res = link.command(keys, CMD_ARM, (1,))
            assert all(r == 0 for r in res.values())
            assert a.armed and b.armed and c.armed
            assert link.describe(keys[2]).startswith("1@udpin://127.0.0.1:")
    finally:
        for p in (a, b, c):
            p.stop()


def test_mode_names():
    assert mode_name((6 << 16)) == "OFFBOARD"
    assert mode_name((4 << 16) | (3 << 24)) == "HOLD"
    assert mode_name((4 << 16) | (6 << 24)) == "LAND"


def test_fast_path_multi_packet_datagrams_loss_and_crc(udp_ports, tmp_path):
    """PX4 and the mock pack several messages per datagram. The fast path must split them,
    decode LOCAL_POSITION_NED (ignoring a corrupted one), skip unused messages without losing
    them from the tlog, and count sequence gaps as loss."""
    (port,) = udp_ports(1)
    tlog = TlogWriter(tmp_path / "f.tlog").open()
    link = MavlinkFleetLink([f"udpin://127.0.0.1:{port}"], tlog=tlog).open()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)

    def pk(msg):
        b = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return b

    try:
        s.sendto(pk(mav.heartbeat_encode(2, 12, 1, 0, 3)), ("127.0.0.1", port))
        link.pump(0.2)
        key = (0, 7)
        assert key in link.vehicles
        good = pk(mav.local_position_ned_encode(1000, 1.5, -2.5, -3.0, 0.1, 0.0, -0.2))
        unused = pk(mav.highres_imu_encode(1, *([0.0] * 13), 0))
        bad = bytearray(pk(mav.local_position_ned_encode(1010, 99.0, 99.0, 99.0, 0, 0, 0)))
        bad[-1] ^= 0xFF  # corrupt the CRC
        mav.seq = (mav.seq + 3) % 256  # three packets lost on the way
        ack = pk(mav.command_ack_encode(400, 0))
        s.sendto(good + unused + bytes(bad) + ack, ("127.0.0.1", port))
        link.pump(0.2)
        t = link.vehicles[key]
        assert np.allclose(t.pos_ned, (1.5, -2.5, -3.0)) and np.allclose(t.vel_ned, (0.1, 0.0, -0.2), atol=1e-6)
        assert t.acks[400][0] == 0
        # received: heartbeat, good LPN, HIGHRES_IMU, ACK; lost: 3 in transit + the corrupted one
        assert t.rx_lost == 4 and t.rx_packets == 4
    finally:
        link.close()
        s.close()
        tlog.close()
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(tmp_path / "f.tlog"))
    types = []
    while (msg := m.recv_match()) is not None:
        types.append(msg.get_type())
    assert types.count("LOCAL_POSITION_NED") == 1 and "HIGHRES_IMU" in types and "COMMAND_ACK" in types


def test_a_backlog_read_after_a_stall_is_fresh_on_the_vehicle_clock(udp_ports):
    """This process stops for 2.5 s (a loaded machine) while its vehicle streams on: the socket
    holds 2.5 s of LOCAL_POSITION_NED when it resumes. On the vehicle clock that backlog moves the
    clock as it is read; the newest telemetry is stamped with the clock as it reads it, so it is
    as fresh as it is (an agent stopped 2.5 s found its own vehicle "silent for 2.5 s" and landed
    it when one reading from before the batch stamped the whole batch)."""
    from fleetctl.runtime.clock import VehicleClock

    (port,) = udp_ports(1)
    clock = VehicleClock(speed_hint=1.0)
    link = MavlinkFleetLink([f"udpin://127.0.0.1:{port}"], clock=clock).open()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    try:
        s.sendto(mav.heartbeat_encode(2, 12, 1, 0, 3).pack(mav), ("127.0.0.1", port))
        s.sendto(mav.local_position_ned_encode(10000, 0.0, 0, -5, 0, 0, 0).pack(mav), ("127.0.0.1", port))
        assert link.wait_for(lambda: (0, 3) in link.vehicles and link.vehicles[(0, 3)].pos_boot_ms == 10000, 3.0)
        for k in range(1, 251):   # the stall: 2.5 s of 100 Hz telemetry queue unread
            s.sendto(mav.local_position_ned_encode(10000 + 10 * k, 0.01 * k, 0, -5, 1.0, 0, 0).pack(mav),
                     ("127.0.0.1", port))
        time.sleep(0.1)
        link.drain()
        t = link.vehicles[(0, 3)]
        assert t.pos_boot_ms == 12500 and t.rx_packets == 252 and t.rx_lost == 0
        now = clock.now()
        assert now == pytest.approx(12.5, abs=0.3)
        assert now - t.last_rx_t < 0.1 and now - t.pos_t < 0.1, (now, t.last_rx_t, t.pos_t)
    finally:
        link.close()
        s.close()


def test_a_drain_budget_leaves_the_rest_queued_and_nothing_is_lost(udp_ports):
    """drain(budget_s) over many real sockets with a burst waiting on each: it stops after about
    its budget (a drain without one, or a wait however short, reads everything), the rest stays in
    the sockets and the next pump reads it; every packet is counted once, in order, none lost. Successive budgeted
    drains start at different sockets (no vehicle is always the one left waiting)."""
    n, per = 40, 30
    ports = udp_ports(n)
    link = MavlinkFleetLink([f"udpin://127.0.0.1:{p}" for p in ports]).open()
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    mavs = [mavlink.MAVLink(None, srcSystem=1 + i, srcComponent=1) for i in range(n)]

    def pk(i, msg):
        b = msg.pack(mavs[i])
        mavs[i].seq = (mavs[i].seq + 1) % 256
        return b

    try:
        for i in range(n):
            senders[i].sendto(pk(i, mavs[i].heartbeat_encode(2, 12, 1, 0, 3)), ("127.0.0.1", ports[i]))
        assert link.wait_for(lambda: len(link.vehicles) == n, 3.0)
        first_served = []
        for rnd in range(3):
            for k in range(per):
                for i in range(n):
                    senders[i].sendto(pk(i, mavs[i].local_position_ned_encode(1000 * rnd + k, float(k), 0, 0, 0, 0, 0)),
                                      ("127.0.0.1", ports[i]))
            time.sleep(0.05)
            before = {key: t.rx_packets for key, t in link.vehicles.items()}
            t0 = time.perf_counter()
            link.drain(budget_s=0.0005)
            took = time.perf_counter() - t0
            served = [key for key, t in link.vehicles.items() if t.rx_packets > before[key]]
            assert 0 < len(served) < n, "a 0.5 ms budget should cut a 1,200-packet drain short"
            assert took < 0.05
            first_served.append(frozenset(served))
            if rnd % 2:
                link.drain()  # no budget: everything left
            else:
                link.pump(1e-4)  # a wait reads everything ready, also past its (tiny) deadline
            for key, t in link.vehicles.items():
                assert t.rx_packets == 1 + per * (rnd + 1), (key, t.rx_packets)
                assert t.rx_lost == 0
                assert t.pos_ned[0] == float(per - 1)  # the newest sample won
        assert link.drain_cut >= 3
        assert len(set(first_served)) > 1  # the rotation: not the same vehicles served first each time
    finally:
        link.close()
        for s_ in senders:
            s_.close()


def test_packed_setpoints_are_pymavlink_bytes():
    from fleetctl.link.mavlink import pack_sptln

    a = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    b = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    rng = np.random.default_rng(1)
    for k in range(300):
        row = rng.normal(size=10).tolist()
        if k % 3 == 0:
            row[6:] = [0.0] * 4   # trailing zeros: MAVLink 2 truncation
        mask = int(rng.integers(0, 4096))
        ref = a.set_position_target_local_ned_encode(k * 7, 1 + k % 250, 1, 1, mask, *row, 0.0).pack(a)
        a.seq = (a.seq + 1) % 256
        assert pack_sptln(b, k * 7, row, mask, 1 + k % 250, 1) == ref



def test_fleet_packed_setpoints_are_pymavlink_bytes():
    """pack_sptln_many (the fleet at once) = pymavlink's packets, sequence numbers included,
    also when several vehicles share one sender (consecutive sequence numbers)."""
    from fleetctl.link.mavlink import pack_sptln_many

    rng = np.random.default_rng(2)
    for trial in range(10):
        n = int(rng.integers(1, 40))
        shared = trial % 2 == 1
        ref_m = [mavlink.MAVLink(None, srcSystem=245, srcComponent=190) for _ in range(1 if shared else n)]
        our_m = [mavlink.MAVLink(None, srcSystem=245, srcComponent=190) for _ in range(1 if shared else n)]
        for q, (a, b) in enumerate(zip(ref_m, our_m)):
            a.seq = b.seq = (q * 37 + trial * 11) % 256
        vals = rng.normal(size=(n, 10)) * 20.0
        vals[::3, 6:] = 0.0
        masks = rng.integers(0, 4096, n)
        tsys = rng.integers(1, 255, n)
        ref = []
        for i in range(n):
            a = ref_m[0 if shared else i]
            ref.append(a.set_position_target_local_ned_encode(trial, int(tsys[i]), 1, 1, int(masks[i]),
                                                              *vals[i].tolist(), 0.0).pack(a))
            a.seq = (a.seq + 1) % 256
        got = pack_sptln_many([our_m[0 if shared else i] for i in range(n)], trial, vals, masks, tsys, [1] * n)
        assert got == ref
        assert [m.seq for m in our_m] == [m.seq for m in ref_m]

def test_serial_link_over_a_pty():
    """A vehicle on a serial port (pseudo-terminal pair): same link, stream parsing."""
    import os
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    dev = os.ttyname(slave)
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    stop = threading.Event()
    got = []

    def vehicle():
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        nxt = 0.0
        while not stop.is_set():
            if time.monotonic() >= nxt:
                nxt = time.monotonic() + 0.1
                for m in (mav.heartbeat_encode(2, 12, 1, 0, 3), mav.local_position_ned_encode(5, 1, 2, -3, 0, 0, 0)):
                    os.write(master, m.pack(mav))
                    mav.seq = (mav.seq + 1) % 256
            import select as _s

            r, _, _ = _s.select([master], [], [], 0.02)
            if r:
                for m in parser.parse_buffer(os.read(master, 4096)) or []:
                    got.append(m.get_type())
                    if m.get_type() == "COMMAND_LONG":
                        os.write(master, mav.command_ack_encode(m.command, 0).pack(mav))
                        mav.seq = (mav.seq + 1) % 256

    th = threading.Thread(target=vehicle, daemon=True)
    th.start()
    try:
        with MavlinkFleetLink([f"serial://{dev}:57600"]) as link:
            keys = link.discover(1, timeout=10)
            assert keys == [(0, 3)]
            assert link.wait_for(lambda: link.vehicles[keys[0]].position_valid, 5)
            assert np.allclose(link.vehicles[keys[0]].pos_ned, (1, 2, -3))
            assert link.command(keys, CMD_ARM, (1,)) == {keys[0]: 0}
        assert "HEARTBEAT" in got and "COMMAND_LONG" in got
    finally:
        stop.set()
        th.join(2)
        os.close(master)
        os.close(slave)


def _protocol_members(proto) -> set[str]:
    import typing

    names = {n for n in vars(proto) if not n.startswith("_") and callable(getattr(proto, n))}
    return names | set(typing.get_type_hints(proto))


def test_mavlink_fleet_link_satisfies_the_fleet_link_protocol():
    """FleetLink (fleetctl.link.base) is the contract of MavlinkFleetLink: every member, with
    signatures the implementation accepts (same parameter names and kinds; extras defaulted)."""
    import inspect

    from fleetctl.link.base import FleetLink

    link = MavlinkFleetLink(["udpin://127.0.0.1:14999"])  # the constructor opens nothing
    assert isinstance(link, FleetLink)
    for name in _protocol_members(FleetLink):
        assert hasattr(link, name), name
        want = getattr(FleetLink, name, None)
        if not callable(want):
            continue
        got = inspect.signature(getattr(MavlinkFleetLink, name)).parameters
        for pname, p in inspect.signature(want).parameters.items():
            assert pname in got and got[pname].kind == p.kind, (name, pname)
            assert (p.default is inspect.Parameter.empty) == (got[pname].default is inspect.Parameter.empty), (name, pname)
        extra = [q for q in got.values() if q.name not in inspect.signature(want).parameters]
        assert all(q.default is not inspect.Parameter.empty for q in extra), (name, extra)


def test_the_runtime_uses_only_fleet_link_members():
    """Every ``link.X`` the flight runtime touches (any module of fleetctl.runtime) is a member
    of FleetLink."""
    import re
    from pathlib import Path

    import fleetctl.runtime as runtime
    from fleetctl.link.base import FleetLink

    src = "\n".join(f.read_text(encoding="utf-8") for f in sorted(Path(runtime.__file__).parent.glob("*.py")))
    used = set(re.findall(r"(?<!fleetctl\.)\blink\.([A-Za-z_]\w*)", src))
    assert {"pump", "command", "vehicles", "streamer", "send_setpoints"} <= used  # the scan sees them
    assert used <= _protocol_members(FleetLink), used - _protocol_members(FleetLink)


@pytest.mark.parametrize("fast", [True, False])
def test_ground_truth_from_hil_state_quaternion(udp_ports, fast):
    """PX4 SITL streams its simulator's truth as HIL_STATE_QUATERNION (degE7, mm, cm/s): both
    receive paths give the same Telemetry.truth_*, a CRC-corrupted copy is dropped, a message
    before the simulator has a position (lat = lon = 0) leaves it unset."""
    (port,) = udp_ports(1)
    link = MavlinkFleetLink([f"udpin://127.0.0.1:{port}"], fast=fast).open()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)

    def pk(msg):
        b = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return b

    def hsq(lat, lon, alt, vx, vy, vz):
        return pk(mav.hil_state_quaternion_encode(123, [1, 0, 0, 0], 0, 0, 0, lat, lon, alt, vx, vy, vz,
                                                  0, 0, 0, 0, 0))

    try:
        s.sendto(pk(mav.heartbeat_encode(2, 12, 1, 0, 3)), ("127.0.0.1", port))
        link.pump(0.2)
        t = link.vehicles[(0, 3)]
        s.sendto(hsq(0, 0, 0, 0, 0, 0), ("127.0.0.1", port))
        link.pump(0.2)
        assert t.truth_geo is None and t.truth_t == -np.inf
        bad = bytearray(hsq(473977432, 85455942, 489000, 1, 2, 3))
        bad[-2] ^= 0xFF
        good = hsq(473977432, 85455942, 494321, 123, -45, -6)
        s.sendto(bytes(bad) + good, ("127.0.0.1", port))
        link.pump(0.2)
        assert t.truth_geo == pytest.approx((47.3977432, 8.5455942, 494.321), abs=1e-9)
        assert t.truth_vel_ned == pytest.approx((1.23, -0.45, -0.06))
        assert np.isfinite(t.truth_t)
    finally:
        link.close()
        s.close()


def test_truth_is_requested_only_when_asked():
    from fleetctl.link.mavlink import MSG_HIL_STATE_QUATERNION, default_stream_rates

    assert MSG_HIL_STATE_QUATERNION == 115
    assert MSG_HIL_STATE_QUATERNION not in default_stream_rates(20.0)
    assert default_stream_rates(20.0, truth_hz=20.0)[MSG_HIL_STATE_QUATERNION] == 20.0
