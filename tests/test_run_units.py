"""Units of the run loop: clocks, watchdog, geofence, removing lost vehicles, live view."""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from fleetctl.errors import MissionError
from fleetctl.mission import mission_from_dict
from fleetctl.mission.schema import Geofence
from fleetctl.runtime.clock import VehicleClock
from fleetctl.runtime.live import FleetView, LiveView
from fleetctl.runtime.safety import Watchdog, geofence_outside, subset_mission


def test_vehicle_clock_follows_observations_and_never_runs_back():
    c = VehicleClock(speed_hint=4.0, max_extrapolation=0.25)
    assert c.now() == 0.0 and not c.started
    w = 100.0
    for k in range(40):  # vehicle time runs at 3x wall
        c.observe(k * 0.15, wall=w + k * 0.05)
    assert c.speed == pytest.approx(3.0, rel=0.2)
    t = [c.now() for _ in range(5)]
    assert all(b >= a for a, b in zip(t, t[1:]))
    c.observe(1.0, wall=w + 10)  # an older time is ignored
    assert c.now() >= t[-1]
    # a frozen simulator freezes the clock (at most max_extrapolation ahead)
    assert c.now() <= 39 * 0.15 + 0.25 + 1e-9
    assert c.wall_timeout(0.3) == pytest.approx(0.3 / c.speed)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0, 10), min_size=3, max_size=30), st.floats(0.2, 3.0))
def test_watchdog_rule(ages, timeout):
    assume(all(abs(a - timeout) > 1e-6 for a in ages))
    n = len(ages)
    dog = Watchdog(n, timeout)
    now = 50.0
    rx = now - np.asarray(ages)
    hb = np.full(n, now - 0.1)
    lost = dog.update(now, rx, hb)
    assert set(lost) == {i for i, a in enumerate(ages) if a > timeout}
    assert dog.update(now + 100, rx, hb).size == n - len(lost)  # the rest goes later, once
    assert dog.update(now + 200, rx, hb).size == 0


def test_watchdog_heartbeat_rule():
    dog = Watchdog(3, 1.5)
    now = 20.0
    rx = np.array([now, now, now - 2.0])
    # telemetry fresh for 0 and 1; vehicle 1's heartbeat is 10.5 s old (> max(10, 3)), vehicle
    # 0's 4 s old (three lost 1 Hz heartbeats: packet loss, not a lost vehicle); 2 sends nothing
    hb = np.array([now - 4.0, now - 10.5, now - 2.0])
    assert list(dog.update(now, rx, hb)) == [1, 2]
    assert dog.reason(1, now, rx, hb) == "no HEARTBEAT for 10.50 s (limit 10 s)"
    assert dog.reason(2, now, rx, hb) == "no telemetry for 2.00 s (limit 1.5 s)"


def test_geofence_box_cylinder_zmax():
    p = np.array([[0, 0, 5], [11, 0, 5], [0, 0, 30], [3, 4, 5]], float)
    assert list(geofence_outside(Geofence(box=[(-10, 10), (-10, 10)]), p, 2)) == [1]
    assert list(geofence_outside(Geofence(box=[(-10, 10), (-10, 10)], z_max=20), p, 2)) == [1, 2]
    assert list(geofence_outside(Geofence(box=[(-10, 10), (-10, 10), (0, 10)]), p, 3)) == [1, 2]
    assert list(geofence_outside(Geofence(cylinder_center=[0, 0], cylinder_radius=4.9), p, 2)) == [1, 3]
    assert geofence_outside(None, p, 2).size == 0


def _digraph(n=4):
    return {"name": "g", "law": "consensus-digraph", "dim": 2, "duration": 1,
            "agents": {"count": n, "mass": [1.0, 2.0, 3.0, 4.0][:n]},
            "graph": {"edges": [[1, 2], [2, 3], [3, 4], [4, 1], [1, 3]], "weights": [1, 2, 3, 4, 5]},
            "leader": {"position": [0, 0], "velocity": [1, 0], "informed": [2, 4], "gain": [0.5, 0.7]}}


def test_subset_mission_renumbers_graph_and_leader():
    m = mission_from_dict(_digraph())
    sub = subset_mission(m, np.array([0, 2, 3]))  # agent 2 lost
    assert sub.n_agents == 3
    assert list(sub.mass) == [1.0, 3.0, 4.0]
    assert [list(e) for e in sub.model.graph.edges] == [[2, 3], [3, 1], [1, 2]]
    assert sub.model.graph.weights == [3, 4, 5]
    assert sub.model.leader.informed == [3] and sub.model.leader.gain == [0.7]
    with pytest.raises(MissionError, match="sees the leader"):
        subset_mission(m, np.array([0, 2]))  # 2 and 4 lost: nobody informed


def test_live_view_plain_and_rich():
    v = FleetView(t=1.5, phase="flying", sysid=[1, 2], mode=["OFFBOARD", "HOLD"], armed=[True, False],
                  p=np.array([[0, 0, 5.0], [1, 2, 5.0]]), speed=np.array([0.1, 0.2]), u_ratio=np.array([0.5, np.nan]),
                  neighbours=np.array([1, 1]), age=np.array([0.02, 0.03]), loss=np.array([0.0, 0.2]),
                  alive=np.array([True, False]), connectivity="λ2=1.000", min_sep=1.0, rate_hz=20.0, jitter_ms=1.0)
    out = io.StringIO()
    lv = LiveView("plain", stream=out, plain_every_s=0.0).start()
    lv.update(v)
    line = out.getvalue()
    assert "[flying]" in line and "alive=1/2" in line and "min_sep=1.00m" in line and "loop=20.0Hz" in line
    out = io.StringIO()
    lv = LiveView("rich", stream=out).start()
    lv.update(v, force=True)
    lv.stop()
    text = out.getvalue()
    assert "OFFBOARD" in text and "HOLD" in text and "20.0" in text


def test_a_refusal_names_px4s_reason_not_its_log_file_notice():
    """PX4 SITL announces its log file (INFO, ``... .ulg``) at boot, when an early arm is
    refused: the refusal must name the newest other text (PX4's reason), or nothing, never the log file
    (a flight on real PX4 SIH printed "prearm checks failing: ./log/2026-12-24/03_20_50.ulg")."""
    from fleetctl.runtime.context import reason_text

    log = (10.0, 6, "[logger] ./log/2026-12-24/03_20_50.ulg")
    assert reason_text([log]) == ""
    assert reason_text([]) == ""
    warn = (9.5, 4, "Preflight Fail: ekf2 not ready")
    assert reason_text([warn, log]) == "Preflight Fail: ekf2 not ready"
    info = (11.0, 6, "Disarmed by auto preflight disarming")                   # PX4 sends it as INFO
    assert reason_text([warn, log, info]) == "Disarmed by auto preflight disarming"   # the newest
