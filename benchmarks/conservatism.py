"""Measured conservatism of the certified boundaries (docs/theory.md): sweep one parameter of a
mission across its certification boundary (fleetctl.certify.certified_boundary) and
simulate the ideal model over seeded draws at each value (compiled loop for flocking without
obstacles, fleetctl.sim.simulate otherwise). A trial succeeds when no edge is lost, the input
clamp never engages and (except for consensus-proximity, whose agents meet at one point) no pair
comes closer than flight.min_separation.

    PYTHONPATH=. python benchmarks/conservatism.py [--trials 20] [--case K] [--duration S] > conservatism.jsonl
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


def _run(m, state, duration=None):
    from fleetctl.sim import compiled

    if compiled.supports(m):
        s = compiled.simulate_summary(m, state=state, duration=duration)
    else:
        from fleetctl.sim import simulate

        s = simulate(m, state=state, check=False, duration=duration).summary
    # consensus-proximity drives the agents to one point (Theorems 3.4-3.6 promise connectivity
    # and consensus, no separation): there only edges and the clamp count
    apart = m.model.law != "consensus-proximity"
    ok = (s["edges_lost"] == 0 and (s["clamp_engaged_steps"] or 0) == 0
          and (not apart or s["min_pair_distance"] >= float(m.model.flight.min_separation)))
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


def sweep(path, param, values, trials, jitter, duration=None):
    m = load_mission(path)
    p = PARAMS[param]
    b = certified_boundary(m, param)
    base = _states(m, trials, jitter)
    rows = []
    for x in values:
        m2 = m.with_overrides(p.overrides(m, x))
        okc, lost = 0, []
        for st in base:
            ok, s = _run(m2, transform_state(m, p, x, st), duration)
            okc += ok
            lost.append(int(s["edges_lost"]))
        rows.append({"x": x, "value": p.value(m, x), "success": okc / len(base), "edges_lost": lost})
    emp = [r for r in rows if r["success"] == 1.0]
    return {"mission": m.model.name, "param": param, "current": b.current, "certified_boundary": b.boundary,
            "certified_direction": b.direction,
            "certified_value": None if b.boundary is None else p.value(m, b.boundary),
            "rows": rows, "trials": trials, "duration_s": duration or float(m.model.duration)}


#: (mission, parameter, values in the parameter's own coordinate, trials or None for --trials)
CASES = [
    ("missions/flock_3.yaml", "agents.initial.velocity", [0.0, 0.178, 0.25, 0.5, 0.75, 1.0], None),
    ("missions/flock_3.yaml", "leader.velocity", [0.178, 0.5, 1.0, 1.5, 2.0, 3.0], None),
    ("missions/mixed_flock_6.yaml", "hysteresis", [0.1, 0.3, 0.5, 0.766, 1.0, 3.0], None),
    ("missions/ex4_1_flocking.yaml", "hysteresis", [0.1, 0.3, 0.5, 0.7, 1.0], None),
    ("missions/ex4_1_flocking.yaml", "agents.initial.velocity", [0.05, 0.25, 0.5, 1.0], None),
    ("missions/ex4_2_flocking_leader.yaml", "agents.initial.velocity", [0.05, 0.25, 0.5, 1.0], None),
    # Theorem 3.6 (python integrator at dt = 0.01): fewer draws, and --duration 10 was used
    ("missions/ex3_6_proximity_leader.yaml", "potential.psi_max", [30.0, 100.0, 1710.0], 4),
]

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--jitter", type=float, default=0.3)
    ap.add_argument("--case", type=int, default=None)
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default: the mission's)")
    a = ap.parse_args()
    out = []
    for k, (path, param, values, n) in enumerate(CASES):
        if a.case is not None and k != a.case:
            continue
        t = time.time()
        r = sweep(path, param, values, n or a.trials, a.jitter, a.duration)
        r["wall_s"] = round(time.time() - t, 1)
        out.append(r)
        print(json.dumps(r), flush=True)
