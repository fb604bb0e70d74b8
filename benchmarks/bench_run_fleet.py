"""Largest fleet for which ``fleetctl run`` holds its 20 Hz loop with p99 tick latency < 10 ms
while the mock runs on the same machine.

For each fleet size N: start ``python -m sitl_mock --vehicles N`` (a separate process, real
time, PX4 port layout on free ports), fly a flocking mission of N agents on a grid (spawned at
their mission positions, so no form-up) for ``--duration`` seconds with ``fleetctl run``
(in this process, live view off), and read the loop statistics of its summary:

* tick latency = wall time from the loop waking up (telemetry already drained while idle) to
  the last setpoint sent: drain + state + law + guard + monitors + N setpoints + record;
* loop rate = 1 / mean period on the run clock; jitter = period standard deviation.

Several MAVLink networks: ``--networks K`` splits every fleet over K mock processes (one
network each, system ids 1..n, ``fleetctl run --mock-networks K``); ``--rate`` sets the loop
rate (the mission's ``flight.rate_hz``). The machine is shared: every row records the load
average (1 min) before and after its flight, so compare a size with the baseline sizes of the
same run, not with another run's.

Baseline in the same run: the same flight as a plain pymavlink ground station would fly it
(``streams="naive"``: PX4's onboard rates, ~350 messages/s per vehicle, every message decoded
by pymavlink, every setpoint packed by pymavlink); ``--px4`` sizes also fly with PX4's rates
but fleetctl's fast paths (what stream tuning alone buys).

    python benchmarks/bench_run_fleet.py --sizes 10,50,100,150 --duration 15 [--json out.json]
    python benchmarks/bench_run_fleet.py --sizes 100,250 --rate 20 --baseline ""
    python benchmarks/bench_run_fleet.py --sizes 100,500 --rate 10 --networks 2 --baseline ""
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

from fleetctl.mission import mission_from_dict
from fleetctl.runtime.flight import RunOptions, run_mission


def grid_mission(n: int, duration: float, rate_hz: float = 20.0) -> dict:
    k = int(math.ceil(math.sqrt(n)))
    pos = [[2.0 * (i % k), 2.0 * (i // k)] for i in range(n)]
    rng = np.random.default_rng(n)
    vel = (rng.uniform(-0.2, 0.2, (n, 2)) + [0.2, 0.1]).round(3).tolist()
    return {"name": f"bench-grid-{n}", "law": "flocking", "dim": 2, "duration": duration,
            "agents": {"count": n, "input_bound": 1.0, "sensing_radius": 3.0,
                       "initial": {"position": pos, "velocity": vel}},
            "hysteresis": 0.2, "potential": {"desired_distance": 2.0},
            "flight": {"altitude": 3.0, "on_breach": "continue", "on_lost": "continue", "rate_hz": rate_hz}}


def one(n: int, duration: float, streams: str, rate_hz: float = 20.0, networks: int = 1) -> dict:
    m = mission_from_dict(grid_mission(n, duration, rate_hz), source=f"<bench {n}>")
    out = tempfile.mkdtemp(prefix=f"bench_run_{n}_")
    opts = RunOptions(out=out, live="off", force=True, streams=streams, wait_s=90, takeoff_timeout_s=120,
                      land_timeout_s=60, mock_networks=networks, figures=False)
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    try:
        res = run_mission(m, opts)
    except Exception as e:  # a size that cannot even get airborne is a result too
        print(f"  N={n} streams={streams}: {type(e).__name__}: {str(e)[:200]}", flush=True)
        return {"n": n, "networks": networks, "target_hz": rate_hz, "load_before": load0,
                "load_after": os.getloadavg()[0], "streams": streams, "exit": "error", "ticks": 0, "rate_hz": float("nan"),
                "jitter_ms": float("nan"), "tick_p50_ms": float("nan"), "tick_p99_ms": float("nan"),
                "tick_max_ms": float("nan"), "late_setpoints": 0, "lost": 0, "rx_loss": float("nan"),
                "wall_s": time.monotonic() - t0, "phase_ms_mean": None, "holds": False, "error": str(e)[:500]}
    s = res.summary
    lp = s["loop"]
    rate = 1.0 / lp["period_s_mean"] if lp["period_s_mean"] else float("nan")
    row = {"n": n, "networks": networks, "target_hz": rate_hz, "load_before": load0,
           "load_after": os.getloadavg()[0], "streams": streams, "exit": res.exit, "ticks": lp["ticks"], "rate_hz": rate,
           "jitter_ms": 1e3 * (lp["period_s_std"] or float("nan")),
           "tick_p50_ms": lp["tick_latency_ms_p50"], "tick_p99_ms": lp["tick_latency_ms_p99"],
           "tick_max_ms": lp["tick_latency_ms_max"], "late_setpoints": lp["late_setpoints"],
           "lost": len(s["lost_vehicles"]),
           "rx_loss": float(np.mean([x["loss_ratio"] for x in s["links"]])),
           "wall_s": time.monotonic() - t0, "phase_ms_mean": lp.get("phase_ms_mean")}
    # holds the rate: mean rate within 2.5 % of the target, no late setpoint, no vehicle lost
    row["holds_rate"] = bool(row["rate_hz"] >= 0.975 * rate_hz and row["late_setpoints"] == 0 and row["lost"] == 0
                             and row["exit"] == "success")
    row["holds"] = bool(row["holds_rate"] and (row["tick_p99_ms"] or 1e9) < 10.0)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="10,50,100,150")
    ap.add_argument("--duration", type=float, default=15.0)
    ap.add_argument("--baseline", default="10,25,50", help="sizes flown also as a plain pymavlink GCS (naive)")
    ap.add_argument("--px4", default="", help="sizes flown also with PX4's default rates and fast paths")
    ap.add_argument("--rate", type=float, default=20.0, help="loop rate [Hz] (flight.rate_hz)")
    ap.add_argument("--networks", type=int, default=1, help="MAVLink networks (mock processes) per fleet")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    sizes = [int(x) for x in a.sizes.split(",") if x]
    base = [int(x) for x in a.baseline.split(",") if x]
    px4 = [int(x) for x in a.px4.split(",") if x]
    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines()[:12]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, load {os.getloadavg()}")
    rows = []
    hdr = (f"{'N':>5} {'nets':>4} {'streams':>7} {'exit':>8} {'rate Hz':>8} {'jit ms':>7} {'p50 ms':>7} {'p99 ms':>7} "
           f"{'max ms':>7} {'lost':>4} {'late':>4} {'rate ok':>7} {'holds':>5} {'load':>10}")
    print(hdr)
    for n in sizes:
        for streams in ["tuned"] + (["px4"] if n in px4 else []) + (["naive"] if n in base else []):
            r = one(n, a.duration, streams, a.rate, a.networks)
            rows.append(r)
            print(f"{r['n']:>5} {r['networks']:>4} {r['streams']:>7} {r['exit']:>8} {r['rate_hz']:8.2f} {r['jitter_ms']:7.2f} "
                  f"{r['tick_p50_ms']:7.2f} {r['tick_p99_ms']:7.2f} {r['tick_max_ms']:7.2f} {r['lost']:>4} "
                  f"{r['late_setpoints']:>4} {str(r.get('holds_rate', False)):>7} {str(r['holds']):>5} "
                  f"{r['load_before']:4.1f}/{r['load_after']:4.1f}  {r['phase_ms_mean']}", flush=True)
    ok = [r["n"] for r in rows if r["streams"] == "tuned" and r["holds"]]
    okr = [r["n"] for r in rows if r["streams"] == "tuned" and r.get("holds_rate")]
    print(f"largest fleet holding {a.rate:g} Hz with p99 tick < 10 ms: {max(ok) if ok else 'none'}; "
          f"holding the rate: {max(okr) if okr else 'none'} ({a.networks} network(s) per fleet)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"rows": rows, "lscpu": lscpu, "load": os.getloadavg()}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
