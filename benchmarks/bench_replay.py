"""Replay throughput on a large tlog, beside pymavlink's ``mavutil`` reader in the same run.

    python benchmarks/bench_replay.py [--messages 1000000] [--vehicles 5] [--keep]

Writes (once, cached under benchmarks/out/) a synthetic fleet tlog of at least ``--messages``
MAVLink packets (:func:`fleetctl.logs.synth.write_synthetic_tlog`: HEARTBEAT, ATTITUDE,
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, SYS_STATUS, VFR_HUD per vehicle, setpoints from a
ground station), then times on the same file:

1. baseline: ``mavutil.mavlink_connection(path)`` + ``recv_match()`` until the end (every
   message decoded, as pymavlink replays a tlog);
2. ``TlogReader`` alone (framing + CRC of every packet, decoding of the replay messages);
3. the whole ``fleetctl replay`` pipeline without figures: both passes, origins, per-vehicle
   statistics and fleet metrics on a 10 Hz time base (min separation, λ2, velocity spread);
4. the peak RSS of a replay process on this file and on a 10x shorter one (bounded memory).

Prints messages per second for each and the ratio to mavutil; ``--json FILE`` saves them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


CPU: dict = {}  # process CPU seconds per benchmark (less sensitive to a loaded machine)


def make_log(path: Path, messages: int, vehicles: int) -> int:
    from fleetctl.logs.synth import write_synthetic_tlog

    per_s = vehicles * (1 + 50 + 30 + 10 + 5 + 10 + 20) + 1
    duration = messages / per_s * 1.01 + 5
    tr = write_synthetic_tlog(path, n_vehicles=vehicles, duration=duration, radius=30.0, omega=0.05)
    return tr.n_messages


def bench_mavutil(path: Path) -> tuple[int, float]:
    from pymavlink import mavutil

    t = time.perf_counter()
    c = time.process_time()
    m = mavutil.mavlink_connection(str(path))
    n = 0
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        n += 1
    CPU["mavutil"] = time.process_time() - c
    return n, time.perf_counter() - t


def bench_reader(path: Path) -> tuple[int, float]:
    from fleetctl.logs.tlog_reader import TlogReader

    t = time.perf_counter()
    c = time.process_time()
    r = TlogReader(path)
    n = 0
    for b in r.batches():
        n += len(b)
    CPU["reader"] = time.process_time() - c
    return n, time.perf_counter() - t


def bench_replay(path: Path) -> tuple[int, float, dict]:
    from fleetctl.logs.replay import replay

    t = time.perf_counter()
    c = time.process_time()
    res = replay(path, out=None, radius=5.0, tick_dt=0.1, figures=False)
    dt = time.perf_counter() - t
    CPU["replay"] = time.process_time() - c
    return res.summary["skipped"]["packets_ok"], dt, res.summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=1_000_000)
    ap.add_argument("--vehicles", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    out = HERE / "out"
    out.mkdir(exist_ok=True)
    path = out / f"bench_{args.vehicles}v_{args.messages}.tlog"
    if not path.exists():
        t = time.perf_counter()
        n = make_log(path, args.messages, args.vehicles)
        print(f"wrote {path.name}: {n} messages, {path.stat().st_size / 1e6:.1f} MB in {time.perf_counter() - t:.0f} s")
    # warm the numba cache (compile once; cached on disk afterwards) on a small file
    small = out / "bench_warm.tlog"
    if not small.exists():
        make_log(small, 2000, 2)
    bench_reader(small)
    bench_replay(small)
    results = {"file": path.name, "bytes": path.stat().st_size, "machine": platform.processor() or platform.machine(),
               "cpus": os.cpu_count()}
    n_m, t_m = bench_mavutil(path)
    results["mavutil"] = {"messages": n_m, "s": t_m, "msg_per_s": n_m / t_m}
    n_r, t_r = bench_reader(path)
    results["reader"] = {"messages": n_r, "s": t_r, "msg_per_s": n_r / t_r}
    n_p, t_p, s = bench_replay(path)
    results["replay"] = {"messages": n_p, "s": t_p, "msg_per_s": n_p / t_p,
                         "ticks": s.get("ticks"), "vehicles": s.get("n_vehicles")}
    # peak memory of a replay process on this file vs on a 10x shorter one (streaming)
    results["peak_rss_mb"] = {}
    short = out / f"bench_{args.vehicles}v_{args.messages // 10}.tlog"
    if not short.exists():
        make_log(short, args.messages // 10, args.vehicles)
    for f in (short, path):
        code = ("import resource, sys; sys.path.insert(0, %r); from fleetctl.logs.replay import replay; "
                "replay(%r, radius=5.0, figures=False); "
                "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)") % (str(HERE.parent), str(f))
        rss_kb = int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()[-1])
        results["peak_rss_mb"][f.name] = rss_kb / 1024
    for key in ("mavutil", "reader", "replay"):
        results[key]["cpu_s"] = CPU[key]
        results[key]["msg_per_cpu_s"] = results[key]["messages"] / CPU[key]
    print(f"{'':28s} {'messages':>10s} {'time [s]':>9s} {'msg/s':>12s} {'vs mavutil':>10s} {'CPU [s]':>8s} {'msg/CPU-s':>12s}")
    for key, label in (("mavutil", "pymavlink mavutil"), ("reader", "fleetctl TlogReader"),
                       ("replay", "fleetctl replay (+metrics)")):
        r = results[key]
        print(f"{label:28s} {r['messages']:>10d} {r['s']:>9.2f} {r['msg_per_s']:>12,.0f} "
              f"{r['msg_per_s'] / results['mavutil']['msg_per_s']:>9.1f}x {r['cpu_s']:>8.2f} {r['msg_per_cpu_s']:>12,.0f}")
    for name, mb in results["peak_rss_mb"].items():
        print(f"peak RSS of a replay process on {name} ({(out / name).stat().st_size / 1e6:.1f} MB): {mb:.0f} MB")
    if n_m != n_r:
        print(f"note: message counts differ (mavutil {n_m}, fleetctl {n_r})")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
