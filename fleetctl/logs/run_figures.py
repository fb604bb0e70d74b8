"""The figures of a flight, from its own ``record.jsonl`` (what ``fleetctl run --out`` draws at
the end, and what a run directory can be drawn with again).

:func:`write_run_figures` reads the record once and draws, with the code ``fleetctl sim``
(:mod:`fleetctl.plots`) and ``fleetctl replay`` (:class:`~fleetctl.logs.accumulate.FleetAccumulator`)
use:

- ``trajectories.png``: the flown paths with the initial and final configurations and the
  law's graph (the mission's hysteresis topology replayed along the flown ticks, from the
  mission positions when the loop started from them; the proximity graph of the vehicles
  still flying when one was lost);
- ``inputs.png``: ‖u_i‖ over time against û_i;
- ``separation.png``: minimum separation, λ2, velocity spread over time
  (:func:`fleetctl.plots.flight.separation_figure`);
- ``ideal.png`` when the ideal run is given: flown vs ``fleetctl sim`` from the same initial
  state (:func:`fleetctl.plots.flight.ideal_figure`);
- ``errors.png`` for missions with a leader.

Large flights are drawn from at most ``max_ticks`` ticks (every k-th); the separation series
come from every tick (the accumulator's exact minimum is in the title).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from fleetctl.logs.accumulate import Decimator, FleetAccumulator
from fleetctl.logs.record_reader import iter_record
from fleetctl.logs.telemetry import POS, SP, Telemetry


def read_flight(record, mission, max_ticks: int = 4000):
    """The flown series of a record: ``(series, acc)``.

    ``series`` has ``t`` (T,), ``p``, ``v``, ``u`` (T, N, n) [mission ENU; u NaN where the
    agent was out of the law], ``alive`` (T, N), ``p0`` (N, n) the mission positions the
    loop's initial graph came from (or None); ``acc`` is a FleetAccumulator fed with every tick.
    """
    from fleetctl.link import frames

    N, n = mission.n_agents, int(mission.model.dim)
    dt = np.dtype([("t", "f8"), ("p", "f8", (N, n)), ("v", "f8", (N, n)), ("u", "f8", (N, n)), ("alive", "?", (N,))])
    dec = Decimator(max_ticks, dt)
    mass = np.asarray(mission.mass, float)
    bounds = None if mission.input_bound is None else np.asarray(mission.input_bound, float)
    radius = np.asarray(mission.radius, float)
    r = float(radius[0]) if np.allclose(radius, radius[0]) else radius
    rate = float(mission.model.flight.rate_hz)
    acc = FleetAccumulator(list(range(N)), tick_dt=1.0 / rate, radius=r, mass=mass, input_bound=bounds, dim=n,
                           t0=None)
    p0 = None
    rows, pos_rows, sp_rows = [], [], []

    def feed():
        if rows:
            dec.extend(np.concatenate(rows))
            rows.clear()
        if pos_rows:
            acc.add(Telemetry(pos=np.concatenate(pos_rows), sp=np.concatenate(sp_rows)))
            pos_rows.clear(), sp_rows.clear()

    for obj in iter_record(record):
        kind = obj["kind"]
        if kind == "event" and obj.get("what") == "initial graph from the mission positions":
            d = obj.get("detail") or {}
            if isinstance(d, dict) and d.get("p0") is not None:
                a = np.asarray(d["p0"], float)
                p0 = a if a.shape == (N, n) else None
            continue
        if kind != "tick" or obj["p"].shape != (N, n):
            continue
        row = np.zeros(1, dt)
        row["t"], row["p"], row["v"], row["u"], row["alive"] = obj["t"], obj["p"], obj["v"], obj["u"], obj["alive"]
        rows.append(row)
        idx = np.flatnonzero(obj["alive"])
        pr = np.empty(idx.size, POS)
        pr["t"], pr["vid"] = obj["t"], idx
        pr["p"], pr["v"] = frames.lift(obj["p"], n, 0.0)[idx], frames.lift(obj["v"], n, 0.0)[idx]
        sr = np.empty(idx.size, SP)
        sr["t"], sr["vid"], sr["p"], sr["v"] = obj["t"], idx, np.nan, np.nan
        sr["a"] = frames.lift(obj["u"] / mass[:, None], n, 0.0)[idx]
        pos_rows.append(pr)
        sp_rows.append(sr)
        if len(rows) >= 500:
            feed()
    feed()
    d = dec.data
    series = SimpleNamespace(t=d["t"].copy(), p=d["p"].copy(), v=d["v"].copy(), u=d["u"].copy(),
                             alive=d["alive"].copy(), p0=p0, stride=dec.stride)
    return series, acc


def _graphs(series, mission):
    """(edges_initial, edges_final) (2, E) of the law's topology over the flown ticks (see the
    module docstring)."""
    from fleetctl.laws import build_controller
    from fleetctl.logs.foxglove import proximity_edges
    from fleetctl.state import FleetState

    p, v, alive = series.p, series.v, series.alive
    if not len(p):
        z = np.zeros((2, 0), dtype=np.int64)
        return z, z
    if alive.all() and np.isfinite(p).all():
        ctrl = build_controller(mission)
        start = series.p0 if series.p0 is not None else p[0]
        topo = ctrl.init_topology(FleetState(float(series.t[0]), start, v[0]))
        e0 = np.stack([topo.neighbours.src, topo.neighbours.dst])
        for k in range(len(p)):
            topo = ctrl.update_topology(topo, FleetState(float(series.t[k]), p[k], v[k]))
        return e0, np.stack([topo.neighbours.src, topo.neighbours.dst])
    r = np.asarray(mission.radius, float)
    return proximity_edges(p[0], r, alive[0]), proximity_edges(p[-1], r, alive[-1])


def write_run_figures(record, out, mission, *, ideal_result=None, ideal: dict | None = None,
                      min_physical: float | None = None) -> list[str]:
    """Draw the figures of the flight recorded in ``record`` into ``out`` (see the module
    docstring); ``ideal_result``: the ideal run (a SimResult) or None; ``ideal``: its summary
    block (RMS, max); ``min_physical``: the flight's minimum 3-D separation [m]. Returns the
    file names."""
    from fleetctl import plots
    from fleetctl.laws import build_controller
    from fleetctl.plots import flight as fplots

    out = Path(out)
    series, acc = read_flight(record, mission)
    if len(series.t) < 2:
        return []
    e0, e1 = _graphs(series, mission)
    ctrl = build_controller(mission)
    leaders = [ctrl.leader(float(t)) for t in series.t] if ctrl.leader(0.0) is not None else None
    res = SimpleNamespace(
        t=series.t, p=series.p, v=series.v, u=series.u, mission=mission, sigma=None,
        leader_p=None if leaders is None else np.array([lp.p for lp in leaders]),
        leader_v=None if leaders is None else np.array([lp.v for lp in leaders]),
        edges_initial=e0, edges_final=e1)
    colors = plots._colors(mission.n_agents)
    files = [(plots._traj_1d if series.p.shape[2] == 1 else plots._traj_2d)(res, out, colors),
             plots._inputs(res, out, colors)]
    tk = acc.ticks.data
    files.append(fplots.separation_figure(out, tk["t"], tk["min_sep"], tk["lambda2"],
                                          tk["connected"], tk["vel_spread"],
                                          min_separation=float(mission.model.flight.min_separation),
                                          min_physical=min_physical,
                                          radius=None if acc.radius is None else
                                          (acc.radius if acc.radius.ndim == 0 else acc.radius)))
    if ideal_result is not None:
        files.append(fplots.ideal_figure(out, series.t, series.p, ideal_result.t, ideal_result.p, stats=ideal))
    if leaders is not None:
        files.append(plots._errors(res, out, colors))
    return [Path(f).name for f in files]
