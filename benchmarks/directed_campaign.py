"""Randomised campaign for flocking-directed (Section 4.2): how often strong connectivity and
collision avoidance held. Writes JSON next to --out; numbers go into docs/directed.md.

    python benchmarks/directed_campaign.py missions/directed_flock_heterogeneous.yaml \
        --trials 200 --duration 15 --workers 2 --out runs/directed_campaign_7.json
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def _chunk(args):
    path, seeds, duration = args
    from fleetctl.mission import load_mission
    from fleetctl.campaign.directed import directed_campaign as campaign

    m = load_mission(path)
    out = []
    for s in seeds:
        out.extend(campaign(m, 1, seed=s, duration=duration)["per_trial"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("mission")
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    t0 = time.perf_counter()
    seeds = list(range(a.seed, a.seed + a.trials))
    parts = [(a.mission, seeds[k::a.workers], a.duration) for k in range(a.workers)]
    rows = []
    with ProcessPoolExecutor(a.workers) as ex:
        for r in ex.map(_chunk, parts):
            rows.extend(r)
    rows.sort(key=lambda r: r["seed"])
    from fleetctl.mission import load_mission

    m = load_mission(a.mission)
    n = len(rows)
    import numpy as np

    vs = [r["final_velocity_spread"] for r in rows if r["final_velocity_spread"] is not None]
    res = {
        "mission": a.mission, "trials": n, "duration_s": a.duration or m.model.duration,
        "seeds": [a.seed, a.seed + a.trials - 1],
        "collision_distance": float(m.model.flight.min_separation),
        "strongly_connected_rate": sum(r["strongly_connected"] for r in rows) / n,
        "collision_free_rate": sum(r["collision_free"] for r in rows) / n,
        "both_rate": sum(r["strongly_connected"] and r["collision_free"] for r in rows) / n,
        "numerical_failure_rate": sum(not r["finite"] for r in rows) / n,
        "final_velocity_spread_median": float(np.median(vs)) if vs else None,
        "final_velocity_spread_p90": float(np.percentile(vs, 90)) if vs else None,
        "wall_s": time.perf_counter() - t0,
        "per_trial": rows,
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=1))
    print(json.dumps({k: v for k, v in res.items() if k != "per_trial"}))


if __name__ == "__main__":
    main()
