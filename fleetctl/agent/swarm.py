"""The swarm broadcast: what an agent tells its neighbours, in standard MAVLink, over its radio.

Each agent broadcasts, with its vehicle's own system id:

* UTM_GLOBAL_POSITION (#340): ``time`` = the state's time [µs since the Unix epoch, UTC] (the
  receivers' age of the state), ``lat``/``lon`` [1e-7 deg] and ``alt`` [mm AMSL] of the
  position in the mission frame placed at the mission's geodetic reference, ``vx``/``vy``/
  ``vz`` [cm/s, NED], ``uas_id`` = ASCII ``"fleetctl:K"`` (K the 1-based mission agent; the
  receivers' key, so agent numbers need not equal system ids), ``flags`` = time, position,
  altitude, horizontal and vertical velocity valid.
* DEBUG_VECT (#250) named ``"SWARM_ACC"`` (an extension in a standard message): ``time_usec``
  as above, ``x, y, z`` the acceleration the agent commanded [m/s², NED], which the
  accelerating-leader laws (3.24)-(3.26), (3.47)-(3.49) share (Assumption 3.1); sent only when
  the mission's law needs it.

A stop broadcast is COMMAND_LONG MAV_CMD_NAV_LAND (#21) addressed to every system (target 0)
or to the agent's own: the agent ends its flight and lands. ``param3`` (empty for the command)
= 1 marks a stop because the mission's goal was reached (an extension, as for the start). A start broadcast (for agents
started with ``--start-at radio``) is COMMAND_INT MAV_CMD_MISSION_START (#300) to every system
with the agreed start time in ``x`` (whole seconds since the epoch) and ``y`` (microseconds):
an extension of the command's use (its params 1-2, first and last item, are 0). The radio's own RADIO_STATUS (#109)
tells the agent its radio is alive.

:class:`SwarmLink` is the socket: ``udp://HOST:PORT`` is the agent's radio modem (the agent
sends to it from a local port and receives on the same one). Frames: the mission frame (ENU)
in the agent, NED only through :mod:`fleetctl.link.frames`.
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass
from urllib.parse import urlparse

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fleetctl.errors import UsageError
from fleetctl.link import frames

MSG_UTM = 340
MSG_DEBUG_VECT = 250
MSG_RADIO_STATUS = 109
MSG_COMMAND_LONG = 76
MAV_CMD_NAV_LAND = 21
MAV_CMD_MISSION_START = 300
MSG_COMMAND_INT = 75
ACC_NAME = "SWARM_ACC"
UTM_FLAGS = 1 | 4 | 8 | 32 | 64  # TIME_VALID | POSITION | ALTITUDE | HORIZONTAL_VELO | VERTICAL_VELO
COMP_ONBOARD = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
STOP_GOAL = 1.0    # the stop broadcast's param3 when the mission's goal ended the flight
RCVBUF_BYTES = 4 << 20
_UTM = mavlink.MAVLink_utm_global_position_message.unpacker  # its wire layout (struct), 70 bytes


def parse_swarm_url(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` -> (host, port); UsageError naming the URL otherwise."""
    u = urlparse(url)
    if u.scheme not in ("udp", "udpout") or not u.hostname or u.port is None:
        raise UsageError(f"--swarm {url}: expected udp://HOST:PORT (the vehicle's swarm radio)")
    return u.hostname, int(u.port)


def agent_id(agent: int) -> bytes:
    """UTM uas_id (18 bytes) of 1-based mission agent ``agent``."""
    return f"fleetctl:{int(agent)}".encode().ljust(18, b"\0")


def parse_agent_id(uas_id) -> int | None:
    try:
        s = bytes(uas_id).rstrip(b"\0").decode()
    except (UnicodeDecodeError, TypeError, ValueError):
        return None
    if not s.startswith("fleetctl:"):
        return None
    try:
        return int(s.split(":", 1)[1])
    except ValueError:
        return None


@dataclass(frozen=True)
class Heard:
    """One neighbour state heard: 1-based agent, system id, stamp [s since epoch], p, v (3,)
    [m, m/s; mission ENU], a (3,) [m/s²] or None (no SWARM_ACC yet)."""

    agent: int
    sysid: int
    stamp: float
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray | None = None


class SwarmLink:
    """The agent's radio socket. ``ref`` (GeoPoint) is the mission frame's geodetic origin.
    ``clock()`` [s] times what arrives (:attr:`radio_t`, :attr:`rx_t`, :attr:`stop_t`): the
    link's health is elapsed time, on a monotonic clock by default, never the wall clock (a step
    of the system clock would read as a silent radio); the broadcasts' stamps and the start time
    are wall time, the clock the agents share. Constructors open nothing: :meth:`open`."""

    def __init__(self, url: str, *, agent: int, sysid: int, ref, tlog=None, send_acc: bool = False,
                 clock=time.monotonic):
        self.host, self.port = parse_swarm_url(url)
        self.url = url
        self.agent = int(agent)
        self.sysid = int(sysid)
        self.ref = ref
        self.tlog = tlog
        self.send_acc = send_acc
        self.sock = None
        self.mav = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=COMP_ONBOARD)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.clock = clock
        self.radio_t = None   # clock() of the last RADIO_STATUS
        self.rx_t = None      # clock() of the last datagram from the radio
        self.stop_t = None    # clock() when a stop broadcast arrived
        self.stop_goal = False  # that stop said the mission's goal was reached (param3 = 1)
        self.start_at = None  # start time [s since epoch] from a start broadcast
        self.tx = 0
        self.rx = 0
        self.acc_of: dict = {}   # sysid -> (stamp, a (3,))

    def open(self) -> "SwarmLink":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1" if self.host in ("127.0.0.1", "localhost") else "0.0.0.0", 0))
        s.setblocking(False)
        try:  # room for a few seconds of a large fleet's broadcasts between two polls
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        except OSError:
            pass
        self.sock = s
        return self

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def _out(self, msg) -> None:
        buf = msg.pack(self.mav)
        try:
            self.sock.sendto(buf, (self.host, self.port))
            self.tx += 1
        except OSError:
            return
        if self.tlog is not None:
            self.tlog.write(buf)

    def broadcast(self, stamp: float, p3, v3, a3=None) -> None:
        """Own state at ``stamp`` [s since epoch]: p3, v3 (3,) mission ENU [m, m/s], a3 (3,) [m/s²]."""
        lat, lon, alt = frames.mission_to_geo(self.ref, np.asarray(p3, float)[None, :])
        vn = frames.enu_to_ned(np.asarray(v3, float))
        us = int(round(stamp * 1e6))
        cm = [int(np.clip(round(x * 100.0), -32767, 32767)) for x in vn]
        self._out(self.mav.utm_global_position_encode(
            us, agent_id(self.agent), int(round(float(lat[0]) * 1e7)), int(round(float(lon[0]) * 1e7)),
            int(round(float(alt[0]) * 1000.0)), int(round(float(p3[2]) * 1000.0)), cm[0], cm[1], cm[2],
            0, 0, 0, 0, 0, 0, 0, 3, UTM_FLAGS))
        if self.send_acc and a3 is not None:
            an = frames.enu_to_ned(np.asarray(a3, float))
            self._out(self.mav.debug_vect_encode(ACC_NAME.encode(), us, float(an[0]), float(an[1]), float(an[2])))

    def poll(self) -> list:
        """Every datagram waiting -> list of :class:`Heard` (other agents' states, in arrival
        order); RADIO_STATUS and the start / stop broadcasts update :attr:`radio_t`,
        :attr:`start_at`, :attr:`stop_t`.

        Speed (a 50-agent fleet at 10 Hz is 490 states a second per agent): a datagram that is
        one MAVLink 2 UTM_GLOBAL_POSITION is unpacked with its struct directly (UDP carries its
        own checksum; the MAVLink CRC is not re-checked on this path), everything else through
        pymavlink; the geodetic conversion runs once per poll for all states."""
        if self.sock is None:
            return []
        rows = []  # (agent, sysid, stamp, lat, lon, alt, vn, ve, vd)
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            now = self.clock()
            self.rx_t = now
            if len(data) >= 12 and data[0] == 0xFD and data[7] | (data[8] << 8) | (data[9] << 16) == MSG_UTM \
                    and len(data) == 12 + data[1] + (13 if data[2] & 1 else 0):
                if self.tlog is not None:
                    self.tlog.write(data)
                pl = data[10:10 + data[1]]
                f = _UTM.unpack(pl + bytes(_UTM.size - len(pl)))
                k = parse_agent_id(bytes(f[15:33]))
                if k is None or k == self.agent:
                    continue
                rows.append((k, data[5], f[0] / 1e6, f[1] / 1e7, f[2] / 1e7, f[3] / 1000.0,
                             f[8] / 100.0, f[9] / 100.0, f[10] / 100.0))
                continue
            try:
                msgs = self.parser.parse_buffer(data) or []
            except Exception:
                continue
            for m in msgs:
                if self.tlog is not None:
                    self.tlog.write(bytes(m.get_msgbuf()))
                mid = m.get_msgId()
                sid = m.get_srcSystem()
                if mid == MSG_RADIO_STATUS:
                    self.radio_t = now
                elif mid == MSG_UTM:
                    k = parse_agent_id(m.uas_id)
                    if k is None or k == self.agent:
                        continue
                    rows.append((k, sid, m.time / 1e6, m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0,
                                 m.vx / 100.0, m.vy / 100.0, m.vz / 100.0))
                elif mid == MSG_DEBUG_VECT:
                    name = m.name.decode(errors="replace") if isinstance(m.name, bytes) else str(m.name)
                    if name.rstrip("\0") == ACC_NAME and sid != self.sysid:
                        self.acc_of[sid] = (m.time_usec / 1e6, frames.ned_to_enu(np.array([m.x, m.y, m.z], float)))
                elif mid == MSG_COMMAND_INT:
                    if m.command == MAV_CMD_MISSION_START and m.target_system in (0, self.sysid):
                        self.start_at = float(m.x) + float(m.y) / 1e6
                elif mid == MSG_COMMAND_LONG:
                    if m.command == MAV_CMD_NAV_LAND and m.target_system in (0, self.sysid):
                        if self.stop_t is None:
                            self.stop_goal = m.param3 == STOP_GOAL
                        self.stop_t = now
        if not rows:
            return []
        a = np.array([r[2:] for r in rows], float)
        p = np.atleast_2d(frames.geo_to_mission(self.ref, a[:, 1], a[:, 2], a[:, 3]))
        v = frames.ned_to_enu(a[:, 4:7])
        out = []
        for r, pi, vi in zip(rows, p, v):
            acc = self.acc_of.get(r[1])
            out.append(Heard(r[0], r[1], r[2], pi, vi, None if acc is None else acc[1]))
        self.rx += len(out)
        return out


def stop_message(mav, goal: bool = False) -> bytes:
    """The stop broadcast (COMMAND_LONG MAV_CMD_NAV_LAND to every system) packed with ``mav``;
    ``goal``: param3 = :data:`STOP_GOAL` (the mission's goal was reached)."""
    return mav.command_long_encode(0, 0, MAV_CMD_NAV_LAND, 0, 0, 0, STOP_GOAL if goal else 0.0, float("nan"),
                                   float("nan"), float("nan"), float("nan")).pack(mav)


def start_message(mav, start_at: float) -> bytes:
    """The start broadcast (COMMAND_INT MAV_CMD_MISSION_START, start time in x, y) packed with ``mav``."""
    sec = int(start_at)
    return mav.command_int_encode(0, 0, 0, MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, sec,
                                  int(round((start_at - sec) * 1e6)), 0.0).pack(mav)


def heartbeat_message(mav) -> bytes:
    """A ground station's HEARTBEAT (the monitor's, so the radio knows where it listens)."""
    return mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, ACTIVE
