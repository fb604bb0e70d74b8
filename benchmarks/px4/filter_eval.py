"""How well the outer loop's state filter recovers PX4 SIH's true state from its estimate.

    python benchmarks/px4/filter_eval.py [--tuning tuned px4-default] [--manoeuvre hover mixed ...]
        [--accel-noise 0.05] [--model tuned|px4-default|same]

Replays the recorded EKF2 estimates of ``tests/data/px4_sih`` (10 Hz, 25 Hz for acc_step and
mixed) through :class:`fleetctl.runtime.states.KalmanStates` exactly as the loop calls it (one
``estimate`` per sample, ``commanded`` with the acceleration the setpoints ask for) and compares
raw telemetry and filter output with the ground truth logged beside them: RMS horizontal
velocity error, RMS horizontal position error, the filter's stated position σ, and the RMS of
the velocity *difference* between two vehicles (what the alignment terms see), per flight,
median [min, max] over flights.

The commanded acceleration of a recording: velocity segments give a = d/dt of the measured
second-order response to the setpoint (ζ 0.7, ω_n 3.5 rad/s, docs/px4_reference.md), acceleration
segments their setpoint minus drag k·v (k = 1 s⁻¹) of the estimate, hovers zero.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from fleetctl.runtime.states import EstimateErrorModel, FilterParams, KalmanStates, Snapshot  # noqa: E402

DATA = REPO / "tests" / "data" / "px4_sih"


def ned2enu(x):
    x = np.asarray(x, float)
    return np.stack([x[..., 1], x[..., 0], -x[..., 2]], axis=-1)


def commanded_acc(z) -> np.ndarray:
    """(n, 3) ENU acceleration the recording's setpoints ask for at its samples."""
    t = z["t"].astype(float)
    a = np.zeros((len(t), 3))
    seg = z["segments"]
    wn, ze = 3.5, 0.7
    # velocity setpoint per sample, then its 2nd-order response y and a = y'
    vsp = np.zeros((len(t), 3))
    acc_seg = np.zeros(len(t), bool)
    for s in seg:
        i = (t >= s[0]) & (t < s[1])
        if s[2] in (0, 2):
            vsp[i] = s[6:9]
        if s[2] == 3:
            acc_seg[i] = True
            a[i] = ned2enu(s[9:12])
    y = np.zeros(3)
    yd = np.zeros(3)
    out = np.zeros((len(t), 3))
    for k in range(1, len(t)):
        h = t[k] - t[k - 1]
        for _ in range(4):
            ydd = wn * wn * (vsp[k - 1] - y) - 2 * ze * wn * yd
            y = y + yd * h / 4
            yd = yd + ydd * h / 4
        out[k] = ned2enu(yd)
    ev = ned2enu(z["est_vel"].astype(float))
    out[acc_seg] = a[acc_seg] - 1.0 * ev[acc_seg] * np.array([1, 1, 0])
    out[:, 2] = np.where(acc_seg, 0.0, out[:, 2])
    return out


def run_file(path: str, params: FilterParams):
    z = np.load(path)
    t = z["t"].astype(float)
    m = t >= -2.0
    zp = ned2enu(z["est_pos"].astype(float) + z["origin_ned"])[m]
    zv = ned2enu(z["est_vel"].astype(float))[m]
    tp = ned2enu(z["truth_pos"].astype(float))[m]
    tv = ned2enu(z["truth_vel"].astype(float))[m]
    acc = commanded_acc(z)[m]
    t = t[m]
    f = KalmanStates(1, params)
    fp, fv, sg = np.zeros_like(zp), np.zeros_like(zv), np.zeros_like(zp)
    for k in range(len(t)):
        snap = Snapshot(zp[k:k + 1], zv[k:k + 1], np.array([t[k]]), np.array([t[k]]), np.array([t[k]]))
        out = f.estimate(snap, t[k])
        fp[k], fv[k], sg[k] = out.p3[0], out.v3[0], out.sigma_p3[0]
        f.commanded([0], acc[k:k + 1], t[k])
    return dict(t=t, zp=zp, zv=zv, tp=tp, tv=tv, fp=fp, fv=fv, sg=sg)


def rms_h(x):
    return float(np.sqrt(np.mean(np.sum(x[:, :2] ** 2, axis=1))))


def dist(xs):
    xs = np.asarray(xs)
    return f"{np.median(xs):.3f} [{xs.min():.3f}, {xs.max():.3f}]"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tuning", nargs="+", default=["tuned", "px4-default"])
    ap.add_argument("--manoeuvre", nargs="+", default=["hover", "vel_step_ff", "mixed", "acc_step"])
    ap.add_argument("--accel-noise", type=float, nargs="+", default=[0.05])
    ap.add_argument("--model", default="same", help="error model: tuned, px4-default or same (= the tuning's)")
    a = ap.parse_args(argv)
    print("| tuning | manoeuvre | model | q | flights | v err raw | v err filter | pair v diff err raw | "
          "pair v diff err filter | p err raw | p err filter | filter σ_p (h) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for tun in a.tuning:
        model = tun if a.model == "same" else a.model
        for man in a.manoeuvre:
            files = sorted(glob.glob(os.path.join(DATA, tun, man, "*.npz")))
            if not files:
                continue
            for q in a.accel_noise:
                params = FilterParams(model=EstimateErrorModel.named(model), accel_noise=(q, q, 4 * q))
                runs = [run_file(f, params) for f in files]
                vr = [rms_h(r["zv"] - r["tv"]) for r in runs]
                vf = [rms_h(r["fv"] - r["tv"]) for r in runs]
                pr = [rms_h(r["zp"] - r["tp"]) for r in runs]
                pf = [rms_h(r["fp"] - r["tp"]) for r in runs]
                sg = [float(np.sqrt(np.mean(np.sum(r["sg"][:, :2] ** 2, axis=1)))) for r in runs]
                # pairs: the error of v_i - v_j (independent flights stand in for two vehicles)
                dr, df = [], []
                for i in range(len(runs)):
                    j = (i + 1) % len(runs)
                    n = min(len(runs[i]["t"]), len(runs[j]["t"]))
                    ei = runs[i]["zv"][:n] - runs[i]["tv"][:n]
                    ej = runs[j]["zv"][:n] - runs[j]["tv"][:n]
                    dr.append(rms_h(ei - ej))
                    ei = runs[i]["fv"][:n] - runs[i]["tv"][:n]
                    ej = runs[j]["fv"][:n] - runs[j]["tv"][:n]
                    df.append(rms_h(ei - ej))
                print(f"| {tun} | {man} | {model} | {q:g} | {len(files)} | {dist(vr)} | {dist(vf)} | {dist(dr)} | "
                      f"{dist(df)} | {dist(pr)} | {dist(pf)} | {dist(sg)} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
