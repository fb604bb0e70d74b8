"""The mock against real PX4 SIH as distributions (tests/data/px4_sih, docs/mock_fidelity.md).

Flies every reference manoeuvre of both tunings on K = 12 seeded mock vehicles with the matching
estimator profile and measures mock and PX4 with the same code (benchmarks/mock_fidelity.py,
benchmarks/px4/analyse.py). Targets (issue: an honest mock): estimate-error sigma per axis and
origin-offset sigma within 30 % of PX4's; run-to-run spread between 0.5x and 2x PX4's; mock mean
vs PX4 mean < 0.5 m RMS on the manoeuvres the mean response was not fitted to, where the
reference's own noise floor allows it (see MEAN_TARGET below and the doc for the others).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from sitl_mock.physics.fidelity import fly_segments, load_reference, segments_of

REPO = Path(__file__).resolve().parents[1]


def _load():
    spec = importlib.util.spec_from_file_location("mock_fidelity", REPO / "benchmarks" / "mock_fidelity.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


mf = _load()

#: the mean response (drag_lin, att_kappa2) is fitted to these (benchmarks/fit_mock_response.py),
#: the estimator's sigma / tau to the hovers
FITTED_MEAN = {"vel_step", "vel_step_ff"}
#: manoeuvres whose mock mean is asserted within 0.5 m of PX4's mean (held out, and whose noise
#: floor, the standard error of the two means, is below 0.5 m). Not tuned climb: PX4's mean drifts
#: 0.9 m west there (6 runs, SE 0.12 m) after the 2 m/s vertical steps, with a mean roll error
#: of +0.45-0.6 deg, a response of PX4's EKF attitude to vertical manoeuvres that the mock's
#: zero-mean attitude error does not have; the mock's mean missed it by 0.57 m at K = 48 (and by
#: 0.62 m before the tilt part: its 0.47 m at K = 12, seed 1000, was a lucky draw); redrawn by the
#: 25 Dec vertical change, 0.52 m at K = 12 and 0.47 at K = 48: another draw, not a fix
MEAN_TARGET = [("tuned", "hover_pos"), ("tuned", "mixed"), ("px4-default", "hover_pos")]
#: the tunings whose position error's fast part is held to PX4's (see the test)
POS_FAST_TARGET = ("tuned",)
#: the axis per tuning whose position error's consistency with the velocity was fitted (both
#: vertical: an integral of the velocity error instead of a copy)
CONSISTENCY_FITTED = {"px4-default": "D", "tuned": "D"}
#: the axis per tuning whose position-hold wander is held to PX4's: the default vertical's (0.21 m
#: as a copy, PX4 0.13). The tuned vertical's is below PX4's 0.15 m either way (0.12 as a copy,
#: 0.10 as the integral): PX4's own position loop's, not the error's, so not asserted
HOLD_FITTED = {"px4-default": "D"}


@pytest.mark.timeout(900)
def test_mock_matches_px4_sih_as_distributions():
    """One test (one worker computes the ~1-2 min of flights): every target, every failure listed."""
    res = mf.run(k=12, seed=1000, log=None)
    bad = []
    # estimate-error sigma per axis within 30 %
    for tun, d in res["estimate_error"].items():
        for q, px4 in d["px4"].items():
            ratio = d["mock"][q]["sigma"] / px4["sigma"]
            if not 0.7 <= ratio <= 1.3:
                bad.append(f"{tun} {q} sigma ratio {ratio:.2f}")
    # origin-offset sigma within 30 %
    o = res["origins"]
    for ax in "NED":
        if not 0.7 <= o["mock"][ax] / o["px4"][ax] <= 1.3:
            bad.append(f"origin {ax} sigma mock {o['mock'][ax]:.3f} px4 {o['px4'][ax]:.3f}")
    for tun, mans in res["manoeuvres"].items():
        for man, e in mans.items():
            # run-to-run spread between 0.5x and 2x PX4's
            if not 0.5 <= e["spread_ratio"] <= 2.0:
                bad.append(f"{tun} {man} spread mock {e['spread_mock_m']:.2f} px4 {e['spread_px4_m']:.2f}")
            # the honest bound everywhere: the noise floor (standard error of the two means) + 1 m
            if not e["mean_rms_m"] < e["noise_floor_m"] + 1.0:
                bad.append(f"{tun} {man} mean RMS {e['mean_rms_m']:.2f} floor {e['noise_floor_m']:.2f}")
    # mean vs mean < 0.5 m where the reference resolves it (held out, noise floor < 0.5 m)
    for tun, man in MEAN_TARGET:
        e = res["manoeuvres"][tun][man]
        assert man not in FITTED_MEAN and e["noise_floor_m"] < 0.5
        if not e["mean_rms_m"] < 0.5:
            bad.append(f"{tun} {man} mean RMS {e['mean_rms_m']:.2f} >= 0.5 m")
    # a velocity-zero hover integrates -e_vel: 30 s drift within a factor 1.5 of PX4's
    for tun, d in res["hover_drift"].items():
        e = d["hover"]
        for k in ("horizontal", "vertical"):
            r = e[f"mock_{k}_median_m"] / e[f"px4_{k}_median_m"]
            if not 1 / 1.5 <= r <= 1.5:
                bad.append(f"{tun} hover drift {k} ratio {r:.2f}")
    # the loop against the error in the 60 s hovers: PX4's truth takes up its estimate error (truth
    # ~ -error, most of it from the attitude error the EKF cannot see) while the estimated velocity
    # the loop holds stays small; the mock's tilt part does the same (an exogenous error alone,
    # which the loop sees and holds, gave corr -0.65..-0.72 and 1.5x PX4's estimated RMS)
    for tun, d in res["hover_loop"].items():
        for ax in "NE":
            a, b = d["px4"][ax], d["mock"][ax]
            for q in ("true_rms_m_s", "est_rms_m_s"):
                if not 0.7 <= b[q] / a[q] <= 1.3:
                    bad.append(f"{tun} hover {ax} {q} mock {b[q]:.3f} px4 {a[q]:.3f}")
            if not abs(b["corr_true_err"] - a["corr_true_err"]) < 0.08:
                bad.append(f"{tun} hover {ax} corr(truth, error) mock {b['corr_true_err']:+.2f} "
                           f"px4 {a['corr_true_err']:+.2f}")
            # the position error's fast part (minus its 2 s running mean) within 30 %, tuned: the
            # old rule for its independent part's correlation time gave east 0.2 s and twice
            # PX4's 0.021 m. The default tuning is still 2-3x PX4's (its copy of the faster
            # velocity error), a known gap (sitl_mock/physics/estimator.py), so not asserted
            if tun in POS_FAST_TARGET and not 0.7 <= b["pos_fast_m"] / a["pos_fast_m"] <= 1.3:
                bad.append(f"{tun} hover {ax} position error fast part mock {b['pos_fast_m']:.3f} "
                           f"px4 {a['pos_fast_m']:.3f}")
        # vertically within 50 % (tuned): as a copy of the velocity error it was twice PX4's
        # (0.040 vs 0.020 m), what made fleetctl's altitude loop chase the estimate in flight
        a, b = d["px4"]["D"], d["mock"]["D"]
        if tun in POS_FAST_TARGET and not 0.5 <= b["pos_fast_m"] / a["pos_fast_m"] <= 1.5:
            bad.append(f"{tun} hover D position error fast part mock {b['pos_fast_m']:.3f} "
                       f"px4 {a['pos_fast_m']:.3f}")
    # the reported position's consistency with the reported velocity (p_hat - int v_hat over 1 s)
    # within 50 % on every axis, and within 30 % where it was fitted (the vertical, whose position
    # error is an integral of the velocity error: as a copy it was 0.23 m against PX4's 0.13 with
    # the default tuning, 0.14 against 0.105 tuned); so is the default vertical's position-hold
    # wander (0.21 m as a copy, PX4 0.13 m), what a position loop and the form-up's arrival test act on
    for tun, d in res["consistency"].items():
        for ax in "NED":
            r = d["mock"]["1s"][ax] / d["px4"]["1s"][ax]
            lim = 0.3 if CONSISTENCY_FITTED.get(tun) == ax else 0.5
            if not 1 - lim <= r <= 1 + lim:
                bad.append(f"{tun} p_hat - int v_hat over 1 s {ax} mock {d['mock']['1s'][ax]:.3f} "
                           f"px4 {d['px4']['1s'][ax]:.3f}")
    for tun, ax in HOLD_FITTED.items():
        hw = res["hold_wander"][tun]
        if not 0.7 <= hw["mock"][ax] / hw["px4"][ax] <= 1.3:
            bad.append(f"{tun} position-hold wander {ax} mock {hw['mock'][ax]:.3f} px4 {hw['px4'][ax]:.3f}")
    assert not bad, "; ".join(bad)


def test_flights_repeat_for_a_seed_and_differ_across_seeds():
    segs = segments_of(load_reference("tuned", "mixed"))
    a = fly_segments(segs, 2, "tuned", seed=3)
    b = fly_segments(segs, 2, "tuned", seed=3)
    c = fly_segments(segs, 2, "tuned", seed=4)
    np.testing.assert_array_equal(a[1].truth_pos, b[1].truth_pos)
    assert np.abs(a[1].truth_pos - c[1].truth_pos).max() > 0.05
    assert np.abs(a[0].truth_pos - a[1].truth_pos).max() > 0.05
    ideal = fly_segments(segs, 2, "ideal", seed=3)
    np.testing.assert_array_equal(ideal[0].truth_pos, ideal[1].truth_pos)
    np.testing.assert_array_equal(ideal[0].est_pos, ideal[0].truth_pos)
