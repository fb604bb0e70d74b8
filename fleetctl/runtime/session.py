"""Opening and closing what a flight uses: output directory, bundled mock, clock, writers, link.

:meth:`Session.open` opens them in order and returns the first
:class:`~fleetctl.runtime.context.FlightContext`; it may fail half way, so the session keeps
what it opened and :meth:`Session.close` closes exactly that (record end line, link, tlog,
mock), whatever happened. Constructors open nothing.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fleetctl.errors import MissionError
from fleetctl.link import frames
from fleetctl.link.frames import GeoPoint
from fleetctl.link.mavlink import MavlinkFleetLink, load_signing_key
from fleetctl.link.mirror import Mirror, parse_mirror
from fleetctl.runtime.clock import VehicleClock, WallClock
from fleetctl.runtime.context import FlightContext


def spawn_positions(mission) -> np.ndarray:
    """(N, 3) [m; mission ENU] where the bundled mock spawns the fleet: the mission's initial
    positions (the sampler's first draw with the mission's seed), on the ground."""
    from fleetctl.mission.sampling import initial_state

    st, _ = initial_state(mission, np.random.default_rng(mission.model.seed))
    p3 = frames.lift(st.p, int(mission.model.dim), 0.0)
    p3[:, 2] = 0.0
    return p3


def tlog_name(network: str) -> str:
    """File name of a network's tlog in the run directory: ``flight.tlog`` for the unnamed
    network of a single-network fleet, ``flight.NET.tlog`` for network NET."""
    return f"flight.{network}.tlog" if network else "flight.tlog"


def uses_vehicle_clock(clock: str, mock_started: bool, speed: float) -> bool:
    """``--clock``: vehicle time when asked, or (auto) when we run the mock or speed != 1."""
    return clock == "vehicle" or (clock == "auto" and (mock_started or speed != 1.0))


class Session:
    """The resources of one flight; attributes are None until opened.

    Attributes: out (output directory), mock, clock, tlog, rec, link, ref (the mission frame's
    geodetic origin when known before preflight: ``--origin`` or the mock's home), foxglove
    (the live Foxglove server, ``--foxglove``).
    """

    def __init__(self):
        self.out: Path | None = None
        self.mock = None
        self.clock = None
        self.tlog = None
        self.tlogs: list = []
        self.rec = None
        self.link: MavlinkFleetLink | None = None
        self.ref = None
        self.foxglove = None

    @property
    def vehicle_clock(self) -> bool:
        return isinstance(self.clock, VehicleClock)

    def open(self, mission, opts, log, interrupt, is_rover: np.ndarray) -> FlightContext:
        """Output directory, the bundled mock (without ``--connect``), the run clock, tlog and
        record writers, the link with its ground-station mirrors (sockets open, nothing sent
        yet), the live Foxglove server."""
        n, dim = mission.n_agents, int(mission.model.dim)
        if is_rover.any() and dim == 3:
            raise MissionError("rovers drive in the plane: a mission with rovers needs dim 1 or 2",
                               file=str(mission.source), field="agents.kind")
        out = Path(opts.out) if opts.out else Path.cwd() / "runs" / time.strftime("%Y%m%d-%H%M%S")
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        from fleetctl.logs.record import RecordWriter
        from fleetctl.logs.tlog import TlogWriter

        key = load_signing_key(opts.signing_key) if opts.signing_key else None
        mirrors = [Mirror(parse_mirror(u), allow_commands=opts.mirror_commands) for u in opts.mirror]
        connect = list(opts.connect)
        ref = GeoPoint(*opts.origin) if opts.origin else None
        if not connect:
            from fleetctl.runtime.mockproc import DEFAULT_HOME, start_mock

            spawn = spawn_positions(mission)
            params = {"COM_OF_LOSS_T": 1.0}
            params.update(opts.mock_params)
            nr = int(is_rover.sum())
            log.say(f"starting the bundled mock: {n} vehicles at speed {opts.speed:g}"
                    + (f" ({n - nr} quadrotors, {nr} rovers)" if nr else ""))
            # the mock numbers its quadrotors first, then its rovers: spawn them in that order
            # (preflight gives each agent a vehicle of its kind, in system-id order)
            order = np.concatenate([np.nonzero(~is_rover)[0], np.nonzero(is_rover)[0]])
            # the mock's estimate errors: the mission's profile (or the mock's default), seeded
            # by the mission's seed so a run repeats; --mock-arg can still override both
            est = mission.model.flight.estimator
            mock_args = (["--estimator", est] if est else []) + ["--seed", str(int(mission.model.seed))]
            nets = int(getattr(opts, "mock_networks", 1) or 1)
            if nets <= 1:
                self.mock = start_mock(n - nr, spawn[order], speed=opts.speed, home=opts.origin or DEFAULT_HOME,
                                       params=params, extra_args=mock_args + list(opts.mock_args),
                                       signing_key_file=opts.signing_key,
                                       rovers=nr)
                connect = self.mock.urls
            else:
                from fleetctl.link.transport import MAX_SYSID, LinkSpec, NetworkSpec
                from fleetctl.runtime.mockproc import start_mock_networks

                seed = int(mission.model.seed)
                log.say(f"the mock serves {nets} MAVLink networks, one process each")
                self.mock = start_mock_networks(
                    n - nr, spawn[order], nets, rovers=nr, speed=opts.speed, home=opts.origin or DEFAULT_HOME,
                    params=params, signing_key_file=opts.signing_key,
                    args_for=lambda k: ((["--estimator", est] if est else []) + ["--seed", str(seed + k)]
                                        + list(opts.mock_args)))
                connect = [NetworkSpec(name, MAX_SYSID * k, tuple(
                    LinkSpec("udpin", "127.0.0.1", int(u.rsplit(":", 1)[1])) for u in p.urls))
                    for k, (name, p) in enumerate(zip(self.mock.names, self.mock.procs))]
            ref = GeoPoint(*self.mock.home)
        self.ref = ref
        self.clock = (VehicleClock(opts.speed) if uses_vehicle_clock(opts.clock, self.mock is not None, opts.speed)
                      else WallClock())
        # one tlog per MAVLink network (a tlog names vehicles by sysid alone): flight.tlog for
        # one unnamed network, flight.NET.tlog for each named one
        from fleetctl.link.transport import NetworkSpec, parse_networks

        networks = connect if connect and isinstance(connect[0], NetworkSpec) else parse_networks(connect)
        self.tlogs = [TlogWriter(out / tlog_name(net.name)) for net in networks]
        for t in self.tlogs:
            t.open()
        self.tlog = self.tlogs[0]
        self.rec = RecordWriter(out / "record.jsonl").open()
        log.attach(self.clock, self.rec)
        self.link = MavlinkFleetLink(networks, clock=self.clock, signing_key=key, tlog=self.tlogs,
                                     fast=opts.streams != "naive", mirrors=mirrors)
        rate = float(mission.model.flight.rate_hz)
        self.link.stream_period = 1.0 / (max(rate, 10.0) * max(self.clock.speed, 1.0))
        self.link.open()
        for m in mirrors:
            log.say(f"mirroring every vehicle's MAVLink to {m.spec.url} "
                    + ("(commands from it are FORWARDED)" if m.allow_commands else "(read-only: commands dropped)"))
        if opts.foxglove is not None:
            from fleetctl.runtime.foxglove_live import FoxgloveLive

            self.foxglove = FoxgloveLive(*opts.foxglove).start()
            log.say(f"Foxglove live at {self.foxglove.url} (open it in Foxglove: Open connection > Foxglove WebSocket; "
                    "layout docs/foxglove/fleetctl.json)")
        return FlightContext(mission=mission, opts=opts, link=self.link, clock=self.clock, rec=self.rec, log=log,
                             interrupt=interrupt, mock=self.mock, is_rover=is_rover, ref=ref, foxglove=self.foxglove)

    def close(self, t_end: float, exit: str) -> None:
        """Record end line (``t_end`` mission time, ``exit``), then the Foxglove server, link,
        tlog, mock."""
        if self.foxglove is not None:
            self.foxglove.stop()
        if self.rec is not None:
            self.rec.end(t_end, exit)
            self.rec.close()
        if self.link is not None:
            self.link.close()
        for t in self.tlogs:
            t.close()
        if self.mock is not None:
            self.mock.stop()
