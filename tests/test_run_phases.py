"""Phases of `fleetctl run` in-process, against a fake link and a manual clock (no UDP).

The fake vehicles are points that follow their velocity setpoints (or integrate their
acceleration setpoints, or jump to position setpoints), report telemetry at every step of the
clock, and disarm some time after a LAND command. That is enough to run the outer loop, the
position-setpoint executor, kind matching and the end sequence as components, with the same
inputs `run_mission` gives them, and to check what they send and return.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from fleetctl.errors import LinkError
from fleetctl.link.base import VehicleKey
from fleetctl.link.mavlink import CMD_ARM, CMD_LAND
from fleetctl.mission import mission_from_dict
from fleetctl.runtime import preflight
from fleetctl.runtime.law import flight_controller
from fleetctl.runtime.context import Abort, EventLog, FleetStatus, FlightContext, Interrupt, agent_kinds
from fleetctl.runtime.formup import RampedHold, fly_to, formup
from fleetctl.runtime.landing import end_flight
from fleetctl.runtime.live import LiveView
from fleetctl.runtime.loop import LoopParams, OuterLoop
from fleetctl.runtime.observers import Recorder
from fleetctl.runtime.options import RunOptions
from fleetctl.runtime.preflight import Preflight
from fleetctl.runtime.states import Snapshot
from fleetctl.runtime.summary import flight_summary
from fleetctl.state import FleetState

ALT = 3.0


class FakeClock:
    speed = 1.0

    def __init__(self):
        self.t = 0.0

    def now(self):
        return self.t

    def wall_timeout(self, dt):
        return max(0.0, dt)


class FakeLink:
    """Point vehicles on a manual clock (``pump`` advances it in 10 ms steps)."""

    def __init__(self, clock, p_ned, *, types=None, disarm_after_land_s=0.5, refuse_land=(), of_loss_t=None):
        self.clock = clock
        n = len(p_ned)
        self.keys = [VehicleKey(0, i + 1) for i in range(n)]
        self.specs = [SimpleNamespace(url="fake://0")]
        self.vehicles = {k: SimpleNamespace(key=k, pos_ned=tuple(map(float, p)), vel_ned=(0.0, 0.0, 0.0),
                                            heartbeat_t=0.0, pos_t=0.0, last_rx_t=0.0, armed=True, landed_state=2,
                                            mode="OFFBOARD", loss_ratio=0.0, statustext=[],
                                            vehicle_type=(types or [2] * n)[i], sp=None, land_at=None,
                                            sp_t=0.0)
                         for i, (k, p) in enumerate(zip(self.keys, p_ned))}
        self.silent_from = {}          # key -> clock time after which it sends nothing
        self.mode_from = {}            # key -> (clock time, mode, STATUSTEXT): a failsafe from then on
        self.sent = []                 # (t, [sysids], pos, vel, acc)
        self.commands = []
        self.streamer = None
        self.stream_period = 0.05
        self._next_stream = 0.0
        self.disarm_after = disarm_after_land_s
        self.refuse_land = set(refuse_land)
        self.of_loss_t = of_loss_t     # PX4's COM_OF_LOSS_T: no setpoint for longer -> HOLD (None: off)

    def describe(self, k):
        return str(k.sysid)

    def _step(self, h):
        self.clock.t += h
        t = self.clock.t
        for k, v in self.vehicles.items():
            p = np.array(v.pos_ned)
            vel = np.array(v.vel_ned)
            if v.sp is not None:
                pos, vsp, acc = v.sp
                if pos is not None:
                    p = np.array(pos)
                elif vsp is not None:
                    vel = np.nan_to_num(np.array(vsp))
                    p = p + vel * h
                else:
                    vel = vel + np.nan_to_num(np.array(acc)) * h
                    p = p + vel * h
            v.pos_ned, v.vel_ned = tuple(p), tuple(vel)
            if v.land_at is not None and t >= v.land_at:
                v.armed, v.landed_state = False, 1
            if t < self.silent_from.get(k, math.inf):
                v.heartbeat_t = v.pos_t = v.last_rx_t = t
            if k in self.mode_from and t >= self.mode_from[k][0] and v.mode == "OFFBOARD":
                v.mode = self.mode_from[k][1]
                v.statustext.append((t, 4, self.mode_from[k][2]))
            if self.of_loss_t is not None and v.mode == "OFFBOARD" and t - v.sp_t > self.of_loss_t:
                v.mode = "HOLD"
                v.statustext.append((t, 4, "Failsafe: offboard signal lost"))

    def stall(self, seconds):
        """fleetctl busy for ``seconds`` (no pump): the vehicles fly on, nothing is streamed."""
        end = self.clock.t + seconds
        while self.clock.t < end - 1e-12:
            self._step(min(0.01, end - self.clock.t))

    def pump(self, timeout):
        end = self.clock.t + timeout
        while True:  # as the MAVLink link: the streamer runs when due, also at timeout 0
            if self.streamer is not None and self.clock.t >= self._next_stream:
                self._next_stream = self.clock.t + self.stream_period
                self.streamer()
            if self.clock.t >= end - 1e-12:
                return
            self._step(min(0.01, end - self.clock.t))

    def drain(self, budget_s=None):
        pass

    def send_setpoints(self, keys, *, pos=None, vel=None, acc=None, yaw=None):
        self.sent.append((self.clock.t, [k.sysid for k in keys], pos, vel, acc))
        for j, k in enumerate(keys):
            self.vehicles[k].sp_t = self.clock.t
            self.vehicles[k].sp = (None if pos is None else pos[j], None if vel is None else vel[j],
                                   None if acc is None else acc[j])

    def set_mode(self, keys, mode, *, timeout=None):
        self.commands.append(("mode", mode, [k.sysid for k in keys]))
        return {k: "ok" for k in keys}

    def command(self, keys, command, params=(), **kw):
        self.commands.append((command, tuple(params), [k.sysid for k in keys]))
        out = {}
        for k in keys:
            v = self.vehicles[k]
            if command == CMD_LAND and k.sysid in self.refuse_land:
                out[k] = 0  # accepted, but it never comes down
                continue
            if command == CMD_LAND:
                v.land_at = self.clock.t + self.disarm_after
            if command == CMD_ARM and params == (0,) and v.landed_state == 1:
                v.armed = False
            out[k] = 0
        return out


def flock(n=3, **over):
    d = {"name": "fake", "law": "flocking", "dim": 2, "duration": 2.0,
         "agents": {"count": n, "input_bound": 1.0, "sensing_radius": 4.0,
                    "initial": {"position": [[0, 0], [2.5, 0], [1.2, 2.0]][:n],
                                "velocity": [[0.3, 0], [0, 0.3], [0, 0]][:n]}},
         "hysteresis": 0.3, "flight": {"altitude": ALT}}
    for k, v in over.items():
        d[k] = dict(d[k], **v) if isinstance(v, dict) and isinstance(d.get(k), dict) else v
    return mission_from_dict(d)


def context(mission, *, opts=None, **link_kw):
    """A FlightContext as run_mission builds it, on the fake link (vehicles at their mission
    positions, at altitude, origins at the mission origin)."""
    clock = FakeClock()
    p = np.asarray(mission.model.agents.initial.position, float)
    link = FakeLink(clock, [(y, x, -ALT) for x, y in p], **link_kw)
    log = EventLog(LiveView("off"))
    log.attach(clock, None)
    ctx = FlightContext(mission=mission, opts=opts or RunOptions(live="off"), link=link, clock=clock, rec=None,
                        log=log, interrupt=Interrupt(), mock=None, is_rover=agent_kinds(mission))
    return ctx.with_vehicles(link.keys).with_origins(np.zeros((mission.n_agents, 3)), None)


def start_of(ctx):
    m = ctx.mission
    N = ctx.n
    p = np.asarray(m.model.agents.initial.position, float)
    v = np.asarray(m.model.agents.initial.velocity, float)
    return Preflight(p, v, True, np.full(N, ALT), FleetState(0.0, p.copy(), np.zeros_like(p)), None)


class Counting:
    def __init__(self, on_idle=None):
        self.ticks, self.idle = [], 0
        self._on_idle = on_idle

    def on_tick(self, k):
        self.ticks.append(k)

    def on_idle(self, k):
        self.idle += 1
        if self._on_idle:
            self._on_idle(k)


def fly(ctx, observers=(), **kw):
    status = FleetStatus()
    loop = OuterLoop(ctx, start_of(ctx), flight_controller(ctx.mission), np.full(ctx.n, ALT), status,
                     observers=list(observers), params=LoopParams(ctx.rate_hz, ctx.duration, gc_freeze=False), **kw)
    return loop.run(), status


def events(ctx):
    return [e["what"] for e in ctx.log.events]


def test_loop_flies_to_the_duration_and_sends_every_vehicle_velocity_setpoints():
    ctx = context(flock())
    obs = Counting()
    out, status = fly(ctx, [obs])
    assert out.exit == "success" and out.ended_by == "duration" and out.policy is None
    n_ticks = len(out.times.latency)
    assert 39 <= n_ticks <= 41 and len(obs.ticks) == n_ticks and obs.idle == n_ticks
    assert out.hist_p.shape == (n_ticks, 3, 2) and out.hist_t[-1] < 2.0
    assert events(ctx)[:2] == ["theorem check on the measured state", "initial graph from the mission positions"]
    assert "outer loop started" in events(ctx)
    loop_sent = [s for s in ctx.link.sent if s[2] is None]
    assert len(loop_sent) == n_ticks and all(s[1] == [1, 2, 3] for s in loop_sent)
    # velocity mode: the first command is the mission's initial velocity plus one step of the law
    _, _, _, vel, acc = loop_sent[0]
    v_ned = np.array([[0.0, 0.3, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert np.abs(vel[:, :2] - v_ned[:, :2]).max() < 0.1
    assert np.all(np.isnan(acc[:, 2]))          # no vertical feed-forward in 2-D
    # the fleet moved east with the initial velocities (ENU x = NED east)
    assert out.hist_p[-1, 0, 0] - out.hist_p[0, 0, 0] > 0.3
    assert status.alive is out.alive and out.alive.all()
    assert out.stats.totals().edges_initial is not None and out.stats.min_phys > 1.0
    assert out.ideal_p0 is not None and np.allclose(out.v_start, [[0.3, 0], [0, 0.3], [0, 0]])


def test_loop_removes_a_silent_vehicle_and_flies_the_others():
    ctx = context(flock(duration=4.0, flight={"on_lost": "continue"}))
    ctx.link.silent_from[ctx.keys[1]] = 1.0
    out, status = fly(ctx)
    ev = events(ctx)
    assert out.exit == "success" and "vehicle lost" in ev and "graph reduced" in ev
    assert list(out.alive) == [True, False, True] and out.lost == ["2"] and status.alive is out.alive
    lost = next(e for e in ctx.log.events if e["what"] == "vehicle lost")
    assert lost["vehicle"] == 2 and "no telemetry for" in lost["detail"]
    after = [s for s in ctx.link.sent if s[2] is None and s[0] > 1.0 + 1.5 + 0.1]
    assert after and all(s[1] == [1, 3] for s in after)
    assert out.ctrl is not out.full_ctrl and out.ctrl.n_agents == 2


def test_loop_lost_vehicle_policy_ends_the_flight():
    ctx = context(flock(duration=4.0, flight={"on_lost": "land-all"}))
    ctx.link.silent_from[ctx.keys[2]] = 0.5
    out, _ = fly(ctx)
    assert out.exit == "aborted" and out.policy == "land-all"
    assert out.message == "vehicle(s) 3 lost: policy land-all"
    assert events(ctx)[-1] == "policy" and "graph reduced" not in events(ctx)


def test_a_vehicle_that_leaves_offboard_ends_the_flight_by_the_lost_policy_with_px4s_reason():
    """PX4 leaves OFFBOARD on its own (offboard signal lost, geofence, battery, a pilot): the
    law no longer commands that vehicle, although its telemetry keeps coming. The loop sees the
    heartbeat's mode and handles it as lost: on_lost hold-all ends the flight naming the vehicle,
    its mode and PX4's words (CI once flew 6 s 'successfully' against vehicles in Hold)."""
    ctx = context(flock(duration=4.0))
    ctx.link.mode_from[ctx.keys[1]] = (1.0, "HOLD", "Failsafe: offboard signal lost")
    out, _ = fly(ctx)
    assert out.exit == "aborted" and out.policy == "hold-all"
    assert out.message == "vehicle(s) 2 left OFFBOARD (now HOLD: Failsafe: offboard signal lost): policy hold-all"
    ev = next(e for e in ctx.log.events if e["what"] == "vehicle left offboard")
    assert ev["vehicle"] == 2 and ev["t"] < 1.2


def test_a_vehicle_switched_to_hold_without_a_word_is_not_cited_with_an_old_message():
    """A ground station's (or pilot's) switch comes with no STATUSTEXT: the message names the
    mode only, not what PX4 said at take-off (on PX4 SITL it once read 'now HOLD: Takeoff
    detected')."""
    ctx = context(flock(duration=4.0))
    ctx.link.vehicles[ctx.keys[1]].statustext.append((0.0, 6, "Takeoff detected"))
    ctx.link.mode_from[ctx.keys[1]] = (3.0, "HOLD", "")
    out, _ = fly(ctx)
    assert out.message == "vehicle(s) 2 left OFFBOARD (now HOLD): policy hold-all"


def test_vehicles_that_left_offboard_alike_are_named_in_one_clause():
    """PX4's failsafe takes a whole fleet at once (fleetctl stalled): one clause per state, not
    the same words seven times (as flown on PX4 SITL, POSCTL 'Failsafe activated')."""
    ctx = context(flock(duration=4.0))
    for j, mode in ((0, "POSCTL"), (1, "POSCTL"), (2, "LAND")):
        ctx.link.mode_from[ctx.keys[j]] = (1.0, mode, "Failsafe activated")
    out, _ = fly(ctx)
    assert out.message == ("vehicle(s) 1, 2 left OFFBOARD (now POSCTL: Failsafe activated); "
                           "vehicle(s) 3 left OFFBOARD (now LAND: Failsafe activated): policy hold-all")


def test_with_on_lost_continue_the_others_fly_on_without_the_vehicle_that_left_offboard():
    ctx = context(flock(duration=4.0, flight={"on_lost": "continue"}))
    ctx.link.mode_from[ctx.keys[2]] = (1.0, "LAND", "Failsafe: low battery")
    out, _ = fly(ctx)
    assert out.exit == "success" and list(out.alive) == [True, True, False]
    after = [s for s in ctx.link.sent if s[2] is None and s[0] > 1.2]
    assert after and all(s[1] == [1, 2] for s in after)  # no more setpoints to vehicle 3


def _holding(ctx):
    """Install a position-hold streamer (take-off's / form-up's) and stream it for 2 s."""
    link = ctx.link
    hold = [v.pos_ned for v in link.vehicles.values()]
    link.streamer = lambda: link.send_setpoints(link.keys, pos=hold)
    link.pump(2.0)


def test_the_loop_start_keeps_the_hold_stream_alive_through_slow_steps(monkeypatch):
    """PX4 drops out of OFFBOARD after COM_OF_LOSS_T without setpoints. The loop's start (the
    theorem check on the measured state, the initial graph) once stalled the stream past it on
    a loaded CI machine: a vehicle was in Hold at the first tick. Each step may be slow; the hold
    streamer runs between them, so no gap reaches the sum."""
    import fleetctl.runtime.loop as loop_mod

    ctx = context(flock(duration=2.0), of_loss_t=1.0)
    _holding(ctx)
    real_check = loop_mod.check_theorems

    def slow_check(c, state):
        ctx.link.stall(0.6)
        return real_check(c, state)

    monkeypatch.setattr(loop_mod, "check_theorems", slow_check)
    ctrl = flight_controller(ctx.mission)
    real_init = ctrl.init_topology

    def slow_init(state):
        ctx.link.stall(0.6)
        return real_init(state)

    monkeypatch.setattr(ctrl, "init_topology", slow_init)
    loop = OuterLoop(ctx, start_of(ctx), ctrl, np.full(ctx.n, ALT), FleetStatus(), observers=[],
                     params=LoopParams(ctx.rate_hz, ctx.duration, gc_freeze=False))
    out = loop.run()
    assert out.exit == "success", out.message
    assert all(v.mode == "OFFBOARD" for v in ctx.link.vehicles.values())
    t = np.array([s[0] for s in ctx.link.sent])
    assert np.diff(t).max() < 0.65


def test_the_loop_start_runs_no_full_garbage_collection(monkeypatch):
    """gc.freeze wants a full collection first; it runs before arming
    (collect_garbage_before_arming), not at the loop's start where nothing streams."""
    import fleetctl.runtime.loop as loop_mod

    ctx = context(flock(duration=2.0), of_loss_t=1.0)
    _holding(ctx)
    monkeypatch.setattr(loop_mod.gc, "collect", lambda *a: ctx.link.stall(1.2))
    monkeypatch.setattr(loop_mod.gc, "freeze", lambda: None)
    loop = OuterLoop(ctx, start_of(ctx), flight_controller(ctx.mission), np.full(ctx.n, ALT), FleetStatus(),
                     observers=[], params=LoopParams(ctx.rate_hz, ctx.duration, gc_freeze=True))
    out = loop.run()
    assert out.exit == "success", out.message
    assert max(np.diff([s[0] for s in ctx.link.sent])) < 0.2


def test_a_vehicle_in_hold_from_the_offboard_loss_failsafe_ends_the_flight():
    """The failsafe itself, end to end on the fake link: fleetctl stalls 1.5 s mid-flight
    (longer than COM_OF_LOSS_T), PX4 holds, and the loop says so instead of flying on."""
    ctx = context(flock(duration=4.0), of_loss_t=1.0)
    _holding(ctx)
    stalled = []

    def on_idle(k):
        if ctx.clock.t > 3.0 and not stalled:
            stalled.append(ctx.clock.t)
            ctx.link.stall(1.5)

    out, _ = fly(ctx, [Counting(on_idle)])
    assert out.exit == "aborted" and out.policy == "hold-all"
    assert "left OFFBOARD (now HOLD: Failsafe: offboard signal lost)" in out.message


def test_loop_goal_ends_after_the_record_line_of_its_tick():
    ctx = context(flock(duration=30.0, goal={"velocity_spread": 5.0, "hold_s": 0.5}))
    rec = SimpleNamespace(lines=[])
    rec.tick = lambda **kw: rec.lines.append(("tick", kw["t"]))
    rec.maybe_flush = lambda: None
    ctx.log.rec = SimpleNamespace(event=lambda t, what, v, d: rec.lines.append(("event", what)))
    out, _ = fly(ctx, [Recorder(rec, 2)])
    assert out.exit == "success" and out.ended_by == "goal"
    assert out.goal.reached_t == pytest.approx(0.5, abs=0.06) and out.hist_t[-1] == out.goal.reached_t
    assert rec.lines[-2][0] == "tick" and rec.lines[-1] == ("event", "goal reached")
    assert len(out.times.work) == len(out.times.latency) - 1  # the deciding tick does no idle work


def test_loop_stops_on_a_signal():
    ctx = context(flock(duration=30.0))

    def ctrl_c(tick):
        if tick.t > 0.4:
            ctx.interrupt.count, ctx.interrupt.signame = 1, "SIGINT"

    out, _ = fly(ctx, [Counting(ctrl_c)])
    assert out.exit == "interrupted" and out.message == "interrupted by SIGINT" and out.ended_by is None
    assert 0.4 < out.hist_t[-1] < 0.6


def test_loop_geofence_breach_triggers_on_breach():
    ctx = context(flock(duration=10.0, flight={"geofence": {"box": [[-5.0, 3.0], [-5.0, 5.0]]}}))
    out, _ = fly(ctx)
    assert out.exit == "aborted" and out.policy == "hold-all"
    assert out.message == "safety breach: geofence: policy hold-all"
    assert "geofence breach" in events(ctx)


def test_loop_acceleration_mode_sends_accelerations_only():
    ctx = context(flock(flight={"setpoint_mode": "acceleration"}))
    out, _ = fly(ctx)
    sent = [s for s in ctx.link.sent if s[2] is None]
    assert out.exit == "success" and all(s[3] is None and s[4] is not None for s in sent)
    np.testing.assert_allclose(out.v_start, 0.0, atol=1e-9)  # starts from the measured (hover) velocities


class Biased:
    """A state filter that shifts every position by +1 m east (a stand-in for an estimator)."""

    def estimate(self, snap, now):
        return Snapshot(snap.p3 + [1.0, 0.0, 0.0], snap.v3, snap.hb_t, snap.pos_t, snap.rx_t)

    def commanded(self, idx, acc3, now):
        pass


def test_the_law_sees_the_state_filter_not_raw_telemetry():
    ctx = context(flock(duration=0.5))
    obs = Counting()
    out, _ = fly(ctx, [obs], state_filter=Biased())
    raw = ctx.states.latest.p3
    assert obs.ticks[-1].p3[0, 0] - raw[0, 0] == pytest.approx(1.0, abs=0.05)
    assert out.hist_p[0, 0, 0] == pytest.approx(1.0, abs=0.05)
    # the fleet is 1 m off the mission positions: no initial graph from them then
    assert "initial graph from the mission positions" not in events(ctx)


def test_recorder_writes_every_agent_with_nan_rows_out_of_the_law():
    got = {}
    rec = SimpleNamespace(tick=lambda **kw: got.update(kw))
    k = SimpleNamespace(t=1.234567, idx=np.array([0, 2]), alive=np.array([True, False, True]),
                        p3=np.arange(9.0).reshape(3, 3), v3=np.ones((3, 3)), u=np.array([[1.0, 2.0], [3.0, 4.0]]),
                        setpoint=np.array([[0.1, 0.2], [0.3, 0.4]]), ages=np.zeros(3), leader=None)
    Recorder(rec, 2).on_tick(k)
    assert got["t"] == 1.23457 and got["p"].shape == (3, 2) and "leader_p" not in got
    assert np.all(np.isnan(got["u"][1])) and list(got["u"][2]) == [3.0, 4.0]
    assert np.all(np.isnan(got["setpoint"][1])) and list(got["setpoint"][0]) == [0.1, 0.2]


def test_ramped_hold_moves_setpoints_at_the_form_up_speed_to_the_agents_given():
    ctx = context(flock())
    start = np.zeros((3, 3))
    target = np.array([[1.0, 0, 0], [0, 0, 0], [0, 3.0, 0]])
    hold = RampedHold(ctx, start, target, speed=2.0, idx=np.array([0, 2]))
    hold()
    t, ids, pos, vel, acc = ctx.link.sent[-1]
    assert ids == [1, 3] and vel is None and acc is None
    step = 2.0 * ctx.link.stream_period
    np.testing.assert_allclose(hold.sp[[0, 2]], [[step, 0, 0], [0, step, 0]])
    np.testing.assert_allclose(pos, [[0, step, 0], [step, 0, 0]])  # NED of ENU (step, 0, 0), (0, step, 0)
    for _ in range(40):
        hold()
    np.testing.assert_allclose(hold.sp, target)  # arrives and stays, no overshoot
    jump = RampedHold(ctx, start, target)  # no speed: a hold jumps
    jump()
    np.testing.assert_allclose(jump.sp, target)


def test_fly_to_waits_until_the_vehicles_are_there():
    ctx = context(flock())
    p3 = ctx.states.read().p3
    hold = RampedHold(ctx, p3, p3, speed=1.0)
    ctx.link.streamer = hold
    target = p3 + [2.0, 0.0, 0.0]
    t0 = ctx.clock.t
    ok, snap = fly_to(ctx, hold, target, 10.0)
    assert ok and np.linalg.norm(snap.p3 - target, axis=1).max() < 0.4
    assert ctx.clock.t - t0 == pytest.approx(1.6, abs=0.2)   # 1.6 m to go at 1 m/s
    ok, _ = fly_to(ctx, hold, target + [50.0, 0, 0], 2.0)
    assert not ok


def test_a_form_up_that_does_not_converge_names_the_vehicles_off_their_positions():
    """A vehicle that does not follow its setpoints (here sysid 2, stuck where it is) ends the
    form-up with an Abort naming it and how far off it was, horizontally and vertically; the
    vehicles that arrived are not named."""
    ctx = context(flock())
    stuck = ctx.link.keys[1]
    send = ctx.link.send_setpoints

    def send_but_not_to_2(keys, **kw):
        send(keys, **kw)
        ctx.link.vehicles[stuck].sp = None

    ctx.link.send_setpoints = send_but_not_to_2
    p3 = ctx.states.read().p3
    hold = RampedHold(ctx, p3, p3)
    ctx.link.streamer = hold
    target = p3[:, :2] + [3.0, 0.0]
    with pytest.raises(Abort) as err:
        formup(ctx, hold, target, np.full(3, ALT), np.arange(3))
    msg = str(err.value)
    assert "form-up did not converge" in msg
    assert "vehicle 2 off by 3.00 m (horizontal 3.00, vertical 0.00)" in msg
    assert "vehicle 1" not in msg and "vehicle 3" not in msg


def test_match_kinds_pairs_agents_with_vehicles_of_their_kind():
    m = flock(n=3, agents={"kind": ["quad", "rover", "quad"]})
    ctx = context(m, types=[10, 2, 2])  # vehicle 1 is a ground rover (MAV_TYPE 10)
    keys = list(ctx.link.keys)
    chosen = preflight.match_kinds(ctx, keys)
    assert [k.sysid for k in chosen] == [2, 1, 3]
    ctx2 = context(m, types=[2, 2, 2])
    with pytest.raises(LinkError, match=r"the mission has 2 multicopter\(s\) and 1 rover\(s\); the vehicles found "
                                         r"are 3 multicopter\(s\) \(sysid 1, 2, 3\) and 0 rover\(s\)"):
        preflight.match_kinds(ctx2, keys)


def test_end_flight_lands_confirms_and_reports_what_stays_up():
    ctx = context(flock(), opts=RunOptions(live="off", land_timeout_s=3.0))
    status = FleetStatus(arm_sent=True, in_offboard=True)
    assert end_flight(ctx, status) == ""
    ev = events(ctx)
    assert ev[-2:] == ["landing", "landed and disarmed"] and ctx.log.phase == "landing"
    assert ("mode", "HOLD", [1, 2, 3]) in ctx.link.commands
    assert any(c[0] == CMD_LAND for c in ctx.link.commands)
    ctx = context(flock(), opts=RunOptions(live="off", land_timeout_s=2.0), refuse_land={2})
    assert end_flight(ctx, FleetStatus(arm_sent=True)) == "landing not confirmed for 2"
    assert events(ctx)[-1] == "landing not confirmed"
    # a lost vehicle is not waited for: Hold and Land with confirmation go to the live ones,
    # the lost one gets a single unconfirmed LAND
    ctx = context(flock(), opts=RunOptions(live="off", land_timeout_s=2.0), refuse_land={2})
    assert end_flight(ctx, FleetStatus(arm_sent=True, alive=np.array([True, False, True]))) == ""
    cmds = ctx.link.commands
    assert ("mode", "HOLD", [1, 3]) in cmds and not any(c[0] == "mode" and 2 in c[2] for c in cmds)
    assert (CMD_LAND, (), [1, 3]) in cmds and (CMD_LAND, (), [2]) in cmds
    assert "lost vehicles told to land (unconfirmed)" in events(ctx) and events(ctx)[-1] == "landed and disarmed"


class ModeLink(FakeLink):
    """Vehicles on the ground, disarmed; PX4-like prearm bit: after a switch to HOLD, the
    vehicles in ``armable_in_hold`` report armable at their next SYS_STATUS (1 Hz)."""

    def __init__(self, clock, p_ned, modes, armable_in_hold, first_status=()):
        super().__init__(clock, p_ned)
        for k, m, t in zip(self.keys, modes, first_status or [0.0] * len(modes)):
            v = self.vehicles[k]
            v.armed, v.landed_state, v.mode = False, 1, m
            # no SYS_STATUS before t: armable unknown (None)
            v.sys_status_t, v.armable = (t - 1.0, None) if t > 0 else (0.0, m == "HOLD")
        self.armable_in_hold = set(armable_in_hold)

    def _step(self, h):
        super()._step(h)
        t = self.clock.t
        for k, v in self.vehicles.items():
            if t - v.sys_status_t >= 1.0:
                v.sys_status_t = t
                v.armable = v.mode == "HOLD" and (k.sysid in self.armable_in_hold or v.armable)

    def set_mode(self, keys, mode, *, timeout=None):
        for k in keys:
            self.vehicles[k].mode = mode
        return super().set_mode(keys, mode, timeout=timeout)


def test_disarmed_vehicles_that_cannot_arm_in_their_mode_go_to_hold_first():
    """PX4 after an offboard-loss failsafe landing sits disarmed in OFFBOARD and cannot arm
    there: preflight switches it to Hold and reads the prearm bit again; a vehicle that still
    cannot arm stays refused (locate's check), one already in Hold is left alone. The decision
    waits for every vehicle's first SYS_STATUS (vehicle 3's comes at 0.5 s)."""
    m = flock()
    clock = FakeClock()
    link = ModeLink(clock, [(0, 0, 0), (0, 2, 0), (2, 0, 0)], ["HOLD", "OFFBOARD", "POSCTL"], armable_in_hold={2},
                    first_status=(0.0, 0.0, 0.5))
    log = EventLog(LiveView("off"))
    log.attach(clock, None)
    ctx = FlightContext(mission=m, opts=RunOptions(live="off"), link=link, clock=clock, rec=None, log=log,
                        interrupt=Interrupt(), mock=None, is_rover=agent_kinds(m)).with_vehicles(link.keys)
    stuck = preflight.hold_unarmable(ctx)
    assert [k.sysid for k in stuck] == [2, 3]
    assert ("mode", "HOLD", [2, 3]) in link.commands and "not armable in its mode: to Hold first" in events(ctx)
    t = {k.sysid: link.vehicles[k] for k in link.keys}
    assert t[2].armable is True and t[2].mode == "HOLD"
    assert t[3].armable is False and clock.t == pytest.approx(3.5, abs=0.05)  # waited, then gave up
    n = len(link.commands)
    assert preflight.hold_unarmable(ctx) == [] and len(link.commands) == n  # in Hold already: a real refusal


class BootingLink(ModeLink):
    """Vehicles in Hold whose prearm bit is clear until ``ready_at[sysid]`` (run clock): a PX4
    that has just booted (EKF2 aligning), as `fleetctl run` meets it right after `px4-sitl/start`."""

    def __init__(self, clock, p_ned, ready_at):
        super().__init__(clock, p_ned, ["HOLD"] * len(p_ned), armable_in_hold=())
        self.ready_at = ready_at
        for k, v in self.vehicles.items():
            v.armable = False
            v.statustext.append((0.0, 4, "Preflight Fail: ekf2 not ready"))

    def _step(self, h):
        FakeLink._step(self, h)
        t = self.clock.t
        for k, v in self.vehicles.items():
            if t - v.sys_status_t >= 1.0:
                v.sys_status_t = t
                v.armable = v.mode == "HOLD" and t >= self.ready_at[k.sysid]


@pytest.mark.parametrize("ready_at, still, waited", [({1: 0.0, 2: 4.2, 3: 6.3}, [], (6.3, 7.4)),
                                                     ({1: 0.0, 2: 4.2, 3: math.inf}, [3], (20.0, 20.1))])
def test_preflight_waits_for_prearm_checks_of_a_px4_that_just_booted(ready_at, still, waited):
    """A vehicle whose prearm bit is clear is waited for (PREARM_WAIT_S, 20 s on the run clock),
    decided at the first SYS_STATUS that has it set; one that never gets ready is what wait_prearm
    returns (locate refuses it), after the whole wait. The event names the vehicles and PX4's reason."""
    m = flock()
    clock = FakeClock()
    link = BootingLink(clock, [(0, 0, 0), (0, 2, 0), (2, 0, 0)], ready_at)
    link.vehicles[link.keys[0]].armable = True
    log = EventLog(LiveView("off"))
    log.attach(clock, None)
    ctx = FlightContext(mission=m, opts=RunOptions(live="off"), link=link, clock=clock, rec=None, log=log,
                        interrupt=Interrupt(), mock=None, is_rover=agent_kinds(m)).with_vehicles(link.keys)
    left = preflight.wait_prearm(ctx)
    assert [k.sysid for k in left] == still
    assert waited[0] <= clock.t <= waited[1]
    ev = [e for e in ctx.log.events if e["what"] == "waiting for prearm checks"]
    assert len(ev) == 1 and ev[0]["detail"] == {"2": "Preflight Fail: ekf2 not ready", "3": "Preflight Fail: ekf2 not ready"}
    assert not link.commands   # waiting only: nothing is commanded
    n = len(ctx.log.events)
    if not still:   # all armable now: no second wait, no event
        assert preflight.wait_prearm(ctx) == [] and len(ctx.log.events) == n


def test_ctrl_c_during_arming_does_not_take_off():
    from fleetctl.link.mavlink import CMD_TAKEOFF
    from fleetctl.runtime.context import Interrupted
    from fleetctl.runtime.takeoff import takeoff

    ctx = context(flock())
    link = ctx.link
    plain = link.command

    def command(keys, command, params=(), **kw):  # the signal arrives while ARM is answered
        if command == CMD_ARM:
            ctx.interrupt.count = 1
        return plain(keys, command, params, **kw)

    link.command = command
    status = FleetStatus()
    pre = start_of(ctx)
    with pytest.raises(Interrupted):
        takeoff(ctx, pre.target_p, pre.alt, True, status)
    assert status.arm_sent and any(c[0] == CMD_ARM for c in link.commands)
    assert not any(c[0] == CMD_TAKEOFF for c in link.commands)


def test_summary_before_the_loop_has_every_key_and_no_figures():
    m = flock()
    s = flight_summary(m, wall_s=1.0, theorem=None, flown=None, exit="aborted", message="x", ended_by=None,
                       vehicle_clock=False, links=[], events=[], ideal=None, last_v3=None)
    keys = ["mission", "law", "n_agents", "dim", "duration_s", "dt", "steps", "seed", "n_draws", "wall_s",
            "min_pair_distance", "min_physical_separation", "min_separation_margined", "separation_margin_m",
            "min_true_separation", "truth_vehicles", "min_obstacle_clearance", "edges_lost", "edges_added",
            "edges_initial", "edges_final", "record_every", "n_switches", "connected_throughout",
            "strongly_connected_throughout", "max_input_ratio", "clamp_engaged_steps", "final_velocity_spread",
            "final_position_spread", "energy_initial", "energy_final", "energy_increase_max",
            "energy_increase_max_relative", "min_sigma", "leader_tracking_error_final",
            "leader_velocity_error_final", "theorem_conditions", "goal", "goal_reached_t", "exit", "message",
            "ended_by", "setpoint_mode", "rate_hz", "clock", "loop", "monitors", "lost_vehicles", "links",
            "events", "ideal"]
    assert list(s) == keys
    assert s["steps"] == 0 and s["duration_s"] == 0.0 and s["min_pair_distance"] is None
    assert s["edges_lost"] == 0 and s["n_switches"] == 0 and s["monitors"] is None and s["clock"] == "wall"
    assert s["loop"]["ticks"] == 0 and s["loop"]["phase_ms_mean"] is None
    assert s["final_velocity_spread"] is None
    # the newest velocities read in any phase give the final velocity spread
    v3 = np.array([[1.0, 0, 0], [0, 0, 0], [0, 0, 0]])
    s = flight_summary(m, wall_s=1.0, theorem=None, flown=None, exit="aborted", message="x", ended_by="goal",
                       vehicle_clock=True, links=[], events=[], ideal=None, last_v3=v3)
    assert s["final_velocity_spread"] == pytest.approx(1.0) and s["clock"] == "vehicle" and s["ended_by"] is None


def test_the_bundled_mock_leaves_px4s_ports_alone_when_asked(monkeypatch):
    """FLEETCTL_MOCK_PORTS=any: never PX4 SITL's layout (14540.., 14550), even when it is free."""
    from fleetctl.runtime.mockproc import choose_ports

    monkeypatch.setenv("FLEETCTL_MOCK_PORTS", "any")
    for _ in range(20):
        lay = choose_ports(7)
        assert lay["api_base"] >= 20000 and lay["gcs"] != 14550, lay
        assert len({lay["api_base"], lay["gcs"], lay["local_base"], lay["gcs_local_base"]}) == 4


def test_the_bundled_mock_starts_on_new_ports_when_one_is_taken_before_it_binds(monkeypatch):
    """The ports are checked free, then bound by the mock: another process can take one in
    between. The first layout here has the mock's first local port (its end of vehicle 1's
    offboard link) taken by this test; the mock reports it
    cannot bind and start_mock tries a new layout (a real mock, real sockets)."""
    import socket

    from fleetctl.runtime import mockproc

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    base = taken.getsockname()[1]
    real, calls = mockproc.choose_ports, []

    def choose(n, px4_layout=True):
        calls.append(px4_layout)
        if len(calls) == 1:   # a layout whose first local port someone bound after the check
            return {"api_base": base - n - 2, "gcs": base - 1, "local_base": base, "gcs_local_base": base + n}
        return real(n, px4_layout=px4_layout)

    monkeypatch.setattr(mockproc, "choose_ports", choose)
    try:
        m = mockproc.start_mock(2, [[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]], timeout=60.0)
        try:
            assert calls == [True, False] and m.alive()
            assert all(abs(int(u.rsplit(":", 1)[1]) - base) > 2 for u in m.urls)
        finally:
            m.stop()
    finally:
        taken.close()
