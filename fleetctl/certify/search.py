"""The search for the nearest certifying value of one parameter (:func:`search`).

Per parameter x with current value x0 and a domain [lo, hi]:

1. a grid over the domain (linear, or logarithmic for positive quantities without a natural
   upper end), plus x0, is evaluated;
2. the feasible grid value nearest to x0 (in the grid's own metric) is taken, with its neighbour
   on the side of x0 (which fails, or is x0);
3. the boundary between the two is bisected to a relative tolerance of 1e-6 and
4. rounded in the safe direction (away from x0) to the fewest significant digits (3, 4, 6)
   whose value still holds, and re-checked.

Where the conditions are monotone in x (documented per parameter in
:data:`fleetctl.certify.params.PARAMS` and ``docs/theory.md``, and tested) the result is *the*
boundary; where they are not (desired distance, sensing radius, spacing of the initial
positions) it is the boundary of the feasible bracket nearest to x0, said so
(``monotone=False``). A parameter for which no grid value holds yields a suggestion with
``value=None``: "no value of X alone makes it hold" (in the domain). Each suggestion records
whether the value 5 % short of it (towards x0) fails again (``tight``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from fleetctl.certify.evaluate import Target, certify, evaluate, redraws, reference_state
from fleetctl.certify.params import PARAMS, free_params
from fleetctl.errors import UsageError

#: grid points per parameter search (then bisection); a check costs a few ms
GRID = 32
#: relative bisection tolerance
TOL = 1e-6
#: "5 % short"
SHORT = 0.05


@dataclass
class Suggestion:
    """One parameter's nearest certifying value (or that there is none).

    Attributes:
        param: parameter name (``--fix`` name).
        value: the value to use (``None``: no value in the domain makes it hold).
        current: its value now.
        condition: the failing condition(s) it fixes, names joined by "; ".
        holds_after: the whole theorem holds with it (re-checked).
        direction: ">=" or "<=" (the side of the boundary that holds), "" when value is None.
        boundary: the exact (unrounded) boundary found by bisection.
        tight: the value 5 % short of ``value`` (towards the current one) fails again.
        monotone: the conditions are monotone in this parameter (else: the nearest bracket).
        text: one line, e.g. "holds with hysteresis ε ≥ 3.21 m".
        overrides: {dotted path: new value} that the repaired mission carries.
        domain: (lo, hi) searched.
        checks: how many check evaluations the search took.
        x: the parameter's own coordinate of ``value`` (a scale factor for lists).
        new_warnings: lint kinds the repaired mission adds (set by the suggestion list).
    """

    param: str
    value: Any
    current: float
    condition: str
    holds_after: bool
    direction: str = ""
    boundary: float | None = None
    tight: bool | None = None
    monotone: bool = True
    text: str = ""
    overrides: dict = field(default_factory=dict)
    domain: tuple = ()
    checks: int = 0
    x: float | None = None
    new_warnings: list = field(default_factory=list)

    @property
    def certifies(self) -> bool:
        """A value was found and the whole theorem holds with it."""
        return self.value is not None and bool(self.holds_after)

    def to_dict(self) -> dict:
        from fleetctl.theory.report import _num

        val = self.value
        val = [_num(v) for v in val] if isinstance(val, list) else _num(val)
        return {"param": self.param, "value": val, "condition": self.condition,
                "holds_after": bool(self.holds_after), "current": _num(self.current),
                "direction": self.direction, "boundary": _num(self.boundary), "tight": self.tight,
                "monotone": self.monotone, "text": self.text,
                "changes": dict(self.overrides), "new_warnings": list(self.new_warnings)}


def grid(lo: float, hi: float, scale: str, x0: float, n: int = GRID) -> np.ndarray:
    g = np.geomspace(lo, hi, n) if scale == "log" else np.linspace(lo, hi, n)
    return np.unique(np.append(g, x0))


def metric(scale: str, lo: float, hi: float) -> Callable[[float, float], float]:
    if scale == "log":
        return lambda a, b: abs(math.log(a) - math.log(b))
    w = hi - lo
    return lambda a, b: abs(a - b) / w


def round_safe(x: float, digits: int, up: bool) -> float:
    """x rounded to ``digits`` significant digits towards +∞ (``up``) or towards −∞."""
    if x == 0:
        return 0.0
    e = math.floor(math.log10(abs(x))) - digits + 1
    q = 10.0 ** e
    y = (math.ceil(x / q - 1e-9) if up else math.floor(x / q + 1e-9)) * q
    return float(f"{y:.{digits + 2}g}")


def bisect(t: Target, fail: float, hold: float, scale: str) -> float:
    """The boundary between ``fail`` (t.holds is False) and ``hold`` to relative TOL; returns
    the holding end."""
    a, b = fail, hold
    for _ in range(200):
        if abs(b - a) <= TOL * max(abs(b), 1e-12):
            break
        mid = math.sqrt(a * b) if (scale == "log" and a > 0 and b > 0) else 0.5 * (a + b)
        if t.holds(mid):
            b = mid
        else:
            a = mid
    return b


def require_free(mission, param: str) -> None:
    """Raise the one-line UsageError when ``param`` is unknown or not free for ``mission``."""
    free = free_params(mission)
    if param not in PARAMS:
        raise UsageError(f"--fix: unknown parameter {param!r} (free for this mission: {', '.join(free) or 'none'})")
    if param not in free:
        raise UsageError(f"--fix: {param} is not a free parameter of this {mission.model.law} mission "
                         f"(free: {', '.join(free) or 'none'})")


def search(mission, param: str, *, report=None, goal: Callable | None = None, n_grid: int = GRID,
           state="auto") -> Suggestion:
    """The nearest value of ``param`` for which ``goal(report)`` holds (default: the whole theorem,
    ``report.all_hold``), found on :func:`~fleetctl.certify.evaluate.certify` as described in the
    module docstring. ``state``: the reference state to search on ("auto": the one ``check``
    evaluated; None: a full :func:`certify` per candidate).

    Raises UsageError when ``param`` is not a free parameter of this mission."""
    require_free(mission, param)
    p = PARAMS[param]
    report = certify(mission) if report is None else report
    failing = "; ".join(c.name for c in report.failed)
    goal = goal or (lambda rep: rep.all_hold)
    x0 = float(p.current(mission))
    lo, hi, scale = p.domain(mission)
    if isinstance(state, str):
        state = reference_state(mission)
    t = Target(mission, p, goal, state)
    sug = Suggestion(param=param, value=None, current=x0, condition=failing, holds_after=False,
                     monotone=p.monotone, domain=(lo, hi))
    if goal(report):
        sug.value, sug.x, sug.boundary, sug.holds_after = p.value(mission, x0), x0, x0, report.all_hold
        sug.text = f"holds already with {p.show(mission, x0)}"
        return sug
    xs = grid(lo, hi, scale, x0, n_grid)
    ok = np.array([t.holds(float(x)) for x in xs])
    sug.checks = t.n
    if not ok.any():
        sug.text = f"no value of {param} alone makes it hold (searched {lo:.4g} … {hi:.4g})"
        return sug
    dist = metric(scale, lo, hi)
    kstar = min((k for k in range(xs.size) if ok[k]), key=lambda k: (dist(float(xs[k]), x0), k))
    up = bool(xs[kstar] > x0)
    kf = kstar - 1 if up else kstar + 1  # neighbour towards x0: fails (kstar is the nearest)
    b = bisect(t, float(xs[kf]), float(xs[kstar]), scale)
    chosen = b
    for digits in (3, 4, 6):
        xr = round_safe(b, digits, up)
        # keep the rounded value on the holding side of the bracket and inside the domain
        inside = (b <= xr <= float(xs[kstar]) + 1e-15) if up else (float(xs[kstar]) - 1e-15 <= xr <= b)
        if inside and t.holds(xr):
            chosen = xr
            break
    rep = t.report(chosen)
    if state is not None:  # what `check` prints for the repaired mission: the full evaluation
        _, rep = evaluate(mission, p.overrides(mission, chosen))
        if (rep is None or not goal(rep)) and redraws(mission):
            # another draw was accepted: search again without the shortcut
            return search(mission, param, report=report, goal=goal, n_grid=n_grid, state=None)
    sug.x = chosen
    sug.value = p.value(mission, chosen)
    sug.boundary = b
    sug.direction = ">=" if up else "<="
    sug.holds_after = bool(rep is not None and rep.all_hold)
    sug.overrides = p.overrides(mission, chosen)
    short = chosen * (1 - SHORT) if up else chosen * (1 + SHORT)
    if chosen == 0:
        short = x0 * SHORT if not up else 0.0
    sug.tight = not t.holds(short)
    sug.checks = t.n
    rel = "≥" if up else "≤"
    if param == "agents.initial.velocity":
        sug.text = f"holds if {p.show(mission, chosen)}"
    else:
        sug.text = f"holds with {p.show(mission, chosen).replace(' = ', f' {rel} ', 1)}"
    if not p.monotone:
        sug.text += " (nearest certified value; not monotone in this parameter)"
    return sug
