"""Named exceptions of fleetctl.

Every user-facing error is a :class:`FleetctlError`; the CLI prints ``str(err)`` on one line and
exits with ``err.exit_code``. Nothing else should reach the user as a traceback.
"""

from __future__ import annotations


class FleetctlError(Exception):
    """Base class of all fleetctl errors. ``exit_code`` is what the CLI exits with."""

    exit_code = 1


class MissionError(FleetctlError, ValueError):
    """A mission file is malformed or meaningless.

    Formats as ``"<file>: <field.path>: <reason>"`` (field path omitted when not known).
    """

    exit_code = 2

    def __init__(self, reason: str, *, file: str | None = None, field: str | None = None):
        self.reason = reason
        self.file = file
        self.field = field
        super().__init__(self.__str__())

    def __str__(self) -> str:  # pragma: no cover - trivial
        parts = [p for p in (self.file, self.field) if p]
        parts.append(self.reason)
        return ": ".join(parts)

    def located(self, file: str) -> "MissionError":
        """Return a copy of this error that names ``file``."""
        return MissionError(self.reason, file=file, field=self.field)


class PreconditionError(FleetctlError):
    """Random initial conditions never met the theorem preconditions within the allowed draws."""

    exit_code = 2


class UsageError(FleetctlError):
    """A command-line argument is wrong (bad ``--vary`` expression, unknown path, ...)."""

    exit_code = 2


class LinkError(FleetctlError):
    """A MAVLink connection could not be opened or a vehicle did not answer."""

    exit_code = 1


class LinkLost(LinkError):
    """A vehicle's telemetry stopped for longer than the watchdog allows."""


class CommandRejected(LinkError):
    """A vehicle answered a command with a non-accepted COMMAND_ACK (or never answered)."""


class SafetyAbort(FleetctlError):
    """The mission was aborted by a safety policy (monitor breach, lost vehicle, geofence)."""

    exit_code = 3


class ReplayError(FleetctlError):
    """A log held nothing usable."""

    exit_code = 2


class CampaignError(FleetctlError):
    """A campaign could not finish (scheduler unreachable, all workers lost, ...)."""

    exit_code = 1
