"""Ground-station mirrors (``fleetctl run --mirror``): URL parsing, the command policy, and the
fleet link mirroring small PX4-like peers to a pymavlink ground station over real UDP.

The peers are test_link_mavlink's ``Peer`` (PX4's onboard link behaviour); the station is a
plain UDP socket whose datagrams are parsed with pymavlink, so what is checked is what a
ground station receives.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from conftest import free_udp_ports
from fleetctl.errors import LinkError
from fleetctl.link.base import VehicleKey
from fleetctl.link.mavlink import MavlinkFleetLink
from fleetctl.link.mirror import MTU, Mirror, MirrorSet, classify, parse_mirror, target_of
from fleetctl.logs.tlog import TlogWriter
from test_link_mavlink import Peer


class RecordingPeer(Peer):
    """A Peer that also records (type, source system) of everything it receives, and answers
    COMMAND_LONG to the command's sender (target_system), as PX4 does."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.received = []

    def handle(self, m):
        self.received.append((m.get_type(), m.get_srcSystem()))
        if m.get_type() == "COMMAND_LONG" and m.get_srcSystem() != 245:
            self.commands.append((m.command, m.confirmation, m.param1, m.param2, m.param3))
            if m.command == 400:
                self.armed = m.param1 == 1
            self.send(self.mav.command_ack_encode(m.command, 0, 0, 0, m.get_srcSystem(), m.get_srcComponent()))
            return
        super().handle(m)


class Station:
    """A ground station on 127.0.0.1: binds a port (the mirror sends there: udpout) or sends
    to one (udpin mirrors), parses every datagram with pymavlink, keeps packets and datagram
    sizes."""

    def __init__(self, port: int | None = None, sysid: int = 255):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port or 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.mav.robust_parsing = True
        self.msgs = []
        self.sizes = []
        self.peer = None

    def poll(self):
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            self.peer = addr
            self.sizes.append(len(data))
            self.msgs.extend(m for m in (self.mav.parse_buffer(data) or []) if m.get_msgId() >= 0)

    def send(self, msg, to=None):
        self.sock.sendto(msg.pack(self.mav), to or self.peer)
        self.mav.seq = (self.mav.seq + 1) % 256

    def close(self):
        self.sock.close()


@pytest.fixture
def made():
    things = []
    yield things
    for t in things:
        t.stop() if hasattr(t, "stop") else t.close()


def peers_on(made, n, cls=RecordingPeer, sysids=None):
    ports = free_udp_ports(n)
    ps = [cls((sysids or list(range(1, n + 1)))[i], ports[i]) for i in range(n)]
    for p in ps:
        p.start()
        made.append(p)
    return ps, [f"udpin://127.0.0.1:{p}" for p in ports]


def pump_until(link, cond, timeout, station=()):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        link.pump(0.02)
        for s in station:
            s.poll()
        if cond():
            return True
    return cond()


# ---------------------------------------------------------------------- parsing and policy
def test_parse_mirror_forms_and_errors():
    s = parse_mirror("udpout://127.0.0.1:14550")
    assert (s.link.kind, s.link.port, s.links) == ("udpout", 14550, None)
    assert parse_mirror("udpin://0.0.0.0:14560").link.kind == "udpin"
    assert parse_mirror("udpout://127.0.0.1:14551?links=0,2-4").links == frozenset({0, 2, 3, 4})
    for bad, what in (("udpout://127.0.0.1", "--mirror"), ("http://x:1", "--mirror"), ("px4-sitl:3", "ground-station"),
                      ("udpout://127.0.0.1:1?links=a", "link range"), ("udpout://127.0.0.1:1?foo=1", "?links="),
                      ("udpout://127.0.0.1:1?links=3-1", "empty")):
        with pytest.raises(LinkError) as e:
            parse_mirror(bad)
        assert what in str(e.value) and "\n" not in str(e.value) and "--connect" not in str(e.value), str(e.value)


def _msg(encode, *args, src=255):
    mav = mavlink.MAVLink(None, srcSystem=src, srcComponent=190)
    m = getattr(mav, encode)(*args)
    m.pack(mav)
    return mav.parse_char(m.get_msgbuf())


def test_command_policy_drops_what_commands_and_forwards_what_reads():
    cases = [
        (("heartbeat_encode", 6, 8, 0, 0, 4), "ignore"),
        (("param_request_read_encode", 1, 1, b"COM_OF_LOSS_T", -1), "forward"),
        (("param_request_list_encode", 1, 1), "forward"),
        (("mission_request_list_encode", 1, 1), "forward"),
        (("command_long_encode", 1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0), "forward"),   # REQUEST_MESSAGE
        (("command_long_encode", 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), "drop"),       # ARM
        (("command_long_encode", 1, 1, 176, 0, 1, 4, 6, 0, 0, 0, 0), "drop"),       # DO_SET_MODE (land)
        (("command_long_encode", 1, 1, 511, 0, 32, 1e6, 0, 0, 0, 0, 0), "drop"),    # SET_MESSAGE_INTERVAL
        (("command_int_encode", 1, 1, 0, 192, 0, 0, 0, 0, 0, 0, 0, 0, 0), "drop"),  # DO_REPOSITION
        (("set_mode_encode", 1, 1, 6 << 16), "drop"),
        (("param_set_encode", 1, 1, b"COM_OF_LOSS_T", 5.0, 9), "drop"),
        (("mission_count_encode", 1, 1, 3), "drop"),
        (("mission_clear_all_encode", 1, 1), "drop"),
        (("request_data_stream_encode", 1, 1, 0, 4, 1), "drop"),
        (("manual_control_encode", 1, 0, 0, 500, 0, 0), "drop"),
        (("rc_channels_override_encode", 1, 1, *([1500] * 8)), "drop"),
        (("set_position_target_local_ned_encode", 0, 1, 1, 1, 3527, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0), "drop"),
        (("command_long_encode", 1, 1, 410, 0, 0, 0, 0, 0, 0, 0, 0), "forward"),   # GET_HOME_POSITION
        (("file_transfer_protocol_encode", 0, 1, 1, [0, 0, 0, 4] + [0] * 247), "forward"),  # OpenFileRO
        (("file_transfer_protocol_encode", 0, 1, 1, [0, 0, 0, 15] + [0] * 247), "forward"),  # BurstReadFile
        (("file_transfer_protocol_encode", 0, 1, 1, [0, 0, 0, 7] + [0] * 247), "drop"),  # WriteFile
        (("file_transfer_protocol_encode", 0, 1, 1, [0, 0, 0, 8] + [0] * 247), "drop"),  # RemoveFile
    ]
    for (enc, *args), want in cases:
        m = _msg(enc, *args)
        what, name = classify(m, allow_commands=False, vehicle_sysids={1: [], 2: []})
        assert what == want, (enc, what, name)
        if enc == "command_long_encode":
            assert name.startswith("COMMAND_LONG:MAV_CMD_")
        if enc == "file_transfer_protocol_encode" and want == "drop":
            assert name.startswith("FILE_TRANSFER_PROTOCOL:opcode ")
    arm = _msg("command_long_encode", 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert classify(arm, True, {1: []}) == ("forward", "COMMAND_LONG:MAV_CMD_COMPONENT_ARM_DISARM")
    # a station that sends a vehicle's own packets back (loop) is an echo, even with commands on
    echo = _msg("command_long_encode", 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0, src=1)
    assert classify(echo, True, {1: []})[0] == "ignore"
    assert target_of(_msg("param_request_list_encode", 3, 1)) == 3
    assert target_of(_msg("manual_control_encode", 2, 0, 0, 500, 0, 0)) == 2
    assert target_of(_msg("heartbeat_encode", 6, 8, 0, 0, 4)) == 0


def test_mirror_set_routes_by_target_and_refuses_ambiguous_ids():
    ms = MirrorSet([Mirror(parse_mirror("udpout://127.0.0.1:9")), Mirror(parse_mirror("udpout://127.0.0.1:9?links=1"))])
    ms.by_link = {0: [ms.mirrors[0]], 1: list(ms.mirrors)}
    for k in (VehicleKey(0, 1), VehicleKey(0, 2), VehicleKey(1, 1)):
        ms.on_vehicle(k)
    assert len(ms.warnings) == 1 and "system id 1 is on links 0 and 1" in ms.warnings[0]
    sent = []
    send = lambda k, raw: sent.append(k)  # noqa: E731
    everyone = ms.mirrors[0]
    ms.handle(everyone, [_msg("param_request_list_encode", 2, 1)], send)
    assert sent == [VehicleKey(0, 2)]
    ms.handle(everyone, [_msg("param_request_list_encode", 1, 1)], send)   # two vehicles with id 1
    assert sent == [VehicleKey(0, 2)] and everyone.stats.ambiguous == 1
    ms.handle(everyone, [_msg("param_request_list_encode", 0, 1)], send)   # broadcast: all three
    assert sorted(sent[1:]) == [VehicleKey(0, 1), VehicleKey(0, 2), VehicleKey(1, 1)]
    ms.handle(ms.mirrors[1], [_msg("param_request_list_encode", 1, 1)], send)  # network 1: its own vehicle 1
    assert sent[-1] == VehicleKey(1, 1)
    ms.handle(everyone, [_msg("param_request_list_encode", 9, 1)], send)
    assert everyone.stats.no_vehicle == 1
    ms.handle(everyone, [_msg("command_long_encode", 2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)] * 2, send)
    assert everyone.summary()["dropped"] == {"COMMAND_LONG:MAV_CMD_COMPONENT_ARM_DISARM": 2}
    assert ms.dropped_total() == 2


def test_ack_to_another_system_is_not_ours():
    link = MavlinkFleetLink(["udpin://127.0.0.1:9"])
    tel = type("T", (), {"acks": {}})()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for tgt, ours in ((0, True), (245, True), (255, False)):
        tel.acks = {}
        m = mav.command_ack_encode(400, 0, 0, 0, tgt, 0)
        link._on_ack(tel, m, 0.0)
        assert (400 in tel.acks) == ours, tgt


# ---------------------------------------------------------------------- the link, over UDP
def test_every_packet_both_ways_reaches_the_station_unchanged(made, tmp_path):
    ps, urls = peers_on(made, 3)
    st = Station()
    made.append(st)
    tlog = TlogWriter(tmp_path / "t.tlog").open()
    link = MavlinkFleetLink(urls, tlog=tlog, mirrors=[Mirror(parse_mirror(f"udpout://127.0.0.1:{st.port}"))]).open()
    try:
        keys = link.discover(3, timeout=10)
        assert pump_until(link, lambda: all(link.vehicles[k].position_valid for k in keys), 5)
        link.command(keys, 400, (1,))
        for _ in range(10):
            link.send_setpoints(keys, vel=np.ones((3, 3)))
            link.pump(0.05)
        link.pump(0.3)
        st.poll()
    finally:
        link.close()
        tlog.close()
    from pymavlink import mavutil

    logged = []
    m = mavutil.mavlink_connection(str(tmp_path / "t.tlog"))
    while (msg := m.recv_match()) is not None:
        logged.append(bytes(msg.get_msgbuf()))
    got = [bytes(x.get_msgbuf()) for x in st.msgs]
    assert len(got) > 100
    assert got == logged  # the same packets, byte for byte, in the same order as the tlog
    by = {(x.get_srcSystem(), x.get_type()) for x in st.msgs}
    for s in (1, 2, 3):
        assert (s, "HEARTBEAT") in by and (s, "LOCAL_POSITION_NED") in by and (s, "COMMAND_ACK") in by
    assert (245, "SET_POSITION_TARGET_LOCAL_NED") in by and (245, "COMMAND_LONG") in by
    assert max(st.sizes) <= MTU and len(st.sizes) < len(got)  # batched into datagrams


def test_station_commands_are_dropped_and_reads_forwarded(made):
    ps, urls = peers_on(made, 2)
    st = Station()
    made.append(st)
    link = MavlinkFleetLink(urls, mirrors=[Mirror(parse_mirror(f"udpout://127.0.0.1:{st.port}"))]).open()
    try:
        keys = link.discover(2, timeout=10)
        assert pump_until(link, lambda: st.peer is not None, 5, [st])
        st.send(st.mav.heartbeat_encode(6, 8, 0, 0, 4))
        st.send(st.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))            # ARM: dropped
        st.send(st.mav.set_mode_encode(2, 1, 6 << 16))                                     # dropped
        st.send(st.mav.param_request_read_encode(2, 1, b"COM_OF_LOSS_T", -1))              # forwarded to 2
        st.send(st.mav.command_long_encode(0, 0, 512, 0, 148, 0, 0, 0, 0, 0, 0))           # read: both
        assert pump_until(link, lambda: ("PARAM_REQUEST_READ", 255) in ps[1].received
                          and all(("COMMAND_LONG", 255) in p.received for p in ps), 5, [st])
        link.pump(0.3)
        s = link.mirrors.summary()[0]
    finally:
        link.close()
    assert not any(p.armed for p in ps)
    assert ("PARAM_REQUEST_READ", 255) not in ps[0].received
    assert not any(t in ("SET_MODE", "HEARTBEAT") and src == 255 for p in ps for t, src in p.received)
    assert s["dropped"] == {"COMMAND_LONG:MAV_CMD_COMPONENT_ARM_DISARM": 1, "SET_MODE": 1}
    assert s["forwarded"] == {"PARAM_REQUEST_READ": 1, "COMMAND_LONG:MAV_CMD_REQUEST_MESSAGE": 1}
    assert s["ignored"] == 1 and s["stations"] == ["255/190"]
    # the vehicles' answers to the station come back through the mirror; fleetctl did not take
    # the station's ACK as the answer to a command of its own
    assert any(m.get_type() == "COMMAND_ACK" and m.target_system == 255 for m in st.msgs)
    assert all(512 not in link.vehicles[k].acks for k in keys)


def test_mirror_commands_lets_the_station_command(made):
    ps, urls = peers_on(made, 1)
    st = Station()
    made.append(st)
    link = MavlinkFleetLink(urls, mirrors=[Mirror(parse_mirror(f"udpout://127.0.0.1:{st.port}"),
                                                  allow_commands=True)]).open()
    try:
        link.discover(1, timeout=10)
        assert pump_until(link, lambda: st.peer is not None, 5, [st])
        st.send(st.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert pump_until(link, lambda: ps[0].armed, 5, [st])
        s = link.mirrors.summary()[0]
    finally:
        link.close()
    assert s["commands"] == "forwarded" and s["forwarded"] == {"COMMAND_LONG:MAV_CMD_COMPONENT_ARM_DISARM": 1}


def test_udpin_mirror_serves_every_station_and_links_select_a_network(made):
    # two networks that both use system id 1, one mirror per network
    ps, urls = peers_on(made, 2, sysids=[1, 1])
    (pa, pb, pin) = free_udp_ports(3)
    sa, sb = Station(pa), Station(pb)
    s1, s2 = Station(), Station()
    made.extend([sa, sb, s1, s2])
    mirrors = [Mirror(parse_mirror(f"udpout://127.0.0.1:{pa}?links=0")),
               Mirror(parse_mirror(f"udpout://127.0.0.1:{pb}?links=1")),
               Mirror(parse_mirror(f"udpin://127.0.0.1:{pin}"))]
    link = MavlinkFleetLink(urls, mirrors=mirrors).open()
    try:
        keys = link.discover(2, timeout=10)
        assert keys == [VehicleKey(0, 1), VehicleKey(1, 1)]
        for s in (s1, s2):  # udpin: the stations speak first
            s.send(s.mav.heartbeat_encode(6, 8, 0, 0, 4), ("127.0.0.1", pin))
        ps[0].pos[:] = (10.0, 0.0, 0.0)
        ps[1].pos[:] = (20.0, 0.0, 0.0)
        pump_until(link, lambda: False, 1.0, [sa, sb, s1, s2])
        warnings = list(link.mirrors.warnings)
    finally:
        link.close()

    def xs(st):
        return {round(m.x) for m in st.msgs if m.get_type() == "LOCAL_POSITION_NED"}

    assert 10 in xs(sa) and 20 not in xs(sa)
    assert 20 in xs(sb) and 10 not in xs(sb)
    assert {10, 20} <= xs(s1) and {10, 20} <= xs(s2)
    assert len(warnings) == 1 and f"udpin://127.0.0.1:{pin}" in warnings[0]


def test_a_mirror_on_a_busy_port_is_one_line(made):
    ps, urls = peers_on(made, 1)
    (port,) = free_udp_ports(1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    made.append(s)
    link = MavlinkFleetLink(urls, mirrors=[Mirror(parse_mirror(f"udpin://127.0.0.1:{port}"))])
    with pytest.raises(LinkError) as e:
        link.open()
    assert str(e.value).startswith(f"--mirror udpin://127.0.0.1:{port}") and "in use" in str(e.value)
    assert link.links == []  # what was opened was closed again
    with pytest.raises(LinkError, match="only 1 links"):
        MavlinkFleetLink(urls, mirrors=[Mirror(parse_mirror("udpout://127.0.0.1:9?links=3"))]).open()
