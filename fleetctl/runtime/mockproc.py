"""Start the bundled PX4 stand-in (``python -m sitl_mock``) as a subprocess for ``fleetctl run``.

fleetctl never imports ``sitl_mock``: it is run as a separate process and reached over UDP, as
a PX4 SITL would be. Ports: PX4's layout (API 14540+i, GCS 14550, locals 14580+i / 18570+i)
when all of it is free, otherwise a free range found by binding (so runs and tests can go in
parallel). Sockets bind 127.0.0.1.

Several MAVLink networks (:func:`start_mock_networks`): one mock process per network, each
with its own free port range and system ids 1..n (at most 254), as separate PX4 SITL
networks would be; :class:`MockGroup` stops them together.
"""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import threading
from collections import deque
from dataclasses import dataclass

from fleetctl.errors import LinkError

DEFAULT_HOME = (47.397742, 8.545594, 488.0)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


def _free(ports) -> bool:
    socks = []
    try:
        for p in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("127.0.0.1", p))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def choose_ports(n: int, px4_layout: bool = True) -> dict:
    """Port layout for n vehicles: {api_base, local_base, gcs, gcs_local_base}, all free now.

    PX4 SITL's layout when it is free (so a ground station on 14550 sees the mock as it would
    PX4), else a random free range. ``FLEETCTL_MOCK_PORTS=any`` skips PX4's layout: for machines
    where PX4 SITL instances may start at any moment (the test suite flies both side by side)."""
    px4 = {"api_base": 14540, "local_base": 14580, "gcs": 14550, "gcs_local_base": 18570}
    if px4_layout and n <= 10 and os.environ.get("FLEETCTL_MOCK_PORTS", "").lower() != "any" and _free(list(range(14540, 14540 + n)) + list(range(14580, 14580 + n))
                         + [14550] + list(range(18570, 18570 + n))):
        return px4
    for _ in range(300):
        base = random.randrange(20000, 60000 - 4 * (n + 2))
        lay = {"api_base": base, "gcs": base + n + 1, "local_base": base + n + 2, "gcs_local_base": base + 2 * n + 2}
        if _free(range(base, base + 3 * n + 2)):
            return lay
    raise LinkError("no free UDP port range for the mock")


@dataclass
class MockProcess:
    """A running ``python -m sitl_mock``. ``urls`` are the udpin links to its vehicles."""

    proc: subprocess.Popen
    urls: list
    home: tuple
    speed: float
    lines: deque

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> None:
        if self.proc.poll() is not None:
            return
        try:
            self.proc.send_signal(signal.SIGINT)
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(2)


BIND_ATTEMPTS = 3   # port layouts tried when another process takes a chosen port first


def start_mock(n: int, spawn_enu, *, speed: float = 1.0, home=DEFAULT_HOME, params: dict | None = None,
               extra_args=(), signing_key_file: str | None = None, timeout: float = 30.0,
               rovers: int = 0, sysid_wrap: int | None = None) -> MockProcess:
    """Start the mock with ``n`` quads (+ ``rovers``) spawned at ``spawn_enu`` ((n, 3) ENU m from
    ``home``), wait until every vehicle's sockets are bound, return the handle.

    The ports are found free and then bound by the mock, so another process can take one in
    between (the suite starts many mocks at once): when the mock says it cannot bind, a new
    random layout is tried, :data:`BIND_ATTEMPTS` in all; any other failure is reported at once."""
    for attempt in range(BIND_ATTEMPTS):
        try:
            return _start_once(choose_ports(n + rovers, px4_layout=attempt == 0), n, spawn_enu, speed=speed,
                               home=home, params=params, extra_args=extra_args,
                               signing_key_file=signing_key_file, timeout=timeout, rovers=rovers,
                               sysid_wrap=sysid_wrap)
        except LinkError as e:
            if "cannot bind" not in str(e) or attempt == BIND_ATTEMPTS - 1:
                raise
    raise AssertionError("unreachable")  # pragma: no cover


def _start_once(lay: dict, n: int, spawn_enu, *, speed, home, params, extra_args, signing_key_file, timeout,
                rovers, sysid_wrap) -> MockProcess:
    spawn = ";".join(",".join(f"{float(c):.4f}" for c in row) for row in spawn_enu)
    cmd = [sys.executable, "-m", "sitl_mock", "--vehicles", str(n), "--rovers", str(rovers),
           "--spawn", spawn, "--speed", repr(float(speed)),
           "--api-base-port", str(lay["api_base"]), "--local-base-port", str(lay["local_base"]),
           "--gcs-port", str(lay["gcs"]), "--gcs-local-base-port", str(lay["gcs_local_base"]),
           "--bind", "127.0.0.1", "--home", ",".join(repr(float(x)) for x in home)]
    if sysid_wrap is not None:
        cmd += ["--sysid-wrap", str(int(sysid_wrap))]
    for k, v in (params or {}).items():
        cmd += ["--param", f"{k}={v}"]
    if signing_key_file:
        cmd += ["--signing-key", signing_key_file]
    cmd += list(extra_args)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        # own session: a terminal Ctrl-C reaches fleetctl only (it lands the fleet, then stops
        # the mock); PR_SET_PDEATHSIG: the mock ends if fleetctl is killed outright
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                                start_new_session=True, preexec_fn=_die_with_parent)
    except OSError as e:
        raise LinkError(f"cannot start the mock ({cmd[0]} -m sitl_mock): {e.strerror}") from None
    lines: deque = deque(maxlen=200)
    bound = []
    ready = threading.Event()

    def reader():
        for line in proc.stdout:
            line = line.rstrip("\n")
            lines.append(line)
            if line.startswith("vehicle "):
                bound.append(line)
                if len(bound) >= n + rovers:
                    ready.set()
        ready.set()

    threading.Thread(target=reader, daemon=True).start()
    ready.wait(timeout)
    if proc.poll() is not None or len(bound) < n + rovers:
        last = next((l for l in reversed(lines) if l.strip()), "no output")
        try:
            proc.kill()
        except OSError:  # pragma: no cover
            pass
        raise LinkError(f"the mock did not start ({len(bound)}/{n + rovers} vehicles bound): {last}")
    api = []
    for i in range(n + rovers):
        p = lay["api_base"] + i
        if lay["api_base"] <= lay["gcs"] <= p:
            p += 1
        api.append(f"udpin://127.0.0.1:{p}")
    return MockProcess(proc, api, tuple(home), float(speed), lines)


@dataclass
class MockGroup:
    """Several mock processes, one per MAVLink network (:func:`start_mock_networks`):
    ``procs[k]`` serves network ``names[k]``; ``urls[k]`` are its udpin links."""

    procs: list
    names: list
    home: tuple
    speed: float

    @property
    def urls(self) -> list:
        return [u for p in self.procs for u in p.urls]

    @property
    def lines(self):
        return [l for p in self.procs for l in p.lines]

    def alive(self) -> bool:
        return all(p.alive() for p in self.procs)

    def stop(self, timeout: float = 5.0) -> None:
        for p in self.procs:
            p.stop(timeout)


def split_networks(n: int, k: int) -> list[int]:
    """Sizes of ``k`` near-equal networks of ``n`` vehicles in total (the first ones larger)."""
    return [n // k + (1 if j < n % k else 0) for j in range(k)]


def start_mock_networks(n: int, spawn_enu, networks: int, *, rovers: int = 0, args_for=lambda k: (),
                        **kw) -> MockGroup:
    """``networks`` mock processes for ``n`` quads + ``rovers`` (spawned at ``spawn_enu``,
    quads first, as :func:`start_mock`), split in order into near-equal networks ``net1``,
    ``net2``, ...; each with system ids 1..size. ``args_for(k)``: the extra arguments of the
    k-th process (e.g. its estimator seed). Stops what it started if one fails."""
    import numpy as np

    total = n + rovers
    sizes = split_networks(total, networks)
    if min(sizes) < 1:
        raise LinkError(f"--mock-networks {networks}: more networks than the fleet's {total} vehicles")
    if max(sizes) > 254:
        raise LinkError(f"--mock-networks {networks}: {max(sizes)} vehicles on one network, at most 254")
    spawn = np.asarray(spawn_enu, float).reshape(total, 3)
    procs, start = [], 0
    try:
        for k, size in enumerate(sizes):
            nq = max(0, min(size, n - start))
            procs.append(start_mock(nq, spawn[start:start + size], rovers=size - nq, sysid_wrap=254,
                                    extra_args=list(args_for(k)), **kw))
            start += size
    except Exception:
        for p in procs:
            p.stop()
        raise
    return MockGroup(procs, [f"net{k + 1}" for k in range(networks)], procs[0].home, procs[0].speed)
