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


def test_record_reevaluation_starts_from_the_initial_graph_run_used(tmp_path):
    """run builds the initial neighbour sets from the mission positions after forming up (a pair
    exactly at r is not an edge), then flies; the measured positions put that pair a millimetre
    inside r, within the hysteresis band, where it must stay a non-edge. Re-evaluation must start
    from the same initial graph (the record's event), or it would add that edge and differ."""
    from fleetctl.laws import build_controller
    from fleetctl.logs.reevaluate import reevaluate_record
    from fleetctl.state import FleetState

    d = {"name": "band", "law": "flocking", "dim": 2, "duration": 1.0, "dt": 0.05, "seed": 0,
         "agents": {"count": 3, "input_bound": 2.0, "sensing_radius": 2.0,
                    "initial": {"position": [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]}}}
    mission = mission_from_dict(d)
    ctrl = build_controller(mission)
    p0 = np.array(d["agents"]["initial"]["position"])
    topo = ctrl.init_topology(FleetState(0.0, p0, np.zeros_like(p0)))
    assert topo.neighbours.n_edges == 4  # 1-2 and 2-3 only: the pair 1-3 sits exactly at r
    lines = [{"kind": "header", "version": 1, "mission": mission.to_dict(),
              "vehicles": [{"index": k, "link": "udpin://0.0.0.0:1454%d" % k, "sysid": k + 1,
                            "origin_enu": [0, 0, 0]} for k in range(3)],
              "frame": "ENU", "setpoint_mode": "velocity", "rate_hz": 20},
             {"kind": "event", "t": 0.0, "what": "initial graph from the mission positions", "vehicle": None,
              "detail": {"p0": p0.tolist()}}]
    rng = np.random.default_rng(0)
    for k in range(20):
        p = p0 + np.array([[0.0005, 0.0], [0.0, 0.0], [-0.0005, 0.0]]) + rng.normal(0, 1e-4, (3, 2)) * [1, 0]
        v = rng.normal(0, 0.05, (3, 2))
        st = FleetState(0.05 * k, p, v)
        topo = ctrl.update_topology(topo, st)
        u = ctrl.inputs(st, topo, None)
        lines.append({"kind": "tick", "t": 0.05 * k, "p": p.tolist(), "v": v.tolist(), "u": u.tolist(),
                      "setpoint": v.tolist(), "alive": [True] * 3, "telemetry_age_s": [0.0] * 3})
    assert topo.neighbours.n_edges == 4  # still no 1-3 edge: inside the band (r - ε, r)
    path = tmp_path / "record.jsonl"
    path.write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    res = reevaluate_record(path, mission)
    assert res["ticks_compared"] == 20
    assert res["max_diff_N"] < 1e-9


def test_events_said_before_the_header_follow_it_and_are_kept_without_one(tmp_path):
    """Preflight speaks before the record has its header ("waiting for prearm checks", a vehicle
    put in Hold): the header stays the first line (a flown PX4 record once began with such an
    event and replay refused it), the early events follow it in order; a run refused before any
    header keeps its events."""
    from fleetctl.logs.record import RecordWriter
    from fleetctl.logs.record_reader import iter_record

    w = RecordWriter(tmp_path / "record.jsonl").open()
    w.event(0.0, "waiting for prearm checks", detail={"1": "prearm bit clear"})
    w.event(0.0, "not armable in its mode: to Hold first", detail={"2": "OFFBOARD"})
    w.header(mission={"name": "x"}, mission_path="x.yaml", vehicles=[{"index": 0, "sysid": 1}],
             setpoint_mode="velocity", rate_hz=20.0)
    w.event(0.5, "armed")
    w.end(1.0, "success")
    w.close()
    kinds = [(o["kind"], o.get("what")) for o in iter_record(tmp_path / "record.jsonl")]
    assert kinds == [("header", None), ("event", "waiting for prearm checks"),
                     ("event", "not armable in its mode: to Hold first"), ("event", "armed"), ("end", None)]

    # a record written before the writer held them back (a PX4 SITL flight of 25 Dec) reads the same
    lines = (tmp_path / "record.jsonl").read_text().splitlines()
    (tmp_path / "old.jsonl").write_text("\n".join([lines[1], lines[2], lines[0], *lines[3:]]) + "\n")
    assert [(o["kind"], o.get("what")) for o in iter_record(tmp_path / "old.jsonl")] == kinds
    (tmp_path / "junk.jsonl").write_text(lines[3] + "\n" + lines[4] + "\n" + lines[0] + "\n")   # an end first
    with pytest.raises(ReplayError, match="line 2: first record is 'end', expected the header"):
        list(iter_record(tmp_path / "junk.jsonl"))

    w = RecordWriter(tmp_path / "refused.jsonl").open()
    w.event(0.0, "waiting for prearm checks")
    w.end(20.0, "error")
    w.close()
    lines = [json.loads(x) for x in (tmp_path / "refused.jsonl").read_text().splitlines()]
    assert [x["kind"] for x in lines] == ["event", "end"]
