"""The hysteresis process (Definition 3.2) against an all-pairs reference, along random walks
that exercise additions, removals, the r − ε / r band and candidate-list rebuilds."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.graph import Neighbours, fixed_topology, initial_topology, update_topology
from fleetctl.graph import hysteresis as H
from fleetctl.graph.hysteresis import hysteresis_reference


def _edges(topo):
    return topo.neighbours.edge_set()


@pytest.mark.parametrize("per_agent", [False, True])
@pytest.mark.parametrize("compiled", [True, False])
def test_random_walk_matches_reference(per_agent, compiled, monkeypatch):
    # compiled: kernels for every size; numpy: never
    monkeypatch.setattr(H, "KERNEL_MIN_AGENTS", 0 if compiled else 10**9)
    rng = np.random.default_rng(11 + per_agent)
    same = changed = rebuilds = 0
    for case in range(5):
        N, n = int(rng.integers(2, 14)), int(rng.integers(1, 4))
        r = rng.uniform(0.8, 2.0, N) if per_agent else float(rng.uniform(0.8, 2.0))
        eps = 0.3 * float(np.min(r))
        p = rng.uniform(0, 2.5 * (N ** (1 / n)), (N, n))
        topo = initial_topology(p, r, eps, skin=float(rng.uniform(0.05, 0.5)))
        ref = hysteresis_reference(None, p, r, eps)
        assert _edges(topo) == ref
        drift = rng.normal(size=n) * 0.05
        p_ref = topo.p_ref
        for step in range(70):
            p = p + drift + rng.normal(size=(N, n)) * 0.06
            new = update_topology(topo, p)
            ref = hysteresis_reference(ref, p, r, eps)
            assert _edges(new) == ref, (case, step)
            # the identity contract sim and run detect switches by: the same object when no
            # edge changed (also after a candidate-list rebuild), a new one when one did
            if _edges(new) == _edges(topo):
                assert new is topo, (case, step)
                same += 1
            else:
                assert new is not topo and new.neighbours is not topo.neighbours, (case, step)
                changed += 1
            rebuilds += not np.array_equal(new.p_ref, p_ref)
            p_ref = new.p_ref
            topo = new
        if not per_agent:
            assert topo.neighbours.is_symmetric()
            P = topo.n_pairs
            # layout used by the antisymmetric kernel: edge k and k + P are reverses
            assert np.array_equal(topo.neighbours.src[:P], topo.neighbours.dst[P:])
            assert np.array_equal(topo.neighbours.dst[:P], topo.neighbours.src[P:])
    assert same > 0 and changed > 0 and rebuilds > 0  # the walk exercised every branch


def test_band_rules_exactly():
    r, eps = 1.0, 0.2
    p = np.array([[0.0, 0.0], [0.9, 0.0]])  # inside r, outside r - eps: initial edge (‖p‖ < r)
    t = initial_topology(p, r, eps)
    assert _edges(t) == {(0, 1), (1, 0)}
    t = update_topology(t, np.array([[0.0, 0.0], [0.99, 0.0]]))  # still < r: kept
    assert t.n_edges == 2
    t = update_topology(t, np.array([[0.0, 0.0], [1.0, 0.0]]))  # ‖p‖ >= r: removed
    assert t.n_edges == 0
    t = update_topology(t, np.array([[0.0, 0.0], [0.85, 0.0]]))  # in the band: not re-added
    assert t.n_edges == 0
    t = update_topology(t, np.array([[0.0, 0.0], [0.79, 0.0]]))  # < r - eps: added
    assert t.n_edges == 2
    same = update_topology(t, np.array([[0.0, 0.0], [0.795, 0.0]]))
    assert same is t  # unchanged -> the same object


def test_translation_never_rebuilds_and_fixed_topology_is_inert():
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 5, (30, 2))
    t = initial_topology(p, 1.0, 0.1, skin=0.1)
    t2 = update_topology(t, p + np.array([100.0, -40.0]))  # pure translation: same graph
    assert t2 is t
    nb = Neighbours.from_pairs(3, [0, 1], [1, 2])
    ft = fixed_topology(nb)
    assert update_topology(ft, rng.normal(size=(3, 2)) * 100) is ft


def test_bad_epsilon_is_rejected():
    with pytest.raises(ValueError):
        initial_topology(np.zeros((2, 2)), 1.0, 1.0)


@pytest.mark.parametrize("per_agent", [False, True])
def test_rebuild_without_an_edge_change_keeps_the_object_and_refreshes_its_cache(per_agent):
    """A move beyond skin/2 forces a new candidate list; when it changes no edge the caller still
    gets the same object (its edges untouched), and the refreshed list stays exact afterwards."""
    r = np.array([1.0, 1.2, 1.0]) if per_agent else 1.0
    p = np.array([[0.0, 0.0], [0.5, 0.0], [5.0, 0.0]])
    t = initial_topology(p, r, 0.2, skin=0.1)
    nb, ref0 = t.neighbours, t.p_ref.copy()
    q = p + np.array([[0.0, 0.0], [0.1, 0.0], [-0.2, 0.0]])  # relative moves > skin/2, same edges
    same = update_topology(t, q)
    assert same is t and same.neighbours is nb and _edges(same) == {(0, 1), (1, 0)}
    assert not np.array_equal(same.p_ref, ref0) and np.array_equal(same.p_ref, q)
    # the refreshed list still finds the next change exactly
    q2 = q.copy()
    q2[2] = [1.3, 0.0]  # agent 2 within r - ε of agent 1
    new = update_topology(same, q2)
    assert new is not same and _edges(new) == hysteresis_reference(_edges(same), q2, r, 0.2)
