"""Statistics of the outer loop: tick timing, phase timers, and the fleet figures of a flight.

- :class:`TickTimes`: per tick, the latency (wall time from waking up to the last setpoint
  sent), the work time (to the end of the tick's decisions) and the period Δt on the run
  clock; :meth:`TickTimes.summary` is summary.json's ``loop`` block.
- :class:`PhaseTimes`: wall time per part of the tick, labelled by :data:`PHASES`.
- :class:`FleetStats`: minimum separations and clearance, input clamps, edge changes,
  topology switches, energies, σ_i, late setpoints; what the summary reports.
- :func:`edge_keys` / :func:`edge_changes`: the neighbour graph as sorted integer keys and
  how many edges a tick lost and added.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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


def edge_keys(nb, n: int) -> np.ndarray:
    """Sorted int64 keys ``dst·n + src`` of the directed edges of a neighbour set ``nb``
    (``.src``, ``.dst`` (E,) agent indices) among ``n`` agents."""
    return np.sort(nb.dst.astype(np.int64) * n + nb.src)


def edge_changes(prev: np.ndarray, cur: np.ndarray) -> tuple[int, int]:
    """(edges lost, edges added) from sorted keys ``prev`` to ``cur``."""
    if cur.size == prev.size and np.array_equal(cur, prev):
        return 0, 0
    return int(np.setdiff1d(prev, cur).size), int(np.setdiff1d(cur, prev).size)


@dataclass
class FleetStats:
    """Figures of one flight from flown telemetry (what summary.json reports).

    Attributes:
        min_pair: smallest distance between agents in the law's frame [m] (the monitors').
        min_phys: smallest 3-D distance between vehicles [m] (estimated); min_margined: the
            same minus the separation monitor's uncertainty margin [m]; min_true: the smallest
            true 3-D distance (ground truth from a simulator; inf without) [m].
        min_clear: smallest obstacle clearance [m]. clamp: ticks where the last guard scaled
            an input down.
        edges_lost, edges_added: over the flight; edges_initial, edges_final: edge counts
            (undirected laws count pairs). switches: ticks that produced a new topology object.
        e0, e_last: energy at the first / last tick. min_sigma: smallest σ_i (4.19).
        late_setpoints: gaps longer than the setpoint-gap limit.
    """

    min_pair: float = math.inf
    min_phys: float = math.inf
    min_margined: float = math.inf
    min_true: float = math.inf
    min_clear: float = math.inf
    clamp: int = 0
    edges_lost: int = 0
    edges_added: int = 0
    edges_initial: int | None = None
    edges_final: int | None = None
    switches: int = 0
    e0: float | None = None
    e_last: float | None = None
    min_sigma: float | None = None
    late_setpoints: int = 0

    def observe_edges(self, keys: np.ndarray, prev: np.ndarray | None, undirected: bool) -> None:
        """One tick's edge keys (:func:`edge_keys`) after ``prev`` (None: first tick of a graph)."""
        if prev is not None:
            lost, added = edge_changes(prev, keys)
            self.edges_lost += lost
            self.edges_added += added
        count = int(keys.size // 2 if undirected else keys.size)
        if prev is None and self.edges_initial is None:
            self.edges_initial = count
        self.edges_final = count

    def observe_energy(self, e: float) -> None:
        if self.e0 is None:
            self.e0 = e
        self.e_last = e

    def observe_sigma(self, s: float | None) -> None:
        if s is not None:
            self.min_sigma = s if self.min_sigma is None else min(self.min_sigma, s)
