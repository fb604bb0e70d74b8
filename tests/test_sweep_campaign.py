"""Campaigns on a real local Dask cluster: rows and report, bit-identical results whatever the
number of workers, resume after a SIGKILL, a worker dying mid-campaign, and bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from fleetctl.campaign import CampaignSpec, ResultStore, Vary, new_manifest, run_campaign
from fleetctl.cli import app
from fleetctl.mission import load_mission

from conftest import free_udp_ports

MISSION = Path(__file__).parent / "data" / "sweep_small.yaml"
TRIALS = 12
VARY = ["gains.velocity_gain=0.5,2.0"]


def _rows(path: Path) -> list[dict]:
    """Rows without the wall-time column (the only one allowed to differ between runs)."""
    rows = pq.read_table(path).to_pylist()
    for r in rows:
        r.pop("wall_s")
    return rows


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> list[dict]:
    """An uninterrupted 2-worker campaign through the CLI."""
    out = tmp_path_factory.mktemp("ref") / "camp"
    res = CliRunner().invoke(app, ["sweep", str(MISSION), "--trials", str(TRIALS), "--vary", VARY[0],
                                   "--out", str(out), "--workers", "2", "--seed", "11", "--boundary"])
    assert res.exit_code == 0, res.output
    assert "worst trials" in res.output and "fleetctl sim" in res.output
    import json

    rep = json.loads((out / "report.json").read_text())
    assert rep["trials"] == TRIALS and rep["errors"] == 0
    assert {r["value"] for r in rep["by_param"]} == {0.5, 2.0}
    assert set(rep["overall"]) == {"no_collision", "no_edge_lost", "bounds_respected", "alignment_reached"}
    assert all(0.0 <= x <= 1.0 for x in rep["overall"].values())
    assert rep["worst"] and all(Path(w["mission_file"]).is_file() for w in rep["worst"])
    # --boundary: Theorem 4.1 as check decides it at each swept value, and c_v's boundary
    cert = rep["certification"]
    assert [(c["value"], c["certified"]) for c in cert["by_value"]] == [(0.5, False), (2.0, False)]
    assert [b["param"] for b in cert["boundaries"]] == ["gains.velocity_gain"]
    assert "certified boundary of gains.velocity_gain" in res.output
    for f in ("campaign.json", "results.parquet", "report.json", "figures/rates_gains_velocity_gain.png",
              "figures/min_separation_hist.png", "figures/convergence_time_hist.png"):
        assert (out / f).is_file(), f
    return _rows(out / "results.parquet")


def test_campaign_rows_cover_every_trial_and_grid_point(reference):
    assert [r["trial"] for r in reference] == list(range(TRIALS))
    assert {r["param.gains.velocity_gain"] for r in reference} == {0.5, 2.0}
    assert all(r["error"] is None for r in reference)
    for r in reference:
        assert r["n_agents"] == 5 and r["steps"] == 60
        assert r["no_edge_lost"] == (r["edges_lost"] == 0)
        assert r["bounds_respected"] and r["max_input_ratio"] <= 1.0
    assert len({r["seed"] for r in reference}) == TRIALS


def test_one_worker_gives_bit_identical_rows(reference, tmp_path):
    mission = load_mission(MISSION)
    manifest = new_manifest(CampaignSpec(str(MISSION), TRIALS, [Vary.parse(VARY[0])], 11), mission)
    out = tmp_path / "one"
    outcome = run_campaign(out, mission, manifest, workers=1, chunk=5)
    assert outcome.complete and outcome.done_now == TRIALS
    assert _rows(out / "results.parquet") == reference


def test_worst_trial_reruns_alone_with_fleetctl_sim(reference, tmp_path):
    r = reference[3]
    m = load_mission(MISSION).with_overrides({"gains.velocity_gain": r["param.gains.velocity_gain"]})
    from fleetctl.sim import simulate

    res = simulate(m, seed=r["seed"])  # the reference integrator; the campaign ran the compiled loop
    assert r["engine"] == "compiled"
    for k in ("min_pair_distance", "final_velocity_spread", "final_position_spread", "max_input_ratio"):
        assert res.summary[k] == pytest.approx(r[k], rel=1e-9), k
    for k in ("edges_lost", "edges_added", "clamp_engaged_steps", "connected_throughout"):
        assert res.summary[k] == r[k], k


def test_resume_after_sigkill_yields_the_same_rows(reference, tmp_path):
    """Kill (SIGKILL, CLI and workers) a longer campaign after its first flush, resume it, and
    check it against the uninterrupted one: trial k's row does not depend on the campaign size,
    so its first TRIALS rows must equal the reference."""
    total = 240
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "fleetctl", "sweep", str(MISSION), "--trials", str(total), "--vary", VARY[0],
           "--out", str(out), "--workers", "1", "--chunk", "1", "--seed", "11", "--no-plots"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            parts = list((out / "results").glob("part-*.parquet")) if (out / "results").is_dir() else []
            if parts or proc.poll() is not None:
                break
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its Dask workers, no clean-up
    finally:
        proc.wait(timeout=30)
    done = ResultStore(out).finished_trials()
    assert 0 < len(done) < total, f"kill was not mid-campaign ({len(done)} of {total} done)"
    assert not (out / "results.parquet").exists()
    res = CliRunner().invoke(app, ["sweep", "--resume", str(out), "--workers", "2", "--no-plots"])
    assert res.exit_code == 0, res.output
    rows = _rows(out / "results.parquet")
    assert [r["trial"] for r in rows] == list(range(total))
    assert rows[:TRIALS] == reference


def test_a_worker_killed_mid_campaign_loses_nothing(reference, tmp_path):
    from dask.distributed import Client, LocalCluster

    mission = load_mission(MISSION)
    manifest = new_manifest(CampaignSpec(str(MISSION), TRIALS, [Vary.parse(VARY[0])], 11), mission)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster, Client(cluster) as client:
        victims = list(client.run(os.getpid).values())
        killed = []

        def on_progress(done, total):
            if done >= 1 and not killed:
                os.kill(victims[0], signal.SIGKILL)
                killed.append(victims[0])

        outcome = run_campaign(tmp_path / "k", mission, manifest, chunk=1, client=client,
                               on_progress=on_progress)
    assert killed
    assert outcome.complete
    assert _rows(tmp_path / "k" / "results.parquet") == reference


@pytest.mark.parametrize("args,needle", [
    (["--vary", "gains.velocity_gain=1:2"], "LO:HI:N"),
    (["--vary", "gains.nope=1,2"], "gains.nope"),
    (["--vary", "agents.bogus=1,2"], "agents.bogus"),
    (["--vary", "agents.count=0,5"], "agents.count"),
    (["--trials", "0"], "--trials"),
])
def test_bad_campaign_input_is_one_clear_line(tmp_path, args, needle):
    res = CliRunner().invoke(app, ["sweep", str(MISSION), "--out", str(tmp_path / "c"), *args])
    assert res.exit_code == 2, res.output
    assert needle in res.output and "Traceback" not in res.output
    assert not (tmp_path / "c" / "results").exists()


def test_unreachable_scheduler_is_reported(tmp_path):
    port = free_udp_ports(1)[0]  # nothing listens on TCP there either
    res = CliRunner().invoke(app, ["sweep", str(MISSION), "--trials", "2", "--out", str(tmp_path / "c"),
                                   "--scheduler", f"tcp://127.0.0.1:{port}", "--scheduler-timeout", "2"])
    assert res.exit_code == 1
    assert "cannot reach Dask scheduler" in res.output and "Traceback" not in res.output


def test_existing_campaign_is_not_overwritten_and_resume_needs_a_campaign(tmp_path):
    st = ResultStore(tmp_path / "c")
    st.write_manifest({"x": 1})
    res = CliRunner().invoke(app, ["sweep", str(MISSION), "--out", str(tmp_path / "c")])
    assert res.exit_code == 2 and "--resume" in res.output
    res = CliRunner().invoke(app, ["sweep", "--resume", str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "no campaign.json" in res.output
