"""How much of PX4's velocity error its own attitude error explains: the mock's tilt part, fitted.

    python benchmarks/px4/tilt_fit.py [--data tests/data/px4_sih] [--tuning tuned,px4-default]

PX4's EKF rotates the measured specific force with its estimated attitude, so an attitude
error ``delta`` (roll, pitch) makes it integrate an acceleration error ``g (-pitch, roll)``
(north, east, vehicle facing north) until GPS fusion pulls the velocity back, while the EKF's
accelerometer-bias states absorb the slow part. The mock models this as

    e_tilt' = (a - b) - e_tilt / tau_fuse,   b' = (a - b) / tau_bias,   a = g (-pitch, roll)

(``sitl_mock/physics/estimator.py``). Here the same filter is run on PX4's *own* attitude error
(``est_euler - truth_euler`` of the 60 s velocity-zero hovers, 2 Hz, interpolated to 20 Hz) and
compared with PX4's own velocity error (``est_vel - truth_vel``): for a grid of (tau_fuse,
tau_bias) per axis it prints the median over flights of the correlation between the two, the
SD of the tilt part, of PX4's error and of the residual (PX4's error - tilt part, what the mock
draws as its exogenous part) and the residual's correlation with the tilt part; the best pair
per axis minimises the residual's variance. No mock is involved: this measures PX4.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
from scipy.signal import lfilter

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from sitl_mock.physics.fidelity import load_reference  # noqa: E402

G = 9.80665
DT = 0.05
FUSE_S = (0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0)
BIAS_S = (4.0, 6.0, 10.0, 20.0, 40.0, np.inf)


def flights(data, tuning):
    """Per hover flight: (tilt acceleration a (T, 2) N/E on a 20 Hz grid, mask of the manoeuvre
    window on that grid, PX4's velocity error in that window (T', 2))."""
    out = []
    for f in load_reference(tuning, "hover", data):
        ta = np.asarray(f["att_t"], float)
        d = np.asarray(f["est_euler"], float) - np.asarray(f["truth_euler"], float)
        d = (d + np.pi) % (2 * np.pi) - np.pi
        t = np.asarray(f["t"], float)
        ev = np.asarray(f["est_vel"], float) - np.asarray(f["truth_vel"], float)
        tt = np.arange(ta[0], ta[-1], DT)
        a = np.stack([-G * np.interp(tt, ta, d[:, 1]), G * np.interp(tt, ta, d[:, 0])], 1)
        m = (tt >= 0) & (tt <= t.max())
        out.append((a, m, np.stack([np.interp(tt[m], t, ev[:, k]) for k in range(2)], 1)))
    return out


def tilt_part(a, tau_fuse, tau_bias):
    """(T, 2) the tilt part of the velocity error from the tilt acceleration a (T, 2)."""
    x = a
    if np.isfinite(tau_bias):
        ab = 1.0 - np.exp(-DT / tau_bias)
        zi = (a[:200].mean(0) * (1.0 - ab))[None, :]
        x = a - lfilter([ab], [1.0, -(1.0 - ab)], a, axis=0, zi=zi)[0]
    return lfilter([0.0, DT], [1.0, -np.exp(-DT / tau_fuse)], x, axis=0)


def evaluate(fl, tau_fuse, tau_bias):
    """Median over flights, per axis N, E: corr, SD tilt part, SD PX4 error, SD residual,
    corr(residual, tilt part). (2, 5)"""
    rows = []
    for a, m, ev in fl:
        e = tilt_part(a, tau_fuse, tau_bias)[m]
        r = ev - e
        rows.append([[np.corrcoef(e[:, k], ev[:, k])[0, 1], e[:, k].std(), ev[:, k].std(),
                      r[:, k].std(), np.corrcoef(r[:, k], e[:, k])[0, 1]] for k in range(2)])
    return np.median(np.array(rows), axis=0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=None, help="reference folder (default tests/data/px4_sih)")
    ap.add_argument("--tuning", default="tuned,px4-default")
    args = ap.parse_args(argv)
    for tuning in args.tuning.split(","):
        fl = flights(args.data, tuning)
        grid = {(tf, tb): evaluate(fl, tf, tb) for tf in FUSE_S for tb in BIAS_S}
        print(f"{tuning}: {len(fl)} hovers")
        for k, ax in enumerate("NE"):
            (tf, tb), v = min(grid.items(), key=lambda kv: kv[1][k, 3])
            print(f"  {ax}: best tau_fuse {tf:g} s, tau_bias {tb:g} s: corr {v[k, 0]:.2f}, "
                  f"SD tilt part {v[k, 1]:.3f}, PX4 error {v[k, 2]:.3f}, residual {v[k, 3]:.3f} "
                  f"(corr with tilt part {v[k, 4]:+.2f}) m/s")
            for tb2 in BIAS_S:
                w = grid[(tf, tb2)]
                print(f"      tau_bias {tb2:>4g}: corr {w[k, 0]:.2f}, tilt {w[k, 1]:.3f}, "
                      f"residual {w[k, 3]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
