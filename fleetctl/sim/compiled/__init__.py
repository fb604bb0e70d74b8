"""Compiled whole-run simulator for the bidirectional flocking laws (4.4)/(4.22): the
campaign's fast path.

``fleetctl sim`` (:func:`fleetctl.sim.simulate`) is the reference: it calls the law through the
Controller at every Runge-Kutta stage and records trajectories, which costs milliseconds of
Python per step at any fleet size. A campaign needs only each trial's summary, so this package
runs the *same* closed loop (same κ_i, ω_i, APF (4.18), tanh consensus, leader terms, hysteresis
process of Definition 3.2, RK4 with the topology held per step, the last-guard clamp, the energy
(4.9)/(4.25) and the summary definitions of :mod:`fleetctl.sim.core`) inside one numba-compiled
loop, taking its parameters from the mission's Controller (no second design of gains). Tests
assert it agrees with ``simulate`` on random missions to round-off (summation order differs, so
not bit for bit).

Covered: law ``flocking`` with a common sensing radius, with or without a virtual leader (the
leader's position and velocity are tabulated from ``ctrl.leader(t)`` at the RK4 stage times),
in 1-3 dimensions, without obstacles. :func:`supports` says whether a mission is covered; other
missions run through ``simulate``.

    from fleetctl.sim.compiled import simulate_summary, supports
    s = simulate_summary(mission, seed=3)   # dict: the summary keys + velocity_spread, final_p, final_v

Modules, in the order a step uses them:

- :mod:`~fleetctl.sim.compiled.driver`: :func:`supports`, :func:`simulate_summary` (parameters
  from the Controller, the leader table);
- :mod:`~fleetctl.sim.compiled.loop`: the RK4 loop and its running summary quantities;
- :mod:`~fleetctl.sim.compiled.forces`: u_i of (4.4)/(4.22), the clamp, the stage derivative;
- :mod:`~fleetctl.sim.compiled.law_kernels`: the scalar law functions (APF (4.18), tanh,
  leader term, ln cosh), fast paths of the fleetctl.laws reference;
- :mod:`~fleetctl.sim.compiled.cells`: the Verlet list of neighbour candidates on a cell grid;
- :mod:`~fleetctl.sim.compiled.hysteresis`: Definition 3.2 over the candidates, the on-pair list;
- :mod:`~fleetctl.sim.compiled.energy`: the energy (4.9)/(4.25) and the velocity spread;
- :mod:`~fleetctl.sim.compiled.summary`: the summary dict;
- :mod:`~fleetctl.sim.compiled.vector`: LLVM intrinsics (vector gather/scatter, bit cast) and
  the fixed-order sum;
- :mod:`~fleetctl.sim.compiled.jit`: the numba options, one cache stamp for the package.

Speed (docs/campaign.md "How the compiled loop is fast"): SIMD per-pair arithmetic with one
division per pair, vector gather/scatter, fixed-order sums so that the result does not depend
on the vector width or the worker.

``min_pair_distance`` is exact whenever it is below r + skin/2 (the list holds every such pair);
a fleet whose agents never come that close reports the smallest candidate distance, or the
exact initial/final value, whichever is smaller (documented in the README).

Importing this package imports numba (compiling nothing: each kernel compiles, or loads from
numba's on-disk cache, on first call).
"""

from fleetctl.sim.compiled.driver import simulate_summary, supports

__all__ = ["simulate_summary", "supports"]
