"""One summary for every engine (fleetctl.sim.summary): the same trajectory fed through
``fleetctl sim``'s path, the compiled engine's totals path and ``fleetctl run``'s tick path gives
the same numbers; and the two fields run's summary used to get wrong (the offsets in
``leader_tracking_error_final``, ``n_switches`` counting new topology objects) follow the one
definition in real flights."""

from __future__ import annotations

import dataclasses
import time
from types import SimpleNamespace

import numpy as np
import pytest

from test_run_phases import ALT, context, flock, start_of

from fleetctl import metrics
from fleetctl.graph import Neighbours
from fleetctl.mission import mission_from_dict
from fleetctl.runtime.context import FleetStatus
from fleetctl.runtime.law import ActiveLaw, flight_controller, min_sigma
from fleetctl.runtime.loop import LoopParams, OuterLoop
from fleetctl.runtime.monitors import MonitorParams
from fleetctl.runtime.stats import FleetStats, PhaseTimes, TickTimes
from fleetctl.runtime.summary import flight_summary
from fleetctl.sim.summary import (COMPILED_KEYS, RUN_KEYS, SIM_KEYS, SummaryAccumulator, build_summary,
                                  graph_directed)
from fleetctl.state import FleetState, LeaderState

# the figures of a trajectory (identification keys such as steps and dt are per engine)
FIGURES = ("min_pair_distance", "min_obstacle_clearance", "edges_initial", "edges_final", "edges_lost", "edges_added",
           "n_switches", "connected_throughout", "strongly_connected_throughout", "max_input_ratio",
           "clamp_engaged_steps", "final_velocity_spread", "final_position_spread", "energy_initial", "energy_final",
           "energy_increase_max", "energy_increase_max_relative", "min_sigma", "leader_tracking_error_final",
           "leader_velocity_error_final")

N, DIM, DT = 4, 2, 0.1
# undirected links per sample, and whether the sample's topology is a new object (a new object with
# the same links is a rebuilt candidate list, not a switch)
LINKS = [({(0, 1), (1, 2), (2, 3)}, True), (None, False), (None, True),
         ({(0, 1), (1, 2), (1, 3)}, True),         # switch: 2-3 lost, 1-3 added
         (None, False),
         ({(0, 1), (1, 3)}, True),                 # switch: 1-2 lost, agent 2 cut off
         ({(0, 1), (1, 2), (1, 3), (2, 3)}, True),  # switch: 1-2, 2-3 added
         (None, False), (None, True), (None, False),
         ({(0, 2), (1, 2), (1, 3), (2, 3)}, True),  # switch: 0-1 lost, 0-2 added
         (None, False), (None, False)]
K = len(LINKS) - 1


@dataclasses.dataclass(frozen=True)
class Topo:
    neighbours: Neighbours


def _nb(links):
    src = [a for a, b in sorted(links)] + [b for a, b in sorted(links)]
    dst = [b for a, b in sorted(links)] + [a for a, b in sorted(links)]
    return Neighbours.from_pairs(N, src, dst)


def _trajectory():
    """Samples k = 0..K: positions, velocities, topology objects and their link sets, inputs,
    energies (and at switches the energy under the previous topology), σ_i, clamp flags."""
    rng = np.random.default_rng(5)
    P = np.cumsum(np.concatenate([rng.uniform(0, 6, (1, N, DIM)), rng.normal(0, 0.1, (K, N, DIM))]), axis=0)
    V = rng.normal(0, 0.5, (K + 1, N, DIM))
    topos, sets = [], []
    for links, new in LINKS:
        links = sets[-1] if links is None else links
        topos.append(Topo(_nb(links)) if new else topos[-1])
        sets.append(links)
    B = np.array([1.0, 1.0, 2.0, 2.0])
    U = rng.normal(0, 0.8, (K + 1, N, DIM))
    U[-1] *= 0.1  # the last sample's input is within its bounds (a sim step's clamp is its stages')
    clamp = [bool(np.any(np.linalg.norm(u, axis=1) > B)) for u in U]
    E = rng.uniform(0, 2, K + 1)
    EB = E + rng.uniform(-0.5, 0.5, K + 1)  # at a switch: the energy under the topology that ends there
    EB[5] = max(E[3], E[4]) + 7.0        # ... this one is the largest increase of the run
    S = rng.uniform(0.2, 3.0, (K + 1, N))
    return SimpleNamespace(P=P, V=V, topos=topos, sets=sets, B=B, U=U, clamp=clamp, E=E, EB=EB, S=S)


MISSION = mission_from_dict({
    "name": "same", "law": "flocking", "dim": DIM, "duration": K * DT, "dt": DT,
    "agents": {"count": N, "input_bound": [1.0, 1.0, 2.0, 2.0], "sensing_radius": 3.0},
    "offsets": [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]],
    "leader": {"position": [1.0, 2.0], "velocity": [0.3, -0.1], "informed": [1, 3]}})


def _leader(t):
    return LeaderState(p=np.array([1.0, 2.0]) + t * np.array([0.3, -0.1]), v=np.array([0.3, -0.1]), a=np.zeros(2))


class Scripted:
    """A Controller double that plays the trajectory back at t = k·DT: topology, inputs, energy
    (under the sample's topology, or the previous one at a switch), σ_i, the leader."""

    law, obstacles, n_agents = "flocking", None, N

    def __init__(self, tr):
        self.tr = tr
        self.input_bounds = tr.B

    def _k(self, t):
        return int(round(t / DT))

    def init_topology(self, state):
        return self.tr.topos[0]

    def update_topology(self, topo, state):
        return self.tr.topos[self._k(state.t)]

    def inputs(self, state, topo, leader):
        return self.tr.U[self._k(state.t)].copy()

    def energy(self, state, topo, leader):
        k = self._k(state.t)
        if topo is self.tr.topos[k]:
            return self.tr.E[k]
        assert topo is self.tr.topos[k - 1]
        return self.tr.EB[k]

    def sigma(self, state, topo):
        return self.tr.S[self._k(state.t)]

    def leader(self, t):
        return _leader(t)


def _ident(m):
    return dict(n_agents=N, dim=DIM, duration_s=K * DT, dt=DT, steps=K, seed=0, n_draws=1)


def sim_path(tr):
    """What fleetctl.sim.simulate feeds the accumulator: the initial sample, then per step the
    clamp of its stages, the topology update, the energy at its end (under the old topology
    first at a switch), the pair distance, the next input; σ_i at every recorded sample."""
    acc = SummaryAccumulator(graph_directed(MISSION))
    acc.graph(tr.topos[0].neighbours)
    acc.min_pair(metrics.min_pair_distance(tr.P[0]))
    acc.inputs(tr.U[0], tr.B)
    acc.energy(tr.E[0])
    acc.sigma(tr.S[0])
    for k in range(1, K + 1):
        acc.clamp(tr.clamp[k - 1])
        new, old = tr.topos[k], tr.topos[k - 1]
        if new is not old and acc.topology(new.neighbours):
            acc.energy(tr.E[k], before=tr.EB[k])
        else:
            acc.energy(tr.E[k])
        acc.min_pair(metrics.min_pair_distance(tr.P[k]))
        acc.inputs(tr.U[k], tr.B)
        acc.sigma(tr.S[k])
    s = build_summary(MISSION, acc.totals(), record_every=1, p=tr.P[-1], v=tr.V[-1], leader=_leader(K * DT),
                      theorem={"all_hold": True}, **_ident(MISSION))
    return s.to_dict(SIM_KEYS)


def run_path(tr):
    """fleetctl run's tick path: ActiveLaw.step (topology, inputs, guard), the theorem monitor
    (whose energy tap the tick reads), then the statistics block of the outer loop's tick, and
    flight_summary over the ticks."""
    ctrl = Scripted(tr)
    stats = FleetStats.for_mission(MISSION)
    law = ActiveLaw(ctrl, MISSION, np.arange(N), ctrl.init_topology(None), MonitorParams())
    times = TickTimes()
    for k in range(K + 1):
        state = FleetState(k * DT, tr.P[k], tr.V[k], np.zeros((N, DIM)))
        u, _ = law.step(state, stats)
        law.monitor.update(state, law.topo, u)
        stats.observe_energy(law.energy.value)
        stats.observe_sigma(min_sigma(law.ctrl, state, law.topo))
        times.latency.append(0.0)
    stats.observe_min_pair(law.monitor.min_distance)
    flown = SimpleNamespace(stats=stats, hist_t=np.arange(K + 1) * DT, hist_p=tr.P, alive=np.ones(N, dtype=bool),
                            times=times, phases=PhaseTimes(), monitor=law.monitor, ctrl=ctrl, full_ctrl=ctrl,
                            goal=None, lost=[])
    v3 = np.concatenate([tr.V[-1], np.zeros((N, 1))], axis=1)
    return flight_summary(MISSION, wall_s=0.0, theorem={"all_hold": True}, flown=flown, exit="success", message="",
                          ended_by="duration", vehicle_clock=False, links=[], events=[], ideal=None, last_v3=v3)


def _connected(links):
    seen, front = {0}, [0]
    while front:
        i = front.pop()
        for a, b in links:
            for x, y in ((a, b), (b, a)):
                if x == i and y not in seen:
                    seen.add(y)
                    front.append(y)
    return len(seen) == N


def plain_totals(tr):
    """The figures by their plain definitions (sets of links, intervals of fixed edge set), as
    the compiled loop hands them over."""
    lost = added = switches = 0
    intervals = [[tr.E[0]]]
    for k in range(1, K + 1):
        a, b = tr.sets[k - 1], tr.sets[k]
        if a != b:
            lost, added, switches = lost + len(a - b), added + len(b - a), switches + 1
            intervals[-1].append(tr.EB[k])
            intervals.append([tr.E[k]])
        else:
            intervals[-1].append(tr.E[k])
    inc = max([0.0] + [e[j] - e[i] for e in intervals for j in range(len(e)) for i in range(j)])
    ratio = max(float(np.max(np.linalg.norm(u, axis=1) / tr.B)) for u in tr.U)
    mp = min(metrics.min_pair_distance(p) for p in tr.P)
    conn = all(_connected(s) for s in tr.sets)
    return SimpleNamespace(min_pair=mp, lost=lost, added=added, switches=switches, conn=conn, ratio=ratio,
                           clamp=sum(tr.clamp[:K]), E0=tr.E[0], E=tr.E[-1], inc=inc)


def compiled_path(tr):
    """The compiled engine's summary from the totals its loop returns (fleetctl.sim.compiled.summary)."""
    from fleetctl.sim.compiled.summary import build_summary as compiled_build

    t = plain_totals(tr)
    Y = np.hstack([tr.P[-1], tr.V[-1]])
    loop_out = (t.min_pair, t.lost, t.added, t.switches, t.conn, t.ratio, t.clamp, t.E0, t.E, t.inc, Y)
    check = lambda m, st: SimpleNamespace(to_dict=lambda: {"all_hold": True})  # noqa: E731
    return compiled_build(MISSION, Scripted(tr), loop_out, np.zeros(K + 1), p0=tr.P[0], v0=tr.V[0], seed=0,
                          T_end=K * DT, dt=DT, steps=K, n_draws=1, has_leader=True, has_ub=True, check=check,
                          wall0=time.perf_counter())


def test_the_same_trajectory_gives_the_same_summary_in_every_engine():
    tr = _trajectory()
    sim, run, fast = sim_path(tr), run_path(tr), compiled_path(tr)
    assert list(sim) == list(SIM_KEYS) and list(run)[:len(RUN_KEYS)] == list(RUN_KEYS)
    assert list(fast)[:len(COMPILED_KEYS)] == list(COMPILED_KEYS)
    for k in FIGURES:
        assert run[k] == sim[k], k
        if k in fast:
            assert fast[k] == sim[k], k
    # ... and those numbers are the plain definitions
    t = plain_totals(tr)
    assert (sim["n_switches"], sim["edges_lost"], sim["edges_added"]) == (t.switches, t.lost, t.added) == (4, 3, 4)
    assert (sim["edges_initial"], sim["edges_final"]) == (3, 4)
    assert sim["connected_throughout"] is False and sim["strongly_connected_throughout"] is None
    assert sim["energy_increase_max"] == t.inc and t.inc == pytest.approx(7.0 + max(tr.E[3], tr.E[4]) - min(tr.E[3], tr.E[4]))
    assert sim["clamp_engaged_steps"] == t.clamp > 0 and sim["max_input_ratio"] == pytest.approx(t.ratio)
    assert sim["min_sigma"] == tr.S.min()
    offs = np.asarray(MISSION.model.offsets)
    L = _leader(K * DT)
    dev = np.linalg.norm(tr.P[-1] - offs - L.p, axis=1)
    assert sim["leader_tracking_error_final"] == pytest.approx(dev[[0, 2]].max(), rel=1e-15)
    assert sim["leader_tracking_error_final"] != pytest.approx(np.linalg.norm(tr.P[-1] - L.p, axis=1)[[0, 2]].max())


def test_a_directed_graph_counts_edges_one_direction_at_a_time():
    acc = SummaryAccumulator(directed=True)
    acc.graph(Neighbours.from_pairs(3, [0, 1, 2], [1, 2, 0]))  # a directed ring: strongly connected
    assert acc.topology(Neighbours.from_pairs(3, [0, 1], [1, 2]))  # 2 -> 0 lost: weakly connected only
    t = acc.totals()
    assert (t.edges_initial, t.edges_final, t.edges_lost, t.edges_added, t.n_switches) == (3, 2, 1, 0, 1)
    assert t.connected is True and t.strongly_connected is False


# ---- the two fields run's summary used to compute differently, in real flights (fake link)

def _fly(mission, ctrl=None):
    ctx = context(mission)
    ctrl = ctrl or flight_controller(mission)
    loop = OuterLoop(ctx, start_of(ctx), ctrl, np.full(ctx.n, ALT), FleetStatus(), observers=[],
                     params=LoopParams(ctx.rate_hz, ctx.duration, gc_freeze=False))
    out = loop.run()
    s = flight_summary(mission, wall_s=0.0, theorem=None, flown=out, exit=out.exit, message=out.message,
                       ended_by=out.ended_by, vehicle_clock=False, links=[], events=[], ideal=None,
                       last_v3=ctx.states.latest.v3)
    return out, s


def test_run_leader_tracking_error_subtracts_the_offsets():
    m = mission_from_dict({
        "name": "form", "law": "consensus-digraph", "dim": 2, "duration": 2.0,
        "agents": {"count": 3, "sensing_radius": 6.0,
                   "initial": {"position": [[0, 0], [3, 0], [1.5, 2.5]], "velocity": [[0, 0]] * 3}},
        "offsets": [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]],
        "graph": {"edges": [[1, 2], [2, 1], [2, 3], [3, 2], [3, 1], [1, 3]]}, "gains": {"kappa1": 1.0, "kappa2": 2.0},
        "leader": {"position": [1.0, 1.0], "velocity": [0.1, 0.0], "informed": [1, 3], "gain": 1.0},
        "flight": {"altitude": 3.0}})
    out, s = _fly(m)
    L = out.ctrl.leader(out.hist_t[-1])
    p = out.hist_p[-1]
    with_offsets = np.linalg.norm(p - np.asarray(m.model.offsets) - L.p, axis=1)[[0, 2]].max()
    without = np.linalg.norm(p - L.p, axis=1)[[0, 2]].max()
    assert s["leader_tracking_error_final"] == pytest.approx(with_offsets, rel=1e-12)
    assert abs(with_offsets - without) > 0.1  # the offsets matter here


class Rebuilding:
    """The flight's controller, but every topology update returns a new object, also when no
    edge changed (as a rebuilt candidate list or the directed law's per-step topology would)."""

    def __init__(self, ctrl):
        self._c = ctrl
        self.updates = 0

    def __getattr__(self, name):
        return getattr(self._c, name)

    def update_topology(self, topo, state):
        self.updates += 1
        new = self._c.update_topology(topo, state)
        return dataclasses.replace(new) if new is topo else new


def test_n_switches_counts_edge_set_changes_not_new_topology_objects():
    from fleetctl.sim import simulate

    m = flock(duration=6.0, agents={"sensing_radius": 2.7, "initial": {
        "position": [[0, 0], [2.5, 0], [1.2, 2.0]], "velocity": [[-0.4, 0], [0.4, 0.0], [0, 0.4]]}}, hysteresis=0.3)
    plain_out, plain = _fly(m)
    ctrl = Rebuilding(flight_controller(m))
    out, s = _fly(m, ctrl)
    assert ctrl.updates > 50  # a new object at every tick
    assert plain["n_switches"] == 1 and plain["edges_lost"] == 1  # the fleet spreads: one link breaks
    for k in ("n_switches", "edges_lost", "edges_added", "edges_initial", "edges_final", "connected_throughout"):
        assert s[k] == plain[k], k
    # sim, with the same rebuilding controller
    ref = simulate(m, record_every=1, check=False).summary
    reb = simulate(m, record_every=1, check=False, controller=Rebuilding(flight_controller(m))).summary
    assert reb["n_switches"] == ref["n_switches"] >= 1
    assert reb == {**ref, "wall_s": reb["wall_s"]}
