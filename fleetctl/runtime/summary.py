"""summary.json of a flight: ``fleetctl sim``'s keys from flown telemetry, plus run-only keys.

:func:`flight_summary` takes what the phases returned (preflight's theorem report, the outer
loop's :class:`~fleetctl.runtime.loop.LoopOutcome`, or None when the flight never got there)
and computes every key from those explicit inputs: the common keys with the one summary builder
(:func:`fleetctl.sim.summary.build_summary`, the definitions ``fleetctl sim`` and the compiled
engine use) from the figures the outer loop fed :class:`~fleetctl.runtime.stats.FleetStats`
and the last tick's state of the vehicles still flying. :func:`compare_ideal` runs
``fleetctl sim`` from the flown initial state for the ``ideal`` key: the distance between the
flown and the ideal trajectories (estimated and, with a simulator's ground truth, true) and the
flight's figures beside the ideal run's (:data:`COMPARED`); :func:`ideal_line` says it in one line.

Flown figures come from the states the law used (the state filter's output); the true
minimum separation (``min_true_separation``) from a simulator's ground truth when at least two
vehicles send it (over those that do; null otherwise); ground truth is never used for control.
"""

from __future__ import annotations

import math

import numpy as np

from fleetctl import metrics
from fleetctl.link import frames
from fleetctl.sim.summary import RUN_KEYS, build_summary
from fleetctl.state import FleetState


def _finite(x):
    return None if not math.isfinite(x) else x


def link_stats(ctx, alive: np.ndarray, watchdog) -> list:
    """Per vehicle (agent order): sysid, link, packets and loss, liveness, the largest
    telemetry age seen while alive [s], mode, armed, whether it sent ground truth."""
    out = []
    for i in range(len(ctx.keys)):
        t = ctx.tel(i)
        net = {}
        if getattr(ctx.link, "named_networks", False):
            net = {"network": ctx.link.network(t.key).name, "vehicle": ctx.link.vehicle_number(t.key)}
        out.append({"sysid": t.key.sysid, **net, "link": t.link_url, "rx_packets": t.rx_packets, "rx_lost": t.rx_lost,
                    "loss_ratio": round(t.loss_ratio, 4), "tx_packets": t.tx_packets, "alive": bool(alive[i]),
                    "max_telemetry_age_s": None if watchdog is None else round(float(watchdog.max_age[i]), 4),
                    "mode": t.mode, "armed": t.armed, "truth": getattr(t, "truth_geo", None) is not None})
    return out


def flight_summary(mission, *, wall_s: float, theorem, flown, exit: str | None, message: str,
                   ended_by: str | None, vehicle_clock: bool, links: list, events: list, ideal,
                   last_v3: np.ndarray | None, truth_vehicles: int = 0) -> dict:
    """The summary dict.

    Args:
        mission: the mission flown. wall_s: wall time of the whole run [s].
        theorem: preflight's theorem report or None. flown: LoopOutcome or None.
        exit, message, ended_by: how the run ended (``ended_by`` reported on success only).
        vehicle_clock: the run clock was the vehicles'. links: :func:`link_stats`.
        events: the flight's events (the last 200 are kept). ideal: :func:`compare_ideal`.
        last_v3: (N, 3) [m/s; ENU] the newest velocities read in any phase, or None (used
            when the outer loop never ran; else the loop's last filtered velocities).
        truth_vehicles: how many vehicles sent ground truth.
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
    if flown is not None and len(hist_t) and np.isfinite(flown.last_v[fin]).all():
        v_last = flown.last_v
    mon = None if mon_obj is None else mon_obj.summary()
    leader = flown.ctrl.leader(hist_t[-1]) if flown is not None and len(hist_t) else None
    goal = None if flown is None else flown.goal
    # the common keys: over the vehicles still flying at the end (fin)
    common = build_summary(
        mission, s.totals(), n_agents=N, dim=dim, duration_s=float(hist_t[-1]) if len(hist_t) else 0.0,
        dt=1.0 / float(fl.rate_hz), steps=int(len(times.latency)), seed=int(m.seed), n_draws=1, record_every=1,
        p=None if last is None else last[fin], v=None if v_last is None else v_last[fin], leader=leader, agents=fin,
        theorem=theorem, goal_reached_t=None if goal is None else goal.reached_t, wall_s=round(wall_s, 3))
    # run's own separation figures, placed among the common keys (RUN_KEYS)
    sep = {"min_physical_separation": _finite(s.min_phys), "min_separation_margined": _finite(s.min_margined),
           "separation_margin_m": 2.0 * float(fl.position_uncertainty), "min_true_separation": _finite(s.min_true),
           "truth_vehicles": int(truth_vehicles)}
    out = {
        **common.to_dict(RUN_KEYS, extra=sep),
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
    fill_flown(ideal, out)
    return out


#: the figures the ``ideal`` block sets beside the ideal run's: (summary key, short label)
COMPARED = (("min_pair_distance", "min separation"), ("edges_lost", "edges lost"),
            ("connected_throughout", "connected"), ("final_velocity_spread", "v spread"),
            ("final_position_spread", "p spread"), ("leader_tracking_error_final", "leader p err"),
            ("leader_velocity_error_final", "leader v err"))


def _distances(hist_t, hist_p, ts, ps) -> np.ndarray:
    """(T, N) distance of each flown sample to the ideal one at the same time (nearest step)."""
    j = np.clip(np.searchsorted(ts, hist_t), 0, len(ts) - 1)
    return np.linalg.norm(hist_p - ps[j], axis=2)


def compare_ideal(mission, flown, keep: list | None = None) -> dict | None:
    """The flight against ``fleetctl sim`` from the same initial state (the mission positions
    when formed up there, else the flown t = 0 positions; the commanded initial velocities),
    over the flown duration.

    Returns ``distance_rms_m``, ``distance_max_m``, ``distance_final_m`` (flown positions,
    as the law saw them, vs ideal: RMS and max over ticks and vehicles, max at the end [m]), the
    same ``true_distance_*`` for a simulator's ground truth (null without), ``true_min_pair_distance``
    (truth in the mission frame, like ``min_pair_distance``), and ``flown_vs_ideal``: per figure of
    :data:`COMPARED` ``{"flown", "ideal"}`` (``min_separation`` adds ``"true"`` and ``"ratio"``
    flown/ideal), the flown values null until :func:`flight_summary` fills them in
    (:func:`fill_flown`). None for
    fewer than 2 ticks, after a lost vehicle, or for N > 50. ``keep``: a list the ideal run
    (SimResult) is appended to, for the run's figures."""
    if flown is None or len(flown.hist_t) < 2 or flown.lost or mission.n_agents > 50:
        return None
    try:
        from fleetctl.sim import simulate

        hist_t, hist_p = flown.hist_t, flown.hist_p
        p0 = hist_p[0] if flown.ideal_p0 is None else flown.ideal_p0
        v0 = np.zeros_like(hist_p[0]) if flown.v_start is None else flown.v_start
        st = FleetState(0.0, p0, v0)
        dur = float(hist_t[-1])
        res = simulate(mission, duration=max(dur, mission.model.dt * 2), state=st, record_every=1, check=False)
        if keep is not None:
            keep.append(res)
        ts, ps = np.asarray(res.t), np.asarray(res.p)
        d = _distances(hist_t, hist_p, ts, ps)
        out = {"distance_rms_m": float(np.sqrt(np.mean(d ** 2))), "distance_max_m": float(d.max()),
               "distance_final_m": float(d[-1].max()),
               "true_distance_rms_m": None, "true_distance_max_m": None, "true_distance_final_m": None,
               "true_min_pair_distance": None}
        pt = flown.hist_p_true
        if pt is not None:
            ok = np.all(np.isfinite(pt), axis=(0, 2))  # vehicles with truth at every tick
            if ok.any():
                dt_ = _distances(hist_t, pt[:, ok], ts, ps[:, ok])
                out.update(true_distance_rms_m=float(np.sqrt(np.mean(dt_ ** 2))), true_distance_max_m=float(dt_.max()),
                           true_distance_final_m=float(dt_[-1].max()))
            if ok.sum() >= 2:
                out["true_min_pair_distance"] = float(min(metrics.min_pair_distance(x[ok]) for x in pt))
        ideal = res.summary
        fv = {}
        for key, _ in COMPARED:
            fv[key] = {"flown": None, "ideal": ideal.get(key)}
        fv["min_pair_distance"].update(true=out["true_min_pair_distance"], ratio=None)
        out["flown_vs_ideal"] = fv
        out["note"] = ("flown vs fleetctl sim from the same initial state (mission positions when formed up there, "
                       "else flown t=0 positions; commanded initial velocities), over the flown duration; "
                       "true_* from a simulator's ground truth")
        return out
    except Exception as e:  # informative only
        return {"error": f"{type(e).__name__}: {e}"}


def fill_flown(ideal: dict | None, summary: dict) -> None:
    """Set the flown values of :func:`compare_ideal`'s ``flown_vs_ideal`` from ``summary``
    (:func:`flight_summary`'s dict) and the min-separation ratio flown/ideal; in place."""
    if not ideal or "flown_vs_ideal" not in ideal:
        return
    fv = ideal["flown_vs_ideal"]
    for key, _ in COMPARED:
        fv[key]["flown"] = summary.get(key)
    ms = fv["min_pair_distance"]
    ms["ratio"] = ms["flown"] / ms["ideal"] if isinstance(ms["flown"], (int, float)) and ms["ideal"] else None


def ideal_line(ideal: dict | None) -> str:
    """One line: the flight's figures against the ideal run's ("" without a comparison)."""
    if not ideal or "flown_vs_ideal" not in ideal:
        return ""
    fv = ideal["flown_vs_ideal"]

    def f(x, fmt):
        if x is None:
            return "-"
        if isinstance(x, bool):
            return "yes" if x else "no"
        return fmt.format(x)

    parts = []
    for key, label in COMPARED:
        a, b = fv[key]["flown"], fv[key]["ideal"]
        if a is None and b is None:
            continue
        fmt = "{:.0f}" if key == "edges_lost" else "{:.2f}"
        parts.append(f"{label} {f(a, fmt)}/{f(b, fmt)}")
    ms = fv["min_pair_distance"]
    if ms.get("true") is not None:
        parts.insert(1, f"true min separation {ms['true']:.2f}")
    line = "flown/ideal: " + ", ".join(parts) + f"; distance to ideal RMS {ideal['distance_rms_m']:.2f} m"
    if ideal.get("true_distance_rms_m") is not None:
        line += f" (true {ideal['true_distance_rms_m']:.2f} m)"
    return line
