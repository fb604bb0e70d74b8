"""Obstacle-induced virtual agents (Lemma 4.3, Section 4.1.3), vectorised over agents.

Obstacles are spheres ``(y_k, r̃_k)`` (centre [m], radius [m]) and walls ``(y_k, a_k)`` (a point
of the boundary hyperplane [m] and its unit normal pointing into free space). For agent i and
obstacle k (Lemma 4.3):

* wall:   p̌_ik = P p_i + (I − P) y_k,  v̌_ik = P v_i,  P = I − a_k a_kᵀ;
* sphere: p̌_ik = μ p_i + (1 − μ) y_k,  v̌_ik = μ P v_i,  μ = r̃_k/‖p_i − y_k‖,
          a_k = (p_i − y_k)/‖p_i − y_k‖,  P = I − a_k a_kᵀ,

i.e. the projection of the agent onto the obstacle surface, moving with the projection of the
agent's velocity. The distance ‖p_i − p̌_ik‖ is the distance to the surface, and
(p_i − p̌_ik)/‖p_i − p̌_ik‖ = a_k (the outward normal at p̌_ik). Agent i is a neighbour of
obstacle k (4.27) when that distance is ≤ r_o. We report the *signed* distance s (negative
inside the obstacle) and always use the outward normal a_k as the direction, so the repulsion of
(4.28) pushes out of an obstacle even from inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VirtualAgents:
    """K agent-obstacle pairs with agent i within range r_o of obstacle k.

    Attributes:
        agent: (K,) int64 agent index i.
        obstacle: (K,) int64 obstacle index k (spheres first, then walls, in mission order).
        s: (K,) signed distance to the surface [m] (‖p_i − p̌_ik‖ outside).
        normal: (K, n) unit outward normal a at the virtual agent.
        p: (K, n) virtual agent positions p̌_ik [m].
        v: (K, n) virtual agent velocities v̌_ik [m/s].
    """

    agent: np.ndarray
    obstacle: np.ndarray
    s: np.ndarray
    normal: np.ndarray
    p: np.ndarray
    v: np.ndarray

    @property
    def size(self) -> int:
        return int(self.agent.shape[0])


def virtual_agents(p, v, spheres, walls, reach: float) -> VirtualAgents:
    """Virtual agents (Lemma 4.3) of every agent within ``reach`` = r_o of an obstacle.

    Args:
        p, v: (N, n) agent positions [m] / velocities [m/s].
        spheres: sequence of (centre (n,), radius) pairs.
        walls: sequence of (point (n,), unit normal (n,)) pairs.
        reach: r_o [m].
    """
    p = np.asarray(p, float)
    v = np.asarray(v, float)
    N, n = p.shape
    parts = []
    k = 0
    for centre, rad in spheres:
        y = np.asarray(centre, float)
        d = p - y
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        s = dist - float(rad)
        idx = np.nonzero(s <= reach)[0]
        if idx.size:
            dd = np.maximum(dist[idx], 1e-12)
            a = d[idx] / dd[:, None]
            mu = float(rad) / dd
            vi = v[idx]
            pv = y + float(rad) * a
            vv = mu[:, None] * (vi - a * np.einsum("ij,ij->i", a, vi)[:, None])
            parts.append((idx, np.full(idx.size, k), s[idx], a, pv, vv))
        k += 1
    for point, normal in walls:
        y = np.asarray(point, float)
        a0 = np.asarray(normal, float)
        a0 = a0 / np.linalg.norm(a0)
        s = (p - y) @ a0
        idx = np.nonzero(s <= reach)[0]
        if idx.size:
            pi, vi = p[idx], v[idx]
            a = np.broadcast_to(a0, (idx.size, n)).copy()
            pv = pi - a * s[idx][:, None]
            vv = vi - a * (vi @ a0)[:, None]
            parts.append((idx, np.full(idx.size, k), s[idx], a, pv, vv))
        k += 1
    if not parts:
        zi = np.zeros(0, dtype=np.int64)
        zf = np.zeros((0, n))
        return VirtualAgents(zi, zi.copy(), np.zeros(0), zf, zf.copy(), zf.copy())
    cat = [np.concatenate([q[m] for q in parts]) for m in range(6)]
    return VirtualAgents(cat[0].astype(np.int64), cat[1].astype(np.int64), cat[2], cat[3], cat[4], cat[5])


def virtual_agent_reference(p_i, v_i, obstacle, kind: str):
    """Slow reference of Lemma 4.3 for one agent and one obstacle (tests): (p̌, v̌) with the
    projection matrix P written out as in the thesis."""
    p_i = np.asarray(p_i, float)
    v_i = np.asarray(v_i, float)
    n = p_i.shape[0]
    I = np.eye(n)
    if kind == "wall":
        y, a = (np.asarray(x, float) for x in obstacle)
        a = a / np.linalg.norm(a)
        P = I - np.outer(a, a)
        return P @ p_i + (I - P) @ y, P @ v_i
    y, rad = np.asarray(obstacle[0], float), float(obstacle[1])
    mu = rad / np.linalg.norm(p_i - y)
    a = (p_i - y) / np.linalg.norm(p_i - y)
    P = I - np.outer(a, a)
    return mu * p_i + (1 - mu) * y, mu * P @ v_i
