"""The suggestions ``fleetctl check`` prints for a failing mission (:func:`suggest`), the one a
refusal offers (:func:`preferred`, :func:`fix_command`, :func:`refusal_hint`), and two-parameter repairs
(:func:`pair_suggestions`, ``--pairs``).

A suggestion is *clean* when the repaired mission adds no lint warning
(:func:`fleetctl.certify.lint.lint_mission`); the offered one is the first clean certifying
suggestion in :data:`fleetctl.certify.params.ORDER`, else the first certifying one.
"""

from __future__ import annotations

import math
import shlex
from pathlib import Path

from fleetctl.certify.evaluate import certify, condition_goal, deficit, reference_state
from fleetctl.certify.lint import lint_mission
from fleetctl.certify.params import PARAMS, free_params
from fleetctl.certify.repair import placement, repair
from fleetctl.certify.search import Suggestion, metric, search
from fleetctl.errors import UsageError


def mark_warnings(mission, s: Suggestion, before: set | None = None) -> bool:
    """Set ``s.new_warnings`` (lint kinds the repaired mission adds); True when ``s`` certifies
    the mission cleanly."""
    if not s.certifies:
        return False
    before = {w.kind for w in lint_mission(mission)} if before is None else before
    after = {w.kind for w in lint_mission(mission.with_overrides(s.overrides))}
    s.new_warnings = sorted(after - before)
    return not s.new_warnings


def suggest(mission, report=None, params: list[str] | None = None, *, pairs: bool = True) -> list[Suggestion]:
    """For a failing ``report`` (default: :func:`~fleetctl.certify.evaluate.certify`), one
    :class:`~fleetctl.certify.search.Suggestion` per free parameter (the nearest value that makes
    the whole theorem hold, or ``value=None``). When no parameter makes the whole theorem hold
    and several conditions fail, each parameter that cannot is searched for the first failing
    condition it can fix alone, given with ``holds_after=False``. With ``pairs``, when no single parameter certifies the
    mission cleanly, a few two-parameter repairs follow. Empty when the theorem holds."""
    report = certify(mission) if report is None else report
    if report.all_hold:
        return []
    out = [search(mission, name, report=report) for name in (params or free_params(mission))]
    if len(report.failed) > 1 and not any(s.certifies for s in out):
        for k, s in enumerate(out):  # what each parameter can fix alone, to choose a pair
            if s.value is not None:
                continue
            for c in report.failed:
                s2 = search(mission, s.param, report=report, goal=condition_goal(c.name))
                if s2.value is not None:
                    s2.condition = c.name
                    s2.text = s2.text + " — but the theorem still fails"
                    out[k] = s2
                    break
    before = {w.kind for w in lint_mission(mission)}
    clean = [mark_warnings(mission, s, before) for s in out]
    if pairs and not any(clean):
        out += pair_suggestions(mission, report, exclude={s.param for s in out if s.certifies})
    return out


def preferred(suggestions) -> Suggestion | None:
    """The suggestion to offer: the first certifying one that adds no lint warning, else the
    first certifying one, else None."""
    ok = [s for s in suggestions if s.certifies]
    return next((s for s in ok if not s.new_warnings), ok[0] if ok else None)


def fix_command(mission_path: str | Path, report=None, mission=None, suggestions=None) -> str | None:
    """The one line a refusal message offers: ``fleetctl check MISSION --fix P --out
    MISSION_fixed.yaml   # what it changes``, with :func:`preferred`'s parameter: the first
    certifying one whose repaired mission is lint-clean (searched in order, stopping there), else
    the first certifying one; None when the theorem holds or no single parameter makes it hold.
    ``suggestions``: the list :func:`suggest` already made (then nothing is searched again)."""
    from fleetctl.mission.loader import load_mission

    mission = load_mission(mission_path) if mission is None else mission
    report = certify(mission) if report is None else report
    if report.all_hold:
        return None
    if suggestions is not None:
        found = [s for s in suggestions if s.certifies and "," not in s.param]
    else:
        before = {w.kind for w in lint_mission(mission)}
        found = []
        for name in free_params(mission):
            s = search(mission, name, report=report)
            if s.certifies:
                found.append(s)
                if mark_warnings(mission, s, before):
                    break
    best = preferred(found)
    if best is None:
        return None
    p = Path(mission_path)
    out = p.with_name(p.stem + "_fixed" + (p.suffix or ".yaml"))
    extra = f" (adds warning: {', '.join(best.new_warnings)})" if best.new_warnings else ""
    return (f"fleetctl check {shlex.quote(str(p))} --fix {best.param} --out {shlex.quote(str(out))}"
            f"   # {best.text}{extra}")


def refusal_hint(mission) -> str:
    """What ``fleetctl run``'s refusal appends for an uncertified ``mission`` (loaded from a
    file): ``"; certified repair: fleetctl check M --fix P --out M_fixed.yaml (why)"``, or ""
    when there is none (no single parameter, the theorem holds on check's draw, or the mission
    has no file). Never raises: a refusal must not fail on its hint."""
    from fleetctl.errors import FleetctlError

    if not mission.source or mission.source.startswith("<"):
        return ""
    try:
        line = fix_command(mission.source, mission=mission)
    except (FleetctlError, OSError, ValueError):
        return ""
    if line is None:
        return ""
    cmd, _, why = line.partition("   # ")
    return f"; certified repair: {cmd} ({why})" if why else f"; certified repair: {cmd}"


def pair_suggestions(mission, report=None, n_first: int = 2, n_second: int = 2, keep: int = 2,
                     exclude=()) -> list[Suggestion]:
    """When no single parameter certifies the mission cleanly: a few two-parameter repairs
    (:func:`~fleetctl.certify.repair.repair` with ``[A, B]``), A among the ``n_first``
    parameters whose best placement reduces the deficit most, B among the next ``n_second``.
    Each is a Suggestion with ``param = "A,B"`` and ``value = {A: …, B: …}``, re-checked."""
    report = certify(mission) if report is None else report
    state = reference_state(mission)
    ranked = sorted(placement(mission, n, report, state) + (n,) for n in free_params(mission))
    ranked = [r for r in ranked if r[0] < deficit(report) and r[3] not in exclude]
    before = {w.kind for w in lint_mission(mission)}
    out = []
    for a in ranked[:n_first]:
        for b in ranked[:n_first + n_second]:
            if b[3] == a[3]:
                continue
            try:
                rp = repair(mission, [a[3], b[3]], report)
            except UsageError:
                continue
            vals, ov = {}, {}
            for ch in rp.changes:
                ov.update(ch["new"])
                vals[ch["param"]] = ch.get("value")
            text = " and ".join(ch["text"].removeprefix("holds with ").removeprefix("holds if ")
                                for ch in rp.changes)
            s = Suggestion(param=f"{a[3]},{b[3]}", value=vals, current=math.nan,
                           condition="; ".join(c.name for c in report.failed), holds_after=rp.report.all_hold,
                           monotone=False, overrides=ov, text="holds with " + text)
            s.tight = rp.suggestion.tight
            moved = 0.0
            for name in (a[3], b[3]):
                pp = PARAMS[name]
                lo, hi, scale = pp.domain(mission)
                moved += metric(scale, lo, hi)(float(pp.current(mission)), float(rp.values[name]))
            mark_warnings(mission, s, before)
            out.append((bool(s.new_warnings), moved, s))
    out.sort(key=lambda e: (e[0], e[1]))
    return [s for _, _, s in out[:keep]]
