"""Cost of one runtime-monitor tick (fleetctl.theory.Monitor.update) for `fleetctl run`.

Feeds a flocking fleet (the real law, build_controller) through ``Monitor.update`` for N = 10,
100, 1000 and prints the mean time per tick, beside a naive reference in the same process on
the same states (Python loops over all pairs for separation, Python sets for edge loss, a
Python BFS for connectivity, per-agent loops for the input bound). Target: 100 vehicles at
20 Hz, i.e. well under 50 ms per tick.

    python benchmarks/bench_monitors.py [--ticks 200]
"""

from __future__ import annotations

import argparse
import math
import time
from collections import deque

import numpy as np

from fleetctl.laws import build_controller
from fleetctl.mission import mission_from_dict
from fleetctl.state import FleetState
from fleetctl.theory import Monitor


def lattice(n, d, dim=2):
    side = int(math.ceil(n ** (1 / dim)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * dim, indexing="ij"), -1).reshape(-1, dim)[:n]
    return d * g.astype(float)


def naive_tick(p, edges_prev, edges_now, u, ub, min_sep, E, E_min):
    n = len(p)
    dmin = math.inf
    for i in range(n):
        for j in range(i + 1, n):
            dmin = min(dmin, math.dist(p[i], p[j]))
    lost = [e for e in edges_prev if e not in edges_now]
    adj = [[] for _ in range(n)]
    for a, b in edges_now:
        adj[a].append(b)
        adj[b].append(a)
    seen = {0}
    q = deque([0])
    while q:
        a = q.popleft()
        for b in adj[a]:
            if b not in seen:
                seen.add(b)
                q.append(b)
    over = [i for i in range(n) if math.hypot(*u[i]) > ub[i]]
    return dmin < min_sep, bool(lost), len(seen) < n, bool(over), E > E_min


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--sizes", default="10,100,1000")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"{'N':>6} {'monitor us/tick':>16} {'naive us/tick':>14} {'speed-up':>9}")
    for n in [int(x) for x in a.sizes.split(",")]:
        m = mission_from_dict({"name": "bench", "law": "flocking", "dim": 2, "duration": 1.0,
                               "agents": {"count": n, "input_bound": 1.0, "sensing_radius": 2.0},
                               "potential": {"desired_distance": 1.0}})
        ctrl = build_controller(m)
        p0 = lattice(n, 1.0)
        states = [FleetState(t=0.05 * k, p=p0 + 0.02 * rng.standard_normal(p0.shape),
                             v=0.05 * rng.standard_normal(p0.shape)) for k in range(a.ticks)]
        topo = ctrl.init_topology(states[0])
        topos, us = [], []
        for s in states:
            topo = ctrl.update_topology(topo, s)
            topos.append(topo)
            us.append(ctrl.inputs(s, topo, None))
        mon = Monitor.from_controller(ctrl, m)
        t0 = time.perf_counter()
        for s, tp, u in zip(states, topos, us):
            mon.update(s, tp, u)
        t_mon = (time.perf_counter() - t0) / a.ticks
        k_naive = max(2, min(a.ticks, 20 if n >= 1000 else a.ticks))
        ub = np.full(n, 1.0)
        prev = set(zip(topos[0].neighbours.src.tolist(), topos[0].neighbours.dst.tolist()))
        t0 = time.perf_counter()
        for s, tp, u in list(zip(states, topos, us))[:k_naive]:
            now = set(zip(tp.neighbours.src.tolist(), tp.neighbours.dst.tolist()))
            E = ctrl.energy(s, tp, None)
            naive_tick(s.p.tolist(), prev, now, u.tolist(), ub, 0.3, E, E)
            prev = now
        t_naive = (time.perf_counter() - t0) / k_naive
        print(f"{n:>6} {t_mon * 1e6:>16.0f} {t_naive * 1e6:>14.0f} {t_naive / t_mon:>8.1f}x")


if __name__ == "__main__":
    main()
