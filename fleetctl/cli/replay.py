"""``fleetctl replay LOG [--out DIR] [--mission FILE] [--radius R] [--reevaluate] [--animate]
[--export FILE.mcap] [--stream URL --speed K]``

LOG is a ``.tlog``, a PX4 ``.ulg``, a ``record.jsonl`` or a run directory
(:func:`fleetctl.logs.replay.replay`). Writes ``DIR/summary.json`` and figures, prints a table.
With ``--stream`` the tlog's packets are re-sent with their original timing divided by K
(:func:`fleetctl.logs.stream.stream_tlog`) instead. ``--export FILE.mcap`` also writes the flight
for Foxglove (:mod:`fleetctl.logs.foxglove`).
Exit codes: 0 something usable was found; 2 nothing usable, or a bad argument.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from fleetctl.cli.common import console, err_console, handle_errors, fmt_value
from fleetctl.errors import UsageError


FLEET_ROWS = [
    ("min_pair_distance", "min pair distance [m]"), ("connected_throughout", "connected throughout"),
    ("connected_fraction", "connected fraction of ticks"), ("min_lambda2", "min λ2"),
    ("max_velocity_spread", "max velocity spread [m/s]"), ("final_velocity_spread", "final velocity spread [m/s]"),
    ("max_input_ratio", "max m_i‖a_cmd,i‖/û_i"),
]


def print_summary(s: dict) -> None:
    t = Table(title=f"replay of {s['source']['path']} ({s['source']['kind']})", header_style="bold")
    for c in ("sysid", "samples", "duration [s]", "path [m]", "max speed [m/s]", "modes"):
        t.add_column(c, justify="left" if c == "modes" else "right")
    for v in s["vehicles"]:
        t.add_row(str(v["sysid"]), str(v["samples"]), fmt_value(v["duration_s"]), fmt_value(v["path_length_m"]),
                  fmt_value(v["max_speed_m_s"]), ", ".join(v["modes"]))
    console.print(t)
    if s.get("n_vehicles", 0) >= 2:
        f = Table(title="fleet", header_style="bold")
        f.add_column("metric")
        f.add_column("value", justify="right")
        for k, label in FLEET_ROWS:
            f.add_row(label, fmt_value(s.get(k)))
        console.print(f)
    r = s.get("reevaluation")
    if r:
        rt = Table(title=f"re-evaluation of {r.get('law')} ({r.get('source')}, {r.get('ticks_compared')} ticks)",
                   header_style="bold")
        for c in ("sysid", "ticks", "max ‖Δu‖ [N]", "rms ‖Δu‖ [N]", "max relative"):
            rt.add_column(c, justify="right")
        for v in r.get("vehicles", []):
            rt.add_row(str(v["sysid"]), str(v["ticks"]), fmt_value(v["max_diff_N"]), fmt_value(v["rms_diff_N"]),
                       fmt_value(v["max_diff_relative"]))
        console.print(rt)
        if r.get("error"):
            err_console.print(f"warning: re-evaluation: {r['error']}")


def parse_origin(text: Optional[str]):
    """``"lat,lon,alt"`` -> (lat, lon, alt) floats, or None; UsageError naming --origin."""
    if text is None:
        return None
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"--origin: expected LAT,LON,ALT (degrees, degrees, metres), got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise UsageError(f"--origin: latitude/longitude out of range in {text!r}")
    return lat, lon, alt


def run_replay(log: Path, out: Optional[Path], mission_path: Optional[Path], radius: Optional[float],
               tick: Optional[float], animate: bool, animate_format: str, reevaluate: bool, figures: bool,
               origin: Optional[str] = None, log_time: bool = False, export: Optional[Path] = None) -> dict:
    """The body of ``fleetctl replay`` (tests call it too): returns summary.json's dict."""
    from fleetctl.logs.replay import replay

    if radius is not None and not radius > 0:
        raise UsageError(f"--radius: must be > 0 m, got {radius:g}")
    if tick is not None and not tick > 0:
        raise UsageError(f"--tick: must be > 0 s, got {tick:g}")
    if animate_format not in ("gif", "mp4"):
        raise UsageError(f"--animate-format: gif or mp4, not {animate_format!r}")
    if export is not None and Path(export).suffix.lower() != ".mcap":
        raise UsageError(f"--export {export}: the file name must end in .mcap")
    mission = None
    if mission_path is not None:
        from fleetctl.mission import load_mission

        mission = load_mission(mission_path)
    if out is None:
        out = Path("runs") / f"replay_{Path(log).stem or Path(log).name}"
    from rich.progress import BarColumn, DownloadColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("[bold]replay[/] {task.description}"), BarColumn(), DownloadColumn(),
                  TimeRemainingColumn(), console=err_console, transient=True,
                  disable=not err_console.is_terminal) as bar:
        tasks: dict = {}

        def progress(phase: str, done: int, total: int) -> None:
            if phase not in tasks:
                tasks[phase] = bar.add_task(phase, total=total)
            bar.update(tasks[phase], completed=done)

        res = replay(log, out=out, mission=mission, radius=radius, tick_dt=tick, origin=parse_origin(origin),
                     time_base="log" if log_time else "auto",
                     animate=animate, animate_format=animate_format, reevaluate=reevaluate, figures=figures,
                     export=export, log=lambda s: err_console.print(f"warning: {s}"), progress=progress)
    s = res.summary
    line = s.get("skipped", {}).get("line", "")
    if line:
        err_console.print(f"{Path(log).name}: {line}")
    print_summary(s)
    if s.get("export"):
        e = s["export"]
        console.print(f"Foxglove MCAP: [bold]{e['path']}[/] ({e['positions']} positions, {e['frames']} fleet ticks; "
                      "layout: docs/foxglove/fleetctl.json)")
    console.print(f"outputs in [bold]{out}[/]")
    return s


def register(app: typer.Typer) -> None:
    @app.command("replay")
    @handle_errors
    def replay_cmd(
        log: Path = typer.Argument(..., help=".tlog, .ulg, record.jsonl or a run directory"),
        out: Optional[Path] = typer.Option(None, "--out", help="output directory (default: runs/replay_LOGNAME)"),
        mission: Optional[Path] = typer.Option(None, "--mission", help="mission YAML (radii, bounds, law for --reevaluate); default: the record's"),
        radius: Optional[float] = typer.Option(None, "--radius", help="sensing radius r in metres for connectivity (overrides the mission's)"),
        tick: Optional[float] = typer.Option(None, "--tick", help="fleet time-base step in seconds (default 1/mission rate, else 0.1)"),
        log_time: bool = typer.Option(False, "--log-time", help="keep the tlog's wall-clock times even when the vehicles' clocks ran faster (mock at --speed)"),
        origin: Optional[str] = typer.Option(None, "--origin", help="LAT,LON,ALT of the mission frame's origin, as given to `fleetctl run --origin` (tlog without record)"),
        reevaluate: bool = typer.Option(False, "--reevaluate", help="run the mission's law on the logged states; compare with what was sent"),
        animate: bool = typer.Option(False, "--animate", help="also write an animation of the fleet with its graph edges"),
        animate_format: str = typer.Option("gif", "--animate-format", help="gif (Pillow) or mp4 (needs imageio-ffmpeg)"),
        no_figures: bool = typer.Option(False, "--no-figures", help="skip the PNG figures"),
        export: Optional[Path] = typer.Option(None, "--export", help="also write the flight to FILE.mcap for Foxglove (positions, graph, inputs, metrics)"),
        stream: Optional[str] = typer.Option(None, "--stream", help="re-send the tlog's packets to this link, e.g. udpout://127.0.0.1:14550"),
        speed: float = typer.Option(1.0, "--speed", help="with --stream: time scale K (4 = four times faster)"),
    ) -> None:
        """Replay a flight log: summary.json, figures, fleet metrics, re-evaluation, re-streaming."""
        if stream is not None:
            from fleetctl.logs.replay import resolve_inputs
            from fleetctl.logs.stream import stream_tlog

            inp = resolve_inputs(log)
            if inp.tlog is None:
                raise UsageError(f"--stream: {log} is not a tlog (only MAVLink tlogs can be re-streamed)")
            err_console.print(f"streaming {inp.tlog} to {stream} at x{speed:g} (Ctrl-C to stop)")
            st = stream_tlog(inp.tlog, stream, speed)
            console.print(f"sent {st.packets} packets ({st.bytes} bytes), {st.log_span_s:.1f} s of log in "
                          f"{st.wall_s:.1f} s; max lateness {st.max_late_s * 1000:.1f} ms; {st.skipped_line}")
            return
        run_replay(log, out, mission, radius, tick, animate, animate_format, reevaluate, not no_figures, origin,
                   log_time, export)
