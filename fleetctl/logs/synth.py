"""Synthetic multi-vehicle tlogs encoded with pymavlink, for tests and benchmarks.

:func:`write_synthetic_tlog` writes what a ground station would record from a PX4 fleet flying
in formation around a circle: per vehicle (sysid 1..N, compid 1) HEARTBEAT 1 Hz (POSCTL, then
OFFBOARD armed, then AUTO.LAND), ATTITUDE 50 Hz, LOCAL_POSITION_NED 30 Hz (NED, relative to the
vehicle's own EKF origin at its spawn point), GLOBAL_POSITION_INT 10 Hz, SYS_STATUS 5 Hz,
VFR_HUD 10 Hz, and from the ground station (sysid 245, compid 190) HEARTBEAT 1 Hz and
SET_POSITION_TARGET_LOCAL_NED 20 Hz per vehicle (velocity + acceleration feed-forward, NED).
The ground truth (ENU in the common frame) is returned so tests can compare.
"""

from __future__ import annotations

import heapq
import math
import struct
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fleetctl.link import frames

#: type_mask: ignore position (1|2|4), yaw (1024) and yaw rate (2048): velocity + accel FF
SP_MASK_VEL_ACC = 7 | 1024 | 2048
PX4_MODE = {"POSCTL": (3, 0), "OFFBOARD": (6, 0), "LAND": (4, 6)}


@dataclass
class SynthTruth:
    """Ground truth of :func:`write_synthetic_tlog`.

    Attributes:
        spawn_enu: (N, 3) spawn points [m, ENU from home] = local origins.
        home: (lat°, lon°, alt m).
        t0: start time [s since 1970].
        n_messages: number of records written.
        radius, omega: circle radius [m] and angular rate [rad/s] of the formation centre.
    """

    spawn_enu: np.ndarray
    home: tuple[float, float, float]
    t0: float
    n_messages: int
    radius: float
    omega: float

    def position(self, i: int, t: float) -> np.ndarray:
        """ENU position [m] of vehicle i (0-based) at time t [s since start]."""
        return _pos(self.spawn_enu[i], t, self.radius, self.omega)


def _pos(spawn, t, R, w):
    # smooth start: the formation accelerates around a circle of radius R
    ramp = min(t / 5.0, 1.0)
    ang = w * t * ramp
    c = np.array([R * math.sin(ang), R * (1 - math.cos(ang)), 2.0 * min(t / 3.0, 1.0)])
    return np.asarray(spawn, float) + c


def write_synthetic_tlog(path, n_vehicles: int = 3, duration: float = 30.0, *, spacing: float = 2.0,
                         t0: float = 1.7e9, home=(47.397742, 8.545594, 488.0), radius: float = 10.0,
                         omega: float = 0.2, seed: int = 0, rate_scale: float = 1.0) -> SynthTruth:
    """Write a synthetic fleet tlog to ``path`` and return its :class:`SynthTruth`.

    ``rate_scale`` multiplies every stream rate (to make large files quickly).
    """
    rng = np.random.default_rng(seed)
    spawn = np.array([[spacing * i, 0.0, 0.0] for i in range(n_vehicles)])
    mavs = []
    for i in range(n_vehicles):
        m = mavlink.MAVLink(None, srcSystem=1 + i, srcComponent=1)
        mavs.append(m)
    gcs = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    streams = [  # (period [s], kind, vehicle or -1 for the GCS)
        (1.0, "hb", i) for i in range(n_vehicles)
    ] + [(0.02, "att", i) for i in range(n_vehicles)] + [(1 / 30, "lpos", i) for i in range(n_vehicles)] \
      + [(0.1, "gpos", i) for i in range(n_vehicles)] + [(0.2, "sys", i) for i in range(n_vehicles)] \
      + [(0.1, "hud", i) for i in range(n_vehicles)] + [(0.05, "sp", i) for i in range(n_vehicles)] \
      + [(1.0, "gcshb", -1)]
    heap = []
    for k, (per, kind, i) in enumerate(streams):
        heapq.heappush(heap, (float(rng.uniform(0, per)), k))
    lat0, lon0, alt0 = home
    ref = frames.GeoPoint(lat0, lon0, alt0)
    h = 1e-3
    n = 0
    with open(path, "wb") as f:
        while heap:
            t, k = heapq.heappop(heap)
            if t > duration:
                continue
            per, kind, i = streams[k]
            heapq.heappush(heap, (t + per / rate_scale, k))
            tb = int(t * 1000) + 1000
            if i >= 0:
                p = _pos(spawn[i], t, radius, omega)
                v = (_pos(spawn[i], t + h, radius, omega) - _pos(spawn[i], t - h, radius, omega)) / (2 * h)
                a = (_pos(spawn[i], t + h, radius, omega) - 2 * p + _pos(spawn[i], t - h, radius, omega)) / h**2
                loc = p - spawn[i]
            if t < 2.0:
                mode, armed = "POSCTL", False
            elif t < duration - 3.0:
                mode, armed = "OFFBOARD", True
            else:
                mode, armed = "LAND", True
            if kind == "hb":
                main, sub = PX4_MODE[mode]
                base = 1 | 16 | (128 if armed else 0) | (12 if mode == "LAND" else 0)
                msg = mavs[i].heartbeat_encode(2, 12, base, (main << 16) | (sub << 24), 4 if armed else 3, 3)
                mav = mavs[i]
            elif kind == "att":
                yaw = math.atan2(v[0], v[1]) if np.hypot(v[0], v[1]) > 0.1 else 0.0
                msg = mavs[i].attitude_encode(tb, 0.05 * a[1], -0.05 * a[0], yaw, 0, 0, 0)
                mav = mavs[i]
            elif kind == "lpos":
                msg = mavs[i].local_position_ned_encode(tb, loc[1], loc[0], -loc[2], v[1], v[0], -v[2])
                mav = mavs[i]
            elif kind == "gpos":
                lat, lon, _alt = frames.ned_to_geo(ref, frames.enu_to_ned(p))
                lat, lon = float(lat), float(lon)
                msg = mavs[i].global_position_int_encode(tb, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                         int((alt0 + p[2]) * 1000), int(p[2] * 1000),
                                                         int(v[1] * 100), int(v[0] * 100), int(-v[2] * 100), 0)
                mav = mavs[i]
            elif kind == "sys":
                msg = mavs[i].sys_status_encode(0, 0, 0, 500, 12000, 1000, 80, 0, 0, 0, 0, 0, 0)
                mav = mavs[i]
            elif kind == "hud":
                msg = mavs[i].vfr_hud_encode(float(np.linalg.norm(v)), float(np.linalg.norm(v)), 0, 50,
                                             float(p[2]), float(v[2]))
                mav = mavs[i]
            elif kind == "sp":
                if not 1.0 <= t < duration - 3.0:
                    continue
                msg = gcs.set_position_target_local_ned_encode(tb, 1 + i, 1, 1, SP_MASK_VEL_ACC,
                                                               0, 0, 0, v[1], v[0], -v[2], a[1], a[0], -a[2], 0, 0)
                mav = gcs
            else:
                msg = gcs.heartbeat_encode(6, 8, 0, 0, 4, 3)
                mav = gcs
            buf = msg.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            f.write(struct.pack(">Q", int(round((t0 + t) * 1e6))) + buf)
            n += 1
    return SynthTruth(spawn, tuple(home), t0, n, radius, omega)
