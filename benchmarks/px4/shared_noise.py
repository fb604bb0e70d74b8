"""Do a fleet's vehicles share their estimate errors? Pairwise delayed correlation from run records.

PX4 SIH seeds its noise generator with a constant: every instance draws the same sensor noise as
a function of its time since boot, and its EKF error follows that noise closely. Instances booted
apart (``benchmarks/px4/fly.py`` boots them ``--stagger`` 3 s apart) then carry one error
realisation, each delayed by its boot offset. This finds, for every pair of vehicles of each
``fleetctl run`` record with truth (``v_raw`` − ``v_true``, horizontal axes, the law's phase after
3 s, resampled at 20 Hz), the delay in ±17 s at which their velocity errors correlate best, and
that correlation (mean of east and north):

    python benchmarks/px4/shared_noise.py OUT/leader_flock_5-ship/r* OUT2/leader_flock_5/r*

One line per run (``ij:corr@delay``; a positive delay: j's error is i's, later), then the mean
over all pairs and runs. Measured on 12 tuned PX4 leader-flock runs (24 Dec): 0.70 over all
pairs (0.92 within the groups {0, 1} and {2, 3, 4}, 0.54 across), delay 3.2-3.3 s per instance;
at zero delay |r| < 0.1. The bundled mock: about 0 (independent vehicles) unless
``sitl_mock --estimator-shared KAPPA`` (then KAPPA at the delay ``--estimator-stagger``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from inflight_errors import load  # noqa: E402

STEP = 0.05       # s, resampling
MAX_LAG_S = 17.0  # s, the delays searched
MIN_OVERLAP = 300  # samples (15 s) a delay must leave


def pair_peaks(run: Path) -> list[tuple[int, int, float, float]] | None:
    """[(i, j, peak correlation, delay s)] for every pair of the run's vehicles, or None."""
    r = load(run)
    if r is None:
        return None
    t = r["t"]
    e = r["v_raw"] - r["v_true"]
    tt = np.arange(t[0], t[-1], STEP)
    n = e.shape[1]
    E = np.array([[np.interp(tt, t, np.nan_to_num(e[:, i, ax])) for ax in (0, 1)] for i in range(n)])
    out = []
    kmax = int(round(MAX_LAG_S / STEP))
    for i in range(n):
        for j in range(i + 1, n):
            best = (-2.0, 0.0)
            for L in range(-kmax, kmax + 1):
                a = E[i, :, max(0, -L):len(tt) - max(0, L)]
                b = E[j, :, max(0, L):len(tt) - max(0, -L)]
                if a.shape[1] < MIN_OVERLAP:
                    continue
                c = 0.5 * (np.corrcoef(a[0], b[0])[0, 1] + np.corrcoef(a[1], b[1])[0, 1])
                if c > best[0]:
                    best = (float(c), L * STEP)
            out.append((i, j, *best))
    return out


def main(argv=None) -> int:
    dirs = list(sys.argv[1:] if argv is None else argv)
    if not dirs:
        print("usage: shared_noise.py RUN_DIR ...", file=sys.stderr)
        return 2
    allc = []
    for d in dirs:
        rows = pair_peaks(Path(d))
        if rows is None:
            print(f"{d}: no record with truth, skipped", file=sys.stderr)
            continue
        allc += [c for _, _, c, _ in rows]
        print(d, " ".join(f"{i}{j}:{c:.2f}@{lag:+.1f}" for i, j, c, lag in rows))
    if not allc:
        return 2
    print(f"peak correlation over {len(allc)} pairs: mean {np.mean(allc):.2f}, "
          f"quartiles {np.percentile(allc, 25):.2f} / {np.percentile(allc, 75):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
