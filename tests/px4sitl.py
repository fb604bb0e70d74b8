"""Real PX4 SITL (SIH quadrotor) in the test suite: fleets, a MAVLink observer, mission flights.

PX4 comes from ``../shared/px4-sitl`` beside the checkout (``FLEETCTL_PX4_SITL`` overrides the
path); its ``start N WORKDIR FIRST`` / ``stop WORKDIR`` scripts run the instances.

* :class:`Px4Fleet`: N instances ``first .. first+N-1`` with an estimator tuning
  (:data:`TUNINGS`: ``tuned`` matches EKF2 to SIH's sensor noise, ``px4-default`` is PX4 out of
  the box, the drifting stress case) plus any PX4 parameters; :meth:`~Px4Fleet.start` returns
  once every instance is ready (:meth:`Px4Fleet.wait_ready`: HEARTBEAT, EKF origin and home,
  prearm checks passing, disarmed, on the ground), or raises :class:`Px4Error` naming the
  instance and the tail of its console log. :meth:`~Px4Fleet.kill` SIGKILLs one instance.
  :meth:`~Px4Fleet.collect_logs` copies the console logs and ULogs for debugging.
* :class:`Observer`: a pymavlink ground station on the instances' offboard ports (14540+i,
  where ``fleetctl run`` listens: use it before or after fleetctl, never during), tracking
  mode, arming, landed state and position per instance, with every change time-stamped.
* :func:`start_mission` / :func:`fly_mission`: ``fleetctl run MISSION --connect
  px4-sitl:N@PORT --out DIR`` as a subprocess against a started fleet; :class:`Flight` holds
  the exit code, summary.json, record.jsonl and the output; :func:`flight_line` is one compact
  line per run, to compare repeated runs as distributions.

Instance i uses fixed UDP ports (offboard 14580+i -> 14540+i, GCS 18570+i) and
``/tmp/px4-sock-<i>``: fleets on overlapping instance ranges must never run at the same time.
The suite runs every PX4 test on one xdist worker (marker ``px4``, ``xdist_group("px4")``) and
on instances ``FLEETCTL_PX4_FIRST`` (default 0) upwards.

PX4 facts this relies on (measured on this build, see the tests' docstrings): HEARTBEAT about
2 s after ``start``, GPS_GLOBAL_ORIGIN and HOME_POSITION at once after that, the prearm checks
pass 5-8 s after ``start`` (3 instances on 2 cores), and ARM is accepted from then on.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

REPO = Path(__file__).resolve().parents[1]
PX4_DIR = Path(os.environ.get("FLEETCTL_PX4_SITL") or REPO.parent / "shared" / "px4-sitl")

#: estimator tunings: PX4 parameters set at boot (``PX4_PARAM_<NAME>``)
TUNINGS = {
    "tuned": {"EKF2_ACC_NOISE": 1.0, "EKF2_GYR_NOISE": 0.09},  # EKF2 matched to SIH's IMU noise
    "px4-default": {},                                         # out of the box: drifts metres
}
API_PORT = 14540            # instance i sends its offboard link to API_PORT + i
MAX_INSTANCES = 10          # the start script maps instance ports up to 9
PREARM_BIT = 0x10000000     # MAV_SYS_STATUS_PREARM_CHECK
READY_TIMEOUT_S = 60.0      # boot to armable takes 5-8 s; 60 s means something is broken

# PX4 custom modes (main in bits 16-23, AUTO sub mode in bits 24-31)
_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
_AUTO = {1: "READY", 2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RTL", 6: "LAND"}
ON_GROUND, IN_AIR = 1, 2    # MAV_LANDED_STATE


class Px4Error(RuntimeError):
    """A PX4 fleet could not be started or did not become ready (one message, with log tails)."""


def px4_available() -> str | None:
    """None when the PX4 build is there, else why not (one line)."""
    for f in ("start", "stop", "bin/px4"):
        if not (PX4_DIR / f).exists():
            return (f"PX4 SITL not found: {PX4_DIR / f} is missing (the PX4 tests need ../shared/px4-sitl "
                    f"beside the checkout; FLEETCTL_PX4=off skips them)")
    return None


def mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return _AUTO.get(sub, f"AUTO.{sub}") if main == 4 else _MAIN.get(main, f"MODE{main}")


def tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(errors="replace").splitlines()
    except OSError as e:
        return f"({path}: {e.strerror})"
    return "\n".join("    " + line for line in text[-lines:])


@dataclass(frozen=True)
class FleetSpec:
    """What a booted fleet is: its size, first instance, tuning and extra PX4 parameters
    (fixed per boot). Two specs are equal when one fleet serves both."""

    n: int
    tuning: str = "tuned"
    params: tuple = ()      # sorted ((NAME, value), ...)
    first: int = 0

    @classmethod
    def make(cls, n: int, tuning: str = "tuned", params: dict | None = None, first: int = 0) -> "FleetSpec":
        if tuning not in TUNINGS:
            raise ValueError(f"tuning must be one of {sorted(TUNINGS)}, got {tuning!r}")
        if not (1 <= n and 0 <= first and first + n <= MAX_INSTANCES):
            raise ValueError(f"instances {first}..{first + n - 1} are outside 0..{MAX_INSTANCES - 1}")
        return cls(n, tuning, tuple(sorted((params or {}).items())), first)

    def parameters(self) -> dict:
        p = dict(TUNINGS[self.tuning])
        p.update(dict(self.params))
        return p

    def env(self) -> dict:
        """The environment of ``start``: PX4_PARAM_<NAME> for the tuning and the extras."""
        env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_PARAM_")}
        env.update({f"PX4_PARAM_{k}": f"{v:g}" if isinstance(v, float) else str(v)
                    for k, v in self.parameters().items()})
        return env

    def describe(self) -> str:
        extra = "".join(f" {k}={v}" for k, v in self.params)
        return f"{self.n} x PX4 SIH (instances {self.first}-{self.first + self.n - 1}, {self.tuning}{extra})"


class Px4Fleet:
    """N PX4 SIH instances started with ``../shared/px4-sitl/start`` (see the module docstring).

    Instance i lives in ``workdir/b<i>`` (``pids``, ``<i>/out.log``: PX4's console, ``<i>/log/``:
    its ULogs): :meth:`start` boots the instances one at a time, :attr:`STAGGER_S` apart,
    because SIH seeds its noise with a constant and instances booted at the same moment see the
    same noise, so their estimate errors are correlated (up to 0.95, median 0.46) and the
    fleet's relative errors look smaller than independent vehicles' (2 s apart: 0.12, as
    unrelated records; docs/px4_reference.md). The constructor starts nothing; :meth:`start`
    also stops what a killed earlier run left in the same ``workdir``; :meth:`stop` always works.
    """

    STAGGER_S = 2.0

    def __init__(self, spec: FleetSpec, workdir: Path):
        self.spec = spec
        self.workdir = Path(workdir)
        self.pids: list[int] = []
        self.started_wall: float | None = None
        self.boot_s: float | None = None   # start -> every instance ready [s], measured
        self.killed: set[int] = set()      # agent indices (0-based) killed by a test
        self.dirty = False                 # not to be reused (a test failed on it)
        self.last_ned: list = []           # LOCAL_POSITION_NED per instance at the last wait_ready

    # -- addressing
    @property
    def n(self) -> int:
        return self.spec.n

    def instance(self, i: int) -> int:
        return self.spec.first + i

    def api_port(self, i: int) -> int:
        """UDP port instance ``first + i`` sends its offboard link to (fleetctl listens there)."""
        return API_PORT + self.instance(i)

    @property
    def connect(self) -> str:
        """``fleetctl run --connect`` value for the whole fleet."""
        return f"px4-sitl:{self.n}@{self.api_port(0)}"

    def boot_dir(self, i: int) -> Path:
        return self.workdir / f"b{self.instance(i)}"

    def out_log(self, i: int) -> Path:
        return self.boot_dir(i) / str(self.instance(i)) / "out.log"

    def ulog_dir(self, i: int) -> Path:
        return self.boot_dir(i) / str(self.instance(i)) / "log"

    # -- life cycle
    def start(self, timeout: float = READY_TIMEOUT_S) -> "Px4Fleet":
        why = px4_available()
        if why:
            raise Px4Error(why)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self._stop_all()
        t0 = time.monotonic()
        self.pids = []
        for i in range(self.n):
            if i:
                time.sleep(self.STAGGER_S)
            d = self.boot_dir(i)
            r = subprocess.run([str(PX4_DIR / "start"), "1", str(d), str(self.instance(i))],
                               env=self.spec.env(), capture_output=True, text=True)
            if r.returncode != 0:
                self.stop()
                raise Px4Error(f"{PX4_DIR / 'start'} 1 {d} {self.instance(i)} failed "
                               f"(exit {r.returncode}): {(r.stderr or r.stdout).strip()}")
            self.pids += [int(x) for x in (d / "pids").read_text().split()]
        self.started_wall = time.time()
        self.killed = set()
        try:
            self.wait_ready(timeout)
        except BaseException:
            self.stop()
            raise
        self.boot_s = time.monotonic() - t0
        return self

    def stop(self) -> None:
        """Stop every instance this fleet started (TERM, then KILL after 5 s)."""
        self._stop_all()
        self.pids = []

    def _stop_all(self) -> None:
        """``stop`` every boot directory under ``workdir`` (also those a killed run left)."""
        for pids in sorted(self.workdir.glob("b*/pids")):
            subprocess.run([str(PX4_DIR / "stop"), str(pids.parent)], check=False, capture_output=True)

    def alive(self, i: int) -> bool:
        if i >= len(self.pids):
            return False
        try:
            os.kill(self.pids[i], 0)
        except OSError:
            return False
        try:  # a zombie is not alive
            return Path(f"/proc/{self.pids[i]}/stat").read_text().split()[2] != "Z"
        except OSError:
            return False

    def kill(self, i: int) -> float:
        """SIGKILL instance ``first + i`` (agent index i); returns the wall time (monotonic)."""
        os.kill(self.pids[i], signal.SIGKILL)
        self.killed.add(i)
        return time.monotonic()

    def all_alive(self) -> bool:
        return len(self.pids) == self.n and all(self.alive(i) for i in range(self.n))

    def wait_ready(self, timeout: float = READY_TIMEOUT_S) -> float:
        """Block until every instance is ready for a flight: HEARTBEAT, GPS_GLOBAL_ORIGIN
        (EKF origin) and HOME_POSITION received, the prearm checks pass (SYS_STATUS), disarmed,
        landed (EXTENDED_SYS_STATE on ground). An instance left disarmed in OFFBOARD, where it
        cannot arm, is put in Hold first (:meth:`_hold_if_stuck`). Returns the seconds waited; raises Px4Error
        naming each instance that is not, what it lacks, and the tail of its console log."""
        t0 = time.monotonic()
        with Observer(self) as obs:
            self._hold_if_stuck(obs, min(timeout, 5.0))
            ok = obs.wait(lambda: all(obs.v[i].ready for i in range(self.n)) or not self.all_alive(), timeout,
                          request_origin=True)
            if not ok or not self.all_alive():
                bad = []
                for i in range(self.n):
                    v = obs.v[i]
                    if self.alive(i) and v.ready:
                        continue
                    lacks = "process exited" if not self.alive(i) else ", ".join(v.lacks())
                    bad.append(f"PX4 instance {self.instance(i)} not ready after {time.monotonic() - t0:.1f} s "
                               f"({lacks}); tail of {self.out_log(i)}:\n{tail(self.out_log(i))}")
                raise Px4Error("\n".join(bad))
            self.last_ned = [obs.v[i].ned for i in range(self.n)]
        return time.monotonic() - t0

    def max_offset_m(self) -> float:
        """Largest horizontal distance [m] of an instance from its EKF origin (where it booted)
        at the last :meth:`wait_ready`."""
        return max((math.hypot(p[0], p[1]) for p in self.last_ned if p is not None), default=0.0)

    def _hold_if_stuck(self, obs: "Observer", timeout: float) -> None:
        """After an offboard-loss failsafe landing PX4 sits disarmed in OFFBOARD, where it
        cannot arm (prearm bit clear): put such instances in Hold, where a normal landing
        leaves them (DO_SET_MODE; PX4 allows any mode change while disarmed)."""
        seen = lambda i: obs.v[i].heartbeat_t > 0 and obs.v[i].prearm_ok is not None  # noqa: E731
        obs.wait(lambda: all(seen(i) or not self.alive(i) for i in range(self.n)), timeout)
        for i in range(self.n):
            v = obs.v[i]
            if seen(i) and v.armed is False and v.mode not in ("HOLD", "?") and v.prearm_ok is False:
                obs.command(i, 176, 1, 4, 3)  # CUSTOM_MODE_ENABLED, AUTO, LOITER
                obs.wait(lambda: obs.v[i].mode == "HOLD", 3.0)

    def collect_logs(self, dest: Path, since_wall: float | None = None) -> Path:
        """Copy every instance's console log and its ULogs (those written since ``since_wall``,
        time.time(); all when None) to ``dest/px4-<instance>/``. Returns ``dest``."""
        dest = Path(dest)
        for i in range(self.n):
            d = dest / f"px4-{self.instance(i)}"
            d.mkdir(parents=True, exist_ok=True)
            if self.out_log(i).exists():
                shutil.copy2(self.out_log(i), d / "out.log")
            for ulg in sorted(self.ulog_dir(i).rglob("*.ulg")):
                if since_wall is None or ulg.stat().st_mtime >= since_wall - 1.0:
                    shutil.copy2(ulg, d / ulg.name)
        return dest

    def ulogs(self, i: int, since_wall: float | None = None) -> list[Path]:
        """ULogs of agent i's instance, oldest first (modified since ``since_wall``, time.time())."""
        files = sorted(self.ulog_dir(i).rglob("*.ulg"), key=lambda p: p.stat().st_mtime)
        return [f for f in files if since_wall is None or f.stat().st_mtime >= since_wall - 1.0]


@dataclass
class VehicleView:
    """What an :class:`Observer` knows of one instance. Times are time.monotonic() [s]."""

    heartbeat_t: float = -1.0
    mode: str = "?"
    armed: bool | None = None
    landed_state: int | None = None
    prearm_ok: bool | None = None
    origin: bool = False
    home: bool = False
    ned: tuple | None = None          # LOCAL_POSITION_NED (north, east, down) [m]
    ned_t: float = -1.0
    changes: list = field(default_factory=list)   # (t, "mode"|"armed"|"landed", value)
    text: list = field(default_factory=list)      # (t, STATUSTEXT)

    @property
    def ready(self) -> bool:
        return (self.heartbeat_t > 0 and self.origin and self.home and self.prearm_ok is True
                and self.armed is False and self.landed_state == ON_GROUND)

    def lacks(self) -> list:
        out = []
        if self.heartbeat_t <= 0:
            out.append("no HEARTBEAT")
        if not self.origin:
            out.append("no GPS_GLOBAL_ORIGIN")
        if not self.home:
            out.append("no HOME_POSITION")
        if self.prearm_ok is not True:
            out.append("prearm checks failing" if self.prearm_ok is False else "no SYS_STATUS")
        if self.armed:
            out.append("armed")
        if self.landed_state != ON_GROUND:
            out.append(f"landed state {self.landed_state}")
        return out or ["?"]

    def first(self, what: str, pred, after: float = -1.0):
        """Time of the first change of ``what`` whose value satisfies ``pred``, after ``after``."""
        return next((t for t, w, x in self.changes if w == what and t >= after and pred(x)), None)


class Observer:
    """A ground station on every instance's offboard port (14540+i, the port ``fleetctl run``
    binds: open it only while no fleetctl runs, e.g. after fleetctl died). Context manager.

    It only listens (and answers the instance that spoke, as PX4 expects): PX4's stream rates
    are left as they are, so a flight after it sees PX4 as booted. Of PX4's ~350 messages/s
    per instance it decodes only HEARTBEAT (1 Hz: PX4 refuses other rates, SET_MESSAGE_INTERVAL
    0 is FAILED, so mode changes are seen to within 1 s), SYS_STATUS, EXTENDED_SYS_STATE,
    LOCAL_POSITION_NED, GPS_GLOBAL_ORIGIN, HOME_POSITION, STATUSTEXT (PX4 says "Failsafe
    activated" the moment it acts) and COMMAND_ACK; the others are skipped by their header
    (decoding everything from 6 instances in Python starves the reader). Each instance's
    :class:`VehicleView` (``v[i]``) keeps every change of mode / armed / landed state with its
    arrival time.
    """

    WANT = frozenset({0, 1, 22, 32, 49, 77, 242, 245, 253})

    def __init__(self, fleet: Px4Fleet):
        self.fleet = fleet
        self.socks: list = []
        self.addr: list = [None] * fleet.n
        self.mav: list = []
        self.v = [VehicleView() for _ in range(fleet.n)]
        self._asked = [0.0] * fleet.n
        self.acks: list = [dict() for _ in range(fleet.n)]   # command -> (result, t)
        self.params: list = [dict() for _ in range(fleet.n)]  # name -> value

    def __enter__(self) -> "Observer":
        from pymavlink.dialects.v20 import common as mavlink

        try:
            for i in range(self.fleet.n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self.socks.append(s)
                s.bind(("127.0.0.1", self.fleet.api_port(i)))
                s.setblocking(False)
                m = mavlink.MAVLink(None, srcSystem=246, srcComponent=190)
                m.robust_parsing = True
                self.mav.append(m)
        except OSError as e:
            self.close()
            raise Px4Error(f"cannot listen on UDP {self.fleet.api_port(len(self.socks) - 1)}: {e.strerror} "
                           f"(is a fleetctl still running on this fleet?)") from None
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for s in self.socks:
            s.close()
        self.socks = []

    def send(self, i: int, msg) -> None:
        """Send a pymavlink message to instance ``first + i`` (once it has spoken)."""
        if self.addr[i] is not None:
            self.socks[i].sendto(msg.pack(self.mav[i]), self.addr[i])

    def _ask_origin(self, i: int) -> None:
        mav, sysid = self.mav[i], self.fleet.instance(i) + 1
        self.send(i, mav.heartbeat_encode(6, 8, 0, 0, 4))  # MAV_TYPE_GCS
        for msg in (49, 242):  # REQUEST_MESSAGE GPS_GLOBAL_ORIGIN, HOME_POSITION
            self.send(i, mav.command_long_encode(sysid, 1, 512, 0, msg, 0, 0, 0, 0, 0, 0))

    def poll(self, request_origin: bool = False) -> None:
        """Read everything waiting; while ``request_origin``, ask each instance that has not
        sent its origin and home for them, once a second."""
        now = time.monotonic()
        for i, s in enumerate(self.socks):
            for _ in range(5000):
                try:
                    data, addr = s.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                self.addr[i] = addr
                self._datagram(i, data, time.monotonic())
            v = self.v[i]
            if request_origin and not (v.origin and v.home) and now - self._asked[i] > 1.0:
                self._ask_origin(i)
                self._asked[i] = now

    def _datagram(self, i: int, data: bytes, t: float) -> None:
        k, n, want, sysid = 0, len(data), self.WANT, self.fleet.instance(i) + 1
        while k + 8 <= n:
            if data[k] == 0xFD:
                end = k + 12 + data[k + 1] + (13 if data[k + 2] & 1 else 0)
                msgid, src = data[k + 7] | data[k + 8] << 8 | data[k + 9] << 16, data[k + 5]
            elif data[k] == 0xFE:
                end = k + 8 + data[k + 1]
                msgid, src = data[k + 5], data[k + 3]
            else:
                return
            if msgid in want and src == sysid:
                try:
                    msgs = self.mav[i].parse_buffer(data[k:end]) or []
                except Exception:
                    msgs = []
                for m in msgs:
                    self._on(i, m, t)
            k = end

    def _on(self, i: int, m, t: float) -> None:
        v = self.v[i]
        typ = m.get_type()
        if m.get_srcComponent() != 1:
            return
        if typ == "HEARTBEAT":
            v.heartbeat_t = t
            mode, armed = mode_name(m.custom_mode), bool(m.base_mode & 128)
            if mode != v.mode:
                v.changes.append((t, "mode", mode))
                v.mode = mode
            if armed != v.armed:
                v.changes.append((t, "armed", armed))
                v.armed = armed
        elif typ == "SYS_STATUS":
            # PX4 sets the prearm bit in `health` only (never in `present`): "can arm in the
            # current mode" (src/modules/mavlink/streams/SYS_STATUS.hpp)
            v.prearm_ok = bool(m.onboard_control_sensors_health & PREARM_BIT)
        elif typ == "EXTENDED_SYS_STATE":
            if m.landed_state != v.landed_state:
                v.changes.append((t, "landed", m.landed_state))
                v.landed_state = m.landed_state
        elif typ == "LOCAL_POSITION_NED":
            v.ned, v.ned_t = (m.x, m.y, m.z), t
        elif typ == "GPS_GLOBAL_ORIGIN":
            v.origin = v.origin or bool(m.latitude or m.longitude)
        elif typ == "HOME_POSITION":
            v.home = v.home or bool(m.latitude or m.longitude)
        elif typ == "STATUSTEXT":
            v.text.append((t, m.text))
        elif typ == "COMMAND_ACK":
            self.acks[i][m.command] = (m.result, t)
        elif typ == "PARAM_VALUE":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            value = m.param_value
            if m.param_type in (1, 2, 3, 4, 5, 6):  # PX4 sends integers bytewise in the float
                value = struct.unpack("<i", struct.pack("<f", value))[0]
            self.params[i][name.rstrip("\x00")] = value

    def wait(self, cond, timeout: float, request_origin: bool = False) -> bool:
        """Poll until ``cond()`` or ``timeout`` [s]; returns ``cond()``."""
        end = time.monotonic() + timeout
        while True:
            self.poll(request_origin)
            if cond():
                return True
            if time.monotonic() > end:
                return bool(cond())
            time.sleep(0.01)

    def command(self, i: int, command: int, *params: float, timeout: float = 3.0) -> int | None:
        """COMMAND_LONG to instance ``first + i``, re-sent every 0.5 s until acknowledged;
        the MAV_RESULT or None."""
        mav, sysid = self.mav[i], self.fleet.instance(i) + 1
        p = list(params) + [0.0] * (7 - len(params))
        t0 = time.monotonic()
        self.acks[i].pop(command, None)
        while time.monotonic() - t0 < timeout:
            self.send(i, mav.command_long_encode(sysid, 1, command, 0, *p))
            if self.wait(lambda: command in self.acks[i], 0.5):
                return self.acks[i][command][0]
        return None

    def param(self, i: int, name: str, timeout: float = 3.0):
        """PX4 parameter ``name`` of instance ``first + i`` (PARAM_REQUEST_READ), or None."""
        mav, sysid = self.mav[i], self.fleet.instance(i) + 1
        self.params[i].pop(name, None)
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            self.send(i, mav.param_request_read_encode(sysid, 1, name.encode(), -1))
            if self.wait(lambda: name in self.params[i], 0.5):
                return self.params[i][name]
        return None

    def safe(self, i: int) -> bool:
        """Instance i on the ground and disarmed."""
        v = self.v[i]
        return v.armed is False and v.landed_state == ON_GROUND


# ---------------------------------------------------------------------------- mission flights
@dataclass
class Flight:
    """A finished ``fleetctl run``: exit code, summary.json (None if not written), record.jsonl
    lines, the process output (stdout and stderr together), the output directory, wall time."""

    rc: int
    summary: dict | None
    record: list
    output: str
    out: Path
    wall_s: float

    @property
    def events(self) -> list:
        return [] if self.summary is None else self.summary.get("events", [])

    def event(self, what: str):
        """The first event named ``what`` (summary.json), or None."""
        return next((e for e in self.events if e["what"] == what), None)

    def ticks(self) -> list:
        return [r for r in self.record if r.get("kind") == "tick"]


def run_command(fleet: Px4Fleet | None, mission: Path, out: Path, *, duration: float | None = None, args=()) -> list:
    """The ``fleetctl run`` command line (no figures); ``fleet`` None: no ``--connect`` (fleetctl starts its
    bundled mock with the mission's fleet: the same flight on the stand-in, for comparison)."""
    # --no-figures: drawing them takes seconds after the landing and is tested elsewhere
    cmd = [sys.executable, "-m", "fleetctl", "run", str(mission), "--out", str(out), "--live", "plain", "--wait", "30",
           "--no-figures"]
    if fleet is not None:
        cmd += ["--connect", fleet.connect]
    if duration is not None:
        cmd += ["--duration", f"{duration:g}"]
    return cmd + list(args)


class RunningMission:
    """``fleetctl run`` in flight (subprocess). Its output is read as it comes, each line
    time-stamped (``lines``: (time.monotonic(), line)) and copied to ``OUT.output.txt`` beside
    the output directory; :meth:`wait` returns the :class:`Flight`."""

    def __init__(self, fleet: Px4Fleet | None, mission: Path, out: Path, *, duration=None, args=()):
        self.out = Path(out).resolve()
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.t0 = time.monotonic()
        self.lines: list = []
        self._file = open(self.out.parent / f"{self.out.name}.output.txt", "w")
        self.proc = subprocess.Popen(run_command(fleet, Path(mission).resolve(), self.out, duration=duration, args=args),
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"), cwd=str(REPO))
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip("\n")))
            self._file.write(line)
            self._file.flush()

    def output(self) -> str:
        return "\n".join(line for _, line in list(self.lines))

    def line_time(self, text: str) -> float | None:
        """time.monotonic() when the first output line containing ``text`` arrived, or None."""
        return next((t for t, line in list(self.lines) if text in line), None)

    def wait_for_line(self, text: str, timeout: float) -> float:
        """Block until an output line contains ``text``; returns its arrival time
        (time.monotonic()). AssertionError with the output's tail if fleetctl exits first or
        the timeout passes."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            t = self.line_time(text)
            if t is not None:
                return t
            if self.proc.poll() is not None:
                self._reader.join(5)
                t = self.line_time(text)
                if t is not None:
                    return t
                raise AssertionError(f"fleetctl exited ({self.proc.returncode}) before {text!r}:\n{self.output()[-3000:]}")
            time.sleep(0.02)
        raise AssertionError(f"no {text!r} within {timeout:g} s:\n{self.output()[-3000:]}")

    def signal(self, sig: int) -> float:
        """Send ``sig`` to fleetctl; returns time.monotonic() just after."""
        self.proc.send_signal(sig)
        return time.monotonic()

    def wait(self, timeout: float) -> Flight:
        """Wait (``timeout`` [s] wall from now) for fleetctl to exit. If it does not, SIGINT
        (it lands what flies), then SIGKILL, and AssertionError with the output's tail."""
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            raise AssertionError(f"fleetctl run did not finish within {timeout:g} s:\n{self.output()[-3000:]}")
        self._reader.join(10)
        self._file.close()
        return read_flight(self.out, self.proc.returncode, self.output(), time.monotonic() - self.t0)

    def stop(self, grace: float = 60.0) -> None:
        """Make sure fleetctl is gone: SIGINT (land), then SIGKILL after ``grace`` s."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(grace)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(5)
        if not self._file.closed:
            self._file.close()


def read_flight(out: Path, rc: int, output: str, wall_s: float) -> Flight:
    s = out / "summary.json"
    r = out / "record.jsonl"
    summary = json.loads(s.read_text()) if s.exists() else None
    record = [json.loads(line) for line in r.read_text().splitlines() if line.strip()] if r.exists() else []
    return Flight(rc, summary, record, output, out, wall_s)


def start_mission(fleet: Px4Fleet | None, mission: Path, out: Path, *, duration: float | None = None,
                  args=()) -> RunningMission:
    """Start ``fleetctl run MISSION --connect px4-sitl:N@PORT --out OUT`` against ``fleet``
    (None: on the bundled mock)."""
    return RunningMission(fleet, mission, out, duration=duration, args=args)


def fly_mission(fleet: Px4Fleet | None, mission: Path, out: Path, *, duration: float | None = None, args=(),
                timeout: float = 300.0) -> Flight:
    """Fly ``mission`` on ``fleet`` (None: the bundled mock) to the end (``timeout`` [s] wall
    for the whole run)."""
    return start_mission(fleet, mission, out, duration=duration, args=args).wait(timeout)


def _f(x, spec=".2f") -> str:
    return "-" if x is None else format(x, spec)


def flight_line(f: Flight) -> str:
    """One line per run: exit, separation, edges lost, connectivity, final spreads, ideal
    distance, loop figures, wall time."""
    s = f.summary
    if s is None:
        return f"rc={f.rc} (no summary.json) wall={f.wall_s:.0f}s"
    ideal = s.get("ideal") or {}
    loop = s.get("loop") or {}
    return (f"rc={f.rc} exit={s['exit']} ended_by={s.get('ended_by') or '-'} t={_f(s['duration_s'], '.1f')}s "
            f"min_sep_phys={_f(s['min_physical_separation'])} min_pair={_f(s['min_pair_distance'])} "
            f"edges_lost={s['edges_lost']} connected={s['connected_throughout']} "
            f"vspread={_f(s['final_velocity_spread'])} pspread={_f(s['final_position_spread'])} "
            f"ideal_rms={_f(ideal.get('distance_rms_m'))} ideal_max={_f(ideal.get('distance_max_m'))} "
            f"late={loop.get('late_setpoints')} p99={_f(loop.get('tick_latency_ms_p99'), '.1f')}ms "
            f"lost={s['lost_vehicles']} wall={f.wall_s:.0f}s"
            + (f" msg={s['message']!r}" if s.get("message") else ""))


def tlog_heartbeats(path: Path) -> dict:
    """{sysid: [(t [s, epoch], mode, armed)]} of every autopilot HEARTBEAT in a tlog."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path))
    out: dict = {}
    while True:
        msg = m.recv_match(type="HEARTBEAT")
        if msg is None:
            break
        if msg.get_srcComponent() == 1 and msg.autopilot == 12:
            out.setdefault(msg.get_srcSystem(), []).append((msg._timestamp, mode_name(msg.custom_mode),
                                                             bool(msg.base_mode & 128)))
    return out


def default_workdir(first: int) -> Path:
    """A fixed per-user directory per first instance, so a later run can stop what a killed
    run left behind (``stop`` only stops the px4 processes it started)."""
    return Path(tempfile.gettempdir()) / f"fleetctl-px4-{os.getuid()}" / f"from-{first}"
