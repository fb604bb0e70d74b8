"""UDP MAVLink links of the fleet, with fault injection (loss, latency, jitter, outages).

One :class:`LinkSet` per link kind: ``"api"`` (vehicle i sends from local port
``local_ports[i]`` to ``peers[i]``, PX4 "onboard" mode) and ``"gcs"`` (all vehicles send to
the ground station port, PX4 "normal" mode). Like PX4, each vehicle answers the address its peer
last spoke from. Sockets are non-blocking and are polled by the fleet's single loop thread
through a ``selectors`` selector; the link never blocks and never raises on bad input.

Faults (:class:`LinkFault`, per vehicle and link, all times on the simulated clock, seconds):
``loss`` probability per datagram and direction; ``latency_s`` + uniform jitter
``[0, jitter_s]`` delay per datagram and direction; ``down`` list of ``(t_from, t_until)``
windows in which everything is dropped.
"""

from __future__ import annotations

import heapq
import itertools
import selectors
import socket
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from .packer import Outbox

__all__ = ["LinkFault", "LinkSet", "MAX_DATAGRAMS_PER_POLL"]

#: At most this many datagrams are read from one socket per loop iteration (flood protection:
#: a flooded vehicle cannot starve the others; the kernel drops the excess).
MAX_DATAGRAMS_PER_POLL = 64
_RECV_SIZE = 65536


@dataclass
class LinkFault:
    """Fault state of one vehicle on one link (see module docstring)."""

    loss: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    down: list = field(default_factory=list)

    def is_down(self, t: float) -> bool:
        return any(a <= t < b for a, b in self.down)

    @property
    def delays(self) -> bool:
        return self.latency_s > 0 or self.jitter_s > 0


class LinkSet:
    """The n sockets of one link kind, their parsers, outbox, faults and counters.

    Counters (n,) int64: ``rx_datagrams``, ``rx_messages``, ``rx_bad`` (bytes that did not
    parse, CRC errors, truncated frames), ``rx_bad_signature`` (unsigned or wrongly signed while
    signing is on), ``rx_fault_dropped``, ``tx_datagrams``, ``tx_fault_dropped``, ``tx_errors``.
    """

    def __init__(self, kind: str, sysids: np.ndarray, local_ports: list[int], peers: list[tuple],
                 bind_host: str, signing_key: bytes | None, rng: np.random.Generator,
                 link_id: int, unsigned_ok: frozenset = frozenset()):
        self.kind = kind
        self.n = len(local_ports)
        self.local_ports = list(local_ports)
        self.peers = list(peers)
        self.bind_host = bind_host
        self.rng = rng
        self.socks: list[socket.socket | None] = [None] * self.n
        self.outbox = Outbox(sysids, compid=1, signing_key=signing_key, link_id=link_id)
        self.outbox.on_full = self._flush_rows_now
        self.faults = [LinkFault() for _ in range(self.n)]
        self.faulty = np.zeros(self.n, dtype=bool)
        self.parsers = []
        for i in range(self.n):
            p = mavlink.MAVLink(None, srcSystem=int(sysids[i]), srcComponent=1)
            p.robust_parsing = True
            if signing_key is not None:
                p.signing.secret_key = signing_key
                p.signing.sign_outgoing = False
                p.signing.allow_unsigned_callback = (lambda mav, msgid: msgid in unsigned_ok)
            self.parsers.append(p)
        z = lambda: np.zeros(self.n, dtype=np.int64)  # noqa: E731
        self.rx_datagrams, self.rx_messages, self.rx_bad, self.rx_bad_signature = z(), z(), z(), z()
        self.rx_fault_dropped, self.tx_datagrams, self.tx_fault_dropped, self.tx_errors = z(), z(), z(), z()
        self.heard = np.zeros(self.n, dtype=bool)
        self._sendto = [None] * self.n
        self._mv = [memoryview(self.outbox.buf[r]) for r in range(self.n)]
        self.tx_total = 0  # datagrams sent by the fast path (tx_datagrams counts the slow path)
        self._tx_queue: list = []
        self._rx_queue: list = []
        self._count = itertools.count()
        self.t = 0.0

    # ------------------------------------------------------------------ sockets
    def open(self, selector: selectors.BaseSelector) -> None:
        """Bind every vehicle's local port (raises OSError naming the port if it is taken)."""
        for i, port in enumerate(self.local_ports):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                s.bind((self.bind_host, port))
            except OSError as exc:
                s.close()
                self.close(selector)
                raise OSError(exc.errno, f"{self.kind} link of vehicle {i}: cannot bind UDP "
                                         f"{self.bind_host}:{port}: {exc.strerror}") from None
            s.setblocking(False)
            self.socks[i] = s
            self._sendto[i] = s.sendto
            selector.register(s, selectors.EVENT_READ, (self, i))

    def close(self, selector: selectors.BaseSelector | None = None) -> None:
        for i, s in enumerate(self.socks):
            if s is None:
                continue
            if selector is not None:
                try:
                    selector.unregister(s)
                except (KeyError, ValueError):
                    pass
            s.close()
            self.socks[i] = None
            self._sendto[i] = None

    def set_fault(self, i: int, **kw) -> None:
        f = self.faults[i]
        for k, v in kw.items():
            if k == "down":
                f.down.append(v)
            else:
                setattr(f, k, v)
        self.faulty[i] = f.loss > 0 or f.delays or bool(f.down)

    # ------------------------------------------------------------------ receive
    def receive(self, i: int, t: float) -> list[tuple[int, tuple, bytes]]:
        """Read pending datagrams of vehicle i; returns ``(i, addr, data)`` ready now (faults applied)."""
        s = self.socks[i]
        out = []
        if s is None:
            return out
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = s.recvfrom(_RECV_SIZE)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.tx_errors[i] += 1  # e.g. ICMP port unreachable reported on the socket
                continue
            if self.faulty[i]:
                f = self.faults[i]
                if f.is_down(t) or (f.loss > 0 and self.rng.random() < f.loss):
                    self.rx_fault_dropped[i] += 1
                    continue
                if f.delays:
                    at = t + f.latency_s + f.jitter_s * self.rng.random()
                    heapq.heappush(self._rx_queue, (at, next(self._count), i, addr, data))
                    continue
            out.append((i, addr, data))
        return out

    def due_received(self, t: float) -> list[tuple[int, tuple, bytes]]:
        """Delayed incoming datagrams whose time has come."""
        out = []
        q = self._rx_queue
        while q and q[0][0] <= t:
            _, _, i, addr, data = heapq.heappop(q)
            out.append((i, addr, data))
        return out

    def parse(self, i: int, addr: tuple, data: bytes) -> list:
        """Parse one datagram of vehicle i into pymavlink messages; learns the peer address.

        Bad bytes are counted in ``rx_bad`` / ``rx_bad_signature`` and never raise."""
        self.rx_datagrams[i] += 1
        self.peers[i] = addr
        self.heard[i] = True
        p = self.parsers[i]
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input even in robust mode
            self.rx_bad[i] += 1
            p.buf = bytearray()
            p.buf_index = 0
            return []
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                if "signature" in str(getattr(m, "reason", "")).lower():
                    self.rx_bad_signature[i] += 1
                else:
                    self.rx_bad[i] += 1
                continue
            good.append(m)
        self.rx_messages[i] += len(good)
        return good

    # ------------------------------------------------------------------ send
    def _send(self, i: int, data) -> None:
        s = self.socks[i]
        if s is None:
            return
        try:
            s.sendto(data, self.peers[i])
            self.tx_datagrams[i] += 1
        except (BlockingIOError, InterruptedError):
            self.tx_errors[i] += 1
        except OSError:
            self.tx_errors[i] += 1

    def _flush_rows_now(self, rows) -> None:
        for r in rows:
            self._flush_one(int(r), self.t)

    def _flush_one(self, i: int, t: float) -> None:
        ob = self.outbox
        f = int(ob.fill[i])
        if f == 0:
            return
        if self.faulty[i]:
            data = ob.buf[i, :f].tobytes()
            ob.fill[i] = 0
            fault = self.faults[i]
            if fault.is_down(t) or (fault.loss > 0 and self.rng.random() < fault.loss):
                self.tx_fault_dropped[i] += 1
                return
            if fault.delays:
                at = t + fault.latency_s + fault.jitter_s * self.rng.random()
                heapq.heappush(self._tx_queue, (at, next(self._count), i, data))
                return
            self._send(i, data)
            return
        self._send(i, ob.buf[i, :f])
        ob.fill[i] = 0

    def flush(self, t: float, muted: np.ndarray) -> None:
        """Send every vehicle's pending datagram (``muted`` (n,) bool: silent/dead, discarded)."""
        self.t = t
        ob = self.outbox
        fill = ob.fill
        rows = np.flatnonzero(fill)
        if rows.size:
            m = muted[rows]
            if m.any():
                fill[rows[m]] = 0
                rows = rows[~m]
            f = self.faulty[rows]
            if f.any():
                for r in rows[f].tolist():
                    self._flush_one(r, t)
                rows = rows[~f]
            # fast path: one sendto per vehicle with pending bytes, no per-row numpy indexing
            sendto, mv, peers = self._sendto, self._mv, self.peers
            lens = fill[rows].tolist()
            fill[rows] = 0
            sent = 0
            for r, n_bytes in zip(rows.tolist(), lens):
                try:
                    sendto[r](mv[r][:n_bytes], peers[r])
                    sent += 1
                except OSError:
                    self.tx_errors[r] += 1
            self.tx_total += sent
        q = self._tx_queue
        while q and q[0][0] <= t:
            _, _, i, data = heapq.heappop(q)
            if not muted[i]:
                self._send(i, data)
