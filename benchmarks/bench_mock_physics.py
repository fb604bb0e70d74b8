"""Benchmark sitl_mock.physics.QuadBank.step against a naive per-vehicle Python loop.

    python benchmarks/bench_mock_physics.py [--seconds 2.0]

For n = 1, 10, 100, 200, 1000 quadrotors (hovering, armed, position setpoints, 250 Hz):
steps/s and vehicle-steps/s of ``QuadBank.step`` (numba kernel over the bank, including the
per-step parameter packing that makes PARAM_SET changes live), and of the baseline: the SAME
model code run as plain Python (``quad_step_kernel.py_func``) vehicle by vehicle, i.e. what a
straightforward per-vehicle implementation costs. The real-time budget line shows the share of
one core the physics takes at 250 Hz.

Times are this thread's CPU time (``time.thread_time``), so that a busy shared machine (other
processes competing for the 2 cores) does not inflate the figures; pass ``--wall`` for wall
time.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from sitl_mock.physics import QuadBank, QuadParams, Setpoints
from sitl_mock.physics.quad import quad_step_kernel

HZ = 250.0
DT = 1.0 / HZ
clock = time.thread_time


def make(n: int):
    bank = QuadBank(n, QuadParams(), spawn_ned=np.zeros((n, 3)))
    sp = Setpoints.empty(n)
    bank.armed[:] = True
    sp.pos[:] = (0.0, 0.0, -3.0)
    for _ in range(50):
        bank.step(DT, sp)
    return bank, sp


def bench_bank(n: int, seconds: float) -> float:
    bank, sp = make(n)
    steps = 0
    t0 = clock()
    while True:
        for _ in range(50):
            bank.step(DT, sp)
        steps += 50
        el = clock() - t0
        if el >= seconds:
            return steps / el


def bench_naive(n: int, seconds: float) -> float:
    bank, sp = make(n)
    py = quad_step_kernel.py_func
    wind = np.zeros((n, 3))
    steps = 0
    t0 = clock()
    while True:
        bank.params.pack(n, bank._P)
        for i in range(n):
            s = slice(i, i + 1)
            py(DT, bank._P[:, s], bank.pos_ned[s], bank.vel_ned[s], bank.acc_ned[s], bank.quat[s],
               bank.omega[s], bank._act[s], bank._vel_int[s], bank._veld[s], bank._yaw_hold[s],
               bank.battery_remaining[s], bank.landed[s], bank.armed[s], bank.ground[s],
               bank.thrust_sp[s], sp.pos[s], sp.vel[s], sp.acc[s], sp.yaw[s], sp.yaw_rate[s],
               wind[s], wind[s], wind[s], wind[s], wind[s, 0])
        steps += 1
        el = clock() - t0
        if el >= seconds:
            return steps / el


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--seconds", type=float, default=2.0, help="time per measurement (s)")
    ap.add_argument("--wall", action="store_true", help="measure wall time, not CPU time")
    args = ap.parse_args()
    global clock
    if args.wall:
        clock = time.perf_counter
    make(1)  # compile / load the numba cache outside the timing
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}, "
          f"{'wall' if args.wall else 'thread CPU'} time")
    print(f"{'n':>5} | {'bank steps/s':>12} {'veh-steps/s':>12} {'us/step':>9} {'core@250Hz':>10} |"
          f" {'naive steps/s':>13} {'veh-steps/s':>12} | {'speed-up':>8}")
    for n in (1, 10, 100, 200, 1000):
        sb = bench_bank(n, args.seconds)
        sn = bench_naive(n, min(args.seconds, 1.0))
        print(f"{n:5d} | {sb:12.0f} {sb * n:12.0f} {1e6 / sb:9.1f} {HZ / sb * 100:9.1f}% |"
              f" {sn:13.1f} {sn * n:12.0f} | {sb / sn:7.0f}x")


if __name__ == "__main__":
    main()
