"""Neighbour structures and proximity graphs.

A :class:`Neighbours` is a digraph over N agents stored as edge arrays. Edge ``k`` means that
agent ``dst[k]`` *receives* information from agent ``src[k]`` (``src[k]`` is an in-neighbour of
``dst[k]``, i.e. ``src[k]`` is in N_i for i = ``dst[k]``). An undirected graph stores both
directions. Laws compute one term per edge and sum it into the receiving agent, so agent i's
input visibly depends only on its own state and its in-neighbours'.

Proximity graphs (Section 2.3.1) are found with a KD-tree (``scipy.spatial.cKDTree``): a common
sensing radius r gives an undirected graph, per-agent radii r_i give the digraph in which j is a
neighbour of i when ||p_i - p_j|| < r_i.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class Neighbours:
    """Directed edge list over ``n_agents`` agents.

    Attributes:
        n_agents: N.
        src: (E,) int64, sending agent of each edge (0-based).
        dst: (E,) int64, receiving agent of each edge (0-based).
        weight: (E,) float64 edge weights a_ij (1.0 when unweighted).
    """

    n_agents: int
    src: np.ndarray
    dst: np.ndarray
    weight: np.ndarray

    @staticmethod
    def from_pairs(n_agents: int, src, dst, weight=None) -> "Neighbours":
        src = np.asarray(src, dtype=np.int64).reshape(-1)
        dst = np.asarray(dst, dtype=np.int64).reshape(-1)
        if weight is None:
            weight = np.ones(src.shape[0])
        weight = np.asarray(weight, dtype=float).reshape(-1)
        order = np.lexsort((src, dst))
        return Neighbours(int(n_agents), src[order], dst[order], weight[order])

    @staticmethod
    def empty(n_agents: int) -> "Neighbours":
        z = np.zeros(0, dtype=np.int64)
        return Neighbours(int(n_agents), z, z.copy(), np.zeros(0))

    @property
    def n_edges(self) -> int:
        return int(self.src.shape[0])

    def adjacency(self) -> np.ndarray:
        """Dense (N, N) adjacency A with A[i, j] = a_ij > 0 iff j is an in-neighbour of i."""
        A = np.zeros((self.n_agents, self.n_agents))
        np.add.at(A, (self.dst, self.src), self.weight)
        return A

    def in_degree(self) -> np.ndarray:
        """(N,) number of in-neighbours of each agent."""
        return np.bincount(self.dst, minlength=self.n_agents)

    def edge_set(self) -> set[tuple[int, int]]:
        """Set of (src, dst) pairs."""
        return set(zip(self.src.tolist(), self.dst.tolist()))

    def is_symmetric(self) -> bool:
        s = self.edge_set()
        return all((b, a) in s for a, b in s)


def proximity_neighbours(p: np.ndarray, radius) -> Neighbours:
    """Proximity graph G(p) of positions ``p`` (N, n) [m].

    ``radius`` is a scalar r (undirected graph, edges where ||p_ij|| < r) or an (N,) array of
    per-agent sensing radii r_i (digraph: j -> i when ||p_i - p_j|| < r_i). Found with a KD-tree
    in O(N log N + E).
    """
    p = np.asarray(p, dtype=float)
    n = p.shape[0]
    r = np.asarray(radius, dtype=float)
    tree = cKDTree(p)
    if r.ndim == 0:
        pairs = tree.query_pairs(float(r), output_type="ndarray")
        if pairs.size == 0:
            return Neighbours.empty(n)
        a, b = pairs[:, 0], pairs[:, 1]
        d = np.linalg.norm(p[a] - p[b], axis=1)
        keep = d < r  # query_pairs uses <=; the thesis uses strict <
        a, b = a[keep], b[keep]
        return Neighbours.from_pairs(n, np.concatenate([a, b]), np.concatenate([b, a]))
    rmax = float(r.max()) if n else 0.0
    pairs = tree.query_pairs(rmax, output_type="ndarray")
    if pairs.size == 0:
        return Neighbours.empty(n)
    a, b = pairs[:, 0], pairs[:, 1]
    d = np.linalg.norm(p[a] - p[b], axis=1)
    # edge a -> b when b senses a (d < r_b); edge b -> a when d < r_a
    ab = d < r[b]
    ba = d < r[a]
    src = np.concatenate([a[ab], b[ba]])
    dst = np.concatenate([b[ab], a[ba]])
    return Neighbours.from_pairs(n, src, dst)


def laplacian(nb: Neighbours) -> np.ndarray:
    """Laplacian L = D - A (2.8) of the weighted digraph, (N, N); rows sum to zero."""
    A = nb.adjacency()
    return np.diag(A.sum(axis=1)) - A


def algebraic_connectivity(nb: Neighbours) -> float:
    """λ2 of the symmetrised Laplacian (Fiedler value); > 0 iff the graph is connected."""
    if nb.n_agents < 2:
        return 0.0
    A = nb.adjacency()
    A = 0.5 * (A + A.T)
    L = np.diag(A.sum(axis=1)) - A
    w = np.linalg.eigvalsh(L)
    return float(w[1])


def _components(n: int, src: np.ndarray, dst: np.ndarray, connection: str) -> int:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    M = coo_matrix((np.ones(src.shape[0]), (src, dst)), shape=(n, n))
    k, _ = connected_components(M, directed=True, connection=connection)
    return int(k)


def is_connected(nb: Neighbours) -> bool:
    """True when the underlying undirected graph is connected (weakly connected digraph)."""
    if nb.n_agents <= 1:
        return True
    return _components(nb.n_agents, nb.src, nb.dst, "weak") == 1


def is_strongly_connected(nb: Neighbours) -> bool:
    """True when every agent can reach every other along directed edges."""
    if nb.n_agents <= 1:
        return True
    return _components(nb.n_agents, nb.src, nb.dst, "strong") == 1


def has_spanning_tree(nb: Neighbours, root: int | None = None) -> bool:
    """True when the digraph has a directed spanning tree (Prop. 2.1), rooted at ``root`` if given.

    Information flows src -> dst, so a spanning tree rooted at k means k reaches every agent.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order

    n = nb.n_agents
    if n <= 1:
        return True
    M = coo_matrix((np.ones(nb.n_edges), (nb.src, nb.dst)), shape=(n, n)).tocsr()
    roots = [root] if root is not None else range(n)
    for k in roots:
        order = breadth_first_order(M, k, directed=True, return_predecessors=False)
        if order.shape[0] == n:
            return True
    return False
