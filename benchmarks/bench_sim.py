"""Throughput of ``fleetctl.sim.simulate`` on flocking (4.4) against a bare RK4 loop.

For N agents on a square lattice at the desired distance (plus small random velocities), times
``simulate()`` (RK4 + topology every step + every summary metric + recording) and, in the same
process on the same initial state, a bare loop doing only what the integration needs (4 law
evaluations and one topology update per step). Prints agent-steps per second for both and the
simulator's overhead factor.

    python benchmarks/bench_sim.py [--sizes 10 100 1000] [--steps 200]
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

from fleetctl.laws import build_controller
from fleetctl.mission import mission_from_dict
from fleetctl.sim import simulate
from fleetctl.state import FleetState


def mission(n: int, steps: int, dt: float = 0.01):
    side = math.ceil(math.sqrt(n))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 1.0
    return mission_from_dict({
        "name": f"bench{n}", "law": "flocking", "dim": 2, "duration": steps * dt, "dt": dt,
        "agents": {"count": n, "sensing_radius": 2.0, "input_bound": 2.0,
                   "initial": {"position": g.tolist()}},
        "hysteresis": 1.0, "potential": {"desired_distance": 1.0, "psi_max": 1.0}}), g


def bare(m, st, steps):
    ctrl = build_controller(m)
    dt = m.model.dt
    p, v = st.p.copy(), st.v.copy()
    topo = ctrl.init_topology(st)
    for k in range(steps):
        t = k * dt
        f = lambda t, p, v: ctrl.inputs(FleetState(t=t, p=p, v=v), topo, None)
        a1 = f(t, p, v)
        a2 = f(t + dt / 2, p + dt / 2 * v, v + dt / 2 * a1)
        a3 = f(t + dt / 2, p + dt / 2 * (v + dt / 2 * a1), v + dt / 2 * a2)
        a4 = f(t + dt, p + dt * (v + dt / 2 * a2), v + dt * a3)
        p = p + dt / 6 * (v + 2 * (v + dt / 2 * a1) + 2 * (v + dt / 2 * a2) + (v + dt * a3))
        v = v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        topo = ctrl.update_topology(topo, FleetState(t=t + dt, p=p, v=v))
    return p


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000])
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    print(f"python {platform.python_version()} on {platform.machine()}, steps per run {args.steps}")
    print(f"{'N':>6} {'simulate agent-steps/s':>24} {'bare RK4 agent-steps/s':>24} {'overhead':>9}")
    rng = np.random.default_rng(0)
    for n in args.sizes:
        m, g = mission(n, args.steps)
        st = FleetState(t=0.0, p=g, v=rng.uniform(-0.02, 0.02, (n, 2)))
        simulate(m, state=st, duration=5 * m.model.dt)  # warm-up (numba compilation, caches)
        bare(m, st, 5)
        t0 = time.perf_counter()
        simulate(m, state=st)
        ts = time.perf_counter() - t0
        t0 = time.perf_counter()
        bare(m, st, args.steps)
        tb = time.perf_counter() - t0
        print(f"{n:>6} {n * args.steps / ts:>24,.0f} {n * args.steps / tb:>24,.0f} {ts / tb:>8.2f}x")


if __name__ == "__main__":
    main()
