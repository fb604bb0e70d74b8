"""Proximity graphs with the neighbourhood hysteresis process (Definition 3.2).

Rule (Definition 3.2, with the strict/non-strict choice of the team contract):

* initial neighbourhood at t0: j ∈ N_i  iff  ‖p_ij‖ < r_i;
* addition at t > t0: j ∉ N_i joins when ‖p_ij‖ < r_i − ε;
* removal at t > t0: j ∈ N_i leaves when ‖p_ij‖ ≥ r_i;
* otherwise the previous membership is kept (the memory of the process).

With a common radius r the graph stays undirected (both directions of a pair switch together);
with per-agent radii r_i the edge j → i (agent i receives from j) follows r_i, so the process is
applied per direction (a proximity digraph, Section 2.3.1 / 4.2).

Speed: a :class:`Topology` keeps a *candidate list* (Verlet list) of the unordered pairs closer
than ``max(r) + skin`` at reference positions ``p_ref``, found once with a KD-tree, plus one
membership flag per candidate and direction. ``update_topology`` only re-measures the
candidates (O(E) numpy) and re-runs the KD-tree when some agent moved more than ``skin / 2``
since ``p_ref``; then no pair outside the list can be closer than ``max(r)``, so the result is
exactly the one a full KD-tree query would give.

Identity contract (``sim``, ``run`` and the monitors detect switches by it): ``update_topology``
returns the *same* object when no edge changed and a *new* one whenever an edge changed. The
edge set of a :class:`Topology` never changes; its candidate list is a cache that an update may
refresh in place (a rebuild that changes no edge), which leaves every holder of the object with
a list that is exact for its ``p_ref``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fleetctl.graph.neighbours import Neighbours

#: fleets at least this large use the compiled kernels (numba is imported lazily, so small
#: runs never pay its start-up); the numpy path is the reference.
KERNEL_MIN_AGENTS = 64


def _kernels(n: int):
    """fleetctl.graph._kernels for fleets of at least KERNEL_MIN_AGENTS agents (imported on first
    use: numba's start-up costs a second or two), else None (numpy is faster there)."""
    if n < KERNEL_MIN_AGENTS:
        return None
    from fleetctl.graph import _kernels as K

    return K


@dataclass(frozen=True, eq=False)
class Topology:
    """Neighbour structure plus the hysteresis memory (the edges are immutable; the candidate
    list ``cand_*``, ``on_*``, ``p_ref`` is a cache, see the module docstring).

    Attributes:
        neighbours: the current :class:`Neighbours` (dst receives from src, 0-based).
        radius: (N,) sensing radii r_i [m].
        epsilon: hysteresis ε ∈ [0, min r) [m]; None for a fixed graph.
        cand_a, cand_b: (C,) int64 candidate unordered pairs, cand_a < cand_b.
        on_ab: (C,) bool, edge cand_a → cand_b present (cand_b receives from cand_a).
        on_ba: (C,) bool, edge cand_b → cand_a present.
        p_ref: (N, n) positions at which the candidate list was built [m].
        skin: candidate-list margin [m].
        fixed: True for a fixed digraph (Section 3.1): updates never change it.
        common: True for a common sensing radius (undirected graph, see ``n_pairs``).
        received: None (the thesis: every receiver uses its neighbours' true current states), or
            ``(p_j, v_j, a_j)``, each (E, n) [m, m/s, m/s²] (``a_j`` may be None): the state of
            edge k's sender as its receiver ``dst[k]`` last received it over the radio (a
            communication model, :mod:`fleetctl.sim.network`); the laws then use these instead
            of ``p[src]``, ``v[src]``, ``a[src]``.
    """

    neighbours: Neighbours
    radius: np.ndarray
    epsilon: float | None = None
    cand_a: np.ndarray | None = None
    cand_b: np.ndarray | None = None
    on_ab: np.ndarray | None = None
    on_ba: np.ndarray | None = None
    p_ref: np.ndarray | None = None
    skin: float = 0.0
    fixed: bool = False
    common: bool = False
    received: tuple | None = None

    @property
    def n_pairs(self) -> int | None:
        """For a common radius the edge list is [one direction of each pair, then the reverses]:
        the number of pairs P (edges k < P and k + P are reverses). None otherwise."""
        if not self.common:
            return None
        return self.neighbours.n_edges // 2

    @property
    def n_edges(self) -> int:
        return self.neighbours.n_edges


def fixed_topology(nb: Neighbours) -> Topology:
    """A fixed digraph (Section 3.1) wrapped as a Topology; :func:`update_topology` returns it."""
    return Topology(neighbours=nb, radius=np.full(nb.n_agents, np.inf), fixed=True)


def _common(radius: np.ndarray) -> bool:
    return bool(radius.size == 0 or np.all(radius == radius[0]))


def _candidates(p: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    if p.shape[0] < 2:
        z = np.zeros(0, dtype=np.int64)
        return z, z.copy()
    pairs = cKDTree(p).query_pairs(reach, output_type="ndarray")
    if pairs.size == 0:
        z = np.zeros(0, dtype=np.int64)
        return z, z.copy()
    pairs = pairs.astype(np.int64, copy=False)
    return pairs[:, 0].copy(), pairs[:, 1].copy()


def _dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = p[a] - p[b]
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def _neighbours(n: int, a, b, on_ab, on_ba) -> Neighbours:
    src = np.concatenate([a[on_ab], b[on_ba]])
    dst = np.concatenate([b[on_ab], a[on_ba]])
    return Neighbours(n, src, dst, np.ones(src.shape[0]))


def initial_topology(p: np.ndarray, radius, epsilon: float, skin: float | None = None) -> Topology:
    """Initial neighbourhoods N_i(t0) = {j : ‖p_ij‖ < r_i} of positions p (N, n) [m].

    Args:
        p: (N, n) positions [m].
        radius: scalar r or (N,) r_i [m].
        epsilon: hysteresis ε ∈ [0, min r) [m] (0 gives the plain proximity graph).
        skin: candidate-list margin [m]; default 0.1·max(r).
    """
    p = np.asarray(p, dtype=float)
    n = p.shape[0]
    r = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()
    rmax = float(r.max()) if n else 0.0
    if not 0.0 <= epsilon < (float(r.min()) if n else np.inf):
        raise ValueError(f"hysteresis ε = {epsilon} must be in [0, min r = {r.min() if n else 0})")
    skin = 0.1 * rmax if skin is None else float(skin)
    a, b = _candidates(p, rmax + skin)
    d = _dist(p, a, b)
    if _common(r):
        on_ab = d < rmax
        on_ba = on_ab
    else:
        on_ab = d < r[b]
        on_ba = d < r[a]
    nb = _neighbours(n, a, b, on_ab, on_ba)
    return Topology(nb, r, float(epsilon), a, b, on_ab, on_ba, p.copy(), skin, common=_common(r))


def _rebuild(topo: Topology, p: np.ndarray):
    """New candidate list at p, carrying the membership flags of the pairs that survive."""
    n = p.shape[0]
    rmax = float(topo.radius.max())
    a, b = _candidates(p, rmax + topo.skin)
    on_ab = np.zeros(a.shape[0], dtype=bool)
    on_ba = np.zeros(a.shape[0], dtype=bool)
    if a.size and topo.cand_a.size:
        new_keys = a * n + b  # query_pairs returns sorted i < j pairs; sort keys to be safe
        order = np.argsort(new_keys, kind="stable")
        sk = new_keys[order]
        for flags_old, flags_new in ((topo.on_ab, on_ab), (topo.on_ba, on_ba)):
            old = topo.cand_a[flags_old] * n + topo.cand_b[flags_old]
            if old.size == 0:
                continue
            pos = np.searchsorted(sk, old)
            pos = np.minimum(pos, sk.size - 1)
            hit = sk[pos] == old
            flags_new[order[pos[hit]]] = True
    return a, b, on_ab, on_ba


def update_topology(topo: Topology, p: np.ndarray) -> Topology:
    """One step of the hysteresis process (Definition 3.2) at positions p (N, n) [m].

    Returns ``topo`` itself when no edge changed (after refreshing its candidate list in place
    if it had to be rebuilt), else a new :class:`Topology`. A fixed topology is returned
    unchanged.
    """
    if topo.fixed:
        return topo
    p = np.asarray(p, dtype=float)
    n = p.shape[0]
    rebuilt = False
    a, b, on_ab, on_ba = topo.cand_a, topo.cand_b, topo.on_ab, topo.on_ba
    _K = _kernels(n)
    fast = _K is not None and p.flags.c_contiguous and p.dtype == np.float64
    # A pair's distance changes by at most ‖Δp_i − c‖ + ‖Δp_j − c‖ for any common shift c, so
    # the candidate list stays exact while every agent moved less than skin/2 relative to the
    # mean displacement c (a flock translating together needs no rebuild).
    if fast:
        far = n and _K.max_sq_displacement(p, topo.p_ref) > (0.5 * topo.skin) ** 2
    else:
        disp = p - topo.p_ref
        disp = disp - disp.mean(axis=0)
        far = n and float(np.einsum("ij,ij->i", disp, disp).max()) > (0.5 * topo.skin) ** 2
    if far:
        a, b, on_ab, on_ba = _rebuild(topo, p)
        rebuilt = True
    r, eps = topo.radius, topo.epsilon
    if topo.common:
        rr = float(r[0]) if r.size else 0.0
        if fast:
            new_ab = np.empty(a.shape[0], dtype=bool)
            changed = _K.hysteresis_common_kernel(p, a, b, on_ab, rr, eps, new_ab) > 0
        else:
            d = _dist(p, a, b)
            new_ab = np.where(on_ab, d < rr, d < rr - eps)
            changed = not np.array_equal(new_ab, on_ab)
        new_ba = new_ab
    else:
        d = _dist(p, a, b)
        rb, ra = r[b], r[a]
        new_ab = np.where(on_ab, d < rb, d < rb - eps)
        new_ba = np.where(on_ba, d < ra, d < ra - eps)
        changed = not (np.array_equal(new_ab, on_ab) and np.array_equal(new_ba, on_ba))
    if not rebuilt and not changed:
        return topo
    if rebuilt:
        nb = _neighbours(n, a, b, new_ab, new_ba)
        if nb.n_edges == topo.neighbours.n_edges and _same_edges(nb, topo.neighbours):
            # same edge set: same object, with the new candidate list (a cache, not the state)
            for name, val in (("cand_a", a), ("cand_b", b), ("on_ab", new_ab), ("on_ba", new_ba),
                              ("p_ref", p.copy())):
                object.__setattr__(topo, name, val)
            return topo
        return Topology(nb, r, eps, a, b, new_ab, new_ba, p.copy(), topo.skin, common=topo.common)
    nb = _neighbours(n, a, b, new_ab, new_ba)
    return Topology(nb, r, eps, a, b, new_ab, new_ba, topo.p_ref, topo.skin, common=topo.common)


def _same_edges(x: Neighbours, y: Neighbours) -> bool:
    n = x.n_agents
    kx = np.sort(x.dst * n + x.src)
    ky = np.sort(y.dst * n + y.src)
    return bool(np.array_equal(kx, ky))


def hysteresis_reference(prev: set[tuple[int, int]] | None, p: np.ndarray, radius, epsilon: float) -> set[tuple[int, int]]:
    """Slow reference of Definition 3.2 over all ordered pairs (tests, small N).

    Returns the set of (src, dst) edges (dst receives from src) after one step of the process
    from the previous edge set ``prev`` (None = initial neighbourhood ‖p_ij‖ < r_i).
    """
    p = np.asarray(p, dtype=float)
    n = p.shape[0]
    r = np.broadcast_to(np.asarray(radius, dtype=float), (n,))
    out = set()
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            dij = float(np.linalg.norm(p[i] - p[j]))
            if prev is None:
                keep = dij < r[i]
            elif (j, i) in prev:
                keep = dij < r[i]
            else:
                keep = dij < r[i] - epsilon
            if keep:
                out.add((j, i))
    return out
