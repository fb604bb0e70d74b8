"""Campaign building blocks: --vary parsing, reproducible seeds, the crash-safe result store."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from fleetctl.campaign.seeds import trial_seed
from fleetctl.campaign.store import ResultStore
from fleetctl.campaign.vary import Vary, grid
from fleetctl.errors import UsageError


@pytest.mark.parametrize("expr,path,values", [
    ("agents.count=7,20,50", "agents.count", (7, 20, 50)),
    ("gains.c=0.5:5:10", "gains.c", tuple(0.5 + 0.5 * k for k in range(10))),
    ("agents.count=10:50:5", "agents.count", (10, 20, 30, 40, 50)),
    ("flight.setpoint_mode=velocity,acceleration", "flight.setpoint_mode", ("velocity", "acceleration")),
    ("hysteresis = 0.1, 0.2", "hysteresis", (0.1, 0.2)),
])
def test_vary_parses(expr, path, values):
    v = Vary.parse(expr)
    assert v.path == path
    assert v.values == pytest.approx(values) if not isinstance(values[0], str) else v.values == values


@pytest.mark.parametrize("expr,needle", [
    ("gains.c", "expected PATH="), ("gains.c=", "empty"), ("gains.c=1:2", "LO:HI:N"),
    ("gains.c=1:2:1", ">= 2"), ("gains.c=1:2:x", "integer"), ("9x=1", "dotted"),
    ("gains.c=1,1", "repeated"), ("gains.c=nan", "finite"), ("gains.c=1;2", "not a number"),
])
def test_vary_rejects_with_a_clear_message(expr, needle):
    with pytest.raises(UsageError) as e:
        Vary.parse(expr)
    assert needle in str(e.value) and expr in str(e.value)


def test_grid_is_the_cartesian_product_in_order():
    g = grid([Vary.parse("a.b=1,2"), Vary.parse("c=x,y,z")])
    assert g == [{"a.b": 1, "c": "x"}, {"a.b": 1, "c": "y"}, {"a.b": 1, "c": "z"},
                 {"a.b": 2, "c": "x"}, {"a.b": 2, "c": "y"}, {"a.b": 2, "c": "z"}]
    with pytest.raises(UsageError):
        grid([Vary.parse("a=1"), Vary.parse("a=2")])


def test_trial_seeds_are_reproducible_distinct_and_in_range():
    seeds = [trial_seed(7, k) for k in range(2000)]
    assert seeds == [trial_seed(7, k) for k in range(2000)]
    assert len(set(seeds)) == len(seeds)
    assert all(0 <= s < 2**63 for s in seeds)
    assert trial_seed(8, 0) != trial_seed(7, 0)


def test_store_appends_atomically_and_dedups(tmp_path):
    st = ResultStore(tmp_path / "c")
    assert not st.exists() and st.read() is None and not (tmp_path / "c").exists()
    st.write_manifest({"trials": 3})
    st.append([{"trial": 2, "x": 1.0, "e": None}])
    st.append([{"trial": 0, "x": None, "e": "bad"}, {"trial": 2, "x": 9.0, "e": None}])
    # a crash mid-write leaves only a .tmp file, which is ignored
    (st.parts_dir / "part-000099.parquet.tmp").write_bytes(b"PAR1 truncated")
    t = st.read()
    assert t.column("trial").to_pylist() == [0, 2]
    assert t.column("x").to_pylist() == [None, 1.0]
    assert st.finished_trials() == {0, 2}
    final = st.consolidate()
    assert final.is_file() and not any(p.suffix == ".tmp" for p in tmp_path.joinpath("c").iterdir())
    assert pq.read_table(final).column("trial").to_pylist() == [0, 2]


def test_campaign_rows_and_report_carry_the_missions_goal():
    """A mission with a goal: each row says whether and when it was reached, the same from the
    compiled loop (every step) as from the reference integrator, and the report adds a
    goal_reached rate and the distribution of goal times; without a goal nothing changes."""
    import pyarrow as pa
    from conftest import REPO
    from fleetctl.sim import compiled
    from fleetctl.campaign.report import GUARANTEES, summarize
    from fleetctl.campaign.trial import run_trial
    from fleetctl.mission import load_mission

    base = load_mission(REPO / "tests" / "data" / "sweep_small.yaml")
    th = {"collision_distance": 0.05, "alignment_tol": 0.05}
    m = base.with_overrides({"goal": {"velocity_spread": 0.6, "hold_s": 0.3}})
    assert compiled.supports(m)
    # a goal the compiled loop cannot evaluate sends the mission to the reference integrator
    assert not compiled.supports(base.with_overrides({"goal": {"position_spread": 1.0}}))
    rows = []
    for trial in range(12):
        fast = run_trial(m, trial, 0, {}, 1000 + trial, th, engine="compiled")
        ref = run_trial(m, trial, 0, {}, 1000 + trial, th, engine="reference")
        assert fast["engine"] == "compiled" and ref["engine"] == "reference"
        assert fast["goal_reached"] == ref["goal_reached"]
        if fast["goal_reached"]:
            assert fast["goal_time_s"] == pytest.approx(ref["goal_time_s"], abs=1e-9)
        else:
            assert fast["goal_time_s"] is None and ref["goal_time_s"] is None
        rows.append(fast)
    assert any(r["goal_reached"] for r in rows) and not all(r["goal_reached"] for r in rows)
    rep = summarize(pa.Table.from_pylist(rows), {"varies": []})
    assert rep["guarantees"] == list(GUARANTEES) + ["goal_reached"]
    reached = [r["goal_time_s"] for r in rows if r["goal_reached"]]
    assert rep["overall"]["goal_reached"] == pytest.approx(len(reached) / len(rows))
    assert rep["goal_time_s"]["n"] == len(reached) and rep["goal_never_reached"] == len(rows) - len(reached)
    assert rep["goal_time_s"]["median"] == pytest.approx(float(np.median(reached)))
    plain = [run_trial(base, t, 0, {}, 1000 + t, th) for t in range(3)]
    assert all(r["goal_reached"] is None and r["goal_time_s"] is None for r in plain)
    rep0 = summarize(pa.Table.from_pylist(plain), {"varies": []})
    assert rep0["guarantees"] == list(GUARANTEES) and "goal_time_s" not in rep0


def test_batch_sizer_targets_measured_work_and_shrinks_at_the_tail():
    from fleetctl.campaign.runner import BatchSizer

    s = BatchSizer(target_s=0.5, first=2, tail=4, cap=10_000)
    assert s.cost_s is None and s.size(10_000, 2) == 2  # nothing measured yet: a small probe
    s.observe(2, 0.010)  # 5 ms per trial
    assert s.cost_s == pytest.approx(0.005)
    assert s.size(10_000, 2) == 100  # 0.5 s of work
    assert s.size(400, 2) == 50  # at most 1/4 of what is left per worker slot
    assert s.size(3, 2) == 1 and s.size(0, 2) == 1
    s.observe(98, 49.0)  # the next trials cost 0.5 s each: batches follow the mean cost
    assert s.cost_s == pytest.approx(49.01 / 100) and s.size(10_000, 2) == 1
    fast = BatchSizer(target_s=0.5, cap=300)
    fast.observe(1000, 0.001)
    assert fast.size(10**9, 1) == 300  # bounded, so progress and resume stay fine-grained
    fixed = BatchSizer(fixed=7)
    fixed.observe(10, 100.0)
    assert fixed.size(3, 2) == 7 == fixed.size(10**6, 64)  # --chunk overrides everything


def test_a_trials_row_depends_only_on_the_campaign_and_its_index():
    """Batches of any composition and order give trial k the same row (all but wall_s), and the
    same as run_trial with the planned (combo, params, seed)."""
    from conftest import REPO
    from fleetctl.campaign.runner import plan, work_of
    from fleetctl.campaign.trial import run_batch, run_trial
    from fleetctl.mission import load_mission

    m = load_mission(REPO / "tests" / "data" / "sweep_small.yaml")
    manifest = {"trials": 9, "seed": 11, "engine": "auto", "thresholds": {"collision_distance": 0.05, "alignment_tol": 0.05},
                "varies": [{"path": "gains.velocity_gain", "values": [0.5, 2.0, 3.0]}]}
    work = work_of(manifest, m, "t")
    items = plan(manifest)
    assert [it[0] for it in items] == list(range(9)) and [it[1] for it in items] == [k % 3 for k in range(9)]
    assert all(it[3] == trial_seed(11, it[0]) and it[2] == {"gains.velocity_gain": (0.5, 2.0, 3.0)[it[1]]}
               for it in items)

    def strip(rows):
        return {r["trial"]: {k: v for k, v in r.items() if k != "wall_s"} for r in rows}

    whole, busy = run_batch(work, list(range(9)))
    assert busy > 0 and [r["trial"] for r in whole] == list(range(9))
    pieces = run_batch(work, [7, 2, 5])[0] + run_batch(work, [0])[0] + run_batch(work, [8, 6, 4, 3, 1])[0]
    assert strip(pieces) == strip(whole)
    one = [run_trial(m, *it, manifest["thresholds"]) for it in items]
    assert strip(one) == strip(whole)
    # another campaign seed gives trial 0 another row (the comparisons above can fail)
    other = work_of({**manifest, "seed": 12}, m, "t")
    assert strip(run_batch(other, [0])[0])[0] != strip(whole)[0]


def test_tune_allocator_stops_the_page_faults_of_a_frozen_mmap_threshold():
    """With MALLOC_TRIM_THRESHOLD_ set (as Dask's nanny sets it for every worker), each 2 MiB
    temporary array is a fresh mmap whose pages fault in again; after tune_allocator they are
    reused from the heap."""
    import subprocess
    import sys

    from conftest import REPO

    code = ("import resource, numpy as np\n"
            "from fleetctl.campaign.trial import tune_allocator\n"
            "def faults():\n"
            "    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
            "    for _ in range(100):\n"
            "        np.ones(1 << 18).sum()\n"
            "    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0\n"
            "before = faults()\n"
            "ok = tune_allocator()\n"
            "faults()\n"
            "print(before, ok, faults())\n")
    env = {**__import__("os").environ, "MALLOC_TRIM_THRESHOLD_": "65536", "PYTHONPATH": str(REPO)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    before, ok, after = out.stdout.split()
    assert ok == "True"
    assert int(before) > 100 * 400  # 512 pages per 2 MiB array, every time
    assert int(after) < int(before) / 20


def test_a_campaign_runs_a_mission_whose_goal_starts_late(tmp_path):
    """A goal with after_s: the campaign's warm-up (two steps of the mission) used to fail
    validation (after_s beyond its two-step duration) and stop `fleetctl sweep` before any
    trial; now it runs, and the rows honour after_s (no goal time before it)."""
    import pyarrow.parquet as pq_
    from typer.testing import CliRunner
    from conftest import REPO
    from fleetctl.cli import app
    from fleetctl.mission import load_mission
    import yaml

    base = load_mission(REPO / "tests" / "data" / "sweep_small.yaml")
    d = base.model.model_dump(mode="python", exclude_none=True)
    d["goal"] = {"velocity_spread": 0.6, "hold_s": 0.3, "after_s": 1.5}
    p = tmp_path / "late_goal.yaml"
    p.write_text(yaml.safe_dump(d))
    r = CliRunner().invoke(app, ["sweep", str(p), "--trials", "6", "--workers", "1", "--out", str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    rows = pq_.read_table(tmp_path / "c" / "results.parquet").to_pylist()
    assert len(rows) == 6
    times = [x["goal_time_s"] for x in rows if x["goal_reached"]]
    assert times and all(t >= 1.5 + 0.3 - 1e-9 for t in times)
