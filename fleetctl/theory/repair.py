"""From "the theorem fails" to "here is a mission that is certified": ``fleetctl check --fix``.

For a mission whose theorem fails (:func:`fleetctl.theory.check_mission`), :func:`suggest`
finds, for each parameter a user controls (:data:`PARAMS`), the *nearest* value that makes the
whole theorem hold, by searching on the very check code: every candidate value is written into a
copy of the mission (``Mission.with_overrides``), the copy is evaluated exactly as
``fleetctl check`` evaluates a mission (:func:`certify`: the same seeded draw, the same redraws
when the mission asks for ``resample_until_valid``) and only the verdict is used. No condition is
re-implemented here.

The search (:func:`search`), per parameter x with current value x0 and a domain [lo, hi]:

1. a grid over the domain (linear, or logarithmic for positive quantities without a natural
   upper end), plus x0, is evaluated;
2. the feasible grid value nearest to x0 (in the grid's own metric) is taken, with its neighbour
   on the side of x0 (which fails, or is x0);
3. the boundary between the two is bisected to a relative tolerance of 1e-6 and
4. rounded in the safe direction (away from x0) to the fewest significant digits (3, 4, 6)
   whose value still holds, and re-checked.

Where the conditions are monotone in x (documented per parameter in :data:`PARAMS` and
``docs/theory.md``, and tested) the result is *the* boundary; where they are not (desired
distance, sensing radius, spacing of the initial positions) it is the boundary of the feasible
bracket nearest to x0, said so (``monotone=False``). A parameter for which no grid value holds
yields a suggestion with ``value=None``: "no value of X alone makes it hold" (in the domain).
Each suggestion records whether the value 5 % short of it (towards x0) fails again (``tight``).

:func:`repair` applies one or several parameters (``--fix A,B``): all but the last are moved to
the grid value where the failing conditions come closest to holding (the deficit of
:func:`deficit`, a best effort that is said so), the last one is searched exactly as above.
:func:`write_fixed` writes the repaired mission with ruamel.yaml's round trip: every other line
of the file (comments, order, flow style) is kept byte for byte, each changed key gets a comment
with its old value and the condition it fixes, and the file is loaded back with fleetctl's loader
and re-checked before anything is written.

Library halves for ``run`` and ``sweep``: :func:`fix_command` (the one-line ``fleetctl check
MISSION --fix ... --out ...`` offer for a refusal message) and :func:`certified_boundary` (where a
swept parameter crosses the certification boundary).
"""

from __future__ import annotations

import math
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from fleetctl.errors import FleetctlError, MissionError, UsageError

__all__ = ["PARAMS", "Suggestion", "certify", "free_params", "search", "suggest", "repair",
           "write_fixed", "fix_command", "certified_boundary", "deficit"]

#: grid points per parameter search (then bisection); a check costs a few ms
GRID = 32
#: relative bisection tolerance
TOL = 1e-6
#: "5 % short"
SHORT = 0.05


# ----------------------------------------------------------------------------------------
# evaluation: exactly what `fleetctl check` does


def certify(mission):
    """The :class:`~fleetctl.theory.CheckReport` ``fleetctl check`` prints for ``mission``:
    the seeded draw (``default_rng(mission.seed)``), redrawn when the mission asks for
    ``resample_until_valid``."""
    from fleetctl.mission.sampling import draw_initial_state
    from fleetctl.theory.check import check_mission

    draw = draw_initial_state(mission, np.random.default_rng(mission.model.seed), check=check_mission)
    return draw.report if draw.report is not None else check_mission(mission, draw.state)


def _evaluate(mission, overrides: dict):
    """(variant mission, report) for ``overrides``; (None, None) when the values make the
    mission invalid (e.g. d ≥ r) — such a value does not hold."""
    try:
        m2 = mission.with_overrides(overrides)
        return m2, certify(m2)
    except FleetctlError:
        return None, None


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


# ----------------------------------------------------------------------------------------
# the parameters a user controls


def _r(m) -> float:
    return float(np.min(m.radius))


def _d(m) -> float:
    d = m.model.potential.desired_distance
    return float(d) if d is not None else _r(m) / 2


def _eps(m) -> float:
    from fleetctl.laws.controller import default_epsilon

    return float(default_epsilon(m))


def _g6(x: float) -> float:
    return float(f"{float(x):.6g}")


def _explicit(val) -> bool:
    from fleetctl.mission.schema import Box

    return val is not None and not isinstance(val, Box)


@dataclass(frozen=True)
class Param:
    """A parameter ``--fix`` may change.

    Attributes:
        name: the name used with ``--fix`` (a mission field path, e.g. ``hysteresis``).
        laws: laws it applies to.
        current: m -> x0 (float) or None when it does not apply to this mission.
        domain: m -> (lo, hi, "lin" | "log").
        overrides: (m, x) -> {dotted path: new value} for ``Mission.with_overrides``.
        show: (m, x) -> what the value means, e.g. "ε = 3.2 m".
        value: (m, x) -> the value reported in ``suggestions[].value``.
        monotone: the failing conditions move monotonically with x on the whole domain (see
            ``docs/theory.md``); False: the bracket nearest to x0 is searched.
        moves: which conditions it moves (documentation and ``--json``).
        unit: unit of ``value``.
    """

    name: str
    laws: tuple[str, ...]
    current: Callable
    domain: Callable
    overrides: Callable
    show: Callable
    value: Callable
    monotone: bool
    moves: str
    unit: str = ""


def _scalar_or_list(path: str, default=None):
    """current/overrides/value for a field that is a number or a per-agent list: x is the value
    itself for a number, the common factor applied to every entry for a list."""

    def get(m):
        node: Any = m.model
        for k in path.split("."):
            node = getattr(node, k, None)
            if node is None:
                return default
        return node

    def current(m):
        v = get(m)
        if v is None:
            return None
        return 1.0 if isinstance(v, (list, tuple)) else float(v)

    def overrides(m, x):
        v = get(m)
        if isinstance(v, (list, tuple)):
            return {path: [_g6(float(e) * x) for e in v]}
        return {path: float(x)}

    def value(m, x):
        v = get(m)
        if isinstance(v, (list, tuple)):
            return [_g6(float(e) * x) for e in v]
        return float(x)

    return current, overrides, value, get


def _gain_param(name: str, laws: tuple[str, ...], moves: str, *, monotone: bool = True, unit: str = "",
                applies: Callable | None = None) -> Param:
    def current(m):
        if applies is not None and not applies(m):
            return None
        v = m.gain(name)
        if v is None or np.ndim(v):
            return None
        return float(v)

    return Param(
        name=f"gains.{name}", laws=laws, current=current,
        domain=lambda m: (current(m) / 1e3, current(m) * 1e3, "log"),
        overrides=lambda m, x: {f"gains.{name}": float(x)},
        show=lambda m, x: f"gains.{name} = {x:.4g}", value=lambda m, x: float(x),
        monotone=monotone, moves=moves, unit=unit)


def _has_leader(m) -> bool:
    return m.model.leader is not None


def _leader_speed_applies(m) -> bool:
    L = m.model.leader
    return L is not None and L.velocity is not None and float(np.linalg.norm(L.velocity)) > 0


# --- initial velocities: v_i -> c + s (v_i - c), c = the leader's velocity (or the fleet's mean)


def _vel_centre(m) -> np.ndarray:
    L = m.model.leader
    dim = m.model.dim
    if L is not None:
        return np.zeros(dim) if L.velocity is None else np.asarray(L.velocity, float)
    ini = m.model.agents.initial
    if _explicit(ini.velocity):
        return np.asarray(ini.velocity, float).mean(axis=0)
    return np.asarray(ini.velocity.box, float).mean(axis=1)


def _vel_dev(m) -> float:
    """B0: the largest ‖v_i − c‖ now (explicit lists), or over the box (its farthest corner)."""
    ini = m.model.agents.initial
    c = _vel_centre(m)
    if _explicit(ini.velocity):
        return float(np.max(np.linalg.norm(np.asarray(ini.velocity, float) - c, axis=1)))
    box = np.asarray(ini.velocity.box, float)
    far = np.where(np.abs(box[:, 0] - c) > np.abs(box[:, 1] - c), box[:, 0], box[:, 1])
    return float(np.linalg.norm(far - c))


def _vel_current(m):
    if m.model.law == "consensus-digraph":
        return None
    ini = m.model.agents.initial
    if ini.velocity is None:
        if m.model.leader is None or m.model.leader.velocity is None:
            return None  # zero velocities and no leader: nothing to shrink
    return 1.0


def _vel_overrides(m, s):
    ini = m.model.agents.initial
    c = _vel_centre(m)
    n, dim = m.n_agents, m.model.dim
    if ini.velocity is None:
        v = np.zeros((n, dim))
        return {"agents.initial.velocity": [[_g6(e) for e in row] for row in (c + s * (v - c))]}
    if _explicit(ini.velocity):
        v = np.asarray(ini.velocity, float)
        return {"agents.initial.velocity": [[_g6(e) for e in row] for row in (c + s * (v - c))]}
    box = np.asarray(ini.velocity.box, float)
    nb = c[:, None] + s * (box - c[:, None])
    return {"agents.initial.velocity": {"box": [[_g6(lo), _g6(hi)] for lo, hi in nb]}}


def _vel_value(m, s):
    return _g6(s * _vel_dev(m))


def _vel_show(m, s):
    ref = "the leader's velocity" if m.model.leader is not None else "the fleet's mean velocity"
    box = "" if _explicit(m.model.agents.initial.velocity) or m.model.agents.initial.velocity is None else " (box)"
    return f"every agent starts within {s * _vel_dev(m):.4g} m/s of {ref}{box}"


# --- initial positions: p_i -> c + f (p_i - c) about their centroid (or the box centre)


def _pos_current(m):
    if m.model.law == "consensus-digraph" or m.model.agents.initial.position is None:
        return None
    return 1.0


def _pos_overrides(m, f):
    ini = m.model.agents.initial
    if _explicit(ini.position):
        p = np.asarray(ini.position, float)
        c = p.mean(axis=0)
        return {"agents.initial.position": [[_g6(e) for e in row] for row in (c + f * (p - c))]}
    box = np.asarray(ini.position.box, float)
    c = box.mean(axis=1)
    nb = c[:, None] + f * (box - c[:, None])
    return {"agents.initial.position": {"box": [[_g6(lo), _g6(hi)] for lo, hi in nb]}}


def _pos_spacing(m, f) -> float:
    """Closest initial pair after scaling by f (explicit positions), else the box width."""
    ini = m.model.agents.initial
    if _explicit(ini.position):
        p = np.asarray(ini.position, float)
        dd = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(len(p), 1)]
        return float(f * dd.min()) if dd.size else 0.0
    return float(f * np.ptp(np.asarray(ini.position.box, float), axis=1).max())


def _pos_show(m, f):
    what = "closest pair" if _explicit(m.model.agents.initial.position) else "widest box side"
    return f"initial positions scaled ×{f:.4g} about their centre ({what} {_pos_spacing(m, f):.4g} m)"


# --- leader speed (direction kept)


def _lv_overrides(m, x):
    v = np.asarray(m.model.leader.velocity, float)
    return {"leader.velocity": [_g6(e) for e in v / np.linalg.norm(v) * x]}


_UB = _scalar_or_list("agents.input_bound", default=None)
_H = _scalar_or_list("leader.gain")
_R = _scalar_or_list("agents.sensing_radius")


def _ub_current(m):
    if m.model.law != "flocking":
        return None  # the consensus theorems have no input condition
    v = _UB[3](m)
    if v is None:
        return 1.0  # the flocking laws' documented default û_i = 1 N
    return _UB[0](m)


def _ub_overrides(m, x):
    if _UB[3](m) is None:
        return {"agents.input_bound": float(x)}
    return _UB[1](m, x)


def _ub_value(m, x):
    if _UB[3](m) is None:
        return float(x)
    return _UB[2](m, x)


def _list_show(label: str, getv: Callable, unit: str = ""):
    def show(m, x):
        v = getv(m)
        if isinstance(v, (list, tuple)):
            return f"{label} ×{x:.4g} (every entry)"
        return f"{label} = {x:.4g}{unit}"

    return show


def _r_current(m):
    if m.model.law == "consensus-digraph" or np.ptp(m.radius) > 0:
        return None
    return float(np.min(m.radius))


def _r_lo(m) -> float:
    lo = 0.0
    if m.model.potential.desired_distance is not None:
        lo = max(lo, float(m.model.potential.desired_distance))
    if m.model.hysteresis is not None:
        lo = max(lo, float(m.model.hysteresis))
    return max(lo * (1 + 1e-6), _r(m) / 10)


def _prox_or_flock(m):
    return m.model.law in ("consensus-proximity", "flocking")


PARAMS: dict[str, Param] = {}


def _add(p: Param) -> None:
    PARAMS[p.name] = p


_add(Param(
    "hysteresis", ("consensus-proximity", "flocking"),
    current=lambda m: _eps(m) if _prox_or_flock(m) else None,
    domain=lambda m: (_r(m) * 1e-3, _r(m) * (1 - 1e-6), "lin"),
    overrides=lambda m, x: {"hysteresis": float(x)},
    show=lambda m, x: f"hysteresis ε = {x:.4g} m", value=lambda m, x: float(x),
    monotone=False, unit="m",
    moves="energy bounds (3.37)/(3.38), (4.14), Q̄: ψ(r − ε) per possible new edge. ψ(r − ε) falls "
          "as ε grows up to r − d for (4.18) (and for every ε with (3.31)), so the bounds are monotone "
          "there; beyond r − d (flocking) ψ(r − ε) rises again."))
_add(Param(
    "potential.desired_distance", ("flocking",),
    current=lambda m: _d(m) if m.model.law == "flocking" else None,
    domain=lambda m: (_r(m) * 1e-2, _r(m) * (1 - 1e-6), "lin"),
    overrides=lambda m, x: {"potential.desired_distance": float(x)},
    show=lambda m, x: f"desired distance d = {x:.4g} m", value=lambda m, x: float(x),
    monotone=False, unit="m",
    moves="(4.14)/Q̄: ψ of every initial edge and of r − ε, φ̂ (so κ_i, ω_i and the kinetic/leader "
          "terms); with no explicit hysteresis ε = r − d moves with it."))
_add(Param(
    "agents.sensing_radius", ("consensus-proximity", "flocking"),
    current=_r_current,
    domain=lambda m: (_r_lo(m), 10 * _r(m), "log"),
    overrides=lambda m, x: {"agents.sensing_radius": float(x)},
    show=lambda m, x: f"sensing radius r = {x:.4g} m", value=lambda m, x: float(x),
    monotone=False, unit="m",
    moves="initial connectivity, the initial edges and their ψ, ψ(r − ε), φ̂ (so ω_i); defaults "
          "d = r/2 and ε follow r."))
_add(Param(
    "potential.psi_max", ("consensus-proximity", "flocking"),
    current=lambda m: (float(m.model.potential.psi_max) if m.model.potential.psi_max is not None
                       else (100.0 if m.model.law == "consensus-proximity" else 1.0)) if _prox_or_flock(m) else None,
    domain=lambda m: (PARAMS["potential.psi_max"].current(m) / 1e3, PARAMS["potential.psi_max"].current(m) * 1e4, "log"),
    overrides=lambda m, x: {"potential.psi_max": float(x)},
    show=lambda m, x: f"ψ̂ (potential.psi_max) = {x:.4g}", value=lambda m, x: float(x),
    monotone=True,
    moves="the bound ψ̂ / V̂ = ψ̂ itself; (3.31): V̄/ψ̂ falls as ψ̂ grows; (4.18): ψ/ψ̂ is fixed while "
          "ω_i/ψ̂ = (K+M)(φ̂/ψ̂ + ϑ̂/ψ̂)/b_i falls, so the kinetic and leader terms shrink relative to V̂."))
_add(Param(
    "agents.input_bound", ("flocking",),
    current=_ub_current,
    domain=lambda m: (1e-2, 1e3, "log"),
    overrides=_ub_overrides, value=_ub_value,
    show=_list_show("input bound û", lambda m: _UB[3](m), " N"),
    monotone=True, unit="N",
    moves="the budgets b_i = û_i − h_i(ξ̂+ν̂), hence κ_i and ω_i = 1/κ_i: larger û_i shrink the kinetic "
          "and leader terms of V̄ (4.14) and make h_i < û_i/(ξ̂+ν̂) easier."))
_add(Param(
    "leader.gain", ("consensus-proximity", "flocking"),
    current=lambda m: _H[0](m) if (_has_leader(m) and _prox_or_flock(m)) else None,
    domain=lambda m: (PARAMS["leader.gain"].current(m) / 1e3, PARAMS["leader.gain"].current(m) * 1e2, "log"),
    overrides=lambda m, x: _H[1](m, x), value=lambda m, x: _H[2](m, x),
    show=_list_show("leader gain h", lambda m: _H[3](m)),
    monotone=True,
    moves="h_i < û_i/(ξ̂+ν̂); b_i (ω_i) and the leader potential Σ ω_i h_i ∫ξ of V(t0) (4.25); "
          "(3.45): the leader terms of V."))
_add(_gain_param("velocity_gain", ("flocking",), "ϑ̂ = c_v√n in κ_i = b_i/((K+M)(φ̂+ϑ̂)): smaller c_v, smaller ω_i "
                 "and kinetic/leader terms of V̄ (4.14)."))
_add(_gain_param("leader_position_gain", ("flocking",), "ξ̂ = c_ξ√n in b_i, and the leader potential "
                 "Σ ω_i h_i c_ξ ℓ_ξ Σ ln cosh(p̃/ℓ_ξ) of V(t0) (4.25)", applies=_has_leader))
_add(_gain_param("leader_position_scale", ("flocking",), "the leader potential c_ξ ℓ_ξ ln cosh(p̃/ℓ_ξ) falls "
                 "as ℓ_ξ grows (d/dℓ = ln cosh u − u tanh u ≤ 0)", applies=_has_leader, unit="m"))
_add(_gain_param("leader_velocity_gain", ("flocking",), "ν̂ = c_ν√n in b_i (so ω_i)", applies=_has_leader))
_add(Param(
    "leader.velocity", ("consensus-proximity", "flocking"),
    current=lambda m: float(np.linalg.norm(m.model.leader.velocity)) if (_prox_or_flock(m) and _leader_speed_applies(m)) else None,
    domain=lambda m: (0.0, 3 * float(np.linalg.norm(m.model.leader.velocity)), "lin"),
    overrides=_lv_overrides, value=lambda m, x: float(x),
    show=lambda m, x: f"leader speed ‖v_0‖ = {x:.4g} m/s (same direction)",
    monotone=False, unit="m/s",
    moves="the kinetic term ½Σω_i m_i‖v_i − v_0‖² of V(t0) (4.25)/(3.45); monotone in the speed when the "
          "fleet starts at rest (the term is then ∝ ‖v_0‖²)."))
_add(Param(
    "agents.initial.velocity", ("consensus-proximity", "flocking"),
    current=_vel_current, domain=lambda m: (0.0, 1.0, "lin"),
    overrides=_vel_overrides, value=_vel_value, show=_vel_show,
    monotone=True, unit="m/s",
    moves="the kinetic term of V(t0): with v_i → c + s(v_i − c) (c = v_0, or the fleet's mean) every "
          "relative velocity ṽ_i scales by s, the kinetic energy by s² (also relative to the WCOM); "
          ""))
_add(Param(
    "agents.initial.position", ("consensus-proximity", "flocking"),
    current=_pos_current, domain=lambda m: (0.2, 3.0, "log"),
    overrides=_pos_overrides, value=lambda m, f: _g6(f), show=_pos_show,
    monotone=False,
    moves="the initial graph (connectivity, which pairs are edges), ψ of the initial edges, (3.37); "
          "the leader potential of V(t0)."))
_add(_gain_param("kappa1", ("consensus-digraph",), "κ2²/κ1 against the threshold (3.14)/(3.23): smaller κ1"))
_add(_gain_param("kappa2", ("consensus-digraph",), "κ2²/κ1 against the threshold (3.14)/(3.23): larger κ2"))


def free_params(mission) -> list[str]:
    """Names of the :data:`PARAMS` that apply to ``mission``'s law and fields."""
    out = []
    for name, p in PARAMS.items():
        if mission.model.law not in p.laws:
            continue
        try:
            x0 = p.current(mission)
        except (FleetctlError, AttributeError, TypeError, ValueError):
            x0 = None
        if x0 is not None and math.isfinite(x0):
            out.append(name)
    return out


# ----------------------------------------------------------------------------------------
# the search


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
    x: float | None = None  # internal parameter coordinate of ``value``
    new_warnings: list = field(default_factory=list)  # lint kinds the repaired mission adds

    def to_dict(self) -> dict:
        from fleetctl.theory.report import _num

        val = self.value
        if isinstance(val, list):
            val = [_num(v) for v in val]
        else:
            val = _num(val)
        return {"param": self.param, "value": val, "condition": self.condition,
                "holds_after": bool(self.holds_after), "current": _num(self.current),
                "direction": self.direction, "boundary": _num(self.boundary), "tight": self.tight,
                "monotone": self.monotone, "text": self.text,
                "changes": {k: v for k, v in self.overrides.items()}, "new_warnings": list(self.new_warnings)}


def _grid(lo: float, hi: float, scale: str, x0: float, n: int = GRID) -> np.ndarray:
    if scale == "log":
        g = np.geomspace(lo, hi, n)
    else:
        g = np.linspace(lo, hi, n)
    return np.unique(np.append(g, x0))


def _metric(scale: str, lo: float, hi: float) -> Callable[[float, float], float]:
    if scale == "log":
        return lambda a, b: abs(math.log(a) - math.log(b))
    w = hi - lo
    return lambda a, b: abs(a - b) / w


def _round_safe(x: float, digits: int, up: bool) -> float:
    if x == 0:
        return 0.0
    e = math.floor(math.log10(abs(x))) - digits + 1
    q = 10.0 ** e
    y = (math.ceil(x / q - 1e-9) if up else math.floor(x / q + 1e-9)) * q
    return float(f"{y:.{digits + 2}g}")


def reference_state(mission, report=None):
    """The initial state ``fleetctl check`` evaluated for ``mission`` (the seeded draw, or the
    accepted redraw), or None when the positions are left to their default (they depend on d)."""
    from fleetctl.mission.sampling import draw_initial_state
    from fleetctl.theory.check import check_mission

    if mission.model.agents.initial.position is None:
        return None
    return draw_initial_state(mission, np.random.default_rng(mission.model.seed), check=check_mission).state


def _transform_state(mission, p: "Param", x: float, state):
    """The reference state as the parameter maps it: the initial-velocity and -position
    parameters apply their affine map to it (exactly what they do to explicit lists, and to a
    box draw with the same random numbers); the others leave it."""
    from fleetctl.state import FleetState

    if state is None:
        return None
    if p.name == "agents.initial.velocity":
        c = _vel_centre(mission)
        return FleetState(t=state.t, p=state.p, v=c + x * (np.asarray(state.v) - c), a=state.a)
    if p.name == "agents.initial.position":
        ini = mission.model.agents.initial
        c = (np.asarray(ini.position, float).mean(axis=0) if _explicit(ini.position)
             else np.asarray(ini.position.box, float).mean(axis=1))
        return FleetState(t=state.t, p=c + x * (np.asarray(state.p) - c), v=state.v, a=state.a)
    return state


class _Target:
    """Counts check evaluations; ``holds(x)`` for one parameter of one mission.

    With ``state`` (the reference state of :func:`reference_state`) every candidate is checked on
    that state (mapped by the parameter, :func:`_transform_state`), which is what ``check``
    evaluates for missions without redraws; for missions that redraw, the value found is then
    re-checked with the full :func:`certify` (see :func:`search`)."""

    def __init__(self, mission, p: Param, goal: Callable, state=None):
        self.m, self.p, self.goal, self.n, self.state = mission, p, goal, 0, state
        self.cache: dict[float, tuple] = {}

    def report(self, x: float):
        if x not in self.cache:
            self.n += 1
            if self.state is None:
                m2, rep = _evaluate(self.m, self.p.overrides(self.m, x))
            else:
                from fleetctl.theory.check import check_mission

                try:
                    m2 = self.m.with_overrides(self.p.overrides(self.m, x))
                    rep = check_mission(m2, _transform_state(self.m, self.p, x, self.state))
                except FleetctlError:
                    m2, rep = None, None
            self.cache[x] = (m2, rep)
        return self.cache[x][1]

    def holds(self, x: float) -> bool:
        rep = self.report(x)
        return rep is not None and bool(self.goal(rep))


def _condition_goal(name: str) -> Callable:
    def goal(rep):
        for c in rep.conditions:
            if c.name == name and c.required:
                return bool(c.holds)
        return False

    return goal


def search(mission, param: str, *, report=None, goal: Callable | None = None, grid: int = GRID,
           state="auto") -> Suggestion:
    """The nearest value of ``param`` for which ``goal(report)`` holds (default: the whole theorem,
    ``report.all_hold``), found on :func:`certify` as described in the module docstring.

    Raises UsageError when ``param`` is not a free parameter of this mission."""
    if param not in PARAMS:
        raise UsageError(f"--fix: unknown parameter {param!r} (free for this mission: "
                         f"{', '.join(free_params(mission)) or 'none'})")
    p = PARAMS[param]
    if param not in free_params(mission):
        raise UsageError(f"--fix: {param} is not a free parameter of this {mission.model.law} mission "
                         f"(free: {', '.join(free_params(mission)) or 'none'})")
    report = certify(mission) if report is None else report
    failing = "; ".join(c.name for c in report.failed)
    goal = goal or (lambda rep: rep.all_hold)
    x0 = float(p.current(mission))
    lo, hi, scale = p.domain(mission)
    if isinstance(state, str):
        state = reference_state(mission)
    t = _Target(mission, p, goal, state)
    sug = Suggestion(param=param, value=None, current=x0, condition=failing, holds_after=False,
                     monotone=p.monotone, domain=(lo, hi))
    if goal(report):
        sug.value, sug.x, sug.boundary, sug.holds_after = p.value(mission, x0), x0, x0, report.all_hold
        sug.text = f"holds already with {p.show(mission, x0)}"
        return sug
    xs = _grid(lo, hi, scale, x0, grid)
    ok = np.array([t.holds(float(x)) for x in xs])
    sug.checks = t.n
    if not ok.any():
        sug.text = (f"no value of {param} alone makes it hold (searched {lo:.4g} … {hi:.4g})")
        return sug
    dist = _metric(scale, lo, hi)
    k0 = int(np.argmin(np.abs(xs - x0)))
    cand = [k for k in range(xs.size) if ok[k]]
    kstar = min(cand, key=lambda k: (dist(float(xs[k]), x0), k))
    up = xs[kstar] > x0
    kf = kstar - 1 if up else kstar + 1  # neighbour towards x0 (fails: kstar is the nearest)
    a, b = float(xs[kf]), float(xs[kstar])  # a fails, b holds
    assert not ok[kf] or kf == k0
    for _ in range(200):
        if abs(b - a) <= TOL * max(abs(b), 1e-12):
            break
        mid = math.sqrt(a * b) if (scale == "log" and a > 0) else 0.5 * (a + b)
        if t.holds(mid):
            b = mid
        else:
            a = mid
    boundary = b
    chosen = b
    for digits in (3, 4, 6):
        xr = _round_safe(b, digits, up)
        # keep the rounded value on the holding side of the bracket and inside the domain
        if (up and not (b <= xr <= float(xs[kstar]) + 1e-15)) or (not up and not (float(xs[kstar]) - 1e-15 <= xr <= b)):
            continue
        if t.holds(xr):
            chosen = xr
            break
    rep = t.report(chosen)
    if state is not None:  # what `check` prints for the repaired mission: the full evaluation
        _, rep = _evaluate(mission, p.overrides(mission, chosen))
        if rep is None or not goal(rep):
            if _redraws(mission):  # another draw was accepted: search again without the shortcut
                return search(mission, param, report=report, goal=goal, grid=grid, state=None)
    sug.x = chosen
    sug.value = p.value(mission, chosen)
    sug.boundary = boundary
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


def _redraws(mission) -> bool:
    from fleetctl.mission.sampling import is_random

    return bool(mission.model.agents.initial.resample_until_valid) and is_random(mission)


def suggest(mission, report=None, params: list[str] | None = None, *, pairs: bool = True) -> list[Suggestion]:
    """For a failing ``report`` (default :func:`certify`), one :class:`Suggestion` per free
    parameter (the nearest value that makes the whole theorem hold, or ``value=None``). Where a
    parameter cannot make the whole theorem hold, the nearest value that makes the first failing
    condition it can fix hold is given instead with ``holds_after=False``. Empty when the
    theorem holds."""
    report = certify(mission) if report is None else report
    if report.all_hold:
        return []
    out = []
    for name in (params or free_params(mission)):
        s = search(mission, name, report=report)
        if s.value is None and len(report.failed) > 1:
            for c in report.failed:
                s2 = search(mission, name, report=report, goal=_condition_goal(c.name))
                if s2.value is not None:
                    s2.condition = c.name
                    s2.text = s2.text + " — but the theorem still fails"
                    s = s2
                    break
        out.append(s)
    clean = [_clean(mission, s) for s in out]
    if pairs and not any(clean):
        singles = {s.param for s in out if s.value is not None and s.holds_after}
        out += pair_suggestions(mission, report, exclude=singles)
    return out


def _clean(mission, s: Suggestion) -> bool:
    """A suggestion that certifies the mission without adding a lint warning."""
    if s.value is None or not s.holds_after:
        return False
    from fleetctl.theory.lint import lint_mission

    before = {w.kind for w in lint_mission(mission)}
    after = {w.kind for w in lint_mission(mission.with_overrides(s.overrides))}
    s.new_warnings = sorted(after - before)
    return not s.new_warnings


def _placement(mission, name: str, report, state):
    """(deficit, distance, x) of the grid value of ``name`` where the failing conditions come
    closest to holding (ties: nearest to the current value)."""
    p = PARAMS[name]
    x0 = float(p.current(mission))
    lo, hi, scale = p.domain(mission)
    dist = _metric(scale, lo, hi)
    t = _Target(mission, p, lambda rep: rep.all_hold, state)
    best = (deficit(report), 0.0, x0)
    for x in _grid(lo, hi, scale, x0):
        key = (deficit(t.report(float(x))), dist(float(x), x0), float(x))
        if key < best:
            best = key
    return best


def pair_suggestions(mission, report=None, n_first: int = 2, n_second: int = 2, keep: int = 2,
                     exclude=()) -> list[Suggestion]:
    """When no single parameter certifies the mission cleanly: a few two-parameter repairs
    (:func:`repair` with ``[A, B]``), A among the ``n_first`` parameters whose best placement
    reduces :func:`deficit` most, B among the next ``n_second``. Each is a Suggestion with
    ``param = "A,B"`` and ``value = {A: …, B: …}``, re-checked."""
    report = certify(mission) if report is None else report
    state = reference_state(mission)
    ranked = sorted((_placement(mission, n, report, state) + (n,) for n in free_params(mission)))
    ranked = [r for r in ranked if r[0] < deficit(report) and r[3] not in exclude]
    out = []
    for a in ranked[:n_first]:
        for b in ranked[:n_first + n_second]:
            if b[3] == a[3]:
                continue
            try:
                rp = repair(mission, [a[3], b[3]], report)
            except UsageError:
                continue
            vals = {}
            ov = {}
            for ch in rp.changes:
                ov.update(ch["new"])
                vals[ch["param"]] = ch.get("value")
            s = Suggestion(param=f"{a[3]},{b[3]}", value=vals, current=math.nan,
                           condition="; ".join(c.name for c in report.failed), holds_after=rp.report.all_hold,
                           monotone=False, overrides=ov,
                           text="holds with " + " and ".join(ch["text"].removeprefix("holds with ").removeprefix("holds if ")
                                                             for ch in rp.changes))
            s.tight = rp.suggestion.tight
            moved = 0.0
            for name in (a[3], b[3]):
                pp = PARAMS[name]
                lo, hi, scale = pp.domain(mission)
                moved += _metric(scale, lo, hi)(float(pp.current(mission)), float(rp.values[name]))
            s.boundary = moved
            _clean(mission, s)
            out.append(s)
    out.sort(key=lambda s: (bool(s.new_warnings), s.boundary))
    for s in out:
        s.boundary = None
    return out[:keep]


# ----------------------------------------------------------------------------------------
# several parameters, and the repaired file


@dataclass
class Repair:
    """Result of :func:`repair`: the repaired mission, its report and the changes, in order."""

    mission: Any
    report: Any
    changes: list[dict]  # {param, old, new, path values (overrides), condition, text}
    suggestion: Suggestion
    values: dict = field(default_factory=dict)  # parameter coordinates used


def repair(mission, params: list[str], report=None) -> Repair:
    """Apply ``params`` in order (see module docstring); raises UsageError when a parameter is
    not free, or when no value makes the whole theorem hold (one line, exit code 2)."""
    report = certify(mission) if report is None else report
    for name in params:
        if name not in PARAMS or name not in free_params(mission):
            search(mission, name, report=report)  # raises the one-line UsageError
    if report.all_hold:
        raise UsageError(f"--fix: every condition of Theorem {report.theorem} already holds; nothing to fix")
    failing = "; ".join(c.name for c in report.failed)
    state = reference_state(mission)
    # 1. all but the last: moved to where the failing conditions come closest to holding
    vals = {n: float(PARAMS[n].current(mission)) for n in params}
    cur = mission
    for name in params[:-1]:
        rep_cur = _Target(cur, PARAMS[name], lambda r: r.all_hold, state).report(vals[name])
        if rep_cur is not None and rep_cur.all_hold:
            break
        _, _, x = _placement(cur, name, rep_cur, state)
        vals[name] = x
        cur = mission.with_overrides(_joint_overrides(mission, params, vals))
    # 2. the last exactly; 3. then each earlier one exactly again given the others (tight in each)
    order = [params[-1]] + list(params[:-1])
    sug = None
    for name in order:
        others = {k: v for k, v in vals.items() if k != name}
        base = mission.with_overrides(_joint_overrides(mission, [k for k in params if k != name], others))
        base_state = _joint_state(mission, [k for k in params if k != name], others, state)
        s = search(base, name, state=base_state if state is not None else None)
        if s.value is None or not s.holds_after:
            if name == params[-1]:
                extra = f" with {', '.join(params[:-1])} moved first" if len(params) > 1 else ""
                raise UsageError(f"--fix: no value of {name}{extra} makes Theorem {report.theorem} hold "
                                 f"({s.text}); failing: {failing}")
            continue
        vals[name] = float(s.x)
        if sug is None:
            sug = s
    final = mission.with_overrides(_joint_overrides(mission, params, vals))
    cur_rep = certify(final)
    changes = []
    for name in params:
        p = PARAMS[name]
        x0 = float(p.current(mission))
        if vals[name] == x0:
            continue
        ov = p.overrides(mission, vals[name])
        txt = p.show(mission, vals[name])
        changes.append({"param": name, "old": _old_values(mission, ov), "new": ov, "condition": failing,
                        "value": p.value(mission, vals[name]),
                        "text": ("holds if " if name == "agents.initial.velocity" else "holds with ") + txt})
    cur = final
    if not cur_rep.all_hold:  # pragma: no cover - search re-checked it
        raise UsageError("--fix: the repaired mission does not pass the check")
    if len(params) == 1:
        changes[0]["text"] = sug.text
    return Repair(mission=cur, report=cur_rep, changes=changes, suggestion=sug, values=dict(vals))


def _joint_overrides(mission, names, vals) -> dict:
    ov = {}
    for n in names:
        ov.update(PARAMS[n].overrides(mission, vals[n]))
    return ov


def _joint_state(mission, names, vals, state):
    for n in names:
        state = _transform_state(mission, PARAMS[n], vals[n], state)
    return state


def _old_values(mission, overrides: dict) -> dict:
    data = mission.model.model_dump(mode="json", exclude_none=True)
    out = {}
    for path in overrides:
        node: Any = data
        for k in path.split("."):
            node = node.get(k) if isinstance(node, dict) else None
            if node is None:
                break
        out[path] = node
    return out


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict) and "box" in v:
        return "box " + _short(v["box"])
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_short(e) for e in v) + "]"
    return "default" if v is None else str(v)


def _is_flow(node) -> bool:
    fa = getattr(node, "fa", None)
    return bool(fa is not None and fa.flow_style())


def write_fixed(src: str | Path, out: str | Path, rep: Repair) -> str:
    """Write the repaired mission to ``out``: the source file with only the changed keys edited
    (ruamel.yaml round trip; comments, order and flow style kept), a comment on each change
    (old value, the condition it fixes). The text is loaded back with fleetctl's loader and
    re-checked before it is written. Returns the text written."""
    import io

    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedMap, CommentedSeq

    from fleetctl.mission.loader import load_mission

    src, out = Path(src), Path(out)
    yaml = YAML()
    yaml.preserve_quotes = True
    yaml.width = 4096
    text = src.read_text(encoding="utf-8")
    doc = yaml.load(text)

    def flow_like(old, new):
        if isinstance(new, dict):
            cm = CommentedMap()
            for k, v in new.items():
                cm[k] = flow_like(old.get(k) if isinstance(old, dict) else None, v)
            if old is None or _is_flow(old):
                cm.fa.set_flow_style()
            return cm
        if isinstance(new, list):
            cs = CommentedSeq()
            for k, v in enumerate(new):
                o = old[k] if isinstance(old, list) and k < len(old) else (old[0] if isinstance(old, list) and old else None)
                cs.append(flow_like(o, v))
            cs.fa.set_flow_style()
            return cs
        return new

    for ch in rep.changes:
        for path, new in ch["new"].items():
            keys = path.split(".")
            node = doc
            chain = []  # (map, key, depth)
            for depth, k in enumerate(keys[:-1]):
                if k not in node or node[k] is None:
                    node[k] = CommentedMap()
                    node[k].fa.set_flow_style()
                chain.append((node, k, depth))
                node = node[k]
            last = keys[-1]
            old = node.get(last) if isinstance(node, dict) else None
            node[last] = flow_like(old, new)
            chain.append((node, last, len(keys) - 1))
            # the comment goes before the deepest key that sits in a block-style map
            target = chain[0]
            for mp, k, depth in chain:
                if _is_flow(mp):
                    break
                target = (mp, k, depth)
            mp, k, depth = target
            why = f"fleetctl check --fix: {path} {_short(ch['old'].get(path))} -> {_short(new)}"
            why += f" ({ch['text']}; fixes: {ch['condition']})"
            mp.yaml_set_comment_before_after_key(k, before=why, indent=2 * depth)
    buf = io.StringIO()
    yaml.dump(doc, buf)
    new_text = buf.getvalue()
    # load back with fleetctl's own loader and re-check before writing anything
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False, encoding="utf-8") as fh:
        fh.write(new_text)
        tmp = Path(fh.name)
    try:
        m2 = load_mission(tmp)
        rep2 = certify(m2)
    finally:
        tmp.unlink(missing_ok=True)
    if not rep2.all_hold:
        raise UsageError(f"--fix: the repaired mission does not pass the check ({'; '.join(c.name for c in rep2.failed)}); "
                         "not written")
    out.write_text(new_text, encoding="utf-8")
    return new_text


# ----------------------------------------------------------------------------------------
# for `run` and `sweep`


def fix_command(mission_path: str | Path, report=None, mission=None) -> str | None:
    """The one line a refusal message can offer: ``fleetctl check MISSION --fix P --out
    MISSION_fixed.yaml`` with the first parameter whose nearest value makes the whole theorem
    hold (in :data:`PARAMS` order), or None when no single parameter does."""
    from fleetctl.mission.loader import load_mission

    mission = load_mission(mission_path) if mission is None else mission
    report = certify(mission) if report is None else report
    if report.all_hold:
        return None
    for s in suggest(mission, report):
        if s.value is not None and s.holds_after:
            p = Path(mission_path)
            out = p.with_name(p.stem + "_fixed" + (p.suffix or ".yaml"))
            return (f"fleetctl check {shlex.quote(str(p))} --fix {s.param} --out {shlex.quote(str(out))}"
                    f"   # {s.text}")
    return None


@dataclass(frozen=True)
class Boundary:
    """Where a swept parameter crosses the certification boundary.

    Attributes:
        param: the parameter (a :data:`PARAMS` name).
        current: its value in the mission.
        holds_now: the theorem holds at the current value.
        boundary: the value where it starts (``direction`` ">=") or stops (``"<="``) holding,
            nearest to ``current``; None when no value in the domain holds.
        direction: ">=", "<=" or "".
        certified: list of (lo, hi) intervals of the grid where the theorem holds.
    """

    param: str
    current: float
    holds_now: bool
    boundary: float | None
    direction: str
    certified: tuple


def certified_boundary(mission, param: str, lo: float | None = None, hi: float | None = None,
                       grid: int = GRID) -> Boundary:
    """The certification boundary of ``param`` (a :data:`PARAMS` name, e.g. ``hysteresis`` or
    ``agents.initial.velocity`` in its own coordinate) over [lo, hi] (default: its domain), for
    ``fleetctl sweep`` to report beside the empirical success rate. Evaluated on
    :func:`certify`, bisected like :func:`search`."""
    if param not in free_params(mission):
        raise UsageError(f"{param} is not a free parameter of this {mission.model.law} mission "
                         f"(free: {', '.join(free_params(mission)) or 'none'})")
    p = PARAMS[param]
    dlo, dhi, scale = p.domain(mission)
    lo = dlo if lo is None else float(lo)
    hi = dhi if hi is None else float(hi)
    x0 = float(p.current(mission))
    t = _Target(mission, p, lambda rep: rep.all_hold)
    xs = _grid(lo, hi, scale, x0, grid)
    xs = xs[(xs >= lo) & (xs <= hi)]
    ok = [t.holds(float(x)) for x in xs]
    ivals, start = [], None
    for x, o in zip(xs, ok):
        if o and start is None:
            start = float(x)
        if not o and start is not None:
            ivals.append((start, prev))
            start = None
        prev = float(x)
    if start is not None:
        ivals.append((start, float(xs[-1])))
    holds_now = t.holds(x0)
    if holds_now:
        # the boundary is where it stops holding, nearest to x0
        bnd, direction = None, ""
        for a, b in ivals:
            if a <= x0 <= b:
                # bisect the nearer edge of this interval
                edges = []
                k = list(xs).index(a) if a in xs else None
                if k is not None and k > 0:
                    edges.append((float(xs[k - 1]), a, ">="))
                k = list(xs).index(b) if b in xs else None
                if k is not None and k < len(xs) - 1:
                    edges.append((float(xs[k + 1]), b, "<="))
                if edges:
                    f, h, direction = min(edges, key=lambda e: abs(e[1] - x0))
                    bnd = _bisect(t, f, h, scale)
        return Boundary(param, x0, True, bnd, direction, tuple(ivals))
    s = search(mission, param)
    return Boundary(param, x0, False, s.boundary, s.direction, tuple(ivals))


def _bisect(t: _Target, fail: float, hold: float, scale: str) -> float:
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
