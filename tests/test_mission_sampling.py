"""Initial conditions: boxes, defaults, determinism and resampling until the preconditions hold."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.errors import MissionError, PreconditionError
from fleetctl.graph import is_connected, proximity_neighbours
from fleetctl.mission import mission_from_dict
from fleetctl.mission.sampling import draw_initial_state, initial_state
from fleetctl.theory import check_mission


def _prox(n=8, box=6.0, resample=False, max_draws=2000, **extra):
    d = {"name": "p", "law": "consensus-proximity", "dim": 2, "duration": 1.0,
         "agents": {"count": n, "sensing_radius": 2.5,
                    "initial": {"position": {"box": [[0, box], [0, box]]},
                                "velocity": {"box": [[-0.5, 0.5], [0, 0.2]]},
                                "resample_until_valid": resample, "max_draws": max_draws}},
         "hysteresis": 0.5}
    d.update(extra)
    return mission_from_dict(d)


def test_box_draws_stay_in_their_boxes_and_are_seeded():
    m = _prox()
    for seed in range(30):
        st, k = initial_state(m, np.random.default_rng(seed))
        assert k == 1
        assert st.p.shape == st.v.shape == (8, 2)
        assert np.all((st.p >= 0) & (st.p <= 6))
        assert np.all((st.v[:, 0] >= -0.5) & (st.v[:, 0] <= 0.5) & (st.v[:, 1] >= 0) & (st.v[:, 1] <= 0.2))
        st2, _ = initial_state(m, np.random.default_rng(seed))
        assert np.array_equal(st.p, st2.p) and np.array_equal(st.v, st2.v)
        assert st.t == 0.0 and np.array_equal(st.a, np.zeros((8, 2)))


def test_defaults_line_along_x_and_zero_velocity():
    m = mission_from_dict({"name": "d", "law": "flocking", "dim": 3, "duration": 1,
                           "agents": {"count": 4, "sensing_radius": 3.0},
                           "potential": {"desired_distance": 1.25}})
    st, k = initial_state(m, np.random.default_rng(0))
    assert k == 1
    assert np.allclose(st.p[:, 0], 0.8 * 1.25 * np.arange(4)) and np.allclose(st.p[:, 1:], 0)
    assert np.allclose(st.v, 0)


def test_resampling_until_connected_gives_connected_graphs():
    m = _prox(n=8, box=8.0, resample=["connected"])
    plain = _prox(n=8, box=8.0)
    seen_disconnected = False
    for seed in range(10):
        st, k = initial_state(m, np.random.default_rng(seed))
        assert is_connected(proximity_neighbours(st.p, 2.5))
        p0, _ = initial_state(plain, np.random.default_rng(seed))
        ok0 = is_connected(proximity_neighbours(p0.p, 2.5))
        seen_disconnected |= not ok0
        assert (k == 1) == ok0  # first draw is the plain draw; redrawn only when it failed
        if k == 1:
            assert np.array_equal(st.p, p0.p)
    assert seen_disconnected  # the test exercised redrawing


def test_condition_that_cannot_hold_gives_a_clear_error():
    # Ω (3.38) is empty for N = 15, r = 5, ε = 1, ψ̂ = 100 (Example 3.5): no draw can help
    d = {"name": "ex35", "law": "consensus-proximity", "dim": 2, "duration": 1.0,
         "agents": {"count": 15, "mass": list(range(1, 16)), "sensing_radius": 5.0,
                    "initial": {"position": {"box": [[0, 10], [0, 10]]},
                                "velocity": {"box": [[0, 1], [0, 1]]},
                                "resample_until_valid": True, "max_draws": 12}},
         "hysteresis": 1.0, "potential": {"psi_max": 100.0}}
    m = mission_from_dict(d, source="ex35.yaml")
    with pytest.raises(PreconditionError) as ei:
        initial_state(m, np.random.default_rng(0))
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith("ex35.yaml: agents.initial.resample_until_valid: condition")
    assert "(3.38)" in msg and "never held after 12 draws" in msg
    draw = draw_initial_state(m, np.random.default_rng(0))
    assert not draw.valid and draw.n_draws == 12 and draw.failing


def test_state_independent_failure_stops_early():
    # the gain condition (3.14) does not depend on the draw: redrawing stops after a few draws
    d = {"name": "g", "law": "consensus-digraph", "dim": 2, "duration": 1.0,
         "agents": {"count": 3, "initial": {"position": {"box": [[0, 1], [0, 1]]},
                                            "resample_until_valid": True}},
         "graph": {"edges": [[1, 2], [2, 3], [3, 1]]}, "gains": {"kappa1": 4.0, "kappa2": 0.1}}
    m = mission_from_dict(d, source="g.yaml")
    rep = check_mission(m)
    assert not rep.all_hold  # directed 3-cycle has complex eigenvalues: κ2²/κ1 = 0.0025 too small
    with pytest.raises(PreconditionError) as ei:
        initial_state(m, np.random.default_rng(0))
    assert "does not depend on the draw" in str(ei.value)
    assert draw_initial_state(m, np.random.default_rng(0)).n_draws <= 50


def test_max_draws_bounds_the_search():
    calls = []

    def never(mission, state):
        calls.append(1)

        class C:
            name, theorem, value, bound, holds, required = "impossible", "9.9", True, None, False, True

        class R:
            conditions = [C()]

        return R()

    m = _prox(resample=True, max_draws=17)
    with pytest.raises(PreconditionError) as ei:
        initial_state(m, np.random.default_rng(0), check=never)
    assert len(calls) == 17
    assert "after 17 draws" in str(ei.value) and "'impossible' (9.9)" in str(ei.value)


def test_unknown_condition_name_is_a_mission_error():
    m = _prox(resample=["no such condition"])
    with pytest.raises(MissionError) as ei:
        initial_state(m, np.random.default_rng(0))
    assert "agents.initial.resample_until_valid" in str(ei.value) and "no such condition" in str(ei.value)


def test_explicit_state_is_never_redrawn():
    m = mission_from_dict({"name": "e", "law": "consensus-proximity", "dim": 2, "duration": 1,
                           "agents": {"count": 2, "sensing_radius": 1.0,
                                      "initial": {"position": [[0, 0], [5, 0]], "resample_until_valid": True}}})
    st, k = initial_state(m, np.random.default_rng(0))
    assert k == 1 and np.array_equal(st.p, [[0, 0], [5, 0]])
    assert not check_mission(m, st).all_hold  # disconnected: check reports it, sampling does not loop
