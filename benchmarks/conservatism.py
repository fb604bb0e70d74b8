"""Measured conservatism of the certified boundaries (docs/theory.md): sweep one parameter of a
mission across its certification boundary (fleetctl.certify.certified_boundary) and
simulate the ideal model over seeded draws at each value (compiled loop for flocking without
obstacles, fleetctl.sim.simulate otherwise). A trial succeeds when no edge is lost, no pair
comes closer than flight.min_separation and the input clamp never engages.

    PYTHONPATH=. python benchmarks/conservatism.py [--trials 20] > conservatism.json
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from fleetctl.mission import load_mission
from fleetctl.mission.sampling import draw_initial_state, is_random
from fleetctl.state import FleetState
from fleetctl.certify import PARAMS, certified_boundary, reference_state, transform_state


def _run(m, state):
    from fleetctl.sim import compiled

    if compiled.supports(m):
        s = compiled.simulate_summary(m, state=state)
    else:
        from fleetctl.sim import simulate

        s = simulate(m, state=state, check=False).summary
    ok = (s["edges_lost"] == 0 and s["min_pair_distance"] >= float(m.model.flight.min_separation)
          and (s["clamp_engaged_steps"] or 0) == 0)
    return ok, s


def _states(m, trials, jitter, seed=0):
    """Initial states: box draws (seeds 0..trials-1) or, for explicit ones, the state jittered by
    ±jitter m in position."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(trials):
        if is_random(m):
            st = draw_initial_state(m, np.random.default_rng(k)).state
        else:
            st = reference_state(m)
            st = FleetState(t=0.0, p=st.p + rng.uniform(-jitter, jitter, st.p.shape), v=st.v, a=st.a)
        out.append(st)
    return out


def sweep(path, param, values, trials, jitter):
    m = load_mission(path)
    p = PARAMS[param]
    b = certified_boundary(m, param)
    base = _states(m, trials, jitter)
    rows = []
    for x in values:
        m2 = m.with_overrides(p.overrides(m, x))
        okc = 0
        for st in base:
            ok, _ = _run(m2, transform_state(m, p, x, st))
            okc += ok
        rows.append({"x": x, "value": p.value(m, x), "success": okc / len(base)})
    emp = [r for r in rows if r["success"] == 1.0]
    return {"mission": m.model.name, "param": param, "current": b.current, "certified_boundary": b.boundary,
            "certified_direction": b.direction,
            "certified_value": None if b.boundary is None else p.value(m, b.boundary),
            "rows": rows, "trials": trials}


CASES = [
    ("missions/flock_3.yaml", "agents.initial.velocity", [0.0, 0.178, 0.25, 0.5, 0.75, 1.0]),
    ("missions/flock_3.yaml", "leader.velocity", [0.178, 0.5, 1.0, 1.5, 2.0, 3.0]),
    ("missions/quickstart.yaml", "agents.initial.velocity", [0.5, 1.0, 2.0, 4.0, 8.0]),
    ("missions/ex4_1_flocking.yaml", "hysteresis", [0.1, 0.3, 0.5, 0.7, 1.0]),
    ("missions/ex4_1_flocking.yaml", "agents.initial.velocity", [0.05, 0.25, 0.5, 1.0]),
    ("missions/ex4_2_flocking_leader.yaml", "agents.initial.velocity", [0.05, 0.25, 0.5, 1.0]),
]

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--jitter", type=float, default=0.3)
    ap.add_argument("--case", type=int, default=None)
    a = ap.parse_args()
    out = []
    for k, (path, param, values) in enumerate(CASES):
        if a.case is not None and k != a.case:
            continue
        t = time.time()
        r = sweep(path, param, values, a.trials, a.jitter)
        r["wall_s"] = round(time.time() - t, 1)
        out.append(r)
        print(json.dumps(r), flush=True)
