"""Where the fleet state comes from and where setpoints go, in the mission frame.

- :class:`Snapshot` (frozen): the fleet as read at one instant.
- :class:`TelemetryStates`: reads every vehicle's latest telemetry from the link and converts
  it to the mission frame (:mod:`fleetctl.link.frames`); remembers the newest snapshot.
- :class:`RawTelemetry`: the state filter between telemetry and the law; today the identity.
- :class:`LinkSetpoints`: position / velocity / acceleration setpoints in mission ENU to each
  vehicle's own local NED frame.

Where the next steps plug in:

- a per-vehicle state filter for real PX4 (delay compensation, an estimate with its
  uncertainty) replaces :class:`RawTelemetry` (same ``estimate(snapshot) -> snapshot``); the
  uncertainty would travel in the snapshot so the monitors can subtract it as a margin;
- a decentralised agent reads its own vehicle from telemetry and its neighbours from a radio:
  another source with :meth:`TelemetryStates.read`'s contract;
- several MAVLink networks: the keys are (link, sysid) already.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleetctl.link import frames


@dataclass(frozen=True, eq=False)
class Snapshot:
    """The fleet at one read, agent order.

    Attributes:
        p3: (N, 3) positions [m; mission ENU]. v3: (N, 3) velocities [m/s; mission ENU].
        hb_t, pos_t, rx_t: (N,) run-clock times [s] of each vehicle's newest HEARTBEAT,
            position, and message of any kind.
    """

    p3: np.ndarray
    v3: np.ndarray
    hb_t: np.ndarray
    pos_t: np.ndarray
    rx_t: np.ndarray


class TelemetryStates:
    """Fleet states from the link's telemetry of ``keys``; ``origin_enu`` (N, 3) [m] is each
    vehicle's local origin in the mission frame. :attr:`latest` is the newest snapshot read
    (the summary's final velocities come from it, whichever phase read it last)."""

    def __init__(self, link, keys, origin_enu: np.ndarray):
        self.link = link
        self.keys = tuple(keys)
        self.origin_enu = origin_enu
        self.latest: Snapshot | None = None

    def read(self) -> Snapshot:
        n = len(self.keys)
        pos = np.empty((n, 3))
        vel = np.empty((n, 3))
        hb = np.empty(n)
        pt = np.empty(n)
        rx = np.empty(n)
        vs = self.link.vehicles
        for i, k in enumerate(self.keys):
            t = vs[k]
            pos[i] = t.pos_ned
            vel[i] = t.vel_ned
            hb[i] = t.heartbeat_t
            pt[i] = t.pos_t
            rx[i] = t.last_rx_t
        snap = Snapshot(frames.local_to_mission(pos, self.origin_enu), frames.ned_to_enu(vel), hb, pt, rx)
        self.latest = snap
        return snap


class RawTelemetry:
    """The state filter of the outer loop: raw telemetry (the identity)."""

    def estimate(self, snap: Snapshot) -> Snapshot:
        return snap


class LinkSetpoints:
    """Setpoints in the mission frame to the vehicles ``keys`` (agent order).

    ``send(idx, pos3=, vel3=, acc3=)``: for agents ``idx`` (k,), positions (k, 3) [m; mission
    ENU] go to each vehicle's local NED frame (its ``origin_enu`` subtracted), velocities and
    accelerations (k, 3) [m/s, m/s²; ENU] are rotated to NED; NaN components stay unset.
    """

    def __init__(self, link, keys, origin_enu: np.ndarray):
        self.link = link
        self.keys = tuple(keys)
        self.origin_enu = origin_enu

    def send(self, idx, *, pos3=None, vel3=None, acc3=None) -> None:
        keys = [self.keys[i] for i in idx]
        self.link.send_setpoints(keys, pos=None if pos3 is None else frames.mission_to_local(pos3, self.origin_enu[idx]),
                                 vel=None if vel3 is None else frames.enu_to_ned(vel3),
                                 acc=None if acc3 is None else frames.enu_to_ned(acc3))
