"""Reader of ``record.jsonl`` mission records (format: ``docs/DESIGN.md`` "Mission record",
writer ``fleetctl/logs/record.py``), streaming line by line.

Bad lines (not JSON, not an object, wrong shapes, a last line cut mid-write) are skipped and
counted in :class:`RecordStats`. Ticks become :class:`~fleetctl.logs.telemetry.Telemetry` with
``vid`` = the 0-based agent index, positions/velocities lifted to 3-D ENU (missing components 0),
``sp.a`` = u_i / m_i [m/s²] (the law's acceleration) and ``sp.v`` = the setpoint when the
record's ``setpoint_mode`` is ``velocity``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from fleetctl.errors import ReplayError
from fleetctl.logs.telemetry import POS, SP, Telemetry


@dataclass
class RecordStats:
    lines: int = 0
    ticks: int = 0
    events: int = 0
    bad_lines: int = 0
    bad_bytes: int = 0
    first_bad_line: int | None = None
    first_bad_reason: str | None = None
    ended: str | None = None

    def bad(self, lineno: int, nbytes: int, reason: str) -> None:
        self.bad_lines += 1
        self.bad_bytes += nbytes
        if self.first_bad_line is None:
            self.first_bad_line, self.first_bad_reason = lineno, reason

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _num(x):
    return np.nan if x is None else x


def _arr(x, shape) -> np.ndarray | None:
    try:
        a = np.array([[_num(c) for c in row] for row in x], dtype=float)
    except (TypeError, ValueError):
        return None
    return a if a.shape == shape else None


#: events a record may hold before its header (preflight's, in records written before the writer
#: put them after it); more than this and the file is not a record
MAX_EARLY_EVENTS = 100


def iter_record(path, stats: RecordStats | None = None) -> Iterator[dict]:
    """Yield the header, then every valid tick/event/end object, skipping bad lines.

    Events before the header (older records: preflight's) are yielded right after it. Raises
    ReplayError when the first valid line that is not such an event is not a header.
    """
    stats = stats if stats is not None else RecordStats()
    header = None
    early: list[dict] = []   # events before the header (records written before 25 Dec): after it
    with open(path, "rb") as f:
        for lineno, raw in enumerate(f, 1):
            stats.lines += 1
            try:
                obj = json.loads(raw)
            except (ValueError, UnicodeDecodeError):
                stats.bad(lineno, len(raw), "not JSON (cut or corrupted line)")
                continue
            if not isinstance(obj, dict) or "kind" not in obj:
                stats.bad(lineno, len(raw), "not a record object")
                continue
            kind = obj["kind"]
            if header is None:
                if kind == "event" and len(early) < MAX_EARLY_EVENTS:
                    early.append(obj)   # preflight spoke before the header existed
                    continue
                if kind != "header":
                    raise ReplayError(f"{path}: line {lineno}: first record is {kind!r}, expected the header")
                vs = obj.get("vehicles")
                if not isinstance(vs, list) or not vs:
                    raise ReplayError(f"{path}: line {lineno}: header has no vehicles")
                header = obj
                yield obj
                for e in early:
                    stats.events += 1
                    yield e
                continue
            N = len(header["vehicles"])
            if kind == "tick":
                p = obj.get("p")
                n = len(p[0]) if isinstance(p, list) and p and isinstance(p[0], list) else 0
                ok = isinstance(obj.get("t"), (int, float)) and 1 <= n <= 3
                arrs = {}
                if ok:
                    for key in ("p", "v", "u"):
                        arrs[key] = _arr(obj.get(key), (N, n))
                        ok = ok and arrs[key] is not None
                if not ok:
                    stats.bad(lineno, len(raw), "tick with missing or mis-shaped t/p/v/u")
                    continue
                sp = _arr(obj.get("setpoint"), (N, n)) if obj.get("setpoint") is not None else None
                alive = obj.get("alive")
                alive = np.array(alive, bool) if isinstance(alive, list) and len(alive) == N else np.ones(N, bool)
                stats.ticks += 1
                yield {"kind": "tick", "t": float(obj["t"]), "p": arrs["p"], "v": arrs["v"], "u": arrs["u"],
                       "setpoint": sp, "alive": alive}
            elif kind == "event":
                stats.events += 1
                yield obj
            elif kind == "end":
                stats.ended = str(obj.get("exit"))
                yield obj
            else:
                stats.bad(lineno, len(raw), f"unknown kind {kind!r}")
    if header is None:
        raise ReplayError(f"{path}: no mission record header found ({stats.bad_lines} unreadable lines)")


def read_header(path) -> dict:
    """Only the header line of a record (fast)."""
    for obj in iter_record(path):
        return obj
    raise ReplayError(f"{path}: empty mission record")  # pragma: no cover - iter_record raises


def _lift(a: np.ndarray) -> np.ndarray:
    out = np.zeros((a.shape[0], 3))
    out[:, : a.shape[1]] = a
    return out


@dataclass
class RecordSource:
    """Iterate a record as Telemetry chunks of ``chunk_ticks`` ticks; header and stats kept."""

    path: Path
    chunk_ticks: int = 2000
    stats: RecordStats = field(default_factory=RecordStats)
    header: dict | None = None
    events: list = field(default_factory=list)

    def chunks(self) -> Iterator[Telemetry]:
        mass = None
        setpoint_mode = "velocity"
        pos_rows, sp_rows = [], []

        def flush():
            tel = Telemetry()
            if pos_rows:
                tel.pos = np.concatenate(pos_rows)
                tel.sp = np.concatenate(sp_rows)
            pos_rows.clear(), sp_rows.clear()
            return tel

        for obj in iter_record(self.path, self.stats):
            if obj["kind"] == "header":
                self.header = obj
                N = len(obj["vehicles"])
                m = (obj.get("mission") or {}).get("agents", {}).get("mass", 1.0)
                try:
                    mass = np.broadcast_to(np.asarray(m, float), (N,)).copy()
                except ValueError:
                    mass = np.ones(N)
                setpoint_mode = obj.get("setpoint_mode", "velocity")
                continue
            if obj["kind"] == "event":
                if len(self.events) < 1000:
                    self.events.append(obj)
                continue
            if obj["kind"] != "tick":
                continue
            alive = obj["alive"]
            idx = np.flatnonzero(alive)
            pr = np.empty(idx.size, POS)
            pr["t"], pr["vid"] = obj["t"], idx
            pr["p"], pr["v"] = _lift(obj["p"])[idx], _lift(obj["v"])[idx]
            sr = np.empty(idx.size, SP)
            sr["t"], sr["vid"] = obj["t"], idx
            sr["p"] = np.nan
            sr["a"] = _lift(obj["u"] / mass[:, None])[idx]
            sr["v"] = _lift(obj["setpoint"])[idx] if (setpoint_mode == "velocity" and obj["setpoint"] is not None) else np.nan
            pos_rows.append(pr)
            sp_rows.append(sr)
            if len(pos_rows) >= self.chunk_ticks:
                yield flush()
        if pos_rows:
            yield flush()
