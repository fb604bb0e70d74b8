"""Decentralised flight at scale: N ``fleetctl agent`` processes (one per vehicle) against the
bundled mock and its swarm radio, at 10 Hz (``run --decentralized``).

Mission: leaderless flocking (4.4) of N quadrotors on a square grid 4 m apart (d = 4 m, r = 8 m,
the quick start's design), 2-D, ``flight.rate_hz`` 10, the ideal radio (range unlimited).
Per size it reports: the agents' own loop rate (ticks / flown mission time, min and median),
late setpoints, the p99 tick latency, CPU per agent process during its loop (process time /
wall time, median and max), the load average before and after, and whether the fleet held the
rate (every agent ≥ 99 % of 10 Hz, no late setpoint, every agent success).

    PYTHONPATH=$PWD python benchmarks/bench_agents.py --sizes 10,20,30,50 --duration 20

Writes benchmarks/out/agents.json (not committed).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def mission_dict(n: int, rate: float, duration: float) -> dict:
    side = math.ceil(math.sqrt(n))
    pos = [[4.0 * (k % side), 4.0 * (k // side)] for k in range(n)]
    half = 4.0 * side
    return {
        "name": f"agents_{n}", "law": "flocking", "dim": 2, "duration": duration, "dt": 0.01, "seed": 1,
        "agents": {"count": n, "kind": "quad", "input_bound": 2.0, "sensing_radius": 8.0,
                   "initial": {"position": pos, "velocity": [[0.2, 0.0]] * n}},
        "hysteresis": 4.0, "potential": {"kind": "flocking", "desired_distance": 4.0, "psi_max": 1.0},
        "gains": {"velocity_gain": 1.0},
        "flight": {"altitude": 5.0, "rate_hz": rate, "min_separation": 1.0, "layer_gap": 0.5,
                   "geofence": {"box": [[-20, half + 40], [-20, half + 20]], "z_max": 20.0}},
    }


def run_size(n: int, rate: float, duration: float, out: Path) -> dict:
    from fleetctl.agent.launch import run_decentralized
    from fleetctl.mission import load_mission
    from fleetctl.runtime.options import RunOptions

    path = out / f"agents_{n}.yaml"
    path.write_text(yaml.safe_dump(mission_dict(n, rate, duration)))
    m = load_mission(path)
    load0 = os.getloadavg()
    t0 = time.monotonic()
    res = run_decentralized(m, RunOptions(out=str(out / f"run_{n}"), live="off", wait_s=120, force=True),
                            start_wait_s=300)
    wall = time.monotonic() - t0
    load1 = os.getloadavg()
    ags = []
    for k in range(1, n + 1):
        try:
            ags.append(json.loads((out / f"run_{n}" / f"agent-{k}" / "agent.json").read_text()))
        except (OSError, ValueError):
            ags.append({})
    rates = sorted(a.get("rate_hz_flown") or 0.0 for a in ags)
    cpu = sorted((a.get("cpu_loop") or {}).get("fraction") or 0.0 for a in ags)
    late = sum(int(a.get("late_setpoints") or 0) for a in ags)
    p99 = [a.get("tick_latency_ms_p99") for a in ags if a.get("tick_latency_ms_p99") is not None]
    ok = [a.get("exit") == "success" for a in ags]
    row = {"n": n, "rate_hz": rate, "exit": res.exit, "message": res.message, "agents_success": int(sum(ok)),
           "rate_min": rates[0] if rates else None, "rate_median": rates[len(rates) // 2] if rates else None,
           "late_setpoints": late, "tick_p99_ms_max": max(p99) if p99 else None,
           "cpu_per_agent_median": cpu[len(cpu) // 2] if cpu else None, "cpu_per_agent_max": cpu[-1] if cpu else None,
           "min_pair_distance": res.summary.get("min_pair_distance"), "edges_lost": res.summary.get("edges_lost"),
           "load_before": [round(x, 2) for x in load0], "load_after": [round(x, 2) for x in load1],
           "wall_s": round(wall, 1)}
    row["holds_rate"] = bool(all(ok) and rates and rates[0] >= 0.99 * rate and late == 0)
    return row


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="10,20,30,50")
    ap.add_argument("--rate", type=float, default=10.0)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out"))
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as td:
        for n in [int(x) for x in a.sizes.split(",")]:
            row = run_size(n, a.rate, a.duration, Path(td))
            rows.append(row)
            print(json.dumps(row), flush=True)
    (out / "agents.json").write_text(json.dumps(rows, indent=2))
    held = [r["n"] for r in rows if r["holds_rate"]]
    print(f"largest fleet holding {a.rate:g} Hz: {max(held) if held else 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
