"""The outer loop of ``fleetctl run``: one tick at ``flight.rate_hz`` on the run clock.

A tick: drain telemetry -> fleet state in the mission frame (:mod:`~fleetctl.runtime.states`,
through the state filter) -> watchdog (a lost vehicle leaves the graph, or ``on_lost`` acts)
-> the law (:class:`~fleetctl.runtime.law.ActiveLaw`: ``ctrl.update_topology`` (hysteresis,
Definition 3.2), ``ctrl.inputs`` with the neighbours' accelerations of the previous tick, the
last guard ‖u_i‖ ≤ û_i) -> setpoint shaping (:mod:`~fleetctl.runtime.shaping`) -> setpoints to every
vehicle -> monitors (:mod:`~fleetctl.runtime.monitors`) and statistics
(:mod:`~fleetctl.runtime.stats`) -> the observers' ``on_tick`` (record line;
:mod:`~fleetctl.runtime.observers`) -> decisions: the mission's goal, safety policy -> the
observers' ``on_idle`` (flush, live view). Tick latency is measured to the last setpoint sent,
so nothing after it delays the vehicles.

The loop ends by itself (duration, goal), by a policy (``on_lost``, ``on_breach``) or on a
signal, and returns a :class:`LoopOutcome`. Its inputs name what it flies: the context's
vehicles and state source, the start of :class:`~fleetctl.runtime.preflight.Preflight`, the
altitudes held by 2-D missions, and the parameters (:class:`LoopParams`,
:class:`~fleetctl.runtime.shaping.ShapingParams`, the state filter, the observers), so another
filter, shaper or observer is a constructor argument.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass

import numpy as np

from fleetctl.errors import MissionError
from fleetctl.goal import GoalTracker
from fleetctl.laws.obstacles import parse_obstacles
from fleetctl.link import frames
from fleetctl.runtime.context import FleetStatus, FlightContext, check_mock
from fleetctl.runtime.law import ActiveLaw, flight_controller, min_sigma
from fleetctl.runtime.monitors import MonitorParams, SeparationWatch, breach_decision, true_min_separation
from fleetctl.runtime.observers import Tick, default_observers
from fleetctl.runtime.preflight import Preflight, check_theorems
from fleetctl.runtime.safety import (REASON_WINDOW_S, Watchdog, geofence_outside, out_of_offboard, out_of_offboard_text,
                                     subset_mission)
from fleetctl.runtime.shaping import ShapingParams, make_shaper
from fleetctl.runtime.states import make_state_filter
from fleetctl.runtime.stats import FleetStats, PhaseTimes, TickTimes
from fleetctl.state import FleetState


@dataclass(frozen=True)
class LoopParams:
    """Attributes:
        rate_hz: tick rate [Hz]; duration_s: mission duration [s].
        late_setpoint_s: a longer gap between setpoints counts as late (half of PX4's default
            COM_OF_LOSS_T) [s].
        min_dt_s, max_dt_periods: bounds of the Δt the shaping integrates (s; periods).
        min_wait_periods: a late tick schedules the next at least this many periods later.
        formed_up_tol_m: when the fleet is within this of the mission's positions, the initial
            neighbour sets are the mission positions' (so that centimetre errors cannot flip
            pairs that sit exactly at the sensing radius) [m].
        gc_freeze: move everything allocated before the loop out of the garbage collector's
            view (``gc.freeze``), so collections during the loop only scan young objects.
        drain_budget_periods: the tick's drain (telemetry that arrived since the wait ended)
            takes at most this many periods (1 ms at 20 Hz); what a burst leaves is read by the
            wait right after the tick, and the tick flies on each vehicle's newest sample read
            so far, brought to ``now`` by the state filter (its age is recorded).
    """

    rate_hz: float
    duration_s: float
    late_setpoint_s: float = 0.5
    min_dt_s: float = 1e-3
    max_dt_periods: float = 3.0
    min_wait_periods: float = 0.2
    formed_up_tol_m: float = 0.5
    gc_freeze: bool = True
    drain_budget_periods: float = 0.02

    @classmethod
    def from_context(cls, ctx: FlightContext) -> "LoopParams":
        return cls(rate_hz=ctx.rate_hz, duration_s=ctx.duration)


@dataclass(frozen=True, eq=False)
class LoopOutcome:
    """What the outer loop flew (arrays in agent order, N agents, T ticks).

    Attributes:
        exit: ``success | interrupted | aborted``, None if the loop did not finish (an error).
        ended_by: ``duration | goal`` when it ended by itself; policy: the policy that ended
            it (``hold-all | land-all``) or None; message: why, "" on success.
        stats, times, phases: :mod:`~fleetctl.runtime.stats` accumulators.
        hist_t: (T,) mission times [s]; hist_p: (T, N, dim) flown positions [m] (the state
            filter's, what the law used); hist_p_true: (T, N, dim) a simulator's ground truth
            [m] (NaN where a vehicle sends none) or None when no vehicle does.
        last_v: (N, dim) the last velocities the law used [m/s] (NaN before the first tick).
        ctrl: the law in force at the end (reduced after losses); full_ctrl: the fleet's;
        monitor: the theorem monitor in force at the end.
        goal: the goal tracker or None; watchdog: its per-vehicle ages; alive: (N,) bool;
        lost: names of the lost vehicles.
        ideal_p0: (N, dim) start of the ideal comparison (the mission's positions when the
            initial graph came from them) or None; v_start: (N, dim) its start velocities.
    """

    exit: str | None
    ended_by: str | None
    policy: str | None
    message: str
    stats: FleetStats
    times: TickTimes
    phases: PhaseTimes
    hist_t: np.ndarray
    hist_p: np.ndarray
    hist_p_true: np.ndarray | None
    last_v: np.ndarray
    ctrl: object
    full_ctrl: object
    monitor: object
    goal: GoalTracker | None
    watchdog: Watchdog
    alive: np.ndarray
    lost: list
    ideal_p0: np.ndarray | None
    v_start: np.ndarray | None


#: after a stall of fleetctl, the wall seconds it listens before judging any vehicle silent
STALL_REFRESH_S = 0.2


def collect_garbage_before_arming() -> None:
    """The full garbage collection before the loop's ``gc.freeze`` (0.05-0.1 s on an idle
    machine, more under load), run before arming, where no setpoint stream waits on it."""
    gc.collect()


class OuterLoop:
    """The outer loop of one flight (see the module docstring); :meth:`run` once.

    Args:
        ctx: the flight context (vehicles, state source, setpoint sink, clock).
        pre: preflight's result (start state); ctrl: the fleet's controller (warmed up).
        final_z: (N,) altitudes 2-D missions hold [m] (take-off's plan).
        status: written: ``alive``.
        observers, params, shaping, state_filter, monitor_params: defaults are
            ``fleetctl run``'s (record + live view, the mission's rate and duration, its
            setpoint mode and drag, its ``flight.state_filter``, 5 % energy tolerance).
    """

    def __init__(self, ctx: FlightContext, pre: Preflight, ctrl, final_z: np.ndarray, status: FleetStatus, *,
                 observers=None, params: LoopParams | None = None, shaping: ShapingParams | None = None,
                 state_filter=None, monitor_params: MonitorParams = MonitorParams()):
        N = ctx.n
        self.ctx = ctx
        self.pre = pre
        self.full_ctrl = ctrl
        self.final_z = final_z
        self.params = params or LoopParams.from_context(ctx)
        self.shaping = shaping or ShapingParams.from_flight(ctx.flight)
        self.filter = state_filter or make_state_filter(ctx.flight.state_filter, N, ctx.flight.estimate_error)
        self.observers = default_observers(ctx) if observers is None else list(observers)
        self.monitor_params = monitor_params
        self.sysids = ctx.sysids
        self.stats = FleetStats.for_mission(ctx.mission)
        self.times = TickTimes()
        self.phases = PhaseTimes()
        self.hist_t: list = []
        self.hist_p: list = []
        self.hist_p_true: list = []
        self.any_truth = False
        self.last_v = np.full((N, ctx.dim), np.nan)
        self.alive = np.ones(N, dtype=bool)
        status.alive = self.alive
        self.watchdog = Watchdog(N, ctx.flight.lost_timeout_s)
        self.lost: list = []
        goal = ctx.mission.model.goal
        self.goal = GoalTracker(goal) if goal is not None else None
        self.law: ActiveLaw | None = None
        mission, fl = ctx.mission, ctx.flight
        self.obstacles = parse_obstacles(mission.model.obstacles)
        self.offsets = None if mission.model.offsets is None else np.asarray(mission.model.offsets, float)
        u = float(fl.position_uncertainty)
        self.separation = SeparationWatch(fl.min_separation, margin=2.0 * u)
        self.fence_margin = np.sqrt(2.0) * u  # 2u/√2: one vehicle's share of the pair's 2u
        self.a_prev = np.zeros((N, ctx.dim))  # (N, dim) last accelerations sent [m/s²] (the neighbours' a_j)
        self.last_send = None                 # run-clock time of the last setpoints
        self.stall_s = None                   # this tick: wall seconds fleetctl stalled before it, or None
        self.ideal_p0 = None
        self.v_start = None
        self.exit = self.ended_by = self.policy = None
        self.message = ""

    # ------------------------------------------------------------------ start
    def _start(self):
        """The law on the measured state at t = 0; returns the setpoint shaper."""
        ctx, pre, log = self.ctx, self.pre, self.ctx.log
        N, dim, mission = ctx.n, ctx.dim, ctx.mission
        ctrl = self.full_ctrl
        now = ctx.clock.now()
        snap = self.filter.estimate(ctx.states.read(now), now)
        p = frames.flatten(snap.p3, dim)
        v = frames.flatten(snap.v3, dim)
        state = FleetState(0.0, p, v, np.zeros((N, dim)))
        measured = check_theorems(ctx, state)
        ctx.link.pump(0)  # the hold streamer's setpoints between the start's steps (see run)
        if measured is not None:
            log.event("theorem check on the measured state", detail={"all_hold": measured.get("all_hold")}, show=False)
        # initial neighbour sets: those of the mission's positions when the fleet formed up
        # there; the hysteresis then runs on the measured states
        err = float(np.max(np.linalg.norm(p - pre.target_p, axis=1)))
        if mission.model.agents.initial.position is not None and err < self.params.formed_up_tol_m:
            topo = ctrl.init_topology(FleetState(0.0, pre.target_p.copy(), v, state.a))
            self.ideal_p0 = pre.target_p.copy()
            log.event("initial graph from the mission positions",
                      detail={"max_position_error_m": round(err, 4), "p0": pre.target_p.round(6).tolist()}, show=False)
        else:
            topo = ctrl.init_topology(state)
        self.law = ActiveLaw(ctrl, mission, np.arange(N), topo, self.monitor_params)
        # velocity mode starts v_cmd at the mission's initial velocities (the vehicles start
        # from hover; the leash lets them accelerate there within a second)
        self.v_start = pre.target_v.copy() if self.shaping.mode == "velocity" else v.copy()
        return make_shaper(self.shaping, dim, self.final_z, self.v_start)

    def _left_offboard(self) -> np.ndarray:
        """Agents still in the law whose vehicle's heartbeat shows another mode than OFFBOARD, or
        disarmed: a PX4 failsafe (offboard signal lost, geofence, battery), a pilot or a ground
        station took it, and the law no longer commands it. (N_left,) agent indices."""
        out = [i for i in np.flatnonzero(self.alive) if out_of_offboard(self.ctx.tel(i))]
        return np.asarray(out, int)

    def _vehicles_lost(self, lost: np.ndarray, now: float, raw, snap, t: float, *, left_offboard: bool = False):
        """Mark ``lost`` out (lost, or ``left_offboard``: out of OFFBOARD, handled as lost);
        the policy hit ``(policy, reason)``, or None after removing them from the graph (the
        same law on the others)."""
        ctx, fl, log = self.ctx, self.ctx.flight, self.ctx.log
        groups: dict = {}   # what happened -> the vehicles it happened to (one clause each)
        for i in lost:
            self.alive[i] = False
            k = ctx.keys[i]
            self.lost.append(ctx.name(k))
            if left_offboard:
                # after a stall of fleetctl, PX4's words came during it: look back over it too
                back = REASON_WINDOW_S + (self.stall_s or 0.0)
                what = out_of_offboard_text(ctx.tel(i), ctx.why(k, since=now - back))
                log.event("vehicle left offboard", vehicle=self.sysids[i], detail=f"{ctx.name(k)} {what}")
            else:
                what = "lost"
                log.event("vehicle lost", vehicle=self.sysids[i], detail=self.watchdog.reason(i, now, raw.rx_t, raw.hb_t))
            groups.setdefault(what, []).append(ctx.name(k))
        if fl.on_lost != "continue":
            after = "" if self.stall_s is None else f"after fleetctl stalled {self.stall_s:.1f} s, "
            return fl.on_lost, after + "; ".join(f"vehicle(s) {', '.join(names)} {what}" for what, names in groups.items())
        keep = np.nonzero(self.alive)[0]
        try:
            sub = subset_mission(ctx.mission, keep)
            ctrl = flight_controller(sub)
        except (MissionError, ValueError) as e:
            return "hold-all", f"cannot continue without the lost vehicle(s): {e}"
        self.stats.observe_min_pair(self.law.monitor.min_distance)
        dim = ctx.dim
        st = FleetState(t, frames.flatten(snap.p3[keep], dim), frames.flatten(snap.v3[keep], dim), self.a_prev[keep])
        self.law = ActiveLaw(ctrl, sub, keep, ctrl.init_topology(st), self.monitor_params)
        log.event("graph reduced", detail={"remaining": [self.sysids[i] for i in keep]})
        return None

    # ------------------------------------------------------------------ the loop
    def run(self) -> LoopOutcome:
        """Fly until the duration, the goal, a policy or a signal ends the loop."""
        ctx, P = self.ctx, self.params
        log, clock, link, interrupt = ctx.log, ctx.clock, ctx.link, ctx.interrupt
        log.phase = "flying"
        # the hold streamer (take-off's, form-up's) keeps PX4's setpoint stream alive until the
        # first tick sends the law's: the start's steps pump between them, and the full garbage
        # collection the freeze wants ran before arming (collect_garbage_before_arming). A
        # stall here longer than COM_OF_LOSS_T is PX4's offboard-loss failsafe (CI once had a
        # vehicle in Hold at the first tick: the start took over a second on a loaded machine)
        shaper = self._start()
        link.pump(0)
        period = 1.0 / P.rate_hz
        budget = P.drain_budget_periods * period
        if P.gc_freeze:
            # everything allocated so far (modules, mission, controller) leaves the garbage
            # collector's view: collections during the loop then only scan the young objects
            gc.freeze()
        link.streamer = None
        t0 = clock.now()
        log.t0 = t0
        log.event("outer loop started", detail={"clock_t0": t0, "rate_hz": P.rate_hz}, show=False)
        t_next, last_t = t0, 0.0
        self.last_send = clock.now()
        stall_wall = clock.wall_timeout(self.watchdog.timeout)
        w_prev = time.perf_counter()
        going = True
        while going:
            # wait for the tick, receiving meanwhile
            wait = t_next - clock.now()
            if wait > 0:
                link.pump(clock.wall_timeout(wait))
            check_mock(ctx.mock)
            w0 = time.perf_counter()
            link.drain(budget)
            self.stall_s = None
            if w0 - w_prev > stall_wall:
                self.stall_s = w0 - w_prev
                # fleetctl itself stalled past the watchdog's limit (CPU starvation, swap, a
                # stopped process): read all that queued meanwhile before judging any vehicle
                # silent (the budgeted drain leaves most sockets unread); a PX4 offboard-loss
                # failsafe the stall caused then shows in the vehicles' modes
                link.drain()
                # and a fresh sample of every vehicle on the caught-up clock (the vehicle clock
                # stamps what it reads first of the backlog with the stale time)
                link.pump(STALL_REFRESH_S)
                log.event("outer loop stalled", detail=f"{w0 - w_prev:.2f} s (wall) since the last tick: fleetctl "
                          "itself did not run; the telemetry queued meanwhile was read before judging the vehicles")
            w_prev = w0
            w_dr = time.perf_counter() - w0
            self.phases.add("drain", w_dr)
            now = clock.now()
            t = now - t0
            if interrupt.count:
                self.exit, self.message = "interrupted", f"interrupted by {interrupt.signame}"
                break
            if t >= P.duration_s:
                self.exit, self.ended_by = "success", "duration"
                break
            t_next = max(t_next + period, now + P.min_wait_periods * period)
            dt = min(max(t - last_t, P.min_dt_s), P.max_dt_periods * period)
            last_t = t
            going = self._tick(shaper, now, t, dt, w0, w_dr)
        self.stats.observe_min_pair(self.law.monitor.min_distance)
        return self.outcome()

    def _policy(self, hit) -> bool:
        """End the loop by policy ``hit`` = (policy, reason): exit aborted. Returns False."""
        self.exit, self.policy = "aborted", hit[0]
        self.message = f"{hit[1]}: policy {hit[0]}"
        self.ctx.log.event("policy", detail=self.message)
        return False

    def _tick(self, shaper, now: float, t: float, dt: float, w0: float, w_dr: float) -> bool:
        """One tick at mission time ``t`` (run clock ``now``; ``dt`` since the last one;
        ``w0`` its wall start, ``w_dr`` its drain time). False when it ends the loop."""
        ctx, P, stats, ph, alive = self.ctx, self.params, self.stats, self.phases, self.alive
        log, dim, fl, a_prev = ctx.log, ctx.dim, ctx.flight, self.a_prev
        # state, watchdog (any telemetry within lost_timeout, heartbeats within max(10 s, 2x))
        raw = ctx.states.read(now)
        snap = self.filter.estimate(raw, now)
        lost = self.watchdog.update(now, raw.rx_t, raw.hb_t, raw.pos_t)
        if lost.size:
            hit = self._vehicles_lost(lost, now, raw, snap, t)
            if hit is not None:
                return self._policy(hit)
        left = self._left_offboard()
        if left.size:
            hit = self._vehicles_lost(left, now, raw, snap, t, left_offboard=True)
            if hit is not None:
                return self._policy(hit)
        law = self.law
        idx = law.idx
        p = frames.flatten(snap.p3[idx], dim)
        v = frames.flatten(snap.v3[idx], dim)
        state = FleetState(t, p, v, a_prev[idx])
        w1 = time.perf_counter()
        ph.add("state", w1 - w0 - w_dr)
        # the law
        u, leader = law.step(state)
        w2 = time.perf_counter()
        ph.add("law", w2 - w1)
        # setpoints
        acc = u / law.mass[:, None]
        sp = shaper.shape(idx, acc, v, snap.p3, snap.v3, dt, v3_telemetry=snap.v3_raw)
        t_out = ctx.sink.send(idx, vel3=sp.vel3, acc3=sp.acc3)
        a_prev[idx] = acc
        sent = ctx.clock.now()
        self.filter.commanded(idx, frames.lift(acc, dim, 0.0) if sp.expected is None else sp.expected, sent)
        gap, self.last_send = sent - self.last_send, sent
        if gap > P.late_setpoint_s:
            stats.late_setpoints += 1
            log.event("setpoint stream gap", detail=f"{gap:.2f} s between setpoints", show=False)
        w4 = time.perf_counter()
        ph.add("send", w4 - w2)
        # tick latency: wake-up -> last setpoint sent (the sink's time of its last packet out
        # when it knows it: its counters and logs after that are not the vehicles' wait)
        self.times.latency.append((t_out if isinstance(t_out, float) and w2 <= t_out <= w4 else w4) - w0)
        self.times.period.append(dt)
        law.observe(stats)  # the law's statistics, now that the vehicles have their setpoints
        # monitors of the theorem invariants and of physical separation (policies act below)
        topo = law.topo
        breaches = law.monitor.update(state, topo, u)
        if len(idx) >= 2:
            dphys, b = self.separation.update(t, snap.p3[idx])
            stats.min_phys = min(stats.min_phys, dphys)
            stats.min_margined = min(stats.min_margined, dphys - self.separation.margin)
            if b is not None:
                breaches.append(b)
            if snap.p3_true is not None:
                dt_true = true_min_separation(snap.p3_true[idx])
                if dt_true == dt_true:
                    stats.min_true = min(stats.min_true, dt_true)
        # fleet statistics from flown telemetry
        if self.obstacles:
            stats.observe_clearance(self.obstacles.min_clearance(p))
        stats.observe_energy(law.energy.value)
        stats.observe_sigma(min_sigma(law.ctrl, state, topo))
        # observers
        goal = self.goal
        tick = Tick(t=t, idx=idx, alive=alive, p3=snap.p3, v3=snap.v3, u=u, bounds=law.bounds,
                    setpoint=sp.recorded, topo=topo, leader=leader, ages=np.where(alive, now - raw.pos_t, np.nan),
                    radius=law.ctrl.radius, periods=self.times.period, goal=goal, snap=snap)
        for o in self.observers:
            o.on_tick(tick)
        self.hist_t.append(t)
        self.hist_p.append(frames.flatten(snap.p3, dim))
        self.last_v[idx] = v
        if snap.p3_true is not None:
            self.any_truth = True
            self.hist_p_true.append(frames.flatten(snap.p3_true, dim))
        else:
            self.hist_p_true.append(np.full((ctx.n, dim), np.nan))
        # decisions: the mission's goal (every tolerance held for hold_s -> end as after the
        # duration), then safety: monitors, geofence
        offsets = self.offsets
        if goal is not None and goal.update(t, p, v, offsets=None if offsets is None else offsets[idx],
                                            leader_v=None if leader is None else leader.v):
            self.exit, self.ended_by = "success", "goal"
            log.event("goal reached", detail={k: round(x, 4) for k, x in goal.values.items()})
            ph.add("monitors_record", time.perf_counter() - w4)
            return False
        outside = geofence_outside(fl.geofence, snap.p3[idx], dim, self.fence_margin)
        trig, hit = breach_decision(breaches, fl.act_on, bool(outside.size), fl.on_breach)
        for b in breaches:
            log.event(f"monitor: {b.kind}", detail=b.detail, show=b.kind != "energy_increase" or b in trig)
        if outside.size:
            log.event("geofence breach", detail=[self.sysids[idx[i]] for i in outside])
        w5 = time.perf_counter()
        ph.add("monitors_record", w5 - w4)
        if hit is not None:
            return self._policy(hit)
        self.times.work.append(w5 - w0)
        for o in self.observers:
            o.on_idle(tick)
        ph.add("view", time.perf_counter() - w5)
        return True

    def outcome(self) -> LoopOutcome:
        """What was flown so far (the loop's result; also after an error mid-flight)."""
        N, dim = self.ctx.n, self.ctx.dim
        law = self.law
        return LoopOutcome(
            exit=self.exit, ended_by=self.ended_by, policy=self.policy, message=self.message,
            stats=self.stats, times=self.times, phases=self.phases,
            hist_t=np.asarray(self.hist_t), hist_p=np.asarray(self.hist_p) if self.hist_p else np.zeros((0, N, dim)),
            hist_p_true=np.asarray(self.hist_p_true) if self.any_truth else None, last_v=self.last_v.copy(),
            ctrl=self.full_ctrl if law is None else law.ctrl, full_ctrl=self.full_ctrl,
            monitor=None if law is None else law.monitor, goal=self.goal, watchdog=self.watchdog,
            alive=self.alive, lost=list(self.lost), ideal_p0=self.ideal_p0, v_start=self.v_start)
