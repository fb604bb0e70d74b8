"""Pure planners of `fleetctl run` (take-off layers, rover form-up check, landing spots)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleetctl.runtime.plans import (MOVE_TOL_M, RING_FACTORS, landing_spots, rover_formup_conflict,
                                    takeoff_plan)


def test_takeoff_movers_get_distinct_layers_above_every_mission_altitude():
    p3 = np.array([[0, 0, 0], [5, 0, 0], [1, 0, 0], [9, 9, 0]], float)
    target = np.array([[0, 0], [1.0, 0.2], [1.0, 0.0], [3, 3]])
    alt = np.array([2.5, 3.0, 3.5, 4.0])
    plan = takeoff_plan(p3, target, 2, alt, np.zeros(4, bool), True, layer_gap=1.0, min_separation=0.3)
    np.testing.assert_array_equal(plan.final_z, alt)
    # vehicle 0 sits on its position, 2 is 0 m off in x/y; 1 and 3 are far
    assert list(plan.movers) == [1, 3]
    gap = 1.3
    assert plan.layer[1] == pytest.approx(4.0 + gap) and plan.layer[3] == pytest.approx(4.0 + 2 * gap)
    assert plan.layer[0] == 2.5 and plan.layer[2] == 3.5  # the others straight to their altitude
    assert plan.layer[plan.movers].min() > plan.final_z.max()


def test_takeoff_without_formup_moves_nobody_and_3d_uses_the_mission_z():
    p3 = np.array([[0, 0, 0], [5, 0, 0]], float)
    target = np.array([[1, 1, 6.0], [9, 9, 7.0]])
    plan = takeoff_plan(p3, target, 3, np.array([2.5, 2.5]), np.zeros(2, bool), False, 1.0, 0.3)
    assert plan.movers.size == 0
    np.testing.assert_array_equal(plan.final_z, [6.0, 7.0])
    np.testing.assert_array_equal(plan.layer, plan.final_z)


def test_takeoff_rovers_stay_on_their_ground_and_take_no_layer():
    p3 = np.array([[0, 0, 0], [5, 0, 0.2], [9, 0, 0]], float)
    target = np.array([[3, 0], [0, 5], [0, 9]], float)
    rover = np.array([False, True, False])
    plan = takeoff_plan(p3, target, 2, np.array([3.0, 0.0, 3.0]), rover, True, 1.0, 1.0)
    assert list(plan.movers) == [0, 1, 2]
    assert plan.final_z[1] == 0.2 and plan.layer[1] == 0.2
    # the two multicopters that move take layers 0 and 1 (the rover takes none)
    assert plan.layer[0] == pytest.approx(3.0 + 2.0) and plan.layer[2] == pytest.approx(3.0 + 4.0)


def test_rover_swap_is_a_conflict_and_parallel_drives_are_not():
    # two rovers swapping places meet half way
    d, a, b = rover_formup_conflict(np.array([[0.0, 0], [4, 0]]), np.array([[4.0, 0], [0, 0]]), 2.0)
    assert d == pytest.approx(0.0, abs=0.1) and {a, b} == {0, 1}
    # side by side, same direction, same speed: the distance stays 3 m
    d, _, _ = rover_formup_conflict(np.array([[0.0, 0], [0, 3]]), np.array([[5.0, 0], [5, 3]]), 2.0)
    assert d == pytest.approx(3.0)
    assert rover_formup_conflict(np.zeros((1, 2)), np.ones((1, 2)), 1.0) == (math.inf, None, None)


def test_rover_crossing_closest_approach_matches_the_geometry():
    # rover 0 drives east along y=0 from x=-4, rover 1 north along x=0 from y=-6, both at 1 m/s:
    # at time s they are at (-4+s, 0) and (0, -6+s): distance² = (s-4)² + (s-6)², minimal at
    # s = 5, distance √2
    p0 = np.array([[-4.0, 0.0], [0.0, -6.0]])
    p1 = np.array([[6.0, 0.0], [0.0, 6.0]])
    d, _, _ = rover_formup_conflict(p0, p1, 1.0, dt=0.01)
    assert d == pytest.approx(math.sqrt(2), abs=1e-3)


def test_rovers_within_the_move_tolerance_stay_put():
    # rover 1 is 0.45 m (< MOVE_TOL_M) beside rover 0's path: it stays there, so they pass
    # 0.45 m apart (had it driven to its target on the path, they would meet)
    assert 0.45 < MOVE_TOL_M
    p0 = np.array([[0.0, 0.0], [2.0, 0.45]])
    p1 = np.array([[4.0, 0.0], [2.0, 0.0]])
    d, _, _ = rover_formup_conflict(p0, p1, 1.0, dt=0.01)
    assert d == pytest.approx(0.45, abs=0.02)


def test_landing_spots_move_multicopters_off_rovers_only():
    p3 = np.array([[0.0, 0, 3], [0.2, 0, 0], [10, 10, 3], [10.5, 10, 0]])
    rover = np.array([False, True, False, True])
    plan = landing_spots(p3, rover, np.ones(4, bool), clear=2.0)
    assert plan.moved == [0, 2] and plan.stuck == []
    for i in plan.moved:
        q = plan.target[i]
        assert q[2] == p3[i, 2]  # at its altitude
        assert np.linalg.norm(p3[rover, :2] - q[:2], axis=1).min() >= 2.0 - 1e-9
    # rovers' rows and far multicopters are unchanged
    np.testing.assert_array_equal(plan.target[rover], p3[rover])


def test_landing_spots_nothing_to_do_and_lost_rovers_ignored():
    p3 = np.array([[0.0, 0, 3], [0.2, 0, 0]])
    rover = np.array([False, True])
    assert landing_spots(p3, rover, np.array([True, False]), 2.0).moved == []
    far = landing_spots(np.array([[0.0, 0, 3], [5, 0, 0]]), rover, np.ones(2, bool), 2.0)
    assert far.moved == [] and far.stuck == []


def test_landing_spot_search_gives_up_when_rovers_surround_the_vehicle():
    clear = 1.0
    rings = [(r * clear * np.cos(a), r * clear * np.sin(a)) for r in (0.5, 1.25, 1.75, 2.5, 3.5)
             for a in np.linspace(0, 2 * np.pi, 64, endpoint=False)]
    p3 = np.array([[0.0, 0.0, 3.0]] + [[x, y, 0.0] for x, y in rings])
    rover = np.array([False] + [True] * len(rings))
    plan = landing_spots(p3, rover, np.ones(len(p3), bool), clear)
    assert plan.stuck == [0] and plan.moved == []
    np.testing.assert_array_equal(plan.target, p3)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-6, 6), st.floats(-6, 6), st.booleans()), min_size=2, max_size=8),
       st.floats(0.5, 2.0))
def test_landing_spots_are_clear_of_rovers_and_of_each_other(rows, clear):
    p3 = np.array([[x, y, 0.0 if r else 3.0] for x, y, r in rows])
    rover = np.array([r for _, _, r in rows])
    plan = landing_spots(p3, rover, np.ones(len(rows), bool), clear)
    quads = [i for i in np.nonzero(~rover)[0] if i not in plan.stuck]
    for i in plan.moved:
        q = plan.target[i, :2]
        if rover.any():
            assert np.linalg.norm(p3[rover, :2] - q, axis=1).min() >= clear - 1e-9
        # a moved vehicle's spot is clear of every other spot chosen before it
        before = [j for j in quads if j < i]
        if before:
            assert np.linalg.norm(plan.target[before, :2] - q, axis=1).min() >= clear - 1e-9
        assert np.linalg.norm(q - p3[i, :2]) <= max(RING_FACTORS) * clear + 1e-9
