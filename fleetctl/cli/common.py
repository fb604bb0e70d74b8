"""Shared CLI plumbing: the one place where errors become one line and an exit code."""

from __future__ import annotations

import functools

import typer
from rich.console import Console

from fleetctl.errors import FleetctlError, UsageError

console = Console()
err_console = Console(stderr=True, highlight=False, soft_wrap=True)


def fmt_value(x) -> str:
    """A summary value for a table cell: — for null, yes/no for booleans, 4 significant digits."""
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def check_flight_options(live: str, formup: str, duration: float | None) -> None:
    """The options every flying command shares (``run``, ``agent``): one-line UsageError if bad."""
    if live not in ("auto", "rich", "plain", "off"):
        raise UsageError(f"--live must be auto, rich, plain or off, got {live}")
    if formup not in ("auto", "skip"):
        raise UsageError(f"--formup must be auto or skip, got {formup}")
    if duration is not None and not duration > 0:
        raise UsageError(f"--duration must be > 0, got {duration:g}")


def fail(message: str, code: int = 1) -> "typer.Exit":
    """Print ``error: message`` on one line to stderr and return the Exit to raise."""
    err_console.print(f"[bold red]error:[/] {message}", markup=True)
    return typer.Exit(code)


def handle_errors(fn):
    """Decorator for typer commands: FleetctlError -> one line on stderr + its exit code.

    Any other exception is a bug; it is reported on one line too (with its type) and exits 70,
    so users never see a traceback; set FLEETCTL_DEBUG=1 to get the traceback.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        import os

        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort, SystemExit):
            raise
        except FleetctlError as e:
            raise fail(str(e), e.exit_code) from None
        except KeyboardInterrupt:
            raise fail("interrupted", 130) from None
        except Exception as e:  # pragma: no cover - bugs only
            if os.environ.get("FLEETCTL_DEBUG"):
                raise
            raise fail(f"internal error ({type(e).__name__}): {e}", 70) from None

    return wrapper
