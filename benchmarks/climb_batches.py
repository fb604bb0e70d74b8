"""Tuned climb, the one unfitted manoeuvre whose mean the mock misses: PX4 against itself and the mock.

The main reference (``tests/data/px4_sih/tuned/climb``, 6 flights, armed 8-18 s after PX4's boot)
left the mock's mean 0.57 m RMS from PX4's (K = 48), above the 0.5 m target with a noise floor of
0.35 m. ``tests/data/px4_sih/more/tuned/climb`` holds 12 more flights recorded on 24 Dec with
arming slots that keep their noise apart (armed 20-42 s after boot):

    python benchmarks/px4/record.py -n 6 --first 0 -t tuned -m climb -b 2 --seed 41 \\
        --arm-slot-offset 12 --out tests/data/px4_sih/more

This prints, with the fidelity report's measures (``benchmarks/mock_fidelity.py``: RMS between
mean true trajectories, 3-D, horizontal, vertical, and the noise floor, the standard error of
the two means), PX4's first 6 against its later 12, and the mock (K vehicles, seed) against
each set and against all 18 pooled:

    PYTHONPATH=$PWD python benchmarks/climb_batches.py [-k 48] [--seed 3000]     # ~1 min
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

import mock_fidelity as mf  # noqa: E402
from sitl_mock.physics.fidelity import reference_dir, segments_of  # noqa: E402

MORE = REPO / "tests" / "data" / "px4_sih" / "more"


def _row(label: str, mc: dict) -> str:
    return (f"| {label} | {mc['runs_px4']} / {mc['runs_mock']} | {mc['mean_rms_m']:.2f} | "
            f"{mc['mean_rms_horizontal_m']:.2f} | {mc['mean_rms_vertical_m']:.2f} | {mc['noise_floor_m']:.2f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", type=int, default=48, help="mock vehicles (independent seeds)")
    ap.add_argument("--seed", type=int, default=3000)
    a = ap.parse_args(argv)
    first = mf._runs_px4("tuned", "climb", reference_dir())
    later = mf._runs_px4("tuned", "climb", MORE)
    pooled = first + later
    mock = mf._runs_mock("tuned", "climb", segments_of([r.a for r in pooled]), a.k, a.seed)
    print("| compared | runs (A / B) | mean vs mean (m) | horizontal | vertical | noise floor (m) |")
    print("|---|---|---|---|---|---|")
    print(_row("PX4 first 6 vs PX4 later 12", mf.mean_comparison(first, later)))
    print(_row("PX4 first 6 vs mock", mf.mean_comparison(first, mock)))
    print(_row("PX4 later 12 vs mock", mf.mean_comparison(later, mock)))
    print(_row("PX4 all 18 vs mock", mf.mean_comparison(pooled, mock)))
    print(f"\nrun-to-run spread (m): PX4 first {mf.spread_median(first):.2f}, later {mf.spread_median(later):.2f}, "
          f"all {mf.spread_median(pooled):.2f}; mock {mf.spread_median(mock):.2f} (K = {a.k}, seed {a.seed})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
