"""Largest real PX4 SIH fleet ``fleetctl run`` flies at 20 Hz on this machine, beside the mock.

For each fleet size N (``--sizes``, default 1-10; PX4's start script maps ports for 10
instances): boot N PX4 SIH instances (``--tuning``, default ``tuned``) with
``../shared/px4-sitl/start`` (through ``tests/px4sitl.py``), fly a flock of N quadrotors (a
grid 4 m apart at 2.5 m, drifting east at 0.3 m/s; breaches only logged) with
``fleetctl run --connect px4-sitl:N`` for ``--duration`` s, stop the fleet. Then the same
mission on the bundled mock (``fleetctl run`` without ``--connect`` starts ``python -m
sitl_mock`` with the fleet at its mission positions, real time): the baseline of the same run.

Per flight, from summary.json: achieved loop rate (1 / mean tick period), p99 tick latency,
late setpoints (gaps > 0.5 s between setpoints), lost vehicles, exit; and the CPU used during
the outer loop (from its first status line to the start of the landing) in % of one core, from
``/proc/<pid>/stat`` sampled every 0.25 s: the PX4 processes (sum, and per instance) or the
mock, and fleetctl. A size *holds* when the PX4 flight ends by its duration at >= 19.5 Hz with
no late setpoint and no vehicle lost.

PX4 binds fixed ports (14540+i, ...) and ``/tmp/px4-sock-<i>``: run it where nobody else runs
PX4 instances 0..N-1, e.g. in a private network and mount namespace (``unshare -n -m`` with
loopback up and a private /tmp, as ../shared/px4-sitl/README.md says), at a quiet moment (the
load average is printed before and after):

    python benchmarks/bench_px4_fleet.py --sizes 1-10 --duration 20 --json benchmarks/out/px4_fleet.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import threading
import time
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
import px4sitl  # noqa: E402  (the suite's PX4 fleet support)

CLK = os.sysconf("SC_CLK_TCK")


def flock_mission(n: int, duration: float) -> dict:
    """A flock of n on a grid 4 m apart (sensing radius 6 m), common velocity 0.3 m/s east."""
    k = int(math.ceil(math.sqrt(n)))
    pos = [[4.0 * (i % k), 4.0 * (i // k)] for i in range(n)]
    return {"name": f"bench-px4-flock-{n}", "law": "flocking", "dim": 2, "duration": duration, "dt": 0.02,
            "seed": n, "agents": {"count": n, "kind": "quad", "mass": 1.0, "input_bound": 1.5, "sensing_radius": 6.0,
                                  "initial": {"position": pos, "velocity": [[0.3, 0.0]] * n}},
            "hysteresis": 2.0, "potential": {"kind": "flocking", "desired_distance": 4.0, "psi_max": 1.0},
            "gains": {"velocity_gain": 1.0},
            "flight": {"rate_hz": 20, "altitude": 2.5, "layer_gap": 0.5, "end_action": "land",
                       "on_lost": "continue", "on_breach": "continue", "min_separation": 1.0,
                       "geofence": {"box": [[-60, 120], [-60, 120]], "z_max": 40.0}}}


def cpu_ticks(pid: int) -> int | None:
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return int(f[11]) + int(f[12])   # utime + stime (fields 14, 15)


def children(pid: int) -> list:
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(p.name))
            except (OSError, IndexError, ValueError):
                pass
    return out


class Sampler(threading.Thread):
    """CPU ticks of a changing set of pids every ``period`` s: ``series[pid] = [(t, ticks)]``."""

    def __init__(self, pids_fn, period: float = 0.25):
        super().__init__(daemon=True)
        self.pids_fn, self.period = pids_fn, period
        self.series: dict = {}
        self.stop_ = threading.Event()

    def run(self):
        while not self.stop_.is_set():
            t = time.monotonic()
            for pid in self.pids_fn():
                c = cpu_ticks(pid)
                if c is not None:
                    self.series.setdefault(pid, []).append((t, c))
            self.stop_.wait(self.period)

    def percent(self, pid: int, t0: float, t1: float) -> float:
        """CPU [% of one core] of ``pid`` between the samples nearest inside [t0, t1]."""
        s = [(t, c) for t, c in self.series.get(pid, []) if t0 <= t <= t1]
        if len(s) < 2:
            return float("nan")
        return 100.0 * (s[-1][1] - s[0][1]) / CLK / (s[-1][0] - s[0][0])


def fly(fleet, n: int, duration: float, out: Path) -> dict:
    """One flight (fleet None: the bundled mock); its row."""
    mfile = out / f"mission_{n}.yaml"
    mfile.parent.mkdir(parents=True, exist_ok=True)
    mfile.write_text(yaml.safe_dump(flock_mission(n, duration)))
    run = px4sitl.start_mission(fleet, mfile, out / ("px4" if fleet else "mock") / str(n), args=["--force"])

    def pids():
        own = [run.proc.pid] + children(run.proc.pid)
        return own + (list(fleet.pids) if fleet is not None else [])

    sampler = Sampler(pids)
    sampler.start()
    try:
        f = run.wait(600)
    finally:
        sampler.stop_.set()
        sampler.join()
        run.stop()
    t0, t1 = run.line_time("[flying] t="), run.line_time("[landing")
    if t0 is not None and t1 is not None:
        t1 = min(t1, t0 + duration)
    s = f.summary or {}
    lp = s.get("loop") or {}
    row = {"n": n, "on": "px4" if fleet else "mock", "exit": s.get("exit"), "ended_by": s.get("ended_by"),
           "ticks": lp.get("ticks"), "rate_hz": 1.0 / lp["period_s_mean"] if lp.get("period_s_mean") else float("nan"),
           "tick_p50_ms": lp.get("tick_latency_ms_p50"), "tick_p99_ms": lp.get("tick_latency_ms_p99"),
           "tick_max_ms": lp.get("tick_latency_ms_max"), "late_setpoints": lp.get("late_setpoints"),
           "lost": len(s.get("lost_vehicles") or []), "min_sep_m": s.get("min_physical_separation"),
           "wall_s": round(f.wall_s, 1), "message": s.get("message", "")}
    if t0 is None or t1 is None:
        row.update(cpu_fleetctl=float("nan"), cpu_vehicles=float("nan"), cpu_per_vehicle=float("nan"))
        return row
    row["loop_wall_s"] = round(t1 - t0, 2)
    row["cpu_fleetctl"] = sampler.percent(run.proc.pid, t0, t1)
    if fleet is not None:
        veh = [sampler.percent(p, t0, t1) for p in fleet.pids]
    else:
        veh = [sampler.percent(p, t0, t1) for p in sampler.series if p != run.proc.pid]
    row["cpu_vehicles"] = float(np.nansum(veh)) if veh else float("nan")
    row["cpu_per_vehicle"] = row["cpu_vehicles"] / n
    return row


def holds(r: dict) -> bool:
    return bool(r["exit"] == "success" and r["ended_by"] == "duration" and r["rate_hz"] >= 19.5
                and r["late_setpoints"] == 0 and r["lost"] == 0)


def sizes_of(text: str) -> list:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return out


def line(r: dict) -> str:
    return (f"{r['n']:>3} {r['on']:>5} {str(r['exit']):>11} {r['rate_hz']:8.2f} {r['tick_p50_ms'] or float('nan'):7.2f} "
            f"{r['tick_p99_ms'] or float('nan'):7.2f} {r['late_setpoints']!s:>5} {r['lost']:>4} "
            f"{r['cpu_vehicles']:9.1f} {r['cpu_per_vehicle']:7.1f} {r['cpu_fleetctl']:9.1f} {r['wall_s']:6.0f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1-10", help="fleet sizes: 1-10, or 1,2,4,8")
    ap.add_argument("--duration", type=float, default=20.0, help="outer-loop seconds per flight")
    ap.add_argument("--tuning", default="tuned", choices=sorted(px4sitl.TUNINGS))
    ap.add_argument("--no-mock", action="store_true", help="skip the mock baseline")
    ap.add_argument("--out", default="benchmarks/out/px4_fleet", help="run directories")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    why = px4sitl.px4_available()
    if why:
        print(f"error: {why}", file=sys.stderr)
        return 2
    out = Path(a.out).resolve()
    load0 = os.getloadavg()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, load average "
          f"{load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}; PX4 {a.tuning}, {a.duration:g} s per flight", flush=True)
    print("  N    on        exit  rate Hz  p50 ms  p99 ms  late lost  veh CPU%  per veh  fleetctl%  wall s", flush=True)
    rows = []
    for n in sizes_of(a.sizes):
        fleet = px4sitl.Px4Fleet(px4sitl.FleetSpec.make(n, a.tuning), px4sitl.default_workdir(0))
        try:
            fleet.start()
            r = fly(fleet, n, a.duration, out)
            r["boot_s"] = round(fleet.boot_s, 1)
        except (px4sitl.Px4Error, AssertionError) as e:
            r = {"n": n, "on": "px4", "exit": "error", "error": str(e)[:400]}
            print(f"{n:>3}   px4 error: {str(e).splitlines()[0][:200]}", flush=True)
        finally:
            fleet.stop()
        if r.get("exit") != "error":
            r["holds"] = holds(r)
            print(line(r) + ("" if r["holds"] else "  (does not hold)"), flush=True)
        rows.append(r)
        if not a.no_mock:
            try:
                m = fly(None, n, a.duration, out)
                m["holds"] = holds(m)
                print(line(m), flush=True)
            except AssertionError as e:
                m = {"n": n, "on": "mock", "exit": "error", "error": str(e)[:400]}
                print(f"{n:>3}  mock error: {str(e).splitlines()[0][:200]}", flush=True)
            rows.append(m)
    ok = [r["n"] for r in rows if r["on"] == "px4" and r.get("holds")]
    load1 = os.getloadavg()
    print(f"largest PX4 SIH fleet holding 20 Hz: {max(ok) if ok else 'none'} (sizes that hold: {ok}); "
          f"load average after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({"rows": rows, "load_before": load0, "load_after": load1,
                                            "tuning": a.tuning, "duration_s": a.duration}, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
