"""PX4's parameters for a fleet: one shared table per airframe, per-vehicle overrides only.

How PX4 keeps them (``lib/parameters/parameters.cpp``, ``mavlink/mavlink_parameters.cpp``):
every compiled-in parameter (1802 in this build) sits in one table sorted by name (strcmp).
A parameter some running module has looked up is *used*; PARAM_REQUEST_LIST streams the used
ones only, ``param_count`` = how many are used and ``param_index`` = rank among them (908 for
the SIH quadrotor 10040, 683 for the SIH rover 10045). PARAM_REQUEST_READ by name and PARAM_SET
reach any compiled-in parameter; an unused one answers with ``param_index`` 65535 (-1) and does
not become used. ``param set`` at boot (``PX4_PARAM_<NAME>=<VALUE>``) does mark it used.

Values travel as PX4 stores them: 4 bytes, INT32 as the integer's bytes, REAL32 as the float's
(MAVLink's bytewise encoding, ``PARAM_ENCODE_BYTEWISE``). Here a value is kept as those 4 bytes,
an unsigned 32-bit integer called *bits*, so what the mock sends is exactly what PX4 sends.

Layers, as PX4's (firmware default < airframe default < user value):

- :class:`ParamTable` (one per airframe, loaded once per process from ``sitl_mock/data``):
  names, MAVLink types, the values PX4 SITL reported at boot (airframe defaults applied), which
  ones PX4 lists, and PX4's metadata (firmware default, range, unit, description, volatile).
- :class:`ParamStore` (one per fleet): per airframe a copy of the boot values with the fleet's
  configuration applied (``MockConfig.params``, the home as SIH_LOC_*), shared by every vehicle
  of that airframe; MAV_SYS_ID from each vehicle's system id; a small dict of overrides only for
  the vehicles that received a PARAM_SET. ~900 parameters cost a vehicle nothing until it is
  sent one.
"""

from __future__ import annotations

import difflib
import math
import struct
import zlib
from functools import lru_cache

import numpy as np

from ..data import px4_params

__all__ = ["ParamTable", "ParamStore", "load_table", "bits_of", "value_of", "PARAM_UINT32",
           "PARAM_INT32", "PARAM_REAL32", "NO_INDEX", "HASH_NAME", "KINDS"]

PARAM_UINT32, PARAM_INT32, PARAM_REAL32 = 5, 6, 9
#: param_index of a parameter PX4 does not list (-1 in the uint16 field)
NO_INDEX = 65535
#: the pseudo parameter PX4 sends first in a list: CRC32 of the used parameters
HASH_NAME = "_HASH_CHECK"
#: vehicle kinds, in the order of ParamStore's kind codes
KINDS = ("quad", "rover")


def bits_of(ptype: int, value) -> int:
    """The 4 wire bytes (as uint32) of ``value`` for a parameter of MAVLink type ``ptype``.

    INT32 needs an integral value within int32 (ValueError otherwise); REAL32 is rounded to
    float32 as PX4 stores it."""
    if ptype == PARAM_INT32:
        v = float(value)
        if not (math.isfinite(v) and v == int(v) and -2**31 <= v < 2**31):
            raise ValueError(f"expected an integer, got {value!r}")
        return struct.unpack("<I", struct.pack("<i", int(v)))[0]
    return struct.unpack("<I", struct.pack("<f", float(value)))[0]


def value_of(ptype: int, bits: int):
    """Inverse of :func:`bits_of`: an int for INT32 (and UINT32), a float for REAL32."""
    raw = struct.pack("<I", int(bits) & 0xFFFFFFFF)
    if ptype == PARAM_INT32:
        return struct.unpack("<i", raw)[0]
    if ptype == PARAM_UINT32:
        return struct.unpack("<I", raw)[0]
    return struct.unpack("<f", raw)[0]


def _crc32part(data, crc: int) -> int:
    """PX4's crc32part (reflected CRC-32, no pre/post inversion), via zlib."""
    return (zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF) & 0xFFFFFFFF


class ParamTable:
    """PX4's parameter table of one airframe (immutable; shared by every fleet).

    Arrays (one row per compiled-in parameter, sorted by name as PX4): ``names`` (tuple of
    str), ``names_s16`` (S16, the PARAM_VALUE param_id), ``types`` uint8 (6 INT32 / 9 REAL32),
    ``bits`` uint32 boot values, ``listed`` bool (PX4 streams it at boot), ``default_bits``
    uint32 firmware defaults, ``lo`` / ``hi`` float64 metadata range (NaN: none), ``volatile``
    bool (left out of the hash, as PX4), ``units`` / ``short_desc`` tuples. ``row`` maps a name
    to its row. ``airframe`` (SYS_AUTOSTART), ``airframe_name``, ``mav_type``, ``param_count``
    (listed at boot), ``captured_sysid`` and ``hash_check`` (PX4's _HASH_CHECK at capture).
    """

    def __init__(self, data: dict):
        cols = {c: k for k, c in enumerate(data["columns"])}
        rows = data["params"]
        col = lambda c: [r[cols[c]] for r in rows]  # noqa: E731
        self.airframe = int(data["airframe"])
        self.airframe_name = str(data["airframe_name"])
        self.mav_type = int(data["mav_type"])
        self.captured_sysid = int(data["captured_sysid"])
        self.hash_check = int(data["hash_check"])
        self.names = tuple(col("name"))
        self.row = {n: k for k, n in enumerate(self.names)}
        self.names_s16 = np.array([n.encode() for n in self.names], dtype="S16")
        self.types = np.array(col("type"), dtype=np.uint8)
        self.bits = np.array(col("value_bits"), dtype=np.uint32)
        self.listed = np.array(col("listed"), dtype=bool)
        self.default_bits = np.array(col("firmware_default_bits"), dtype=np.uint32)
        self.lo = np.array([np.nan if v is None else v for v in col("min")], dtype=np.float64)
        self.hi = np.array([np.nan if v is None else v for v in col("max")], dtype=np.float64)
        self.volatile = np.array(col("volatile"), dtype=bool)
        self.units = tuple(col("units"))
        self.short_desc = tuple(col("short_desc"))
        self.param_count = int(self.listed.sum())
        for a in (self.types, self.bits, self.listed, self.lo, self.hi, self.volatile):
            a.setflags(write=False)

    def __len__(self) -> int:
        return len(self.names)

    def value(self, name: str):
        """Boot value of ``name`` (int or float)."""
        r = self.row[name]
        return value_of(int(self.types[r]), int(self.bits[r]))

    def suggest(self, name: str) -> list[str]:
        """Up to three known names close to ``name`` (for error messages)."""
        return difflib.get_close_matches(name.upper(), self.names, n=3, cutoff=0.75)


@lru_cache(maxsize=None)
def load_table(kind: str) -> ParamTable:
    """The shared table of vehicle kind ``kind`` ("quad": 10040 sihsim_quadx, "rover": 10045
    sihsim_rover_ackermann)."""
    return ParamTable(px4_params(kind))


class _View:
    """One airframe as a fleet configures it: values with the fleet's settings, listed rows."""

    def __init__(self, table: ParamTable, values: dict[str, int]):
        self.table = table
        self.base = table.bits.copy()
        listed = table.listed.copy()
        for name, bits in values.items():
            r = table.row[name]
            self.base[r] = bits
            listed[r] = True  # `param set` at boot marks a parameter used (PX4's param_find)
        self.rows = np.flatnonzero(listed).astype(np.int64)  # index -> table row
        self.index = np.full(len(table), NO_INDEX, dtype=np.int64)  # table row -> index
        self.index[self.rows] = np.arange(self.rows.size)
        self.count = int(self.rows.size)
        self.sysid_row = table.row["MAV_SYS_ID"]
        # hash template: name bytes + 4 value bytes for every used, non-volatile parameter
        hrows = self.rows[~table.volatile[self.rows]]
        parts, offs, pos = [], [], 0
        for r in hrows.tolist():
            nb = table.names[r].encode()
            parts.append(nb + b"\0\0\0\0")
            offs.append(pos + len(nb))
            pos += len(nb) + 4
        # filled with the shared values once; a vehicle's hash patches its own few values in
        self.hash_buf = np.frombuffer(b"".join(parts), dtype=np.uint8).copy()
        offs = np.array(offs, dtype=np.int64)
        self.hash_buf[offs[:, None] + np.arange(4)] = self.base[hrows].astype("<u4").view(np.uint8).reshape(-1, 4)
        self.hash_pos = dict(zip(hrows.tolist(), offs.tolist()))  # table row -> byte offset


class ParamStore:
    """Parameter values of the n vehicles of a fleet (see module docstring).

    ``kind`` (n,) int: 0 quad, 1 rover (index into :data:`KINDS`); ``sysid`` (n,) system ids
    (MAV_SYS_ID); ``values``: name -> value for every vehicle (the fleet's configuration,
    validated by the caller: a known name and a value of the right type).
    """

    def __init__(self, kind: np.ndarray, sysid: np.ndarray, values: dict[str, float] | None = None):
        self.kind = np.asarray(kind, dtype=np.int64)
        self.n = int(self.kind.size)
        self.sysid = np.asarray(sysid, dtype=np.int64)
        self.views: list[_View | None] = []
        for k, name in enumerate(KINDS):
            if not np.any(self.kind == k):
                self.views.append(None)
                continue
            t = load_table(name)
            enc = {nm: bits_of(int(t.types[t.row[nm]]), v) for nm, v in (values or {}).items()}
            self.views.append(_View(t, enc))
        self.over: dict[int, dict[int, int]] = {}  # vehicle -> {table row: bits}

    # ------------------------------------------------------------------ lookups
    def view(self, i: int) -> _View:
        return self.views[self.kind[i]]

    def table(self, i: int) -> ParamTable:
        return self.view(i).table

    def row(self, i: int, name: str) -> int | None:
        """Table row of ``name`` for vehicle i, or None if PX4 has no such parameter."""
        return self.view(i).table.row.get(name)

    def count(self, i: int) -> int:
        """param_count of vehicle i (parameters PX4 lists)."""
        return self.view(i).count

    def index(self, i: int, row: int) -> int:
        """param_index of a row (NO_INDEX if not listed)."""
        return int(self.view(i).index[row])

    def listed_row(self, i: int, index: int) -> int | None:
        """Row of the parameter with param_index ``index``, or None if out of range."""
        v = self.view(i)
        return int(v.rows[index]) if 0 <= index < v.count else None

    def ptype(self, i: int, row: int) -> int:
        return int(self.view(i).table.types[row])

    def name(self, i: int, row: int) -> str:
        return self.view(i).table.names[row]

    def bits(self, i: int, row: int) -> int:
        """Current value of vehicle i's parameter ``row`` as wire bits."""
        o = self.over.get(i)
        if o is not None and row in o:
            return o[row]
        v = self.view(i)
        if row == v.sysid_row:
            return int(self.sysid[i]) & 0xFFFFFFFF
        return int(v.base[row])

    def get(self, i: int, name: str):
        """Current value of ``name`` (int or float) for vehicle i (KeyError if unknown)."""
        r = self.view(i).table.row[name]
        return value_of(self.ptype(i, r), self.bits(i, r))

    # ------------------------------------------------------------------ updates
    def set_bits(self, i: int, row: int, bits: int) -> None:
        """Store a value for vehicle i (kept only while it differs from the fleet's)."""
        bits = int(bits) & 0xFFFFFFFF
        v = self.view(i)
        shared = (int(self.sysid[i]) & 0xFFFFFFFF) if row == v.sysid_row else int(v.base[row])
        o = self.over.get(i)
        if bits == shared:
            if o is not None:
                o.pop(row, None)
                if not o:
                    del self.over[i]
            return
        if o is None:
            o = self.over[i] = {}
        o[row] = bits

    def set(self, i: int, name: str, value) -> int:
        """Store ``value`` (a number) for vehicle i's ``name``; returns the bits stored."""
        r = self.view(i).table.row[name]
        b = bits_of(self.ptype(i, r), value)
        self.set_bits(i, r, b)
        return b

    # ------------------------------------------------------------------ bulk
    def column(self, name: str) -> np.ndarray:
        """(n,) float64 current values of ``name`` for every vehicle."""
        out = np.empty(self.n)
        for k, v in enumerate(self.views):
            if v is None:
                continue
            m = self.kind == k
            r = v.table.row[name]
            out[m] = value_of(int(v.table.types[r]), int(v.base[r]))
            if r == v.sysid_row:
                out[m] = self.sysid[m]
        for i, o in self.over.items():
            r = self.view(i).table.row[name]
            if r in o:
                out[i] = value_of(self.ptype(i, r), o[r])
        return out

    def batch(self, k: int, vehicles: np.ndarray, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows and current bits of the listed parameters ``indices`` (m,) of ``vehicles`` (m,),
        all of kind k (vectorised; the PARAM_REQUEST_LIST stream)."""
        v = self.views[k]
        rows = v.rows[indices]
        bits = v.base[rows].copy()
        m = rows == v.sysid_row
        if m.any():
            bits[m] = self.sysid[vehicles[m]].astype(np.uint32)
        if self.over:
            for j in np.flatnonzero(np.isin(vehicles, list(self.over))).tolist():
                b = self.over[int(vehicles[j])].get(int(rows[j]))
                if b is not None:
                    bits[j] = b
        return rows, bits

    def hash(self, i: int) -> int:
        """PX4's _HASH_CHECK of vehicle i: CRC32 over name and 4 value bytes of every listed,
        non-volatile parameter in index order (``param_hash_check``)."""
        v = self.view(i)
        buf = bytearray(v.hash_buf.tobytes())
        patch = {v.sysid_row: int(self.sysid[i])}
        patch.update(self.over.get(i, {}))
        for r, b in patch.items():
            pos = v.hash_pos.get(r)
            if pos is not None:
                buf[pos:pos + 4] = struct.pack("<I", b & 0xFFFFFFFF)
        return _crc32part(buf, 0)

    def nbytes(self) -> dict:
        """Memory of the store: ``shared`` (per airframe view, bytes), ``overrides`` (entries)."""
        shared = sum(v.base.nbytes + v.rows.nbytes + v.index.nbytes + v.hash_buf.nbytes
                     for v in self.views if v is not None)
        return {"shared": shared, "overrides": sum(len(o) for o in self.over.values())}
