"""Campaign throughput: trials/s of a 7-agent Example 4.1 campaign (10 s trials) run by the Dask
engine on 1 and 2 local worker processes and on a separate ``dask scheduler`` with two
``dask worker`` processes, side by side with the baseline, the same trials as a plain loop in
this process, all in the same run, interleaved.

    python benchmarks/bench_sweep.py [--trials 2000] [--repeat 3] [--duration 10]
                                     [--mission missions/ex4_1_flocking.yaml] [--reference-trials 0]

Rows (each repeat runs them in this order, then the plain loop again; a ratio divides by the mean
of the two plain-loop rates of its own repeat, so a change of machine load between repeats does
not bias it):

* plain loop: the campaign's trial function for trials 0..N-1 (compiled engine), one process,
  after a warm-up: the engine's own speed, nothing written;
* ``run_campaign`` on a LocalCluster of 1 and of 2 worker processes (``fleetctl sweep
  --workers N``), and through ``--scheduler`` to ``dask scheduler`` + ``dask worker --nworkers 2
  --nthreads 1`` started here on localhost. Each is timed twice: "steady", a campaign on workers
  that have run one campaign already, and "cold", the first campaign on freshly started workers
  (their imports and numba cache load included); the cluster start is printed apart. Every
  campaign writes its parts and results.parquet and the rows are checked to be bit-identical
  (all columns but wall_s) across the cases;
* optionally (``--reference-trials K``) a plain loop of ``fleetctl sim`` (``simulate``) on K
  trials, for scale.

Reports each rate's min / median over the repeats and the ratios to the plain loop, with the
1-minute load average before every repeat (the machine is shared; a load above the core count
means the figures understate the engine). Also, for the local clusters, trials per CPU-second
of all the campaign's processes (client, scheduler, nannies, workers: ``time.process_time`` in
each) over the plain loop's: the engine's cost per trial, which other jobs on the machine
change much less than they change wall-clock rates.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq

from fleetctl.campaign import CampaignSpec, new_manifest, run_campaign
from fleetctl.campaign.runner import dask_client, work_of
from fleetctl.campaign.trial import warm_up
from fleetctl.mission import load_mission


def _rows(out: Path) -> list[dict]:
    rows = pq.read_table(out / "results.parquet").to_pylist()
    for r in rows:
        r.pop("wall_s")
    return rows


class _Scheduler:
    """``dask scheduler`` and ``dask worker --nworkers 2 --nthreads 1`` as separate processes."""

    def __init__(self, workers: int = 2):
        self.dir = Path(tempfile.mkdtemp(prefix="bench_sweep_sched_"))
        self.file = self.dir / "scheduler.json"
        self.workers = workers
        self.procs: list[subprocess.Popen] = []

    def __enter__(self) -> str:
        dask = [sys.executable, "-m", "dask"]
        quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.procs.append(subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                                   "--no-dashboard", "--scheduler-file", str(self.file)], **quiet))
        deadline = time.monotonic() + 60
        addr = None
        while addr is None:  # the file appears before its content is written
            if time.monotonic() > deadline:
                raise SystemExit("dask scheduler did not start")
            time.sleep(0.05)
            try:
                addr = json.loads(self.file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                pass
        self.procs.append(subprocess.Popen(dask + ["worker", "--scheduler-file", str(self.file),
                                                   "--nworkers", str(self.workers), "--nthreads", "1",
                                                   "--no-dashboard"], **quiet))
        from dask.distributed import Client

        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(self.workers, timeout=60)
        return addr

    def __exit__(self, *exc) -> None:
        for p in reversed(self.procs):
            p.terminate()
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        shutil.rmtree(self.dir, ignore_errors=True)


def _cpu(client) -> float:
    """CPU seconds used so far by this process (the client, and a local cluster's scheduler and
    nannies) plus every worker process of ``client`` (None: this process only)."""
    own = time.process_time()
    return own if client is None else own + sum(client.run(time.process_time).values())


def _campaign(mission, manifest, **kw) -> tuple[float, list[dict], float | None]:
    """Rate [trials/s], rows, and trials per CPU-second of all the campaign's processes (local
    cluster only; None through --scheduler)."""
    out = Path(tempfile.mkdtemp(prefix="bench_sweep_"))
    client = kw.get("client")
    try:
        c0 = _cpu(client) if client is not None else None
        t0 = time.perf_counter()
        outcome = run_campaign(out / "c", mission, manifest, **kw)
        wall = time.perf_counter() - t0
        per_cpu = manifest["trials"] / (_cpu(client) - c0) if client is not None else None
        assert outcome.complete, outcome
        return manifest["trials"] / wall, _rows(out / "c"), per_cpu
    finally:
        shutil.rmtree(out, ignore_errors=True)


def _plain(work, trials: int, cpu: list | None = None) -> float:
    """Rate [trials/s] of the plain loop; appends its trials per CPU-second to ``cpu``."""
    c0 = time.process_time()
    t0 = time.perf_counter()
    for k in range(trials):
        work.row(k)
    wall = time.perf_counter() - t0
    if cpu is not None:
        cpu.append(trials / (time.process_time() - c0))
    return trials / wall


def _dask_case(name: str, mission, manifest) -> dict:
    """Cluster start, a cold campaign and a steady one for one case."""
    t0 = time.perf_counter()
    if name == "scheduler":
        with _Scheduler(2) as addr:
            up = time.perf_counter() - t0
            cold, rows, _ = _campaign(mission, manifest, scheduler=addr)
            steady, rows2, cpu = _campaign(mission, manifest, scheduler=addr)
    else:
        with dask_client(None, int(name[0])) as client:
            up = time.perf_counter() - t0
            cold, rows, _ = _campaign(mission, manifest, client=client)
            steady, rows2, cpu = _campaign(mission, manifest, client=client)
    assert rows == rows2
    return {"up": up, "cold": cold, "steady": steady, "rows": rows, "cpu": cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default="missions/ex4_1_flocking.yaml")
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--reference-trials", type=int, default=0)
    ap.add_argument("--cases", default="1 worker,2 workers,scheduler")
    args = ap.parse_args()

    mission = load_mission(args.mission).with_overrides({"duration": args.duration})
    manifest = new_manifest(CampaignSpec(args.mission, args.trials, [], 1), mission)
    work = work_of(manifest, mission)
    cases = [c.strip() for c in args.cases.split(",")]
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    print(f"mission {args.mission} (N={mission.n_agents}, {args.duration} s at dt {mission.model.dt}), "
          f"{args.trials} trials per campaign, {args.repeat} repeats")
    warm_up(mission, "auto")
    _plain(work, 20)
    if args.reference_trials:
        from fleetctl.sim import simulate

        t0 = time.perf_counter()
        for k in range(args.reference_trials):
            simulate(mission, seed=work.item(k)[3])
        print(f"plain loop of fleetctl sim (simulate): {args.reference_trials / (time.perf_counter() - t0):.2f} trials/s")
    rates: dict[str, list[float]] = {"plain": []}
    plain_cpu: list[float] = []
    cpu: dict[str, list[float]] = {}
    ratios: dict[str, list[float]] = {}
    reference_rows = None
    for rep in range(args.repeat):
        load = os.getloadavg()[0]
        before = _plain(work, args.trials, plain_cpu)
        res = {c: _dask_case(c, mission, manifest) for c in cases}
        after = _plain(work, args.trials, plain_cpu)
        plain = 0.5 * (before + after)
        rates["plain"] += [before, after]
        line = [f"repeat {rep + 1} (load {load:.2f}): plain {before:.1f} / {after:.1f}"]
        for c, r in res.items():
            if reference_rows is None:
                reference_rows = r["rows"]
            assert r["rows"] == reference_rows, f"{c}: rows differ"
            for kind in ("steady", "cold"):
                rates.setdefault(f"{c} {kind}", []).append(r[kind])
                ratios.setdefault(f"{c} {kind}", []).append(r[kind] / plain)
            rates.setdefault(f"{c} start s", []).append(r["up"])
            if r["cpu"] is not None:
                cpu.setdefault(c, []).append(r["cpu"] / statistics.mean(plain_cpu[-2:]))
            line.append(f"{c} {r['steady']:.1f} steady ({r['steady'] / plain:.2f}x), "
                        f"{r['cold']:.1f} cold, start {r['up']:.1f} s")
        print(";  ".join(line), flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print(f"rows bit-identical (all columns but wall_s) across {', '.join(cases)} and every repeat: yes")

    def mm(xs, fmt):
        return f"min {fmt.format(min(xs))}, median {fmt.format(statistics.median(xs))}"

    print(f"{'plain loop (compiled trials), 1 process':44s} {mm(rates['plain'], '{:.1f}')} trials/s")
    for c in cases:
        for kind in ("steady", "cold"):
            k = f"{c} {kind}"
            print(f"{'dask ' + k:44s} {mm(rates[k], '{:.1f}')} trials/s;  / plain: {mm(ratios[k], '{:.3f}')}")
        print(f"{'dask ' + c + ' cluster start':44s} {mm(rates[c + ' start s'], '{:.2f}')} s")
    print(f"{'plain loop, trials per CPU-second':44s} {mm(plain_cpu, '{:.1f}')}")
    for c, xs in cpu.items():
        print(f"{'dask ' + c + ' steady, per CPU-second / plain':44s} {mm(xs, '{:.3f}')}  "
              f"(all the campaign's processes: client, scheduler, nannies, workers)")


if __name__ == "__main__":
    main()
