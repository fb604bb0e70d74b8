"""Re-stream a tlog over MAVLink with its original timing, ``--speed K`` times faster.

Every valid packet (CRC-checked or of an unknown id; garbage and CRC failures are not sent) is
sent in file order, packet k at wall time ``start + (ts_k - ts_0) / K`` on the injected clock
(``now() -> s``, ``sleep(s)``; wall clock by default), so a ground station (QGroundControl,
MAVProxy, ``fleetctl`` itself) sees the flight as if live. Links are the project's transports
(``fleetctl.link.transport``: ``udpout://HOST:PORT`` to a listening ground station, ``udpin://``
to wait for one to speak first, ``tcp://``, ``serial://``). Memory is one reader chunk.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from fleetctl.errors import LinkError, UsageError
from fleetctl.logs.tlog_reader import TlogReader


class WallClock:
    """``now()`` monotonic seconds, ``sleep(s)``."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, s: float) -> None:
        if s > 0:
            time.sleep(s)


@dataclass
class StreamStats:
    """What :func:`stream_tlog` did: packets/bytes sent, log span [s], wall time [s] and the
    largest lateness of a packet behind its schedule [s]."""

    packets: int = 0
    bytes: int = 0
    log_span_s: float = 0.0
    wall_s: float = 0.0
    max_late_s: float = 0.0
    skipped_line: str = ""

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def stream_tlog(path, url: str, speed: float = 1.0, *, clock=None, transport=None, wait_peer_s: float = 30.0,
                progress=None, chunk_bytes: int = 1 << 20) -> StreamStats:
    """Send the packets of the tlog at ``path`` to ``url`` with their timing divided by ``speed``.

    Args:
        url: link URL (see module docstring); ignored when ``transport`` is given.
        speed: K > 0; 1 = real time.
        clock: injected clock (default :class:`WallClock`).
        transport: an opened-or-not :class:`~fleetctl.link.transport.Transport` (tests).
        wait_peer_s: for ``udpin://``, how long to wait for a ground station to speak first.
    Raises:
        UsageError for a bad speed; LinkError when the link cannot be opened.
    """
    if not (speed > 0) or speed == float("inf"):
        raise UsageError(f"--speed: must be a positive number, got {speed}")
    clock = clock or WallClock()
    if transport is None:
        from fleetctl.link.transport import make_transport, parse_link

        specs = parse_link(url)
        if len(specs) != 1:
            raise UsageError(f"--stream {url}: give exactly one link")
        transport = make_transport(specs[0])
    if getattr(transport, "sock", None) is None and getattr(transport, "port", None) is None:
        transport.open()
    st = StreamStats()
    try:
        if getattr(transport, "default_addr", True) is None:  # udpin: wait for the peer
            t_end = clock.now() + wait_peer_s
            while transport.default_addr is None:
                transport.recv()
                if clock.now() > t_end:
                    raise LinkError(f"--stream {url}: no ground station spoke within {wait_peer_s:g} s")
                clock.sleep(0.05)
        reader = TlogReader(path, messages=(), chunk_bytes=chunk_bytes)
        start = None
        ts0 = None
        for b in reader.batches():
            ts = b.ts_us
            off, ln = b.offset, b.length
            raw = b.buf
            for k in range(ts.shape[0]):
                t_log = int(ts[k])
                if ts0 is None:
                    ts0, start = t_log, clock.now()
                due = start + (t_log - ts0) * 1e-6 / speed
                wait = due - clock.now()
                if wait > 0.0005:
                    clock.sleep(wait)
                else:
                    st.max_late_s = max(st.max_late_s, -wait)
                o = int(off[k])
                pkt = raw[o : o + int(ln[k])].tobytes()
                transport.send(pkt)
                st.packets += 1
                st.bytes += len(pkt)
                st.log_span_s = (t_log - ts0) * 1e-6
            if hasattr(transport, "recv"):
                transport.recv()  # drain what the ground station sends back
            if progress is not None:
                progress(st.packets, st.log_span_s)
        st.wall_s = (clock.now() - start) if start is not None else 0.0
        st.skipped_line = reader.stats.line()
    finally:
        transport.close()
    return st
