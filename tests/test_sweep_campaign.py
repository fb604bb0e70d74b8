"""Campaigns on a real local Dask cluster and on a separate scheduler with its own worker
processes: rows and report, bit-identical results whatever the number of workers, the cluster or
the batching, one part per batch, resume after a SIGKILL recomputing only the missing trials, a
worker dying mid-campaign, and bad input."""

from __future__ import annotations

import contextlib
import json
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

from conftest import REPO, free_udp_ports

MISSION = Path(__file__).parent / "data" / "sweep_small.yaml"
TRIALS = 12
VARY = ["gains.velocity_gain=0.5,2.0"]


def _values(path: Path) -> list[dict]:
    """Rows without the wall-time column (the only one allowed to differ between runs)."""
    rows = pq.read_table(path).to_pylist()
    for r in rows:
        r.pop("wall_s")
    return rows


def _bits(rows: list[dict]) -> list[dict]:
    """``rows`` with every float as its exact bit pattern (``float.hex``: -0.0 and 0.0 differ, so
    do floats one ulp apart), so that ``==`` on them is a bit-for-bit comparison."""
    return [{k: v.hex() if isinstance(v, float) else v for k, v in r.items()} for r in rows]


def _rows(path: Path) -> list[dict]:
    """The rows of a results file for a bit-for-bit comparison (:func:`_values`, :func:`_bits`)."""
    return _bits(_values(path))


def _schema(path: Path) -> list[tuple[str, str]]:
    """Column names and types of a results file, wall_s aside."""
    return [(f.name, str(f.type)) for f in pq.read_schema(path) if f.name != "wall_s"]


def _part_trials(out: Path) -> list[list[int]]:
    """The trials of each part file, in part order (duplicates kept: nothing is deduplicated)."""
    parts = sorted((out / "results").glob("part-*.parquet"))
    return [pq.read_table(p, columns=["trial"]).column("trial").to_pylist() for p in parts]


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory):
    """``dask scheduler`` and ``dask worker --nworkers 2 --nthreads 1`` as separate processes on
    localhost (workers started by their nanny, as on a real cluster); yields the address."""
    from dask.distributed import Client

    d = tmp_path_factory.mktemp("sched")
    file = d / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    kw = dict(env=env, cwd=d, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    procs = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(file)], **kw)]
    try:
        deadline = time.monotonic() + 120
        addr = None
        while addr is None:  # the file appears before its content is written
            assert time.monotonic() < deadline and procs[0].poll() is None, "dask scheduler did not start"
            time.sleep(0.05)
            with contextlib.suppress(OSError, ValueError, KeyError):
                addr = json.loads(file.read_text())["address"]
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", "--scheduler-file", str(file),
                                       "--nworkers", "2", "--nthreads", "1", "--no-dashboard"], **kw))
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        yield addr
    finally:
        for p in reversed(procs):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> list[dict]:
    """An uninterrupted 2-worker campaign through the CLI."""
    out = tmp_path_factory.mktemp("ref") / "camp"
    res = CliRunner().invoke(app, ["sweep", str(MISSION), "--trials", str(TRIALS), "--vary", VARY[0],
                                   "--out", str(out), "--workers", "2", "--seed", "11", "--boundary"])
    assert res.exit_code == 0, res.output
    assert "worst trials" in res.output and "fleetctl sim" in res.output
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
    return _values(out / "results.parquet")


LONG = 300


@pytest.fixture(scope="module")
def uninterrupted(scheduler, tmp_path_factory) -> Path:
    """The LONG-trial campaign (same grid and seed as the reference) run in one go through
    --scheduler, automatic batches: the results directory."""
    out = tmp_path_factory.mktemp("long") / "camp"
    mission = load_mission(MISSION)
    manifest = new_manifest(CampaignSpec(str(MISSION), LONG, [Vary.parse(VARY[0])], 11), mission)
    outcome = run_campaign(out, mission, manifest, scheduler=scheduler)
    assert outcome.complete and outcome.done_now == LONG and outcome.failed_chunks == 0
    return out


def test_campaign_rows_cover_every_trial_and_grid_point(reference):
    assert [r["trial"] for r in reference] == list(range(TRIALS))
    assert {r["param.gains.velocity_gain"] for r in reference} == {0.5, 2.0}
    assert all(r["error"] is None for r in reference)
    for r in reference:
        assert r["n_agents"] == 5 and r["steps"] == 60
        assert r["no_edge_lost"] == (r["edges_lost"] == 0)
        assert r["bounds_respected"] and r["max_input_ratio"] <= 1.0
    assert len({r["seed"] for r in reference}) == TRIALS


def test_one_worker_gives_bit_identical_rows_one_part_per_batch(reference, tmp_path):
    mission = load_mission(MISSION)
    manifest = new_manifest(CampaignSpec(str(MISSION), TRIALS, [Vary.parse(VARY[0])], 11), mission)
    out = tmp_path / "one"
    outcome = run_campaign(out, mission, manifest, workers=1, chunk=5)
    assert outcome.complete and outcome.done_now == TRIALS
    assert _rows(out / "results.parquet") == _bits(reference)
    # --chunk 5: batches of trials 0-4, 5-9, 10-11, each written as one part when it finished
    assert sorted(_part_trials(out)) == [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9], [10, 11]]


def test_scheduler_with_separate_worker_processes_gives_bit_identical_rows(reference, scheduler, uninterrupted,
                                                                          tmp_path):
    """The same campaign through --scheduler (automatic batches) reaches the same rows bit for
    bit; so does a longer one, whose first TRIALS rows are the same trials."""
    out = tmp_path / "sched"
    res = CliRunner().invoke(app, ["sweep", str(MISSION), "--trials", str(TRIALS), "--vary", VARY[0],
                                   "--out", str(out), "--scheduler", scheduler, "--seed", "11", "--no-plots"])
    assert res.exit_code == 0, res.output
    assert _rows(out / "results.parquet") == _bits(reference)
    assert _rows(uninterrupted / "results.parquet")[:TRIALS] == _bits(reference)
    parts = _part_trials(uninterrupted)
    assert sorted(t for p in parts for t in p) == list(range(LONG))  # every trial once
    sizes = [len(p) for p in parts]
    assert max(sizes) > 2 and min(sizes) >= 1  # probe batches first, then sized from measured costs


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


def _interrupt(out: Path, total: int, chunk: int | None, sig: int) -> tuple[int, str]:
    """Start ``fleetctl sweep`` (1 local worker) as a process group and send ``sig`` to the whole
    group (the CLI and its Dask processes, as a terminal's Ctrl-C or a kill of the job would) once
    its first part is on disk; returns its exit code and output."""
    cmd = [sys.executable, "-m", "fleetctl", "sweep", str(MISSION), "--trials", str(total), "--vary", VARY[0],
           "--out", str(out), "--workers", "1", "--seed", "11", "--no-plots"]
    cmd += ["--chunk", str(chunk)] if chunk else []
    log = out.parent / "sweep.log"
    with open(log, "w") as fh:
        # the CLI starts as from a shell: SIGINT at its default, whatever this test process inherited
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True,
                                preexec_fn=_sigint_default)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            parts = list((out / "results").glob("part-*.parquet")) if (out / "results").is_dir() else []
            if parts or proc.poll() is not None:
                break
            time.sleep(0.02)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        with contextlib.suppress(ProcessLookupError):  # leftovers of the group after a SIGINT
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode, log.read_text()


def _sigint_default() -> None:  # runs in the child before exec
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])


@pytest.mark.parametrize("chunk,sig", [(None, signal.SIGKILL), (1, signal.SIGKILL), (None, signal.SIGINT)],
                         ids=["sigkill-auto-batches", "sigkill-chunk-1", "ctrl-c-auto-batches"])
def test_interrupted_and_resumed_campaign_equals_the_uninterrupted_one(uninterrupted, tmp_path, chunk, sig):
    """Interrupt a campaign for real once its first part is written (SIGKILL of the CLI and its
    workers: no clean-up; or Ctrl-C: SIGINT to the group), resume it on 2 workers, and compare it
    with the same campaign run in one go (on the separate scheduler): the same rows bit for bit,
    the same schema; across the parts written before the interruption and by the resume, every
    trial exactly once, the resume running exactly the missing ones. (--chunk 1 runs fewer
    trials, 120, and is compared with the first rows of the uninterrupted campaign:
    trial k's row depends on the campaign seed, the grid and k only.)"""
    total = LONG if chunk is None else 120
    out = tmp_path / "interrupted"
    code, text = _interrupt(out, total, chunk, sig)
    if sig == signal.SIGINT and code == 0 and len(ResultStore(out).finished_trials()) == total:
        # the campaign was done before the Ctrl-C was taken (seen once in a full-suite run, with the
        # other worker busy): that interruption did not happen, so interrupt a fresh one; a sweep
        # that ignored Ctrl-C would finish this one too and fail below
        out = tmp_path / "interrupted-again"
        code, text = _interrupt(out, total, chunk, sig)
    if sig == signal.SIGINT:
        assert code == 130 and "interrupted" in text and "Traceback" not in text, (code, text)
    done = ResultStore(out).finished_trials()
    assert 0 < len(done) < total, f"interruption was not mid-campaign ({len(done)} of {total} done)"
    assert not (out / "results.parquet").exists()
    n_parts = len(_part_trials(out))
    res = CliRunner().invoke(app, ["sweep", "--resume", str(out), "--workers", "2", "--no-plots"])
    assert res.exit_code == 0, res.output
    rows = _rows(out / "results.parquet")
    assert [r["trial"] for r in rows] == list(range(total))
    assert rows == _rows(uninterrupted / "results.parquet")[:total]
    assert _schema(out / "results.parquet") == _schema(uninterrupted / "results.parquet")
    parts = _part_trials(out)
    assert sorted(t for p in parts for t in p) == list(range(total))
    assert sorted(t for p in parts[n_parts:] for t in p) == sorted(set(range(total)) - done)


@pytest.mark.parametrize("chunk,total", [(None, 200), (1, TRIALS)], ids=["auto-batches", "chunk-1"])
def test_a_worker_killed_mid_campaign_loses_nothing(reference, tmp_path, chunk, total):
    """SIGKILL one of two workers once the first batch is in: Dask reruns its batches on the
    other, every trial is written exactly once, and the rows are the reference's."""
    from dask.distributed import Client, LocalCluster

    mission = load_mission(MISSION)
    manifest = new_manifest(CampaignSpec(str(MISSION), total, [Vary.parse(VARY[0])], 11), mission)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster, Client(cluster) as client:
        victims = list(client.run(os.getpid).values())
        killed = []

        def on_progress(done, total):
            if done >= 1 and not killed:
                os.kill(victims[0], signal.SIGKILL)
                killed.append(victims[0])

        outcome = run_campaign(tmp_path / "k", mission, manifest, chunk=chunk, client=client,
                               on_progress=on_progress)
    assert killed
    assert outcome.complete and outcome.failed_chunks == 0
    assert _rows(tmp_path / "k" / "results.parquet")[:TRIALS] == _bits(reference)
    assert sorted(t for p in _part_trials(tmp_path / "k") for t in p) == list(range(total))


@pytest.mark.parametrize("args,needle", [
    (["--vary", "gains.velocity_gain=1:2"], "LO:HI:N"),
    (["--vary", "gains.nope=1,2"], "gains.nope"),
    (["--vary", "agents.bogus=1,2"], "agents.bogus"),
    (["--vary", "agents.count=0,5"], "agents.count"),
    (["--trials", "0"], "--trials"),
    (["--chunk", "0"], "--chunk"),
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


def test_a_failing_batch_is_reported_and_resume_runs_only_its_trials(reference, tmp_path, monkeypatch):
    """A batch that raises (here: trial 7 crashes; an in-process cluster so the patch reaches the
    worker) fails alone: the other batches are written, the outcome counts one failure and the
    campaign is incomplete; a resume runs exactly that batch's trials."""
    from dask.distributed import Client, LocalCluster

    import fleetctl.campaign.trial as trial_mod

    real = trial_mod.run_trial

    def crashing(mission, trial, *a, **kw):
        if trial == 7:
            raise RuntimeError("boom")
        return real(mission, trial, *a, **kw)

    mission = load_mission(MISSION)
    manifest = new_manifest(CampaignSpec(str(MISSION), TRIALS, [Vary.parse(VARY[0])], 11), mission)
    out = tmp_path / "f"
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                      silence_logs=50) as cluster, Client(cluster) as client:
        monkeypatch.setattr(trial_mod, "run_trial", crashing)
        outcome = run_campaign(out, mission, manifest, chunk=3, client=client)
        assert outcome.failed_chunks == 1 and not outcome.complete
        assert outcome.done_now == TRIALS - 3 and not (out / "results.parquet").exists()
        assert ResultStore(out).finished_trials() == set(range(TRIALS)) - {6, 7, 8}
        monkeypatch.setattr(trial_mod, "run_trial", real)
        again = run_campaign(out, mission, manifest, chunk=3, client=client)
    assert again.complete and again.done_before == TRIALS - 3 and again.done_now == 3
    assert _part_trials(out)[-1] == [6, 7, 8]
    assert _rows(out / "results.parquet") == _bits(reference)
