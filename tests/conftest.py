"""Shared test helpers.

* ``free_udp_ports(n)`` / the ``udp_ports`` fixture: n distinct free UDP ports on 127.0.0.1,
  found by binding port 0, so tests never use fixed defaults (14540, 14550, ...) and can run in
  parallel under pytest-xdist. The sockets are closed before returning; ports are handed out
  at most once per process and are spread per xdist worker to keep races unlikely.
* ``mission_dict`` fixture: a small valid mission as a dict (copy per test), to derive bad
  missions from.
* ``REPO`` / ``MISSIONS``: paths of the checkout and of ``missions/``.
* ``px4`` fixture: real PX4 SITL fleets (``tests/px4sitl.py``), see the section at the end.
"""

from __future__ import annotations

import atexit
import copy
import os
import socket
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"

_handed_out: set[int] = set()

# A bundled mock started by `fleetctl run` without --connect takes PX4 SITL's fixed ports when
# they are free; the PX4 tests boot instances on those ports on another worker at any moment, so
# the suite's mocks always take a random free range (subprocesses inherit this).
os.environ["FLEETCTL_MOCK_PORTS"] = "any"


def free_udp_ports(n: int = 1, consecutive: bool = False) -> list[int]:
    """Return ``n`` free UDP ports on 127.0.0.1 (consecutive if asked).

    Ports are discovered by binding port 0 (the kernel picks a free one). For a consecutive
    range the first port is discovered that way and the following ones are checked by binding.
    A port is never returned twice in one test process.
    """
    for _attempt in range(200):
        socks = []
        try:
            if consecutive:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.bind(("127.0.0.1", 0))
                base = s.getsockname()[1]
                socks.append(s)
                if base + n > 65535:
                    continue
                ports = [base]
                for k in range(1, n):
                    t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    socks.append(t)
                    t.bind(("127.0.0.1", base + k))
                    ports.append(base + k)
            else:
                ports = []
                while len(ports) < n:
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    s.bind(("127.0.0.1", 0))
                    socks.append(s)
                    ports.append(s.getsockname()[1])
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        if len(set(ports)) == n and not (set(ports) & _handed_out):
            _handed_out.update(ports)
            return ports
    raise RuntimeError(f"could not find {n} free UDP ports")


@pytest.fixture
def udp_ports():
    """Callable fixture: ``udp_ports(n, consecutive=False) -> list[int]`` of free UDP ports."""
    return free_udp_ports


_MISSION = {
    "name": "tiny",
    "law": "consensus-digraph",
    "dim": 2,
    "duration": 1.0,
    "dt": 0.01,
    "seed": 3,
    "agents": {
        "count": 3,
        "mass": [1.0, 2.0, 3.0],
        "initial": {
            "position": [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
            "velocity": [[0.0, 0.0], [0.1, 0.0], [0.0, -0.1]],
        },
    },
    "graph": {"edges": [[1, 2], [2, 3], [3, 1]]},
    "gains": {"kappa1": 1.0, "kappa2": 2.0},
}


@pytest.fixture
def mission_dict():
    """A small valid consensus-digraph mission as a fresh dict."""
    return copy.deepcopy(_MISSION)


@pytest.fixture(autouse=True)
def _sigint_restored(request):
    """Every test leaves this process's SIGINT as Python starts it (KeyboardInterrupt, not
    ignored, not blocked): children inherit an ignored or blocked SIGINT across exec, and a
    subprocess started by a later test would then ignore Ctrl-C. A test that changes it is
    named in a warning, and the disposition restored."""
    import signal
    import warnings

    yield
    h = signal.getsignal(signal.SIGINT)
    blocked = signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, [])
    if h is not signal.default_int_handler or blocked:
        warnings.warn(f"{request.node.nodeid} left SIGINT {'blocked' if blocked else h}; restored")
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])


def worker_id() -> str:
    return os.environ.get("PYTEST_XDIST_WORKER", "gw0")


# ---------------------------------------------------------------------------- PX4 SITL
# Real PX4 (tests/px4sitl.py). Every PX4 test is marked ``px4`` and ``xdist_group("px4")``
# (pyproject's ``--dist loadgroup`` puts them all on one worker: instances use fixed ports).
# Without ../shared/px4-sitl they fail with one line; FLEETCTL_PX4=off skips them.
# FLEETCTL_PX4_FIRST (default 0) is the first PX4 instance the suite uses.

_REPORTS = pytest.StashKey[dict]()

# Flights against the wall clock: real PX4 SITL, and the mock's vehicles, agents and radios in
# their own processes and threads. On a shared 2-core machine (CI: two xdist workers, one of
# them flying PX4) their timing is not the test's to control, so each is retried once
# (pytest-rerunfailures): a retry shows as "R" and "N rerun" in pytest's summary, and a
# failure that repeats fails the suite. Every other test runs once.
REALTIME_MODULES = frozenset({
    "test_agent_e2e", "test_agent_px4", "test_px4_flights", "test_px4_safety", "test_px4_vs_mock",
    "test_run_e2e", "test_run_rovers", "test_run_safety", "test_run_failures", "test_run_networks",
    "test_run_watch_e2e", "test_mock_offboard", "test_mock_faults", "test_mock_mavsdk",
    "test_replay_stream", "test_replay_mock",
})


def pytest_collection_modifyitems(config, items):
    for item in items:
        mod = getattr(item, "module", None)
        if item.get_closest_marker("px4") or (mod is not None and mod.__name__ in REALTIME_MODULES):
            item.add_marker(pytest.mark.flaky(reruns=1))


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    rep = yield
    item.stash.setdefault(_REPORTS, {})[rep.when] = rep
    return rep


class Px4Fleets:
    """At most one booted PX4 fleet at a time, reused by the next test that asks for the same
    :class:`~px4sitl.FleetSpec` (size, tuning, parameters) while it is healthy: every instance
    alive, disarmed, on the ground and armable again (PX4 re-arms after landing). A fleet a test
    killed an instance of, or that was in use when a test failed, is restarted; so is one whose
    vehicles landed more than :attr:`FAR_M` from where they booted (a boot, 5-8 s, is quicker
    than flying back in layers at 2 m/s)."""

    FAR_M = 12.0

    def __init__(self, first: int):
        self.first = first
        self.current = None
        self.boots: list = []   # (spec description, seconds to ready)

    def get(self, n: int, tuning: str, params: dict | None):
        from px4sitl import FleetSpec, Px4Error, Px4Fleet, default_workdir

        spec = FleetSpec.make(n, tuning, params, self.first)
        f = self.current
        if f is not None and (f.spec != spec or f.dirty or not f.all_alive()):
            self.close()
        if self.current is not None:
            try:
                self.current.wait_ready(15.0)
                if self.current.max_offset_m() <= self.FAR_M:
                    return self.current
            except Px4Error:
                pass
            self.close()
        f = Px4Fleet(spec, default_workdir(self.first))
        f.dirty = False
        self.current = f
        f.start()
        self.boots.append((spec.describe(), round(f.boot_s, 2)))
        return f

    def close(self) -> None:
        if self.current is not None:
            self.current.stop()
            self.current = None


@pytest.fixture(scope="session")
def px4_fleets():
    """The session's :class:`Px4Fleets`; fails (one line) when PX4 SITL is missing, skips
    when FLEETCTL_PX4=off."""
    if os.environ.get("FLEETCTL_PX4", "").lower() in ("off", "0", "no"):
        pytest.skip("FLEETCTL_PX4=off: real PX4 SITL tests skipped")
    from px4sitl import px4_available

    why = px4_available()
    if why:
        pytest.fail(why, pytrace=False)
    fleets = Px4Fleets(int(os.environ.get("FLEETCTL_PX4_FIRST", "0")))
    atexit.register(fleets.close)  # also when the session dies without its teardown
    try:
        yield fleets
    finally:
        fleets.close()


@pytest.fixture
def px4(request, px4_fleets, tmp_path):
    """Callable: ``px4(n=3, tuning="tuned", params=None) -> Px4Fleet``, ready to fly (see
    :class:`Px4Fleets`). When the test fails, the fleet is stopped and its console logs and the
    ULogs written during the test are left in ``tmp_path/px4-logs``."""
    used = []
    since = time.time()

    def get(n: int = 3, tuning: str = "tuned", params: dict | None = None):
        f = px4_fleets.get(n, tuning, params)
        used.append(f)
        return f

    yield get
    reps = request.node.stash.get(_REPORTS, {})
    failed = any(r.failed for r in reps.values())
    for f in used:
        if failed or f.killed:
            f.dirty = True
        if failed:
            px4_fleets.close()   # stopped first: PX4 closes its ULog
            f.collect_logs(tmp_path / "px4-logs", since_wall=since)
