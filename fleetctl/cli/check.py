"""``fleetctl check MISSION [--json]``

Evaluates, before anything flies, the preconditions of the theorem that covers the mission's
law (:func:`fleetctl.theory.check_mission`) on the initial state ``fleetctl sim`` would start
from: the explicit one, or the mission-seeded draw from its boxes (redrawn like ``sim`` does
when the mission asks for ``resample_until_valid``). Prints a rich table (condition, theorem,
value, bound, holds) or, with ``--json``, only one JSON object on stdout.

Exit codes: 0 every required condition holds; 1 at least one fails; 2 bad mission.
"""

from __future__ import annotations

import json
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
    from fleetctl.mission.sampling import draw_initial_state, is_random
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


def register(app: typer.Typer) -> None:
    @app.command("check")
    @handle_errors
    def check(
        mission: Path = typer.Argument(..., help="mission YAML file"),
        as_json: bool = typer.Option(False, "--json", help="print only one JSON object on stdout"),
    ) -> None:
        """Check the theorem preconditions of MISSION (exit 0 all hold, 1 one fails, 2 bad mission)."""
        m, report, draw = check_report(mission)
        d = report_dict(m, report, draw)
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
            n_fail = sum(1 for c in d["conditions"] if c.get("required", True) and not c["holds"])
            console.print("[bold green]all conditions hold[/]" if d["all_hold"]
                          else f"[bold red]{n_fail} condition(s) fail[/]")
        raise typer.Exit(0 if d["all_hold"] else 1)
