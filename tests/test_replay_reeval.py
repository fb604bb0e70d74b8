"""``--reevaluate``: the law re-run on logged states. An unchanged mission reproduces what was
sent to numerical noise (record: exact; tlog alone: float32 telemetry and estimated origins);
a change of gains shows up clearly. Mission records with damaged lines still replay."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fleetctl.errors import ReplayError
from fleetctl.logs.replay import replay
from fleetctl.logs.synth import write_synthetic_flight
from fleetctl.mission.loader import mission_from_dict

FLOCK = {
    "name": "flock5", "law": "flocking", "dim": 2, "duration": 6.0,
    "agents": {"count": 5, "input_bound": [1.0, 1.5, 2.0, 1.0, 1.2], "sensing_radius": 3.0, "mass": [1.0, 1.2, 0.8, 1.0, 1.5],
               "initial": {"position": [[0, 0], [1.6, 0], [0, 1.6], [1.6, 1.6], [3.0, 0.8]],
                           "velocity": [[0.5, 0], [0, 0.3], [-0.2, 0], [0, 0], [0.1, -0.4]]}},
    "leader": {"position": [1, 1], "velocity": [0.3, 0.0], "informed": [1, 3]},
}
CONSENSUS = {
    "name": "cons3", "law": "consensus-digraph", "dim": 2, "duration": 4.0,
    "agents": {"count": 3, "mass": [1.0, 2.0, 1.5],
               "initial": {"position": [[0, 0], [2, 0], [0, 2]], "velocity": [[0, 0], [0.3, 0], [0, -0.2]]}},
    "graph": {"edges": [[1, 2], [2, 3], [3, 1]]}, "gains": {"kappa1": 1.0, "kappa2": 2.0},
}


@pytest.fixture(scope="module", params=[FLOCK, CONSENSUS], ids=["flocking", "consensus-digraph"])
def flight(request, tmp_path_factory):
    mission = mission_from_dict(request.param)
    d = tmp_path_factory.mktemp(mission.model.name)
    info = write_synthetic_flight(d, mission, rate_hz=20.0)
    return d, mission, info


def test_unchanged_mission_on_record_is_exact(flight):
    d, mission, info = flight
    res = replay(d, reevaluate=True, figures=False)   # the record's own mission
    r = res.summary["reevaluation"]
    assert r["source"] == "record"
    assert r["ticks_compared"] == info["ticks"] and r["ticks_skipped"] == 0
    scale = float(np.abs(info["u"]).max())
    assert scale > 0.05  # the law did something
    assert r["max_diff_N"] < 1e-5 * max(1.0, scale)  # 6-decimal rounding of the record
    assert all(v["ticks"] == info["ticks"] for v in r["vehicles"])


def test_changed_gains_show_up(flight):
    d, mission, info = flight
    key = "gains.velocity_gain" if mission.model.law == "flocking" else "gains.kappa2"
    changed = mission.with_overrides({key: 3.0})
    r = replay(d, mission=changed, reevaluate=True, figures=False).summary["reevaluation"]
    assert r["max_diff_N"] > 1e-2
    assert max(v["max_diff_relative"] for v in r["vehicles"]) > 0.05


def test_tlog_alone_reconstructs_the_states(flight, tmp_path):
    d, mission, info = flight
    only = tmp_path / "flight.tlog"
    only.write_bytes((d / "flight.tlog").read_bytes())   # no record.jsonl beside it
    home = (47.397742, 8.545594, 488.0)  # the synthetic flight's mission-frame origin (run --origin)
    res = replay(only, mission=mission, reevaluate=True, figures=False, origin=home)
    r = res.summary["reevaluation"]
    assert r["source"] == "tlog"
    np.testing.assert_allclose([res.summary["origins"][str(k + 1)]["origin_enu"] for k in range(mission.n_agents)],
                               info["origins_enu"], atol=0.02)
    assert r["ticks_compared"] == info["ticks"]
    # origins estimated from GLOBAL_POSITION_INT (1e-7 deg, ~1 mm after averaging) and float32
    # telemetry: small, not zero
    assert r["max_diff_N"] < 1e-2
    assert max(v["max_diff_relative"] for v in r["vehicles"]) < 0.05
    changed = mission.with_overrides({("gains.velocity_gain" if mission.model.law == "flocking" else "gains.kappa2"): 3.0})
    r2 = replay(only, mission=changed, reevaluate=True, figures=False, origin=home).summary["reevaluation"]
    assert r2["max_diff_N"] > 10 * max(r["max_diff_N"], 1e-4)
    # the tlog's summary sees the fleet as the record did
    rec = replay(d / "record.jsonl", figures=False).summary
    tl = res.summary
    assert rec["n_vehicles"] == tl["n_vehicles"] == mission.n_agents
    assert tl["min_pair_distance"] == pytest.approx(rec["min_pair_distance"], abs=5e-3)


def test_reevaluate_needs_a_mission_and_matching_size(flight, tmp_path):
    d, mission, _ = flight
    only = tmp_path / "flight.tlog"
    only.write_bytes((d / "flight.tlog").read_bytes())
    with pytest.raises(ReplayError, match="needs a mission"):
        replay(only, reevaluate=True, figures=False)
    other = mission_from_dict({"name": "pair", "law": "flocking", "dim": 2, "duration": 1.0,
                               "agents": {"count": 2, "initial": {"position": [[0, 0], [1, 0]]}}})
    with pytest.raises(ReplayError, match="vehicles"):
        replay(d, mission=other, reevaluate=True, figures=False)
    r = replay(only, mission=other, reevaluate=True, figures=False).summary["reevaluation"]
    assert r["ticks_compared"] == 0 and "vehicles" in r["error"]


def test_damaged_record_lines_are_skipped_and_counted(flight, tmp_path):
    d, mission, info = flight
    lines = (d / "record.jsonl").read_text().splitlines(keepends=True)
    bad = lines[:5] + ["{not json\n", '{"kind": "tick", "t": 1.0, "p": [[1, 2]]}\n'] + lines[5:-1] + [lines[-1][:17]]
    p = tmp_path / "record.jsonl"
    p.write_text("".join(bad))
    res = replay(p, out=tmp_path / "o", reevaluate=True, figures=False)
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["skipped"]["record"]["bad_lines"] == 3
    assert s["skipped"]["record"]["ticks"] == info["ticks"]
    assert s["exit"] is None   # the end line was cut
    assert res.summary["reevaluation"]["max_diff_N"] < 1e-4
    assert s["vehicles"][0]["samples"] == info["ticks"]
    nohead = tmp_path / "nohead.jsonl"
    nohead.write_text("".join(lines[1:]))
    with pytest.raises(ReplayError, match="header"):
        replay(nohead, figures=False)
