"""Runtime monitors of the theorems' guarantees, fed once per control tick.

``fleetctl run`` (and replay) call ``monitor.update(state, topo, u)`` every tick; it returns
the breaches that *started* at this tick (a breach that persists is reported once, when it
starts, and counted every tick while it lasts; every topology switch that loses edges is its
own ``edge_lost`` event). ``monitor.summary()`` gives counts, first
times and worst values for the run's record.

What is watched (the guarantees of Theorems 3.4-3.6 and 4.1-4.4, and plain safety):

* ``separation``: min ‖p_i − p_j‖ < ``min_separation`` [m] (KD-tree, O(N log N)).
* ``obstacle``: an agent closer than ``obstacle_clearance`` [m] to an obstacle surface (spheres
  and walls, signed distance; negative inside) (Theorems 4.3-4.4).
* ``edge_lost``: an edge of the previous tick's topology is gone (the theorems say no edge is
  ever lost, Theorems 3.4 (i), 4.1 (i)); the detail says whether it was an initial edge.
* ``connectivity``: the topology's graph is not connected (undirected laws) / not strongly
  connected (``directed=True``).
* ``input_bound``: ‖u_i‖ > û_i (1 + ``input_tol``) for some agent (Theorem 4.1 (iii)).
* ``energy_increase``: within one interval of fixed topology the collective energy rose above
  its running minimum by more than ``energy_tol_abs + energy_tol_rel·|E_ref|`` (Lemmas 4.1,
  4.2, 4.4 and (3.39), (3.46), (3.53)); the reference restarts at every topology switch.

Cost: one KD-tree query, the law's energy, O(N + E) numpy per tick and a connected-components
pass only when the topology changed; measured 0.6-2 ms per tick for 100 vehicles and 8-11 ms
for 1000 on one core of the (loaded) 2-core CI machine (benchmarks/bench_monitors.py), i.e. at
most ~4 % of a 20 Hz tick at N = 100.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from fleetctl.graph import is_connected, is_strongly_connected
from fleetctl.laws.obstacles import Obstacles

KINDS = ("separation", "obstacle", "edge_lost", "connectivity", "input_bound", "energy_increase")


@dataclass(frozen=True)
class Breach:
    """One breach onset.

    Attributes:
        kind: one of ``KINDS``.
        t: time of the tick [s].
        value: the measured quantity (distance [m], lost edge count, components, ‖u_i‖/û_i,
            energy increase).
        bound: the threshold it crossed.
        agents: 1-based agent ids involved (PX4 sysid convention), possibly empty.
        detail: one human sentence.
    """

    kind: str
    t: float
    value: float
    bound: float
    agents: tuple[int, ...] = ()
    detail: str = ""

    def to_dict(self) -> dict:
        return {"kind": self.kind, "t": self.t, "value": float(self.value),
                "bound": float(self.bound), "agents": list(self.agents), "detail": self.detail}


def fast_connected(nb, strong: bool = False) -> bool:
    """(Strong) connectivity of a :class:`Neighbours` graph. Dense boolean BFS for N ≤ 256
    (tens of µs), scipy's connected components above."""
    n = nb.n_agents
    if n <= 1:
        return True
    if n > 256:
        return is_strongly_connected(nb) if strong else is_connected(nb)
    A = np.zeros((n, n), bool)
    A[nb.src, nb.dst] = True  # A[j, i]: j sends to i
    if not strong:
        A |= A.T

    def reach(M):
        seen = np.zeros(n, bool)
        seen[0] = True
        front = seen.copy()
        while front.any():
            new = M[front].any(axis=0) & ~seen
            seen |= new
            front = new
        return bool(seen.all())

    return reach(A) and (not strong or reach(A.T))


def _edge_keys(nb) -> np.ndarray:
    keys = nb.dst.astype(np.int64) * np.int64(nb.n_agents) + nb.src.astype(np.int64)
    if keys.size > 1 and np.any(keys[1:] < keys[:-1]):
        keys = np.sort(keys)
    return keys


def _missing(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Keys of sorted ``old`` that are not in sorted ``new``."""
    if old.size == 0:
        return old
    if new.size == 0:
        return old
    idx = np.searchsorted(new, old)
    idx = np.minimum(idx, new.size - 1)
    return old[new[idx] != old]


class Monitor:
    """Tick-by-tick monitor of the theorem guarantees (see the module docstring).

    Args:
        n_agents: N.
        min_separation: separation threshold [m]; 0 disables the check.
        input_bounds: (N,) û_i [N] or None (no input check).
        input_tol: relative tolerance on û_i.
        energy: ``energy(state, topo) -> float`` collective energy, or None (no energy check).
        energy_tol_abs, energy_tol_rel: tolerance of the energy check.
        directed: check strong connectivity instead of connectivity.
        check_connectivity, check_edges: switch those checks off (e.g. fixed digraphs).
        max_breaches: at most this many onsets are kept in ``breaches``.
        obstacles: parsed :class:`~fleetctl.laws.obstacles.Obstacles`, or ``spheres``: sequence
            of (centre (n,), radius) [m] and ``walls``: sequence of (point (n,), normal (n,) into
            free space) (not both); obstacle_clearance: threshold on the signed distance to
            their surfaces [m] (0: breach when an agent is inside).
    """

    def __init__(self, n_agents: int, *, min_separation: float = 0.0, input_bounds=None,
                 input_tol: float = 1e-6, energy: Callable | None = None,
                 energy_tol_abs: float = 1e-9, energy_tol_rel: float = 1e-6,
                 directed: bool = False, check_connectivity: bool = True,
                 check_edges: bool = True, max_breaches: int = 1000,
                 spheres=(), walls=(), obstacles: Obstacles | None = None,
                 obstacle_clearance: float = 0.0):
        self.n = int(n_agents)
        self.min_separation = float(min_separation)
        self.input_bounds = None if input_bounds is None else np.broadcast_to(
            np.asarray(input_bounds, float), (self.n,)).copy()
        self.input_tol = float(input_tol)
        self.energy = energy
        self.energy_tol_abs = float(energy_tol_abs)
        self.energy_tol_rel = float(energy_tol_rel)
        self.directed = bool(directed)
        self.check_connectivity = bool(check_connectivity)
        self.check_edges = bool(check_edges)
        self.max_breaches = int(max_breaches)
        if obstacles is not None and (spheres or walls):
            raise ValueError("give obstacles or spheres/walls, not both")
        self.obstacles = Obstacles.from_pairs(spheres, walls) if obstacles is None else obstacles
        self.obstacle_clearance = float(obstacle_clearance)
        self.reset()

    @classmethod
    def from_controller(cls, ctrl, mission=None, **overrides) -> "Monitor":
        """Monitor for a controller (:class:`fleetctl.laws.contract.ControllerProtocol`, e.g.
        from :func:`fleetctl.laws.build_controller`).

        Uses ``ctrl.n_agents``, ``ctrl.input_bounds``, ``ctrl.energy`` (with ``ctrl.leader(t)``),
        ``ctrl.obstacles``, the mission's ``flight.min_separation`` and, for
        ``consensus-digraph``, no edge/connectivity/energy checks (fixed graph, no energy
        function in Section 3.1). Keyword ``overrides`` win.
        """
        law = ctrl.law

        def energy(state, topo):
            return float(ctrl.energy(state, topo, ctrl.leader(state.t)))

        kw = dict(
            min_separation=float(mission.model.flight.min_separation) if mission is not None else 0.0,
            input_bounds=ctrl.input_bounds,
            energy=energy,
            directed=(law == "flocking-directed"),
            check_connectivity=True,
            check_edges=law not in ("consensus-digraph", "flocking-directed"),
        )
        if ctrl.obstacles:
            kw["obstacles"] = ctrl.obstacles
        if law == "consensus-digraph":  # fixed graph, and Section 3.1 has no energy function
            kw["check_connectivity"] = False
            kw["energy"] = None
        kw.update(overrides)
        return cls(ctrl.n_agents, **kw)

    def reset(self) -> None:
        """Forget everything (a new run)."""
        self.ticks = 0
        self.breaches: list[Breach] = []
        self.active: set[str] = set()
        self.counts = {k: 0 for k in KINDS}
        self.first_t: dict[str, float | None] = {k: None for k in KINDS}
        self.worst: dict[str, float | None] = {k: None for k in KINDS}
        self.min_distance = float("inf")
        self.min_clearance = float("inf")
        self.max_input_ratio = None if self.input_bounds is None else 0.0
        self.max_energy_increase = 0.0
        self.edges_lost = 0
        self.initial_edges_lost = 0
        self.switches = 0
        self._keys = None
        self._keys0 = None
        self._topo = None
        self._e_min = None

    # -- internals
    def _flag(self, kind: str, bad: bool, t: float, value: float, bound: float, agents=(),
              detail: str = "", worse=max, event: bool = False) -> Breach | None:
        if not bad:
            self.active.discard(kind)
            return None
        self.counts[kind] += 1
        self.worst[kind] = value if self.worst[kind] is None else worse(self.worst[kind], value)
        if kind in self.active and not event:
            return None
        if not event:
            self.active.add(kind)
        if self.first_t[kind] is None:
            self.first_t[kind] = t
        b = Breach(kind, float(t), float(value), float(bound),
                   tuple(int(a) + 1 for a in agents), detail)
        if len(self.breaches) < self.max_breaches:
            self.breaches.append(b)
        return b

    def update(self, state, topo, u=None) -> list[Breach]:
        """Check one tick. ``state``: FleetState (p, v (N, n)); ``topo``: the law's topology
        (``.neighbours``) in force; ``u``: (N, n) inputs [N] or None. Returns new breaches."""
        self.ticks += 1
        t = float(state.t)
        out: list[Breach] = []
        p = np.asarray(state.p, float)
        nb = topo.neighbours if hasattr(topo, "neighbours") else topo

        # separation: nearest neighbour of every agent (KD-tree)
        if self.n >= 2:
            d, idx = cKDTree(p).query(p, k=2)
            i = int(np.argmin(d[:, 1]))
            j = int(idx[i, 1])
            dmin = float(d[i, 1])
            self.min_distance = min(self.min_distance, dmin)
            bound = self.min_separation
            bad = dmin < bound if bound > 0 else dmin <= 0.0
            b = self._flag("separation", bad, t, dmin, bound, (i, j),
                           f"agents {i + 1} and {j + 1} are {dmin:.3g} m apart (< {bound:g} m)",
                           worse=min)
            if b:
                out.append(b)

        # obstacles: signed distance to every surface (negative inside)
        if self.obstacles:
            clr = self.obstacles.clearances(p)
            i, k = np.unravel_index(int(np.argmin(clr)), clr.shape)
            cmin = float(clr[i, k])
            self.min_clearance = min(self.min_clearance, cmin)
            b = self._flag("obstacle", cmin < self.obstacle_clearance if self.obstacle_clearance > 0
                           else cmin <= 0.0, t, cmin, self.obstacle_clearance, (i,),
                           f"agent {i + 1} is {cmin:.3g} m from obstacle {k + 1}'s surface", worse=min)
            if b:
                out.append(b)

        # topology: switch detection, lost edges, connectivity
        first = self._topo is None
        changed = False
        if first or topo is not self._topo:
            keys = _edge_keys(nb)
            if first:
                self._keys0 = keys
            else:
                changed = keys.size != self._keys.size or not np.array_equal(keys, self._keys)
            if changed:
                self.switches += 1
                self._e_min = None  # the energy reference restarts at every switch
                if self.check_edges:
                    lost = _missing(self._keys, keys)
                    self.edges_lost += int(lost.size)
                    init = _missing(lost, _missing(lost, self._keys0))
                    self.initial_edges_lost += int(init.size)
                    if lost.size:
                        dst, src = np.divmod(int(lost[0]), self.n)
                        b = self._flag("edge_lost", True, t, float(lost.size), 0.0, (src, dst),
                                       f"{lost.size} edge(s) lost, e.g. {src + 1} -> {dst + 1}"
                                       + (f" ({init.size} of them initial)" if init.size else ""),
                                       event=True)
                        if b:
                            out.append(b)
            if self.check_connectivity and (first or changed):
                ok = fast_connected(nb, strong=self.directed)
                b = self._flag("connectivity", not ok, t, 0.0 if ok else 1.0, 0.0, (),
                               "graph not " + ("strongly connected" if self.directed else "connected"))
                if b:
                    out.append(b)
            self._keys = keys
            self._topo = topo

        # input bound
        if u is not None and self.input_bounds is not None:
            ua = np.asarray(u, float)
            un = np.sqrt(np.einsum("ij,ij->i", ua, ua))
            ratio = un / self.input_bounds
            i = int(np.argmax(ratio))
            rmax = float(ratio[i])
            self.max_input_ratio = max(self.max_input_ratio, rmax)
            over = np.nonzero(ratio > 1.0 + self.input_tol)[0]
            b = self._flag("input_bound", over.size > 0, t, rmax, 1.0, tuple(over[:8]),
                           f"agent {i + 1}: |u| = {un[i]:.4g} > û = {self.input_bounds[i]:.4g}")
            if b:
                out.append(b)

        # energy non-increase within an interval of fixed topology
        if self.energy is not None:
            E = float(self.energy(state, topo))
            if self._e_min is None:
                self._e_min = E
                self._e_ref = E
            inc = E - self._e_min
            tol = self.energy_tol_abs + self.energy_tol_rel * abs(self._e_ref)
            self.max_energy_increase = max(self.max_energy_increase, inc)
            b = self._flag("energy_increase", inc > tol, t, inc, tol, (),
                           f"energy rose by {inc:.4g} (> {tol:.3g}) without a topology switch")
            if b:
                out.append(b)
            self._e_min = min(self._e_min, E)
        return out

    @property
    def ok(self) -> bool:
        """True while no breach has ever started."""
        return not any(self.counts.values())

    def summary(self) -> dict:
        """JSON-ready summary of the run so far."""
        return {
            "ticks": self.ticks,
            "ok": self.ok,
            "breach_ticks": dict(self.counts),
            "first_breach_t": dict(self.first_t),
            "worst": dict(self.worst),
            "min_pair_distance": None if not np.isfinite(self.min_distance) else self.min_distance,
            "min_obstacle_clearance": None if not np.isfinite(self.min_clearance) else self.min_clearance,
            "max_input_ratio": self.max_input_ratio,
            "max_energy_increase": self.max_energy_increase if self.energy is not None else None,
            "edges_lost": self.edges_lost,
            "initial_edges_lost": self.initial_edges_lost,
            "switches": self.switches,
            "breaches": [b.to_dict() for b in self.breaches],
        }


def monitor_trajectory(mission, t, p, v, u=None, *, controller=None, **overrides) -> Monitor:
    """Replay a recorded trajectory through a :class:`Monitor` (replay re-evaluation, tests).

    Args:
        mission: the validated mission the trajectory flew.
        t: (T,) times [s]; p, v: (T, N, n) positions [m] / velocities [m/s] (mission frame);
            u: (T, N, n) inputs [N] or None.
        controller: a Controller (default ``build_controller(mission)``).
        overrides: keyword overrides for :meth:`Monitor.from_controller`.

    The topology is rebuilt sample by sample with the law's hysteresis process
    (``init_topology`` at the first sample, ``update_topology`` after), so the samples should
    be consecutive control ticks or integration steps. Returns the monitor (``.summary()``).
    """
    if controller is None:
        from fleetctl.laws import build_controller

        controller = build_controller(mission)
    from fleetctl.state import FleetState

    mon = Monitor.from_controller(controller, mission, **overrides)
    t = np.asarray(t, float)
    topo = None
    for k in range(t.shape[0]):
        st = FleetState(t=float(t[k]), p=np.asarray(p[k], float), v=np.asarray(v[k], float))
        topo = controller.init_topology(st) if topo is None else controller.update_topology(topo, st)
        mon.update(st, topo, None if u is None else u[k])
    return mon
