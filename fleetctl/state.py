"""Typed fleet state: arrays over agents in the mission frame.

The mission frame is ENU (x east, y north, z up), metres and seconds. Arrays over agents have a
leading agent axis (0-based agent index; agent ``k`` in mission files is row ``k - 1``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FleetState:
    """State of N agents in n dimensions.

    Attributes:
        t: time [s].
        p: positions, shape (N, n) [m; mission frame ENU].
        v: velocities, shape (N, n) [m/s; mission frame ENU].
        a: last applied accelerations, shape (N, n) [m/s²], or ``None``. Used by the laws that
            Assumption 3.1 allows to use neighbours' accelerations (3.24)-(3.26), (3.47)-(3.49).
    """

    t: float
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray | None = None

    @property
    def n_agents(self) -> int:
        return int(self.p.shape[0])

    @property
    def dim(self) -> int:
        return int(self.p.shape[1])


@dataclass(frozen=True)
class LeaderState:
    """State of the (virtual) leader, agent 0 in the thesis.

    Attributes:
        p: position, shape (n,) [m; ENU].
        v: velocity, shape (n,) [m/s; ENU].
        a: acceleration, shape (n,) [m/s²; ENU].
    """

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
