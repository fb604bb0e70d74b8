"""Theorem preconditions (``check_mission``) and runtime monitors (``Monitor``).

``check_mission(mission, state=None) -> CheckReport`` evaluates the conditions of the theorem
that covers the mission's law (Theorems 3.1-3.6, 4.1-4.4 of the thesis); ``Monitor`` watches a
running fleet tick by tick (separation, connectivity / initial edges, input bounds, energy
non-increase between topology switches). See ``docs/theory.md``.
"""

from fleetctl.theory.check import check_mission
from fleetctl.theory.monitors import Breach, Monitor, monitor_trajectory
from fleetctl.theory.report import CheckReport, Condition

__all__ = ["CheckReport", "Condition", "check_mission", "Monitor", "Breach", "monitor_trajectory"]


