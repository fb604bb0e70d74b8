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
COMMANDS = ["sim", "check", "run", "agent", "sitl", "replay", "sweep"]

for _name in COMMANDS:
    try:
        _mod = importlib.import_module(f"fleetctl.cli.{_name}")
    except ModuleNotFoundError as _e:  # command not built yet
        if _e.name == f"fleetctl.cli.{_name}":
            continue
        raise
    _mod.register(app)


def main() -> None:
    """Console-script entry point.

    Command-line usage errors (bad option value, missing argument, unknown option) are printed on
    ONE line, ``error: <what>`` plus where to get help, with click's exit code (2), like every
    other user error of fleetctl; help screens and command exit codes are unchanged.
    """
    import sys

    # typer vendors its own click, so the usage errors are recognised by their interface
    # (ClickException: exit_code + format_message), not by an import of a private module
    try:
        rv = app(args=optional_values(sys.argv[1:]), standalone_mode=False)
    except Exception as e:
        name = type(e).__name__
        if name == "NoArgsIsHelpError":
            e.show()
            sys.exit(e.exit_code)
        if name == "Abort":
            sys.exit(130)
        if not (hasattr(e, "format_message") and isinstance(getattr(e, "exit_code", None), int)):
            raise
        from fleetctl.cli.common import err_console

        ctx = getattr(e, "ctx", None)
        where = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        msg = " ".join(e.format_message().split())
        err_console.print(f"[bold red]error:[/] {msg}{where}", markup=True, highlight=False)
        sys.exit(e.exit_code)
    sys.exit(rv if isinstance(rv, int) else 0)


#: options whose value may be left out, and the value they then take (click in typer has no
#: optional option values)
OPTIONAL_VALUES = {"--foxglove": "8765"}


def optional_values(args: list[str]) -> list[str]:
    """``--foxglove`` not followed by a port (end of line, or an argument that is not a
    [HOST:]PORT) becomes ``--foxglove=8765``."""
    out = []
    for k, a in enumerate(args):
        if a in OPTIONAL_VALUES:
            nxt = args[k + 1] if k + 1 < len(args) else None
            if nxt is None or nxt.startswith("-") or not nxt.rpartition(":")[2].isdigit():
                out.append(f"{a}={OPTIONAL_VALUES[a]}")
                continue
        out.append(a)
    return out


if __name__ == "__main__":  # pragma: no cover
    main()
