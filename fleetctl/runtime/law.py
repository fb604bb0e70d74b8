"""The law stage of the outer loop's tick: the mission's controller on the agents still flying.

:class:`ActiveLaw` holds the controller (built by :func:`flight_controller` for the mission, or
for the mission restricted to the vehicles left after a loss), the agents
it covers, their masses and input bounds, the theorem monitor for it, and the topology in
force. :meth:`ActiveLaw.step` is one evaluation: ``ctrl.update_topology`` (hysteresis,
Definition 3.2), ``ctrl.leader(t)``, ``ctrl.inputs`` (neighbours' accelerations of the previous
tick, ``accel_mode="shared"``), then :func:`last_guard` ‖u_i‖ ≤ û_i.

A decentralised agent evaluates the same stage for its own vehicle with its neighbours'
states from the radio; the stage only sees a FleetState.
"""

from __future__ import annotations

import numpy as np

from fleetctl.laws import build_controller
from fleetctl.runtime.monitors import MonitorParams, theorem_monitor
from fleetctl.runtime.stats import FleetStats
from fleetctl.state import FleetState


def flight_controller(mission):
    """The mission's Controller with ``accel_mode="shared"``: the neighbours' accelerations
    are the previous tick's, which is what a fleet over MAVLink can share."""
    return build_controller(mission, accel_mode="shared")


def min_sigma(ctrl, state: FleetState, topo) -> float | None:
    """Smallest collision indicator σ_i (4.19) at ``state``, None for laws without one."""
    sg = ctrl.sigma(state, topo)
    return None if sg is None or not len(sg) else float(np.min(sg))


def last_guard(u: np.ndarray, bounds: np.ndarray | None):
    """(u with every row scaled down to ‖u_i‖ ≤ û_i, whether any was): ``u`` (n, dim) [N],
    ``bounds`` (n,) [N] or None (no bound)."""
    if bounds is None:
        return u, False
    un = np.linalg.norm(u, axis=1)
    over = un > bounds
    if not over.any():
        return u, False
    u = u.copy()
    u[over] *= (bounds[over] / un[over])[:, None]
    return u, True


class ActiveLaw:
    """The law on the agents ``idx`` still in it: controller, masses (n,) [kg], bounds (n,)
    [N] or None, the theorem monitor and its energy tap, the topology in force, and whether
    its first evaluation is still to come (``new_graph``: the statistics then start a graph)."""

    def __init__(self, ctrl, mission, idx: np.ndarray, topo, monitor_params: MonitorParams):
        self.ctrl = ctrl
        self.idx = idx
        self.mass = np.asarray(mission.mass, float)
        self.bounds = None if ctrl.input_bounds is None else np.asarray(ctrl.input_bounds, float)
        self.monitor, self.energy = theorem_monitor(ctrl, mission, monitor_params)
        self.topo = topo
        self.new_graph = True
        self._pending = None  # the last step's statistics, until observe()

    def step(self, state: FleetState, stats: FleetStats | None = None):
        """One evaluation: (u (n, dim) [N] after the last guard, leader state or None).

        The statistics of the evaluation (the topology in force: the first one of this law as a
        new graph; at a switch also the energy at ``state`` under the topology that was in force
        until now, which closes its interval; the inputs before the guard) go to ``stats`` at
        once, or, with ``stats`` None, wait for :meth:`observe` (the run loop calls it after the
        tick's setpoints are out: at 250 agents they cost ~0.4 ms the vehicles need not wait)."""
        ctrl = self.ctrl
        old = self.topo
        topo = ctrl.update_topology(old, state)
        leader = ctrl.leader(state.t)
        self.topo = topo
        u_law = np.asarray(ctrl.inputs(state, topo, leader), float)
        u, clamped = last_guard(u_law, self.bounds)
        self._pending = (state, old, topo, leader, u_law, clamped)
        if stats is not None:
            self.observe(stats)
        return u, leader

    def observe(self, stats: FleetStats) -> None:
        """Feed ``stats`` the last :meth:`step`'s topology, switch energy and inputs (once)."""
        pending, self._pending = self._pending, None
        if pending is None:
            return
        state, old, topo, leader, u_law, clamped = pending
        if self.new_graph:
            stats.observe_graph(topo.neighbours)
            self.new_graph = False
        elif topo is not old and stats.observe_topology(topo.neighbours):
            stats.observe_energy_before_switch(float(self.ctrl.energy(state, old, leader)))
        stats.observe_inputs(u_law, self.bounds, clamped)
