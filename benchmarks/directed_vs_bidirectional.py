"""Equal radii: controller (4.53) vs the bidirectional flocking law (4.4) on the same initial
states (drawn by missions/directed_flock_equal_radii.yaml, seeds --seed...). Prints the rates
of connectivity kept throughout and of separation ≥ 0.3 m for both laws.

    python benchmarks/directed_vs_bidirectional.py --trials 30 --duration 10
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from fleetctl.mission import load_mission
from fleetctl.mission.sampling import initial_state
from fleetctl.sim import simulate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1000)
    a = ap.parse_args()
    directed = load_mission("missions/directed_flock_equal_radii.yaml")
    d = directed.to_dict()
    d.update(name="equal_radii_bidirectional", law="flocking", hysteresis=0.1,
             potential={"kind": "flocking", "desired_distance": 1.125, "psi_max": 1.0}, gains={"velocity_gain": 1.0})
    d["agents"]["input_bound"] = 35.0
    d["agents"]["initial"]["resample_until_valid"] = False
    from fleetctl.mission import mission_from_dict

    bidir = mission_from_dict(d, source="<equal radii, law (4.4)>")
    rows = {"flocking-directed (4.53)": [], "flocking (4.4)": []}
    for k in range(a.trials):
        st, _ = initial_state(directed, np.random.default_rng(a.seed + k))
        for name, m in (("flocking-directed (4.53)", directed), ("flocking (4.4)", bidir)):
            s = simulate(m, state=st, duration=a.duration, record_every=10**9).summary
            rows[name].append((bool(s["connected_throughout"]), (s["min_pair_distance"] or 0) >= 0.3,
                               float(s["final_velocity_spread"])))
    out = {name: {"trials": len(r), "connected_rate": sum(x[0] for x in r) / len(r),
                  "collision_free_rate": sum(x[1] for x in r) / len(r),
                  "final_velocity_spread_median": float(np.median([x[2] for x in r]))}
           for name, r in rows.items()}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
