"""Campaign throughput: trials/s of a 7-agent Example 4.1 campaign on 1 and 2 Dask workers,
beside the same trials run as a plain loop of ``fleetctl sim`` calls (``simulate``) in one
process, all in the same run on the same machine.

    python benchmarks/bench_sweep.py [--trials 2000] [--duration 10] [--mission missions/ex4_1_flocking.yaml]

Rows:
* plain loop of ``simulate`` (what a user scripting ``fleetctl sim`` gets; measured on a subset);
* plain loop of the campaign's trial function (compiled engine), one process;
* Dask campaigns (``run_campaign``) on a LocalCluster of 1 and 2 worker processes, timed with the
  cluster already up (steady state) and, separately, including the cluster start.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

from fleetctl.campaign import CampaignSpec, new_manifest, plan, run_campaign
from fleetctl.campaign.runner import warm_up
from fleetctl.campaign.trial import run_trial
from fleetctl.mission import load_mission
from fleetctl.sim import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--mission", default="missions/ex4_1_flocking.yaml")
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--reference-trials", type=int, default=20)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    from dask.distributed import Client, LocalCluster

    mission = load_mission(args.mission).with_overrides({"duration": args.duration})
    manifest = new_manifest(CampaignSpec(args.mission, args.trials, [], 1), mission)
    items = plan(manifest)
    th = manifest["thresholds"]
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}")
    print(f"mission {args.mission} (N={mission.n_agents}, {args.duration} s at dt {mission.model.dt}), "
          f"{args.trials} trials")
    warm_up(mission, "auto")
    simulate(mission, seed=1)
    t0 = time.perf_counter()
    for (_, _, _, s) in items[:args.reference_trials]:
        simulate(mission, seed=s)
    ref = args.reference_trials / (time.perf_counter() - t0)
    print(f"plain loop of fleetctl sim (simulate), 1 process : {ref:9.2f} trials/s")
    t0 = time.perf_counter()
    for (k, c, p, s) in items:
        run_trial(mission, k, c, p, s, th)
    loop = args.trials / (time.perf_counter() - t0)
    print(f"plain loop of campaign trials (compiled), 1 process: {loop:9.2f} trials/s")
    rates = {}
    for workers in (1, 2):
        out = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
        try:
            t_start = time.perf_counter()
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                              dashboard_address=None, silence_logs=50) as cluster, Client(cluster) as client:
                up = time.perf_counter() - t_start
                t0 = time.perf_counter()
                run_campaign(out, mission, manifest, client=client)
                steady = args.trials / (time.perf_counter() - t0)
            total = args.trials / (time.perf_counter() - t_start)
            rates[workers] = steady
        finally:
            shutil.rmtree(out, ignore_errors=True)
        print(f"dask campaign, {workers} worker(s): {steady:9.2f} trials/s steady "
              f"({total:.2f} trials/s including the {up:.1f} s cluster start)")
    print(f"speed-up, 2 vs 1 worker: {rates[2] / rates[1]:.2f}x;  1 worker vs plain loop of fleetctl sim: "
          f"{rates[1] / ref:.1f}x;  1 worker vs plain loop of compiled trials: {rates[1] / loop:.2f}x")


if __name__ == "__main__":
    main()
