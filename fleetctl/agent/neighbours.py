"""What one agent knows of the others: the newest state heard from each, and its neighbour set.

:class:`NeighbourTable` keeps, per other agent j, the newest state heard (zero-order hold: it
is used as it came, no extrapolation) and drops j when that state's time stamp is older than
``timeout_s`` (the mission's ``network.neighbour_timeout_s``). :class:`RowHysteresis` is the
hysteresis process of Definition 3.2 for one receiving agent i (the same rule as
:func:`fleetctl.graph.hysteresis.hysteresis_reference`, row i only), on the distance from the
agent's own current position to j's last heard one:

* at the start: j ∈ N_i iff ‖p_ij‖ < r_i;
* later: j ∉ N_i joins when ‖p_ij‖ < r_i − ε; j ∈ N_i leaves when ‖p_ij‖ ≥ r_i;
* a j no longer heard (timed out) leaves at once, and joins again only by the addition rule.

A fixed digraph (consensus-digraph, Section 3.1) takes its in-neighbours from the mission's
edges, among those heard. Agents are 0-based here (``agent - 1`` of the broadcast).
"""

from __future__ import annotations

import numpy as np


class NeighbourTable:
    """Newest state per other agent (0-based index -> :class:`~fleetctl.agent.swarm.Heard`)."""

    def __init__(self, n: int, me: int, timeout_s: float):
        self.n, self.me, self.timeout_s = int(n), int(me), float(timeout_s)
        self.last: dict = {}
        self.heard_ever: set = set()

    def update(self, heard) -> None:
        """Take the newer of each agent's states (a late copy never replaces a newer one)."""
        for h in heard:
            j = h.agent - 1
            if not 0 <= j < self.n or j == self.me:
                continue
            old = self.last.get(j)
            if old is None or h.stamp > old.stamp:
                self.last[j] = h
                self.heard_ever.add(j)

    def expire(self, now: float) -> list:
        """Drop agents whose newest state is older than the timeout at ``now`` [s since epoch];
        returns the dropped (0-based)."""
        gone = [j for j, h in self.last.items() if now - h.stamp > self.timeout_s]
        for j in gone:
            del self.last[j]
        return gone

    def current(self) -> dict:
        return dict(self.last)


class RowHysteresis:
    """Definition 3.2 for receiving agent ``me`` with radius ``r`` [m] and ε [m]; ``fixed``:
    (k,) 0-based in-neighbours of a fixed digraph (no proximity rule), else None."""

    def __init__(self, me: int, r: float, epsilon: float | None, fixed=None):
        self.me, self.r = int(me), float(r)
        self.eps = 0.0 if epsilon is None else float(epsilon)
        self.fixed = None if fixed is None else set(int(j) for j in fixed)
        self.members: set | None = None

    def start(self, p_me: np.ndarray, others: dict) -> set:
        """Initial set from positions ``others`` {j: p (dim,)} (e.g. the mission's, or heard)."""
        if self.fixed is not None:
            self.members = {j for j in others if j in self.fixed}
        else:
            self.members = {j for j, p in others.items() if float(np.linalg.norm(p_me - p)) < self.r}
        return set(self.members)

    def update(self, p_me: np.ndarray, heard: dict) -> tuple[set, set, set]:
        """One step with the heard positions {j: p (dim,)}; (members, joined, left)."""
        old = self.members if self.members is not None else set()
        if self.fixed is not None:
            new = {j for j in heard if j in self.fixed}
        else:
            new = set()
            for j, p in heard.items():
                d = float(np.linalg.norm(p_me - p))
                if (d < self.r) if j in old else (d < self.r - self.eps):
                    new.add(j)
        self.members = new
        return set(new), new - old, old - new
