"""The guarantees against delay and loss: a ``fleetctl sweep`` campaign over network.latency_ms ×
network.loss for the flocking law (Example 4.1-like) and consensus on a proximity graph
(Example 3.5-like) at N = 7 and N = 50, several seeds per cell, and the figure of the region
where no edge is lost (and, for flocking, no collision happens).

    python benchmarks/comm_map.py [--out benchmarks/out/comm_map] [--figure docs/figures/comm_map.png]
                                  [--latency 0,100,200,300] [--loss 0,0.2,0.4,0.6] [--seeds 3]
                                  [--seeds-large 2] [--rate-hz 20] [--workers 2] [--quick]

The four missions (written to OUT/missions/ and run from there; ``fleetctl sweep`` on them with
the same ``--vary`` gives the same rows):

* ``flock7``: Example 4.1 (missions/ex4_1_flocking.yaml: N = 7, r = 2, d = 1, û_i = 5i, the
  thesis's positions) with velocities drawn from [-0.4, 0.4]² instead of [-1.5, 1.5]² (with the
  wider box the ideal loop itself loses links on most draws: 5 of 8, so there is no region to
  map); 15 s;
* ``flock50``: the same law at N = 50 on a 1.3 m square lattice (8 neighbours each), with the
  same per-link force budget as Example 4.1 (û_i = (49/6)(5 + 30(i−1)/49): the law divides û_i
  by K = N − 1 links), velocities from [-0.4, 0.4]²; 10 s;
* ``cons7``, ``cons50``: Example 3.5 (consensus (3.32), r = 5, ε = 1, ψ̂ = 100, m_i = i) with
  Example 3.5's density (15 agents in 10 × 10 m: a box of side 10·√(N/15)), redrawn until
  connected and (3.37) holds as in the text; 10 s.

Every mission gets ``network: {rate_hz: RATE}`` (a 20 Hz radio by default, the flight loop's
rate; neighbour timeout 0.5 s), so even the (0 ms, 0 %) cell holds neighbour states for up to
one broadcast period; each (law, N) is also run without a network section on as many trials
(the thesis's instant, perfect information: the baseline row). Campaign semantics: trial k runs
grid point k mod G with seed trial_seed(1, k), so the cells have different draws of the start.

A trial "holds" when no link was lost (``no_edge_lost``) and, for flocking, the closest pair
stayed above 0.05 m (d/20, ``no_collision``). Consensus brings the agents to one point (the
law's goal: Example 3.5's robots meet), so it has no collision guarantee and only links are
mapped. The figure shows, per cell, the fraction of trials that held (green: all), with the
smallest pair distance (flocking) or the median alignment time (consensus, velocity spread
below 0.05 m/s) in the cell. Everything in it is measured by this script; it prints the cells,
the wall time and the machine, and writes OUT/comm_map.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fleetctl.campaign import CampaignSpec, ResultStore, Vary, new_manifest, run_campaign  # noqa: E402
from fleetctl.campaign.runner import dask_client  # noqa: E402
from fleetctl.mission import load_mission  # noqa: E402

COLLISION_M = 0.05
ALIGN_TOL = 0.05
VEL_BOX = [[-0.4, 0.4], [-0.4, 0.4]]


def flocking(N: int, duration: float) -> dict:
    d = yaml.safe_load((ROOT / "missions" / "ex4_1_flocking.yaml").read_text())
    d["name"] = f"comm_map_flock{N}"
    d["description"] = f"Example 4.1-like flocking (4.4), N = {N}, for the delay x loss map"
    d["duration"] = duration
    d["agents"]["initial"]["velocity"] = {"box": VEL_BOX}
    if N != 7:
        k = int(math.ceil(math.sqrt(N)))
        d["agents"]["count"] = N
        d["agents"]["initial"]["position"] = [[1.3 * (i % k), 1.3 * (i // k)] for i in range(N)]
        K = N - 1
        d["agents"]["input_bound"] = [round(K / 6 * (5 + 30 * i / K), 6) for i in range(N)]
    return d


def consensus(N: int, duration: float) -> dict:
    d = yaml.safe_load((ROOT / "missions" / "ex3_5_proximity_consensus.yaml").read_text())
    L = round(10.0 * math.sqrt(N / 15.0), 3)
    d["name"] = f"comm_map_cons{N}"
    d["description"] = f"Example 3.5-like consensus (3.32), N = {N}, for the delay x loss map"
    d["duration"] = duration
    d["agents"]["count"] = N
    d["agents"]["mass"] = [float(i + 1) for i in range(N)]
    d["agents"]["initial"]["position"] = {"box": [[0, L], [0, L]]}
    return d


def run_one(client, out: Path, name: str, mission_dict: dict, varies, trials: int, rate_hz: float | None,
            collision: bool, timeout_s: float = 0.5) -> list[dict]:
    mdir = out / "missions"
    mdir.mkdir(parents=True, exist_ok=True)
    d = dict(mission_dict)
    if rate_hz is not None:
        d["network"] = {"rate_hz": rate_hz, "neighbour_timeout_s": timeout_s}
    else:
        d.pop("network", None)
    path = mdir / f"{name}.yaml"
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    mission = load_mission(path)
    spec = CampaignSpec(str(path), trials=trials, varies=varies, seed=1,
                        collision_distance=COLLISION_M if collision else 0.0, alignment_tol=ALIGN_TOL)
    cdir = out / name
    if cdir.exists():
        import shutil

        shutil.rmtree(cdir)
    t0 = time.perf_counter()
    outcome = run_campaign(cdir, mission, new_manifest(spec, mission), client=client)
    wall = time.perf_counter() - t0
    rows = ResultStore(cdir).read().to_pylist()
    errors = [r["error"] for r in rows if r.get("error")]
    print(f"  {name}: {outcome.done_now} trials in {wall:.0f} s ({len(errors)} errors)"
          + (f": {errors[0]}" if errors else ""), flush=True)
    return rows


def holds(r: dict, collision: bool) -> bool:
    if r.get("error"):
        return False
    return bool(r["no_edge_lost"] and (r["no_collision"] or not collision))


def cells(rows: list[dict], collision: bool) -> dict:
    by: dict = {}
    for r in rows:
        key = (r.get("param.network.latency_ms", None), r.get("param.network.loss", None))
        by.setdefault(key, []).append(r)
    out = {}
    for key, rs in sorted(by.items(), key=lambda kv: (kv[0][0] or 0, kv[0][1] or 0)):
        ct = [r["convergence_time_s"] for r in rs if r.get("convergence_time_s") is not None]
        out[key] = {
            "trials": len(rs), "held": sum(holds(r, collision) for r in rs),
            "edges_lost_max": max((r.get("edges_lost") or 0) for r in rs),
            # of the links lost: receivers that stopped hearing the sender (timeout) vs received
            # positions that reached r (the hysteresis removal), summed over the cell's trials
            "timeouts": sum((r.get("network.neighbour_timeouts") or 0) for r in rs),
            "dropped_by_distance": sum((r.get("network.edges_dropped_by_distance") or 0) for r in rs),
            "min_pair_distance": min((r["min_pair_distance"] for r in rs if r.get("min_pair_distance") is not None),
                                     default=None),
            "aligned": sum(bool(r.get("alignment_reached")) for r in rs),
            "alignment_time_median_s": statistics.median(ct) if len(ct) == len(rs) else None,
            "lost_fraction_mean": _mean([r.get("network.lost_fraction") for r in rs]),
            "mean_age_s": _mean([r.get("network.mean_age_used_s") for r in rs]),
            "wall_s_mean": _mean([r.get("wall_s") for r in rs]),
            "engine": sorted({r.get("engine") for r in rs}),
        }
    return out


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return sum(xs) / len(xs) if xs else None


def figure(results: dict, lat: list, loss: list, path: Path, rate_hz, timeout_s: float = 0.5) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    names = [("flock7", "flocking (4.4), N = 7"), ("flock50", "flocking (4.4), N = 50"),
             ("cons7", "consensus (3.32), N = 7"), ("cons50", "consensus (3.32), N = 50")]
    names = [nt for nt in names if nt[0] in results]
    rows_ = (len(names) + 1) // 2
    fig, axes = plt.subplots(rows_, 2, figsize=(11, 5 * rows_), constrained_layout=True, squeeze=False)
    cmap = ListedColormap(["#d9534f", "#f0ad4e", "#5cb85c"])
    for ax, (key, title) in zip(axes.ravel(), names):
        res = results[key]
        grid = np.full((len(loss), len(lat)), np.nan)
        for i, lo in enumerate(loss):
            for j, la in enumerate(lat):
                c = res["cells"].get(_key(la, lo))
                if c is None:
                    ax.text(j, i, "not run", ha="center", va="center", fontsize=8)
                    continue
                frac = c["held"] / c["trials"]
                grid[i, j] = 2 if frac == 1 else (0 if frac == 0 else 1)
                if key.startswith("flock"):
                    extra = "" if c["min_pair_distance"] is None else f"\nmin {c['min_pair_distance']:.2f} m"
                else:
                    t = c["alignment_time_median_s"]
                    extra = f"\naligned {c['aligned']}/{c['trials']}" + ("" if t is None else f" {t:.1f} s")
                if c["edges_lost_max"]:
                    extra += f"\nt/o {c['timeouts']}, r {c['dropped_by_distance']}"
                ax.text(j, i, f"{c['held']}/{c['trials']}{extra}", ha="center", va="center", fontsize=8)
        ax.imshow(grid, origin="lower", cmap=cmap, vmin=0, vmax=2, aspect="auto")
        ax.set_xticks(range(len(lat)), [f"{x:g}" for x in lat])
        ax.set_yticks(range(len(loss)), [f"{100 * x:g}" for x in loss])
        ax.set_xlabel("latency [ms]")
        ax.set_ylabel("loss [%]")
        base = res["baseline"]
        btxt = "not run" if base is None else f"{base['held']}/{base['trials']} held"
        ax.set_title(f"{title}, {res['duration_s']:g} s\nideal (no network): {btxt}", fontsize=10)
    crit = (f"green: every trial kept all links (flocking: and min pair > {COLLISION_M} m); orange: some; red: none.\n"
            f"held/trials; min pair distance (flocking) or aligned trials and median alignment time (consensus);\n"
            f"links dropped: t/o = sender unheard for the {timeout_s:g} s timeout, r = received distance reached r. "
            f"Radio at {rate_hz:g} Hz.")
    fig.suptitle("Where the guarantees survive delay and loss (measured, fleetctl sweep)\n" + crit, fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def cost() -> None:
    """CPU time per step [ms] of the flocking missions (N = 7 and 50) through the reference
    integrator without and with the model (100 ms, 20 %, 20 Hz) and through the compiled loop,
    three interleaved repeats (process time: the machine is shared)."""
    from fleetctl.mission.loader import mission_from_dict
    from fleetctl.sim import simulate
    from fleetctl.sim.compiled import simulate_summary

    for N, dur in ((7, 2.0), (50, 0.5)):
        m = mission_from_dict(flocking(N, dur))
        mn = m.with_overrides({"network.latency_ms": 100, "network.loss": 0.2, "network.rate_hz": 20})
        simulate_summary(m)  # compile / load the cache first
        res = {"reference": [], "reference + radio": [], "compiled": []}
        for _ in range(3):
            for name, f in (("reference", lambda: simulate(m, check=False)),
                            ("reference + radio", lambda: simulate(mn, check=False)),
                            ("compiled", lambda: simulate_summary(m))):
                t = time.process_time()
                f()
                res[name].append((time.process_time() - t) / (dur / 0.01) * 1e3)
        print(f"N = {N}: " + ", ".join(f"{k} {min(v):.3f}-{max(v):.3f}" for k, v in res.items())
              + f" ms CPU per step (load {os.getloadavg()[0]:.1f})")


def _key(la, lo):
    return f"{float(la):g}ms/{float(lo):g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "comm_map"))
    ap.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "comm_map.png"))
    ap.add_argument("--latency", default="0,100,200,300")
    ap.add_argument("--loss", default="0,0.2,0.4,0.6")
    ap.add_argument("--seeds", type=int, default=3, help="trials per cell at N = 7")
    ap.add_argument("--seeds-large", type=int, default=2, help="trials per cell at N = 50")
    ap.add_argument("--rate-hz", type=float, default=20.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=0.5, help="network.neighbour_timeout_s [s]")
    ap.add_argument("--only", default="flock7,cons7,flock50,cons50", help="which of the four to run")
    ap.add_argument("--quick", action="store_true", help="2 x 2 grid, 1 trial per cell, short runs (a smoke run)")
    ap.add_argument("--replot", action="store_true", help="only redraw the figure from OUT/comm_map.json")
    ap.add_argument("--collect", action="store_true",
                    help="run nothing: build comm_map.json and the figure from the campaigns already in OUT "
                         "(e.g. one stopped early: each cell then has the trials that finished)")
    ap.add_argument("--cost", action="store_true", help="only measure the CPU time per step of the engines")
    a = ap.parse_args(argv)
    if a.cost:
        cost()
        return 0
    if a.replot:
        saved = json.loads((Path(a.out) / "comm_map.json").read_text())
        info = saved["info"]
        figure(saved["results"], info["latency_ms"], info["loss"], Path(a.figure), info["rate_hz"],
               info.get("neighbour_timeout_s", 0.5))
        print(f"figure {a.figure}")
        return 0
    lat = [float(x) for x in a.latency.split(",")]
    loss = [float(x) for x in a.loss.split(",")]
    dur7f, dur50, dur7c = 15.0, 10.0, 10.0
    if a.quick:
        lat, loss, a.seeds, a.seeds_large, dur7f, dur50, dur7c = lat[::3], loss[::3], 1, 1, 2.0, 1.0, 1.0
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    varies = [Vary("network.latency_ms", tuple(lat)), Vary("network.loss", tuple(loss))]
    G = len(lat) * len(loss)
    jobs = [("flock7", flocking(7, dur7f), a.seeds, True), ("cons7", consensus(7, dur7c), a.seeds, False),
            ("flock50", flocking(50, dur50), a.seeds_large, True), ("cons50", consensus(50, dur50), a.seeds_large, False)]
    jobs = [j for j in jobs if j[0] in a.only.split(",")]
    load0 = os.getloadavg()[0]
    t_all = time.perf_counter()
    results = {}
    if a.collect:
        for name, md, seeds, coll in jobs:
            if not (out / name / "manifest.json").exists() and not (out / name).exists():
                continue
            rows = ResultStore(out / name).read().to_pylist()
            bstore = ResultStore(out / (name + "_ideal"))
            base = bstore.read().to_pylist() if bstore.exists() and bstore.read() is not None else []
            results[name] = {
                "cells": {_key(k[0], k[1]): v for k, v in cells(rows, coll).items()},
                "baseline": cells(base, coll)[(None, None)] if base else None,
                "wall_s": None, "trials": len(rows) + len(base), "n_agents": rows[0].get("n_agents"),
                "duration_s": md["duration"], "collected": True,
            }
        jobs = []
    with dask_client(None, a.workers) if jobs else contextlib.nullcontext() as client:
        for name, md, seeds, coll in jobs:
            t0 = time.perf_counter()
            rows = run_one(client, out, name, md, varies, G * seeds, a.rate_hz, coll, a.timeout)
            base = run_one(client, out, name + "_ideal", md, [], seeds, None, coll)
            results[name] = {
                "cells": {_key(k[0], k[1]): v for k, v in cells(rows, coll).items()},
                "baseline": cells(base, coll)[(None, None)],
                "wall_s": time.perf_counter() - t0, "trials": len(rows) + len(base), "n_agents": rows[0].get("n_agents"),
                "duration_s": md["duration"],
            }
    wall = time.perf_counter() - t_all
    info = {"wall_s": wall, "load_before": load0, "load_after": os.getloadavg()[0], "cpus": os.cpu_count(),
            "machine": platform.platform(), "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(), "workers": a.workers, "latency_ms": lat, "loss": loss,
            "rate_hz": a.rate_hz, "neighbour_timeout_s": a.timeout, "seeds": a.seeds, "seeds_large": a.seeds_large,
            "collision_m": COLLISION_M, "alignment_tol": ALIGN_TOL}
    (out / "comm_map.json").write_text(json.dumps({"info": info, "results": results}, indent=1, default=str))
    for name, res in results.items():
        b = res["baseline"]
        print(f"{name} (N = {res['n_agents']}, {res['duration_s']:g} s, {res['trials']} trials, "
              f"{res['wall_s'] or float('nan'):.0f} s): ideal " + ("not run" if b is None else f"{b['held']}/{b['trials']} held"))
        for k, c in res["cells"].items():
            mp = c["min_pair_distance"]
            print(f"  {k:>12}: held {c['held']}/{c['trials']}, links lost max {c['edges_lost_max']}, "
                  f"timeouts {c['timeouts']}, by distance {c['dropped_by_distance']}, "
                  f"min pair {mp if mp is None else round(mp, 3)}, aligned {c['aligned']}/{c['trials']}, "
                  f"t_align {c['alignment_time_median_s']}, lost {c['lost_fraction_mean']}, age {c['mean_age_s']}, "
                  f"{c['wall_s_mean']:.1f} s/trial {c['engine']}")
    figure(results, lat, loss, Path(a.figure), a.rate_hz, a.timeout)
    print(f"figure {a.figure}; total {wall:.0f} s on {info['cpus']} CPUs ({info['processor']}, {info['machine']}), "
          f"{a.workers} workers, load {load0:.1f} before, {info['load_after']:.1f} after")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
