"""Evaluating a candidate exactly as ``fleetctl check`` does: :func:`certify` (the seeded draw,
redrawn when the mission asks for ``resample_until_valid``), and :class:`Target`, which counts
the checks one parameter's search makes and caches them. No condition is re-implemented here:
only the verdict of :func:`fleetctl.theory.check_mission` is used."""

from __future__ import annotations

import math

import numpy as np

from fleetctl.errors import FleetctlError


def certify(mission):
    """The :class:`~fleetctl.theory.CheckReport` ``fleetctl check`` prints for ``mission``:
    the seeded draw (``default_rng(mission.seed)``), redrawn when the mission asks for
    ``resample_until_valid``."""
    from fleetctl.mission.sampling import draw_initial_state
    from fleetctl.theory.check import check_mission

    draw = draw_initial_state(mission, np.random.default_rng(mission.model.seed), check=check_mission)
    return draw.report if draw.report is not None else check_mission(mission, draw.state)


def evaluate(mission, overrides: dict):
    """(variant mission, report) for ``overrides``; (None, None) when the values make the
    mission invalid (e.g. d ≥ r) — such a value does not hold."""
    try:
        m2 = mission.with_overrides(overrides)
        return m2, certify(m2)
    except FleetctlError:
        return None, None


def redraws(mission) -> bool:
    """The mission redraws its initial state until conditions hold (then the state ``check``
    evaluates depends on the candidate value)."""
    from fleetctl.mission.sampling import is_random

    return bool(mission.model.agents.initial.resample_until_valid) and is_random(mission)


def deficit(report) -> float:
    """How far the failing required conditions of ``report`` are from holding: the sum over
    them of |ln(value/bound)| for positive numeric rows, 10 for structural ones; 0 when the
    theorem holds. Used only to place the non-last parameters of ``--fix A,B``."""
    if report is None:
        return math.inf
    tot = 0.0
    for c in report.failed:
        try:
            v, b = float(c.value), float(c.bound)
        except (TypeError, ValueError):
            tot += 10.0
            continue
        if isinstance(c.value, (bool, np.bool_)) or not (v > 0 and b > 0 and math.isfinite(v) and math.isfinite(b)):
            tot += 10.0
        else:
            tot += abs(math.log(v / b)) + 1e-3
    return tot


def reference_state(mission):
    """The initial state ``fleetctl check`` evaluated for ``mission`` (the seeded draw, or the
    accepted redraw), or None when the positions are left to their default (they depend on d)."""
    from fleetctl.mission.sampling import draw_initial_state
    from fleetctl.theory.check import check_mission

    if mission.model.agents.initial.position is None:
        return None
    return draw_initial_state(mission, np.random.default_rng(mission.model.seed), check=check_mission).state


def transform_state(mission, p, x: float, state):
    """The reference ``state`` as parameter ``p`` (a :class:`~fleetctl.certify.params.Param`) at
    value x maps it (its ``state_map``; unchanged for the others)."""
    if state is None or p.state_map is None:
        return state
    return p.state_map(mission, x, state)


def condition_goal(name: str):
    """goal(report): the required condition ``name`` holds."""

    def goal(rep):
        for c in rep.conditions:
            if c.name == name and c.required:
                return bool(c.holds)
        return False

    return goal


class Target:
    """Counts check evaluations; ``holds(x)`` for one parameter of one mission.

    With ``state`` (the reference state of :func:`reference_state`) every candidate is checked on
    that state (mapped by the parameter, :func:`transform_state`), which is what ``check``
    evaluates for missions without redraws; for missions that redraw, the value found is then
    re-checked with the full :func:`certify` (see :func:`fleetctl.certify.search.search`)."""

    def __init__(self, mission, p, goal, state=None):
        self.m, self.p, self.goal, self.n, self.state = mission, p, goal, 0, state
        self.cache: dict[float, tuple] = {}

    def report(self, x: float):
        if x not in self.cache:
            self.n += 1
            if self.state is None:
                m2, rep = evaluate(self.m, self.p.overrides(self.m, x))
            else:
                from fleetctl.theory.check import check_mission

                try:
                    m2 = self.m.with_overrides(self.p.overrides(self.m, x))
                    rep = check_mission(m2, transform_state(self.m, self.p, x, self.state))
                except FleetctlError:
                    m2, rep = None, None
            self.cache[x] = (m2, rep)
        return self.cache[x][1]

    def holds(self, x: float) -> bool:
        rep = self.report(x)
        return rep is not None and bool(self.goal(rep))
