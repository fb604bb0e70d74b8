"""Several MAVLink networks' tlogs read as one fleet (``fleetctl run --connect NET=URL``).

A tlog names vehicles by system id alone, and system ids repeat across networks, so ``run``
writes one tlog per network (``flight.NET.tlog``) and the record header lists the networks
with their id offsets. :class:`NetworkTlogReader` reads those files together as one stream
of batches in time order (a k-way merge of the files' chunks on the record timestamps) in
which every system id, and every ``target_system`` a setpoint or command addresses, becomes
the vehicle's fleet-wide number ``offset + sysid``; the rest of replay then sees one fleet of
distinct vehicle ids. Memory: one chunk per file plus the records not yet emitted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from fleetctl.logs.tlog_reader import DEFAULT_MESSAGES, SkipStats, TlogReader

#: payload fields that address a system; offset like the source system id
_TARGET_FIELDS = ("target_system",)


@dataclass(frozen=True)
class NetworkLog:
    """One network's tlog: its name, id offset and file."""

    name: str
    offset: int
    path: Path


@dataclass
class MergedBatch:
    """The records of several networks' chunks up to a common time, in time order.

    Attributes: ts_us (R,) int64 record timestamps [µs since 1970], sorted; messages: name ->
    structured array as :class:`~fleetctl.logs.tlog_reader.Batch` (``sysid`` int64
    fleet-wide, ``t`` sorted)."""

    ts_us: np.ndarray
    messages: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.ts_us.shape[0])


def _widen(rec: np.ndarray, offset: int) -> np.ndarray:
    """``rec`` with ``sysid`` (and ``target_system`` if any, when non-zero) as int64 + offset."""
    descr = []
    for name in rec.dtype.names:
        dt = rec.dtype.fields[name][0]
        descr.append((name, "<i8") if name == "sysid" or name in _TARGET_FIELDS else (name, dt))
    out = np.empty(rec.shape, np.dtype(descr))
    for name in rec.dtype.names:
        out[name] = rec[name]
    out["sysid"] += offset
    for name in _TARGET_FIELDS:
        if name in rec.dtype.names:
            nz = out[name] != 0
            out[name][nz] += offset
    return out


class NetworkTlogReader:
    """Read the tlogs of several networks as one (see module docstring); the interface of
    :class:`~fleetctl.logs.tlog_reader.TlogReader` that replay uses (``batches()``,
    ``stats``, ``bytes_read``).

    Args:
        logs: the networks' :class:`NetworkLog` (offsets must keep fleet-wide ids apart).
        messages, chunk_bytes: as :class:`TlogReader`.
    """

    def __init__(self, logs, messages=DEFAULT_MESSAGES, chunk_bytes: int = 4 << 20):
        self.logs = list(logs)
        self.readers = [TlogReader(lg.path, messages, chunk_bytes=chunk_bytes) for lg in self.logs]
        self.path = self.logs[0].path if self.logs else None

    @property
    def bytes_read(self) -> int:
        return sum(r.bytes_read for r in self.readers)

    @property
    def stats(self) -> SkipStats:
        st = SkipStats()
        for r in self.readers:
            for k, v in vars(r.stats).items():
                if isinstance(v, int):
                    setattr(st, k, getattr(st, k, 0) + v)
        return st

    def batches(self) -> Iterator[MergedBatch]:
        k = len(self.readers)
        its = [r.batches() for r in self.readers]
        horizon = [-np.inf] * k          # last record time read from each file [µs]
        done = [False] * k
        ts_pend: list[list] = [[] for _ in range(k)]
        msg_pend: list[dict] = [{} for _ in range(k)]
        while not all(done):
            i = min((j for j in range(k) if not done[j]), key=lambda j: horizon[j])
            b = next(its[i], None)
            if b is None:
                done[i], horizon[i] = True, np.inf
            else:
                off = self.logs[i].offset
                ts_pend[i].append(b.ts_us)
                for name, rec in b.messages.items():
                    msg_pend[i].setdefault(name, []).append(_widen(rec, off))
                horizon[i] = float(b.ts_us[-1]) if len(b) else horizon[i]
            cut = min(horizon)
            if cut == -np.inf:
                continue                  # a file not read yet may hold earlier records
            out = self._take(ts_pend, msg_pend, None if cut == np.inf else cut)
            if out is not None:
                yield out

    @staticmethod
    def _take(ts_pend, msg_pend, cut_us) -> MergedBatch | None:
        """Remove and return every pending record at or before ``cut_us`` (None: all)."""
        ts_out, msgs = [], {}
        for j in range(len(ts_pend)):
            if ts_pend[j]:
                ts = np.concatenate(ts_pend[j])
                keep = np.ones(ts.shape, bool) if cut_us is None else ts <= cut_us
                ts_out.append(ts[keep])
                ts_pend[j] = [ts[~keep]] if (~keep).any() else []
            for name, parts in list(msg_pend[j].items()):
                rec = np.concatenate(parts) if len(parts) > 1 else parts[0]
                keep = np.ones(rec.shape, bool) if cut_us is None else rec["t"] <= cut_us * 1e-6
                msgs.setdefault(name, []).append(rec[keep])
                if (~keep).any():
                    msg_pend[j][name] = [rec[~keep]]
                else:
                    del msg_pend[j][name]
        if not ts_out:
            return None
        ts = np.sort(np.concatenate(ts_out), kind="stable")
        if ts.size == 0:
            return None
        out = {}
        for name, parts in msgs.items():
            rec = np.concatenate(parts)
            if rec.size:
                out[name] = rec[np.argsort(rec["t"], kind="stable")]
        return MergedBatch(ts, out)


def networks_of(header: dict | None, directory: Path) -> list[NetworkLog] | None:
    """The networks' tlogs of a run directory: from the record header's ``networks`` (names,
    offsets, files), else the ``flight.NET.tlog`` files (no ``flight.tlog``) in name order
    with offsets 254·k; None for a single-network run."""
    if header is not None and header.get("networks"):
        return [NetworkLog(str(n["name"]), int(n["offset"]), directory / n.get("tlog", f"flight.{n['name']}.tlog"))
                for n in header["networks"]]
    if (directory / "flight.tlog").exists():
        return None
    files = sorted(directory.glob("flight.*.tlog"))
    if len(files) < 2:
        return None
    return [NetworkLog(f.name[len("flight."):-len(".tlog")], 254 * k, f) for k, f in enumerate(files)]
