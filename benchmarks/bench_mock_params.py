"""What do PX4's ~900 parameters cost the mock, per vehicle and when every vehicle downloads them?

1. Memory: the parameter store of a fleet of N vehicles (shared per-airframe arrays, overrides
   per vehicle) and the per-vehicle arrays the commander and the list streams keep.
2. CPU of the list stream alone: ``ParamStreams.tick`` for N vehicles that all asked for the
   list at once (real Outbox, real MAVLink bytes, datagrams discarded): CPU per PARAM_VALUE and
   per full list, and the cost of an idle tick.
3. The whole loop: a MockFleet of N quadrotors running free (``speed=inf``) with telemetry, first
   idle, then while a ground station has sent PARAM_REQUEST_LIST to every vehicle: simulated
   seconds per CPU second of the loop thread, and how many PARAM_VALUE came back.

Usage: ``python benchmarks/bench_mock_params.py [--n 200] [--seconds 3]``
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import threading
import time
import tracemalloc

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from sitl_mock import MockConfig, MockFleet  # noqa: E402
from sitl_mock.autopilot.params import ParamStore, load_table  # noqa: E402
from sitl_mock.endpoint.packer import Outbox  # noqa: E402
from sitl_mock.endpoint.params import ParamStreams  # noqa: E402


def memory(n: int) -> None:
    kinds = np.r_[np.zeros(n - n // 5, int), np.ones(n // 5, int)]
    s = ParamStore(kinds, 1 + np.arange(n) % 240)
    nb = s.nbytes()
    tracemalloc.start()
    load_table.cache_clear()
    a = tracemalloc.get_traced_memory()[0]
    load_table("quad"), load_table("rover")
    table = tracemalloc.get_traced_memory()[0] - a
    tracemalloc.stop()
    live = 12 * 8  # Autopilot's mirrored live parameters, float64 each
    cursors = 2 * 8  # one list cursor per link
    print(f"memory: both airframe tables {table / 1e6:.2f} MB once per process, fleet views "
          f"{nb['shared'] / 1e3:.0f} kB per fleet whatever N, overrides {nb['overrides']} entries; "
          f"per vehicle {live + cursors} B of arrays ({live} live parameters, {cursors} list cursors) "
          f"+ a dict entry per PARAM_SET-changed parameter")


def stream_cpu(n: int) -> None:
    s = ParamStore(np.zeros(n, int), 1 + np.arange(n) % 240)
    ob = Outbox(s.sysid.astype(np.uint8))
    datagrams = [0]

    def flush(rows):
        for r in rows:
            ob.take(int(r))
            datagrams[0] += 1

    ob.on_full = flush
    ps = ParamStreams(n, s, ob)
    muted = np.zeros(n, dtype=bool)
    for _ in range(3):  # warm-up (numba kernel already compiled in the package cache)
        ps.request_list(0)
        ps.tick(0.0, muted)
        ps.stop(0)
    ps.next_t = -np.inf
    for i in range(n):
        ps.request_list(i)
    sent0 = ps.sent
    t, ticks = 0.0, 0
    c0 = time.process_time()
    while ps.active:
        ps.tick(t, muted)
        flush(np.flatnonzero(ob.fill))
        t += 0.01
        ticks += 1
    c1 = time.process_time()
    msgs = ps.sent - sent0 + n  # + the hashes
    k0 = time.process_time()
    for _ in range(10000):
        ps.tick(t, muted)
    k1 = time.process_time()
    print(f"stream: {n} full lists ({msgs} PARAM_VALUE, {datagrams[0]} datagrams) in {t:.2f} s sim, "
          f"{(c1 - c0) * 1e3:.0f} ms CPU = {(c1 - c0) / msgs * 1e6:.2f} us per PARAM_VALUE, "
          f"{(c1 - c0) / n * 1e3:.2f} ms per list; idle tick {(k1 - k0) / 10000 * 1e6:.2f} us")


def loop(n: int, seconds: float) -> None:
    cfg = MockConfig(n_quads=n, speed=float("inf"), bind_host="127.0.0.1").with_free_ports()
    with MockFleet(cfg) as f:
        gs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
        gs.bind(("127.0.0.1", 0))
        gs.settimeout(0.2)
        got = [0, 0]
        stop = threading.Event()

        def reader():  # drains what the vehicles send us (telemetry too, once they heard us)
            while not stop.is_set():
                try:
                    d = gs.recv(65536)
                except socket.timeout:
                    continue
                got[0] += 1
                got[1] += len(d)

        th = threading.Thread(target=reader, daemon=True)
        th.start()
        while f.t < 1.0:
            time.sleep(0.05)
        tid = f._thread.native_id

        def cpu():
            with open(f"/proc/self/task/{tid}/stat") as fh:
                parts = fh.read().rsplit(")", 1)[1].split()
            return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")

        s0, c0 = f.t, cpu()
        time.sleep(seconds)
        idle = (f.t - s0) / max(cpu() - c0, 1e-9)
        from pymavlink.dialects.v20 import common as mavlink
        mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        ps = f.param_streams["api"]
        sent0 = ps.sent
        s0, c0 = f.t, cpu()
        for i in range(n):
            gs.sendto(mav.param_request_list_encode(cfg.sysid(i), 1).pack(mav), ("127.0.0.1", cfg.local_base_port + i))
        end = time.monotonic() + 120
        while (ps.sent - sent0 < n * 908 or ps.active) and time.monotonic() < end:
            time.sleep(0.01)
        s1, c1 = f.t, cpu()
        stop.set()
        th.join(2)
        print(f"loop: {n} quads, free-running: {idle:.2f} sim s per CPU s idle; all {n} lists "
              f"({ps.sent - sent0} PARAM_VALUE) served in {s1 - s0:.2f} s sim at "
              f"{(s1 - s0) / max(c1 - c0, 1e-9):.2f} sim s per CPU s; {got[0]} datagrams "
              f"({got[1] / 1e6:.1f} MB) reached the ground station socket")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seconds", type=float, default=3.0)
    a = ap.parse_args()
    memory(a.n)
    stream_cpu(a.n)
    loop(a.n, a.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
