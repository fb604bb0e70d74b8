"""``fleetctl run MISSION``: fly a mission over MAVLink (or on the bundled mock). See docs/run.md."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from fleetctl.cli.common import check_flight_options, console, err_console, handle_errors
from fleetctl.errors import UsageError


def _origin(text: str | None):
    if text is None:
        return None
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != 3 or not (-90 < vals[0] < 90 and -180 <= vals[1] <= 180):
        raise UsageError(f"--origin {text}: expected LAT,LON,ALT (degrees, degrees, metres AMSL)")
    return vals


def run_command(mission_path: Path, connect: list[str], out: Path | None, speed: float, clock: str,
                force: bool, duration: float | None, wait: float, signing_key: Path | None,
                origin: str | None, live: str, formup: str, mock_args: list[str], mirror: list[str] = (),
                mirror_commands: bool = False, foxglove: str | None = None, figures: bool = True,
                mock_networks: int = 1, decentralized: bool = False, network: dict | None = None) -> int:
    """Library entry of the command; returns the exit code (0 success, 3 aborted, 130 interrupted)."""
    from fleetctl.errors import LinkError
    from fleetctl.link.mirror import parse_mirror
    from fleetctl.mission import load_mission
    from fleetctl.runtime.flight import RunOptions, run_mission
    from fleetctl.runtime.foxglove_live import parse_address

    for u in mirror:
        try:
            parse_mirror(u)
        except LinkError as e:
            raise UsageError(str(e)) from None
    if mirror_commands and not mirror:
        raise UsageError("--mirror-commands: give a ground station with --mirror URL")
    fox = None if foxglove is None else parse_address(foxglove)
    from fleetctl.link.transport import parse_networks

    parse_networks(connect)  # bad --connect values fail here (LinkError, exit 1), before anything starts
    if mock_networks < 1:
        raise UsageError(f"--mock-networks must be >= 1, got {mock_networks}")
    if mock_networks > 1 and connect:
        raise UsageError("--mock-networks is for the bundled mock: name the networks of --connect instead (NET=URL)")

    if not speed > 0:
        raise UsageError(f"--speed must be > 0, got {speed:g}")
    if clock not in ("auto", "wall", "vehicle"):
        raise UsageError(f"--clock must be auto, wall or vehicle, got {clock}")
    check_flight_options(live, formup, duration)
    if signing_key is not None and not signing_key.is_file():
        raise UsageError(f"--signing-key {signing_key}: no such file")
    mission = load_mission(mission_path)
    opts = RunOptions(connect=list(connect), out=str(out) if out else None, speed=speed, clock=clock,
                      force=force, duration=duration, wait_s=wait,
                      signing_key=str(signing_key) if signing_key else None, origin=_origin(origin),
                      live=live, formup=formup, mock_args=list(mock_args), mirror=list(mirror),
                      mirror_commands=mirror_commands, foxglove=fox, figures=figures,
                      mock_networks=mock_networks)
    if decentralized:
        from fleetctl.agent.launch import run_decentralized

        if mirror or foxglove is not None:
            raise UsageError("--decentralized: --mirror and --foxglove are not available (the ground monitor only listens to the radio)")
        if mock_networks != 1:
            raise UsageError("--decentralized: --mock-networks is not available (the agents share one radio network)")
        res = run_decentralized(mission, opts, network=network or {}, mission_path=str(mission_path))
    else:
        if network and any(v is not None for v in network.values()):
            raise UsageError("--radio-* options need --decentralized")
        res = run_mission(mission, opts)
    s = res.summary
    ended = " (goal reached)" if s.get("ended_by") == "goal" else ""
    line = (f"{res.exit}{ended}: {s.get('steps', 0)} ticks, min separation "
            f"{_fmt(s.get('min_pair_distance'))} m, edges lost {s.get('edges_lost')}, "
            f"p99 tick {_fmt((s.get('loop') or {}).get('tick_latency_ms_p99'))} ms; logs in {res.out_dir}")
    fig = s.get("figures") or {}
    if fig.get("files"):
        line += f"; figures in {fig['wall_s']:.1f} s"
    elif fig.get("error"):
        line += f"; figures failed ({fig['error']})"
    for m in s.get("mirror") or []:
        line += (f"; mirror {m['url']}: {m['tx_packets']} packets out, "
                 + (f"{m['dropped_total']} command(s) dropped" if m["commands"] == "dropped" else "commands forwarded"))
    if res.exit == "success":
        console.print(line, markup=False, highlight=False)
    else:
        err_console.print(line + (f" ({res.message})" if res.message else ""), markup=False, highlight=False)
    return res.exit_code


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3g}"


def register(app: typer.Typer) -> None:
    @app.command("run")
    @handle_errors
    def run(
        mission: Path = typer.Argument(..., help="Mission YAML."),
        connect: list[str] = typer.Option([], "--connect", "-c", help="Link to vehicles (repeatable): udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT, serial://DEV:BAUD, px4-sitl:N[@BASE]; NET=URL (or NET+OFFSET=URL) puts it in MAVLink network NET (own system ids, fleet-wide numbers offset+sysid). Default: start the bundled mock with the mission's fleet."),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output directory (flight.tlog, record.jsonl, summary.json). Default runs/<timestamp>."),
        speed: float = typer.Option(1.0, "--speed", help="Simulation speed of the bundled mock (sim s per wall s)."),
        clock: str = typer.Option("auto", "--clock", help="Loop clock: auto (vehicle time on the mock), wall, vehicle."),
        force: bool = typer.Option(False, "--force", help="Fly even if the theorem conditions fail."),
        duration: Optional[float] = typer.Option(None, "--duration", help="Override the mission duration [s]."),
        wait: float = typer.Option(20.0, "--wait", help="Seconds to wait for all vehicles."),
        signing_key: Optional[Path] = typer.Option(None, "--signing-key", help="MAVLink 2 signing key file (64 hex chars or 32 bytes)."),
        origin: Optional[str] = typer.Option(None, "--origin", help="LAT,LON,ALT of the mission frame origin (default: the mock's home, or vehicle 1's origin)."),
        live: str = typer.Option("auto", "--live", help="Live view: auto, rich, plain, off."),
        formup: str = typer.Option("auto", "--formup", help="auto: fly to the mission's initial positions first; skip: start where the vehicles are."),
        mock_arg: list[str] = typer.Option([], "--mock-arg", help="Extra argument for the bundled mock (repeatable), e.g. --mock-arg=--loss --mock-arg=0.2."),
        mirror: list[str] = typer.Option([], "--mirror", help="Mirror every vehicle's MAVLink to a ground station (repeatable), e.g. udpout://127.0.0.1:14550 for QGroundControl; add ?links=I,J-K to mirror only those --connect links (one network). Read-only: commands from it are dropped and counted."),
        mirror_commands: bool = typer.Option(False, "--mirror-commands", help="Let the mirrored ground stations command the vehicles (see README: the station then competes with the outer loop)."),
        foxglove: Optional[str] = typer.Option(None, "--foxglove", metavar="[HOST:]PORT", help="Serve the flight live to Foxglove over WebSocket (default 127.0.0.1:8765 when given without a value)."),
        no_figures: bool = typer.Option(False, "--no-figures", help="Do not draw the flight's figures into --out at the end."),
        mock_networks: int = typer.Option(1, "--mock-networks", help="Serve the bundled mock's fleet as this many MAVLink networks (one mock process each, system ids 1..n on each)."),
        decentralized: bool = typer.Option(False, "--decentralized", help="One `fleetctl agent` process per vehicle (the law on each vehicle, neighbours over the swarm radio) and a listen-only ground monitor."),
        radio_range: Optional[float] = typer.Option(None, "--radio-range", help="--decentralized: communication range [m] (overrides network.range)."),
        radio_latency: Optional[float] = typer.Option(None, "--radio-latency-ms", help="--decentralized: one-way radio delay [ms] (network.latency_ms)."),
        radio_jitter: Optional[float] = typer.Option(None, "--radio-jitter-ms", help="--decentralized: delay spread ± [ms] (network.jitter_ms)."),
        radio_loss: Optional[float] = typer.Option(None, "--radio-loss", help="--decentralized: loss per message and receiver (network.loss)."),
        radio_rate: Optional[float] = typer.Option(None, "--radio-rate-hz", help="--decentralized: broadcast rate [Hz] (network.rate_hz)."),
        neighbour_timeout: Optional[float] = typer.Option(None, "--neighbour-timeout", help="--decentralized: a neighbour not heard this long is gone [s] (network.neighbour_timeout_s)."),
    ) -> None:
        """Fly a mission over MAVLink: the distributed law as the outer loop, with safety, a live view and logs."""
        network = {"range": radio_range, "latency_ms": radio_latency, "jitter_ms": radio_jitter, "loss": radio_loss,
                   "rate_hz": radio_rate, "neighbour_timeout_s": neighbour_timeout}
        code = run_command(mission, connect, out, speed, clock, force, duration, wait, signing_key, origin,
                           live, formup, mock_arg, mirror, mirror_commands, foxglove, not no_figures,
                           mock_networks, decentralized=decentralized, network=network)
        raise typer.Exit(code)
