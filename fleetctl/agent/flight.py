"""``fleetctl agent``: one vehicle flies its row of the mission's law, neighbours heard by radio.

The phases are ``fleetctl run``'s, applied to one vehicle (the context's ``keys`` is the
agent's vehicle; its ``mission`` a one-vehicle view of the mission for the phases, the
law uses the whole mission):

1. open (:class:`~fleetctl.runtime.session.Session`): output directory, clock, tlog and record,
   the MAVLink link to the agent's own autopilot (``--connect``); then the swarm radio socket
   (:class:`~fleetctl.agent.swarm.SwarmLink`, ``--swarm``), whose traffic goes into the same tlog.
2. preflight (:mod:`~fleetctl.runtime.preflight`): discover and locate the vehicle, health;
   the mission's start state (the fleet's, drawn with the mission's seed, as ``run``); the
   theorem check of the mission on it (refuse unless ``--force``); the controller, warmed up.
3. take-off and form-up of the own vehicle (:mod:`~fleetctl.runtime.takeoff`,
   :mod:`~fleetctl.runtime.formup`) to its mission position and its altitude layer.
4. wait for the agreed start (``--start-at``, seconds since the epoch, the same for every
   agent), holding and broadcasting; at the start the theorem check on what it hears
   (its own state and the neighbours' heard states, the mission's start state for the others:
   an event, as ``run``'s check on the measured state).
5. the agent loop (:class:`AgentLoop`) at ``flight.rate_hz``: own telemetry -> state filter ->
   radio (newest state per agent, neighbour timeout, Definition 3.2 on the own row) -> the law's
   row (:class:`~fleetctl.agent.rowlaw.RowLaw`) -> ‖u_i‖ ≤ û_i -> shaping -> setpoint ->
   broadcast of the own state (at ``network.rate_hz``, default the loop rate).
6. end: the mission duration, a stop broadcast (COMMAND_LONG MAV_CMD_NAV_LAND; ended_by
   ``goal`` when it says the mission's goal was reached, ``stop`` otherwise), a signal, the
   own vehicle's telemetry lost, or the swarm radio silent for ``swarm_timeout_s`` (then
   ``on_swarm_lost``: ``hold-land`` holds ``swarm_hold_s`` and lands, ``land`` lands at once:
   the agent never flies the law blind); then :func:`~fleetctl.runtime.landing.end_flight`.

The mission's ``goal:`` is the fleet's (spreads over every agent): the agent evaluates the same
goal functions (:class:`~fleetctl.goal.GoalTracker`) on what it knows, its own state and the
states it hears (offsets and the leader's velocity from the mission), and reports when that
local view met it (agent.json ``goal_local``), but never ends on it: a subset can meet the
tolerances while the fleet does not. The fleet goal is decided by the ground monitor, which
hears every agent (:mod:`~fleetctl.agent.monitor`), and reaches the agents as a stop broadcast
marked "goal". Agents started without a monitor end on the duration.

Outputs in ``--out``: flight.tlog (autopilot and radio traffic), record.jsonl (the run's record
format, one agent), agent.json (:func:`agent_summary`).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np

from fleetctl.agent.neighbours import NeighbourTable, RowHysteresis
from fleetctl.agent.rowlaw import RowLaw, refuse_reason
from fleetctl.agent.swarm import Heard, SwarmLink
from fleetctl.errors import FleetctlError, MissionError, SafetyAbort, UsageError
from fleetctl.goal import GoalTracker
from fleetctl.jsonutil import json_safe
from fleetctl.link import frames
from fleetctl.runtime import preflight
from fleetctl.runtime.context import Abort, EventLog, FleetStatus, Interrupt, Interrupted, agent_kinds, check_mock, wait
from fleetctl.runtime.formup import formup
from fleetctl.runtime.landing import end_after, end_flight, join_messages
from fleetctl.runtime.live import LiveView
from fleetctl.runtime.options import RunOptions
from fleetctl.runtime.safety import REASON_WINDOW_S, out_of_offboard, out_of_offboard_text
from fleetctl.runtime.session import Session
from fleetctl.runtime.shaping import ShapingParams, make_shaper
from fleetctl.runtime.states import make_state_filter
from fleetctl.runtime.takeoff import takeoff
from fleetctl.state import FleetState

EXIT_CODES = {"success": 0, "aborted": 3, "interrupted": 130}
FORMED_UP_TOL_M = 0.5   # as run's LoopParams.formed_up_tol_m
LATE_SETPOINT_S = 0.5
READY_FILE = "ready"    # written into --out when formed up and waiting for the start broadcast


@dataclass
class AgentOptions:
    """Options of :func:`run_agent` (the CLI flags of ``fleetctl agent``).

    Attributes:
        vehicle: the mission agent this process flies (1-based). connect: its autopilot's URL.
        swarm: its radio's ``udp://HOST:PORT``. start_at: the agreed start of the mission
            (t = 0) [s since the epoch], or None: wait (holding, up to ``start_wait_s``) for a
            start broadcast on the radio (``run --decentralized`` sends it once every agent is
            formed up). out: output directory. origin: (lat, lon, alt) of the
            mission frame (the same for every agent). force: fly when the theorem checks fail.
        duration: override of the mission duration [s]. wait_s: how long to wait for the vehicle.
        swarm_timeout_s: the radio is lost when nothing came from it for this long [s] (None:
            max(2 s, 3 neighbour timeouts)). on_swarm_lost: ``hold-land`` | ``land``.
        swarm_hold_s: how long ``hold-land`` holds before landing [s]. live: the run's view.
        formup: ``auto`` | ``skip``. network: overrides of the mission's ``network:`` (dict).
    """

    vehicle: int
    connect: str
    swarm: str
    start_at: float | None
    out: str | None = None
    origin: tuple | None = None
    force: bool = False
    duration: float | None = None
    wait_s: float = 20.0
    swarm_timeout_s: float | None = None
    on_swarm_lost: str = "hold-land"
    swarm_hold_s: float = 3.0
    live: str = "plain"
    formup: str = "auto"
    signing_key: str | None = None
    network: dict = field(default_factory=dict)
    start_wait_s: float = 120.0


@dataclass
class AgentResult:
    exit: str
    exit_code: int
    summary: dict
    out_dir: object
    message: str = ""


class _OneVehicle:
    """The mission as the one-vehicle phases see it: one agent, everything else the mission's."""

    def __init__(self, mission):
        self._m = mission
        self.model = mission.model
        self.source = mission.source
        self.n_agents = 1

    def __getattr__(self, name):
        return getattr(self._m, name)


def network_of(mission, overrides: dict | None = None) -> dict:
    """The radio model in force: the mission's ``network:`` (defaults when absent) with
    ``overrides`` on top; keys range, latency_ms, jitter_ms, loss, rate_hz, bandwidth_bps,
    neighbour_timeout_s (rate_hz None -> the loop rate)."""
    net = mission.model.network
    d = {"range": None, "latency_ms": 0.0, "jitter_ms": 0.0, "loss": 0.0, "rate_hz": None,
         "bandwidth_bps": None, "neighbour_timeout_s": 0.5}
    if net is not None:
        d.update(net.model_dump())
    d.update({k: v for k, v in (overrides or {}).items() if v is not None})
    from pydantic import ValidationError

    from fleetctl.mission.schema import Network

    try:
        Network(**d)
    except ValidationError as e:
        err = e.errors()[0]
        where = ".".join(str(x) for x in err.get("loc", ())) or "network"
        raise UsageError(f"radio model: {where}: {err.get('msg')}") from None
    if d["rate_hz"] is None:
        d["rate_hz"] = float(mission.model.flight.rate_hz)
    return d


def check_agent_mission(mission, vehicle: int) -> None:
    """One-line refusals before anything opens: the vehicle number, global-knowledge laws."""
    n = mission.n_agents
    if not 1 <= int(vehicle) <= n:
        raise MissionError(f"--vehicle {vehicle}: the mission has agents 1..{n}", file=str(mission.source),
                           field="agents.count")
    why = refuse_reason(mission)
    if why:
        raise MissionError(f"fleetctl agent refuses it: {why}", file=str(mission.source), field="law")


def start_state(mission):
    """The fleet's start (target_p (N, dim), target_v (N, dim), formup): what ``run``'s
    preflight draws with the mission's seed, so every agent agrees without talking."""
    from fleetctl.mission.sampling import initial_state

    N, dim = mission.n_agents, int(mission.model.dim)
    st, _ = initial_state(mission, np.random.default_rng(mission.model.seed))
    return np.asarray(st.p, float), np.asarray(st.v, float), N, dim


class AgentLoop:
    """The agent's outer loop (see the module docstring, step 5)."""

    def __init__(self, ctx, mission, me: int, law: RowLaw, swarm: SwarmLink, table: NeighbourTable,
                 hyst: RowHysteresis, start_at: float, duration: float, net: dict, opts: AgentOptions,
                 final_z, target_p, target_v):
        self.ctx, self.mission, self.me, self.law = ctx, mission, me, law
        self.swarm, self.table, self.hyst = swarm, table, hyst
        self.start_at, self.duration, self.net, self.opts = start_at, duration, net, opts
        self.dim = int(mission.model.dim)
        fl = mission.model.flight
        self.rate = float(fl.rate_hz)
        self.bcast_period = 1.0 / float(net["rate_hz"])
        self.shaping = ShapingParams.from_flight(fl)
        self.filter = make_state_filter(fl.state_filter, 1, fl.estimate_error)
        self.final_z = np.asarray(final_z, float)
        self.target_p, self.target_v = target_p, target_v
        self.swarm_timeout = (opts.swarm_timeout_s if opts.swarm_timeout_s is not None
                              else max(2.0, 3.0 * float(net["neighbour_timeout_s"])))
        self.lost_timeout = float(fl.lost_timeout_s)
        self.a_prev = np.zeros(self.dim)
        self.last_bcast = -np.inf
        self.exit = self.ended_by = None
        self.message = ""
        self.ticks = 0
        self.late = 0
        self.latency: list = []
        self.clamped_steps = 0
        self.max_ratio = 0.0
        self.min_nb_dist = np.inf
        self.edges_lost = 0   # neighbours that left by the proximity rule (‖p_ij‖ >= r_i)
        self.edges_added = 0
        self.gone: list = []  # neighbours dropped by the timeout
        self.t_last = 0.0
        goal = mission.model.goal
        self.goal_local = None if goal is None else GoalTracker(goal)   # on own + heard states
        self.goal_local_heard = None   # the agents (1-based) that view held when it met the goal
        self.offsets = None if mission.model.offsets is None else np.asarray(mission.model.offsets, float)
        self.cpu0 = self.wall0 = None   # process CPU and wall time at the loop's start

    # -- broadcasting (also while waiting for the start)
    def broadcast(self, p3, v3, force: bool = False) -> None:
        now = time.time()
        if force or now - self.last_bcast >= self.bcast_period * 0.98:
            self.last_bcast = now
            self.swarm.broadcast(now, p3, v3, frames.lift(self.a_prev, self.dim, 0.0))

    def heard(self) -> dict:
        """Poll the radio, take newer states, drop the timed-out (events); {j: Heard in dim}."""
        d = self.dim
        self.table.update([Heard(h.agent, h.sysid, h.stamp, h.p[:d].copy(), h.v[:d].copy(),
                                 None if h.a is None else h.a[:d].copy()) for h in self.swarm.poll()])
        for j in self.table.expire(time.time()):
            self.gone.append(j + 1)
            self.ctx.log.event("neighbour gone", vehicle=j + 1,
                               detail=f"agent {j + 1} not heard for {self.table.timeout_s:g} s")
        return self.table.current()

    def swarm_silent(self) -> bool:
        """Nothing from the radio (its RADIO_STATUS once heard, else any datagram) for
        ``swarm_timeout`` [s] of the swarm link's clock (monotonic: elapsed time, not the wall)."""
        last = self.swarm.radio_t if self.swarm.radio_t is not None else self.swarm.rx_t
        ref = last if last is not None else self.opened_t
        return self.swarm.clock() - ref > self.swarm_timeout

    def local_goal(self, t: float, p, v, heard: dict, leader) -> None:
        """The mission's goal on what this agent knows at mission time ``t`` [s]: its own
        p, v (dim,) [m, m/s] and the heard states ``heard`` {j: Heard}; an event once met
        (reported only: the fleet's goal is the monitor's to decide)."""
        g = self.goal_local
        if g is None or g.reached_t is not None:
            return
        js = [self.me] + sorted(heard)
        P = np.array([p] + [heard[j].p for j in js[1:]], float)
        V = np.array([v] + [heard[j].v for j in js[1:]], float)
        if g.update(t, P, V, offsets=None if self.offsets is None else self.offsets[js],
                    leader_v=None if leader is None else leader.v):
            self.goal_local_heard = [j + 1 for j in js[1:]]
            self.ctx.log.event("goal met on the local view",
                               detail={"values": {k: round(x, 4) for k, x in g.values.items()},
                                       "heard": self.goal_local_heard})

    # -- the loop
    def run(self) -> None:
        import os

        prof_dir = os.environ.get("FLEETCTL_PROFILE_AGENT")  # a directory: agent-K.prof per agent
        try:
            if prof_dir:
                import cProfile

                prof = cProfile.Profile()
                try:
                    prof.runcall(self._run)
                finally:
                    prof.dump_stats(os.path.join(prof_dir, f"agent-{self.me + 1}.prof"))
            else:
                self._run()
        finally:
            if self.cpu0 is not None:
                self.cpu1, self.wall1 = time.process_time(), time.monotonic()

    def _run(self) -> None:
        ctx, log, clock, link = self.ctx, self.ctx.log, self.ctx.clock, self.ctx.link
        log.phase = "flying"
        # events from here on carry mission time (t = 0 at the agreed start), as run's after its
        # outer loop starts; the run clock is the wall clock here
        log.t0 = clock.now() - (time.time() - self.start_at)
        period = 1.0 / self.rate
        raw = ctx.states.read(clock.now())
        snap = self.filter.estimate(raw, clock.now())
        p = frames.flatten(snap.p3[0], self.dim)
        v = frames.flatten(snap.v3[0], self.dim)
        heard = self.heard()
        me = self.me
        # initial neighbour set: the mission positions' when formed up there (as run), else heard
        err = float(np.linalg.norm(p - self.target_p[me]))
        if err < FORMED_UP_TOL_M and self.mission.model.agents.initial.position is not None:
            init = {j: self.target_p[j] for j in heard}
            p0 = self.target_p[me]
        else:
            init = {j: h.p for j, h in heard.items()}
            p0 = p
        members = self.hyst.start(p0, init)
        log.event("agent loop started", detail={"neighbours": sorted(j + 1 for j in members),
                                               "heard": sorted(j + 1 for j in heard),
                                               "t": round(time.time() - self.start_at, 3)})
        v_start = self.target_v[me:me + 1].copy() if self.shaping.mode == "velocity" else v[None].copy()
        shaper = make_shaper(self.shaping, self.dim, self.final_z, v_start)
        t_next = clock.now()
        last_send = clock.now()
        last_t = time.time() - self.start_at
        idx = np.array([0])
        self.cpu0, self.wall0 = time.process_time(), time.monotonic()
        while True:
            wait_s = t_next - clock.now()
            if wait_s > 0:
                link.pump(clock.wall_timeout(wait_s))
            check_mock(ctx.mock)
            w0 = time.perf_counter()
            link.drain()
            # the radio is read before anything is judged on it: after a stall of this process
            # (a loaded machine) its socket holds what arrived meanwhile, and the last datagram's
            # time from before the stall would read as a silent radio (a CI run: all 7 agents
            # stopped for a moment at once, all aborted "swarm radio silent")
            heard = self.heard()
            now = clock.now()
            t = time.time() - self.start_at
            self.t_last = t
            if ctx.interrupt.count:
                self.exit, self.message = "interrupted", f"interrupted by {ctx.interrupt.signame}"
                return
            if t >= self.duration:
                self.exit, self.ended_by = "success", "duration"
                return
            if self.swarm.stop_t is not None:
                self.exit, self.ended_by = "success", "goal" if self.swarm.stop_goal else "stop"
                log.event("stop broadcast received", detail="the fleet's goal was reached" if self.swarm.stop_goal else None)
                return
            t_next = max(t_next + period, now + 0.2 * period)
            dt = min(max(t - last_t, 1e-3), 3.0 * period)
            last_t = t
            raw = ctx.states.read(now)
            if now - float(raw.rx_t[0]) > self.lost_timeout:
                # look again before judging: this process stopped between the drain above and
                # here (a loaded machine) reads as a silent vehicle, and its socket holds what
                # arrived meanwhile (a CI run: agent 5, SIGSTOPped 2.5 s, "own vehicle silent
                # for 2.5 s" though its vehicle never was)
                link.drain()
                now = clock.now()
                raw = ctx.states.read(now)
            if now - float(raw.rx_t[0]) > self.lost_timeout:
                self.exit, self.message = "aborted", f"own vehicle silent for {now - float(raw.rx_t[0]):.1f} s"
                log.event("vehicle lost", vehicle=ctx.sysids[0], detail=self.message)
                return
            tel = ctx.tel(0)
            if out_of_offboard(tel):  # a PX4 failsafe, a pilot, a ground station: not ours now
                self.exit, self.message = "aborted", f"own vehicle {out_of_offboard_text(tel, ctx.why(ctx.keys[0], since=now - REASON_WINDOW_S))}"
                log.event("vehicle left offboard", vehicle=ctx.sysids[0], detail=self.message)
                return
            if self.swarm_silent():
                self.exit = "aborted"
                self.ended_by = "swarm_lost"
                self.message = (f"swarm radio silent for more than {self.swarm_timeout:g} s: "
                                f"{self.opts.on_swarm_lost}")
                log.event("swarm link lost", detail=self.message)
                return
            snap = self.filter.estimate(raw, now)
            p = frames.flatten(snap.p3[0], self.dim)
            v = frames.flatten(snap.v3[0], self.dim)
            members, joined, left = self.hyst.update(p, {j: h.p for j, h in heard.items()})
            for j in sorted(joined):
                self.edges_added += 1
                log.event("neighbour joined", vehicle=j + 1, show=False)
            for j in sorted(left):
                if j in heard:  # left by the proximity rule (a timed-out one is "gone")
                    self.edges_lost += 1
                log.event("neighbour left", vehicle=j + 1,
                          detail="not heard" if j not in heard else "beyond the sensing radius", show=False)
            u, u_law, clamped, leader = self.law.inputs(t, p, v, self.a_prev, heard, members)
            if self.law.bound is not None:
                self.max_ratio = max(self.max_ratio, float(np.linalg.norm(u_law) / self.law.bound[0]))
            self.clamped_steps += int(clamped)
            acc = u / self.law.mass
            sp = shaper.shape(idx, acc[None], v[None], snap.p3, snap.v3, dt, v3_telemetry=snap.v3_raw)
            ctx.sink.send(idx, vel3=sp.vel3, acc3=sp.acc3)
            self.a_prev = acc
            sent = clock.now()
            self.filter.commanded(idx, frames.lift(acc[None], self.dim, 0.0) if sp.expected is None else sp.expected,
                                  sent)
            if sent - last_send > LATE_SETPOINT_S:
                self.late += 1
            last_send = sent
            self.broadcast(snap.p3[0], snap.v3[0])
            self.latency.append(time.perf_counter() - w0)
            self.ticks += 1
            for j in members:
                self.min_nb_dist = min(self.min_nb_dist, float(np.linalg.norm(p - heard[j].p)))
            self.local_goal(t, p, v, heard, leader)
            if ctx.rec is not None:
                ctx.rec.tick(t=round(t, 4), p=[p.tolist()], v=[v.tolist()], u=[u.tolist()],
                             setpoint=sp.recorded.tolist() if hasattr(sp.recorded, "tolist") else sp.recorded,
                             alive=[True], telemetry_age_s=[round(now - float(raw.pos_t[0]), 4)],
                             neighbours=sorted(j + 1 for j in members))
                ctx.rec.maybe_flush() if hasattr(ctx.rec, "maybe_flush") else None


def agent_summary(opts: AgentOptions, loop: AgentLoop | None, *, exit: str, message: str, theorem, wall_s: float,
                  sysid, net: dict, swarm: SwarmLink | None, events: list) -> dict:
    """agent.json: how this agent's flight went (its own row; the fleet's figures are the
    ground monitor's)."""
    lat = np.asarray(loop.latency if loop else [], float) * 1000.0
    cpu = None
    if loop is not None and loop.cpu0 is not None and getattr(loop, "cpu1", None) is not None:
        w, c = loop.wall1 - loop.wall0, loop.cpu1 - loop.cpu0
        cpu = {"cpu_s": round(c, 3), "wall_s": round(w, 3), "fraction": round(c / w, 4) if w > 0 else None}
    return {
        "agent": opts.vehicle, "sysid": sysid, "exit": exit, "message": message,
        "ended_by": None if loop is None else loop.ended_by,
        "start_at": opts.start_at, "mission_time_end": None if loop is None else round(loop.t_last, 3),
        "ticks": 0 if loop is None else loop.ticks,
        "late_setpoints": 0 if loop is None else loop.late,
        "tick_latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else None,
        "rate_hz_flown": None if loop is None or not loop.ticks or not loop.t_last else round(loop.ticks / max(loop.t_last, 1e-9), 3),
        "cpu_loop": cpu,
        "max_input_ratio": None if loop is None else loop.max_ratio,
        "clamp_engaged_steps": 0 if loop is None else loop.clamped_steps,
        "min_neighbour_distance": None if loop is None or not np.isfinite(loop.min_nb_dist) else loop.min_nb_dist,
        "neighbours_added": 0 if loop is None else loop.edges_added,
        "neighbours_lost": 0 if loop is None else loop.edges_lost,
        "neighbours_gone": [] if loop is None else loop.gone,
        "neighbours_final": [] if loop is None or loop.hyst.members is None else sorted(j + 1 for j in loop.hyst.members),
        "heard_agents": [] if loop is None else sorted(j + 1 for j in loop.table.heard_ever),
        "goal_local": None if loop is None or loop.goal_local is None else {
            "reached_t": loop.goal_local.reached_t, "heard": loop.goal_local_heard,
            "values": {k: round(x, 4) for k, x in loop.goal_local.values.items()}},
        "swarm": None if swarm is None else {"url": swarm.url, "tx": swarm.tx, "rx_states": swarm.rx},
        "network": net, "theorem_all_hold": None if theorem is None else theorem.get("all_hold"),
        "wall_s": round(wall_s, 3), "events": events[-200:],
    }


def run_agent(mission, opts: AgentOptions) -> AgentResult:
    """Fly agent ``opts.vehicle`` of ``mission`` (see the module docstring). SIGINT/SIGTERM are
    the flight's (:class:`Interrupt`) until agent.json is written and the session closed, and
    are given back as they were found whatever happens."""
    with Interrupt() as interrupt:
        return _run_agent(mission, opts, interrupt)


def _run_agent(mission, opts: AgentOptions, interrupt: Interrupt) -> AgentResult:
    check_agent_mission(mission, opts.vehicle)
    if opts.origin is None:
        raise UsageError("--origin LAT,LON,ALT is needed: the mission frame every agent shares")
    if opts.on_swarm_lost not in ("hold-land", "land"):
        raise FleetctlError(f"--on-swarm-lost must be hold-land or land, got {opts.on_swarm_lost}")
    me = int(opts.vehicle) - 1
    net = network_of(mission, opts.network)
    wall0 = time.monotonic()
    view = LiveView(opts.live)
    log = EventLog(view)
    session, status = Session(), FleetStatus()
    one = _OneVehicle(mission)
    is_rover = agent_kinds(mission)[me:me + 1]
    ropts = RunOptions(connect=[opts.connect], out=opts.out, clock="wall", force=opts.force,
                       duration=opts.duration, wait_s=opts.wait_s, origin=opts.origin, live=opts.live,
                       formup=opts.formup, signing_key=opts.signing_key, figures=False)
    ctx = loop = swarm = None
    theorem = None
    exit, message = None, ""
    err = None
    duration = float(opts.duration if opts.duration is not None else mission.model.duration)
    view.start()

    def in_the_air() -> bool:
        return ctx is not None and bool(ctx.keys) and (status.arm_sent or ctx.link.vehicles[ctx.keys[0]].armed)

    try:
        ctx = session.open(one, ropts, log, interrupt, is_rover)
        ctx = ctx.with_vehicles(preflight.discover(ctx))
        ctx = ctx.with_origins(*preflight.locate(ctx))
        target_p, target_v, N, dim = start_state(mission)
        fl = mission.model.flight
        do_formup = mission.model.agents.initial.position is not None and opts.formup != "skip"
        if not do_formup:
            target_p[me] = frames.flatten(ctx.states.read().p3[0], dim)
        alt = frames.layer_altitudes(N, fl.altitude, fl.altitude_stagger)
        alt[agent_kinds(mission)] = 0.0
        start = FleetState(0.0, target_p.copy(), np.zeros((N, dim)))
        from fleetctl.theory import check_mission

        theorem = check_mission(mission, start).to_dict()
        sysid = ctx.sysids[0]
        ctx.rec.header(mission=mission.to_dict(), mission_path=str(mission.source),
                       vehicles=[{"index": me, "link": opts.connect, "sysid": sysid,
                                  "origin_enu": ctx.origin_enu[0].round(4).tolist()}],
                       setpoint_mode=fl.setpoint_mode, rate_hz=float(fl.rate_hz),
                       reference=[ctx.ref.lat, ctx.ref.lon, ctx.ref.alt], clock="wall",
                       agent=opts.vehicle, swarm=opts.swarm, start_at=opts.start_at, network=net)
        if not theorem.get("all_hold", True):
            failed = [c.get("name", "?") for c in theorem.get("conditions", []) if c.get("holds") is False]
            if not opts.force:
                raise SafetyAbort("theorem conditions do not hold for the initial state: "
                                  f"{', '.join(failed) or 'see fleetctl check'} (use --force to fly anyway)")
            log.event("theorem conditions fail, flying anyway (--force)", detail=failed)
        law = RowLaw(mission, me)
        law.ctrl.warm_up(start)
        law.inputs(0.0, target_p[me], np.zeros(dim), np.zeros(dim), {}, set())
        swarm = SwarmLink(opts.swarm, agent=opts.vehicle, sysid=sysid, ref=ctx.ref, tlog=session.tlog,
                          send_acc=bool(law.ctrl.needs_accelerations)).open()
        table = NeighbourTable(N, me, float(net["neighbour_timeout_s"]))
        hyst = RowHysteresis(me, law.radius, law.ctrl.epsilon, law.fixed_in_neighbours)
        log.event("vehicle ready", vehicle=sysid, detail={"agent": opts.vehicle, "swarm": opts.swarm})
        if interrupt.count:
            raise Interrupted()
        # a mover's layer: the one its agent number gives it above the whole fleet's altitudes
        # (every agent plans alone, so the layers are distinct without talking)
        gap = float(fl.layer_gap) + float(fl.min_separation)
        fleet_top = float(alt.max()) if dim < 3 else float(target_p[:, 2].max())
        own_top = float(alt[me]) if dim < 3 else float(target_p[me, 2])
        air = takeoff(ctx, target_p[me:me + 1], alt[me:me + 1], do_formup, status,
                      layer_offset=fleet_top - own_top + gap * me)
        loop = AgentLoop(ctx, mission, me, law, swarm, table, hyst, opts.start_at, duration, net, opts,
                         air.plan.final_z, target_p, target_v)
        loop.opened_t = swarm.clock()
        # the hold streams our setpoints while we form up and wait; we broadcast meanwhile
        hold = air.hold
        inner = hold.__call__

        def hold_and_broadcast():
            inner()
            snap = ctx.states.read()
            loop.broadcast(snap.p3[0], snap.v3[0])
            loop.heard()  # keep the radio's socket drained (and the neighbour table fresh)

        ctx.link.streamer = hold_and_broadcast
        formup(ctx, hold, target_p[me:me + 1], air.plan.final_z, air.plan.movers, settle_at_target=do_formup)
        ctx.link.streamer = hold_and_broadcast
        log.phase = "waiting"
        if opts.start_at is None:
            log.event("formed up, waiting for the start broadcast", vehicle=sysid)
            if session.out is not None:  # what the launcher waits for (READY_FILE)
                (session.out / READY_FILE).write_text(f"{time.time():.6f}\n")
            if not wait(ctx, lambda: loop.heard() is not None and swarm.start_at is not None, opts.start_wait_s):
                if interrupt.count:
                    raise Interrupted()
                raise Abort(f"no start broadcast within {opts.start_wait_s:g} s")
            opts.start_at = loop.start_at = swarm.start_at
            log.event("start time received", detail={"start_at": swarm.start_at, "in_s": round(swarm.start_at - time.time(), 3)})
        if time.time() > opts.start_at:
            log.event("late for the start", detail=f"{time.time() - opts.start_at:.1f} s after it: joining now")

        def started():
            loop.heard()
            return time.time() >= opts.start_at or swarm.stop_t is not None

        wait(ctx, started, max(0.0, opts.start_at - time.time()) + 1.0)
        if interrupt.count:
            raise Interrupted()
        if loop.swarm_silent():
            raise Abort(f"swarm radio silent for more than {loop.swarm_timeout:g} s before the start: not flying blind")
        heard = loop.table.current()
        st = start.p.copy()
        st[me] = frames.flatten(ctx.states.read().p3[0], dim)
        for j, h in heard.items():
            st[j] = h.p
        rep = preflight.check_theorems(_CheckCtx(mission, log), FleetState(0.0, st, np.zeros((N, dim))))
        log.event("theorem check on the heard state", detail={"all_hold": None if rep is None else rep.get("all_hold"),
                                                             "heard": sorted(j + 1 for j in heard)}, show=False)
        ctx.link.pump(0)  # the hold's setpoint after the check, right before the loop's first
        ctx.link.streamer = None
        loop.run()
        exit, message = loop.exit, loop.message
        if loop.ended_by == "swarm_lost" and opts.on_swarm_lost == "hold-land":
            message += "; " + (end_flight(ctx, status, hold_s=opts.swarm_hold_s) or "landed")
        else:
            message = join_messages(message, end_flight(ctx, status))
    except BaseException as e:  # a signal, an abort, a failure or a bug: land what flies, then report
        exit, message, err = end_after(e, lambda: end_flight(ctx, status), in_the_air, interrupt.signame, log)
    finally:
        view.stop()
        summ = agent_summary(opts, loop, exit=exit or "aborted", message=message, theorem=theorem,
                             wall_s=time.monotonic() - wall0, sysid=None if ctx is None or not ctx.keys else ctx.sysids[0],
                             net=net, swarm=swarm, events=log.events)
        if session.out is not None:
            (session.out / "agent.json").write_text(json.dumps(json_safe(summ), indent=2, allow_nan=False))
        if swarm is not None:
            swarm.close()
        session.close(round(loop.t_last if loop else 0.0, 4), exit or "aborted")
    if err is not None:
        raise err
    return AgentResult(exit, EXIT_CODES[exit], summ, session.out, message)


class _CheckCtx:
    """What :func:`~fleetctl.runtime.preflight.check_theorems` needs: the whole mission, the log."""

    def __init__(self, mission, log):
        self.mission, self.log = mission, log


