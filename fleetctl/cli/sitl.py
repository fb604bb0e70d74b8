"""``fleetctl sitl ...``: run the bundled PX4 stand-in. Passes every argument to
``python -m sitl_mock`` as a subprocess (fleetctl never imports sitl_mock)."""

from __future__ import annotations

import signal
import subprocess
import sys

import typer

from fleetctl.cli.common import fail


def sitl_command(args: list[str]) -> int:
    """Run ``python -m sitl_mock ARGS``; Ctrl-C is forwarded; returns its exit code."""
    try:
        proc = subprocess.Popen([sys.executable, "-m", "sitl_mock", *args])
    except OSError as e:
        raise fail(f"cannot start the mock: {e.strerror}", 1)
    while True:
        try:
            return proc.wait()
        except KeyboardInterrupt:
            proc.send_signal(signal.SIGINT)


def register(app: typer.Typer) -> None:
    @app.command("sitl", context_settings={"allow_extra_args": True, "ignore_unknown_options": True,
                                           "help_option_names": []})
    def sitl(ctx: typer.Context) -> None:
        """Run the bundled PX4 SITL mock (arguments go to `python -m sitl_mock`, try `fleetctl sitl --help`)."""
        raise typer.Exit(sitl_command(list(ctx.args)))
