"""Ideal-model closed-loop simulation (fixed-step RK4) and its outputs.

``simulate(mission, *, seed=None, duration=None, progress=None) -> SimResult`` integrates;
``write_outputs(result, out_dir, plots=True)`` writes ``summary.json``, ``trajectory.npz`` and
the figures atomically.

:mod:`fleetctl.sim.compiled` is a second engine for law ``flocking``: the same closed loop in one
numba-compiled whole-run loop that keeps only the summary (the campaigns' fast path). It is not
imported here (it loads numba): ``from fleetctl.sim.compiled import simulate_summary, supports``.
"""

from fleetctl.sim.core import SimResult, SimulationDiverged, auto_record_every, simulate
from fleetctl.sim.output import write_outputs

__all__ = ["SimResult", "SimulationDiverged", "auto_record_every", "simulate", "write_outputs"]
