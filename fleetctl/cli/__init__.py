"""The ``fleetctl`` command line (typer). Each command lives in its own module with a
``register(app)`` function; commands parse arguments, build objects and call library functions
that the tests call too."""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="fleetctl",
    help="Distributed consensus and flocking for fleets of PX4 vehicles.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)



@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", is_eager=True),
) -> None:
    """Distributed consensus and flocking for fleets of PX4 vehicles (keeps subcommands even if
    only one is installed)."""
    if version:
        from fleetctl import __version__

        typer.echo(f"fleetctl {__version__}")
        raise typer.Exit(0)


# command modules, in the order they appear in --help
COMMANDS = ["sim", "check", "run", "sitl", "replay", "sweep"]

for _name in COMMANDS:
    try:
        _mod = importlib.import_module(f"fleetctl.cli.{_name}")
    except ModuleNotFoundError as _e:  # command not built yet
        if _e.name == f"fleetctl.cli.{_name}":
            continue
        raise
    _mod.register(app)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
