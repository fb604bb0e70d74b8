"""Fast, batched MAVLink 2 encoder (byte-for-byte identical to pymavlink's).

pymavlink builds one Python object per message and packs it field by field; at PX4's onboard
rates (~350 messages/s per vehicle) that is too slow for hundreds of vehicles. This module
derives, once per message type, a numpy structured dtype that *is* the MAVLink wire layout
(fields in pymavlink's ``ordered_fieldnames`` order, little endian, packed) and the message's
CRC_EXTRA, both taken from pymavlink's generated classes. A batch of payloads for many vehicles
is filled with vectorised numpy assignments, and one numba kernel writes header, truncated
payload (MAVLink 2 trailing-zero truncation, as pymavlink does), X.25 CRC and sequence number
into per-vehicle datagram buffers (:class:`Outbox`).

Signing (MAVLink 2, message_signing.md) is appended per packet in Python (hashlib sha256);
it is only used for small fleets.

Shapes: ``rows`` (m,) int vehicle indices; payload record arrays (m,); ``Outbox.buf`` (n, CAP)
uint8, ``Outbox.fill`` (n,) int64 bytes used, ``Outbox.seq`` (n,) uint8 next sequence number.
"""

from __future__ import annotations

import hashlib
import re
import struct

import numba
import numpy as np
from pymavlink.dialects.v20 import common as mavlink

__all__ = ["Layout", "layout", "Outbox", "x25crc", "DATAGRAM_MAX", "sign_packet"]

#: Datagram payload limit; PX4 also packs several messages per UDP datagram, up to ~MTU.
DATAGRAM_MAX = 1472
_PACKET_MAX = 10 + 255 + 2 + 13

_STRUCT_TO_NP = {
    "B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4",
    "Q": "<u8", "q": "<i8", "f": "<f4", "d": "<f8", "c": "S1",
}
_TOKEN = re.compile(r"(\d*)([a-zA-Z])")


class Layout:
    """Wire layout of one MAVLink message type.

    Attributes: ``msgid``, ``crc_extra``, ``name`` (e.g. "ATTITUDE"), ``dtype`` (numpy structured
    dtype whose bytes are the untruncated payload), ``cls`` (the pymavlink message class).
    """

    def __init__(self, cls):
        self.cls = cls
        self.msgid = int(cls.id)
        self.crc_extra = int(cls.crc_extra)
        self.name = cls.msgname
        fmt = cls.unpacker.format
        if isinstance(fmt, bytes):
            fmt = fmt.decode()
        tokens = _TOKEN.findall(fmt.lstrip("<"))
        names = list(cls.ordered_fieldnames)
        if len(tokens) != len(names):
            raise ValueError(f"cannot map {self.name} format {fmt!r} onto its fields")
        fields = []
        for (count, code), fname in zip(tokens, names):
            count = int(count) if count else 1
            if code == "s":
                fields.append((fname, f"S{count}"))
            elif count == 1:
                fields.append((fname, _STRUCT_TO_NP[code]))
            else:
                fields.append((fname, _STRUCT_TO_NP[code], (count,)))
        self.dtype = np.dtype(fields)
        if self.dtype.itemsize != cls.unpacker.size:
            raise ValueError(f"{self.name}: dtype size {self.dtype.itemsize} != {cls.unpacker.size}")

    def empty(self, m: int) -> np.ndarray:
        """A zeroed (m,) record array to fill field by field."""
        return np.zeros(m, dtype=self.dtype)


_LAYOUTS: dict[str, Layout] = {}


def layout(name: str) -> Layout:
    """Layout for a message by MAVLink name (``"ATTITUDE"``), cached."""
    lay = _LAYOUTS.get(name)
    if lay is None:
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
        lay = _LAYOUTS[name] = Layout(cls)
    return lay


@numba.njit(cache=True, nogil=True)
def _crc_accumulate(byte, crc):
    tmp = (byte ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@numba.njit(cache=True, nogil=True)
def _x25(data):
    crc = 0xFFFF
    for i in range(data.shape[0]):
        crc = _crc_accumulate(np.int64(data[i]), crc)
    return crc


def x25crc(data: bytes) -> int:
    """MAVLink's X.25 CRC (crc_accumulate over ``data``, init 0xFFFF)."""
    return int(_x25(np.frombuffer(bytes(data), dtype=np.uint8)))


@numba.njit(cache=True, nogil=True)
def _emit(buf, fill, seq, sysid, rows, payload, compid, msgid, crc_extra, incompat, reserve,
          starts, lens):
    """Append one packet per row; returns nothing, writes starts/lens (packet without signature)."""
    m = rows.shape[0]
    plen_full = payload.shape[1]
    for k in range(m):
        r = rows[k]
        plen = plen_full
        while plen > 1 and payload[k, plen - 1] == 0:
            plen -= 1
        pos = fill[r]
        buf[r, pos] = 0xFD
        buf[r, pos + 1] = plen
        buf[r, pos + 2] = incompat
        buf[r, pos + 3] = 0
        buf[r, pos + 4] = seq[r]
        buf[r, pos + 5] = sysid[r]
        buf[r, pos + 6] = compid
        buf[r, pos + 7] = msgid & 0xFF
        buf[r, pos + 8] = (msgid >> 8) & 0xFF
        buf[r, pos + 9] = (msgid >> 16) & 0xFF
        for j in range(plen):
            buf[r, pos + 10 + j] = payload[k, j]
        crc = 0xFFFF
        for j in range(pos + 1, pos + 10 + plen):
            crc = _crc_accumulate(np.int64(buf[r, j]), crc)
        crc = _crc_accumulate(np.int64(crc_extra), crc)
        buf[r, pos + 10 + plen] = crc & 0xFF
        buf[r, pos + 11 + plen] = (crc >> 8) & 0xFF
        seq[r] = (seq[r] + 1) & 0xFF
        starts[k] = pos
        lens[k] = 12 + plen
        fill[r] = pos + 12 + plen + reserve


_EPOCH_2015 = 1420070400.0


def sign_packet(key: bytes, packet: bytes | bytearray | memoryview, link_id: int, timestamp: int) -> bytes:
    """The 13-byte MAVLink 2 signature block for ``packet`` (header..CRC, incompat flag 0x01 set).

    ``timestamp``: units of 10 µs since 2015-01-01 00:00 UTC (48 bits).
    """
    tail = bytes([link_id & 0xFF]) + struct.pack("<Q", timestamp)[:6]
    h = hashlib.sha256()
    h.update(key)
    h.update(bytes(packet))
    h.update(tail)
    return tail + h.digest()[:6]


class Outbox:
    """Per-vehicle outgoing datagram buffers for one kind of link (API or GCS).

    ``buf`` (n, DATAGRAM_MAX) uint8, ``fill`` (n,) bytes pending, ``seq`` (n,) uint8 next MAVLink
    sequence number per vehicle on this link, ``sysid`` (n,) uint8 source system ids.
    ``flush_rows(rows, send)`` calls ``send(row, memoryview)`` for each non-empty row and empties it.
    With ``signing_key`` every packet is signed (link id ``link_id``), timestamps strictly increasing.
    """

    def __init__(self, sysid: np.ndarray, compid: int = 1, signing_key: bytes | None = None,
                 link_id: int = 0, time_fn=None):
        n = len(sysid)
        self.n = n
        self.buf = np.zeros((n, DATAGRAM_MAX), dtype=np.uint8)
        self.fill = np.zeros(n, dtype=np.int64)
        self.seq = np.zeros(n, dtype=np.uint8)
        self.sysid = np.asarray(sysid, dtype=np.uint8)
        self.compid = int(compid)
        self.key = signing_key
        self.link_id = int(link_id)
        self._sign_ts = np.zeros(n, dtype=np.int64)
        import time as _time
        self._time_fn = time_fn or _time.time
        self.packets = 0
        self.on_full = None  # callable(rows) -> flushes these rows; set by the owner

    def _signing_timestamp(self, r: int) -> int:
        now = int((self._time_fn() - _EPOCH_2015) * 1e5)
        ts = max(now, int(self._sign_ts[r]) + 1)
        self._sign_ts[r] = ts
        return ts

    def add(self, lay: Layout, rows: np.ndarray, rec: np.ndarray) -> None:
        """Append message ``lay`` with payload records ``rec`` (m,) for vehicles ``rows`` (m,)."""
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        m = rows.shape[0]
        if m == 0:
            return
        if rec.shape[0] != m:
            raise ValueError(f"{lay.name}: {rec.shape[0]} payloads for {m} rows")
        full = self.fill[rows] + _PACKET_MAX > DATAGRAM_MAX
        if full.any():
            if self.on_full is None:
                raise RuntimeError("outbox full and no flush handler")
            self.on_full(rows[full])
        payload = np.ascontiguousarray(rec).view(np.uint8).reshape(m, lay.dtype.itemsize)
        starts = np.empty(m, dtype=np.int64)
        lens = np.empty(m, dtype=np.int64)
        signed = self.key is not None
        _emit(self.buf, self.fill, self.seq, self.sysid, rows, payload, self.compid, lay.msgid,
              lay.crc_extra, 1 if signed else 0, 13 if signed else 0, starts, lens)
        self.packets += m
        if signed:
            for k in range(m):
                r = int(rows[k])
                s, L = int(starts[k]), int(lens[k])
                sig = sign_packet(self.key, self.buf[r, s:s + L].tobytes(), self.link_id,
                                  self._signing_timestamp(r))
                self.buf[r, s + L:s + L + 13] = np.frombuffer(sig, dtype=np.uint8)

    def add_one(self, lay: Layout, row: int, **fields) -> None:
        """Append a single message for vehicle ``row``; fields by MAVLink name (strings as bytes or str)."""
        rec = lay.empty(1)
        for k, v in fields.items():
            if isinstance(v, str):
                v = v.encode()
            rec[k] = v
        self.add(lay, np.array([row], dtype=np.int64), rec)

    def take(self, r: int) -> bytes:
        """Pending bytes of vehicle ``r`` (and empty its buffer)."""
        f = int(self.fill[r])
        data = self.buf[r, :f].tobytes()
        self.fill[r] = 0
        return data
