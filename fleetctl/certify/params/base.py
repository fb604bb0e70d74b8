"""What a parameter ``--fix`` may change is: :class:`Param`, and the small helpers the
parameter tables of :mod:`.shared`, :mod:`.flocking` and :mod:`.digraph` share."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np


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
        state_map: (m, x, state) -> the state ``check`` evaluates once x is applied, for the
            parameters that move the initial state itself (initial velocities / positions: the
            same affine map as on explicit lists, applied to a box draw's random numbers);
            None: the state is unchanged.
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
    state_map: Callable | None = None


def radius(m) -> float:
    return float(np.min(m.radius))


def desired_distance(m) -> float:
    d = m.model.potential.desired_distance
    return float(d) if d is not None else radius(m) / 2


def epsilon(m) -> float:
    from fleetctl.laws.controller import default_epsilon

    return float(default_epsilon(m))


def g6(x: float) -> float:
    """x to 6 significant digits (what the repaired file carries)."""
    return float(f"{float(x):.6g}")


def explicit(val) -> bool:
    """An explicit initial list (not a box, not absent)."""
    from fleetctl.mission.schema import Box

    return val is not None and not isinstance(val, Box)


def field_of(m, path: str, default=None):
    node: Any = m.model
    for k in path.split("."):
        node = getattr(node, k, None)
        if node is None:
            return default
    return node


def scalar_or_list(path: str):
    """(current, overrides, value) for a field that is a number or a per-agent list: x is the
    value itself for a number, the common factor applied to every entry for a list."""

    def current(m):
        v = field_of(m, path)
        if v is None:
            return None
        return 1.0 if isinstance(v, (list, tuple)) else float(v)

    def overrides(m, x):
        v = field_of(m, path)
        if isinstance(v, (list, tuple)):
            return {path: [g6(float(e) * x) for e in v]}
        return {path: float(x)}

    def value(m, x):
        v = field_of(m, path)
        if isinstance(v, (list, tuple)):
            return [g6(float(e) * x) for e in v]
        return float(x)

    return current, overrides, value


def list_show(label: str, path: str, unit: str = ""):
    def show(m, x):
        if isinstance(field_of(m, path), (list, tuple)):
            return f"{label} ×{x:.4g} (every entry)"
        return f"{label} = {x:.4g}{unit}"

    return show


def gain_param(name: str, laws: tuple[str, ...], moves: str, *, monotone: bool = True, unit: str = "",
               applies: Callable | None = None) -> Param:
    """A scalar ``gains.NAME`` searched on [x0/10³, x0·10³] (log)."""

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


def has_leader(m) -> bool:
    return m.model.leader is not None


def proximity_or_flocking(m) -> bool:
    return m.model.law in ("consensus-proximity", "flocking")
