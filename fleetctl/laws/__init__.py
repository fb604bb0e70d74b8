"""Pure control laws of the thesis (Chapters 3-4) and the Controller factory.

Modules: :mod:`~fleetctl.laws.potentials` (APFs (3.31), (4.18), (4.33)),
:mod:`~fleetctl.laws.consensus` ((3.3), (3.17), (3.24)-(3.26), (3.32), (3.43), (3.47)-(3.49) and
energies (3.36), (3.45), (3.50)), :mod:`~fleetctl.laws.flocking` ((4.4), (4.22), (4.28), energies
(4.9), (4.25), (4.29), σ_i (4.19), the κ_ij/ω_i design), :mod:`~fleetctl.laws.obstacles`
(Lemma 4.3), :mod:`~fleetctl.laws.leader` (virtual leader trajectories),
:mod:`~fleetctl.laws.controller` (``build_controller``). See docs/laws.md.
"""

from fleetctl.laws.controller import (
    CONTROLLER_BUILDERS,
    Controller,
    build_controller,
    default_epsilon,
    flocking_design_values,
    leader_gains,
)
from fleetctl.laws.leader import LeaderTrajectory, leader_from_mission
from fleetctl.laws.potentials import BoundedAPF, FlockingAPF, ObstacleAPF

__all__ = [
    "CONTROLLER_BUILDERS",
    "BoundedAPF",
    "Controller",
    "FlockingAPF",
    "LeaderTrajectory",
    "ObstacleAPF",
    "build_controller",
    "default_epsilon",
    "flocking_design_values",
    "leader_from_mission",
    "leader_gains",
]
