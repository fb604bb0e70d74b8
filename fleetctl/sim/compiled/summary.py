"""The compiled simulator's summary: the dict :func:`fleetctl.sim.compiled.simulate_summary`
returns, built by the one summary builder (:func:`fleetctl.sim.summary.build_summary`) from the
totals the loop kept (:func:`fleetctl.sim.compiled.loop.run`).

The loop accumulates inside numba what :class:`fleetctl.sim.summary.SummaryAccumulator` keeps
for ``fleetctl sim``, by the same definitions (:mod:`fleetctl.sim.summary`): pairs of the
undirected graph as links, switches as changes of the edge set, connectivity of every topology
in force, the energy increase within intervals of fixed edge set. It hands them over as
:class:`~fleetctl.sim.summary.Totals`; the end figures (spreads, leader errors with the offsets)
come from the final state in the builder.

Keys: :data:`fleetctl.sim.summary.COMPILED_KEYS` (those of ``fleetctl sim``'s summary a campaign
row uses), plus three arrays the reference's summary does not have: ``velocity_spread``
(steps + 1,) [m/s] at every step (the convergence time and a velocity-spread goal are read from
it), ``final_p`` and ``final_v`` (N, n) at T_end [m], [m/s]. Always None here:
``min_obstacle_clearance`` (no obstacles) and ``strongly_connected_throughout`` (bidirectional
sensing only).

``min_pair_distance`` [m] is the loop's minimum over the steps, which is exact whenever it is
below r + skin/2 (the candidate list holds every such pair), combined with the exact initial
and final values.
"""

from __future__ import annotations

import math
import time

import numpy as np


def loop_totals(loop_out, p0: np.ndarray, p: np.ndarray, has_ub: bool):
    """:class:`~fleetctl.sim.summary.Totals` of the tuple :func:`fleetctl.sim.compiled.loop.run`
    returned (its edge counts are pairs: links of the undirected graph), with the minimum pair
    distance completed by the exact values at p0 and p (N, n) [m], the initial and final
    positions; has_ub: input bounds were in play."""
    from fleetctl import metrics
    from fleetctl.sim.summary import Totals

    (min_pair, lost, added, switches, conn, max_ratio, clamp_steps, E0, E, inc_max, _) = loop_out
    return Totals(
        min_pair=min(float(min_pair), metrics.min_pair_distance(p0), metrics.min_pair_distance(p)),
        edges_lost=int(lost), edges_added=int(added), n_switches=int(switches), connected=bool(conn),
        max_input_ratio=float(max_ratio) if has_ub else None, clamp_steps=int(clamp_steps),
        energy_initial=float(E0), energy_final=float(E), energy_increase_max=float(inc_max),
        energy_finite=math.isfinite(E0) and math.isfinite(E))


def build_summary(mission, ctrl, loop_out, spread, *, p0, v0, seed: int, T_end: float, dt: float,
                  steps: int, n_draws: int, has_leader: bool, has_ub: bool, check, wall0: float) -> dict:
    """The summary dict of a run.

    loop_out: the tuple :func:`fleetctl.sim.compiled.loop.run` returned; spread (steps + 1,) the
    velocity spread it filled; p0, v0 (N, n) the initial state [m], [m/s]; seed, T_end [s],
    dt [s], steps, n_draws (initial-state draws) as run; has_leader, has_ub whether a virtual
    leader and input bounds were in play; check the theorem check (None: fleetctl.theory's
    ``check_mission``), evaluated on the initial state; wall0 the run's start
    (``time.perf_counter()``) for ``wall_s``.
    """
    from fleetctl.sim.summary import COMPILED_KEYS
    from fleetctl.sim.summary import build_summary as build
    from fleetctl.state import FleetState

    N, n = p0.shape
    Y = loop_out[-1]
    p = np.ascontiguousarray(Y[:, :n])
    v = np.ascontiguousarray(Y[:, n:])
    if check is None:
        from fleetctl.theory import check_mission as check
    theorem = check(mission, FleetState(t=0.0, p=p0, v=v0)).to_dict()
    s = build(mission, loop_totals(loop_out, p0, p, has_ub), n_agents=N, dim=n, duration_s=T_end, dt=dt,
              steps=steps, seed=seed, n_draws=n_draws, record_every=None, p=p, v=v,
              leader=ctrl.leader(T_end) if has_leader else None, theorem=theorem)
    out = s.to_dict(COMPILED_KEYS, extra={"wall_s": time.perf_counter() - wall0})
    out.update(velocity_spread=spread, final_p=p, final_v=v)
    return out
