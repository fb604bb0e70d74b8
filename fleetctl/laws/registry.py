"""The registry of laws: law name -> builder, in one place.

``LAWS[name](mission, *, accel_mode="exact")`` builds the controller of a mission whose
``law`` is ``name``; every builder returns an object satisfying
:class:`fleetctl.laws.contract.ControllerProtocol`. The names are those of the mission schema
(:data:`fleetctl.mission.lawspec.LAW_GAINS`; a test keeps the two in step). Nothing registers
itself on import: a new law is a new line here.

=====================  =================================================  ================
law                    builder                                            thesis
=====================  =================================================  ================
consensus-digraph      :class:`~fleetctl.laws.controller.Controller`      Section 3.1
consensus-proximity    :class:`~fleetctl.laws.controller.Controller`      Section 3.2
flocking               :class:`~fleetctl.laws.controller.Controller`      Section 4.1
flocking-directed      :func:`~fleetctl.laws.directed.build_directed_controller`  Section 4.2
=====================  =================================================  ================
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Callable, Mapping

from fleetctl.errors import MissionError
from fleetctl.laws.contract import ControllerProtocol
from fleetctl.laws.controller import Controller
from fleetctl.laws.directed import build_directed_controller

Builder = Callable[..., ControllerProtocol]


def _controller(mission, *, accel_mode: str = "exact") -> Controller:
    return Controller(mission, accel_mode=accel_mode)


#: law name -> builder(mission, *, accel_mode="exact") -> ControllerProtocol (read-only)
LAWS: Mapping[str, Builder] = MappingProxyType({
    "consensus-digraph": _controller,
    "consensus-proximity": _controller,
    "flocking": _controller,
    "flocking-directed": build_directed_controller,
})


def build_controller(mission, *, accel_mode: str = "exact") -> ControllerProtocol:
    """The controller of ``mission`` (raises MissionError for an unusable combination).

    ``accel_mode``: "exact" (``sim``: the implicit laws (3.24)-(3.26), (3.47)-(3.49) solved for all
    agents at once) or "shared" (``run``: neighbours' accelerations from ``state.a``); see
    :mod:`fleetctl.laws.controller`.
    """
    law = mission.model.law
    builder = LAWS.get(law)
    if builder is None:
        raise MissionError(f"no controller for law {law}", file=mission.source, field="law")
    return builder(mission, accel_mode=accel_mode)
