"""PX4 ULogs through pyulog: the three real logs in ../shared/data/ulog replay; missing topics,
cut files and non-ULogs are handled (exit 0 with what is valid, or 2 with one clear line)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from fleetctl.errors import ReplayError
from fleetctl.logs.replay import replay
from fleetctl.logs.ulog import quat_to_rpy, read_ulog

ULOGS = Path(__file__).resolve().parents[2] / "shared" / "data" / "ulog"
FILES = ["sample.ulg", "sample_log_small.ulg", "sample_px4_events.ulg"]


@pytest.mark.parametrize("name", FILES)
def test_real_ulogs_replay(name, tmp_path):
    path = ULOGS / name
    res = replay(path, out=tmp_path, figures=False)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["source"]["kind"] == "ulog"
    (v,) = s["vehicles"]
    # every sample of vehicle_local_position with a valid estimate is a sample
    u = ULog(str(path), ["vehicle_local_position"])
    lp = u.data_list[0].data
    valid = (lp["xy_valid"] != 0) | (lp["z_valid"] != 0)
    assert v["samples"] == int(valid.sum()) > 100
    t = lp["timestamp"][valid] * 1e-6
    assert v["duration_s"] == pytest.approx(t[-1] - t[0])
    assert v["modes"], "vehicle_status gives the modes"
    assert v["path_length_m"] >= 0 and np.isfinite(v["max_speed_m_s"])
    # ENU: east = PX4 y, north = PX4 x, up = -z
    d = res.acc.tracks[v["sysid"]].pos.data
    np.testing.assert_allclose(d["p"][:, 2], -lp["z"][valid][: d.size], rtol=1e-6)
    np.testing.assert_allclose(d["p"][:, 0], lp["y"][valid][: d.size], rtol=1e-6)


def test_events_log_has_flight_modes_setpoints_and_motion():
    res = replay(ULOGS / "sample_px4_events.ulg", figures=False)
    s = res.summary
    (v,) = s["vehicles"]
    assert v["armed_ever"]
    assert "AUTO.TAKEOFF" in v["modes"] and "AUTO.RTL" in v["modes"]
    assert v["setpoints_received"] > 100 and s["ulog"]["setpoint_topic"] in ("trajectory_setpoint", "vehicle_local_position_setpoint")
    assert v["max_speed_m_s"] > 0.5 and v["path_length_m"] > 2.0
    assert s["ulog"]["missing_topics"] == []


def test_quaternion_to_euler_round_trip():
    rng = np.random.default_rng(0)
    rpy = np.stack([rng.uniform(-1.5, 1.5, 200), rng.uniform(-1.4, 1.4, 200), rng.uniform(-3, 3, 200)], 1)
    r, p, y = rpy.T / 2
    q = np.stack([np.cos(r) * np.cos(p) * np.cos(y) + np.sin(r) * np.sin(p) * np.sin(y),
                  np.sin(r) * np.cos(p) * np.cos(y) - np.cos(r) * np.sin(p) * np.sin(y),
                  np.cos(r) * np.sin(p) * np.cos(y) + np.sin(r) * np.cos(p) * np.sin(y),
                  np.cos(r) * np.cos(p) * np.sin(y) - np.sin(r) * np.sin(p) * np.cos(y)], 1)
    np.testing.assert_allclose(quat_to_rpy(q), rpy, atol=1e-9)


def test_ulog_with_missing_topics(tmp_path):
    # a ULog written (by pyulog) with only some topics, as a logger profile without positions would
    u = ULog(str(ULOGS / "sample_px4_events.ulg"), ["vehicle_status", "vehicle_attitude"])
    path = tmp_path / "no_position.ulg"
    u.write_ulog(str(path))
    res = replay(path, out=tmp_path / "o", figures=True)
    s = res.summary
    assert "vehicle_local_position" in s["ulog"]["missing_topics"]
    assert s["vehicles"][0]["samples"] == 0 and s["vehicles"][0]["modes"]
    assert "missing topics" in s["skipped"]["line"]
    # nothing at all: status gone too -> exit 2 with one line
    u = ULog(str(ULOGS / "sample_px4_events.ulg"), ["battery_status"])
    empty = tmp_path / "empty.ulg"
    u.write_ulog(str(empty))
    with pytest.raises(ReplayError, match="nothing usable"):
        replay(empty, figures=False)


def test_cut_ulog_replays_what_is_there(tmp_path):
    data = (ULOGS / "sample_px4_events.ulg").read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) // 2])
    full = replay(ULOGS / "sample_px4_events.ulg", figures=False).summary["vehicles"][0]
    half = replay(cut, figures=False).summary["vehicles"][0]
    assert 0 < half["samples"] < full["samples"]
    assert half["duration_s"] < full["duration_s"]


def test_not_a_ulog_is_one_clear_error(tmp_path):
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"ULog\x01\x12\x35" + bytes(range(256)) * 4)
    with pytest.raises(ReplayError) as e:
        replay(bad, figures=False)
    assert "bad.ulg" in str(e.value) and "\n" not in str(e.value)
    tel, info = read_ulog(ULOGS / "sample_log_small.ulg")
    assert info.validity["xy_valid_fraction"] == 0.0 and info.validity["z_valid_fraction"] == 1.0
