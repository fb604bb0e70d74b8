"""Incoming MAVLink -> autopilot calls and replies, as PX4's mavlink_receiver + commander do.

Every COMMAND_LONG / COMMAND_INT addressed to the vehicle (target system = its id or 0, target
component = 1 or 0) gets a COMMAND_ACK on the link it came from, UNSUPPORTED for commands the
mock does not implement (never silence). Offboard setpoints (SET_POSITION_TARGET_LOCAL_NED /
_GLOBAL_INT) are converted to the world NED frame of the physics and stored in the autopilot;
the FORCE bit, unknown frames, wrong targets, NaN / infinite / absurd values are rejected and
counted (``Autopilot.rejected_setpoints``). The PARAM protocol serves PX4's full parameter set
(``autopilot/params.py``, paced by ``endpoint/params.py``) with PX4's rules: exact target
system, a type that matches, silence for unknown names.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from ..autopilot import px4
from ..autopilot.params import HASH_NAME, value_of
from .geo import project
from .packer import layout
from .telemetry import PRODUCIBLE_IDS, produce

__all__ = ["Handler"]

# type_mask bits (POSITION_TARGET_TYPEMASK)
_X, _Y, _Z, _VX, _VY, _VZ, _AX, _AY, _AZ, _FORCE, _YAW, _YAW_RATE = (1 << k for k in range(12))
_FRAME_LOCAL_NED, _FRAME_BODY_NED = 1, 8
_FRAME_GLOBAL_INT, _FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
_MSG_AUTOPILOT_VERSION = 148
_CONTROL_MSGS = {"COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
                 "SET_POSITION_TARGET_GLOBAL_INT", "PARAM_SET"}


class Handler:
    """Dispatches parsed messages of vehicle ``i`` on link ``link`` for a running fleet ``F``.

    ``F`` provides: ``ap`` (Autopilot), ``sysid`` (n,), ``t`` (sim s), ``world_pos()`` (n, 3),
    ``yaw()`` (n,), ``landed()`` (n,), ``snapshot()``, ``streams[kind]``, ``home`` (lat, lon,
    alt), ``uid(i)``, ``statustext(i, severity, text, link=None)``.
    """

    def __init__(self, fleet):
        self.F = fleet
        self.ignored_other_target = np.zeros(fleet.n, dtype=np.int64)

    # ------------------------------------------------------------------ entry
    def handle(self, link, i: int, msg) -> None:
        name = msg.get_type()
        fn = getattr(self, "_on_" + name.lower(), None)
        if fn is None:
            return
        try:
            fn(link, i, msg)
        except (ValueError, OverflowError, TypeError, KeyError, IndexError):
            # malformed field values must not stop the fleet; count them as bad input
            link.rx_bad[i] += 1

    def _for_me(self, i: int, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, int(self.F.sysid[i])) and (target_component in (None, 0, 1))
        if not ok:
            self.ignored_other_target[i] += 1
        return ok

    def _ack(self, link, i: int, msg, command: int, result: int) -> None:
        link.outbox.add_one(layout("COMMAND_ACK"), i, command=command, result=result,
                            target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent())

    def _send_message(self, link, i: int, name: str) -> None:
        if name == "AUTOPILOT_VERSION":
            self._autopilot_version(link, i)
            return
        S = self.F.snapshot()
        link.outbox.add(layout(name), np.array([i]), produce(name, S, np.array([i])))

    def _autopilot_version(self, link, i: int) -> None:
        link.outbox.add_one(layout("AUTOPILOT_VERSION"), i, capabilities=px4.CAPABILITIES,
                            flight_sw_version=px4.FLIGHT_SW_VERSION, middleware_sw_version=px4.FLIGHT_SW_VERSION,
                            os_sw_version=0, board_version=0, vendor_id=0, product_id=0,
                            uid=self.F.uid(i))

    # ------------------------------------------------------------------ commands
    def _on_command_long(self, link, i, msg):
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(link, i, msg, int(msg.command), p)

    def _on_command_int(self, link, i, msg):
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        if int(msg.command) == px4.CMD_DO_REPOSITION:  # x, y are degE7 in COMMAND_INT
            if int(msg.frame) not in (0, 3, 5, 6):  # MAV_FRAME_GLOBAL(_INT), GLOBAL_RELATIVE_ALT(_INT)
                self._ack(link, i, msg, px4.CMD_DO_REPOSITION, px4.UNSUPPORTED)
                return
            z = msg.z
            if int(msg.frame) in (_FRAME_GLOBAL_RELATIVE_ALT_INT, 3) and math.isfinite(z):
                z = z + self.F.home_alt_of(i)  # relative to the vehicle's home -> AMSL
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, z)
        self._command(link, i, msg, int(msg.command), p)

    def _command(self, link, i, msg, cmd, p):
        F, ap, t = self.F, self.F.ap, self.F.t
        res = px4.UNSUPPORTED
        after = None
        if cmd == px4.CMD_COMPONENT_ARM_DISARM:
            res = ap.arm(i, p[0] > 0.5, int(round(p[1])) == px4.ARM_FORCE_MAGIC if math.isfinite(p[1]) else False,
                         t, F.landed(), F.world_pos(), F.yaw())
        elif cmd == px4.CMD_DO_SET_MODE:
            res = self._set_mode(i, int(p[0]) if math.isfinite(p[0]) else 0,
                                 int(p[1]) if math.isfinite(p[1]) else 0,
                                 int(p[2]) if math.isfinite(p[2]) else 0)
        elif cmd == px4.CMD_NAV_TAKEOFF:
            res = ap.takeoff(i, p[6], F.home_alt_of(i), t, F.world_pos(), F.yaw())
        elif cmd == px4.CMD_DO_REPOSITION:
            # param1 ground speed (m/s, -1 default), param4 yaw (rad, NaN keep), 5/6 lat/lon deg, 7 alt AMSL
            target = np.full(3, np.nan)
            if math.isfinite(p[4]) and math.isfinite(p[5]) and abs(p[4]) <= 90 and abs(p[5]) <= 180:
                target[0], target[1] = (float(v) for v in project(p[4], p[5], F.home))
            if math.isfinite(p[6]):
                target[2] = -(p[6] - F.home[2])
            res = ap.reposition(i, target, p[0], p[3], t, F.landed(), F.world_pos(), F.yaw())
        elif cmd == px4.CMD_NAV_LAND:
            res = ap.request_mode(i, px4.LAND, t, F.world_pos(), F.yaw())
        elif cmd == px4.CMD_NAV_RETURN_TO_LAUNCH:
            res = ap.request_mode(i, px4.RTL, t, F.world_pos(), F.yaw())
        elif cmd in (px4.CMD_REQUEST_MESSAGE, px4.CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            mid = _MSG_AUTOPILOT_VERSION if cmd == px4.CMD_REQUEST_AUTOPILOT_CAPABILITIES else int(p[0])
            if mid == _MSG_AUTOPILOT_VERSION:
                res, after = px4.ACCEPTED, "AUTOPILOT_VERSION"
            elif mid in PRODUCIBLE_IDS:
                res, after = px4.ACCEPTED, PRODUCIBLE_IDS[mid]
            else:
                res = px4.UNSUPPORTED
        elif cmd == px4.CMD_SET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            name = PRODUCIBLE_IDS.get(mid)
            if name is None or not math.isfinite(p[1]) or name == "HEARTBEAT":
                # HEARTBEAT stays at 1 Hz: without it every ground station declares the link dead
                # (MAVSDK after 3 s), so a stray or fuzzed command must not be able to silence it
                res = px4.DENIED
            else:
                F.streams[link.kind].set_interval(i, name, p[1], t)
                res = px4.ACCEPTED
        elif cmd == px4.CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            name = PRODUCIBLE_IDS.get(mid)
            if name is None:
                res = px4.DENIED
            else:
                res = px4.ACCEPTED
                self._ack(link, i, msg, cmd, res)
                link.outbox.add_one(layout("MESSAGE_INTERVAL"), i, message_id=mid,
                                    interval_us=F.streams[link.kind].interval_us(i, name))
                return
        self._ack(link, i, msg, cmd, res)
        if after is not None:
            self._send_message(link, i, after)

    def _set_mode(self, i: int, base: int, main: int, sub: int) -> int:
        F = self.F
        if not base & px4.MODE_FLAG_CUSTOM_MODE_ENABLED:
            return px4.UNSUPPORTED
        if main == px4.MAIN_OFFBOARD:
            mode = px4.OFFBOARD
        elif main == px4.MAIN_AUTO and (px4.MAIN_AUTO, sub) in px4.FROM_PX4:
            mode = px4.FROM_PX4[(px4.MAIN_AUTO, sub)]
        else:
            F.statustext(i, 4, "Mode not available on this vehicle")
            return px4.TEMPORARILY_REJECTED
        # PX4 ignores the SAFETY_ARMED flag of DO_SET_MODE: arming is MAV_CMD 400 only
        return F.ap.request_mode(i, mode, F.t, F.world_pos(), F.yaw())

    def _on_set_mode(self, link, i, msg):
        if not self._for_me(i, msg.target_system):
            return
        main, sub = px4.decode_custom_mode(int(msg.custom_mode))
        res = self._set_mode(i, int(msg.base_mode), main, sub)
        self._ack(link, i, msg, px4.CMD_DO_SET_MODE, res)

    # ------------------------------------------------------------------ setpoints
    def _reject(self, i):
        self.F.ap.rejected_setpoints[i] += 1

    def _on_set_position_target_local_ned(self, link, i, msg):
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        F = self.F
        tm = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        if tm & _FORCE or frame not in (_FRAME_LOCAL_NED, _FRAME_BODY_NED):
            self._reject(i)
            return
        pos, vel, acc = _vectors(msg, tm)
        if frame == _FRAME_BODY_NED:  # rotate velocity and acceleration by the current yaw
            psi = float(F.yaw()[i])
            c, s = math.cos(psi), math.sin(psi)
            for v in (vel, acc):
                x, y = v[0], v[1]
                if math.isnan(x) and math.isnan(y):
                    continue
                if math.isnan(x) or math.isnan(y) or not (math.isfinite(x) and math.isfinite(y)):
                    self._reject(i)  # half a body-frame vector, or a non-finite one
                    return
                v[0], v[1] = c * x - s * y, s * x + c * y
        pos = pos + F.ap.origin_ned[i]  # local -> world
        self._store(i, tm, pos, vel, acc, msg)

    def _on_set_position_target_global_int(self, link, i, msg):
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        F = self.F
        tm = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        if tm & _FORCE or frame not in (_FRAME_GLOBAL_INT, _FRAME_GLOBAL_RELATIVE_ALT_INT):
            self._reject(i)
            return
        _, vel, acc = _vectors(msg, tm)
        pos = np.full(3, np.nan)
        if not tm & (_X | _Y):
            n_, e_ = project(msg.lat_int * 1e-7, msg.lon_int * 1e-7, F.home)
            pos[0], pos[1] = float(n_), float(e_)
        if not tm & _Z:
            if frame == _FRAME_GLOBAL_INT:
                pos[2] = -(msg.alt - F.home[2])
            else:
                pos[2] = F.ap.origin_ned[i, 2] - msg.alt
        self._store(i, tm, pos, vel, acc, msg)

    def _store(self, i, tm, pos, vel, acc, msg):
        yaw = float("nan") if tm & _YAW else float(msg.yaw)
        yaw_rate = float("nan") if tm & _YAW_RATE else float(msg.yaw_rate)
        if np.all(np.isnan(pos)) and np.all(np.isnan(vel)) and np.all(np.isnan(acc)):
            self._reject(i)  # nothing to fly: PX4 does not count it as an offboard signal
            return
        self.F.ap.offboard_setpoint(i, self.F.t, pos, vel, acc, yaw, yaw_rate, tm)

    # ------------------------------------------------------------------ parameters
    def _param_for_me(self, i: int, msg) -> bool:
        """PX4's rule for the PARAM messages: target system exactly this vehicle (0 is not
        accepted), target component 1 or 0 (MAV_COMP_ID_ALL)."""
        ok = msg.target_system == int(self.F.sysid[i]) and msg.target_component in (0, 1)
        if not ok:
            self.ignored_other_target[i] += 1
        return ok

    def _on_param_request_list(self, link, i, msg):
        if self._param_for_me(i, msg):
            self.F.param_streams[link.kind].request_list(i)

    def _on_param_request_read(self, link, i, msg):
        if not self._param_for_me(i, msg):
            return
        store, out = self.F.ap.store, self.F.param_streams[link.kind]
        if msg.param_index >= 0:  # an index wins over the name; out of range: no answer
            row = store.listed_row(i, int(msg.param_index))
        else:
            pid = _param_name(msg.param_id)
            if pid == HASH_NAME:
                out.send_hash(i)
                return
            row = store.row(i, pid)  # any compiled-in parameter, listed or not
        if row is not None:
            out.send_one(i, row)

    def _on_param_set(self, link, i, msg):
        if not self._param_for_me(i, msg):
            return
        F = self.F
        store = F.ap.store
        pid = _param_name(msg.param_id)
        if pid == HASH_NAME:  # "my cached copy matches": stop the list (MAV_HASH_CHK_EN)
            if store.get(i, "MAV_HASH_CHK_EN"):
                F.param_streams[link.kind].stop(i)
            return
        row = store.row(i, pid)
        if row is None:
            return  # PX4: "unknown param", console only, no answer
        if int(msg.param_type) != store.ptype(i, row):
            return  # PX4: "param types mismatch", no answer (INT32 needs 6, REAL32 needs 9)
        bits = _param_bits(msg)
        if pid in px4.LIVE:
            F.set_param(i, pid, value_of(store.ptype(i, row), bits))  # clamped, reaches the model
        else:
            store.set_bits(i, row, bits)  # stored as sent, as PX4 (no range check)
        F.param_streams[link.kind].send_one(i, row)  # the answer, at once
        for L in F.param_streams.values():  # and again on every link (PX4 send_untransmitted)
            L.echo_later(i, row, F.t)

    # ------------------------------------------------------------------ misc
    def _on_timesync(self, link, i, msg):
        if msg.tc1 != 0:
            return
        lay = layout("TIMESYNC")
        extra = {}
        if "target_system" in lay.dtype.names:  # MAVLink versions with the target extension
            extra = dict(target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent())
        link.outbox.add_one(lay, i, tc1=int(self.F.t * 1e9), ts1=msg.ts1, **extra)

    def _on_mission_request_list(self, link, i, msg):
        if not self._for_me(i, msg.target_system, msg.target_component):
            return
        link.outbox.add_one(layout("MISSION_COUNT"), i, target_system=msg.get_srcSystem(),
                            target_component=msg.get_srcComponent(), count=0,
                            mission_type=getattr(msg, "mission_type", 0))


def _vectors(msg, tm):
    pos = np.array([np.nan if tm & _X else msg.x if hasattr(msg, "x") else np.nan,
                    np.nan if tm & _Y else msg.y if hasattr(msg, "y") else np.nan,
                    np.nan if tm & _Z else msg.z if hasattr(msg, "z") else np.nan], dtype=np.float64)
    vel = np.array([np.nan if tm & _VX else msg.vx, np.nan if tm & _VY else msg.vy,
                    np.nan if tm & _VZ else msg.vz], dtype=np.float64)
    acc = np.array([np.nan if tm & _AX else msg.afx, np.nan if tm & _AY else msg.afy,
                    np.nan if tm & _AZ else msg.afz], dtype=np.float64)
    # a NaN in a field that is *used* is a bad setpoint, not "unset": mark it as +inf so the
    # autopilot rejects it (PX4 would otherwise silently drop the axis)
    for v, bits in ((pos, (_X, _Y, _Z)), (vel, (_VX, _VY, _VZ)), (acc, (_AX, _AY, _AZ))):
        for k, b in enumerate(bits):
            if not tm & b and math.isnan(v[k]):
                v[k] = math.inf
    return pos, vel, acc


def _param_name(pid) -> str:
    """param_id as PX4 reads it: up to 16 characters, NUL-terminated (no other trimming)."""
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", "replace")
    return pid.split("\x00", 1)[0][:16]


def _param_bits(msg) -> int:
    """The 4 bytes of PARAM_SET.param_value as received (PX4 copies them bytewise), read from
    the raw frame so that integer values whose bytes form a signalling NaN survive."""
    try:
        raw = bytes(msg.get_msgbuf())
        off = 10 if raw[0] == 0xFD else 6
        plen = raw[1]  # MAVLink 2 truncates trailing zero bytes: the rest are zeros, not CRC
        b = (raw[off:off + min(4, plen)] + bytes(4))[:4]
        return struct.unpack("<I", b)[0]
    except (AttributeError, IndexError, TypeError, struct.error):
        return struct.unpack("<I", struct.pack("<f", float(msg.param_value)))[0]
