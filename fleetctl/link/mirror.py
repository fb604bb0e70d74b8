"""Mirror a fleet's MAVLink traffic to ground stations (QGroundControl, MAVProxy) during a flight.

``fleetctl run --mirror URL`` hands every packet the fleet link receives from a vehicle, and
every packet it sends, to each mirror, **unchanged** (the vehicles' own system ids, sequence
numbers and signatures; fleetctl's own traffic as system 245), the way mavlink-router or PX4's
MAVLink forwarding pass traffic between endpoints. A ground station on the mirror therefore
shows every vehicle of the fleet live, and sees the setpoints fleetctl sends.

Cost on the hot path: :meth:`Mirror.put` appends the raw bytes to a buffer (no decode); the
buffer goes out as one datagram whenever the next packet would not fit in ``mtu`` bytes and
whenever the link waits (:meth:`MirrorSet.flush` from ``pump``), so a tick costs a few
``sendto`` calls whatever the fleet size. Several MAVLink packets in one UDP datagram is what
MAVLink allows; pymavlink, MAVProxy and QGroundControl parse them.

Inbound (from the ground station): each packet is parsed and classified by
:func:`classify`:

- ``ignore``: the station's own HEARTBEAT and link housekeeping (RADIO_STATUS), and echoes of
  packets whose source is one of the mirrored vehicles (a station that forwards traffic back);
- ``forward``: requests that only read (:data:`READ_ONLY_MESSAGES`, COMMAND_LONG/INT with a
  command of :data:`READ_ONLY_COMMANDS`, MAVLink FTP with a reading opcode of
  :data:`READ_ONLY_FTP`): parameter and mission downloads, REQUEST_MESSAGE, GET_HOME_POSITION,
  PING, file listings and downloads (QGroundControl and MAVProxy fetch parameters that way). The
  vehicles answer fleetctl's link and the answers come back through the mirror;
- ``drop`` (counted per message and command name): everything else, i.e. whatever can command
  a vehicle or change what the outer loop relies on: COMMAND_LONG/INT (arm, mode, take-off,
  land, SET_MESSAGE_INTERVAL ...), SET_MODE, SET_POSITION_TARGET_*, SET_ATTITUDE_TARGET,
  MANUAL_CONTROL, RC_CHANNELS_OVERRIDE, MISSION uploads and clears, PARAM_SET,
  REQUEST_DATA_STREAM (changes stream rates), FTP writes and removals, unknown messages. With ``allow_commands`` (``--mirror-commands``) everything but echoes is forwarded.

Forwarded packets go to the vehicle(s) they target (``target_system``; 0 or a message without
a target = every vehicle the mirror covers), raw, through the vehicle's own link.

Several MAVLink networks: a mirror covers the links given in its URL's ``?links=`` query
(indices of ``--connect`` links after expansion, e.g. ``udpout://127.0.0.1:14551?links=4-7``),
all links by default. Two vehicles with the same system id on links one mirror covers would
look like one vehicle to the station: :meth:`MirrorSet.on_vehicle` records a warning, and a
packet targeted at such a system id is not forwarded (counted as ``ambiguous``). Give one
mirror per network (one ``?links=`` each) in that case.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from fleetctl.errors import LinkError
from fleetctl.link.transport import LinkSpec, make_transport, parse_link

#: messages a ground station may send that only read (forwarded without --mirror-commands)
READ_ONLY_MESSAGES = frozenset({
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
    mavlink.MAVLINK_MSG_ID_PARAM_EXT_REQUEST_READ, mavlink.MAVLINK_MSG_ID_PARAM_EXT_REQUEST_LIST,
    # mission download (the GCS's MISSION_ACK only closes a download; uploads start with
    # MISSION_COUNT, which is dropped)
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST, mavlink.MAVLINK_MSG_ID_MISSION_ACK,
    mavlink.MAVLINK_MSG_ID_PING,
})
#: COMMAND_LONG / COMMAND_INT commands that only ask for information
READ_ONLY_COMMANDS = frozenset({
    mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    mavlink.MAV_CMD_GET_HOME_POSITION,
})
#: MAVLink FTP opcodes that only read (None, TerminateSession, ResetSessions, ListDirectory,
#: OpenFileRO, ReadFile, CalcFileCRC32, BurstReadFile); the others create, write or remove
READ_ONLY_FTP = frozenset({0, 1, 2, 3, 4, 5, 14, 15})
_FTP = mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL
#: the station's own housekeeping: neither forwarded nor counted as a command
IGNORED_MESSAGES = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
_COMMANDS = (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT)

#: default largest datagram the mirror sends [bytes] (fits an Ethernet MTU with IP/UDP headers)
MTU = 1400


@dataclass(frozen=True)
class MirrorSpec:
    """A parsed ``--mirror`` value: the ground station's link and the fleet links it covers
    (None = all)."""

    link: LinkSpec
    links: frozenset | None = None
    text: str = ""

    @property
    def url(self) -> str:
        return self.text or self.link.url


_RANGE = re.compile(r"^(\d+)(?:-(\d+))?$")


def parse_mirror(url: str) -> MirrorSpec:
    """``udpout://HOST:PORT``, ``udpin://HOST:PORT``, ``tcp://HOST:PORT`` or ``serial://DEV:BAUD``,
    optionally followed by ``?links=I,J-K`` (0-based ``--connect`` link indices after
    ``px4-sitl:N`` expansion). Raises LinkError naming the value."""
    text = url.strip()
    base, _, query = text.partition("?")
    links = None
    if query:
        key, _, val = query.partition("=")
        if key != "links" or not val:
            raise LinkError(f"--mirror {url}: the only query is ?links=I,J-K (link indices), got ?{query}")
        links = set()
        for part in val.split(","):
            m = _RANGE.match(part.strip())
            if not m:
                raise LinkError(f"--mirror {url}: bad link range {part!r} (use e.g. ?links=0,2-3)")
            lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
            if hi < lo:
                raise LinkError(f"--mirror {url}: empty link range {part!r}")
            links.update(range(lo, hi + 1))
        links = frozenset(links)
    if base.startswith("px4-sitl:"):
        raise LinkError(f"--mirror {url}: a mirror is one ground-station link (udpout://, udpin://, tcp://, serial://)")
    try:
        specs = parse_link(base)
    except LinkError as e:
        raise LinkError(str(e).replace("--connect", "--mirror", 1)) from None
    return MirrorSpec(specs[0], links, text)


def command_name(cmd: int) -> str:
    e = mavlink.enums.get("MAV_CMD", {}).get(cmd)
    return e.name if e is not None else f"MAV_CMD_{cmd}"


def classify(msg, allow_commands: bool, vehicle_sysids) -> tuple[str, str]:
    """(``ignore`` | ``forward`` | ``drop``, name) for a message a ground station sent.

    ``name`` is the message name (``COMMAND_LONG:MAV_CMD_DO_SET_MODE`` for commands), used in
    the counts; ``vehicle_sysids``: system ids of the vehicles the mirror covers (a packet from
    one of them is an echo)."""
    mid = msg.get_msgId()
    name = msg.get_type()
    if mid in _COMMANDS:
        name = f"{name}:{command_name(int(msg.command))}"
    elif mid == _FTP:
        op = int(msg.payload[3]) if len(msg.payload) > 3 else -1
        if op not in READ_ONLY_FTP:
            name = f"{name}:opcode {op}"
    if msg.get_srcSystem() in vehicle_sysids:
        return "ignore", "echo"
    if allow_commands:
        return "forward", name
    if mid in IGNORED_MESSAGES:
        return "ignore", name
    if mid in READ_ONLY_MESSAGES or (mid in _COMMANDS and int(msg.command) in READ_ONLY_COMMANDS):
        return "forward", name
    if mid == _FTP and len(msg.payload) > 3 and int(msg.payload[3]) in READ_ONLY_FTP:
        return "forward", name
    return "drop", name


def target_of(msg) -> int:
    """The system id a message addresses (0 = broadcast, also for messages without one)."""
    t = getattr(msg, "target_system", None)
    if t is None:
        t = getattr(msg, "target", 0)  # MANUAL_CONTROL
    return int(t or 0)


@dataclass
class MirrorStats:
    """What one mirror did (summary.json ``mirror``)."""

    tx_packets: int = 0
    tx_bytes: int = 0
    tx_datagrams: int = 0
    rx_packets: int = 0
    forwarded: dict = field(default_factory=dict)
    dropped: dict = field(default_factory=dict)
    ignored: int = 0
    ambiguous: int = 0
    no_vehicle: int = 0
    stations: set = field(default_factory=set)   # (sysid, compid) of the stations heard

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())


class Mirror:
    """One ground-station endpoint. Constructor opens nothing; :meth:`open` does.

    Args:
        spec: :class:`MirrorSpec`. allow_commands: forward commands too (``--mirror-commands``).
        mtu: largest datagram [bytes].
    """

    def __init__(self, spec: MirrorSpec, allow_commands: bool = False, mtu: int = MTU):
        self.spec = spec
        self.allow_commands = bool(allow_commands)
        self.mtu = int(mtu)
        self.transport = make_transport(spec.link)
        self.stats = MirrorStats()
        self.buf = bytearray()
        self.peers: list = []        # udpin: every station address heard (answered all)
        self._udpin = spec.link.kind == "udpin"
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self._parsers: dict = {}

    def covers(self, link: int) -> bool:
        return self.spec.links is None or link in self.spec.links

    def open(self) -> "Mirror":
        try:
            self.transport.open()
        except LinkError as e:
            raise LinkError(str(e).replace("--connect", "--mirror", 1)) from None
        return self

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self.transport.close()

    def fileno(self) -> int:
        return self.transport.fileno()

    # -- outbound (hot path)
    def put(self, pkt) -> None:
        """Queue one raw MAVLink packet for the station (sent by :meth:`flush` or when full)."""
        if len(self.buf) + len(pkt) > self.mtu and self.buf:
            self.flush()
        self.buf += pkt
        self.stats.tx_packets += 1

    def flush(self) -> None:
        """Send what is queued (one datagram; one per station on a udpin mirror)."""
        if not self.buf:
            return
        data = bytes(self.buf)
        self.buf.clear()
        tr = self.transport
        try:
            if self._udpin:
                for a in self.peers:
                    tr.send(data, a)
            else:
                tr.send(data)
        except LinkError:
            return  # a station that went away must not stop the flight
        self.stats.tx_bytes += len(data)
        self.stats.tx_datagrams += 1

    # -- inbound
    def receive(self) -> list:
        """Parse what the station sent: ``[msg]`` (pymavlink messages, raw bytes in
        ``get_msgbuf()``)."""
        out = []
        try:
            chunks = self.transport.recv()
        except LinkError:
            return out
        for data, addr in chunks:
            if addr is not None and self._udpin and addr not in self.peers:
                self.peers.append(addr)
            mav = self.mav if addr is None else self._parsers.setdefault(addr, self._new_parser())
            try:
                msgs = mav.parse_buffer(data) or []
            except mavlink.MAVError:
                continue
            for m in msgs:
                if m.get_msgId() < 0:
                    continue
                self.stats.rx_packets += 1
                self.stats.stations.add((m.get_srcSystem(), m.get_srcComponent()))
                out.append(m)
        return out

    @staticmethod
    def _new_parser():
        p = mavlink.MAVLink(None)
        p.robust_parsing = True
        return p

    def summary(self) -> dict:
        s = self.stats
        return {"url": self.spec.url, "links": None if self.spec.links is None else sorted(self.spec.links),
                "commands": "forwarded" if self.allow_commands else "dropped",
                "tx_packets": s.tx_packets, "tx_bytes": s.tx_bytes, "tx_datagrams": s.tx_datagrams,
                "rx_packets": s.rx_packets, "stations": sorted(f"{a}/{b}" for a, b in s.stations),
                "forwarded": dict(sorted(s.forwarded.items())), "dropped": dict(sorted(s.dropped.items())),
                "dropped_total": s.dropped_total, "ignored": s.ignored, "ambiguous": s.ambiguous,
                "no_vehicle": s.no_vehicle}


class MirrorSet:
    """The mirrors of one fleet link, indexed by the fleet link they cover.

    The fleet link calls :meth:`put` for every packet in or out (with the link index),
    :meth:`flush` when it waits, :meth:`on_vehicle` for each new vehicle, and
    :meth:`handle` with a mirror's inbound messages and a ``send(key, raw)`` function that
    writes raw bytes to a vehicle.
    """

    def __init__(self, mirrors: list[Mirror]):
        self.mirrors = list(mirrors)
        self.by_link: dict[int, list[Mirror]] = {}
        self.by_fd: dict[int, Mirror] = {}
        self.vehicles: dict[Mirror, dict[int, list]] = {m: {} for m in self.mirrors}
        self.warnings: list[str] = []

    def __bool__(self) -> bool:
        return bool(self.mirrors)

    def open(self, n_links: int) -> "MirrorSet":
        for m in self.mirrors:
            if m.spec.links is not None and max(m.spec.links) >= n_links:
                raise LinkError(f"--mirror {m.spec.url}: there are only {n_links} links (indices 0-{n_links - 1})")
        opened = []
        try:
            for m in self.mirrors:
                m.open()
                opened.append(m)
                self.by_fd[m.fileno()] = m
        except Exception:
            for m in opened:
                m.close()
            raise
        for i in range(n_links):
            self.by_link[i] = [m for m in self.mirrors if m.covers(i)]
        return self

    def close(self) -> None:
        for m in self.mirrors:
            try:
                m.close()
            except Exception:  # pragma: no cover
                pass
        self.by_fd = {}

    def put(self, link: int, pkt) -> None:
        for m in self.by_link.get(link, ()):
            m.put(pkt)

    def flush(self) -> None:
        for m in self.mirrors:
            if m.buf:
                m.flush()

    def on_vehicle(self, key) -> None:
        """A new vehicle ``key`` (VehicleKey) was heard: note which mirrors cover it; warn once
        when a mirror now covers two vehicles with the same system id."""
        for m in self.by_link.get(key.link, ()):
            same = self.vehicles[m].setdefault(key.sysid, [])
            same.append(key)
            if len(same) == 2:
                self.warnings.append(
                    f"mirror {m.spec.url}: system id {key.sysid} is on links {same[0].link} and {same[1].link}; "
                    "the ground station sees them as one vehicle (give one --mirror per network with ?links=)")

    def handle(self, m: Mirror, msgs: list, send) -> None:
        """Apply the command policy to ``msgs`` from mirror ``m``; forward with ``send(key, raw)``."""
        vs = self.vehicles[m]
        st = m.stats
        for msg in msgs:
            what, name = classify(msg, m.allow_commands, vs)
            if what == "ignore":
                st.ignored += 1
                continue
            if what == "drop":
                st.dropped[name] = st.dropped.get(name, 0) + 1
                continue
            tgt = target_of(msg)
            if tgt == 0:
                keys = [k for ks in vs.values() for k in ks]
            else:
                keys = vs.get(tgt, [])
                if len(keys) > 1:
                    st.ambiguous += 1
                    continue
            if not keys:
                st.no_vehicle += 1
                continue
            raw = msg.get_msgbuf()
            for k in keys:
                send(k, raw)
            st.forwarded[name] = st.forwarded.get(name, 0) + 1

    def dropped_total(self) -> int:
        return sum(m.stats.dropped_total for m in self.mirrors)

    def summary(self) -> list:
        return [m.summary() for m in self.mirrors]
