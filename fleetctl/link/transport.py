"""Byte transports for MAVLink links: UDP in/out, TCP client, serial; and link URL parsing.

URLs (MAVSDK style):

====================================  ======================================================
``udpin://HOST:PORT``                 bind and listen; answer each sender at its own address
                                      (PX4 SITL's offboard link: vehicle i sends to 14540+i)
``udpout://HOST:PORT``                send to HOST:PORT from an ephemeral port (we speak first)
``tcp://HOST:PORT``                   TCP client (PX4 SITL's TCP port, mavlink-router)
``serial:///dev/ttyUSB0:57600``       serial port at a baud rate (pyserial)
``px4-sitl:N``                        shorthand for N links ``udpin://0.0.0.0:14540+i``
``px4-sitl:N@BASE``                   the same from port BASE
====================================  ======================================================

Several MAVLink networks: ``NET=URL`` (or ``NET+OFFSET=URL``) puts the links of URL in the
network NET, which has its own system ids (1-254) and an id offset giving fleet-wide vehicle
numbers (``offset + sysid``; default 254·k for the k-th network, so numbers never collide).
:func:`parse_networks` parses the ``--connect`` values into :class:`NetworkSpec` groups: values
without a name are one unnamed network (a single-network fleet, as before).

A transport is a non-blocking byte pipe with ``fileno()`` for ``select``; ``recv()`` returns a
list of ``(bytes, addr)`` chunks (``addr`` None for streams) and ``send(buf, addr)`` writes one
packet (``addr`` None = the link's default peer). Constructors never open anything; ``open()``
does and raises :class:`~fleetctl.errors.LinkError` with one clear line on failure.
"""

from __future__ import annotations

import errno
import os
import re
import socket
from dataclasses import dataclass

from fleetctl.errors import LinkError

UDP_MAX = 65535


@dataclass(frozen=True)
class LinkSpec:
    """A parsed link URL. ``kind`` in {"udpin", "udpout", "tcp", "serial"}."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def url(self) -> str:
        if self.kind == "serial":
            return f"serial://{self.device}:{self.baud}"
        return f"{self.kind}://{self.host}:{self.port}"


#: largest system id of a vehicle on one network (255 is reserved for ground stations)
MAX_SYSID = 254

_NET = re.compile(r"^(?P<name>[A-Za-z][A-Za-z0-9_-]{0,31})(?:\+(?P<offset>\d{1,6}))?=(?P<url>.*)$")


@dataclass(frozen=True)
class NetworkSpec:
    """One MAVLink network: a name ("" for the unnamed network of a single-network fleet), the
    id offset of its fleet-wide vehicle numbers (``offset + sysid``) and its links."""

    name: str
    offset: int
    specs: tuple

    @property
    def label(self) -> str:
        return self.name or "default"


def parse_networks(values) -> list[NetworkSpec]:
    """``--connect`` values -> networks, in order. ``URL`` values (no name) form one unnamed
    network; ``NET=URL`` / ``NET+OFFSET=URL`` one network each. Raises LinkError on a duplicate
    name, named and unnamed values mixed, a bad URL, more than :data:`MAX_SYSID` links of a
    ``px4-sitl:N`` in a named network, or overlapping fleet-wide number ranges."""
    named, plain = [], []
    for v in values:
        m = _NET.match(v.strip())
        if m:
            named.append((m.group("name"), m.group("offset"), m.group("url"), v))
        elif "=" in v.split("://")[0]:
            raise LinkError(f"--connect {v}: bad network name (NET=URL, NET a letter then letters, digits, _ or -)")
        else:
            plain.append(v)
    if named and plain:
        raise LinkError(f"--connect {plain[0]}: name its network (NET=URL) like the other --connect values")
    if not named:
        specs = [s for u in plain for s in parse_link(u)]
        return [NetworkSpec("", 0, tuple(specs))] if specs else []
    nets, seen = [], set()
    for k, (name, off, url, raw) in enumerate(named):
        if name in seen:
            raise LinkError(f"--connect {raw}: network {name} given twice (one --connect per network)")
        seen.add(name)
        try:
            specs = parse_link(url)
        except LinkError as e:
            raise LinkError(f"network {name}: {e}") from None
        if len(specs) > MAX_SYSID:
            raise LinkError(f"--connect {raw}: {len(specs)} vehicles on network {name}, at most {MAX_SYSID} "
                            "per MAVLink network (split the fleet into several networks)")
        nets.append(NetworkSpec(name, int(off) if off is not None else MAX_SYSID * k, tuple(specs)))
    rng = sorted((n.offset + 1, n.offset + MAX_SYSID, n.name) for n in nets)
    for (a0, a1, na), (b0, b1, nb) in zip(rng, rng[1:]):
        if b0 <= a1:
            raise LinkError(f"--connect: networks {na} and {nb} overlap in fleet-wide vehicle numbers "
                            f"({a0}-{a1} and {b0}-{b1}): give offsets at least {MAX_SYSID} apart (NET+OFFSET=URL)")
    return nets


_HOSTPORT = re.compile(r"^(?P<host>[^:/]*):(?P<port>\d{1,5})$")


def parse_link(url: str) -> list[LinkSpec]:
    """Parse one ``--connect`` value into one or more :class:`LinkSpec` (``px4-sitl:N`` expands).

    Raises LinkError naming the bad URL and the accepted forms.
    """
    u = url.strip()
    forms = "udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT, serial://DEVICE:BAUD or px4-sitl:N"
    m = re.match(r"^px4-sitl:(\d+)(?:@(\d+))?$", u)
    if m:
        n = int(m.group(1))
        base = int(m.group(2) or 14540)
        if not 1 <= n <= 1000 or base + n - 1 > 65535:
            raise LinkError(f"--connect {url}: px4-sitl:N needs 1 <= N <= 1000")
        return [LinkSpec("udpin", "0.0.0.0", base + i) for i in range(n)]
    m = re.match(r"^(udpin|udpout|udp|tcp|serial)://(.*)$", u)
    if not m:
        raise LinkError(f"--connect {url}: unknown link form (use {forms})")
    kind, rest = m.group(1), m.group(2)
    if kind == "udp":
        kind = "udpin"
    if kind == "serial":
        dev, _, baud = rest.rpartition(":")
        if not dev or not baud.isdigit():
            raise LinkError(f"--connect {url}: serial links are serial://DEVICE:BAUD, e.g. serial:///dev/ttyUSB0:57600")
        return [LinkSpec("serial", device=dev, baud=int(baud))]
    hp = _HOSTPORT.match(rest)
    if not hp or not 0 < int(hp.group("port")) <= 65535:
        raise LinkError(f"--connect {url}: expected {kind}://HOST:PORT with a port in 1..65535")
    host = hp.group("host") or ("0.0.0.0" if kind == "udpin" else "127.0.0.1")
    return [LinkSpec(kind, host, int(hp.group("port")))]


class Transport:
    """Base class; see module docstring."""

    spec: LinkSpec
    stream = False

    def open(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def fileno(self) -> int:  # pragma: no cover - interface
        raise NotImplementedError

    def recv(self) -> list[tuple[bytes, object]]:  # pragma: no cover - interface
        raise NotImplementedError

    def send(self, buf: bytes, addr=None) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError


class UdpTransport(Transport):
    """UDP socket. ``udpin`` binds HOST:PORT and replies to senders; ``udpout`` sends to HOST:PORT."""

    def __init__(self, spec: LinkSpec):
        self.spec = spec
        self.sock: socket.socket | None = None
        self.default_addr = None if spec.kind == "udpin" else (spec.host, spec.port)

    def open(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        except OSError:  # pragma: no cover - platform limits
            pass
        try:
            if self.spec.kind == "udpin":
                s.bind((self.spec.host, self.spec.port))
            else:
                s.bind(("0.0.0.0", 0))
                self.default_addr = (socket.gethostbyname(self.spec.host), self.spec.port)
        except OSError as e:
            s.close()
            why = "port already in use (another ground station or fleetctl running?)" if e.errno == errno.EADDRINUSE else e.strerror
            raise LinkError(f"--connect {self.spec.url}: cannot open: {why}") from None
        s.setblocking(False)
        self.sock = s

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv(self):
        out = []
        sock = self.sock
        for _ in range(256):
            try:
                data, addr = sock.recvfrom(UDP_MAX)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP from a udpout peer not yet listening
                continue
            out.append((data, addr))
            if self.default_addr is None:
                self.default_addr = addr
        return out

    def send(self, buf: bytes, addr=None) -> None:
        addr = addr or self.default_addr
        if addr is None or self.sock is None:
            return  # udpin: nobody has spoken yet
        try:
            self.sock.sendto(buf, addr)
        except (BlockingIOError, ConnectionRefusedError, InterruptedError):
            pass  # best effort, like a radio link
        except OSError as e:  # pragma: no cover - network down
            if e.errno not in (errno.ENETUNREACH, errno.EHOSTUNREACH, errno.ENOBUFS):
                raise

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class TcpTransport(Transport):
    """TCP client stream."""

    stream = True

    def __init__(self, spec: LinkSpec):
        self.spec = spec
        self.sock: socket.socket | None = None

    def open(self) -> None:
        try:
            s = socket.create_connection((self.spec.host, self.spec.port), timeout=3.0)
        except OSError as e:
            raise LinkError(f"--connect {self.spec.url}: cannot connect: {e.strerror or e}") from None
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.setblocking(False)
        self.sock = s

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv(self):
        try:
            data = self.sock.recv(UDP_MAX)
        except (BlockingIOError, InterruptedError):
            return []
        if not data:
            raise LinkError(f"--connect {self.spec.url}: connection closed by the vehicle")
        return [(data, None)]

    def send(self, buf: bytes, addr=None) -> None:
        try:
            self.sock.sendall(buf)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as e:
            raise LinkError(f"--connect {self.spec.url}: send failed: {e.strerror or e}") from None

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


class SerialTransport(Transport):
    """Serial port via pyserial (a dependency; the import is lazy so a broken install gives one line)."""

    stream = True

    def __init__(self, spec: LinkSpec):
        self.spec = spec
        self.port = None

    def open(self) -> None:
        try:
            import serial  # type: ignore
        except ImportError:
            raise LinkError(f"--connect {self.spec.url}: serial links need pyserial (pip install pyserial)") from None
        if not os.path.exists(self.spec.device):
            raise LinkError(f"--connect {self.spec.url}: no such device {self.spec.device}")
        try:
            self.port = serial.Serial(self.spec.device, self.spec.baud, timeout=0, write_timeout=0)
        except Exception as e:  # serial.SerialException
            raise LinkError(f"--connect {self.spec.url}: cannot open: {e}") from None

    def fileno(self) -> int:
        return self.port.fileno()

    def recv(self):
        n = self.port.in_waiting
        return [(self.port.read(n), None)] if n else []

    def send(self, buf: bytes, addr=None) -> None:
        try:
            self.port.write(buf)
        except Exception:  # write timeout: drop like a radio
            pass

    def close(self) -> None:
        if self.port is not None:
            self.port.close()
            self.port = None


def make_transport(spec: LinkSpec) -> Transport:
    if spec.kind in ("udpin", "udpout"):
        return UdpTransport(spec)
    if spec.kind == "tcp":
        return TcpTransport(spec)
    return SerialTransport(spec)
