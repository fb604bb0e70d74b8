"""``fleetctl check MISSION [--json] [--fix PARAM[,PARAM]] [--out FIXED.yaml] [--position-error M] [--pairs] [--no-ideal-run]``

Evaluates, before anything flies, the preconditions of the theorem that covers the mission's
law (:func:`fleetctl.theory.check_mission`) on the initial state ``fleetctl sim`` would start
from: the explicit one, or the mission-seeded draw from its boxes (redrawn like ``sim`` does
when the mission asks for ``resample_until_valid``). Prints a rich table (condition, theorem,
value, bound, holds) or, with ``--json``, only one JSON object on stdout.

When a condition fails, a "suggestions" section gives, per free parameter, the nearest value
that makes the whole theorem hold (:mod:`fleetctl.certify`; ``--json``: ``suggestions:
[{param, value, condition, holds_after, ...}]``), and a "warnings" section lists the mission lint
(:mod:`fleetctl.certify.lint`; ``--json``: ``warnings: [{kind, detail, value, bound}]``),
including ``link_margin``, which simulates the mission's ideal run (seconds for a long one;
``--no-ideal-run`` skips it).
``--fix PARAM[,PARAM] --out FIXED.yaml`` writes the repaired mission (the rest of the file
unchanged, a comment on each change) after re-checking it; the report is then of FIXED.yaml.

Exit codes: 0 every required condition holds (warnings do not change it); 1 at least one fails;
2 bad mission or arguments (unknown/non-free ``--fix`` parameter, no value fixes it, ``--out``
missing or the source file).
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import numpy as np
import typer
from rich.table import Table

from fleetctl.cli.common import console, handle_errors


def _fmt(x) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (float, int)):
        return f"{float(x):.6g}"
    return str(x)


def check_report(mission_path: Path):
    """(mission, report, draw) for MISSION: the checks on the initial state sim would use."""
    from fleetctl.mission import load_mission
    from fleetctl.mission.sampling import draw_initial_state
    from fleetctl.theory import check_mission

    mission = load_mission(mission_path)
    draw = draw_initial_state(mission, np.random.default_rng(mission.model.seed), check=check_mission)
    report = draw.report if draw.report is not None else check_mission(mission, draw.state)
    return mission, report, draw


def report_dict(mission, report, draw) -> dict:
    from fleetctl.mission.sampling import is_random

    d = report.to_dict()
    d.setdefault("initial_state", {
        "drawn": bool(is_random(mission)),
        "seed": int(mission.model.seed),
        "draws": int(draw.n_draws),
        "resample_until_valid": mission.model.agents.initial.resample_until_valid,
    })
    return d


def _fix(mission: Path, fix: str, out: Path | None, m, report) -> Path:
    """Repair MISSION with the parameters of ``--fix`` and write it to ``--out``; returns the path."""
    from fleetctl.errors import UsageError
    from fleetctl.certify import repair, write_fixed

    if out is None:
        raise UsageError("--fix needs --out FIXED.yaml (the source mission is never overwritten)")
    if out.resolve() == mission.resolve():
        raise UsageError(f"--out {out} is the source mission; write the repaired mission to another file")
    if out.exists() and out.is_dir():
        raise UsageError(f"--out {out} is a directory")
    params = [p.strip() for p in fix.split(",") if p.strip()]
    if not params:
        raise UsageError("--fix needs at least one parameter name")
    rep = repair(m, params, report)
    write_fixed(mission, out, rep)
    return out


def register(app: typer.Typer) -> None:
    @app.command("check")
    @handle_errors
    def check(
        mission: Path = typer.Argument(..., help="mission YAML file"),
        as_json: bool = typer.Option(False, "--json", help="print only one JSON object on stdout"),
        fix: str = typer.Option(None, "--fix", metavar="PARAM[,PARAM]",
                                help="repair the mission by changing these parameters (see the suggestions)"),
        out: Path = typer.Option(None, "--out", help="where --fix writes the repaired mission (not the source)"),
        position_error: float = typer.Option(0.5, "--position-error", metavar="M",
                                             help="assumed position error per vehicle for the lint [m] (GPS grade)"),
        ideal_run: bool = typer.Option(True, "--ideal-run/--no-ideal-run",
                                       help="simulate the ideal run for the link_margin lint (seconds)"),
        pairs: bool = typer.Option(False, "--pairs",
                                   help="also search two-parameter repairs when no single one is clean (slower)"),
    ) -> None:
        """Check the theorem preconditions of MISSION (exit 0 all hold, 1 one fails, 2 bad mission);
        suggest the nearest repair per parameter, and lint the mission."""
        from fleetctl.errors import UsageError
        from fleetctl.certify import lint_mission, preferred, suggest

        if not (position_error >= 0) or position_error != position_error or position_error == float("inf"):
            raise UsageError(f"--position-error must be a finite number ≥ 0 m, not {position_error:g}")
        if out is not None and fix is None:
            raise UsageError("--out needs --fix PARAM[,PARAM]")
        m, report, draw = check_report(mission)
        fixed_from = None
        if fix is not None:
            fixed_from = mission
            mission = _fix(mission, fix, out, m, report)
            m, report, draw = check_report(mission)
        d = report_dict(m, report, draw)
        sugg = [] if report.all_hold else suggest(m, report, pairs=pairs)
        d["suggestions"] = [s.to_dict() for s in sugg]
        d["warnings"] = [w.to_dict() for w in lint_mission(m, draw.state, position_error=position_error,
                                                           source=report.state_source, ideal_run=ideal_run)]
        if fixed_from is not None:
            d["fixed_from"] = str(fixed_from)
            d["written"] = str(mission)
        if as_json:
            typer.echo(json.dumps(d, allow_nan=False))
        else:
            title = f"{m.model.name}: law {m.model.law}"
            if d.get("theorem"):
                title += f", Theorem {d['theorem']}"
            if d.get("variant"):
                title += f" {d['variant']}"
            table = Table(title=title, header_style="bold")
            for col, just in (("condition", "left"), ("theorem", "center"), ("value", "right"),
                              ("bound", "right"), ("holds", "center")):
                table.add_column(col, justify=just, overflow="fold")
            for c in d["conditions"]:
                mark = "[green]yes[/]" if c["holds"] else ("[red]NO[/]" if c.get("required", True) else "[yellow]no[/]")
                name = c["name"] + ("" if c.get("required", True) else " (info)")
                table.add_row(name, str(c.get("theorem", "")), _fmt(c.get("value")), _fmt(c.get("bound")), mark)
            console.print(table)
            for c in d["conditions"]:  # the why, for what fails (--json has every detail)
                if not c["holds"] and c.get("detail"):
                    console.print(f"[bold]{c['name']}[/]: {c['detail']}", highlight=False)
            gc = d.get("gain_condition")
            if gc:
                console.print(f"gain condition: κ2²/κ1 = {_fmt(gc['value'])} vs threshold {_fmt(gc['threshold'])}: "
                              + ("[green]holds[/]" if gc["holds"] else "[red]fails[/]"))
            ini = d["initial_state"]
            if ini.get("drawn"):
                console.print(f"initial state: draw {ini['draws']} from the mission's boxes (seed {ini['seed']})")
            for note in d.get("notes", []) or []:
                console.print(f"note: {note}", highlight=False)
            if fixed_from is not None:
                console.print(f"[bold]repaired[/] {fixed_from} -> {mission} (re-checked below)", highlight=False)
            if sugg:
                console.print("[bold]suggestions[/] (nearest value per parameter that makes the whole theorem hold):")
                for s in sugg:
                    mark = "[green]✓[/]" if s.value is not None and s.holds_after else "[red]✗[/]"
                    extra = f" [yellow](adds warning: {', '.join(s.new_warnings)})[/]" if s.new_warnings else ""
                    console.print(f"  {mark} {s.param}: {s.text}{extra}", highlight=False)
                best = preferred(sugg)
                if best is not None:
                    stem = mission.with_name(mission.stem + "_fixed" + (mission.suffix or ".yaml"))
                    console.print(f"  repair: fleetctl check {shlex.quote(str(mission))} --fix {best.param} "
                                  f"--out {shlex.quote(str(stem))}", highlight=False, soft_wrap=True)
                elif not pairs:
                    console.print("  no single parameter makes it hold; --pairs searches two-parameter repairs, "
                                  "--fix A,B applies one", highlight=False)
            for w in d["warnings"]:
                console.print(f"[yellow]warning[/] {w['kind']}: {w['detail']}", highlight=False)
            n_fail = sum(1 for c in d["conditions"] if c.get("required", True) and not c["holds"])
            console.print("[bold green]all conditions hold[/]" if d["all_hold"]
                          else f"[bold red]{n_fail} condition(s) fail[/]")
        raise typer.Exit(0 if d["all_hold"] else 1)
