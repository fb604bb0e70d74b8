"""Every registered law x leader variant (and obstacles where the law has them) through the
Controller contract (fleetctl.laws.contract.ControllerProtocol): the runtime-checkable protocol,
then every member called on real states with its shapes and types checked."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleetctl.graph import Neighbours
from fleetctl.laws import LAWS, ControllerProtocol, Obstacles, TopologyProtocol, build_controller
from fleetctl.laws.contract import dummy_state
from fleetctl.mission import mission_from_dict
from fleetctl.mission.lawspec import LAW_GAINS
from fleetctl.state import FleetState, LeaderState

N, DIM = 6, 2
STRAIGHT = {"position": [0.0, 0.0], "velocity": [0.3, 0.1], "informed": [1, 2], "gain": 0.5}
TURN = {"position": [0.0, 1.0], "velocity": [-0.3, 0.0], "acceleration": {"kind": "turn", "angular_rate": 0.5},
        "informed": [1], "gain": 0.5}
OBSTACLES = [{"sphere": {"center": [2.0, 3.0], "radius": 0.5}}, {"wall": {"point": [0.0, -2.0], "normal": [0.0, 2.0]}}]


def _mission(law, leader=None, obstacles=None):
    radius = [1.5, 1.75, 2.0, 2.25, 2.5, 3.0] if law == "flocking-directed" else 2.0
    d = {"name": "contract", "law": law, "dim": DIM, "duration": 1.0, "dt": 0.01,
         "agents": {"count": N, "sensing_radius": radius, "input_bound": 2.0}}
    if law == "consensus-digraph":
        d["graph"] = {"edges": [[k, k + 1] for k in range(1, N)] + [[N, 1]]}
    if leader is not None:
        d["leader"] = leader
    if obstacles is not None:
        d["obstacles"] = obstacles
    return mission_from_dict(d)


CASES = [
    ("consensus-digraph", None, None, "(3.3)"),
    ("consensus-digraph", STRAIGHT, None, "(3.16)-(3.17)"),
    ("consensus-digraph", TURN, None, "(3.24)-(3.26)"),
    ("consensus-proximity", None, None, "(3.32)"),
    ("consensus-proximity", STRAIGHT, None, "(3.42)-(3.43)"),
    ("consensus-proximity", TURN, None, "(3.47)-(3.49)"),
    ("flocking", None, None, "(4.4)"),
    ("flocking", STRAIGHT, None, "(4.22)"),
    ("flocking", TURN, None, "(4.22)"),
    ("flocking", None, OBSTACLES, "(4.4)+(4.28)"),
    ("flocking", STRAIGHT, OBSTACLES, "(4.22)+(4.28)"),
    ("flocking-directed", None, None, "(4.53)"),
]


def test_the_registry_has_every_law_of_the_schema():
    assert set(LAWS) == set(LAW_GAINS)
    with pytest.raises(TypeError):
        LAWS["new-law"] = None  # read-only: no registration from elsewhere
    assert {law for law, *_ in CASES} == set(LAWS)


def _states(rng):
    p = np.c_[np.arange(N) * 0.8, rng.uniform(-0.2, 0.2, N)]
    v = rng.normal(size=(N, DIM)) * 0.3
    st = FleetState(0.3, p, v, np.zeros((N, DIM)))
    moved = FleetState(0.35, p * np.array([1.7, 1.0]), v, st.a)  # stretched: edges are lost
    return st, moved


@pytest.mark.parametrize("law,leader,obstacles,variant", CASES,
                         ids=[f"{c[0]}-{c[3]}-{'lead' if c[1] else 'none'}" for c in CASES])
@pytest.mark.parametrize("accel_mode", ["exact", "shared"])
def test_every_law_satisfies_the_contract(law, leader, obstacles, variant, accel_mode):
    m = _mission(law, leader, obstacles)
    ctrl = build_controller(m, accel_mode=accel_mode)
    assert isinstance(ctrl, ControllerProtocol)
    assert type(ctrl) is type(LAWS[law](m, accel_mode=accel_mode))
    # attributes
    assert ctrl.law == law and ctrl.variant == variant
    assert ctrl.dim == DIM and ctrl.n_agents == N
    for name in ("mass", "radius", "h"):
        a = getattr(ctrl, name)
        assert isinstance(a, np.ndarray) and a.shape == (N,) and a.dtype == float, name
    assert np.all(ctrl.mass > 0) and np.all(ctrl.radius > 0) and np.all(ctrl.h >= 0)
    assert ctrl.informed.dtype == bool and ctrl.informed.shape == (N,)
    assert np.array_equal(ctrl.informed, ctrl.h > 0)
    assert ctrl.informed.any() == (leader is not None)
    assert ctrl.input_bounds is None or (ctrl.input_bounds.shape == (N,) and np.all(ctrl.input_bounds > 0))
    assert ctrl.epsilon is None or (isinstance(ctrl.epsilon, float) and 0 <= ctrl.epsilon < ctrl.radius.min())
    assert (ctrl.epsilon is None) == (law in ("consensus-digraph", "flocking-directed"))
    assert isinstance(ctrl.needs_accelerations, bool)
    assert ctrl.needs_accelerations == (variant in ("(3.24)-(3.26)", "(3.47)-(3.49)"))
    assert isinstance(ctrl.obstacles, Obstacles) and len(ctrl.obstacles) == len(obstacles or [])
    # members on real states
    rng = np.random.default_rng(3)
    st, moved = _states(rng)
    topo = ctrl.init_topology(st)
    assert isinstance(topo, TopologyProtocol) and isinstance(topo.neighbours, Neighbours)
    assert topo.neighbours.n_agents == N and topo.neighbours.n_edges > 0
    L = ctrl.leader(st.t)
    if leader is None:
        assert L is None
    else:
        assert isinstance(L, LeaderState) and all(np.shape(x) == (DIM,) for x in (L.p, L.v, L.a))
    u = ctrl.inputs(st, topo, L)
    assert isinstance(u, np.ndarray) and u.shape == (N, DIM) and np.isfinite(u).all()
    assert np.array_equal(ctrl.inputs(st, topo, L), u)  # pure
    E = ctrl.energy(st, topo, L)
    assert isinstance(E, float) and (math.isnan(E) if law == "consensus-digraph" else math.isfinite(E) and E >= 0)
    s = ctrl.sigma(st, topo)
    if law.startswith("flocking"):
        assert isinstance(s, np.ndarray) and s.shape == (N,) and np.all(s > 0)
    else:
        assert s is None
    # update_topology: a new object when edges change, the same one when the process keeps them
    new = ctrl.update_topology(topo, moved)
    assert isinstance(new, TopologyProtocol)
    if law == "consensus-digraph":
        assert new is topo  # fixed digraph
    else:
        assert new is not topo and new.neighbours.edge_set() != topo.neighbours.edge_set()
        if ctrl.epsilon is not None:
            assert ctrl.update_topology(new, moved) is new
    assert ctrl.inputs(moved, new, ctrl.leader(moved.t)).shape == (N, DIM)
    assert ctrl.warm_up() is ctrl and ctrl.warm_up(st) is ctrl


@pytest.mark.parametrize("law", sorted(LAWS))
def test_dummy_state_fits_every_law(law):
    ctrl = build_controller(_mission(law))
    st = dummy_state(ctrl)
    assert st.p.shape == st.v.shape == (N, DIM) and np.isfinite(st.p).all()
    assert ctrl.init_topology(st).neighbours.n_edges > 0  # 0.5 min r apart: neighbours


@pytest.mark.parametrize("law", ["flocking", "flocking-directed"])
def test_sigma_is_one_formula_for_both_flocking_laws(law):
    """σ_i (4.19) = ln(1 + Π_{j∈N_i} ‖p_ij‖) over the law's in-neighbours, 0 at a collision."""
    ctrl = build_controller(_mission(law))
    rng = np.random.default_rng(5)
    st, _ = _states(rng)
    topo = ctrl.init_topology(st)
    nb = topo.neighbours
    ref = [math.log(1 + math.prod(float(np.linalg.norm(st.p[i] - st.p[j]))
                                  for j, k in zip(nb.src, nb.dst) if k == i)) for i in range(N)]
    np.testing.assert_allclose(ctrl.sigma(st, topo), ref, rtol=1e-12)
    p = st.p.copy()
    i, j = int(nb.dst[0]), int(nb.src[0])
    p[i] = p[j]
    assert ctrl.sigma(FleetState(st.t, p, st.v), topo)[i] == 0.0
