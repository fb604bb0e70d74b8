"""The ideal simulator's communication model (fleetctl.sim.network, the mission's ``network``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fleetctl.campaign.trial import run_trial
from fleetctl.errors import MissionError
from fleetctl.laws import build_controller
from fleetctl.mission import load_mission
from fleetctl.mission.loader import mission_from_dict
from fleetctl.sim import simulate
from fleetctl.sim.compiled import supports
from fleetctl.sim.network import CommModel, network_active
from fleetctl.state import FleetState

ROOT = Path(__file__).resolve().parents[1]
EX41 = ROOT / "missions" / "ex4_1_flocking.yaml"


@pytest.fixture(scope="module")
def ex41():
    return load_mission(EX41)


def _strip(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("wall_s", "network")}


def test_trivial_network_section_is_the_ideal_loop_bit_for_bit(ex41):
    a = simulate(ex41, duration=2.0, check=False)
    m = ex41.with_overrides({"network.latency_ms": 0, "network.loss": 0, "network.jitter_ms": 0})
    assert not network_active(m)
    b = simulate(m, duration=2.0, check=False)
    for name in ("p", "v", "u", "energy", "n_edges"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert _strip(a.summary) == _strip(b.summary)
    assert "network" not in a.summary  # no section: the summary is what it was
    assert b.summary["network"]["model"] == "ideal"
    assert supports(m)  # the campaign's compiled loop still runs it


def test_zero_latency_model_is_the_ideal_up_to_the_hold_within_a_step(ex41):
    """Every-step delivery, no latency or loss, through the model (a finite range switches it
    on): the only difference is that neighbour states are held over a step's RK4 stages."""
    m = ex41.with_overrides({"network.range": 1e6})
    assert network_active(m) and not supports(m)
    a = simulate(ex41, duration=3.0, check=False)
    b = simulate(m, duration=3.0, check=False)
    sa, sb = a.summary, b.summary
    assert sb["network"]["messages_lost"] == 0 and sb["network"]["max_age_used_s"] == 0.0
    assert sb["edges_initial"] == 2 * sa["edges_initial"]  # directed: both directions of each link
    assert sa["edges_lost"] == sb["edges_lost"] == 0
    assert sb["min_pair_distance"] == pytest.approx(sa["min_pair_distance"], rel=1e-2)
    # the held states make the pair forces unequal within a step (the centre of mass drifts a
    # little); the shape of the flock is the same
    rel = lambda q: q - q.mean(axis=0)  # noqa: E731
    assert np.abs(rel(a.p[-1]) - rel(b.p[-1])).max() < 0.01
    assert np.abs(a.p[-1] - b.p[-1]).max() < 0.1


def test_same_seed_same_messages_other_seed_other_messages(ex41):
    m = ex41.with_overrides({"network.latency_ms": 60, "network.jitter_ms": 30, "network.loss": 0.3})
    a = simulate(m, duration=1.0, check=False)
    b = simulate(m, duration=1.0, check=False)
    c = simulate(m, duration=1.0, seed=7, check=False)
    assert np.array_equal(a.p, b.p) and a.summary["network"] == b.summary["network"]
    assert a.summary["network"]["messages_lost"] != c.summary["network"]["messages_lost"]


def _walk_mission(N, dim, net):
    return mission_from_dict(dict(
        name="walk", law="flocking", dim=dim, duration=1.0, dt=0.01, seed=0,
        agents=dict(count=N, sensing_radius=2.0, initial=dict(position=[[0.0] * dim] * N, velocity=[[0.0] * dim] * N)),
        hysteresis=0.5, potential=dict(kind="flocking", desired_distance=1.0), network=net))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(N=st.integers(2, 9), dim=st.integers(1, 3), latency=st.floats(0, 300), jit_frac=st.floats(0, 1),
       loss=st.floats(0, 0.9), rng_range=st.one_of(st.none(), st.floats(0.5, 5.0)),
       rate=st.one_of(st.none(), st.floats(3, 150)), seed=st.integers(0, 2**31))
def test_received_states_are_never_from_beyond_range_nor_fresher_than_the_latency(N, dim, latency, jit_frac, loss,
                                                                                rng_range, rate, seed):
    """Random walks through CommModel: every state an edge uses is the sender's true state at
    some send time ts, sent while within range of the receiver, at least latency − jitter old
    (except the exchange at t0), never older than the timeout."""
    jitter = latency * jit_frac
    net = dict(latency_ms=latency, jitter_ms=jitter, loss=loss, range=rng_range, rate_hz=rate,
               neighbour_timeout_s=0.3)
    m = _walk_mission(N, dim, net)
    ctrl = build_controller(m)
    rng = np.random.default_rng(seed)
    dt = 0.01
    p = rng.uniform(-3, 3, (N, dim))
    v = rng.normal(0, 1, (N, dim))
    comm = CommModel(m, ctrl, seed)
    topo = comm.start(FleetState(0.0, p, v, np.zeros_like(p)))
    hist = {0: (p.copy(), v.copy())}
    for k in range(1, 80):
        t = k * dt
        v = v + rng.normal(0, 0.5, (N, dim)) * dt
        p = p + v * dt + rng.normal(0, 0.05, (N, dim))
        hist[k] = (p.copy(), v.copy())
        topo = comm.update(t, FleetState(t, p, v, np.zeros_like(p)), topo)
        nb = topo.neighbours
        pj, vj, _ = topo.received
        assert not np.any(nb.src == nb.dst)
        for e in range(nb.n_edges):
            i, j = int(nb.dst[e]), int(nb.src[e])
            ts = comm.stamp[i, j]
            ks = int(round(ts / dt))
            assert abs(ks * dt - ts) < 1e-9
            ps, vs = hist[ks]
            assert np.array_equal(pj[e], ps[j]) and np.array_equal(vj[e], vs[j])
            if rng_range is not None:
                assert np.linalg.norm(ps[i] - ps[j]) <= rng_range + 1e-12
            if ks > 0:
                assert t - ts >= (latency - jitter) / 1000.0 - 1e-9
            assert t - ts <= 0.3 + 1e-9


def test_loss_fraction_is_the_mission_loss():
    loss = 0.27
    m = _walk_mission(12, 2, dict(loss=loss, latency_ms=20))
    comm = CommModel(m, build_controller(m), 3)
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 3, (12, 2))
    topo = comm.start(FleetState(0.0, p, np.zeros_like(p), None))
    for k in range(1, 300):
        topo = comm.update(k * 0.01, FleetState(k * 0.01, p, np.zeros_like(p), None), topo)
    s = comm.summary()
    n = s["messages_sent"]
    assert n == 299 * 12 * 11 and s["messages_out_of_range"] == 0
    sd = math.sqrt(loss * (1 - loss) / n)
    assert abs(s["lost_fraction"] - loss) < 4 * sd
    # what was not lost arrived, except what the last two steps sent (20 ms still in flight)
    assert n - s["messages_lost"] - 2 * 12 * 11 <= s["messages_delivered"] <= n - s["messages_lost"]


def test_rate_sets_how_many_messages_are_sent(ex41):
    m = ex41.with_overrides({"network.rate_hz": 20})
    s = simulate(m, duration=1.0, check=False).summary["network"]
    assert s["messages_sent"] == 20 * 7 * 6  # broadcasts at 0.05, 0.10, ..., 1.00 s
    assert s["max_age_used_s"] == pytest.approx(0.04, abs=1e-9)  # held up to one period minus a step


def test_large_latency_and_loss_lose_edges_that_the_ideal_keeps(ex41):
    """Example 4.1 keeps every initial link (Fig. 4.2); 400 ms late states at 10 Hz with 60 %
    loss (ages up to the 0.5 s timeout) lose links and bring agents closer."""
    a = simulate(ex41, duration=8.0, check=False).summary
    b = simulate(ex41.with_overrides({"network.latency_ms": 400, "network.loss": 0.6, "network.rate_hz": 10}),
                 duration=8.0, check=False).summary
    assert a["edges_lost"] == 0
    assert b["edges_lost"] > 10 and b["network"]["neighbour_timeouts"] > 0
    assert b["min_pair_distance"] < a["min_pair_distance"]


def test_consensus_laws_run_with_the_model():
    """Consensus-proximity with an accelerating leader (3.47)-(3.49) (shared accelerations from
    the received copies) and the fixed digraph (3.3): the model runs and messages flow."""
    for name in ("ex3_7_proximity_accel_leader.yaml", "ex3_1_digraph_consensus.yaml"):
        m = load_mission(ROOT / "missions" / name).with_overrides({"network.latency_ms": 50, "network.loss": 0.1})
        r = simulate(m, duration=1.0, check=False)
        net = r.summary["network"]
        assert net["model"] == "radio" and net["messages_delivered"] > 0 and net["messages_lost"] > 0
        assert np.isfinite(r.p).all()


def test_bad_network_values_are_one_line(ex41, tmp_path):
    from typer.testing import CliRunner

    from fleetctl.cli import app

    runner = CliRunner()
    for args, needle in ((["--loss", "1.5"], "network.loss"), (["--latency-ms", "-1"], "network.latency_ms"),
                         (["--comm-range", "0"], "network.range")):
        res = runner.invoke(app, ["sim", str(EX41), "--no-plots", "--out", str(tmp_path / "o"), "--duration", "0.1",
                                  *args])
        assert res.exit_code == 2, res.output
        lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in res.output
    with pytest.raises(MissionError, match="network.bandwidth_bps"):
        simulate(ex41.with_overrides({"network.bandwidth_bps": 1e5}), duration=0.1, check=False)
    with pytest.raises(MissionError, match="jitter_ms"):
        ex41.with_overrides({"network.latency_ms": 10, "network.jitter_ms": 20})


def test_sweep_varies_latency_and_loss_through_the_reference_engine(ex41):
    thr = {"collision_distance": 0.05, "alignment_tol": 0.05}
    m = ex41.with_overrides({"duration": 0.5})
    ideal = run_trial(m, 0, 0, {"network.latency_ms": 0, "network.loss": 0.0}, 5, thr)
    noisy = run_trial(m, 1, 1, {"network.latency_ms": 100, "network.loss": 0.2}, 5, thr)
    assert ideal["error"] is None and noisy["error"] is None
    assert ideal["engine"] == "compiled" and noisy["engine"] == "reference"
    assert ideal["network.messages_sent"] is None
    assert noisy["network.messages_sent"] == 50 * 42 and noisy["network.lost_fraction"] > 0
    assert noisy["param.network.latency_ms"] == 100


def test_engine_compiled_refuses_a_network_grid_point(ex41):
    from fleetctl.campaign import CampaignSpec, Vary, new_manifest
    from fleetctl.errors import UsageError

    spec = CampaignSpec(str(EX41), trials=4, varies=[Vary.parse("network.loss=0,0.2")], engine="compiled")
    with pytest.raises(UsageError, match="network.loss=0.2.*communication model"):
        new_manifest(spec, ex41)
    auto = CampaignSpec(str(EX41), trials=4, varies=[Vary.parse("network.loss=0,0.2")])
    assert new_manifest(auto, ex41)["trials"] == 4


def test_sim_flags_set_the_network(tmp_path):
    import json

    from fleetctl.cli.sim import run_sim

    s = run_sim(EX41, tmp_path / "o", 0.2, None, False, None, show_progress=False, latency_ms=30, loss=0.1,
                comm_range=3.0)
    on_disk = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["network"]["latency_ms"] == 30 and s["network"]["loss"] == 0.1 and s["network"]["range"] == 3.0
    assert on_disk["network"]["model"] == "radio" and on_disk["network"]["messages_sent"] == 20 * 42
