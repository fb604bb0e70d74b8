"""Decentralised flight on real PX4 SITL: one ``fleetctl agent`` process per PX4 instance.

``run --decentralized --connect URL ...`` against the 3-instance tuned fleet of the ``px4``
fixture (tests/px4sitl.py; the same boot as tests/test_px4_safety.py's tuned tests): the agents
talk to PX4 over its offboard ports, hear each other through ``python -m sitl_mock.radio``
(the stand-alone radio beside PX4, ideal here), plan their own take-off and form-up from the
co-located boot (every SIH instance starts at the same spot), fly missions/flock_3.yaml and land.

Targets (PX4 differs run to run; these hold for every run seen): the fleet and every agent end
by the duration, nobody lost, no edge lost, the minimum separation the monitor heard at least
1 m (3 runs, 23 Dec 2026: 2.31, 2.45, 2.54 m), every vehicle disarmed on the ground afterwards.
"""

from __future__ import annotations

import pytest

from conftest import MISSIONS
from fleetctl.agent.launch import run_decentralized
from fleetctl.mission import load_mission
from fleetctl.runtime.options import RunOptions
from test_px4_safety import observe_safe

pytestmark = [pytest.mark.px4, pytest.mark.xdist_group("px4")]

PX4_HOME = (47.397742, 8.545594, 489.0)  # SIH's default boot spot (../shared/px4-sitl/README.md)


def test_agents_fly_flock_3_on_tuned_px4(px4, tmp_path):
    fleet = px4(3, "tuned")
    m = load_mission(MISSIONS / "flock_3.yaml")
    dur = 15.0
    urls = [f"udpin://0.0.0.0:{fleet.api_port(i)}" for i in range(fleet.n)]
    res = run_decentralized(m, RunOptions(connect=urls, origin=PX4_HOME, out=str(tmp_path / "dec"), duration=dur,
                                          live="off", wait_s=60, force=True, figures=False))
    s = res.summary
    print({k: s.get(k) for k in ("exit", "ended_by", "message", "min_pair_distance", "min_physical_separation",
                                 "min_true_separation", "edges_lost", "lost_vehicles", "steps")})
    print([(a.get("exit"), a.get("ended_by"), a.get("message")) for a in s["agents"]])
    assert res.exit == "success", s["message"]
    assert s["decentralized"] is True and s["lost_vehicles"] == []
    assert all(a["exit"] == "success" and a["ended_by"] == "duration" for a in s["agents"]), s["agents"]
    assert s["edges_lost"] == 0 and s["connected_throughout"]
    assert s["min_pair_distance"] >= 1.0 and s["min_physical_separation"] >= 1.0
    for k in range(1, fleet.n + 1):
        assert (tmp_path / "dec" / f"agent-{k}" / "flight.tlog").stat().st_size > 0
    ok, state = observe_safe(fleet, range(fleet.n), 15.0)
    assert ok, state
