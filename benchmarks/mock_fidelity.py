"""The mock against real PX4 SIH, as distributions (issue: an honest mock).

For every tuning (``tuned``, ``px4-default``) and manoeuvre of ``tests/data/px4_sih``, flies the
same procedure on the mock with the matching estimator profile on K vehicles with independent
seeds (``sitl_mock.physics.fidelity.fly_segments``) and measures both with the same code
(``benchmarks/px4/analyse.py``):

- **mean trajectory**: the true position relative to t = 0, averaged over the runs, mock vs PX4:
  RMS of the difference over the manoeuvre, next to its noise floor (the standard error of the
  two means: what two sets of that many PX4 runs would differ by);
- **run-to-run spread**: median pairwise RMS between runs' true trajectories (analyse.spread),
  mock / PX4;
- **estimate error** in the 60 s hovers: σ (median over runs) and τ (pooled GM fit) per axis;
- **origin offsets**: σ per axis over many boots;
- **hover drift** over 30 s;
- **the loop against the error** in the 60 s velocity-zero hovers, per axis N, E (median over
  runs): RMS of the true velocity and of the estimated velocity (what the velocity loop holds at
  zero) and the zero-lag correlation of the true velocity with the estimate error. PX4's truth
  follows -e_vel closely (-0.88 / -0.96 tuned / default), because most of its velocity error
  comes from its attitude error, which moves the vehicle without the estimate seeing it.

```
PYTHONPATH=$PWD python benchmarks/mock_fidelity.py -k 12 --json benchmarks/out/mock_fidelity.json --markdown benchmarks/out/mock_fidelity.md
```
About 1 min on one core.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sitl_mock.physics.estimator import EstimatorBank  # noqa: E402
from sitl_mock.physics.fidelity import fly_segments, load_reference, reference_dir, segments_of  # noqa: E402


def _load_analyse():
    spec = importlib.util.spec_from_file_location("px4_analyse", REPO / "benchmarks" / "px4" / "analyse.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


analyse = _load_analyse()

TUNINGS = ("tuned", "px4-default")
MANOEUVRES = ("hover", "hover_pos", "vel_step", "vel_step_ff", "acc_step", "climb", "mixed")
#: what the mock's parameters were fitted to: the estimator's sigma / tau and the velocity-error
#: leak to the hovers, the mean response (drag_lin, att_kappa2: benchmarks/fit_mock_response.py)
#: to the velocity steps' mean velocity, the hover-thrust belief to acc_step's mean climb
FITTED = {"hover": "estimator", "vel_step": "mean response", "vel_step_ff": "mean response",
          "acc_step": "hover-thrust belief (vertical mean)"}


def _runs_px4(tuning, man, data):
    out = []
    for a in load_reference(tuning, man, data):
        meta = a.pop("meta")
        # response figures leave out flights that came near the ground (analyse does the same)
        out.append(analyse.Run(f"px4/{tuning}/{man}", meta, a))
    return out


def _runs_mock(tuning, man, segs, k, seed):
    flights = fly_segments(segs, k, estimator=tuning, seed=seed)
    return [analyse.Run(f"mock/{tuning}/{man}/{f.meta['vehicle']}",
                        {"tuning": tuning, "manoeuvre": man, **f.meta}, f.arrays()) for f in flights]


def _grid_traj(runs, T):
    tg = np.arange(0.0, T, 0.1)
    X = []
    for r in runs:
        p = np.stack([np.interp(tg, r.t, r.a["truth_pos"][:, k].astype(float)) for k in range(3)], 1)
        X.append(p - p[0])
    return tg, np.array(X)


def mean_comparison(px4, mock) -> dict:
    """RMS (m, 3-D) between the mock's and PX4's mean true trajectories, and the noise floor."""
    T = min(min(r.t[-1] for r in px4), min(r.t[-1] for r in mock))
    _, A = _grid_traj(px4, T)
    _, B = _grid_traj(mock, T)
    d = A.mean(0) - B.mean(0)
    rms = float(np.sqrt(np.mean(np.sum(d ** 2, 1))))
    # standard error of each mean (per sample, 3-D), RMS over time
    se2 = A.var(0, ddof=1).sum(1) / len(A) + B.var(0, ddof=1).sum(1) / len(B)
    floor = float(np.sqrt(np.mean(se2)))
    # horizontal and vertical separately
    dh = float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2)))
    dv = float(np.sqrt(np.mean(d[:, 2] ** 2)))
    return {"mean_rms_m": rms, "mean_rms_horizontal_m": dh, "mean_rms_vertical_m": dv,
            "noise_floor_m": floor, "runs_px4": len(A), "runs_mock": len(B), "duration_s": float(T)}


def spread_median(runs) -> float:
    T = min(r.t[-1] for r in runs)
    _, X = _grid_traj(runs, T)
    d = [float(np.sqrt(np.mean(np.sum((X[i] - X[j]) ** 2, 1))))
         for i, j in itertools.combinations(range(len(X)), 2)]
    return float(np.median(d))


def gm_table(runs) -> dict:
    s = analyse.gm_stats(runs)
    return {f"{q}_{ax}": {"sigma": s[f"{q}_{ax}"]["sigma"]["median"], "tau": s[f"{q}_{ax}"]["tau_pooled"]}
            for q in ("pos", "vel") for ax in "NED"}


#: the running mean the fast part of the position error is taken against [s]
FAST_WINDOW_S = 2.0


def _fast_part_sd(t: np.ndarray, x: np.ndarray, window: float = FAST_WINDOW_S) -> float:
    """SD of x minus its centred running mean over ``window`` s (the ends, half a window, dropped)."""
    k = max(int(round(window / float(np.median(np.diff(t))))), 2)
    fast = (x - np.convolve(x, np.ones(k) / k, mode="same"))[k:-k]
    return float(fast.std())


def _from_start(r, *keys):
    """A run's times and the arrays ``keys`` from t = 0 on (the manoeuvre), as floats."""
    m = r.t >= 0
    return (r.t[m].astype(float), *[r.a[k][m].astype(float) for k in keys])


def hover_loop(runs) -> dict:
    """Per axis N, E, D: median over runs of RMS true velocity, RMS estimated velocity (m/s),
    corr(true velocity, estimate error), over the manoeuvre (t >= 0), and the SD of the position
    error's fast part (m): the error minus its 2 s running mean, what jitters a neighbour's
    relative position in a control loop (its slow part moves the pair together)."""
    rows = []
    for r in runs:
        t, tv, ev, p, tp = _from_start(r, "truth_vel", "est_vel", "est_pos", "truth_pos")
        pe = p - tp
        rows.append([[float(np.sqrt(np.mean(tv[:, k] ** 2))), float(np.sqrt(np.mean(ev[:, k] ** 2))),
                      float(np.corrcoef(tv[:, k], ev[:, k] - tv[:, k])[0, 1]), _fast_part_sd(t, pe[:, k])]
                     for k in range(3)])
    med = np.median(np.array(rows), axis=0)
    return {ax: {"true_rms_m_s": float(med[k, 0]), "est_rms_m_s": float(med[k, 1]),
                 "corr_true_err": float(med[k, 2]), "pos_fast_m": float(med[k, 3])} for k, ax in enumerate("NED")}


def consistency(runs, lags=(1.0, 5.0)) -> dict:
    """Per axis N, E, D and lag T (s): RMS over runs and times of p̂(t + T) - p̂(t) - ∫v̂ over
    [t, t + T] (m), t >= 0: how far the reported position moves other than by the reported
    velocity. An EKF's is small (its position integrates its velocity between GPS fixes); a
    position error that copies the velocity error makes it large, and a position loop acts on it."""
    out = {}
    for T in lags:
        rows = []
        for r in runs:
            t, p, v = _from_start(r, "est_pos", "est_vel")
            cum = np.concatenate([np.zeros((1, 3)), np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], 0)])
            k = max(int(round(T / float(np.median(np.diff(t))))), 1)
            rows.append((p[k:] - p[:-k]) - (cum[k:] - cum[:-k]))
        d = np.concatenate(rows)
        out[f"{T:g}s"] = {ax: float(np.sqrt(np.mean(d[:, i] ** 2))) for i, ax in enumerate("NED")}
    return out


def hold_wander(runs, after_s: float = 3.0) -> dict:
    """Per axis N, E, D: RMS (m) over runs of the reported position minus the position-hold
    setpoint (the reported position at t = 0) from ``after_s`` to the end of a ``hover_pos``: how
    far the estimate the loop holds wanders from its setpoint (the form-up's arrival test sees it)."""
    rows = []
    for r in runs:
        t = r.t.astype(float)
        p = r.a["est_pos"].astype(float)
        p0 = np.array([np.interp(0.0, t, p[:, k]) for k in range(3)])
        rows.append(p[t >= after_s] - p0)
    d = np.concatenate(rows)
    return {ax: float(np.sqrt(np.mean(d[:, i] ** 2))) for i, ax in enumerate("NED")}


def origin_sigma(n: int, seed: int) -> dict:
    o = np.concatenate([EstimatorBank(1, t, seed=seed + i).origin_offset for i in range(n) for t in TUNINGS])
    return {ax: float(o[:, k].std()) for k, ax in enumerate("NED")}


def run(k: int = 12, seed: int = 1000, data=None, manoeuvres=MANOEUVRES, tunings=TUNINGS, log=print) -> dict:
    data = data or reference_dir()
    res = {"k": k, "seed": seed, "manoeuvres": {}, "estimate_error": {}, "hover_drift": {},
           "hover_loop": {}, "consistency": {}, "hold_wander": {}}
    for tun in tunings:
        for man in manoeuvres:
            t0 = time.perf_counter()
            px4 = _runs_px4(tun, man, data)
            segs = segments_of([r.a for r in px4])
            mock = _runs_mock(tun, man, segs, k, seed)
            mc = mean_comparison(px4, mock)
            sp_px4, sp_mock = spread_median(px4), spread_median(mock)
            entry = {**mc, "spread_px4_m": sp_px4, "spread_mock_m": sp_mock,
                     "spread_ratio": sp_mock / sp_px4, "fitted": FITTED.get(man, "")}
            res["manoeuvres"].setdefault(tun, {})[man] = entry
            if man == "hover":
                res["estimate_error"][tun] = {"px4": gm_table(px4), "mock": gm_table(mock)}
                res["hover_loop"][tun] = {"px4": hover_loop(px4), "mock": hover_loop(mock)}
                res["consistency"][tun] = {"px4": consistency(px4), "mock": consistency(mock)}
            if man == "hover_pos":
                res["hold_wander"][tun] = {"px4": hold_wander(px4), "mock": hold_wander(mock)}
            if man in ("hover", "hover_pos"):
                dp, dm = analyse.hover_drift(px4)[man], analyse.hover_drift(mock)[man]
                res["hover_drift"].setdefault(tun, {})[man] = {
                    "px4_horizontal_median_m": dp["horizontal_30s_m"]["median"],
                    "mock_horizontal_median_m": dm["horizontal_30s_m"]["median"],
                    "px4_vertical_median_m": dp["vertical_30s_m"]["median"],
                    "mock_vertical_median_m": dm["vertical_30s_m"]["median"]}
            if log:
                log(f"{tun:12s} {man:12s} mean {mc['mean_rms_m']:.2f} m (floor {mc['noise_floor_m']:.2f})  "
                    f"spread mock {sp_mock:.2f} / px4 {sp_px4:.2f} = {sp_mock / sp_px4:.2f}  "
                    f"({time.perf_counter() - t0:.1f} s)")
    stats = json.loads((Path(data) / "stats.json").read_text())
    po = stats["origins"]["all"]
    res["origins"] = {"px4": {ax: po[f"sigma_{ax}"] for ax in "NED"}, "px4_boots": po["n_boots"],
                      "mock": origin_sigma(200, seed), "mock_boots": 400}
    return res


def markdown(res: dict) -> str:
    L = [f"Mock: K = {res['k']} vehicles per manoeuvre, seed {res['seed']}.", "",
         "| tuning | manoeuvre | fitted? | mean vs mean RMS 3-D (m) | horizontal | vertical | noise floor (m) | spread PX4 (m) | spread mock (m) | ratio |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for tun, mans in res["manoeuvres"].items():
        for man, e in mans.items():
            L.append(f"| {tun} | {man} | {e['fitted'] or 'no'} | {e['mean_rms_m']:.2f} | "
                     f"{e['mean_rms_horizontal_m']:.2f} | {e['mean_rms_vertical_m']:.2f} | {e['noise_floor_m']:.2f} | "
                     f"{e['spread_px4_m']:.2f} | {e['spread_mock_m']:.2f} | {e['spread_ratio']:.2f} |")
    L += ["", "| tuning | quantity | PX4 σ | mock σ | ratio | PX4 τ (s) | mock τ (s) |", "|---|---|---|---|---|---|---|"]
    for tun, d in res["estimate_error"].items():
        for q in d["px4"]:
            a, b = d["px4"][q], d["mock"][q]
            L.append(f"| {tun} | {q} | {a['sigma']:.3f} | {b['sigma']:.3f} | {b['sigma'] / a['sigma']:.2f} | "
                     f"{a['tau']:.1f} | {b['tau']:.1f} |")
    o = res["origins"]
    L += ["", f"| origin offset σ | N | E | D |", "|---|---|---|---|",
          f"| PX4 ({o['px4_boots']} boots) | " + " | ".join(f"{o['px4'][a]:.3f}" for a in "NED") + " |",
          f"| mock ({o['mock_boots']} boots) | " + " | ".join(f"{o['mock'][a]:.3f}" for a in "NED") + " |"]
    L += ["", "| tuning | manoeuvre | 30 s drift horizontal PX4 / mock (m) | vertical PX4 / mock (m) |", "|---|---|---|---|"]
    for tun, d in res["hover_drift"].items():
        for man, e in d.items():
            L.append(f"| {tun} | {man} | {e['px4_horizontal_median_m']:.2f} / {e['mock_horizontal_median_m']:.2f} | "
                     f"{e['px4_vertical_median_m']:.2f} / {e['mock_vertical_median_m']:.2f} |")
    L += ["", "| tuning | axis | true velocity RMS PX4 / mock (m/s) | estimated velocity RMS PX4 / mock (m/s) | "
          "corr(truth, error) PX4 / mock | pos fast PX4 / mock (m) |", "|---|---|---|---|---|---|"]
    for tun, d in res["hover_loop"].items():
        for ax in "NED":
            a, b = d["px4"][ax], d["mock"][ax]
            L.append(f"| {tun} | {ax} | {a['true_rms_m_s']:.3f} / {b['true_rms_m_s']:.3f} | "
                     f"{a['est_rms_m_s']:.3f} / {b['est_rms_m_s']:.3f} | "
                     f"{a['corr_true_err']:+.2f} / {b['corr_true_err']:+.2f} | "
                     f"{a['pos_fast_m']:.3f} / {b['pos_fast_m']:.3f} |")
    if res.get("consistency"):
        L += ["", "| tuning | p̂ - ∫v̂ over 1 s, N / E / D, PX4 (m) | mock | over 5 s, PX4 | mock | "
              "hold wander N / E / D, PX4 (m) | mock |", "|---|---|---|---|---|---|---|"]
        for tun, d in res["consistency"].items():
            def f3(x):
                return " / ".join(f"{x[ax]:.2f}" for ax in "NED")
            hw = res["hold_wander"].get(tun, {})
            L.append(f"| {tun} | {f3(d['px4']['1s'])} | {f3(d['mock']['1s'])} | {f3(d['px4']['5s'])} | "
                     f"{f3(d['mock']['5s'])} | {f3(hw['px4']) if hw else '-'} | {f3(hw['mock']) if hw else '-'} |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-k", type=int, default=12, help="mock runs (vehicles, seeds) per manoeuvre")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--data", default=None, help="reference directory (default tests/data/px4_sih)")
    ap.add_argument("--manoeuvres", nargs="*", default=list(MANOEUVRES))
    ap.add_argument("--tunings", nargs="*", default=list(TUNINGS))
    ap.add_argument("--json", default=None)
    ap.add_argument("--markdown", default=None)
    a = ap.parse_args(argv)
    try:
        res = run(a.k, a.seed, a.data, a.manoeuvres, a.tunings)
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    md = markdown(res)
    print(md)
    for path, text in ((a.json, json.dumps(res, indent=1)), (a.markdown, md)):
        if path:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
