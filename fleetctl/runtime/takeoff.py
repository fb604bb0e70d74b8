"""Arm, take off, hold, OFFBOARD: from the ground to a fleet that takes position setpoints.

ARM every vehicle (refused anywhere: disarm all, one-line error); NAV_TAKEOFF every
multicopter to its altitude of :func:`~fleetctl.runtime.plans.takeoff_plan` (param 7, AMSL
from its origin; rovers stay on the ground); wait until they are there; start the position
hold stream (:class:`~fleetctl.runtime.formup.RampedHold`); switch every vehicle to OFFBOARD
and confirm it from its HEARTBEAT. A refusal or timeout after the ARM lands the fleet first, and so
does a vehicle that disarms or that a failsafe takes to Land or Return on its way up.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fleetctl.errors import CommandRejected, LinkError
from fleetctl.link.mavlink import ACK_NAMES, CMD_ARM, CMD_TAKEOFF
from fleetctl.runtime import landing
from fleetctl.runtime.context import FleetStatus, FlightContext, Interrupted, wait
from fleetctl.runtime.formup import RampedHold
from fleetctl.runtime.plans import TakeoffPlan, takeoff_plan

ALTITUDE_TOL_M = 0.35   # airborne: within this of the take-off altitude [m]
#: PX4's MIS_TAKEOFF_ALT default [m]: NAV_TAKEOFF never goes lower than this above where the
#: vehicle armed ("Using minimum takeoff altitude"); a vehicle whose EKF origin sits high gets a
#: mission altitude that is less above its home, and PX4 takes it to this instead
PX4_MIN_TAKEOFF_ALT_M = 2.5
#: modes PX4's failsafes put a vehicle in; never part of a take-off
FAILSAFE_MODES = ("LAND", "RTL")
HOLD_BEFORE_OFFBOARD_S = 0.6  # setpoints stream this long (run clock) before the OFFBOARD switch


@dataclass(frozen=True, eq=False)
class Airborne:
    """Result of :func:`takeoff`: the plan it flew and the running hold streamer (form-up
    re-targets it)."""

    plan: TakeoffPlan
    hold: RampedHold


def takeoff(ctx: FlightContext, target_p: np.ndarray, alt: np.ndarray, formup: bool, status: FleetStatus,
            layer_offset: float = 0.0) -> Airborne:
    """Take the fleet up (see the module docstring). ``target_p`` (N, dim) mission positions,
    ``alt`` (N,) 2-D layer altitudes, ``formup``: whether movers fly to their positions.
    Writes ``status.arm_sent`` / ``status.in_offboard``. Raises CommandRejected / LinkError
    (vehicles made safe first) or Interrupted."""
    ctx.log.phase = "takeoff"
    N, link, fl, keys, rover = ctx.n, ctx.link, ctx.flight, ctx.keys, ctx.is_rover
    p3 = ctx.states.read().p3
    plan = takeoff_plan(p3, target_p, ctx.dim, alt, rover, formup, fl.layer_gap, fl.min_separation, layer_offset)
    final_z, layer = plan.final_z, plan.layer
    air = np.nonzero(~rover)[0]
    nrm = int(np.sum(~rover[plan.movers]))
    ctx.log.say(f"arming {N} vehicles"
                + (f"; take-off to {final_z[air].min():.1f}..{layer[air].max():.1f} m" if len(air) else "")
                + (f" ({nrm} fly to their mission positions in layers)" if nrm else "")
                + (f"; {int(rover.sum())} rover(s) stay on the ground" if rover.any() else ""))
    res = link.command(keys, CMD_ARM, (1,))
    status.arm_sent = any(r == 0 for r in res.values())
    bad = {k: r for k, r in res.items() if r != 0}
    if bad:
        landing.disarm_all(ctx)
        raise CommandRejected("arming refused by " + ", ".join(
            f"vehicle {ctx.name(k)} ({ACK_NAMES.get(r, r)}{ctx.why(k)})" for k, r in sorted(bad.items()))
            + "; all vehicles disarmed")
    status.arm_sent = True
    ctx.log.event("armed")
    if ctx.interrupt.count:  # Ctrl-C during arming: do not take off (the end sequence disarms)
        raise Interrupted()
    alt_amsl = []
    for i in range(N):
        og = ctx.tel(i).origin()
        alt_amsl.append(float("nan") if og is None else og.alt + (layer[i] - ctx.origin_enu[i, 2]))
    # one round for the fleet: sent one vehicle after another, a large fleet's last vehicles
    # got theirs seconds after arming (250 mock vehicles: 5 s), past PX4's auto-disarm
    nan = float("nan")
    res = link.command([keys[i] for i in air], CMD_TAKEOFF,
                       {keys[i]: (0, 0, 0, nan, nan, nan, alt_amsl[i]) for i in air})
    pending: dict[int, int | None] = {int(i): res[keys[i]] for i in air if res[keys[i]] != 0}
    if pending:
        landing.land_all(ctx, "takeoff refused")
        raise CommandRejected("take-off refused by " + ", ".join(
            f"vehicle {ctx.name(keys[i])} ({ACK_NAMES.get(r, r)}{ctx.why(keys[i])})" for i, r in sorted(pending.items()))
            + "; the fleet was landed")
    last = [p3]
    # where PX4 will take each one: its layer, or MIS_TAKEOFF_ALT above where it armed if that is
    # higher (the hold after take-off brings it to its layer)
    expect = layer.copy()
    expect[air] = np.maximum(layer[air], p3[air, 2] + PX4_MIN_TAKEOFF_ALT_M)

    disarmed: list = []
    failsafe: list = []
    acked = time.monotonic()

    def up():
        last[0] = ctx.states.read().p3
        # a vehicle that disarms on its way up (auto-disarm, a failsafe) will never get there:
        # a heartbeat received after the take-off was accepted (so sent after the ARM) says so
        heard = [i for i in air if (link.vehicles[keys[i]].heartbeat_wall or 0.0) > acked]
        disarmed[:] = [i for i in heard if not link.vehicles[keys[i]].armed]
        # nor will one that PX4 took out of the take-off into a failsafe's Land or Return (PX4
        # SITL booting beside six others lost its baro and compass data 2 s after arming, 25 Dec:
        # "Failsafe activated", AUTO.LAND on the ground, the others waiting out the timeout)
        failsafe[:] = [i for i in heard if link.vehicles[keys[i]].armed and link.vehicles[keys[i]].mode in FAILSAFE_MODES]
        return bool(disarmed) or bool(failsafe) or bool(np.all(_up(last[0][air, 2], layer[air], expect[air])))

    ok = wait(ctx, up, ctx.opts.takeoff_timeout_s)
    if ctx.interrupt.count:
        raise Interrupted()
    p3 = last[0]
    if disarmed:
        landing.land_all(ctx, "disarmed during take-off")
        raise LinkError(f"take-off: vehicle(s) {', '.join(ctx.name(keys[i]) for i in disarmed)} disarmed before "
                        f"reaching altitude{ctx.why(keys[disarmed[0]])}; the fleet was landed")
    if failsafe:
        modes = {link.vehicles[keys[i]].mode for i in failsafe}
        landing.land_all(ctx, "failsafe during take-off")
        raise LinkError(f"take-off: vehicle(s) {', '.join(ctx.name(keys[i]) for i in failsafe)} switched to "
                        f"{'/'.join(sorted(modes))} before reaching altitude (a failsafe{ctx.why(keys[failsafe[0]])}); "
                        "the fleet was landed")
    if not ok:
        low = [f"{ctx.name(keys[i])} ({p3[i, 2]:.2f} m of {layer[i]:.2f})" for i in air
               if not _up(p3[i, 2], layer[i], expect[i])]
        landing.land_all(ctx, "takeoff timeout")
        raise LinkError(f"take-off: vehicle(s) {', '.join(low)} did not reach altitude within "
                        f"{ctx.opts.takeoff_timeout_s:g} s; the fleet was landed")
    ctx.log.event("airborne" if len(air) else "armed on the ground")
    # setpoint stream (hold where we are), then OFFBOARD
    target = p3.copy()
    target[air, 2] = layer[air]
    hold = RampedHold(ctx, target, target)
    link.streamer = hold
    link.pump(ctx.clock.wall_timeout(HOLD_BEFORE_OFFBOARD_S))
    out = link.set_mode(keys, "OFFBOARD")
    bad = {k: s for k, s in out.items() if s != "ok"}
    if bad:
        link.streamer = None
        landing.land_all(ctx, "offboard rejected")
        raise CommandRejected("switch to OFFBOARD rejected: " + ", ".join(
            f"vehicle {ctx.name(k)} ({s}{ctx.why(k)})" for k, s in sorted(bad.items())) + "; the fleet was landed")
    ctx.log.phase = "offboard"
    status.in_offboard = True
    ctx.log.event("offboard")
    return Airborne(plan, hold)


def _up(z, layer, expect):
    """Airborne: altitude ``z`` [m] within ALTITUDE_TOL_M of the ``layer`` or between it and the
    altitude PX4's minimum take-off gives (``expect``)."""
    return (z > layer - ALTITUDE_TOL_M) & (z < np.maximum(layer, expect) + ALTITUDE_TOL_M)
