"""``fleetctl replay`` on tlogs: reconstruction against ground truth, fleet metrics, bounded
memory, outputs and the command line (exit codes, one-line errors)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fleetctl import metrics
from fleetctl.logs.accumulate import FleetAccumulator
from fleetctl.logs.replay import replay
from fleetctl.logs.synth import write_synthetic_tlog
from fleetctl.logs.telemetry import POS, SP, Telemetry

SPACING = 2.0


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    d = tmp_path_factory.mktemp("fleet")
    path = d / "flight.tlog"
    truth = write_synthetic_tlog(path, n_vehicles=4, duration=12.0, spacing=SPACING)
    return path, truth


def _speed(truth, i, t, h=1e-4):
    return np.linalg.norm(truth.position(i, t + h) - truth.position(i, t - h)) / (2 * h)


def test_reconstruction_matches_ground_truth(fleet):
    path, truth = fleet
    res = replay(path, radius=2.5, figures=False)
    s = res.summary
    assert [v["sysid"] for v in s["vehicles"]] == [1, 2, 3, 4]
    assert s["gcs_sysids"] == [245]
    # local origins recovered from GLOBAL_POSITION_INT vs LOCAL_POSITION_NED (relative to vehicle 1)
    for k in range(4):
        o = np.array(s["origins"][str(k + 1)]["origin_enu"])
        np.testing.assert_allclose(o, truth.spawn_enu[k] - truth.spawn_enu[0], atol=0.03)
    for k, v in enumerate(s["vehicles"]):
        tr = res.acc.tracks[k + 1]
        assert v["samples"] == 12 * 30 or abs(v["samples"] - 360) <= 1
        # path length: chords of the 30 Hz samples vs the arc length of the truth
        ts = np.linspace(tr.t_first - truth.t0, tr.t_last - truth.t0, 1201)
        speeds = np.array([_speed(truth, k, t) for t in ts])
        arc = np.trapezoid(speeds, ts)
        assert v["path_length_m"] == pytest.approx(arc, rel=5e-3)
        assert v["max_speed_m_s"] == pytest.approx(speeds.max(), rel=0.02)
        assert v["modes"] == ["POSCTL", "OFFBOARD", "AUTO.LAND"]
        assert v["armed_ever"]
        assert v["setpoints_received"] > 0
        # positions are in the common frame: the samples lie on vehicle k's true path
        d = tr.pos.data
        err = [np.linalg.norm(d["p"][j] - (truth.position(k, d["t"][j] - truth.t0) - truth.spawn_enu[0]))
               for j in range(0, d.size, 17)]
        assert max(err) < 0.05
    # the formation is rigid: every pair distance stays SPACING apart (adjacent vehicles)
    assert s["min_pair_distance"] == pytest.approx(SPACING, abs=0.02)
    assert s["connected_throughout"] is True          # chain with r = 2.5 > spacing
    assert s["max_velocity_spread"] < 0.2
    assert s["ticks"] == pytest.approx(120, abs=2)
    assert s["skipped"]["packets_skipped"] == 0
    assert s["time_scale"] == 1.0 and s["notes"] == []
    res2 = replay(path, radius=1.5, figures=False)   # below the spacing: never connected
    assert res2.summary["connected_throughout"] is False
    assert res2.summary["connected_fraction"] == 0.0


def test_bounded_memory_gives_the_same_exact_statistics(fleet):
    path, _ = fleet
    big = replay(path, radius=2.5, figures=False)
    small = replay(path, radius=2.5, figures=False, cap=64, chunk_bytes=4096)
    for v in small.acc.tracks.values():
        assert v.pos.n <= 64 and v.att.n <= 64 and v.sp.n <= 64
        assert v.pos.stride > 1
    assert small.acc.ticks.n <= 4000
    for a, b in zip(big.summary["vehicles"], small.summary["vehicles"]):
        assert a["samples"] == b["samples"]
        assert a["path_length_m"] == pytest.approx(b["path_length_m"], rel=1e-12)
        assert a["max_speed_m_s"] == b["max_speed_m_s"]
        assert a["modes"] == b["modes"]
    for key in ("min_pair_distance", "max_velocity_spread", "connected_fraction", "min_lambda2", "ticks"):
        assert big.summary[key] == pytest.approx(small.summary[key], rel=1e-12), key


@pytest.mark.parametrize("seed", range(6))
def test_batched_tick_metrics_equal_fleetctl_metrics(seed):
    """The vectorised per-tick metrics agree with fleetctl.metrics on random fleets."""
    rng = np.random.default_rng(seed)
    N, K = int(rng.integers(2, 9)), 25
    radius = float(rng.uniform(1, 4))
    bounds = rng.uniform(0.5, 2, N)
    mass = rng.uniform(0.5, 2, N)
    acc = FleetAccumulator(list(range(1, N + 1)), tick_dt=0.1, radius=radius, mass=mass, input_bound=bounds, dim=2)
    t = np.arange(K) * 0.1
    P = rng.uniform(-3, 3, (K, N, 3))
    V = rng.normal(size=(K, N, 3))
    A = rng.normal(size=(K, N, 3))
    pos = np.empty(K * N, POS)
    sp = np.empty(K * N, SP)
    pos["t"] = sp["t"] = np.repeat(t, N)
    pos["vid"] = sp["vid"] = np.tile(np.arange(1, N + 1), K)
    pos["p"], pos["v"] = P.reshape(-1, 3), np.zeros((K * N, 3))
    pos["v"] = V.reshape(-1, 3)
    sp["a"] = A.reshape(-1, 3)
    sp["p"] = sp["v"] = np.nan
    acc.add(Telemetry(pos=pos, sp=sp))
    tk = acc.ticks.data
    assert tk.size == K
    for k in range(K):
        p2, v2 = P[k][:, :2], V[k][:, :2]
        assert tk["min_sep"][k] == pytest.approx(metrics.min_pair_distance(p2), rel=1e-12)
        assert tk["vel_spread"][k] == pytest.approx(metrics.velocity_spread(v2), rel=1e-12)
        c = metrics.connectivity(p2, radius)
        assert bool(tk["connected"][k]) == c["connected"]
        assert tk["lambda2"][k] == pytest.approx(c["lambda2"], abs=1e-9)
        assert tk["input_ratio"][k] == pytest.approx(metrics.input_ratio(A[k][:, :2] * mass[:, None], bounds), rel=1e-12)


def test_outputs_summary_figures_and_animation(fleet, tmp_path):
    path, _ = fleet
    out = tmp_path / "replay"
    res = replay(path, out=out, radius=2.5, animate=True)
    s = json.loads((out / "summary.json").read_text())
    assert s["n_vehicles"] == 4 and len(s["vehicles"]) == 4
    for key in ("sysid", "samples", "duration_s", "path_length_m", "max_speed_m_s", "modes"):
        assert key in s["vehicles"][0]
    for name in ("trajectories_2d.png", "trajectories_3d.png", "modes.png", "fleet.png", "acceleration.png", "fleet.gif",
                 "timeseries.npz"):
        assert (out / name).stat().st_size > 1000, name
        assert name in s["files"]
    ts = np.load(out / "timeseries.npz")
    assert list(ts["sysids"]) == [1, 2, 3, 4]
    assert ts["v1_p"].shape == (res.acc.tracks[1].pos.n, 3) and ts["tick_p"].shape[1:] == (4, 3)
    assert list(ts["v2_mode"]) == ["POSCTL", "OFFBOARD", "AUTO.LAND"]
    from PIL import Image

    with Image.open(out / "fleet.gif") as im:
        assert im.n_frames >= 50
    assert res.summary["min_pair_distance"] == s["min_pair_distance"]


def _cli(*args):
    """In-process run of ``fleetctl replay`` (returncode, stdout, stderr like subprocess)."""
    from typer.testing import CliRunner

    from fleetctl.cli import app

    r = CliRunner().invoke(app, ["replay", *map(str, args)])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return subprocess.CompletedProcess(args, r.exit_code, r.stdout, r.stderr)


def test_cli_damaged_ok_garbage_two(fleet, tmp_path):
    path, _ = fleet
    data = path.read_bytes()
    damaged = tmp_path / "cut.tlog"
    mid = len(data) // 2
    damaged.write_bytes(data[:1000] + b"\x00garbage\xfd\xfe" * 5 + data[1000:mid] + data[mid + 7: len(data) - 13])
    r = _cli(damaged, "--out", tmp_path / "o1", "--no-figures", "--radius", "2.5")
    assert r.returncode == 0, r.stderr
    assert "skipped" in r.stderr and "Traceback" not in r.stderr + r.stdout
    s = json.loads((tmp_path / "o1" / "summary.json").read_text())
    sk = s["skipped"]
    assert sk["reasons"]["truncated_packets"] == 1
    assert sk["reasons"]["garbage_bytes"] >= 55
    assert s["n_vehicles"] == 4
    garbage = tmp_path / "noise.tlog"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 20000, dtype=np.uint8).tobytes())
    # a real process: exit status and stderr exactly as a user sees them
    r = subprocess.run([sys.executable, "-m", "fleetctl", "replay", str(garbage), "--out", str(tmp_path / "o2")],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "nothing usable" in lines[0] and "noise.tlog" in lines[0]
    r = _cli(tmp_path / "missing.tlog")
    assert r.returncode == 2 and "no such file" in r.stderr and "Traceback" not in r.stderr
    r = _cli(path, "--radius", "-1")
    assert r.returncode == 2 and "--radius" in r.stderr


def test_time_base_alignment_with_uneven_rates(tmp_path):
    """Vehicles sampled at different instants are aligned on one tick time base (first-order
    hold): two vehicles moving side by side at 1 m/s keep their true 1 m separation."""
    N = 2
    rows = []
    for i, (rate, phase) in enumerate([(30.0, 0.0), (7.0, 0.05)]):
        t = np.arange(phase, 10.0, 1 / rate)
        r = np.empty(t.size, POS)
        r["t"], r["vid"] = t, i + 1
        r["p"] = np.stack([t, np.full_like(t, float(i)), np.zeros_like(t)], 1)
        r["v"] = [1.0, 0.0, 0.0]
        rows.append(r)
    pos = np.concatenate(rows)
    pos = pos[np.argsort(pos["t"], kind="stable")]
    acc = FleetAccumulator([1, 2], tick_dt=0.1, radius=1.5, dim=2)
    for part in np.array_split(pos, 7):
        acc.add(Telemetry(pos=part))
    s = acc.fleet_summary()
    assert s["min_pair_distance"] == pytest.approx(1.0, abs=1e-9)
    assert s["max_velocity_spread"] == pytest.approx(0.0, abs=1e-12)
    assert s["connected_throughout"] is True
    assert not math.isnan(s["min_lambda2"])


def test_ground_station_log_without_local_positions(fleet, tmp_path):
    """A QGroundControl/MAVProxy-style log: no LOCAL_POSITION_NED (positions from
    GLOBAL_POSITION_INT), a gimbal's heartbeat on a vehicle's sysid, MAVProxy's own heartbeat."""
    import struct

    from pymavlink.dialects.v20 import common as mavlink

    from fleetctl.logs.tlog_reader import TlogReader

    path, truth = fleet
    recs = []
    for b in TlogReader(path, messages=()).batches():
        recs += [(int(b.ts_us[k]), int(b.msgid[k]), b.packet(k)) for k in range(len(b))]
    gimbal = mavlink.MAVLink(None, srcSystem=2, srcComponent=154)
    proxy = mavlink.MAVLink(None, srcSystem=255, srcComponent=230)
    out = bytearray()
    for k, (ts, mid, pkt) in enumerate(recs):
        if mid == 32:  # LOCAL_POSITION_NED
            continue
        out += struct.pack(">Q", ts) + pkt
        if k % 200 == 0:
            out += struct.pack(">Q", ts) + gimbal.heartbeat_encode(26, 8, 0, 0, 4, 3).pack(gimbal)
            out += struct.pack(">Q", ts) + proxy.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(proxy)
    p = tmp_path / "qgc.tlog"
    p.write_bytes(bytes(out))
    s = replay(p, radius=2.5, figures=False).summary
    assert [v["sysid"] for v in s["vehicles"]] == [1, 2, 3, 4]
    assert all(o["source"] == "global_position_int" for o in s["origins"].values())
    for v in s["vehicles"]:
        assert v["samples"] == pytest.approx(12 * 10, abs=2)   # GLOBAL_POSITION_INT at 10 Hz
        assert v["modes"] == ["POSCTL", "OFFBOARD", "AUTO.LAND"]  # no "custom:0" from the gimbal
    assert s["min_pair_distance"] == pytest.approx(SPACING, abs=0.05)
    assert s["connected_throughout"] is True
