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
    # smooth start (continuous velocity): the formation speeds up around a circle of radius R
    # over 5 s and climbs 2 m over 3 s
    ang = w * t * t / 10.0 if t < 5.0 else w * (t - 2.5)
    z = 1.0 - math.cos(math.pi * min(max(t, 0.0), 3.0) / 3.0)
    c = np.array([R * math.sin(ang), R * (1 - math.cos(ang)), z])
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


def write_synthetic_flight(out_dir, mission, *, duration: float | None = None, rate_hz: float = 20.0,
                           origins_enu=None, altitude: float = 5.0, t0: float = 1.7e9,
                           home=(47.397742, 8.545594, 488.0), tlog: bool = True, record: bool = True) -> dict:
    """A closed-loop flight of ``mission`` on ideal double integrators, logged like ``fleetctl run``.

    Each tick (``rate_hz``, mission time t = k / rate): every vehicle reports LOCAL_POSITION_NED
    in its own local frame (origin ``origins_enu[i]`` [m, ENU], default spread along x) and
    GLOBAL_POSITION_INT (PX4 map projection from ``home``); the state the law sees is that
    telemetry decoded (float32) and brought to the mission frame with ``fleetctl.link.frames``;
    the law (``build_controller(mission, accel_mode="shared")``, topology updated each tick) gives
    u, clamped to û_i as ``run``'s last guard; a SET_POSITION_TARGET_LOCAL_NED from sysid 245
    carries u_i/m_i as acceleration (NED, unset axes masked); ``record.jsonl`` gets the tick
    (via :class:`fleetctl.logs.record.RecordWriter`). Vehicles then move exactly as double
    integrators under u_i/m_i for one period. HEARTBEATs (OFFBOARD, armed) at 1 Hz.

    Writes ``out_dir/flight.tlog`` and/or ``out_dir/record.jsonl``; returns ``{"ticks": K,
    "origins_enu": (N, 3), "u": (K, N, n) inputs sent}``.
    """
    from pathlib import Path

    from fleetctl.laws import build_controller
    from fleetctl.logs.record import RecordWriter
    from fleetctl.state import FleetState

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    N, dim = mission.n_agents, int(mission.model.dim)
    duration = float(mission.model.duration if duration is None else duration)
    ini = mission.model.agents.initial
    p = np.asarray(ini.position, float)
    v = np.zeros((N, dim)) if ini.velocity is None else np.asarray(ini.velocity, float)
    origins = (np.array([[3.0 * i, -1.0, 0.0] for i in range(N)]) if origins_enu is None
               else np.asarray(origins_enu, float))
    ref = frames.GeoPoint(*home)
    mass = np.asarray(mission.mass, float)
    ctrl = build_controller(mission, accel_mode="shared")
    b = ctrl.input_bounds
    bounds = None if b is None else np.asarray(b, float)
    mavs = [mavlink.MAVLink(None, srcSystem=1 + i, srcComponent=1) for i in range(N)]
    gcs = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    f = open(out_dir / "flight.tlog", "wb") if tlog else None
    rec = RecordWriter(out_dir / "record.jsonl").open() if record else None
    if rec is not None:
        rec.header(mission=mission.to_dict(), mission_path=str(mission.source),
                   vehicles=[{"index": i, "link": f"udpin://0.0.0.0:{14540 + i}", "sysid": 1 + i,
                              "origin_enu": origins[i].tolist()} for i in range(N)],
                   setpoint_mode="acceleration", rate_hz=rate_hz)

    def put(mav, msg, t):
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        if f is not None:
            f.write(struct.pack(">Q", int(round((t0 + t) * 1e6))) + buf)

    K = int(round(duration * rate_hz))
    a_prev = np.zeros((N, dim))
    topo = None
    sent = np.zeros((K, N, dim))
    dt = 1.0 / rate_hz
    for k in range(K):
        t = k * dt
        tb = int(t * 1000) + 10000
        p3 = frames.lift(p, dim, altitude)
        v3 = frames.lift(v, dim, 0.0)
        seen_p = np.zeros((N, 3))
        seen_v = np.zeros((N, 3))
        for i in range(N):
            if k % int(rate_hz) == 0:
                put(mavs[i], mavs[i].heartbeat_encode(2, 12, 1 | 16 | 128 | 8, 6 << 16, 4, 3), t)
            loc = frames.mission_to_local(p3[i], origins[i])
            vn = frames.enu_to_ned(v3[i])
            msg = mavs[i].local_position_ned_encode(tb, *map(float, loc), *map(float, vn))
            put(mavs[i], msg, t + 1e-4 * i)
            seen_p[i] = frames.local_to_mission(np.float32(loc).astype(float), origins[i])
            seen_v[i] = frames.ned_to_enu(np.float32(vn).astype(float))
            lat, lon, alt = frames.ned_to_geo(ref, frames.enu_to_ned(p3[i]))
            put(mavs[i], mavs[i].global_position_int_encode(tb, int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                                                            int(round(float(alt) * 1000)), int(round(p3[i, 2] * 1000)),
                                                            0, 0, 0, 0), t + 2e-4 + 1e-4 * i)
        ps, vs = frames.flatten(seen_p, dim), frames.flatten(seen_v, dim)
        state = FleetState(t, ps, vs, a_prev)
        topo = ctrl.init_topology(state) if topo is None else topo
        topo = ctrl.update_topology(topo, state)
        u = np.asarray(ctrl.inputs(state, topo, ctrl.leader(t)), float)
        if bounds is not None:
            un = np.linalg.norm(u, axis=1)
            over = un > bounds
            u[over] *= (bounds[over] / un[over])[:, None]
        acc = u / mass[:, None]
        acc3 = frames.lift(acc, dim, 0.0)
        for i in range(N):
            a_ned = frames.enu_to_ned(acc3[i])  # (NaN would spread through the axis swap)
            if dim < 3:
                a_ned[2] = np.nan  # the vertical axis is not the law's: leave it unset
            mask = 7 | 8 | 16 | 32 | 1024 | 2048
            vals = []
            for j, bit in enumerate((64, 128, 256)):
                if np.isnan(a_ned[j]):
                    mask |= bit
                    vals.append(0.0)
                else:
                    vals.append(float(a_ned[j]))
            put(gcs, gcs.set_position_target_local_ned_encode(tb, 1 + i, 1, 1, mask, 0, 0, 0, 0, 0, 0, *vals, 0, 0),
                t + 5e-3 + 1e-4 * i)
        if rec is not None:
            rec.tick(t=round(t, 5), p=ps, v=vs, u=u, setpoint=acc, alive=[True] * N, telemetry_age_s=np.zeros(N))
        sent[k] = u
        a_prev = acc
        p = p + v * dt + 0.5 * acc * dt * dt
        v = v + acc * dt
    if rec is not None:
        rec.end(duration, "success")
        rec.close()
    if f is not None:
        f.close()
    return {"ticks": K, "origins_enu": origins, "u": sent}
