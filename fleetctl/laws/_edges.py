"""Edge-list helpers shared by the laws: per-edge differences and sums into receiving agents."""

from __future__ import annotations

import numpy as np


def edge_sum(dst: np.ndarray, vals: np.ndarray, n_agents: int) -> np.ndarray:
    """Σ over edges k with dst[k] = i of vals[k]: (E,) -> (N,), (E, n) -> (N, n)."""
    if vals.ndim == 1:
        return np.bincount(dst, weights=vals, minlength=n_agents)
    out = np.empty((n_agents, vals.shape[1]))
    for k in range(vals.shape[1]):
        out[:, k] = np.bincount(dst, weights=vals[:, k], minlength=n_agents)
    return out


def row_norm(x: np.ndarray) -> np.ndarray:
    """‖x_k‖ for each row of x (E, n) -> (E,)."""
    return np.sqrt(np.einsum("ij,ij->i", x, x))
