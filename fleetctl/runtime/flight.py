"""``fleetctl run``: fly a mission over MAVLink with the distributed law as the outer loop.

:func:`run_mission` is what the CLI calls and what the tests call. Lifecycle:

1. **Preflight**: open the links, wait for every vehicle (clear error naming the missing ones),
   request the telemetry streams (SET_MESSAGE_INTERVAL; unneeded streams turned down), wait for
   positions and local-frame origins, check armable / position valid / on the ground, compute
   every vehicle's ``origin_enu`` (:mod:`fleetctl.link.frames`), and run the theorem checks of
   ``fleetctl check`` on the state the law will start from; refuse unless ``force``.
2. **Arm and take off** (NAV_TAKEOFF to per-vehicle altitudes: vehicles that must move to their
   mission position climb to their own layer ``layer_base + k·layer_gap`` above everybody's
   mission altitude, the others straight to their mission altitude), start the setpoint stream,
   switch to OFFBOARD, confirm each vehicle's mode from its HEARTBEAT.
3. **Form up** (when the mission gives initial positions): movers fly level in their own
   layers to their mission (x, y) (position setpoints ramped at ``formup_speed``), then all
   descend vertically to the mission altitude. Horizontal paths are in distinct layers and
   vertical paths at distinct (x, y), so paths cannot cross.
4. **Outer loop** at ``flight.rate_hz`` on the injected clock: telemetry -> FleetState (mission
   ENU) -> ``ctrl.update_topology`` / ``ctrl.inputs`` (the same law functions as ``fleetctl
   sim``; accelerations of neighbours from the previous tick, ``accel_mode="shared"``) -> last
   guard (‖u_i‖ ≤ û_i) -> runtime monitors, watchdog, geofence -> setpoints in each vehicle's
   own local NED frame -> record.
   Setpoint modes: ``velocity`` (default): v_cmd ← v_cmd + (u_i/m_i)·Δt, kept within
   ``velocity_leash`` of the measured velocity, sent with u_i/m_i as acceleration feed-forward;
   ``acceleration``: u_i/m_i as a (gravity-compensated) acceleration setpoint (mask 3135 style).
   2-D missions hold each vehicle's altitude with a vertical P loop (velocity mode) or PD loop
   (acceleration mode).
5. **End** (duration reached, the mission's ``goal`` held for its ``hold_s``, policy, or
   signal): Hold, then Land (or Return); rovers Hold and disarm, and no multicopter lands on
   a rover; landing and disarm confirmed from telemetry. A second Ctrl-C skips waiting for
   the landings.

Exit: ``success`` (0), ``aborted`` by a safety policy (3), ``interrupted`` (130); link and
command failures raise :class:`~fleetctl.errors.LinkError` (1) after making the vehicles safe.
"""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fleetctl import metrics
from fleetctl.errors import CommandRejected, FleetctlError, LinkError, MissionError, SafetyAbort
from fleetctl.goal import GoalTracker
from fleetctl.jsonutil import json_safe
from fleetctl.link import frames
from fleetctl.link.base import ROVER_TYPES
from fleetctl.link.frames import GeoPoint
from fleetctl.link.mavlink import (ACK_NAMES, CMD_ARM, CMD_LAND, CMD_RTL, CMD_TAKEOFF, MavlinkFleetLink,
                                   default_stream_rates, load_signing_key)
from fleetctl.runtime.clock import VehicleClock, WallClock
from fleetctl.runtime.live import FleetView, LiveView
from fleetctl.runtime.safety import Watchdog, geofence_outside, subset_mission
from fleetctl.state import FleetState

EXIT_CODES = {"success": 0, "aborted": 3, "interrupted": 130}


@dataclass
class RunOptions:
    """Options of :func:`run_mission` (CLI flags of ``fleetctl run``).

    Attributes:
        connect: link URLs; empty = start the bundled mock with the mission's fleet.
        out: output directory (flight.tlog, record.jsonl, summary.json) or None (a temp dir).
        speed: simulation speed of the mock we start (or of an external mock, with --clock vehicle).
        clock: ``"auto"`` (vehicle clock when we start the mock or speed != 1, else wall),
            ``"wall"`` or ``"vehicle"``.
        force: fly even if the theorem checks fail.
        duration: override of the mission duration [s].
        wait_s: how long to wait for the vehicles [s, wall].
        signing_key: key file path or None.
        origin: (lat, lon, alt) of the mission frame's origin; default: the mock's home when we
            start it, else vehicle 1's local origin.
        live: ``auto | rich | plain | off``.
        formup: ``auto`` (when the mission gives positions) or ``skip``.
        mock_params: PX4 parameters for the mock we start (e.g. {"COM_OF_LOSS_T": 1.0}).
        mock_args: extra ``python -m sitl_mock`` arguments (e.g. ["--loss", "0.2"]).
        streams: ``tuned`` (SET_MESSAGE_INTERVAL: what the loop needs up, the rest down),
            ``px4`` (leave PX4's ~350 msg/s onboard rates) or ``naive`` (PX4's rates and
            pymavlink decoding/packing every message, like a plain pymavlink ground station;
            the benchmark's baseline).
    """

    connect: list = field(default_factory=list)
    out: str | None = None
    speed: float = 1.0
    clock: str = "auto"
    force: bool = False
    duration: float | None = None
    wait_s: float = 20.0
    signing_key: str | None = None
    origin: tuple | None = None
    live: str = "auto"
    formup: str = "auto"
    mock_params: dict = field(default_factory=dict)
    mock_args: list = field(default_factory=list)
    streams: str = "tuned"
    takeoff_timeout_s: float = 60.0
    land_timeout_s: float = 60.0


@dataclass
class RunResult:
    exit: str
    exit_code: int
    summary: dict
    out_dir: Path
    message: str = ""


class _Interrupt:
    """SIGINT/SIGTERM -> flags (first: stop and land; second: do not wait for landings)."""

    def __init__(self):
        self.count = 0
        self.signame = None
        self._old = {}

    def install(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._on)
        return self

    def _on(self, signum, frame):
        self.count += 1
        self.signame = signal.Signals(signum).name

    def restore(self):
        for s, h in self._old.items():
            signal.signal(s, h)


def _controller(mission):
    try:
        from fleetctl.laws import build_controller
    except ImportError:  # laws/__init__ not there yet: the module itself
        from fleetctl.laws.controller import build_controller
    return build_controller(mission, accel_mode="shared")


def _obstacles(mission):
    out = []
    for ob in mission.model.obstacles:
        if ob.sphere is not None:
            out.append(("s", np.asarray(ob.sphere.center, float), float(ob.sphere.radius)))
        else:
            a = np.asarray(ob.wall.normal, float)
            out.append(("w", np.asarray(ob.wall.point, float), a / np.linalg.norm(a)))
    return out


def _clearance(p, obs) -> float:
    best = math.inf
    for kind, c, r in obs:
        if kind == "s":
            best = min(best, float((np.linalg.norm(p - c, axis=1) - r).min()))
        else:
            best = min(best, float(((p - c) @ r).min()))
    return best


class Flight:
    """One flight. Use :func:`run_mission`; the class is split into phases for readability."""

    def __init__(self, mission, opts: RunOptions):
        self.mission = mission
        self.opts = opts
        m = mission.model
        self.N = mission.n_agents
        self.dim = int(m.dim)
        self.fl = m.flight
        self.duration = float(opts.duration if opts.duration is not None else m.duration)
        self.rate = float(self.fl.rate_hz)
        self.events: list = []
        self.mock = None
        self.link: MavlinkFleetLink | None = None
        self.tlog = None
        self.rec = None
        self.keys = []
        self.interrupt = _Interrupt()
        self.view = LiveView(opts.live)
        self.phase = "preflight"
        self.t0 = None      # clock time of mission t = 0
        self.exit = None
        self.message = ""
        self.lost_sysids: list = []
        self.theorem = None
        self.stats = {}
        self.ideal = None
        self.wall0 = time.monotonic()
        self.arm_sent = False
        kinds = m.agents.kind
        kinds = list(kinds) if isinstance(kinds, list) else [kinds] * self.N
        self.is_rover = np.array([k == "rover" for k in kinds], dtype=bool)  # (N,) ground vehicles
        self.in_offboard = False  # every vehicle confirmed in OFFBOARD (the hold streamer steers them)
        self.goal = None          # GoalTracker of the mission's goal, while flying
        self.ended_by = None      # "duration" | "goal" when the outer loop ended by itself

    # ------------------------------------------------------------------ helpers
    def now(self) -> float:
        return self.clock.now()

    def mt(self) -> float:
        """Mission time [s] (0 at the start of the outer loop; negative before)."""
        return self.now() - self.t0 if self.t0 is not None else 0.0

    def event(self, what: str, vehicle=None, detail=None, show=True):
        e = {"t": round(self.mt(), 4), "what": what, "vehicle": vehicle, "detail": detail}
        self.events.append(e)
        if self.rec is not None:
            self.rec.event(e["t"], what, vehicle, detail)
        if show:
            d = "" if detail is None else (": " + (detail if isinstance(detail, str) else json.dumps(detail, default=str)))
            who = f" vehicle {vehicle}" if vehicle is not None else ""
            self.view.log(f"[{self.phase} +{time.monotonic() - self.wall0:.1f}s] {what}{who}{d}")

    def name(self, k) -> str:
        return self.link.describe(k)

    def tel(self, i):
        return self.link.vehicles[self.keys[i]]

    def wait(self, cond, timeout_clock: float, what: str, allow_interrupt=True) -> bool:
        """Pump until cond() or ``timeout_clock`` seconds on the run clock (capped in wall time)."""
        start = self.now()
        wall_end = time.monotonic() + self.clock.wall_timeout(timeout_clock) * 3 + 10
        while True:
            if cond():
                return True
            if allow_interrupt and self.interrupt.count:
                return False
            if self.now() - start > timeout_clock or time.monotonic() > wall_end:
                return bool(cond())
            self._check_mock()
            self.link.pump(0.02)

    def _check_mock(self):
        if self.mock is not None and not self.mock.alive():
            last = next((l for l in reversed(self.mock.lines) if l.strip()), "")
            raise LinkError(f"the mock exited unexpectedly: {last}")

    # ------------------------------------------------------------------ 1. preflight
    def open(self):
        o = self.opts
        if self.is_rover.any() and self.dim == 3:
            raise MissionError("rovers drive in the plane: a mission with rovers needs dim 1 or 2",
                               file=str(self.mission.source), field="agents.kind")
        out = Path(o.out) if o.out else Path.cwd() / "runs" / time.strftime("%Y%m%d-%H%M%S")
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        from fleetctl.logs.record import RecordWriter
        from fleetctl.logs.tlog import TlogWriter

        key = load_signing_key(o.signing_key) if o.signing_key else None
        connect = list(o.connect)
        ref = GeoPoint(*o.origin) if o.origin else None
        if not connect:
            from fleetctl.runtime.mockproc import DEFAULT_HOME, start_mock

            spawn = self._spawn_positions()
            params = {"COM_OF_LOSS_T": 1.0}
            params.update(o.mock_params)
            nr = int(self.is_rover.sum())
            self.view.log(f"starting the bundled mock: {self.N} vehicles at speed {o.speed:g}"
                          + (f" ({self.N - nr} quadrotors, {nr} rovers)" if nr else ""))
            # the mock numbers its quadrotors first, then its rovers: spawn them in that order
            # (preflight gives each agent a vehicle of its kind, in system-id order)
            order = np.concatenate([np.nonzero(~self.is_rover)[0], np.nonzero(self.is_rover)[0]])
            self.mock = start_mock(self.N - nr, spawn[order], speed=o.speed, home=o.origin or DEFAULT_HOME,
                                   params=params, extra_args=o.mock_args, signing_key_file=o.signing_key,
                                   rovers=nr)
            connect = self.mock.urls
            ref = GeoPoint(*self.mock.home)
        self.ref = ref
        use_vehicle = o.clock == "vehicle" or (o.clock == "auto" and (self.mock is not None or o.speed != 1.0))
        self.clock = VehicleClock(o.speed) if use_vehicle else WallClock()
        self.tlog = TlogWriter(out / "flight.tlog").open()
        self.rec = RecordWriter(out / "record.jsonl").open()
        self.link = MavlinkFleetLink(connect, clock=self.clock, signing_key=key, tlog=self.tlog,
                                     fast=o.streams != "naive")
        self.link.stream_period = 1.0 / (max(self.rate, 10.0) * max(self.clock.speed, 1.0))
        self.link.open()

    def _match_kinds(self, keys):
        """The vehicle of each agent: agents of each kind (quad, rover) take the discovered
        vehicles of that kind (HEARTBEAT type) in (link, sysid) order; extra vehicles are
        ignored. A fleet without enough vehicles of a kind is a one-line LinkError."""
        rover = [self.link.vehicles[k].vehicle_type in ROVER_TYPES for k in keys]
        pools = {True: [k for k, r in zip(keys, rover) if r], False: [k for k, r in zip(keys, rover) if not r]}
        need = {True: int(self.is_rover.sum()), False: int((~self.is_rover).sum())}
        if any(len(pools[r]) < need[r] for r in (True, False)):
            def have(r, what):
                ks = pools[r]
                ids = f" (sysid {', '.join(self.name(k) for k in ks[:8])}{' ...' if len(ks) > 8 else ''})" if ks else ""
                return f"{len(ks)} {what}{ids}"
            raise LinkError(f"the mission has {need[False]} multicopter(s) and {need[True]} rover(s); "
                            f"the vehicles found are {have(False, 'multicopter(s)')} and {have(True, 'rover(s)')}")
        nxt = {True: iter(pools[True]), False: iter(pools[False])}
        chosen = [next(nxt[bool(r)]) for r in self.is_rover]
        extra = [k for k in keys if k not in set(chosen)]
        if extra:
            self.event("extra vehicles ignored", detail=[self.name(k) for k in extra])
        return chosen

    def _spawn_positions(self):
        """Where the mock spawns the fleet: the mission's initial positions on the ground."""
        from fleetctl.mission.sampling import initial_state

        st, _ = initial_state(self.mission, np.random.default_rng(self.mission.model.seed))
        p3 = frames.lift(st.p, self.dim, 0.0)
        p3[:, 2] = 0.0
        return p3

    def preflight(self):
        link, o = self.link, self.opts
        self.view.log(f"waiting for {self.N} vehicles on {len(link.specs)} link(s)")
        keys = link.discover(self.N, timeout=o.wait_s)
        if len(keys) < self.N:
            heard = {k.link for k in keys}
            silent = [s.url for i, s in enumerate(link.specs) if i not in heard]
            got = ", ".join(self.name(k) for k in keys) or "none"
            hint = f"; nothing heard on {', '.join(silent[:6])}{' ...' if len(silent) > 6 else ''}" if silent else ""
            raise LinkError(f"waited {o.wait_s:g} s for {self.N} vehicles, heard {len(keys)} (sysid {got}){hint}")
        keys = self._match_kinds(keys)
        self.keys = keys
        self.sysids = [k.sysid for k in keys]
        if o.streams == "tuned":
            link.request_streams(keys, default_stream_rates(self.rate))
        else:  # PX4's own onboard rates (benchmark baseline): only make sure positions stream
            link.request_streams(keys, {32: 30.0})
        link.request_message(keys, 49)    # GPS_GLOBAL_ORIGIN
        link.request_message(keys, 242)   # HOME_POSITION
        need_origin = self.fl.origins is None
        ok = self.wait(lambda: all(self.tel(i).position_valid and (not need_origin or self.tel(i).origin() is not None)
                                   for i in range(self.N)), 10.0 * max(self.clock.speed, 1), "positions")
        if self.interrupt.count:
            raise _Interrupted()
        if not ok:
            bad = [self.name(k) for i, k in enumerate(keys) if not self.tel(i).position_valid]
            if bad:
                raise LinkError(f"no valid local position from vehicle(s) {', '.join(bad)} (LOCAL_POSITION_NED)")
            bad = [self.name(k) for i, k in enumerate(keys) if self.tel(i).origin() is None]
            raise LinkError(f"no local-frame origin from vehicle(s) {', '.join(bad)} (GPS_GLOBAL_ORIGIN / HOME_POSITION); "
                            "declare flight.origins in the mission for vehicles without GPS")
        # origins of every vehicle's local frame in the mission frame
        if self.fl.origins is not None:
            og = np.zeros((self.N, 3))
            for i, o_ in enumerate(self.fl.origins):
                og[i, : min(3, len(o_))] = o_[:3]
            self.origin_enu = og
        else:
            if self.ref is None:
                self.ref = self.tel(0).origin()
            self.origin_enu = np.array([frames.origin_enu_from_geo(self.ref, self.tel(i).origin()) for i in range(self.N)])
        # health
        problems = []
        for i, k in enumerate(keys):
            t = self.tel(i)
            if t.armable is False:
                problems.append(f"vehicle {self.name(k)} not armable (prearm checks failing)")
            if t.armed:
                problems.append(f"vehicle {self.name(k)} is already armed")
        if problems:
            raise LinkError("preflight: " + "; ".join(problems))
        # the state the law starts from, and the theorem checks on it
        self.p3_now()
        from fleetctl.mission.sampling import initial_state

        self.has_formup = self.mission.model.agents.initial.position is not None and o.formup != "skip"
        if self.has_formup:
            st, _ = initial_state(self.mission, np.random.default_rng(self.mission.model.seed))
            self.target_p = np.asarray(st.p, float)
            self.target_v = np.asarray(st.v, float)
        else:
            self.target_p = frames.flatten(self.p3, self.dim)
            self.target_v = np.zeros((self.N, self.dim))
        self.alt = frames.layer_altitudes(self.N, self.fl.altitude, self.fl.altitude_stagger)
        self.alt[self.is_rover] = 0.0  # rovers drive on the ground (their own origin's height)
        self._check_rover_formup()
        start = FleetState(0.0, self.target_p.copy(), np.zeros((self.N, self.dim)))
        self.theorem = self._check(start)
        self.rec.header(mission=self.mission.to_dict(), mission_path=str(self.mission.source),
                        vehicles=[{"index": i, "link": self.link.specs[k.link].url, "sysid": k.sysid,
                                   "origin_enu": self.origin_enu[i].round(4).tolist()} for i, k in enumerate(keys)],
                        setpoint_mode=self.fl.setpoint_mode, rate_hz=self.rate,
                        reference=None if self.ref is None else [self.ref.lat, self.ref.lon, self.ref.alt],
                        clock="vehicle" if isinstance(self.clock, VehicleClock) else "wall")
        self._warm_up(start)
        self.event("vehicles ready", detail={"sysids": self.sysids, "links": len(self.link.specs)})
        if self.theorem is not None and not self.theorem.get("all_hold", True):
            failed = [c.get("name", "?") for c in self.theorem.get("conditions", []) if c.get("holds") is False]
            msg = f"theorem conditions do not hold for the initial state: {', '.join(failed) or 'see fleetctl check'}"
            if not o.force:
                raise SafetyAbort(msg + " (use --force to fly anyway)")
            self.event("theorem conditions fail, flying anyway (--force)", detail=failed)

    def _check_rover_formup(self):
        """Rovers form up on the ground, all at once, in straight lines at ``formup_speed``
        (multicopters use altitude layers; rovers cannot). Refuse (SafetyAbort) before arming
        when two rovers would pass closer than ``min_separation`` + 0.3 m (tracking slack)."""
        if not self.has_formup or not self.is_rover.any():
            return
        ri = np.nonzero(self.is_rover)[0]
        if len(ri) < 2:
            return
        p0 = self.p3[ri, :2]
        p1 = frames.lift(self.target_p, self.dim, 0.0)[ri, :2]
        d = p1 - p0
        L = np.linalg.norm(d, axis=1)
        moving = L > 0.5  # as takeoff's movers
        d = np.where(moving[:, None], d, 0.0)
        L = np.where(moving, L, 0.0)
        u = d / np.maximum(L, 1e-9)[:, None]
        v = float(self.fl.formup_speed)
        T = float(L.max()) / v
        need = float(self.fl.min_separation) + 0.3
        worst = (math.inf, None, None)
        for tau in np.linspace(0.0, T, max(2, int(T / 0.05) + 2)):
            q = p0 + u * np.minimum(v * tau, L)[:, None]
            dd = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=2)
            dd[np.arange(len(ri)), np.arange(len(ri))] = np.inf
            k = int(np.argmin(dd))
            if dd.flat[k] < worst[0]:
                worst = (float(dd.flat[k]), int(ri[k // len(ri)]), int(ri[k % len(ri)]))
        if worst[0] < need:
            a, b = sorted(worst[1:])
            raise SafetyAbort(f"rover form-up: rovers {self.name(self.keys[a])} and {self.name(self.keys[b])} would pass "
                              f"within {worst[0]:.2f} m of each other driving to their mission positions (need "
                              f"{need:.2f} m); place them nearer their mission positions, or use --formup skip")

    def _warm_up(self, state):
        """Build the controller and run every per-tick function once before arming: the laws
        are numba-compiled on first call (about a second), which must not happen mid-flight
        where it would starve the setpoint stream past COM_OF_LOSS_T."""
        from fleetctl.theory import Monitor

        ctrl = _controller(self.mission)
        topo = ctrl.init_topology(state)
        topo = ctrl.update_topology(topo, state)
        leader = ctrl.leader(0.0)
        u = ctrl.inputs(state, topo, leader)
        ctrl.energy(state, topo, leader)
        if callable(getattr(ctrl, "sigma", None)):
            ctrl.sigma(state, topo)
        Monitor.from_controller(ctrl, self.mission).update(state, topo, u)
        metrics.connectivity(state.p, ctrl.radius)
        self.ctrl0 = ctrl

    def _check(self, state):
        try:
            from fleetctl.theory import check_mission
        except ImportError:
            return None
        try:
            rep = check_mission(self.mission, state)
        except FleetctlError:
            raise
        except Exception as e:  # the checker is another part; a bug there must not crash a flight
            self.event("theorem check failed to run", detail=f"{type(e).__name__}: {e}")
            return None
        return rep.to_dict() if hasattr(rep, "to_dict") else {"all_hold": bool(rep.all_hold)}

    # ------------------------------------------------------------------ state
    def p3_now(self):
        """Fleet state in the mission frame, (N, 3) each: self.p3, self.v3; plus times."""
        n = self.N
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
        self.p3 = frames.local_to_mission(pos, self.origin_enu)
        self.v3 = frames.ned_to_enu(vel)
        self.hb_t, self.pos_t, self.rx_t = hb, pt, rx
        return self.p3

    def send_pos(self, idx, p3_target, v3_ff=None):
        """Position setpoints (mission ENU targets (len(idx), 3)) to vehicles idx, own frames."""
        keys = [self.keys[i] for i in idx]
        loc = frames.mission_to_local(p3_target, self.origin_enu[idx])
        vel = None if v3_ff is None else frames.enu_to_ned(v3_ff)
        self.link.send_setpoints(keys, pos=loc, vel=vel)

    # ------------------------------------------------------------------ 2. arm, take off, offboard
    def takeoff(self):
        self.phase = "takeoff"
        N, link = self.N, self.link
        self.p3_now()
        final_z = self.alt.copy() if self.dim < 3 else self.target_p[:, 2].copy()
        final_z[self.is_rover] = self.p3[self.is_rover, 2]  # rovers: the ground they stand on
        self.final_z = final_z
        xy_err = np.linalg.norm(self.p3[:, :2] - frames.lift(self.target_p, self.dim, 0)[:, :2], axis=1)
        self.movers = np.nonzero(xy_err > 0.5)[0] if self.has_formup else np.zeros(0, dtype=int)
        rover = self.is_rover
        air = np.nonzero(~rover)[0]
        gap = self.fl.layer_gap + self.fl.min_separation
        base = float(final_z[air].max()) + gap if len(air) else 0.0
        self.layer = final_z.copy()
        for j, i in enumerate(i for i in self.movers if not rover[i]):  # rovers form up on the ground
            self.layer[i] = base + gap * j
        nrm = int(np.sum(~rover[self.movers]))
        self.view.log(f"arming {N} vehicles"
                      + (f"; take-off to {final_z[air].min():.1f}..{self.layer[air].max():.1f} m" if len(air) else "")
                      + (f" ({nrm} fly to their mission positions in layers)" if nrm else "")
                      + (f"; {int(rover.sum())} rover(s) stay on the ground" if rover.any() else ""))
        keys = self.keys
        res = link.command(keys, CMD_ARM, (1,))
        self.arm_sent = any(r == 0 for r in res.values())
        bad = {k: r for k, r in res.items() if r != 0}
        if bad:
            self._disarm_all()
            raise CommandRejected("arming refused by " + ", ".join(
                f"vehicle {self.name(k)} ({ACK_NAMES.get(r, r)}{self._why(k)})" for k, r in sorted(bad.items()))
                + "; all vehicles disarmed")
        self.arm_sent = True
        self.event("armed")
        alt_amsl = []
        for i in range(N):
            og = self.tel(i).origin()
            if og is None:
                alt_amsl.append(float("nan"))
            else:
                alt_amsl.append(og.alt + (self.layer[i] - self.origin_enu[i, 2]))
        pending: dict[int, int | None] = {}
        for i in air:
            r = link.command([keys[i]], CMD_TAKEOFF, (0, 0, 0, float("nan"), float("nan"), float("nan"), alt_amsl[i]))
            if r[keys[i]] != 0:
                pending[i] = r[keys[i]]
        if pending:
            self._land_all("takeoff refused")
            raise CommandRejected("take-off refused by " + ", ".join(
                f"vehicle {self.name(keys[i])} ({ACK_NAMES.get(r, r)}{self._why(keys[i])})" for i, r in sorted(pending.items()))
                + "; the fleet was landed")
        target_up = self.layer

        def up():
            self.p3_now()
            return bool(np.all(np.abs(self.p3[air, 2] - target_up[air]) < 0.35))

        ok = self.wait(up, self.opts.takeoff_timeout_s, "takeoff")
        if self.interrupt.count:
            raise _Interrupted()
        if not ok:
            low = [self.name(keys[i]) for i in air if abs(self.p3[i, 2] - target_up[i]) >= 0.35]
            self._land_all("takeoff timeout")
            raise LinkError(f"take-off: vehicle(s) {', '.join(low)} did not reach altitude within {self.opts.takeoff_timeout_s:g} s; the fleet was landed")
        self.event("airborne" if len(air) else "armed on the ground")
        # setpoint stream (hold where we are), then OFFBOARD
        self.hold_target = self.p3.copy()
        self.hold_target[air, 2] = target_up[air]
        self.sp_pos = self.hold_target.copy()
        self.link.streamer = self._stream_hold
        self.link.pump(self.clock.wall_timeout(0.6))
        out = link.set_mode(keys, "OFFBOARD")
        bad = {k: s for k, s in out.items() if s != "ok"}
        if bad:
            self.link.streamer = None
            self._land_all("offboard rejected")
            raise CommandRejected("switch to OFFBOARD rejected: " + ", ".join(
                f"vehicle {self.name(k)} ({s}{self._why(k)})" for k, s in sorted(bad.items())) + "; the fleet was landed")
        self.phase = "offboard"
        self.in_offboard = True
        self.event("offboard")

    def _why(self, k) -> str:
        st = self.link.vehicles[k].statustext
        return f": {st[-1][2]}" if st else ""

    def _stream_hold(self):
        """Setpoint streamer during take-off/form-up: ramp sp_pos toward hold_target."""
        step = self.formup_speed * self.link.stream_period * self.clock.speed if hasattr(self, "formup_speed") else 1e9
        d = self.hold_target - self.sp_pos
        dist = np.linalg.norm(d, axis=1, keepdims=True)
        scale = np.minimum(1.0, step / np.maximum(dist, 1e-9))
        self.sp_pos = self.sp_pos + d * scale
        idx = np.nonzero(self.alive)[0] if hasattr(self, "alive") else np.arange(self.N)
        self.send_pos(idx, self.sp_pos[idx])

    # ------------------------------------------------------------------ 3. form up
    def formup(self):
        if not len(self.movers):
            return
        self.phase = "form-up"
        self.formup_speed = float(self.fl.formup_speed)
        tgt = frames.lift(self.target_p, self.dim, 0.0)
        N = self.N

        def at(target):
            self.p3_now()
            return bool(np.all(np.linalg.norm(self.p3 - target, axis=1) < 0.4))

        # A: level flight in layers to the mission (x, y)
        a = self.hold_target.copy()
        a[self.movers, :2] = tgt[self.movers, :2]
        self.hold_target = a
        dist = float(np.max(np.linalg.norm(a - self.p3, axis=1)))
        self.view.log(f"form-up: flying {len(self.movers)} vehicle(s) up to {dist:.1f} m in their layers")
        if not self.wait(lambda: at(a), 30 + 2 * dist / self.formup_speed, "form-up"):
            if self.interrupt.count:
                raise _Interrupted()
            raise _Abort("form-up did not converge (vehicles not at their mission positions)")
        # B: vertical to the mission altitude
        b = a.copy()
        b[:, 2] = self.final_z
        self.hold_target = b
        if not self.wait(lambda: at(b), 30 + 2 * float(np.max(np.abs(b[:, 2] - a[:, 2]))), "form-up"):
            if self.interrupt.count:
                raise _Interrupted()
            raise _Abort("form-up did not converge (altitude)")
        self.event("formed up", detail={"max_error_m": float(np.max(np.linalg.norm(self.p3 - b, axis=1)))})

    # ------------------------------------------------------------------ 4. outer loop
    def fly(self):
        self.phase = "flying"
        N, dim, fl = self.N, self.dim, self.fl
        mission = self.mission
        self.ctrl = ctrl = getattr(self, "ctrl0", None) or _controller(mission)
        self.full_ctrl = ctrl
        from fleetctl.theory import Monitor

        self.monitor = self._monitor(ctrl, mission)
        self.undirected = mission.model.law in ("consensus-proximity", "flocking") and not mission.directed_sensing
        self.alive = np.ones(N, dtype=bool)
        self.active_idx = np.arange(N)
        dog = self.dog = Watchdog(N, fl.lost_timeout_s)
        mass = np.asarray(mission.mass, float)
        bounds = None if ctrl.input_bounds is None else np.asarray(ctrl.input_bounds, float)
        obs = _obstacles(mission)
        self.p3_now()
        p = frames.flatten(self.p3, dim)
        v = frames.flatten(self.v3, dim)
        state = FleetState(0.0, p, v, np.zeros((N, dim)))
        measured = self._check(state)
        if measured is not None:
            self.event("theorem check on the measured state", detail={"all_hold": measured.get("all_hold")}, show=False)
        # initial neighbour sets: when the fleet formed up at the mission's positions (within
        # the form-up tolerance), those of the mission's positions, so that centimetre errors
        # (control, 1e-7 deg origin quantisation) cannot flip pairs that sit exactly at r; the
        # hysteresis then runs on the measured states
        err = float(np.max(np.linalg.norm(p - self.target_p, axis=1)))
        if self.mission.model.agents.initial.position is not None and err < 0.5:
            topo = ctrl.init_topology(FleetState(0.0, self.target_p.copy(), v, state.a))
            self.ideal_p0 = self.target_p.copy()
            self.event("initial graph from the mission positions",
                       detail={"max_position_error_m": round(err, 4), "p0": self.target_p.round(6).tolist()}, show=False)
        else:
            topo = ctrl.init_topology(state)
        # velocity mode starts the commanded velocity at the mission's initial velocities (the
        # vehicles start from hover; the leash lets them accelerate there within a second)
        v_cmd = self.target_v.copy() if self.fl.setpoint_mode == "velocity" else v.copy()
        self.v_start = self.target_v.copy() if self.fl.setpoint_mode == "velocity" else v.copy()
        a_prev = np.zeros((N, dim))
        period = 1.0 / self.rate
        self.link.streamer = None
        # everything allocated so far (modules, mission, controller) leaves the garbage
        # collector's view: collections during the loop then only scan the young objects
        gc.collect()
        gc.freeze()
        self.t0 = self.now()
        self.event("outer loop started", detail={"clock_t0": self.t0, "rate_hz": self.rate}, show=False)
        t_next = self.t0
        last_t = 0.0
        tick_lat, tick_dt, tick_work = [], [], []
        last_send = self.now()
        self._sep_active = False
        stats = dict(min_pair=math.inf, min_phys=math.inf, min_clear=math.inf, clamp=0, edges_lost=0, edges_added=0, switches=0,
                     connected=True, strong=True, max_ratio=0.0 if bounds is not None else None,
                     e0=None, e_last=None, e_min=None, e_inc=0.0, min_sigma=None, late_setpoints=0)
        self.stats = stats
        hist_t, hist_p = [], []
        # per-phase wall time [s]: drain, state+watchdog, law, monitors, send, view
        ph = self.phase_s = [0.0] * 6
        kz, vz_max = 1.2, 1.5
        leash = float(fl.velocity_leash)
        policy_hit = None
        prev_edges = None
        goal = GoalTracker(mission.model.goal) if mission.model.goal is not None else None
        self.goal = goal
        offsets = None if mission.model.offsets is None else np.asarray(mission.model.offsets, float)
        while True:
            # wait for the tick, receiving meanwhile
            wait = t_next - self.now()
            if wait > 0:
                self.link.pump(self.clock.wall_timeout(wait))
            self._check_mock()
            w0 = time.perf_counter()
            self.link.drain()
            w_dr = time.perf_counter() - w0
            ph[0] += w_dr
            now = self.now()
            t = now - self.t0
            if self.interrupt.count:
                self.exit = "interrupted"
                self.message = f"interrupted by {self.interrupt.signame}"
                break
            if t >= self.duration:
                self.exit = "success"
                self.ended_by = "duration"
                break
            t_next = max(t_next + period, now + 0.2 * period)
            dt = min(max(t - last_t, 1e-3), 3 * period)
            last_t = t
            self.p3_now()
            # watchdog: any telemetry within lost_timeout, heartbeats within max(10 s, 2x)
            lostnow = dog.update(now, self.rx_t, self.hb_t, self.pos_t)
            if lostnow.size:
                for i in lostnow:
                    self.alive[i] = False
                    self.lost_sysids.append(self.name(self.keys[i]))
                    self.event("vehicle lost", vehicle=self.sysids[i],
                               detail=dog.reason(i, now, self.rx_t, self.hb_t))
                if fl.on_lost != "continue":
                    policy_hit = (fl.on_lost, f"vehicle(s) {', '.join(self.name(self.keys[i]) for i in lostnow)} lost")
                    break
                # remove them from the graph: the same law on the remaining vehicles
                keep = np.nonzero(self.alive)[0]
                try:
                    sub = subset_mission(mission, keep)
                    ctrl = _controller(sub)
                except (MissionError, ValueError) as e:
                    policy_hit = ("hold-all", f"cannot continue without the lost vehicle(s): {e}")
                    break
                self.ctrl = ctrl
                self.active_idx = keep
                self.stats["min_pair"] = min(self.stats["min_pair"], self.monitor.min_distance)
                self.monitor = self._monitor(ctrl, sub)
                mass_a = np.asarray(sub.mass, float)
                bounds_a = None if ctrl.input_bounds is None else np.asarray(ctrl.input_bounds, float)
                st = FleetState(t, frames.flatten(self.p3[keep], dim), frames.flatten(self.v3[keep], dim), a_prev[keep])
                topo = ctrl.init_topology(st)
                prev_edges = None
                self.event("graph reduced", detail={"remaining": [self.sysids[i] for i in keep]})
            idx = self.active_idx
            m_a = mass[idx] if len(idx) == N else mass_a
            b_a = bounds if len(idx) == N else bounds_a
            p = frames.flatten(self.p3[idx], dim)
            v = frames.flatten(self.v3[idx], dim)
            state = FleetState(t, p, v, a_prev[idx])
            w1 = time.perf_counter()
            ph[1] += w1 - w0 - w_dr
            new_topo = ctrl.update_topology(topo, state)
            if new_topo is not topo:
                stats["switches"] += 1
            topo = new_topo
            leader = ctrl.leader(t)
            u = np.asarray(ctrl.inputs(state, topo, leader), float)
            # last guard
            if b_a is not None:
                un = np.linalg.norm(u, axis=1)
                over = un > b_a
                if over.any():
                    stats["clamp"] += 1
                    u[over] *= (b_a[over] / un[over])[:, None]
            w2 = time.perf_counter()
            ph[2] += w2 - w1
            acc = u / m_a[:, None]
            w3 = w2
            # setpoints
            if fl.setpoint_mode == "velocity":
                v_cmd[idx] = v_cmd[idx] + acc * dt
                dv = v_cmd[idx] - v
                nrm = np.linalg.norm(dv, axis=1, keepdims=True)
                v_cmd[idx] = v + dv * np.minimum(1.0, leash / np.maximum(nrm, 1e-9))
                vel3 = frames.lift(v_cmd[idx], dim, 0.0)
                acc3 = frames.lift(acc, dim, np.nan)
                if dim < 3:
                    vel3[:, 2] = np.clip(kz * (self.final_z[idx] - self.p3[idx, 2]), -vz_max, vz_max)
                sp = v_cmd[idx]
                self.link.send_setpoints([self.keys[i] for i in idx], vel=frames.enu_to_ned(vel3),
                                         acc=frames.enu_to_ned(acc3))
            else:
                acc3 = frames.lift(acc, dim, 0.0)
                if dim < 3:
                    acc3[:, 2] = np.clip(2.0 * (self.final_z[idx] - self.p3[idx, 2]) - 2.0 * self.v3[idx, 2], -3, 3)
                sp = acc
                self.link.send_setpoints([self.keys[i] for i in idx], acc=frames.enu_to_ned(acc3))
            a_prev[idx] = acc
            sent = self.now()
            gap = sent - last_send
            last_send = sent
            if gap > 0.5:  # half of PX4's default COM_OF_LOSS_T
                stats["late_setpoints"] += 1
                self.event("setpoint stream gap", detail=f"{gap:.2f} s between setpoints", show=False)
            w4 = time.perf_counter()
            lat = w4 - w0          # tick latency: wake-up -> last setpoint sent
            ph[4] += w4 - w3
            tick_lat.append(lat)
            tick_dt.append(dt)
            # runtime monitors of the theorem invariants (their policy acts after this tick)
            breaches = self.monitor.update(state, topo, u)
            # physical separation (3-D: 2-D missions may fly in altitude layers)
            if len(idx) >= 2:
                dphys = metrics.min_pair_distance(self.p3[idx])
                stats["min_phys"] = min(stats["min_phys"], dphys)
                if dphys < fl.min_separation and not self._sep_active:
                    breaches.append(_SepBreach(t, dphys, fl.min_separation))
                self._sep_active = dphys < fl.min_separation
            ph[3] += time.perf_counter() - w4
            # fleet metrics from flown telemetry
            pa = frames.flatten(self.p3[idx], dim)
            if obs:
                stats["min_clear"] = min(stats["min_clear"], _clearance(pa, obs))
            nb = topo.neighbours
            ek = np.sort(nb.dst.astype(np.int64) * len(idx) + nb.src)
            if prev_edges is not None and (ek.size != prev_edges.size or not np.array_equal(ek, prev_edges)):
                stats["edges_lost"] += int(np.setdiff1d(prev_edges, ek).size)
                stats["edges_added"] += int(np.setdiff1d(ek, prev_edges).size)
            if prev_edges is None and stats.get("edges_initial") is None:
                stats["edges_initial"] = int(ek.size // 2 if self.undirected else ek.size)
            stats["edges_final"] = int(ek.size // 2 if self.undirected else ek.size)
            prev_edges = ek
            E = self._E
            if stats["e0"] is None:
                stats["e0"] = E
            stats["e_last"] = E
            if callable(getattr(ctrl, "sigma", None)):
                try:
                    sg = ctrl.sigma(state, topo)
                    if sg is not None and len(sg):
                        ms = float(np.min(sg))
                        stats["min_sigma"] = ms if stats["min_sigma"] is None else min(stats["min_sigma"], ms)
                except Exception:
                    pass
            ages = np.where(self.alive, now - self.pos_t, np.nan)
            u_full = np.full((N, dim), np.nan)
            u_full[idx] = u
            sp_full = np.full((N, dim), np.nan)
            sp_full[idx] = sp
            self.rec.tick(t=round(t, 5), p=frames.flatten(self.p3, dim), v=frames.flatten(self.v3, dim), u=u_full,
                          setpoint=sp_full, alive=self.alive, telemetry_age_s=ages,
                          **({"leader_p": leader.p} if leader is not None else {}))
            hist_t.append(t)
            hist_p.append(frames.flatten(self.p3, dim))
            # the mission's goal: every tolerance held for hold_s -> end as after the duration
            if goal is not None and goal.update(t, p, v, offsets=None if offsets is None else offsets[idx],
                                                leader_v=None if leader is None else leader.v):
                self.exit = "success"
                self.ended_by = "goal"
                self.event("goal reached", detail={k: round(x, 4) for k, x in goal.values.items()})
                break
            # safety: monitors, geofence
            trig = [b for b in breaches if b.kind in fl.act_on]
            for b in breaches:
                self.event(f"monitor: {b.kind}", detail=b.detail, show=b.kind != "energy_increase" or b in trig)
            outside = geofence_outside(fl.geofence, self.p3[idx], dim)
            if outside.size:
                self.event("geofence breach", detail=[self.sysids[idx[i]] for i in outside])
                if "geofence" in fl.act_on:
                    trig.append("geofence")
            if trig and fl.on_breach != "continue":
                what = trig[0] if isinstance(trig[0], str) else trig[0].kind
                policy_hit = (fl.on_breach, f"safety breach: {what}")
                break
            w5 = time.perf_counter()
            tick_work.append(w5 - w0)
            self.rec.maybe_flush()
            self._view(t, idx, u, b_a, topo, ages, lat, tick_dt)
            ph[5] += time.perf_counter() - w5
        stats["min_pair"] = min(stats["min_pair"], self.monitor.min_distance)
        self.tick_lat = np.asarray(tick_lat)
        self.tick_work = np.asarray(tick_work)
        self.tick_dt = np.asarray(tick_dt)
        self.hist_t, self.hist_p = np.asarray(hist_t), np.asarray(hist_p) if hist_p else np.zeros((0, N, dim))
        self.final_topo = topo
        if policy_hit is not None:
            self.exit = "aborted"
            self.policy = policy_hit[0]
            self.message = f"{policy_hit[1]}: policy {policy_hit[0]}"
            self.event("policy", detail=self.message)

    def _monitor(self, ctrl, mission):
        """Runtime monitor of the theorem invariants; the energy it evaluates is kept in
        ``self._E`` so the tick computes it once. Energy tolerance 5 % (real vehicles are not
        the ideal double integrators the energy argument is about)."""
        from fleetctl.theory import Monitor

        def energy(state, topo):
            self._E = float(ctrl.energy(state, topo, ctrl.leader(state.t)))
            return self._E

        self._E = float("nan")
        # separation is checked on the physical 3-D positions in the loop (min_separation=0 here:
        # the monitor then only flags coincident agents)
        return Monitor.from_controller(ctrl, mission, energy=energy, energy_tol_rel=0.05, energy_tol_abs=1e-3,
                                       min_separation=0.0)

    def _view(self, t, idx, u, b, topo, ages, lat, tick_dt):
        lv = self.view
        if lv.mode == "off" or not lv.due():
            return
        N = self.N
        nbr = np.full(N, np.nan)
        cnt = np.bincount(topo.neighbours.dst, minlength=len(idx))
        nbr[idx] = cnt
        ur = np.full(N, np.nan)
        un = np.linalg.norm(u, axis=1)
        ur[idx] = un / b if b is not None else un
        loss = np.array([self.tel(i).loss_ratio for i in range(N)])
        if self.mission.model.law == "consensus-digraph":
            conn = {"fixed": True}
        else:
            conn = metrics.connectivity(frames.flatten(self.p3[idx], self.dim), self.ctrl.radius) if len(idx) > 1 else {}
        if conn.get("fixed"):
            cs = f"fixed digraph ({topo.neighbours.n_edges} edges)"
        elif conn.get("strongly_connected") is not None:
            cs = "strongly connected" if conn["strongly_connected"] else "NOT strongly connected"
        else:
            cs = f"λ2={conn.get('lambda2', float('nan')):.3f}"
        rec = np.asarray(tick_dt[-40:])
        fv = FleetView(t=t, phase=self.phase, sysid=self.sysids, mode=[self.tel(i).mode for i in range(N)],
                       armed=[self.tel(i).armed for i in range(N)], p=self.p3,
                       speed=np.linalg.norm(self.v3, axis=1), u_ratio=ur, neighbours=nbr, age=ages, loss=loss,
                       alive=self.alive, connectivity=cs,
                       min_sep=metrics.min_pair_distance(self.p3[idx]) if len(idx) > 1 else float("nan"),
                       rate_hz=1.0 / rec.mean() if rec.size else float("nan"),
                       jitter_ms=1000 * rec.std() / max(self.clock.speed, 1e-9) if rec.size else float("nan"),
                       goal=self.goal.progress(t) if self.goal is not None else "")
        lv.update(fv)

    # ------------------------------------------------------------------ 5. end
    def _by_kind(self):
        """(multicopter keys, rover keys) of the fleet, in agent order."""
        return ([k for k, r in zip(self.keys, self.is_rover) if not r],
                [k for k, r in zip(self.keys, self.is_rover) if r])

    def _alive_keys(self):
        al = getattr(self, "alive", np.ones(self.N, dtype=bool))
        return [k for i, k in enumerate(self.keys) if al[i]]

    def end(self, hold_s: float = 0.0):
        self.phase = "landing"
        keys = self.keys
        if not keys:
            self.link.streamer = None
            return
        self._clear_landing_spots()
        self.link.streamer = None
        res = self.link.set_mode(keys, "HOLD")
        bad = [self.name(k) for k, s in res.items() if s != "ok"]
        if bad:
            self.event("hold not confirmed", detail=bad)
        if hold_s > 0:
            self.wait(lambda: False, hold_s, "hold", allow_interrupt=False)
        air, ground = self._by_kind()
        if ground:  # rovers stop where they are (Hold) and disarm; they do not drive back
            self.link.command(ground, CMD_ARM, (0,))
        cmd = CMD_RTL if self.fl.end_action == "return" else CMD_LAND
        if air:
            res = self.link.command(air, cmd)
            bad = [self.name(k) for k, r in res.items() if r != 0]
            if bad:
                self.event("land command not accepted", detail=bad)
                self.link.set_mode([k for k in air if res[k] != 0], "LAND")
            self.event("landing" if cmd == CMD_LAND else "returning")
        else:
            self.event("stopping")
        seen = self.interrupt.count

        def down():
            return all(not self.link.vehicles[k].armed for k in self._alive_keys())

        ok = self.wait(lambda: down() or self.interrupt.count > seen, self.opts.land_timeout_s, "land",
                       allow_interrupt=False)
        if self.interrupt.count > seen:
            self.event("not waiting for landings (second interrupt)")
            return
        if not ok:
            # landed but still armed? disarm explicitly; still flying: report
            flying = [k for k in self._alive_keys() if self.link.vehicles[k].armed]
            on_ground = [k for k in flying if self.link.vehicles[k].landed_state == 1]
            if on_ground:
                self.link.command(on_ground, CMD_ARM, (0,))
            still = [self.name(k) for k in self._alive_keys() if self.link.vehicles[k].armed]
            if still:
                self.event("landing not confirmed", detail=still)
                self.message = (self.message + "; " if self.message else "") + f"landing not confirmed for {', '.join(still)}"
                return
        self.event("landed and disarmed")

    def _clear_landing_spots(self):
        """Mixed fleets: a multicopter must not land on a rover. Multicopters that are within
        ``min_separation`` + 1 m (horizontally) of a rover first fly sideways, at their
        altitude, to the nearest spot that far from every rover and from every other
        multicopter's spot (position setpoints in offboard, up to 20 s on the run clock);
        rovers hold still meanwhile. No-op without rovers or before OFFBOARD."""
        if not self.is_rover.any() or not (~self.is_rover).any() or not self.in_offboard:
            return
        alive = getattr(self, "alive", np.ones(self.N, dtype=bool))
        self.p3_now()
        rv = np.nonzero(self.is_rover & alive)[0]
        qd = np.nonzero(~self.is_rover & alive)[0]
        if not len(rv) or not len(qd):
            return
        clear = float(self.fl.min_separation) + 1.0
        rxy = self.p3[rv, :2]
        target = self.p3.copy()
        moved, stuck = [], []
        for i in qd:
            dist = np.linalg.norm(rxy - self.p3[i, :2], axis=1)
            if dist.min() >= clear:
                continue
            # the nearest clear spot on rings around the quadrotor
            best = None
            for rad in (clear, 1.5 * clear, 2 * clear, 3 * clear):
                for ang in np.linspace(0, 2 * np.pi, 16, endpoint=False):
                    q = self.p3[i, :2] + rad * np.array([np.cos(ang), np.sin(ang)])
                    others = target[qd[qd != i], :2]
                    if (np.linalg.norm(rxy - q, axis=1).min() >= clear
                            and (not len(others) or np.linalg.norm(others - q, axis=1).min() >= clear)):
                        best = q
                        break
                if best is not None:
                    break
            if best is None:
                stuck.append(i)
                continue
            target[i, :2] = best
            moved.append(i)
        if stuck:
            self.event("no clear landing spot near a rover", detail=[self.sysids[i] for i in stuck])
        if not moved:
            return
        self.event("clearing landing spots above rovers", detail=[self.sysids[i] for i in moved])
        self.formup_speed = float(self.fl.formup_speed)
        self.sp_pos = self.p3.copy()
        self.hold_target = target
        self.link.streamer = self._stream_hold
        seen = self.interrupt.count

        def cleared():
            self.p3_now()
            return bool(np.all(np.linalg.norm(self.p3[moved, :2] - target[moved, :2], axis=1) < 0.4))

        ok = self.wait(lambda: cleared() or self.interrupt.count > seen, 20.0, "clear", allow_interrupt=False)
        if not ok or self.interrupt.count > seen:
            self.event("landing spots not cleared", detail=[self.sysids[i] for i in moved])

    def _land_all(self, why: str):
        self.link.streamer = None
        self.event("landing the fleet", detail=why)
        keys = list(self.keys)
        self.link.set_mode(keys, "HOLD", timeout=1.0)
        air, ground = self._by_kind()
        if ground:
            self.link.command(ground, CMD_ARM, (0,))
        if air:
            self.link.command(air, CMD_LAND)
        self.wait(lambda: all(not self.link.vehicles[k].armed for k in keys), self.opts.land_timeout_s, "land",
                  allow_interrupt=False)

    def _disarm_all(self):
        """Disarm every vehicle (on the ground), confirmed from heartbeats. The heartbeat may
        not show an arm that was just accepted yet, so all vehicles are told."""
        keys = list(self.keys)
        t0 = time.monotonic()
        self.link.command(keys, CMD_ARM, (0,))
        ok = self.link.wait_for(lambda: all(not self.link.vehicles[k].armed and self.link.vehicles[k].heartbeat_wall > t0
                                            for k in keys), 5.0)
        if not ok:
            self.event("disarm not confirmed", detail=[self.name(k) for k in keys if self.link.vehicles[k].armed])

    # ------------------------------------------------------------------ summary
    def summary(self, wall_s: float) -> dict:
        m = self.mission.model
        s = self.stats
        N, dim = self.N, self.dim
        hist_p = getattr(self, "hist_p", np.zeros((0, N, dim)))
        last = hist_p[-1] if len(hist_p) else None
        fin = getattr(self, "alive", np.ones(N, dtype=bool))
        v_last = frames.flatten(self.v3, dim) if hasattr(self, "v3") else None
        mon = self.monitor.summary() if hasattr(self, "monitor") else None
        lat = getattr(self, "tick_lat", np.zeros(0))
        tdt = getattr(self, "tick_dt", np.zeros(0))
        leader = self.ctrl.leader(self.hist_t[-1]) if hasattr(self, "ctrl") and len(getattr(self, "hist_t", [])) else None
        track = vel_err = None
        if leader is not None and last is not None:
            h = getattr(self.full_ctrl, "informed", None)
            if h is not None and np.any(h & fin):
                off = np.zeros((N, dim))
                track = float(np.max(np.linalg.norm(last[h & fin] - off[h & fin] - leader.p, axis=1)))
            vel_err = float(np.max(np.linalg.norm(v_last[fin] - leader.v, axis=1)))
        e0, e1 = s.get("e0"), s.get("e_last")
        out = {
            "mission": m.name, "law": m.law, "n_agents": N, "dim": dim,
            "duration_s": float(self.hist_t[-1]) if len(getattr(self, "hist_t", [])) else 0.0,
            "dt": 1.0 / self.rate, "steps": int(len(lat)), "seed": int(m.seed), "n_draws": 1,
            "wall_s": round(wall_s, 3),
            "min_pair_distance": None if not math.isfinite(s.get("min_pair", math.inf)) else s["min_pair"],
            "min_physical_separation": None if not math.isfinite(s.get("min_phys", math.inf)) else s["min_phys"],
            "min_obstacle_clearance": None if not math.isfinite(s.get("min_clear", math.inf)) else s["min_clear"],
            "edges_lost": s.get("edges_lost", 0), "edges_added": s.get("edges_added", 0),
            "edges_initial": s.get("edges_initial"), "edges_final": s.get("edges_final"),
            "record_every": 1,
            "n_switches": s.get("switches", 0),
            "connected_throughout": None if mon is None else mon["breach_ticks"]["connectivity"] == 0,
            "strongly_connected_throughout": (None if mon is None or m.law != "flocking-directed"
                                              else mon["breach_ticks"]["connectivity"] == 0),
            "max_input_ratio": None if mon is None else mon["max_input_ratio"],
            "clamp_engaged_steps": s.get("clamp", 0),
            "final_velocity_spread": None if v_last is None else metrics.velocity_spread(v_last[fin]),
            "final_position_spread": None if last is None else metrics.position_spread(last[fin]),
            "energy_initial": e0, "energy_final": e1,
            "energy_increase_max": None if mon is None else mon["max_energy_increase"],
            "energy_increase_max_relative": (None if mon is None or e0 is None or mon["max_energy_increase"] is None
                                             else mon["max_energy_increase"] / max(abs(e0), 1e-12)),
            "min_sigma": s.get("min_sigma"),
            "leader_tracking_error_final": track, "leader_velocity_error_final": vel_err,
            "theorem_conditions": self.theorem,
            "goal": None if m.goal is None else m.goal.model_dump(),
            "goal_reached_t": None if self.goal is None else self.goal.reached_t,
            # run-only keys
            "exit": self.exit, "message": self.message,
            "ended_by": self.ended_by if self.exit == "success" else None,
            "setpoint_mode": self.fl.setpoint_mode, "rate_hz": self.rate,
            "clock": "vehicle" if isinstance(getattr(self, "clock", None), VehicleClock) else "wall",
            "loop": {
                "ticks": int(len(lat)),
                "tick_latency_ms_p50": float(np.percentile(lat, 50) * 1e3) if len(lat) else None,
                "tick_latency_ms_p99": float(np.percentile(lat, 99) * 1e3) if len(lat) else None,
                "tick_latency_ms_max": float(lat.max() * 1e3) if len(lat) else None,
                "tick_work_ms_p99": (float(np.percentile(self.tick_work, 99) * 1e3)
                                     if len(getattr(self, "tick_work", [])) else None),
                "period_s_mean": float(tdt[1:].mean()) if len(tdt) > 1 else None,
                "period_s_std": float(tdt[1:].std()) if len(tdt) > 1 else None,
                "late_setpoints": s.get("late_setpoints", 0),
                "phase_ms_mean": (None if not len(lat) else dict(zip(
                    ("drain", "state", "law", "monitors_record", "send", "view"),
                    [round(1e3 * x / len(lat), 3) for x in getattr(self, "phase_s", [0.0] * 6)]))),
            },
            "monitors": mon,
            "lost_vehicles": self.lost_sysids,
            "links": [self._link_stats(i) for i in range(len(self.keys))],
            "events": self.events[-200:],
            "ideal": self.ideal,
        }
        return out

    def _link_stats(self, i):
        t = self.tel(i)
        return {"sysid": t.key.sysid, "link": t.link_url, "rx_packets": t.rx_packets, "rx_lost": t.rx_lost,
                "loss_ratio": round(t.loss_ratio, 4), "tx_packets": t.tx_packets,
                "alive": bool(getattr(self, "alive", np.ones(self.N, bool))[i]),
                "max_telemetry_age_s": (round(float(self.dog.max_age[i]), 4) if hasattr(self, "dog") else None),
                "mode": t.mode, "armed": t.armed}

    def compare_ideal(self):
        """Distance between the flown trajectories and ``fleetctl sim`` from the same initial
        state (the flown state at t = 0): RMS and max over ticks and vehicles [m]."""
        if len(getattr(self, "hist_t", [])) < 2 or self.lost_sysids or self.N > 50:
            return
        try:
            from fleetctl.sim import simulate

            p0 = getattr(self, "ideal_p0", None)
            p0 = self.hist_p[0] if p0 is None else p0
            st = FleetState(0.0, p0, getattr(self, "v_start", np.zeros_like(self.hist_p[0])))
            dur = float(self.hist_t[-1])
            res = simulate(self.mission, duration=max(dur, self.mission.model.dt * 2), state=st,
                           record_every=1)
            ts = np.asarray(res.t)
            d = []
            for k, t in enumerate(self.hist_t):
                j = int(np.clip(np.searchsorted(ts, t), 0, len(ts) - 1))
                d.append(np.linalg.norm(self.hist_p[k] - res.p[j], axis=1))
            d = np.asarray(d)
            self.ideal = {"distance_rms_m": float(np.sqrt(np.mean(d ** 2))), "distance_max_m": float(d.max()),
                          "distance_final_m": float(d[-1].max()), "note": "flown vs fleetctl sim from the same initial state (mission positions when formed up there, else flown t=0 positions; commanded initial velocities)"}
        except Exception as e:  # informative only
            self.ideal = {"error": f"{type(e).__name__}: {e}"}


@dataclass
class _SepBreach:
    """A breach of the physical minimum separation (3-D distance between vehicles)."""

    t: float
    value: float
    bound: float
    kind: str = "separation"

    @property
    def detail(self) -> str:
        return f"two vehicles are {self.value:.3g} m apart (< {self.bound:g} m)"


class _Interrupted(Exception):
    pass


class _Abort(Exception):
    pass


def run_mission(mission, opts: RunOptions | None = None) -> RunResult:
    """Fly ``mission`` (see the module docstring). Returns a :class:`RunResult`; raises
    FleetctlError subclasses (one-line messages) for failures before or during take-off, after
    making the vehicles safe."""
    opts = opts or RunOptions()
    f = Flight(mission, opts)
    wall0 = time.monotonic()
    f.interrupt.install()
    f.view.start()
    err = None
    try:
        f.open()
        f.preflight()
        if f.interrupt.count:
            raise _Interrupted()
        f.takeoff()
        f.formup()
        if os.environ.get("FLEETCTL_PROFILE_LOOP"):
            import cProfile

            cProfile.runctx("f.fly()", globals(), locals(), os.environ["FLEETCTL_PROFILE_LOOP"])
        else:
            f.fly()
        hold = 3.0 if f.exit == "aborted" and getattr(f, "policy", "") == "hold-all" else 0.0
        f.end(hold_s=hold)
    except _Interrupted:
        f.exit = "interrupted"
        f.message = f"interrupted by {f.interrupt.signame}"
        if f.link is not None and f.keys and (f.arm_sent or any(f.link.vehicles[k].armed for k in f.keys)):
            f.end()
    except _Abort as e:
        f.exit = "aborted"
        f.message = str(e)
        f.event("abort", detail=str(e))
        f.end()
    except FleetctlError as e:
        err = e
        f.exit = "aborted"
        f.message = str(e)
    except BaseException as e:
        # a bug or an unexpected error mid-flight: land what is flying, then report
        err = e
        f.exit = "aborted"
        f.message = f"{type(e).__name__}: {e}"
        try:
            if f.link is not None and f.keys and (f.arm_sent or any(f.link.vehicles[k].armed for k in f.keys)):
                f.end()
        except Exception:
            pass
    finally:
        f.view.stop()
        try:
            f.compare_ideal()
            summ = f.summary(time.monotonic() - wall0)
            if getattr(f, "out", None) is not None:
                (f.out / "summary.json").write_text(json.dumps(json_safe(summ), indent=2, allow_nan=False))
        except Exception as e:  # pragma: no cover - never hide the real error
            summ = {"error": f"summary failed: {type(e).__name__}: {e}"}
        if f.rec is not None:
            f.rec.end(round(f.mt(), 4), f.exit or "aborted")
            f.rec.close()
        if f.link is not None:
            f.link.close()
        if f.tlog is not None:
            f.tlog.close()
        if f.mock is not None:
            f.mock.stop()
        f.interrupt.restore()
    if err is not None:
        raise err
    return RunResult(f.exit, EXIT_CODES[f.exit], summ, f.out, f.message)


