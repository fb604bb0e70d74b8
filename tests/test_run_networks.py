"""Several MAVLink networks: ``--connect NET=URL``, one mock process per network, one tlog per
network, replay telling the networks apart (issue: fleets past one MAVLink network).

The end-to-end test flies one 6-agent mission on two mock processes of 3 vehicles each with
the same system ids 1..3 (``python -m sitl_mock``, own ports), ``fleetctl run`` in a
subprocess with ``--connect a=px4-sitl:3@P --connect b=px4-sitl:3@Q``; then replays the run
directory and checks each replayed vehicle against the flown record by (network, sysid).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fleetctl.cli import app

from fleetctl.errors import LinkError
from fleetctl.link.base import VehicleKey
from fleetctl.link.mavlink import MavlinkFleetLink
from fleetctl.link.transport import parse_networks

HOME = (47.397742, 8.545594, 488.0)
SPEED = 3.0
POS = [[0, 0], [2.5, 0], [1.2, 2.0], [3.7, 2.0], [0, 4.0], [2.5, 4.0]]
MISSION = {
    "name": "flock6-networks", "law": "flocking", "dim": 2, "duration": 5.0,
    "agents": {"count": 6, "input_bound": 1.0, "sensing_radius": 4.0,
               "initial": {"position": POS, "velocity": [[0.1, 0.0]] * 6}},
    "hysteresis": 0.3,
    "flight": {"altitude": 2.5},
}


# ------------------------------------------------------------------ parsing
def test_networks_parse_names_offsets_and_the_unnamed_network():
    one = parse_networks(["px4-sitl:2", "udpin://0.0.0.0:14600"])
    assert len(one) == 1 and one[0].name == "" and [s.port for s in one[0].specs] == [14540, 14541, 14600]
    nets = parse_networks(["a=px4-sitl:3", "b=px4-sitl:3@14640", "c+1000=udpin://:15000"])
    assert [(n.name, n.offset) for n in nets] == [("a", 0), ("b", 254), ("c", 1000)]
    assert [s.port for s in nets[1].specs] == [14640, 14641, 14642]
    assert nets[2].specs[0].host == "0.0.0.0"


@pytest.mark.parametrize("values, words", [
    (["a=px4-sitl:2", "a=px4-sitl:2@14600"], ["network a given twice"]),
    (["a=foo://x:1"], ["network a", "unknown link form"]),
    (["a=px4-sitl:2", "px4-sitl:2@14600"], ["name its network"]),
    (["a=px4-sitl:255"], ["255 vehicles on network a", "at most 254"]),
    (["a=px4-sitl:2", "b+100=px4-sitl:2@14600"], ["networks a and b overlap"]),
    (["1a=px4-sitl:2"], ["bad network name"]),
])
def test_bad_network_values_are_one_line_errors(values, words):
    with pytest.raises(LinkError) as e:
        parse_networks(values)
    msg = str(e.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


def test_the_cli_refuses_bad_networks_with_one_line(tmp_path):
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump(MISSION))
    for bad, word in ((["--connect", "a=px4-sitl:2", "--connect", "a=px4-sitl:2@14600"], "given twice"),
                      (["--connect", "a=bogus://h:1"], "unknown link form"),
                      (["--connect", "a=px4-sitl:300"], "at most 254")):
        r = CliRunner().invoke(app, ["run", str(m), "--out", str(tmp_path / "o"), *bad])
        assert r.exit_code == 1  # a link error, as a bad URL without a network name
        err = r.output.strip()
        assert word in err and "Traceback" not in err and len(err.splitlines()) == 1, err
        assert not (tmp_path / "o").exists()  # refused before anything started


def test_link_names_vehicles_by_network_and_checks_the_network_rules():
    link = MavlinkFleetLink(["a=px4-sitl:2@14700", "b=px4-sitl:2@14800"])
    ka, kb = VehicleKey(0, 1), VehicleKey(2, 1)
    assert link.describe(ka) == "a:1" and link.describe(kb) == "b:1"
    assert link.vehicle_number(ka) == 1 and link.vehicle_number(kb) == 255
    assert link.label(kb) == "b:1"
    link.check_networks([ka, kb, VehicleKey(1, 2), VehicleKey(3, 2)])  # same sysids, other networks: fine
    with pytest.raises(LinkError, match="network a: two vehicles with system id 1"):
        link.check_networks([ka, VehicleKey(1, 1)])
    plain = MavlinkFleetLink(["px4-sitl:2@14700"])
    assert not plain.named_networks and plain.label(VehicleKey(1, 1)) == 1
    plain.check_networks([VehicleKey(0, 1), VehicleKey(1, 1)])  # one unnamed network: as before


# ------------------------------------------------------------------ replay merge
def test_network_tlogs_merge_in_time_order_with_fleet_wide_ids(tmp_path):
    from pymavlink.dialects.v20 import common as mavlink

    from fleetctl.logs.tlog import TlogWriter
    from fleetctl.logs.tlog_networks import NetworkLog, NetworkTlogReader

    t0 = 1.7e9
    for name, dt in (("a", 0.0), ("b", 0.005)):
        w = TlogWriter(tmp_path / f"flight.{name}.tlog").open()
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        for k in range(50):
            x = 10.0 if name == "b" else 0.0
            w.write(mavlink.MAVLink_local_position_ned_message(k * 10, x, float(k), 0, 0, 0, 0).pack(mav), t0 + k * 0.01 + dt)
        w.write(mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 1, 3527, 0, 0, 0, 0.5, 0, 0, 0, 0, 0, 0, 0).pack(mav), t0 + 1.0)
        w.close()
    r = NetworkTlogReader([NetworkLog("a", 0, tmp_path / "flight.a.tlog"), NetworkLog("b", 254, tmp_path / "flight.b.tlog")],
                          chunk_bytes=700)
    lp, sp, ts = [], [], []
    for b in r.batches():
        ts.append(b.ts_us)
        if "LOCAL_POSITION_NED" in b.messages:
            lp.append(b.messages["LOCAL_POSITION_NED"])
        if "SET_POSITION_TARGET_LOCAL_NED" in b.messages:
            sp.append(b.messages["SET_POSITION_TARGET_LOCAL_NED"])
    lp = np.concatenate(lp)
    assert lp.size == 100 and (np.diff(np.concatenate(ts)) >= 0).all() and (np.diff(lp["t"]) >= 0).all()
    assert set(lp["sysid"].tolist()) == {1, 255}
    assert (lp["x"][lp["sysid"] == 255] == 10.0).all() and (lp["x"][lp["sysid"] == 1] == 0.0).all()
    assert sorted(np.concatenate(sp)["target_system"].tolist()) == [1, 255]


# ------------------------------------------------------------------ end to end
def _start_network(n, spawn):
    from fleetctl.runtime.mockproc import start_mock

    return start_mock(n, spawn, speed=SPEED, home=HOME, params={"COM_OF_LOSS_T": 1.0},
                      extra_args=["--estimator", "ideal"], sysid_wrap=254)


def test_two_networks_with_the_same_sysids_fly_one_mission_and_replay_apart(tmp_path):
    from fleetctl.logs.replay import replay

    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump(MISSION))
    spawn = [(x, y, 0.0) for x, y in POS]
    mocks = []
    try:
        mocks.append(_start_network(3, spawn[:3]))
        mocks.append(_start_network(3, spawn[3:]))
        base = [int(p.urls[0].rsplit(":", 1)[1]) for p in mocks]
        out = tmp_path / "run"
        cmd = [sys.executable, "-m", "fleetctl", "run", str(m), "--out", str(out), "--live", "plain",
               "--clock", "vehicle", "--speed", str(SPEED), "--origin", ",".join(map(str, HOME)), "--wait", "30",
               "--force", "--no-figures",
               "--connect", f"a=px4-sitl:3@{base[0]}", "--connect", f"b=px4-sitl:3@{base[1]}"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    finally:
        for p in mocks:
            p.stop()
    assert (out / "flight.a.tlog").stat().st_size > 0 and (out / "flight.b.tlog").stat().st_size > 0
    assert not (out / "flight.tlog").exists()
    lines = [json.loads(x) for x in (out / "record.jsonl").read_text().splitlines()]
    hdr = lines[0]
    assert [(n["name"], n["offset"], n["tlog"]) for n in hdr["networks"]] == [("a", 0, "flight.a.tlog"),
                                                                              ("b", 254, "flight.b.tlog")]
    assert [(v["network"], v["sysid"], v["vehicle"]) for v in hdr["vehicles"]] == [
        ("a", 1, 1), ("a", 2, 2), ("a", 3, 3), ("b", 1, 255), ("b", 2, 256), ("b", 3, 257)]
    summ = json.loads((out / "summary.json").read_text())
    assert summ["exit"] == "success" and summ["edges_lost"] == 0
    assert [(x["network"], x["sysid"]) for x in summ["links"]] == [(v["network"], v["sysid"]) for v in hdr["vehicles"]]
    ticks = [x for x in lines if x.get("kind") == "tick"]
    flown = np.array(ticks[len(ticks) // 2]["p"])  # (6, 2) mid-flight, agent order
    t_mid = ticks[len(ticks) // 2]["t"]

    res = replay(out, figures=False)
    s = res.summary
    assert s["n_vehicles"] == 6 and [n["name"] for n in s["networks"]] == ["a", "b"]
    assert [(v["network"], v["sysid"], v["vehicle"]) for v in s["vehicles"]] == [
        (v["network"], v["sysid"], v["vehicle"]) for v in hdr["vehicles"]]
    assert all(v["samples"] > 50 and v["setpoints_received"] > 20 for v in s["vehicles"])
    # each replayed vehicle is where its own agent flew, not where the same sysid on the other
    # network was (they are 2 m or more apart): the networks are told apart
    for k, vid in enumerate(res.sysids):
        # the closest replayed point to the agent's flown mid-flight position is within 0.3 m;
        # the vehicle with the same sysid on the other network never comes that close
        d = res.acc.tracks[vid].pos.data["p"][:, :2]
        other = res.acc.tracks[res.sysids[(k + 3) % 6]].pos.data["p"][:, :2]
        assert np.min(np.linalg.norm(d - flown[k], axis=1)) < 0.3, (k, vid, t_mid)
        assert np.min(np.linalg.norm(other - flown[k], axis=1)) > 0.3, (k, vid, t_mid)


def test_the_mock_numbers_one_network_of_up_to_254_vehicles_uniquely():
    from sitl_mock import MockConfig
    from sitl_mock.fleet import ConfigError

    from fleetctl.runtime.mockproc import split_networks

    assert [MockConfig(n_quads=250).sysid(i) for i in (0, 239, 240, 249)] == [1, 240, 1, 10]  # default: as before
    cfg = MockConfig(n_quads=250, sysid_wrap=254)
    cfg.validate()
    assert len({cfg.sysid(i) for i in range(250)}) == 250
    with pytest.raises(ConfigError, match="sysid_wrap"):
        MockConfig(n_quads=3, sysid_wrap=255).validate()
    assert split_networks(500, 2) == [250, 250] and split_networks(7, 3) == [3, 2, 2]
