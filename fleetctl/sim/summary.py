"""The one summary of a run, whichever engine produced it: ``fleetctl sim``
(:func:`fleetctl.sim.simulate`), the compiled engine (:mod:`fleetctl.sim.compiled`) and
``fleetctl run`` (:mod:`fleetctl.runtime.summary`, from flown telemetry).

Every engine records the same things: the topology in force, the inputs the law asked for,
the collective energy, the clamp, σ_i, distances; :class:`SummaryAccumulator` keeps the running
figures of those (sim feeds it every integration step, run every control tick), and
:func:`build_summary` turns its :class:`Totals` and the final state into the typed
:class:`Summary`. The compiled engine keeps its running figures inside its numba loop and hands
over the same :class:`Totals`; what is counted and how is defined here, once:

- **edges** (``edges_initial``, ``edges_final``, ``edges_lost``, ``edges_added``) are links of the
  topology in force: an undirected link (both directions of a pair, common sensing radius)
  counts once, a directed edge once (:func:`graph_directed` says which);
- **switches** (``n_switches``) are changes of the *edge set*; a new topology object with the
  same edges (a rebuilt candidate list; ``flocking-directed`` builds one every step) is none;
- **connectivity**: ``connected_throughout`` holds when every topology in force was connected
  as an undirected graph (weakly, for digraphs), ``strongly_connected_throughout`` when every one
  was strongly connected (digraphs only, else null); checked on the first topology and at every
  switch;
- **energy increase**: within one interval of fixed edge set, the largest E(t) − min_{s ≤ t} E(s);
  the interval restarts at a switch with the energy under the new topology, after the energy
  under the old one at that instant was counted (when the engine evaluates it; run does not);
- **leader tracking**: ``leader_tracking_error_final`` = max over informed agents of
  ‖p_i − δ_i − p_0‖ at the end, δ_i the mission's ``offsets`` (zero without);
  ``leader_velocity_error_final`` = max over the agents of ‖v_i − v_0‖.

``to_dict`` writes the JSON keys in an engine's order (:data:`SIM_KEYS`, :data:`RUN_KEYS`,
:data:`COMPILED_KEYS`); the README's "summary.json fields" table documents every field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from fleetctl import metrics
from fleetctl.graph import is_connected, is_strongly_connected

__all__ = ["Summary", "Totals", "SummaryAccumulator", "build_summary", "graph_directed", "informed_mask",
           "SIM_KEYS", "RUN_KEYS", "COMPILED_KEYS"]

#: the keys of ``fleetctl sim``'s summary.json, in order (the law-specific extras of
#: ``flocking-directed`` follow them)
SIM_KEYS = (
    "mission", "law", "n_agents", "dim", "duration_s", "dt", "steps", "seed", "n_draws", "record_every", "wall_s",
    "min_pair_distance", "min_obstacle_clearance", "edges_initial", "edges_final", "edges_lost", "edges_added",
    "n_switches", "connected_throughout", "strongly_connected_throughout", "max_input_ratio", "clamp_engaged_steps",
    "final_velocity_spread", "final_position_spread", "energy_initial", "energy_final", "energy_increase_max",
    "energy_increase_max_relative", "min_sigma", "leader_tracking_error_final", "leader_velocity_error_final",
    "theorem_conditions", "goal", "goal_reached_t",
)
#: the common keys of ``fleetctl run``'s summary.json, in its order; ``min_physical_separation``
#: is run-only (given to :meth:`Summary.to_dict` as an extra), the other run-only keys follow
RUN_KEYS = (
    "mission", "law", "n_agents", "dim", "duration_s", "dt", "steps", "seed", "n_draws", "wall_s",
    "min_pair_distance", "min_physical_separation", "min_obstacle_clearance", "edges_lost", "edges_added",
    "edges_initial", "edges_final", "record_every", "n_switches", "connected_throughout",
    "strongly_connected_throughout", "max_input_ratio", "clamp_engaged_steps", "final_velocity_spread",
    "final_position_spread", "energy_initial", "energy_final", "energy_increase_max", "energy_increase_max_relative",
    "min_sigma", "leader_tracking_error_final", "leader_velocity_error_final", "theorem_conditions", "goal",
    "goal_reached_t",
)
#: the keys of the compiled engine's summary (those a campaign row uses), in order; its arrays
#: ``velocity_spread``, ``final_p``, ``final_v`` follow them
COMPILED_KEYS = (
    "mission", "law", "n_agents", "dim", "duration_s", "dt", "steps", "seed", "n_draws", "min_pair_distance",
    "min_obstacle_clearance", "edges_lost", "edges_added", "n_switches", "connected_throughout",
    "strongly_connected_throughout", "max_input_ratio", "clamp_engaged_steps", "final_velocity_spread",
    "final_position_spread", "energy_initial", "energy_final", "energy_increase_max", "leader_tracking_error_final",
    "leader_velocity_error_final", "theorem_conditions", "wall_s",
)


def graph_directed(mission) -> bool:
    """True when the mission's topology is a digraph (edges counted one direction at a time):
    the fixed digraph of ``consensus-digraph``, ``flocking-directed``, or per-agent sensing radii."""
    return bool(mission.model.law in ("consensus-digraph", "flocking-directed") or mission.directed_sensing)


def informed_mask(mission) -> np.ndarray:
    """(N,) bool: the agents that see the virtual leader (``leader.informed``), every agent for a
    mission without a leader block."""
    N = mission.n_agents
    L = mission.model.leader
    if L is None:
        return np.ones(N, dtype=bool)
    out = np.zeros(N, dtype=bool)
    out[np.asarray(L.informed, int) - 1] = True
    return out


@dataclass(frozen=True)
class Totals:
    """The running figures of a run (what :class:`SummaryAccumulator` keeps, or the compiled loop
    hands over). Links as in the module docstring; None where the engine did not observe it.

    Attributes:
        min_pair: smallest distance between two agents over the steps [m] (inf: never measured).
        min_clearance: smallest signed distance to an obstacle surface [m]; None without obstacles.
        edges_initial, edges_final: links of the first / last topology in force (None: not kept).
        edges_lost, edges_added: links removed / added by the switches.
        n_switches: changes of the edge set.
        connected, strongly_connected: every topology in force was (strongly) connected; None if
            no topology was observed (strongly: also for undirected graphs).
        max_input_ratio: max over agents and steps of ‖u_i‖/û_i of the law's input before the
            last guard; None without bounds.
        clamp_steps: steps (ticks) in which the last guard scaled an input down.
        energy_initial, energy_final: the first / last energy [law's units]; None if never fed.
        energy_increase_max: largest increase within an interval of fixed edge set (≥ 0).
        energy_finite: every energy fed was finite (False for laws without a collective energy).
        min_sigma: smallest σ_i (4.19) fed; None without.
    """

    min_pair: float = math.inf
    min_clearance: float | None = None
    edges_initial: int | None = None
    edges_final: int | None = None
    edges_lost: int = 0
    edges_added: int = 0
    n_switches: int = 0
    connected: bool | None = None
    strongly_connected: bool | None = None
    max_input_ratio: float | None = None
    clamp_steps: int = 0
    energy_initial: float | None = None
    energy_final: float | None = None
    energy_increase_max: float = 0.0
    energy_finite: bool = True
    min_sigma: float | None = None


def _edge_keys(nb) -> np.ndarray:
    """Sorted int64 keys ``dst·N + src`` of the directed edges of a neighbour set."""
    return np.sort(nb.dst.astype(np.int64) * nb.n_agents + nb.src.astype(np.int64))


class SummaryAccumulator:
    """The running figures of one run, fed one step (sim) or one control tick (run) at a time.

    Per step, in any order within it: :meth:`graph` (the first topology, or a new graph over other
    agents) or :meth:`topology` (the topology in force from now on), then :meth:`energy` (after
    the topology of the step); :meth:`inputs`, :meth:`clamp`, :meth:`min_pair`,
    :meth:`clearance`, :meth:`sigma` whenever measured. :meth:`totals` gives the figures so far.

    Args:
        directed: the topology is a digraph (:func:`graph_directed`): edges count one direction
            at a time, and strong connectivity is checked.
    """

    def __init__(self, directed: bool):
        self.directed = bool(directed)
        self._keys: np.ndarray | None = None
        self._removed = 0  # directed keys
        self._added = 0
        self._switches = 0
        self._initial: int | None = None
        self._connected: bool | None = None
        self._strong: bool | None = None
        self._restart = False
        self._e0: float | None = None
        self._e: float | None = None
        self._imin = math.nan
        self._inc = 0.0
        self._finite = True
        self._ratio: float | None = None
        self._clamp = 0
        self._min_pair = math.inf
        self._clearance = None
        self._sigma: float | None = None

    def _links(self, k: int) -> int:
        return int(k if self.directed else k // 2)

    def _check(self, nb) -> None:
        self._connected = is_connected(nb) if self._connected is None else self._connected and is_connected(nb)
        if self.directed:
            self._strong = (is_strongly_connected(nb) if self._strong is None
                            else self._strong and is_strongly_connected(nb))

    # -- topology
    def graph(self, nb) -> None:
        """A graph starts: the first topology of the run, or (run, after a lost vehicle) the
        topology over the agents left. Its edges are not counted lost or added and it is not a
        switch; its connectivity counts and the energy interval restarts. ``nb``: neighbour set
        (``src``, ``dst`` (E,) agent indices, ``n_agents``)."""
        self._keys = _edge_keys(nb)
        if self._initial is None:
            self._initial = self._links(self._keys.size)
        self._check(nb)
        self._restart = True

    def topology(self, nb) -> bool:
        """The topology in force from now on (same agents as the last one). Returns True, and
        counts a switch with its lost and added links, iff the edge set changed."""
        if self._keys is None:
            self.graph(nb)
            return False
        keys = _edge_keys(nb)
        if keys.shape == self._keys.shape and np.array_equal(keys, self._keys):
            return False
        self._removed += int(np.setdiff1d(self._keys, keys, assume_unique=True).size)
        self._added += int(np.setdiff1d(keys, self._keys, assume_unique=True).size)
        self._switches += 1
        self._keys = keys
        self._check(nb)
        self._restart = True
        return True

    # -- energy
    def energy(self, e: float, before: float | None = None) -> None:
        """The collective energy at this step's end under the topology now in force. After a
        switch, ``before`` is the energy at the same state under the previous topology (the end
        of the interval that closed; None if the engine does not evaluate it): it counts towards
        the increase, then the interval restarts at ``e``."""
        e = float(e)
        self._finite = self._finite and math.isfinite(e)
        if self._e0 is None:
            self._e0 = e
        if self._restart:
            if before is not None:
                before = float(before)
                self._finite = self._finite and math.isfinite(before)
                self._inc = max(self._inc, before - self._imin)
            self._imin = e
            self._restart = False
        else:
            self._inc = max(self._inc, e - self._imin)
            self._imin = min(self._imin, e)
        self._e = e

    # -- the rest
    def inputs(self, u: np.ndarray, bounds) -> None:
        """The inputs u (N, n) [N] the law asked for (before the last guard), bounds (N,) û_i or
        None (then ``max_input_ratio`` stays null)."""
        if bounds is None:
            return
        r = metrics.input_ratio(u, bounds)
        self._ratio = r if self._ratio is None else max(self._ratio, r)

    def clamp(self, engaged: bool) -> None:
        """One step (tick): whether the last guard scaled an input down in it."""
        if engaged:
            self._clamp += 1

    def min_pair(self, d: float) -> None:
        """A smallest distance between two agents [m] (of one step, or of several)."""
        self._min_pair = min(self._min_pair, d)

    def clearance(self, c: float) -> None:
        """A smallest signed distance to an obstacle surface [m] (negative inside)."""
        self._clearance = c if self._clearance is None else min(self._clearance, c)

    def sigma(self, s) -> None:
        """Collision indicators σ_i (4.19) (array or scalar; None for laws without them)."""
        if s is None:
            return
        s = np.asarray(s, float)
        if s.size and np.isfinite(s).any():
            m = np.nanmin(s)
            self._sigma = float(m) if self._sigma is None else float(min(self._sigma, m))

    def totals(self) -> Totals:
        """The figures so far."""
        return Totals(
            min_pair=self._min_pair, min_clearance=self._clearance,
            edges_initial=self._initial, edges_final=None if self._keys is None else self._links(self._keys.size),
            edges_lost=self._links(self._removed), edges_added=self._links(self._added), n_switches=self._switches,
            connected=self._connected, strongly_connected=self._strong, max_input_ratio=self._ratio,
            clamp_steps=self._clamp, energy_initial=self._e0, energy_final=self._e, energy_increase_max=self._inc,
            energy_finite=self._finite, min_sigma=self._sigma)


@dataclass(frozen=True)
class Summary:
    """The summary of a run (summary.json's common fields; README "summary.json fields").

    Identification: ``mission``, ``law``; ``n_agents``, ``dim``; ``duration_s`` [s] simulated or
    flown; ``dt`` [s] the step (run: 1/rate_hz); ``steps`` integration steps (run: control
    ticks); ``seed``; ``n_draws`` draws of the initial state; ``record_every`` the recording
    stride in steps (run: 1; compiled: None, nothing recorded); ``wall_s`` [s] wall time.

    Figures (:class:`Totals`, module docstring for the definitions): ``min_pair_distance`` [m],
    ``min_obstacle_clearance`` [m], ``edges_initial``, ``edges_final``, ``edges_lost``,
    ``edges_added`` [links], ``n_switches``, ``connected_throughout``,
    ``strongly_connected_throughout``, ``max_input_ratio`` [1], ``clamp_engaged_steps``,
    ``energy_initial``, ``energy_final``, ``energy_increase_max`` [the law's energy units],
    ``energy_increase_max_relative`` [1, the increase over max(|E(t0)|, 1e-12)], ``min_sigma``.

    End of the run: ``final_velocity_spread`` max ‖v_i − v_j‖ [m/s], ``final_position_spread``
    max ‖p_i − p_j‖ [m], ``leader_tracking_error_final`` [m], ``leader_velocity_error_final``
    [m/s]; ``theorem_conditions`` (the ``fleetctl check`` object of the initial state),
    ``goal`` (the mission's), ``goal_reached_t`` [s].

    None (JSON null) where a figure does not apply or the engine does not produce it.
    """

    mission: str
    law: str
    n_agents: int
    dim: int
    duration_s: float
    dt: float
    steps: int
    seed: int
    n_draws: int
    record_every: int | None
    wall_s: float | None
    min_pair_distance: float | None
    min_obstacle_clearance: float | None
    edges_initial: int | None
    edges_final: int | None
    edges_lost: int
    edges_added: int
    n_switches: int
    connected_throughout: bool | None
    strongly_connected_throughout: bool | None
    max_input_ratio: float | None
    clamp_engaged_steps: int
    final_velocity_spread: float | None
    final_position_spread: float | None
    energy_initial: float | None
    energy_final: float | None
    energy_increase_max: float | None
    energy_increase_max_relative: float | None
    min_sigma: float | None
    leader_tracking_error_final: float | None
    leader_velocity_error_final: float | None
    theorem_conditions: dict | None
    goal: dict | None
    goal_reached_t: float | None

    def to_dict(self, keys: Sequence[str] = SIM_KEYS, extra: Mapping[str, Any] | None = None) -> dict:
        """The fields named by ``keys`` in that order (default: sim's summary.json); a key of
        ``extra`` (an engine's own field placed among them) takes its value from there."""
        extra = extra or {}
        return {k: extra[k] if k in extra else getattr(self, k) for k in keys}


def _finite(x) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def build_summary(mission, totals: Totals, *, n_agents: int, dim: int, duration_s: float, dt: float, steps: int,
                  seed: int, n_draws: int, record_every: int | None, p: np.ndarray | None, v: np.ndarray | None,
                  leader, agents: np.ndarray | None = None, theorem: dict | None = None,
                  goal_reached_t: float | None = None, wall_s: float | None = None) -> Summary:
    """The summary of a run: the one function every engine's summary comes from.

    Args:
        mission: the mission run (name, law, offsets, informed agents, goal).
        totals: the running figures (:meth:`SummaryAccumulator.totals`, or the compiled loop's).
        n_agents, dim, duration_s [s], dt [s], steps, seed, n_draws, record_every: identification.
        p, v: (M, n) final positions [m] and velocities [m/s] of the agents the end figures are
            over (None: not known); agents: their (M,) rows among the mission's agents (index
            array or (N,) bool; default all), for the offsets and the informed agents.
        leader: the virtual leader's state at the end (``.p``, ``.v`` (n,)), or None.
        theorem: the theorem check of the initial state (dict) or None.
        goal_reached_t: when the mission's goal was reached [s], None if never or no goal.
        wall_s: wall time [s].
    """
    N = mission.n_agents
    rows = np.arange(N) if agents is None else np.arange(N)[np.asarray(agents)]
    track = vel_err = None
    if leader is not None:
        if p is not None:
            offs = np.zeros((N, dim)) if mission.model.offsets is None else np.asarray(mission.model.offsets, float)
            informed = informed_mask(mission)[rows]
            if informed.any():
                dev = np.linalg.norm(p - offs[rows] - leader.p, axis=1)
                track = float(dev[informed].max())
        if v is not None and v.shape[0]:
            vel_err = float(np.linalg.norm(v - leader.v, axis=1).max())
    t = totals
    has_energy = t.energy_initial is not None and t.energy_finite
    inc = float(t.energy_increase_max) if has_energy else None
    return Summary(
        mission=mission.model.name, law=mission.model.law, n_agents=int(n_agents), dim=int(dim),
        duration_s=duration_s, dt=dt, steps=int(steps), seed=seed, n_draws=int(n_draws),
        record_every=None if record_every is None else int(record_every), wall_s=wall_s,
        min_pair_distance=_finite(t.min_pair),
        min_obstacle_clearance=None if t.min_clearance is None or not math.isfinite(t.min_clearance) else t.min_clearance,
        edges_initial=t.edges_initial, edges_final=t.edges_final, edges_lost=int(t.edges_lost),
        edges_added=int(t.edges_added), n_switches=int(t.n_switches),
        connected_throughout=None if t.connected is None else bool(t.connected),
        strongly_connected_throughout=None if t.strongly_connected is None else bool(t.strongly_connected),
        max_input_ratio=None if t.max_input_ratio is None else float(t.max_input_ratio),
        clamp_engaged_steps=int(t.clamp_steps),
        final_velocity_spread=None if v is None else metrics.velocity_spread(v),
        final_position_spread=None if p is None else metrics.position_spread(p),
        energy_initial=t.energy_initial, energy_final=t.energy_final, energy_increase_max=inc,
        energy_increase_max_relative=(None if inc is None else float(t.energy_increase_max / max(abs(t.energy_initial), 1e-12))),
        min_sigma=t.min_sigma, leader_tracking_error_final=track, leader_velocity_error_final=vel_err,
        theorem_conditions=theorem, goal=None if mission.model.goal is None else mission.model.goal.model_dump(),
        goal_reached_t=goal_reached_t)
