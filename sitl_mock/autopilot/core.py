"""PX4-like commander for a fleet: arming, modes, offboard rules, failsafes, parameters.

Vectorised over vehicles: every per-vehicle quantity is an ``(n,)`` or ``(n, 3)`` array; the
per-step work (:meth:`Autopilot.update`) is numpy over the whole fleet, while commands (arm, mode
change, setpoints) are per vehicle and come from the MAVLink handler.

Frames: ``world`` = the common NED frame of the physics banks (origin at the common home, metres);
each vehicle's *local* frame (LOCAL_POSITION_NED, setpoints in MAV_FRAME_LOCAL_NED) is the world
frame shifted to the vehicle's own origin ``origin_ned[i]`` (where its estimator started, i.e. its
spawn point), as on PX4.

Modes and transitions (PX4 commander): disarmed in any mode; Hold (AUTO.LOITER) holds the
position it was entered at; Takeoff climbs to MIS_TAKEOFF_ALT above home at MPC_TKO_SPEED and
then holds; Land descends at MPC_LAND_SPEED and disarms COM_DISARM_LAND seconds after touchdown;
Return climbs to RTL_RETURN_ALT, flies home at MPC_XY_CRUISE and lands; Offboard follows the
latest setpoint. Switching to Offboard needs a setpoint stream (last setpoint at most 0.5 s old,
i.e. >= 2 Hz); after COM_OF_LOSS_T without setpoints the vehicle leaves Offboard and does
COM_OBL_RC_ACT.
"""

from __future__ import annotations

import math

import numpy as np

from . import px4
from .px4 import HOLD, LAND, OFFBOARD, POSCTL, RTL, TAKEOFF

__all__ = ["Autopilot", "OFFBOARD_STREAM_MAX_AGE_S", "SETPOINT_POS_MAX_M", "SETPOINT_VEL_MAX",
           "SETPOINT_ACC_MAX"]

#: modelled PX4 parameter -> Autopilot array attribute
_LIVE_ATTR = {
    "COM_OF_LOSS_T": "of_loss_t", "COM_OBL_RC_ACT": "obl_act", "MIS_TAKEOFF_ALT": "takeoff_alt",
    "MPC_LAND_SPEED": "land_speed", "MPC_TKO_SPEED": "tko_speed", "MPC_XY_CRUISE": "xy_cruise",
    "RTL_RETURN_ALT": "rtl_alt", "COM_DISARM_LAND": "disarm_land", "COM_DISARM_PRFLT": "disarm_prflt",
    "MPC_XY_VEL_MAX": "xy_vel_max", "MPC_Z_VEL_MAX_UP": "z_up_max", "MPC_Z_VEL_MAX_DN": "z_dn_max",
}

#: A switch into Offboard needs a setpoint no older than this (a >= 2 Hz stream).
OFFBOARD_STREAM_MAX_AGE_S = 0.5
#: Setpoints beyond these magnitudes are "absurd": rejected and counted, never used.
SETPOINT_POS_MAX_M = 1.0e5
SETPOINT_VEL_MAX = 100.0
SETPOINT_ACC_MAX = 100.0


class Autopilot:
    """Commander state of n vehicles.

    Arrays (all length n): ``mode`` (int, px4.HOLD..OFFBOARD), ``armed`` (bool), ``failsafe``
    (bool), ``is_rover`` (bool), ``origin_ned`` (n, 3) world NED of each local origin (m),
    ``hold_ned`` (n, 3) world NED held in Hold / Takeoff target, ``off_pos``/``off_vel``/
    ``off_acc`` (n, 3) latest offboard setpoint in world NED (NaN = unset), ``off_yaw``,
    ``off_yaw_rate`` (n,) rad, rad/s; ``off_last_t`` (n,) sim time of the last setpoint (s);
    ``rejected_setpoints`` (n,) count. ``store`` (:class:`~sitl_mock.autopilot.params.ParamStore`)
    holds every PX4 parameter; the ones the commander reads (``px4.LIVE_PARAMS``) are mirrored in
    (n,) arrays (PX4 units), e.g. ``of_loss_t``. Events for STATUSTEXT go to ``self.events`` as
    ``(i, severity, text)``.
    """

    def __init__(self, n: int, is_rover: np.ndarray, origin_ned: np.ndarray, store):
        self.n = n
        self.is_rover = np.asarray(is_rover, dtype=bool)
        self.origin_ned = np.asarray(origin_ned, dtype=np.float64).reshape(n, 3)
        self.store = store
        self.mode = np.full(n, HOLD, dtype=np.int64)
        self.armed = np.zeros(n, dtype=bool)
        self.failsafe = np.zeros(n, dtype=bool)
        self.dead = np.zeros(n, dtype=bool)
        self.hold_ned = self.origin_ned.copy()
        # PX4 sets home at arming to the position estimate of that moment; take-off altitudes
        # (MIS_TAKEOFF_ALT, the minimum of NAV_TAKEOFF) count from there, not from the EKF origin
        self.arm_ned = self.origin_ned.copy()
        self.hold_yaw = np.full(n, np.nan)
        self.off_pos = np.full((n, 3), np.nan)
        self.off_vel = np.full((n, 3), np.nan)
        self.off_acc = np.full((n, 3), np.nan)
        self.off_yaw = np.full(n, np.nan)
        self.off_yaw_rate = np.full(n, np.nan)
        self.off_type_mask = np.full(n, 0xFFF, dtype=np.int64)
        self.off_last_t = np.full(n, -np.inf)
        self.setpoints_received = np.zeros(n, dtype=np.int64)
        self.rejected_setpoints = np.zeros(n, dtype=np.int64)
        self.armed_t = np.zeros(n)
        self.touchdown_t = np.full(n, np.nan)
        self.took_off = np.zeros(n, dtype=bool)
        self.rtl_phase = np.zeros(n, dtype=np.int64)
        self.repo_active = np.zeros(n, dtype=bool)
        self.repo_speed = np.zeros(n)
        self.events: list[tuple[int, int, str]] = []
        self.dirty = True  # a command changed something: the owner should call update() now
        self._refresh_param_arrays()

    # ------------------------------------------------------------------ parameters
    def _refresh_param_arrays(self) -> None:
        for name, attr in _LIVE_ATTR.items():
            col = self.store.column(name)
            setattr(self, attr, col.astype(np.int64) if px4.LIVE[name].type == px4.PARAM_INT32 else col)

    def set_param(self, i: int, name: str, value: float) -> float:
        """Set a modelled parameter (``px4.LIVE``) of vehicle i, clamped to its range (integers
        rounded); stores it and returns the value now in effect. NaN leaves it unchanged."""
        spec = px4.LIVE[name]
        if math.isnan(value):
            return float(self.store.get(i, name))
        v = min(max(float(value), spec.lo), spec.hi)
        if spec.type == px4.PARAM_INT32:
            v = float(int(round(v)))
        self.store.set(i, name, v)
        v = float(self.store.get(i, name))  # as stored (float32 for REAL32, as PX4)
        attr = _LIVE_ATTR.get(name)  # the others act in the physics (px4.PHYSICS_PARAM)
        if attr is not None:
            getattr(self, attr)[i] = v
        return v

    # ------------------------------------------------------------------ helpers
    def _event(self, i: int, text: str, severity: int = 6) -> None:
        self.events.append((i, severity, text))

    def _enter(self, i: int, mode: int, pos_ned: np.ndarray, yaw: float, t: float) -> None:
        if mode in (HOLD, POSCTL):
            self.hold_ned[i] = pos_ned[i]
            self.hold_yaw[i] = yaw
        elif mode == TAKEOFF:
            self.hold_ned[i, :2] = pos_ned[i, :2]
            self.hold_ned[i, 2] = self.arm_ned[i, 2] - self.takeoff_alt[i]
            self.hold_yaw[i] = yaw
        elif mode == LAND:
            self.hold_ned[i] = pos_ned[i]
            self.hold_yaw[i] = yaw
            self.touchdown_t[i] = np.nan
        elif mode == RTL:
            self.rtl_phase[i] = 0
            self.hold_ned[i] = pos_ned[i]
            self.hold_yaw[i] = yaw
        self.dirty = True
        self.repo_active[i] = False
        # PX4 SITL says nothing when a command switches the mode (Takeoff, Hold, Offboard, a
        # ground station's Hold: its tlogs, 24 Dec); its navigator announces a landing
        if self.mode[i] != mode and mode == LAND:
            self._event(i, "Landing at current position")
        self.mode[i] = mode
        self.failsafe[i] = False

    def stream_ok(self, i: int, t: float) -> bool:
        """True if an offboard setpoint stream is running (last setpoint <= 0.5 s old)."""
        return (t - self.off_last_t[i]) <= OFFBOARD_STREAM_MAX_AGE_S

    def can_arm(self, t: float) -> np.ndarray:
        """(n,) bool: whether a (non-forced) ARM would be accepted in the current mode at sim
        time ``t`` [s]: not in Land or Return, and in Offboard only with a setpoint stream (the
        rules of :meth:`arm`). It is the SYS_STATUS prearm bit, which PX4 sets when it can arm
        in its current mode (src/modules/mavlink/streams/SYS_STATUS.hpp: ``can_arm_mode_flags``
        of the nav state): PX4 disarmed in OFFBOARD after an offboard-loss landing clears it."""
        stream = (t - self.off_last_t) <= OFFBOARD_STREAM_MAX_AGE_S
        m = self.mode
        return ~self.dead & (m != LAND) & (m != RTL) & ((m != OFFBOARD) | stream)

    # ------------------------------------------------------------------ commands
    def request_mode(self, i: int, mode: int, t: float, pos_ned: np.ndarray, yaw: np.ndarray) -> int:
        """Mode change (DO_SET_MODE / SET_MODE / NAV_*); returns a MAV_RESULT."""
        if self.dead[i]:
            return px4.FAILED
        if mode == OFFBOARD and not self.stream_ok(i, t):
            self._event(i, "Switching to Offboard is currently not available", 4)
            return px4.TEMPORARILY_REJECTED
        if self.is_rover[i] and mode in (TAKEOFF, LAND):
            return px4.DENIED
        self._enter(i, mode, pos_ned, float(yaw[i]), t)
        return px4.ACCEPTED

    def arm(self, i: int, arm: bool, force: bool, t: float, landed: np.ndarray,
            pos_ned: np.ndarray, yaw: np.ndarray) -> int:
        """ARM/DISARM (MAV_CMD 400). PX4 rules: disarming in the air needs force; arming in
        Offboard needs a setpoint stream, and is refused in Land and Return."""
        if self.dead[i]:
            return px4.FAILED
        if arm:
            if self.armed[i]:
                return px4.ACCEPTED
            if not force:
                if self.mode[i] in (LAND, RTL):
                    self._event(i, "Arming denied: not in a manual, Hold, Takeoff or Offboard mode", 3)
                    return px4.DENIED
                if self.mode[i] == OFFBOARD and not self.stream_ok(i, t):
                    self._event(i, "Arming denied: no offboard setpoints", 3)
                    return px4.DENIED
            self.armed[i] = True
            self.dirty = True
            self.armed_t[i] = t
            self.arm_ned[i] = pos_ned[i]
            self.took_off[i] = False
            self.touchdown_t[i] = np.nan
            if self.mode[i] == HOLD:
                self.hold_ned[i] = pos_ned[i]
                self.hold_yaw[i] = float(yaw[i])
            self._event(i, "Armed by external command")
            return px4.ACCEPTED
        if not self.armed[i]:
            return px4.ACCEPTED
        if not landed[i] and not force:
            self._event(i, "Disarming denied: not landed", 3)
            return px4.DENIED
        self._disarm(i, "Disarmed by external command")
        return px4.ACCEPTED

    def _disarm(self, i: int, why: str) -> None:
        self.armed[i] = False
        self.dirty = True
        self._event(i, why)

    def takeoff(self, i: int, alt_amsl: float, home_alt: float, t: float, pos_ned, yaw) -> int:
        """NAV_TAKEOFF: altitude param7 (m AMSL) if finite, at least MIS_TAKEOFF_ALT above where
        it armed (MAVSDK sends NaN: MIS_TAKEOFF_ALT); ``home_alt`` is the altitude AMSL of this
        vehicle's EKF origin (what converts AMSL to its frame)."""
        if self.dead[i]:
            return px4.FAILED
        if self.is_rover[i]:
            return px4.DENIED
        self._enter(i, TAKEOFF, pos_ned, float(yaw[i]), t)
        if math.isfinite(alt_amsl):
            # as PX4's navigator: never below home + MIS_TAKEOFF_ALT ("Using minimum takeoff altitude")
            z = self.origin_ned[i, 2] - (alt_amsl - home_alt)
            self.hold_ned[i, 2] = min(z, self.hold_ned[i, 2])
        return px4.ACCEPTED

    def reposition(self, i: int, target_ned, speed: float, yaw: float, t: float, landed,
                   pos_ned, yaw_now) -> int:
        """MAV_CMD_DO_REPOSITION (192): Hold mode, flying to ``target_ned`` (world NED, m; NaN
        components keep the current value) at ``speed`` m/s (<= 0 or NaN: MPC_XY_CRUISE)."""
        if self.dead[i]:
            return px4.FAILED
        if not self.armed[i] or (landed[i] and not self.is_rover[i]):
            return px4.DENIED  # PX4 repositions only a flying vehicle
        self._enter(i, HOLD, pos_ned, float(yaw_now[i]), t)
        tgt = np.asarray(target_ned, dtype=np.float64)
        keep = np.isnan(tgt)
        tgt[keep] = pos_ned[i][keep]
        self.hold_ned[i] = tgt
        if math.isfinite(yaw):
            self.hold_yaw[i] = yaw
        self.repo_speed[i] = speed if (math.isfinite(speed) and speed > 0) else self.xy_cruise[i]
        self.repo_active[i] = True
        return px4.ACCEPTED

    def _cruise(self, i: int, target_xy, pos_xy, speed: float, sp_pos, sp_vel) -> bool:
        """Fly vehicle i horizontally towards ``target_xy`` at ``speed`` (velocity setpoint) until
        the position loop alone would not exceed that speed, then hold the target by position.
        Returns True while still cruising."""
        d = np.asarray(target_xy) - pos_xy
        dist = float(np.hypot(d[0], d[1]))
        if dist * 0.95 > speed:  # 0.95 = PX4 MPC_XY_P: beyond this the P loop would go faster
            sp_pos[i, :2] = np.nan
            sp_vel[i, :2] = d / dist * speed
            return True
        sp_pos[i, :2] = target_xy
        return False

    def offboard_setpoint(self, i: int, t: float, pos, vel, acc, yaw: float, yaw_rate: float,
                          type_mask: int) -> bool:
        """Store one offboard setpoint (world NED; NaN = unset). Returns False when rejected
        (non-finite used field, or absurd magnitude); rejected setpoints are counted and do not
        refresh the stream timer."""
        pos = np.asarray(pos, dtype=np.float64)
        vel = np.asarray(vel, dtype=np.float64)
        acc = np.asarray(acc, dtype=np.float64)
        bad = False
        for arr, lim in ((pos, SETPOINT_POS_MAX_M), (vel, SETPOINT_VEL_MAX), (acc, SETPOINT_ACC_MAX)):
            used = ~np.isnan(arr)
            if np.any(~np.isfinite(arr[used])) or np.any(np.abs(arr[used]) > lim):
                bad = True
        for val, lim in ((yaw, 1e3), (yaw_rate, 1e3)):
            if not math.isnan(val) and (not math.isfinite(val) or abs(val) > lim):
                bad = True
        if bad:
            self.rejected_setpoints[i] += 1
            return False
        self.off_pos[i] = pos
        self.off_vel[i] = vel
        self.off_acc[i] = acc
        self.off_yaw[i] = yaw
        self.off_yaw_rate[i] = yaw_rate
        self.off_type_mask[i] = type_mask
        self.off_last_t[i] = t
        self.setpoints_received[i] += 1  # applied at the next commander tick (<= 1/net_hz)
        return True

    def kill(self, i: int) -> None:
        """The vehicle dies: motors off, no further commands."""
        self.dead[i] = True
        self.armed[i] = False
        self.dirty = True

    # ------------------------------------------------------------------ per step
    def update(self, t: float, pos_ned: np.ndarray, yaw: np.ndarray, landed: np.ndarray,
               sp_pos: np.ndarray, sp_vel: np.ndarray, sp_acc: np.ndarray, sp_yaw: np.ndarray,
               sp_yaw_rate: np.ndarray) -> None:
        """Advance the mode machine to sim time t and write this step's setpoints (world NED).

        ``pos_ned`` (n, 3) world NED position (m), ``yaw`` (n,) rad, ``landed`` (n,) bool.
        Outputs are written in place into ``sp_*`` ((n, 3) / (n,), NaN = unset).
        """
        sp_pos[:] = np.nan
        sp_vel[:] = np.nan
        sp_acc[:] = np.nan
        sp_yaw[:] = np.nan
        sp_yaw_rate[:] = np.nan
        armed = self.armed
        mode = self.mode

        # offboard loss -> COM_OBL_RC_ACT
        lost = np.nonzero((mode == OFFBOARD) & armed & ((t - self.off_last_t) > self.of_loss_t))[0]
        for i in lost:
            act = px4.OBL_ACTION.get(int(self.obl_act[i]), HOLD)
            self._event(int(i), "Failsafe activated", 2)   # PX4 SIH's words (its tlog, 24 Dec)
            if act == "disarm":
                self._enter(int(i), HOLD, pos_ned, float(yaw[i]), t)
                self._disarm(int(i), "Failsafe: disarming")
            else:
                if act in (LAND, POSCTL) and self.is_rover[i]:
                    act = HOLD
                self._enter(int(i), act, pos_ned, float(yaw[i]), t)
            self.failsafe[i] = True

        # auto-disarm: never took off within COM_DISARM_PRFLT, or landed for COM_DISARM_LAND
        airborne = armed & ~landed
        for i in np.nonzero(airborne & ~self.took_off & ~self.is_rover)[0]:
            self._event(int(i), "Takeoff detected")     # PX4's land detector, as commander says it
        self.took_off |= airborne
        idle = np.nonzero(armed & landed & ~self.took_off & (self.disarm_prflt > 0)
                          & ((t - self.armed_t) > self.disarm_prflt) & ~self.is_rover)[0]
        for i in idle:
            self._disarm(int(i), "Disarmed: no takeoff after arming")
        td = armed & landed & self.took_off & ~self.is_rover
        newly = td & np.isnan(self.touchdown_t)
        for i in np.nonzero(newly)[0]:
            self._event(int(i), "Landing detected")
        self.touchdown_t[newly] = t
        self.touchdown_t[~td] = np.nan
        done = np.nonzero(td & (self.disarm_land >= 0) & ((t - self.touchdown_t) > self.disarm_land))[0]
        for i in done:
            self._disarm(int(i), "Disarmed by landing")   # COM_DISARM_LAND after "Landing detected"
            if self.mode[i] in (LAND, RTL):
                self._enter(int(i), HOLD, pos_ned, float(yaw[i]), t)

        mode = self.mode
        # Hold (flying first to a DO_REPOSITION target at its speed, if one is pending)
        m = (mode == HOLD) | (mode == POSCTL)   # POSCTL without sticks holds (the failsafe's)
        sp_pos[m] = self.hold_ned[m]
        sp_yaw[m] = self.hold_yaw[m]
        for i in np.flatnonzero(m & self.repo_active):
            if not self._cruise(i, self.hold_ned[i, :2], pos_ned[i, :2], self.repo_speed[i], sp_pos, sp_vel):
                self.repo_active[i] = False
        # Takeoff: climb at MPC_TKO_SPEED to the target, then Hold
        m = mode == TAKEOFF
        if m.any():
            sp_pos[m, :2] = self.hold_ned[m, :2]
            dz = self.hold_ned[m, 2] - pos_ned[m, 2]
            sp_vel[m, 2] = np.clip(dz * 1.0, -self.tko_speed[m], self.tko_speed[m])
            sp_yaw[m] = self.hold_yaw[m]
            reached = np.nonzero(m & armed & (np.abs(self.hold_ned[:, 2] - pos_ned[:, 2]) < 0.15))[0]
            for i in reached:
                target = self.hold_ned[i].copy()
                self._enter(int(i), HOLD, pos_ned, float(yaw[i]), t)
                self.hold_ned[i] = target
        # Land: hold x, y; descend at MPC_LAND_SPEED
        m = self.mode == LAND
        sp_pos[m, :2] = self.hold_ned[m, :2]
        sp_vel[m, 2] = self.land_speed[m]
        sp_yaw[m] = self.hold_yaw[m]
        # Return: climb to RTL_RETURN_ALT (if lower), fly home, land
        m = np.nonzero(self.mode == RTL)[0]
        for i in m:
            home = self.origin_ned[i]
            rtl_z = min(pos_ned[i, 2], home[2] - self.rtl_alt[i]) if self.rtl_phase[i] == 0 else self.hold_ned[i, 2]
            if self.rtl_phase[i] == 0:
                self.hold_ned[i, 2] = rtl_z
                if abs(pos_ned[i, 2] - rtl_z) < 0.5 or self.is_rover[i]:
                    self.rtl_phase[i] = 1
                sp_pos[i] = (self.hold_ned[i, 0], self.hold_ned[i, 1], rtl_z)
            else:
                d = home[:2] - pos_ned[i, :2]
                dist = float(np.hypot(*d))
                if dist < 1.0:
                    if self.is_rover[i]:
                        self._enter(int(i), HOLD, pos_ned, float(yaw[i]), t)
                        sp_pos[i] = self.hold_ned[i]
                        continue
                    self._enter(int(i), LAND, pos_ned, float(yaw[i]), t)
                    self.hold_ned[i, :2] = home[:2]
                    sp_pos[i, :2] = home[:2]
                    sp_vel[i, 2] = self.land_speed[i]
                    continue
                sp_pos[i, 2] = self.hold_ned[i, 2]
                self._cruise(i, home[:2], pos_ned[i, :2], self.xy_cruise[i], sp_pos, sp_vel)
        # Offboard: the latest setpoint, limited by the vehicle's speed parameters
        m = self.mode == OFFBOARD
        if m.any():
            sp_pos[m] = self.off_pos[m]
            vel = self.off_vel[m].copy()
            hv = np.hypot(vel[:, 0], vel[:, 1])
            lim = self.xy_vel_max[m]
            scale = np.where(hv > lim, lim / np.where(hv > 0, hv, 1.0), 1.0)
            vel[:, 0] *= scale
            vel[:, 1] *= scale
            vel[:, 2] = np.clip(vel[:, 2], -self.z_up_max[m], self.z_dn_max[m])
            sp_vel[m] = vel
            sp_acc[m] = self.off_acc[m]
            sp_yaw[m] = self.off_yaw[m]
            sp_yaw_rate[m] = self.off_yaw_rate[m]
        # disarmed or dead: nothing
        off = ~self.armed
        sp_pos[off] = np.nan
        sp_vel[off] = np.nan
        sp_acc[off] = np.nan
