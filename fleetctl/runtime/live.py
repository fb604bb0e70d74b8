"""Live view of a flight: a rich table on a terminal, plain status lines otherwise.

Per vehicle: system id, mode, armed, position [m; mission ENU], speed [m/s], ‖u_i‖/û_i (or
‖u_i‖ without bounds), neighbour count, telemetry age [s], packet loss [%]. Fleet line:
connectivity (λ2 for undirected graphs, strong connectivity for directed ones), minimum
separation [m], loop rate [Hz] and jitter [ms], mission time [s], phase.

``mode``: ``"rich"`` (interactive table, refreshed at most 4 times a second), ``"plain"`` (one
fleet line every ``plain_every_s`` wall seconds, readable in CI logs), ``"off"``, or ``"auto"``
(rich on a terminal, plain otherwise). Rendering never raises into the control loop.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class FleetView:
    """What one refresh shows; arrays (N,) or (N, 3) in agent order."""

    t: float = 0.0
    phase: str = ""
    sysid: list = field(default_factory=list)
    mode: list = field(default_factory=list)
    armed: list = field(default_factory=list)
    p: np.ndarray | None = None
    speed: np.ndarray | None = None
    u_ratio: np.ndarray | None = None
    neighbours: np.ndarray | None = None
    age: np.ndarray | None = None
    loss: np.ndarray | None = None
    alive: np.ndarray | None = None
    connectivity: str = ""
    min_sep: float = float("nan")
    rate_hz: float = float("nan")
    jitter_ms: float = float("nan")
    goal: str = ""  # progress towards the mission's goal, e.g. "goal v_spread=0.083/0.1 held 1.2/3.0s"
    message: str = ""
    watch: str = ""  # ground-station mirrors and Foxglove clients


class LiveView:
    def __init__(self, mode: str = "auto", *, stream=None, max_rows: int = 40, plain_every_s: float = 2.0):
        self.stream = stream or sys.stderr
        if mode == "auto":
            mode = "rich" if getattr(self.stream, "isatty", lambda: False)() else "plain"
        self.mode = mode
        self.max_rows = max_rows
        self.plain_every_s = plain_every_s
        self._live = None
        self._last = 0.0
        self._console = None

    def start(self) -> "LiveView":
        if self.mode == "rich":
            from rich.console import Console
            from rich.live import Live

            self._console = Console(file=self.stream)
            self._live = Live(console=self._console, refresh_per_second=4, transient=False, auto_refresh=False)
            self._live.start()
        return self

    def log(self, line: str) -> None:
        """A one-off line (phase changes, events)."""
        if self.mode == "off":
            return
        try:
            if self._live is not None:
                self._live.console.print(line, markup=False, highlight=False)
            else:
                print(line, file=self.stream, flush=True)
        except Exception:  # pragma: no cover - never break the loop for display
            pass

    def due(self) -> bool:
        """True when the next :meth:`update` would draw (build the FleetView only then)."""
        if self.mode == "off":
            return False
        every = 0.25 if self.mode == "rich" else self.plain_every_s
        return time.monotonic() - self._last >= every

    def update(self, view: FleetView, force: bool = False) -> None:
        if self.mode == "off":
            return
        now = time.monotonic()
        every = 0.25 if self.mode == "rich" else self.plain_every_s
        if not force and now - self._last < every:
            return
        self._last = now
        try:
            if self._live is not None:
                self._live.update(self._table(view), refresh=True)
            else:
                print(self.fleet_line(view), file=self.stream, flush=True)
        except Exception:  # pragma: no cover
            pass

    def stop(self) -> None:
        if self._live is not None:
            try:
                self._live.stop()
            except Exception:  # pragma: no cover
                pass
            self._live = None

    @staticmethod
    def fleet_line(v: FleetView) -> str:
        alive = int(np.sum(v.alive)) if v.alive is not None else len(v.sysid)
        return (f"[{v.phase}] t={v.t:7.2f}s alive={alive}/{len(v.sysid)} {v.connectivity} "
                f"min_sep={v.min_sep:.2f}m loop={v.rate_hz:.1f}Hz jitter={v.jitter_ms:.1f}ms"
                + (f" {v.goal}" if v.goal else "")
                + (f" | {v.watch}" if v.watch else "")
                + (f" | {v.message}" if v.message else ""))

    def _table(self, v: FleetView):
        from rich.console import Group
        from rich.table import Table
        from rich.text import Text

        t = Table(box=None, pad_edge=False, header_style="bold")
        for col in ("sysid", "mode", "armed", "x", "y", "z", "speed", "|u|/û", "nbrs", "age s", "loss %"):
            t.add_column(col, justify="right")
        n = len(v.sysid)
        for i in range(min(n, self.max_rows)):
            p = v.p[i] if v.p is not None else (np.nan,) * 3
            style = None if v.alive is None or v.alive[i] else "red"
            t.add_row(str(v.sysid[i]), str(v.mode[i]), "yes" if v.armed[i] else "no",
                      f"{p[0]:.2f}", f"{p[1]:.2f}", f"{p[2]:.2f}",
                      _f(v.speed, i), _f(v.u_ratio, i), _f(v.neighbours, i, "{:.0f}"),
                      _f(v.age, i), _f(v.loss, i, "{:.1f}", 100.0), style=style)
        more = Text(f"... {n - self.max_rows} more vehicles") if n > self.max_rows else Text("")
        return Group(Text(self.fleet_line(v), style="bold"), t, more)


def _f(arr, i, fmt="{:.2f}", scale=1.0) -> str:
    if arr is None:
        return "-"
    x = float(arr[i]) * scale
    return "-" if not np.isfinite(x) else fmt.format(x)
