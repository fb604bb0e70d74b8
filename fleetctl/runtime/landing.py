"""The end of a flight: Hold, then Land (or Return); rovers Hold and disarm; confirmed.

- :func:`end_flight`: the normal end (after the outer loop, a policy, a signal or an abort):
  multicopters near a rover first fly aside (:func:`clear_landing_spots`), every live vehicle
  goes to HOLD (confirmed), optionally holds ``hold_s``, then multicopters LAND (``end_action:
  return``: RTL) and rovers disarm where they are; waits until every live vehicle reports
  disarmed (disarms explicitly what sits landed but armed). Lost vehicles get one unconfirmed
  LAND and are not waited for. A second Ctrl-C skips the wait.
- :func:`land_all`: the short path when take-off fails half way.
- :func:`disarm_all`: everybody on the ground disarmed, confirmed from heartbeats.
- :func:`end_after`: what a flight that raised means (exit, message, error to re-raise), after
  landing what is in the air: the one ending shared by ``run`` and ``agent``.

Only the vehicles still alive (:class:`~fleetctl.runtime.context.FleetStatus`) are waited
for; the phases that fail call these after making nothing worse.
"""

from __future__ import annotations

import time

import numpy as np

from fleetctl.errors import FleetctlError
from fleetctl.link.mavlink import CMD_ARM, CMD_LAND, CMD_RTL
from fleetctl.runtime.context import Abort, FleetStatus, FlightContext, Interrupted, wait
from fleetctl.runtime.formup import RampedHold, fly_to
from fleetctl.runtime.plans import landing_spots

LANDING_CLEARANCE_EXTRA_M = 1.0   # multicopters land this much beyond min_separation from rovers
CLEAR_TIMEOUT_S = 20.0            # run clock, for the landing-spot moves
ON_GROUND = 1                     # MAV_LANDED_STATE_ON_GROUND


def end_flight(ctx: FlightContext, status: FleetStatus, hold_s: float = 0.0) -> str:
    """End the flight (see the module docstring). Returns a message for what could not be
    confirmed ("" when every live vehicle landed and disarmed, or nothing was waited for).

    Only live vehicles are commanded with retries and confirmation: a lost one cannot answer,
    and waiting for it (3 s for a HOLD heartbeat, 2 s of LAND retries, a second DO_SET_MODE
    round) delayed the landing of the others by several seconds on PX4. A lost vehicle gets
    one unconfirmed LAND (it may still hear us) and is left to its own failsafe."""
    ctx.log.phase = "landing"
    link, log = ctx.link, ctx.log
    if not ctx.keys:
        link.streamer = None
        return ""
    clear_landing_spots(ctx, status)
    link.streamer = None
    alive = status.alive_mask(ctx.n)
    live = [k for i, k in enumerate(ctx.keys) if alive[i]]
    lost = [k for i, k in enumerate(ctx.keys) if not alive[i]]
    res = link.set_mode(live, "HOLD") if live else {}
    bad = [ctx.name(k) for k, s in res.items() if s != "ok"]
    if bad:
        log.event("hold not confirmed", detail=bad)
    if hold_s > 0:
        wait(ctx, lambda: False, hold_s, allow_interrupt=False)
    air, ground = ctx.by_kind()
    air_live, ground_live = [k for k in air if k in live], [k for k in ground if k in live]
    if ground_live:  # rovers stop where they are (Hold) and disarm; they do not drive back
        link.command(ground_live, CMD_ARM, (0,))
    cmd = CMD_RTL if ctx.flight.end_action == "return" else CMD_LAND
    if air_live:
        res = link.command(air_live, cmd)
        bad = [ctx.name(k) for k, r in res.items() if r != 0]
        if bad:
            log.event("land command not accepted", detail=bad)
            link.set_mode([k for k in air_live if res[k] != 0], "LAND")
        log.event("landing" if cmd == CMD_LAND else "returning")
    else:
        log.event("stopping")
    lost_air = [k for k in air if k in lost]
    if lost_air:
        link.command(lost_air, CMD_LAND, retries=0, timeout=0.1)
        log.event("lost vehicles told to land (unconfirmed)", detail=[ctx.name(k) for k in lost_air])
    seen = ctx.interrupt.count

    def down():
        return all(not link.vehicles[k].armed for k in live)

    ok = wait(ctx, lambda: down() or ctx.interrupt.count > seen, ctx.opts.land_timeout_s, allow_interrupt=False)
    if ctx.interrupt.count > seen:
        log.event("not waiting for landings (second interrupt)")
        return ""
    if not ok:
        # landed but still armed? disarm explicitly; still flying: report
        flying = [k for k in live if link.vehicles[k].armed]
        on_ground = [k for k in flying if link.vehicles[k].landed_state == ON_GROUND]
        if on_ground:
            link.command(on_ground, CMD_ARM, (0,))
        still = [ctx.name(k) for k in live if link.vehicles[k].armed]
        if still:
            log.event("landing not confirmed", detail=still)
            return f"landing not confirmed for {', '.join(still)}"
    log.event("landed and disarmed")
    return ""


def clear_landing_spots(ctx: FlightContext, status: FleetStatus) -> None:
    """Mixed fleets: a multicopter must not land on a rover. Multicopters within
    ``min_separation`` + 1 m (horizontally) of a rover first fly sideways, at their altitude,
    to :func:`~fleetctl.runtime.plans.landing_spots` (position setpoints in offboard, up to
    20 s on the run clock); rovers hold still meanwhile. No-op without rovers or before
    OFFBOARD."""
    rover = ctx.is_rover
    if not rover.any() or not (~rover).any() or not status.in_offboard:
        return
    alive = status.alive_mask(ctx.n)
    p3 = ctx.states.read().p3
    if not (rover & alive).any() or not (~rover & alive).any():
        return
    clear = float(ctx.flight.min_separation) + LANDING_CLEARANCE_EXTRA_M
    plan = landing_spots(p3, rover, alive, clear)
    sysids = ctx.sysids
    if plan.stuck:
        ctx.log.event("no clear landing spot near a rover", detail=[sysids[i] for i in plan.stuck])
    if not plan.moved:
        return
    ctx.log.event("clearing landing spots above rovers", detail=[sysids[i] for i in plan.moved])
    hold = RampedHold(ctx, p3, p3, speed=float(ctx.flight.formup_speed), idx=np.nonzero(alive)[0])
    ctx.link.streamer = hold
    seen = ctx.interrupt.count
    ok, _ = fly_to(ctx, hold, plan.target, CLEAR_TIMEOUT_S, which=plan.moved, horizontal=True,
                   allow_interrupt=False, until=lambda: ctx.interrupt.count > seen)
    if not ok or ctx.interrupt.count > seen:
        ctx.log.event("landing spots not cleared", detail=[sysids[i] for i in plan.moved])


def land_all(ctx: FlightContext, why: str) -> None:
    """Stop streaming, HOLD (1 s), rovers disarm, multicopters LAND; wait until all disarmed."""
    link = ctx.link
    link.streamer = None
    ctx.log.event("landing the fleet", detail=why)
    keys = list(ctx.keys)
    link.set_mode(keys, "HOLD", timeout=1.0)
    air, ground = ctx.by_kind()
    if ground:
        link.command(ground, CMD_ARM, (0,))
    if air:
        link.command(air, CMD_LAND)
    wait(ctx, lambda: all(not link.vehicles[k].armed for k in keys), ctx.opts.land_timeout_s, allow_interrupt=False)


def disarm_all(ctx: FlightContext) -> None:
    """Disarm every vehicle (on the ground), confirmed from heartbeats. The heartbeat may
    not show an arm that was just accepted yet, so all vehicles are told."""
    link = ctx.link
    keys = list(ctx.keys)
    t0 = time.monotonic()
    link.command(keys, CMD_ARM, (0,))
    ok = link.wait_for(lambda: all(not link.vehicles[k].armed and link.vehicles[k].heartbeat_wall > t0
                                   for k in keys), 5.0)
    if not ok:
        ctx.log.event("disarm not confirmed", detail=[ctx.name(k) for k in keys if link.vehicles[k].armed])


def end_after(e: BaseException, land, in_the_air, signame: str | None, log,
              land_on_error: bool = True) -> tuple[str, str, BaseException | None]:
    """The end of a flight whose phases raised ``e``: lands what is in the air and says how the
    flight ended. Returns ``(exit, message, err)``; ``err`` is the exception the caller re-raises
    after writing its summary (None for a signal or an abort, which are outcomes, not errors).

    Args:
        e: what the phases raised: :class:`Interrupted` (a signal, ``signame``), :class:`Abort`
            (a phase could not go on safely; logged as an "abort" event), a FleetctlError (a
            one-line failure; landed only with ``land_on_error``: ``run``'s take-off already made
            its vehicles safe), anything else (a bug: landed, never hidden).
        land: ``() -> str``, ends the flight (:func:`end_flight` bound to its context); its
            message is appended.
        in_the_air: ``() -> bool``, whether anything may be flying (armed or arming).
    """
    if isinstance(e, Interrupted):
        exit, message, err = "interrupted", f"interrupted by {signame}", None
    elif isinstance(e, Abort):
        exit, message, err = "aborted", str(e), None
        log.event("abort", detail=str(e))
    elif isinstance(e, FleetctlError):
        exit, message, err = "aborted", str(e), e
        if land_on_error:
            try:
                if in_the_air():
                    land()
            except Exception:
                pass
        return exit, message, err
    else:
        exit, message, err = "aborted", f"{type(e).__name__}: {e}", e
    if err is None:  # a signal or an abort: a landing that fails is the error to report
        if in_the_air():
            message = join_messages(message, land())
        return exit, message, err
    try:
        if in_the_air():
            message = join_messages(message, land())
    except Exception:
        pass
    return exit, message, err


def join_messages(message: str, more: str) -> str:
    """``message; more`` (either may be empty)."""
    return "; ".join(x for x in (message, more) if x)
