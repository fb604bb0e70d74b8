"""Where a Dask campaign's time goes, for a 7-agent Example 4.1 campaign (10 s trials): the trial
itself (numba loop and per-trial Python), the same trials inside a Dask worker as its nanny starts
it and after ``tune_allocator``, a fresh worker's warm-up, the CPU an idle cluster burns with
Dask's defaults and with the campaign's local-cluster settings, a task's round trip, the client
process's CPU during a campaign, and the result store's write per batch. CPU times (per thread or
per process) are given beside wall times: they are less sensitive to other jobs on the machine.

    python benchmarks/profile_sweep.py [--trials 300] [--duration 10]
"""

from __future__ import annotations

import argparse
import os
import pickle
import resource
import shutil
import tempfile
import time
from pathlib import Path

import psutil  # a dependency of dask.distributed

from fleetctl.campaign import CampaignSpec, new_manifest, run_campaign
from fleetctl.campaign.runner import LOCAL_CLUSTER_CONFIG, dask_client, work_of
from fleetctl.campaign.store import ResultStore
from fleetctl.campaign.trial import tune_allocator, warm_up
from fleetctl.mission import load_mission


def _cost(work, trials: list[int], tune: bool = False) -> dict:
    """Run ``trials`` here (in a worker: inside a task); per trial: wall and CPU [ms] of this
    thread and of the whole process, and minor page faults."""
    if tune:
        tune_allocator()
    work.row(trials[0])
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    w0, c0, p0 = time.perf_counter(), time.thread_time(), time.process_time()
    for k in trials:
        work.row(k)
    n = len(trials)
    return {"wall_ms": (time.perf_counter() - w0) / n * 1e3, "cpu_ms": (time.thread_time() - c0) / n * 1e3,
            "proc_ms": (time.process_time() - p0) / n * 1e3,
            "faults": (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / n}


def _fmt(d: dict) -> str:
    return (f"wall {d['wall_ms']:6.2f} ms, CPU {d['cpu_ms']:5.2f} ms this thread / {d['proc_ms']:5.2f} ms all "
            f"threads, {d['faults']:4.0f} page faults per trial")


def _noop(x):
    return x


def _idle(client, seconds: float = 10.0) -> str:
    """CPU of this process and of each worker process while the cluster does nothing."""
    procs = [psutil.Process()] + [psutil.Process(p) for p in client.run(os.getpid).values()]
    a = [sum(p.cpu_times()[:2]) for p in procs]
    time.sleep(seconds)
    b = [sum(p.cpu_times()[:2]) for p in procs]
    pct = [(y - x) / seconds * 100 for x, y in zip(a, b)]
    return f"client process {pct[0]:.1f} %, workers " + ", ".join(f"{x:.1f} %" for x in pct[1:]) + " of a core"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default="missions/ex4_1_flocking.yaml")
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    from dask.distributed import Client, LocalCluster

    mission = load_mission(args.mission).with_overrides({"duration": args.duration})
    manifest = new_manifest(CampaignSpec(args.mission, args.trials, [], 1), mission)
    work = work_of(manifest, mission, "profile")
    trials = list(range(args.trials))
    print(f"load average {os.getloadavg()[0]:.2f}; {args.mission} N={mission.n_agents}, {args.duration} s trials, "
          f"{args.trials} trials per measurement")
    warm_up(mission, "auto")
    print(f"plain loop, this process:             {_fmt(_cost(work, trials))}")
    one_step = work_of(manifest, mission.with_overrides({"duration": float(mission.model.dt)}), "p1")
    print(f"  per-trial Python (a 1-step trial):  {_fmt(_cost(one_step, trials))}")

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster, Client(cluster) as client:
        w = client.scatter(work, broadcast=True)
        t0 = time.perf_counter()
        client.submit(_cost, w, [0], pure=False).result()
        print(f"first task on a fresh worker (imports, numba cache): {time.perf_counter() - t0:.2f} s")
        d = client.submit(_cost, w, trials, pure=False).result()
        print(f"Dask worker as its nanny starts it:    {_fmt(d)}")
        d = client.submit(_cost, w, trials, True, pure=False).result()
        print(f"  the same worker after tune_allocator: {_fmt(d)}")
        print(f"idle, Dask's defaults (2 workers):            {_idle(client)}")
    with dask_client(None, 2) as client:
        print(f"idle, LOCAL_CLUSTER_CONFIG {LOCAL_CLUSTER_CONFIG}: {_idle(client)}")
    with dask_client(None, 1) as client:
        n = 200
        t0 = time.perf_counter()
        for k in range(n):
            client.submit(_noop, k, pure=False).result()
        lat = (time.perf_counter() - t0) / n
        t0 = time.perf_counter()
        client.gather([client.submit(_noop, k, pure=False) for k in range(n)])
        thr = (time.perf_counter() - t0) / n
        print(f"Dask task round trip (no-op): {lat * 1e3:.2f} ms one at a time, {thr * 1e3:.2f} ms per task pipelined")
        out = Path(tempfile.mkdtemp(prefix="profile_sweep_"))
        try:
            run_campaign(out / "warm", mission, {**manifest, "trials": 20}, client=client)
            big = {**manifest, "trials": 4 * args.trials}
            c0, w0 = time.process_time(), time.perf_counter()
            o = run_campaign(out / "c", mission, big, client=client)
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            parts = len(list((out / "c" / "results").glob("part-*.parquet")))
            print(f"campaign of {big['trials']} trials, 1 worker: {o.trials_per_s:.1f} trials/s, {parts} parts; "
                  f"client process (scheduler, nanny, client, store) CPU {cpu / big['trials'] * 1e3:.2f} ms "
                  f"per trial ({cpu / wall * 100:.1f} % of a core)")
        finally:
            shutil.rmtree(out, ignore_errors=True)
    rows = [work.row(k) for k in range(100)]
    out = Path(tempfile.mkdtemp(prefix="profile_sweep_"))
    try:
        st = ResultStore(out)
        ts, cs = [], []
        for _ in range(10):
            t0, c0 = time.perf_counter(), time.process_time()
            st.append(rows)
            ts.append(time.perf_counter() - t0)
            cs.append(time.process_time() - c0)
        t0 = time.perf_counter()
        st.finished_trials()
        rd = time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    print(f"result store: one 100-row part {min(ts) * 1e3:.1f} ms wall, {min(cs) * 1e3:.1f} ms CPU (min of 10, "
          f"fsync included); finished_trials over 10 parts {rd * 1e3:.1f} ms; a row pickles to "
          f"{len(pickle.dumps(rows)) / len(rows):.0f} bytes")
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
