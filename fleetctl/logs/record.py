"""Mission record writer (``record.jsonl``): what the controller saw and commanded each tick.

Format (docs/DESIGN.md "Mission record", read by ``fleetctl replay``), one JSON object a line:

- ``{"kind": "header", "version": 1, "mission": {...}, "mission_path": str, "vehicles": [{"index":
  0, "link": str, "sysid": int, "origin_enu": [x, y, z]}], "frame": "ENU", "setpoint_mode":
  "velocity"|"acceleration", "rate_hz": float}``
- ``{"kind": "tick", "t": s, "p": [[..]], "v": [[..]], "u": [[..]], "setpoint": [[..]],
  "alive": [bool], "telemetry_age_s": [..]}``: mission frame ENU, shapes (N, n), 0-based agent
  order as in the header; ``t`` is mission time [s] on the run's clock.
- ``{"kind": "event", "t": s, "what": str, "vehicle": sysid|null, "detail": any}``
- last ``{"kind": "end", "t": s, "exit": "success"|"aborted"|"interrupted"}``.

Lines are written as they come and flushed at least every ``flush_s`` (default 0.5 s, wall
clock) and after every event, so a crash loses at most the last second of ticks.
Non-finite floats are written as ``null`` (strict JSON).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import orjson

VERSION = 1
_ORJSON = orjson.OPT_SERIALIZE_NUMPY


def _clean(x):
    """numpy arrays/scalars -> lists/floats; NaN/inf -> None (strict JSON)."""
    if isinstance(x, np.ndarray):
        if x.dtype.kind == "f":
            if np.isfinite(x).all():
                return np.round(x, 6).tolist()
            return [_clean(r) for r in x] if x.ndim > 1 else [None if not math.isfinite(v) else round(float(v), 6) for v in x]
        return x.tolist()
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def _prep(x):
    """:func:`_clean` for orjson: float arrays stay arrays (rounded to 6 decimals, C order;
    orjson writes their NaN/inf as ``null``), the rest as :func:`_clean` makes it."""
    if isinstance(x, np.ndarray):
        if x.dtype.kind == "f":
            return np.ascontiguousarray(np.round(x, 6), dtype=np.float64)
        if x.dtype.kind in "biu":
            return np.ascontiguousarray(x)
        return x.tolist()
    if isinstance(x, dict):
        return {str(k): _prep(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_prep(v) for v in x]
    return _clean(x)


def dumps_line(obj) -> str:
    """One record line (no newline): strict JSON, numpy arrays as lists rounded to 6 decimals,
    non-finite floats as ``null``. orjson encodes a 250-vehicle tick in ~0.3 ms (the json module
    took ~8 ms: CPU the run loop needs at that size); values the two give are the same, anything
    orjson refuses (e.g. integers beyond 64 bits) goes through the json module."""
    try:
        return orjson.dumps(_prep(obj), option=_ORJSON).decode("utf-8")
    except (orjson.JSONEncodeError, TypeError):
        return json.dumps(_clean(obj), separators=(",", ":"), allow_nan=False)


class RecordWriter:
    """Incremental writer of ``record.jsonl``. ``open()`` creates the file."""

    def __init__(self, path: str | Path, flush_s: float = 0.5):
        self.path = Path(path)
        self.flush_s = float(flush_s)
        self._f = None
        self._last_flush = 0.0
        self.ticks = 0
        self.ended = False
        self._pending: list[dict] = []
        self._header_written = False
        self._early: list[dict] = []   # events before the header (preflight): written after it

    def open(self) -> "RecordWriter":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "w", encoding="utf-8")
        self._last_flush = time.monotonic()
        return self

    def _write(self, obj: dict) -> None:
        self._f.write(dumps_line(obj) + "\n")

    def _line(self, obj: dict, force_flush: bool = False) -> None:
        if self._f is None:
            return
        if obj["kind"] == "header":
            self._header_written = True
        elif not self._header_written:
            # the header is the first line (readers require it): what preflight says before it
            # exists (waiting for prearm checks, a vehicle put in Hold) follows it
            self._early.append(obj)
            return
        self._drain_pending()
        self._write(obj)
        if obj["kind"] == "header":
            for e in self._early:
                self._write(e)
            self._early.clear()
        if force_flush or time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def _drain_pending(self) -> None:
        for obj in self._pending:
            self._write(obj)
        self._pending.clear()

    def header(self, *, mission: dict, mission_path: str, vehicles: list[dict], setpoint_mode: str,
               rate_hz: float, **extra) -> None:
        """First line. ``vehicles``: [{"index", "link", "sysid", "origin_enu"}] in agent order."""
        self._line({"kind": "header", "version": VERSION, "mission": mission,
                    "mission_path": mission_path, "vehicles": vehicles, "frame": "ENU",
                    "setpoint_mode": setpoint_mode, "rate_hz": rate_hz, **extra}, force_flush=True)

    def tick(self, *, t: float, p, v, u, setpoint, alive, telemetry_age_s, **extra) -> None:
        """One control tick; arrays (N, n) in the mission frame, ``alive`` (N,) bool.

        Encoding is deferred to :meth:`maybe_flush` (called by the run loop after the tick's
        setpoints are out), so the control tick only stores the arrays; pass arrays the caller
        will not modify."""
        if self._f is None:
            return
        self.ticks += 1
        self._pending.append({"kind": "tick", "t": t, "p": np.asarray(p, float), "v": np.asarray(v, float),
                    "u": np.asarray(u, float), "setpoint": np.asarray(setpoint, float),
                    "alive": [bool(a) for a in alive], "telemetry_age_s": np.asarray(telemetry_age_s, float),
                    **extra})


    def event(self, t: float, what: str, vehicle: int | None = None, detail=None) -> None:
        self._line({"kind": "event", "t": t, "what": what, "vehicle": vehicle, "detail": detail},
                   force_flush=True)

    def end(self, t: float, exit: str) -> None:
        if self.ended:
            return
        self.ended = True
        self._line({"kind": "end", "t": t, "exit": exit}, force_flush=True)

    def maybe_flush(self) -> None:
        """Encode the ticks stored since the last call (the run loop calls this after every
        tick's setpoints are sent, so one tick's line at a time: 2.5 ms for 250 vehicles,
        instead of a 25 ms burst of ten when the flush falls due), and flush when due."""
        if self._f is None:
            return
        self._drain_pending()
        if time.monotonic() - self._last_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if self._f is not None:
            self._drain_pending()
            self._f.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        if self._f is not None:
            # a run that ended before its header (refused in preflight) keeps what it said
            for e in self._early:
                self._write(e)
            self._early.clear()
            self.flush()
            self._f.close()
            self._f = None
