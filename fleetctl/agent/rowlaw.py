"""One row of the mission's law: agent i's input from its own state and its neighbours' heard ones.

The controller is the mission's (``run``'s :func:`~fleetctl.runtime.law.flight_controller`,
neighbours' accelerations shared), built from the mission file every agent carries, so the
design values (κ_i, ω_i of (4.11)/(4.15), the gains, the leader trajectory) are the fleet's,
as in ``sim`` and ``run``. Each evaluation puts the agent's own state in row i and the heard
neighbours' last states in their rows, builds the topology with only the edges j → i of the
agent's neighbour set (:class:`~fleetctl.agent.neighbours.RowHysteresis`), calls
``ctrl.inputs`` (the same law functions) and keeps row i: the laws sum per-edge terms into the
receiving agent, so row i depends on nothing but its own state and those neighbours'. The
other rows hold a copy of the agent's own state (no other vehicle's data is needed or used).

Laws that need global knowledge are refused (:func:`refuse_reason`): flocking-directed (4.2)
uses γ, the left eigenvector of the whole digraph's Laplacian, which no agent can compute from
what it hears (no distributed estimator of γ is implemented).
"""

from __future__ import annotations

import numpy as np

from fleetctl.graph.hysteresis import Topology
from fleetctl.graph.neighbours import Neighbours
from fleetctl.runtime.law import flight_controller, last_guard
from fleetctl.state import FleetState


def refuse_reason(mission) -> str | None:
    """Why ``fleetctl agent`` cannot fly ``mission`` (one line), or None."""
    law = mission.model.law
    if law == "flocking-directed":
        return ("law flocking-directed needs γ, the left eigenvector of the whole digraph's Laplacian (Section 4.2), "
                "which an agent cannot compute from what its radio hears; fly it with fleetctl run")
    return None


class RowLaw:
    """The law for agent ``me`` (0-based) of ``mission``; ``ctrl`` default: the flight controller."""

    def __init__(self, mission, me: int, ctrl=None):
        self.ctrl = ctrl if ctrl is not None else flight_controller(mission)
        self.me = int(me)
        self.n = int(mission.n_agents)
        self.dim = int(mission.model.dim)
        self.mass = float(np.asarray(mission.mass, float)[self.me])
        b = self.ctrl.input_bounds
        self.bound = None if b is None else np.asarray(b, float)[self.me:self.me + 1]
        self.radius = float(np.asarray(self.ctrl.radius, float)[self.me])
        self.fixed_nb = None
        if mission.model.law == "consensus-digraph":
            z = np.zeros((self.n, self.dim))
            nb = self.ctrl.init_topology(FleetState(0.0, z, z)).neighbours
            k = nb.dst == self.me
            self.fixed_nb = (nb.src[k].copy(), nb.weight[k].copy())

    @property
    def fixed_in_neighbours(self):
        """(k,) 0-based in-neighbours of the fixed digraph, or None (proximity laws)."""
        return None if self.fixed_nb is None else self.fixed_nb[0]

    def topology(self, members) -> Topology:
        src = np.array(sorted(members), dtype=np.int64)
        if self.fixed_nb is not None:
            fs, fw = self.fixed_nb
            w = np.array([fw[np.nonzero(fs == j)[0][0]] for j in src], float)
        else:
            w = np.ones(src.size)
        nb = Neighbours(self.n, src, np.full(src.size, self.me, dtype=np.int64), w)
        return Topology(nb, np.asarray(self.ctrl.radius, float), self.ctrl.epsilon, fixed=self.fixed_nb is not None)

    def inputs(self, t: float, p, v, a, heard: dict, members) -> tuple[np.ndarray, np.ndarray, bool, object]:
        """(u_i (dim,) [N] after ‖u_i‖ ≤ û_i, u_i before it, whether the guard engaged, leader).

        ``p``, ``v``, ``a`` (dim,): own state [m, m/s, m/s²]; ``heard`` {j: Heard-like with
        p, v, a (dim,) or None}; ``members``: the neighbour set (subset of ``heard``)."""
        P = np.tile(np.asarray(p, float), (self.n, 1))
        V = np.tile(np.asarray(v, float), (self.n, 1))
        A = np.tile(np.asarray(a, float), (self.n, 1))
        for j in members:
            h = heard[j]
            P[j], V[j] = h.p, h.v
            A[j] = 0.0 if h.a is None else h.a
        state = FleetState(float(t), P, V, A)
        leader = self.ctrl.leader(float(t))
        u_all = np.asarray(self.ctrl.inputs(state, self.topology(members), leader), float)
        u_law = u_all[self.me:self.me + 1]
        u, clamped = last_guard(u_law, self.bound)
        return u[0], u_law[0], bool(clamped), leader
