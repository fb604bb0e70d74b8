"""Telemetry log writer (``.tlog``): every MAVLink packet, both directions, as flown.

Format (QGroundControl ``MAVLinkProtocol.cc``, pymavlink ``mavutil.mavlogfile``): a plain
sequence of records, each an 8-byte big-endian unsigned integer of microseconds since the Unix
epoch (wall clock) followed by one raw MAVLink packet (v1 or v2, signed or not). pymavlink,
MAVProxy and QGroundControl read and replay it: ``mavutil.mavlink_connection("flight.tlog")``.

The writer buffers in memory and flushes to the OS every ``flush_s`` seconds (default
0.5 s) when its owner calls :meth:`TlogWriter.maybe_flush` while idle (the run loop's link does
between ticks, so no flush lands inside a tick), else from ``write`` after 2·``flush_s``, and
on close, so a crash or SIGKILL loses at most the last flush interval. It is not
thread-safe on purpose: the run loop is single-threaded.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path

_TS = struct.Struct(">Q")


class TlogWriter:
    """Append-only tlog writer. ``open()`` creates the file; ``write(packet)`` logs one packet.

    Args:
        path: file to create (parent directories are created).
        flush_s: maximum time between flushes to the OS [s, wall clock].
    """

    def __init__(self, path: str | Path, flush_s: float = 0.5):
        self.path = Path(path)
        self.flush_s = float(flush_s)
        self._f = None
        self._buf: list[bytes] = []
        self._last_flush = 0.0
        self.packets = 0
        self.bytes = 0

    def open(self) -> "TlogWriter":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._last_flush = time.monotonic()
        return self

    @property
    def is_open(self) -> bool:
        return self._f is not None

    def write(self, packet: bytes, t_wall: float | None = None) -> None:
        """Log one raw MAVLink packet with wall time ``t_wall`` [s since epoch] (default now)."""
        if self._f is None:
            return
        us = int((time.time() if t_wall is None else t_wall) * 1e6)
        self._buf.append(_TS.pack(us))
        self._buf.append(bytes(packet))
        self.packets += 1
        self.bytes += 8 + len(packet)
        # the run loop flushes when idle (maybe_flush); this is the fallback when nobody does
        if self.packets & 0xFF == 0 and time.monotonic() - self._last_flush >= 2.0 * self.flush_s:
            self.flush()

    def write_many(self, packets, t_wall: float | None = None) -> None:
        """Log several raw packets with one wall time ``t_wall`` [s since epoch] (default now):
        the setpoints of one tick."""
        if self._f is None or not packets:
            return
        ts = _TS.pack(int((time.time() if t_wall is None else t_wall) * 1e6))
        buf = self._buf
        n0 = self.packets
        for p in packets:
            buf.append(ts)
            buf.append(p)
            self.bytes += 8 + len(p)
        self.packets += len(packets)
        if (n0 >> 8) != (self.packets >> 8) and time.monotonic() - self._last_flush >= 2.0 * self.flush_s:
            self.flush()

    def maybe_flush(self) -> None:
        """Flush if the flush interval has passed (call from idle loops)."""
        if self._f is not None and self._buf and time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if self._f is None:
            return
        if self._buf:
            self._f.write(b"".join(self._buf))
            self._buf.clear()
        self._f.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if self._f is not None:
            self.flush()
            self._f.close()
            self._f = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
