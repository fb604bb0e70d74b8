"""When a mission's goal is reached (the optional ``goal:`` block of a mission).

A goal is a set of tolerances that must all hold together for ``hold_s`` seconds of mission time
(not before ``after_s``). ``fleetctl run`` ends the flight there (Hold, then Land or Return, as
after the duration); ``fleetctl sim`` runs to the end and reports the time at which the goal
would have ended the flight (``goal_reached_t``, at its recording stride).

The quantities (all in the mission frame, ENU; agents that are lost are left out):

- ``velocity_spread`` [m/s]: 2·max_i ‖v_i − v̄‖ (v̄ the mean velocity), the alignment measure
  of the campaigns' convergence time, an upper bound of max_ij ‖v_i − v_j‖ within a factor 2.
  Flocking (4.4)'s velocity consensus, consensus of double integrators.
- ``position_spread`` [m]: 2·max_i ‖(p_i − o_i) − mean(p − o)‖, o_i the mission's ``offsets``
  (zero without them): agreement of the consensus laws (3.6)/(3.34), formation keeping.
- ``leader_velocity_error`` [m/s]: max_i ‖v_i − v_0(t)‖, the virtual leader's velocity
  (Theorem 4.2/4.4 followers).

Pure functions of arrays; :class:`GoalTracker` keeps the one number of state (since when the
goal holds) for a loop that sees one tick at a time.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["goal_holds", "goal_values", "goal_reached_time", "goal_time_from_series", "GoalTracker"]

_KEYS = ("velocity_spread", "position_spread", "leader_velocity_error")


def _spread(x: np.ndarray) -> float:
    if x.shape[0] < 2:
        return 0.0
    return 2.0 * float(np.sqrt(((x - x.mean(axis=0)) ** 2).sum(axis=1)).max())


def goal_values(goal, p: np.ndarray, v: np.ndarray, *, offsets=None, leader_v=None) -> dict[str, float]:
    """The goal's quantities at one instant: p, v (N, n) [m, m/s]; offsets (N, n) or None;
    leader_v (n,) or None. Only the quantities the goal names are computed; a leader error
    without a leader is +inf (never met)."""
    out: dict[str, float] = {}
    if goal.velocity_spread is not None:
        out["velocity_spread"] = _spread(np.asarray(v, float))
    if goal.position_spread is not None:
        q = np.asarray(p, float)
        if offsets is not None:
            q = q - np.asarray(offsets, float)
        out["position_spread"] = _spread(q)
    if goal.leader_velocity_error is not None:
        if leader_v is None:
            out["leader_velocity_error"] = math.inf
        else:
            dv = np.asarray(v, float) - np.asarray(leader_v, float)
            out["leader_velocity_error"] = float(np.sqrt((dv * dv).sum(axis=1)).max()) if dv.shape[0] else 0.0
    return out


def goal_holds(goal, values: dict[str, float]) -> bool:
    """Every named quantity strictly below its tolerance."""
    return all(values[k] < getattr(goal, k) for k in _KEYS if getattr(goal, k) is not None)


def goal_reached_time(goal, t: np.ndarray, p: np.ndarray, v: np.ndarray, *, offsets=None,
                      leader_v: np.ndarray | None = None) -> float | None:
    """First time [s] at which the goal has held for ``goal.hold_s`` without a break, counted
    from max(its start, ``after_s``), over samples t (T,), p, v (T, N, n), leader_v (T, n) or
    None; None if never. Resolution: the sampling of ``t``."""
    tr = GoalTracker(goal)
    for k in range(t.shape[0]):
        lv = None if leader_v is None else leader_v[k]
        if tr.update(float(t[k]), p[k], v[k], offsets=offsets, leader_v=lv):
            return tr.reached_t
    return None


def goal_time_from_series(goal, t: np.ndarray, values: dict[str, np.ndarray]) -> float | None:
    """:func:`goal_reached_time` from series of the goal's quantities already computed, each
    (T,) over the samples t (T,) (e.g. the campaigns' compiled loop, which keeps the velocity
    spread of every step). Every quantity the goal names must be given."""
    missing = [k for k in _KEYS if getattr(goal, k) is not None and k not in values]
    if missing:
        raise ValueError(f"goal needs the series {', '.join(missing)}")
    ok = np.ones(t.shape[0], dtype=bool)
    for k in _KEYS:
        if getattr(goal, k) is not None:
            ok &= np.asarray(values[k]) < getattr(goal, k)
    since = None
    for k in range(t.shape[0]):
        since, done = _hold_step(goal, since, float(t[k]), bool(ok[k]))
        if done:
            return float(t[k])
    return None


def _hold_step(goal, since: float | None, t: float, holds: bool) -> tuple[float | None, bool]:
    """One sample of the hold rule: (the start of the current stretch, reached at t)."""
    if not holds:
        return None, False
    since = t if since is None else since
    return since, t >= goal.after_s and t - max(since, goal.after_s) >= goal.hold_s - 1e-9


class GoalTracker:
    """Feeds one sample at a time: :meth:`update` returns True once the goal has held for
    ``hold_s`` (then ``reached_t`` is that time); ``values`` are the last sample's quantities."""

    def __init__(self, goal):
        self.goal = goal
        self.since: float | None = None
        self.reached_t: float | None = None
        self.values: dict[str, float] = {}

    def progress(self, t: float) -> str:
        """One line for a live view: each quantity against its tolerance and how long the goal
        has held, e.g. ``goal v_spread=0.083/0.1 held 1.2/3.0s`` (empty before the first sample)."""
        if not self.values:
            return ""
        short = {"velocity_spread": "v_spread", "position_spread": "p_spread", "leader_velocity_error": "leader_v_err"}
        parts = [f"{short[k]}={x:.3g}/{getattr(self.goal, k):g}" for k, x in self.values.items()]
        held = 0.0 if self.since is None else max(0.0, t - max(self.since, self.goal.after_s))
        if self.reached_t is not None:
            return "goal reached"
        return "goal " + " ".join(parts) + f" held {held:.1f}/{self.goal.hold_s:g}s"

    def update(self, t: float, p, v, *, offsets=None, leader_v=None) -> bool:
        if self.reached_t is not None:
            return True
        g = self.goal
        self.values = goal_values(g, p, v, offsets=offsets, leader_v=leader_v)
        self.since, done = _hold_step(g, self.since, t, goal_holds(g, self.values))
        if done:
            self.reached_t = t
        return done
