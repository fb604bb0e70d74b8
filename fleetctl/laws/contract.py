"""The Controller contract: what ``sim``, ``theory``, ``run``, replay, campaigns and the CLI may use
of a law's controller, written down once.

Every law of the registry (:data:`fleetctl.laws.registry.LAWS`) builds an object satisfying
:class:`ControllerProtocol`; callers use these members and nothing else (no ``getattr``
probing). Optional capabilities are explicit values, not missing attributes: ``sigma`` returns
None for laws without σ_i (4.19), ``input_bounds`` is None for unbounded laws, ``epsilon`` is None
without a hysteresis process, ``obstacles`` is empty for laws without obstacle terms, ``leader(t)``
is None for leaderless missions. ``tests/test_laws_contract.py`` runs every registered law
through this protocol.

Shapes: N agents, n = ``dim`` dimensions; states are :class:`fleetctl.state.FleetState` (ENU,
SI units); topologies carry ``neighbours`` (:class:`fleetctl.graph.Neighbours`, edge k: agent
``dst[k]`` receives from ``src[k]``).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from fleetctl.graph.neighbours import Neighbours
from fleetctl.laws.obstacles import Obstacles
from fleetctl.state import FleetState, LeaderState


@runtime_checkable
class TopologyProtocol(Protocol):
    """A law's neighbour structure at one time (plus whatever memory the law keeps)."""

    neighbours: Neighbours


@runtime_checkable
class ControllerProtocol(Protocol):
    """A resolved law for one mission (docs/DESIGN.md "Core API").

    Attributes:
        law: the mission's law name (a key of :data:`fleetctl.laws.registry.LAWS`).
        variant: the thesis equation that runs, e.g. ``"(4.22)+(4.28)"``.
        dim: n. n_agents: N.
        mass: (N,) m_i [kg]; the closed loop is m_i v̇_i = u_i.
        radius: (N,) sensing radii r_i [m].
        input_bounds: (N,) û_i [N], or None for a law without input bounds.
        h: (N,) leader gains h_i (0 for uninformed agents; all 0 for leaderless laws).
        informed: (N,) bool, h_i > 0.
        epsilon: hysteresis ε [m], or None (fixed digraph, or no hysteresis process).
        needs_accelerations: the law uses its neighbours' accelerations (``state.a``,
            Assumption 3.1).
        obstacles: the obstacles the law avoids (:class:`~fleetctl.laws.obstacles.Obstacles`,
            empty when it has no obstacle terms).
    """

    law: str
    variant: str
    dim: int
    n_agents: int
    mass: np.ndarray
    radius: np.ndarray
    input_bounds: np.ndarray | None
    h: np.ndarray
    informed: np.ndarray
    epsilon: float | None
    needs_accelerations: bool
    obstacles: Obstacles

    def init_topology(self, state: FleetState) -> TopologyProtocol:
        """Neighbour structure at t0 (N_i(t0), or the fixed digraph)."""

    def update_topology(self, topo: TopologyProtocol, state: FleetState) -> TopologyProtocol:
        """The topology in force from ``state`` on; ``topo`` itself when the law's hysteresis
        process changed no edge (a new object whenever an edge changed)."""

    def inputs(self, state: FleetState, topo: TopologyProtocol, leader: LeaderState | None = None) -> np.ndarray:
        """Inputs u (N, n) [N] of the law at ``state`` over ``topo`` (pure)."""

    def energy(self, state: FleetState, topo: TopologyProtocol, leader: LeaderState | None = None) -> float:
        """The law's collective energy (NaN for a law without one)."""

    def leader(self, t: float) -> LeaderState | None:
        """Virtual leader state at time t [s], or None without a leader."""

    def sigma(self, state: FleetState, topo: TopologyProtocol) -> np.ndarray | None:
        """Collision indicators σ_i (4.19) (N,), or None for a law without them."""

    def warm_up(self, state: FleetState | None = None) -> "ControllerProtocol":
        """Run every per-tick member once (see :func:`warm_up`); returns self."""


def dummy_state(ctrl) -> FleetState:
    """A state every law can be evaluated on: agents on the x axis 0.5·min r_i apart, at rest."""
    n, N = ctrl.dim, ctrl.n_agents
    radius = np.asarray(ctrl.radius, float)
    p = np.zeros((N, n))
    p[:, 0] = np.arange(N) * 0.5 * float(np.min(radius)) if np.isfinite(radius).all() else np.arange(N)
    return FleetState(0.0, p, np.zeros((N, n)), np.zeros((N, n)))


def warm_up(ctrl, state: FleetState | None = None):
    """Evaluate every per-tick member of ``ctrl`` once (init_topology, update_topology, leader,
    inputs, energy, sigma) at ``state`` (default :func:`dummy_state`), so that compiled kernels
    (numba, whose start-up takes seconds) are loaded before a real-time loop starts rather than at
    its first tick. Returns ``ctrl``."""
    st = dummy_state(ctrl) if state is None else state
    topo = ctrl.init_topology(st)
    topo = ctrl.update_topology(topo, st)
    leader = ctrl.leader(float(st.t))
    ctrl.inputs(st, topo, leader)
    ctrl.energy(st, topo, leader)
    ctrl.sigma(st, topo)
    return ctrl
