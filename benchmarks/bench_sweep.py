"""Campaign throughput: trials/s of a 7-agent Example 4.1 campaign on 1 and 2 Dask workers,
beside the same trials run as a plain loop of ``simulate`` calls in one process (the baseline),
all in the same run on the same machine.

    python benchmarks/bench_sweep.py [--trials 40] [--duration 10] [--mission missions/ex4_1_flocking.yaml]

Prints one line per configuration and the speed-ups; the README records a run.
"""

from __future__ import annotations

import argparse
import platform
import shutil
import tempfile
import time
from pathlib import Path

from fleetctl.campaign import CampaignSpec, new_manifest, plan, run_campaign
from fleetctl.campaign.trial import run_trial
from fleetctl.mission import load_mission


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mission", default="missions/ex4_1_flocking.yaml")
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    mission = load_mission(args.mission).with_overrides({"duration": args.duration})
    spec = CampaignSpec(args.mission, args.trials, [], 1)
    manifest = new_manifest(spec, mission)
    items = plan(manifest)
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"mission {args.mission} (N={mission.n_agents}, duration {args.duration} s, dt {mission.model.dt}), {args.trials} trials")
    # warm-up (imports, numba caches) outside the timings
    run_trial(mission, *items[0][:2], items[0][2], items[0][3], manifest["thresholds"])
    t0 = time.perf_counter()
    for (k, c, p, s) in items:
        run_trial(mission, k, c, p, s, manifest["thresholds"])
    loop = args.trials / (time.perf_counter() - t0)
    print(f"plain loop, 1 process : {loop:8.2f} trials/s")
    rates = {}
    for workers in (1, 2):
        out = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
        try:
            # time includes cluster start-up: what a user waits for
            t0 = time.perf_counter()
            run_campaign(out, mission, manifest, workers=workers)
            rates[workers] = args.trials / (time.perf_counter() - t0)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        print(f"dask, {workers} worker(s)   : {rates[workers]:8.2f} trials/s")
    print(f"speed-up 2 vs 1 worker: {rates[2] / rates[1]:.2f}x; 1 worker vs plain loop: {rates[1] / loop:.2f}x")


if __name__ == "__main__":
    main()
