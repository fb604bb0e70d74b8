"""How far the tuned profile's velocity error integrates, and what the hover loop sees of it.

The leader flock contracts more on the mock than on PX4 SIH (docs/mock_fidelity.md, "The leader
flock's gap, measured in flight"): the vehicles' east velocity errors, integrated over 10 s, are
larger on the mock, while their σ and the hover loop's figures match. For the ``tuned`` profile
and variants of it (one parameter changed at a time), this prints

- the stationary integral of the east / north velocity error over 5, 10, 20 s (RMS; the error
  process alone, ``EstimatorBank``, 60 vehicles x 400 s: no 60 s window's scatter);
- from the fidelity harness's 60 s velocity-zero hovers (K vehicles, two seed sets, PX4's own
  procedure) the figures the suite holds the profile to: east velocity σ, estimated-velocity RMS,
  corr(truth, error), the position error's fast part, and the same integrals;
- PX4's figures from its 12 tuned hovers (``tests/data/px4_sih``) first.

    PYTHONPATH=$PWD python benchmarks/east_drift.py                  # every variant, ~6 min
    PYTHONPATH=$PWD python benchmarks/east_drift.py current "tau_v E 2"
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import mock_fidelity as mf  # noqa: E402
import sitl_mock.physics.estimator as est  # noqa: E402

TUNING = "tuned"
VARIANTS = {
    "current": {},
    "tau_v E 2": dict(vel_tau_s=(3.0, 2.0, 3.5)),                                 # 3 s
    "tau_v E 1": dict(vel_tau_s=(3.0, 1.0, 3.5)),
    "tau_v E 2, leak E 5": dict(vel_tau_s=(3.0, 2.0, 3.5), vel_leak_tau_s=(15.0, 5.0, 5.3)),
    "leak E 5": dict(vel_leak_tau_s=(15.0, 5.0, 5.3)),                              # 15 s
    "tilt bias E 5": dict(tilt_bias_tau_s=(10.0, 5.0, np.inf)),                     # 10 s
    # the tilt part's fusion time east 1 -> 1.5 s (PX4's own tilt fit, benchmarks/px4/tilt_fit.py:
    # residual 0.097 m/s at 1 and at 1.5 s, uncorrelated with the tilt part between 1.25 and 1.5 s)
    # and a faster exogenous part: matches the hovers' integral and loop figures together
    "tilt fuse E 1.5, tau_v E 1": dict(tilt_fuse_tau_s=(1.0, 1.5, 0.0), vel_tau_s=(3.0, 1.0, 3.5)),
}
WINDOWS = (5.0, 10.0, 20.0)


def integrals(t: np.ndarray, e: np.ndarray) -> np.ndarray:
    """(len(WINDOWS), 2) RMS of ∫e over each window, N and E; ``e`` (k, T, 2) on the uniform ``t``."""
    dt = float(np.median(np.diff(t)))
    cum = np.cumsum(e, axis=1) * dt
    out = []
    for w in WINDOWS:
        k = int(round(w / dt))
        d = cum[:, k:] - cum[:, :-k]
        out.append(np.sqrt(np.mean(d ** 2, axis=(0, 1))))
    return np.array(out)


def stationary(n: int = 60, seconds: float = 400.0, seed: int = 7) -> np.ndarray:
    bank = est.EstimatorBank(n, TUNING, seed=seed)
    rows = []
    for k in range(int(250 * seconds)):
        bank.step(1 / 250)
        if k % 10 == 0:
            rows.append(bank.vel_err[:, :2].copy())
    e = np.array(rows)[250:].transpose(1, 0, 2)     # drop 10 s; (n, T, 2)
    return integrals(np.arange(e.shape[1]) * 0.04, e)


def hover_figures(runs) -> dict:
    g, loop = mf.gm_table(runs), mf.hover_loop(runs)
    e = []
    for r in runs:
        t = r.a["t"]
        grid = np.arange(2.0, t[-1], 0.05)
        err = r.a["truth_vel"] - r.a["est_vel"]
        e.append(np.stack([np.interp(grid, t, err[:, k]) for k in range(2)], 1))
    n = min(len(x) for x in e)
    return {"sigma_E": g["vel_E"]["sigma"], "tau_E": g["vel_E"]["tau"], "est_E": loop["E"]["est_rms_m_s"],
            "corr_E": loop["E"]["corr_true_err"], "fast_E": loop["E"]["pos_fast_m"],
            "int": integrals(np.arange(n) * 0.05, np.array([x[:n] for x in e]))}


def _ints(a: np.ndarray, k: int) -> str:
    return " / ".join(f"{x:.2f}" for x in a[:, k])


def row(name: str, seed: str, h: dict, st: np.ndarray | None) -> str:
    return (f"| {name} | {seed} | {h['sigma_E']:.3f} | {h['tau_E']:.1f} | {h['est_E']:.3f} | {h['corr_E']:+.2f} | "
            f"{h['fast_E']:.3f} | {_ints(h['int'], 1)} | {_ints(h['int'], 0)} | {'-' if st is None else _ints(st, 1)} |")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("variants", nargs="*", default=list(VARIANTS), help=f"of: {', '.join(VARIANTS)}")
    ap.add_argument("-k", type=int, default=24)
    ap.add_argument("--seeds", type=int, nargs="*", default=[1000, 2000])
    a = ap.parse_args(argv)
    data = mf.reference_dir()
    px4 = mf._runs_px4(TUNING, "hover", data)
    segs = mf.segments_of([r.a for r in px4])
    print("| variant | seed | σ_v E (m/s) | τ E (s) | est. velocity RMS E (m/s) | corr(truth, error) E | "
          "pos fast E (m) | ∫e E over 5 / 10 / 20 s, 60 s hovers (m) | ∫e N (m) | ∫e E stationary (m) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    print(row("PX4 SIH (12 hovers)", "-", hover_figures(px4), None), flush=True)
    base = est.PROFILES[TUNING]
    try:
        for name in a.variants:
            est.PROFILES[TUNING] = dataclasses.replace(base, **VARIANTS[name])
            st = stationary()
            for seed in a.seeds:
                h = hover_figures(mf._runs_mock(TUNING, "hover", segs, a.k, seed))
                print(row(name, str(seed), h, st), flush=True)
    finally:
        est.PROFILES[TUNING] = base


if __name__ == "__main__":
    main()
