"""MAVLink implementation of the fleet link (pymavlink), one process for the whole fleet.

- Every ``--connect`` link is a :class:`~fleetctl.link.transport.Transport` with its own
  pymavlink parser/packer (sequence numbers, optional MAVLink 2 signing); a vehicle is
  ``VehicleKey(link, sysid)``. On UDP-in links each vehicle is answered at its own address.
- Single-threaded and non-blocking: :meth:`MavlinkFleetLink.pump` waits on all sockets with
  one ``selectors`` poller (epoll: registered once, so a 250-link fleet costs nothing per
  wait) up to a timeout, parses what arrived, updates :class:`~fleetctl.link.base.Telemetry`
  in place, sends the ground-station HEARTBEAT at 1 Hz to every link (in :data:`HB_SLOTS`
  slices a second apart, so a large fleet's heartbeats never land in one tick) and calls the registered ``streamer``
  (the setpoint stream) whenever it is due. Blocking helpers (:meth:`command`,
  :meth:`set_mode`, :meth:`wait_for`) are built on ``pump`` so the setpoint stream and the
  heartbeats never stop while waiting for a vehicle.
- Commands: COMMAND_LONG sent to all addressed vehicles at once, re-sent (``timeout`` apart,
  like MAVSDK) to those that have not answered; COMMAND_ACK results collected per vehicle;
  IN_PROGRESS keeps waiting. By default the number of re-sends follows the link: MAVSDK's 3 on
  a clean link, more on a lossy one (:func:`command_attempts`), so that a command and its ACK
  get through with the same confidence at 20 % loss as at none.
- Stream rates: :meth:`request_streams` sends SET_MESSAGE_INTERVAL for what the loop needs and
  turns the rest down (PX4 sends ~350 msg/s per vehicle on the onboard link; parsing that for
  100 vehicles in Python would not fit in a 20 Hz loop).
- Every packet in and out is written to the tlog if one is given, and handed unchanged to the
  ground-station mirrors if any (:mod:`fleetctl.link.mirror`; what they send back is filtered
  by its command policy and forwarded raw to the vehicles it addresses).

Setpoints are SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (each vehicle's own local
frame, NED, m, m/s, m/s²; acceleration gravity-compensated as PX4 expects).

Why this module is longer than the project's ~400-line guide: :class:`MavlinkFleetLink` is one
stateful object (the sockets, the per-vehicle telemetry table, pending commands and their ACKs,
stream requests, signing) whose methods all share that state; the parts that need none of it
(stream rates, command attempts, packing SET_POSITION_TARGET_LOCAL_NED, the ground-truth decode)
are module functions already.
"""

from __future__ import annotations

import math
import selectors
import time
from typing import Callable, Iterable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fleetctl.errors import CommandRejected, LinkError
from fleetctl.link.base import MODES, Telemetry, VehicleKey
from fleetctl.link.frames import GeoPoint
from fleetctl.link.mirror import Mirror, MirrorSet
from fleetctl.link.transport import MAX_SYSID, LinkSpec, NetworkSpec, make_transport, parse_networks

# MAV_CMD
CMD_ARM = 400
CMD_TAKEOFF = 22
CMD_LAND = 21
CMD_RTL = 20
CMD_SET_MODE = 176
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
ACK_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
             5: "IN_PROGRESS", 6: "CANCELLED", None: "no answer"}

# type_mask ignore bits (MAV_POSITION_TARGET_TYPEMASK)
_IGN_POS = 1 | 2 | 4
_IGN_VEL = 8 | 16 | 32
_IGN_ACC = 64 | 128 | 256
_IGN_YAW = 1024
_IGN_YAW_RATE = 2048

#: the ground truth a simulator streams when asked (PX4 SITL; real vehicles send nothing)
MSG_HIL_STATE_QUATERNION = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION


#: message id -> rate [Hz] the run loop asks for (<=0 disables); see request_streams()
def default_stream_rates(rate_hz: float = 20.0, truth_hz: float = 0.0) -> dict[int, float]:
    """The loop's streams: LOCAL_POSITION_NED at max(30, 1.5·rate_hz), housekeeping at ≤ 1 Hz,
    the rest off; ``truth_hz`` > 0 also asks for HIL_STATE_QUATERNION (a simulator's ground
    truth, for the records only) at that rate."""
    lp = max(30.0, 1.5 * rate_hz)
    rates = {
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lp,
        mavlink.MAVLINK_MSG_ID_ATTITUDE: 1.0,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1.0,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: -1,
        mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: -1,
        mavlink.MAVLINK_MSG_ID_ODOMETRY: -1,
        mavlink.MAVLINK_MSG_ID_ALTITUDE: -1,
        mavlink.MAVLINK_MSG_ID_VFR_HUD: -1,
        mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: -1,
        mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: -1,
        mavlink.MAVLINK_MSG_ID_TIMESYNC: -1,
    }
    if truth_hz > 0:
        rates[MSG_HIL_STATE_QUATERNION] = float(truth_hz)
    return rates


def load_signing_key(path: str) -> bytes:
    """Read a MAVLink 2 signing key file: 64 hex characters (whitespace ignored) or 32 raw bytes."""
    try:
        raw = open(path, "rb").read()
    except OSError as e:
        raise LinkError(f"--signing-key {path}: cannot read: {e.strerror}") from None
    txt = b"".join(raw.split())
    if len(txt) == 64:
        try:
            return bytes.fromhex(txt.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    if len(raw) == 32:
        return raw
    raise LinkError(f"--signing-key {path}: expected 64 hexadecimal characters or 32 raw bytes, got {len(raw)} bytes")


class _Wall:
    def now(self) -> float:
        return time.monotonic()


class _Link:
    """One transport + its pymavlink codec."""

    def __init__(self, index: int, spec: LinkSpec, srcsys: int, srccomp: int, net: int = 0, tlog=None):
        self.index = index
        self.spec = spec
        self.net = net       # index of its network in MavlinkFleetLink.networks
        self.tlog = tlog     # its network's tlog writer or None
        self.transport = make_transport(spec)
        self.mav = mavlink.MAVLink(None, srcSystem=srcsys, srcComponent=srccomp)
        self.mav.robust_parsing = True
        self.stream_mav: dict = {}

    def parser_for(self, addr):
        """Streams share one parser; datagrams from different senders get their own (a parser
        keeps partial-packet state)."""
        if self.transport.stream or addr is None:
            return self.mav
        p = self.stream_mav.get(addr)
        if p is None:
            p = mavlink.MAVLink(None, srcSystem=self.mav.srcSystem, srcComponent=self.mav.srcComponent)
            p.robust_parsing = True
            p.signing = self.mav.signing
            self.stream_mav[addr] = p
        return p


#: heartbeat slices per second (see MavlinkFleetLink._heartbeat_slice)
HB_SLOTS = 10

# A command, or a mode confirmation, may fail on packet loss alone with at most this probability.
COMMAND_MISS = 1e-4


def command_attempts(loss: float, miss: float = COMMAND_MISS, lo: int = 4, hi: int = 12) -> int:
    """Sends of a COMMAND_LONG so that, with independent loss ``loss`` (0..1) on each way, the
    command and its ACK all fail with probability <= ``miss``: n = ceil(log miss / log(1 - (1-loss)^2)),
    within [lo, hi] (lo = 4 is MAVSDK's 1 + 3 retries; 10 at 20 % loss)."""
    q = 1.0 - (1.0 - min(max(loss, 0.0), 0.95)) ** 2
    if q <= 0.0:
        return lo
    return int(min(hi, max(lo, math.ceil(math.log(miss) / math.log(q) - 1e-9))))


def heartbeat_wait(loss: float, miss: float = COMMAND_MISS, period: float = 1.0, lo: float = 3.0,
                   hi: float = 10.0) -> float:
    """Seconds to wait for a HEARTBEAT (every ``period`` s) confirming a mode, so that they are
    all lost with probability <= ``miss`` at inbound loss ``loss``; within [lo, hi] (7 s at 20 %)."""
    if loss <= 0.0:
        return lo
    n = math.ceil(math.log(miss) / math.log(min(loss, 0.95)) - 1e-9)
    return float(min(hi, max(lo, period * (n + 1))))


class MavlinkFleetLink:
    """The fleet's MAVLink connections. Constructor opens nothing; :meth:`open` does.

    Args:
        urls: ``--connect`` values (see :func:`fleetctl.link.transport.parse_networks`: ``URL``
            or ``NET=URL``), or :class:`~fleetctl.link.transport.NetworkSpec` objects.
        clock: object with ``now() -> s``; telemetry times are stamped with it (default: wall).
        source_system, source_component: our MAVLink identity (MAVSDK GCS: 245/190).
        signing_key: 32-byte MAVLink 2 signing key or None; when set, outgoing packets are signed
            and unsigned incoming packets are rejected.
        tlog: a :class:`~fleetctl.logs.tlog.TlogWriter` (opened) or None: every network's
            packets; or a list of writers, one per network (in :attr:`networks` order), so a
            network's log holds only its own system ids.
        on_message: optional callback ``(Telemetry, msg)`` for every parsed message.
        fast: use the fast receive/send paths (default); False = pymavlink for everything
            (the benchmark's baseline; always the case on signed links).
        mirrors: :class:`~fleetctl.link.mirror.Mirror` endpoints (ground stations) that get
            every packet in and out; opened and closed with the link.
    """

    def __init__(self, urls: Iterable[str], *, clock=None, source_system: int = 245,
                 source_component: int = 190, signing_key: bytes | None = None, tlog=None,
                 on_message: Callable | None = None, fast: bool = True, mirrors: Iterable[Mirror] = ()):
        urls = list(urls)
        nets = urls if urls and all(isinstance(u, NetworkSpec) for u in urls) else parse_networks(urls)
        specs: list[LinkSpec] = []
        self.link_net: list[int] = []   # link index -> network index
        for j, net in enumerate(nets):
            specs.extend(net.specs)
            self.link_net.extend([j] * len(net.specs))
        if not specs:
            raise LinkError("no link to open (give --connect or let run start the mock)")
        self.specs = specs
        #: the MAVLink networks (:class:`~fleetctl.link.transport.NetworkSpec`), ``--connect`` order
        self.networks: list[NetworkSpec] = list(nets)
        self.tlogs = list(tlog) if isinstance(tlog, (list, tuple)) else [tlog] * len(nets)
        if len(self.tlogs) != len(nets):
            raise LinkError(f"{len(self.tlogs)} tlog writers for {len(nets)} networks")
        tlog = next((t for t in self.tlogs if t is not None), None)
        self.clock = clock or _Wall()
        self.srcsys = source_system
        self.srccomp = source_component
        self.signing_key = signing_key
        self.tlog = tlog   # the first writer (None: no tlog at all)
        self._tlog_set = list({id(t): t for t in self.tlogs if t is not None}.values())
        self.on_message = on_message
        self.fast = bool(fast)
        self.links: list[_Link] = []
        self.vehicles: dict[VehicleKey, Telemetry] = {}
        self.streamer: Callable[[], None] | None = None
        self.stream_period = 0.05
        self._next_stream = 0.0
        self._next_hb = 0.0
        self._fdmap: dict[int, _Link] = {}
        self._sel: selectors.BaseSelector | None = None
        self._hb_slot = -1                    # -1: the first round goes to every link at once
        self._link_keys: dict[int, list] = {}  # link index -> its vehicles' keys
        self._t0 = time.monotonic()
        self.rx_bytes = 0
        self._rr = 0          # rotation of ready sockets when a deadline or budget cuts a pass short
        self.drain_cut = 0    # passes a deadline or budget cut short (their rest waited in the sockets)
        self.tx_packets = 0
        self.bad_signature = 0
        self.mirrors = MirrorSet(list(mirrors))
        self._mir: MirrorSet | None = None   # the mirrors once open (None: the hot paths skip them)
        self._mirror_fds: dict[int, Mirror] = {}

    # ---------------------------------------------------------------- connections
    def open(self) -> "MavlinkFleetLink":
        try:
            for i, spec in enumerate(self.specs):
                j = self.link_net[i]
                lk = _Link(i, spec, self.srcsys, self.srccomp, j, self.tlogs[j])
                lk.transport.open()
                if self.signing_key is not None:
                    self._setup_signing(lk, i)
                self.links.append(lk)
                self._fdmap[lk.transport.fileno()] = lk
            if self.mirrors:
                self.mirrors.open(len(self.links))
                self._mirror_fds = dict(self.mirrors.by_fd)
                self._mir = self.mirrors
            self._sel = selectors.DefaultSelector()
            for fd, lk in self._fdmap.items():
                self._sel.register(fd, selectors.EVENT_READ, lk)
            for fd, m in self._mirror_fds.items():
                self._sel.register(fd, selectors.EVENT_READ, m)
        except Exception:
            self.close()
            raise
        return self

    def _setup_signing(self, lk: _Link, link_id: int) -> None:
        s = lk.mav.signing
        s.secret_key = self.signing_key
        s.sign_outgoing = True
        s.link_id = link_id & 0xFF
        s.timestamp = int((max(time.time(), 1420070400) - 1420070400) * 100000)
        s.allow_unsigned_callback = lambda mav, msgid: msgid == mavlink.MAVLINK_MSG_ID_RADIO_STATUS

    def close(self) -> None:
        if self._mir is not None:
            self._mir.close()
        self._mir = None
        self._mirror_fds = {}
        if self._sel is not None:
            self._sel.close()
            self._sel = None
        for lk in self.links:
            try:
                lk.transport.close()
            except Exception:  # pragma: no cover
                pass
        self.links = []
        self._fdmap = {}

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    # ---------------------------------------------------------------- sending
    def _send(self, lk: _Link, msg, addr=None) -> None:
        buf = msg.pack(lk.mav)
        lk.mav.seq = (lk.mav.seq + 1) % 256
        lk.transport.send(buf, addr)
        self.tx_packets += 1
        if lk.tlog is not None:
            lk.tlog.write(buf)
        if self._mir is not None:
            self._mir.put(lk.index, buf)

    def send_to(self, key: VehicleKey, msg) -> None:
        """Send a pymavlink message object to one vehicle (its own address on UDP-in links)."""
        lk = self.links[key.link]
        tel = self.vehicles.get(key)
        addr = tel.addr if tel is not None else None
        self._send(lk, msg, addr)
        if tel is not None:
            tel.tx_packets += 1

    def send_heartbeats(self, links=None) -> None:
        """GCS HEARTBEAT (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID) on every link (or the links
        ``links``), to every vehicle. Unsigned links pack it with :func:`pack_gcs_heartbeat`
        (what pymavlink packs, one struct call)."""
        fast = self.fast and self.signing_key is None
        vs = self.vehicles
        mir = self._mir
        if len(self._link_keys.get(-1, ())) != len(vs):  # vehicles came or went: regroup by link
            self._link_keys = {-1: list(vs)}
            for k in vs:
                self._link_keys.setdefault(k.link, []).append(k)
        for lk in (self.links if links is None else links):
            addrs = {vs[k].addr for k in self._link_keys.get(lk.index, ()) if vs[k].addr is not None}
            if not fast:
                msg = lk.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                              mavlink.MAV_STATE_ACTIVE)
                for a in addrs or (None,):  # None: udpout/tcp/serial speak first so the vehicle learns us
                    self._send(lk, msg, a)
                continue
            for a in addrs or (None,):
                buf = pack_gcs_heartbeat(lk.mav)
                lk.transport.send(buf, a)
                self.tx_packets += 1
                if lk.tlog is not None:
                    lk.tlog.write(buf)
                if mir is not None:
                    mir.put(lk.index, buf)

    def _heartbeat_slice(self, now: float) -> None:
        """The heartbeats due at ``now``: every link on the first call, then the links
        ``index % HB_SLOTS == slot``, one slot every 1/HB_SLOTS s (each link at 1 Hz)."""
        step = 1.0 / HB_SLOTS
        if self._hb_slot < 0:
            self.send_heartbeats()
            self._hb_slot = 0
            self._next_hb = now + step
            return
        # every slot due since the last call (a busy process catches up: no link waits > 1 s
        # longer than the time between two calls)
        due = min(HB_SLOTS, 1 + int((now - self._next_hb) / step))
        for _ in range(due):
            self.send_heartbeats(self.links[self._hb_slot::HB_SLOTS])
            self._hb_slot = (self._hb_slot + 1) % HB_SLOTS
        self._next_hb = max(self._next_hb + due * step, now + 0.5 * step)

    # ---------------------------------------------------------------- receiving
    def pump(self, timeout: float = 0.0, budget_s: float | None = None) -> None:
        """Receive and process for up to ``timeout`` seconds (wall); run heartbeats and the
        setpoint streamer when due. Returns at the deadline (never early if timeout > 0).

        ``drain(budget_s)`` (timeout 0) stops processing ready sockets after ``budget_s``: what
        is left stays queued in the sockets (not lost: the next pump reads it), so a burst of
        telemetry that arrives just before a control tick cannot hold the tick's setpoints back
        by the time it takes to parse it. Ready sockets are then taken in a rotating order, so
        a budget that cuts a drain short cuts a different vehicle's socket each time. A wait
        (timeout > 0) reads everything ready before it returns, also past its deadline: a
        fleet that sends more than the link parses in real time (500 vehicles during preflight)
        must not pile up in the sockets until the kernel drops packets (command acks with them)."""
        t_start = time.monotonic()
        deadline = t_start + max(0.0, timeout)
        stop_at = None if (timeout > 0 or budget_s is None) else t_start + budget_s
        sel = self._sel
        if sel is None:  # closed (or never opened): nothing to receive, as select on no socket
            time.sleep(max(0.0, timeout))
            return
        if timeout > 0 and self.tlog is not None:
            # flush the tlogs when a wait starts (the run loop's wait follows a tick), not when
            # it ends: a flush (up to 17 ms at 250 vehicles) just before a tick made that tick's
            # drain find its telemetry piled up
            for tl in self._tlog_set:
                tl.maybe_flush()
        while True:
            now = time.monotonic()
            if now >= self._next_hb:
                self._heartbeat_slice(now)
            if self.streamer is not None and now >= self._next_stream:
                self._next_stream = now + self.stream_period
                self.streamer()
            wait = deadline - now
            if self.streamer is not None:
                wait = min(wait, self._next_stream - now)
            wait = min(wait, self._next_hb - now)
            try:
                ready = sel.select(max(0.0, wait))
            except InterruptedError:  # pragma: no cover - signals
                ready = []
            if stop_at is not None and len(ready) > 1:
                r = self._rr % len(ready)
                ready = ready[r:] + ready[:r]
            for n_done, (key, _) in enumerate(ready):
                if stop_at is not None and n_done and time.monotonic() >= stop_at:
                    self._rr += n_done
                    self.drain_cut += 1
                    break
                lk = key.data
                if type(lk) is _Link:
                    self._drain(lk)
                else:
                    self._from_mirror(lk)
            if self._mir is not None and timeout > 0:
                self._mir.flush()  # waiting: what the mirrors queued goes out now
            if time.monotonic() >= deadline:
                return

    def drain(self, budget_s: float | None = None) -> None:
        """Process what is already waiting, without blocking; with ``budget_s`` [s] for about
        that long at most (see :meth:`pump`)."""
        self.pump(0.0, budget_s)

    def _drain(self, lk: _Link) -> None:
        chunks = lk.transport.recv()
        fast = self.fast and self.signing_key is None and not lk.transport.stream
        for data, addr in chunks:
            # read per datagram, not once per batch: on a vehicle clock the batch itself moves
            # the clock (its LOCAL_POSITION_NED), and after a stall of this process the batch is
            # the backlog: one reading from before it stamped the newest telemetry seconds old
            # (an agent stopped for 2.5 s then found its own vehicle "silent for 2.5 s")
            now = self.clock.now()
            self.rx_bytes += len(data)
            mav = lk.parser_for(addr)
            if not fast:
                self._parse(lk, mav, data, addr, False)
                continue
            for pkt, counted in self._fast(lk, data, addr, now):
                self._parse(lk, mav, pkt, addr, counted)

    def _parse(self, lk: _Link, mav, data: bytes, addr, counted: bool) -> None:
        try:
            msgs = mav.parse_buffer(data)
        except mavlink.MAVError:
            return
        for m in msgs or ():
            self._handle(lk, m, addr, counted)

    def _fast(self, lk: _Link, data: bytes, addr, now: float) -> list:
        """Fast path for whole-packet datagrams (UDP, unsigned links).

        Splits the datagram into MAVLink 2 packets by their headers and counts every packet of
        a known vehicle (sequence gaps = loss, telemetry age). Packets of messages the link does
        not use are only logged (no decode: PX4 streams ~350 msg/s per vehicle until the rates
        are turned down); LOCAL_POSITION_NED, the 30 Hz bulk, is CRC-checked and unpacked with
        one struct call; the rest is returned as ``[(packet, counted)]`` for pymavlink (from the
        first byte that is not a MAVLink 2 packet on, everything goes to pymavlink).
        """
        i, L = 0, len(data)
        out = []
        mir, li = self._mir, lk.index
        while i < L:
            if data[i] != 0xFD or i + 12 > L:
                out.append((data[i:], False))
                break
            plen = data[i + 1]
            n = 12 + plen + (13 if data[i + 2] & 1 else 0)
            if i + n > L:
                out.append((data[i:], False))
                break
            pkt = data[i:i + n]
            i += n
            msgid = pkt[7] | (pkt[8] << 8) | (pkt[9] << 16)
            tel = self.vehicles.get(VehicleKey(lk.index, pkt[5]))
            if tel is None or (pkt[6] != tel.compid and msgid != _ACK):
                if msgid == 0:  # a HEARTBEAT may introduce a new vehicle
                    out.append((pkt, False))
                continue
            if msgid == _LPN:
                if _crc(pkt[1:10 + plen] + _LPN_CRC_EXTRA) != (pkt[10 + plen] | (pkt[11 + plen] << 8)):
                    continue
            tel.last_rx_t = now
            if addr is not None:
                tel.addr = addr
            seq = pkt[4]
            if tel.last_seq >= 0:
                gap = (seq - tel.last_seq - 1) % 256
                if gap < 128:
                    tel.rx_lost += gap
            tel.last_seq = seq
            tel.rx_packets += 1
            if msgid == _LPN:
                body = pkt[10:10 + plen]
                if plen < 28:
                    body = body + bytes(28 - plen)
                ms, x, y, z, vx, vy, vz = _LPN_STRUCT.unpack_from(body)
                if lk.tlog is not None:
                    lk.tlog.write(pkt)
                if mir is not None:
                    mir.put(li, pkt)
                tel.pos_ned = (x, y, z)
                tel.vel_ned = (vx, vy, vz)
                tel.pos_t = now
                tel.pos_boot_ms = ms
                self._boot(tel, ms)
            elif msgid == _HSQ:
                if _crc(pkt[1:10 + plen] + _HSQ_CRC_EXTRA) != (pkt[10 + plen] | (pkt[11 + plen] << 8)):
                    continue
                if lk.tlog is not None:
                    lk.tlog.write(pkt)
                body = pkt[10:10 + plen]
                if plen < _HSQ_STRUCT.size:
                    body = body + bytes(_HSQ_STRUCT.size - plen)
                f = _HSQ_STRUCT.unpack_from(body)
                _set_truth(tel, f[8], f[9], f[10], f[11], f[12], f[13], now)
            elif msgid in _HANDLERS:
                out.append((pkt, True))
            else:
                if lk.tlog is not None:
                    lk.tlog.write(pkt)
                if mir is not None:
                    mir.put(li, pkt)
        return out

    def _handle(self, lk: _Link, m, addr, fast_counted: bool = False) -> None:
        mid = m.get_msgId()
        if mid < 0:  # BAD_DATA / bad signature
            if m.get_type() == "BAD_DATA" and getattr(m, "reason", "").startswith("Invalid signature"):
                self.bad_signature += 1
            return
        if lk.tlog is not None:
            lk.tlog.write(m.get_msgbuf())
        if self._mir is not None:
            self._mir.put(lk.index, m.get_msgbuf())
        sysid = m.get_srcSystem()
        compid = m.get_srcComponent()
        key = VehicleKey(lk.index, sysid)
        tel = self.vehicles.get(key)
        if tel is None:
            # only autopilots (HEARTBEAT from a non-GCS) create vehicles
            if mid != mavlink.MAVLINK_MSG_ID_HEARTBEAT or m.type in (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER) \
                    or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return
            tel = Telemetry(key=key, link_url=lk.spec.url, compid=compid)
            self.vehicles[key] = tel
            if self._mir is not None:
                self._mir.on_vehicle(key)
        if compid != tel.compid and mid != mavlink.MAVLINK_MSG_ID_COMMAND_ACK:
            return  # other components of the system (camera, gimbal ...)
        if addr is not None:
            tel.addr = addr
        now = self.clock.now()
        tel.last_rx_t = now
        if not fast_counted:
            seq = m.get_seq()
            if tel.last_seq >= 0:
                gap = (seq - tel.last_seq - 1) % 256
                if gap < 128:  # larger gaps are reordering/restarts, not loss
                    tel.rx_lost += gap
            tel.last_seq = seq
            tel.rx_packets += 1
        h = _HANDLERS.get(mid)
        if h is not None:
            h(self, tel, m, now)
        if self.on_message is not None:
            self.on_message(tel, m)

    # ground-station mirrors ----------------------------------------------------
    def _from_mirror(self, m: Mirror) -> None:
        msgs = m.receive()
        if msgs:
            self.mirrors.handle(m, msgs, self._forward_raw)

    def _forward_raw(self, key: VehicleKey, raw: bytes) -> None:
        """Raw bytes from a ground station to vehicle ``key`` (its own address), logged."""
        tel = self.vehicles.get(key)
        if tel is None:
            return
        lk = self.links[key.link]
        lk.transport.send(raw, tel.addr)
        if lk.tlog is not None:
            lk.tlog.write(raw)

    # handlers ------------------------------------------------------------------
    def _on_heartbeat(self, tel: Telemetry, m, now: float) -> None:
        tel.vehicle_type = m.type
        tel.autopilot = m.autopilot
        tel.base_mode = m.base_mode
        tel.custom_mode = m.custom_mode
        tel.system_status = m.system_status
        tel.armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        tel.heartbeat_t = now
        tel.heartbeat_wall = time.monotonic()

    def _on_local(self, tel: Telemetry, m, now: float) -> None:
        tel.pos_ned = (m.x, m.y, m.z)
        tel.vel_ned = (m.vx, m.vy, m.vz)
        tel.pos_t = now
        tel.pos_boot_ms = m.time_boot_ms
        self._boot(tel, m.time_boot_ms)

    def _on_global(self, tel: Telemetry, m, now: float) -> None:
        tel.global_pos = (m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.relative_alt * 1e-3)
        if tel.position_valid and abs(m.time_boot_ms - tel.pos_boot_ms) <= 5 and (m.lat or m.lon):
            tel.global_local_pair = (m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, np.array(tel.pos_ned))
        self._boot(tel, m.time_boot_ms)

    def _on_truth(self, tel: Telemetry, m, now: float) -> None:
        _set_truth(tel, m.lat, m.lon, m.alt, m.vx, m.vy, m.vz, now)

    def _on_origin(self, tel: Telemetry, m, now: float) -> None:
        tel.gps_origin = GeoPoint.from_e7(m.latitude, m.longitude, m.altitude)

    def _on_home(self, tel: Telemetry, m, now: float) -> None:
        tel.home = GeoPoint.from_e7(m.latitude, m.longitude, m.altitude)
        tel.home_local_ned = np.array([m.x, m.y, m.z])

    def _on_attitude(self, tel: Telemetry, m, now: float) -> None:
        tel.yaw = m.yaw
        self._boot(tel, m.time_boot_ms)

    def _on_ext(self, tel: Telemetry, m, now: float) -> None:
        tel.landed_state = m.landed_state

    def _on_sys_status(self, tel: Telemetry, m, now: float) -> None:
        tel.sensors_health = m.onboard_control_sensors_health
        tel.sensors_present = m.onboard_control_sensors_present
        tel.sys_status_t = now

    def _on_ack(self, tel: Telemetry, m, now: float) -> None:
        # an ACK addressed to another system answers someone else's command (a ground station
        # on a mirror): not ours (PX4 addresses ACKs to the command's sender; 0 = old senders)
        tgt = getattr(m, "target_system", 0) or 0
        if tgt and tgt != self.srcsys:
            return
        tel.acks[m.command] = (m.result, time.monotonic())

    def _on_statustext(self, tel: Telemetry, m, now: float) -> None:
        txt = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
        tel.statustext.append((now, m.severity, txt.rstrip("\x00")))
        del tel.statustext[:-20]

    def _on_system_time(self, tel: Telemetry, m, now: float) -> None:
        self._boot(tel, m.time_boot_ms)

    def _boot(self, tel: Telemetry, ms: int) -> None:
        if ms > tel.time_boot_ms:
            tel.time_boot_ms = ms
            obs = getattr(self.clock, "observe", None)
            if obs is not None:
                obs(ms * 1e-3)

    # ---------------------------------------------------------------- waiting
    def wait_for(self, cond: Callable[[], bool], timeout: float, poll: float = 0.02) -> bool:
        """Pump until ``cond()`` is true or ``timeout`` wall seconds pass. Returns cond()."""
        end = time.monotonic() + timeout
        while True:
            if cond():
                return True
            left = end - time.monotonic()
            if left <= 0:
                return bool(cond())
            self.pump(min(poll, left))

    def discover(self, expected: int | None, timeout: float) -> list[VehicleKey]:
        """Wait for vehicles' heartbeats: until ``expected`` vehicles are known, or, with
        ``expected=None``, until no new vehicle appeared for 1.5 s. Returns the keys sorted by
        (link, sysid); LinkError when a named network breaks its rules (:meth:`check_networks`)."""
        if expected is not None:
            self.wait_for(lambda: len(self.vehicles) >= expected, timeout)
        else:
            end = time.monotonic() + timeout
            last_n, last_change = -1, time.monotonic()
            while time.monotonic() < end:
                self.pump(0.05)
                if len(self.vehicles) != last_n:
                    last_n, last_change = len(self.vehicles), time.monotonic()
                elif last_n > 0 and time.monotonic() - last_change > 1.5:
                    break
        self.check_networks(self.vehicles)
        return sorted(self.vehicles)

    # ---------------------------------------------------------------- commands
    def worst_loss(self, keys: Iterable[VehicleKey]) -> float:
        """Largest measured inbound packet-loss ratio (sequence gaps) among ``keys``, 0..1."""
        return max((self.vehicles[k].loss_ratio for k in keys if k in self.vehicles), default=0.0)

    def command(self, keys: Iterable[VehicleKey], command: int, params=(), *, retries: int | None = None,
                timeout: float = 0.5, in_progress_timeout: float = 10.0) -> dict[VehicleKey, int | None]:
        """COMMAND_LONG to every vehicle in ``keys`` at once, re-sent up to ``retries`` times
        ``timeout`` [s, wall] apart to those that have not answered (``confirmation`` counts up as
        MAVLink asks). ``retries=None``: from the worst measured loss of ``keys``
        (:func:`command_attempts`). ``params``: the 1-7 parameters for every vehicle, or a dict
        ``{key: params}`` when they differ (e.g. each vehicle's take-off altitude): one round for
        the fleet either way. Returns ``{key: MAV_RESULT or None (no answer)}``."""
        keys = list(keys)
        if retries is None:
            retries = command_attempts(self.worst_loss(keys)) - 1

        def full(ps):
            return [float(x) for x in ps] + [0.0] * (7 - len(ps))

        per_key = {k: full(params[k]) for k in keys} if isinstance(params, dict) else None
        p = None if per_key is not None else full(params)
        start = time.monotonic()
        for k in keys:
            self.vehicles[k].acks.pop(command, None)
        result: dict[VehicleKey, int | None] = {k: None for k in keys}
        pending = set(keys)
        attempt = 0
        next_send = start
        while pending:
            now = time.monotonic()
            if now >= next_send:
                if attempt > retries:
                    break
                for k in pending:
                    t = self.vehicles[k]
                    lk = self.links[k.link]
                    msg = lk.mav.command_long_encode(k.sysid, t.compid, command, attempt,
                                                     *(p if per_key is None else per_key[k]))
                    self.send_to(k, msg)
                attempt += 1
                next_send = now + timeout
            self.pump(min(0.02, max(0.0, next_send - time.monotonic())))
            for k in list(pending):
                ack = self.vehicles[k].acks.get(command)
                if ack is None or ack[1] < start:
                    continue
                if ack[0] == mavlink.MAV_RESULT_IN_PROGRESS:
                    result[k] = ack[0]
                    next_send = max(next_send, time.monotonic() + timeout)  # wait, don't resend
                    if time.monotonic() - start > in_progress_timeout:
                        pending.discard(k)
                    continue
                result[k] = ack[0]
                pending.discard(k)
        return result

    def command_ok(self, keys, command: int, params=(), *, what: str, **kw) -> None:
        """:meth:`command` that raises CommandRejected naming the vehicles that refused."""
        res = self.command(keys, command, params, **kw)
        bad = {k: r for k, r in res.items() if r != mavlink.MAV_RESULT_ACCEPTED}
        if bad:
            raise CommandRejected(f"{what} refused by " + ", ".join(
                f"vehicle {self.describe(k)} ({ACK_NAMES.get(r, r)})" for k, r in sorted(bad.items())))

    @property
    def named_networks(self) -> bool:
        """The fleet is on named networks (``NET=URL``), not one unnamed network."""
        return bool(self.networks) and bool(self.networks[0].name)

    def network(self, key: VehicleKey) -> NetworkSpec:
        """The network vehicle ``key`` is on."""
        return self.networks[self.link_net[key.link]]

    def vehicle_number(self, key: VehicleKey) -> int:
        """Fleet-wide vehicle number: its network's id offset + its sysid (the sysid on one
        unnamed network)."""
        return self.network(key).offset + key.sysid

    def label(self, key: VehicleKey):
        """What records and events call a vehicle: its sysid (int) on one unnamed network,
        ``"NET:sysid"`` on named networks."""
        return f"{self.network(key).name}:{key.sysid}" if self.named_networks else key.sysid

    def check_networks(self, keys: Iterable[VehicleKey]) -> None:
        """On named networks: LinkError when a network has more than 254 vehicles, or two
        vehicles with one system id (on two of its links)."""
        if not self.named_networks:
            return
        seen: dict = {}
        count = [0] * len(self.networks)
        for k in sorted(keys):
            j = self.link_net[k.link]
            count[j] += 1
            other = seen.setdefault((j, k.sysid), k)
            if other != k:
                raise LinkError(f"network {self.networks[j].name}: two vehicles with system id {k.sysid} "
                                f"(on {self.specs[other.link].url} and {self.specs[k.link].url}); "
                                "system ids must be unique on a network")
        for j, c in enumerate(count):
            if c > MAX_SYSID:
                raise LinkError(f"network {self.networks[j].name}: {c} vehicles, at most {MAX_SYSID} per MAVLink network")

    def describe(self, key: VehicleKey) -> str:
        """Human name of a vehicle: ``NET:sysid`` on named networks; ``sysid`` alone for a
        single link, ``sysid@link-url`` otherwise."""
        if self.named_networks:
            return f"{self.network(key).name}:{key.sysid}"
        if len(self.links) <= 1 or all(k.sysid == k.link + 1 for k in self.vehicles) and len({k.sysid for k in self.vehicles}) == len(self.vehicles):
            return str(key.sysid)
        return f"{key.sysid}@{self.links[key.link].spec.url}"

    def set_mode(self, keys: Iterable[VehicleKey], mode: str, *, timeout: float | None = None,
                 retries: int | None = None) -> dict[VehicleKey, str]:
        """DO_SET_MODE (176) to PX4 main/sub ``mode`` (e.g. "OFFBOARD", "HOLD", "LAND"), then
        confirm from HEARTBEAT within ``timeout`` [s, wall] (None: 3 s on a clean link, long
        enough on a lossy one for a 1 Hz heartbeat to get through, :func:`heartbeat_wait`).
        Returns ``{key: "ok" | reason}``; never raises."""
        keys = list(keys)
        if timeout is None:
            timeout = heartbeat_wait(self.worst_loss(keys))
        main, sub = MODES[mode]
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        res = self.command(keys, CMD_SET_MODE, (base, main, sub), retries=retries)
        out: dict[VehicleKey, str] = {}
        want = {k for k, r in res.items() if r == mavlink.MAV_RESULT_ACCEPTED}
        for k, r in res.items():
            if k not in want:
                out[k] = f"mode {mode} {ACK_NAMES.get(r, r)}"

        def in_mode(k):
            c = self.vehicles[k].custom_mode
            return ((c >> 16) & 0xFF) == main and (main != 4 or ((c >> 24) & 0xFF) == sub)

        # confirmation from heartbeat, ignoring heartbeats older than the ACK
        t0 = time.monotonic()
        self.wait_for(lambda: all(in_mode(k) and self.vehicles[k].heartbeat_wall > t0 for k in want), timeout)
        for k in want:
            out[k] = "ok" if in_mode(k) else f"acknowledged {mode} but heartbeat still shows {self.vehicles[k].mode}"
        return out

    def request_streams(self, keys: Iterable[VehicleKey], rates: dict[int, float] | None = None) -> dict:
        """SET_MESSAGE_INTERVAL for each message id -> rate [Hz] (<=0 disables) on every vehicle.
        Returns ``{msg_id: {key: result}}``; refusals are not errors (PX4 may not stream some)."""
        keys = list(keys)
        rates = rates or default_stream_rates()
        out = {}
        order = sorted(rates.items(), key=lambda kv: kv[1])
        # first every request to every vehicle in one burst, unconfirmed: a large fleet's flood
        # of PX4's onboard rates (~350 msg/s per vehicle; 87,000 msg/s from 250 vehicles) ends
        # within one round trip, instead of after one confirmed round per stream, each slowed by
        # the flood (250 mock vehicles: minutes in preflight)
        if len(keys) > 1:
            for mid, hz in order:
                interval = -1.0 if hz <= 0 else 1e6 / hz
                for k in keys:
                    t = self.vehicles[k]
                    self.send_to(k, self.links[k.link].mav.command_long_encode(
                        k.sysid, t.compid, CMD_SET_MESSAGE_INTERVAL, 0, mid, interval, 0, 0, 0, 0, 0))
                self.pump(0.0)
            self.pump(0.3)
        # then confirmed, the streams to turn off first, then the lowest rates
        for mid, hz in order:
            interval = -1.0 if hz <= 0 else 1e6 / hz
            out[mid] = self.command(keys, CMD_SET_MESSAGE_INTERVAL, (mid, interval), retries=2, timeout=0.3)
        return out

    def request_message(self, keys, msg_id: int) -> dict:
        """REQUEST_MESSAGE (512): ask each vehicle to send ``msg_id`` once (e.g. HOME_POSITION)."""
        return self.command(keys, CMD_REQUEST_MESSAGE, (msg_id,), retries=1, timeout=0.3)

    # ---------------------------------------------------------------- setpoints
    def send_setpoints(self, keys: list[VehicleKey], *, pos=None, vel=None, acc=None, yaw=None) -> float | None:
        """SET_POSITION_TARGET_LOCAL_NED to each vehicle in its own local frame (NED).

        ``pos``, ``vel``, ``acc``: (N, 3) arrays aligned with ``keys`` or None (ignored axes);
        NaN entries are ignored per axis (type_mask bits). ``yaw`` (N,) [rad NED] or None (PX4
        keeps its heading); yaw rate is always ignored. E.g. velocity only = mask 3527 (MAVSDK's
        2503 with yaw ignored), acceleration only = 3135.

        Unsigned links: the fleet's packets are built at once (:func:`pack_sptln_many`, masks and
        values computed with numpy), byte-for-byte what pymavlink packs (tested); signed links
        go through pymavlink. Returns the ``time.perf_counter()`` at which
        the last packet left (the bookkeeping after it, counters and the tlog, is not the
        vehicles' wait), None when there was nothing to send.
        """
        n = len(keys)
        if n == 0:
            return
        tbm = int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF
        vals = np.zeros((n, 10))
        mask = np.full(n, _IGN_YAW_RATE, dtype=np.int64)
        for col, arr, bits in ((0, pos, (1, 2, 4)), (3, vel, (8, 16, 32)), (6, acc, (64, 128, 256))):
            if arr is None:
                mask |= bits[0] | bits[1] | bits[2]
                continue
            a = np.asarray(arr, dtype=float).reshape(n, 3)
            nan = np.isnan(a)
            vals[:, col:col + 3] = np.where(nan, 0.0, a)
            for j in range(3):
                mask[nan[:, j]] |= bits[j]
        if yaw is None:
            mask |= _IGN_YAW
        else:
            y = np.asarray(yaw, dtype=float).reshape(n)
            mask[np.isnan(y)] |= _IGN_YAW
            vals[:, 9] = np.where(np.isnan(y), 0.0, y)
        vs = self.vehicles
        mir = self._mir
        links = self.links
        if self.signing_key is not None or not self.fast:
            rows = vals.tolist()
            masks = mask.tolist()
            for i in range(n):
                k = keys[i]
                lk = links[k.link]
                msg = lk.mav.set_position_target_local_ned_encode(
                    tbm, k.sysid, vs[k].compid, mavlink.MAV_FRAME_LOCAL_NED, masks[i], *rows[i], 0.0)
                self.send_to(k, msg)
            return time.perf_counter()
        # fast path: pack the fleet's packets at once, send them, then count and log them (one
        # write per network's tlog)
        tels = [vs[k] for k in keys]
        lks = [links[k.link] for k in keys]
        bufs = pack_sptln_many([lk.mav for lk in lks], tbm, vals, mask, [k.sysid for k in keys],
                               [t.compid for t in tels])
        for lk, t, buf in zip(lks, tels, bufs):  # the packets out first, the bookkeeping after
            lk.transport.send(buf, t.addr)
        t_out = time.perf_counter()
        logged: dict = {}
        for i in range(n):
            t = tels[i]
            lk = lks[i]
            buf = bufs[i]
            t.tx_packets += 1
            if lk.tlog is not None:
                lg = logged.get(lk.net)
                if lg is None:
                    lg = logged[lk.net] = (lk.tlog, [])
                lg[1].append(buf)
            if mir is not None:
                mir.put(keys[i].link, buf)
        self.tx_packets += n
        if logged:
            t_wall = time.time()
            for tlog, bufs in logged.values():
                tlog.write_many(bufs, t_wall)
        return t_out


_SPTLN = mavlink.MAVLink_set_position_target_local_ned_message
_SPTLN_STRUCT = _SPTLN.unpacker  # "<IfffffffffffHBBB", 53 bytes
_SPTLN_EXTRA = bytes([_SPTLN.crc_extra])
_HDR = __import__("struct").Struct("<BBBBBBBHB")


def pack_sptln(mav, time_boot_ms: int, row, type_mask: int, target_system: int, target_component: int) -> bytes:
    """One unsigned MAVLink 2 SET_POSITION_TARGET_LOCAL_NED (frame LOCAL_NED) from ``mav``'s
    identity and sequence (advanced by one), as pymavlink would pack it: :func:`pack_sptln_many`
    for one vehicle.

    ``row``: [x, y, z, vx, vy, vz, afx, afy, afz, yaw] (NED m, m/s, m/s², rad).
    """
    return pack_sptln_many([mav], time_boot_ms, np.asarray(row, dtype=float).reshape(1, 10), [type_mask],
                           [target_system], [target_component])[0]


#: one whole SET_POSITION_TARGET_LOCAL_NED packet (MAVLink 2, unsigned), wire layout
_SPTLN_DT = np.dtype([("magic", "u1"), ("len", "u1"), ("incompat", "u1"), ("compat", "u1"), ("seq", "u1"),
                      ("sysid", "u1"), ("compid", "u1"), ("msgid", "u1", (3,)), ("time_boot_ms", "<u4"),
                      ("f", "<f4", (11,)), ("type_mask", "<u2"), ("target_system", "u1"),
                      ("target_component", "u1"), ("frame", "u1"), ("crc", "<u2")])
assert _SPTLN_DT.itemsize == 65 and _SPTLN_STRUCT.size == 53


def pack_sptln_many(mavs, time_boot_ms: int, vals: np.ndarray, masks, target_system, target_component) -> list:
    """:func:`pack_sptln` for n vehicles at once: the same bytes (tested), built as one numpy
    record array (~1 µs a packet instead of ~4). ``mavs`` (n,) the senders' pymavlink
    identities (each sequence advanced by one per packet, in order, so vehicles sharing a
    link number theirs consecutively); ``vals`` (n, 10) as ``row``; ``masks``,
    ``target_system``, ``target_component`` (n,). The frame is LOCAL_NED (1), the payload's
    last byte, so MAVLink 2's trailing-zero truncation never applies."""
    n = len(mavs)
    a = np.zeros(n, dtype=_SPTLN_DT)
    seq = np.empty(n, dtype=np.int64)
    for i, m in enumerate(mavs):
        seq[i] = m.seq
        m.seq = (m.seq + 1) % 256
    a["magic"] = 0xFD
    a["len"] = 53
    a["seq"] = seq
    a["sysid"] = [m.srcSystem for m in mavs]
    a["compid"] = [m.srcComponent for m in mavs]
    a["msgid"][:, 0] = 84
    a["time_boot_ms"] = time_boot_ms
    a["f"][:, :10] = np.asarray(vals, dtype=float).reshape(n, 10)
    a["type_mask"] = masks
    a["target_system"] = target_system
    a["target_component"] = target_component
    a["frame"] = mavlink.MAV_FRAME_LOCAL_NED
    raw = a.tobytes()
    crc = np.empty(n, dtype=np.uint16)
    extra = _SPTLN_EXTRA
    for i in range(n):
        o = 65 * i
        crc[i] = _MCRF(extra, _MCRF(raw[o + 1:o + 63], 0xFFFF))
    a["crc"] = crc
    raw = a.tobytes()
    return [raw[65 * i:65 * i + 65] for i in range(n)]


_HB_PAYLOAD = mavlink.MAVLink_heartbeat_message.unpacker.pack(
    0, mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, mavlink.MAV_STATE_ACTIVE, 3)
_HB_EXTRA = bytes([mavlink.MAVLink_heartbeat_message.crc_extra])


def pack_gcs_heartbeat(mav) -> bytes:
    """One unsigned MAVLink 2 HEARTBEAT of a ground station (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID,
    MAV_STATE_ACTIVE) from ``mav``'s identity and sequence (advanced by one), as pymavlink packs it."""
    hdr = _HDR.pack(0xFD, len(_HB_PAYLOAD), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, 0, 0)
    mav.seq = (mav.seq + 1) % 256
    crc = _crc(hdr[1:] + _HB_PAYLOAD + _HB_EXTRA)
    return hdr + _HB_PAYLOAD + bytes((crc & 0xFF, crc >> 8))


_LPN = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


def _crc(buf: bytes) -> int:
    """X.25 / CRC-16/MCRF4XX of ``buf`` (MAVLink checksum; the C implementation pymavlink uses)."""
    return _MCRF(buf, 0xFFFF)


try:
    from pymavlink.dialects.v20.common import mcrf4xx as _MCRF  # fastcrc, when installed
except ImportError:  # pragma: no cover - pure-Python fallback
    def _MCRF(buf, crc):
        c = mavlink.x25crc(buf)
        return c.crc
_ACK = mavlink.MAVLINK_MSG_ID_COMMAND_ACK
_LPN_CRC_EXTRA = bytes([mavlink.MAVLink_local_position_ned_message.crc_extra])
_LPN_STRUCT = mavlink.MAVLink_local_position_ned_message.unpacker  # "<Iffffff", 28 bytes

_HSQ = MSG_HIL_STATE_QUATERNION
_HSQ_CRC_EXTRA = bytes([mavlink.MAVLink_hil_state_quaternion_message.crc_extra])
_HSQ_STRUCT = mavlink.MAVLink_hil_state_quaternion_message.unpacker  # "<Q4ffffiiihhhHHhhh", 64 bytes


def _set_truth(tel: Telemetry, lat_e7: int, lon_e7: int, alt_mm: int, vx_cms: int, vy_cms: int, vz_cms: int,
               now: float) -> None:
    """HIL_STATE_QUATERNION's true position (degE7, degE7, mm AMSL) and velocity (cm/s NED)."""
    if lat_e7 == 0 and lon_e7 == 0:
        return  # not initialised yet
    tel.truth_geo = (lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3)
    tel.truth_vel_ned = (vx_cms * 0.01, vy_cms * 0.01, vz_cms * 0.01)
    tel.truth_t = now


_HANDLERS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: MavlinkFleetLink._on_heartbeat,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: MavlinkFleetLink._on_local,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: MavlinkFleetLink._on_global,
    mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: MavlinkFleetLink._on_origin,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: MavlinkFleetLink._on_home,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: MavlinkFleetLink._on_attitude,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: MavlinkFleetLink._on_ext,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: MavlinkFleetLink._on_sys_status,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK: MavlinkFleetLink._on_ack,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT: MavlinkFleetLink._on_statustext,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: MavlinkFleetLink._on_system_time,
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: MavlinkFleetLink._on_truth,
}
