"""Preflight: which vehicles fly, where their frames are, whether they and the mission are fit.

Steps, each returning what the next needs:

1. :func:`discover`: wait for the fleet's HEARTBEATs (the error names the silent links),
   give each agent a vehicle of its kind (:func:`match_kinds`); returns the keys.
2. :func:`locate`: request the streams the loop needs (SET_MESSAGE_INTERVAL; the rest down)
   and the origin messages, wait for positions and origins, compute each vehicle's
   ``origin_enu`` in the mission frame (:mod:`fleetctl.link.frames`), put disarmed vehicles
   that cannot arm in their mode in Hold (:func:`hold_unarmable`), wait for vehicles whose
   prearm checks still fail (a PX4 that has just booted, :func:`wait_prearm`), refuse vehicles
   that are not armable or already armed; returns (origin_enu, reference point).
3. :func:`prepare`: the state the law starts from (the mission's initial positions when the
   fleet forms up there, else where it is), the rover form-up check, the theorem checks of
   ``fleetctl check`` on that state; returns :class:`Preflight`.
4. :func:`ready`: the record header and the controller, warmed up (returned).
5. :func:`require_theorems`: refuse when a theorem condition fails, unless ``--force``.

The steps take the vehicles from the context, so a single-vehicle agent runs them with one
key. :func:`check_theorems` is also what the outer loop runs on the measured state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleetctl import metrics
from fleetctl.errors import FleetctlError, LinkError, SafetyAbort
from fleetctl.link import frames
from fleetctl.link.base import ROVER_TYPES
from fleetctl.link.mavlink import default_stream_rates
from fleetctl.runtime.clock import VehicleClock
from fleetctl.runtime.context import FlightContext, Interrupted, wait
from fleetctl.runtime.law import flight_controller
from fleetctl.runtime.plans import rover_formup_conflict
from fleetctl.state import FleetState
from fleetctl.theory import Monitor, check_mission

MSG_LOCAL_POSITION_NED = 32
MSG_GPS_GLOBAL_ORIGIN = 49
MSG_HOME_POSITION = 242
ROVER_FORMUP_SLACK_M = 0.3  # rovers' tracking slack on top of min_separation
TRUTH_HZ_MAX = 20.0         # ground truth at the loop rate, at most this (records only)


@dataclass(frozen=True, eq=False)
class Preflight:
    """What preflight established (arrays in agent order).

    Attributes:
        target_p: (N, dim) [m] where the law starts: the mission's initial positions with
            form-up, else the measured positions. target_v: (N, dim) [m/s] initial velocities
            (zero without form-up).
        formup: the fleet forms up at ``target_p`` first.
        alt: (N,) 2-D layer altitudes [m] (rovers 0).
        start: the FleetState the law starts from (target_p, zero velocities).
        theorem: ``fleetctl check``'s report on ``start`` (dict) or None.
    """

    target_p: np.ndarray
    target_v: np.ndarray
    formup: bool
    alt: np.ndarray
    start: FleetState
    theorem: dict | None


def match_kinds(ctx: FlightContext, keys) -> list:
    """The vehicle of each agent: agents of each kind (quad, rover) take the discovered
    vehicles of that kind (HEARTBEAT type) in (link, sysid) order; extra vehicles are
    ignored. A fleet without enough vehicles of a kind is a one-line LinkError."""
    is_rover = ctx.is_rover
    rover = [ctx.link.vehicles[k].vehicle_type in ROVER_TYPES for k in keys]
    pools = {True: [k for k, r in zip(keys, rover) if r], False: [k for k, r in zip(keys, rover) if not r]}
    need = {True: int(is_rover.sum()), False: int((~is_rover).sum())}
    if any(len(pools[r]) < need[r] for r in (True, False)):
        def have(r, what):
            ks = pools[r]
            ids = f" (sysid {', '.join(ctx.name(k) for k in ks[:8])}{' ...' if len(ks) > 8 else ''})" if ks else ""
            return f"{len(ks)} {what}{ids}"
        raise LinkError(f"the mission has {need[False]} multicopter(s) and {need[True]} rover(s); "
                        f"the vehicles found are {have(False, 'multicopter(s)')} and {have(True, 'rover(s)')}")
    nxt = {True: iter(pools[True]), False: iter(pools[False])}
    chosen = [next(nxt[bool(r)]) for r in is_rover]
    extra = [k for k in keys if k not in set(chosen)]
    if extra:
        ctx.log.event("extra vehicles ignored", detail=[ctx.name(k) for k in extra])
    return chosen


def discover(ctx: FlightContext) -> list:
    """Wait (``--wait``) for N vehicles on the links; the matched keys in agent order."""
    link, o, N = ctx.link, ctx.opts, ctx.n
    ctx.log.say(f"waiting for {N} vehicles on {len(link.specs)} link(s)")
    keys = link.discover(N, timeout=o.wait_s)
    if len(keys) < N:
        heard = {k.link for k in keys}
        silent = [s.url for i, s in enumerate(link.specs) if i not in heard]
        got = ", ".join(ctx.name(k) for k in keys) or "none"
        hint = f"; nothing heard on {', '.join(silent[:6])}{' ...' if len(silent) > 6 else ''}" if silent else ""
        raise LinkError(f"waited {o.wait_s:g} s for {N} vehicles, heard {len(keys)} (sysid {got}){hint}")
    return match_kinds(ctx, keys)


def local_origins(ctx: FlightContext, ref):
    """(origin_enu (N, 3) [m], ref): ``flight.origins`` when given, else every vehicle's
    geodetic origin relative to ``ref`` (default: vehicle 1's origin)."""
    fl, N = ctx.flight, ctx.n
    if fl.origins is not None:
        og = np.zeros((N, 3))
        for i, o_ in enumerate(fl.origins):
            og[i, : min(3, len(o_))] = o_[:3]
        return og, ref
    if ref is None:
        ref = ctx.tel(0).origin()
    return np.array([frames.origin_enu_from_geo(ref, ctx.tel(i).origin()) for i in range(N)]), ref


def locate(ctx: FlightContext):
    """Streams, positions, origins, health (see the module docstring). Returns (origin_enu
    (N, 3) [m], ref GeoPoint or None)."""
    link, keys, N = ctx.link, list(ctx.keys), ctx.n
    if ctx.opts.streams == "tuned":
        # ground truth (HIL_STATE_QUATERNION) from simulators that have it, for the records
        link.request_streams(keys, default_stream_rates(ctx.rate_hz, truth_hz=min(ctx.rate_hz, TRUTH_HZ_MAX)))
    else:  # PX4's own onboard rates (benchmark baseline): only make sure positions stream
        link.request_streams(keys, {MSG_LOCAL_POSITION_NED: 30.0})
    link.request_message(keys, MSG_GPS_GLOBAL_ORIGIN)
    link.request_message(keys, MSG_HOME_POSITION)
    need_origin = ctx.flight.origins is None
    ok = wait(ctx, lambda: all(ctx.tel(i).position_valid and (not need_origin or ctx.tel(i).origin() is not None)
                               for i in range(N)), 10.0 * max(ctx.clock.speed, 1))
    if ctx.interrupt.count:
        raise Interrupted()
    if not ok:
        bad = [ctx.name(k) for i, k in enumerate(keys) if not ctx.tel(i).position_valid]
        if bad:
            raise LinkError(f"no valid local position from vehicle(s) {', '.join(bad)} (LOCAL_POSITION_NED)")
        bad = [ctx.name(k) for i, k in enumerate(keys) if ctx.tel(i).origin() is None]
        raise LinkError(f"no local-frame origin from vehicle(s) {', '.join(bad)} (GPS_GLOBAL_ORIGIN / HOME_POSITION); "
                        "declare flight.origins in the mission for vehicles without GPS")
    origin_enu, ref = local_origins(ctx, ctx.ref)
    hold_unarmable(ctx)
    wait_prearm(ctx)
    problems = []
    for i, k in enumerate(keys):
        t = ctx.tel(i)
        if t.armable is False:
            problems.append(f"vehicle {ctx.name(k)} not armable in {t.mode} (prearm checks failing{ctx.why(k)})")
        if t.armed:
            problems.append(f"vehicle {ctx.name(k)} is already armed")
    if problems:
        raise LinkError("preflight: " + "; ".join(problems))
    return origin_enu, ref


#: how long preflight waits for prearm checks that still fail [s, run clock]: PX4 SITL reports
#: "Ready for takeoff" 4-10 s after boot, its EKF origin first (px4-sitl README; on 25 Dec two
#: `fleetctl run`s started as `px4-sitl/start 7` returned were refused at once before this wait)
PREARM_WAIT_S = 20.0


def wait_prearm(ctx: FlightContext, timeout_s: float = PREARM_WAIT_S) -> list:
    """Wait up to ``timeout_s`` on the run clock for every disarmed vehicle whose prearm bit is
    clear (``armable is False``: PX4 booting, EKF2 not yet aligned) to become armable; one event
    names them and PX4's reason. Returns the keys still not armable (:func:`locate` refuses
    them). Ctrl-C ends the wait (Interrupted)."""
    def unready():
        return [k for i, k in enumerate(ctx.keys) if ctx.tel(i).armable is False and not ctx.tel(i).armed]

    first = unready()
    if not first:
        return []
    ctx.log.event("waiting for prearm checks",
                  detail={ctx.name(k): (ctx.why(k)[2:] or "prearm bit clear") for k in first})
    wait(ctx, lambda: not unready(), timeout_s * max(ctx.clock.speed, 1))
    if ctx.interrupt.count:
        raise Interrupted()
    return unready()


def hold_unarmable(ctx: FlightContext, timeout_s: float = 3.0) -> list:
    """Put in Hold every disarmed vehicle that cannot arm in its current mode (prearm bit clear)
    and is not in Hold; returns their keys.

    After a disarm PX4 returns to the last mode the user chose that does not prevent arming:
    after an offboard-loss failsafe landing that is OFFBOARD, where it refuses to arm without a
    setpoint stream (prearm bit clear, ARM TEMPORARILY_REJECTED). PX4 allows any mode change
    while disarmed, and Hold is where it sits after a normal landing (where ``run`` arms), so
    such a vehicle goes to Hold first; then its prearm bit is read again (the next SYS_STATUS,
    up to ``timeout_s`` on the run clock; before deciding, the first SYS_STATUS of every
    vehicle is waited for as long). A vehicle that still cannot arm is refused by
    :func:`locate` as before."""
    link = ctx.link
    # the prearm bit comes with SYS_STATUS (1 Hz once the streams are set): decide on it, not
    # on its absence (a vehicle that just disarmed may not have sent one yet)
    wait(ctx, lambda: all(ctx.tel(i).armable is not None for i in range(len(ctx.keys))),
         timeout_s * max(ctx.clock.speed, 1))
    stuck = [k for i, k in enumerate(ctx.keys)
             if ctx.tel(i).armable is False and not ctx.tel(i).armed and ctx.tel(i).mode != "HOLD"]
    if not stuck:
        return []
    ctx.log.event("not armable in its mode: to Hold first", detail={ctx.name(k): link.vehicles[k].mode for k in stuck})
    res = link.set_mode(stuck, "HOLD")
    t0 = ctx.clock.now()
    ok = [k for k in stuck if res.get(k) == "ok"]
    wait(ctx, lambda: all(link.vehicles[k].sys_status_t > t0 and link.vehicles[k].armable for k in ok),
         timeout_s * max(ctx.clock.speed, 1))
    if ctx.interrupt.count:
        raise Interrupted()
    return stuck


def check_theorems(ctx: FlightContext, state) -> dict | None:
    """``fleetctl check`` on ``state``; None when unavailable or when the checker itself
    fails (an event says so: another part's bug must not crash a flight)."""
    try:
        return check_mission(ctx.mission, state).to_dict()
    except FleetctlError:
        raise
    except Exception as e:
        ctx.log.event("theorem check failed to run", detail=f"{type(e).__name__}: {e}")
        return None


def check_rover_formup(ctx: FlightContext, p3: np.ndarray, target_p: np.ndarray) -> None:
    """Rovers form up on the ground, all at once, in straight lines at ``formup_speed``
    (multicopters use altitude layers; rovers cannot). Refuse (SafetyAbort) before arming
    when two rovers would pass closer than ``min_separation`` + 0.3 m (tracking slack)."""
    ri = np.nonzero(ctx.is_rover)[0]
    fl = ctx.flight
    d, a, b = rover_formup_conflict(p3[ri, :2], frames.lift(target_p, ctx.dim, 0.0)[ri, :2], float(fl.formup_speed))
    need = float(fl.min_separation) + ROVER_FORMUP_SLACK_M
    if d < need:
        a, b = sorted((int(ri[a]), int(ri[b])))
        raise SafetyAbort(f"rover form-up: rovers {ctx.name(ctx.keys[a])} and {ctx.name(ctx.keys[b])} would pass "
                          f"within {d:.2f} m of each other driving to their mission positions (need "
                          f"{need:.2f} m); place them nearer their mission positions, or use --formup skip")


def warm_up(mission, state):
    """Build the controller and run every per-tick function once before arming: the laws
    are numba-compiled on first call (about a second), which must not happen mid-flight
    where it would starve the setpoint stream past COM_OF_LOSS_T."""
    ctrl = flight_controller(mission).warm_up(state)
    topo = ctrl.update_topology(ctrl.init_topology(state), state)
    u = ctrl.inputs(state, topo, ctrl.leader(float(state.t)))
    Monitor.from_controller(ctrl, mission).update(state, topo, u)
    metrics.connectivity(state.p, ctrl.radius)
    return ctrl


def prepare(ctx: FlightContext) -> Preflight:
    """Start state, rover form-up check, theorem report (see the module docstring). ``ctx``
    has the vehicles and their origins."""
    from fleetctl.mission.sampling import initial_state

    mission, fl, N, dim = ctx.mission, ctx.flight, ctx.n, ctx.dim
    p3 = ctx.states.read().p3
    formup = mission.model.agents.initial.position is not None and ctx.opts.formup != "skip"
    if formup:
        st, _ = initial_state(mission, np.random.default_rng(mission.model.seed))
        target_p, target_v = np.asarray(st.p, float), np.asarray(st.v, float)
    else:
        target_p, target_v = frames.flatten(p3, dim), np.zeros((N, dim))
    alt = frames.layer_altitudes(N, fl.altitude, fl.altitude_stagger)
    alt[ctx.is_rover] = 0.0  # rovers drive on the ground (their own origin's height)
    if formup and ctx.is_rover.any():
        check_rover_formup(ctx, p3, target_p)
    start = FleetState(0.0, target_p.copy(), np.zeros((N, dim)))
    return Preflight(target_p, target_v, formup, alt, start, check_theorems(ctx, start))


def ready(ctx: FlightContext, pre: Preflight):
    """Record header, controller warm-up on the start state, event "vehicles ready".
    Returns the controller."""
    mission, fl, ref = ctx.mission, ctx.flight, ctx.ref
    link = ctx.link
    vehicles = [{"index": i, "link": link.specs[k.link].url, "sysid": k.sysid,
                 "origin_enu": ctx.origin_enu[i].round(4).tolist()} for i, k in enumerate(ctx.keys)]
    extra = {}
    if getattr(link, "named_networks", False):
        # several MAVLink networks: each vehicle is (network, sysid), its fleet-wide number
        # offset + sysid; each network's packets are in its own tlog
        from fleetctl.runtime.session import tlog_name

        for v, k in zip(vehicles, ctx.keys):
            v["network"] = link.network(k).name
            v["vehicle"] = link.vehicle_number(k)
        extra["networks"] = [{"name": n.name, "offset": n.offset, "tlog": tlog_name(n.name),
                              "links": [s.url for s in n.specs]} for n in link.networks]
    ctx.rec.header(mission=mission.to_dict(), mission_path=str(mission.source),
                   vehicles=vehicles,
                   setpoint_mode=fl.setpoint_mode, rate_hz=ctx.rate_hz,
                   reference=None if ref is None else [ref.lat, ref.lon, ref.alt],
                   clock="vehicle" if isinstance(ctx.clock, VehicleClock) else "wall", **extra)
    ctrl = warm_up(mission, pre.start)
    ctx.log.event("vehicles ready", detail={"sysids": ctx.sysids, "links": len(ctx.link.specs)})
    return ctrl


def require_theorems(ctx: FlightContext, theorem: dict | None) -> None:
    """Refuse (SafetyAbort) when a theorem condition fails on the start state, unless
    ``--force`` (then an event says so)."""
    if theorem is None or theorem.get("all_hold", True):
        return
    failed = [c.get("name", "?") for c in theorem.get("conditions", []) if c.get("holds") is False]
    msg = f"theorem conditions do not hold for the initial state: {', '.join(failed) or 'see fleetctl check'}"
    if not ctx.opts.force:
        from fleetctl.certify import refusal_hint

        raise SafetyAbort(msg + refusal_hint(ctx.mission) + " (use --force to fly anyway)")
    ctx.log.event("theorem conditions fail, flying anyway (--force)", detail=failed)
