"""Figures for every shape of mission: 1-D (x against t), 3-D (x-y projection), walls, spheres,
leader, no bounds; PNG files that matplotlib can read back."""

from __future__ import annotations

import numpy as np
import pytest

from fleetctl.mission import mission_from_dict
from fleetctl.sim import simulate, write_outputs
from fleetctl.state import FleetState, LeaderState

from test_sim_core import Spring, _no_check


class Led(Spring):
    def leader(self, t):
        return LeaderState(p=np.full(self._n, t * 0.1), v=np.full(self._n, 0.1), a=np.zeros(self._n))

    def sigma(self, state, topo):
        return np.log1p(np.ones(state.p.shape[0]))


@pytest.mark.parametrize("dim", [1, 3])
def test_figures_for_1d_and_3d_missions(tmp_path, dim):
    import matplotlib.image as mpimg

    obstacles = [{"wall": {"point": [0.0] * dim, "normal": [1.0] + [0.0] * (dim - 1)}},
                 {"sphere": {"center": [3.0] * dim, "radius": 0.5}}]
    m = mission_from_dict({"name": f"d{dim}", "law": "flocking", "dim": dim, "duration": 0.3, "dt": 0.05,
                           "agents": {"count": 3, "input_bound": [1.0, 2.0, 3.0]},
                           "leader": {"position": [0.0] * dim, "informed": [1]}, "obstacles": obstacles})
    ctrl = Led([1, 1, 1], k=0.5, r=1.5)
    ctrl._n = dim
    rng = np.random.default_rng(dim)
    st = FleetState(t=0.0, p=rng.uniform(0.5, 2, (3, dim)), v=rng.normal(size=(3, dim)) * 0.1)
    res = simulate(m, controller=ctrl, state=st, check=_no_check)
    assert res.summary["min_obstacle_clearance"] is not None
    out = write_outputs(res, tmp_path / "run")
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == ["energy.png", "errors.png", "inputs.png", "states.png", "trajectories.png"]
    for n in names:
        img = mpimg.imread(out / n)
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        assert img[..., :3].std() > 0.01  # not blank
    tr = np.load(out / "trajectory.npz")
    assert tr["leader_p"].shape == (res.t.shape[0], dim) and tr["sigma"].shape == (res.t.shape[0], 3)
    assert "mission frame ENU" in str(tr["doc"])
