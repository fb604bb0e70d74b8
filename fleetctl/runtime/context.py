"""What every phase of ``fleetctl run`` shares: the flight context, the event log, signals.

- :class:`FlightContext` (frozen): mission, options, link, clock, writers, event log, signal
  flags, and, once preflight found them, the vehicles (``keys``, agent order) and their
  local-frame origins with the objects that read states and send setpoints for them. It grows
  by :meth:`~FlightContext.with_vehicles` and :meth:`~FlightContext.with_origins` (new
  objects); no phase rebinds its fields.
- :class:`FleetStatus`: the few facts the safety handlers need after an error at *any* point
  (an ARM was accepted, every vehicle is in OFFBOARD, which vehicles are still alive). The
  phase that causes each fact writes it; :mod:`~fleetctl.runtime.landing` and
  :func:`~fleetctl.runtime.flight.run_mission` read them. Everything else a phase produces is
  its return value.
- :class:`EventLog`: the flight's events (summary.json, record.jsonl, the live view's lines)
  stamped with mission time; :class:`Interrupt`: SIGINT/SIGTERM as counters.
- :func:`wait`: pump the link until a condition holds, on the run clock.

Decentralised ``fleetctl agent`` (one vehicle, neighbours from a radio): ``keys`` is then that
one vehicle and ``states`` a source that merges its telemetry with the neighbours' radio
states; the phases take both from here instead of reaching into a fleet-wide global.
Several MAVLink networks: vehicles are :class:`~fleetctl.link.base.VehicleKey` (link, sysid)
everywhere, so nothing here assumes one network.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fleetctl.errors import LinkError
from fleetctl.runtime.options import RunOptions
from fleetctl.runtime.states import LinkSetpoints, TelemetryStates

if TYPE_CHECKING:  # annotations only
    from fleetctl.link.frames import GeoPoint
    from fleetctl.link.mavlink import MavlinkFleetLink
    from fleetctl.logs.record import RecordWriter
    from fleetctl.mission.loader import Mission
    from fleetctl.runtime.clock import VehicleClock, WallClock
    from fleetctl.runtime.mockproc import MockProcess


class Interrupted(Exception):
    """SIGINT/SIGTERM seen: stop, land the fleet, exit 130."""


class Abort(Exception):
    """A phase cannot go on safely (e.g. form-up did not converge): land the fleet, exit 3."""


class Interrupt:
    """SIGINT/SIGTERM -> counters (first: stop and land; second: do not wait for landings).
    Installs handlers only in the main thread (tests call run_mission from threads).

    :meth:`restore` puts back exactly what :meth:`install` found (Python's KeyboardInterrupt
    handler, or SIG_IGN when the process was started with SIGINT ignored, e.g. as a background
    job of a non-interactive shell). Use it as a context manager (``with Interrupt() as i:``)
    around everything that may still be interrupted, cleanup and summary writing included:
    a restore left at the end of a ``finally`` is skipped when an earlier cleanup step raises,
    and the process is then left with this handler, which swallows every later Ctrl-C."""

    def __init__(self):
        self.count = 0
        self.signame = None
        self._old = {}

    def install(self) -> "Interrupt":
        if threading.current_thread() is not threading.main_thread():
            return self
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._on)
        return self

    def _on(self, signum, frame):
        self.count += 1
        self.signame = signal.Signals(signum).name

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}

    def __enter__(self) -> "Interrupt":
        return self.install()

    def __exit__(self, *exc) -> None:
        self.restore()


class EventLog:
    """The flight's events, each ``{"t", "what", "vehicle", "detail"}`` with ``t`` the mission
    time [s] (0 until the outer loop starts, see :attr:`t0`); written to the record as they
    happen and shown on the live view as ``[phase +wall s] what vehicle k: detail``.

    ``phase`` (preflight, takeoff, offboard, form-up, flying, landing) labels those lines; the
    phase that starts sets it. ``clock`` and ``rec`` are attached once the session is open.
    """

    def __init__(self, view):
        self.view = view
        self.events: list = []
        self.phase = "preflight"
        self.t0 = None          # run-clock time of mission t = 0 (set by the outer loop)
        self.clock = None
        self.rec = None
        self.wall0 = time.monotonic()

    def attach(self, clock, rec) -> None:
        self.clock, self.rec = clock, rec

    def mt(self) -> float:
        """Mission time [s] (0 at the start of the outer loop; 0 before it)."""
        return self.clock.now() - self.t0 if self.t0 is not None else 0.0

    def event(self, what: str, vehicle=None, detail=None, show=True) -> None:
        e = {"t": round(self.mt(), 4), "what": what, "vehicle": vehicle, "detail": detail}
        self.events.append(e)
        if self.rec is not None:
            self.rec.event(e["t"], what, vehicle, detail)
        if show:
            d = "" if detail is None else (": " + (detail if isinstance(detail, str) else json.dumps(detail, default=str)))
            who = f" vehicle {vehicle}" if vehicle is not None else ""
            self.view.log(f"[{self.phase} +{time.monotonic() - self.wall0:.1f}s] {what}{who}{d}")

    def say(self, line: str) -> None:
        """A line on the live view that is not an event (progress)."""
        self.view.log(line)


@dataclass
class FleetStatus:
    """What the fleet has been told so far, for making it safe after an error anywhere.

    Attributes:
        arm_sent: some vehicle accepted ARM (take-off writes it).
        in_offboard: every vehicle confirmed OFFBOARD (take-off writes it; the landing-spot
            move needs it).
        alive: (N,) bool, vehicles not lost (the outer loop owns the array); None before the
            loop: all alive.
    """

    arm_sent: bool = False
    in_offboard: bool = False
    alive: np.ndarray | None = None

    def alive_mask(self, n: int) -> np.ndarray:
        return np.ones(n, dtype=bool) if self.alive is None else self.alive


def agent_kinds(mission) -> np.ndarray:
    """(N,) bool: which agents are ground vehicles (``agents.kind == "rover"``)."""
    kinds = mission.model.agents.kind
    kinds = list(kinds) if isinstance(kinds, list) else [kinds] * mission.n_agents
    return np.array([k == "rover" for k in kinds], dtype=bool)


@dataclass(frozen=True, eq=False)
class FlightContext:
    """What every phase needs. Arrays are in agent order (agent i flies vehicle ``keys[i]``).

    Attributes:
        mission: the validated mission; opts: :class:`RunOptions`.
        link: the open MAVLink fleet link; clock: the run clock (``now()`` [s]).
        rec: the mission-record writer; log: :class:`EventLog`; interrupt: :class:`Interrupt`.
        mock: the bundled mock process we started, or None.
        is_rover: (N,) bool, ground vehicles.
        keys: the vehicles, () until preflight discovered them.
        origin_enu: (N, 3) [m] each vehicle's local-frame origin in the mission frame (ENU),
            None until preflight located them; ref: the mission frame's geodetic origin.
        states: where the fleet state comes from (telemetry today); sink: where setpoints go.
        foxglove: the live Foxglove server (:class:`~fleetctl.runtime.foxglove_live.FoxgloveLive`)
            or None.
    """

    mission: Mission
    opts: RunOptions
    link: MavlinkFleetLink
    clock: WallClock | VehicleClock
    rec: RecordWriter | None
    log: EventLog
    interrupt: Interrupt
    mock: MockProcess | None
    is_rover: np.ndarray
    keys: tuple = ()
    origin_enu: np.ndarray | None = None
    ref: GeoPoint | None = None
    states: TelemetryStates | None = None
    sink: LinkSetpoints | None = None
    foxglove: object = None

    # -- growing
    def with_vehicles(self, keys) -> "FlightContext":
        return dataclasses.replace(self, keys=tuple(keys))

    def with_origins(self, origin_enu: np.ndarray, ref, *, states=None, sink=None) -> "FlightContext":
        """The context with the vehicles' origins, and the state source and setpoint sink for
        them (default: the link's telemetry and setpoints; an agent passes its own source)."""
        return dataclasses.replace(self, origin_enu=origin_enu, ref=ref,
                                   states=states or TelemetryStates(self.link, self.keys, origin_enu, ref),
                                   sink=sink or LinkSetpoints(self.link, self.keys, origin_enu))

    # -- the mission's numbers
    @property
    def n(self) -> int:
        return self.mission.n_agents

    @property
    def dim(self) -> int:
        return int(self.mission.model.dim)

    @property
    def flight(self):
        """The mission's ``flight:`` section."""
        return self.mission.model.flight

    @property
    def rate_hz(self) -> float:
        return float(self.flight.rate_hz)

    @property
    def duration(self) -> float:
        """Mission duration [s] (``--duration`` wins)."""
        d = self.opts.duration
        return float(d if d is not None else self.mission.model.duration)

    # -- the vehicles
    @property
    def sysids(self) -> list:
        """What events, the live view and the Foxglove labels call each vehicle (agent order):
        its sysid on one network, ``"NET:sysid"`` on named networks (:meth:`MavlinkFleetLink.label`)."""
        label = getattr(self.link, "label", None)
        if label is None or not getattr(self.link, "named_networks", False):
            return [k.sysid for k in self.keys]
        return [label(k) for k in self.keys]

    def name(self, k) -> str:
        return self.link.describe(k)

    def tel(self, i: int):
        """Telemetry of agent i's vehicle."""
        return self.link.vehicles[self.keys[i]]

    def why(self, k, since: float | None = None) -> str:
        """``": <PX4's reason>"`` of vehicle k (:func:`reason_text`), or "" (for refusal
        messages); with ``since`` (run clock), only from what it said since then (a mode change
        cites what PX4 said at the change, not a take-off message of a minute ago)."""
        texts = self.link.vehicles[k].statustext
        if since is not None:
            texts = [x for x in texts if x[0] >= since]
        txt = reason_text(texts)
        return f": {txt}" if txt else ""

    def by_kind(self):
        """(multicopter keys, rover keys), agent order."""
        return ([k for k, r in zip(self.keys, self.is_rover) if not r],
                [k for k, r in zip(self.keys, self.is_rover) if r])


def reason_text(statustext) -> str:
    """The STATUSTEXT that most likely says why a vehicle refused, from its recent ones
    ``[(t, severity, text), ...]`` (oldest first): the newest that is not PX4's logger announcing
    its log file (``... .ulg``, which PX4 SITL sends at boot, when an early arm is refused);
    "" if there is none."""
    for _, _, txt in reversed(statustext):
        if txt.strip() and not txt.strip().endswith(".ulg"):
            return txt.strip()
    return ""


def check_mock(mock) -> None:
    """LinkError when the mock we started has exited."""
    if mock is not None and not mock.alive():
        last = next((l for l in reversed(mock.lines) if l.strip()), "")
        raise LinkError(f"the mock exited unexpectedly: {last}")


def wait(ctx: FlightContext, cond, timeout_clock: float, allow_interrupt: bool = True) -> bool:
    """Pump the link until ``cond()`` or ``timeout_clock`` seconds on the run clock (capped in
    wall time at 3x + 10 s). Returns ``cond()`` at the end; False at once on an interrupt
    when ``allow_interrupt``."""
    clock = ctx.clock
    start = clock.now()
    wall_end = time.monotonic() + clock.wall_timeout(timeout_clock) * 3 + 10
    while True:
        if cond():
            return True
        if allow_interrupt and ctx.interrupt.count:
            return False
        if clock.now() - start > timeout_clock or time.monotonic() > wall_end:
            return bool(cond())
        check_mock(ctx.mock)
        ctx.link.pump(0.02)
