"""Where a swept parameter crosses the certification boundary (:func:`certified_boundary`),
for ``fleetctl sweep`` to report beside the empirical success rate and for
``benchmarks/conservatism.py``."""

from __future__ import annotations

from dataclasses import dataclass

from fleetctl.certify.evaluate import Target
from fleetctl.certify.params import PARAMS
from fleetctl.certify.search import GRID, bisect, grid, require_free, search


@dataclass(frozen=True)
class Boundary:
    """Where a swept parameter crosses the certification boundary.

    Attributes:
        param: the parameter (a :data:`~fleetctl.certify.params.PARAMS` name).
        current: its value in the mission (its own coordinate: a factor for lists).
        holds_now: the theorem holds at the current value.
        boundary: the value where it starts (``direction`` ">=") or stops (``"<="``) holding,
            nearest to ``current``; None when no value in the range holds (or, holding now,
            none fails).
        direction: ">=", "<=" or "".
        certified: (lo, hi) grid intervals of the range where the theorem holds.
    """

    param: str
    current: float
    holds_now: bool
    boundary: float | None
    direction: str
    certified: tuple

    def to_dict(self) -> dict:
        return {"param": self.param, "current": self.current, "holds_now": self.holds_now,
                "boundary": self.boundary, "direction": self.direction,
                "certified": [list(iv) for iv in self.certified]}


def certified_boundary(mission, param: str, lo: float | None = None, hi: float | None = None,
                       n_grid: int = GRID) -> Boundary:
    """The certification boundary of ``param`` (e.g. ``hysteresis``, or
    ``agents.initial.velocity`` in its own coordinate) over [lo, hi] (default: its domain),
    each value evaluated as ``fleetctl check`` evaluates it (a full certify, redraws included),
    bisected like :func:`~fleetctl.certify.search.search`."""
    require_free(mission, param)
    p = PARAMS[param]
    dlo, dhi, scale = p.domain(mission)
    lo = dlo if lo is None else float(lo)
    hi = dhi if hi is None else float(hi)
    x0 = float(p.current(mission))
    t = Target(mission, p, lambda rep: rep.all_hold)
    xs = grid(lo, hi, scale, x0, n_grid)
    xs = xs[(xs >= lo) & (xs <= hi)]
    ok = [t.holds(float(x)) for x in xs]
    ivals, start, prev = [], None, None
    for x, o in zip(xs, ok):
        if o and start is None:
            start = float(x)
        if not o and start is not None:
            ivals.append((start, prev))
            start = None
        prev = float(x)
    if start is not None:
        ivals.append((start, float(xs[-1])))
    if not t.holds(x0):
        s = search(mission, param, state=None)
        return Boundary(param, x0, False, s.boundary, s.direction, tuple(ivals))
    # holding now: where it stops holding, nearest to x0
    xs_l = [float(x) for x in xs]
    bnd, direction = None, ""
    for a, b in ivals:
        if not a <= x0 <= b:
            continue
        edges = []
        k = xs_l.index(a)
        if k > 0:
            edges.append((xs_l[k - 1], a, ">="))
        k = xs_l.index(b)
        if k < len(xs_l) - 1:
            edges.append((xs_l[k + 1], b, "<="))
        if edges:
            f, h, direction = min(edges, key=lambda e: abs(e[1] - x0))
            bnd = bisect(t, f, h, scale)
    return Boundary(param, x0, True, bnd, direction, tuple(ivals))


def holds_at(mission, overrides: dict) -> bool | None:
    """Does the theorem hold for ``mission`` with ``overrides`` (as ``fleetctl check`` decides)?
    None when the values make the mission invalid."""
    from fleetctl.certify.evaluate import evaluate

    _, rep = evaluate(mission, overrides)
    return None if rep is None else bool(rep.all_hold)


def sweep_certification(mission, varies) -> dict:
    """For ``fleetctl sweep --boundary``: per varied ``(path, values)`` whether the theorem holds
    at each value (:func:`holds_at`, as ``check`` decides; None where the value makes the mission
    invalid) and, where ``path`` is a free parameter (:data:`~fleetctl.certify.params.PARAMS`)
    set by a scalar, its certification boundary in the mission's own units over the swept range.
    Returns ``{"by_value": [{path, value, certified}], "boundaries": [Boundary.to_dict() + value]}``."""
    from fleetctl.certify.params import free_params

    by_value, bounds = [], []
    free = set(free_params(mission))
    for path, values in varies:
        for v in values:
            by_value.append({"path": path, "value": v, "certified": holds_at(mission, {path: v})})
        p = PARAMS.get(path)
        nums = [float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if p is None or path not in free or len(nums) != len(values) or not nums:
            continue
        x0 = float(p.current(mission))
        if not (isinstance(p.value(mission, x0), (int, float)) and abs(float(p.value(mission, x0)) - x0) < 1e-12):
            continue  # a coordinate that is not the swept value itself (a factor, a speed scale)
        lo, hi = min(nums + [x0]), max(nums + [x0])
        dlo, dhi, _ = p.domain(mission)
        b = certified_boundary(mission, path, lo=max(lo, dlo), hi=min(hi, dhi))
        bounds.append(b.to_dict())
    return {"by_value": by_value, "boundaries": bounds}


__all__ = ["Boundary", "certified_boundary", "holds_at", "sweep_certification"]
