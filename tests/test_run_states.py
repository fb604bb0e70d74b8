"""The outer loop's state filter (runtime/states.py): a per-vehicle Kalman filter of the truth
behind the autopilot's estimate, vectorised over the fleet, clock injected.

Telemetry is simulated from the filter's own model where the statistics are checked (truth
driven by a known acceleration, estimate = truth + first-order Gauss-Markov errors with the
PX4 SIH figures), so the expected behaviour is known; benchmarks/px4/filter_eval.py runs the same
class on the recorded PX4 SIH flights.
"""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.runtime.states import (EstimateErrorModel, FilterParams, KalmanStates, RawTelemetry, Snapshot,
                                     TelemetryStates, kf_initial, kf_predict, kf_process_noise, kf_transition,
                                     kf_update, make_state_filter)


def snap(p3, v3, t):
    n = len(p3)
    tt = np.full(n, t) if np.isscalar(t) else np.asarray(t, float)
    return Snapshot(np.asarray(p3, float), np.asarray(v3, float), tt, tt, tt)


def gm(rng, n_steps, dt, sigma, tau, shape):
    """First-order Gauss-Markov sequences (n_steps, *shape) with stationary σ and time τ."""
    sigma, tau = np.asarray(sigma, float), np.asarray(tau, float)
    phi = np.exp(-dt / tau)
    x = rng.normal(size=shape) * sigma
    out = np.empty((n_steps,) + shape)
    for k in range(n_steps):
        out[k] = x
        x = phi * x + rng.normal(size=shape) * sigma * np.sqrt(1 - phi ** 2)
    return out


def test_gauss_markov_discretisation_keeps_the_stationary_variance_at_any_step():
    m = EstimateErrorModel.px4_default()
    for dt in (0.01, 0.05, 0.7):
        F, _ = kf_transition(np.array([dt]), np.asarray(m.pos_tau), np.asarray(m.vel_tau))
        Q = kf_process_noise(np.array([dt]), np.zeros(3), m)
        P = np.zeros((1, 3, 4, 4))
        for _ in range(int(60 / dt) + 50):
            P = F @ P @ np.swapaxes(F, -1, -2) + Q
        np.testing.assert_allclose(P[0, :, 2, 2], np.square(m.pos_sigma), rtol=1e-3)
        np.testing.assert_allclose(P[0, :, 3, 3], np.square(m.vel_sigma), rtol=1e-3)


def test_entrywise_steps_equal_the_textbook_matrix_forms():
    rng = np.random.default_rng(1)
    p = FilterParams()
    x, P = kf_initial(rng.normal(size=(6, 3)), rng.normal(size=(6, 3)), p.model)
    A = rng.normal(size=(6, 3, 4, 4))
    P = P + np.einsum("nkij,nklj->nkil", A, A)           # a generic covariance
    a, dt = rng.normal(size=(6, 3)), rng.uniform(0.0, 0.5, 6)
    x2, P2 = kf_predict(x, P, a, dt, p)
    F, B = kf_transition(dt, np.asarray(p.model.pos_tau), np.asarray(p.model.vel_tau))
    np.testing.assert_allclose(x2, np.einsum("nkij,nkj->nki", F, x) + B * a[:, :, None], atol=1e-12)
    np.testing.assert_allclose(P2, F @ P @ np.swapaxes(F, -1, -2) + kf_process_noise(dt, p.accel_noise, p.model),
                               atol=1e-12)
    zp, zv = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    x3, P3 = kf_update(x2, P2, zp, zv)
    H = np.array([[1.0, 0, 1, 0], [0, 1.0, 0, 1]])
    S = H @ P2 @ H.T + 1e-6 * np.eye(2)
    K = P2 @ H.T @ np.linalg.inv(S)
    z = np.stack([zp, zv], axis=-1)
    np.testing.assert_allclose(x3, x2 + np.einsum("nkij,nkj->nki", K, z - np.einsum("ij,nkj->nki", H, x2)),
                               atol=1e-9)
    np.testing.assert_allclose(P3, (np.eye(4) - K @ H) @ P2, atol=1e-9)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("model", ["tuned", "px4-default"])
def test_compiled_filter_runs_what_the_numpy_reference_runs(seed, model):
    """The fused numba kernel the loop runs (_kf_kernel.kf_step) against the numpy predict/update
    pair over random flights: vehicles that start late, telemetry that repeats (no update),
    goes stale past max_predict_s or is NaN, irregular ticks, commanded accelerations."""
    rng = np.random.default_rng(seed)
    n = 12
    par = FilterParams(model=EstimateErrorModel.named(model))
    fc, fr = KalmanStates(n, par, compiled=True), KalmanStates(n, par, compiled=False)
    starts = rng.uniform(0.0, 1.0, n)
    pos_t = np.full(n, -np.inf)
    t = 0.0
    for k in range(120):
        t += rng.uniform(0.01, 0.12)
        fresh = (rng.random(n) < 0.7) & (t >= starts)
        pos_t = np.where(fresh, t - rng.uniform(0.0, 0.03, n), pos_t)
        if k == 60:
            pos_t[:3] = t - 2.0                      # stale: older than max_predict_s
        p3, v3 = rng.normal(size=(n, 3)) * 5.0, rng.normal(size=(n, 3))
        p3[~np.isfinite(pos_t)] = np.nan
        if k % 17 == 0:
            v3[rng.integers(n)] = np.nan
        sn = Snapshot(p3, v3, np.full(n, t), pos_t.copy(), np.full(n, t))
        oc, orf = fc.estimate(sn, t), fr.estimate(sn, t)
        np.testing.assert_allclose(oc.p3, orf.p3, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(oc.v3, orf.v3, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(oc.sigma_p3, orf.sigma_p3, rtol=1e-9, atol=1e-9)
        a = rng.normal(size=(n, 3))
        fc.commanded(np.arange(n), a, t)
        fr.commanded(np.arange(n), a, t)
    np.testing.assert_allclose(fc.P, fr.P, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fc.x, fr.x, rtol=1e-9, atol=1e-9)
    assert np.isfinite(fc.t).sum() == n


def test_steps_are_pure_and_shapes_are_per_vehicle_and_axis():
    rng = np.random.default_rng(0)
    p = FilterParams()
    x, P = kf_initial(rng.normal(size=(4, 3)), rng.normal(size=(4, 3)), p.model)
    assert x.shape == (4, 3, 4) and P.shape == (4, 3, 4, 4)
    x0, P0 = x.copy(), P.copy()
    x1, P1 = kf_predict(x, P, rng.normal(size=(4, 3)), np.array([0.05, 0.1, 0.0, 0.3]), p)
    x2, P2 = kf_update(x1, P1, rng.normal(size=(4, 3)), rng.normal(size=(4, 3)))
    np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(P, P0)
    assert x2.shape == x.shape and P2.shape == P.shape
    np.testing.assert_allclose(P2, np.swapaxes(P2, -1, -2), atol=1e-12)       # symmetric
    assert np.all(np.linalg.eigvalsh(P2) > -1e-12)                             # positive semi-definite
    # a zero step changes nothing
    x3, P3 = kf_predict(x, P, np.zeros((4, 3)), np.zeros(4), p)
    np.testing.assert_allclose(x3, x)
    np.testing.assert_allclose(P3, P)


def test_constant_acceleration_with_exact_telemetry_is_followed_without_lag():
    a = np.array([[0.8, -0.5, 0.1]])
    f = KalmanStates(1)
    dt = 1 / 30
    for k in range(200):
        t = k * dt
        p = 0.5 * a * t * t
        out = f.estimate(snap(p, a * t, t), t)
        f.commanded([0], a, t)
    np.testing.assert_allclose(out.v3, a * t, atol=2e-3)
    np.testing.assert_allclose(out.p3, p, atol=2e-3)


def test_output_is_brought_to_now_from_the_telemetry_time():
    """Telemetry 0.2 s old of a vehicle cruising at 1 m/s east: the output is where it is now."""
    f = KalmanStates(1)
    v = np.array([[1.0, 0.0, 0.0]])
    for k in range(60):
        t = 0.05 * k
        f.estimate(snap(v * t, v, t), t)
        f.commanded([0], np.zeros((1, 3)), t)
    t_meas = 0.05 * 59
    out = f.estimate(snap(v * t_meas, v, t_meas), t_meas + 0.2)
    assert out.p3[0, 0] == pytest.approx(v[0, 0] * (t_meas + 0.2), abs=0.01)
    np.testing.assert_allclose(out.p3_raw, v * t_meas)        # the telemetry rides along
    assert out.sigma_p3.shape == (1, 3) and np.all(out.sigma_p3 > 0)


@pytest.mark.parametrize("model_name", ["tuned", "px4-default"])
def test_velocity_error_is_reduced_and_sigma_is_calibrated(model_name):
    """Truth: hovering vehicles pushed by white acceleration; telemetry = truth + the model's
    errors. The filter's velocity error is well below the telemetry's, its position error is
    the telemetry's (position from telemetry by default) and its stated σ matches the position
    error it makes."""
    model = EstimateErrorModel.named(model_name)
    rng = np.random.default_rng(3)
    n, dt, steps = 16, 1 / 20, 1000
    q = 0.01
    ep = gm(rng, steps, dt, model.pos_sigma, model.pos_tau, (n, 3))
    ev = gm(rng, steps, dt, model.vel_sigma, model.vel_tau, (n, 3))
    p = np.zeros((n, 3))
    v = np.zeros((n, 3))
    f = KalmanStates(n, FilterParams(model=model, accel_noise=(q, q, q)))
    err_raw, err_f, err_p, sig = [], [], [], []
    for k in range(steps):
        t = k * dt
        out = f.estimate(snap(p + ep[k], v + ev[k], t), t)
        f.commanded(np.arange(n), np.zeros((n, 3)), t)
        if k > 200:
            err_raw.append(ev[k])
            err_f.append(out.v3 - v)
            err_p.append(out.p3 - p)
            sig.append(out.sigma_p3)
        w = rng.normal(size=(n, 3)) * np.sqrt(q / dt)
        p = p + v * dt
        v = v + w * dt
    rms = lambda e: np.sqrt(np.mean(np.square(e), axis=(0, 1)))  # noqa: E731  per axis
    assert np.all(rms(err_f) < 0.8 * rms(err_raw))
    np.testing.assert_allclose(rms(err_p), np.asarray(model.pos_sigma), rtol=0.15)
    np.testing.assert_allclose(np.mean(sig, axis=(0, 1)), rms(err_p), rtol=0.15)


def test_filter_position_option_is_the_filters_own_estimate():
    f = KalmanStates(1, FilterParams(position="filter"))
    for k in range(30):
        t = 0.05 * k
        out = f.estimate(snap([[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]], t), t)
        f.commanded([0], np.zeros((1, 3)), t)
    # a jump of the telemetry by 0.2 m is believed only partly (part of it is the estimate error)
    out = f.estimate(snap([[0.2, 0.0, 0.0]], [[0.0, 0.0, 0.0]], 1.5), 1.5)
    assert 0.0 < out.p3[0, 0] < 0.2


def test_vehicles_are_independent_and_order_does_not_matter():
    rng = np.random.default_rng(5)
    zs = rng.normal(size=(50, 3, 3)) * 0.1
    a = rng.normal(size=(50, 3, 3)) * 0.3
    both = KalmanStates(3)
    alone = [KalmanStates(1) for _ in range(3)]
    perm = np.array([2, 0, 1])
    permuted = KalmanStates(3)
    for k in range(50):
        t = 0.05 * k
        zp, zv = zs[k], zs[k] * 2
        ob = both.estimate(snap(zp, zv, t), t)
        op = permuted.estimate(snap(zp[perm], zv[perm], t), t)
        both.commanded(np.arange(3), a[k], t)
        permuted.commanded(np.arange(3), a[k][perm], t)
        for i in range(3):
            oi = alone[i].estimate(snap(zp[i:i + 1], zv[i:i + 1], t), t)
            alone[i].commanded([0], a[k][i:i + 1], t)
            np.testing.assert_allclose(ob.v3[i], oi.v3[0], atol=1e-12)
        np.testing.assert_allclose(op.v3, ob.v3[perm], atol=1e-12)


def test_vehicles_without_telemetry_pass_through_and_start_later():
    f = KalmanStates(2)
    p = np.array([[1.0, 2.0, 3.0], [np.nan, np.nan, np.nan]])
    v = np.zeros((2, 3))
    out = f.estimate(snap(p, v, 0.0), 0.0)
    np.testing.assert_allclose(out.p3[0], p[0])
    assert np.all(np.isnan(out.p3[1])) and np.all(np.isnan(out.sigma_p3[1]))
    f.commanded([0, 1], np.zeros((2, 3)), 0.0)
    p[1] = [5.0, 5.0, 5.0]
    out = f.estimate(snap(p, v, [0.0, 0.05]), 0.05)
    np.testing.assert_allclose(out.p3[1], [5.0, 5.0, 5.0])
    # stale telemetry (same pos_t) is not used twice; the state is still brought to now
    out2 = f.estimate(snap(p, v, [0.0, 0.05]), 0.10)
    np.testing.assert_allclose(out2.p3, out.p3, atol=1e-9)


def test_factory_and_raw():
    assert isinstance(make_state_filter("raw", 3), RawTelemetry)
    k = make_state_filter("kalman", 3, "px4-default")
    assert isinstance(k, KalmanStates) and k.params.model == EstimateErrorModel.px4_default()
    s = snap(np.zeros((2, 3)), np.zeros((2, 3)), 0.0)
    assert RawTelemetry().estimate(s, 0.0) is s
    with pytest.raises(KeyError):
        EstimateErrorModel.named("unknown")


def test_telemetry_states_place_the_ground_truth_in_the_mission_frame():
    """A simulator's truth (lat, lon, alt, NED velocity) becomes mission ENU about the reference,
    extrapolated to the read time; vehicles without truth get NaN rows; no reference, no truth."""
    from types import SimpleNamespace

    from fleetctl.link import frames
    from fleetctl.link.frames import GeoPoint

    ref = GeoPoint(47.3977432, 8.5455942, 489.0)
    lat, lon, _ = frames.ned_to_geo(ref, np.array([10.0, -4.0, 0.0]))
    k1, k2 = (0, 1), (0, 2)
    vs = {k1: SimpleNamespace(pos_ned=(10.0, -4.0, -5.0), vel_ned=(1.0, 0.0, 0.0), heartbeat_t=0.0, pos_t=1.0,
                              last_rx_t=1.0, truth_geo=(float(lat), float(lon), 494.0), truth_vel_ned=(1.0, 2.0, 0.0),
                              truth_t=1.0),
          k2: SimpleNamespace(pos_ned=(0.0, 0.0, -5.0), vel_ned=(0.0, 0.0, 0.0), heartbeat_t=0.0, pos_t=1.0,
                              last_rx_t=1.0, truth_geo=None, truth_vel_ned=None, truth_t=-np.inf)}
    link = SimpleNamespace(vehicles=vs)
    st = TelemetryStates(link, [k1, k2], np.zeros((2, 3)), ref)
    s = st.read(1.1)
    np.testing.assert_allclose(s.p3_true[0], [-4.0 + 0.2, 10.0 + 0.1, 5.0], atol=1e-3)
    np.testing.assert_allclose(s.v3_true[0], [2.0, 1.0, 0.0])
    assert np.all(np.isnan(s.p3_true[1]))
    assert TelemetryStates(link, [k1, k2], np.zeros((2, 3)), None).read(1.1).p3_true is None
    assert TelemetryStates(link, [k2], np.zeros((1, 3)), ref).read(1.1).p3_true is None


def test_the_filters_error_model_and_the_mocks_estimator_share_pxs_measured_sigmas():
    """The outer loop's model of the autopilot's estimate error (ENU) and the mock's EKF2 error
    profiles (NED) come from the same PX4 SIH hovers: their σ per axis must agree, so that a
    change to one set of measurements cannot leave the other behind. (The τ differ on purpose:
    the filter's first-order fits vs the mock's pooled fits with a leak, each module says why.)"""
    from fleetctl.runtime.states import EstimateErrorModel
    from sitl_mock.physics.estimator import PROFILES

    ned_to_enu = [1, 0, 2]
    for name in ("tuned", "px4-default"):
        fl, mock = EstimateErrorModel.named(name), PROFILES[name]
        np.testing.assert_allclose(fl.pos_sigma, np.asarray(mock.pos_sigma)[ned_to_enu], err_msg=name)
        np.testing.assert_allclose(fl.vel_sigma, np.asarray(mock.vel_sigma)[ned_to_enu], err_msg=name)
