"""The parameters a user controls that ``fleetctl check --fix`` may change (:data:`PARAMS`,
name -> :class:`Param`), per law: :mod:`.shared` (consensus-proximity and flocking),
:mod:`.flocking`, :mod:`.digraph`; which condition each moves is in ``docs/theory.md``.

Masses, ``tanh_scale`` (no condition depends on it), ``degree_bound`` and the leader's
acceleration kind are not searched; law ``flocking-directed`` has none (Theorem 4.5's bound
(4.59) is evaluated at t0 only).
"""

from __future__ import annotations

import math

from fleetctl.certify.params import digraph, flocking, shared
from fleetctl.certify.params.base import Param
from fleetctl.errors import FleetctlError

#: the order suggestions are listed in (and the first clean one is offered by ``run``)
ORDER = ("hysteresis", "potential.desired_distance", "agents.sensing_radius", "potential.psi_max",
         "agents.input_bound", "leader.gain", "gains.velocity_gain", "gains.leader_position_gain",
         "gains.leader_position_scale", "gains.leader_velocity_gain", "leader.velocity",
         "agents.initial.velocity", "agents.initial.position", "gains.kappa1", "gains.kappa2")

_ALL = {p.name: p for p in (*shared.PARAMS, *flocking.PARAMS, *digraph.PARAMS)}
assert set(_ALL) == set(ORDER), sorted(set(_ALL) ^ set(ORDER))
PARAMS: dict[str, Param] = {name: _ALL[name] for name in ORDER}

velocity_centre = shared.velocity_centre


def free_params(mission) -> list[str]:
    """Names of the :data:`PARAMS` that apply to ``mission``'s law and fields, in :data:`ORDER`."""
    out = []
    for name, p in PARAMS.items():
        if mission.model.law not in p.laws:
            continue
        try:
            x0 = p.current(mission)
        except (FleetctlError, AttributeError, TypeError, ValueError):
            x0 = None
        if x0 is not None and math.isfinite(x0):
            out.append(name)
    return out


__all__ = ["PARAMS", "ORDER", "Param", "free_params", "velocity_centre"]
