"""Every file in missions/ validates, is checked, and simulates (short runs); the thesis-example
files carry the thesis's numbers; the quick-start mission shows every guarantee."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import MISSIONS
from fleetctl.cli import app
from fleetctl.mission import load_mission
from fleetctl.sim import simulate

FILES = sorted(MISSIONS.glob("*.yaml"))
runner = CliRunner()

THESIS = ["ex3_1_digraph_consensus", "ex3_2_digraph_leader", "ex3_3_digraph_leader_circle",
          "ex3_4_digraph_accel_leader", "ex3_5_proximity_consensus", "ex3_6_proximity_leader",
          "ex3_7_proximity_accel_leader", "ex4_1_flocking", "ex4_2_flocking_leader",
          "ex4_3_flocking_obstacles", "ex4_4_leader_obstacles"]


def test_the_expected_mission_files_exist():
    names = {p.stem for p in FILES}
    for required in THESIS + ["flock_3", "flock_12", "quickstart"]:
        assert required in names, required


# missions flown on real PX4 SIH by tests/test_px4_flights.py and in the README's flown-vs-ideal table
FLOWN_ON_PX4 = ["quickstart", "leader_flock_5", "formation_6"]


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_every_mission_says_whether_it_is_meant_for_flight(path):
    """The header's first line: "# Flight: meant for flight ..." or "# Flight: not meant for
    flight ..." (thesis examples at a scale GPS-grade estimates cannot hold)."""
    first = path.read_text().splitlines()[0]
    assert first.startswith("# Flight: meant for flight") or first.startswith("# Flight: not meant for flight"), first
    if path.stem in THESIS:
        assert "not meant" in first
    if path.stem in FLOWN_ON_PX4:
        assert "not meant" not in first and "PX4" in path.read_text().split("\nname:")[0]


def test_the_quickstart_keeps_a_gps_grade_fleet_apart():
    """The README quick start is meant for flight: spacing and radius a GPS-grade fleet holds
    (relative-position errors 0.1-0.7 m, docs/px4_reference.md), quadrotors, altitude set."""
    m = load_mission(MISSIONS / "quickstart.yaml").model
    assert m.potential.desired_distance >= 3.0 and m.hysteresis >= 3.0
    assert m.flight.min_separation >= 1.0 and m.flight.altitude >= 3.0


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_mission_validates_checks_and_simulates(path):
    m = load_mission(path)
    # the theorem check of every mission (the link_margin lint's ideal run is tested in test_certify_lint)
    res = runner.invoke(app, ["check", str(path), "--json", "--no-ideal-run"])
    assert res.exit_code in (0, 1), res.output
    d = json.loads(res.stdout)
    assert d["mission"] == m.model.name and d["law"] == m.model.law
    assert d["all_hold"] == (res.exit_code == 0)
    steps = 12
    r = simulate(m, duration=steps * m.model.dt)
    s = r.summary
    assert s["steps"] == steps and s["n_agents"] == m.n_agents and s["dim"] == m.model.dim
    assert np.all(np.isfinite(r.p)) and np.all(np.isfinite(r.v)) and np.all(np.isfinite(r.u))
    assert r.p.shape[1:] == (m.n_agents, m.model.dim)
    assert s["theorem_conditions"]["law"] == m.model.law
    if m.input_bound is not None and m.model.law == "flocking":
        conds = {c["name"]: c for c in s["theorem_conditions"]["conditions"]}
        inp = [c for n, c in conds.items() if n.startswith("input condition")]
        if inp and inp[0]["holds"]:  # by construction the clamp must never engage
            assert s["clamp_engaged_steps"] == 0 and s["max_input_ratio"] <= 1 + 1e-9


def test_thesis_numbers_are_in_the_files():
    m = {n: load_mission(MISSIONS / f"{n}.yaml") for n in THESIS}
    for n in THESIS[:4]:
        assert m[n].n_agents == 6 and np.array_equal(m[n].mass, np.arange(1, 7))
    assert m["ex3_1_digraph_consensus"].gain("kappa1") == 4 and m["ex3_1_digraph_consensus"].gain("kappa2") == 3
    assert m["ex3_4_digraph_accel_leader"].model.dim == 1
    for n in THESIS[4:7]:
        x = m[n]
        assert x.n_agents == 15 and np.array_equal(x.mass, np.arange(1, 16))
        assert np.all(x.radius == 5) and x.model.hysteresis == 1
        assert x.model.agents.initial.position.box == [(0, 10), (0, 10)]
    assert m["ex3_5_proximity_consensus"].model.potential.psi_max == 100
    assert m["ex3_7_proximity_accel_leader"].model.potential.psi_max == 1000
    for n in THESIS[7:]:
        x = m[n]
        assert x.n_agents == 7 and np.all(x.radius == 2) and x.model.hysteresis == 0.1
        assert x.model.potential.desired_distance == 1.0  # d = r/2
        assert np.all(np.diff(x.input_bound) >= 0)  # û_1 ≤ ... ≤ û_7
    assert m["ex4_1_flocking"].model.agents.initial.velocity.box == [(-1.5, 1.5), (-1.5, 1.5)]
    assert m["ex4_3_flocking_obstacles"].model.agents.initial.velocity.box == [(0, 0.4), (0, 0.4)]
    spheres = [(o.sphere.center, o.sphere.radius) for o in m["ex4_3_flocking_obstacles"].model.obstacles]
    assert spheres == [([8.0, 15.0], 3.0), ([15.0, 5.0], 3.0)]
    assert m["ex4_4_leader_obstacles"].model.leader.informed == [6, 7]


def test_digraph_spectra_documented_in_the_files_are_the_thesis_ones():
    from fleetctl.theory import check_mission

    def spectrum(name):
        d = check_mission(load_mission(MISSIONS / f"{name}.yaml")).to_dict()
        ev = [complex(a, b) for a, b in d["spectrum"] if abs(complex(a, b)) > 1e-9]
        return d, sorted(ev, key=lambda e: (round(e.real, 3), e.imag))

    d, ev = spectrum("ex3_1_digraph_consensus")  # Example 3.1: 0.267 ± 0.084i, 0.5, 0.666, 3.082
    assert np.allclose(ev, [0.267 - 0.084j, 0.267 + 0.084j, 0.5, 0.6667, 3.082], atol=2e-3)
    assert d["gain_condition"]["threshold"] == pytest.approx(0.338, abs=2e-3)
    d, ev = spectrum("ex3_2_digraph_leader")  # Example 3.2: 0.027, 0.263 ± 0.077i, 0.5, 0.667, 4.062
    assert np.allclose(ev, [0.027, 0.263 - 0.077j, 0.263 + 0.077j, 0.5, 0.667, 4.062], atol=2e-3)
    assert d["gain_condition"]["threshold"] == pytest.approx(0.299, abs=1e-3)


def test_quickstart_mission_shows_every_guarantee():
    m = load_mission(MISSIONS / "quickstart.yaml")
    r = simulate(m, duration=8.0)
    s = r.summary
    assert s["theorem_conditions"]["all_hold"] is True
    assert s["edges_lost"] == 0 and s["connected_throughout"] is True
    assert s["clamp_engaged_steps"] == 0 and s["max_input_ratio"] <= 1
    assert s["min_sigma"] > 0 and s["min_pair_distance"] > 0.5
    assert s["energy_increase_max"] <= 1e-9 * max(1.0, s["energy_initial"])
    assert s["energy_final"] < s["energy_initial"]
    v0 = np.ptp(r.v[0], axis=0).max()
    assert np.ptp(r.v[-1], axis=0).max() < v0  # velocities align
