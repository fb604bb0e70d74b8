"""Mission files: validation, one-line errors naming file, field path and reason; overrides."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from fleetctl.errors import MissionError
from fleetctl.mission import load_mission, mission_from_dict


def _write(tmp_path: Path, data, name="m.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data), encoding="utf-8")
    return p


def _err(tmp_path, data) -> str:
    path = _write(tmp_path, data)
    with pytest.raises(MissionError) as ei:
        load_mission(path)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(str(path) + ": ")
    return msg[len(str(path)) + 2:]


def test_valid_mission_resolves_per_agent_arrays(tmp_path, mission_dict):
    m = load_mission(_write(tmp_path, mission_dict))
    assert m.n_agents == 3 and m.model.dim == 2
    assert np.array_equal(m.mass, [1.0, 2.0, 3.0])
    assert m.radius.shape == (3,) and m.input_bound is None
    assert m.gain("kappa1") == 1.0


def _set(d, dotted, value):
    keys = dotted.split(".")
    node = d
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return d


@pytest.mark.parametrize("dotted,value,field,reason", [
    ("agents.colour", "red", "agents.colour", "unknown key"),
    ("speed", 3, "speed", "unknown key"),
    ("agents.mass", [1.0, 2.0], "agents.mass", "has 2 entries but agents.count is 3"),
    ("agents.mass", [1.0, 0.0, 2.0], "agents.mass", "must be > 0"),
    ("agents.sensing_radius", -1.0, "agents.sensing_radius", "must be > 0"),
    ("agents.input_bound", [1.0, 2.0, 3.0, 4.0], "agents.input_bound", "has 4 entries"),
    ("agents.initial.position", [[0, 0], [1, 0]], "agents.initial.position", "must be 3 rows of 2 numbers"),
    ("agents.initial.position", {"box": [[0, 1]]}, "agents.initial.position", "box has 1 ranges but dim is 2"),
    ("agents.initial.velocity", [[0, 0, 0], [1, 0, 0], [0, 0, 1]], "agents.initial.velocity", "must be 3 rows of 2"),
    ("graph.edges", [[1, 2], [2, 7]], "graph.edges[1]", "names agent 7, but agents are 1..3"),
    ("graph.edges", [[1, 1]], "graph.edges[0]", "self-loop"),
    ("graph.weights", [1.0], "graph.weights", "has 1 entries for 3 edges"),
    ("gains.kappa3", 1.0, "gains.kappa3", "unknown gain for law consensus-digraph"),
    ("gains.kappa1", -2.0, "gains.kappa1", "must be finite and > 0"),
    ("law", "swarming", "law", "Input should be"),
    ("dim", 4, "dim", "Input should be"),
    ("duration", -1, "duration", "greater than 0"),
    ("agents.count", 0, "agents.count", "greater than or equal to 1"),
    ("offsets", [[0, 0]], "offsets", "must be 3 rows of 2 numbers"),
    ("goal", {"hold_s": 1.0}, "goal", "give at least one of velocity_spread"),
    ("goal.velocity_spread", -0.1, "goal.velocity_spread", "greater than 0"),
    ("goal.leader_velocity_error", 0.1, "goal.leader_velocity_error", "needs a leader"),
    ("goal.position_spread", 0.1, "goal.position_spread", None),
    ("goal.tolerance", 0.1, "goal.tolerance", "unknown key"),
    ("flight.act_on", ["separation", "collisions"], "flight.act_on[1]", "Input should be"),
    ("flight.estimator", "perfect", "flight.estimator", "Input should be 'tuned', 'px4-default' or 'ideal'"),
    ("leader", {"position": [0, 0], "informed": [1], "acceleration": {
        "kind": "waypoints", "points": [[5, 0], [0, 0]], "speed": 1.0, "corners": "arc"}},
     "leader.acceleration.corners", "the path reverses at point 1 (a 180° turn has no tangent arc); use corners: stop"),
    ("leader", {"position": [0, 0], "informed": [1], "acceleration": {
        "kind": "waypoints", "points": [[5, 0]], "speed": 1.0, "corners": "round"}},
     "leader.acceleration.corners", "Input should be 'stop' or 'arc'"),
])
def test_bad_missions_name_the_field(tmp_path, mission_dict, dotted, value, field, reason):
    d = _set(mission_dict, dotted, value)
    if reason is None:  # valid on its own: a goal starting at or after the end is refused
        d["goal"]["after_s"] = d["duration"]
        field, reason = "goal.after_s", "is not before the duration"
    msg = _err(tmp_path, d)
    assert msg.startswith(field + ": "), msg
    assert reason in msg, msg


def test_hysteresis_must_be_below_the_radius(tmp_path):
    d = {"name": "f", "law": "flocking", "duration": 1, "agents": {"count": 2, "sensing_radius": 2.0},
         "hysteresis": 2.0}
    msg = _err(tmp_path, d)
    assert msg.startswith("hysteresis: ") and "below the sensing radius" in msg
    d["hysteresis"] = 0.5
    d["law"] = "consensus-digraph"
    d["graph"] = {"edges": [[1, 2]]}
    assert _err(tmp_path, d).startswith("hysteresis: law consensus-digraph has no hysteresis")


def test_leader_fields_are_checked(tmp_path, mission_dict):
    base = copy.deepcopy(mission_dict)
    mission_dict["leader"] = {"position": [0, 0, 0], "informed": [1]}
    assert _err(tmp_path, mission_dict).startswith("leader.position: has 3 components but dim is 2")
    mission_dict["leader"] = {"position": [0, 0], "informed": [4]}
    assert _err(tmp_path, mission_dict).startswith("leader.informed[0]: names agent 4")
    mission_dict["leader"] = {"position": [0, 0], "informed": [1],
                              "acceleration": {"kind": "sinusoid", "amplitude": [1, 1], "frequency": 1, "phase": [0, 1, 2]}}
    assert _err(tmp_path, mission_dict).startswith("leader.acceleration.phase: has 3 components")
    mission_dict["leader"]["acceleration"] = {"kind": "warp"}
    assert _err(tmp_path, mission_dict).startswith("leader.acceleration")
    base["leader"] = {"position": [0, 0], "informed": [1], "acceleration": {"kind": "turn", "angular_rate": 1.0},
                      "feedforward": False}
    m = load_mission(_write(tmp_path, base))
    assert m.model.leader.feedforward is False


def test_obstacles_need_flocking_and_one_shape(tmp_path, mission_dict):
    mission_dict["obstacles"] = [{"sphere": {"center": [0, 0], "radius": 1}}]
    assert _err(tmp_path, mission_dict).startswith("obstacles: obstacles are only handled by law flocking")
    d = {"name": "f", "law": "flocking", "duration": 1, "agents": {"count": 2},
         "obstacles": [{"sphere": {"center": [0, 0], "radius": 1}, "wall": {"point": [0, 0], "normal": [0, 1]}}]}
    assert "exactly one of 'sphere' or 'wall'" in _err(tmp_path, d)
    d["obstacles"] = [{"wall": {"point": [0, 0], "normal": [0, 0]}}]
    assert _err(tmp_path, d).startswith("obstacles[0].wall.normal: normal must be non-zero")
    d["obstacles"] = [{"sphere": {"center": [0, 0], "radius": -1}}]
    assert _err(tmp_path, d).startswith("obstacles[0].sphere.radius")


def test_unreadable_files(tmp_path):
    assert _err(tmp_path, "name: [unclosed\n").startswith("YAML error at line")
    assert _err(tmp_path, "") == "file is empty"
    assert _err(tmp_path, "- 1\n- 2\n") == "a mission must be a mapping of fields"
    with pytest.raises(MissionError) as ei:
        load_mission(tmp_path / "nope.yaml")
    assert str(ei.value).endswith("nope.yaml: file not found")
    with pytest.raises(MissionError) as ei:
        load_mission(tmp_path)
    assert "is a directory" in str(ei.value)


def test_yaml_never_runs_code(tmp_path, mission_dict):
    text = yaml.safe_dump(mission_dict) + "extra: !!python/object/apply:os.system ['echo pwned > pwned']\n"
    msg = _err(tmp_path, text)
    assert msg.startswith("YAML error")
    assert not (tmp_path / "pwned").exists()


def test_resample_list_and_box_order(tmp_path, mission_dict):
    mission_dict["agents"]["initial"]["position"] = {"box": [[1, 0], [0, 1]]}
    assert "lower bound 1.0 is above upper bound 0.0" in _err(tmp_path, mission_dict)
    mission_dict["agents"]["initial"]["position"] = {"box": [[0, 1], [0, 1]]}
    mission_dict["agents"]["initial"]["resample_until_valid"] = ["connected"]
    m = load_mission(_write(tmp_path, mission_dict))
    assert m.model.agents.initial.resample_until_valid == ["connected"]
    mission_dict["agents"]["initial"]["resample_until_valid"] = 3
    assert _err(tmp_path, mission_dict).startswith("agents.initial.resample_until_valid")


def test_with_overrides_validates_the_copy(mission_dict):
    m = mission_from_dict(mission_dict)
    m2 = m.with_overrides({"gains.kappa1": 3.0, "duration": 5.0})
    assert m2.gain("kappa1") == 3.0 and m2.model.duration == 5.0
    assert m.gain("kappa1") == 1.0  # original untouched
    with pytest.raises(MissionError) as ei:
        m.with_overrides({"agents.count": 5})  # per-agent lists of 3 no longer fit
    assert "agents.count is 5" in str(ei.value)
    with pytest.raises(MissionError):
        m.with_overrides({"gains.nope": 1.0})


def test_flight_estimator_names_the_mock_profile(tmp_path, mission_dict):
    assert load_mission(_write(tmp_path, mission_dict, "n.yaml")).model.flight.estimator is None
    d = _set(copy.deepcopy(mission_dict), "flight.estimator", "px4-default")
    assert load_mission(_write(tmp_path, d)).model.flight.estimator == "px4-default"
