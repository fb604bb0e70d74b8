"""`fleetctl check` repairs missions (fleetctl.certify): nearest certifying values, re-checked and
tight, the repaired file (ruamel round trip), and the guarantees of repaired missions in the
ideal model over random initial states that meet their preconditions.

Nothing is computed at collection: the missions and their certifying parameters are listed
here (and a test asserts the lists are what the code finds), the suggestions are computed once
per process by the session fixture ``suggested``.
"""

from __future__ import annotations

import difflib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from fleetctl.certify import (
    PARAMS,
    certified_boundary,
    certify,
    fix_command,
    free_params,
    preferred,
    reference_state,
    repair,
    search,
    suggest,
    write_fixed,
)
from fleetctl.certify.params import velocity_centre
from fleetctl.cli import app
from fleetctl.mission import load_mission
from fleetctl.mission.loader import mission_from_dict
from fleetctl.state import FleetState
from fleetctl.theory.check import check_mission

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"

#: the shipped missions whose theorem fails, and the parameters that certify each alone
CERTIFYING = {
    "directed_flock_12": [], "directed_flock_equal_radii": [], "directed_flock_heterogeneous": [],
    "ex3_3_digraph_leader_circle": [],
    "ex3_5_proximity_consensus": ["potential.psi_max"],
    "ex3_6_proximity_leader": ["potential.psi_max"],
    "ex3_7_proximity_accel_leader": ["potential.psi_max"],
    "ex4_1_flocking": [], "ex4_2_flocking_leader": [], "ex4_3_flocking_obstacles": [], "ex4_4_leader_obstacles": [],
    "flock_12": ["agents.input_bound"],
    "flock_3": ["agents.input_bound", "leader.velocity", "agents.initial.velocity"],
    "leader_flock_5": ["agents.input_bound", "leader.velocity", "agents.initial.velocity"],
    "patrol_6": [],
}
FIXES = [(stem, p) for stem, ps in CERTIFYING.items() for p in ps]


@pytest.fixture(scope="session")
def suggested():
    """stem -> (mission, report, suggestions without pairs), computed on first use."""
    cache: dict = {}

    def get(stem: str):
        if stem not in cache:
            m = load_mission(MISSIONS / f"{stem}.yaml")
            rep = certify(m)
            cache[stem] = (m, rep, tuple(suggest(m, rep, pairs=False)))
        return cache[stem]

    return get


def test_failing_missions_are_the_listed_ones():
    failing = {p.stem for p in MISSIONS.glob("*.yaml") if not certify(load_mission(p)).all_hold}
    assert failing == set(CERTIFYING)


def test_directed_law_has_no_free_parameters():
    # Theorem 4.5 is only evaluated at t0 (docs/theory.md): --fix does not search it
    assert free_params(load_mission(MISSIONS / "directed_flock_12.yaml")) == []


@pytest.mark.parametrize("stem", sorted(CERTIFYING))
def test_every_suggestion_is_rechecked_and_tight(stem, suggested):
    m, rep, ss = suggested(stem)
    assert [s.param for s in ss] == free_params(m)
    assert [s.param for s in ss if s.certifies] == CERTIFYING[stem]
    for s in ss:
        if s.value is None:
            assert "alone makes it hold" in s.text
            continue
        p = PARAMS[s.param]
        r2 = certify(m.with_overrides(s.overrides))
        if s.holds_after:
            assert r2.all_hold, s.text
        else:  # only the named condition is fixed; the theorem still fails
            assert not r2.all_hold and r2.condition(s.condition).holds
        # tight: 5 % short of the value (towards the current one) fails again
        short = s.x * (0.95 if s.direction == ">=" else 1.05)
        r3 = certify(m.with_overrides(p.overrides(m, short)))
        target = (lambda r: r.all_hold) if s.holds_after else (lambda r: r.condition(s.condition).holds)
        assert not target(r3), f"{stem}: {s.param} 5 % short ({short:g}) still holds"
        assert s.tight is True


def test_shipped_suggestion_values(suggested):
    def val(stem, param):
        return next(s for s in suggested(stem)[2] if s.param == param)

    v = val("flock_3", "agents.initial.velocity")
    assert v.value == pytest.approx(0.178, rel=0.01) and v.direction == "<="
    # Ω (3.38) with the proof's bound V(t0) + q·ψ(r − ε) < ψ̂ (docs/theory.md)
    assert val("ex3_5_proximity_consensus", "potential.psi_max").value == 2070.0
    assert val("ex3_6_proximity_leader", "potential.psi_max").value == 1710.0
    assert val("ex3_7_proximity_accel_leader", "potential.psi_max").value == 2390.0
    # the offered repair is the first one that adds no lint warning
    assert val("flock_3", "agents.input_bound").new_warnings == ["input_authority"]
    assert preferred(suggested("flock_3")[2]).param == "leader.velocity"
    assert preferred(suggested("flock_12")[2]).param == "agents.input_bound"  # the only one


def _random_states(m, k: int, rng, jitter: float = 0.02) -> list[FleetState]:
    """k random initial states meeting every precondition of ``m``: fresh draws from its boxes
    (redrawn as it asks), or for explicit states the mission's own with each velocity pulled
    towards the reference velocity by a random factor in [0, 1] plus a random ±0.02 m/s, and
    positions jittered by ±jitter m unless a pair sits within 0.05 m of r (a jitter would add an
    edge at ψ̂ there). Draws that fail a precondition are dropped."""
    from fleetctl.mission.sampling import draw_initial_state, is_random

    ref = reference_state(m)
    explicit = not is_random(m)
    if explicit:
        d = np.linalg.norm(ref.p[:, None] - ref.p[None], axis=2)[np.triu_indices(ref.p.shape[0], 1)]
        jitter = 0.0 if np.any(np.abs(d - float(np.min(m.radius))) < 0.05) else jitter
    out, tries = [], 0
    while len(out) < k and tries < 50 * k:
        tries += 1
        if not explicit:
            st = draw_initial_state(m, np.random.default_rng(int(rng.integers(1 << 30))), check=check_mission).state
        else:
            c = velocity_centre(m)
            u = rng.uniform(0, 1, (ref.p.shape[0], 1))
            st = FleetState(t=0.0, p=ref.p + rng.uniform(-jitter, jitter, ref.p.shape),
                            v=c + u * (ref.v - c) + rng.uniform(-0.02, 0.02, ref.v.shape))
        if check_mission(m, st).all_hold:
            out.append(st)
    assert len(out) == k, f"only {len(out)} of {tries} draws meet the preconditions"
    return out


def _guarantees(m, st, duration=None) -> dict:
    from fleetctl.sim import compiled

    if compiled.supports(m):
        return compiled.simulate_summary(m, state=st, duration=duration)
    from fleetctl.sim import simulate

    return simulate(m, state=st, check=False, duration=duration).summary


@pytest.mark.parametrize("stem,param", [
    pytest.param(s, p, id=f"{s}-{p}", marks=[pytest.mark.slow] if "proximity" in s else []) for s, p in FIXES])
def test_fixed_mission_passes_and_shows_the_guarantees(stem, param, suggested, tmp_path):
    """--fix P yields a file `check` accepts (exit 0), and the ideal model of it keeps the
    theorem's guarantees from random states meeting its preconditions: no edge lost, no
    collision, clamp never engaged, the energy never rising between switches (V̇ ≤ 0)."""
    m, rep, _ = suggested(stem)
    rp = repair(m, [param], rep)
    out = tmp_path / "fixed.yaml"
    write_fixed(MISSIONS / f"{stem}.yaml", out, rp)
    m2 = load_mission(out)
    assert certify(m2).all_hold
    res = CliRunner().invoke(app, ["check", str(out), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["all_hold"] is True
    prox = m2.model.law == "consensus-proximity"
    states = _random_states(m2, 3 if prox else 12, np.random.default_rng(5))
    for st in states:
        s = _guarantees(m2, st, duration=10.0 if prox else None)
        assert s["edges_lost"] == 0 and (s["clamp_engaged_steps"] or 0) == 0 and s["min_pair_distance"] > 0, \
            (param, s["edges_lost"], s["clamp_engaged_steps"], s["min_pair_distance"])
        assert s["energy_increase_max"] <= 1e-9 * max(abs(s["energy_initial"]), 1.0), s["energy_increase_max"]


def test_round_trip_keeps_the_rest_of_the_file(tmp_path):
    src = MISSIONS / "flock_3.yaml"
    rp = repair(load_mission(src), ["agents.initial.velocity"])
    out = tmp_path / "f.yaml"
    text = write_fixed(src, out, rp)
    a, b = src.read_text().splitlines(), text.splitlines()
    removed = [ln for ln in difflib.ndiff(a, b) if ln.startswith("- ")]
    added = [ln for ln in difflib.ndiff(a, b) if ln.startswith("+ ")]
    assert len(removed) == 1 and "velocity: [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]" in removed[0]
    assert len(added) == 2
    assert "# fleetctl check --fix: agents.initial.velocity" in added[0] and "energy bound" in added[0]
    assert "    velocity: [[0.822, 0.0], [0.822, 0.0], [0.822, 0.0]]" in added[1]
    # every comment line of the source is still there, in order
    assert [ln for ln in a if ln.lstrip().startswith("#")] == [
        ln for ln in b if ln.lstrip().startswith("#") and "fleetctl check --fix" not in ln]


# the mission: a new user's 5-quadrotor leader-follower flock (r = 12, d = 6, ε = 0.5,
# leader at 1 m/s, followers at rest, informed agents 1 and 2)
LEADER5 = """# a new user's first leader-follower flock
name: leader5
law: flocking
dim: 2
duration: 60.0
dt: 0.02
seed: 1
agents:
  count: 5
  input_bound: 2.0
  sensing_radius: 12.0
  initial:
    position: [[0, 0], [6, 0], [12, 0], [3, 5.196], [9, 5.196]]
    velocity: [[0, 0], [0, 0], [0, 0], [0, 0], [0, 0]]
hysteresis: 0.5
potential: {kind: flocking, desired_distance: 6.0}
leader:
  position: [6.0, 2.0]
  velocity: [1.0, 0.0]
  informed: [1, 2]
  gain: 1.0
flight:
  min_separation: 1.0
"""


def test_two_parameters_and_missing_keys(tmp_path):
    src = tmp_path / "leader5.yaml"
    src.write_text(LEADER5)
    m = load_mission(src)
    rp = repair(m, ["agents.initial.velocity", "gains.leader_position_gain"])
    assert rp.report.all_hold and len(rp.changes) == 2
    out = tmp_path / "l5.yaml"
    text = write_fixed(src, out, rp)
    assert "gains: {leader_position_gain:" in text  # the key the file did not have
    assert certify(load_mission(out)).all_hold
    assert text.startswith("# a new user's first leader-follower flock\n")


def test_monotone_parameters_move_the_energy_monotonically():
    """The parameters documented as monotone: V̄/V̂ along a grid never turns."""
    m = load_mission(MISSIONS / "flock_3.yaml")

    def ratio(name, x):
        c = check_mission(m.with_overrides(PARAMS[name].overrides(m, x))).condition("energy bound")
        return float(c.value) / float(c.bound)

    for name, xs, sign in (("agents.initial.velocity", np.linspace(0, 1, 15), +1),
                           ("potential.psi_max", np.geomspace(0.01, 1e3, 15), -1),
                           ("agents.input_bound", np.geomspace(0.5, 100, 15), -1),
                           ("gains.velocity_gain", np.geomspace(0.01, 100, 15), +1),
                           ("leader.gain", np.geomspace(0.01, 0.7, 15), +1)):
        v = np.array([ratio(name, float(x)) for x in xs])
        assert np.all(sign * np.diff(v) >= -1e-12 * np.abs(v[1:])), (name, v)


def test_psi_max_moves_the_proximity_bounds_monotonically():
    """(3.31): ψ ≤ s²/(r − s) whatever ψ̂, so the proof's V(t0) + q·ψ(r − ε) over ψ̂ falls as ψ̂
    grows (on Example 3.6's accepted draw)."""
    m = load_mission(MISSIONS / "ex3_6_proximity_leader.yaml")
    st = reference_state(m)
    v = [check_mission(m.with_overrides({"potential.psi_max": float(x)}), st).condition("of the proof")
         for x in np.geomspace(50, 1e5, 15)]
    r = np.array([float(c.value) / float(c.bound) for c in v])
    assert np.all(np.diff(r) < 0), r


def test_hysteresis_boundary_on_a_chain():
    """A leaderless chain whose only obstacle is ψ(r − ε): the boundary is where the new-edge
    term fits, exactly, and monotone up to r − d."""
    d = {"name": "chain", "law": "flocking", "dim": 2, "duration": 10.0, "agents": {
        "count": 4, "sensing_radius": 2.0, "input_bound": 2.0,
        "initial": {"position": [[1.0 * k, 0.0] for k in range(4)], "velocity": [[0.0, 0.0]] * 4}},
        "hysteresis": 0.2, "potential": {"desired_distance": 1.0}}
    m = mission_from_dict(d)
    s = search(m, "hysteresis")
    assert s.holds_after and s.direction == ">=" and 0.2 < s.value <= 1.0
    assert not certify(m.with_overrides({"hysteresis": s.value * 0.95})).all_hold
    assert certify(m.with_overrides({"hysteresis": s.value})).all_hold


def test_fix_command_prefers_a_clean_repair(suggested):
    line = fix_command(MISSIONS / "flock_3.yaml")
    # agents.input_bound certifies first but adds input_authority: the clean leader speed is offered
    assert line.startswith("fleetctl check ") and " --fix leader.velocity " in line and "--out" in line
    assert "flock_3_fixed.yaml" in line and "adds warning" not in line
    assert fix_command(MISSIONS / "flock_3.yaml", suggestions=suggested("flock_3")[2]) == line
    assert fix_command(MISSIONS / "mixed_flock_6.yaml") is None  # holds
    # the only certifying parameter adds a warning: offered, and said so
    line12 = fix_command(MISSIONS / "flock_12.yaml", suggestions=suggested("flock_12")[2])
    assert " --fix agents.input_bound " in line12 and "adds warning: input_authority" in line12
    assert fix_command(MISSIONS / "ex4_1_flocking.yaml", suggestions=suggested("ex4_1_flocking")[2]) is None


def test_certified_boundary_failing_and_holding():
    m = load_mission(MISSIONS / "flock_3.yaml")
    b = certified_boundary(m, "agents.initial.velocity")
    assert not b.holds_now and b.direction == "<=" and b.boundary == pytest.approx(0.178 / 1.0, rel=0.01)
    q = load_mission(MISSIONS / "mixed_flock_6.yaml")  # holds with ε = 3: where it stops holding
    bq = certified_boundary(q, "hysteresis")
    assert bq.holds_now and bq.direction == ">=" and 0 < bq.boundary < bq.current
    assert certify(q.with_overrides({"hysteresis": bq.boundary})).all_hold
    assert not certify(q.with_overrides({"hysteresis": bq.boundary * 0.95})).all_hold


def test_run_refusal_offers_the_fix_command(monkeypatch):
    """`run` refuses an uncertified mission in one line that carries the exact --fix command
    (the clean repair), and `--force` still flies; a mission without a file gets no command."""
    from types import SimpleNamespace

    from fleetctl.errors import SafetyAbort
    from fleetctl.runtime import preflight

    monkeypatch.chdir(ROOT)
    m = load_mission("missions/flock_3.yaml")
    theorem = certify(m).to_dict()
    ctx = SimpleNamespace(opts=SimpleNamespace(force=False), mission=m, log=None)
    with pytest.raises(SafetyAbort) as ei:
        preflight.require_theorems(ctx, theorem)
    msg = str(ei.value)
    assert "\n" not in msg and msg.endswith("(use --force to fly anyway)")
    assert ("; certified repair: fleetctl check missions/flock_3.yaml --fix leader.velocity "
            "--out missions/flock_3_fixed.yaml (holds with leader speed") in msg
    events = []
    forced = SimpleNamespace(opts=SimpleNamespace(force=True), mission=m,
                             log=SimpleNamespace(event=lambda what, detail=None: events.append(what)))
    preflight.require_theorems(forced, theorem)
    assert events == ["theorem conditions fail, flying anyway (--force)"]
    d = mission_from_dict(json.loads(json.dumps(m.model.model_dump(mode="json", exclude_none=True))))
    with pytest.raises(SafetyAbort) as ei:
        preflight.require_theorems(SimpleNamespace(opts=ctx.opts, mission=d, log=None), theorem)
    assert "certified repair" not in str(ei.value)


def test_sweep_certification_reports_the_boundary_beside_each_value():
    from fleetctl.certify.boundary import sweep_certification

    m = load_mission(MISSIONS / "mixed_flock_6.yaml")
    c = sweep_certification(m, [("hysteresis", [0.5, 1.0, 3.0]), ("leader.gain", [1.0])])
    assert [(e["value"], e["certified"]) for e in c["by_value"]] == [
        (0.5, False), (1.0, True), (3.0, True), (1.0, None)]  # no leader: leader.gain is not valid
    (b,) = c["boundaries"]
    assert b["param"] == "hysteresis" and b["holds_now"] and b["direction"] == ">=" and 0.5 < b["boundary"] < 1.0
    assert certify(m.with_overrides({"hysteresis": b["boundary"]})).all_hold


def _cli(*args):
    return CliRunner().invoke(app, ["check", *map(str, args)])


def test_cli_json_schema_and_exit_codes(tmp_path):
    r = _cli(MISSIONS / "flock_3.yaml", "--json")
    assert r.exit_code == 1
    d = json.loads(r.stdout)
    assert d["suggestions"] and d["warnings"] == []
    for s in d["suggestions"]:
        assert {"param", "value", "condition", "holds_after"} <= set(s)
    assert {s["param"] for s in d["suggestions"] if s["holds_after"]} == set(CERTIFYING["flock_3"])
    r = _cli(MISSIONS / "mixed_flock_6.yaml", "--json")
    d = json.loads(r.stdout)
    assert r.exit_code == 0 and d["suggestions"] == [] and d["warnings"] == []
    # Example 3.6 at the thesis's scale (r = 5, ε = 1): a GPS-grade estimate cannot hold its band,
    # and its ideal run needs a 3.77 m link, 1.23 m inside r (< 2σ_rel = 1.41 m)
    r = _cli(MISSIONS / "ex3_6_proximity_leader.yaml", "--json")
    d = json.loads(r.stdout)
    assert {w["kind"] for w in d["warnings"]} == {"estimate_error", "link_margin"}
    assert all({"kind", "detail", "value", "bound"} <= set(w) for w in d["warnings"])
    r = _cli(MISSIONS / "ex3_6_proximity_leader.yaml", "--json", "--position-error", "0.05")
    assert json.loads(r.stdout)["warnings"] == []
    # --fix then check: exit 0, the written file named
    out = tmp_path / "f3.yaml"
    r = _cli(MISSIONS / "flock_3.yaml", "--fix", "agents.initial.velocity", "--out", out, "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["all_hold"] and d["written"] == str(out) and out.exists()


@pytest.mark.parametrize("args,msg", [
    (["--fix", "kappa9", "--out", "X"], "unknown parameter 'kappa9'"),
    (["--fix", "gains.kappa1", "--out", "X"], "not a free parameter"),
    (["--fix", "hysteresis", "--out", "X"], "no value of hysteresis"),
    (["--fix", "agents.initial.velocity"], "--fix needs --out"),
    (["--out", "X"], "--out needs --fix"),
    (["--fix", "agents.initial.velocity", "--out", "missions/flock_3.yaml"], "is the source mission"),
    (["--position-error", "-1"], "--position-error"),
])
def test_cli_bad_arguments_are_one_line_exit_2(args, msg, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    args = [str(tmp_path / "x.yaml") if a == "X" else a for a in args]
    r = _cli("missions/flock_3.yaml", *args)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and msg in lines[0], r.stderr
    assert not (tmp_path / "x.yaml").exists()


def test_cli_fix_refuses_when_it_already_holds(tmp_path):
    r = _cli(MISSIONS / "mixed_flock_6.yaml", "--fix", "hysteresis", "--out", tmp_path / "q.yaml")
    assert r.exit_code == 2 and "already holds" in r.stderr


def test_cli_table_and_the_real_command(tmp_path):
    """The table names the suggestions and the offered repair; the installed command (a real
    process) exits 1 on a failing mission and 2 with a one-line error."""
    r = _cli(MISSIONS / "flock_3.yaml")
    assert r.exit_code == 1
    assert "suggestions" in r.stdout and "agents.initial.velocity" in r.stdout
    assert "repair: fleetctl check" in r.stdout and "--fix leader.velocity" in r.stdout
    p = subprocess.run([sys.executable, "-m", "fleetctl", "check", "missions/ex3_6_proximity_leader.yaml",
                        "--fix", "potential.psi_max", "--out", str(tmp_path / "e.yaml")],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert "potential.psi_max 100 -> 1710" in (tmp_path / "e.yaml").read_text()
    p = subprocess.run([sys.executable, "-m", "fleetctl", "check", "missions/flock_3.yaml", "--fix", "nope",
                        "--out", str(tmp_path / "n.yaml")], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
