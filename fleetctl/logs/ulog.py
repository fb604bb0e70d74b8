"""PX4 ULog (``.ulg``) -> :class:`~fleetctl.logs.telemetry.Telemetry` through pyulog.

Topics used (PX4 uORB; each one may be missing, which is reported, not fatal):

- ``vehicle_local_position``: x, y, z, vx, vy, vz [m, m/s; NED from the EKF origin] ->
  positions/velocities in ENU (``fleetctl.link.frames.ned_to_enu``), origin at the EKF origin;
- ``vehicle_status``: ``nav_state`` -> mode name, ``arming_state == 2`` -> armed, ``system_id``;
- ``vehicle_attitude``: quaternion q (w, x, y, z; FRD body -> NED) -> roll, pitch, yaw [rad];
- setpoints: ``trajectory_setpoint`` (position/velocity/acceleration [3], NED), else
  ``vehicle_local_position_setpoint`` (x..vz, acceleration[3] or acc_x..acc_z).

Time base: the log's timestamps [µs since boot] -> seconds. pyulog reads only these topics
(message filter), so memory is that of those topics, not of the whole log. pyulog's own
warnings on corrupt files are captured; ``file_corruption`` and dropouts are reported.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fleetctl.errors import ReplayError
from fleetctl.link import frames
from fleetctl.logs.telemetry import ATT, MODE, POS, PX4_NAV_STATE, SP, Telemetry

TOPICS = ["vehicle_local_position", "vehicle_status", "vehicle_attitude", "trajectory_setpoint",
          "vehicle_local_position_setpoint"]
ARMING_STATE_ARMED = 2


@dataclass
class ULogInfo:
    """What was found in a ULog. ``missing``: required topics absent; ``sysid``: the vehicle."""

    sysid: int
    topics: dict = field(default_factory=dict)  # topic -> samples
    missing: list = field(default_factory=list)
    setpoint_topic: str | None = None
    file_corruption: bool = False
    dropouts: int = 0
    dropout_ms: int = 0
    sys_name: str = ""
    ver_sw: str = ""
    ref: frames.GeoPoint | None = None
    validity: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"sysid": self.sysid, "topics": self.topics, "missing_topics": self.missing,
                "setpoint_topic": self.setpoint_topic, "file_corruption": self.file_corruption,
                "dropouts": self.dropouts, "dropout_ms": self.dropout_ms,
                "sys_name": self.sys_name, "ver_sw": self.ver_sw, "position_validity": self.validity}


def _get(d, *names):
    for n in names:
        if n in d:
            return np.asarray(d[n], float)
    return None


def _vec(d, names3, alt3=None):
    cols = [_get(d, a, *( [b] if alt3 else [])) for a, b in zip(names3, alt3 or names3)]
    if any(c is None for c in cols):
        return None
    return np.stack(cols, axis=1)


def quat_to_rpy(q: np.ndarray) -> np.ndarray:
    """(M, 4) quaternions (w, x, y, z) -> (M, 3) roll, pitch, yaw [rad] (ZYX, PX4 Eulerf)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def read_ulog(path) -> tuple[Telemetry, ULogInfo]:
    """Read a ULog into one Telemetry chunk (vid = the vehicle's system id)."""
    from pyulog import ULog

    path = Path(path)
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            u = ULog(str(path), TOPICS)
    except Exception as e:  # pyulog raises on bad headers, struct errors, ...
        raise ReplayError(f"{path}: not a readable ULog ({type(e).__name__}: {e})") from None
    data = {}
    for d in u.data_list:
        if d.multi_id == 0 and d.name not in data:
            data[d.name] = d.data
    st = data.get("vehicle_status")
    sysid = 1
    if st is not None and "system_id" in st and len(st["system_id"]):
        sysid = int(st["system_id"][0]) or 1
    info = ULogInfo(sysid=sysid, topics={k: int(len(v["timestamp"])) for k, v in data.items()},
                    file_corruption=bool(u.file_corruption), dropouts=len(u.dropouts),
                    dropout_ms=int(sum(d.duration for d in u.dropouts)),
                    sys_name=str(u.msg_info_dict.get("sys_name", "")), ver_sw=str(u.msg_info_dict.get("ver_sw", "")))
    info.missing = [t for t in ("vehicle_local_position", "vehicle_status") if t not in data]
    tel = Telemetry()
    lp = data.get("vehicle_local_position")
    if lp is not None:
        p = _vec(lp, ["x", "y", "z"])
        v = _vec(lp, ["vx", "vy", "vz"])
        if p is not None:
            pos = np.empty(p.shape[0], POS)
            pos["t"] = np.asarray(lp["timestamp"], float) * 1e-6
            pos["vid"] = sysid
            pos["p"] = frames.ned_to_enu(p)
            pos["v"] = frames.ned_to_enu(v) if v is not None else np.nan
            # PX4 holds x, y (z) at their last value while the estimate is invalid (no GPS on a
            # bench flight); samples with neither estimate valid are dropped, the validity
            # fractions are reported
            valid = np.ones(p.shape[0], bool)
            if "xy_valid" in lp and "z_valid" in lp:
                xy, z = np.asarray(lp["xy_valid"]) != 0, np.asarray(lp["z_valid"]) != 0
                info.validity = {"xy_valid_fraction": float(xy.mean()), "z_valid_fraction": float(z.mean())}
                valid = xy | z
            tel.pos = pos[valid & np.isfinite(pos["p"]).all(1)]
        if "ref_lat" in lp and len(lp["ref_lat"]):
            info.ref = frames.GeoPoint(float(lp["ref_lat"][-1]), float(lp["ref_lon"][-1]), float(lp["ref_alt"][-1]))
    if st is not None and "nav_state" in st:
        md = np.empty(len(st["timestamp"]), MODE)
        md["t"] = np.asarray(st["timestamp"], float) * 1e-6
        md["vid"] = sysid
        md["mode"] = [PX4_NAV_STATE.get(int(n), f"nav_state{int(n)}") for n in st["nav_state"]]
        md["armed"] = np.asarray(st["arming_state"]) == ARMING_STATE_ARMED if "arming_state" in st else False
        tel.mode = md
    at = data.get("vehicle_attitude")
    if at is not None and all(f"q[{k}]" in at for k in range(4)):
        q = np.stack([np.asarray(at[f"q[{k}]"], float) for k in range(4)], axis=1)
        a = np.empty(q.shape[0], ATT)
        a["t"] = np.asarray(at["timestamp"], float) * 1e-6
        a["vid"] = sysid
        a["rpy"] = quat_to_rpy(q)
        tel.att = a
    for topic in ("trajectory_setpoint", "vehicle_local_position_setpoint"):
        d = data.get(topic)
        if d is None:
            continue
        if topic == "trajectory_setpoint":
            P = _vec(d, ["position[0]", "position[1]", "position[2]"], ["x", "y", "z"])
            V = _vec(d, ["velocity[0]", "velocity[1]", "velocity[2]"], ["vx", "vy", "vz"])
        else:
            P = _vec(d, ["x", "y", "z"])
            V = _vec(d, ["vx", "vy", "vz"])
        A = _vec(d, ["acceleration[0]", "acceleration[1]", "acceleration[2]"], ["acc_x", "acc_y", "acc_z"])
        n = len(d["timestamp"])
        s = np.empty(n, SP)
        s["t"] = np.asarray(d["timestamp"], float) * 1e-6
        s["vid"] = sysid
        for key, arr in (("p", P), ("v", V), ("a", A)):
            s[key] = frames.ned_to_enu(arr) if arr is not None else np.nan
        tel.sp = s
        info.setpoint_topic = topic
        break
    if info.setpoint_topic is None:
        info.missing.append("trajectory_setpoint|vehicle_local_position_setpoint")
    return tel, info
