"""Fidelity of the mock quadrotor against real PX4 SITL (SIH) recordings.

The recordings live in ../shared/data/px4_sih relative to the repository root (CI has
../shared beside the clone). The manoeuvres are flown offline through QuadBank exactly as in
the recordings' README (takeoff to 2.5 m, hold, 20 Hz setpoints). See docs/mock_fidelity.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl_mock.physics import QuadParams
from sitl_mock.physics import fidelity as fd

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "px4_sih"
NAMES = list(fd.MANOEUVRES)


@pytest.fixture(scope="module")
def recs():
    assert DATA.is_dir(), f"{DATA}: PX4 SIH recordings missing (../shared beside the repo)"
    return [fd.load_recording(DATA / f"{n}.csv") for n in NAMES]


@pytest.fixture(scope="module")
def sens(recs):
    return fd.wind_sensitivities(recs)


def test_recordings_load_with_expected_shape(recs):
    for r in recs:
        assert r.pos.shape == (r.t.size, 3) and r.t.size > 300
        assert r.t[-1] == pytest.approx(12.0, abs=0.2)
        np.testing.assert_array_equal(r.pos[0], 0.0)


def test_rms_below_half_metre_on_every_file(recs):
    """The mock with its documented defaults and the stored common wind profile."""
    rms = fd.compare_many(recs, QuadParams(), fd.PX4_SIH_WIND_KNOTS)
    for name, r in zip(NAMES, rms):
        assert r < 0.5, f"{name}: RMS {r:.3f} m"


def test_stored_wind_profile_is_what_the_fit_gives(recs, sens):
    """PX4_SIH_WIND_KNOTS is not stale: refitting with the current defaults reproduces it."""
    knots = fd.fit_common_wind(recs, QuadParams(), _sens=sens)
    np.testing.assert_allclose(knots, fd.PX4_SIH_WIND_KNOTS, atol=0.02)


@pytest.mark.parametrize("held_out", ["vel_step_2", "vel_step_5", "vel_climb"])
def test_held_out_velocity_files_predicted_by_wind_from_the_others(recs, sens, held_out):
    """Wind fitted on the three other files predicts a velocity-setpoint file it never saw."""
    h = NAMES.index(held_out)
    idx = [f for f in range(len(recs)) if f != h]
    base, S = sens
    knots = fd.fit_common_wind([recs[f] for f in idx], QuadParams(),
                               _sens=([base[f] for f in idx], [S[f] for f in idx]))
    assert fd.compare(recs[h], QuadParams(), knots) < 0.5


def test_bare_model_tracks_the_commanded_axis(recs):
    """Without any wind, the commanded axis of each first segment matches PX4."""
    tm, pm = fd.fly_many(NAMES)
    axis = {"vel_step_2": 0, "vel_step_5": 1, "vel_climb": 2, "acc_pulse": 0}
    for v, r in enumerate(recs):
        p = np.interp(r.t, tm, pm[:, v, axis[r.name]])
        p -= p[0]
        first = r.t <= (8.0 if r.name == "vel_climb" else 6.0)
        err = p[first] - r.pos[first, axis[r.name]]
        assert np.sqrt(np.mean(err ** 2)) < 0.35, r.name


def test_defaults_keep_px4_gains_and_fitted_physics_beats_nominal(recs):
    """The controller gains are PX4's defaults; the fitted physical parameters (drag,
    attitude-loop gain) fit better than the nominal SIH drag 1.0 and kappa2 = 20, and the
    nominal model is already close (the structure does most of the work)."""
    d = QuadParams()
    for name, val in fd.PX4_GAINS.items():
        assert getattr(d, name) == val, name
    nominal = QuadParams(drag_lin=1.0, att_kappa2=20.0)
    rms_nom = fd.compare_many(recs, nominal, fd.fit_common_wind(recs, nominal))
    rms_fit = fd.compare_many(recs, d, fd.PX4_SIH_WIND_KNOTS)
    assert sum(x * x for x in rms_fit) < sum(x * x for x in rms_nom)
    assert max(rms_nom) < 0.5


def test_bad_recording_is_one_clear_error(tmp_path):
    bad = tmp_path / "vel_step_2.csv"
    bad.write_text("t,x,y,z\n0,0,0\n")
    with pytest.raises(ValueError, match="vel_step_2.csv"):
        fd.load_recording(bad)
    assert fd._main(["--data", str(tmp_path)]) == 1
