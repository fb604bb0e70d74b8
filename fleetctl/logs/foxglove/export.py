"""MCAP files of a fleet: :class:`McapExport` (an SDK MCAP writer with its own context),
:func:`export_sim` (``sim --export``) and :class:`ReplayExport` (``replay --export``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fleetctl.errors import FleetctlError
from fleetctl.link import frames
from fleetctl.link.frames import GeoPoint
from fleetctl.logs.foxglove.channels import FleetChannels, FleetFrame
from fleetctl.logs.foxglove.common import DEFAULT_ORIGIN, _fox, proximity_edges


# ---------------------------------------------------------------------- MCAP files
class McapExport:
    """An MCAP file written through the SDK (its own ``Context``, zstd chunks). Use as a
    context manager; :attr:`channels` is built by :meth:`start`."""

    def __init__(self, path):
        self.path = Path(path)
        self.writer = None
        self.ctx = None
        self.channels: FleetChannels | None = None

    def start(self, n: int, **kw) -> FleetChannels:
        fox, _, _ = _fox()
        if self.path.suffix.lower() != ".mcap":
            raise FleetctlError(f"--export {self.path}: the file name must end in .mcap")
        if self.path.parent and not self.path.parent.exists():
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self.ctx = fox.Context()
        try:
            self.writer = fox.open_mcap(str(self.path), allow_overwrite=True, context=self.ctx)
        except Exception as e:
            raise FleetctlError(f"--export {self.path}: cannot write: {e}") from None
        self.channels = FleetChannels(n, context=self.ctx, **kw)
        return self.channels

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def export_sim(result, path, *, origin: GeoPoint | None = None, max_frames: int = 20000) -> dict:
    """Write a :class:`~fleetctl.sim.SimResult` to MCAP (the channels of the module docstring).

    Positions are the simulation's (lifted to 3-D at the mission's ``flight.altitude`` for 1-D
    and 2-D missions), placed on the map at ``origin`` (default :data:`DEFAULT_ORIGIN`); the
    graph's edges are the law's topology replayed along the recorded samples (exact when every
    step is recorded); ``setpoint`` is none (the ideal model has no setpoints). Times: mission
    time from 0. Returns ``{"path", "frames", "messages"}``."""
    from fleetctl.laws import build_controller
    from fleetctl.state import FleetState

    mission = result.mission
    T, N, n = result.p.shape
    z = float(mission.model.flight.altitude) if n < 3 else 0.0
    stride = max(1, int(math.ceil(T / max_frames)))
    ks = list(range(0, T, stride))
    if ks[-1] != T - 1:
        ks.append(T - 1)
    ctrl = build_controller(mission)
    bounds = None if mission.input_bound is None else np.asarray(mission.input_bound, float)
    fl = mission.model.flight
    with McapExport(path) as ex:
        ch = ex.start(N, ref=origin or DEFAULT_ORIGIN, labels=[f"agent {k + 1}" for k in range(N)], bounds=bounds,
                      min_separation=float(fl.min_separation), obstacles=ctrl.obstacles or None, setpoint_kind="none")
        topo = None
        alive = np.ones(N, bool)
        msgs = 0
        for k in ks:
            t = float(result.t[k])
            t_ns = int(round(t * 1e9))
            st = FleetState(t, result.p[k], result.v[k])
            topo = ctrl.init_topology(st) if topo is None else ctrl.update_topology(topo, st)
            p3 = frames.lift(result.p[k], n, z)
            v3 = frames.lift(result.v[k], n, 0.0)
            ch.positions(t_ns, p3, v3)
            ch.control(t, t_ns, result.u[k])
            un = np.linalg.norm(result.u[k], axis=1)
            lp = None if result.leader_p is None else frames.lift(result.leader_p[k][None], n, z)[0]
            ch.fleet(FleetFrame(t=t, t_ns=t_ns, p3=p3, v3=v3, alive=alive,
                                edges=np.stack([topo.neighbours.src, topo.neighbours.dst]),
                                u_ratio=None if bounds is None else un / bounds, u_norm=un, leader_p3=lp,
                                radius=np.asarray(ctrl.radius, float)))
            msgs += 3 * N + 2
    return {"path": str(path), "frames": len(ks), "messages": msgs}


class ReplayExport:
    """``fleetctl replay --export``: positions at every logged sample, controls at every
    logged setpoint (or record tick), the scene and metrics at every fleet tick.

    Fed by :func:`fleetctl.logs.replay.replay` with telemetry chunks (:meth:`add`) and the
    accumulator's ticks (:meth:`ticks`). ``vids``: the vehicles in agent order; ``mass``,
    ``bounds``: (N,) or None; ``radius``: for the graph's edges and λ2 (None: no edges).
    """

    def __init__(self, path, vids, *, ref: GeoPoint | None, labels, meta, mass=None, bounds=None, radius=None,
                 min_separation: float = 0.3, obstacles=None, setpoint_kind: str = "velocity"):
        self.vids = list(vids)
        self.index = {v: k for k, v in enumerate(self.vids)}
        self.n = len(self.vids)
        self.mass = np.ones(self.n) if mass is None else np.broadcast_to(np.asarray(mass, float), (self.n,))
        self.radius = radius
        self.ex = McapExport(path)
        self.ch = self.ex.start(self.n, ref=ref, labels=labels, meta=meta, bounds=bounds,
                                min_separation=min_separation, obstacles=obstacles, setpoint_kind=setpoint_kind)
        self.att_t = {v: np.empty(0) for v in self.vids}
        self.att_q = {v: np.empty((0, 4)) for v in self.vids}
        self.positions_written = 0
        self.frames = 0

    def add(self, tel) -> None:
        """One telemetry chunk: every position sample (location + pose, with the attitude of
        the latest ATTITUDE before it) and every setpoint (control)."""
        if tel.att.size:
            for v in np.unique(tel.att["vid"]).tolist():
                if v in self.index:
                    a = tel.att[tel.att["vid"] == v]
                    q = frames.quaternion_frd_ned_to_flu_enu(a["rpy"][:, 0], a["rpy"][:, 1], a["rpy"][:, 2])
                    # keep the last one for the next chunk
                    self.att_t[v] = np.concatenate([self.att_t[v][-1:], a["t"]])
                    self.att_q[v] = np.concatenate([self.att_q[v][-1:], q])
        pos = tel.pos
        for v in (np.unique(pos["vid"]).tolist() if pos.size else []):
            k = self.index.get(v)
            if k is None:
                continue
            rows = pos[pos["vid"] == v]
            q = None
            if self.att_t[v].size:
                j = np.searchsorted(self.att_t[v], rows["t"], side="right") - 1
                if (j >= 0).all():
                    q = self.att_q[v][j]
            self.ch.track(k, np.round(rows["t"] * 1e9).astype(np.int64), rows["p"], rows["v"], q)
            self.positions_written += int(np.isfinite(rows["p"]).all(1).sum())
        sp = tel.sp
        for v in (np.unique(sp["vid"]).tolist() if sp.size else []):
            k = self.index.get(v)
            if k is None:
                continue
            rows = sp[sp["vid"] == v]
            for s in range(rows.size):
                a = rows["a"][s]
                u = np.full((self.n, 3), np.nan)
                u[k] = np.where(np.isfinite(a), a, 0.0) * self.mass[k]
                setp = np.full((self.n, 3), np.nan)
                vs = rows["v"][s]
                setp[k] = vs if np.isfinite(vs).any() else a
                self.ch.control(float(rows["t"][s]), int(round(rows["t"][s] * 1e9)), u, setp, which=[k])

    def ticks(self, rows, V, alive) -> None:
        """Fleet ticks: the accumulator's rows (t [s], p (N, 3) ...), velocities V (K, N, 3),
        ``alive`` (K, N); the edges are the proximity graph for :attr:`radius`."""
        for j in range(rows.size):
            p3 = rows["p"][j]
            al = alive[j]
            self.ch.fleet(FleetFrame(t=float(rows["t"][j]), t_ns=int(round(rows["t"][j] * 1e9)), p3=p3,
                                     v3=V[j], alive=al, edges=proximity_edges(p3, self.radius, al)))
            self.frames += 1

    def close(self) -> dict:
        self.ex.close()
        return {"path": str(self.ex.path), "positions": self.positions_written, "frames": self.frames}
