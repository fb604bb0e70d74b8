"""Pure control laws of the thesis (Chapters 3-4) and the Controller factory.

Modules: :mod:`~fleetctl.laws.potentials` (APFs (3.31), (4.18), (4.33)),
:mod:`~fleetctl.laws.consensus` ((3.3), (3.17), (3.24)-(3.26), (3.32), (3.43), (3.47)-(3.49) and
energies (3.36), (3.45), (3.50)), :mod:`~fleetctl.laws.flocking` ((4.4), (4.22), (4.28), energies
(4.9), (4.25), (4.29), σ_i (4.19), the κ_ij/ω_i design), :mod:`~fleetctl.laws.obstacles`
(Lemma 4.3, and the one parsed obstacle list with its clearances), :mod:`~fleetctl.laws.leader`
(virtual leader trajectories), :mod:`~fleetctl.laws.controller` (the Controller of Sections 3.1,
3.2, 4.1), :mod:`~fleetctl.laws.directed` (Section 4.2), :mod:`~fleetctl.laws.contract` (the
Controller contract every law satisfies), :mod:`~fleetctl.laws.registry` (law name -> builder,
``build_controller``). See docs/laws.md.
"""

from fleetctl.laws.contract import ControllerProtocol, TopologyProtocol
from fleetctl.laws.controller import Controller, default_epsilon, flocking_design_values, leader_gains
from fleetctl.laws.leader import LeaderTrajectory, leader_from_mission
from fleetctl.laws.obstacles import Obstacles, parse_obstacles
from fleetctl.laws.potentials import BoundedAPF, FlockingAPF, ObstacleAPF
from fleetctl.laws.registry import LAWS, build_controller

__all__ = [
    "LAWS",
    "BoundedAPF",
    "Controller",
    "ControllerProtocol",
    "Obstacles",
    "TopologyProtocol",
    "parse_obstacles",
    "FlockingAPF",
    "LeaderTrajectory",
    "ObstacleAPF",
    "build_controller",
    "default_epsilon",
    "flocking_design_values",
    "leader_from_mission",
    "leader_gains",
]
