"""How many quadrotors does sitl_mock run in real time on one core?

For each fleet size N: a MockFleet with N quadrotors, 250 Hz physics, PX4's onboard (API link)
and normal (GCS link) telemetry rates, all telemetry going to a UDP sink process (pinned to the
other core, so its receive cost is not counted). The mock runs free (``speed=inf``) pinned to
core 0; we report

- ``rtf_cpu``: simulated seconds per CPU second of the mock process (the capacity of one core;
  >= 1 means the fleet runs in real time on one core even if the machine is otherwise idle),
- ``rtf_wall``: simulated seconds per wall second (lower when other jobs share the core),
- ``msgs/s``: MAVLink messages per second sent by the mock, per vehicle and total,
- ``sink``: datagrams the sink received (checks the telemetry really left the process).

Baseline in the same run: pymavlink's own encoder (``msg.pack``) for the same message mix,
messages per CPU second, i.e. what the telemetry alone would cost without the batched packer.

Each size is run once per estimator profile (``--estimators``, default ``tuned,ideal``): the
default EKF2-error model against exact states, in the same run.

Usage: ``python benchmarks/bench_mock_realtime.py [--sizes 50,100,200,300] [--seconds 6]
[--estimators tuned,ideal]``
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import selectors
import socket
import sys
import time


sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))


def _sink(ports: list[int], ready, stop, counts):
    try:
        os.sched_setaffinity(0, {1})
    except (AttributeError, OSError):
        pass
    sel = selectors.DefaultSelector()
    socks = []
    for p in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", p))
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ)
        socks.append(s)
    ready.set()
    n = 0
    nbytes = 0
    while not stop.is_set():
        for key, _ in sel.select(0.1):
            while True:
                try:
                    d = key.fileobj.recv(65536)
                except BlockingIOError:
                    break
                n += 1
                nbytes += len(d)
    counts[0] = n
    counts[1] = nbytes


def run_size(n: int, seconds: float, warmup: float = 3.0, estimator: str = "tuned") -> dict:
    from sitl_mock import MockConfig, MockFleet

    cfg = MockConfig(n_quads=n, speed=float("inf"), spacing=3.0, estimator=estimator).with_free_ports()
    ports = cfg.api_ports() + [cfg.gcs_port]
    ready, stop = mp.Event(), mp.Event()
    counts = mp.Array("d", 2)
    sink = mp.Process(target=_sink, args=(ports, ready, stop, counts), daemon=True)
    sink.start()
    ready.wait(20)
    fleet = MockFleet(cfg)
    fleet.start()
    time.sleep(warmup)
    t0, w0, c0 = fleet.t, time.monotonic(), time.process_time()
    p0 = fleet.counters()
    time.sleep(seconds)
    t1, w1, c1 = fleet.t, time.monotonic(), time.process_time()
    p1 = fleet.counters()
    fleet.stop()
    stop.set()
    sink.join(10)
    sim = t1 - t0
    pk = (p1["api.tx_packets"] + p1["gcs.tx_packets"]) - (p0["api.tx_packets"] + p0["gcs.tx_packets"])
    return {"n": n, "estimator": estimator, "rtf_cpu": sim / max(c1 - c0, 1e-9), "rtf_wall": sim / (w1 - w0),
            "msgs_per_s_per_vehicle": pk / max(sim, 1e-9) / n, "msgs_per_sim_s": pk / max(sim, 1e-9),
            "sink_datagrams": int(counts[0]), "error": repr(fleet.error) if fleet.error else None}


def baseline_pymavlink(n_msgs: int = 20000) -> float:
    """pymavlink encoder: messages per CPU second for the onboard mix (ATTITUDE-heavy)."""
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [mavlink.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03),
            mavlink.MAVLink_local_position_ned_message(1, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
            mavlink.MAVLink_global_position_int_message(1, 473977420, 85455940, 490000, 2000, 1, 2, 3, 9000),
            mavlink.MAVLink_attitude_quaternion_message(1, 1, 0, 0, 0, 0.1, 0.2, 0.3, [0, 0, 0, 0])]
    c0 = time.process_time()
    for k in range(n_msgs):
        msgs[k & 3].pack(mav)
    return n_msgs / (time.process_time() - c0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="50,100,200,300")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--estimators", default="tuned,ideal", help="estimator profiles to compare")
    args = ap.parse_args(argv)
    try:
        os.sched_setaffinity(0, {0})
    except (AttributeError, OSError):
        pass
    print(f"machine: {os.cpu_count()} CPUs; mock pinned to core 0, UDP sink on core 1")
    base = baseline_pymavlink()
    print(f"baseline: pymavlink msg.pack: {base:,.0f} messages per CPU second "
          f"(= {base / 355:,.0f} vehicles' onboard telemetry, encoding alone)")
    print(f"{'N':>5} {'estimator':>11} {'rtf_cpu':>8} {'rtf_wall':>8} {'msgs/s/veh':>10} {'msgs/s':>9} {'sink dgrams':>11}")
    for n, est in [(int(s), e) for s in args.sizes.split(",") for e in args.estimators.split(",")]:
        r = run_size(n, args.seconds, estimator=est)
        print(f"{r['n']:>5} {est:>11} {r['rtf_cpu']:>8.2f} {r['rtf_wall']:>8.2f} {r['msgs_per_s_per_vehicle']:>10.0f} "
              f"{r['msgs_per_sim_s']:>9.0f} {r['sink_datagrams']:>11}" + (f"  ERROR {r['error']}" if r["error"] else ""),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
