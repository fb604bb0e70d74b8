"""summary.json of a flight: ``fleetctl sim``'s keys from flown telemetry, plus run-only keys.

:func:`flight_summary` takes what the phases returned (preflight's theorem report, the outer
loop's :class:`~fleetctl.runtime.loop.LoopOutcome`, or None when the flight never got there)
and computes every key from those explicit inputs: the common keys with the one summary builder
(:func:`fleetctl.sim.summary.build_summary`, the definitions ``fleetctl sim`` and the compiled
engine use) from the figures the outer loop fed :class:`~fleetctl.runtime.stats.FleetStats`
and the last tick's state of the vehicles still flying. :func:`compare_ideal` runs
``fleetctl sim`` from the flown initial state for the ``ideal`` key.
"""

from __future__ import annotations

import math

import numpy as np

from fleetctl.link import frames
from fleetctl.sim.summary import RUN_KEYS, build_summary
from fleetctl.state import FleetState


def _finite(x):
    return None if not math.isfinite(x) else x


def link_stats(ctx, alive: np.ndarray, watchdog) -> list:
    """Per vehicle (agent order): sysid, link, packets and loss, liveness, the largest
    telemetry age seen while alive [s], mode, armed."""
    out = []
    for i in range(len(ctx.keys)):
        t = ctx.tel(i)
        out.append({"sysid": t.key.sysid, "link": t.link_url, "rx_packets": t.rx_packets, "rx_lost": t.rx_lost,
                    "loss_ratio": round(t.loss_ratio, 4), "tx_packets": t.tx_packets, "alive": bool(alive[i]),
                    "max_telemetry_age_s": None if watchdog is None else round(float(watchdog.max_age[i]), 4),
                    "mode": t.mode, "armed": t.armed})
    return out


def flight_summary(mission, *, wall_s: float, theorem, flown, exit: str | None, message: str,
                   ended_by: str | None, vehicle_clock: bool, links: list, events: list, ideal,
                   last_v3: np.ndarray | None) -> dict:
    """The summary dict.

    Args:
        mission: the mission flown. wall_s: wall time of the whole run [s].
        theorem: preflight's theorem report or None. flown: LoopOutcome or None.
        exit, message, ended_by: how the run ended (``ended_by`` reported on success only).
        vehicle_clock: the run clock was the vehicles'. links: :func:`link_stats`.
        events: the flight's events (the last 200 are kept). ideal: :func:`compare_ideal`.
        last_v3: (N, 3) [m/s; ENU] the newest velocities read in any phase, or None.
    """
    m = mission.model
    N, dim = mission.n_agents, int(m.dim)
    fl = m.flight
    if flown is not None:
        s, hist_t, hist_p, fin = flown.stats, flown.hist_t, flown.hist_p, flown.alive
        times, phases, mon_obj = flown.times, flown.phases, flown.monitor
    else:
        from fleetctl.runtime.stats import FleetStats, PhaseTimes, TickTimes

        s, hist_t, hist_p, fin = FleetStats(), np.zeros(0), np.zeros((0, N, dim)), np.ones(N, dtype=bool)
        times, phases, mon_obj = TickTimes(), PhaseTimes(), None
    last = hist_p[-1] if len(hist_p) else None
    v_last = None if last_v3 is None else frames.flatten(last_v3, dim)
    mon = None if mon_obj is None else mon_obj.summary()
    leader = flown.ctrl.leader(hist_t[-1]) if flown is not None and len(hist_t) else None
    goal = None if flown is None else flown.goal
    # the common keys: over the vehicles still flying at the end (fin)
    common = build_summary(
        mission, s.totals(), n_agents=N, dim=dim, duration_s=float(hist_t[-1]) if len(hist_t) else 0.0,
        dt=1.0 / float(fl.rate_hz), steps=int(len(times.latency)), seed=int(m.seed), n_draws=1, record_every=1,
        p=None if last is None else last[fin], v=None if v_last is None else v_last[fin], leader=leader, agents=fin,
        theorem=theorem, goal_reached_t=None if goal is None else goal.reached_t, wall_s=round(wall_s, 3))
    return {
        **common.to_dict(RUN_KEYS, extra={"min_physical_separation": _finite(s.min_phys)}),
        # run-only keys
        "exit": exit, "message": message,
        "ended_by": ended_by if exit == "success" else None,
        "setpoint_mode": fl.setpoint_mode, "rate_hz": float(fl.rate_hz),
        "clock": "vehicle" if vehicle_clock else "wall",
        "loop": times.summary(phases, s.late_setpoints),
        "monitors": mon,
        "lost_vehicles": [] if flown is None else list(flown.lost),
        "links": links,
        "events": events[-200:],
        "ideal": ideal,
    }


def compare_ideal(mission, flown, keep: list | None = None) -> dict | None:
    """Distance between the flown trajectories and ``fleetctl sim`` from the same initial
    state (the mission positions when formed up there, else the flown t = 0 positions; the
    commanded initial velocities): RMS, max and final max over ticks and vehicles [m]. None
    for fewer than 2 ticks, after a lost vehicle, or for N > 50. ``keep``: a list the ideal
    run (SimResult) is appended to, for the run's figures."""
    if flown is None or len(flown.hist_t) < 2 or flown.lost or mission.n_agents > 50:
        return None
    try:
        from fleetctl.sim import simulate

        hist_t, hist_p = flown.hist_t, flown.hist_p
        p0 = hist_p[0] if flown.ideal_p0 is None else flown.ideal_p0
        v0 = np.zeros_like(hist_p[0]) if flown.v_start is None else flown.v_start
        st = FleetState(0.0, p0, v0)
        dur = float(hist_t[-1])
        res = simulate(mission, duration=max(dur, mission.model.dt * 2), state=st, record_every=1)
        if keep is not None:
            keep.append(res)
        ts = np.asarray(res.t)
        d = []
        for k, t in enumerate(hist_t):
            j = int(np.clip(np.searchsorted(ts, t), 0, len(ts) - 1))
            d.append(np.linalg.norm(hist_p[k] - res.p[j], axis=1))
        d = np.asarray(d)
        return {"distance_rms_m": float(np.sqrt(np.mean(d ** 2))), "distance_max_m": float(d.max()),
                "distance_final_m": float(d[-1].max()),
                "note": "flown vs fleetctl sim from the same initial state (mission positions when formed up there, "
                        "else flown t=0 positions; commanded initial velocities)"}
    except Exception as e:  # informative only
        return {"error": f"{type(e).__name__}: {e}"}
