"""``fleetctl run``: fly a mission over MAVLink with the distributed law as the outer loop.

:func:`run_mission` is what the CLI calls and what the tests call. It is the sequence of the
phases, each a module of its own that takes what it needs and returns what the next needs:

1. open (:mod:`~fleetctl.runtime.session`): output directory, the bundled mock (without
   ``--connect``), the run clock, tlog and record writers, the links.
2. preflight (:mod:`~fleetctl.runtime.preflight`): discover the vehicles and match their
   kinds, locate their local-frame origins and check their health, then the start state,
   the rover form-up check, the theorem checks, record header, controller warm-up; refuse
   when a theorem condition fails (unless ``force``).
3. take-off (:mod:`~fleetctl.runtime.takeoff`): ARM, NAV_TAKEOFF to per-vehicle layers
   (:mod:`~fleetctl.runtime.plans`), position hold, OFFBOARD.
4. form-up (:mod:`~fleetctl.runtime.formup`): level in layers to the mission (x, y), then
   vertical to the mission altitude.
5. the outer loop (:mod:`~fleetctl.runtime.loop`) at ``flight.rate_hz``: state -> law ->
   setpoint shaping -> setpoints -> monitors -> observers -> goal / policy.
6. end (:mod:`~fleetctl.runtime.landing`): Hold, then Land (or Return); rovers Hold and
   disarm; no multicopter lands on a rover; confirmed from telemetry.

Whatever happens, the vehicles are left safe and the summary is written
(:mod:`~fleetctl.runtime.summary`): a signal at any point (first: stop and land; second: do
not wait for the landings), a policy or form-up abort (land the fleet), a link or command
failure (the phase made the fleet safe first, then :class:`~fleetctl.errors.LinkError`), a bug
mid-flight (land what is flying, then re-raise).

Exit: ``success`` (0), ``aborted`` by a safety policy (3), ``interrupted`` (130); link and
command failures raise :class:`~fleetctl.errors.LinkError` (1) after making the vehicles safe.
"""

from __future__ import annotations

import json
import os
import time

from fleetctl.jsonutil import json_safe
from fleetctl.runtime import preflight
from fleetctl.runtime.context import EventLog, FleetStatus, Interrupt, Interrupted, agent_kinds
from fleetctl.runtime.figures import flight_figures
from fleetctl.runtime.formup import formup
from fleetctl.runtime.landing import end_after, end_flight, join_messages
from fleetctl.runtime.live import LiveView
from fleetctl.runtime.loop import OuterLoop, collect_garbage_before_arming
from fleetctl.runtime.options import EXIT_CODES, RunOptions, RunResult
from fleetctl.runtime.session import Session
from fleetctl.runtime.summary import compare_ideal, flight_summary, ideal_line, link_stats
from fleetctl.runtime.takeoff import takeoff

__all__ = ["EXIT_CODES", "RunOptions", "RunResult", "run_mission"]

HOLD_ALL_S = 3.0  # policy hold-all: every vehicle holds this long before the end sequence


def _fly(loop: OuterLoop):
    """The outer loop, under cProfile when FLEETCTL_PROFILE_LOOP names an output file."""
    path = os.environ.get("FLEETCTL_PROFILE_LOOP")
    if not path:
        return loop.run()
    import cProfile

    prof = cProfile.Profile()
    try:
        return prof.runcall(loop.run)
    finally:
        prof.dump_stats(path)


def watch_summary(session: Session, figures: dict | None) -> dict:
    """summary.json's keys of the watching tools: ``mirror`` (per ground-station mirror: URL,
    packets, commands forwarded / dropped by name), ``mirror_warnings``, ``foxglove`` (URL,
    clients, ticks published / skipped) and ``figures`` (files, wall time), null when off."""
    link = session.link
    ms = None if link is None or not link.mirrors else link.mirrors
    return {"mirror": None if ms is None else ms.summary(),
            "mirror_warnings": [] if ms is None else list(ms.warnings),
            "foxglove": None if session.foxglove is None else session.foxglove.summary(),
            "figures": figures}


def run_mission(mission, opts: RunOptions | None = None) -> RunResult:
    """Fly ``mission`` (see the module docstring). Returns a :class:`RunResult`; raises
    FleetctlError subclasses (one-line messages) for failures before or during take-off, after
    making the vehicles safe. SIGINT/SIGTERM are the flight's (:class:`Interrupt`) until the
    summary is written and the session closed, and are given back as they were found whatever
    happens."""
    with Interrupt() as interrupt:
        return _run_mission(mission, opts or RunOptions(), interrupt)


def _run_mission(mission, opts: RunOptions, interrupt: Interrupt) -> RunResult:
    wall0 = time.monotonic()
    view = LiveView(opts.live)
    log = EventLog(view)
    session, status = Session(), FleetStatus()
    ctx = pre = loop = flown = None
    exit, message, ended_by = None, "", None
    view.start()
    err = None

    def in_the_air() -> bool:
        return (ctx is not None and bool(ctx.keys)
                and (status.arm_sent or any(ctx.link.vehicles[k].armed for k in ctx.keys)))

    try:
        ctx = session.open(mission, opts, log, interrupt, agent_kinds(mission))
        ctx = ctx.with_vehicles(preflight.discover(ctx))
        ctx = ctx.with_origins(*preflight.locate(ctx))
        pre = preflight.prepare(ctx)
        ctrl = preflight.ready(ctx, pre)
        preflight.require_theorems(ctx, pre.theorem)
        collect_garbage_before_arming()
        if interrupt.count:
            raise Interrupted()
        air = takeoff(ctx, pre.target_p, pre.alt, pre.formup, status)
        formup(ctx, air.hold, pre.target_p, air.plan.final_z, air.plan.movers, settle_at_target=pre.formup)
        loop = OuterLoop(ctx, pre, ctrl, air.plan.final_z, status)
        flown = _fly(loop)
        exit, message, ended_by = flown.exit, flown.message, flown.ended_by
        hold = HOLD_ALL_S if exit == "aborted" and flown.policy == "hold-all" else 0.0
        message = join_messages(message, end_flight(ctx, status, hold_s=hold))
    except BaseException as e:  # a signal, an abort, a failure or a bug: land what flies, then report
        exit, message, err = end_after(e, lambda: end_flight(ctx, status), in_the_air, interrupt.signame, log,
                                       land_on_error=False)
    finally:
        view.stop()
        try:
            if flown is None and loop is not None:
                flown = loop.outcome()  # an error mid-flight: what was flown until then
            truth_n = 0 if ctx is None or not ctx.keys else sum(
                1 for i in range(len(ctx.keys)) if getattr(ctx.tel(i), "truth_geo", None) is not None)
            ideal_run: list = []
            ideal = compare_ideal(mission, flown, keep=ideal_run)
            figures = None
            if session.out is not None and opts.figures and flown is not None and len(flown.hist_t) >= 2:
                figures = flight_figures(mission, session.out, session.rec, log, ideal=ideal,
                                         ideal_result=ideal_run[0] if ideal_run else None,
                                         min_physical=flown.stats.min_phys)
            summ = flight_summary(
                mission, wall_s=time.monotonic() - wall0, theorem=None if pre is None else pre.theorem,
                flown=flown, exit=exit, message=message, ended_by=ended_by, vehicle_clock=session.vehicle_clock,
                links=[] if ctx is None else link_stats(ctx, status.alive_mask(ctx.n), None if flown is None
                                                        else flown.watchdog),
                events=log.events, ideal=ideal,
                last_v3=None if ctx is None or ctx.states is None or ctx.states.latest is None
                else ctx.states.latest.v3, truth_vehicles=truth_n)
            line = ideal_line(ideal)
            if line:
                view.log(line)
            summ.update(watch_summary(session, figures))
            if session.out is not None:
                (session.out / "summary.json").write_text(json.dumps(json_safe(summ), indent=2, allow_nan=False))
        except Exception as e:  # pragma: no cover - never hide the real error
            summ = {"error": f"summary failed: {type(e).__name__}: {e}"}
        session.close(round(log.mt(), 4), exit or "aborted")
    if err is not None:
        raise err
    return RunResult(exit, EXIT_CODES[exit], summ, session.out, message)
