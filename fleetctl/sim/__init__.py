"""Ideal-model closed-loop simulation (fixed-step RK4) and its outputs.

``simulate(mission, *, seed=None, duration=None, progress=None) -> SimResult`` integrates;
``write_outputs(result, out_dir, plots=True)`` writes ``summary.json``, ``trajectory.npz`` and
the figures atomically.
"""

from fleetctl.sim.core import SimResult, SimulationDiverged, auto_record_every, simulate
from fleetctl.sim.output import write_outputs

__all__ = ["SimResult", "SimulationDiverged", "auto_record_every", "simulate", "write_outputs"]
