"""The campaign's compiled whole-run loop agrees with ``fleetctl sim``'s reference integrator on
random flocking missions (leaderless and with a virtual leader, 2-D and 3-D), to round-off."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.campaign.compiled import simulate_summary, supports
from fleetctl.mission import mission_from_dict
from fleetctl.sim import simulate

EXACT = ("edges_lost", "edges_added", "n_switches", "connected_throughout", "clamp_engaged_steps",
         "steps", "n_draws")
CLOSE = ("min_pair_distance", "max_input_ratio", "final_velocity_spread", "final_position_spread",
         "energy_initial", "energy_final", "leader_tracking_error_final")


def _mission(rng, dim, leader, n):
    box = [[0.0, 1.2 * n ** (1 / dim)]] * dim
    m = {
        "name": "cmp", "law": "flocking", "dim": dim, "duration": 4.0, "dt": 0.02, "seed": 0,
        "agents": {"count": n, "input_bound": [float(x) for x in rng.uniform(1.0, 3.0, n)],
                   "mass": [float(x) for x in rng.uniform(0.5, 2.0, n)], "sensing_radius": 2.0,
                   "initial": {"position": {"box": box}, "velocity": {"box": [[-0.8, 0.8]] * dim},
                               "resample_until_valid": ["connected"]}},
        "hysteresis": float(rng.choice([0.1, 1.0])),
        "gains": {"velocity_gain": float(rng.uniform(0.5, 2.0))},
    }
    if leader:
        m["leader"] = {"position": [0.5] * dim, "velocity": [0.3] + [0.0] * (dim - 1),
                       "informed": [1, 2], "gain": 0.5}
        if dim >= 2:
            m["leader"]["acceleration"] = {"kind": "turn", "angular_rate": 0.2}
    return mission_from_dict(m)


@pytest.mark.parametrize("case", range(8))
def test_compiled_loop_matches_reference(case):
    rng = np.random.default_rng(100 + case)
    dim = (2, 3, 2, 1, 2, 3, 2, 2)[case]
    leader = case % 2 == 1
    m = _mission(rng, dim, leader, int(rng.integers(4, 12)))
    assert supports(m)
    ref = simulate(m, seed=case).summary
    fast = simulate_summary(m, seed=case)
    for k in EXACT:
        assert fast[k] == ref[k], k
    for k in CLOSE:
        if ref[k] is None:
            assert fast[k] is None, k
        else:
            assert fast[k] == pytest.approx(ref[k], rel=1e-8, abs=1e-10), k
    assert fast["energy_increase_max"] == pytest.approx(ref["energy_increase_max"], abs=1e-9)
    assert fast["theorem_conditions"] == ref["theorem_conditions"]


def test_compiled_loop_handles_edge_changes_and_rebuilds():
    """A spread-out fleet that gains edges (and neighbour-list rebuilds) over a longer run."""
    rng = np.random.default_rng(7)
    m = _mission(rng, 2, False, 16).with_overrides({"duration": 12.0, "hysteresis": 1.0})
    ref = simulate(m, seed=3).summary
    fast = simulate_summary(m, seed=3, skin=0.05)  # a thin skin forces frequent rebuilds
    assert ref["edges_added"] > 0
    for k in EXACT:
        assert fast[k] == ref[k], k
    assert fast["min_pair_distance"] == pytest.approx(ref["min_pair_distance"], rel=1e-8)
    assert fast["final_velocity_spread"] == pytest.approx(ref["final_velocity_spread"], rel=1e-6, abs=1e-9)


def test_unsupported_missions_are_refused(mission_dict):
    m = mission_from_dict(mission_dict)  # consensus-digraph
    assert not supports(m)
    with pytest.raises(ValueError):
        simulate_summary(m)


def test_fast_tanh_matches_numpy_everywhere():
    from numba import njit

    from fleetctl.campaign.compiled import _tanh

    @njit
    def apply(x, out):
        for i in range(x.shape[0]):
            out[i] = _tanh(x[i])

    x = np.concatenate([np.linspace(-40, 40, 400001), np.logspace(-300, 1.5, 2000),
                        -np.logspace(-300, 1.5, 2000), [0.0, 0.625, -0.625, 22.0, -22.0]])
    out = np.empty_like(x)
    apply(x, out)
    ref = np.tanh(x)
    assert np.all(np.abs(out - ref) <= 6e-16 * np.maximum(np.abs(ref), 1e-300) + 1e-300)
    assert np.array_equal(np.sign(out), np.sign(ref))
