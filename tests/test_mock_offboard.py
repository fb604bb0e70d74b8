"""Offboard rules and commander behaviour, as PX4: over real UDP with a pymavlink ground station.

- switching to Offboard is rejected (TEMPORARILY_REJECTED) without a setpoint stream, accepted
  with one; after COM_OF_LOSS_T without setpoints the vehicle leaves Offboard and does
  COM_OBL_RC_ACT (Hold by default, Land when set so over PARAM_SET);
- setpoint checking: FORCE, NaN in a used field, absurd values rejected and counted; wrong
  target ignored; speed limited by MPC_XY_VEL_MAX; acceleration-only setpoints fly;
- takeoff to MIS_TAKEOFF_ALT, land and auto-disarm.
"""

import threading
import time

import numpy as np
import pytest

from sitl_mock import MockConfig, MockFleet
from sitl_mock.testing import GroundStation

NAN = float("nan")


class Streamer:
    """Sends one setpoint function at ~20 Hz wall from a thread until stopped; ``clock`` (e.g.
    the fleet's sim time) is read after each send into ``last_sent``."""

    def __init__(self, gs: GroundStation, send, clock=None):
        self.gs, self.send, self.clock = gs, send, clock
        self.last_sent = None
        self._stop = threading.Event()
        self.th = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            self.send(self.gs)
            if self.clock is not None:
                self.last_sent = self.clock()
            time.sleep(0.05)

    def __enter__(self):
        self.th.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self.th.join(2)


def wait_for(pred, timeout=20.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out: {what}")


def takeoff(fleet, gs, i):
    assert gs.wait_heartbeat() is not None
    assert gs.command(400, 1).result == 0
    assert gs.command(22, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == 0
    wait_for(lambda: fleet.truth(i)["mode"] == "HOLD" and not fleet.truth(i)["landed"], 30, "takeoff")
    z = fleet.truth(i)["local_position_ned"][2]
    assert -2.8 < z < -2.2  # MIS_TAKEOFF_ALT = 2.5 m


@pytest.fixture(scope="module")
def fleet():
    cfg = MockConfig(estimator="ideal", n_quads=2, spawn_enu=[(0, 0, 0), (5, 0, 0)], speed=2.0,
                     params={"COM_OF_LOSS_T": 1.0}).with_free_ports()
    with MockFleet(cfg) as f:
        yield f


def test_offboard_switch_needs_stream_and_loss_triggers_hold(fleet):
    with GroundStation(fleet.api_port(0), target=1) as gs:
        takeoff(fleet, gs, 0)
        ack = gs.set_mode(6)
        assert ack.result == 1  # TEMPORARILY_REJECTED: no setpoint stream
        assert fleet.truth(0)["mode"] == "HOLD"
        with Streamer(gs, lambda g: g.velocity_ned(1.0, 0.0, 0.0, 0.0), clock=lambda: fleet.sim_time) as st:
            time.sleep(0.3)
            assert gs.set_mode(6).result == 0
            wait_for(lambda: fleet.truth(0)["velocity_ned"][0] > 0.8, 15, "flying north at ~1 m/s")
            assert fleet.truth(0)["mode"] == "OFFBOARD"
            hb = gs.recv("HEARTBEAT", cond=lambda m: (m.custom_mode >> 16) & 0xFF == 6)
            assert hb is not None and hb.base_mode & 128  # armed, main mode OFFBOARD
        # timed from the last setpoint sent, not from the stream's stop: on a loaded machine the
        # streamer thread can miss its period before the stop (CI of 331f8fa: 0.83 s from the stop)
        t_stop = st.last_sent
        wait_for(lambda: fleet.truth(0)["mode"] != "OFFBOARD", 10, "offboard loss")
        t_lost = fleet.sim_time
        assert 0.9 <= t_lost - t_stop <= 1.6  # COM_OF_LOSS_T = 1 s (sim), +- one stream period
        tr = fleet.truth(0)
        # as PX4 SIH does (COM_OBL_RC_ACT 0): Position mode, "Failsafe activated" (CRITICAL),
        # base_mode 209 (armed, manual input, stabilised, custom); and it holds
        assert tr["mode"] == "POSCTL" and tr["failsafe"] and tr["armed"]
        st = gs.recv("STATUSTEXT", cond=lambda m: m.text.startswith("Failsafe activated"))
        assert st is not None and st.severity == 2
        hb = gs.recv("HEARTBEAT")
        assert hb.system_status == 5  # CRITICAL while in failsafe
        assert (hb.custom_mode >> 16) & 0xFF == 3 and hb.base_mode == 209
        # Hold really holds: the vehicle brakes and stays near where it was
        p0 = fleet.truth(0)["position_ned"].copy()
        fleet.wait_sim_time(fleet.sim_time + 4.0)
        p1 = fleet.truth(0)["position_ned"]
        assert np.linalg.norm(p1[:2] - p0[:2]) < 3.0 and np.linalg.norm(fleet.truth(0)["velocity_ned"]) < 0.3


def test_offboard_loss_action_land_set_over_param_protocol(fleet):
    with GroundStation(fleet.api_port(1), target=2) as gs:
        assert gs.wait_heartbeat() is not None
        gs.mav.param_set_send(2, 1, b"COM_OBL_RC_ACT", np.frombuffer(np.int32(4).tobytes(), np.float32)[0], 6)
        assert gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OBL_RC_ACT") is not None
        takeoff(fleet, gs, 1)
        with Streamer(gs, lambda g: g.velocity_ned(0.0, 0.5, 0.0, 0.0)):
            time.sleep(0.3)
            assert gs.set_mode(6).result == 0
            wait_for(lambda: fleet.truth(1)["velocity_ned"][1] > 0.4, 15, "flying east")
        wait_for(lambda: fleet.truth(1)["mode"] == "LAND", 10, "failsafe Land")
        wait_for(lambda: fleet.truth(1)["landed"], 30, "touchdown")
        wait_for(lambda: not fleet.truth(1)["armed"], 15, "auto-disarm after landing")


def test_setpoint_checks_and_limits():
    cfg = MockConfig(estimator="ideal", n_quads=1, speed=2.0, params={"MPC_XY_VEL_MAX": 3.0}).with_free_ports()
    with MockFleet(cfg) as f, GroundStation(f.api_port(0)) as gs:
        takeoff(f, gs, 0)
        n0 = f.truth(0)["setpoints_received"]
        # FORCE bit, NaN in a used field, absurd speed, unknown frame: rejected and counted
        gs.mav.set_position_target_local_ned_send(0, 1, 1, 1, 2503 | 512, NAN, NAN, NAN, 1, 0, 0, NAN, NAN, NAN, 0, 0)
        gs.mav.set_position_target_local_ned_send(0, 1, 1, 1, 2503, NAN, NAN, NAN, NAN, 0, 0, NAN, NAN, NAN, 0, 0)
        gs.mav.set_position_target_local_ned_send(0, 1, 1, 1, 2503, NAN, NAN, NAN, 1e6, 0, 0, NAN, NAN, NAN, 0, 0)
        gs.mav.set_position_target_local_ned_send(0, 1, 1, 7, 2503, NAN, NAN, NAN, 1, 0, 0, NAN, NAN, NAN, 0, 0)
        # wrong target: not ours, ignored
        gs.mav.set_position_target_local_ned_send(0, 9, 1, 1, 2503, NAN, NAN, NAN, 1, 0, 0, NAN, NAN, NAN, 0, 0)
        # the wrong-target message is sent last, so wait for it too: under load the
        # four rejections can be counted before the fifth datagram is read
        wait_for(lambda: f.truth(0)["rejected_setpoints"] == 4, 5, "4 rejected setpoints")
        wait_for(lambda: f.truth(0)["ignored_other_target"] >= 1, 5, "wrong-target setpoint ignored")
        assert f.truth(0)["rejected_setpoints"] == 4
        assert f.truth(0)["setpoints_received"] == n0
        assert gs.set_mode(6).result == 1  # none of them counts as a stream
        # a 20 m/s request is limited by MPC_XY_VEL_MAX = 3 m/s
        with Streamer(gs, lambda g: g.velocity_ned(20.0, 0.0, 0.0, 0.0)):
            time.sleep(0.3)
            assert gs.set_mode(6).result == 0
            f.wait_sim_time(f.sim_time + 4.0)
            v = f.truth(0)["velocity_ned"]
            assert 2.0 < v[0] <= 3.05  # PX4-like loop settles a bit below the limit
        # acceleration-only setpoints (MAVSDK mask 3135): -1 m/s^2 north reverses the motion
        with Streamer(gs, lambda g: g.accel_ned(-1.0, 0.0, 0.0)):
            t0, v0 = f.sim_time, f.truth(0)["velocity_ned"][0]
            f.wait_sim_time(t0 + 3.0)
            v1 = f.truth(0)["velocity_ned"][0]
            assert -3.6 < v1 - v0 < -2.0
            assert abs(f.truth(0)["velocity_ned"][2]) < 0.5  # zero vertical acc = hover
        # position setpoint in the vehicle's local frame
        target = f.truth(0)["local_position_ned"] + np.array([0.0, 2.0, -0.5])
        with Streamer(gs, lambda g: g.position_ned(*target)):
            f.wait_sim_time(f.sim_time + 6.0)
            p = f.truth(0)["local_position_ned"]
            assert np.linalg.norm(p - target) < 0.6


def test_arming_rules_and_return():
    cfg = MockConfig(estimator="ideal", n_quads=1, speed=3.0, params={"RTL_RETURN_ALT": 3.0}).with_free_ports()
    with MockFleet(cfg) as f, GroundStation(f.api_port(0)) as gs:
        assert gs.wait_heartbeat() is not None
        assert gs.set_mode(6).result == 1      # offboard needs a stream, armed or not
        assert gs.command(400, 0).result == 0  # disarm when disarmed: accepted (no-op)
        takeoff(f, gs, 0)
        assert gs.command(400, 0).result == 2  # disarm in the air: DENIED without force
        with Streamer(gs, lambda g: g.velocity_ned(2.0, 2.0, 0.0, 0.0)):
            time.sleep(0.3)
            assert gs.set_mode(6).result == 0
            f.wait_sim_time(f.sim_time + 2.0)
        assert gs.command(20).result == 0      # RETURN_TO_LAUNCH
        assert f.truth(0)["mode"] == "RTL"
        wait_for(lambda: f.truth(0)["landed"] and not f.truth(0)["armed"], 60, "returned and landed")
        p = f.truth(0)["local_position_ned"]
        assert np.hypot(p[0], p[1]) < 1.5


PREARM = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK


def test_prearm_bit_says_whether_the_vehicle_can_arm_in_its_mode():
    """SYS_STATUS over real MAVLink: the prearm bit is in ``health`` only (never in ``present``,
    as PX4 sends it) and set exactly when a plain ARM would be accepted in the current mode: in
    Hold yes; in Land no (ARM DENIED); in Offboard only while a setpoint stream runs, so a
    vehicle left disarmed in Offboard (PX4 after an offboard-loss landing) reports it clear."""
    cfg = MockConfig(estimator="ideal", n_quads=1, speed=2.0).with_free_ports()

    def bit():
        gs.drain()
        m = gs.recv("SYS_STATUS", timeout=5.0)
        assert not m.onboard_control_sensors_present & PREARM
        return bool(m.onboard_control_sensors_health & PREARM)

    with MockFleet(cfg) as f, GroundStation(f.api_port(0)) as gs:
        assert gs.wait_heartbeat() is not None
        assert gs.command(511, 1, 100000).result == 0   # SYS_STATUS at 10 Hz
        assert f.truth(0)["mode"] == "HOLD" and bit() is True
        assert gs.set_mode(4, 6).result == 0             # Land, on the ground, disarmed
        assert bit() is False
        assert gs.command(400, 1).result == 2            # DENIED, as the bit said
        assert gs.set_mode(4, 3).result == 0 and bit() is True
        with Streamer(gs, lambda g: g.velocity_ned(0.0, 0.0, 0.0, 0.0)):
            time.sleep(0.3)
            assert gs.set_mode(6).result == 0 and bit() is True
        time.sleep(0.6 / cfg.speed + 0.2)                # the stream is older than 0.5 s
        assert f.truth(0)["mode"] == "OFFBOARD" and not f.truth(0)["armed"]
        assert bit() is False
        assert gs.command(400, 1).result == 2


def test_rover_follows_offboard_velocity_and_refuses_takeoff():
    cfg = MockConfig(estimator="ideal", n_quads=0, n_rovers=1, speed=2.0).with_free_ports()
    with MockFleet(cfg) as f, GroundStation(f.api_port(0)) as gs:
        hb = gs.wait_heartbeat()
        assert hb is not None and hb.type == 10  # MAV_TYPE_GROUND_ROVER
        assert gs.command(22).result == 2  # DENIED: rovers do not take off
        assert gs.command(400, 1).result == 0
        with Streamer(gs, lambda g: g.velocity_ned(0.0, 1.0, 0.0, 0.0)):
            time.sleep(0.3)
            assert gs.set_mode(6).result == 0
            p0 = f.truth(0)["local_position_ned"].copy()
            f.wait_sim_time(f.sim_time + 4.0)
            p1 = f.truth(0)["local_position_ned"]
        assert p1[1] - p0[1] > 2.5 and abs(p1[2]) < 1e-9  # east on the ground
        assert 0.8 < f.truth(0)["velocity_ned"][1] < 1.2


def test_do_reposition_flies_to_the_point_at_the_requested_speed():
    from sitl_mock.endpoint.geo import reproject
    cfg = MockConfig(estimator="ideal", n_quads=1, speed=3.0).with_free_ports()
    with MockFleet(cfg) as f, GroundStation(f.api_port(0)) as gs:
        assert gs.wait_heartbeat() is not None
        lat, lon, alt = reproject(np.array([[12.0, -5.0, -4.0]]), cfg.home)  # 12 m N, 5 m W, 4 m up
        gs.mav.command_int_send(1, 1, 5, 192, 0, 0, 3.0, 0, 0, NAN, int(lat[0] * 1e7), int(lon[0] * 1e7), float(alt[0]))
        assert gs.recv("COMMAND_ACK", cond=lambda m: m.command == 192).result == 2  # on the ground
        takeoff(f, gs, 0)
        gs.mav.command_int_send(1, 1, 5, 192, 0, 0, 3.0, 0, 0, NAN, int(lat[0] * 1e7), int(lon[0] * 1e7), float(alt[0]))
        assert gs.recv("COMMAND_ACK", cond=lambda m: m.command == 192).result == 0
        vmax = 0.0
        end = f.sim_time + 12.0
        while f.sim_time < end:
            tr = f.truth(0)
            vmax = max(vmax, float(np.hypot(*tr["velocity_ned"][:2])))
            time.sleep(0.05)
        assert tr["mode"] == "HOLD"
        assert np.linalg.norm(tr["position_ned"] - np.array([12.0, -5.0, -4.0])) < 0.5
        assert 2.0 < vmax < 3.4  # flew at about the requested 3 m/s, not at MPC_XY_VEL_MAX


def test_auto_disarm_without_takeoff_and_forced_disarm_in_the_air():
    cfg = MockConfig(estimator="ideal", n_quads=1, speed=2.0, params={"COM_DISARM_PRFLT": 1.0}).with_free_ports()
    with MockFleet(cfg) as f, GroundStation(f.api_port(0)) as gs:
        assert gs.wait_heartbeat() is not None
        assert gs.command(400, 1).result == 0
        t0 = f.sim_time
        wait_for(lambda: not f.truth(0)["armed"], 10, "auto-disarm (COM_DISARM_PRFLT)")
        assert 0.9 < f.sim_time - t0 < 2.0
        takeoff(f, gs, 0)
        assert gs.command(400, 0, 21196).result == 0  # forced disarm in the air: motors off
        wait_for(lambda: f.truth(0)["landed"], 10, "fall to the ground")
        assert not f.truth(0)["armed"]


def test_statustext_says_what_px4_sitl_says_over_a_flight():
    """Arm, take off, Offboard, Hold, Land, auto-disarm: the STATUSTEXT sequence PX4 SITL sent in
    its tlogs (24 Dec), heard on the GCS link: no text for the commanded mode changes (PX4 sends
    none; the mock used to say "<Mode> mode"), "Takeoff detected" once airborne, "Landing at
    current position" on Land, "Landing detected" at touchdown, "Disarmed by landing" after it."""
    cfg = MockConfig(estimator="ideal", n_quads=1, speed=2.0, params={"COM_DISARM_LAND": 1.0}).with_free_ports()
    with MockFleet(cfg) as f, GroundStation(cfg.gcs_port) as mon, GroundStation(f.api_port(0)) as gs:
        takeoff(f, gs, 0)
        with Streamer(gs, lambda g: g.velocity_ned(0.0, 0.0, 0.0, 0.0)):
            time.sleep(0.3)
            assert gs.set_mode(6).result == 0
            wait_for(lambda: f.truth(0)["mode"] == "OFFBOARD", 5, "Offboard")
            assert gs.set_mode(4, 3).result == 0                      # AUTO.LOITER (Hold)
            wait_for(lambda: f.truth(0)["mode"] == "HOLD", 5, "Hold")
        assert gs.command(21).result == 0                              # NAV_LAND
        wait_for(lambda: not f.truth(0)["armed"], 40, "landed and auto-disarmed")
        time.sleep(0.3)
        texts = []
        while (m := mon.recv("STATUSTEXT", timeout=0.5)) is not None:
            texts.append(m.text)
    assert texts == ["Armed by external command", "Takeoff detected", "Landing at current position",
                     "Landing detected", "Disarmed by landing"], texts
