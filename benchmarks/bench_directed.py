"""Cost of ∇γ and of one evaluation of (4.53), against baselines in the same run.

* exact Jacobian ∇_{p_q}γ_m via the group inverse (fleetctl.graph.eigvec.gamma_jacobian)
  vs. central finite differences of γ (2·N·n eigen-solves) vs. the thesis's spanning-tree
  formulas (4.43)-(4.47) by enumeration (small N only);
* one controller evaluation u = (4.53) for N agents (what `fleetctl run` pays per tick).

    python benchmarks/bench_directed.py
"""

from __future__ import annotations

import time

import numpy as np

from fleetctl.graph import is_strongly_connected, proximity_neighbours
from fleetctl.graph.eigvec import WeightedDigraph, gamma_jacobian, left_eigvec, spanning_tree_gamma
from fleetctl.laws.directed import DirectedParams, directed_inputs, weighted_digraph


def config(rng, n, spacing=0.9):
    box = spacing * np.sqrt(n) / 2
    r = np.linspace(1.5, 3.0, n)
    while True:
        p = rng.uniform(-box, box, (n, 2))
        if is_strongly_connected(proximity_neighbours(p, r)):
            return p, r


def best(f, reps):
    """Smallest CPU time of ``reps`` calls [s] (process time: robust on a loaded machine)."""
    ts = []
    for _ in range(reps):
        t = time.process_time()
        f()
        ts.append(time.process_time() - t)
    return min(ts)


def main() -> None:
    rng = np.random.default_rng(0)
    print(f"{'N':>5} {'E':>6} {'exact ∇γ [ms]':>14} {'finite diff [ms]':>17} {'trees [ms]':>11} {'(4.53) [ms]':>12}")
    for n in (5, 6, 7, 12, 25, 50, 100, 200):
        p, r = config(rng, n)
        prm = DirectedParams(radius=r, rho=0.6 * r)
        nb = proximity_neighbours(p, r)
        g = weighted_digraph(p, nb, prm)
        keep = g.a > 0
        g = WeightedDigraph(n, g.src[keep], g.dst[keep], g.a[keep], g.da[keep], g.dist[keep], g.unit[keep])
        reps = 20 if n <= 50 else 5
        t_exact = best(lambda: gamma_jacobian(g), reps)

        def fd():
            h = 1e-6
            for q in range(n):
                for d in range(2):
                    pp = p.copy(); pp[q, d] += h
                    pm = p.copy(); pm[q, d] -= h
                    left_eigvec(weighted_digraph(pp, nb, prm).laplacian())
                    left_eigvec(weighted_digraph(pm, nb, prm).laplacian())

        t_fd = best(fd, 3 if n <= 50 else 1) if n <= 100 else float("nan")
        t_tree = best(lambda: spanning_tree_gamma(g), 1) if n <= 6 else float("nan")
        v = rng.normal(size=p.shape)
        t_u = best(lambda: directed_inputs(p, v, nb, prm), reps)
        print(f"{n:5d} {int(keep.sum()):6d} {t_exact*1e3:14.3f} {t_fd*1e3:17.2f} {t_tree*1e3:11.1f} {t_u*1e3:12.3f}")


if __name__ == "__main__":
    main()
