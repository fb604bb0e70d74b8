"""Fast, streaming, fault-tolerant reader of MAVLink telemetry logs (``.tlog``).

A tlog is a sequence of records: an 8-byte big-endian uint64 timestamp [µs since 1970] followed
by one raw MAVLink 1 (magic 0xFE) or MAVLink 2 (magic 0xFD) packet (QGroundControl
MAVLinkProtocol.cc, pymavlink mavutil; see ``docs/DESIGN.md`` "Mission record").

The reader works on fixed-size chunks of the file (memory is bounded by ``chunk_bytes`` whatever
the log's length). A numba kernel frames every record of a chunk, checks the X.25 CRC (with the
message's CRC_EXTRA) of every packet whose id is known to the ``all`` dialect, and resynchronises
byte by byte after garbage. Only the messages asked for are decoded, by gathering their payloads
into a zero-padded ``(M, L)`` byte matrix (MAVLink 2 trims trailing zeros) and viewing it as a
numpy structured dtype built from pymavlink's wire layout, so decoding is vectorised.

What was skipped, and why, is counted in :class:`SkipStats`:

- ``garbage``: bytes that were not the start of a plausible record (resynchronisation),
- ``crc``: packets whose checksum failed (their bytes are then rescanned, as garbage),
- ``unknown_id``: well-framed packets of an id the dialect does not know (CRC not checkable;
  kept as records, never decoded),
- ``truncated``: the last record cut in the middle of a packet.

A record is plausible when its timestamp is within one hour of the previous good record (the
first one: between 2001 and 2100, or any time if its CRC is good).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
from numba import njit

try:  # the widest dialect knows the most CRC_EXTRA values
    from pymavlink.dialects.v20 import all as _dialect
except Exception:  # pragma: no cover - older pymavlink
    from pymavlink.dialects.v20 import common as _dialect

MAX_ID = 1 << 16  # ids >= 65536 exist only in test dialects; they count as unknown

#: messages decoded by default (what replay needs)
DEFAULT_MESSAGES = (
    "HEARTBEAT",
    "ATTITUDE",
    "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT",
    "SET_POSITION_TARGET_LOCAL_NED",
    "POSITION_TARGET_LOCAL_NED",
    "HOME_POSITION",
    "GPS_GLOBAL_ORIGIN",
)

_STRUCT_TO_NP = {
    "B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4",
    "Q": "<u8", "q": "<i8", "f": "<f4", "d": "<f8", "c": "S1",
}


def _build_tables():
    crc_extra = np.zeros(MAX_ID, dtype=np.uint8)
    known = np.zeros(MAX_ID, dtype=np.bool_)
    name_to_id: dict[str, int] = {}
    for mid, cls in _dialect.mavlink_map.items():
        if mid < MAX_ID:
            crc_extra[mid] = cls.crc_extra
            known[mid] = True
        name_to_id[cls.msgname] = mid
    return crc_extra, known, name_to_id


CRC_EXTRA, KNOWN, NAME_TO_ID = _build_tables()


def message_dtype(name: str) -> tuple[int, np.dtype]:
    """(message id, little-endian structured dtype of its full wire payload) from pymavlink.

    Field order is the wire order (``ordered_fieldnames``); array fields become sub-arrays,
    ``char[N]`` fields become ``S{N}``. The dtype's itemsize is the full payload length
    including MAVLink 2 extension fields.
    """
    mid = NAME_TO_ID[name]
    cls = _dialect.mavlink_map[mid]
    fmt = cls.unpacker.format
    fmt = fmt[1:] if fmt[:1] in "<>=!@" else fmt
    codes: list[tuple[int, str]] = []
    k = 0
    while k < len(fmt):
        num = ""
        while fmt[k].isdigit():
            num += fmt[k]
            k += 1
        codes.append((int(num) if num else 1, fmt[k]))
        k += 1
    fields = []
    for fname, (count, code) in zip(cls.ordered_fieldnames, codes):
        if code == "s":
            fields.append((fname, f"S{count}"))
        elif count > 1:
            fields.append((fname, _STRUCT_TO_NP[code], (count,)))
        else:
            fields.append((fname, _STRUCT_TO_NP[code]))
    dt = np.dtype(fields)
    assert dt.itemsize == cls.unpacker.size, name
    return mid, dt


@njit(cache=True, nogil=True)
def _crc_ok(buf, start, stop, extra, crc_lo, crc_hi):
    crc = 0xFFFF
    for k in range(start, stop):
        tmp = (buf[k] ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    tmp = (extra ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return (crc & 0xFF) == crc_lo and (crc >> 8) == crc_hi


@njit(cache=True, nogil=True)
def _frame(buf, final, last_ts, crc_extra, known, out_ts, out_off, out_len, out_pay,
           out_plen, out_id, out_sys, out_comp, counters):
    """Frame records of ``buf`` (uint8) from 0.

    Writes per record: timestamp [µs], offset of the magic byte, packet length, payload offset,
    payload length, message id, sysid, compid. ``counters`` (int64[8]) accumulates
    [garbage_bytes, crc_packets, crc_bytes, unknown_packets, truncated_packets, truncated_bytes,
    good_packets, _]. Returns (records written, bytes consumed, last good timestamp).
    Stops early (without consuming) when a record may continue into the next chunk, unless
    ``final``.
    """
    n = buf.shape[0]
    pos = 0
    nrec = 0
    cap = out_ts.shape[0]
    while pos < n and nrec < cap:
        if pos + 9 > n:
            if final:  # a record cut inside its timestamp or magic byte (or trailing garbage)
                if last_ts >= 0:
                    counters[4] += 1
                    counters[5] += n - pos
                else:
                    counters[0] += n - pos
                pos = n
            break
        magic = buf[pos + 8]
        if magic != 0xFE and magic != 0xFD:
            counters[0] += 1
            pos += 1
            continue
        ts = np.int64(0)
        for k in range(8):
            ts = (ts << 8) | np.int64(buf[pos + k])
        if magic == 0xFE:
            hdr = 6
        else:
            hdr = 10
        if pos + 8 + hdr > n:
            if not final:
                break
            if (last_ts >= 0 and abs(ts - last_ts) <= 3600000000) or (
                    last_ts < 0 and ts >= 978307200000000 and ts <= 4102444800000000):
                counters[4] += 1
                counters[5] += n - pos
                pos = n
                break
            counters[0] += 1
            pos += 1
            continue
        plen = np.int64(buf[pos + 9])
        if magic == 0xFE:
            sysid = buf[pos + 11]
            compid = buf[pos + 12]
            mid = np.int64(buf[pos + 13])
            total = hdr + plen + 2
        else:
            incompat = buf[pos + 10]
            if incompat & 0xFE:  # unknown incompatibility flag: not a packet we can read
                counters[0] += 1
                pos += 1
                continue
            sysid = buf[pos + 13]
            compid = buf[pos + 14]
            mid = np.int64(buf[pos + 15]) | (np.int64(buf[pos + 16]) << 8) | (np.int64(buf[pos + 17]) << 16)
            total = hdr + plen + 2
            if incompat & 1:
                total += 13
        if last_ts >= 0:
            plausible = abs(ts - last_ts) <= 3600000000
        else:
            plausible = ts >= 978307200000000 and ts <= 4102444800000000
        is_known = mid < known.shape[0] and known[mid]
        if not plausible and not is_known:
            counters[0] += 1
            pos += 1
            continue
        if pos + 8 + total > n:
            if final:
                if plausible:
                    counters[4] += 1
                    counters[5] += n - pos
                    pos = n
                else:
                    counters[0] += 1
                    pos += 1
                    continue
            break
        p0 = pos + 8
        crc_at = p0 + hdr + plen
        if is_known:
            ok = _crc_ok(buf, p0 + 1, crc_at, crc_extra[mid], buf[crc_at], buf[crc_at + 1])
            if not ok:
                if plausible:
                    counters[1] += 1
                    counters[2] += 8 + total
                counters[0] += 1
                pos += 1
                continue
        else:
            counters[3] += 1
        out_ts[nrec] = ts
        out_off[nrec] = p0
        out_len[nrec] = total
        out_pay[nrec] = p0 + hdr
        out_plen[nrec] = plen
        out_id[nrec] = mid
        out_sys[nrec] = sysid
        out_comp[nrec] = compid
        nrec += 1
        counters[6] += 1
        last_ts = ts
        pos += 8 + total
    return nrec, pos, last_ts


@njit(cache=True, nogil=True)
def _gather(buf, idx, pay, plen, width, out):
    """Copy payloads ``buf[pay[k]:pay[k]+plen[k]]`` for k in idx into zero-padded rows of out."""
    for r in range(idx.shape[0]):
        k = idx[r]
        m = plen[k]
        if m > width:
            m = width
        s = pay[k]
        for j in range(m):
            out[r, j] = buf[s + j]
        for j in range(m, width):
            out[r, j] = 0


@dataclass
class SkipStats:
    """What the reader kept and skipped, and why (counts over the whole file so far)."""

    bytes_total: int = 0
    packets_ok: int = 0
    garbage_bytes: int = 0
    crc_packets: int = 0
    crc_bytes: int = 0
    unknown_id_packets: int = 0
    truncated_packets: int = 0
    truncated_bytes: int = 0

    @property
    def bytes_skipped(self) -> int:
        """Bytes not part of a kept record (garbage, incl. rescanned CRC failures, + truncation)."""
        return self.garbage_bytes + self.truncated_bytes

    @property
    def packets_skipped(self) -> int:
        return self.crc_packets + self.truncated_packets

    def to_dict(self) -> dict:
        return {
            "bytes_total": self.bytes_total,
            "packets_ok": self.packets_ok,
            "packets_skipped": self.packets_skipped,
            "bytes_skipped": self.bytes_skipped,
            "reasons": {
                "garbage_bytes": self.garbage_bytes,
                "crc_error_packets": self.crc_packets,
                "crc_error_bytes": self.crc_bytes,
                "truncated_packets": self.truncated_packets,
                "truncated_bytes": self.truncated_bytes,
                "unknown_id_packets": self.unknown_id_packets,
            },
        }

    def line(self) -> str:
        """One human line, e.g. ``kept 1000 packets; skipped 2 packets, 57 bytes (...)``."""
        why = []
        if self.garbage_bytes:
            why.append(f"{self.garbage_bytes} bytes of garbage")
        if self.crc_packets:
            why.append(f"{self.crc_packets} CRC errors")
        if self.truncated_packets:
            why.append(f"{self.truncated_packets} truncated ({self.truncated_bytes} bytes)")
        if self.unknown_id_packets:
            why.append(f"{self.unknown_id_packets} unknown message ids (kept, not decoded)")
        s = f"kept {self.packets_ok} packets; skipped {self.packets_skipped} packets, {self.bytes_skipped} bytes"
        return s + (f" ({', '.join(why)})" if why else "")


@dataclass
class Batch:
    """The records of one chunk.

    Attributes:
        buf: the chunk's bytes (uint8); packets are views into it.
        ts_us: (R,) int64 record timestamps [µs since 1970].
        offset, length: (R,) int64 packet start (magic byte) and length in ``buf``.
        msgid, sysid, compid: (R,) source of each packet.
        messages: name -> structured array of the decoded payloads of that message, with extra
            fields ``t`` (float64 [s since 1970]), ``sysid``, ``compid``, in record order.
    """

    buf: np.ndarray
    ts_us: np.ndarray
    offset: np.ndarray
    length: np.ndarray
    msgid: np.ndarray
    sysid: np.ndarray
    compid: np.ndarray
    messages: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.ts_us.shape[0])

    def packet(self, k: int) -> bytes:
        """Raw bytes of packet k (without the tlog timestamp)."""
        o = int(self.offset[k])
        return self.buf[o : o + int(self.length[k])].tobytes()


class TlogReader:
    """Stream a tlog in chunks: ``for batch in TlogReader(path).batches(): ...``.

    Args:
        path: the .tlog file.
        messages: message names to decode (default :data:`DEFAULT_MESSAGES`); others are only
            framed and CRC-checked.
        chunk_bytes: bytes read per chunk (memory bound), default 4 MiB.
    """

    def __init__(self, path, messages=DEFAULT_MESSAGES, chunk_bytes: int = 4 << 20):
        self.path = Path(path)
        self.chunk_bytes = int(chunk_bytes)
        self._decode: list[tuple[str, int, np.dtype, np.dtype]] = []
        for name in messages:
            mid, dt = message_dtype(name)
            full = np.dtype(dt.descr + [("t", "<f8"), ("sysid", "u1"), ("compid", "u1")])
            self._decode.append((name, mid, dt, full))
        self.stats = SkipStats()
        self.bytes_read = 0  # file position after the last read (for progress bars)

    def batches(self) -> Iterator[Batch]:
        """Yield one :class:`Batch` per chunk, in file order. Updates :attr:`stats`."""
        self.stats = st = SkipStats()
        counters = np.zeros(8, dtype=np.int64)
        last_ts = np.int64(-1)
        carry = b""
        cap = self.chunk_bytes // 14 + 16  # smallest record: 8 + 6 + 0 + 2 bytes
        out = [np.empty(cap, np.int64) for _ in range(6)] + [np.empty(cap, np.uint8) for _ in range(2)]
        with open(self.path, "rb") as f:
            st.bytes_total = os.fstat(f.fileno()).st_size
            eof = False
            while not eof:
                data = f.read(self.chunk_bytes)
                self.bytes_read = f.tell()
                eof = len(data) < self.chunk_bytes
                if eof:  # confirm: a short read may not be the end on odd filesystems
                    more = f.read(1)
                    if more:
                        data += more
                        eof = False
                raw = carry + data
                if not raw:
                    break
                buf = np.frombuffer(raw, dtype=np.uint8)
                ts, off, ln, pay, plen, mid, sysid, compid = out
                nrec, used, last_ts = _frame(buf, eof, last_ts, CRC_EXTRA, KNOWN, ts, off, ln, pay,
                                             plen, mid, sysid, compid, counters)
                carry = raw[used:]
                if not eof and used == 0 and len(carry) > 1 << 16:  # pragma: no cover - cannot happen
                    carry = carry[1:]
                if nrec == 0:
                    continue
                batch = Batch(buf, ts[:nrec].copy(), off[:nrec].copy(), ln[:nrec].copy(),
                              mid[:nrec].copy(), sysid[:nrec].copy(), compid[:nrec].copy())
                pay_n, plen_n = pay[:nrec], plen[:nrec]
                for name, m, dt, full in self._decode:
                    idx = np.flatnonzero(batch.msgid == m)
                    if idx.size == 0:
                        continue
                    rows = np.empty((idx.size, dt.itemsize), dtype=np.uint8)
                    _gather(buf, idx, pay_n, plen_n, dt.itemsize, rows)
                    rec = np.empty(idx.size, dtype=full)
                    dec = rows.view(dt).reshape(-1)
                    for fname in dt.names:
                        rec[fname] = dec[fname]
                    rec["t"] = batch.ts_us[idx] * 1e-6
                    rec["sysid"] = batch.sysid[idx]
                    rec["compid"] = batch.compid[idx]
                    batch.messages[name] = rec
                self._update(counters)
                yield batch
        self._update(counters)

    def _update(self, c) -> None:
        st = self.stats
        st.garbage_bytes, st.crc_packets, st.crc_bytes = int(c[0]), int(c[1]), int(c[2])
        st.unknown_id_packets, st.truncated_packets, st.truncated_bytes = int(c[3]), int(c[4]), int(c[5])
        st.packets_ok = int(c[6])
