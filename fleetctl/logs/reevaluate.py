"""``--reevaluate``: run a mission's law on logged states and compare with what was sent.

At every logged control tick the law of ``mission`` (``fleetctl.laws.build_controller``, with
``accel_mode="shared"`` as ``fleetctl run`` uses it: neighbours' accelerations from the
previous tick, Assumption 3.1) is evaluated on the logged fleet state, with the hysteresis
topology (Definition 3.2) carried from tick to tick, the leader at the tick's time, and the
last guard ``||u_i|| <= û_i`` of ``run``. The result u_law (N, n) [N] is compared with the input
that was sent, u_sent:

- from ``record.jsonl`` (exact): u_sent is the record's ``u``; the state is the record's p, v
  (what the controller saw), so an unchanged mission gives differences at rounding noise
  (the record stores 6 decimals);
- from a tlog only: a tick is a burst of SET_POSITION_TARGET_LOCAL_NED (one per vehicle); the
  state is each vehicle's latest LOCAL_POSITION_NED before the burst, in the mission frame
  (origins as in :mod:`fleetctl.logs.tlog_source`), and u_sent = m_i · (acceleration
  feed-forward of the setpoint, first n ENU components, minus the drag compensation ``run``
  added to it: k·v_sp with the velocity setpoint on the wire in velocity mode, k·v with the
  telemetry velocity in acceleration mode; k = ``flight.drag_coefficient``,
  :mod:`fleetctl.runtime.shaping`). Telemetry is float32, origins are estimated, and run's
  state filter and error compensation moved v and v_sp by a little, so expect small but
  non-zero differences.

Reported per vehicle: max and RMS over ticks of ||u_law,i − u_sent,i|| [N], and the same
relative to the max ||u_sent,i||. Ticks where a vehicle is not alive, or where the fleet
changed (lost vehicles), are not compared (counted in ``ticks_skipped``).
"""

from __future__ import annotations

import math

import numpy as np

from fleetctl.laws import build_controller
from fleetctl.state import FleetState


def _controller(mission):
    return build_controller(mission, accel_mode="shared")


class _Compare:
    """Accumulates ||u_law - u_sent|| per agent."""

    def __init__(self, N: int):
        self.N = N
        self.sum2 = np.zeros(N)
        self.max = np.zeros(N)
        self.count = np.zeros(N, dtype=np.int64)
        self.sent_max = np.zeros(N)
        self.ticks = 0
        self.skipped = 0

    def add(self, u_law: np.ndarray, u_sent: np.ndarray, ok: np.ndarray) -> None:
        d = np.linalg.norm(u_law - u_sent, axis=1)
        ok = ok & np.isfinite(d)
        self.sum2[ok] += d[ok] ** 2
        self.max[ok] = np.maximum(self.max[ok], d[ok])
        self.count[ok] += 1
        s = np.linalg.norm(u_sent, axis=1)
        self.sent_max[ok] = np.maximum(self.sent_max[ok], s[ok])
        self.ticks += 1

    def result(self, sysids, source: str, mission, extra=None) -> dict:
        per = []
        for i in range(self.N):
            c = int(self.count[i])
            rms = math.sqrt(self.sum2[i] / c) if c else None
            mx = float(self.max[i]) if c else None
            ref = float(self.sent_max[i]) if c else None
            per.append({"sysid": int(sysids[i]), "ticks": c, "max_diff_N": mx, "rms_diff_N": rms,
                        "max_sent_N": ref,
                        "max_diff_relative": (mx / ref) if (c and ref and ref > 0) else None})
        allc = self.count.sum()
        out = {
            "source": source,
            "law": mission.model.law,
            "mission": mission.model.name,
            "ticks_compared": int(self.ticks),
            "ticks_skipped": int(self.skipped),
            "max_diff_N": float(self.max.max()) if allc else None,
            "rms_diff_N": math.sqrt(self.sum2.sum() / allc) if allc else None,
            "vehicles": per,
        }
        out.update(extra or {})
        return out


def _guard(u, bounds):
    if bounds is None:
        return u
    un = np.linalg.norm(u, axis=1)
    over = un > bounds
    if over.any():
        u = u.copy()
        u[over] *= (bounds[over] / un[over])[:, None]
    return u


def reevaluate_record(path, mission) -> dict:
    """Exact re-evaluation on a ``record.jsonl`` (see module docstring)."""
    from fleetctl.logs.record_reader import iter_record

    ctrl = None
    topo = None
    cmp = None
    a_prev = None
    sysids = []
    mass = bounds = None
    stopped = None
    for obj in iter_record(path):
        kind = obj["kind"]
        if kind == "header":
            sysids = [int(v.get("sysid", k + 1)) for k, v in enumerate(obj["vehicles"])]
            N = len(sysids)
            if mission.n_agents != N:
                from fleetctl.errors import ReplayError

                raise ReplayError(f"{path}: --reevaluate: the record has {N} vehicles, the mission {mission.n_agents}")
            ctrl = _controller(mission)
            mass = np.asarray(mission.mass, float)
            b = ctrl.input_bounds
            bounds = None if b is None else np.asarray(b, float)
            cmp = _Compare(N)
            continue
        if kind == "event" and ctrl is not None and topo is None \
                and obj.get("what") == "initial graph from the mission positions":
            # run built the initial neighbour sets (the hysteresis memory) from the mission's
            # positions after forming up there, not from the first measured tick: do the same
            p0 = np.asarray((obj.get("detail") or {}).get("p0", []), float)
            if p0.shape == (mission.n_agents, mission.model.dim):
                topo = ctrl.init_topology(FleetState(float(obj.get("t", 0.0)), p0, np.zeros_like(p0)))
            continue
        if kind != "tick" or cmp is None:
            continue
        alive = obj["alive"]
        if stopped is not None or not alive.all():
            stopped = stopped or obj["t"]
            cmp.skipped += 1
            continue
        p, v, u_sent = obj["p"], obj["v"], obj["u"]
        if p.shape[1] != mission.model.dim:
            from fleetctl.errors import ReplayError

            raise ReplayError(f"{path}: --reevaluate: the record is {p.shape[1]}-D, the mission {mission.model.dim}-D")
        if a_prev is None:
            a_prev = np.zeros_like(p)
        state = FleetState(obj["t"], p, v, a_prev)
        topo = ctrl.init_topology(state) if topo is None else topo
        topo = ctrl.update_topology(topo, state)
        u = _guard(np.asarray(ctrl.inputs(state, topo, ctrl.leader(obj["t"])), float), bounds)
        cmp.add(u, u_sent, np.ones(len(sysids), bool))
        # what run used as neighbours' accelerations at the next tick: the inputs it sent
        a_prev = np.where(np.isfinite(u_sent), u_sent, 0.0) / mass[:, None]
    if cmp is None:
        from fleetctl.errors import ReplayError

        raise ReplayError(f"{path}: --reevaluate: no header in the record")
    return cmp.result(sysids, "record", mission, {"stopped_at_vehicle_loss_t": stopped})


class TlogReevaluator:
    """Streaming re-evaluation on a tlog (see module docstring). Feed Telemetry chunks."""

    def __init__(self, mission, sysids, tick_dt: float = 0.05):
        self.mission = mission
        self.sysids = [int(s) for s in sysids]
        self.index = {s: k for k, s in enumerate(self.sysids)}
        self.N = len(self.sysids)
        self.dim = int(mission.model.dim)
        self.gap = 0.5 * float(tick_dt)
        self.ok_size = mission.n_agents == self.N
        self.ctrl = _controller(mission) if self.ok_size else None
        self.mass = np.asarray(mission.mass, float)
        flight = mission.model.flight
        self.drag = float(flight.drag_coefficient)
        self.velocity_mode = flight.setpoint_mode == "velocity"
        b = self.ctrl.input_bounds if self.ctrl is not None else None
        self.bounds = None if b is None else np.asarray(b, float)
        self.cmp = _Compare(self.N)
        self.topo = None
        self.a_prev = None
        self.t_mission0 = None
        self.last_t = np.full(self.N, -np.inf)
        self.last_p = np.full((self.N, 3), np.nan)
        self.last_v = np.full((self.N, 3), np.nan)
        self.pending = None  # (t_first, state p, v, alive, sent (N,3), have (N,), last row t)
        self.no_accel = 0

    def add(self, tel) -> None:
        if not self.ok_size:
            return
        pos, sp = tel.pos, tel.sp
        per = {}
        for s, i in self.index.items():
            rows = pos[pos["vid"] == s] if pos.size else pos
            per[i] = (np.concatenate([[self.last_t[i]], rows["t"]]), np.concatenate([self.last_p[i][None], rows["p"]]),
                      np.concatenate([self.last_v[i][None], rows["v"]]))

        def snapshot(t):
            P = np.full((self.N, 3), np.nan)
            V = np.full((self.N, 3), np.nan)
            for i, (tt, pp, vv) in per.items():
                k = np.searchsorted(tt, t, side="left") - 1  # strictly before the burst
                if k >= 0:
                    P[i], V[i] = pp[k], vv[k]
            return P, V

        for r in sp:
            i = self.index.get(int(r["vid"]))
            if i is None:
                continue
            t = float(r["t"])
            g = self.pending
            if g is not None and (g["have"][i] or t - g["t_last"] > self.gap):
                self._close(g)
                g = self.pending = None
            if g is None:
                P, V = snapshot(t)
                g = self.pending = {"t": t, "P": P, "V": V, "sent": np.full((self.N, 3), np.nan),
                                    "vsp": np.full((self.N, 3), np.nan),
                                    "have": np.zeros(self.N, bool), "t_last": t}
            g["sent"][i] = r["a"]
            g["vsp"][i] = r["v"]
            g["have"][i] = True
            g["t_last"] = t
            if g["have"].all():
                self._close(g)
                self.pending = None
        for i, (tt, pp, vv) in per.items():
            self.last_t[i], self.last_p[i], self.last_v[i] = tt[-1], pp[-1], vv[-1]

    def _close(self, g) -> None:
        d = self.dim
        if not g["have"].all() or not np.isfinite(g["P"][:, :d]).all():
            self.cmp.skipped += 1
            return
        sent = g["sent"][:, :d]
        if not np.isfinite(sent).all():
            self.no_accel += 1
            self.cmp.skipped += 1
            return
        if self.t_mission0 is None:
            self.t_mission0 = g["t"]
        t = g["t"] - self.t_mission0
        p, v = g["P"][:, :d].copy(), g["V"][:, :d].copy()
        if self.drag:
            # run sent a_i + k·v_cmd (velocity mode) or a_i + k·v (acceleration mode)
            vd = g["vsp"][:, :d] if self.velocity_mode else v
            sent = sent - self.drag * np.nan_to_num(vd)
        if self.a_prev is None:
            self.a_prev = np.zeros((self.N, d))
        state = FleetState(t, p, v, self.a_prev)
        ctrl = self.ctrl
        self.topo = ctrl.init_topology(state) if self.topo is None else self.topo
        self.topo = ctrl.update_topology(self.topo, state)
        u = _guard(np.asarray(ctrl.inputs(state, self.topo, ctrl.leader(t)), float), self.bounds)
        u_sent = sent * self.mass[:, None]
        self.cmp.add(u, u_sent, np.ones(self.N, bool))
        self.a_prev = sent.copy()

    def result(self) -> dict:
        if not self.ok_size:
            return {"source": "tlog", "error": f"the tlog has {self.N} vehicles, the mission {self.mission.n_agents}",
                    "ticks_compared": 0}
        if self.pending is not None:
            self._close(self.pending)
            self.pending = None
        return self.cmp.result(self.sysids, "tlog", self.mission,
                               {"ticks_without_acceleration_feedforward": self.no_accel,
                                "note": "state from telemetry (float32, estimated origins); mission time "
                                        "taken from the first compared tick"})
