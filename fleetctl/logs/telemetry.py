"""Normalised telemetry: what every log source (tlog, ULog, mission record) is turned into.

A source yields :class:`Telemetry` chunks in time order. Every array is a numpy structured array
sorted by ``t`` (seconds on the log's own time base: s since 1970 for tlogs, since boot for ULogs,
mission time for records), ``vid`` is the vehicle key (the MAVLink sysid for tlogs and ULogs,
the agent index for records). All vectors are in the mission frame: ENU (x east, y north, z up),
metres, m/s, m/s²; positions include the vehicle's local-frame origin (``fleetctl.link.frames``).

- ``pos``: t, vid, p (3,) [m], v (3,) [m/s]
- ``att``: t, vid, rpy (3,) roll, pitch, yaw [rad] as logged (PX4 FRD body in NED)
- ``mode``: t, vid, mode (PX4 mode name, e.g. ``OFFBOARD``, ``AUTO.LAND``), armed (bool)
- ``sp``: t, vid (the target vehicle), p, v, a (3,) setpoint fields, NaN where unset
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

POS = np.dtype([("t", "f8"), ("vid", "i8"), ("p", "f8", (3,)), ("v", "f8", (3,))])
ATT = np.dtype([("t", "f8"), ("vid", "i8"), ("rpy", "f8", (3,))])
MODE = np.dtype([("t", "f8"), ("vid", "i8"), ("mode", "U20"), ("armed", "?")])
SP = np.dtype([("t", "f8"), ("vid", "i8"), ("p", "f8", (3,)), ("v", "f8", (3,)), ("a", "f8", (3,))])


@dataclass
class Telemetry:
    """One chunk of normalised telemetry (see module docstring). Missing kinds are empty."""

    pos: np.ndarray = field(default_factory=lambda: np.empty(0, POS))
    att: np.ndarray = field(default_factory=lambda: np.empty(0, ATT))
    mode: np.ndarray = field(default_factory=lambda: np.empty(0, MODE))
    sp: np.ndarray = field(default_factory=lambda: np.empty(0, SP))

    def t_max(self) -> float:
        ts = [a["t"][-1] for a in (self.pos, self.att, self.mode, self.sp) if a.size]
        return max(ts) if ts else -np.inf


# PX4 custom_mode (px4_custom_mode.h): main mode in bits 16-23, sub mode in bits 24-31
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
            8: "RATTITUDE", 9: "SIMPLE", 10: "TERMINATION"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 7: "RTGS",
                8: "FOLLOW_TARGET", 9: "PRECLAND", 10: "VTOL_TAKEOFF"}
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
MAV_MODE_FLAG_SAFETY_ARMED = 128

# vehicle_status.nav_state (PX4 uORB vehicle_status.msg)
PX4_NAV_STATE = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO.MISSION", 4: "AUTO.LOITER", 5: "AUTO.RTL",
                 6: "AUTO.RCRECOVER", 7: "AUTO.RTGS", 8: "AUTO.LANDENGFAIL", 9: "AUTO.LANDGPSFAIL",
                 10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD", 15: "STABILIZED",
                 16: "RATTITUDE", 17: "AUTO.TAKEOFF", 18: "AUTO.LAND", 19: "AUTO.FOLLOW_TARGET",
                 20: "AUTO.PRECLAND", 21: "ORBIT", 22: "AUTO.VTOL_TAKEOFF"}


def px4_mode_name(custom_mode: int, autopilot: int = MAV_AUTOPILOT_PX4) -> str:
    """HEARTBEAT custom_mode -> PX4 mode name (``AUTO.LOITER`` etc.); ``custom:<n>`` otherwise."""
    custom_mode = int(custom_mode)
    if autopilot != MAV_AUTOPILOT_PX4:
        return f"custom:{custom_mode}"
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    name = PX4_MAIN.get(main, f"main{main}")
    if main == 4:
        name += "." + PX4_AUTO_SUB.get(sub, f"sub{sub}")
    return name


def concat(chunks: list[np.ndarray], dtype) -> np.ndarray:
    """Concatenate structured arrays (possibly none) and sort by t (stable)."""
    chunks = [c for c in chunks if c.size]
    if not chunks:
        return np.empty(0, dtype)
    out = np.concatenate(chunks) if len(chunks) > 1 else chunks[0]
    order = np.argsort(out["t"], kind="stable")
    return out[order]
