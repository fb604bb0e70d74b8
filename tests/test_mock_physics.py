"""Behaviour of sitl_mock.physics: quadrotor cascade, ground contact, rover POI control.

Every test flies the real models; properties are checked over many random vehicles at once
(one bank, per-vehicle parameters and setpoints).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl_mock.physics import (G, ParamError, QuadBank, QuadParams, RoverBank, RoverParams,
                               Setpoints, TelemetryNoise, Wind)

DT = 1.0 / 250.0

# Documented in docs/mock_fidelity.md (and measured by test_acceleration_step_response_time).
INNER_LOOP_T90_MAX_S = 0.60  # measured 0.48 s with the fitted kappa2 = 17.33


def run(bank, sp, seconds, wind=None):
    for _ in range(int(round(seconds / DT))):
        bank.step(DT, sp, wind)


def hovering(n, params=None, alt=5.0, seconds=10.0, spawn=None):
    bank = QuadBank(n, params or QuadParams(), spawn_ned=spawn)
    sp = Setpoints.empty(n)
    bank.armed[:] = True
    sp.pos[:] = bank.spawn_ned + np.array([0.0, 0.0, -alt])
    run(bank, sp, seconds)
    return bank, sp


def random_params(n, rng):
    p = QuadParams().per_vehicle(n)
    p.mass_kg[:] = rng.uniform(0.6, 2.0, n)
    p.thrust_max_n[:] = p.mass_kg * G / rng.uniform(0.3, 0.7, n)  # hover thrust 0.3..0.7
    p.drag_lin[:] = rng.uniform(0.1, 1.5, n)
    return p


def test_hover_holds_altitude_at_hover_thrust():
    rng = np.random.default_rng(1)
    n = 40
    params = random_params(n, rng)
    spawn = np.column_stack([rng.uniform(-50, 50, (n, 2)), rng.uniform(-3, 3, n)])
    bank, sp = hovering(n, params, alt=4.0, seconds=20.0, spawn=spawn)
    err = bank.pos_ned - sp.pos
    assert np.max(np.abs(err)) < 0.02
    assert np.max(np.abs(bank.vel_ned)) < 0.01
    hover = params.mass_kg * G / params.thrust_max_n
    np.testing.assert_allclose(bank.thrust, hover, rtol=0.01)
    np.testing.assert_allclose(bank.hover_thrust, hover)
    assert not bank.landed.any()
    assert np.max(bank.tilt) < math.radians(0.5)


def test_default_hover_thrust_is_sih_value():
    # SIH: 1 kg, 4 x 5 N  ->  9.80665 / 20
    assert QuadParams().hover_thrust() == pytest.approx(0.4903, abs=1e-4)


def test_velocity_step_direction_and_settling():
    rng = np.random.default_rng(2)
    n = 30
    bank, sp = hovering(n, alt=20.0, seconds=8.0)
    direction = rng.normal(size=(n, 3))
    direction[:, 2] = -0.3 * np.abs(direction[:, 2])  # climb or level: never reach the ground
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    speed = rng.uniform(0.5, 2.0, n)
    cmd = direction * speed[:, None]
    sp.pos[:] = np.nan
    sp.vel[:] = cmd
    # after 1 s the vehicles already move the commanded way (the vertical loop is stiffer
    # than the horizontal one, as on PX4, so the direction is not exact yet)
    run(bank, sp, 1.0)
    v = bank.vel_ned
    cos = np.sum(v * cmd, axis=1) / (np.linalg.norm(v, axis=1) * speed)
    assert np.all(cos > 0.85)
    run(bank, sp, 4.0)
    v = bank.vel_ned
    cos = np.sum(v * cmd, axis=1) / (np.linalg.norm(v, axis=1) * speed)
    assert np.all(cos > 0.95)
    # PI with drag: settles within 5 % of the command in 20 s and stays there
    run(bank, sp, 15.0)
    rel = np.linalg.norm(bank.vel_ned - cmd, axis=1) / speed
    assert np.all(rel < 0.05), rel.max()
    run(bank, sp, 5.0)
    rel2 = np.linalg.norm(bank.vel_ned - cmd, axis=1) / speed
    assert np.all(rel2 <= rel + 1e-3)


def test_velocity_limits_from_params_are_read_each_step():
    bank, sp = hovering(3, QuadParams().per_vehicle(3), alt=30.0, seconds=6.0)
    sp.pos[:] = np.nan
    sp.vel[:] = (20.0, 0.0, -10.0)
    bank.params.xy_vel_max[:] = (6.0, 4.0, 2.0)
    bank.params.z_vel_max_up[:] = 3.0
    run(bank, sp, 25.0)
    vxy = np.linalg.norm(bank.vel_ned[:, :2], axis=1)
    np.testing.assert_allclose(vxy, [6.0, 4.0, 2.0], rtol=0.03)
    np.testing.assert_allclose(bank.vel_ned[:, 2], -3.0, rtol=0.03)
    # a PARAM_SET in flight (plain attribute write) takes effect
    bank.params.xy_vel_max[0] = 1.0
    bank.params.z_vel_max_up[0] = 1.0
    run(bank, sp, 25.0)
    assert np.linalg.norm(bank.vel_ned[0, :2]) == pytest.approx(1.0, rel=0.05)
    assert bank.vel_ned[0, 2] == pytest.approx(-1.0, rel=0.05)


def test_acceleration_step_response_time():
    """Inner loop: the thrust-produced horizontal acceleration reaches 90 % of an
    acceleration step within INNER_LOOP_T90_MAX_S, in the commanded direction."""
    rng = np.random.default_rng(3)
    n = 24
    bank, sp = hovering(n, alt=20.0, seconds=8.0)
    ang = rng.uniform(-np.pi, np.pi, n)
    mag = rng.uniform(0.5, 2.9, n)  # below MPC_ACC_HOR_MAX = 3
    cmd = np.column_stack([mag * np.cos(ang), mag * np.sin(ang), np.zeros(n)])
    sp.pos[:] = np.nan
    sp.acc[:] = cmd
    t90 = np.full(n, np.nan)
    peak = np.zeros(n)
    p = bank.params
    for k in range(int(1.5 / DT)):
        bank.step(DT, sp)
        # specific force from the rotors only (remove the drag the model adds)
        a_thr = bank.acc_ned + p.drag_lin / p.mass_kg * bank.vel_ned
        along = np.sum(a_thr[:, :2] * cmd[:, :2], axis=1) / mag
        hit = np.isnan(t90) & (along >= 0.9 * mag)
        t90[hit] = (k + 1) * DT
        peak = np.maximum(peak, along)
    assert not np.isnan(t90).any()
    # kappa1 = kappa2^2/4: critically damped attitude loop, so (almost) no overshoot
    assert np.all(peak <= 1.03 * mag), (peak / mag).max()
    assert np.all(t90 <= INNER_LOOP_T90_MAX_S), t90.max()
    assert np.all(t90 >= 0.1)  # rotors and attitude take time: not an ideal integrator
    # at the end it produces the command (no steady-state error in the inner loop)
    a_thr = bank.acc_ned + p.drag_lin / p.mass_kg * bank.vel_ned
    np.testing.assert_allclose(a_thr[:, :2], cmd[:, :2], atol=0.03)
    # acceleration-only is open loop vertically too: only a small sink while tilting
    assert np.max(np.abs(bank.vel_ned[:, 2])) < 0.3


def test_acceleration_setpoint_limited_by_acc_hor_max():
    bank, sp = hovering(2, alt=20.0, seconds=6.0)
    sp.pos[:] = np.nan
    sp.acc[:] = ((8.0, 0.0, 0.0), (0.0, -1.0, 0.0))
    run(bank, sp, 1.5)
    p = bank.params
    a_thr = bank.acc_ned + p.drag_lin / p.mass_kg * bank.vel_ned
    assert a_thr[0, 0] == pytest.approx(p.acc_hor_max, abs=0.05)
    assert a_thr[1, 1] == pytest.approx(-1.0, abs=0.05)


def test_tilt_limit_never_exceeded_under_huge_commands():
    rng = np.random.default_rng(4)
    n = 50
    params = QuadParams().per_vehicle(n)
    params.tilt_max_rad[:] = np.radians(rng.uniform(15.0, 60.0, n))
    bank, sp = hovering(n, params, alt=50.0, seconds=6.0)
    sp.pos[:] = np.nan
    worst = np.zeros(n)
    for seg in range(6):
        sp.acc[:] = rng.normal(scale=1e3, size=(n, 3))
        sp.acc[:, 2] = rng.uniform(-5, 5, n)
        if seg % 2:
            sp.acc[:] = np.nan
            sp.vel[:] = rng.normal(scale=50.0, size=(n, 3))
        else:
            sp.vel[:] = np.nan
        for _ in range(int(1.0 / DT)):
            bank.step(DT, sp)
            worst = np.maximum(worst, bank.tilt)
    assert np.all(worst <= params.tilt_max_rad + math.radians(1.0)), \
        np.degrees(worst - params.tilt_max_rad).max()
    # the limit was reached (where thrust saturation does not bind first)
    low = params.tilt_max_rad <= math.radians(40.0)
    assert np.all(worst[low] >= params.tilt_max_rad[low] - math.radians(1.0))


def test_ground_contact_disarmed_stays_on_ground_and_no_fall_through():
    rng = np.random.default_rng(5)
    n = 20
    spawn = np.column_stack([rng.uniform(-10, 10, (n, 2)), rng.uniform(-5, 5, n)])
    bank = QuadBank(n, QuadParams(), spawn_ned=spawn)
    sp = Setpoints.empty(n)
    sp.vel[:] = (0.0, 0.0, -3.0)  # setpoints while disarmed are ignored
    run(bank, sp, 2.0)
    np.testing.assert_array_equal(bank.pos_ned, spawn)
    assert bank.landed.all() and np.all(bank.thrust == 0.0)
    # armed, pushed down hard: stays on its ground
    bank.armed[:] = True
    sp.vel[:] = (0.0, 0.0, 3.0)
    sp.acc[:] = (0.0, 0.0, 5.0)
    run(bank, sp, 2.0)
    np.testing.assert_allclose(bank.pos_ned[:, 2], spawn[:, 2])
    assert bank.landed.all()
    # take off, then descend into the ground and disarm in the air: never below ground
    sp.acc[:] = np.nan
    sp.vel[:] = (0.0, 0.0, -2.0)
    run(bank, sp, 2.0)
    assert np.all(bank.pos_ned[:, 2] < spawn[:, 2] - 2.0) and not bank.landed.any()
    sp.vel[:] = (0.0, 0.0, 1.5)
    lowest = np.full(n, -np.inf)
    half = n // 2
    for k in range(int(6.0 / DT)):
        if k == int(0.5 / DT):
            bank.armed[:half] = False  # motors off in the air: they fall
        bank.step(DT, sp)
        lowest = np.maximum(lowest, bank.pos_ned[:, 2])
    assert np.all(lowest <= spawn[:, 2] + 1e-12)
    np.testing.assert_allclose(bank.pos_ned[:, 2], spawn[:, 2])
    assert bank.landed.all()
    assert np.all(bank.vel_ned == 0.0)


def test_yaw_setpoint_and_yaw_rate_tracked():
    rng = np.random.default_rng(6)
    n = 30
    bank, sp = hovering(n, alt=10.0, seconds=6.0)
    target = rng.uniform(-np.pi, np.pi, n)
    sp.yaw[:] = target
    run(bank, sp, 5.0)
    err = (bank.euler[:, 2] - target + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(err)) < math.radians(1.0)
    np.testing.assert_allclose(bank.pos_ned, sp.pos, atol=0.1)  # yawing does not move it
    # yaw rate setpoint
    sp.yaw[:] = np.nan
    rate = rng.uniform(-1.0, 1.0, n)
    sp.yaw_rate[:] = rate
    run(bank, sp, 2.0)
    y0 = bank.euler[:, 2].copy()
    run(bank, sp, 1.0)
    dy = (bank.euler[:, 2] - y0 + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(dy, rate, atol=0.02)


def test_position_setpoint_reached_with_speed_limit():
    rng = np.random.default_rng(7)
    n = 20
    bank, sp = hovering(n, alt=10.0, seconds=6.0)
    goal = sp.pos + rng.uniform(-30, 30, (n, 3)) * (1, 1, 0.1)
    sp.pos[:] = goal
    peak = np.zeros(n)
    for _ in range(int(40 / DT)):
        bank.step(DT, sp)
        peak = np.maximum(peak, np.linalg.norm(bank.vel_ned[:, :2], axis=1))
    np.testing.assert_allclose(bank.pos_ned, goal, atol=0.05)
    assert np.all(peak <= bank.params.xy_vel_max * 1.02)


def test_mixed_axis_setpoints_and_velocity_feed_forward():
    """PX4 semantics per axis: altitude by position while flying a horizontal velocity; and a
    moving position setpoint with its velocity as feed-forward is tracked closely."""
    rng = np.random.default_rng(12)
    n = 10
    bank, sp = hovering(n, alt=10.0, seconds=6.0)
    sp.pos[:, :2] = np.nan           # keep z by position ...
    v = rng.uniform(-2, 2, (n, 2))
    sp.vel[:, :2] = v                # ... fly x/y by velocity
    run(bank, sp, 25.0)
    np.testing.assert_allclose(bank.vel_ned[:, :2], v, atol=0.1)
    np.testing.assert_allclose(bank.pos_ned[:, 2], -10.0, atol=0.1)
    # circle at 1 m/s (radius 5 m): position setpoint, with (first half) and without (second
    # half) its velocity as feed-forward; drag (1 m/s^2 at 1 m/s) is left to the loops
    c = bank.pos_ned.copy()
    ff = np.arange(n) < n // 2
    errs = []
    for k in range(int(20.0 / DT)):
        t = k * DT
        ang = t / 5.0
        sp.pos[:] = c + np.array([5 * np.cos(ang) - 5, 5 * np.sin(ang), 0.0])
        sp.vel[:] = np.nan
        sp.vel[ff] = (-np.sin(ang), np.cos(ang), 0.0)
        bank.step(DT, sp)
        if t > 10.0:
            errs.append(np.linalg.norm(bank.pos_ned - sp.pos, axis=1))
    errs = np.max(errs, axis=0)
    assert errs[ff].max() < 0.6
    assert errs[ff].max() < 0.5 * errs[~ff].min()


def test_batched_equals_per_vehicle():
    rng = np.random.default_rng(8)
    n = 6
    params = random_params(n, rng)
    spawn = rng.uniform(-5, 5, (n, 3))
    big = QuadBank(n, params, spawn_ned=spawn)
    singles = []
    for i in range(n):
        p1 = QuadParams(**{f: float(getattr(params, f)[i]) for f in QuadParams.field_names()})
        singles.append(QuadBank(1, p1, spawn_ned=spawn[i:i + 1]))
    sp = Setpoints.empty(n)
    big.armed[:] = True
    for s in singles:
        s.armed[:] = True
    wind = rng.normal(size=(n, 3))
    for k in range(int(8.0 / DT)):
        if k % 50 == 0:  # new random setpoints of mixed kinds
            sp.clear()
            kind = k // 50 % 3
            if kind == 0:
                sp.pos[:] = spawn + rng.uniform(-3, 3, (n, 3)) - (0, 0, 4)
            elif kind == 1:
                sp.vel[:] = rng.normal(size=(n, 3))
                sp.yaw_rate[:] = rng.normal(size=n)
            else:
                sp.acc[:] = rng.normal(size=(n, 3))
                sp.yaw[:] = rng.uniform(-3, 3, n)
        big.step(DT, sp, wind)
        for i, s in enumerate(singles):
            s.step(DT, sp.subset([i]), wind[i:i + 1])
    for i, s in enumerate(singles):
        for attr in ("pos_ned", "vel_ned", "acc_ned", "quat", "omega", "battery_remaining"):
            np.testing.assert_array_equal(getattr(big, attr)[i], getattr(s, attr)[0])


def test_reset_integrators_and_wind_rejection():
    bank, sp = hovering(2, alt=10.0, seconds=6.0)
    sp.pos[:] = np.nan
    sp.vel[:] = 0.0
    wind = np.array([[3.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    run(bank, sp, 1.0, wind)
    assert np.all(bank.vel_ned[:, 0] > 0.3)  # blown downwind at first
    run(bank, sp, 29.0, wind)
    assert np.all(np.abs(bank.vel_ned[:, 0]) < 0.1)  # the integrator took over
    bank.reset_integrators(np.array([True, False]))
    run(bank, sp, 0.5, wind)
    assert bank.vel_ned[0, 0] > 0.2 and abs(bank.vel_ned[1, 0]) < 0.1


def test_battery_drains_with_thrust():
    bank, sp = hovering(2, alt=5.0, seconds=2.0)
    b0 = bank.battery_remaining.copy()
    sp.pos[:] = np.nan
    sp.vel[0] = (0.0, 0.0, 0.0)
    sp.vel[1] = (0.0, 0.0, -3.0)  # climbing needs more thrust
    run(bank, sp, 5.0)
    used = b0 - bank.battery_remaining
    assert np.all(used > 0) and used[1] > used[0]
    # hover endurance matches the parameter within a few percent
    assert used[0] == pytest.approx(5.0 / bank.params.battery_endurance_s, rel=0.05)


def test_gust_and_noise_helpers_are_seeded_and_have_the_stated_statistics():
    w1 = Wind(200, mean_ned=(2.0, -1.0, 0.0), sigma_m_s=1.5, tau_s=0.5, seed=3)
    w2 = Wind(200, mean_ned=(2.0, -1.0, 0.0), sigma_m_s=1.5, tau_s=0.5, seed=3)
    samples = []
    for _ in range(1000):
        a = w1.sample(0.01)
        np.testing.assert_array_equal(a, w2.sample(0.01))
        samples.append(a.copy())
    s = np.array(samples[200:])
    assert np.mean(s[..., 0]) == pytest.approx(2.0, abs=0.1)
    assert np.std(s[..., 1]) == pytest.approx(1.5, rel=0.1)
    noise = TelemetryNoise(1000, pos_sigma_m=0.5, vel_sigma_m_s=0.1, seed=1)
    p, v = noise.apply(np.zeros((1000, 3)), np.ones((1000, 3)))
    assert np.std(p) == pytest.approx(0.5, rel=0.1)
    assert np.mean(v) == pytest.approx(1.0, abs=0.01)
    with pytest.raises(ValueError, match="sigma_m_s"):
        Wind(1, sigma_m_s=-1.0)


def test_bad_input_names_the_field():
    bank = QuadBank(3)
    sp = Setpoints.empty(2)
    with pytest.raises(ValueError, match=r"Setpoints\.pos"):
        bank.step(DT, sp)
    sp3 = Setpoints.empty(3)
    sp3.yaw = np.zeros(4)
    with pytest.raises(ValueError, match=r"Setpoints\.yaw"):
        bank.step(DT, sp3)
    with pytest.raises(ValueError, match="dt"):
        bank.step(float("nan"), Setpoints.empty(3))
    bank.params.xy_vel_max = float("nan")
    with pytest.raises(ParamError, match="xy_vel_max"):
        bank.step(DT, Setpoints.empty(3))
    with pytest.raises(ParamError, match="mass_kg"):
        QuadBank(3, QuadParams(mass_kg=np.ones(2)))
    with pytest.raises(ValueError, match="spawn_ned"):
        QuadBank(3, spawn_ned=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="poi_distance_m"):
        RoverBank(1, RoverParams(poi_distance_m=0.0))


# ------------------------------------------------------------------ rover

def test_rover_point_of_interest_follows_acceleration_command():
    rng = np.random.default_rng(9)
    n = 40
    yaw0 = rng.uniform(-np.pi, np.pi, n)
    spawn = np.column_stack([rng.uniform(-20, 20, (n, 2)), np.zeros(n)])
    rov = RoverBank(n, RoverParams(), spawn_ned=spawn, yaw0=yaw0)
    np.testing.assert_allclose(rov.pos_ned, spawn, atol=1e-12)
    rov.armed[:] = True
    sp = Setpoints.empty(n)
    a = rng.uniform(0.1, 0.8, n)
    ang = rng.uniform(-np.pi, np.pi, n)
    acc = np.column_stack([a * np.cos(ang), a * np.sin(ang), np.zeros(n)])
    sp.acc[:] = acc
    T = 2.0
    run(rov, sp, T)
    # POI is a double integrator (2.17): p = p0 + a T^2 / 2, v = a T, whatever the heading
    np.testing.assert_allclose(rov.pos_ned[:, :2], spawn[:, :2] + 0.5 * acc[:, :2] * T * T, atol=0.03)
    np.testing.assert_allclose(rov.vel_ned[:, :2], acc[:, :2] * T, atol=0.02)
    np.testing.assert_allclose(rov.acc_ned[:, :2], acc[:, :2], atol=1e-6)
    # the POI is ahead of the wheel-axis centre by d
    d = np.linalg.norm(rov.pos_ned - rov.center_ned, axis=1)
    np.testing.assert_allclose(d, RoverParams().poi_distance_m)


def test_rover_velocity_and_position_setpoints():
    rng = np.random.default_rng(10)
    n = 20
    rov = RoverBank(n, RoverParams(), yaw0=rng.uniform(-np.pi, np.pi, n))
    rov.armed[:] = True
    sp = Setpoints.empty(n)
    v = rng.uniform(-1.0, 1.0, (n, 3))
    sp.vel[:] = v
    run(rov, sp, 5.0)
    np.testing.assert_allclose(rov.vel_ned[:, :2], v[:, :2], atol=0.01)
    goal = rng.uniform(-5, 5, (n, 3))
    sp.vel[:] = np.nan
    sp.pos[:] = goal
    run(rov, sp, 15.0)
    np.testing.assert_allclose(rov.pos_ned[:, :2], goal[:, :2], atol=0.02)
    assert np.all(rov.pos_ned[:, 2] == 0.0) and rov.landed.all()
    # disarmed: brakes to a stop
    sp.pos[:] = goal + 10
    rov.armed[:] = False
    run(rov, sp, 3.0)
    assert np.max(np.abs(rov.speed)) < 1e-2


def test_rover_batched_equals_per_vehicle():
    rng = np.random.default_rng(11)
    n = 5
    yaw0 = rng.uniform(-3, 3, n)
    big = RoverBank(n, RoverParams(), yaw0=yaw0)
    singles = [RoverBank(1, RoverParams(), yaw0=yaw0[i:i + 1]) for i in range(n)]
    big.armed[:] = True
    for s in singles:
        s.armed[:] = True
    sp = Setpoints.empty(n)
    for k in range(1000):
        if k % 100 == 0:
            sp.clear()
            sp.acc[:] = rng.normal(size=(n, 3))
        big.step(DT, sp)
        for i, s in enumerate(singles):
            s.step(DT, sp.subset([i]))
    for i, s in enumerate(singles):
        np.testing.assert_array_equal(big.pos_ned[i], s.pos_ned[0])
        np.testing.assert_array_equal(big.vel_ned[i], s.vel_ned[0])


# ------------------------------------------------------------------ robustness (property)

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_component = st.one_of(st.just(np.nan), st.floats(-1e4, 1e4), st.sampled_from([np.inf, -np.inf, 0.0]))


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(*[_component] * 11), min_size=8, max_size=8), st.booleans())
def test_any_setpoint_mix_keeps_state_finite_tilt_limited_and_above_ground(rows, rover):
    """Whatever mix of unset (NaN), huge, infinite or ordinary values arrives per axis, the
    bank stays finite, within its tilt limit and never below its ground.

    The tilt *setpoint* is limited exactly (PX4's limitTilt); the attitude itself may overshoot
    it while the loop settles, most when a 180° yaw change coincides with full tilt: 1.4° at
    worst, measured over 3,000 random setpoint mixes and a grid of yaw × direction × magnitude.
    Hence the 2.5° margin (it was 1°, which Hypothesis broke with a 1.16° overshoot)."""
    n = len(rows)
    arr = np.array(rows, dtype=float)
    if rover:
        bank = RoverBank(n)
    else:
        bank = QuadBank(n, spawn_ned=np.zeros((n, 3)))
        bank.armed[:] = True
        warm = Setpoints.empty(n)
        warm.pos[:] = (0.0, 0.0, -5.0)
        run(bank, warm, 2.0)
    bank.armed[:] = True
    sp = Setpoints(arr[:, 0:3].copy(), arr[:, 3:6].copy(), arr[:, 6:9].copy(),
                   arr[:, 9].copy(), arr[:, 10].copy())
    worst_tilt = 0.0
    for _ in range(int(1.0 / DT)):
        bank.step(DT, sp)
        if not rover:
            worst_tilt = max(worst_tilt, float(bank.tilt.max()))
    for name in ("pos_ned", "vel_ned", "acc_ned", "quat", "omega", "thrust"):
        assert np.all(np.isfinite(getattr(bank, name))), name
    assert np.all(bank.pos_ned[:, 2] <= 1e-12)
    if not rover:
        assert worst_tilt <= QuadParams().tilt_max_rad + math.radians(2.5)
