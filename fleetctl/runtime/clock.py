"""Clocks for the run loop: ``now() -> s`` and ``wall_timeout(dt) -> s``.

- :class:`WallClock`: monotonic wall time; for real vehicles.
- :class:`VehicleClock`: the vehicles' own time (``time_boot_ms`` of LOCAL_POSITION_NED,
  ATTITUDE, GLOBAL_POSITION_INT, SYSTEM_TIME), fed by the link through :meth:`observe`.
  Between observations it extrapolates with the measured rate of vehicle time over wall time
  (the mock's ``--speed K``), so a mission flown at K times real time sees the same mission
  seconds as in real time. It never runs backwards and never extrapolates more than
  ``max_extrapolation`` vehicle seconds past the newest observation (a frozen simulator
  freezes the clock, so telemetry ages and timeouts do not fire spuriously).

The run loop converts a wait of ``dt`` clock seconds into wall seconds with ``wall_timeout``.
"""

from __future__ import annotations

import time


class WallClock:
    """Monotonic wall-clock seconds since construction."""

    speed = 1.0

    def __init__(self):
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wall_timeout(self, dt: float) -> float:
        return max(0.0, dt)

    def sleep(self, dt: float) -> None:
        time.sleep(max(0.0, dt))


class VehicleClock:
    """Vehicle (simulated) time in seconds, from observations of the vehicles' boot time.

    Args:
        speed_hint: expected vehicle-time/wall-time ratio until it is measured (``--speed``).
        max_extrapolation: vehicle seconds the clock may run ahead of the newest observation.
    """

    def __init__(self, speed_hint: float = 1.0, max_extrapolation: float = 0.25):
        self.speed = float(speed_hint)
        self.max_extrapolation = float(max_extrapolation)
        self._vt = None          # newest observed vehicle time [s]
        self._wall = None        # wall time of that observation
        self._anchor = None      # (vt, wall) a while ago, for the rate estimate
        self._last = 0.0
        self._measured = False

    @property
    def started(self) -> bool:
        return self._vt is not None

    def observe(self, vehicle_time_s: float, wall: float | None = None) -> None:
        """Record that some vehicle reported time ``vehicle_time_s`` now (wall ``wall``)."""
        w = time.monotonic() if wall is None else wall
        if self._vt is not None and vehicle_time_s <= self._vt:
            return
        if self._anchor is None:
            self._anchor = (vehicle_time_s, w)
        else:
            dvt, dw = vehicle_time_s - self._anchor[0], w - self._anchor[1]
            if dw >= 1.0:
                rate = dvt / dw
                if rate > 0:
                    # the first measurement replaces the hint; then a moving average
                    self.speed = rate if not self._measured else 0.5 * self.speed + 0.5 * rate
                    self._measured = True
                self._anchor = (vehicle_time_s, w)
        self._vt, self._wall = vehicle_time_s, w

    def now(self) -> float:
        if self._vt is None:
            return self._last
        ext = min(self.max_extrapolation, (time.monotonic() - self._wall) * self.speed)
        t = self._vt + max(0.0, ext)
        if t < self._last:
            t = self._last
        self._last = t
        return t

    def wall_timeout(self, dt: float) -> float:
        return max(0.0, dt) / max(self.speed, 1e-6)

    def sleep(self, dt: float) -> None:
        time.sleep(self.wall_timeout(dt))
