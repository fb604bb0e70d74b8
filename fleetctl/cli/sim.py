"""``fleetctl sim MISSION [--out DIR] [--duration S] [--seed K] [--no-plots] [--record-every K]
[--export FILE.mcap [--origin LAT,LON,ALT]] [--latency-ms L] [--loss P] [--comm-range R]``

Integrates the mission's closed loop on the ideal agent models (:func:`fleetctl.sim.simulate`),
shows a progress bar on stderr, writes ``DIR/summary.json``, ``DIR/trajectory.npz`` and the
figures atomically (:func:`fleetctl.sim.write_outputs`) and prints a summary table; ``--export``
also writes the run for Foxglove (:func:`fleetctl.logs.foxglove.export_sim`).
``--latency-ms``, ``--loss``, ``--comm-range`` override the mission's ``network`` section (adding
one if it has none): the communication model of :mod:`fleetctl.sim.network`.
Exit codes: 0 done; 2 bad mission, bad argument, or preconditions that never held on redraw.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from fleetctl.cli.common import console, err_console, handle_errors, fmt_value
from fleetctl.errors import UsageError


SUMMARY_ROWS = [
    ("steps", "steps"), ("wall_s", "wall time [s]"), ("n_draws", "initial draws"),
    ("min_pair_distance", "min pair distance [m]"), ("min_obstacle_clearance", "min obstacle clearance [m]"),
    ("edges_lost", "edges lost"), ("edges_added", "edges added"),
    ("connected_throughout", "connected throughout"),
    ("strongly_connected_throughout", "strongly connected throughout"),
    ("max_input_ratio", "max ‖u_i‖/û_i"), ("clamp_engaged_steps", "clamp engaged (steps)"),
    ("final_velocity_spread", "final velocity spread [m/s]"),
    ("final_position_spread", "final position spread [m]"),
    ("energy_increase_max", "max energy increase (fixed topology)"),
    ("leader_tracking_error_final", "leader tracking error [m]"),
    ("goal_reached_t", "goal reached at [s]"),
]
NETWORK_ROWS = [
    ("latency_ms", "network latency [ms]"), ("loss", "network loss"), ("range", "network range [m]"),
    ("messages_delivered", "messages delivered"), ("messages_lost", "messages lost"),
    ("mean_age_used_s", "mean age of neighbour states [s]"),
]


def summary_table(summary: dict, title: str) -> Table:
    """The summary as a rich table; labels are plain text (their units in brackets, "[m]",
    are not rich markup: escaped)."""
    table = Table(title=escape(title), show_header=True, header_style="bold")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for key, label in SUMMARY_ROWS:
        if key == "goal_reached_t":
            if summary.get("goal") is not None:
                table.add_row(escape(label), "not reached" if summary[key] is None else fmt_value(summary[key]))
            continue
        if key in summary:
            table.add_row(escape(label), fmt_value(summary[key]))
    net = summary.get("network")
    if isinstance(net, dict):
        for key, label in NETWORK_ROWS:
            if key in net:
                table.add_row(escape(label), "unlimited" if key == "range" and net[key] is None else fmt_value(net[key]))
    th = summary.get("theorem_conditions")
    if th is not None:
        table.add_row("theorem conditions hold", fmt_value(bool(th.get("all_hold"))))
    return table


def run_sim(mission_path: Path, out: Optional[Path], duration: Optional[float], seed: Optional[int],
            plots: bool, record_every: Optional[int], show_progress: bool = True, export: Optional[Path] = None,
            origin: Optional[str] = None, latency_ms: Optional[float] = None, loss: Optional[float] = None,
            comm_range: Optional[float] = None) -> dict:
    """The body of ``fleetctl sim`` (also used by tests): returns the summary dict."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from fleetctl.mission import load_mission
    from fleetctl.sim import simulate, write_outputs

    if duration is not None and not (duration > 0 and math.isfinite(duration)):
        raise UsageError(f"--duration: must be a positive number of seconds, got {duration:g}")
    if record_every is not None and record_every < 1:
        raise UsageError(f"--record-every: must be >= 1, got {record_every}")
    if export is not None and Path(export).suffix.lower() != ".mcap":
        raise UsageError(f"--export {export}: the file name must end in .mcap")
    if origin is not None and export is None:
        raise UsageError("--origin places the mission on the map of --export: give --export FILE.mcap too")
    from fleetctl.cli.replay import parse_origin

    geo = parse_origin(origin)
    mission = load_mission(mission_path)
    net = {k: val for k, val in (("network.latency_ms", latency_ms), ("network.loss", loss),
                                 ("network.range", comm_range)) if val is not None}
    if net:
        mission = mission.with_overrides(net)  # validated: a bad value is one line naming network.<field>
    out = Path(out) if out is not None else Path("runs") / Path(mission_path).stem
    from fleetctl.sim.output import _check_target

    _check_target(out)  # fail before spending time integrating
    if export is not None:
        from fleetctl.logs.foxglove import _fox

        _fox()  # a missing foxglove-sdk is one line before the integration, not after it
    with Progress(TextColumn("[bold]sim[/] {task.description}"), BarColumn(), TextColumn("{task.percentage:>5.1f}%"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=err_console,
                  disable=not show_progress, transient=True) as bar:
        task = bar.add_task(mission.model.name, total=None)

        def progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        # overflow on a diverging run ends in SimulationDiverged (one line), not in warnings
        with np.errstate(over="ignore", invalid="ignore"):
            result = simulate(mission, seed=seed, duration=duration, progress=progress, record_every=record_every)
    write_outputs(result, out, plots=plots)
    console.print(summary_table(result.summary, f"{mission.model.name} ({mission.model.law}, N = {result.summary['n_agents']})"))
    if export is not None:
        from fleetctl.link.frames import GeoPoint
        from fleetctl.logs.foxglove import export_sim

        e = export_sim(result, export, origin=None if geo is None else GeoPoint(*geo))
        console.print(f"Foxglove MCAP: [bold]{e['path']}[/] ({e['frames']} frames; layout: docs/foxglove/fleetctl.json)")
    console.print(f"outputs in [bold]{out}[/]")
    return result.summary


def register(app: typer.Typer) -> None:
    @app.command("sim")
    @handle_errors
    def sim(
        mission: Path = typer.Argument(..., help="mission YAML file"),
        out: Optional[Path] = typer.Option(None, "--out", help="output directory (default: runs/MISSION-FILE-STEM)"),
        duration: Optional[float] = typer.Option(None, "--duration", help="simulated time in seconds (default: the mission's)"),
        seed: Optional[int] = typer.Option(None, "--seed", help="seed of the initial-condition draw (default: the mission's)"),
        no_plots: bool = typer.Option(False, "--no-plots", help="skip the figures"),
        record_every: Optional[int] = typer.Option(None, "--record-every", help="keep every k-th step in trajectory.npz (default: automatic, bounded memory)"),
        export: Optional[Path] = typer.Option(None, "--export", help="also write the run to FILE.mcap for Foxglove (the channels of fleetctl run --foxglove)"),
        origin: Optional[str] = typer.Option(None, "--origin", help="with --export: LAT,LON,ALT of the mission frame on the map (default: PX4 SITL's home, 47.397742,8.545594,488)"),
        latency_ms: Optional[float] = typer.Option(None, "--latency-ms", help="network.latency_ms: neighbour states arrive this late [ms] (communication model)"),
        loss: Optional[float] = typer.Option(None, "--loss", help="network.loss: probability a neighbour-state message is lost, 0 <= P < 1"),
        comm_range: Optional[float] = typer.Option(None, "--comm-range", help="network.range: radio range [m] (default: unlimited)"),
    ) -> None:
        """Simulate MISSION on the ideal agent models; write summary.json, trajectory.npz and figures."""
        run_sim(mission, out, duration, seed, not no_plots, record_every, export=export, origin=origin,
                latency_ms=latency_ms, loss=loss, comm_range=comm_range)
