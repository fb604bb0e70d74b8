"""Options, result and exit codes of ``fleetctl run`` (re-exported by :mod:`fleetctl.runtime.flight`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

EXIT_CODES = {"success": 0, "aborted": 3, "interrupted": 130}


@dataclass
class RunOptions:
    """Options of :func:`~fleetctl.runtime.flight.run_mission` (CLI flags of ``fleetctl run``).

    Attributes:
        connect: link URLs; empty = start the bundled mock with the mission's fleet.
        out: output directory (flight.tlog, record.jsonl, summary.json) or None (a temp dir).
        speed: simulation speed of the mock we start (or of an external mock, with --clock vehicle).
        clock: ``"auto"`` (vehicle clock when we start the mock or speed != 1, else wall),
            ``"wall"`` or ``"vehicle"``.
        force: fly even if the theorem checks fail.
        duration: override of the mission duration [s].
        wait_s: how long to wait for the vehicles [s, wall].
        signing_key: key file path or None.
        origin: (lat, lon, alt) of the mission frame's origin; default: the mock's home when we
            start it, else vehicle 1's local origin.
        live: ``auto | rich | plain | off``.
        formup: ``auto`` (when the mission gives positions) or ``skip``.
        mock_params: PX4 parameters for the mock we start (e.g. {"COM_OF_LOSS_T": 1.0}).
        mock_args: extra ``python -m sitl_mock`` arguments (e.g. ["--loss", "0.2"]).
        streams: ``tuned`` (SET_MESSAGE_INTERVAL: what the loop needs up, the rest down),
            ``px4`` (leave PX4's ~350 msg/s onboard rates) or ``naive`` (PX4's rates and
            pymavlink decoding/packing every message, like a plain pymavlink ground station;
            the benchmark's baseline).
        takeoff_timeout_s, land_timeout_s: how long take-off / landing may take [s, run clock].
        mirror: ground-station URLs that get every vehicle's MAVLink traffic
            (:mod:`fleetctl.link.mirror`); mirror_commands: forward the stations' commands
            to the vehicles (default: dropped and counted).
        foxglove: (host, port) of the live Foxglove server, or None (port 0 = any free port).
        figures: write the flight's figures into ``out`` at the end (:mod:`fleetctl.runtime.figures`).
        mock_networks: the bundled mock serves the fleet as this many MAVLink networks (one
            process each, near-equal sizes, system ids 1..n on each; networks ``net1``, ...).
    """

    connect: list = field(default_factory=list)
    out: str | None = None
    speed: float = 1.0
    clock: str = "auto"
    force: bool = False
    duration: float | None = None
    wait_s: float = 20.0
    signing_key: str | None = None
    origin: tuple | None = None
    live: str = "auto"
    formup: str = "auto"
    mock_params: dict = field(default_factory=dict)
    mock_args: list = field(default_factory=list)
    streams: str = "tuned"
    takeoff_timeout_s: float = 60.0
    land_timeout_s: float = 60.0
    mirror: list = field(default_factory=list)
    mirror_commands: bool = False
    foxglove: tuple | None = None
    figures: bool = True
    mock_networks: int = 1


@dataclass
class RunResult:
    """What :func:`~fleetctl.runtime.flight.run_mission` returns: ``exit`` (a key of
    :data:`EXIT_CODES`), its code, the summary (summary.json's content), the output directory
    and the one-line message (empty on success)."""

    exit: str
    exit_code: int
    summary: dict
    out_dir: Path
    message: str = ""
