"""Fleet metrics shared by the summaries of ``sim``, ``run`` and ``replay``.

All functions take arrays over agents in the mission frame (metres, seconds) and are cheap
enough to call every control tick (KD-tree based, no N² Python loops).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from fleetctl.graph.neighbours import (
    algebraic_connectivity,
    is_connected,
    is_strongly_connected,
    proximity_neighbours,
)


def min_pair_distance(p: np.ndarray) -> float:
    """Smallest ||p_i - p_j|| over pairs i != j of positions (N, n) [m]; inf for N < 2."""
    p = np.asarray(p, dtype=float)
    if p.shape[0] < 2:
        return float("inf")
    d, _ = cKDTree(p).query(p, k=2)
    return float(d[:, 1].min())


def nearest_neighbour_distance(p: np.ndarray) -> np.ndarray:
    """(N,) distance from each agent to its nearest other agent [m] (inf for N < 2)."""
    p = np.asarray(p, dtype=float)
    if p.shape[0] < 2:
        return np.full(p.shape[0], np.inf)
    d, _ = cKDTree(p).query(p, k=2)
    return d[:, 1]


def velocity_spread(v: np.ndarray) -> float:
    """max ||v_i - v_j|| over pairs [m/s] (exact: the diameter of the velocity point set)."""
    v = np.asarray(v, dtype=float)
    if v.shape[0] < 2:
        return 0.0
    if v.shape[0] <= 256:
        diff = v[:, None, :] - v[None, :, :]
        return float(np.sqrt((diff**2).sum(-1)).max())
    from scipy.spatial import ConvexHull
    from scipy.spatial import QhullError

    if v.shape[1] == 1:
        return float(v.max() - v.min())
    try:  # the diameter is attained between hull vertices
        h = v[ConvexHull(v).vertices]
    except QhullError:  # degenerate (collinear / coplanar) set: exact chunked all-pairs
        h = v
    best = 0.0
    for k in range(0, h.shape[0], 512):
        blk = h[k:k + 512]
        d2 = ((blk[:, None, :] - h[None, :, :]) ** 2).sum(-1)
        best = max(best, float(d2.max()))
    return float(np.sqrt(best))


def position_spread(p: np.ndarray) -> float:
    """max ||p_i - p_j|| over pairs [m]."""
    return velocity_spread(p)


def input_ratio(u: np.ndarray, bounds) -> float | None:
    """max_i ||u_i|| / û_i for inputs (N, n) and bounds (N,) or scalar; None without bounds."""
    if bounds is None:
        return None
    b = np.broadcast_to(np.asarray(bounds, dtype=float), (np.asarray(u).shape[0],))
    return float((np.linalg.norm(u, axis=1) / b).max())


def connectivity(p: np.ndarray, radius) -> dict:
    """Connectivity of the proximity graph of p (N, n) for radius r (scalar) or r_i (N,).

    Returns ``{"connected": bool, "strongly_connected": bool | None, "lambda2": float,
    "n_edges": int}``; ``strongly_connected`` is None for a common radius (undirected graph).
    """
    nb = proximity_neighbours(p, radius)
    directed = np.ndim(radius) > 0 and not np.allclose(radius, np.asarray(radius).flat[0])
    return {
        "connected": is_connected(nb),
        "strongly_connected": is_strongly_connected(nb) if directed else None,
        "lambda2": algebraic_connectivity(nb),
        "n_edges": nb.n_edges,
    }
