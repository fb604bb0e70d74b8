"""The mock's estimator: truth and estimate apart, PX4's error statistics, seeded per vehicle.

Profiles (sitl_mock.physics.estimator) are fitted to real PX4 SIH (tests/data/px4_sih); the
distribution-level comparison with PX4 is tests/test_mock_fidelity_px4.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_mock import MockConfig, MockFleet
from sitl_mock.endpoint.geo import reproject
from sitl_mock.physics import G, QuadBank, Setpoints
from sitl_mock.physics.estimator import PROFILES, EstimatorBank, EstimatorProfile, profile
from sitl_mock.testing import GroundStation


def test_ideal_is_exact_and_unknown_profile_is_one_clear_error():
    b = EstimatorBank(4, "ideal", seed=3)
    for _ in range(100):
        b.step(0.004)
    assert not b.active
    assert not (b.pos_err.any() or b.vel_err.any() or b.att_err.any() or b.origin_offset.any())
    with pytest.raises(ValueError, match="estimator: unknown profile 'nope'"):
        profile("nope")
    with pytest.raises(Exception, match="estimator"):
        MockConfig(estimator="nope").validate()


def _run(bank, steps, dt=0.004):
    out = []
    for _ in range(steps):
        bank.step(dt)
        out.append(np.concatenate([bank.pos_err, bank.vel_err], axis=1).copy())
    return np.array(out)


def test_each_vehicle_has_its_own_stream_repeatable_for_a_seed():
    a = _run(EstimatorBank(3, "tuned", seed=5), 300)
    b = _run(EstimatorBank(6, "tuned", seed=5), 300)
    c = _run(EstimatorBank(3, "tuned", seed=6), 300)
    np.testing.assert_array_equal(a, b[:, :3])           # vehicle i does not depend on n
    assert np.abs(a - c).max() > 0.01                      # another seed: another realisation
    assert np.abs(a[:, 0] - a[:, 1]).max() > 0.01          # vehicles differ
    first = EstimatorBank(5, "tuned", seed=5, first=2)     # fleet index 2.. = vehicles 2..
    np.testing.assert_array_equal(first.origin_offset[0], EstimatorBank(3, "tuned", seed=5).origin_offset[2])


def test_a_shared_realisation_is_the_fleets_noise_delayed_by_the_boot_stagger():
    """PX4 SIH's instances share one noise seed: vehicle g's errors are vehicle 0's delayed by
    g * stagger (kappa = 1 exactly; 0.7 as measured: correlated about kappa at that delay, not at
    zero delay), per vehicle its own origin; another seed gives another stream; kappa 0 is the
    independent default, unchanged."""
    L = 250                                               # 1 s at 250 Hz
    one = _run(EstimatorBank(4, "tuned", seed=5, shared=1.0, stagger_s=1.0), 4000)
    for g in (1, 3):
        np.testing.assert_allclose(one[g * L:, g], one[:-g * L, 0], atol=1e-3)  # the same, later
        assert np.abs(one[:, g] - one[:, 0]).max() > 0.05                     # not at once
    b = EstimatorBank(4, "tuned", seed=5, shared=1.0, stagger_s=1.0)
    assert np.ptp(b.origin_offset, axis=0).min() > 0.0                         # origins still their own
    other = _run(EstimatorBank(2, "tuned", seed=6, shared=1.0, stagger_s=1.0), 1000)
    assert np.abs(other[:, 0] - one[:1000, 0]).max() > 0.01
    np.testing.assert_array_equal(_run(EstimatorBank(3, "tuned", seed=5, shared=0.0), 300),
                                  _run(EstimatorBank(3, "tuned", seed=5), 300))
    # kappa 0.7, 2 s apart, 40 hovering pairs: the velocity errors' correlation at the delay
    n, lag = 40, 2 * L
    e = _run(EstimatorBank(2 * n, "tuned", seed=9, shared=0.7, stagger_s=0.0), 2500)[:, :, 3:]
    d = _run(EstimatorBank(n, "tuned", seed=9, shared=0.7, stagger_s=2.0), 2500 + lag)[:, :, 3:]
    r_lag = np.mean([np.corrcoef(d[lag:, g + 1, k], d[:-lag, g, k])[0, 1] for g in range(n - 1) for k in range(2)])
    r_at_once = np.mean([np.corrcoef(d[:, g + 1, k], d[:, g, k])[0, 1] for g in range(n - 1) for k in range(2)])
    r_now = np.mean([np.corrcoef(e[:, i, k], e[:, i + 1, k])[0, 1] for i in range(0, 2 * n, 2) for k in range(2)])
    assert abs(r_now - 0.7) < 0.1, r_now                  # same delay (stagger 0): kappa
    assert abs(r_lag - 0.7) < 0.1, r_lag                  # 2 s apart: kappa at the delay,
    assert r_at_once < r_lag - 0.2, r_at_once             # less at once
    with pytest.raises(ValueError, match="shared"):
        EstimatorBank(2, "tuned", shared=1.2)
    with pytest.raises(Exception, match="estimator_shared"):
        MockConfig(estimator_shared=-0.1).validate()


@pytest.mark.parametrize("name", ["tuned", "px4-default"])
def test_stationary_sigma_and_origins_are_the_profiles(name):
    P = PROFILES[name]
    b = EstimatorBank(600, name, seed=1)
    e = _run(b, 400, dt=0.1)                               # 40 s at 10 Hz
    sd = e.reshape(-1, 6).std(0)
    np.testing.assert_allclose(sd[:3], P.pos_sigma, rtol=0.1)
    np.testing.assert_allclose(sd[3:], P.vel_sigma, rtol=0.1)
    np.testing.assert_allclose(b.origin_offset.std(0), P.origin_sigma, rtol=0.15)
    # position and velocity errors correlated about rho (the measured zero-lag correlation)
    r = np.mean([np.corrcoef(e[:, j, 0], e[:, j, 3])[0, 1] for j in range(100)])
    assert abs(r - P.rho) < 0.15


DT = 1 / 250


def _hovering(estimator, n, seed):
    """n vehicles taken off to 5 m on position (8 s), then given velocity zero: (bank, sp)."""
    bank = QuadBank(n, spawn_ned=np.zeros((n, 3)), seed=seed, estimator=estimator)
    sp = Setpoints.empty(n)
    bank.armed[:] = True
    sp.pos[:] = bank.est_pos_ned - [0, 0, 5.0]
    for _ in range(int(8 / DT)):
        bank.step(DT, sp)
    sp.pos[:] = np.nan
    sp.vel[:] = 0.0
    return bank, sp


def _hover(estimator, n=8, seconds=30.0, seed=0):
    """Take off to 5 m on position, then velocity zero: (true drift (n, 3), est vel (T, n, 3))."""
    dt = DT
    bank, sp = _hovering(estimator, n, seed)
    p0 = bank.pos_ned.copy()
    ev = []
    for k in range(int(seconds / dt)):
        bank.step(dt, sp)
        if k % 25 == 0:
            ev.append(bank.est_vel_ned.copy())
    return bank.pos_ned - p0, np.array(ev)


def test_controllers_act_on_the_estimate_so_errors_become_real_motion():
    d_ideal, _ = _hover("ideal", n=2)
    assert np.abs(d_ideal[:, :2]).max() < 1e-6 and np.abs(d_ideal[:, 2]).max() < 0.05  # take-off settling
    d, ev = _hover("px4-default")
    horiz = np.hypot(d[:, 0], d[:, 1])
    # PX4 SIH, default tuning: 30 s velocity-zero hover drifts 2.6 m median [0.4, 5.8]
    assert 1.0 < np.median(horiz) < 5.0
    # ... while the estimated velocity the controller holds stays small (PX4: RMS 0.05 / 0.08 m/s
    # N / E; the mock holds it less well, 0.07 / 0.17, see docs/mock_fidelity.md)
    assert np.sqrt(np.mean(ev[:, :, :2] ** 2)) < 0.2


def _steady_tilt_hover(prof, seconds=12.0, seed=0):
    """One vehicle, a constant roll error, velocity-zero hover at 5 m: (roll error rad,
    true velocity (3,), estimated velocity (3,)) at the end."""
    bank, sp = _hovering(prof, 1, seed)
    for _ in range(int(seconds / DT)):
        bank.step(DT, sp)
    return float(bank.estimator.att_err[0, 0]), bank.vel_ned[0].copy(), bank.est_vel_ned[0].copy()


def test_an_attitude_error_is_motion_the_velocity_estimate_does_not_see():
    """PX4's EKF rotates the measured specific force with its own attitude: a roll error makes it
    integrate an eastward acceleration error g * roll until GPS fusion (tau_fuse) pulls it back,
    while the attitude loop, holding the *estimated* attitude level, really tilts the vehicle by
    -roll. So the vehicle flies west at g * roll * tau_fuse while its velocity estimate reads zero
    (steady state of e' = g roll - e / tau_fuse, the loop holding truth + e at zero). Without the
    tilt part the same attitude error is seen (the drift is in the estimate) and held at zero."""
    from dataclasses import replace
    tau_f = 1.0
    base = EstimatorProfile("steady-roll", att_sigma_rad=(0.02, 0.0, 0.0), att_tau_s=(1e12, 1e12, 1e12))
    tilt = replace(base, tilt_fuse_tau_s=(tau_f, tau_f, 0.0))
    assert tilt.tilt and not base.tilt
    seed = next(s for s in range(50) if abs(EstimatorBank(1, base, seed=s).att_err[0, 0]) > 0.01)
    roll, v_true, v_est = _steady_tilt_hover(tilt, seed=seed)
    expect = -G * roll * tau_f                                      # true east velocity
    assert abs(v_true[1] - expect) < 0.1 * abs(expect), (roll, v_true, expect)
    assert abs(v_est[1]) < 0.05 * abs(expect) and abs(v_true[0]) < 0.05 * abs(expect)
    roll0, v_true0, v_est0 = _steady_tilt_hover(base, seed=seed)
    assert roll0 == roll and np.abs(v_true0).max() < 0.01 and np.abs(v_est0).max() < 0.01


def test_mavlink_reports_the_estimate_about_an_offset_origin_and_serves_truth_on_request():
    cfg = MockConfig(n_quads=2, speed=2.0, seed=7, spawn_enu=[(0, 0, 0), (3, 0, 0)]).with_free_ports()
    with MockFleet(cfg) as fleet:
        with GroundStation(cfg.api_port(1), target=2) as gs:
            assert gs.wait_heartbeat()
            assert gs.recv("HIL_STATE_QUATERNION", timeout=1.0) is None   # off by default, as PX4
            assert gs.command(511, 115, 20000).result == 0                # SET_MESSAGE_INTERVAL 50 Hz
            hil = gs.recv("HIL_STATE_QUATERNION", timeout=5)
            assert hil is not None
            assert gs.command(512, 49).result == 0
            org = gs.recv("GPS_GLOBAL_ORIGIN")
            home = gs.recv("HOME_POSITION", timeout=5)
            gpi = gs.recv("GLOBAL_POSITION_INT")
            with fleet._lock:
                tr = fleet.truth(1)
        # the EKF origin is the start point plus the vehicle's origin offset
        off = fleet.quads.estimator.origin_offset[1]
        assert 0.0 < np.abs(off).max() < 2.0
        lat, lon, alt = reproject(tr["origin_ned"][None, :], fleet.home)
        assert abs(org.latitude - round(lat[0] * 1e7)) <= 1 and abs(org.longitude - round(lon[0] * 1e7)) <= 1
        assert abs(org.altitude - round(alt[0] * 1000)) <= 1
        assert (home.latitude, home.longitude) == (org.latitude, org.longitude)
        np.testing.assert_allclose(tr["origin_ned"], fleet.spawn[1] + off)
        # HIL_STATE_QUATERNION is the truth (on the ground at its spawn), not the estimate
        tlat, tlon, _ = reproject(fleet.spawn[1][None, :], fleet.home)
        assert abs(hil.lat - tlat[0] * 1e7) < 3 and abs(hil.lon - tlon[0] * 1e7) < 3
        # GLOBAL_POSITION_INT is the estimate: near the truth, but not on it
        dn = (gpi.lat - hil.lat) * 1e-7 * math.pi / 180 * 6371000
        assert 0.0 < abs(dn) + abs(gpi.lon - hil.lon) and abs(dn) < 1.0
