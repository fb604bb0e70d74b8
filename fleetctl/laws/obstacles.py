"""Obstacles: the one parsed obstacle list, signed clearances, and the virtual agents of Lemma 4.3.

Every part of fleetctl that deals with a mission's obstacles (the flocking law (4.28), ``sim``'s
``min_obstacle_clearance``, the runtime monitor, ``run``, the figures, the mission loader's
checks) reads them through :func:`parse_obstacles` and measures them with
:meth:`Obstacles.clearances` / :meth:`Obstacles.min_clearance`; nothing else parses the mission's
``obstacles`` list.

Virtual agents (Lemma 4.3, Section 4.1.3), vectorised over agents.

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

import math
from dataclasses import dataclass

import numpy as np


class ObstacleError(ValueError):
    """An obstacle entry that cannot be used; ``field`` is its path below the entry (e.g.
    ``"wall.normal"``)."""

    def __init__(self, reason: str, field: str):
        super().__init__(reason)
        self.reason = reason
        self.field = field


@dataclass(frozen=True, eq=False)
class Sphere:
    """A ball obstacle: ``center`` (n,) [m], ``radius`` r̃_k > 0 [m]."""

    center: np.ndarray
    radius: float

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """‖p_i − y_k‖ − r̃_k (N,) [m] for positions p (N, n): negative inside."""
        return np.linalg.norm(p - self.center, axis=1) - self.radius


@dataclass(frozen=True, eq=False)
class Wall:
    """A half-space boundary through ``point`` (n,) [m] with unit ``normal`` (n,) into free space."""

    point: np.ndarray
    normal: np.ndarray

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """(p_i − y_k)·a_k (N,) [m] for positions p (N, n): negative behind the wall."""
        return (p - self.point) @ self.normal


@dataclass(frozen=True, eq=False)
class Obstacles:
    """A mission's obstacles, parsed: spheres, then walls, each in mission order (the obstacle
    index k of :class:`VirtualAgents` and of :meth:`clearances` columns)."""

    spheres: tuple[Sphere, ...] = ()
    walls: tuple[Wall, ...] = ()

    def __len__(self) -> int:
        return len(self.spheres) + len(self.walls)

    def __bool__(self) -> bool:
        return len(self) > 0

    @property
    def sphere_pairs(self) -> tuple:
        """((centre (n,), radius), ...) as :func:`virtual_agents` takes them."""
        return tuple((s.center, s.radius) for s in self.spheres)

    @property
    def wall_pairs(self) -> tuple:
        """((point (n,), unit normal (n,)), ...) as :func:`virtual_agents` takes them."""
        return tuple((w.point, w.normal) for w in self.walls)

    @classmethod
    def from_pairs(cls, spheres=(), walls=()) -> "Obstacles":
        """From ``[(centre, radius), ...]`` and ``[(point, normal), ...]`` (normals need not be
        unit length; a zero normal raises :class:`ObstacleError`)."""
        return cls(tuple(_sphere(c, r) for c, r in spheres), tuple(_wall(y, a) for y, a in walls))

    def _all(self):
        return self.spheres + self.walls

    def clearances(self, p) -> np.ndarray:
        """Signed distance of every agent to every obstacle surface, (N, M) [m], negative inside;
        columns spheres first, then walls."""
        p = np.asarray(p, float)
        if not self:
            return np.zeros((p.shape[0], 0))
        return np.stack([ob.signed_distance(p) for ob in self._all()], axis=1)

    def min_clearance(self, p) -> float:
        """Smallest signed distance [m] of any agent to any obstacle surface; ``inf`` without
        obstacles."""
        p = np.asarray(p, float)
        best = math.inf
        for ob in self._all():
            best = min(best, float(ob.signed_distance(p).min()))
        return best


def _sphere(center, radius) -> Sphere:
    return Sphere(np.asarray(center, float), float(radius))


def _wall(point, normal) -> Wall:
    a = np.asarray(normal, float)
    nrm = np.linalg.norm(a)
    if nrm == 0:
        raise ObstacleError("normal must be non-zero", "wall.normal")
    return Wall(np.asarray(point, float), a / nrm)


def parse_obstacle(spec) -> Sphere | Wall:
    """One mission obstacle entry (``{sphere: {center, radius}}`` or ``{wall: {point, normal}}``,
    :class:`fleetctl.mission.schema.Obstacle`) as a :class:`Sphere` or :class:`Wall` (the normal
    made unit length). Raises :class:`ObstacleError` for a zero normal."""
    if spec.sphere is not None:
        return _sphere(spec.sphere.center, spec.sphere.radius)
    return _wall(spec.wall.point, spec.wall.normal)


def parse_obstacles(specs) -> Obstacles:
    """The mission's ``obstacles`` list (``mission.model.obstacles``) as :class:`Obstacles`."""
    parsed = [parse_obstacle(s) for s in specs]
    return Obstacles(tuple(o for o in parsed if isinstance(o, Sphere)),
                     tuple(o for o in parsed if isinstance(o, Wall)))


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
