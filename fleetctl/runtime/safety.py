"""Safety pieces of ``fleetctl run``: geofence, watchdog, policies, and removing lost vehicles.

- :func:`geofence_outside`: which vehicles are outside the mission's box or cylinder.
- :class:`Watchdog`: per-vehicle telemetry age on the run clock; a vehicle whose heartbeat or
  position is older than ``lost_timeout_s`` is lost (reported once, when it happens).
- :func:`subset_mission`: the mission restricted to the vehicles still alive (per-agent lists,
  fixed-graph edges, leader's informed agents, offsets renumbered), so a lost vehicle is removed
  from the graph and the same law runs on the others.

Policies (``flight.on_lost`` / ``flight.on_breach``): ``continue`` (log only), ``hold-all``
(every vehicle to Hold for ``hold_s``, then the end sequence: Land / Return), ``land-all``
(Hold then Land at once). Both non-continue policies end the run with exit "aborted".
"""

from __future__ import annotations

import numpy as np

from fleetctl.errors import MissionError


def geofence_outside(geofence, p3: np.ndarray, dim: int, margin: float = 0.0) -> np.ndarray:
    """Indices of vehicles outside ``geofence`` (mission ENU, p3 (N, 3) [m]) or within
    ``margin`` [m] of its outside (the allowance for the position estimate's error); empty if
    none.

    A ``box`` has one [lo, hi] pair per mission dimension (2-D boxes bound east/north only,
    3-D boxes also up). A cylinder is vertical: ``cylinder_center`` (east, north[, ...]),
    ``cylinder_radius`` [m]; ``z_max`` bounds altitude for both shapes.
    """
    if geofence is None:
        return np.zeros(0, dtype=int)
    m = float(margin)
    out = np.zeros(p3.shape[0], dtype=bool)
    if geofence.box is not None:
        b = np.asarray(geofence.box, float)
        k = min(b.shape[0], 3)
        out |= np.any((p3[:, :k] < b[:k, 0] + m) | (p3[:, :k] > b[:k, 1] - m), axis=1)
    if geofence.cylinder_radius is not None:
        c = np.asarray(geofence.cylinder_center or [0.0, 0.0], float)[:2]
        if c.size < 2:
            c = np.array([c[0], 0.0])
        out |= np.linalg.norm(p3[:, :2] - c, axis=1) > geofence.cylinder_radius - m
    if geofence.z_max is not None:
        out |= p3[:, 2] > geofence.z_max - m
    return np.nonzero(out)[0]


#: a vehicle that leaves OFFBOARD is cited with what PX4 said in this window before [s] (its
#: failsafe text comes with the switch; a ground station's switch comes with none)
REASON_WINDOW_S = 2.0


def out_of_offboard(tel) -> bool:
    """True when a vehicle's telemetry ``tel`` (heartbeat mode, armed) shows another mode than
    OFFBOARD, or disarmed: a PX4 failsafe (offboard signal lost, geofence, battery), a pilot or
    a ground station took it, and the law's setpoints no longer command it (its telemetry keeps
    coming, so the watchdog cannot see it). An unknown mode ("?", no heartbeat decoded yet) is
    not judged."""
    return tel.mode not in ("OFFBOARD", "?") or not tel.armed


def out_of_offboard_text(tel, why: str = "") -> str:
    """``"left OFFBOARD (now HOLD: Failsafe: offboard signal lost)"``: the mode ``tel`` shows,
    ", disarmed" when it is, and ``why`` (": <PX4's last words>" or "")."""
    return f"left OFFBOARD (now {tel.mode}{'' if tel.armed else ', disarmed'}{why})"


class Watchdog:
    """Per-vehicle telemetry watchdog on the run clock. ``update(now, rx_t, hb_t, pos_t)`` ->
    indices (0-based) of the vehicles newly lost at this call.

    A vehicle is lost when nothing at all arrived from it for ``lost_timeout_s`` (any message,
    so moderate packet loss does not trip it), or when no HEARTBEAT arrived for
    ``max(10 s, 2·lost_timeout_s)`` (PX4's default data-link-loss time, COM_DL_LOSS_T): a
    vehicle whose other streams still arrive but whose heartbeat stopped. The heartbeat is 1 Hz,
    so a shorter limit trips on loss alone (MAVSDK's 3 s: three heartbeats in a row, 0.8 % per
    second at 20 % loss). Lost is final for the flight. ``max_age`` (N,) keeps the largest
    position age seen while alive [s]. :meth:`reason` says which rule tripped.
    """

    def __init__(self, n: int, lost_timeout_s: float):
        self.timeout = float(lost_timeout_s)
        self.hb_timeout = max(10.0, 2.0 * self.timeout)
        self.alive = np.ones(n, dtype=bool)
        self.lost_t = np.full(n, np.nan)
        self.max_age = np.zeros(n)

    def update(self, now: float, rx_t: np.ndarray, hb_t: np.ndarray, pos_t: np.ndarray | None = None) -> np.ndarray:
        live = self.alive
        if pos_t is not None:
            age = now - pos_t
            self.max_age = np.maximum(self.max_age, np.where(live & np.isfinite(age), age, 0.0))
        new = np.nonzero(live & (((now - rx_t) > self.timeout) | ((now - hb_t) > self.hb_timeout)))[0]
        if new.size:
            self.alive[new] = False
            self.lost_t[new] = now
        return new

    def reason(self, i: int, now: float, rx_t: np.ndarray, hb_t: np.ndarray) -> str:
        """Why vehicle ``i`` (0-based) counts as lost at ``now``: the rule that tripped."""
        if now - rx_t[i] > self.timeout:
            return f"no telemetry for {now - rx_t[i]:.2f} s (limit {self.timeout:g} s)"
        return f"no HEARTBEAT for {now - hb_t[i]:.2f} s (limit {self.hb_timeout:g} s)"


def _sub(lst, keep):
    return [lst[i] for i in keep] if isinstance(lst, list) else lst


def subset_mission(mission, keep: np.ndarray):
    """The mission with only agents ``keep`` (0-based, increasing), renumbered 1..len(keep).

    Raises MissionError when what is left cannot fly the law (e.g. no informed agent left, or a
    fixed graph reduced to nothing), with the reason.
    """
    from fleetctl.mission import mission_from_dict

    keep = [int(i) for i in keep]
    new_id = {old + 1: k + 1 for k, old in enumerate(keep)}
    d = mission.model.model_dump(mode="python", exclude_none=True)
    a = d["agents"]
    a["count"] = len(keep)
    for key in ("mass", "input_bound", "sensing_radius", "kind"):
        if key in a:
            a[key] = _sub(a[key], keep)
    ini = a.get("initial", {})
    for key in ("position", "velocity"):
        if isinstance(ini.get(key), list):
            ini[key] = _sub(ini[key], keep)
    ini["resample_until_valid"] = False
    if d.get("graph") and d["graph"].get("edges"):
        edges, weights = [], []
        w = d["graph"].get("weights")
        for k, (j, i) in enumerate(d["graph"]["edges"]):
            if j in new_id and i in new_id:
                edges.append([new_id[j], new_id[i]])
                if w is not None:
                    weights.append(w[k])
        if not edges and len(keep) > 1:
            raise MissionError("no edge of the fixed graph is left between the remaining vehicles", field="graph.edges")
        d["graph"]["edges"] = edges
        if w is not None:
            d["graph"]["weights"] = weights
    if d.get("offsets"):
        d["offsets"] = _sub(d["offsets"], keep)
    if d.get("leader"):
        L = d["leader"]
        g = L.get("gain", 1.0)
        informed, gains = [], []
        for k, aid in enumerate(L["informed"]):
            if aid in new_id:
                informed.append(new_id[aid])
                if isinstance(g, list):
                    gains.append(g[k])
        if not informed:
            raise MissionError("no vehicle that sees the leader is left", field="leader.informed")
        L["informed"] = informed
        if isinstance(g, list):
            L["gain"] = gains
    fl = d.get("flight", {})
    if fl.get("origins"):
        fl["origins"] = _sub(fl["origins"], keep)
    return mission_from_dict(d, source=mission.source)
