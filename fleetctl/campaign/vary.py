"""Parse ``--vary`` expressions into parameter grids.

Grammar (one ``--vary`` per parameter)::

    PATH=V1,V2,V3        explicit values (numbers, or words such as velocity/acceleration)
    PATH=LO:HI:N         N evenly spaced values from LO to HI inclusive (N >= 2); integers
                         when LO, HI are integers and the spacing is integral

PATH is a dotted mission path, e.g. ``agents.count`` or ``gains.c``; it is checked against the
mission (by applying every value) before the campaign starts, so a typo fails at once.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass
from typing import Any

from fleetctl.errors import MissionError, UsageError

_PATH = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def _number(text: str) -> Any:
    text = text.strip()
    if not text:
        raise ValueError("empty value")
    try:
        return int(text)
    except ValueError:
        pass
    try:
        x = float(text)
    except ValueError:
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", text):
            return text
        raise ValueError(f"{text!r} is not a number or a word") from None
    if not math.isfinite(x):
        raise ValueError(f"{text!r} is not finite")
    return x


@dataclass(frozen=True)
class Vary:
    """One varied parameter: dotted ``path`` and its ``values`` (in order)."""

    path: str
    values: tuple

    @staticmethod
    def parse(expr: str) -> "Vary":
        """Parse ``PATH=...``; raises UsageError naming the expression and the problem."""
        if "=" not in expr:
            raise UsageError(f"--vary {expr!r}: expected PATH=V1,V2,... or PATH=LO:HI:N")
        path, _, rhs = expr.partition("=")
        path = path.strip()
        if not _PATH.match(path):
            raise UsageError(f"--vary {expr!r}: {path!r} is not a dotted parameter path")
        rhs = rhs.strip()
        try:
            if ":" in rhs:
                parts = rhs.split(":")
                if len(parts) != 3:
                    raise ValueError("a range is LO:HI:N")
                lo, hi, n = (_number(p) for p in parts)
                if isinstance(lo, str) or isinstance(hi, str):
                    raise ValueError("range bounds must be numbers")
                if not isinstance(n, int) or n < 2:
                    raise ValueError("N in LO:HI:N must be an integer >= 2")
                step = (hi - lo) / (n - 1)
                if isinstance(lo, int) and isinstance(hi, int) and float(step).is_integer():
                    values = tuple(int(lo + k * int(step)) for k in range(n))
                else:
                    values = tuple(float(lo + k * step) for k in range(n))
            else:
                values = tuple(_number(p) for p in rhs.split(","))
        except ValueError as e:
            raise UsageError(f"--vary {expr!r}: {e}") from None
        if len(set(values)) != len(values):
            raise UsageError(f"--vary {expr!r}: repeated values")
        return Vary(path, values)


def grid(varies: list[Vary]) -> list[dict[str, Any]]:
    """Cartesian product of the varied values, as a list of ``{path: value}`` (first varies slowest)."""
    paths = [v.path for v in varies]
    if len(set(paths)) != len(paths):
        raise UsageError("the same parameter is given twice with --vary")
    return [dict(zip(paths, combo)) for combo in itertools.product(*(v.values for v in varies))]


def validate_grid(mission, points: list[dict[str, Any]]) -> None:
    """Apply every grid point to the mission; the first invalid one raises UsageError."""
    for point in points:
        try:
            mission.with_overrides(point)
        except MissionError as e:
            shown = ", ".join(f"{k}={v}" for k, v in point.items())
            raise UsageError(f"--vary {shown}: {e.field or ''}{': ' if e.field else ''}{e.reason}") from None
