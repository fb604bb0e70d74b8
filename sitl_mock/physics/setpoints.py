"""Per-vehicle setpoints with PX4 ``trajectory_setpoint`` semantics (NaN = unset per axis)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Setpoints"]


@dataclass
class Setpoints:
    """Setpoints for a bank of n vehicles; NaN in an entry means "not set" for that axis.

    - ``pos`` (n, 3) NED position (m), same frame as the bank's ``pos_ned``.
    - ``vel`` (n, 3) NED velocity (m/s).
    - ``acc`` (n, 3) NED acceleration (m/s^2), gravity-compensated: 0 means hover.
    - ``yaw`` (n,) heading (rad, 0 = north, positive clockwise seen from above).
    - ``yaw_rate`` (n,) (rad/s).

    Per axis, as PX4's PositionControl: a position sets the velocity setpoint through the P
    loop and ``vel`` adds to it as feed-forward; a velocity (without position) goes straight
    to the velocity PID; ``acc`` adds to the PID's output as feed-forward, or is used directly
    when neither position nor velocity is set. All NaN on an axis: zero acceleration on it
    (for the horizontal axes) / hover thrust (vertical).
    Rovers use only the first two components (north, east).
    """

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray

    @classmethod
    def empty(cls, n: int) -> "Setpoints":
        """All-NaN setpoints for n vehicles."""
        nan3 = lambda: np.full((n, 3), np.nan)  # noqa: E731
        return cls(nan3(), nan3(), nan3(), np.full(n, np.nan), np.full(n, np.nan))

    @property
    def n(self) -> int:
        return self.pos.shape[0]

    def clear(self, mask: np.ndarray | None = None) -> None:
        """Set everything (or the vehicles selected by ``mask``) back to NaN, in place."""
        sel = slice(None) if mask is None else mask
        for a in (self.pos, self.vel, self.acc, self.yaw, self.yaw_rate):
            a[sel] = np.nan

    def copy(self) -> "Setpoints":
        return Setpoints(self.pos.copy(), self.vel.copy(), self.acc.copy(),
                         self.yaw.copy(), self.yaw_rate.copy())

    def subset(self, idx) -> "Setpoints":
        """Setpoints of the vehicles ``idx`` (copies)."""
        return Setpoints(self.pos[idx].copy(), self.vel[idx].copy(), self.acc[idx].copy(),
                         self.yaw[idx].copy(), self.yaw_rate[idx].copy())

    def validate(self, n: int) -> None:
        """Raise ValueError naming the field when a shape is not the expected one."""
        for name, shape in (("pos", (n, 3)), ("vel", (n, 3)), ("acc", (n, 3)),
                            ("yaw", (n,)), ("yaw_rate", (n,))):
            a = getattr(self, name)
            if not isinstance(a, np.ndarray) or a.shape != shape:
                got = getattr(a, "shape", type(a).__name__)
                raise ValueError(f"Setpoints.{name}: expected shape {shape}, got {got}")
