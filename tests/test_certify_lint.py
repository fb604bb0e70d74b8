"""Mission lint (fleetctl.certify.lint): each kind fires on a constructed mission with the number
behind it, and stays silent on the shipped missions that fly cleanly."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from fleetctl.mission import load_mission
from fleetctl.mission.loader import mission_from_dict
from fleetctl.certify.lint import MPC_ACC_HOR_MAX, informed_pair_equilibrium, lint_mission

ROOT = Path(__file__).resolve().parents[1]

BASE = {"name": "lint", "law": "flocking", "dim": 2, "duration": 20.0, "dt": 0.02, "seed": 1,
        "agents": {"count": 4, "input_bound": 2.0, "sensing_radius": 6.0,
                   "initial": {"position": [[0, 0], [3, 0], [6, 0], [1.5, 2.598]],
                               "velocity": [[0, 0]] * 4}},
        "hysteresis": 3.0, "potential": {"desired_distance": 3.0},
        "flight": {"min_separation": 1.0}}


def _m(**changes):
    d = copy.deepcopy(BASE)
    for path, v in changes.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = v
    return mission_from_dict(d)


def kinds(m, **kw):
    return [w.kind for w in lint_mission(m, **kw)]


def test_base_is_silent():
    assert kinds(_m()) == []


def test_informed_collapse_fires_with_the_equilibrium_distance():
    m = _m(leader={"position": [3, 1], "velocity": [0.5, 0], "informed": [1, 2], "gain": 1.0},
           gains={"leader_position_gain": 1.0})
    ws = [w for w in lint_mission(m) if w.kind == "informed_collapse"]
    assert len(ws) == 1 and ws[0].value < 1.0 and ws[0].bound == 1.0
    # the number is the balance of the law's APF repulsion against the leader pull
    from fleetctl.laws import build_controller

    ctrl = build_controller(m)
    fp = ctrl.fparams
    s = ws[0].value
    k = float(fp.kappa[0])
    u = np.ones(2) / np.sqrt(2)
    x = s / 2  # equal agents: symmetric about p_0
    push = k * abs(float(fp.apf.phi(np.array([s]))[0]))
    pull = float(ctrl.h[0]) * fp.xi_gain * np.linalg.norm(np.tanh(x * u / fp.xi_scale))
    assert push == pytest.approx(pull, rel=1e-6)
    # one informed agent, or a weak leader position gain: silent
    assert "informed_collapse" not in kinds(_m(leader={"position": [3, 1], "velocity": [0.5, 0], "informed": [1]}))
    assert "informed_collapse" not in kinds(_m(leader={"position": [3, 1], "velocity": [0.5, 0], "informed": [1, 2],
                                                       "gain": 0.5}, gains={"leader_position_gain": 0.005}))


def test_informed_collapse_matches_the_ideal_model():
    """Two informed agents alone: the simulated pair settles at the lint's s* (final separation;
    on the way in it overshoots far closer)."""
    from fleetctl.sim.compiled import simulate_summary

    d = copy.deepcopy(BASE)
    d["agents"].update(count=2, initial={"position": [[0, 0], [3, 0]], "velocity": [[0, 0], [0, 0]]})
    d.update(duration=400.0, leader={"position": [1.5, 0], "velocity": [0, 0], "informed": [1, 2], "gain": 1.0},
             gains={"leader_position_gain": 1.0})
    m = mission_from_dict(d)
    w = [w for w in lint_mission(m) if w.kind == "informed_collapse"][0]
    s = simulate_summary(m)
    # along the x axis the pull is c tanh(x/ℓ) (weaker than on the diagonal the lint reports)
    from fleetctl.laws import build_controller

    fp = build_controller(m).fparams
    s_axis = informed_pair_equilibrium(fp.apf, fp.kappa[0], fp.kappa[1], 1.0, 1.0, fp.xi_gain, fp.xi_scale,
                                       np.array([1.0, 0.0]))
    assert w.value <= s_axis
    assert s["final_position_spread"] == pytest.approx(s_axis, rel=0.05)
    assert s["min_pair_distance"] <= s["final_position_spread"]


def test_close_start():
    m = _m(agents__initial={"position": [[0, 0], [0.5, 0], [3.5, 0], [1.5, 2.598]], "velocity": [[0, 0]] * 4})
    ws = [w for w in lint_mission(m) if w.kind == "close_start"]
    assert len(ws) == 1 and ws[0].value == pytest.approx(0.5) and "agents 1 and 2" in ws[0].detail


def test_estimate_error_on_d_and_the_band():
    m = _m(agents__sensing_radius=2.0, hysteresis=1.0, potential={"desired_distance": 1.0},
           agents__initial={"position": [[0, 0], [1, 0], [2, 0], [3, 0]], "velocity": [[0, 0]] * 4})
    ws = [w for w in lint_mission(m) if w.kind == "estimate_error"]
    assert len(ws) == 2 and all(w.bound == pytest.approx(2 * np.sqrt(2) * 0.5) for w in ws)
    assert kinds(m, position_error=0.1).count("estimate_error") == 0
    assert kinds(_m(hysteresis=1.0)).count("estimate_error") == 1  # ε = 1 < 1.41, d = 3 fine


def test_input_authority():
    m = _m(agents__input_bound=[2.0, 2.0, 2.0, 5.5])
    ws = [w for w in lint_mission(m) if w.kind == "input_authority"]
    assert len(ws) == 1 and ws[0].value == 5.5 and ws[0].bound == MPC_ACC_HOR_MAX == 5.0
    assert "input_authority" not in kinds(_m(agents__input_bound=[2.0, 2.0, 2.0, 5.0]))
    assert "input_authority" not in kinds(_m(agents__input_bound=[2.0, 2.0, 2.0, 10.0], agents__mass=[1, 1, 1, 2]))
    assert "input_authority" not in kinds(_m(agents__input_bound=10.0, agents__kind="rover"))


def test_input_authority_threshold_is_px4s_default():
    """MPC_ACC_HOR_MAX as PX4 SITL reported it (the capture the mock serves): value and firmware
    default both 5 m/s²."""
    import lzma
    import struct

    data = json.loads(lzma.open(ROOT / "sitl_mock/data/px4_params_quad.json.xz").read())
    row = next(r for r in data["params"] if r[0] == "MPC_ACC_HOR_MAX")
    value, default = (struct.unpack("<f", struct.pack("<I", bits))[0] for bits in (row[2], row[4]))
    assert value == default == MPC_ACC_HOR_MAX


def test_leader_too_fast():
    m = _m(leader={"position": [3, 1], "velocity": [4.0, 0], "informed": [1], "gain": 0.5},
           agents__input_bound=1.0)
    ws = [w for w in lint_mission(m) if w.kind == "leader_too_fast"]
    assert len(ws) == 1 and ws[0].value == pytest.approx(16 / 2) and ws[0].bound == 6.0
    assert "leader_too_fast" not in kinds(_m(leader={"position": [3, 1], "velocity": [1.0, 0], "informed": [1],
                                                     "gain": 0.5}))


#: shipped missions the lint must stay silent on (they fly cleanly in the ideal model)
CLEAN = ["directed_flock_12", "directed_flock_equal_radii", "directed_flock_heterogeneous",
         "ex3_1_digraph_consensus", "ex3_2_digraph_leader", "ex3_3_digraph_leader_circle",
         "ex3_4_digraph_accel_leader", "flock_3", "formation_6", "leader_flock_5", "mixed_flock_6", "patrol_6",
         "quickstart"]
#: findings on shipped missions, reported, not silenced: the thesis's examples are at its own scale
#: (Examples 3.5-3.7: ε = 1 m; 4.1-4.4: d = 1 m, ε = 0.1 m; a GPS-grade estimate cannot hold
#: them, and 4.1-4.4 ask for û_i/m_i up to 35 m/s² > PX4's 5 m/s²); flock_12's twelve informed
#: agents settle closer than its min_separation (the ideal model reaches 0.58 m in 600 s)
KNOWN = {"ex3_5_proximity_consensus": ["estimate_error"], "ex3_6_proximity_leader": ["estimate_error"],
         "ex3_7_proximity_accel_leader": ["estimate_error"], "flock_12": ["informed_collapse"],
         **{f"ex4_{k}": ["estimate_error", "estimate_error", "input_authority"]
            for k in ("1_flocking", "2_flocking_leader", "3_flocking_obstacles", "4_leader_obstacles")}}
#: none left: the quick start (4 m spacing) and leader_flock_5 (6 m) were redesigned for GPS-grade
#: estimates and are in CLEAN
REDESIGNED: set = set()


@pytest.mark.parametrize("name", CLEAN)
def test_silent_on_the_clean_shipped_missions(name):
    assert kinds(load_mission(ROOT / f"missions/{name}.yaml")) == []


@pytest.mark.parametrize("name", sorted(KNOWN))
def test_known_findings_on_shipped_missions(name):
    assert sorted(kinds(load_mission(ROOT / f"missions/{name}.yaml"))) == KNOWN[name]


def test_every_shipped_mission_is_classified():
    """A new mission must be put in CLEAN or KNOWN (or REDESIGNED) above."""
    stems = {p.stem for p in (ROOT / "missions").glob("*.yaml")}
    assert stems - set(CLEAN) - set(KNOWN) - REDESIGNED == set()


def _former_leader_flock():
    """leader_flock_5 as shipped until 24 Dec: leader 1 m/s, r = 12 m (ε = 6 m)."""
    import yaml

    d = yaml.safe_load((ROOT / "missions/leader_flock_5.yaml").read_text())
    d["agents"]["sensing_radius"], d["hysteresis"], d["leader"]["velocity"] = 12.0, 6.0, [1.0, 0.0]
    return mission_from_dict(d)


def test_link_margin_fires_on_the_former_leader_flock_with_its_ideal_run():
    """Its ideal run holds agent 1's links to 2 and 5 at 11.67 m at t = 16.6 s (the pentagon is
    symmetric: both at once), 0.33 m inside r = 12 m; tuned PX4 lost one in a CI flight."""
    m = _former_leader_flock()
    ws = [w for w in lint_mission(m, ideal_run=True) if w.kind == "link_margin"]
    assert len(ws) == 1
    w = ws[0]
    assert w.value == pytest.approx(0.33, abs=0.02) and w.bound == pytest.approx(2 * np.sqrt(2) * 0.5)
    assert "agents 1 and 2" in w.detail or "agents 1 and 5" in w.detail
    # a tighter estimate (2σ_rel = 0.28 m < 0.33 m) holds it; without the ideal run it is not computed
    assert "link_margin" not in kinds(m, ideal_run=True, position_error=0.1)
    assert "link_margin" not in kinds(m)


@pytest.mark.parametrize("name", ["leader_flock_5", "quickstart", "flock_3", "patrol_6"])
def test_link_margin_is_silent_on_the_flight_missions(name):
    """The shipped flight missions keep their needed links ≥ 2 m inside r in the ideal run
    (leader_flock_5 since its redesign: 7.0 m)."""
    assert kinds(load_mission(ROOT / f"missions/{name}.yaml"), ideal_run=True) == []
