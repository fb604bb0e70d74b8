"""Randomised trials of ``flocking-directed`` (Section 4.2): how often strong connectivity and
collision avoidance held (docs/directed.md; ``benchmarks/directed_campaign.py`` runs it in
parallel). A plain loop over :func:`fleetctl.sim.simulate`, not a Dask campaign."""

from __future__ import annotations

import numpy as np

from fleetctl.sim import simulate


def directed_campaign(mission, trials: int, *, seed: int = 0, duration: float | None = None,
                      collision_distance: float | None = None, progress=None) -> dict:
    """Randomised campaign of ``flocking-directed`` trials through :func:`fleetctl.sim.simulate`.

    Trial k draws its initial state with seed ``seed + k`` (the mission's boxes, redrawn until
    the mission's ``resample_until_valid`` conditions hold) and flies ``duration`` seconds.

    Returns a dict with ``trials``, ``strongly_connected_rate`` (fraction of trials whose
    digraph stayed strongly connected at every step), ``collision_free_rate`` (min pair distance
    stayed ≥ ``collision_distance``, default ``flight.min_separation``), ``both_rate``,
    ``numerical_failure_rate`` (non-finite states), ``final_velocity_spread_median`` [m/s],
    ``min_pair_distance_min`` [m] and ``per_trial`` rows (seed, strongly_connected,
    min_pair_distance, final_velocity_spread, edges_lost, edges_added).
    """
    dmin_ok = float(mission.model.flight.min_separation if collision_distance is None else collision_distance)
    rows = []
    for k in range(int(trials)):
        s = int(seed) + k
        try:
            with np.errstate(all="ignore"):
                res = simulate(mission, seed=s, duration=duration, record_every=10**9)
            sm = res.summary
            finite = bool(np.all(np.isfinite(res.p[-1])) and np.all(np.isfinite(res.v[-1])))
            md = sm["min_pair_distance"]
            rows.append({
                "seed": s,
                "finite": finite,
                "strongly_connected": bool(sm["strongly_connected_throughout"]) and finite,
                "min_pair_distance": None if md is None else float(md),
                "collision_free": finite and md is not None and float(md) >= dmin_ok,
                "final_velocity_spread": float(sm["final_velocity_spread"]) if finite else None,
                "edges_lost": int(sm["edges_lost"]),
                "edges_added": int(sm["edges_added"]),
            })
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
            # non-finite states (a blow-up after strong connectivity was lost) end a trial
            rows.append({"seed": s, "finite": False, "error": f"{type(err).__name__}: {err}", "strongly_connected": False, "min_pair_distance": None,
                         "collision_free": False, "final_velocity_spread": None, "edges_lost": 0, "edges_added": 0})
        if progress is not None:
            progress(k + 1, trials)
    n = max(len(rows), 1)
    vs = [r["final_velocity_spread"] for r in rows if r["final_velocity_spread"] is not None]
    md = [r["min_pair_distance"] for r in rows if r["min_pair_distance"] is not None]
    return {
        "mission": mission.model.name,
        "trials": len(rows),
        "duration_s": float(mission.model.duration if duration is None else duration),
        "collision_distance": dmin_ok,
        "strongly_connected_rate": sum(r["strongly_connected"] for r in rows) / n,
        "collision_free_rate": sum(r["collision_free"] for r in rows) / n,
        "both_rate": sum(r["strongly_connected"] and r["collision_free"] for r in rows) / n,
        "numerical_failure_rate": sum(not r["finite"] for r in rows) / n,
        "final_velocity_spread_median": float(np.median(vs)) if vs else None,
        "min_pair_distance_min": float(min(md)) if md else None,
        "per_trial": rows,
    }
