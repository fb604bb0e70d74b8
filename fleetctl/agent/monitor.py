"""The ground monitor of a decentralised flight: it only listens (and can send start and stop).

It hears every agent's broadcast on the radio's monitor port (the ground station's radio:
unlimited range, no loss in the mock), holds the newest state of each agent (zero-order
hold), drops an agent whose newest state is older than ``timeout_s`` (the launcher gives the
mission's ``flight.lost_timeout_s``, the age at which ``run`` drops a lost vehicle: the ground
station's rule, not the agents' shorter neighbour timeout; an event: "agent gone"), and at the loop rate from the start on feeds the fleet figures of ``run``'s summary:

* the proximity graph over the agents still heard, with the hysteresis of Definition 3.2 (the
  mission's controller's ``init_topology`` / ``update_topology`` on the held states), so
  ``edges_lost`` / ``edges_added`` / ``connected_throughout`` mean what they mean in ``run``:
  links the proximity rule removed or added between agents heard on both ticks. When the set
  of agents heard changes (one gone, or heard again), a graph over the new set starts, as
  ``run``'s does over the vehicles left after a lost one: a gap in what the ground hears is
  not a link the fleet lost (a gone agent is an event, and in ``lost_vehicles`` if it was
  never heard again; a gap that ended is in :attr:`GroundMonitor.gaps`);
* the minimum pair distance (dim) and the physical 3-D separation of the agents still heard;
* the law's energy on the held states.

The inputs are each agent's (its agent.json: the summary takes the largest input ratio and
the sum of the clamped steps).

The mission's ``goal:`` (:mod:`fleetctl.goal`) is decided here, and only that is sent to the
agents (by the launcher, as a stop broadcast marked "goal"). Why here: the goal's quantities
are fleet-wide (2·max_i ‖v_i − v̄‖ over *every* agent, the leader error's max over every
agent), and no agent knows the fleet: it hears the agents within radio range, late, with
losses. A subset can meet the tolerances while the fleet does not (two clusters, each aligned
inside, drifting apart), so an agent that ended on its own view could land while the others
still converge. The monitor hears every broadcast (the ground station's radio), so it
evaluates the same goal functions as ``run`` (:class:`~fleetctl.goal.GoalTracker`, the same
hold rule) on the same kind of states ``run`` uses (each agent's filtered estimate, here as
broadcast, zero-order held, one radio delay old) over the agents still heard (a gone agent is
left out, as ``run`` leaves out a lost vehicle), from the first tick at which every agent was
heard. Each agent evaluates the goal on what it knows (its own state and the states it
hears) for its agent.json only.
"""

from __future__ import annotations

import time

import numpy as np

from fleetctl.agent.flight import FORMED_UP_TOL_M
from fleetctl.agent.swarm import SwarmLink, heartbeat_message, start_message, stop_message
from fleetctl.goal import GoalTracker
from fleetctl.graph.neighbours import Neighbours
from fleetctl.runtime.law import flight_controller
from fleetctl.runtime.stats import FleetStats
from fleetctl.state import FleetState


def _heard_edges(nb: Neighbours, alive: np.ndarray) -> Neighbours:
    """The links among the agents heard, over those agents only (re-indexed 0..n_heard-1 in
    agent order), as ``run``'s graph over the vehicles left: a gone agent is not an isolated
    vertex that breaks connectivity."""
    k = alive[nb.src] & alive[nb.dst]
    index = np.cumsum(alive) - 1
    return Neighbours(int(alive.sum()), index[nb.src[k]], index[nb.dst[k]], nb.weight[k])


class GroundMonitor:
    """Listens on ``url`` (the radio's monitor port). ``ref``: the mission frame's geodetic
    origin. Constructors open nothing: :meth:`open`."""

    def __init__(self, mission, url: str, ref, *, tlog=None, timeout_s: float = 0.5, log=None):
        self.mission = mission
        self.N, self.dim = mission.n_agents, int(mission.model.dim)
        self.swarm = SwarmLink(url, agent=0, sysid=255, ref=ref, tlog=tlog)
        self.timeout_s = float(timeout_s)
        self.log = log or (lambda line: None)
        self.ctrl = flight_controller(mission)
        self.stats = FleetStats.for_mission(mission)
        self.p3 = np.full((self.N, 3), np.nan)
        self.v3 = np.full((self.N, 3), np.nan)
        self.stamp = np.full(self.N, -np.inf)
        self.alive = np.zeros(self.N, dtype=bool)
        self.ever = np.zeros(self.N, dtype=bool)
        self.gone: list = []   # agents (1-based) that went silent during the flight, once per gap
        self.gaps: list = []   # gaps that ended: {"vehicle", "t_gone", "t_back"} (mission time [s])
        self._gone_t: dict = {}   # agent (0-based) -> mission time it went silent, while silent
        self._heard_set = None    # the agents heard at the last tick's graph
        self.events: list = []
        self.topo = None
        self.last_hb = -np.inf
        self.hist_t: list = []
        self.ticks = 0
        self.min_phys = np.inf
        self.start_at = None
        self.p_last = None
        self.v_last = None
        self.duration = float(mission.model.duration)
        self.target_p = None
        goal = mission.model.goal
        self.goal = None if goal is None else GoalTracker(goal)   # the fleet goal, on what is heard
        self.offsets = None if mission.model.offsets is None else np.asarray(mission.model.offsets, float)
        if mission.model.agents.initial.position is not None:
            from fleetctl.agent.flight import start_state

            self.target_p = start_state(mission)[0]

    def open(self) -> "GroundMonitor":
        self.swarm.open()
        self.heartbeat(force=True)
        return self

    def close(self) -> None:
        self.swarm.close()

    def heartbeat(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self.last_hb >= 1.0:
            self.last_hb = now
            self._raw(heartbeat_message(self.swarm.mav))

    def _raw(self, buf: bytes) -> None:
        try:
            self.swarm.sock.sendto(buf, (self.swarm.host, self.swarm.port))
        except OSError:
            pass

    def send_start(self, start_at: float) -> None:
        self.start_at = start_at
        self._raw(start_message(self.swarm.mav, start_at))

    def send_stop(self, goal: bool = False) -> None:
        """The stop broadcast, three copies; ``goal``: marked as the mission's goal reached.

        The fleet's flight ends here: :attr:`duration` becomes the mission time of the first
        stop, so the agents falling silent as they land are not counted as gone agents, lost
        edges or a broken graph (:meth:`tick` is for ``0 <= t < duration``)."""
        if self.start_at is not None:
            self.duration = min(self.duration, max(0.0, time.time() - self.start_at))
        for _ in range(3):
            self._raw(stop_message(self.swarm.mav, goal=goal))

    @property
    def goal_reached(self) -> bool:
        """The fleet goal held for its hold_s on the heard states (False without a goal)."""
        return self.goal is not None and self.goal.reached_t is not None

    def _t(self):
        return None if self.start_at is None else round(time.time() - self.start_at, 3)

    @property
    def lost(self) -> list:
        """Agents (1-based) that went silent during the flight and were not heard again: the
        summary's ``lost_vehicles``, as ``run``'s vehicles lost for good."""
        return sorted(j + 1 for j in self._gone_t)

    def event(self, what: str, agent=None, detail=None) -> None:
        t = self._t()
        self.events.append({"t": t, "what": what, "vehicle": agent, "detail": detail})
        self.log(f"[monitor t={t}] {what}" + (f" agent {agent}" if agent else "") + (f": {detail}" if detail else ""))

    def poll(self) -> None:
        """Take what arrived; mark agents gone / back."""
        self.heartbeat()
        for h in self.swarm.poll():
            self.hear(h)
        now = time.time()
        for j in np.nonzero(self.alive & (now - self.stamp > self.timeout_s))[0]:
            self.alive[j] = False
            if self.start_at is not None and 0 <= now - self.start_at < self.duration:
                self.gone.append(int(j) + 1)
                self._gone_t[int(j)] = self._t()
            self.event("agent gone", int(j) + 1, f"not heard for {self.timeout_s:g} s")

    def hear(self, h) -> None:
        """One broadcast state (:class:`~fleetctl.agent.swarm.Heard`) taken: held if newer than
        what is held; an agent heard again after a gap ends the gap (:attr:`gaps`)."""
        j = h.agent - 1
        if 0 <= j < self.N and h.stamp > self.stamp[j]:
            self.stamp[j] = h.stamp
            self.p3[j], self.v3[j] = h.p, h.v
            if not self.alive[j] and self.ever[j]:
                self.event("agent heard again", j + 1)
                if j in self._gone_t:
                    self.gaps.append({"vehicle": j + 1, "t_gone": self._gone_t.pop(j), "t_back": self._t()})
            self.alive[j] = True
            self.ever[j] = True

    def tick(self, t: float) -> None:
        """The fleet figures at mission time ``t`` (call at the loop rate once started)."""
        a = self.alive
        if a.sum() < 1:
            return
        dim = self.dim
        p = np.where(np.isfinite(self.p3[:, :dim]), self.p3[:, :dim], 0.0)
        v = np.where(np.isfinite(self.v3[:, :dim]), self.v3[:, :dim], 0.0)
        st = FleetState(t, p, v, np.zeros_like(p))
        if self.topo is None:
            if not a.all():
                return  # the graph starts once every agent was heard
            # as run: the initial neighbour sets of the mission's positions when the fleet
            # formed up there (centimetre errors cannot flip pairs at the sensing radius)
            tp = self.target_p
            if tp is not None and float(np.max(np.linalg.norm(p - tp, axis=1))) < FORMED_UP_TOL_M:
                self.topo = self.ctrl.init_topology(FleetState(t, tp.copy(), v, st.a))
            else:
                self.topo = self.ctrl.init_topology(st)
            self.stats.observe_graph(self.topo.neighbours)
            self._heard_set = a.copy()
        else:
            self.topo = self.ctrl.update_topology(self.topo, st)
            nb = _heard_edges(self.topo.neighbours, a)
            if np.array_equal(a, self._heard_set):
                self.stats.observe_topology(nb)
            else:   # another set of agents heard: a new graph over them (no link lost or added)
                self.stats.observe_graph(nb)
                self._heard_set = a.copy()
        idx = np.nonzero(a)[0]
        if idx.size >= 2:
            q = p[idx]
            d = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=-1)
            d[np.diag_indices(idx.size)] = np.inf
            self.stats.observe_min_pair(float(d.min()))
            q3 = self.p3[idx]
            d3 = np.linalg.norm(q3[:, None, :] - q3[None, :, :], axis=-1)
            d3[np.diag_indices(idx.size)] = np.inf
            self.min_phys = min(self.min_phys, float(d3.min()))
        if a.all():
            self.stats.observe_energy(float(self.ctrl.energy(st, self.topo)))
        if self.goal is not None and not self.goal_reached:
            leader = self.ctrl.leader(t)
            if self.goal.update(t, p[idx], v[idx], offsets=None if self.offsets is None else self.offsets[idx],
                                leader_v=None if leader is None else leader.v):
                self.event("goal reached", detail={k: round(x, 4) for k, x in self.goal.values.items()})
        self.hist_t.append(t)
        self.ticks += 1
        self.p_last, self.v_last = p.copy(), v.copy()
