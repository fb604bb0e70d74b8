"""Record reference flights of real PX4 SITL (SIH quadrotor) with truth beside estimate.

    python benchmarks/px4/record.py --manoeuvre hover --tuning tuned --vehicles 6 \
        [--first 0] [--batches 1] [--seed 1] [--out tests/data/px4_sih] [--workdir DIR]
    python benchmarks/px4/record.py --list

Each batch boots ``--vehicles`` co-located PX4 SIH instances (``<px4-sitl>/start 1 WORKDIR/iK K``
one after the other, ``--boot-stagger`` s apart in random order; ``--boot-stagger 0`` boots them
all at once with ``start N WORKDIR FIRST``), and flies every vehicle through the same procedure,
one thread per vehicle, pymavlink only (ground station sysid 245 / compid 190, listening on UDP
14540+i):

1. wait for HEARTBEAT, HOME_POSITION, GPS_GLOBAL_ORIGIN (asked for with REQUEST_MESSAGE) and the
   SYS_STATUS pre-arm bit ("Ready for takeoff");
2. arm at PX4 boot time 8 s + the flight's slot: distinct slots 0, 2, 4, ... s (+ up to 0.5 s),
   shuffled over all flights of the invocation. SIH seeds its noise generator with a constant,
   so the noise at a given PX4 boot time is the same in every boot: flights whose manoeuvres
   start < 1 s apart in boot time repeat nearly the same noise (measured: error correlation up
   to 1.0), and instances booted at the same moment see the same noise at the same moment
   (correlation up to 0.95), hence the slots and the staggered boots;
3. ARM; at arming + 2 s NAV_TAKEOFF with NaN altitude (PX4 climbs to MIS_TAKEOFF_ALT, set to
   ``--takeoff-alt``); wait until above 0.8 of it with |vz| < 0.1 m/s and >= 8 s after the command;
4. at arming + 16 s (PX4 time; later if the take-off has not settled) stream zero-velocity
   SET_POSITION_TARGET_LOCAL_NED (type_mask 3527) at 20 Hz for 2 s, DO_SET_MODE OFFBOARD (1, 6),
   keep streaming 2 s more: the manoeuvre starts at arming + 20 s;
5. fly the manoeuvre's segments (each setpoint re-sent every 50 ms, segment times on PX4's clock,
   from time_boot_ms);
6. NAV_LAND, wait for PX4's auto-disarm (force-disarm after 90 s), stop PX4.

Then it reads the ULog each instance wrote (``WORKDIR/i/log/**.ulg``, PX4 logs from boot to the
first disarm). Ground truth needs no SDLOG_PROFILE bit: PX4's logged_topics.cpp adds
``vehicle_local_position_groundtruth`` (50 Hz), ``vehicle_attitude_groundtruth`` and
``vehicle_global_position_groundtruth`` for every SITL build (CONFIG_ARCH_BOARD_PX4_SITL; on
hardware SYS_HITL >= 1), and this build's logs have them (checked on a ULog). It then writes
one compact ``.npz`` per vehicle and flight into ``OUT/<tuning>/<manoeuvre>/``. The file
format (keys, units, frames) is described in ``tests/data/px4_sih/README.md`` and in
``write_run`` below. Never imports fleetctl or sitl_mock.

Tunings: ``tuned`` = EKF2_ACC_NOISE 1.0, EKF2_GYR_NOISE 0.09 (matches the estimator to SIH's IMU
noise); ``px4-default`` = PX4 out of the box. Both set MIS_TAKEOFF_ALT (default 5 m, the altitude
fleetctl's missions fly at).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import glob
import json
import math
import os
import random
import shutil
import subprocess
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

# PX4 SITL beside the checkout (../shared/px4-sitl), as the tests and fly.py find it
PX4_SITL = os.environ.get("FLEETCTL_PX4_SITL") or os.environ.get("PX4_SITL_DIR") or os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "shared", "px4-sitl")
PX4_COMMIT = "a70a5583931d3294018417afe59dfa3b0e23b07d"
GCS_SYSID, GCS_COMPID = 245, 190
EARTH_R = 6371000.0  # m, PX4's CONSTANTS_RADIUS_OF_EARTH (MapProjection)

TUNINGS = {
    "tuned": {"EKF2_ACC_NOISE": "1.0", "EKF2_GYR_NOISE": "0.09"},
    "px4-default": {},
}

# SET_POSITION_TARGET_LOCAL_NED type_mask (bits set = ignored), yaw and yaw rate always ignored.
MASK_VEL = 3527      # velocity only
MASK_POS = 3576      # position only
MASK_VELACC = 3079   # velocity + acceleration (feed-forward)
MASK_ACC = 3135      # acceleration only (PX4: gravity-compensated, NED)
KIND_MASK = {"vel": MASK_VEL, "pos": MASK_POS, "velacc": MASK_VELACC, "acc": MASK_ACC}
KIND_CODE = {"vel": 0, "pos": 1, "velacc": 2, "acc": 3}
FF_GAIN = 1.0  # 1/s: SIH drag SIH_KDV / SIH_MASS = 1.0 N/(m/s) / 1 kg
ARM_BASE_S = 8.0          # PX4 boot time of arming for slot 0 (instances are ready after ~4-6.5 s)
TAKEOFF_AFTER_ARM_S = 2.0  # NAV_TAKEOFF this long after arming (PX4 time)
STREAM_AFTER_ARM_S = 16.0  # zero-velocity stream starts this long after arming (take-off takes 11-12 s)


@dataclass(frozen=True)
class Segment:
    """One offboard segment: ``kind`` in vel | pos | velacc | acc, ``dur`` s (PX4 time).

    vel: ``v`` NED m/s.  pos: ``p`` NED m *relative to the estimated position at the start of the
    manoeuvre*.  velacc: ``v`` NED m/s with feed-forward a = FF_GAIN * v.  acc: ``a`` NED m/s².
    """
    dur: float
    kind: str
    vec: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _vel(d, v):
    return Segment(d, "vel", v)


def _steps(kind):
    out = []
    for speed in (1.0, 2.0):
        for axis in ((1, 0, 0), (0, 1, 0)):
            out.append(Segment(12.0, kind, tuple(speed * a for a in axis)))
            out.append(Segment(8.0, kind, (0.0, 0.0, 0.0)))
    return out


MANOEUVRES: dict[str, tuple[str, list[Segment]]] = {
    "hover": ("60 s zero-velocity offboard hover", [_vel(60.0, (0, 0, 0))]),
    "hover_pos": ("30 s position hold at the position estimate at the start",
                  [Segment(30.0, "pos", (0.0, 0.0, 0.0))]),
    "origin": ("no flight: boot, wait until ready, 10 s on the ground (origin and on-ground estimate)", []),
    "vel_step": ("velocity steps 1 m/s N, E, 2 m/s N, E (12 s each, 8 s of v = 0 after each)",
                 _steps("vel")),
    "vel_step_ff": ("vel_step with acceleration feed-forward a = v_cmd * 1/s (cancels SIH drag), "
                    "type_mask 3079", _steps("velacc")),
    "acc_step": ("acceleration-only (type_mask 3135): +1/-1 m/s² N 3 s each, +1/-1 m/s² E 3 s "
                 "each, 2 s a = 0, then 6 s v = 0",
                 [Segment(3.0, "acc", (1, 0, 0)), Segment(3.0, "acc", (-1, 0, 0)),
                  Segment(3.0, "acc", (0, 1, 0)), Segment(3.0, "acc", (0, -1, 0)),
                  Segment(2.0, "acc", (0, 0, 0)), _vel(6.0, (0, 0, 0))]),
    "climb": ("vertical velocity steps vz = -1, 0, +1, 0, -2, 0, +2, 0 m/s (NED, - is up)",
              [_vel(6, (0, 0, -1)), _vel(6, (0, 0, 0)), _vel(4, (0, 0, 1)), _vel(6, (0, 0, 0)),
               _vel(5, (0, 0, -2)), _vel(6, (0, 0, 0)), _vel(4, (0, 0, 2)), _vel(6, (0, 0, 0))]),
    "mixed": ("16 s mixed: 4 s v=(1.5,0,-0.5), 4 s v=(0,1.5,0), 3 s a=(-1,-1,0) (acc only), "
              "5 s v=0",
              [_vel(4, (1.5, 0, -0.5)), _vel(4, (0, 1.5, 0)), Segment(3, "acc", (-1, -1, 0)),
               _vel(5, (0, 0, 0))]),
}
#: storage rate of the resampled ULog grid, Hz: 10 Hz resolves the velocity loop (63 % in ~1 s) and
#: the estimate errors (tau of seconds); the short acceleration manoeuvres keep 25 Hz
GRID_HZ = {"acc_step": 25.0, "mixed": 25.0}
GRID_HZ_DEFAULT = 10.0
#: MAVLink rows kept per second (LOCAL_POSITION_NED, GLOBAL_POSITION_INT; ODOMETRY see compact): the
#: co-located hovers feed the relative-position comparison
MAV_DECIMATE_HZ = {"hover": 2.0, "hover_pos": 2.0}
MAV_DECIMATE_DEFAULT = 1.0
LPSP_HZ = 5.0    # vehicle_local_position_setpoint rows kept per second
BIAS_HZ = 1.0    # estimator_sensor_bias rows kept per second


class RecordError(Exception):
    """A flight or extraction step failed (message says which vehicle and step)."""


# ---------------------------------------------------------------------------------------------
# geodesy: PX4's MapProjection (azimuthal equidistant about a reference), vectorised
def project(lat_deg, lon_deg, ref_lat_deg, ref_lon_deg):
    """(lat, lon) deg -> (north, east) m about the reference, as PX4's MapProjection::project."""
    lat, lon = np.radians(np.asarray(lat_deg, float)), np.radians(np.asarray(lon_deg, float))
    rlat, rlon = math.radians(ref_lat_deg), math.radians(ref_lon_deg)
    cdl = np.cos(lon - rlon)
    arg = np.clip(math.sin(rlat) * np.sin(lat) + math.cos(rlat) * np.cos(lat) * cdl, -1.0, 1.0)
    c = np.arccos(arg)
    k = np.where(np.abs(c) < 1e-12, 1.0, c / np.where(np.abs(c) < 1e-12, 1.0, np.sin(c)))
    x = k * (math.cos(rlat) * np.sin(lat) - math.sin(rlat) * np.cos(lat) * cdl) * EARTH_R
    y = k * np.cos(lat) * np.sin(lon - rlon) * EARTH_R
    return x, y


def reproject(x, y, ref_lat_deg, ref_lon_deg):
    """(north, east) m about the reference -> (lat, lon) deg, as PX4's MapProjection::reproject."""
    xr, yr = np.asarray(x, float) / EARTH_R, np.asarray(y, float) / EARTH_R
    rlat, rlon = math.radians(ref_lat_deg), math.radians(ref_lon_deg)
    c = np.hypot(xr, yr)
    cs = np.where(c == 0, 1.0, c)
    sc, cc = np.sin(c), np.cos(c)
    lat = np.where(c == 0, rlat, np.arcsin(cc * math.sin(rlat) + xr * sc * math.cos(rlat) / cs))
    lon = np.where(c == 0, rlon, rlon + np.arctan2(yr * sc, cs * math.cos(rlat) * cc - xr * math.sin(rlat) * sc))
    return np.degrees(lat), np.degrees(lon)


# ---------------------------------------------------------------------------------------------
@dataclass
class Pilot:
    """Flies one PX4 instance through the procedure; records MAVLink traffic it needs."""
    index: int                 # PX4 instance number i (sysid i+1)
    manoeuvre: str
    takeoff_alt: float
    arm_slot: float             # s after ARM_BASE_S (PX4 boot time) to arm at
    log: callable
    conn: object = None
    sysid: int = 0
    boot_wall: float | None = None       # wall time at which the latest time_boot_ms came
    last_boot: float = 0.0               # that time_boot_ms, s
    wall_first: float = 0.0              # wall time at the start of the first segment
    hb: object = None
    sp: tuple | None = None              # (type_mask, pos, vel, acc)
    next_sp: float = 0.0
    events: dict = field(default_factory=dict)
    segments: list = field(default_factory=list)
    mav: dict = field(default_factory=lambda: {k: [] for k in
                                               ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                                                "ODOMETRY", "GPS_GLOBAL_ORIGIN", "HOME_POSITION")})
    statustext: list = field(default_factory=list)
    lpn: object = None
    sys_status: object = None
    acks: dict = field(default_factory=dict)
    error: str | None = None

    def open(self, wait_s: float = 120.0):
        """Bind UDP 14540+i (where PX4 instance i sends); waits while another program holds it."""
        self.sysid = self.index + 1
        t0 = time.time()
        while True:
            try:
                self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + self.index}",
                                                       source_system=GCS_SYSID, source_component=GCS_COMPID,
                                                       dialect="common", autoreconnect=False)
                return
            except OSError as e:
                if time.time() - t0 > wait_s:
                    raise RecordError(f"UDP port {14540 + self.index} (instance {self.index}): {e.strerror}; "
                                      f"another program listens there") from None
                time.sleep(2.0)

    # -- clock: PX4 boot time (s) = time_boot_ms of the latest message + wall time since it came
    #    (PX4 SITL runs lockstep: on a busy machine its clock runs slower than the wall clock)
    def px4_now(self) -> float:
        if self.boot_wall is None:
            return float("nan")
        return self.last_boot + (time.time() - self.boot_wall)

    def _clock(self, boot_s: float):
        self.last_boot = boot_s
        self.boot_wall = time.time()

    def handle(self, m):
        if m.get_srcSystem() != self.sysid:
            return
        typ = m.get_type()
        now = time.time()
        if hasattr(m, "time_boot_ms"):
            self._clock(m.time_boot_ms / 1000.0)
        if typ == "HEARTBEAT" and m.get_srcComponent() == 1:
            self.hb = m
        elif typ == "SYS_STATUS":
            self.sys_status = m
        elif typ == "STATUSTEXT":
            self.statustext.append((self.px4_now(), m.text))
        elif typ == "COMMAND_ACK":
            self.acks[m.command] = (m.result, now)
        if typ in self.mav:
            if typ == "LOCAL_POSITION_NED":
                self.lpn = m
            self.mav[typ].append((now, m.to_dict()))

    def pump(self, seconds: float | None = None, until=None, timeout: float = 60.0, what: str = "",
             px4_time: bool = False):
        """Process messages and stream the current setpoint every 50 ms.

        Returns when ``until()`` is true, or after ``seconds`` (wall, or PX4 time if
        ``px4_time``); raises RecordError after ``timeout`` wall seconds if ``until`` never held.
        """
        t_wall0 = time.time()
        t_px0 = self.px4_now()
        while True:
            m = self.conn.recv_match(blocking=True, timeout=0.01)
            while m is not None:
                self.handle(m)
                m = self.conn.recv_match(blocking=False)
            now = time.time()
            if self.sp is not None and now >= self.next_sp:
                self.send_sp()
                self.next_sp = max(self.next_sp + 0.05, now - 0.02)
            if until is not None and until():
                return
            if seconds is not None:
                if px4_time and not math.isnan(t_px0):
                    if self.px4_now() - t_px0 >= seconds:
                        return
                elif now - t_wall0 >= seconds:
                    return
            if now - t_wall0 > timeout:
                if until is not None:
                    raise RecordError(f"vehicle {self.sysid}: timed out after {timeout:g} s waiting for {what}")
                return

    def send_sp(self):
        mask, p, v, a = self.sp
        self.conn.mav.set_position_target_local_ned_send(
            int(max(self.px4_now(), 0) * 1000) & 0xFFFFFFFF, self.sysid, 1,
            mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask, p[0], p[1], p[2], v[0], v[1], v[2],
            a[0], a[1], a[2], 0.0, 0.0)

    def command(self, cmd: int, params, what: str, tries: int = 5, accept=(0,)):
        for _ in range(tries):
            self.acks.pop(cmd, None)
            self.conn.mav.command_long_send(self.sysid, 1, cmd, 0, *params)
            try:
                self.pump(until=lambda: cmd in self.acks, timeout=1.0, what=f"{what} ack")
            except RecordError:
                continue
            if self.acks[cmd][0] in accept:
                return
            self.pump(seconds=0.5)
        res = self.acks.get(cmd, ("none",))[0]
        raise RecordError(f"vehicle {self.sysid}: {what} not accepted (last result {res})")

    def armed(self) -> bool:
        return self.hb is not None and bool(self.hb.base_mode & 128)

    def main_mode(self) -> int:
        return -1 if self.hb is None else (self.hb.custom_mode >> 16) & 0xFF

    def mark(self, name: str):
        self.events[name] = self.px4_now()

    # -- the procedure
    def fly(self):
        try:
            self._fly()
        except Exception as e:  # noqa: BLE001 -- reported per vehicle, batch continues
            self.error = f"{type(e).__name__}: {e}"
            self.log(f"v{self.sysid}: FAILED {self.error}")
            if not isinstance(e, RecordError):
                self.log(traceback.format_exc())
            try:
                self.sp = None
                if self.armed():
                    self.conn.mav.command_long_send(self.sysid, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0)
            except Exception:  # noqa: BLE001
                pass

    def _fly(self):
        mav = mavutil.mavlink
        self.pump(until=lambda: self.hb is not None, timeout=40, what="HEARTBEAT")
        self.mark("heartbeat")
        # lighter link: drop streams nobody here reads (the ULog has them at full rate)
        for msg_id, hz in ((105, 0), (31, 0), (30, 20)):   # HIGHRES_IMU, ATTITUDE_QUATERNION, ATTITUDE
            self.conn.mav.command_long_send(self.sysid, 1, 511, 0, msg_id, -1 if hz == 0 else 1e6 / hz, 0, 0, 0, 0, 0)
        prearm = mav.MAV_SYS_STATUS_PREARM_CHECK

        def ready():
            return (bool(self.mav["HOME_POSITION"]) and bool(self.mav["GPS_GLOBAL_ORIGIN"])
                    and self.sys_status is not None
                    and bool(self.sys_status.onboard_control_sensors_health & prearm))
        t_req = 0.0
        t0 = time.time()
        while not ready():
            if time.time() - t_req > 2.0:
                t_req = time.time()
                self.conn.mav.command_long_send(self.sysid, 1, 512, 0, 49, 0, 0, 0, 0, 0, 0)   # GPS_GLOBAL_ORIGIN
                self.conn.mav.command_long_send(self.sysid, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)  # HOME_POSITION
            self.pump(seconds=0.2)
            if time.time() - t0 > 60:
                raise RecordError(f"vehicle {self.sysid}: not ready for takeoff after 60 s")
        self.mark("ready")
        if not MANOEUVRES[self.manoeuvre][1]:      # origin only: no flight
            self.wall_first = time.time()
            self.pump(seconds=10.0, px4_time=True)
            self.mark("end")
            return
        # the schedule is on PX4's clock, so that the noise a manoeuvre sees is set by its slot
        arm_at = ARM_BASE_S + self.arm_slot
        if self.px4_now() > arm_at:
            self.log(f"v{self.sysid}: ready only at {self.px4_now():.1f} s boot time, after the arming slot {arm_at:.1f} s")
        self.pump(until=lambda: self.px4_now() >= arm_at, timeout=arm_at + 30, what="arming time")
        self.command(400, (1, 0, 0, 0, 0, 0, 0), "ARM")
        self.pump(until=self.armed, timeout=5, what="armed HEARTBEAT")
        self.mark("armed")
        z_ground = self.lpn.z
        self.pump(until=lambda: self.px4_now() >= arm_at + TAKEOFF_AFTER_ARM_S, timeout=10, what="take-off time")
        nan = float("nan")
        self.command(22, (nan, nan, nan, nan, nan, nan, nan), "TAKEOFF")
        self.mark("takeoff")
        t_to = time.time()
        self.pump(until=lambda: (time.time() - t_to >= 8.0 and z_ground - self.lpn.z > 0.8 * self.takeoff_alt
                                 and abs(self.lpn.vz) < 0.1), timeout=60, what="take-off altitude")
        self.mark("airborne")
        self.pump(until=lambda: self.px4_now() >= arm_at + STREAM_AFTER_ARM_S, timeout=60, what="stream time")
        zero = (0.0, 0.0, 0.0)
        self.sp = (MASK_VEL, zero, zero, zero)
        self.next_sp = 0.0
        t_stream = self.px4_now()
        self.pump(until=lambda: self.px4_now() >= t_stream + 2.0, timeout=10, what="2 s of setpoints")
        self.mark("stream")
        self.command(176, (1, 6, 0, 0, 0, 0, 0), "DO_SET_MODE OFFBOARD")
        self.pump(until=lambda: self.main_mode() == 6, timeout=5, what="OFFBOARD mode")
        self.mark("offboard")
        self.pump(until=lambda: self.px4_now() >= t_stream + 4.0, timeout=10, what="2 s in OFFBOARD")
        p0 = (self.lpn.x, self.lpn.y, self.lpn.z)
        for seg in MANOEUVRES[self.manoeuvre][1]:
            v = a = p = zero
            if seg.kind == "vel":
                v = seg.vec
            elif seg.kind == "velacc":
                v = seg.vec
                a = tuple(FF_GAIN * c for c in seg.vec)
            elif seg.kind == "acc":
                a = seg.vec
            elif seg.kind == "pos":
                p = tuple(p0[k] + seg.vec[k] for k in range(3))
            self.sp = (KIND_MASK[seg.kind], tuple(map(float, p)), tuple(map(float, v)), tuple(map(float, a)))
            self.send_sp()
            self.next_sp = time.time() + 0.05
            t_start = self.px4_now()
            if not self.segments:
                self.wall_first = time.time()
            self.pump(seconds=seg.dur, px4_time=True, timeout=seg.dur * 4 + 5)
            if self.main_mode() != 6:
                raise RecordError(f"vehicle {self.sysid}: left OFFBOARD during the manoeuvre (mode {self.main_mode()})")
            self.segments.append((t_start, self.px4_now(), KIND_CODE[seg.kind], *self.sp[1], *self.sp[2], *self.sp[3]))
        self.mark("end")
        self.sp = None
        self.command(21, (0, 0, 0, nan, nan, nan, nan), "LAND")
        self.mark("land")
        try:
            self.pump(until=lambda: not self.armed(), timeout=90, what="auto-disarm after landing")
        except RecordError:
            self.log(f"v{self.sysid}: no auto-disarm in 90 s, forcing disarm")
            self.command(400, (0, 21196, 0, 0, 0, 0, 0), "force DISARM")
            self.pump(until=lambda: not self.armed(), timeout=5, what="disarmed HEARTBEAT")
        self.mark("disarmed")
        self.pump(seconds=1.0)   # let the logger close the file


# ---------------------------------------------------------------------------------------------
def _quat_to_euler(q):
    """(n, 4) w, x, y, z -> (n, 3) roll, pitch, yaw rad (ZYX)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def _interp(t_grid, t, y):
    y = np.asarray(y, float)
    if y.ndim == 1:
        return np.interp(t_grid, t, y)
    return np.stack([np.interp(t_grid, t, y[:, k]) for k in range(y.shape[1])], axis=1)


def _unwrap_interp(t_grid, t, ang):
    return np.angle(np.exp(1j * _interp(t_grid, t, np.unwrap(ang, axis=0))))


def _cols(d, names):
    return np.stack([np.asarray(d[n], float) for n in names], axis=1)


def extract(ulog_path: str, p: Pilot, meta: dict) -> dict:
    """The ULog + MAVLink record of one flight as a dict of compact arrays (see write_run)."""
    from pyulog import ULog

    topics = ["vehicle_local_position", "vehicle_local_position_groundtruth", "vehicle_attitude",
              "vehicle_attitude_groundtruth", "estimator_sensor_bias", "vehicle_local_position_setpoint",
              "estimator_status_flags"]
    u = ULog(ulog_path, topics)
    have = {d.name for d in u.data_list}
    need = {"vehicle_local_position", "vehicle_local_position_groundtruth", "vehicle_attitude",
            "vehicle_attitude_groundtruth"}
    if need - have:
        raise RecordError(f"{ulog_path}: topics not logged: {sorted(need - have)}")
    D = {n: u.get_dataset(n).data for n in have}
    ev = p.events
    if p.segments:
        t_first = p.segments[0][0]
        t_begin, t_end = ev["stream"] - 2.0, ev["end"]    # zero-velocity stream start .. end of manoeuvre
    else:                                                # origin only: ready .. end, on the ground
        t_first = t_begin = ev["ready"]
        t_end = ev["end"]
    hz = GRID_HZ.get(p.manoeuvre, GRID_HZ_DEFAULT)

    lp, gt = D["vehicle_local_position"], D["vehicle_local_position_groundtruth"]
    t_lp = lp["timestamp_sample"] / 1e6
    t_gt = gt["timestamp_sample"] / 1e6
    lo, hi = max(t_begin, t_gt[0], t_lp[0]), min(t_end, t_gt[-1], t_lp[-1])
    if hi - lo < 0.8 * (t_end - t_begin):
        raise RecordError(f"{ulog_path}: log covers {lo:.1f}..{hi:.1f} s, flight {t_begin:.1f}..{t_end:.1f} s")
    t = np.arange(math.ceil(lo * hz) / hz, hi, 1.0 / hz)

    # frames: truth is NED about SIH's reference (the true home, SIH_LOC_LAT0/LON0/H0 as float32);
    # the estimate is NED about EKF2's origin. origin_ned = EKF origin in the home frame.
    home = (float(gt["ref_lat"][-1]), float(gt["ref_lon"][-1]), float(gt["ref_alt"][-1]))
    win = (t_lp >= t_begin) & (t_lp <= t_end)
    refs = np.unique(np.stack([lp["ref_lat"][win], lp["ref_lon"][win], lp["ref_alt"][win]], 1), axis=0)
    ref_changes = len(refs) - 1
    o_lat, o_lon, o_alt = (float(lp["ref_lat"][win][-1]), float(lp["ref_lon"][win][-1]), float(lp["ref_alt"][win][-1]))
    on, oe = project(o_lat, o_lon, home[0], home[1])
    origin_ned = np.array([float(on), float(oe), -(o_alt - home[2])])

    out = {
        "t": (t - t_first).astype(np.float32),
        "truth_pos": _interp(t, t_gt, _cols(gt, ["x", "y", "z"])).astype(np.float32),
        "truth_vel": _interp(t, t_gt, _cols(gt, ["vx", "vy", "vz"])).astype(np.float32),
        "est_pos": _interp(t, t_lp, _cols(lp, ["x", "y", "z"])).astype(np.float32),
        "est_vel": _interp(t, t_lp, _cols(lp, ["vx", "vy", "vz"])).astype(np.float32),
        "origin_ned": origin_ned.astype(np.float64),
        "origin_lla": np.array([o_lat, o_lon, o_alt]),
        "home_lla": np.array(home),
    }
    att, agt = D["vehicle_attitude"], D["vehicle_attitude_groundtruth"]
    e_est = _quat_to_euler(_cols(att, [f"q[{k}]" for k in range(4)]))
    e_gt = _quat_to_euler(_cols(agt, [f"q[{k}]" for k in range(4)]))
    t_agt = (agt["timestamp_sample"] if "timestamp_sample" in agt else agt["timestamp"]) / 1e6
    out["est_euler"] = _unwrap_interp(t, att["timestamp_sample"] / 1e6, e_est).astype(np.float16)
    out["truth_euler"] = _unwrap_interp(t, t_agt, e_gt).astype(np.float16)

    def window(tt, hz_keep):
        idx = np.nonzero((tt >= t_begin - 1.0) & (tt <= t_end + 0.5))[0]
        if len(idx) == 0:
            return idx
        _, first = np.unique(np.floor((tt[idx] - tt[idx][0]) * hz_keep), return_index=True)
        return idx[first]

    if "estimator_sensor_bias" in D:
        b = D["estimator_sensor_bias"]
        tb = b["timestamp_sample"] / 1e6
        m = window(tb, BIAS_HZ)
        out["bias_t"] = (tb[m] - t_first).astype(np.float32)
        out["bias_accel"] = _cols(b, [f"accel_bias[{k}]" for k in range(3)])[m].astype(np.float32)
        out["bias_gyro"] = _cols(b, [f"gyro_bias[{k}]" for k in range(3)])[m].astype(np.float32)
    if "vehicle_local_position_setpoint" in D:
        # PX4's position controller output: velocity setpoint, acceleration setpoint (the
        # velocity PID's output plus feed-forward) and thrust vector (normalised), float16
        s = D["vehicle_local_position_setpoint"]
        ts = s["timestamp"] / 1e6
        m = window(ts, LPSP_HZ)
        out["lpsp_t"] = (ts[m] - t_first).astype(np.float32)
        out["lpsp_vel"] = _cols(s, ["vx", "vy", "vz"])[m].astype(np.float16)
        out["lpsp_acc"] = _cols(s, [f"acceleration[{k}]" for k in range(3)])[m].astype(np.float16)
        out["lpsp_thrust"] = _cols(s, [f"thrust[{k}]" for k in range(3)])[m].astype(np.float16)
    if "estimator_status_flags" in D:
        f = D["estimator_status_flags"]
        tf = f["timestamp"] / 1e6
        m = np.nonzero((tf >= t_begin - 1.0) & (tf <= t_end + 0.5))[0]
        out["flags_t"] = (tf[m] - t_first).astype(np.float32)
        keys = [k for k in ("cs_gnss_pos", "cs_gps", "cs_baro_hgt", "cs_gps_hgt", "cs_gnss_hgt", "cs_rng_hgt") if k in f]
        out["flags_names"] = np.array(keys)
        out["flags"] = np.stack([np.asarray(f[k], np.uint8) for k in keys], 1)[m]
    # segments as flown: start/end (s, PX4 clock, relative to the first segment), kind code, p, v, a
    seg = np.array(p.segments, float).reshape(-1, 12)
    seg[:, 0:2] -= t_first
    out["segments"] = seg.astype(np.float32)

    # what MAVLink reported (decimated), times: boot = PX4 time_boot_ms / time_usec, host = receive time
    dec = MAV_DECIMATE_HZ.get(p.manoeuvre, MAV_DECIMATE_DEFAULT)

    def mav_rows(name, tkey, scale, fields, prefix, dtype, dec=dec):
        rows = p.mav[name]
        if not rows:
            return
        tb = np.array([d[tkey] * scale for _, d in rows])
        th = np.array([h for h, _ in rows])
        idx = np.nonzero((tb >= t_begin - 1.0) & (tb <= t_end + 0.5))[0]
        if len(idx) == 0:
            return
        _, first = np.unique(np.floor((tb[idx] - tb[idx][0]) * dec), return_index=True)  # one per 1/dec s
        idx = idx[first]
        out[f"{prefix}_t"] = (tb[idx] - t_first).astype(np.float32)
        out[f"{prefix}_host"] = (th[idx] - p.wall_first).astype(np.float32)
        out[prefix] = np.array([[rows[i][1][f] for f in fields] for i in idx], float).astype(dtype)

    mav_rows("LOCAL_POSITION_NED", "time_boot_ms", 1e-3, ["x", "y", "z", "vx", "vy", "vz"], "mav_lpn", np.float32)
    # lat, lon degE7; alt (AMSL), relative_alt mm; vx, vy, vz cm/s
    mav_rows("GLOBAL_POSITION_INT", "time_boot_ms", 1e-3, ["lat", "lon", "alt", "relative_alt", "vx", "vy", "vz"],
             "mav_gpi", np.int32)
    mav_rows("ODOMETRY", "time_usec", 1e-6, ["x", "y", "z", "vx", "vy", "vz", "frame_id", "child_frame_id"],
             "mav_odom", np.float32, dec=1.0)
    go = [d for _, d in p.mav["GPS_GLOBAL_ORIGIN"]]
    out["mav_origin"] = np.array([[d["latitude"], d["longitude"], d["altitude"], d.get("time_usec", 0)] for d in go], np.int64)
    hp = [d for _, d in p.mav["HOME_POSITION"]]
    out["mav_home"] = np.array([[d["latitude"], d["longitude"], d["altitude"]] for d in hp[-1:]], np.int64)
    out["mav_home_xyz"] = np.array([[d["x"], d["y"], d["z"]] for d in hp[-1:]], np.float32)

    params = u.initial_parameters
    meta.update({
        "px4_commit": PX4_COMMIT,
        "ulog": os.path.basename(ulog_path),
        "t_first_boot_s": t_first,
        "wall_unix_at_t0": p.wall_first,
        "grid_hz": hz, "mavlink_decimated_hz": dec,
        "events_boot_s": {k: round(v, 3) for k, v in ev.items()},
        "ekf_origin_changes_in_window": int(ref_changes),
        "params": {k: (float(params[k]) if isinstance(params.get(k), float) else params.get(k))
                   for k in ("EKF2_ACC_NOISE", "EKF2_GYR_NOISE", "MIS_TAKEOFF_ALT", "SIH_KDV", "SIH_MASS",
                             "MPC_XY_VEL_P_ACC", "MPC_XY_VEL_I_ACC", "MPC_XY_VEL_D_ACC", "MPC_XY_P",
                             "MPC_Z_VEL_P_ACC", "MPC_Z_VEL_I_ACC", "MPC_Z_P", "EKF2_GPS_P_NOISE",
                             "EKF2_GPS_V_NOISE", "EKF2_BARO_NOISE", "EKF2_RNG_CTRL", "EKF2_HGT_REF",
                             "SDLOG_PROFILE", "COM_OF_LOSS_T", "MPC_ACC_HOR", "MPC_TILTMAX_AIR") if k in params},
        "statustext": [txt for _, txt in p.statustext][:20],
    })
    # truth on the ground? (a default-tuned vehicle can sink into the ground)
    out_z = out["truth_pos"][:, 2]
    meta["min_truth_height_m"] = float(-out_z.max())
    return out


ATT_HZ = 2.0      # attitude (est_euler, truth_euler) rows kept per second
ODOM_HZ = 0.2     # ODOMETRY rows kept per second (a sample of its frames and values)


def compact(arrays: dict, meta: dict) -> dict:
    """The stored form of one flight (idempotent): attitude on its own ATT_HZ grid, ODOMETRY at
    ODOM_HZ (position and velocity only; its frame ids go to meta), no thrust setpoint (PX4 derives
    it from lpsp_acc), and for ``origin`` boots (no flight) only what concerns the origin and the
    on-ground estimate."""
    a = dict(arrays)
    a.pop("lpsp_thrust", None)
    if "att_t" not in a and "est_euler" in a:
        t = a["t"].astype(float)
        _, keep = np.unique(np.floor((t - t[0]) * ATT_HZ + 1e-6), return_index=True)
        a["att_t"] = a["t"][keep]
        a["est_euler"], a["truth_euler"] = a["est_euler"][keep], a["truth_euler"][keep]
    if "mav_odom" in a and a["mav_odom"].shape[1] == 8:
        o, t = a["mav_odom"], a["mav_odom_t"].astype(float)
        meta["odometry_frame_id"], meta["odometry_child_frame_id"] = int(o[0, 6]), int(o[0, 7])
        _, keep = np.unique(np.floor((t - t[0]) * ODOM_HZ + 1e-6), return_index=True)
        a["mav_odom"], a["mav_odom_t"], a["mav_odom_host"] = o[keep, :6], a["mav_odom_t"][keep], a["mav_odom_host"][keep]
    if meta.get("manoeuvre") == "origin":
        for k in [k for k in a if k.startswith(("lpsp_", "bias_", "flags", "att_t", "est_euler", "truth_euler", "mav_odom"))]:
            del a[k]
    meta["format"] = 2
    return a


def write_run(path: str, arrays: dict, meta: dict):
    """One flight -> ``path`` (.npz, compressed). Keys (float32 unless noted; t in s from the
    start of the first segment, PX4 clock; positions m, velocities m/s, NED):

    t (n,) grid; truth_pos, truth_vel (n,3) SIH truth about the true home; est_pos, est_vel (n,3)
    EKF2 estimate about its own origin (vehicle_local_position); origin_ned (3,) float64 EKF origin
    in the home frame (so est_pos + origin_ned is the estimate in the truth frame); origin_lla,
    home_lla (3,) float64 deg, deg, m AMSL; att_t (2 Hz) with est_euler, truth_euler (.,3) float16
    rad roll/pitch/yaw; bias_* estimator_sensor_bias at 1 Hz (accel m/s², gyro rad/s); lpsp_*
    (float16) vehicle_local_position_setpoint at 5 Hz: vel m/s, acc m/s²;
    flags_* estimator_status_flags (on change); segments (k, 12): start, end, kind
    (0 vel, 1 pos, 2 velacc, 3 acc), p(3), v(3), a(3) as sent; mav_lpn (m,6), mav_gpi (m,7) int32
    (lat/lon degE7, alt/relative_alt mm, v cm/s), mav_odom (m,6) at 0.2 Hz, with *_t (PX4 time) and *_host
    (receive time, same zero); mav_origin (k,4) int64 GPS_GLOBAL_ORIGIN lat/lon degE7, alt mm,
    time_usec; mav_home (1,3) int64 HOME_POSITION lat/lon degE7, alt mm; meta: JSON string.
    """
    os.makedirs(os.path.dirname(path), exist_ok=True)
    np.savez_compressed(path, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)


# ---------------------------------------------------------------------------------------------
def arm_slots(rng: random.Random, count: int, step: float, offset: float = 0.0) -> list[float]:
    """``count`` arming slots, s: a random permutation of offset + (0, step, 2 step, ...) plus
    U(0, 0.25 step).

    SIH seeds its noise generator with a constant, so the noise at a given PX4 boot time is the
    same in every boot: two flights whose manoeuvres start at boot times less than ~1 s apart see
    nearly the same noise (their estimate errors correlated up to 1.0, median 0.37), while 2 s or
    more apart they are as uncorrelated as unrelated records. Distinct slots keep every flight
    of one invocation apart; ``offset`` keeps a new invocation's flights apart from earlier
    recordings of the same manoeuvre (e.g. offset 12 s after six flights in 0..10.5 s).
    """
    slots = [offset + k * step for k in range(count)]
    rng.shuffle(slots)
    return [round(x + rng.uniform(0.0, 0.25 * step), 2) for x in slots]


def run_batch(args, manoeuvre: str, batch_no: int, rng: random.Random, log, slots: list[float]) -> list[str]:
    """Boot, fly and extract one batch of ``args.vehicles`` instances; returns the files written."""
    n, first = args.vehicles, args.first
    workdir = os.path.abspath(args.workdir)
    stamp = _dt.datetime.now().strftime("%Y%m%dT%H%M%S")
    batch = f"{stamp}"
    env = dict(os.environ)
    for k in list(env):
        if k.startswith("PX4_PARAM_"):
            del env[k]
    params = dict(TUNINGS[args.tuning])
    params["MIS_TAKEOFF_ALT"] = f"{args.takeoff_alt:g}"
    for k, v in params.items():
        env[f"PX4_PARAM_{k}"] = v
    if args.home:
        env["PX4_HOME_LAT"], env["PX4_HOME_LON"], env["PX4_HOME_ALT"] = (f"{x}" for x in args.home)
    pilots = [Pilot(first + k, manoeuvre, args.takeoff_alt, slots[k], log) for k in range(n)]
    # boot order and times: co-booted instances share SIH's noise sequence at equal PX4 time, so
    # vehicles flying at the same moment are only independent when their boots are staggered
    order = list(range(n))
    rng.shuffle(order)
    boot_wall = {}
    files = []
    started = []
    start = os.path.join(PX4_SITL, "start")

    def workdir_of(p):
        return workdir if args.boot_stagger == 0 else os.path.join(workdir, f"i{p.index}")
    try:
        for p in pilots:
            p.open()      # bind 14540+i before PX4 starts sending
        wall0 = time.time()
        if args.boot_stagger == 0:
            r = subprocess.run([start, str(n), workdir, str(first)], env=env, capture_output=True, text=True)
            if r.returncode != 0:
                raise RecordError(f"px4-sitl start failed: {r.stderr.strip() or r.stdout.strip()}")
            started.append(workdir)
            for p in pilots:
                boot_wall[p.index] = wall0
        log(f"[{args.tuning} {manoeuvre} batch {batch_no}] {n} PX4 (instances {first}..{first + n - 1}), "
            f"boot stagger {args.boot_stagger:g} s, order {[pilots[k].sysid for k in order]}, "
            f"arming slots {[p.arm_slot for p in pilots]} s")
        threads = []
        for j, k in enumerate(order):
            p = pilots[k]
            if args.boot_stagger > 0:
                if j:
                    time.sleep(args.boot_stagger)
                wd = workdir_of(p)
                boot_wall[p.index] = time.time()
                r = subprocess.run([start, "1", wd, str(p.index)], env=env, capture_output=True, text=True)
                if r.returncode != 0:
                    raise RecordError(f"px4-sitl start failed for instance {p.index}: {r.stderr.strip() or r.stdout.strip()}")
                started.append(wd)
            th = threading.Thread(target=p.fly, daemon=True)
            th.start()
            threads.append(th)
        for th in threads:
            th.join()
        wall = time.time() - wall0
    finally:
        for wd in started:
            subprocess.run([os.path.join(PX4_SITL, "stop"), wd], capture_output=True)
        for p in pilots:
            if p.conn is not None:
                p.conn.close()
    for p in pilots:
        if p.error:
            log(f"v{p.sysid}: skipped ({p.error})")
            continue
        logs = sorted(glob.glob(os.path.join(workdir_of(p), str(p.index), "log", "**", "*.ulg"), recursive=True))
        if not logs:
            log(f"v{p.sysid}: no ULog in {workdir_of(p)}/{p.index}/log")
            continue
        meta = {"tuning": args.tuning, "tuning_params": TUNINGS[args.tuning], "manoeuvre": manoeuvre,
                "description": MANOEUVRES[manoeuvre][0], "batch": batch, "instance": p.index, "sysid": p.sysid,
                "vehicles_in_batch": n, "arm_slot_s": p.arm_slot, "arm_at_boot_s": ARM_BASE_S + p.arm_slot,
                "takeoff_alt_m": args.takeoff_alt,
                "home_env": args.home, "date": _dt.date.today().isoformat(), "recorder": "benchmarks/px4/record.py",
                "batch_wall_s": round(wall, 1), "boot_stagger_s": args.boot_stagger,
                "boot_rank": order.index(p.index - first), "boot_wall_unix": boot_wall.get(p.index)}
        try:
            arrays = compact(extract(logs[-1], p, meta), meta)
        except RecordError as e:
            log(f"v{p.sysid}: extraction failed: {e}")
            continue
        out = os.path.join(args.out, args.tuning, manoeuvre, f"{batch}_v{p.sysid}.npz")
        write_run(out, arrays, meta)
        files.append(out)
        if args.keep_ulog:
            dst = os.path.join(args.keep_ulog, args.tuning, manoeuvre, f"{batch}_v{p.sysid}.ulg")
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            shutil.copy(logs[-1], dst)
        log(f"v{p.sysid}: wrote {out} ({os.path.getsize(out) / 1024:.0f} KiB)")
    return files


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--manoeuvre", "-m", nargs="+", default=[], help="manoeuvre name(s); --list shows them")
    ap.add_argument("--tuning", "-t", default="tuned", help="tuned | px4-default")
    ap.add_argument("--vehicles", "-n", type=int, default=6, help="co-located PX4 instances per batch (1..10)")
    ap.add_argument("--first", type=int, default=0, help="first PX4 instance number (ports 14540+i)")
    ap.add_argument("--batches", "-b", type=int, default=1, help="batches (boots) per manoeuvre")
    ap.add_argument("--arm-slot-offset", type=float, default=0.0,
                    help="first slot, s: more flights of a manoeuvre already recorded, with noise of their own "
                         "(slots >= 2 s from the earlier ones)")
    ap.add_argument("--arm-slot-step", type=float, default=2.0,
                    help="flights arm at PX4 boot time 8 s + a slot: distinct slots 0, step, 2 step, ... "
                         "(+ up to 0.25 step), shuffled over all flights of this invocation; 6 flights: 0..10.5 s")
    ap.add_argument("--boot-stagger", type=float, default=4.0,
                    help="s between the boots of a batch's instances (0: all at once, as `start N`)")
    ap.add_argument("--takeoff-alt", type=float, default=5.0, help="MIS_TAKEOFF_ALT, m")
    ap.add_argument("--home", type=float, nargs=3, metavar=("LAT", "LON", "ALT"), default=None,
                    help="PX4_HOME_LAT/LON/ALT for every instance (default: SIH's)")
    ap.add_argument("--seed", type=int, default=None, help="seed of the arming-delay draw")
    ap.add_argument("--out", default="tests/data/px4_sih", help="output folder")
    ap.add_argument("--workdir", default=None, help="PX4 work folder (default: a fresh temporary one)")
    ap.add_argument("--keep-ulog", default=None, help="also copy the raw ULogs here (not for committing)")
    ap.add_argument("--list", action="store_true", help="list the manoeuvres and exit")
    ap.add_argument("--compact-existing", nargs="+", metavar="NPZ", default=None,
                    help="rewrite recordings of the first format in the stored form (see compact) and exit")
    args = ap.parse_args(argv)
    if args.compact_existing:
        for f in args.compact_existing:
            try:
                with np.load(f) as z:
                    meta = json.loads(str(z["meta"]))
                    arrays = {k: z[k] for k in z.files if k != "meta"}
            except (OSError, ValueError, KeyError) as e:
                print(f"record.py: {f}: not a recording ({e})", file=sys.stderr)
                return 1
            if meta.get("format") == 2:
                continue
            write_run(f, compact(arrays, meta), meta)
            print(f"{f}: {os.path.getsize(f) / 1024:.0f} KiB")
        return 0
    if args.list:
        for k, (d, segs) in MANOEUVRES.items():
            print(f"{k:12s} {sum(s.dur for s in segs):5.0f} s  {d}")
        return 0
    bad = [m for m in args.manoeuvre if m not in MANOEUVRES]
    if not args.manoeuvre or bad:
        print(f"record.py: --manoeuvre: unknown or missing {bad or ''} (choose from {', '.join(MANOEUVRES)})", file=sys.stderr)
        return 2
    if args.tuning not in TUNINGS:
        print(f"record.py: --tuning: {args.tuning!r} is not one of {', '.join(TUNINGS)}", file=sys.stderr)
        return 2
    if not (1 <= args.vehicles and 0 <= args.first and args.first + args.vehicles <= 10):
        print(f"record.py: --first/--vehicles: instances {args.first}..{args.first + args.vehicles - 1} must lie in 0..9", file=sys.stderr)
        return 2
    if args.batches < 1 or args.arm_slot_step < 0 or args.arm_slot_offset < 0 or args.boot_stagger < 0 or args.takeoff_alt < 1.0:
        print("record.py: --batches >= 1, --arm-slot-step >= 0, --arm-slot-offset >= 0, --boot-stagger >= 0 and --takeoff-alt >= 1 m required",
              file=sys.stderr)
        return 2
    if not os.access(os.path.join(PX4_SITL, "start"), os.X_OK):
        print(f"record.py: PX4 SITL start script not found in {PX4_SITL} (set FLEETCTL_PX4_SITL)", file=sys.stderr)
        return 2
    tmp = None
    if args.workdir is None:
        import tempfile
        tmp = tempfile.mkdtemp(prefix="px4rec-")
        args.workdir = tmp
    rng = random.Random(args.seed)
    lock = threading.Lock()

    def log(msg):
        with lock:
            print(f"{time.strftime('%H:%M:%S')} {msg}", flush=True)
    n_ok, failed = 0, 0
    try:
        for m in args.manoeuvre:
            slots = arm_slots(rng, args.batches * args.vehicles, args.arm_slot_step, args.arm_slot_offset)
            for b in range(args.batches):
                try:
                    n_ok += len(run_batch(args, m, b, rng, log, slots[b * args.vehicles:(b + 1) * args.vehicles]))
                except RecordError as e:       # a batch that could not start: go on with the next
                    failed += 1
                    print(f"record.py: {args.tuning} {m} batch {b}: {e}", file=sys.stderr)
    except KeyboardInterrupt:
        print("record.py: interrupted", file=sys.stderr)
        return 130
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)
    log(f"done: {n_ok} flight(s) written under {args.out}" + (f"; {failed} batch(es) failed" if failed else ""))
    return 0 if n_ok and not failed else 1


if __name__ == "__main__":
    sys.exit(main())
