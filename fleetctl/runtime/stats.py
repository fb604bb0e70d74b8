"""Statistics of the outer loop: tick timing, phase timers, and the fleet figures of a flight.

- :class:`TickTimes`: per tick, the latency (wall time from waking up to the last setpoint
  sent), the work time (to the end of the tick's decisions) and the period Δt on the run
  clock; :meth:`TickTimes.summary` is summary.json's ``loop`` block.
- :class:`PhaseTimes`: wall time per part of the tick, labelled by :data:`PHASES`.
- :class:`FleetStats`: the fleet figures of a flight, tick by tick: the summary's running
  figures (a :class:`fleetctl.sim.summary.SummaryAccumulator`, the one set of definitions
  ``fleetctl sim`` and the compiled engine share) plus run's own physical separation and late
  setpoints.
"""

from __future__ import annotations

import math

import numpy as np

from fleetctl.sim.summary import SummaryAccumulator, Totals, graph_directed

# The parts of a tick, in summary.json's order (``loop.phase_ms_mean``), and what each times:
#   drain            receive what arrived since the last tick (link.drain)
#   state            clock, stop checks, fleet state, watchdog (and graph reduction), FleetState
#   law              topology update, leader, inputs, last guard
#   monitors_record  theorem monitors, physical separation, fleet statistics, the tick's
#                    observers (record line), goal and safety decisions
#   send             setpoint shaping and sending, setpoint-gap check
#   view             the observers' idle work: record flush, live view
PHASES = ("drain", "state", "law", "monitors_record", "send", "view")


class PhaseTimes:
    """Accumulated wall time [s] per phase of :data:`PHASES`."""

    def __init__(self):
        self.total = dict.fromkeys(PHASES, 0.0)

    def add(self, phase: str, seconds: float) -> None:
        self.total[phase] += seconds

    def mean_ms(self, ticks: int) -> dict | None:
        """Mean per tick [ms, 3 decimals] of every phase; None without ticks."""
        if not ticks:
            return None
        return {k: round(1e3 * self.total[k] / ticks, 3) for k in PHASES}


class TickTimes:
    """Per-tick timing: ``latency`` and ``work`` [s, wall], ``period`` Δt [s, run clock]."""

    def __init__(self):
        self.latency: list = []
        self.work: list = []
        self.period: list = []

    def summary(self, phases: PhaseTimes, late_setpoints: int) -> dict:
        """summary.json's ``loop``: ticks, latency p50/p99/max and work p99 [ms], period mean
        and std [s] (the first tick's Δt left out), late setpoints, per-phase means [ms]."""
        lat = np.asarray(self.latency)
        work = np.asarray(self.work)
        dt = np.asarray(self.period)
        n = int(len(lat))
        return {
            "ticks": n,
            "tick_latency_ms_p50": float(np.percentile(lat, 50) * 1e3) if n else None,
            "tick_latency_ms_p99": float(np.percentile(lat, 99) * 1e3) if n else None,
            "tick_latency_ms_max": float(lat.max() * 1e3) if n else None,
            "tick_work_ms_p99": float(np.percentile(work, 99) * 1e3) if len(work) else None,
            "period_s_mean": float(dt[1:].mean()) if len(dt) > 1 else None,
            "period_s_std": float(dt[1:].std()) if len(dt) > 1 else None,
            "late_setpoints": late_setpoints,
            "phase_ms_mean": phases.mean_ms(n),
        }


class FleetStats:
    """Figures of one flight from flown telemetry (what summary.json reports), fed by the tick.

    The summary's figures go to ``acc``, a :class:`~fleetctl.sim.summary.SummaryAccumulator`
    (definitions in :mod:`fleetctl.sim.summary`): the topology in force (:meth:`observe_graph`
    for the first one of a set of agents, :meth:`observe_topology` after each update), the law's
    inputs before the last guard and whether it engaged (:meth:`observe_inputs`), the energy
    (:meth:`observe_energy`, after the tick's topology; at a switch first
    :meth:`observe_energy_before_switch`), σ_i (:meth:`observe_sigma`), the
    monitors' minimum pair distance (:meth:`observe_min_pair`), obstacle clearance
    (:meth:`observe_clearance`); :meth:`totals` reads them.

    Attributes:
        min_phys: smallest 3-D distance between vehicles [m] (run-only).
        late_setpoints: gaps longer than the setpoint-gap limit.

    Args:
        directed: the law's topology is a digraph (:func:`fleetctl.sim.summary.graph_directed`).
    """

    def __init__(self, directed: bool = False):
        self.acc = SummaryAccumulator(directed)
        self.min_phys = math.inf
        self.late_setpoints = 0
        self._before: float | None = None

    @classmethod
    def for_mission(cls, mission) -> "FleetStats":
        return cls(graph_directed(mission))

    def observe_graph(self, nb) -> None:
        """The first topology in force over a set of agents (the fleet, or those left after a
        lost vehicle): no edge counted lost or added, no switch."""
        self.acc.graph(nb)

    def observe_topology(self, nb) -> bool:
        """The topology in force after a tick's update; True iff its edge set changed."""
        return self.acc.topology(nb)

    def observe_inputs(self, u: np.ndarray, bounds, clamped: bool) -> None:
        """The tick's inputs u (n, dim) [N] before the last guard, bounds (n,) [N] or None, and
        whether the guard scaled any down."""
        self.acc.inputs(u, bounds)
        self.acc.clamp(clamped)

    def observe_energy_before_switch(self, e: float) -> None:
        """At a switch: the energy at the tick's state under the previous topology (the end of
        the interval the switch closed), counted with the tick's :meth:`observe_energy`."""
        self._before = e

    def observe_energy(self, e: float) -> None:
        """The energy at the tick's state under the topology in force."""
        self.acc.energy(e, before=self._before)
        self._before = None

    def observe_sigma(self, s) -> None:
        self.acc.sigma(s)

    def observe_min_pair(self, d: float) -> None:
        self.acc.min_pair(d)

    def observe_clearance(self, c: float) -> None:
        self.acc.clearance(c)

    def totals(self) -> Totals:
        return self.acc.totals()
