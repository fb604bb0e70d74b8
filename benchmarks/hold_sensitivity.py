"""Which estimator parameter moves the default profile's east position-hold wander?

The mock's ``px4-default`` estimate wanders from a position-hold setpoint more than PX4's east
(``benchmarks/mock_fidelity.py``, "Consistency and hold": 0.42 against 0.29 m pooled RMS over
the 12 PX4 ``hover_pos`` runs). This flies the ``hover_pos`` manoeuvre on the mock (the
fidelity report's procedure: PX4's own setpoint segments, K vehicles = seeds) with one profile
parameter changed at a time and prints, per variant and seed set, the pooled hold wander N / E,
the median of the per-run east values, the east position error's fast part (error minus its
2 s running mean, from the 60 s hovers) and the per-run Mann-Whitney p against PX4's runs.

    PYTHONPATH=$PWD python benchmarks/hold_sensitivity.py            # every variant, ~4 min
    PYTHONPATH=$PWD python benchmarks/hold_sensitivity.py current "E indep 12"
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
from scipy.stats import mannwhitneyu

sys.path.insert(0, str(Path(__file__).resolve().parent))

import mock_fidelity as mf  # noqa: E402
import sitl_mock.physics.estimator as est  # noqa: E402

TUNING = "px4-default"
NAN = math.nan
_D = math.radians
VARIANTS = {
    "current": {},
    "E indep 1": dict(pos_indep_tau_s=(NAN, 1.0, NAN)),     # the rule gives 2.9 s
    "E indep 6": dict(pos_indep_tau_s=(NAN, 6.0, NAN)),
    "E indep 12": dict(pos_indep_tau_s=(NAN, 12.0, NAN)),
    "rho 0.6": dict(rho=0.6),                                # 0.84 measured
    "tilt fuse E 1": dict(tilt_fuse_tau_s=(1.0, 1.0, 0.0)),  # 2 s fitted
    "vel leak E 5": dict(vel_leak_tau_s=(10.0, 5.0, 4.8)),   # 10 s
    "vel tau E 3": dict(vel_tau_s=(8.0, 3.0, 6.8)),          # 6 s
    "roll sigma 0.7": dict(att_sigma_rad=(_D(0.7), _D(0.85), _D(2.07))),  # 1.09 deg
}


def measure(k: int, seed: int) -> dict:
    data = mf.reference_dir()
    px4 = mf._runs_px4(TUNING, "hover_pos", data)
    mock = mf._runs_mock(TUNING, "hover_pos", mf.segments_of([r.a for r in px4]), k, seed)
    hov_px4 = mf._runs_px4(TUNING, "hover", data)
    hov_mock = mf._runs_mock(TUNING, "hover", mf.segments_of([r.a for r in hov_px4]), k, seed)
    per_px4 = [mf.hold_wander([r])["E"] for r in px4]
    per_mock = [mf.hold_wander([r])["E"] for r in mock]
    return {"px4": mf.hold_wander(px4), "mock": mf.hold_wander(mock),
            "median_px4_E": float(np.median(per_px4)), "median_mock_E": float(np.median(per_mock)),
            "p_E": float(mannwhitneyu(per_px4, per_mock).pvalue),
            "fast_E_px4": mf.hover_loop(hov_px4)["E"]["pos_fast_m"],
            "fast_E_mock": mf.hover_loop(hov_mock)["E"]["pos_fast_m"]}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("variants", nargs="*", default=list(VARIANTS), help=f"of: {', '.join(VARIANTS)}")
    ap.add_argument("-k", type=int, default=12)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1000, 2000])
    a = ap.parse_args(argv)
    base = est.PROFILES[TUNING]
    print("| variant | seed | hold N PX4 / mock (m) | hold E PX4 / mock (m) | per-run median E PX4 / mock | "
          "Mann-Whitney p (E) | pos fast E PX4 / mock (m) |")
    print("|---|---|---|---|---|---|---|")
    try:
        for name in a.variants:
            est.PROFILES[TUNING] = dataclasses.replace(base, **VARIANTS[name])
            for seed in a.seeds:
                r = measure(a.k, seed)
                print(f"| {name} | {seed} | {r['px4']['N']:.2f} / {r['mock']['N']:.2f} | "
                      f"{r['px4']['E']:.2f} / {r['mock']['E']:.2f} | {r['median_px4_E']:.2f} / "
                      f"{r['median_mock_E']:.2f} | {r['p_E']:.3f} | {r['fast_E_px4']:.3f} / "
                      f"{r['fast_E_mock']:.3f} |", flush=True)
    finally:
        est.PROFILES[TUNING] = base


if __name__ == "__main__":
    main()
