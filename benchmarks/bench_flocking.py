"""Benchmark: flocking (4.4) steps = hysteresis topology update (Definition 3.2) + law evaluation.

States: a jittered triangular lattice in the plane (spacing 1 m, sensing radius r = 1.3 m, so
about 6 neighbours each), a common velocity (0.5, 0.2) m/s plus ±0.01 m/s of random relative motion, advanced by one Euler step between
evaluations so that the topology update does real work. For each N the script times

* ``fleetctl``: ``ctrl.update_topology`` + ``ctrl.inputs`` of :func:`fleetctl.laws.build_controller`
  for a ``flocking`` mission (the code ``sim`` and ``run`` use), and
* ``naive``: a per-agent Python loop over all pairs (distance test with the hysteresis memory,
  then the same law term by term), run on the same states, for N ≤ 1000 (at N = 1000 on a
  sample of agents; its per-agent cost does not depend on which agents are sampled),

and prints agent-steps per second (N × steps / wall time), the speed-up and that both give the
same inputs. One process, one core (numpy/scipy single-threaded is forced below).

Compiled kernels are used at every size (``--default-paths``: the library default, numpy below
64 agents so that small runs skip numba's start-up).

    python benchmarks/bench_flocking.py [--quick] [--sizes 10,100] [--default-paths]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from fleetctl.graph import hysteresis  # noqa: E402
from fleetctl.laws import build_controller  # noqa: E402
from fleetctl.mission import mission_from_dict  # noqa: E402
from fleetctl.state import FleetState  # noqa: E402

R = 1.3
DT = 0.01


def lattice(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    cols = int(math.ceil(math.sqrt(n)))
    k = np.arange(n)
    x = (k % cols) + 0.5 * ((k // cols) % 2)
    y = (k // cols) * (math.sqrt(3) / 2)
    p = np.c_[x, y] + rng.uniform(-0.05, 0.05, (n, 2))
    v = np.array([0.5, 0.2]) + rng.uniform(-0.01, 0.01, (n, 2))  # a flock moving together
    return p, v


def mission(n: int):
    return mission_from_dict({
        "name": f"bench{n}", "law": "flocking", "dim": 2, "duration": 1.0, "dt": DT,
        "agents": {"count": n, "sensing_radius": R, "input_bound": 1.0},
        "potential": {"desired_distance": 1.0, "psi_max": 1.0}, "hysteresis": 0.1,
    })


def naive_inputs(ctrl, p, v, prev_edges, agents):
    """Per-agent loops over all pairs: hysteresis (Def. 3.2) then (4.4) term by term."""
    prm = ctrl.fparams
    r, eps = float(ctrl.radius[0]), ctrl.epsilon
    n = p.shape[0]
    edges = set()
    out = {}
    for i in agents:
        acc = [0.0, 0.0]
        for j in range(n):
            if j == i:
                continue
            dx = p[i][0] - p[j][0]
            dy = p[i][1] - p[j][1]
            s = math.sqrt(dx * dx + dy * dy)
            on = s < r if (j, i) in prev_edges else s < r - eps
            if not on:
                continue
            edges.add((j, i))
            ph = float(prm.apf.phi(s)) / max(s, 1e-12)
            acc[0] += ph * dx + prm.vel_gain * math.tanh((v[i][0] - v[j][0]) / prm.vel_scale)
            acc[1] += ph * dy + prm.vel_gain * math.tanh((v[i][1] - v[j][1]) / prm.vel_scale)
        k = prm.kappa[i]
        out[i] = (-k * acc[0], -k * acc[1])
    return out, edges


def bench(n: int, steps: int, rng, naive_agents: int | None, compiled: bool):
    m = mission(n)
    ctrl = build_controller(m)
    if compiled:  # compiled kernels at every size (the library default uses them from N >= 64)
        ctrl.use_kernels = True
        hysteresis.KERNEL_MIN_AGENTS = 0
    p, v = lattice(n, rng)
    st = FleetState(0.0, p, v)
    topo = ctrl.init_topology(st)
    u = ctrl.inputs(st, topo, None)
    # warm-up (allocations, any compiled kernels)
    for _ in range(3):
        p = p + DT * v
        st = FleetState(0.0, p, v)
        topo = ctrl.update_topology(topo, st)
        u = ctrl.inputs(st, topo, None)
    t0 = time.perf_counter()
    c0 = time.process_time()
    for _ in range(steps):
        p = p + DT * v
        st = FleetState(0.0, p, v)
        topo = ctrl.update_topology(topo, st)
        u = ctrl.inputs(st, topo, None)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    rate = n * steps / wall
    deg = topo.neighbours.n_edges / n
    res = {"N": n, "steps": steps, "wall_s": wall, "agent_steps_per_s": rate, "mean_degree": deg,
           "us_per_step": wall / steps * 1e6, "cpu_agent_steps_per_s": n * steps / max(cpu, 1e-9)}
    if naive_agents:
        prev = topo.edge_set() if hasattr(topo, "edge_set") else topo.neighbours.edge_set()
        agents = list(range(n)) if naive_agents >= n else list(rng.choice(n, naive_agents, replace=False))
        p2 = p + DT * v
        st2 = FleetState(0.0, p2, v)
        t1 = time.perf_counter()
        c1 = time.process_time()
        nu, _ = naive_inputs(ctrl, p2, v, prev, agents)
        nwall = time.perf_counter() - t1
        ncpu = time.process_time() - c1
        u2 = ctrl.inputs(st2, ctrl.update_topology(topo, st2), None)
        err = max(float(np.max(np.abs(np.array(nu[i]) - u2[i]))) for i in agents)
        res.update(naive_agent_steps_per_s=len(agents) / nwall, naive_agents=len(agents), max_abs_diff=err,
                   naive_cpu_agent_steps_per_s=len(agents) / max(ncpu, 1e-9))
        res["speedup"] = rate / res["naive_agent_steps_per_s"]
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    ap.add_argument("--sizes", default="10,100,1000,10000")
    ap.add_argument("--default-paths", action="store_true",
                    help="library defaults: numpy below 64 agents (no numba start-up), compiled above")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.processor() or platform.machine()}")
    print(f"load average at start: {os.getloadavg()[0]:.1f} (wall-clock rates suffer on a busy machine; "
          "the per-CPU-second rates count only this process's CPU time)")
    print(f"{'N':>6} {'deg':>5} {'steps':>6} {'us/step':>10} {'agent-steps/s':>14} {'per CPU-s':>12} "
          f"{'naive a-s/s':>12} {'naive/CPU-s':>12} {'speed-up':>9} {'max|du|':>9}")
    for n in (int(x) for x in args.sizes.split(",")):
        steps = {10: 2000, 100: 2000, 1000: 1000, 10000: 100}.get(n, max(20, 1_000_000 // n))  # ≤ 20 s of motion
        if args.quick:
            steps = max(5, steps // 20)
        naive = None if n > 1000 else (n if n <= 100 else 100)
        r = bench(n, steps, rng, naive, compiled=not args.default_paths)
        nv = (f"{r['naive_agent_steps_per_s']:12.0f} {r['naive_cpu_agent_steps_per_s']:12.0f} {r['speedup']:9.0f} "
              f"{r['max_abs_diff']:9.1e}") if naive else f"{'-':>12} {'-':>12} {'-':>9} {'-':>9}"
        print(f"{n:6d} {r['mean_degree']:5.1f} {steps:6d} {r['us_per_step']:10.1f} {r['agent_steps_per_s']:14.0f} "
              f"{r['cpu_agent_steps_per_s']:12.0f} {nv}")
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
