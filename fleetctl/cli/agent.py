"""``fleetctl agent MISSION --vehicle K --connect URL --swarm URL``: fly one vehicle of a
decentralised fleet (see :mod:`fleetctl.agent.flight`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from fleetctl.cli.common import check_flight_options, console, err_console, handle_errors
from fleetctl.errors import UsageError


def parse_start(text: str) -> float | None:
    """``--start-at``: seconds since the epoch, ``+S`` (S seconds from now), or ``radio`` (None:
    wait for the start broadcast)."""
    if text == "radio":
        return None
    try:
        if text.startswith("+"):
            return time.time() + float(text[1:])
        return float(text)
    except ValueError:
        raise UsageError(f"--start-at {text}: expected seconds since the epoch, +SECONDS or radio") from None


def agent_command(mission_path: Path, vehicle: int, connect: str, swarm: str, start_at: str, out: Path | None,
                  origin: str | None, force: bool, duration: float | None, wait: float,
                  swarm_timeout: float | None, on_swarm_lost: str, swarm_hold: float, live: str, formup: str,
                  signing_key: Path | None = None) -> int:
    from fleetctl.agent.flight import AgentOptions, run_agent
    from fleetctl.agent.swarm import parse_swarm_url
    from fleetctl.cli.run import _origin
    from fleetctl.link.transport import parse_link
    from fleetctl.errors import LinkError
    from fleetctl.mission import load_mission

    parse_swarm_url(swarm)
    try:
        parse_link(connect)
    except LinkError as e:
        raise UsageError(f"--connect {connect}: {e}") from None
    if on_swarm_lost not in ("hold-land", "land"):
        raise UsageError(f"--on-swarm-lost must be hold-land or land, got {on_swarm_lost}")
    check_flight_options(live, formup, duration)
    if swarm_timeout is not None and not swarm_timeout > 0:
        raise UsageError(f"--swarm-timeout must be > 0, got {swarm_timeout:g}")
    if not swarm_hold >= 0:
        raise UsageError(f"--swarm-hold must be >= 0, got {swarm_hold:g}")
    if signing_key is not None and not signing_key.is_file():
        raise UsageError(f"--signing-key {signing_key}: no such file")
    t0 = parse_start(start_at)
    mission = load_mission(mission_path)
    opts = AgentOptions(vehicle=vehicle, connect=connect, swarm=swarm, start_at=t0,
                        out=str(out) if out else None, origin=_origin(origin), force=force, duration=duration,
                        wait_s=wait, swarm_timeout_s=swarm_timeout, on_swarm_lost=on_swarm_lost,
                        swarm_hold_s=swarm_hold, live=live, formup=formup,
                        signing_key=str(signing_key) if signing_key else None)
    res = run_agent(mission, opts)
    s = res.summary
    d = s.get("min_neighbour_distance")
    line = (f"agent {vehicle} {res.exit}" + (f" ({s['ended_by']})" if s.get("ended_by") else "")
            + f": {s.get('ticks', 0)} ticks, neighbours {s.get('neighbours_final')}, min neighbour distance "
            + ("-" if d is None else f"{d:.3g}") + f" m; logs in {res.out_dir}")
    if res.exit == "success":
        console.print(line, markup=False, highlight=False)
    else:
        err_console.print(line + (f" ({res.message})" if res.message else ""), markup=False, highlight=False)
    return res.exit_code


def register(app: typer.Typer) -> None:
    @app.command("agent")
    @handle_errors
    def agent(
        mission: Path = typer.Argument(..., help="Mission YAML (the same file for every agent)."),
        vehicle: int = typer.Option(..., "--vehicle", "-k", help="The mission agent this process flies (1-based)."),
        connect: str = typer.Option(..., "--connect", "-c", help="Link to this agent's autopilot: udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT, serial://DEV:BAUD."),
        swarm: str = typer.Option(..., "--swarm", help="This vehicle's swarm radio, udp://HOST:PORT (neighbour states in and out)."),
        start_at: str = typer.Option(..., "--start-at", help="The agreed mission start (t = 0): seconds since the epoch, +S from now, or radio (wait for the start broadcast). Every agent gets the same time."),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output directory (flight.tlog, record.jsonl, agent.json)."),
        origin: Optional[str] = typer.Option(None, "--origin", help="LAT,LON,ALT of the mission frame's origin (the same for every agent)."),
        force: bool = typer.Option(False, "--force", help="Fly even if the theorem conditions fail."),
        duration: Optional[float] = typer.Option(None, "--duration", help="Override the mission duration [s]."),
        wait: float = typer.Option(20.0, "--wait", help="Seconds to wait for the vehicle."),
        swarm_timeout: Optional[float] = typer.Option(None, "--swarm-timeout", help="The radio is lost when silent this long [s] (default max(2, 3 neighbour timeouts))."),
        on_swarm_lost: str = typer.Option("hold-land", "--on-swarm-lost", help="hold-land (hold --swarm-hold s, then land) or land."),
        swarm_hold: float = typer.Option(3.0, "--swarm-hold", help="Seconds hold-land holds before landing."),
        live: str = typer.Option("plain", "--live", help="Live view: auto, rich, plain, off."),
        formup: str = typer.Option("auto", "--formup", help="auto: fly to the mission's position first; skip."),
        signing_key: Optional[Path] = typer.Option(None, "--signing-key", help="MAVLink 2 signing key file for the autopilot link."),
    ) -> None:
        """Fly one vehicle of a decentralised fleet: its row of the law, neighbours heard over the swarm radio."""
        code = agent_command(mission, vehicle, connect, swarm, start_at, out, origin, force, duration, wait,
                             swarm_timeout, on_swarm_lost, swarm_hold, live, formup, signing_key)
        raise typer.Exit(code)
