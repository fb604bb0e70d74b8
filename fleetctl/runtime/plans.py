"""Pure planners of take-off, form-up and landing: arrays in, arrays out, no link, no clock.

Frames: mission ENU [m]; arrays in agent order; ``is_rover`` (N,) bool marks ground vehicles.

- :func:`takeoff_plan`: each vehicle's mission altitude, which vehicles must move to their
  mission positions, and the take-off altitude of each (a private layer for movers).
- :func:`rover_formup_conflict`: the closest approach of rovers driving straight to their
  mission positions (they cannot use layers), to refuse a form-up before arming.
- :func:`landing_spots`: sideways moves that keep every multicopter from landing on a rover.

The executor that flies these plans is :mod:`fleetctl.runtime.formup`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fleetctl.link import frames

MOVE_TOL_M = 0.5  # a vehicle further than this (horizontally) from its mission position moves


@dataclass(frozen=True, eq=False)
class TakeoffPlan:
    """Attributes:
        final_z: (N,) mission altitude [m] (2-D: ``altitude + k·altitude_stagger``; 3-D: the
            mission's z; rovers: the ground they stand on).
        movers: (M,) indices of the vehicles that fly to their mission (x, y) (empty without
            form-up).
        layer: (N,) take-off altitude [m]: movers that fly climb to their own layer above
            everybody's mission altitude, everybody else to ``final_z``.
    """

    final_z: np.ndarray
    movers: np.ndarray
    layer: np.ndarray


def takeoff_plan(p3: np.ndarray, target_p: np.ndarray, dim: int, alt: np.ndarray, is_rover: np.ndarray,
                 formup: bool, layer_gap: float, min_separation: float, layer_offset: float = 0.0) -> TakeoffPlan:
    """Plan take-off from the measured positions ``p3`` (N, 3) to the mission positions
    ``target_p`` (N, dim) with the 2-D layer altitudes ``alt`` (N,).

    Movers (more than :data:`MOVE_TOL_M` from their mission (x, y), only when ``formup``)
    that fly take layers ``base + k·gap``, k = 0, 1, ... in agent order, with
    ``gap = layer_gap + min_separation`` and ``base`` = the highest mission altitude + gap:
    their level legs are then at distinct altitudes, above every vertical leg. ``layer_offset``
    [m] raises every mover's layer (a decentralised agent plans alone: it passes the offset that
    puts it in the layer its agent number gives it within the fleet's plan).
    """
    final_z = alt.copy() if dim < 3 else target_p[:, 2].copy()
    final_z[is_rover] = p3[is_rover, 2]
    xy_err = np.linalg.norm(p3[:, :2] - frames.lift(target_p, dim, 0)[:, :2], axis=1)
    movers = np.nonzero(xy_err > MOVE_TOL_M)[0] if formup else np.zeros(0, dtype=int)
    air = np.nonzero(~is_rover)[0]
    gap = layer_gap + min_separation
    base = float(final_z[air].max()) + gap if len(air) else 0.0
    layer = final_z.copy()
    for j, i in enumerate(i for i in movers if not is_rover[i]):  # rovers form up on the ground
        layer[i] = base + gap * j + layer_offset
    return TakeoffPlan(final_z, movers, layer)


def rover_formup_conflict(p0: np.ndarray, p1: np.ndarray, speed: float, dt: float = 0.05):
    """Closest approach of rovers driving straight from ``p0`` to ``p1`` ((R, 2) [m]) at
    ``speed`` [m/s], all starting together (those within :data:`MOVE_TOL_M` stay put).

    Sampled every ``dt`` seconds over the longest drive. Returns ``(distance [m], a, b)`` with
    a, b the rows (0-based) of the closest pair, or ``(inf, None, None)`` for fewer than 2.
    """
    n = len(p0)
    if n < 2:
        return math.inf, None, None
    d = p1 - p0
    L = np.linalg.norm(d, axis=1)
    moving = L > MOVE_TOL_M
    d = np.where(moving[:, None], d, 0.0)
    L = np.where(moving, L, 0.0)
    u = d / np.maximum(L, 1e-9)[:, None]
    T = float(L.max()) / speed
    worst = (math.inf, None, None)
    for tau in np.linspace(0.0, T, max(2, int(T / dt) + 2)):
        q = p0 + u * np.minimum(speed * tau, L)[:, None]
        dd = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=2)
        dd[np.arange(n), np.arange(n)] = np.inf
        k = int(np.argmin(dd))
        if dd.flat[k] < worst[0]:
            worst = (float(dd.flat[k]), k // n, k % n)
    return worst


@dataclass(frozen=True, eq=False)
class LandingSpots:
    """Attributes:
        target: (N, 3) [m] where each vehicle should be before landing (unchanged rows for
            vehicles that need not move).
        moved: indices of the multicopters that fly aside.
        stuck: indices of the multicopters near a rover without a clear spot nearby.
    """

    target: np.ndarray
    moved: list
    stuck: list


RING_FACTORS = (1.0, 1.5, 2.0, 3.0)   # search radii, in units of the clearance
RING_POINTS = 16                      # candidate spots per ring


def landing_spots(p3: np.ndarray, is_rover: np.ndarray, alive: np.ndarray, clear: float) -> LandingSpots:
    """Spots for the live multicopters at least ``clear`` [m] (horizontally) from every live
    rover and from each other's spots.

    A multicopter already that far from every rover stays; the others, in agent order, take
    the first clear point on rings of radius ``clear · RING_FACTORS`` (``RING_POINTS`` per
    ring, from east counter-clockwise) around them, at their altitude, checked against the
    spots of the multicopters before them.
    """
    target = p3.copy()
    rv = np.nonzero(is_rover & alive)[0]
    qd = np.nonzero(~is_rover & alive)[0]
    moved, stuck = [], []
    if not len(rv) or not len(qd):
        return LandingSpots(target, moved, stuck)
    rxy = p3[rv, :2]
    for i in qd:
        dist = np.linalg.norm(rxy - p3[i, :2], axis=1)
        if dist.min() >= clear:
            continue
        best = None
        for rad in tuple(f * clear for f in RING_FACTORS):
            for ang in np.linspace(0, 2 * np.pi, RING_POINTS, endpoint=False):
                q = p3[i, :2] + rad * np.array([np.cos(ang), np.sin(ang)])
                others = target[qd[qd != i], :2]
                if (np.linalg.norm(rxy - q, axis=1).min() >= clear
                        and (not len(others) or np.linalg.norm(others - q, axis=1).min() >= clear)):
                    best = q
                    break
            if best is not None:
                break
        if best is None:
            stuck.append(i)
            continue
        target[i, :2] = best
        moved.append(i)
    return LandingSpots(target, moved, stuck)
