"""Several parameters at once (``--fix A,B``): :func:`repair`.

All but the last parameter are moved to the grid value where the failing conditions come
closest to holding (:func:`~fleetctl.certify.evaluate.deficit`, a best effort that is said
so), the last one is searched exactly (:func:`~fleetctl.certify.search.search`), then each
earlier one exactly again given the others, so each is tight given the rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from fleetctl.certify.evaluate import Target, certify, deficit, reference_state, transform_state
from fleetctl.certify.params import PARAMS
from fleetctl.certify.search import Suggestion, grid, metric, require_free, search
from fleetctl.errors import UsageError


@dataclass
class Repair:
    """Result of :func:`repair`: the repaired mission, its report and the changes, in order.

    Attributes:
        mission: the repaired Mission. report: its CheckReport (every condition holds).
        changes: [{param, old, new (dotted path -> value), condition, value, text}].
        suggestion: the exact search of the last parameter.
        values: the parameters' own coordinates used.
    """

    mission: Any
    report: Any
    changes: list[dict]
    suggestion: Suggestion
    values: dict = field(default_factory=dict)


def placement(mission, name: str, report, state):
    """(deficit, distance, x) of the grid value of ``name`` where the failing conditions come
    closest to holding (ties: nearest to the current value)."""
    p = PARAMS[name]
    x0 = float(p.current(mission))
    lo, hi, scale = p.domain(mission)
    dist = metric(scale, lo, hi)
    t = Target(mission, p, lambda rep: rep.all_hold, state)
    best = (deficit(report), 0.0, x0)
    for x in grid(lo, hi, scale, x0):
        key = (deficit(t.report(float(x))), dist(float(x), x0), float(x))
        if key < best:
            best = key
    return best


def joint_overrides(mission, names, vals) -> dict:
    ov = {}
    for n in names:
        ov.update(PARAMS[n].overrides(mission, vals[n]))
    return ov


def joint_state(mission, names, vals, state):
    for n in names:
        state = transform_state(mission, PARAMS[n], vals[n], state)
    return state


def old_values(mission, overrides: dict) -> dict:
    """{dotted path: the mission's value there now (None when absent)}."""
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


def repair(mission, params: list[str], report=None) -> Repair:
    """Apply ``params`` in order (see the module docstring); raises UsageError when a parameter
    is not free, or when no value makes the whole theorem hold (one line, exit code 2)."""
    report = certify(mission) if report is None else report
    for name in params:
        require_free(mission, name)
    if report.all_hold:
        raise UsageError(f"--fix: every condition of Theorem {report.theorem} already holds; nothing to fix")
    failing = "; ".join(c.name for c in report.failed)
    state = reference_state(mission)
    # 1. all but the last: moved to where the failing conditions come closest to holding
    vals = {n: float(PARAMS[n].current(mission)) for n in params}
    cur = mission
    for name in params[:-1]:
        rep_cur = Target(cur, PARAMS[name], lambda r: r.all_hold, state).report(vals[name])
        if rep_cur is not None and rep_cur.all_hold:
            break
        _, _, x = placement(cur, name, rep_cur, state)
        vals[name] = x
        cur = mission.with_overrides(joint_overrides(mission, params, vals))
    # 2. the last exactly; 3. then each earlier one exactly again given the others (tight in each)
    sug = None
    for name in [params[-1]] + list(params[:-1]):
        rest = [k for k in params if k != name]
        others = {k: vals[k] for k in rest}
        base = mission.with_overrides(joint_overrides(mission, rest, others))
        base_state = joint_state(mission, rest, others, state)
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
    final = mission.with_overrides(joint_overrides(mission, params, vals))
    final_rep = certify(final)
    if not final_rep.all_hold:  # pragma: no cover - search re-checked it
        raise UsageError("--fix: the repaired mission does not pass the check")
    changes = []
    for name in params:
        p = PARAMS[name]
        if vals[name] == float(p.current(mission)):
            continue
        ov = p.overrides(mission, vals[name])
        changes.append({"param": name, "old": old_values(mission, ov), "new": ov, "condition": failing,
                        "value": p.value(mission, vals[name]),
                        "text": ("holds if " if name == "agents.initial.velocity" else "holds with ")
                        + p.show(mission, vals[name])})
    if len(params) == 1:
        changes[0]["text"] = sug.text
    return Repair(mission=final, report=final_rep, changes=changes, suggestion=sug, values=dict(vals))
