"""Observers of the outer loop's ticks: the mission record and the live view.

The loop builds one :class:`Tick` per tick and calls every observer twice:

- ``on_tick(tick)``: after the setpoints are sent and the monitors ran, before the tick's
  decisions (goal, safety policy), so a record line precedes the events it leads to;
- ``on_idle(tick)``: at the end of a tick that did not end the loop, for work that may wait
  (flushing files, drawing).

Observers must not raise into the loop and must be cheap in ``on_tick``. The live Foxglove
server (``--foxglove``, :mod:`fleetctl.runtime.foxglove_live`) is the third observer of
:func:`default_observers`; the ground-station mirror (``--mirror``) sits in the link, below the
loop (:mod:`fleetctl.link.mirror`), and the live view shows its counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleetctl import metrics
from fleetctl.link import frames
from fleetctl.runtime.live import FleetView


@dataclass(frozen=True, eq=False)
class Tick:
    """What one tick saw and did. N agents, n of them active (alive and in the law).

    Attributes:
        t: mission time [s]. idx: (n,) active agents. alive: (N,) bool.
        p3, v3: (N, 3) positions [m] / velocities [m/s] (mission ENU) the law used.
        u: (n, dim) inputs [N]; bounds: (n,) û_i [N] or None. setpoint: (n, dim) the
            recorded setpoint (v_cmd or a_i). topo: the law's topology (active agents).
        leader: the virtual leader's state (``.p``, ``.v``) or None.
        ages: (N,) telemetry age [s] (NaN for lost vehicles).
        radius: (n,) sensing radii of the law in force [m].
        periods: the loop's tick periods so far [s, run clock] (read only).
        goal: the goal tracker or None.
    """

    t: float
    idx: np.ndarray
    alive: np.ndarray
    p3: np.ndarray
    v3: np.ndarray
    u: np.ndarray
    bounds: np.ndarray | None
    setpoint: np.ndarray
    topo: object
    leader: object
    ages: np.ndarray
    radius: np.ndarray
    periods: list
    goal: object


class Recorder:
    """One ``record.jsonl`` tick line per tick (mission frame, all N agents; NaN rows for
    agents out of the law), flushed when due."""

    def __init__(self, rec, dim: int):
        self.rec = rec
        self.dim = dim

    def on_tick(self, k: Tick) -> None:
        N, dim = len(k.alive), self.dim
        u_full = np.full((N, dim), np.nan)
        u_full[k.idx] = k.u
        sp_full = np.full((N, dim), np.nan)
        sp_full[k.idx] = k.setpoint
        self.rec.tick(t=round(k.t, 5), p=frames.flatten(k.p3, dim), v=frames.flatten(k.v3, dim), u=u_full,
                      setpoint=sp_full, alive=k.alive, telemetry_age_s=k.ages,
                      **({"leader_p": k.leader.p} if k.leader is not None else {}))

    def on_idle(self, k: Tick) -> None:
        self.rec.maybe_flush()


class LiveViewObserver:
    """The live view's fleet table / status line (only built when the view is due)."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.view = ctx.log.view

    def on_tick(self, k: Tick) -> None:
        pass

    def on_idle(self, k: Tick) -> None:
        lv = self.view
        if lv.mode == "off" or not lv.due():
            return
        ctx = self.ctx
        N, idx, topo = ctx.n, k.idx, k.topo
        nbr = np.full(N, np.nan)
        nbr[idx] = np.bincount(topo.neighbours.dst, minlength=len(idx))
        ur = np.full(N, np.nan)
        un = np.linalg.norm(k.u, axis=1)
        ur[idx] = un / k.bounds if k.bounds is not None else un
        tel = [ctx.tel(i) for i in range(N)]
        if ctx.mission.model.law == "consensus-digraph":
            conn = {"fixed": True}
        else:
            conn = metrics.connectivity(frames.flatten(k.p3[idx], ctx.dim), k.radius) if len(idx) > 1 else {}
        if conn.get("fixed"):
            cs = f"fixed digraph ({topo.neighbours.n_edges} edges)"
        elif conn.get("strongly_connected") is not None:
            cs = "strongly connected" if conn["strongly_connected"] else "NOT strongly connected"
        else:
            cs = f"λ2={conn.get('lambda2', float('nan')):.3f}"
        rec = np.asarray(k.periods[-40:])
        lv.update(FleetView(
            t=k.t, phase=ctx.log.phase, sysid=ctx.sysids, mode=[x.mode for x in tel], armed=[x.armed for x in tel],
            p=k.p3, speed=np.linalg.norm(k.v3, axis=1), u_ratio=ur, neighbours=nbr, age=k.ages,
            loss=np.array([x.loss_ratio for x in tel]), alive=k.alive, connectivity=cs,
            min_sep=metrics.min_pair_distance(k.p3[idx]) if len(idx) > 1 else float("nan"),
            rate_hz=1.0 / rec.mean() if rec.size else float("nan"),
            jitter_ms=1000 * rec.std() / max(ctx.clock.speed, 1e-9) if rec.size else float("nan"),
            goal=k.goal.progress(k.t) if k.goal is not None else "", watch=watch_line(ctx)))


def watch_line(ctx) -> str:
    """The live view's words on who watches: ground-station mirrors (stations heard, commands
    dropped) and the Foxglove server (clients)."""
    parts = []
    ms = ctx.link.mirrors
    if ms:
        st = sum(len(m.stats.stations) for m in ms.mirrors)
        parts.append(f"mirror: {st} station(s), {ms.dropped_total()} command(s) dropped"
                     if not any(m.allow_commands for m in ms.mirrors) else f"mirror: {st} station(s), commands on")
    if ctx.foxglove is not None:
        parts.append(f"foxglove: {len(ctx.foxglove.clients)} client(s) at {ctx.foxglove.url}")
    return "; ".join(parts)


def default_observers(ctx) -> list:
    """The observers of ``fleetctl run``: the mission record, the live view, and the live
    Foxglove server when ``--foxglove`` is on."""
    obs = [Recorder(ctx.rec, ctx.dim), LiveViewObserver(ctx)]
    if ctx.foxglove is not None:
        obs.append(ctx.foxglove.observer(ctx))
    return obs
