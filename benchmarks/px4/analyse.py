"""Measure what real PX4 SIH does, from the recordings of ``benchmarks/px4/record.py``.

    python benchmarks/px4/analyse.py [--data tests/data/px4_sih] [--json tests/data/px4_sih/stats.json]

Reads every ``<data>/<tuning>/<manoeuvre>/*.npz`` and prints (and writes as JSON) per tuning:

- estimate error e = estimate - truth (estimate in the truth frame: EKF local position + the EKF
  origin's offset from the true home), position and velocity, per axis N, E, D: mean, sigma and the
  correlation time tau of a first-order Gauss-Markov fit, as min/median/max over the 60 s hovers.
  tau: least-squares fit of the autocorrelation a GM process shows in a record of that length
  (exp(-lag/tau) with the finite-record bias, see acf_expected) to the sample autocorrelation of
  the de-meaned error over lags 0 < lag <= 12 s, per run and pooled (fit to the mean
  autocorrelation of all runs); an AR(1) fit on data resampled at 0.5 s (tau = -0.5 s / ln phi1,
  biased low for tau > 2 s) is given beside it as a cross-check;
- the same errors during the other manoeuvres (does motion change them?), attitude errors and the
  accelerometer-bias estimates;
- how position and velocity errors relate (is the position error the integral of the velocity error,
  or bounded by GPS fusion?);
- origin offsets: GPS_GLOBAL_ORIGIN vs the true home, N/E/D, over vehicles and boots;
- true hover drift over 30 s (velocity-zero hover and position hold);
- velocity-loop step responses (63 %, 90 % times, steady state, with and without the drag
  feed-forward; vertical steps from the climb manoeuvre) and a two-pole fit;
- acceleration-mode response (achieved vs commanded acceleration, lag, steady-state ratio, and a
  fit of a_true = g * lag1(a_cmd; tau_a) - k v);
- run-to-run spread of the same manoeuvre (RMS between runs' true and estimated trajectories);
- relative position of co-located vehicles as a ground station computes it (LOCAL_POSITION_NED +
  each vehicle's GPS_GLOBAL_ORIGIN) vs GLOBAL_POSITION_INT vs assuming a shared origin, against
  truth.
"""

from __future__ import annotations

import argparse
import glob
import itertools
import json
import math
import os
import sys
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

AXES = ("N", "E", "D")
BODY = ("x", "y", "z")    # body axes (FRD) of estimator_sensor_bias
ACF_LAGS = (0.5, 1.0, 2.0, 5.0, 10.0)   # s, autocorrelation of the errors reported at these lags


class AnalyseError(Exception):
    pass


# geodesy: the recorder's (PX4's MapProjection), so that recordings and analysis agree
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # record.py beside this file, however it is loaded
from record import project  # noqa: E402


@dataclass
class Run:
    path: str
    meta: dict
    a: dict

    @property
    def tuning(self):
        return self.meta["tuning"]

    @property
    def man(self):
        return self.meta["manoeuvre"]

    @property
    def t(self):
        return self.a["t"].astype(float)

    def err_pos(self):
        """(n, 3) m: estimate (EKF local + origin offset, i.e. in the truth frame) - truth."""
        return self.a["est_pos"].astype(float) + self.a["origin_ned"] - self.a["truth_pos"].astype(float)

    def err_vel(self):
        return self.a["est_vel"].astype(float) - self.a["truth_vel"].astype(float)

    def boot(self, t_rel):
        return np.asarray(t_rel, float) + self.meta["t_first_boot_s"]

    @property
    def cobooted(self) -> bool:
        """Booted at the same moment as the other instances of its batch (shares their noise)."""
        return not self.meta.get("boot_stagger_s")

    def grid_clock(self):
        """The grid times ``t`` on the batch's common clock (see mav_clock)."""
        if self.cobooted:
            return self.boot(self.t)
        c = np.polyfit(self.a["mav_lpn_t"].astype(float), self.a["mav_lpn_host"].astype(float), 1)
        return self.meta["wall_unix_at_t0"] + np.polyval(c, self.t)

    def mav_clock(self, prefix):
        """Sample times of a MAVLink stream on the batch's common clock: wall time (receive time)
        for staggered boots, PX4 boot time for co-booted instances (then a common clock)."""
        if self.cobooted:
            return self.boot(self.a[f"{prefix}_t"])
        return self.meta["wall_unix_at_t0"] + self.a[f"{prefix}_host"].astype(float)


def load(data: str) -> list[Run]:
    files = sorted(glob.glob(os.path.join(data, "*", "*", "*.npz")))
    if not files:
        raise AnalyseError(f"{data}: no recordings (<tuning>/<manoeuvre>/*.npz) found")
    runs = []
    for f in files:
        with np.load(f) as z:
            a = {k: z[k] for k in z.files if k != "meta"}
            meta = json.loads(str(z["meta"]))
        runs.append(Run(f, meta, a))
    return runs


def dist(values) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if len(v) == 0:
        return {"n": 0}
    return {"n": int(len(v)), "min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}


def fmt(d, unit="", digits=2):
    if not d or d.get("n", 0) == 0:
        return "-"
    f = f"{{:.{digits}f}}"
    return f"{f.format(d['min'])} / {f.format(d['median'])} / {f.format(d['max'])}{unit}"


# ---------------------------------------------------------------------------------------------
# Gauss-Markov fits
def acf(x, max_lag):
    x = np.asarray(x, float) - np.mean(x)
    n = len(x)
    var = np.dot(x, x) / n
    if var <= 0:
        return np.ones(max_lag + 1)
    return np.array([np.dot(x[: n - k], x[k:]) / n / var for k in range(max_lag + 1)])


def acf_expected(lags, tau, T):
    """Expected sample autocorrelation (mean removed, 1/n normalisation) of a first-order GM
    process with correlation time tau observed for T s: the finite record biases it low by
    (1 - lag/T) and by the variance of the sample mean, b = 2 tau/T (1 - tau/T (1 - e^(-T/tau)))."""
    b = 2 * tau / T * (1 - tau / T * (1 - math.exp(-T / tau)))
    return ((1 - lags / T) * np.exp(-lags / tau) - b) / (1 - b)


def fit_tau(r, dt, T):
    """Least-squares tau of acf_expected to a sample autocorrelation r[0..L] (lags 1..L)."""
    L = len(r) - 1
    lags = np.arange(1, L + 1) * dt
    below = np.nonzero(r < math.exp(-1))[0]
    tau0 = below[0] * dt if len(below) else T / 5
    res = least_squares(lambda p: acf_expected(lags, p[0], T) - r[1:], [max(tau0, dt)], bounds=([dt / 10], [1e3]))
    return float(res.x[0])


def tau_acf(x, dt, window_frac=0.2):
    """Correlation time (s) of a first-order GM fit to the sample autocorrelation of x over lags
    0 < lag <= window_frac * T, with the finite-record bias modelled (acf_expected). On 60 s of
    simulated GM data at 10 Hz its median is within 10 % of the true tau for tau <= 5 s."""
    T = len(x) * dt
    return fit_tau(acf(x, int(window_frac * T / dt)), dt, T)


def tau_ar1(x, dt, dt_res=0.5):
    step = max(1, int(round(dt_res / dt)))
    y = np.asarray(x, float)[::step]
    y = y - y.mean()
    phi = np.dot(y[:-1], y[1:]) / np.dot(y[:-1], y[:-1])
    if not 0 < phi < 1:
        return float("nan")
    return float(-step * dt / math.log(phi))


def gm_stats(runs: list[Run], window=None) -> dict:
    """Per axis and quantity: mean, sigma, rms, tau (acf), tau (ar1) as distributions over runs."""
    out = {}
    for q in ("pos", "vel"):
        for k, ax in enumerate(AXES):
            rows = {"mean": [], "sigma": [], "rms": [], "tau_acf": [], "tau_ar1": [],
                    **{f"acf_{L:g}s": [] for L in ACF_LAGS}}
            pooled, Ts = [], []
            for r in runs:
                t = r.t
                e = (r.err_pos() if q == "pos" else r.err_vel())[:, k]
                m = np.ones_like(t, bool) if window is None else (t >= window[0]) & (t <= window[1])
                e = e[m]
                dt = float(np.median(np.diff(t)))
                rows["mean"].append(e.mean())
                rows["sigma"].append(e.std())
                rows["rms"].append(math.sqrt(np.mean(e ** 2)))
                rows["tau_acf"].append(tau_acf(e, dt))
                rows["tau_ar1"].append(tau_ar1(e, dt))
                r_ = acf(e, int(round(max(ACF_LAGS) / dt)))
                for L in ACF_LAGS:
                    rows[f"acf_{L:g}s"].append(float(r_[int(round(L / dt))]))
                pooled.append(acf(e, int(0.2 * len(e))))
                Ts.append((len(e), dt))
            out[f"{q}_{ax}"] = {s: dist(v) for s, v in rows.items()}
            n_min = min(len(p) for p in pooled)
            n_e, dt_e = min(Ts)
            out[f"{q}_{ax}"]["tau_pooled"] = fit_tau(np.mean([p[:n_min] for p in pooled], 0), dt_e, n_e * dt_e)
        # horizontal / vertical RMS per run (as the px4-sitl README quotes)
        hr, vr, hmax = [], [], []
        for r in runs:
            t = r.t
            m = np.ones_like(t, bool) if window is None else (t >= window[0]) & (t <= window[1])
            e = (r.err_pos() if q == "pos" else r.err_vel())[m]
            hr.append(math.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)))
            vr.append(math.sqrt(np.mean(e[:, 2] ** 2)))
            hmax.append(float(np.max(np.hypot(e[:, 0], e[:, 1]))))
        out[f"{q}_horizontal_rms"] = dist(hr)
        out[f"{q}_vertical_rms"] = dist(vr)
        out[f"{q}_horizontal_max"] = dist(hmax)
    # error of the LOCAL position against truth in the home frame (what a tool assuming every
    # vehicle's origin is the home would see): includes the origin offset
    hl = []
    for r in runs:
        e = r.a["est_pos"].astype(float) - r.a["truth_pos"].astype(float)
        m = np.ones(len(e), bool) if window is None else (r.t >= window[0]) & (r.t <= window[1])
        hl.append(math.sqrt(np.mean(e[m, 0] ** 2 + e[m, 1] ** 2)))
    out["local_pos_vs_home_horizontal_rms"] = dist(hl)
    return out


def pos_vel_relation(runs: list[Run]) -> dict:
    """Is the position error the integral of the velocity error, or bounded by GPS fusion?"""
    corr0, corr_deriv, int_growth, pos_sd, corr_maxlag, lead = [], [], [], [], [], []
    for r in runs:
        t = r.t
        dt = float(np.median(np.diff(t)))
        ep, ev = r.err_pos(), r.err_vel()
        for k in range(3):
            p, v = ep[:, k] - ep[:, k].mean(), ev[:, k] - ev[:, k].mean()
            corr0.append(float(np.corrcoef(p, v)[0, 1]))
            # d(e_pos)/dt over 1 s vs the velocity error averaged over the same second
            w = max(1, int(round(1.0 / dt)))
            dp = (p[w:] - p[:-w]) / (w * dt)
            vm = np.convolve(v, np.ones(w) / w, mode="valid")[: len(dp)]
            corr_deriv.append(float(np.corrcoef(dp, vm)[0, 1]))
            # what integrating the velocity error would do over 30 s, vs the position error's size
            n30 = int(round(30.0 / dt))
            iv = np.cumsum(ev[:, k]) * dt
            if len(iv) > n30:
                int_growth.append(float(np.std(iv[n30:] - iv[:-n30])))
            pos_sd.append(float(ep[:, k].std()))
            lags = range(-int(5 / dt), int(5 / dt) + 1)
            cc = [np.corrcoef(p[max(0, -L): len(p) - max(0, L)], v[max(0, L): len(v) - max(0, -L)])[0, 1] for L in lags]
            corr_maxlag.append(float(np.max(np.abs(cc))))
            # cc[L] pairs e_pos(t) with e_vel(t + L): a maximum at L < 0 means the velocity error leads
            lead.append(-list(lags)[int(np.argmax(np.abs(cc)))] * dt)
    return {"corr_pos_vel_zero_lag": dist(corr0), "corr_pos_vel_max_abs_within_5s": dist(corr_maxlag),
            "vel_err_leads_pos_err_by_s": dist(lead),
            "corr_dpos_dt_vs_vel_err_1s": dist(corr_deriv),
            "sd_of_30s_integral_of_vel_err_m": dist(int_growth), "sd_of_pos_err_m": dist(pos_sd)}


def _flag_fraction(r: Run, name: str) -> float | None:
    """Fraction of the record (t >= 0) during which an estimator_status_flags bit was set."""
    if "flags" not in r.a or name not in list(r.a["flags_names"]):
        return None
    k = list(r.a["flags_names"]).index(name)
    ft, fv = r.a["flags_t"].astype(float), r.a["flags"][:, k]
    t = r.t[r.t >= 0]
    idx = np.searchsorted(ft, t, side="right") - 1
    on = np.where(idx >= 0, fv[np.maximum(idx, 0)], 0)
    return float(np.mean(on))


def attitude_bias(runs: list[Run]) -> dict:
    tilt, yaw, ab, gb, rng = [], [], {a: [] for a in BODY}, [], []
    for r in runs:
        rng.append(_flag_fraction(r, "cs_rng_hgt"))
        de = (r.a["est_euler"].astype(float) - r.a["truth_euler"].astype(float))
        de = (de + np.pi) % (2 * np.pi) - np.pi
        tilt.append(math.degrees(math.sqrt(np.mean(de[:, 0] ** 2 + de[:, 1] ** 2))))
        yaw.append(math.degrees(math.sqrt(np.mean(de[:, 2] ** 2))))
        if "bias_accel" in r.a and len(r.a["bias_accel"]):
            for k, ax in enumerate(BODY):
                ab[ax].append(float(np.max(np.abs(r.a["bias_accel"][:, k]))))
            gb.append(float(np.degrees(np.max(np.abs(r.a["bias_gyro"])))))
    return {"range_height_fused_fraction": dist(rng), "tilt_err_rms_deg": dist(tilt), "yaw_err_rms_deg": dist(yaw),
            "accel_bias_max_abs_m_s2": {ax: dist(v) for ax, v in ab.items()}, "gyro_bias_max_abs_deg_s": dist(gb)}


# ---------------------------------------------------------------------------------------------
def origins(runs: list[Run]) -> dict:
    """GPS_GLOBAL_ORIGIN (MAVLink, degE7 / mm) vs the true home (SIH's reference), N/E/D m."""
    rows, ulog_vs_mav, local_bias, per_batch = [], [], [], {}
    for r in runs:
        h = r.a["home_lla"]
        mo = r.a["mav_origin"]
        if len(mo) == 0:
            continue
        lat, lon, alt = mo[-1, 0] * 1e-7, mo[-1, 1] * 1e-7, mo[-1, 2] * 1e-3
        n, e = project(lat, lon, h[0], h[1])
        d = -(alt - h[2])
        off = np.array([float(n), float(e), d])
        rows.append((r.tuning, off))
        rows.append((f"home {h[0]:.4f}, {h[1]:.4f}", off))
        ulog_vs_mav.append(float(np.max(np.abs(off - r.a["origin_ned"]))))
        per_batch.setdefault((r.meta["batch"], r.tuning, f"home {h[0]:.4f}, {h[1]:.4f}"), []).append(off)
        # the local position's offset from truth on the ground before take-off is not stored; in the
        # first second of the record (hovering) the local estimate - truth is ~ -(origin) + e
        m = r.t <= r.t[0] + 2.0
        local_bias.append((r.a["est_pos"][m].astype(float) - r.a["truth_pos"][m].astype(float)).mean(0) + off)
    out = {}
    for tun in sorted({t for t, _ in rows} | {"all"}):
        o = np.array([x for t, x in rows if (tun == "all" and not t.startswith("home")) or t == tun])
        if len(o) == 0:
            continue
        spread = [np.ptp(np.array(v), axis=0) for (b, t, hl), v in per_batch.items()
                  if (tun == "all" or t == tun or hl == tun) and len(v) > 1]
        out[tun] = {"n_boots": int(len(o)),
                    **{f"mean_{ax}": float(o[:, k].mean()) for k, ax in enumerate(AXES)},
                    **{f"sigma_{ax}": float(o[:, k].std(ddof=1)) for k, ax in enumerate(AXES)},
                    **{f"max_abs_{ax}": float(np.abs(o[:, k]).max()) for k, ax in enumerate(AXES)},
                    "horizontal_rms": float(np.sqrt(np.mean(o[:, 0] ** 2 + o[:, 1] ** 2))),
                    "within_batch_range_median": {ax: float(np.median([s[k] for s in spread])) if spread else None
                                                  for k, ax in enumerate(AXES)},
                    "within_batch_range_max": {ax: float(np.max([s[k] for s in spread])) if spread else None
                                               for k, ax in enumerate(AXES)}}
    lb = np.array(local_bias)
    out["mavlink_vs_ulog_origin_max_abs_m"] = float(np.max(ulog_vs_mav))
    out["first_2s_mean_of_local_minus_truth_plus_origin_rms"] = {ax: float(np.sqrt(np.mean(lb[:, k] ** 2))) for k, ax in enumerate(AXES)}
    return out


# ---------------------------------------------------------------------------------------------
def hover_drift(runs: list[Run]) -> dict:
    out = {}
    for man in ("hover", "hover_pos"):
        hz, vz, hmax = [], [], []
        for r in runs:
            if r.man != man:
                continue
            t, p = r.t, r.a["truth_pos"].astype(float)
            for t0 in (0.0, 30.0):
                if t[-1] < t0 + 30 - 0.2:
                    continue
                i0, i1 = np.searchsorted(t, t0), min(np.searchsorted(t, t0 + 30.0), len(t) - 1)
                d = p[i1] - p[i0]
                hz.append(float(np.hypot(d[0], d[1])))
                vz.append(float(abs(d[2])))
                seg = p[i0: i1 + 1] - p[i0]
                hmax.append(float(np.max(np.hypot(seg[:, 0], seg[:, 1]))))
        out[man] = {"horizontal_30s_m": dist(hz), "vertical_30s_m": dist(vz), "horizontal_max_excursion_30s_m": dist(hmax)}
    return out


# ---------------------------------------------------------------------------------------------
def _crossing(t, r, level):
    i = np.nonzero(r >= level)[0]
    if len(i) == 0:
        return float("nan")
    i = i[0]
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - r[i - 1]) * (t[i] - t[i - 1]) / (r[i] - r[i - 1]))


def step_responses(runs: list[Run]) -> dict:
    """Velocity steps: per (manoeuvre, command, axis) the response normalised from the velocity at
    the step, r = (v - v0) / (v_cmd - v0), of the true and of the estimated velocity; "stop" rows are
    the v = 0 segments after a step, r = (v0 - v) / v0 on the stepped axis."""
    out, curves, skipped = {}, {}, []
    for r in runs:
        if r.man not in ("vel_step", "vel_step_ff", "climb"):
            continue
        t = r.t
        segs = r.a["segments"].astype(float)
        prev = None
        for s in segs:
            t0, t1, v = s[0], s[1], s[6:9]
            if np.max(np.abs(v)) > 1e-6:
                k = int(np.argmax(np.abs(v)))
                label, target = f"{AXES[k]}{v[k]:+g}", v[k]
                prev = (k, v[k])
            elif prev is not None:
                k = prev[0]
                label, target = f"{AXES[k]}{prev[1]:+g}_stop", 0.0
                prev = None
            else:
                continue
            m = (t >= t0) & (t <= t1)
            tt = t[m] - t0
            if -r.a["truth_pos"][m, 2].max() < 0.5:    # on (or nearly on) the ground: not a flight response
                skipped.append(f"{os.path.basename(r.path)} {label}")
                continue
            for src in ("truth", "est"):
                vel = r.a[f"{src}_vel"].astype(float)[m, k]
                v0 = vel[0]
                if abs(target - v0) < 0.2:
                    continue
                resp = (vel - v0) / (target - v0)
                key = (r.tuning, r.man, label, src)
                curves.setdefault(key, []).append((tt, resp))
                row = out.setdefault(key, {"t63": [], "t90": [], "final_ratio": [], "overshoot": [], "t_at_end": []})
                row["t63"].append(_crossing(tt, resp, 0.63))
                row["t90"].append(_crossing(tt, resp, 0.90))
                # steady state: mean over the segment's last 2 s, as a fraction of the command
                # (of the initial speed for "stop" rows: what is left of it)
                tail = tt >= tt[-1] - 2.0
                row["final_ratio"].append(float(np.mean(vel[tail]) / (target if target else v0)))
                row["overshoot"].append(float(resp.max() - 1))
                row["t_at_end"].append(float(tt[-1]))
    res = {}
    for key, row in out.items():
        tun, man, label, src = key
        d = {s: dist(v) for s, v in row.items() if s != "t_at_end"}
        d["segment_s"] = float(np.median(row["t_at_end"]))
        if not label.endswith("_stop"):
            # without feed-forward: PI loop against drag, two real poles; with it: underdamped
            d["fit"] = (two_pole_fit if man == "vel_step" else second_order_fit)(curves[key])
        res.setdefault(tun, {}).setdefault(man, {})[f"{label}_{src}"] = d
    res["segments_skipped_near_ground"] = skipped
    return res


def second_order_fit(curves):
    """Fit r(t) = 1 - e^(-z w t) (cos(wd t) + z / sqrt(1 - z^2) sin(wd t)), wd = w sqrt(1 - z^2),
    after a dead time d (t -> t - d), to all runs: the feed-forward response overshoots."""
    T = np.concatenate([c[0] for c in curves])
    R = np.concatenate([c[1] for c in curves])

    def model(p, t):
        z, w, d = p
        tt = np.maximum(t - d, 0.0)
        wd = w * math.sqrt(1 - z * z)
        return 1 - np.exp(-z * w * tt) * (np.cos(wd * tt) + z / math.sqrt(1 - z * z) * np.sin(wd * tt))
    try:
        s = least_squares(lambda p: model(p, T) - R, [0.6, 4.0, 0.1], bounds=([0.05, 0.3, 0.0], [0.99, 30, 1.0]))
    except ValueError:
        return None
    z, w, d = s.x
    if not (0.06 < z < 0.98 and 0.31 < w < 29.0):
        return None        # at a bound: this shape does not describe the response
    return {"zeta": float(z), "omega_n_rad_s": float(w), "dead_time_s": float(d),
            "rms_residual": float(np.sqrt(np.mean(s.fun ** 2)))}


def two_pole_fit(curves):
    """Fit r(t) = 1 - c exp(-t/tau1) - (1 - c) exp(-t/tau2) (PI loop: steady state 1) to all runs."""
    T = np.concatenate([c[0] for c in curves])
    R = np.concatenate([c[1] for c in curves])
    def f(p):
        c, t1, t2 = p
        return 1 - c * np.exp(-T / t1) - (1 - c) * np.exp(-T / t2) - R
    try:
        s = least_squares(f, [0.6, 0.4, 6.0], bounds=([0, 0.02, 0.5], [1.5, 5, 200]))
    except ValueError:
        return None
    c, t1, t2 = s.x
    if not (0.01 < c < 1.49 and 0.021 < t1 < 4.9 and 0.51 < t2 < 199.0):
        return None        # at a bound: this shape does not describe the response
    return {"c_fast": float(c), "tau_fast_s": float(t1), "tau_slow_s": float(t2),
            "rms_residual": float(np.sqrt(np.mean(s.fun ** 2)))}


def acc_response(runs: list[Run]) -> dict:
    """Acceleration-only segments: true acceleration (d/dt of truth velocity) vs command."""
    rows = {}
    for r in runs:
        if r.man != "acc_step":
            continue
        t = r.t
        vel = r.a["truth_vel"].astype(float)
        acc = np.gradient(vel, t, axis=0)
        segs = r.a["segments"].astype(float)
        fit_data = []
        for s in segs:
            t0, t1, kind, a = s[0], s[1], int(s[2]), s[9:12]
            if kind != 3:
                continue
            k = int(np.argmax(np.abs(a)))
            if abs(a[k]) < 1e-6:
                continue
            m = (t >= t0) & (t <= t1)
            tt = t[m] - t0
            if -r.a["truth_pos"][m, 2].max() < 0.5:
                continue
            da = acc[m, k] - acc[m, k][0]
            target = a[k] - acc[m, k][0]
            resp = da / target
            key = (r.tuning, f"{AXES[k]}{a[k]:+g}")
            row = rows.setdefault(key, {"t63": [], "peak_ratio": [], "end_ratio": [], "v_change_per_a": [],
                                        "thrust_acc_ratio_end": []})
            row["t63"].append(_crossing(tt, resp, 0.63))
            row["peak_ratio"].append(float(np.max(acc[m, k] * np.sign(a[k])) / abs(a[k])))
            end = tt >= tt[-1] - 0.5
            row["end_ratio"].append(float(np.mean(acc[m, k][end]) / a[k]))
            row["v_change_per_a"].append(float((vel[m, k][-1] - vel[m, k][0]) / a[k]))
            # acceleration PX4 produces before drag: a_true + k v with k = 1/s (SIH drag / mass)
            row["thrust_acc_ratio_end"].append(float(np.mean(acc[m, k][end] + vel[m, k][end]) / a[k]))
        # model fit over the acc-only part: a_t' = (g a_c - a_t)/tau_a (delay d), v' = a_t - k v
        acc_segs = [s for s in segs if int(s[2]) == 3]
        if acc_segs:
            ta, tb = acc_segs[0][0], acc_segs[-1][1]
            m = (t >= ta - 0.5) & (t <= tb)
            fit_data.append((t[m], vel[m], acc_segs))
        for td, vd, sg in fit_data:
            for name, kf in (("model_fit", None), ("model_fit_k=1", 1.0)):
                p = fit_acc_model(td, vd, sg, kf)
                if p:
                    row = rows.setdefault((r.tuning, name), {"g": [], "tau_a_s": [], "delay_s": [], "k_drag_1_s": [],
                                                             "rms_v_residual": []})
                    for kk, vv in p.items():
                        row[kk].append(vv)
        # vertical: with acceleration-only setpoints PX4 has no altitude loop
        m = (t >= segs[0][0]) & (t <= [s for s in segs if int(s[2]) == 3][-1][1])
        z = r.a["truth_pos"].astype(float)[m, 2]
        rows.setdefault((r.tuning, "vertical"), {"abs_dz_over_acc_part_m": []})["abs_dz_over_acc_part_m"].append(float(abs(z[-1] - z[0])))
    res = {}
    for (tun, key), row in rows.items():
        res.setdefault(tun, {})[key] = {s: dist(v) for s, v in row.items()}
    return res


def fit_acc_model(t, vel, segs, k_fixed=None):
    """Least squares over (g, tau_a, delay, k) of the horizontal velocity under the acc commands
    (k held at ``k_fixed`` if given, e.g. SIH's drag / mass = 1 /s)."""
    dt = float(np.median(np.diff(t)))

    def a_cmd(tt):
        """Command averaged over each sample interval [tt - dt, tt]: continuous in a shift of tt."""
        out = np.zeros((len(tt), 2))
        for s in segs:
            overlap = np.clip(np.minimum(tt, s[1]) - np.maximum(tt - dt, s[0]), 0.0, dt) / dt
            out += overlap[:, None] * s[9:11]
        return out

    def sim(p):
        g, tau, dly, k = p if k_fixed is None else (*p, k_fixed)
        ac = a_cmd(t - dly)
        at = np.zeros(2)
        v = vel[0, :2].copy()
        out = np.empty((len(t), 2))
        for i in range(len(t)):
            out[i] = v
            at += (g * ac[i] - at) * min(1.0, dt / tau)
            v = v + (at - k * v) * dt
        return out

    p0, lo, hi = [1.0, 0.2, 0.05, 1.0], [0.3, 0.01, 0.0, 0.0], [2.0, 2.0, 0.5, 3.0]
    n = 4 if k_fixed is None else 3
    try:
        s = least_squares(lambda p: (sim(p) - vel[:, :2]).ravel(), p0[:n], bounds=(lo[:n], hi[:n]))
    except ValueError:
        return None
    g, tau, dly, k = s.x if k_fixed is None else (*s.x, k_fixed)
    return {"g": float(g), "tau_a_s": float(tau), "delay_s": float(dly), "k_drag_1_s": float(k),
            "rms_v_residual": float(np.sqrt(np.mean(s.fun ** 2)))}


# ---------------------------------------------------------------------------------------------
def spread(runs: list[Run]) -> dict:
    """RMS between pairs of runs of the same manoeuvre: true and estimated trajectories, each
    relative to its own position at t = 0 (the start of the first segment)."""
    res = {}
    groups = {}
    for r in runs:
        if r.man == "origin":
            continue
        groups.setdefault((r.tuning, r.man), []).append(r)
    for (tun, man), rs in groups.items():
        if len(rs) < 2:
            continue
        T = min(r.t[-1] for r in rs)
        tg = np.arange(0.0, T, 0.1)
        tr = [np.stack([np.interp(tg, r.t, r.a["truth_pos"][:, k].astype(float)) for k in range(3)], 1) for r in rs]
        es = [np.stack([np.interp(tg, r.t, r.a["est_pos"][:, k].astype(float)) for k in range(3)], 1) for r in rs]
        tr = [x - x[0] for x in tr]
        es = [x - x[0] for x in es]
        out = {}
        for name, X in (("truth", tr), ("estimate", es)):
            d3, dh = [], []
            for i, j in itertools.combinations(range(len(X)), 2):
                d = X[i] - X[j]
                d3.append(float(np.sqrt(np.mean(np.sum(d ** 2, 1)))))
                dh.append(float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))))
            out[f"{name}_rms_3d_m"] = dist(d3)
            out[f"{name}_rms_horizontal_m"] = dist(dh)
        out["runs"] = len(rs)
        out["duration_s"] = float(T)
        res.setdefault(tun, {})[man] = out
    return res


# ---------------------------------------------------------------------------------------------
def relative(runs: list[Run]) -> dict:
    """Relative position of two co-located vehicles of one batch, computed from MAVLink three ways,
    minus the true relative position, on a common 2 Hz grid over the overlap of their offboard
    windows (clock: receive time for staggered boots, PX4 boot time for co-booted instances)."""
    res = {}
    batches = {}
    for r in runs:
        if r.man not in ("hover", "hover_pos") or "mav_lpn" not in r.a:
            continue
        batches.setdefault((r.tuning + (" (co-booted)" if r.cobooted else ""), r.meta["batch"]), []).append(r)
    for (tun, batch), rs in batches.items():
        if len(rs) < 2:
            continue
        home = rs[0].a["home_lla"]
        errs = []
        for r in rs:
            tg = r.t
            truth = r.a["truth_pos"].astype(float)
            # truth at each message's own PX4 time; the errors then go onto the common clock
            tr_l = np.stack([np.interp(r.a["mav_lpn_t"], tg, truth[:, k]) for k in range(3)], 1)
            tr_g = np.stack([np.interp(r.a["mav_gpi_t"], tg, truth[:, k]) for k in range(3)], 1)
            tb_l, tb_g = r.mav_clock("mav_lpn"), r.mav_clock("mav_gpi")
            # only messages inside the truth grid (the MAVLink rows reach 1 s before and 0.5 s after)
            in_l = (r.a["mav_lpn_t"] >= max(0.0, tg[0])) & (r.a["mav_lpn_t"] <= tg[-1])
            in_g = (r.a["mav_gpi_t"] >= max(0.0, tg[0])) & (r.a["mav_gpi_t"] <= tg[-1])
            lpn = r.a["mav_lpn"][:, :3].astype(float)
            mo = r.a["mav_origin"][-1]
            on, oe = project(mo[0] * 1e-7, mo[1] * 1e-7, home[0], home[1])
            origin = np.array([float(on), float(oe), -(mo[2] * 1e-3 - home[2])])
            g = r.a["mav_gpi"].astype(float)
            gn, ge = project(g[:, 0] * 1e-7, g[:, 1] * 1e-7, home[0], home[1])
            gpi = np.stack([gn, ge, -(g[:, 2] * 1e-3 - home[2])], 1)
            errs.append({"t_l": tb_l[in_l], "gs": (lpn + origin - tr_l)[in_l], "naive": (lpn - tr_l)[in_l],
                         "t_g": tb_g[in_g], "gpi": (gpi - tr_g)[in_g],
                         "win": (tb_l[in_l][0], tb_l[in_l][-1])})
        for (a, b) in itertools.combinations(range(len(errs)), 2):
            ea, eb = errs[a], errs[b]
            lo, hi = max(ea["win"][0], eb["win"][0]), min(ea["win"][1], eb["win"][1])
            if hi - lo < 10.0:
                continue
            tc = np.arange(lo, hi, 0.5)
            for meth, tk in (("gs", "t_l"), ("naive", "t_l"), ("gpi", "t_g")):
                ia = np.stack([np.interp(tc, ea[tk], ea[meth][:, k]) for k in range(3)], 1)
                ib = np.stack([np.interp(tc, eb[tk], eb[meth][:, k]) for k in range(3)], 1)
                d = ia - ib
                row = res.setdefault(tun, {}).setdefault(meth, {"rms_N": [], "rms_E": [], "rms_D": [], "rms_horizontal": [],
                                                                   "mean_abs_horizontal": []})
                for k, ax in enumerate(AXES):
                    row[f"rms_{ax}"].append(float(np.sqrt(np.mean(d[:, k] ** 2))))
                row["rms_horizontal"].append(float(np.sqrt(np.mean(d[:, 0] ** 2 + d[:, 1] ** 2))))
                row["mean_abs_horizontal"].append(float(np.hypot(*d[:, :2].mean(0))))
                if meth == "gs":
                    cc = [float(np.corrcoef(ia[:, k], ib[:, k])[0, 1]) for k in range(3)]
                    res[tun].setdefault("between_vehicle_error_corr", {"N": [], "E": [], "D": []})
                    for k, ax in enumerate(AXES):
                        res[tun]["between_vehicle_error_corr"][ax].append(cc[k])
                    # single-vehicle error RMS (same samples), for the independence check sqrt(2)
                    res[tun].setdefault("single_vehicle_gs_rms_horizontal", []).append(
                        float(np.sqrt(np.mean(ia[:, 0] ** 2 + ia[:, 1] ** 2))))
    out = {}
    for tun, d in res.items():
        out[tun] = {}
        for meth, row in d.items():
            if isinstance(row, dict):
                out[tun][meth] = {s: dist(v) for s, v in row.items()}
            else:
                out[tun][meth] = dist(row)
        out[tun]["pairs"] = out[tun]["gs"]["rms_N"]["n"] if "gs" in out[tun] else 0
    return out


# ---------------------------------------------------------------------------------------------
def _corr_on(ta, ea, tb, eb, step=0.1):
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    if hi - lo < 10.0:
        return None
    tc = np.arange(lo, hi, step)
    return [float(np.corrcoef(np.interp(tc, ta, ea[:, k]), np.interp(tc, tb, eb[:, k]))[0, 1]) for k in range(3)]


def independence(runs: list[Run]) -> dict:
    """Are different flights independent noise realisations? Correlation of two hovers' estimate
    errors (position and velocity, per axis, pooled), (a) aligned on their manoeuvre start, binned by
    the difference of their start times in PX4 boot time (SIH's noise is a fixed function of boot
    time), (b) at the same moment for vehicles of one batch (co-booted or staggered boots)."""
    out = {}
    hov = [r for r in runs if r.man == "hover"]
    for tun in sorted({r.tuning for r in hov}):
        rs = [r for r in hov if r.tuning == tun]
        bins = {"dT<1s": [], "1s<=dT<2s": [], "dT>=2s": [], "null: different axes, dT>=2s": []}
        same_co, same_st = [], []
        for a, b in itertools.combinations(rs, 2):
            n = min(len(a.t), len(b.t))
            dT = abs(a.meta["t_first_boot_s"] - b.meta["t_first_boot_s"])
            key = "dT<1s" if dT < 1 else ("1s<=dT<2s" if dT < 2 else "dT>=2s")
            if a.cobooted == b.cobooted:
                for ea, eb in ((a.err_pos(), b.err_pos()), (a.err_vel(), b.err_vel())):
                    bins[key] += [float(np.corrcoef(ea[:n, k], eb[:n, k])[0, 1]) for k in range(3)]
                    if dT >= 2:   # what |corr| two independent records of this length show
                        bins["null: different axes, dT>=2s"] += [float(np.corrcoef(ea[:n, k], eb[:n, (k + 1) % 3])[0, 1])
                                                                 for k in range(3)]
            if a.meta["batch"] == b.meta["batch"]:
                ta, tb = a.grid_clock(), b.grid_clock()
                for ea, eb in ((a.err_pos(), b.err_pos()), (a.err_vel(), b.err_vel())):
                    c = _corr_on(ta, ea, tb, eb)
                    if c:
                        (same_co if a.cobooted else same_st).extend(c)
        out[tun] = {"aligned_on_start": {k: {"abs_corr": dist(np.abs(v)), "pairs_axes": len(v)} for k, v in bins.items()},
                    "same_moment_cobooted": {"abs_corr": dist(np.abs(same_co)), "corr": dist(same_co)},
                    "same_moment_staggered_boots": {"abs_corr": dist(np.abs(same_st)), "corr": dist(same_st)}}
    return out


# ---------------------------------------------------------------------------------------------
def analyse(runs_all: list[Run]) -> dict:
    """All figures. Co-booted recordings (instances booted at the same moment share SIH's noise at
    equal time) only enter the independence and relative-position sections and the origins."""
    runs = [r for r in runs_all if not r.cobooted]
    tunings = sorted({r.tuning for r in runs})
    out = {"recordings": {}, "error_hover": {}, "error_by_manoeuvre": {}, "pos_vel_relation": {},
           "attitude_and_bias": {}}
    for tun in tunings:
        rs = [r for r in runs if r.tuning == tun]
        out["recordings"][tun] = {m: sum(1 for r in rs if r.man == m) for m in sorted({r.man for r in rs})}
        # flights whose true height went below 0.5 m during the record (none hit the ground if 0)
        out.setdefault("low_flights", {})[tun] = sorted(os.path.basename(r.path) for r in rs
                                                        if r.man != "origin" and r.meta["min_truth_height_m"] < 0.5)
        hov = [r for r in rs if r.man == "hover"]
        if hov:
            out["error_hover"][tun] = gm_stats(hov, window=(0.0, 60.0))
            out["pos_vel_relation"][tun] = pos_vel_relation(hov)
        out["error_by_manoeuvre"][tun] = {}
        for man in sorted({r.man for r in rs} - {"origin"}):
            g = gm_stats([r for r in rs if r.man == man], window=(0.0, 1e9))
            out["error_by_manoeuvre"][tun][man] = {k: g[k] for k in ("pos_horizontal_rms", "pos_vertical_rms",
                                                                    "vel_horizontal_rms", "vel_vertical_rms")}
        out["attitude_and_bias"][tun] = {m: attitude_bias([r for r in rs if r.man == m])
                                         for m in ("hover", "vel_step") if any(r.man == m for r in rs)}
    out["origins"] = origins(runs_all)
    out["hover_drift"] = {tun: hover_drift([r for r in runs if r.tuning == tun]) for tun in tunings}
    out["step_response"] = step_responses(runs)
    out["acc_response"] = acc_response(runs)
    out["run_to_run_spread"] = spread(runs)
    out["relative_position"] = relative(runs_all)
    out["independence"] = independence(runs_all)
    out["cobooted_recordings"] = sum(1 for r in runs_all if r.cobooted)
    return out


def report(s: dict):
    P = print
    P("recordings:", json.dumps(s["recordings"]))
    P("flights that came within 0.5 m of the ground:", json.dumps(s["low_flights"]))
    for tun, g in s["error_hover"].items():
        P(f"\n== estimate error, 60 s zero-velocity hover, {tun} (min / median / max over {g['pos_N']['sigma']['n']} runs)")
        P(f"{'':8s}{'mean':>26s}{'sigma':>26s}{'tau acf (s)':>26s}{'pooled':>8s}{'tau AR(1) (s)':>26s}")
        for q in ("pos", "vel"):
            for ax in AXES:
                d = g[f"{q}_{ax}"]
                P(f"{q + ' ' + ax:8s}{fmt(d['mean'], '', 3):>26s}{fmt(d['sigma'], '', 3):>26s}"
                  f"{fmt(d['tau_acf'], '', 1):>26s}{d['tau_pooled']:8.1f}{fmt(d['tau_ar1'], '', 1):>26s}")
        P("autocorrelation of the error at lags " + ", ".join(f"{L:g}" for L in ACF_LAGS) + " s (medians):")
        for q in ("pos", "vel"):
            P("  " + "   ".join(f"{q} {ax}: " + " ".join(f"{g[f'{q}_{ax}'][f'acf_{L:g}s'].get('median', float('nan')):.2f}" for L in ACF_LAGS)
                              for ax in AXES))
        P(f"position RMS horizontal {fmt(g['pos_horizontal_rms'], ' m', 3)}, vertical {fmt(g['pos_vertical_rms'], ' m', 3)}, "
          f"horizontal max {fmt(g['pos_horizontal_max'], ' m', 3)}")
        P(f"velocity RMS horizontal {fmt(g['vel_horizontal_rms'], ' m/s', 3)}, vertical {fmt(g['vel_vertical_rms'], ' m/s', 3)}")
        P(f"local position (own origin) vs home-frame truth, horizontal RMS {fmt(g['local_pos_vs_home_horizontal_rms'], ' m', 3)}")
        rel = s["pos_vel_relation"][tun]
        P(f"pos/vel errors: corr zero lag {fmt(rel['corr_pos_vel_zero_lag'])}, max |corr| within ±5 s "
          f"{fmt(rel['corr_pos_vel_max_abs_within_5s'])}, corr(d e_pos/dt, e_vel) {fmt(rel['corr_dpos_dt_vs_vel_err_1s'])}; "
          f"sd of 30 s integral of e_vel {fmt(rel['sd_of_30s_integral_of_vel_err_m'], ' m')} vs sd of e_pos {fmt(rel['sd_of_pos_err_m'], ' m', 3)}")
    for tun, d in s["error_by_manoeuvre"].items():
        P(f"\n== estimate error RMS by manoeuvre, {tun}: pos horiz / vert (m), vel horiz / vert (m/s), medians")
        for man, g in d.items():
            P(f"  {man:12s} {g['pos_horizontal_rms'].get('median', float('nan')):.3f} / {g['pos_vertical_rms'].get('median', float('nan')):.3f}"
              f"   {g['vel_horizontal_rms'].get('median', float('nan')):.3f} / {g['vel_vertical_rms'].get('median', float('nan')):.3f}")
    for tun, d in s["attitude_and_bias"].items():
        for man, g in d.items():
            P(f"{tun} {man}: tilt error RMS {fmt(g['tilt_err_rms_deg'], '°')}, yaw error RMS {fmt(g['yaw_err_rms_deg'], '°')}, "
              f"max |accel bias| body x/y/z {fmt(g['accel_bias_max_abs_m_s2']['x'])}, {fmt(g['accel_bias_max_abs_m_s2']['y'])}, "
              f"{fmt(g['accel_bias_max_abs_m_s2']['z'])} m/s²")
    P("\n== origin offsets (GPS_GLOBAL_ORIGIN - true home), m")
    for tun, o in s["origins"].items():
        if not isinstance(o, dict) or "n_boots" not in o:
            continue
        P(f"  {tun:12s} n={o['n_boots']:3d}  mean N/E/D {o['mean_N']:+.3f} {o['mean_E']:+.3f} {o['mean_D']:+.3f}   "
          f"sigma {o['sigma_N']:.3f} {o['sigma_E']:.3f} {o['sigma_D']:.3f}   max|.| {o['max_abs_N']:.2f} {o['max_abs_E']:.2f} {o['max_abs_D']:.2f}   "
          f"within-batch range median N/E/D {o['within_batch_range_median']['N']:.2f} {o['within_batch_range_median']['E']:.2f} "
          f"{o['within_batch_range_median']['D']:.2f}")
    P(f"  MAVLink vs ULog origin max difference {s['origins']['mavlink_vs_ulog_origin_max_abs_m']:.4f} m")
    P("\n== true hover drift over 30 s (m)")
    for tun, d in s["hover_drift"].items():
        for man, g in d.items():
            P(f"  {tun:12s} {man:10s} horizontal {fmt(g['horizontal_30s_m'])}, vertical {fmt(g['vertical_30s_m'])}, "
              f"max horizontal excursion {fmt(g['horizontal_max_excursion_30s_m'])}")
    P("\n== velocity step response, normalised from the velocity at the step (min / median / max over runs)")
    P("   final = mean v over the segment's last 2 s / v_cmd (stop rows: / the speed at the stop command)")
    for tun, d in s["step_response"].items():
        if tun == "segments_skipped_near_ground":
            P(f"  segments skipped (vehicle within 0.5 m of the ground): {d}")
            continue
        for man, g in d.items():
            for key, row in sorted(g.items()):
                label, src = key.rsplit("_", 1)
                fit = row.get("fit") or {}
                if "c_fast" in fit:
                    ftxt = f"  fit c={fit['c_fast']:.2f} tau1={fit['tau_fast_s']:.2f} s tau2={fit['tau_slow_s']:.1f} s"
                elif "zeta" in fit:
                    ftxt = f"  fit zeta={fit['zeta']:.2f} wn={fit['omega_n_rad_s']:.2f} rad/s dead {fit['dead_time_s']:.2f} s"
                else:
                    ftxt = ""
                P(f"  {tun:12s} {man:12s} {label:9s} {src:5s} t63 {fmt(row['t63'], ' s')}  t90 {fmt(row['t90'], ' s')}  "
                  f"final({row['segment_s']:.0f} s) {fmt(row['final_ratio'])}  overshoot {fmt(row['overshoot'])}{ftxt}")
    P("\n== acceleration-only setpoints (truth)")
    for tun, d in s["acc_response"].items():
        for key, row in d.items():
            P(f"  {tun:12s} {key:10s} " + ", ".join(f"{k} {fmt(v)}" for k, v in row.items()))
    P("\n== run-to-run spread (RMS between pairs of runs, relative to each run's start), m")
    for tun, d in s["run_to_run_spread"].items():
        for man, g in d.items():
            P(f"  {tun:12s} {man:12s} ({g['runs']} runs, {g['duration_s']:.0f} s) truth 3-D {fmt(g['truth_rms_3d_m'])}, "
              f"estimate 3-D {fmt(g['estimate_rms_3d_m'])}")
    P("\n== relative position of two co-located vehicles (MAVLink) minus true relative position, m")
    for tun, d in s["relative_position"].items():
        for meth, label in (("gs", "LOCAL_POSITION_NED + own GPS_GLOBAL_ORIGIN"), ("gpi", "GLOBAL_POSITION_INT"),
                            ("naive", "LOCAL_POSITION_NED, origins assumed equal")):
            if meth not in d:
                continue
            g = d[meth]
            P(f"  {tun:12s} {label:44s} RMS N {fmt(g['rms_N'])}  E {fmt(g['rms_E'])}  D {fmt(g['rms_D'])}  "
              f"horizontal {fmt(g['rms_horizontal'])}  |mean| horizontal {fmt(g['mean_abs_horizontal'])}")
        if "between_vehicle_error_corr" in d:
            c = d["between_vehicle_error_corr"]
            P(f"  {tun:12s} correlation of two vehicles' errors N {fmt(c['N'])}, E {fmt(c['E'])}, D {fmt(c['D'])}; "
              f"single-vehicle horizontal RMS {fmt(d['single_vehicle_gs_rms_horizontal'])} ({d['pairs']} pairs)")


def _m(d, digits=2, unit=""):
    """median [min - max] of a dist()."""
    if not d or d.get("n", 0) == 0:
        return "-"
    f = f"{{:.{digits}f}}"
    return f"{f.format(d['median'])} [{f.format(d['min'])}, {f.format(d['max'])}]{unit}"


def markdown(s: dict) -> str:
    """The figures as Markdown tables (median [min, max] over runs), for docs/px4_reference.md."""
    L = []
    A = L.append
    for tun, g in s["error_hover"].items():
        n = g["pos_N"]["sigma"]["n"]
        A(f"\n**Estimate error e = estimate - truth, 60 s zero-velocity hover, `{tun}`** ({n} runs; median [min, max])\n")
        A("| | mean | sigma | tau (acf fit, s) | tau pooled (s) | tau AR(1) 0.5 s (s) | acf 0.5 / 1 / 2 / 5 / 10 s |")
        A("|---|---|---|---|---|---|---|")
        for q, u in (("pos", "m"), ("vel", "m/s")):
            for ax in AXES:
                d = g[f"{q}_{ax}"]
                ac = " / ".join(f"{d[f'acf_{x:g}s']['median']:.2f}" for x in ACF_LAGS)
                A(f"| {q} {ax} ({u}) | {_m(d['mean'], 3)} | {_m(d['sigma'], 3)} | {_m(d['tau_acf'], 1)} | "
                  f"{d['tau_pooled']:.1f} | {_m(d['tau_ar1'], 1)} | {ac} |")
    A("\n**RMS estimate error per run** (median [min, max])\n")
    A("| tuning | manoeuvre | pos horizontal (m) | pos vertical (m) | vel horizontal (m/s) | vel vertical (m/s) |")
    A("|---|---|---|---|---|---|")
    for tun, d in s["error_by_manoeuvre"].items():
        for man, g in d.items():
            A(f"| {tun} | {man} | {_m(g['pos_horizontal_rms'], 3)} | {_m(g['pos_vertical_rms'], 3)} | "
              f"{_m(g['vel_horizontal_rms'], 3)} | {_m(g['vel_vertical_rms'], 3)} |")
    A("\n**Hover (60 s): more error figures**\n")
    A("| tuning | horizontal max (m) | local position vs home-frame truth, horizontal RMS (m) | corr(e_pos, e_vel) zero lag | max abs corr within 5 s | e_vel leads e_pos by (s) | corr(d e_pos/dt, e_vel) | sd of the 30 s integral of e_vel (m) | sd of e_pos (m) |")
    A("|---|---|---|---|---|---|---|---|---|")
    for tun, g in s["error_hover"].items():
        r = s["pos_vel_relation"][tun]
        A(f"| {tun} | {_m(g['pos_horizontal_max'])} | {_m(g['local_pos_vs_home_horizontal_rms'])} | "
          f"{_m(r['corr_pos_vel_zero_lag'])} | {_m(r['corr_pos_vel_max_abs_within_5s'])} | {_m(r['vel_err_leads_pos_err_by_s'], 1)} | "
          f"{_m(r['corr_dpos_dt_vs_vel_err_1s'])} | {_m(r['sd_of_30s_integral_of_vel_err_m'])} | {_m(r['sd_of_pos_err_m'], 3)} |")
    A("\n**Attitude and bias estimates** (per run: RMS error, max |bias|)\n")
    A("| tuning | manoeuvre | tilt error RMS (deg) | yaw error RMS (deg) | max abs accel bias, body x / y / z (m/s²) | gyro bias (deg/s) | time with range-finder height fusion |")
    A("|---|---|---|---|---|---|---|")
    for tun, d in s["attitude_and_bias"].items():
        for man, g in d.items():
            ab = " / ".join(_m(g["accel_bias_max_abs_m_s2"][ax]) for ax in BODY)
            A(f"| {tun} | {man} | {_m(g['tilt_err_rms_deg'])} | {_m(g['yaw_err_rms_deg'])} | {ab} | {_m(g['gyro_bias_max_abs_deg_s'])} | "
              f"{_m(g['range_height_fused_fraction'])} |")
    A("\n**Origin offsets: GPS_GLOBAL_ORIGIN - true home (m)**\n")
    A("| boots | n | mean N / E / D | sigma N / E / D | max abs N / E / D | range within a batch of 6, median N / E / D |")
    A("|---|---|---|---|---|---|")
    for tun, o in s["origins"].items():
        if not isinstance(o, dict) or "n_boots" not in o:
            continue
        w = o["within_batch_range_median"]
        A(f"| {tun} | {o['n_boots']} | {o['mean_N']:+.3f} / {o['mean_E']:+.3f} / {o['mean_D']:+.3f} | "
          f"{o['sigma_N']:.3f} / {o['sigma_E']:.3f} / {o['sigma_D']:.3f} | {o['max_abs_N']:.2f} / {o['max_abs_E']:.2f} / "
          f"{o['max_abs_D']:.2f} | {w['N']:.2f} / {w['E']:.2f} / {w['D']:.2f} |")
    A("\n**True hover drift over 30 s (m)** (two 30 s windows per 60 s hover; one per position hold)\n")
    A("| tuning | mode | horizontal displacement | vertical displacement | max horizontal excursion |")
    A("|---|---|---|---|---|")
    for tun, d in s["hover_drift"].items():
        for man, g in d.items():
            A(f"| {tun} | {man} | {_m(g['horizontal_30s_m'])} | {_m(g['vertical_30s_m'])} | {_m(g['horizontal_max_excursion_30s_m'])} |")
    A("\n**Velocity steps** (response normalised from the velocity at the step; final = mean over the "
      "segment's last 2 s / v_cmd, for `stop` rows / the speed at the stop command; fits on all runs)\n")
    A("| tuning | manoeuvre | step | velocity | t63 (s) | t90 (s) | final | overshoot | fit |")
    A("|---|---|---|---|---|---|---|---|---|")
    for tun, d in s["step_response"].items():
        if tun == "segments_skipped_near_ground":
            continue
        for man, g in d.items():
            for key in sorted(g, key=lambda k: (k.rsplit("_", 1)[0].replace("_stop", "~"), k.endswith("_est"))):
                row = g[key]
                label, src = key.rsplit("_", 1)
                fit = row.get("fit") or {}
                if "c_fast" in fit:
                    ft = f"1 - {fit['c_fast']:.2f} e^(-t/{fit['tau_fast_s']:.2f}) - {1 - fit['c_fast']:.2f} e^(-t/{fit['tau_slow_s']:.1f})"
                elif "zeta" in fit:
                    ft = f"2nd order zeta {fit['zeta']:.2f}, wn {fit['omega_n_rad_s']:.2f} rad/s, dead {fit['dead_time_s']:.2f} s"
                else:
                    ft = ""
                A(f"| {tun} | {man} | {label} | {src} | {_m(row['t63'])} | {_m(row['t90'])} | {_m(row['final_ratio'])} | "
                  f"{_m(row['overshoot'])} | {ft} |")
    if s["step_response"].get("segments_skipped_near_ground"):
        A("\nLeft out (the vehicle was within 0.5 m of the ground): " + ", ".join(s["step_response"]["segments_skipped_near_ground"]))
    A("\n**Acceleration-only setpoints** (true acceleration = d/dt of the true velocity; model "
      "a_true = g lag1(a_cmd(t - delay); tau_a) - k v fitted to each run's horizontal velocity)\n")
    A("| tuning | segment | t63 (s) | peak a / a_cmd | end a / a_cmd | (a + v·1/s) / a_cmd at end | Δv / a_cmd over 3 s (s) |")
    A("|---|---|---|---|---|---|---|")
    for tun, d in s["acc_response"].items():
        for key, row in d.items():
            if "t63" in row:
                A(f"| {tun} | {key} | {_m(row['t63'])} | {_m(row['peak_ratio'])} | {_m(row['end_ratio'])} | "
                  f"{_m(row['thrust_acc_ratio_end'])} | {_m(row['v_change_per_a'])} |")
    A("")
    A("| tuning | model | g | tau_a (s) | delay (s) | k (1/s) | RMS velocity residual (m/s) | vertical drift over the 14 s of acceleration setpoints (m) |")
    A("|---|---|---|---|---|---|---|---|")
    for tun, d in s["acc_response"].items():
        for key in ("model_fit", "model_fit_k=1"):
            if key in d:
                r = d[key]
                A(f"| {tun} | {'k free' if key == 'model_fit' else 'k = 1 (SIH)'} | {_m(r['g'])} | {_m(r['tau_a_s'])} | "
                  f"{_m(r['delay_s'])} | {_m(r['k_drag_1_s'])} | {_m(r['rms_v_residual'])} | "
                  f"{_m(d['vertical']['abs_dz_over_acc_part_m']) if 'vertical' in d else '-'} |")
    A("\n**Run-to-run spread**: RMS distance between two runs' trajectories (each relative to its own "
      "position at t = 0), over all pairs\n")
    A("| tuning | manoeuvre | runs | s | truth 3-D (m) | truth horizontal (m) | estimate 3-D (m) |")
    A("|---|---|---|---|---|---|---|")
    for tun, d in s["run_to_run_spread"].items():
        for man, g in sorted(d.items()):
            A(f"| {tun} | {man} | {g['runs']} | {g['duration_s']:.0f} | {_m(g['truth_rms_3d_m'])} | "
              f"{_m(g['truth_rms_horizontal_m'])} | {_m(g['estimate_rms_3d_m'])} |")
    A("\n**Relative position of two co-located vehicles** (same batch, flying at the same time), "
      "MAVLink-derived minus true, per pair: RMS (m)\n")
    A("| boots, tuning | method | N | E | D | horizontal | abs mean horizontal |")
    A("|---|---|---|---|---|---|---|")
    names = {"gs": "LOCAL_POSITION_NED + own GPS_GLOBAL_ORIGIN", "gpi": "GLOBAL_POSITION_INT",
             "naive": "LOCAL_POSITION_NED, origins taken as equal"}
    for tun, d in s["relative_position"].items():
        for meth in ("gs", "gpi", "naive"):
            if meth in d:
                g = d[meth]
                A(f"| {tun} ({d['pairs']} pairs) | {names[meth]} | {_m(g['rms_N'])} | {_m(g['rms_E'])} | {_m(g['rms_D'])} | "
                  f"{_m(g['rms_horizontal'])} | {_m(g['mean_abs_horizontal'])} |")
        if "between_vehicle_error_corr" in d:
            c = d["between_vehicle_error_corr"]
            A(f"| {tun} | correlation of the two vehicles' errors N / E / D; single-vehicle horizontal RMS | "
              f"{_m(c['N'])} | {_m(c['E'])} | {_m(c['D'])} | {_m(d['single_vehicle_gs_rms_horizontal'])} | |")
    A("\n**Independence of flights**: |correlation| of two hovers' errors (pos and vel, per axis)\n")
    A("| tuning | aligned on manoeuvre start, start times < 1 s apart | 1-2 s apart | >= 2 s apart | null: different axes | same moment, co-booted | same moment, staggered boots |")
    A("|---|---|---|---|---|---|---|")
    for tun, d in s["independence"].items():
        a = d["aligned_on_start"]
        A(f"| {tun} | {_m(a['dT<1s']['abs_corr'])} | {_m(a['1s<=dT<2s']['abs_corr'])} | {_m(a['dT>=2s']['abs_corr'])} | "
          f"{_m(a['null: different axes, dT>=2s']['abs_corr'])} | {_m(d['same_moment_cobooted']['abs_corr'])} | "
          f"{_m(d['same_moment_staggered_boots']['abs_corr'])} |")
    return "\n".join(L) + "\n"



def report_independence(s: dict):
    P = print
    P("\n== independence of flights (|correlation| of two hovers' estimate errors, pos and vel, per axis)")
    for tun, d in s["independence"].items():
        a = d["aligned_on_start"]
        P(f"  {tun:12s} aligned on manoeuvre start: " + ", ".join(f"{k} {fmt(v['abs_corr'])} (n={v['pairs_axes']})" for k, v in a.items()))
        P(f"  {tun:12s} same moment, co-booted batch {fmt(d['same_moment_cobooted']['corr'])}; "
          f"staggered boots {fmt(d['same_moment_staggered_boots']['corr'])}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="tests/data/px4_sih")
    ap.add_argument("--json", default=None, help="write the figures here (e.g. tests/data/px4_sih/stats.json)")
    ap.add_argument("--markdown", default=None, help="write the figures as Markdown tables here")
    args = ap.parse_args(argv)
    try:
        runs = load(args.data)
        s = analyse(runs)
    except AnalyseError as e:
        print(f"analyse.py: {e}", file=sys.stderr)
        return 1
    report(s)
    report_independence(s)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(s, f, indent=1, sort_keys=True)
            f.write("\n")
        print(f"\nwrote {args.json}")
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(markdown(s))
        print(f"wrote {args.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
