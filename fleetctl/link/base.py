"""The vehicle-link interface used by the runtime, and the per-vehicle telemetry it exposes.

A *fleet link* owns every connection of a flight (one process, many links) and identifies a
vehicle by ``VehicleKey(link, sysid)`` (link = index of the ``--connect`` link), so fleets over
255 vehicles work across links. Links are grouped in MAVLink networks
(:class:`~fleetctl.link.transport.NetworkSpec`, ``--connect NET=URL``): system ids are unique
per network, and a vehicle's fleet-wide number is its network's offset + its sysid. Everything here is in the vehicle's own frame (local NED, m);
conversion to the mission frame happens only in :mod:`fleetctl.link.frames`.

Backends: :class:`fleetctl.link.mavlink.MavlinkFleetLink` (pymavlink, real PX4 and sitl_mock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterable, NamedTuple, Protocol, runtime_checkable

import numpy as np

from fleetctl.link.frames import GeoPoint
from fleetctl.link.mirror import MirrorSet
from fleetctl.link.transport import LinkSpec, NetworkSpec

MAV_AUTOPILOT_PX4 = 12

# HEARTBEAT types of vehicles that drive in the plane (MAV_TYPE_GROUND_ROVER, MAV_TYPE_SURFACE_BOAT)
ROVER_TYPES = frozenset({10, 11})

# PX4 custom main modes (px4_custom_mode.h) and AUTO sub modes
MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW", 9: "PRECLAND"}
#: named modes -> (main, sub) for DO_SET_MODE
MODES = {"OFFBOARD": (6, 0), "HOLD": (4, 3), "LAND": (4, 6), "RTL": (4, 5), "TAKEOFF": (4, 2),
         "POSCTL": (3, 0), "MISSION": (4, 4)}


def mode_name(custom_mode: int) -> str:
    """PX4 ``custom_mode`` (main in bits 16-23, sub in bits 24-31) -> e.g. "OFFBOARD", "HOLD"."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    if main == 4:
        return AUTO_SUB.get(sub, f"AUTO.{sub}")
    return MAIN_MODES.get(main, f"MODE{main}")


class VehicleKey(NamedTuple):
    """Identity of a vehicle: (link index, MAVLink system id)."""

    link: int
    sysid: int


@dataclass
class Telemetry:
    """Latest known state of one vehicle (mutated in place by the link as packets arrive).

    Times ``*_t`` are on the link's clock [s] (see :mod:`fleetctl.runtime.clock`); ``*_wall`` on
    the wall clock. Positions/velocities: local NED of the vehicle [m, m/s].
    """

    key: VehicleKey
    link_url: str
    compid: int = 1
    addr: object = None
    vehicle_type: int = 0
    autopilot: int = 0
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    armed: bool = False
    heartbeat_t: float = -np.inf
    heartbeat_wall: float = -np.inf
    last_rx_t: float = -np.inf
    pos_ned: tuple = (float("nan"),) * 3   # (north, east, down) [m], local frame
    vel_ned: tuple = (float("nan"),) * 3   # [m/s]
    pos_t: float = -np.inf
    pos_boot_ms: int = -1
    yaw: float = float("nan")
    time_boot_ms: int = -1
    global_pos: tuple | None = None          # (lat deg, lon deg, alt m AMSL, relative_alt m)
    # ground truth of a simulator (HIL_STATE_QUATERNION: PX4 SITL, the mock), never an estimate:
    truth_geo: tuple | None = None           # (lat deg, lon deg, alt m AMSL), true
    truth_vel_ned: tuple | None = None       # (vn, ve, vd) [m/s], true
    truth_t: float = -np.inf                 # link-clock time of the newest truth sample [s]
    global_local_pair: tuple | None = None   # (lat, lon, alt, pos_ned(3,)) taken together
    gps_origin: GeoPoint | None = None
    home: GeoPoint | None = None
    home_local_ned: np.ndarray | None = None
    landed_state: int = 0                    # MAV_LANDED_STATE: 1 on ground, 2 air, 3 takeoff, 4 landing
    sensors_health: int = 0
    sensors_present: int = 0
    sys_status_t: float = -np.inf
    statustext: list = field(default_factory=list)
    acks: dict = field(default_factory=dict)  # command id -> (result, t_wall)
    rx_packets: int = 0
    rx_lost: int = 0
    last_seq: int = -1
    tx_packets: int = 0

    @property
    def mode(self) -> str:
        return mode_name(self.custom_mode) if self.heartbeat_wall > -np.inf else "?"

    @property
    def position_valid(self) -> bool:
        x, y, z = self.pos_ned
        return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)

    @property
    def armable(self) -> bool | None:
        """Prearm check bit (MAV_SYS_STATUS_PREARM_CHECK) of SYS_STATUS; None if never seen.

        PX4 sets it in ``onboard_control_sensors_health`` only, when it can arm in its current
        mode, and never in ``present`` (src/modules/mavlink/streams/SYS_STATUS.hpp), so for
        PX4 the health bit is the answer. Other autopilots that do not mark the bit present
        are assumed armable (arming will tell)."""
        bit = 0x10000000
        if self.sys_status_t == -np.inf:
            return None
        if not self.sensors_present & bit and self.autopilot != MAV_AUTOPILOT_PX4:
            return True
        return bool(self.sensors_health & bit)

    @property
    def loss_ratio(self) -> float:
        tot = self.rx_packets + self.rx_lost
        return self.rx_lost / tot if tot else 0.0

    def origin(self) -> GeoPoint | None:
        """The vehicle's local-frame origin, best source first: GPS_GLOBAL_ORIGIN, HOME_POSITION,
        then a simultaneous GLOBAL_POSITION_INT + LOCAL_POSITION_NED pair."""
        from fleetctl.link import frames

        if self.gps_origin is not None:
            return self.gps_origin
        if self.home is not None and self.home_local_ned is not None:
            return frames.origin_from_home(self.home, self.home_local_ned)
        if self.global_local_pair is not None:
            lat, lon, alt, ned = self.global_local_pair
            return frames.origin_from_global_and_local(lat, lon, alt, ned)
        return None


@runtime_checkable
class FleetLink(Protocol):
    """What the runtime (:mod:`fleetctl.runtime.flight`) uses of a fleet link: every member it
    calls, with the meaning :class:`fleetctl.link.mavlink.MavlinkFleetLink` gives it (a test
    checks that class against this protocol). Times are wall seconds unless said otherwise.

    Attributes:
        specs: the parsed links, in ``--connect`` order (``VehicleKey.link`` indexes it).
        networks: the MAVLink networks the links belong to (one unnamed network unless
            ``--connect NET=URL``); named_networks: whether they are named.
        vehicles: latest :class:`Telemetry` per vehicle heard, mutated in place by ``pump``.
        streamer: callable run every ``stream_period`` during ``pump`` (setpoint streams that
            must not pause while the runtime waits), or None.
        stream_period: period of ``streamer`` [s].
        mirrors: the ground-station mirrors (:class:`~fleetctl.link.mirror.MirrorSet`; false
            when there are none): their counts for the live view and the summary.
    """

    specs: list[LinkSpec]
    networks: list[NetworkSpec]
    named_networks: bool
    vehicles: dict[VehicleKey, Telemetry]
    streamer: Callable[[], None] | None
    stream_period: float
    mirrors: MirrorSet

    def open(self) -> "FleetLink":
        """Open every connection (the constructor opens nothing); returns self."""

    def close(self) -> None:
        """Close every connection."""

    def pump(self, timeout: float = 0.0) -> None:
        """Receive and process for ``timeout`` seconds; run heartbeats and ``streamer`` when due."""

    def drain(self, budget_s: float | None = None) -> None:
        """Process what is already received, without blocking; with ``budget_s`` [s] stop after
        about that much wall time (the rest stays queued for the next pump)."""

    def wait_for(self, cond: Callable[[], bool], timeout: float, poll: float = 0.02) -> bool:
        """Pump until ``cond()`` or ``timeout``; returns ``cond()``."""

    def discover(self, expected: int | None, timeout: float) -> list[VehicleKey]:
        """Wait for ``expected`` vehicles (None: until no new one for a while); sorted keys."""

    def describe(self, key: VehicleKey) -> str:
        """Human name of a vehicle (``NET:sysid`` on named networks; sysid, with the link when ambiguous)."""

    def network(self, key: VehicleKey) -> NetworkSpec:
        """The network of a vehicle."""

    def vehicle_number(self, key: VehicleKey) -> int:
        """Fleet-wide vehicle number: its network's id offset + sysid."""

    def label(self, key: VehicleKey):
        """Record/event name of a vehicle: sysid (one unnamed network) or ``"NET:sysid"``."""

    def worst_loss(self, keys: Iterable[VehicleKey]) -> float:
        """Largest measured inbound loss ratio (0..1) among ``keys``."""

    def command(self, keys: Iterable[VehicleKey], command: int, params=(), *, retries: int | None = None,
                timeout: float = 0.5) -> dict:
        """COMMAND_LONG to ``keys`` (re-sent to the silent ones); ``{key: MAV_RESULT | None}``."""

    def set_mode(self, keys: Iterable[VehicleKey], mode: str, *, timeout: float | None = None) -> dict:
        """Set a named PX4 mode (:data:`MODES`), confirmed from HEARTBEAT; ``{key: "ok" | reason}``."""

    def request_streams(self, keys: Iterable[VehicleKey], rates: dict[int, float] | None = None) -> dict:
        """Message id -> rate [Hz] on every vehicle; ``{msg_id: {key: result}}``."""

    def request_message(self, keys, msg_id: int) -> dict:
        """Ask each vehicle to send ``msg_id`` once; ``{key: result}``."""

    def send_setpoints(self, keys, *, pos=None, vel=None, acc=None, yaw=None) -> float | None:
        """Local-NED setpoints (N, 3) aligned with ``keys`` (NaN or None: axis ignored); returns
        the ``time.perf_counter()`` at which the last one left, or None."""
