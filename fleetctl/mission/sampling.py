"""Initial conditions of a mission: explicit, default, or drawn from boxes (and redrawn).

``initial_state(mission, rng)`` returns the fleet state at t0 = 0 s in the mission frame (ENU,
metres, m/s) and how many draws it took:

* ``agents.initial.position`` / ``velocity`` given as (N, n) lists are used as they are;
* ``{box: [[lo, hi], ...]}`` draws every agent uniformly and independently from the box
  (positions first, then velocities, from the same ``numpy.random.Generator``; deterministic
  for a seed);
* left out: positions on a line along x spaced 0.8·d (d = ``potential.desired_distance``,
  default r/2), velocities zero.

With ``agents.initial.resample_until_valid`` the draw is repeated, as the thesis's examples do
("if not, new initial conditions are chosen", Examples 3.5-3.7), until the theorem conditions
reported by :func:`fleetctl.theory.check_mission` hold for the drawn state: all of them
(``true``) or those whose name contains one of the listed strings. After ``max_draws`` draws, or
as soon as a failing condition is seen not to depend on the draw at all, a
:class:`~fleetctl.errors.PreconditionError` names the condition that never held.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from fleetctl.errors import PreconditionError
from fleetctl.mission.schema import Box
from fleetctl.state import FleetState

__all__ = ["initial_state", "draw_initial_state", "is_random", "one_draw", "Draw"]

# a failing condition whose value is identical on this many consecutive draws is taken as not
# depending on the initial state, so redrawing cannot help
_CONSTANT_AFTER = 40


@dataclass(frozen=True)
class Draw:
    """Result of :func:`draw_initial_state`.

    Attributes:
        state: the initial :class:`FleetState` (t = 0, p (N, n) [m], v (N, n) [m/s], a zeros).
        n_draws: number of draws made (1 for explicit conditions).
        report: the CheckReport of the returned state when resampling was asked, else None.
        valid: True unless resampling was asked and the selected conditions never held.
        failing: names of the selected conditions failing on the returned state.
    """

    state: FleetState
    n_draws: int
    report: Any = None
    valid: bool = True
    failing: tuple[str, ...] = ()


def is_random(mission) -> bool:
    """True when positions or velocities are drawn from a box."""
    ini = mission.model.agents.initial
    return isinstance(ini.position, Box) or isinstance(ini.velocity, Box)


def _desired_distance(mission) -> float:
    d = mission.model.potential.desired_distance
    return float(d) if d is not None else float(np.min(mission.radius)) / 2.0


def one_draw(mission, rng: np.random.Generator) -> FleetState:
    """One initial state (no resampling): explicit values as given, boxes drawn uniformly
    (positions first, then velocities, from ``rng``), left-out values by the defaults of the
    module docstring. Also :meth:`fleetctl.mission.Mission.draw_state`."""
    n, dim = mission.n_agents, mission.model.dim
    ini = mission.model.agents.initial
    if isinstance(ini.position, Box):
        lo, hi = np.asarray(ini.position.box, dtype=float).T
        p = rng.uniform(lo, hi, size=(n, dim))
    elif ini.position is not None:
        p = np.asarray(ini.position, dtype=float).reshape(n, dim).copy()
    else:
        p = np.zeros((n, dim))
        p[:, 0] = 0.8 * _desired_distance(mission) * np.arange(n)
    if isinstance(ini.velocity, Box):
        lo, hi = np.asarray(ini.velocity.box, dtype=float).T
        v = rng.uniform(lo, hi, size=(n, dim))
    elif ini.velocity is not None:
        v = np.asarray(ini.velocity, dtype=float).reshape(n, dim).copy()
    else:
        v = np.zeros((n, dim))
    return FleetState(t=0.0, p=p, v=v, a=np.zeros((n, dim)))


def _selected(report, wanted) -> list:
    conds = [c for c in getattr(report, "conditions", []) if getattr(c, "required", True)]
    if wanted is True:
        return conds
    keys = [w.lower() for w in wanted]
    return [c for c in conds if any(k in str(c.name).lower() for k in keys)]


def _fmt(x) -> str:
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x)).lower()
    if isinstance(x, (int, float, np.floating, np.integer)):
        return f"{float(x):.4g}"
    return str(x)


def _continuous(x) -> bool:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (float, np.floating)):
        return False
    return bool(np.isfinite(x)) and float(x) != round(float(x))


def draw_initial_state(mission, rng: np.random.Generator, *,
                       check: Callable | None = None) -> Draw:
    """Draw the initial state, redrawing while the selected theorem conditions fail.

    Never raises on failed conditions: returns ``valid=False`` with the last draw (used by
    ``fleetctl check``, which reports instead of failing). ``check(mission, state)`` defaults
    to :func:`fleetctl.theory.check_mission`.
    """
    ini = mission.model.agents.initial
    wanted = ini.resample_until_valid
    state = one_draw(mission, rng)
    if wanted is False or (isinstance(wanted, list) and not wanted) or not is_random(mission):
        return Draw(state=state, n_draws=1)
    if check is None:
        from fleetctl.theory import check_mission as check
    if isinstance(wanted, list):
        names = [c.name for c in getattr(check(mission, state), "conditions", [])]
        for w in wanted:
            if not any(w.lower() in str(nm).lower() for nm in names):
                from fleetctl.errors import MissionError

                raise MissionError(
                    f"no condition of law {mission.model.law} matches {w!r} (conditions: {', '.join(map(str, names))})",
                    file=mission.source, field="agents.initial.resample_until_valid")
    last_vals: dict[str, tuple] = {}
    streak: dict[str, int] = {}
    n_draws = 0
    report = None
    failing: list = []
    while True:
        n_draws += 1
        report = check(mission, state)
        failing = [c for c in _selected(report, wanted) if not bool(c.holds)]
        if not failing:
            return Draw(state=state, n_draws=n_draws, report=report)
        stuck = None
        for c in failing:
            key = str(c.name)
            if not _continuous(c.value):
                continue  # booleans and counts repeat by nature; only real values tell
            val = (repr(c.value), repr(c.bound))
            streak[key] = streak.get(key, 0) + 1 if last_vals.get(key) == val else 1
            last_vals[key] = val
            if streak[key] >= _CONSTANT_AFTER:
                stuck = c
        for key in list(streak):
            if key not in {str(c.name) for c in failing}:
                streak.pop(key)
                last_vals.pop(key, None)
        if stuck is not None or n_draws >= ini.max_draws:
            return Draw(state=state, n_draws=n_draws, report=report, valid=False,
                        failing=tuple(str(c.name) for c in failing))
        state = one_draw(mission, rng)


def initial_state(mission, rng: np.random.Generator, *,
                  check: Callable | None = None) -> tuple[FleetState, int]:
    """Initial fleet state of ``mission`` and the number of draws it took.

    Args:
        mission: a validated :class:`~fleetctl.mission.Mission`.
        rng: ``numpy.random.Generator`` (e.g. ``np.random.default_rng(mission.seed)``).
        check: ``check(mission, state) -> CheckReport``; default
            :func:`fleetctl.theory.check_mission`. Only called when resampling is asked.

    Returns:
        (FleetState with t = 0, p (N, n) [m], v (N, n) [m/s], a = zeros (N, n) [m/s²];
        number of draws).

    Raises:
        PreconditionError: resampling was asked and the selected conditions never held in
            ``max_draws`` draws (or cannot hold for any draw); the message names the condition,
            its theorem, value and bound.
    """
    d = draw_initial_state(mission, rng, check=check)
    if d.valid:
        return d.state, d.n_draws
    conds = {str(c.name): c for c in d.report.conditions}
    c = conds[d.failing[0]]
    th = f" ({c.theorem})" if getattr(c, "theorem", None) else ""
    why = (f"after {d.n_draws} draws" if d.n_draws >= mission.model.agents.initial.max_draws
           else f"in {d.n_draws} draws and does not depend on the draw")
    raise PreconditionError(
        f"{mission.source}: agents.initial.resample_until_valid: condition '{c.name}'{th} never held "
        f"{why} (last value {_fmt(c.value)}, bound {_fmt(c.bound)})")
