"""Setpoint shaping of the outer loop: the law's accelerations -> velocity / acceleration setpoints."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from fleetctl.mission import mission_from_dict
from fleetctl.runtime.shaping import (AccelerationShaper, ShapingParams, VelocityShaper, altitude_hold_acceleration,
                                      altitude_hold_velocity, leashed, make_shaper)

vec = arrays(float, (5, 2), elements=st.floats(-20, 20))


@settings(max_examples=100, deadline=None)
@given(vec, vec, st.floats(0.05, 3.0))
def test_leash_bounds_the_lag_and_keeps_the_direction(v_cmd, v, leash):
    out = leashed(v_cmd, v, leash)
    lag = np.linalg.norm(out - v, axis=1)
    assert np.all(lag <= leash * (1 + 1e-9) + 1e-12)
    d0 = v_cmd - v
    inside = np.linalg.norm(d0, axis=1) <= leash
    np.testing.assert_allclose(out[inside], v_cmd[inside], atol=1e-12)  # within the leash: untouched
    # outside: on the segment from v toward v_cmd, exactly at the leash
    far = np.linalg.norm(d0, axis=1) > leash + 1e-6
    np.testing.assert_allclose(lag[far], leash, rtol=1e-9)
    cross = d0[far, 0] * (out - v)[far, 1] - d0[far, 1] * (out - v)[far, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-6 * (1 + np.abs(d0[far]).max(initial=0)) ** 2)


def test_altitude_holds_are_p_and_pd_loops_with_bounds():
    z_ref = np.array([5.0, 5.0, 5.0])
    z = np.array([4.9, 0.0, 20.0])
    np.testing.assert_allclose(altitude_hold_velocity(z_ref, z, 1.2, 1.5), [0.12, 1.5, -1.5], atol=1e-12)
    vz = np.array([0.1, 0.0, 0.0])
    np.testing.assert_allclose(altitude_hold_acceleration(z_ref, z, vz, 2.0, 2.0, 3.0), [0.0, 3.0, -3.0], atol=1e-12)
    vz = np.array([-0.3, 0.0, 0.0])  # sinking below the reference: the damping adds to the climb
    assert altitude_hold_acceleration(z_ref, z, vz, 2.0, 2.0, 3.0)[0] == pytest.approx(0.2 + 0.6)


def test_velocity_shaper_integrates_the_law_and_holds_altitude_in_2d():
    p = ShapingParams(mode="velocity", velocity_leash=1.0)
    z_ref = np.array([3.0, 4.0, 5.0])
    sh = VelocityShaper(p, 2, z_ref, v_cmd0=np.array([[0.3, 0.0], [0.0, 0.0], [0.0, 0.0]]))
    p3 = np.array([[0, 0, 3.0], [1, 0, 3.5], [2, 0, 5.0]])
    v3 = np.zeros((3, 3))
    idx = np.array([0, 1, 2])
    acc = np.array([[1.0, 0.0], [0.0, -2.0], [0.0, 0.0]])
    out = sh.shape(idx, acc, np.zeros((3, 2)), p3, v3, dt=0.05)
    np.testing.assert_allclose(out.recorded, [[0.35, 0.0], [0.0, -0.1], [0.0, 0.0]])
    np.testing.assert_allclose(out.vel3[:, :2], out.recorded)
    np.testing.assert_allclose(out.vel3[:, 2], [0.0, 1.2 * 0.5, 0.0])   # P loop on altitude
    np.testing.assert_allclose(out.acc3[:, :2], acc)
    assert np.all(np.isnan(out.acc3[:, 2]))  # no vertical feed-forward in 2-D
    # the commanded velocity keeps integrating from where it is
    out2 = sh.shape(idx, acc, np.zeros((3, 2)), p3, v3, dt=0.05)
    np.testing.assert_allclose(out2.recorded[0], [0.4, 0.0])


def test_velocity_shaper_leashes_to_the_measured_velocity_and_freezes_inactive_rows():
    sh = VelocityShaper(ShapingParams(velocity_leash=0.5), 2, np.zeros(3), v_cmd0=np.zeros((3, 2)))
    idx = np.array([0, 2])  # agent 1 is out of the law (lost)
    acc = np.array([[40.0, 0.0], [0.0, 0.0]])
    v = np.array([[1.0, 0.0], [0.0, 0.0]])
    out = sh.shape(idx, acc, v, np.zeros((3, 3)), np.zeros((3, 3)), dt=0.1)
    np.testing.assert_allclose(out.recorded[0], [1.5, 0.0])   # v + leash along the command
    assert out.vel3.shape == (2, 3)
    np.testing.assert_array_equal(sh.v_cmd[1], [0.0, 0.0])


def test_acceleration_shaper_sends_the_law_with_a_pd_altitude_hold():
    sh = AccelerationShaper(ShapingParams(mode="acceleration"), 2, np.array([5.0, 5.0]))
    acc = np.array([[0.5, -0.5], [0.0, 1.0]])
    p3 = np.array([[0, 0, 4.0], [0, 0, 5.0]])
    v3 = np.array([[0, 0, 0.5], [0, 0, 0.0]])
    out = sh.shape(np.array([0, 1]), acc, np.zeros((2, 2)), p3, v3, dt=0.05)
    assert out.vel3 is None
    np.testing.assert_allclose(out.acc3[:, :2], acc)
    np.testing.assert_allclose(out.acc3[:, 2], [2.0 * 1.0 - 2.0 * 0.5, 0.0])
    assert out.recorded is acc


def test_3d_missions_get_no_altitude_hold():
    sh = VelocityShaper(ShapingParams(), 3, np.full(2, 99.0), v_cmd0=np.zeros((2, 3)))
    acc = np.array([[0, 0, 1.0], [0, 0, -1.0]])
    out = sh.shape(np.array([0, 1]), acc, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), dt=0.1)
    np.testing.assert_allclose(out.vel3[:, 2], [0.1, -0.1])
    np.testing.assert_allclose(out.acc3, acc)
    sa = AccelerationShaper(ShapingParams(mode="acceleration"), 3, np.full(2, 99.0))
    np.testing.assert_allclose(sa.shape(np.array([0, 1]), acc, None, np.zeros((2, 3)), np.zeros((2, 3)), 0.1).acc3, acc)


def test_params_from_a_mission_and_the_factory():
    m = mission_from_dict({"name": "s", "law": "flocking", "dim": 2, "duration": 1,
                           "agents": {"count": 2, "input_bound": 1.0, "sensing_radius": 3.0,
                                      "initial": {"position": [[0, 0], [1, 0]]}},
                           "flight": {"setpoint_mode": "acceleration", "velocity_leash": 0.7}})
    p = ShapingParams.from_flight(m.model.flight)
    assert p.mode == "acceleration" and p.velocity_leash == pytest.approx(0.7)
    assert p == ShapingParams(mode="acceleration", velocity_leash=0.7)
    assert isinstance(make_shaper(p, 2, np.zeros(2), np.zeros((2, 2))), AccelerationShaper)
    sh = make_shaper(ShapingParams(), 2, np.zeros(2), np.ones((2, 2)))
    assert isinstance(sh, VelocityShaper) and np.all(sh.v_cmd == 1.0)
