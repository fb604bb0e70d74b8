"""Foxglove output: ``sim --export`` and ``replay --export`` MCAP files read back with the ``mcap``
reader, the live server read by a WebSocket client, the shipped layout, and the frame
conversions the channels use (map positions, attitudes).
"""

from __future__ import annotations

import json
import time
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import MISSIONS, REPO
from fleetctl.link import frames
from fleetctl.link.frames import GeoPoint
from fleetctl.mission import load_mission, mission_from_dict
from foxglove_client import WsClient, read_mcap

import foxglove  # noqa: E402,F401  (a dependency: a broken install fails here, never skips)

FLOCK = {
    "name": "flock4-fox", "law": "flocking", "dim": 2, "duration": 4.0,
    "agents": {"count": 4, "input_bound": [1.0, 1.5, 2.0, 1.0], "sensing_radius": 3.0, "mass": [1.0, 1.2, 0.8, 1.0],
               "initial": {"position": [[0, 0], [1.6, 0], [0, 1.6], [1.6, 1.6]],
                           "velocity": [[0.5, 0], [0, 0.3], [-0.2, 0], [0, 0]]}},
    "leader": {"position": [1, 1], "velocity": [0.3, 0.0], "informed": [1, 3]},
}
HOME = GeoPoint(47.397742, 8.545594, 488.0)


def _xyz(v):
    return np.array([v.x, v.y, v.z])


# ---------------------------------------------------------------------- frames
def test_mission_to_geo_inverts_the_projection_and_attitudes_rotate_body_axes():
    rng = np.random.default_rng(1)
    p = rng.uniform(-500, 500, (50, 3))
    lat, lon, alt = frames.mission_to_geo(HOME, p)
    back = frames.ned_to_enu(frames.geo_to_ned(HOME, lat, lon, alt))
    assert np.abs(back - p).max() < 1e-6
    rpy = rng.uniform([-0.5, -0.5, -np.pi], [0.5, 0.5, np.pi], (50, 3))
    q = frames.quaternion_frd_ned_to_flu_enu(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    for (r, pt, y), (qx, qy, qz, qw) in zip(rpy, q):
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(pt), np.sin(pt), np.cos(y), np.sin(y)
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        R_ned_frd = Rz @ Ry @ Rx
        Rq = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                       [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                       [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
        for b_frd, b_flu in (([1, 0, 0], [1, 0, 0]), ([0, 1, 0], [0, -1, 0]), ([0, 0, 1], [0, 0, -1])):
            want = frames.ned_to_enu(R_ned_frd @ np.array(b_frd, float))
            assert np.allclose(Rq @ np.array(b_flu, float), want, atol=1e-9)
    # yaw only: the same heading as yaw_ned_to_enu
    q = frames.quaternion_frd_ned_to_flu_enu(0.0, 0.0, 0.7)
    assert np.allclose(q, frames.quaternion_yaw_enu(frames.yaw_ned_to_enu(0.7)))
    assert np.allclose(frames.yaw_ned_to_enu(np.array([0.0, np.pi / 2])), [np.pi / 2, 0.0])


# ---------------------------------------------------------------------- sim --export
def test_sim_export_round_trip(tmp_path):
    from fleetctl.logs.foxglove import export_sim
    from fleetctl.sim import simulate

    m = load_mission(MISSIONS / "ex4_3_flocking_obstacles.yaml")
    res = simulate(m, duration=2.0, record_every=10)
    info = export_sim(res, tmp_path / "sim.mcap")
    d = read_mcap(tmp_path / "sim.mcap")
    T, N, n = res.p.shape
    assert info["frames"] == T
    z = float(m.model.flight.altitude)
    for k in range(N):
        poses = d[f"/vehicle/{k + 1}/pose"]
        fixes = d[f"/vehicle/{k + 1}/location"]
        ctl = d[f"/vehicle/{k + 1}/control"]
        assert len(poses) == len(fixes) == len(ctl) == T
        p = np.array([_xyz(x.pose.position) for _, x in poses])
        assert np.allclose(p[:, :2], res.p[:, k], atol=1e-12) and np.allclose(p[:, 2], z)
        lat, lon, alt = frames.mission_to_geo(frames.GeoPoint(*HOME.__dict__.values()), p)
        assert np.allclose([x.latitude for _, x in fixes], lat, atol=1e-12)
        assert np.allclose([x.longitude for _, x in fixes], lon, atol=1e-12)
        assert np.allclose([_xyz(x.velocity)[:2] for _, x in fixes], res.v[:, k], atol=1e-12)
        assert np.allclose([c["u"][:2] for _, c in ctl], res.u[:, k], atol=1e-9)
        assert all(c["u_bound"] == pytest.approx(m.input_bound[k]) for _, c in ctl)
        assert [t for t, _ in poses] == [round(t * 1e9) for t in res.t]
        assert d["_metadata_"][f"/vehicle/{k + 1}/pose"]["agent"] == str(k + 1)
    scenes = d["/fleet/scene"]
    assert len(scenes) == T
    # the graph: the law's topology, each undirected pair once, two points per pair
    for j, edges in ((0, res.edges_initial), (T - 1, res.edges_final)):
        fleet = next(e for e in scenes[j][1].entities if e.id == "fleet")
        pairs = {(min(a, b), max(a, b)) for a, b in zip(*edges)}
        assert len(fleet.lines[0].points) == 2 * len(pairs)
        assert len(fleet.spheres) == N
    obst = [e for _, s in scenes for e in s.entities if e.id == "obstacles"]
    assert len(obst) == 1 and len(obst[0].spheres) == len(m.model.obstacles)
    met = d["/fleet/metrics"]
    assert len(met) == T and met[0][1]["n_alive"] == N
    assert met[0][1]["min_separation"] == pytest.approx(
        float(min(np.linalg.norm(res.p[0, i] - res.p[0, j]) for i in range(N) for j in range(i))), rel=1e-9)
    assert {v["label"] for v in met[0][1]["vehicles"]} == {f"agent {k + 1}" for k in range(N)}


# ---------------------------------------------------------------------- replay --export
@pytest.fixture(scope="module")
def synthetic_flight(tmp_path_factory):
    from fleetctl.logs.synth import write_synthetic_flight

    mission = mission_from_dict(FLOCK)
    d = tmp_path_factory.mktemp("fox_flight")
    info = write_synthetic_flight(d, mission, rate_hz=20.0)
    return d, mission, info


def tlog_positions(path, origins_enu):
    """Per sysid: (t [s], p [m ENU]) of every LOCAL_POSITION_NED in the tlog (pymavlink)."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path))
    out: dict = {}
    while (msg := m.recv_match(type="LOCAL_POSITION_NED")) is not None:
        s = msg.get_srcSystem()
        p = frames.local_to_mission(np.array([msg.x, msg.y, msg.z]), origins_enu[s - 1])
        out.setdefault(s, []).append((msg._timestamp, p))
    return out


def test_replay_export_positions_equal_the_tlogs(synthetic_flight, tmp_path):
    from fleetctl.logs.replay import replay

    d, mission, info = synthetic_flight
    res = replay(d, out=tmp_path / "r", figures=False, export=tmp_path / "f.mcap")
    ex = res.summary["export"]
    got = read_mcap(tmp_path / "f.mcap")
    want = tlog_positions(d / "flight.tlog", info["origins_enu"])
    assert ex["positions"] == sum(len(v) for v in want.values())
    for s, rows in want.items():
        poses = got[f"/vehicle/{s}/pose"]
        assert len(poses) == len(rows)
        assert np.abs(np.array([_xyz(x.pose.position) for _, x in poses]) - np.array([p for _, p in rows])).max() < 1e-9
        assert np.abs(np.array([t for t, _ in poses]) * 1e-9 - np.array([t for t, _ in rows])).max() < 2e-6
        fixes = got[f"/vehicle/{s}/location"]
        # the record names no reference: replay takes the one that puts vehicle 1's logged
        # GPS origin (degE7, ~1 cm steps) at its recorded origin_enu, i.e. HOME within millimetres
        lat, lon, _ = frames.mission_to_geo(HOME, np.array([p for _, p in rows]))
        assert np.abs(np.array([x.latitude for _, x in fixes]) - lat).max() < 2e-8
        assert np.abs(np.array([x.longitude for _, x in fixes]) - lon).max() < 3e-8
        ctl = got[f"/vehicle/{s}/control"]
        assert len(ctl) == info["ticks"]
        k = s - 1
        u = np.array([c["u"][:2] for _, c in ctl])
        assert np.abs(u - info["u"][:, k]).max() < 1e-5   # m · a from the setpoints' float32 feed-forward
        assert got["_metadata_"][f"/vehicle/{s}/pose"]["sysid"] == str(s)
    assert ex["frames"] == len(got["/fleet/scene"]) == len(got["/fleet/metrics"]) == res.summary["ticks"]
    n_alive = [m["n_alive"] for _, m in got["/fleet/metrics"]]
    assert max(n_alive) == mission.n_agents


def test_replay_and_sim_export_on_the_command_line(synthetic_flight, tmp_path):
    from fleetctl.cli import app

    d, mission, info = synthetic_flight
    r = CliRunner().invoke(app, ["replay", str(d), "--out", str(tmp_path / "r"), "--no-figures",
                                 "--export", str(tmp_path / "x" / "r.mcap")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "x" / "r.mcap").stat().st_size > 10000 and "Foxglove MCAP" in r.output
    r = CliRunner().invoke(app, ["replay", str(d), "--out", str(tmp_path / "r2"), "--export", str(tmp_path / "r.txt")])
    assert r.exit_code == 2 and "must end in .mcap" in r.output
    mp = tmp_path / "m.yaml"
    mp.write_text(json.dumps(FLOCK))
    r = CliRunner().invoke(app, ["sim", str(mp), "--out", str(tmp_path / "s"), "--no-plots", "--duration", "1",
                                 "--export", str(tmp_path / "s.mcap"), "--origin", "46.5,6.6,400"])
    assert r.exit_code == 0, r.output
    fixes = read_mcap(tmp_path / "s.mcap")["/vehicle/1/location"]
    assert abs(fixes[0][1].latitude - 46.5) < 1e-3 and abs(fixes[0][1].longitude - 6.6) < 1e-3
    r = CliRunner().invoke(app, ["sim", str(mp), "--out", str(tmp_path / "s2"), "--origin", "46.5,6.6,400"])
    assert r.exit_code == 2 and "--export" in r.output


# ---------------------------------------------------------------------- layout
def test_the_shipped_layout_is_the_generated_one_and_names_exported_topics(tmp_path):
    from fleetctl.logs.foxglove import export_sim, layout
    from fleetctl.sim import simulate

    shipped = json.loads((REPO / "docs" / "foxglove" / "fleetctl.json").read_text(encoding="utf-8"))
    assert shipped == layout(10)
    assert set(shipped) >= {"configById", "layout"}
    types = {pid.split("!")[0] for pid in shipped["configById"]}
    assert types == {"3D", "map", "Plot", "RawMessages"}

    def leaves(n):
        return [n] if isinstance(n, str) else leaves(n["first"]) + leaves(n["second"])

    assert sorted(leaves(shipped["layout"])) == sorted(shipped["configById"])
    m = load_mission(MISSIONS / "quickstart.yaml")   # 7 vehicles
    export_sim(simulate(m, duration=0.5), tmp_path / "q.mcap")
    topics = set(read_mcap(tmp_path / "q.mcap"))
    named = set()
    for pid, cfg in shipped["configById"].items():
        named |= {t for t in (cfg.get("topics") or {})}
        named |= {p["value"].split(".")[0] for p in cfg.get("paths", [])}
        if cfg.get("topicPath"):
            named.add(cfg["topicPath"].split(".")[0])
    assert named
    for t in named:
        k = t.split("/")[2] if t.startswith("/vehicle/") else None
        if k is None or int(k) <= m.n_agents:
            assert t in topics, t


# ---------------------------------------------------------------------- live
def _fake_ctx(n, ref, live):
    mission = mission_from_dict({**FLOCK, "agents": {**FLOCK["agents"], "count": n, "input_bound": 1.0,
                                                      "mass": 1.0, "initial": {}}})
    from fleetctl.link.base import VehicleKey

    keys = [VehicleKey(i, i + 1) for i in range(n)]
    link = SimpleNamespace(specs=[SimpleNamespace(url=f"udpin://127.0.0.1:{14540 + i}") for i in range(n)],
                           vehicles={k: SimpleNamespace(yaw=0.0) for k in keys})
    return SimpleNamespace(mission=mission, n=n, dim=2, ref=ref, keys=keys, sysids=[k.sysid for k in keys],
                           link=link, flight=mission.model.flight, foxglove=live)


def test_live_server_serves_every_vehicle_to_a_websocket_client():
    from fleetctl.runtime.foxglove_live import FoxgloveLive
    from fleetctl.runtime.observers import Tick

    n = 6
    live = FoxgloveLive("127.0.0.1", 0).start()
    try:
        ctx = _fake_ctx(n, HOME, live)
        obs = live.observer(ctx)
        cl = WsClient(live.url, lambda t: t.endswith("/location") or t == "/fleet/metrics", connect_timeout=20)
        cl.start()
        p3 = np.column_stack([np.arange(n) * 2.0, np.zeros(n), np.full(n, 3.0)])
        topo = SimpleNamespace(neighbours=SimpleNamespace(src=np.arange(n - 1), dst=np.arange(1, n)))
        end = time.monotonic() + 30
        k = 0
        while time.monotonic() < end and (len(cl.got) < n + 1 or any(len(v) < 3 for v in cl.got.values())):
            p3[:, 1] = 0.1 * k
            tick = Tick(t=0.05 * k, idx=np.arange(n), alive=np.ones(n, bool), p3=p3.copy(), v3=np.zeros((n, 3)),
                        u=np.full((n, 2), 0.5), bounds=np.ones(n), setpoint=np.zeros((n, 2)), topo=topo,
                        leader=None, ages=np.zeros(n), radius=np.full(n, 3.0), periods=[], goal=None)
            w0 = time.perf_counter()
            obs.on_tick(tick)
            assert time.perf_counter() - w0 < 0.05  # on_tick hands the tick off, it does not publish
            obs.min_gap = 0.0
            time.sleep(0.05)
            k += 1
        cl.stop()
    finally:
        live.stop()
    assert cl.error is None and cl.subprotocol == "foxglove.sdk.v1"
    for i in range(n):
        fixes = cl.got[f"/vehicle/{i + 1}/location"]
        assert len(fixes) >= 3, {t: len(v) for t, v in cl.got.items()}
        for _, fx in fixes:  # back to the mission frame: a position that was published
            e, nn, u = frames.ned_to_enu(frames.geo_to_ned(HOME, fx.latitude, fx.longitude, fx.altitude))
            assert abs(e - 2.0 * i) < 1e-6 and abs(u - 3.0) < 1e-6
            assert abs(nn / 0.1 - round(nn / 0.1)) < 1e-5 and nn >= -1e-9
    met = cl.got["/fleet/metrics"][-1][1]
    assert met["n_alive"] == n and met["n_edges"] == n - 1 and met["connected"] is True
    assert all(v["u_ratio"] == pytest.approx(np.sqrt(0.5)) for v in met["vehicles"])  # ‖(0.5, 0.5)‖ / 1
    s = live.summary()
    assert s["clients"] >= 1 and s["published_ticks"] >= 3 and s["error"] is None


def test_live_server_on_a_busy_port_is_one_line():
    from fleetctl.errors import LinkError
    from fleetctl.runtime.foxglove_live import FoxgloveLive, parse_address

    a = FoxgloveLive("127.0.0.1", 0).start()
    try:
        with pytest.raises(LinkError) as e:
            FoxgloveLive("127.0.0.1", a.port).start()
        assert str(e.value).startswith(f"--foxglove 127.0.0.1:{a.port}: cannot serve") and "\n" not in str(e.value)
    finally:
        a.stop()
    assert parse_address("9000") == ("127.0.0.1", 9000)
    assert parse_address("0.0.0.0:8766") == ("0.0.0.0", 8766)
    from fleetctl.errors import UsageError

    with pytest.raises(UsageError):
        parse_address("x:y")


def test_optional_foxglove_value_on_the_command_line():
    from fleetctl.cli import optional_values

    assert optional_values(["run", "m.yaml", "--foxglove"]) == ["run", "m.yaml", "--foxglove=8765"]
    assert optional_values(["run", "--foxglove", "m.yaml"]) == ["run", "--foxglove=8765", "m.yaml"]
    assert optional_values(["run", "m.yaml", "--foxglove", "--force"]) == ["run", "m.yaml", "--foxglove=8765", "--force"]
    assert optional_values(["run", "m.yaml", "--foxglove", "9000"]) == ["run", "m.yaml", "--foxglove", "9000"]
    assert optional_values(["run", "m.yaml", "--foxglove", "0.0.0.0:9000"]) == ["run", "m.yaml", "--foxglove", "0.0.0.0:9000"]


def test_a_missing_foxglove_sdk_is_one_line(monkeypatch, tmp_path):
    import sys

    from fleetctl.cli import app

    monkeypatch.setitem(sys.modules, "foxglove", None)   # as if not installed
    mp = tmp_path / "m.yaml"
    mp.write_text(json.dumps(FLOCK))
    r = CliRunner().invoke(app, ["sim", str(mp), "--out", str(tmp_path / "s"), "--no-plots", "--duration", "0.5",
                                 "--export", str(tmp_path / "s.mcap")])
    assert r.exit_code == 1
    lines = [ln for ln in r.output.splitlines() if "error" in ln]
    assert len(lines) == 1 and "foxglove-sdk" in lines[0] and "Traceback" not in r.output
