"""The PX4 SIH reference recordings (tests/data/px4_sih) and the tools that make and measure them.

- the Gauss-Markov estimators of benchmarks/px4/analyse.py recover a known correlation time;
- the step-response and crossing helpers measure a known first-order response;
- the map projection (PX4's azimuthal equidistant) round-trips and has the right scale;
- every committed recording loads with the documented keys, shapes, units and frames, and
  stats.json describes exactly the committed recordings.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data" / "px4_sih"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"px4_{name}", REPO / "benchmarks" / "px4" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod       # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


analyse = _load("analyse")


def gm(tau, sigma, dt, n, rng):
    """Exact discretisation of a first-order Gauss-Markov process."""
    phi = math.exp(-dt / tau)
    x = np.empty(n)
    x[0] = rng.normal(0, sigma)
    w = rng.normal(0, sigma * math.sqrt(1 - phi ** 2), n)
    for k in range(1, n):
        x[k] = phi * x[k - 1] + w[k]
    return x


@pytest.mark.parametrize("tau", [1.0, 3.0])
def test_tau_estimators_recover_a_gauss_markov_process(tau):
    rng = np.random.default_rng(7)
    # 60 s at 10 Hz, as the hover recordings
    est_acf = [analyse.tau_acf(gm(tau, 0.1, 0.1, 600, rng), 0.1) for _ in range(60)]
    est_ar1 = [analyse.tau_ar1(gm(tau, 0.1, 0.1, 600, rng), 0.1) for _ in range(60)]
    # the autocorrelation fit models the finite-record bias; AR(1) on 0.5 s data is biased low.
    # Single 60 s records scatter widely (tau = 3 s: 1.8-6 s), the median of 60 within ~10 %
    assert 0.8 * tau < np.nanmedian(est_acf) < 1.2 * tau
    assert 0.75 * tau < np.nanmedian(est_ar1) < 1.1 * tau
    # pooled: one fit to the mean autocorrelation of the runs, as analyse.gm_stats does
    pooled = np.mean([analyse.acf(gm(tau, 0.1, 0.1, 600, rng), 120) for _ in range(60)], 0)
    assert 0.9 * tau < analyse.fit_tau(pooled, 0.1, 60.0) < 1.1 * tau


def test_tau_acf_tells_fast_from_slow():
    rng = np.random.default_rng(3)
    fast = np.median([analyse.tau_acf(gm(0.5, 1, 0.1, 600, rng), 0.1) for _ in range(20)])
    slow = np.median([analyse.tau_acf(gm(4.0, 1, 0.1, 600, rng), 0.1) for _ in range(20)])
    assert slow > 4 * fast


def test_crossing_and_two_pole_fit_on_a_known_response():
    t = np.arange(0, 12, 0.1)
    r = 1 - 0.6 * np.exp(-t / 0.4) - 0.4 * np.exp(-t / 6.0)
    # 63 %: solve numerically for the reference
    fine = np.arange(0, 12, 1e-4)
    rf = 1 - 0.6 * np.exp(-fine / 0.4) - 0.4 * np.exp(-fine / 6.0)
    assert analyse._crossing(t, r, 0.63) == pytest.approx(fine[np.argmax(rf >= 0.63)], abs=0.01)
    fit = analyse.two_pole_fit([(t, r)])
    assert fit["c_fast"] == pytest.approx(0.6, abs=0.02)
    assert fit["tau_fast_s"] == pytest.approx(0.4, rel=0.05)
    assert fit["tau_slow_s"] == pytest.approx(6.0, rel=0.05)


def test_projection_scale_and_roundtrip():
    record = _load("record")
    lat0, lon0 = 47.397742, 8.545594
    n, e = analyse.project(lat0 + 1e-5, lon0, lat0, lon0)
    assert float(n) == pytest.approx(6371000 * math.radians(1e-5), rel=1e-6) and abs(float(e)) < 1e-6
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-2000, 2000, 50), rng.uniform(-2000, 2000, 50)
    lat, lon = record.reproject(x, y, lat0, lon0)
    n, e = analyse.project(lat, lon, lat0, lon0)
    assert np.max(np.abs(n - x)) < 1e-6 and np.max(np.abs(e - y)) < 1e-6


#: the main set, which stats.json describes, and the later flights under more/ (same form)
MAIN_SET = sorted(DATA.glob("*/*/*.npz"))
RECORDINGS = MAIN_SET + sorted(DATA.glob("more/*/*/*.npz"))


@pytest.mark.skipif(not RECORDINGS, reason="no recordings committed")
def test_recordings_have_the_documented_form():
    core = ["t", "truth_pos", "truth_vel", "est_pos", "est_vel", "origin_ned", "origin_lla", "home_lla",
            "segments", "mav_lpn", "mav_lpn_t", "mav_gpi", "mav_origin", "mav_home"]
    for f in RECORDINGS:
        with np.load(f) as z:
            meta = json.loads(str(z["meta"]))
            for k in core:
                assert k in z.files, f"{f}: {k} missing"
            n = len(z["t"])
            assert n > 50 and np.all(np.diff(z["t"]) > 0), f
            for k in ("truth_pos", "truth_vel", "est_pos", "est_vel"):
                assert z[k].shape == (n, 3) and np.all(np.isfinite(z[k])), f"{f}: {k}"
            assert meta["px4_commit"].startswith("a70a558") and meta["tuning"] in ("tuned", "px4-default")
            # the estimate in the truth frame is near the truth (EKF2 with GPS): metres, not more
            e = z["est_pos"] + z["origin_ned"] - z["truth_pos"]
            assert np.max(np.abs(e)) < 5.0, f
            # GPS_GLOBAL_ORIGIN over MAVLink is the ULog's EKF origin (degE7 / mm rounding)
            o = z["mav_origin"][-1]
            on, oe = analyse.project(o[0] * 1e-7, o[1] * 1e-7, *z["home_lla"][:2])
            assert abs(float(on) - z["origin_ned"][0]) < 0.02 and abs(float(oe) - z["origin_ned"][1]) < 0.02
            assert abs(-(o[2] * 1e-3 - z["home_lla"][2]) - z["origin_ned"][2]) < 0.01
            if meta["manoeuvre"] != "origin":
                assert z["segments"].shape[1] == 12 and z["t"][0] < 0 <= z["segments"][0, 0] + 1e-3


@pytest.mark.skipif(not RECORDINGS, reason="no recordings committed")
def test_stats_json_describes_the_committed_recordings():
    stats = json.loads((DATA / "stats.json").read_text())
    counts = {}
    for f in MAIN_SET:
        with np.load(f) as z:
            meta = json.loads(str(z["meta"]))
        if meta.get("boot_stagger_s"):
            counts.setdefault(meta["tuning"], {}).setdefault(meta["manoeuvre"], 0)
            counts[meta["tuning"]][meta["manoeuvre"]] += 1
    assert stats["recordings"] == counts
