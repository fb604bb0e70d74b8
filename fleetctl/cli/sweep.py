"""``fleetctl sweep``: Monte Carlo and gain-sweep campaigns on Dask."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Optional

import typer
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn,
                           TimeElapsedColumn, TimeRemainingColumn)
from rich.table import Table
from rich.text import Text

from fleetctl.cli.common import console, err_console, handle_errors
from fleetctl.errors import CampaignError, UsageError


def _fmt_rate(rate: float) -> str:
    """3 significant digits below 100 trials/s, whole numbers above."""
    return f"{rate:.3g}" if rate < 100 else f"{rate:.0f}"


class _RateColumn(ProgressColumn):
    """Trials per second since this run started (resumed trials not counted)."""

    def __init__(self, start_done: list[int], t0: float):
        super().__init__()
        self._start = start_done
        self._t0 = t0

    def render(self, task) -> Text:
        dt = time.perf_counter() - self._t0
        rate = (task.completed - self._start[0]) / dt if dt > 0 else 0.0
        return Text(f"{_fmt_rate(rate):>7} trials/s", style="cyan")


def sweep_command(mission_path: Path | None, out: Path | None, trials: int, vary: list[str],
                  scheduler: str | None, workers: int | None, resume: Path | None, seed: int | None,
                  chunk: int | None, collision_distance: float | None, alignment_tol: float,
                  plots: bool, engine: str = "auto", scheduler_timeout: float = 10.0,
                  boundary: bool = False) -> int:
    """Library entry of the command; returns the exit code. ``boundary``: also report, per swept
    value, whether the theorem holds there (as ``check`` decides) and the certification
    boundary of each swept free parameter (:func:`fleetctl.certify.boundary.sweep_certification`),
    beside the empirical rates (table column "certified", report.json ``certification``)."""
    from fleetctl.campaign import CampaignSpec, ResultStore, Vary, new_manifest, run_campaign
    from fleetctl.campaign.report import GUARANTEES, write_report
    from fleetctl.mission import load_mission, mission_from_dict

    if resume is not None:
        store = ResultStore(resume)
        if not store.exists():
            raise UsageError(f"--resume {resume}: no campaign.json there")
        manifest = store.read_manifest()
        mission = mission_from_dict(manifest["mission"], source=manifest["mission_path"])
        out = resume
    else:
        if mission_path is None:
            raise UsageError("give a MISSION file (or --resume DIR)")
        if out is None:
            raise UsageError("--out DIR is required for a new campaign")
        if ResultStore(out).exists():
            raise UsageError(f"--out {out}: a campaign is already there (use --resume {out})")
        mission = load_mission(mission_path)
        spec = CampaignSpec(str(mission_path), trials, [Vary.parse(v) for v in vary], seed,
                            collision_distance, alignment_tol, engine)
        manifest = new_manifest(spec, mission)
    start = [0]
    t0 = time.perf_counter()
    progress = Progress(TextColumn("[bold]sweep[/]"), BarColumn(), MofNCompleteColumn(),
                        _RateColumn(start, t0), TimeElapsedColumn(), TextColumn("ETA"),
                        TimeRemainingColumn(), console=err_console, transient=False)
    task = progress.add_task("trials", total=manifest["trials"])
    first = [True]

    def on_progress(done: int, total: int) -> None:
        if first[0]:
            start[0] = done
            first[0] = False
        progress.update(task, completed=done, total=total)

    with progress:
        outcome = run_campaign(out, mission, manifest, scheduler=scheduler, workers=workers,
                               chunk=chunk, on_progress=on_progress, scheduler_timeout=scheduler_timeout)
    table = ResultStore(out).read()
    if table is None:
        raise CampaignError("no trial finished")
    report = write_report(Path(out), table, manifest, plots=plots)
    cert = None
    if boundary:
        from fleetctl.certify.boundary import sweep_certification

        cert = sweep_certification(mission, [(v["path"], v["values"]) for v in manifest["varies"]])
        report["certification"] = cert
        tmp = Path(out) / "report.json.tmp"
        tmp.write_text(json.dumps(report, indent=2))
        os.replace(tmp, Path(out) / "report.json")
    t = Table(title=f"campaign {out}: {report['trials']} trials "
                    f"({_fmt_rate(outcome.trials_per_s)} trials/s this run)")
    t.add_column("parameter")
    t.add_column("value")
    t.add_column("trials", justify="right")
    gs = report.get("guarantees", GUARANTEES)
    for g in gs:
        t.add_column(g.replace("_", " "), justify="right")
    t.add_column("min sep median", justify="right")
    if cert is not None:
        t.add_column("certified", justify="center")
        held = {(c["path"], json.dumps(c["value"])): c["certified"] for c in cert["by_value"]}

    def pct(x):
        return "-" if x is None else f"{100 * x:.1f}%"

    t.add_row("(all)", "", str(report["trials"] - report["errors"]),
              *[pct(report["overall"][g]) for g in gs],
              f"{report['min_pair_distance'].get('median', float('nan')):.3f}", *([""] if cert else []))
    for r in report["by_param"]:
        mm = r["min_pair_distance_median"]
        extra = []
        if cert is not None:
            h = held.get((r["path"], json.dumps(r["value"])))
            extra = ["-" if h is None else ("yes" if h else "no")]
        t.add_row(r["path"], str(r["value"]), str(r["trials"]), *[pct(r[g]) for g in gs],
                  "-" if mm is None else f"{mm:.3f}", *extra)
    console.print(t)
    for b in (cert or {}).get("boundaries", []):
        if b["boundary"] is not None:
            where = f"holds for {b['param']} {b['direction']} {b['boundary']:.6g}"
        else:
            where = "holds over the whole swept range" if b["holds_now"] else "holds nowhere in the swept range"
        console.print(f"certified boundary of {b['param']}: {where} (mission: {b['current']:g}, "
                      f"{'certified' if b['holds_now'] else 'not certified'})", markup=False)
    if report["worst"]:
        console.print("worst trials (rerun alone):")
        for w in report["worst"]:
            console.print(f"  trial {w['trial']}: min sep {w['min_pair_distance']}, "
                          f"{w['error'] or ''}  ->  {w['rerun']}", markup=False)
    console.print(f"results: {Path(out) / 'results.parquet' if outcome.complete else Path(out) / 'results'}"
                  f"  report: {Path(out) / 'report.json'}", markup=False)
    if not outcome.complete:
        missing = outcome.total - outcome.done_before - outcome.done_now
        err_console.print(f"[bold red]error:[/] {missing} trials did not finish "
                          f"({outcome.failed_chunks} task(s) failed); finished rows are saved; "
                          f"resume with: fleetctl sweep --resume {out}")
        return 1
    return 0


def register(app: typer.Typer) -> None:
    @app.command("sweep")
    @handle_errors
    def sweep(
        mission: Optional[Path] = typer.Argument(None, help="Mission YAML (omit with --resume)."),
        trials: int = typer.Option(100, "--trials", "-n", help="Total number of trials, spread evenly over the grid."),
        vary: list[str] = typer.Option([], "--vary", help="PATH=V1,V2,.. or PATH=LO:HI:N (repeatable)."),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Campaign directory."),
        scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 (default: a local cluster)."),
        workers: Optional[int] = typer.Option(None, "--workers", help="Local worker processes (default: one per core)."),
        resume: Optional[Path] = typer.Option(None, "--resume", help="Resume the campaign in this directory."),
        seed: Optional[int] = typer.Option(None, "--seed", help="Campaign seed (default: the mission's seed)."),
        chunk: Optional[int] = typer.Option(None, "--chunk", help="Trials per Dask task (default: automatic, about 0.5 CPU-seconds of measured work per task)."),
        collision_distance: Optional[float] = typer.Option(None, "--collision-distance", help="Pair distance counted as a collision [m] (default: mission flight.min_separation)."),
        alignment_tol: float = typer.Option(0.05, "--alignment-tol", help="Velocity spread counted as aligned [m/s]."),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="Write figures."),
        scheduler_timeout: float = typer.Option(10.0, "--scheduler-timeout", help="Seconds to wait for --scheduler."),
        engine: str = typer.Option("auto", "--engine", help="auto | compiled | reference: the compiled whole-run loop (law flocking, one radius, no obstacles) or fleetctl sim's integrator."),
        boundary: bool = typer.Option(False, "--boundary", help="Also report where each swept parameter crosses the theorem's certification boundary (as `fleetctl check` decides), beside the empirical rates."),
    ) -> None:
        """Run a Monte Carlo / gain-sweep campaign of `fleetctl sim` trials on Dask."""
        code = sweep_command(mission, out, trials, vary, scheduler, workers, resume, seed, chunk,
                             collision_distance, alignment_tol, plots, engine, scheduler_timeout, boundary)
        raise typer.Exit(code)
