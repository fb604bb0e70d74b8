"""`fleetctl sim` and `fleetctl check` through typer's CliRunner: outputs, exit codes, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from fleetctl.cli import app

runner = CliRunner()


def _flock(tmp_path: Path, **over) -> Path:
    """Flocking mission whose Theorem 4.1 conditions hold: ε = r − d (ψ(r − ε) = 0), a
    connected chain at the desired distance and small velocities."""
    d = {"name": "cli_flock", "law": "flocking", "dim": 2, "duration": 0.5, "dt": 0.02, "seed": 3,
         "agents": {"count": 4, "input_bound": [1.0, 1.5, 2.0, 2.5], "sensing_radius": 2.0,
                    "initial": {"position": [[0, 0], [1, 0], [2, 0], [3, 0]],
                                "velocity": {"box": [[-0.05, 0.05], [-0.05, 0.05]]}}},
         "hysteresis": 1.0, "potential": {"desired_distance": 1.0, "psi_max": 1.0}}
    d.update(over)
    p = tmp_path / "flock.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    return p


def test_sim_writes_summary_trajectory_and_figures(tmp_path):
    m = _flock(tmp_path)
    out = tmp_path / "run"
    res = runner.invoke(app, ["sim", str(m), "--out", str(out), "--duration", "0.4", "--seed", "5"])
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    for key in ("mission", "law", "n_agents", "dim", "duration_s", "steps", "wall_s", "min_pair_distance",
                "min_obstacle_clearance", "edges_lost", "connected_throughout", "strongly_connected_throughout",
                "max_input_ratio", "clamp_engaged_steps", "final_velocity_spread", "final_position_spread",
                "energy_increase_max", "leader_tracking_error_final", "theorem_conditions"):
        assert key in s, key
    assert s["mission"] == "cli_flock" and s["n_agents"] == 4 and s["steps"] == 20 and s["seed"] == 5
    assert s["duration_s"] == pytest.approx(0.4)
    assert s["min_obstacle_clearance"] is None and s["leader_tracking_error_final"] is None
    assert s["strongly_connected_throughout"] is None
    assert s["theorem_conditions"]["all_hold"] is True
    assert s["edges_lost"] == 0 and s["clamp_engaged_steps"] == 0 and s["max_input_ratio"] <= 1
    tr = np.load(out / "trajectory.npz")
    T = tr["t"].shape[0]
    assert tr["p"].shape == tr["v"].shape == tr["u"].shape == (T, 4, 2)
    assert tr["sigma"].shape == (T, 4) and tr["input_bound"].shape == (4,)
    assert tr["t"][-1] == pytest.approx(0.4)
    for fig in ("trajectories.png", "inputs.png", "states.png", "energy.png"):
        assert (out / fig).stat().st_size > 5000
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(s["outputs"]["figures"]) == sorted(["trajectories.png", "inputs.png", "states.png", "energy.png"])
    # rerun replaces the earlier output; --no-plots writes no figures
    res = runner.invoke(app, ["sim", str(m), "--out", str(out), "--no-plots"])
    assert res.exit_code == 0, res.output
    assert not (out / "inputs.png").exists() and (out / "summary.json").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_sim_table_shows_the_units_of_its_rows(tmp_path):
    """The summary table's labels carry their units in brackets; rich read "[m]" as markup and
    dropped it ("min pair distance" without its unit)."""
    m = _flock(tmp_path)
    res = runner.invoke(app, ["sim", str(m), "--duration", "0.2"])
    assert res.exit_code == 0, res.output
    assert "min pair distance [m]" in res.output and "wall time [s]" in res.output


def test_sim_is_deterministic_for_a_seed(tmp_path):
    m = _flock(tmp_path)
    a, b, c = (tmp_path / x for x in "abc")
    for out, seed in ((a, "1"), (b, "1"), (c, "2")):
        assert runner.invoke(app, ["sim", str(m), "--out", str(out), "--seed", seed, "--no-plots"]).exit_code == 0
    ta, tb, tc = (np.load(x / "trajectory.npz") for x in (a, b, c))
    assert np.array_equal(ta["p"], tb["p"]) and np.array_equal(ta["u"], tb["u"])
    assert not np.array_equal(ta["v"][0], tc["v"][0])


@pytest.mark.parametrize("bad,field", [
    ({"agents": {"count": 2, "mass": [1, 2, 3]}}, "agents.mass"),
    ({"hysteresis": 5.0}, "hysteresis"),
    ({"bogus": 1}, "bogus"),
])
def test_bad_mission_is_one_line_exit_2_and_nothing_written(tmp_path, bad, field):
    m = _flock(tmp_path, **bad)
    out = tmp_path / "never"
    for cmd in (["sim", str(m), "--out", str(out)], ["check", str(m)], ["check", str(m), "--json"]):
        res = runner.invoke(app, cmd)
        assert res.exit_code == 2, res.output
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and f"{m}: {field}: " in lines[0], res.output
        assert "Traceback" not in res.output
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["flock.yaml"]


def test_bad_arguments_are_one_line(tmp_path):
    m = _flock(tmp_path)
    res = runner.invoke(app, ["sim", str(m), "--duration", "-3", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "--duration" in res.output and len(res.output.strip().splitlines()) == 1
    res = runner.invoke(app, ["sim", str(tmp_path / "missing.yaml")])
    assert res.exit_code == 2 and "missing.yaml: file not found" in res.output
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "precious.txt").write_text("keep me")
    res = runner.invoke(app, ["sim", str(m), "--out", str(foreign)])
    assert res.exit_code == 2 and "not an earlier fleetctl output" in res.output
    assert (foreign / "precious.txt").read_text() == "keep me"


def test_error_during_writing_leaves_nothing_half_written(tmp_path, monkeypatch):
    import fleetctl.plots as plots

    def boom(result, out):
        (Path(out) / "trajectories.png").write_bytes(b"partial")
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(plots, "write_figures", boom)
    m = _flock(tmp_path)
    out = tmp_path / "run"
    res = runner.invoke(app, ["sim", str(m), "--out", str(out)])
    assert res.exit_code == 70 and "disk on fire" in res.output and "Traceback" not in res.output
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flock.yaml"]


def test_check_json_is_only_json_and_exit_codes_follow_the_conditions(tmp_path):
    good = _flock(tmp_path)
    res = runner.invoke(app, ["check", str(good), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["mission"] == "cli_flock" and d["law"] == "flocking" and d["all_hold"] is True
    assert all({"name", "theorem", "value", "bound", "holds", "detail"} <= set(c) for c in d["conditions"])
    # thesis Example 4.1 style ε = 0.1: (4.14) cannot hold -> exit 1, and says why
    bad = _flock(tmp_path, hysteresis=0.1, name="eps_small")
    res = runner.invoke(app, ["check", str(bad), "--json"])
    assert res.exit_code == 1
    d = json.loads(res.stdout)
    assert d["all_hold"] is False
    failing = [c for c in d["conditions"] if not c["holds"] and c.get("required", True)]
    assert any("(4.14)" in c["name"] for c in failing)
    res = runner.invoke(app, ["check", str(bad)])
    assert res.exit_code == 1 and "(4.14)" in res.output and "fail" in res.output


def test_check_digraph_reports_the_gain_condition(tmp_path, mission_dict):
    p = tmp_path / "dg.yaml"
    p.write_text(yaml.safe_dump(mission_dict))
    res = runner.invoke(app, ["check", str(p), "--json"])
    d = json.loads(res.stdout)
    gc = d["gain_condition"]
    assert set(gc) >= {"threshold", "value", "holds"}
    assert gc["value"] == pytest.approx(4.0)  # κ2²/κ1 = 2²/1
    assert res.exit_code == (0 if d["all_hold"] else 1)
    # κ2 below the threshold of the directed 3-cycle (threshold 1/6 for M = diag(1, 2, 3)? computed by theory)
    mission_dict["gains"] = {"kappa1": 10.0, "kappa2": 0.1}
    p.write_text(yaml.safe_dump(mission_dict))
    res = runner.invoke(app, ["check", str(p), "--json"])
    d = json.loads(res.stdout)
    assert res.exit_code == 1 and d["gain_condition"]["holds"] is False
    assert d["gain_condition"]["value"] == pytest.approx(0.001)


def test_sim_fails_cleanly_when_redrawing_never_meets_the_conditions(tmp_path):
    d = {"name": "never", "law": "consensus-proximity", "dim": 2, "duration": 1.0,
         "agents": {"count": 15, "sensing_radius": 5.0,
                    "initial": {"position": {"box": [[0, 10], [0, 10]]}, "resample_until_valid": True,
                                "max_draws": 5}},
         "hysteresis": 1.0, "potential": {"psi_max": 100.0}}
    m = tmp_path / "never.yaml"
    m.write_text(yaml.safe_dump(d))
    out = tmp_path / "out"
    res = runner.invoke(app, ["sim", str(m), "--out", str(out)])
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "never held after 5 draws" in lines[0] and "(3.38)" in lines[0]
    assert not out.exists()
    res = runner.invoke(app, ["check", str(m), "--json"])  # check reports instead of failing
    assert res.exit_code == 1 and json.loads(res.stdout)["initial_state"]["draws"] == 5


@pytest.mark.parametrize("argv,needle", [
    (["sim", "m.yaml", "--duration", "abc"], "Invalid value for '--duration'"),
    (["sim"], "Missing argument"),
    (["sim", "m.yaml", "--bogus"], "No such option: --bogus"),
    (["nosuchcmd"], "No such command"),
])
def test_entry_point_prints_usage_errors_on_one_line(monkeypatch, capsys, argv, needle):
    from fleetctl.cli import main

    monkeypatch.setattr("sys.argv", ["fleetctl", *argv])
    with pytest.raises(SystemExit) as ei:
        main()
    assert ei.value.code == 2
    out = capsys.readouterr()
    lines = [ln for ln in (out.out + out.err).splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], lines


def test_entry_point_keeps_command_exit_codes(monkeypatch, capsys, tmp_path):
    from fleetctl.cli import main

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    bad = _flock(tmp_path / "a", hysteresis=0.1, name="eps_small")
    good = _flock(tmp_path / "b")
    for argv, code in ((["check", str(bad), "--json"], 1), (["check", str(good), "--json"], 0),
                       (["--help"], 0), ([], 2)):
        monkeypatch.setattr("sys.argv", ["fleetctl", *argv])
        with pytest.raises(SystemExit) as ei:
            main()
        assert (ei.value.code or 0) == code, argv
    capsys.readouterr()
