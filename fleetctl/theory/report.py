"""Result objects of :func:`fleetctl.theory.check_mission`.

A :class:`CheckReport` lists :class:`Condition` rows, one per precondition of the theorem that
covers the mission's law. ``all_hold`` is True when every *required* condition holds. Rows with
``required=False`` are informational: sharper sufficient bounds that follow from the thesis's
proofs (e.g. counting only the pairs that may still become edges), shown beside the conditions
as the theorem states them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any


def _num(x: Any) -> Any:
    """JSON-friendly number: floats stay floats, inf/nan become strings "inf"/"-inf"/"nan"."""
    if x is None or isinstance(x, (bool, str)):
        return x
    try:
        f = float(x)
    except (TypeError, ValueError):
        return x
    if math.isnan(f):
        return "nan"
    if math.isinf(f):
        return "inf" if f > 0 else "-inf"
    return f


@dataclass(frozen=True)
class Condition:
    """One precondition of a theorem, evaluated.

    Attributes:
        name: short human name with the equation number, e.g. ``"gain condition (3.14)"``.
        theorem: ``"3.1"`` ... ``"4.4"``.
        value: the evaluated left-hand side (float, or bool for structural conditions).
        bound: the right-hand side it is compared with (float, or None for structural ones).
        holds: whether the condition holds.
        detail: one or two sentences: how it was computed and what it means.
        required: False for informational rows (sharper bounds from the proofs); these do not
            enter ``CheckReport.all_hold``.
        source: ``"mission"`` (independent of the state), ``"state"`` (evaluated on the given
            or explicit initial state) or ``"draw"`` (evaluated on one random draw from the
            mission's boxes because no state was given).
    """

    name: str
    theorem: str
    value: Any
    bound: Any
    holds: bool
    detail: str = ""
    required: bool = True
    source: str = "mission"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["value"] = _num(self.value)
        d["bound"] = _num(self.bound)
        d["holds"] = bool(self.holds)
        return d


@dataclass(frozen=True)
class CheckReport:
    """Preconditions of the theorem covering a mission.

    Attributes:
        mission: mission name.
        law: law name (``consensus-digraph`` ...).
        theorem: the theorem evaluated, e.g. ``"3.1"``; ``variant`` names the controller
            equation, e.g. ``"(3.3) leaderless"``.
        conditions: the evaluated conditions, required ones first.
        gain_condition: for ``consensus-digraph`` with (3.3)/(3.17):
            ``{"threshold", "value", "holds"}`` (value = κ2²/κ1); else None.
        spectrum: eigenvalues of Ξ = M⁻¹L (or M⁻¹(L+H)) as ``[[re, im], ...]`` for
            ``consensus-digraph``; else None.
        state_source: ``"given"``, ``"explicit"`` (mission lists), ``"draw"`` or ``"none"``.
        notes: free-text remarks (how conservative a bound is, what is not covered).
    """

    mission: str
    law: str
    theorem: str
    variant: str
    conditions: list[Condition]
    gain_condition: dict | None = None
    spectrum: list[list[float]] | None = None
    state_source: str = "none"
    notes: list[str] = field(default_factory=list)

    @property
    def all_hold(self) -> bool:
        """True when every required condition holds."""
        return all(c.holds for c in self.conditions if c.required)

    @property
    def failed(self) -> list[Condition]:
        """Required conditions that do not hold."""
        return [c for c in self.conditions if c.required and not c.holds]

    def condition(self, name_part: str) -> Condition:
        """First condition whose name contains ``name_part`` (KeyError if none)."""
        for c in self.conditions:
            if name_part in c.name:
                return c
        raise KeyError(name_part)

    def to_dict(self) -> dict:
        d: dict[str, Any] = {
            "mission": self.mission,
            "law": self.law,
            "theorem": self.theorem,
            "variant": self.variant,
            "all_hold": self.all_hold,
            "state_source": self.state_source,
            "conditions": [c.to_dict() for c in self.conditions],
            "notes": list(self.notes),
        }
        if self.gain_condition is not None:
            d["gain_condition"] = {k: _num(v) if k != "holds" else bool(v) for k, v in self.gain_condition.items()}
        if self.spectrum is not None:
            d["spectrum"] = self.spectrum
        return d
