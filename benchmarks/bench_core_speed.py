"""Simulation speed in agent-steps per second for the flocking law (4.4): the campaign's compiled
whole-run loop (fleetctl.sim.compiled) beside ``fleetctl sim``'s reference integrator
(fleetctl.sim.simulate), on the same lattice-like states, in the same run, one core.

    python benchmarks/bench_core_speed.py [--sizes 10,100,1000,10000] [--steps 1000] [--repeat 5]

Agents start on a square lattice at the desired distance d = r/2 of Example 4.1 (about 8
neighbours within r; the lattice then contracts to about 14) with small random velocities; RK4,
hysteresis updated every step, as in the thesis's examples. Each size runs ``--repeat`` times,
compiled and reference interleaved, and prints the best and the median (the machines are shared
and noisy: the best run is the one least disturbed). The vector width in use is printed (see
fleetctl/simd.py; FLEETCTL_VECTOR_WIDTH=256 for numba's default).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from fleetctl.mission import mission_from_dict
from fleetctl.sim import simulate
from fleetctl.sim.compiled import simulate_summary
from fleetctl.state import FleetState


def lattice_mission(N: int, steps: int, dt: float = 0.01):
    side = int(np.ceil(np.sqrt(N)))
    r, d = 2.0, 1.0
    xy = np.array([(d * (k % side), d * (k // side)) for k in range(N)], float)
    rng = np.random.default_rng(N)
    v = rng.uniform(-0.2, 0.2, (N, 2))
    m = mission_from_dict({
        "name": f"lattice{N}", "law": "flocking", "dim": 2, "duration": steps * dt, "dt": dt, "seed": 1,
        "agents": {"count": N, "input_bound": 2.0, "sensing_radius": r,
                   "initial": {"position": xy.tolist(), "velocity": v.tolist()}},
        "hysteresis": 0.1, "gains": {"degree_bound": 12},
        "potential": {"desired_distance": d, "psi_max": 1.0},
    })
    return m, FleetState(t=0.0, p=xy, v=v)


def nocheck(mission, state):
    class _R:
        conditions: list = []
        all_hold = True

        def to_dict(self):
            return {}
    return _R()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", default="10,100,1000,10000")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}, "
          f"numba vectors: {'512' if '-prefer-256-bit' in os.environ.get('NUMBA_CPU_FEATURES', '') else '256'}-bit")
    warm, st = lattice_mission(10, 2)
    simulate_summary(warm, state=st, check=nocheck)
    print(f"{'N':>6} {'compiled best':>14} {'median':>11} {'reference best':>15} {'median':>9} {'speed-up':>9}"
          "   (agent-steps/s)")
    for N in (int(x) for x in args.sizes.split(",")):
        m, st = lattice_mission(N, args.steps)
        ref_steps = max(10, min(args.steps, 200_000 // N))
        m2, st2 = lattice_mission(N, ref_steps)
        fast, ref = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            simulate_summary(m, state=st, check=nocheck)
            fast.append(N * args.steps / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            simulate(m2, state=st2, check=nocheck, record_every=ref_steps)
            ref.append(N * ref_steps / (time.perf_counter() - t0))
        fb, fm, rb, rm = max(fast), float(np.median(fast)), max(ref), float(np.median(ref))
        print(f"{N:>6} {fb:>14,.0f} {fm:>11,.0f} {rb:>15,.0f} {rm:>9,.0f} {fb / rb:>8.1f}x")


if __name__ == "__main__":
    main()
