"""PX4 protocol facts of the mock, checked over real UDP with a pymavlink ground station.

Addressing and HEARTBEAT encoding, COMMAND_ACK for everything (UNSUPPORTED otherwise),
REQUEST_MESSAGE / SET_MESSAGE_INTERVAL, the PARAM protocol, local vs global frames, the
simulated clock at --speed K.
"""

import math
import socket
import time

import numpy as np
import pytest

from sitl_mock import MockConfig, MockFleet
from sitl_mock.testing import GroundStation

HOLD_CUSTOM = (4 << 16) | (3 << 24)


@pytest.fixture
def fleet2():
    cfg = MockConfig(estimator="ideal", n_quads=2, spawn_enu=[(0, 0, 0), (10, 0, 0)], speed=2.0).with_free_ports()
    with MockFleet(cfg) as f:
        yield f


def test_addressing_heartbeat_and_gcs_link(fleet2):
    cfg = fleet2.cfg
    for i in range(2):
        with GroundStation(cfg.api_port(i), target=1 + i) as gs:
            hb = gs.wait_heartbeat()
            assert hb is not None
            assert hb.get_srcSystem() == 1 + i and hb.get_srcComponent() == 1
            assert hb.type == 2 and hb.autopilot == 12  # quadrotor, PX4
            assert hb.base_mode & 1 and not hb.base_mode & 128  # custom mode on, disarmed
            assert hb.custom_mode == HOLD_CUSTOM and hb.system_status == 3
            # the vehicle sends from its PX4 local port
            m = gs.recv("ATTITUDE")
            assert m is not None
            assert {a[1] for a in gs.conn.clients} == {cfg.local_base_port + i}
    # GCS link: every vehicle sends to the one GCS port from gcs_local_base_port + i
    with GroundStation(cfg.gcs_port, target=2) as gcs:
        hb = gcs.wait_heartbeat()
        assert hb is not None
        assert {a[1] for a in gcs.conn.clients} <= {cfg.gcs_local_base_port, cfg.gcs_local_base_port + 1}
        assert cfg.gcs_local_base_port + 1 in {a[1] for a in gcs.conn.clients}


def test_every_command_is_acked_and_requests_work(fleet2):
    cfg = fleet2.cfg
    with GroundStation(cfg.api_port(0)) as gs:
        assert gs.wait_heartbeat()
        ack = gs.command(31000)  # not a command PX4 or the mock implements
        assert ack is not None and ack.result == 3  # UNSUPPORTED, never silence
        assert ack.target_system == 245 and ack.target_component == 190
        ack = gs.command(512, 148)  # REQUEST_MESSAGE AUTOPILOT_VERSION
        assert ack.result == 0
        av = gs.recv("AUTOPILOT_VERSION")
        assert av is not None and av.capabilities & 8192 and av.capabilities & 8  # MAVLINK2, COMMAND_INT
        assert gs.command(512, 242).result == 0
        home = gs.recv("HOME_POSITION")
        assert home is not None and abs(home.latitude * 1e-7 - cfg.home[0]) < 1e-6
        # SET_MESSAGE_INTERVAL: LOCAL_POSITION_NED 30 Hz -> 5 Hz (200000 us) on this link
        assert gs.command(511, 32, 200000).result == 0
        gs.recv("LOCAL_POSITION_NED")
        t0, count = None, 0
        while True:
            m = gs.recv("LOCAL_POSITION_NED")
            if t0 is None:
                t0 = m.time_boot_ms
                continue
            count += 1
            if m.time_boot_ms - t0 >= 2000:
                break
        rate = count / ((m.time_boot_ms - t0) / 1000.0)
        assert 4.0 <= rate <= 6.0
        assert gs.command(510, 32).result == 0  # GET_MESSAGE_INTERVAL
        mi = gs.recv("MESSAGE_INTERVAL", cond=lambda m: m.message_id == 32)
        assert mi is not None and mi.interval_us == 200000
        assert gs.command(511, 32, -1).result == 0  # off
        gs.mav.mission_request_list_send(1, 1)  # ground stations ask for the mission on connect
        mc = gs.recv("MISSION_COUNT")
        assert mc is not None and mc.count == 0 and mc.target_system == 245
        assert gs.command(511, 99999, 1000).result != 0  # unknown message: refused, but acked
        assert gs.command(511, 0, -1).result != 0  # HEARTBEAT cannot be silenced
        assert gs.wait_heartbeat(timeout=3) is not None
        # a command for another system is not ours: no ack
        gs.mav.command_long_send(77, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        assert gs.recv("COMMAND_ACK", timeout=1.0) is None
        # SET_MODE maps to DO_SET_MODE and is acknowledged as 176
        gs.mav.set_mode_send(1, 1, (4 << 16) | (3 << 24))
        ack = gs.recv("COMMAND_ACK", cond=lambda m: m.command == 176)
        assert ack is not None and ack.result == 0


def test_param_protocol(fleet2):
    cfg = fleet2.cfg
    with GroundStation(cfg.api_port(1), target=2) as gs:
        assert gs.wait_heartbeat()
        gs.mav.param_request_list_send(2, 1)
        seen = {}
        while True:
            m = gs.recv("PARAM_VALUE", timeout=3)
            if m is None:
                break
            seen[m.param_id] = m
            if len(seen) == m.param_count:
                break
        for name in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX",
                     "MPC_Z_VEL_MAX_UP", "MPC_ACC_HOR_MAX", "MPC_TILTMAX_AIR", "MAV_SYS_ID"):
            assert name in seen
        # INT32 travels bytewise (PX4): MAV_SYS_ID of vehicle 1 is 2
        raw = np.float32(seen["MAV_SYS_ID"].param_value).tobytes()
        assert seen["MAV_SYS_ID"].param_type == 6 and int.from_bytes(raw, "little", signed=True) == 2
        gs.mav.param_set_send(2, 1, b"MPC_XY_VEL_MAX", 3.5, 9)
        m = gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_XY_VEL_MAX")
        assert m is not None and abs(m.param_value - 3.5) < 1e-6
        assert abs(fleet2.quads.params.xy_vel_max[1] - 3.5) < 1e-9  # reaches the physics
        assert abs(fleet2.quads.params.xy_vel_max[0] - 12.0) < 1e-9  # other vehicle untouched
        gs.mav.param_request_read_send(2, 1, b"MIS_TAKEOFF_ALT", -1)
        m = gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert m is not None and abs(m.param_value - 2.5) < 1e-6


def test_local_frames_are_per_vehicle_and_global_is_common(fleet2):
    cfg = fleet2.cfg
    lp, gp = {}, {}
    for i in range(2):
        with GroundStation(cfg.api_port(i), target=1 + i) as gs:
            lp[i] = gs.recv("LOCAL_POSITION_NED")
            gp[i] = gs.recv("GLOBAL_POSITION_INT")
            home = gs.recv("HOME_POSITION", timeout=5)
            assert home is not None
            assert gs.command(512, 49).result == 0  # REQUEST_MESSAGE GPS_GLOBAL_ORIGIN
            origin = gs.recv("GPS_GLOBAL_ORIGIN")
            assert origin.latitude == home.latitude and origin.longitude == home.longitude
            gp[i, "origin"] = origin
    for i in range(2):  # each local frame starts at the vehicle's own origin
        assert math.hypot(lp[i].x, lp[i].y) < 0.05
    # ...while the global frame puts vehicle 1 ten metres east of vehicle 0
    dlon = (gp[1].lon - gp[0].lon) * 1e-7
    east = math.radians(dlon) * 6371000.0 * math.cos(math.radians(cfg.home[0]))
    assert abs(east - 10.0) < 0.05 and abs(gp[1].lat - gp[0].lat) < 5
    # and so do their origins (each LOCAL_POSITION_NED is relative to its own)
    dlon = (gp[1, "origin"].longitude - gp[0, "origin"].longitude) * 1e-7
    assert abs(math.radians(dlon) * 6371000.0 * math.cos(math.radians(cfg.home[0])) - 10.0) < 0.05


def test_speed_k_runs_vehicle_clock_k_times_faster():
    cfg = MockConfig(estimator="ideal", n_quads=1, speed=4.0).with_free_ports()
    with MockFleet(cfg) as f:
        with GroundStation(cfg.api_port(0)) as gs:
            a = gs.recv("ATTITUDE", timeout=5)
            w0 = time.monotonic()
            while time.monotonic() - w0 < 1.5:
                b = gs.recv("ATTITUDE", timeout=5)
            w1 = time.monotonic()
        ratio = (b.time_boot_ms - a.time_boot_ms) / 1000.0 / (w1 - w0)
        # paced to at most K x wall time; faster than real time even on a loaded 2-core machine
        assert 1.3 < ratio < 4.6
        assert f.sim_time >= b.time_boot_ms / 1000.0  # timestamps are on the sim clock


def test_config_rejects_bad_values_with_the_field_name():
    from sitl_mock import ConfigError
    for kw, field in ((dict(n_quads=-1), "n_quads"), (dict(loss=2.0), "loss"),
                      (dict(params={"NOPE": 1}), "params.NOPE"), (dict(speed=0), "speed"),
                      (dict(n_quads=2, spawn_enu=[(0, 0, 0)]), "spawn_enu"),
                      (dict(home=(100, 0, 0)), "home")):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            MockFleet(MockConfig(estimator="ideal", **kw))


def test_taken_port_is_reported_and_nothing_left_bound():
    cfg = MockConfig(estimator="ideal", n_quads=2).with_free_ports()
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", cfg.gcs_local_base_port + 1))
    try:
        f = MockFleet(cfg)
        with pytest.raises(OSError, match=str(cfg.gcs_local_base_port + 1)):
            f.start()
        # the API sockets opened before the failure were released
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", cfg.local_base_port))
        s.close()
    finally:
        blocker.close()


def test_api_link_streams_at_px4_onboard_rates_and_answers_timesync():
    cfg = MockConfig(estimator="ideal", n_quads=1, speed=1.0).with_free_ports()
    expected = {"ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "GLOBAL_POSITION_INT": 50,
                "HIGHRES_IMU": 50, "LOCAL_POSITION_NED": 30, "ODOMETRY": 30, "ALTITUDE": 10,
                "POSITION_TARGET_LOCAL_NED": 10}
    with MockFleet(cfg) as f, GroundStation(cfg.api_port(0)) as gs:
        assert gs.wait_heartbeat() is not None
        t0 = f.sim_time + 0.2
        t1 = t0 + 2.0
        f.wait_sim_time(t1 + 0.3)
        time.sleep(0.3)
        counts = dict.fromkeys(expected, 0)
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            m = gs.recv(list(expected), timeout=0.5)
            if m is None:
                break
            ts = m.time_boot_ms / 1e3 if hasattr(m, "time_boot_ms") else m.time_usec / 1e6
            if ts >= t1 + 0.2:
                break  # everything stamped inside the window has been read (in order)
            if t0 <= ts < t1:
                counts[m.get_type()] += 1
        for name, hz in expected.items():  # counted on message timestamps (sim time)
            assert abs(counts[name] / 2.0 - hz) <= max(0.1 * hz, 1.0), (name, counts[name])
        # TIMESYNC request (tc1 = 0) is answered with our ts1 and the vehicle's sim time in ns
        gs.mav.timesync_send(0, 987654321)
        r = gs.recv("TIMESYNC", cond=lambda m: m.ts1 == 987654321)
        assert r is not None and abs(r.tc1 / 1e9 - f.sim_time) < 1.0


def test_telemetry_noise_option_scatters_reported_position_only():
    cfg = MockConfig(estimator="ideal", n_quads=1, speed=2.0, noise_pos_m=0.05).with_free_ports()
    with MockFleet(cfg) as f, GroundStation(cfg.api_port(0)) as gs:
        assert gs.wait_heartbeat() is not None
        xs = []
        while len(xs) < 60:
            m = gs.recv("LOCAL_POSITION_NED")
            xs.append((m.x, m.y))
        sd = np.std(np.array(xs), axis=0)
        assert np.all((0.025 < sd) & (sd < 0.1))  # ~0.05 m as configured
        assert np.allclose(f.truth(0)["local_position_ned"][:2], 0.0)  # the vehicle itself is still


def test_stream_phases_are_per_vehicle_and_survive_a_rate_change():
    """PX4 starts each instance's streams at its boot, so a fleet's messages are not in step;
    SET_MESSAGE_INTERVAL keeps a running stream's phase (next = last send + new interval) and
    starts a stream that was off at once."""
    from sitl_mock.endpoint.telemetry import ONBOARD_RATES, Streams

    n = 200
    boot = np.random.default_rng(3).uniform(0.0, 0.1, n)
    st = Streams(n, ONBOARD_RATES, boot_s=boot)
    lpn = 1.0 / ONBOARD_RATES["LOCAL_POSITION_NED"]
    due = st.due["LOCAL_POSITION_NED"]
    assert np.all((due >= 0) & (due < lpn))
    # spread over the period (~30 % of the fleet in each 10 ms slot of the 33 ms), not all in one
    counts = np.bincount((due // 0.01).astype(int))
    assert counts.max() < 0.45 * n
    # in step without boot offsets (the old behaviour, kept for a single vehicle's tests)
    assert np.all(Streams(n, ONBOARD_RATES).due["LOCAL_POSITION_NED"] == 0.0)
    # a running stream: its next message one new interval after its last one
    t = 5.0
    rows = st.due_rows("LOCAL_POSITION_NED", 0.2, np.ones(n, bool))
    assert rows.size == n
    last = st.due["LOCAL_POSITION_NED"][7] - lpn
    st.set_interval(7, "LOCAL_POSITION_NED", 50_000, last + 0.01)  # 20 Hz
    assert st.due["LOCAL_POSITION_NED"][7] == pytest.approx(last + 0.05)
    # a new interval already overdue: at once
    st.set_interval(8, "LOCAL_POSITION_NED", 1_000, t)
    assert st.due["LOCAL_POSITION_NED"][8] == t
    # a stream that was off starts at once when switched on
    assert not np.isfinite(st.interval["HIL_STATE_QUATERNION"][9])
    st.set_interval(9, "HIL_STATE_QUATERNION", 50_000, t)
    assert st.due["HIL_STATE_QUATERNION"][9] == t
