"""MockConfig and MockFleet: n PX4-like vehicles, one loop thread, real MAVLink over UDP.

```python
from sitl_mock import MockConfig, MockFleet
cfg = MockConfig(n_quads=3, spawn_enu=[(0, 0, 0), (2, 0, 0), (0, 2, 0)]).with_free_ports()
with MockFleet(cfg) as fleet:          # start() binds and runs the loop in a thread
    fleet.inject(vehicle=0, link="api", loss=0.2)
    fleet.truth(0)  # {'position_ned', 'velocity_ned', 'mode', 'armed', 'landed', ...}
```

Addressing (PX4 multi-vehicle SITL): vehicle i has system id ``1 + i`` (wrapping after
``sysid_wrap`` = 240 so ids never collide with ground stations 245-255; up to 254 for one
MAVLink network of that many vehicles with unique ids), component 1; the API link sends from
``local_base_port + i`` to ``127.0.0.1:api_port(i)`` (``api_base_port + i``, skipping
``gcs_port``), the GCS link from ``gcs_local_base_port + i`` to ``127.0.0.1:gcs_port``.

Loop (one thread for the whole fleet): read pending datagrams (non-blocking sockets, one
selector), handle them, run the autopilot and the physics banks at ``physics_hz`` on the
simulated clock, emit due telemetry every ``1/net_hz`` s of sim time (several MAVLink messages
per datagram, as PX4 does), flush. The loop sleeps to keep sim time = ``speed`` x wall time; if
the machine cannot keep up, sim time runs slower (``real_time_factor`` reports it) and every
timestamp stays on the sim clock.

Why this module is longer than the project's ~400-line guide: :class:`MockFleet` owns the one
loop thread and everything it steps in order (physics banks, autopilots, endpoints, fault
injection, the snapshot the telemetry encoders read); the physics, autopilot and endpoint code
are their own packages, what stays here is the shared state and its schedule.
"""

from __future__ import annotations

import dataclasses
import math
import random
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .autopilot import px4
from .autopilot.core import Autopilot
from .autopilot.params import PARAM_INT32, ParamStore, bits_of, load_table
from .endpoint.geo import reproject
from .endpoint.handler import Handler
from .endpoint.link import LinkSet
from .endpoint.params import ParamStreams
from .endpoint.packer import layout
from .endpoint.telemetry import NORMAL_RATES, ONBOARD_RATES, PRODUCERS, Snapshot, Streams, produce

__all__ = ["MockConfig", "MockFleet", "ConfigError", "load_signing_key"]

_SYSID_WRAP = 240
#: messages the vehicles still accept unsigned while signing is on (as PX4's MAV_SIGN_CFG=1)
_UNSIGNED_OK = frozenset({0, 109})  # HEARTBEAT, RADIO_STATUS


class ConfigError(ValueError):
    """Invalid mock configuration; the message names the field."""


def load_signing_key(path: str) -> bytes:
    """Signing key file: 64 hex characters (whitespace ignored) or exactly 32 raw bytes."""
    try:
        raw = open(path, "rb").read()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read signing key: {exc.strerror}") from None
    text = b"".join(raw.split())
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (ValueError, UnicodeDecodeError):
            pass
    if len(raw) == 32:
        return raw
    raise ConfigError(f"{path}: signing key must be 64 hexadecimal characters or 32 raw bytes")


@dataclass
class MockConfig:
    """Configuration of a mock fleet (plain values; validated by :meth:`validate`).

    - ``n_quads``, ``n_rovers``: vehicle counts; quads are vehicles 0..n_quads-1, rovers follow.
    - ``spawn_enu``: list of (east, north, up) m from the common home, one per vehicle, or None
      to place them on a line ``spacing`` m apart along east.
    - ports: see the module docstring. ``bind_host`` is the local address sockets bind to.
    - ``speed``: sim seconds per wall second (``math.inf`` = as fast as possible).
    - ``physics_hz`` (250), ``net_hz`` (100): physics step and telemetry/flush rates (sim Hz).
    - ``home``: (lat deg, lon deg, alt m AMSL) of the common home (origin of the world frame).
    - ``params``: PX4 parameters for every vehicle, e.g. ``{"COM_OF_LOSS_T": 1.5}``: any
      parameter of PX4's set (as ``PX4_PARAM_<NAME>`` at boot), except the derived MAV_SYS_ID
      and SIH_LOC_* (the home); unknown names, wrong types or values out of range are refused.
    - ``signing_key``: 32 bytes or None. ``loss``, ``latency_ms``, ``jitter_ms``: faults of every
      link. ``wind_ned`` (3,) m/s mean wind, ``gust_m_s`` gust std, ``noise_pos_m`` /
      ``noise_vel_m_s`` telemetry noise std. ``seed``: randomness of faults and disturbances,
      and of the estimate errors (vehicle i draws from ``default_rng([seed, i])``).
    - ``estimator``: the quadrotors' EKF2 error profile (:mod:`sitl_mock.physics.estimator`):
      ``"tuned"`` (default, PX4 SIH with a matched EKF2), ``"px4-default"`` (PX4 out of the
      box, drifting) or ``"ideal"`` (reports and controls on the exact true state).
    - ``estimator_shared`` (0..1, default 0: every vehicle's own noise, as a real fleet's) and
      ``estimator_stagger_s`` (3.3): the fraction of the estimate errors' noise the fleet
      shares, vehicle ``i`` delayed ``i * estimator_stagger_s`` on the shared stream: what PX4
      SIH instances do (one constant noise seed, instances booted apart; 0.70 and 3.3 s measured
      for ``benchmarks/px4/fly.py``'s 3 s boot stagger, :mod:`sitl_mock.physics.estimator`).
    """

    n_quads: int = 1
    n_rovers: int = 0
    spawn_enu: list | None = None
    spacing: float = 2.0
    api_base_port: int = 14540
    local_base_port: int = 14580
    gcs_port: int = 14550
    gcs_local_base_port: int = 18570
    bind_host: str = "0.0.0.0"
    speed: float = 1.0
    physics_hz: float = 250.0
    net_hz: float = 100.0
    home: tuple = (47.397742, 8.545594, 488.0)
    params: dict = field(default_factory=dict)
    signing_key: bytes | None = None
    loss: float = 0.0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    wind_ned: tuple = (0.0, 0.0, 0.0)
    gust_m_s: float = 0.0
    noise_pos_m: float = 0.0
    noise_vel_m_s: float = 0.0
    seed: int = 0
    estimator: str = "tuned"
    estimator_shared: float = 0.0
    estimator_stagger_s: float = 3.3
    sysid_wrap: int = _SYSID_WRAP

    @property
    def n(self) -> int:
        return int(self.n_quads) + int(self.n_rovers)

    def api_ports(self) -> list[int]:
        """Remote API ports of all vehicles: ``api_base_port + i``, skipping ``gcs_port`` and the
        vehicles' own local port ranges (with PX4's defaults: 14540..14549 for vehicles 0-9,
        then 14551.. for vehicles 10-38, as PX4 would, minus its shared 14549)."""
        n = self.n
        taken = {self.gcs_port}
        taken.update(range(self.local_base_port, self.local_base_port + n))
        taken.update(range(self.gcs_local_base_port, self.gcs_local_base_port + n))
        out, p = [], self.api_base_port
        while len(out) < n:
            if p not in taken:
                out.append(p)
            p += 1
        return out

    def api_port(self, i: int) -> int:
        """Remote API port of vehicle i (see :meth:`api_ports`)."""
        return self.api_ports()[i]

    def sysid(self, i: int) -> int:
        return 1 + (i % int(self.sysid_wrap))

    def spawn_ned(self) -> np.ndarray:
        """(n, 3) world NED spawn positions (north, east, down) m."""
        n = self.n
        if self.spawn_enu is None:
            enu = np.zeros((n, 3))
            enu[:, 0] = np.arange(n) * self.spacing
        else:
            enu = np.asarray(self.spawn_enu, dtype=np.float64).reshape(-1, 3)
        return np.stack([enu[:, 1], enu[:, 0], -enu[:, 2]], axis=1)

    def with_free_ports(self, host: str = "127.0.0.1") -> "MockConfig":
        """A copy on free UDP port ranges of ``host`` (for tests; never the PX4 defaults)."""
        n = self.n
        for _ in range(200):
            base = random.randrange(20000, 60000 - 4 * (n + 2))
            ports = {"api_base_port": base, "gcs_port": base + n + 1,
                     "local_base_port": base + n + 2, "gcs_local_base_port": base + 2 * n + 2}
            needed = list(range(base, base + 3 * n + 2))
            if _ports_free(host, needed):
                return dataclasses.replace(self, bind_host=host, **ports)
        raise ConfigError("no free UDP port range found")

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first bad field."""
        if not (isinstance(self.n_quads, int) and self.n_quads >= 0):
            raise ConfigError(f"n_quads: expected an integer >= 0, got {self.n_quads!r}")
        if not (isinstance(self.n_rovers, int) and self.n_rovers >= 0):
            raise ConfigError(f"n_rovers: expected an integer >= 0, got {self.n_rovers!r}")
        if self.n < 1:
            raise ConfigError("vehicles: need at least one vehicle")
        if not (isinstance(self.sysid_wrap, int) and 1 <= self.sysid_wrap <= 254):
            raise ConfigError(f"sysid_wrap: expected an integer in 1..254, got {self.sysid_wrap!r}")
        if self.spawn_enu is not None:
            arr = np.asarray(self.spawn_enu, dtype=np.float64)
            if arr.shape != (self.n, 3) or not np.all(np.isfinite(arr)):
                raise ConfigError(f"spawn_enu: expected {self.n} finite (east, north, up) triples, got shape {arr.shape}")
        if not (self.speed > 0):
            raise ConfigError(f"speed: must be > 0, got {self.speed!r}")
        if not (10 <= self.physics_hz <= 5000):
            raise ConfigError(f"physics_hz: must be within 10..5000, got {self.physics_hz!r}")
        if not (1 <= self.net_hz <= self.physics_hz):
            raise ConfigError(f"net_hz: must be within 1..physics_hz, got {self.net_hz!r}")
        lat, lon, alt = (tuple(self.home) + (None,) * 3)[:3]
        if lat is None or not (-90 < float(lat) < 90 and -180 <= float(lon) <= 180 and math.isfinite(float(alt))):
            raise ConfigError(f"home: expected (lat, lon, alt) with |lat| < 90, got {self.home!r}")
        for name in ("loss",):
            v = getattr(self, name)
            if not (0 <= v <= 1):
                raise ConfigError(f"{name}: must be within 0..1, got {v!r}")
        for name in ("latency_ms", "jitter_ms", "gust_m_s", "noise_pos_m", "noise_vel_m_s", "spacing"):
            v = getattr(self, name)
            if not (v >= 0 and math.isfinite(v)):
                raise ConfigError(f"{name}: must be a finite number >= 0, got {v!r}")
        from .physics.estimator import PROFILES
        if self.estimator not in PROFILES:
            raise ConfigError(f"estimator: expected one of {', '.join(PROFILES)}, got {self.estimator!r}")
        if not (isinstance(self.estimator_shared, (int, float)) and 0.0 <= self.estimator_shared <= 1.0):
            raise ConfigError(f"estimator_shared: must be within 0..1, got {self.estimator_shared!r}")
        if not (isinstance(self.estimator_stagger_s, (int, float)) and math.isfinite(self.estimator_stagger_s)
                and self.estimator_stagger_s >= 0):
            raise ConfigError(f"estimator_stagger_s: must be a finite number >= 0, got {self.estimator_stagger_s!r}")
        for k, v in self.params.items():
            _check_param(k, v)
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ConfigError("signing_key: must be 32 bytes")
        ports: dict[int, str] = {}
        n = self.n
        groups = [("api_port", self.api_ports()),
                  ("local_base_port", [self.local_base_port + i for i in range(n)]),
                  ("gcs_local_base_port", [self.gcs_local_base_port + i for i in range(n)]),
                  ("gcs_port", [self.gcs_port])]
        for name, plist in groups:
            for p in plist:
                if not (1 <= p <= 65535):
                    raise ConfigError(f"{name}: port {p} outside 1..65535")
                if p in ports and ports[p] != name:
                    raise ConfigError(f"{name}: port {p} overlaps the {ports[p]} range")
                ports[p] = name


def _check_param(name, value) -> None:
    """A configuration parameter: a PX4 parameter name of this build, not one the mock derives,
    a finite number of its type, within the mock's range for a modelled parameter, within PX4's
    published range (parameters.json min/max) for the others."""
    table = load_table("quad")  # quad and rover run the same binary: the same names and types
    if not isinstance(name, str) or name not in table.row:
        near = table.suggest(str(name))
        hint = f" (did you mean {' or '.join(near)}?)" if near else ""
        raise ConfigError(f"params.{name}: unknown PX4 parameter{hint}")
    if name in px4.DERIVED_PARAMS:
        raise ConfigError(f"params.{name}: set by the mock from {px4.DERIVED_PARAMS[name]}")
    try:
        fv = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"params.{name}: expected a number, got {value!r}") from None
    r = table.row[name]
    ptype = int(table.types[r])
    if not math.isfinite(fv):
        raise ConfigError(f"params.{name}: expected a finite number, got {value!r}")
    if ptype == PARAM_INT32:
        try:
            bits_of(ptype, fv)
        except ValueError:
            raise ConfigError(f"params.{name}: INT32 parameter, expected an integer, got {value!r}") from None
    if name in px4.LIVE:
        lo, hi, who = px4.LIVE[name].lo, px4.LIVE[name].hi, "the mock's range"
    else:
        lo, hi, who = table.lo[r], table.hi[r], "PX4's range"
    if (not math.isnan(lo) and fv < lo) or (not math.isnan(hi) and fv > hi):
        lo_s = "" if math.isnan(lo) else f"{lo:g}"
        hi_s = "" if math.isnan(hi) else f"{hi:g}"
        raise ConfigError(f"params.{name}: {fv:g} outside {who} {lo_s}..{hi_s}")


def _ports_free(host: str, ports: list[int]) -> bool:
    socks = []
    try:
        for p in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind((host, p))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


class MockFleet:
    """A running fleet of mock PX4 vehicles (see module docstring). Constructors open nothing."""

    def __init__(self, config: MockConfig):
        config.validate()
        self.cfg = cfg = config
        self.n = n = cfg.n
        self.nq = cfg.n_quads
        self.t = 0.0
        self.dt = 1.0 / cfg.physics_hz
        self.sysid = np.array([cfg.sysid(i) for i in range(n)], dtype=np.uint8)
        self.is_rover = np.arange(n) >= self.nq
        self.spawn = cfg.spawn_ned()
        self.home = (float(cfg.home[0]), float(cfg.home[1]), float(cfg.home[2]))
        # PX4's parameters: shared tables, the fleet's settings (as PX4_PARAM_<NAME>, and the
        # home as px4-rc.sihsim sets SIH_LOC_* from PX4_HOME_*), per-vehicle overrides only
        values = {k: float(v) for k, v in cfg.params.items()}
        values.update(SIH_LOC_LAT0=self.home[0], SIH_LOC_LON0=self.home[1], SIH_LOC_H0=self.home[2])
        self.param_store = ParamStore(self.is_rover.astype(np.int64), self.sysid, values)
        self.ap = Autopilot(n, self.is_rover, self.spawn, self.param_store)
        self.mav_type = np.where(self.is_rover, px4.MAV_TYPE_GROUND_ROVER, px4.MAV_TYPE_QUADROTOR).astype(np.uint8)
        self._build_physics()
        # each vehicle's EKF origin (its local frame, GPS_GLOBAL_ORIGIN, HOME_POSITION): the true
        # start point plus the estimator's origin offset, as on PX4
        self.origin = self.spawn.copy()
        if self.quads is not None:
            self.origin[:self.nq] += self.quads.estimator.origin_offset
        self.ap.origin_ned = self.origin.copy()
        self.ap.hold_ned = self.origin.copy()
        self.ap.arm_ned = self.origin.copy()
        hl, ho, ha = reproject(self.origin, self.home)
        self.home_lat, self.home_lon, self.home_alt = hl, ho, ha
        # each vehicle's boot offset (within 0.1 s: every stream of 10 Hz or more gets a random
        # phase, none waits longer than 0.1 s for its first message), seeded
        boot = np.random.default_rng([cfg.seed, 0xB007]).uniform(0.0, 0.1, n)
        self.streams = {"api": Streams(n, ONBOARD_RATES, boot_s=boot), "gcs": Streams(n, NORMAL_RATES, boot_s=boot)}
        self.rng = np.random.default_rng(cfg.seed)
        key = cfg.signing_key
        self.links = {
            "api": LinkSet("api", self.sysid, [cfg.local_base_port + i for i in range(n)],
                           [("127.0.0.1", p) for p in cfg.api_ports()], cfg.bind_host, key,
                           self.rng, link_id=0, unsigned_ok=_UNSIGNED_OK),
            "gcs": LinkSet("gcs", self.sysid, [cfg.gcs_local_base_port + i for i in range(n)],
                           [("127.0.0.1", cfg.gcs_port)] * n, cfg.bind_host, key,
                           self.rng, link_id=1, unsigned_ok=_UNSIGNED_OK),
        }
        if cfg.loss or cfg.latency_ms or cfg.jitter_ms:
            for L in self.links.values():
                for i in range(n):
                    L.set_fault(i, loss=cfg.loss, latency_s=cfg.latency_ms / 1e3, jitter_s=cfg.jitter_ms / 1e3)
        self.param_streams = {k: ParamStreams(n, self.param_store, L.outbox) for k, L in self.links.items()}
        self.handler = Handler(self)
        self.silent_from = np.full(n, np.inf)
        self.silent_until = np.full(n, np.inf)
        self.dead_from = np.full(n, np.inf)
        self.muted = np.zeros(n, dtype=bool)
        self._sig_reported = np.zeros(n, dtype=bool)
        self._vehicle_faults = False
        self._ap_dt = 1.0 / cfg.net_hz
        self._next_ap = 0.0
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._selector: selectors.BaseSelector | None = None
        self._snap: Snapshot | None = None
        self._snap_t = -1.0
        self.unix0 = time.time()
        self.steps = 0
        self.wall_started = None
        self.error: BaseException | None = None
        self.real_time_factor = float("nan")
        self._next_net = 0.0
        self._truth_pos: np.ndarray | None = None   # published by the loop thread, read lock-free

    # ------------------------------------------------------------------ physics
    def _build_physics(self) -> None:
        from .physics import QuadBank, QuadParams, RoverBank, RoverParams, Setpoints, Wind

        cfg, nq, nr = self.cfg, self.cfg.n_quads, self.cfg.n_rovers
        qp = QuadParams().per_vehicle(nq) if nq else QuadParams()
        self.quads = QuadBank(nq, params=qp, spawn_ned=self.spawn[:nq], seed=cfg.seed,
                               estimator=cfg.estimator, estimator_shared=cfg.estimator_shared,
                               estimator_stagger_s=cfg.estimator_stagger_s) if nq else None
        self.rovers = (RoverBank(nr, params=RoverParams(), spawn_ned=self.spawn[nq:], seed=cfg.seed + 1)
                       if nr else None)
        if nq:
            for name, (fld, scale) in px4.PHYSICS_PARAM.items():
                getattr(qp, fld)[:] = self.param_store.column(name)[:nq] * scale
        # the banks' setpoints are views into the fleet-wide (n, ...) arrays the commander writes
        n = nq + nr
        self.sp_world = {k: np.full((n, 3), np.nan) for k in ("pos", "vel", "acc")}
        self.sp_yaw = np.full(n, np.nan)
        self.sp_yaw_rate = np.full(n, np.nan)
        w = self.sp_world
        self._sp_q = (Setpoints(w["pos"][:nq], w["vel"][:nq], w["acc"][:nq], self.sp_yaw[:nq],
                                self.sp_yaw_rate[:nq]) if nq else None)
        self._sp_r = (Setpoints(w["pos"][nq:], w["vel"][nq:], w["acc"][nq:], self.sp_yaw[nq:],
                                self.sp_yaw_rate[nq:]) if nr else None)
        self.wind = (Wind(nq, mean_ned=cfg.wind_ned, sigma_m_s=cfg.gust_m_s, seed=cfg.seed + 2)
                     if nq and (cfg.gust_m_s > 0 or any(cfg.wind_ned)) else None)
        self.noise = None
        if cfg.noise_pos_m > 0 or cfg.noise_vel_m_s > 0:
            from .physics import TelemetryNoise
            self.noise = TelemetryNoise(self.n, pos_sigma_m=cfg.noise_pos_m,
                                        vel_sigma_m_s=cfg.noise_vel_m_s, seed=cfg.seed + 3)

    def _field(self, name: str) -> np.ndarray:
        parts = [getattr(b, name) for b in (self.quads, self.rovers) if b is not None]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def world_pos(self) -> np.ndarray:
        """(n, 3) world NED positions (m) from the common home."""
        return self._field("pos_ned")

    def true_positions(self) -> np.ndarray:
        """(n, 3) true world NED positions [m], as of the last telemetry tick (``1/net_hz`` of sim
        time old at most): a copy the loop thread publishes, read without the fleet's lock.

        For other threads that must never wait on the physics (the swarm radio's range test): the
        loop re-takes its lock at once after every step, and a thread blocked on it can starve for
        seconds while the loop runs behind real time on a loaded machine."""
        p = self._truth_pos
        if p is None:
            with self._lock:
                p = self._truth_pos = self.world_pos().copy()
        return p

    def est_pos(self) -> np.ndarray:
        """(n, 3) estimated world NED positions (m): what the vehicle believes (truth + its
        estimator's error; rovers: the truth). The commander and the telemetry use this."""
        parts = [b.est_pos_ned if hasattr(b, "est_pos_ned") else b.pos_ned
                 for b in (self.quads, self.rovers) if b is not None]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def est_vel(self) -> np.ndarray:
        """(n, 3) estimated NED velocities (m/s)."""
        parts = [b.est_vel_ned if hasattr(b, "est_vel_ned") else b.vel_ned
                 for b in (self.quads, self.rovers) if b is not None]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def att_err(self) -> np.ndarray | None:
        """(n, 3) roll / pitch / yaw estimate error (rad), or None when there is none."""
        if self.quads is None or not self.quads.estimator.active:
            return None
        out = np.zeros((self.n, 3))
        out[:self.nq] = self.quads.estimator.att_err
        return out

    def yaw(self) -> np.ndarray:
        """(n,) heading (rad, 0 = north, clockwise) from the attitude quaternions."""
        q = self._field("quat")
        w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def landed(self) -> np.ndarray:
        return self._field("landed")

    def home_alt_of(self, i: int) -> float:
        return float(self.home_alt[i])

    def uid(self, i: int) -> int:
        return 0x4D4F434B00000000 + int(i)  # "MOCK" + index

    def set_param(self, i: int, name: str, value: float) -> float:
        v = self.ap.set_param(i, name, value)
        if name in px4.PHYSICS_PARAM and not self.is_rover[i]:
            fld, scale = px4.PHYSICS_PARAM[name]
            getattr(self.quads.params, fld)[i] = v * scale
        return v

    # ------------------------------------------------------------------ snapshot
    def snapshot(self) -> "_LazySnapshot":
        """Fleet state now (see ``telemetry.Snapshot`` for the fields); each field is computed on
        first use and cached for this sim time, so a tick that only sends ATTITUDE only pays
        for the attitude."""
        if self._snap is not None and self._snap_t == self.t:
            return self._snap
        self._snap, self._snap_t = _LazySnapshot(self), self.t
        return self._snap

    # ------------------------------------------------------------------ public API
    def start(self) -> "MockFleet":
        """Bind every socket and start the loop thread (raises OSError naming a taken port)."""
        if self._thread is not None:
            return self
        self._selector = selectors.DefaultSelector()
        opened = []
        try:
            for L in self.links.values():
                L.open(self._selector)
                opened.append(L)
        except OSError:
            for L in opened:
                L.close(self._selector)
            self._selector.close()
            raise
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sitl_mock", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop and close the sockets (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        if self._selector is not None:
            for L in self.links.values():
                L.close(self._selector)
            self._selector.close()
            self._selector = None

    def __enter__(self) -> "MockFleet":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def sim_time(self) -> float:
        """Simulated time since start (s)."""
        return self.t

    def wait_sim_time(self, t: float, timeout: float = 60.0) -> bool:
        """Block until sim time reaches t (True) or ``timeout`` wall seconds pass (False)."""
        end = time.monotonic() + timeout
        while self.t < t:
            if time.monotonic() > end or not self.running:
                return False
            time.sleep(0.005)
        return True

    def api_port(self, i: int) -> int:
        return self.cfg.api_port(i)

    def inject(self, vehicle: int, link: str | None = None, *, loss: float | None = None,
               latency_ms: float | None = None, jitter_ms: float | None = None,
               down_from: float | None = None, down_for: float | None = None,
               silent_from: float | None = None, silent_for: float | None = None,
               dies_at: float | None = None) -> None:
        """Fault injection at any time (times are sim seconds since start).

        Link faults (``link`` "api", "gcs" or None = both): ``loss`` probability per datagram,
        ``latency_ms`` + uniform ``jitter_ms``, an outage ``[down_from, down_from + down_for)``.
        Vehicle faults: ``silent_from`` (optionally for ``silent_for`` s) the vehicle stops
        sending and ignores everything it receives but keeps flying (its offboard failsafe will
        trigger); ``dies_at``: motors off and silence for good.
        """
        if not (0 <= vehicle < self.n):
            raise ValueError(f"inject.vehicle: expected 0..{self.n - 1}, got {vehicle!r}")
        if link not in (None, "api", "gcs"):
            raise ValueError(f"inject.link: expected 'api', 'gcs' or None, got {link!r}")
        kinds = ["api", "gcs"] if link is None else [link]
        with self._lock:
            kw = {}
            if loss is not None:
                if not (0 <= loss <= 1):
                    raise ValueError(f"inject.loss: must be within 0..1, got {loss!r}")
                kw["loss"] = float(loss)
            if latency_ms is not None:
                kw["latency_s"] = float(latency_ms) / 1e3
            if jitter_ms is not None:
                kw["jitter_s"] = float(jitter_ms) / 1e3
            if down_from is not None:
                kw["down"] = (float(down_from), float(down_from) + float(down_for if down_for is not None else math.inf))
            for k in kinds:
                if kw:
                    self.links[k].set_fault(vehicle, **kw)
            if silent_from is not None:
                self.silent_from[vehicle] = float(silent_from)
                self.silent_until[vehicle] = float(silent_from) + (math.inf if silent_for is None else float(silent_for))
            if dies_at is not None:
                self.dead_from[vehicle] = float(dies_at)
            self._vehicle_faults = bool(np.isfinite(self.silent_from).any() or np.isfinite(self.dead_from).any())

    def truth(self, i: int) -> dict:
        """Ground truth of vehicle i for tests: world NED position/velocity (m, m/s), local NED
        position (relative to its true start point), the estimate (``est_position_ned`` world,
        ``est_local_position_ned`` relative to its EKF origin ``origin_ned`` world, as
        LOCAL_POSITION_NED), mode name, armed, landed, counters."""
        with self._lock:
            p = self.world_pos()[i].copy()
            pe = self.est_pos()[i].copy()
            return {
                "position_ned": p, "local_position_ned": p - self.spawn[i],
                "velocity_ned": self._field("vel_ned")[i].copy(),
                "est_position_ned": pe, "est_local_position_ned": pe - self.origin[i],
                "est_velocity_ned": self.est_vel()[i].copy(), "origin_ned": self.origin[i].copy(),
                "mode": px4.MODE_NAMES[int(self.ap.mode[i])], "armed": bool(self.ap.armed[i]),
                "landed": bool(self.landed()[i]), "failsafe": bool(self.ap.failsafe[i]),
                "dead": bool(self.ap.dead[i]), "sysid": int(self.sysid[i]),
                "rejected_setpoints": int(self.ap.rejected_setpoints[i]),
                "setpoints_received": int(self.ap.setpoints_received[i]),
                "rx_bad": int(self.links["api"].rx_bad[i] + self.links["gcs"].rx_bad[i]),
                "rx_bad_signature": int(self.links["api"].rx_bad_signature[i] + self.links["gcs"].rx_bad_signature[i]),
                "ignored_other_target": int(self.handler.ignored_other_target[i]),
            }

    def counters(self) -> dict:
        """Fleet-wide counters (sums over vehicles and links)."""
        out = {}
        for k, L in self.links.items():
            for c in ("rx_datagrams", "rx_messages", "rx_bad", "rx_bad_signature", "rx_fault_dropped",
                      "tx_datagrams", "tx_fault_dropped", "tx_errors"):
                out[f"{k}.{c}"] = int(getattr(L, c).sum())
            out[f"{k}.tx_datagrams"] += int(L.tx_total)
            out[f"{k}.tx_packets"] = int(L.outbox.packets)
        out["rejected_setpoints"] = int(self.ap.rejected_setpoints.sum())
        return out

    def statustext(self, i: int, severity: int, text: str, link: str | None = None) -> None:
        """Queue a STATUSTEXT from vehicle i on one link or both."""
        lay = layout("STATUSTEXT")
        for k in ([link] if link else ["api", "gcs"]):
            self.links[k].outbox.add_one(lay, i, severity=severity, text=text[:50])

    # ------------------------------------------------------------------ loop
    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # keep the error for the owner; never die silently
            self.error = exc
            raise

    def _loop(self) -> None:
        cfg = self.cfg
        speed = cfg.speed
        sel = self._selector
        wall0 = time.monotonic()
        self.wall_started = wall0
        sim0 = self.t
        net_dt = 1.0 / cfg.net_hz
        rtf_wall, rtf_sim = wall0, self.t
        while not self._stop.is_set():
            # pace: sim time tracks speed x wall time
            target = wall0 + (self.t - sim0) / speed if math.isfinite(speed) else 0.0
            now = time.monotonic()
            wait = target - now
            if wait > 0:
                events = sel.select(min(wait, 0.05))
            else:
                events = sel.select(0)
                if -wait > 0.25:  # too far behind: re-anchor, do not burst to catch up
                    wall0, sim0 = now, self.t
            with self._lock:
                for key, _ in events:
                    L, i = key.data
                    for item in L.receive(i, self.t):
                        self._deliver(L, *item)
                if time.monotonic() < target:
                    continue
                for L in self.links.values():
                    for item in L.due_received(self.t):
                        self._deliver(L, *item)
                self._step()
                if self.t + 1e-9 >= self._next_net:
                    self._truth_pos = self.world_pos().copy()
                    self._telemetry()
                    self._params()
                    self._next_net += net_dt
                    if self._next_net <= self.t:
                        self._next_net = self.t + net_dt
                self._flush()
            w = time.monotonic()
            if w - rtf_wall >= 1.0:
                self.real_time_factor = (self.t - rtf_sim) / (w - rtf_wall)
                rtf_wall, rtf_sim = w, self.t

    def _deliver(self, L: LinkSet, i: int, addr, data: bytes) -> None:
        if self.muted[i]:
            return
        before = L.rx_bad_signature[i]
        msgs = L.parse(i, addr, data)
        if L.rx_bad_signature[i] > before and not self._sig_reported[i]:
            self._sig_reported[i] = True
            self.statustext(i, 4, "Rejected unsigned or wrongly signed MAVLink")
        for m in msgs:
            self.handler.handle(L, i, m)

    def _step(self) -> None:
        """One physics step; the commander runs at ``net_hz`` (and at once after a command or
        setpoint), as PX4's commander / flight tasks run slower than the physics."""
        t = self.t
        ap = self.ap
        if self._vehicle_faults:
            self.muted = ((t >= self.silent_from) & (t < self.silent_until)) | (t >= self.dead_from)
            for i in np.flatnonzero((t >= self.dead_from) & ~ap.dead):
                ap.kill(int(i))
                ap.dirty = True
        if ap.dirty or t + 1e-9 >= self._next_ap:
            ap.dirty = False
            if t + 1e-9 >= self._next_ap:
                self._next_ap = max(self._next_ap + self._ap_dt, t)
            ap.update(t, self.est_pos(), self.yaw(), self.landed(), self.sp_world["pos"],
                      self.sp_world["vel"], self.sp_world["acc"], self.sp_yaw, self.sp_yaw_rate)
            if ap.events:
                for i, sev, text in ap.events:
                    if not self.muted[i]:
                        self.statustext(i, sev, text)
                ap.events.clear()
            nq = self.nq
            if self.quads is not None:
                changed = self.quads.armed != ap.armed[:nq]
                if changed.any():
                    self.quads.armed = ap.armed[:nq]
                    self.quads.reset_integrators(changed)
            if self.rovers is not None:
                self.rovers.armed = ap.armed[nq:]
        if self.quads is not None:
            wind = self.wind.sample(self.dt) if self.wind is not None else None
            self.quads.step(self.dt, self._sp_q, wind_ned=wind)
        if self.rovers is not None:
            self.rovers.step(self.dt, self._sp_r)
        self.steps += 1
        self.t = self.steps * self.dt

    def _telemetry(self) -> None:
        S = None
        active = ~self.muted
        for kind, st in self.streams.items():
            ob = self.links[kind].outbox
            nxt = st.next_any
            for name in PRODUCERS:
                if nxt[name] > self.t + 1e-9:
                    continue
                rows = st.due_rows(name, self.t, active)
                if rows.size == 0:
                    continue
                if S is None:
                    S = self.snapshot()
                ob.add(layout(name), rows, produce(name, S, rows))

    def _params(self) -> None:
        for ps in self.param_streams.values():
            ps.tick(self.t, self.muted)

    def _flush(self) -> None:
        for L in self.links.values():
            L.flush(self.t, self.muted)


def _euler(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def _quat_from_euler(e: np.ndarray) -> np.ndarray:
    cr, sr = np.cos(0.5 * e[:, 0]), np.sin(0.5 * e[:, 0])
    cp, sp = np.cos(0.5 * e[:, 1]), np.sin(0.5 * e[:, 1])
    cy, sy = np.cos(0.5 * e[:, 2]), np.sin(0.5 * e[:, 2])
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)


class _LazySnapshot:
    """A :class:`~sitl_mock.endpoint.telemetry.Snapshot` whose fields are computed on demand."""

    def __init__(self, fleet: MockFleet):
        self._f = fleet
        self.t = fleet.t
        self.unix0 = fleet.unix0
        self.home_lat, self.home_lon, self.home_alt = fleet.home_lat, fleet.home_lon, fleet.home_alt
        self.mav_type = fleet.mav_type

    boot_ms = Snapshot.boot_ms
    usec = Snapshot.usec

    def _posvel(self):
        f = self._f
        pos_w, vel = f.est_pos(), f.est_vel()
        if f.noise is not None:
            pos_w, vel = f.noise.apply(pos_w, vel)
        self.pos_w, self.vel = pos_w, vel
        self.pos = pos_w - f.origin

    def _attitude(self):
        f = self._f
        q, eul = f._field("quat"), _euler(f._field("quat"))
        err = f.att_err()
        if err is not None:
            eul = eul + err
            q = _quat_from_euler(eul)
        self.quat, self.euler = q, eul

    def _truth(self):
        f = self._f
        p = f.world_pos()
        self.true_lat, self.true_lon, self.true_alt = reproject(p, f.home)
        self.true_vel, self.true_quat = f._field("vel_ned"), f._field("quat")

    def _geo(self):
        self.lat, self.lon, self.alt = reproject(self.pos_w, self._f.home)
        self.rel_alt = self.alt - self.home_alt

    def __getattr__(self, name):  # only called for fields not computed yet
        f = self._f
        if name in ("pos", "vel", "pos_w"):
            self._posvel()
        elif name in ("lat", "lon", "alt", "rel_alt"):
            self._geo()
        elif name in ("quat", "euler"):
            self._attitude()
        elif name in ("true_lat", "true_lon", "true_alt", "true_vel", "true_quat"):
            self._truth()
        elif name in ("acc", "omega", "thrust"):
            setattr(self, name, f._field({"acc": "acc_ned"}.get(name, name)))
        elif name == "battery":
            self.battery = f._field("battery_remaining")
        elif name == "landed_state":
            landed, mode = f.landed(), f.ap.mode
            ls = np.where(landed, px4.LANDED_ON_GROUND, px4.LANDED_IN_AIR)
            ls = np.where(~landed & (mode == px4.TAKEOFF), px4.LANDED_TAKEOFF, ls)
            ls = np.where(~landed & (mode == px4.LAND), px4.LANDED_LANDING, ls)
            self.landed_state = ls.astype(np.uint8)
        elif name in ("armed", "mode", "failsafe"):
            setattr(self, name, getattr(f.ap, name).copy())
        elif name == "can_arm":
            self.can_arm = f.ap.can_arm(f.t)
        elif name == "sp_pos":
            self.sp_pos = f.sp_world["pos"] - f.spawn
        elif name in ("sp_vel", "sp_acc"):
            setattr(self, name, f.sp_world[name[3:]])
        elif name in ("sp_yaw", "sp_yaw_rate"):
            setattr(self, name, getattr(f, name))
        elif name == "drops":
            self.drops = f.links["api"].rx_bad + f.links["gcs"].rx_bad
        else:
            raise AttributeError(name)
        return self.__dict__[name]
