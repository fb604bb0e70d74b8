"""Telemetry streams at PX4's rates, vectorised over vehicles.

PX4 (mavlink_main.cpp) streams a fixed set of messages per link mode; ``ONBOARD_RATES`` (the API
link, 14540+i) and ``NORMAL_RATES`` (the GCS link, 14550) copy those rates (Hz). A
:class:`Streams` object keeps, per link and per message, each vehicle's interval (s) and next
due sim time, so SET_MESSAGE_INTERVAL can change one vehicle's rate on one link, as on PX4.

Producers turn a :class:`Snapshot` (the fleet's state at one instant, arrays over vehicles)
into payload records (see ``packer.Layout``) for a subset of vehicles ``rows``. Units on the
wire are MAVLink's: positions m (local NED, relative to each vehicle's own origin), lat/lon
degE7, altitudes mm, GLOBAL_POSITION_INT velocities cm/s, angles rad (ATTITUDE) or cdeg
(headings), time_boot_ms on the simulated clock.

Why this module is longer than the project's ~400-line guide: one small encoder per MAVLink
message PX4 streams (about 20 of them, each 8-30 lines of field mapping), kept beside the rate
table that names them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..autopilot import px4
from .packer import layout

__all__ = ["ONBOARD_RATES", "NORMAL_RATES", "Snapshot", "PRODUCERS", "Streams", "produce"]

ONBOARD_RATES = {
    "HEARTBEAT": 1.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0,
    "GLOBAL_POSITION_INT": 50.0, "HIGHRES_IMU": 50.0, "LOCAL_POSITION_NED": 30.0,
    "ODOMETRY": 30.0, "ALTITUDE": 10.0, "POSITION_TARGET_LOCAL_NED": 10.0, "VFR_HUD": 10.0,
    "EXTENDED_SYS_STATE": 5.0, "SYS_STATUS": 5.0, "ESTIMATOR_STATUS": 1.0, "SYSTEM_TIME": 1.0,
    "GPS_RAW_INT": 1.0, "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5,
}
NORMAL_RATES = {
    "HEARTBEAT": 1.0, "ALTITUDE": 1.0, "ATTITUDE": 15.0, "BATTERY_STATUS": 0.5,
    "ESTIMATOR_STATUS": 0.5, "EXTENDED_SYS_STATE": 1.0, "GLOBAL_POSITION_INT": 5.0,
    "GPS_RAW_INT": 1.0, "HOME_POSITION": 0.5, "LOCAL_POSITION_NED": 1.0,
    "POSITION_TARGET_LOCAL_NED": 1.5, "SYS_STATUS": 1.0, "SYSTEM_TIME": 1.0, "VFR_HUD": 4.0,
}


@dataclass
class Snapshot:
    """Fleet state at sim time ``t`` (s). Arrays over all n vehicles.

    ``pos`` (n, 3) local NED m (relative to each origin), ``vel`` (n, 3) NED m/s, ``acc`` (n, 3)
    NED m/s^2, ``quat`` (n, 4) wxyz body FRD -> NED, ``omega`` (n, 3) body rad/s, ``euler`` (n, 3)
    roll, pitch, yaw rad, ``lat``/``lon`` (n,) deg, ``alt`` (n,) m AMSL, ``rel_alt`` (n,) m above
    home, ``home_lat``/``home_lon``/``home_alt`` (n,), ``landed_state`` (n,) MAV_LANDED_STATE,
    ``battery`` (n,) 0..1, ``thrust`` (n,) 0..1, ``armed`` (n,) bool, ``mode`` (n,) px4 mode,
    ``failsafe`` (n,) bool, ``can_arm`` (n,) bool (the prearm bit: ARM possible in the current
    mode), ``mav_type`` (n,), ``sp_pos``/``sp_vel``/``sp_acc`` (n, 3) local NED
    setpoint (NaN unset), ``sp_yaw``/``sp_yaw_rate`` (n,), ``drops`` (n,) packets dropped.
    Position, velocity and attitude are the *estimate* (truth + the estimator's error; ``pos``
    about each vehicle's EKF origin); the truth is in ``true_lat``/``true_lon``/``true_alt``
    (n,), ``true_vel`` (n, 3), ``true_quat`` (n, 4), for HIL_STATE_QUATERNION only.
    """

    t: float
    unix0: float
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    quat: np.ndarray
    omega: np.ndarray
    euler: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    rel_alt: np.ndarray
    home_lat: np.ndarray
    home_lon: np.ndarray
    home_alt: np.ndarray
    landed_state: np.ndarray
    battery: np.ndarray
    thrust: np.ndarray
    armed: np.ndarray
    mode: np.ndarray
    failsafe: np.ndarray
    can_arm: np.ndarray
    mav_type: np.ndarray
    sp_pos: np.ndarray
    sp_vel: np.ndarray
    sp_acc: np.ndarray
    sp_yaw: np.ndarray
    sp_yaw_rate: np.ndarray
    drops: np.ndarray

    @property
    def boot_ms(self) -> int:
        return int(self.t * 1000.0) & 0xFFFFFFFF

    @property
    def usec(self) -> int:
        return int(self.t * 1e6)


def _body_from_ned(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate NED vectors (m, 3) into body FRD with quaternions q (m, 4) wxyz (R^T v)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r00 = 1 - 2 * (y * y + z * z); r01 = 2 * (x * y - w * z); r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z); r11 = 1 - 2 * (x * x + z * z); r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y); r21 = 2 * (y * z + w * x); r22 = 1 - 2 * (x * x + y * y)
    out = np.empty_like(v)
    out[:, 0] = r00 * v[:, 0] + r10 * v[:, 1] + r20 * v[:, 2]
    out[:, 1] = r01 * v[:, 0] + r11 * v[:, 1] + r21 * v[:, 2]
    out[:, 2] = r02 * v[:, 0] + r12 * v[:, 1] + r22 * v[:, 2]
    return out


def _cdeg(yaw: np.ndarray) -> np.ndarray:
    return (np.degrees(yaw) % 360.0 * 100.0).astype(np.int64) % 36000


def _i16(a):
    return np.clip(np.nan_to_num(a), -32767, 32767).astype(np.int16)


def _heartbeat(S: Snapshot, r):
    rec = layout("HEARTBEAT").empty(len(r))
    rec["type"] = S.mav_type[r]
    rec["autopilot"] = px4.MAV_AUTOPILOT_PX4
    armed = S.armed[r]
    mode = S.mode[r]
    rec["base_mode"] = _base_vec(mode, armed)
    cm = np.zeros(len(r), dtype=np.uint32)
    for m, (main, sub) in px4.PX4_MODE.items():
        cm[mode == m] = (main << 16) | (sub << 24)
    rec["custom_mode"] = cm
    status = np.where(armed, px4.MAV_STATE_ACTIVE, px4.MAV_STATE_STANDBY)
    status = np.where(S.failsafe[r], px4.MAV_STATE_CRITICAL, status)
    rec["system_status"] = status
    rec["mavlink_version"] = 3
    return rec


def _base_vec(mode, armed):
    """base_mode as px4.base_mode: auto/guided and stabilised, but POSCTL (manual input, stabilised)."""
    b = np.full(len(mode), px4.MODE_FLAG_CUSTOM_MODE_ENABLED | px4.MODE_FLAG_STABILIZE
                | px4.MODE_FLAG_AUTO | px4.MODE_FLAG_GUIDED, dtype=np.uint8)
    pos = mode == px4.POSCTL
    b[pos] = (px4.MODE_FLAG_CUSTOM_MODE_ENABLED | px4.MODE_FLAG_STABILIZE | px4.MODE_FLAG_MANUAL_INPUT_ENABLED)
    b[armed] |= px4.MODE_FLAG_SAFETY_ARMED
    return b


def _attitude(S, r):
    rec = layout("ATTITUDE").empty(len(r))
    rec["time_boot_ms"] = S.boot_ms
    rec["roll"], rec["pitch"], rec["yaw"] = S.euler[r, 0], S.euler[r, 1], S.euler[r, 2]
    rec["rollspeed"], rec["pitchspeed"], rec["yawspeed"] = S.omega[r, 0], S.omega[r, 1], S.omega[r, 2]
    return rec


def _attitude_quaternion(S, r):
    rec = layout("ATTITUDE_QUATERNION").empty(len(r))
    rec["time_boot_ms"] = S.boot_ms
    rec["q1"], rec["q2"], rec["q3"], rec["q4"] = S.quat[r, 0], S.quat[r, 1], S.quat[r, 2], S.quat[r, 3]
    rec["rollspeed"], rec["pitchspeed"], rec["yawspeed"] = S.omega[r, 0], S.omega[r, 1], S.omega[r, 2]
    return rec


def _local_position_ned(S, r):
    rec = layout("LOCAL_POSITION_NED").empty(len(r))
    rec["time_boot_ms"] = S.boot_ms
    rec["x"], rec["y"], rec["z"] = S.pos[r, 0], S.pos[r, 1], S.pos[r, 2]
    rec["vx"], rec["vy"], rec["vz"] = S.vel[r, 0], S.vel[r, 1], S.vel[r, 2]
    return rec


def _global_position_int(S, r):
    rec = layout("GLOBAL_POSITION_INT").empty(len(r))
    rec["time_boot_ms"] = S.boot_ms
    rec["lat"] = np.round(S.lat[r] * 1e7).astype(np.int64)
    rec["lon"] = np.round(S.lon[r] * 1e7).astype(np.int64)
    rec["alt"] = np.round(S.alt[r] * 1000).astype(np.int64)
    rec["relative_alt"] = np.round(S.rel_alt[r] * 1000).astype(np.int64)
    rec["vx"], rec["vy"], rec["vz"] = _i16(S.vel[r, 0] * 100), _i16(S.vel[r, 1] * 100), _i16(S.vel[r, 2] * 100)
    rec["hdg"] = _cdeg(S.euler[r, 2])
    return rec


def _gps_raw_int(S, r):
    rec = layout("GPS_RAW_INT").empty(len(r))
    rec["time_usec"] = S.usec
    rec["fix_type"] = 3
    rec["lat"] = np.round(S.lat[r] * 1e7).astype(np.int64)
    rec["lon"] = np.round(S.lon[r] * 1e7).astype(np.int64)
    rec["alt"] = np.round(S.alt[r] * 1000).astype(np.int64)
    rec["eph"] = 70
    rec["epv"] = 100
    gs = np.hypot(S.vel[r, 0], S.vel[r, 1])
    rec["vel"] = np.clip(gs * 100, 0, 65534).astype(np.uint16)
    rec["cog"] = np.where(gs > 0.1, _cdeg(np.arctan2(S.vel[r, 1], S.vel[r, 0])), 65535)
    rec["satellites_visible"] = 16
    rec["alt_ellipsoid"] = rec["alt"]
    rec["h_acc"], rec["v_acc"], rec["vel_acc"], rec["hdg_acc"] = 500, 800, 200, 0
    return rec


def _altitude(S, r):
    rec = layout("ALTITUDE").empty(len(r))
    rec["time_usec"] = S.usec
    rec["altitude_monotonic"] = S.alt[r]
    rec["altitude_amsl"] = S.alt[r]
    rec["altitude_local"] = -S.pos[r, 2]
    rec["altitude_relative"] = S.rel_alt[r]
    rec["altitude_terrain"] = np.nan
    rec["bottom_clearance"] = np.nan
    return rec


def _highres_imu(S, r):
    rec = layout("HIGHRES_IMU").empty(len(r))
    rec["time_usec"] = S.usec
    f = S.acc[r].copy()
    f[:, 2] -= 9.80665  # specific force = a - g (NED)
    fb = _body_from_ned(S.quat[r], f)
    rec["xacc"], rec["yacc"], rec["zacc"] = fb[:, 0], fb[:, 1], fb[:, 2]
    rec["xgyro"], rec["ygyro"], rec["zgyro"] = S.omega[r, 0], S.omega[r, 1], S.omega[r, 2]
    mag = _body_from_ned(S.quat[r], np.tile([0.21, 0.01, 0.42], (len(r), 1)))
    rec["xmag"], rec["ymag"], rec["zmag"] = mag[:, 0], mag[:, 1], mag[:, 2]
    rec["abs_pressure"] = 1013.25 * (1 - 2.25577e-5 * S.alt[r]) ** 5.25588
    rec["pressure_alt"] = S.alt[r]
    rec["temperature"] = 20.0
    rec["fields_updated"] = 0x1FFF
    return rec


def _odometry(S, r):
    rec = layout("ODOMETRY").empty(len(r))
    rec["time_usec"] = S.usec
    rec["frame_id"] = 1  # MAV_FRAME_LOCAL_NED
    rec["child_frame_id"] = 12  # MAV_FRAME_BODY_FRD
    rec["x"], rec["y"], rec["z"] = S.pos[r, 0], S.pos[r, 1], S.pos[r, 2]
    rec["q"] = S.quat[r]
    vb = _body_from_ned(S.quat[r], S.vel[r])
    rec["vx"], rec["vy"], rec["vz"] = vb[:, 0], vb[:, 1], vb[:, 2]
    rec["rollspeed"], rec["pitchspeed"], rec["yawspeed"] = S.omega[r, 0], S.omega[r, 1], S.omega[r, 2]
    rec["pose_covariance"] = np.nan
    rec["velocity_covariance"] = np.nan
    rec["estimator_type"] = 0  # MAV_ESTIMATOR_TYPE_UNKNOWN
    rec["quality"] = 100
    return rec


def _vfr_hud(S, r):
    rec = layout("VFR_HUD").empty(len(r))
    gs = np.hypot(S.vel[r, 0], S.vel[r, 1])
    rec["airspeed"] = gs
    rec["groundspeed"] = gs
    rec["heading"] = (np.degrees(S.euler[r, 2]) % 360).astype(np.int16)
    rec["throttle"] = np.clip(S.thrust[r] * 100, 0, 100).astype(np.uint16)
    rec["alt"] = S.alt[r]
    rec["climb"] = -S.vel[r, 2]
    return rec


def _position_target_local_ned(S, r):
    rec = layout("POSITION_TARGET_LOCAL_NED").empty(len(r))
    rec["time_boot_ms"] = S.boot_ms
    rec["coordinate_frame"] = 1
    p, v, a = S.sp_pos[r], S.sp_vel[r], S.sp_acc[r]
    mask = np.zeros(len(r), dtype=np.int64)
    for k, bit in enumerate((1, 2, 4)):
        mask |= np.where(np.isnan(p[:, k]), bit, 0)
        mask |= np.where(np.isnan(v[:, k]), bit << 3, 0)
        mask |= np.where(np.isnan(a[:, k]), bit << 6, 0)
    mask |= np.where(np.isnan(S.sp_yaw[r]), 1024, 0)
    mask |= np.where(np.isnan(S.sp_yaw_rate[r]), 2048, 0)
    rec["type_mask"] = mask
    rec["x"], rec["y"], rec["z"] = p[:, 0], p[:, 1], p[:, 2]
    rec["vx"], rec["vy"], rec["vz"] = v[:, 0], v[:, 1], v[:, 2]
    rec["afx"], rec["afy"], rec["afz"] = a[:, 0], a[:, 1], a[:, 2]
    rec["yaw"], rec["yaw_rate"] = S.sp_yaw[r], S.sp_yaw_rate[r]
    return rec


def _extended_sys_state(S, r):
    rec = layout("EXTENDED_SYS_STATE").empty(len(r))
    rec["vtol_state"] = 0
    rec["landed_state"] = S.landed_state[r]
    return rec


def _sys_status(S, r):
    rec = layout("SYS_STATUS").empty(len(r))
    # PX4 sets the prearm bit in `health` only, when it can arm in its current mode, never in
    # `present` / `enabled` (src/modules/mavlink/streams/SYS_STATUS.hpp)
    present = px4.SENSORS_ALL & ~px4.SENSOR_PREARM_CHECK
    rec["onboard_control_sensors_present"] = present
    rec["onboard_control_sensors_enabled"] = present
    rec["onboard_control_sensors_health"] = np.where(S.can_arm[r], px4.SENSORS_ALL, present)
    rec["load"] = 250
    rec["voltage_battery"] = _volts(S.battery[r]) * 1000
    rec["current_battery"] = np.where(S.armed[r], (S.thrust[r] * 2000).astype(np.int64) + 50, 50)
    rec["battery_remaining"] = np.clip(np.round(S.battery[r] * 100), 0, 100).astype(np.int8)
    rec["drop_rate_comm"] = 0
    rec["errors_comm"] = np.clip(S.drops[r], 0, 65535).astype(np.uint16)
    return rec


def _volts(soc):
    return 4 * (3.5 + 0.7 * np.clip(soc, 0, 1))


def _battery_status(S, r):
    rec = layout("BATTERY_STATUS").empty(len(r))
    rec["current_consumed"] = ((1 - S.battery[r]) * 5000).astype(np.int32)
    rec["energy_consumed"] = -1
    rec["temperature"] = 32767
    v = np.full((len(r), 10), 65535, dtype=np.uint16)
    v[:, 0] = (_volts(S.battery[r]) * 1000).astype(np.uint16)
    rec["voltages"] = v
    rec["current_battery"] = np.where(S.armed[r], (S.thrust[r] * 2000).astype(np.int64) + 50, 50)
    rec["id"] = 0
    rec["battery_function"] = 1
    rec["type"] = 3
    rec["battery_remaining"] = np.clip(np.round(S.battery[r] * 100), 0, 100).astype(np.int8)
    rec["charge_state"] = 1
    return rec


def _system_time(S, r):
    rec = layout("SYSTEM_TIME").empty(len(r))
    rec["time_unix_usec"] = int((S.unix0 + S.t) * 1e6)
    rec["time_boot_ms"] = S.boot_ms
    return rec


def _home_position(S, r):
    rec = layout("HOME_POSITION").empty(len(r))
    rec["latitude"] = np.round(S.home_lat[r] * 1e7).astype(np.int64)
    rec["longitude"] = np.round(S.home_lon[r] * 1e7).astype(np.int64)
    rec["altitude"] = np.round(S.home_alt[r] * 1000).astype(np.int64)
    q = np.zeros((len(r), 4), dtype=np.float32)
    q[:, 0] = 1.0
    rec["q"] = q
    rec["approach_x"] = rec["approach_y"] = rec["approach_z"] = 0.0
    rec["time_usec"] = S.usec
    return rec


def _estimator_status(S, r):
    rec = layout("ESTIMATOR_STATUS").empty(len(r))
    rec["time_usec"] = S.usec
    rec["flags"] = 0x3FF  # attitude, velocities, positions (rel/abs), predicted positions, GPS
    rec["vel_ratio"] = rec["pos_horiz_ratio"] = rec["pos_vert_ratio"] = 0.05
    rec["mag_ratio"] = rec["hagl_ratio"] = rec["tas_ratio"] = 0.05
    rec["pos_horiz_accuracy"] = 0.5
    rec["pos_vert_accuracy"] = 0.8
    return rec


def _gps_global_origin(S, r):
    rec = layout("GPS_GLOBAL_ORIGIN").empty(len(r))
    rec["latitude"] = np.round(S.home_lat[r] * 1e7).astype(np.int64)
    rec["longitude"] = np.round(S.home_lon[r] * 1e7).astype(np.int64)
    rec["altitude"] = np.round(S.home_alt[r] * 1000).astype(np.int64)
    rec["time_usec"] = S.usec
    return rec


def _hil_state_quaternion(S, r):
    """Ground truth, as PX4 SIH streams it when asked (SET_MESSAGE_INTERVAL 115; off by
    default): true attitude, rates, position (degE7, mm AMSL), velocity (cm/s), acceleration
    (mG, NED kinematic, as SIH fills it)."""
    rec = layout("HIL_STATE_QUATERNION").empty(len(r))
    rec["time_usec"] = S.usec
    rec["attitude_quaternion"] = S.true_quat[r]
    rec["rollspeed"], rec["pitchspeed"], rec["yawspeed"] = S.omega[r, 0], S.omega[r, 1], S.omega[r, 2]
    rec["lat"] = np.round(S.true_lat[r] * 1e7).astype(np.int64)
    rec["lon"] = np.round(S.true_lon[r] * 1e7).astype(np.int64)
    rec["alt"] = np.round(S.true_alt[r] * 1000).astype(np.int64)
    v = S.true_vel[r]
    rec["vx"], rec["vy"], rec["vz"] = _i16(v[:, 0] * 100), _i16(v[:, 1] * 100), _i16(v[:, 2] * 100)
    gs = np.clip(np.hypot(v[:, 0], v[:, 1]) * 100, 0, 65535).astype(np.uint16)
    rec["ind_airspeed"] = gs
    rec["true_airspeed"] = gs
    a = S.acc[r] * (1000.0 / 9.80665)
    rec["xacc"], rec["yacc"], rec["zacc"] = _i16(a[:, 0]), _i16(a[:, 1]), _i16(a[:, 2])
    return rec


PRODUCERS = {
    "GPS_GLOBAL_ORIGIN": _gps_global_origin, "HIL_STATE_QUATERNION": _hil_state_quaternion,
    "HEARTBEAT": _heartbeat, "ATTITUDE": _attitude, "ATTITUDE_QUATERNION": _attitude_quaternion,
    "LOCAL_POSITION_NED": _local_position_ned, "GLOBAL_POSITION_INT": _global_position_int,
    "GPS_RAW_INT": _gps_raw_int, "ALTITUDE": _altitude, "HIGHRES_IMU": _highres_imu,
    "ODOMETRY": _odometry, "VFR_HUD": _vfr_hud,
    "POSITION_TARGET_LOCAL_NED": _position_target_local_ned,
    "EXTENDED_SYS_STATE": _extended_sys_state, "SYS_STATUS": _sys_status,
    "BATTERY_STATUS": _battery_status, "SYSTEM_TIME": _system_time,
    "HOME_POSITION": _home_position, "ESTIMATOR_STATUS": _estimator_status,
}
#: message id -> name for the streams we can produce
PRODUCIBLE_IDS = {layout(name).msgid: name for name in PRODUCERS}


def produce(name: str, S: Snapshot, rows: np.ndarray) -> np.ndarray:
    """Payload records of message ``name`` for vehicles ``rows`` from snapshot ``S``."""
    return PRODUCERS[name](S, rows)


_EMPTY = np.zeros(0, dtype=np.int64)


class Streams:
    """Per-vehicle stream schedule of one link kind.

    ``interval[name]`` (n,) seconds (inf = off), ``due[name]`` (n,) next sim time it is due.

    Phases, as PX4's: each PX4 instance starts its streams when it boots, so a fleet's streams
    are not in step (250 vehicles' LOCAL_POSITION_NED do not all leave in one 10 ms slot).
    ``boot_s`` (n,) [s] is each vehicle's boot offset (default 0: all in step): stream k of
    vehicle i is due at ``t0 + boot_s[i] mod interval``. SET_MESSAGE_INTERVAL keeps a running
    stream's phase (PX4's MavlinkStream keeps its last send time: the next message leaves one
    new interval after the last one, or at once if that is past) and starts a stream that was
    off at once.
    """

    def __init__(self, n: int, rates: dict[str, float], t0: float = 0.0, boot_s: np.ndarray | None = None):
        self.n = n
        self.default = dict(rates)
        self.interval: dict[str, np.ndarray] = {}
        self.due: dict[str, np.ndarray] = {}
        boot = np.zeros(n) if boot_s is None else np.asarray(boot_s, float).reshape(n)
        for name in PRODUCERS:
            hz = rates.get(name, 0.0)
            iv = 1.0 / hz if hz > 0 else np.inf
            self.interval[name] = np.full(n, iv)
            self.due[name] = t0 + (np.mod(boot, iv) if np.isfinite(iv) else np.zeros(n))
        self.next_any = {name: float(self.due[name].min()) if n else t0 for name in PRODUCERS}

    def set_interval(self, i: int, name: str, interval_us: float, t: float) -> None:
        """SET_MESSAGE_INTERVAL semantics: -1 off, 0 default rate, else the interval (µs)."""
        if interval_us < 0:
            iv = np.inf
        elif interval_us == 0:
            hz = self.default.get(name, 0.0)
            iv = 1.0 / hz if hz > 0 else np.inf
        else:
            iv = max(interval_us * 1e-6, 1e-3)
        old = self.interval[name][i]
        due = t
        if np.isfinite(old) and np.isfinite(iv):  # running: keep the phase (last send + new interval)
            due = max(t, self.due[name][i] - old + iv)
        self.interval[name][i] = iv
        self.due[name][i] = due
        self.next_any[name] = min(self.next_any[name], due)

    def interval_us(self, i: int, name: str) -> int:
        iv = self.interval[name][i]
        return -1 if not np.isfinite(iv) else int(round(iv * 1e6))

    def due_rows(self, name: str, t: float, active: np.ndarray) -> np.ndarray:
        """Rows due at ``t`` among ``active`` (bool (n,)); advances their due times."""
        if self.next_any[name] > t + 1e-9:
            return _EMPTY
        due = self.due[name]
        rows = np.flatnonzero(due <= t + 1e-9)
        if rows.size:
            iv = self.interval[name][rows]
            nd = due[rows] + iv
            late = nd <= t  # fell behind (or rate above the loop rate): re-phase
            nd[late] = t + iv[late]
            due[rows] = nd
            rows = rows[active[rows]]  # muted vehicles keep their schedule but send nothing
        self.next_any[name] = float(due.min())
        return rows
