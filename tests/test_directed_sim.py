"""flocking-directed end to end: missions load, build_controller, fleetctl check (Theorem 4.5
rows), short closed-loop simulations (energy, strong connectivity), bad input, and randomised
trials at the rates docs/directed.md reports (with margin)."""

from __future__ import annotations

import json
import numpy as np
import pytest

from fleetctl.errors import MissionError
from fleetctl.laws import build_controller
from fleetctl.laws.directed import DirectedFlockingController
from fleetctl.mission import load_mission, mission_from_dict
from fleetctl.state import FleetState
from fleetctl.theory import check_mission

from conftest import MISSIONS

DIRECTED = sorted(MISSIONS.glob("directed_*.yaml"))


def test_missions_exist():
    names = {p.name for p in DIRECTED}
    assert {"directed_flock_heterogeneous.yaml", "directed_flock_12.yaml", "directed_flock_equal_radii.yaml"} <= names


@pytest.mark.parametrize("path", DIRECTED, ids=lambda p: p.stem)
def test_mission_check_and_short_sim(path):
    from fleetctl.sim import simulate

    m = load_mission(path)
    ctrl = build_controller(m)
    assert isinstance(ctrl, DirectedFlockingController)
    res = simulate(m, duration=1.0)
    s = res.summary
    # the initial state was redrawn until the digraph was strongly connected
    rep = s["theorem_conditions"]
    rows = {c["name"]: c for c in rep["conditions"]}
    sc = next(c for n, c in rows.items() if "strongly connected" in n)
    assert sc["holds"] is True
    alpha = next(c for n, c in rows.items() if "α(t0)" in n)
    assert alpha["value"] > 0
    gain = next(c for n, c in rows.items() if "(4.59)" in n)
    assert gain["holds"] is False and gain["value"] < gain["bound"]  # (4.59) is far above c
    for key in ("strongly_connected_throughout", "edges_lost", "edges_added", "min_pair_distance",
                "final_velocity_spread", "energy_initial", "energy_final"):
        assert key in s
    assert s["strongly_connected_throughout"] is True
    assert s["strongly_connected_samples"] == 1.0 and s["gamma_min_min"] > 0 and s["alpha_min"] > 0
    series = np.array(s["energy_series"], dtype=float)
    assert series.shape[1] == 2 and series[0, 0] == 0.0 and series[-1, 0] == pytest.approx(1.0)
    assert series[0, 1] == pytest.approx(s["energy_initial"])
    assert s["min_pair_distance"] >= m.model.flight.min_separation
    assert np.all(np.isfinite(res.energy))
    # the collective energy (4.57) does not grow (Lemma 4.7 in practice; integration error only)
    assert s["energy_final"] <= s["energy_initial"] + 1e-3


def test_check_report_against_explicit_state():
    m = load_mission(MISSIONS / "directed_flock_heterogeneous.yaml")
    # a chain where the small-radius agents still hear their neighbours: strongly connected
    p = np.column_stack([np.arange(7) * 1.0, np.zeros(7)])
    rep = check_mission(m, FleetState(0.0, p, np.zeros_like(p)))
    assert rep.condition("strongly connected").holds
    assert rep.condition("α(t0)").value > 0
    # spread them out: agent 1 (r = 1.5) hears nobody, not strongly connected
    q = p.copy()
    q[0, 0] = -2.0
    rep2 = check_mission(m, FleetState(0.0, q, np.zeros_like(q)))
    assert not rep2.condition("strongly connected").holds
    assert rep2.condition("(4.59)").bound == float("inf")
    # a gain above the bound meets it
    thr = rep.condition("(4.59)").bound
    big = m.with_overrides({"gains.c": float(thr) * 1.01})
    assert check_mission(big, FleetState(0.0, p, np.zeros_like(p))).condition("(4.59)").holds


def _cli(args):
    from typer.testing import CliRunner

    from fleetctl.cli import app

    return CliRunner().invoke(app, args)


def test_cli_check_prints_rows_and_fails():
    r = _cli(["check", str(MISSIONS / "directed_flock_heterogeneous.yaml")])
    assert r.exit_code == 1, r.output
    assert "(4.59)" in r.output and "strongly" in r.output and "Traceback" not in r.output


def test_bad_input_is_one_line(tmp_path, mission_dict):
    d = json.loads(json.dumps(mission_dict))
    d["law"] = "flocking-directed"
    d["gains"] = {"rho_ratio": 1.5}
    d.pop("graph", None)
    d.pop("hysteresis", None)
    d.pop("leader", None)
    d.pop("offsets", None)
    d["obstacles"] = []
    d.setdefault("potential", {}).pop("kind", None)
    with pytest.raises(MissionError, match=r"gains\.rho_ratio"):
        build_controller(mission_from_dict(d, source="m.yaml"))
    with pytest.raises(MissionError, match=r"hysteresis"):
        mission_from_dict({**d, "gains": {}, "hysteresis": 0.1}, source="m.yaml")
    d["gains"] = {"velocity_gain": 1.0}
    with pytest.raises(MissionError, match=r"gains\.velocity_gain: unknown gain"):
        mission_from_dict(d, source="m.yaml")
    import yaml

    d["gains"] = {"rho_ratio": 1.5}
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(d))
    r = _cli(["check", str(f)])
    assert r.exit_code == 2
    out = r.output.strip().splitlines()
    assert len(out) == 1 and "gains.rho_ratio" in out[0] and "Traceback" not in r.output


def test_equal_radii_has_no_connectivity_barrier():
    """With equal radii γ ≡ 1/N, μ ≡ 2 and ∇μ ≡ 0 along the whole run (documented finding)."""
    from fleetctl.sim import simulate

    m = load_mission(MISSIONS / "directed_flock_equal_radii.yaml")
    res = simulate(m, duration=1.0)
    ctrl = build_controller(m)
    for k in range(0, res.t.shape[0], 20):
        st = FleetState(res.t[k], res.p[k], res.v[k])
        ev = ctrl.evaluate(st, ctrl.init_topology(st))
        if not ev.degraded:
            assert np.allclose(ev.gamma, 1 / 7)
            assert np.allclose(ev.mu, 2.0)
            assert np.abs(ev.grad_mu).max() < 1e-9


# Rates measured by benchmarks/directed_campaign.py (docs/directed.md): the fraction of 200
# random trials (10 s) in which strong connectivity, resp. separation ≥ 0.3 m, held throughout.
REPORTED = {"strongly_connected_rate": 0.915, "collision_free_rate": 0.87}


def test_random_trials_at_reported_rates():
    """6 fresh random trials (seeds not used by the campaign, 6 s each: a trial that holds for
    10 s holds for 6 s). Binomial margin: with rate q the probability of fewer than
    floor(6q) - 2 successes is < 2 % for the rates reported."""
    from fleetctl.campaign.directed import directed_campaign as campaign

    m = load_mission(MISSIONS / "directed_flock_heterogeneous.yaml")
    out = campaign(m, 6, seed=50_000, duration=6.0)
    assert out["trials"] == 6
    for key, q in REPORTED.items():
        need = max(0, int(np.floor(6 * q)) - 2)
        assert out[key] * 6 >= need, (key, out[key], q)


def test_equal_radii_loses_connectivity_as_reported():
    """docs/directed.md: with equal radii strong connectivity held in 0 of 60 trials (10 s)."""
    from fleetctl.campaign.directed import directed_campaign as campaign

    m = load_mission(MISSIONS / "directed_flock_equal_radii.yaml")
    out = campaign(m, 2, seed=60_000, duration=10.0)
    assert out["strongly_connected_rate"] <= 0.5
    assert out["numerical_failure_rate"] == 0.0
