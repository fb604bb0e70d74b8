"""Safety monitors of the outer loop and the decision they lead to.

- :func:`theorem_monitor`: ``fleetctl.theory.Monitor`` for the law in force (connectivity,
  lost edges, input bound, obstacle clearance, energy non-increase with a 5 % tolerance), with
  an :class:`EnergyTap` that keeps the energy it evaluates so the tick computes it once.
- :class:`SeparationWatch`: the physical minimum separation on 3-D positions (2-D missions
  may fly in altitude layers), a breach when it starts.
- :func:`breach_decision`: which breaches (and a geofence breach) trigger ``on_breach``.

Where the next steps plug in: on real PX4, monitors act on distance minus an uncertainty
margin; :meth:`SeparationWatch.update` is where a margin from the state filter's uncertainty
would be subtracted (today there is none: the state is raw telemetry).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleetctl import metrics


@dataclass(frozen=True)
class MonitorParams:
    """Attributes:
        energy_tol_rel, energy_tol_abs: tolerance of the energy non-increase check (real
            vehicles are not the ideal double integrators the energy argument is about).
    """

    energy_tol_rel: float = 0.05
    energy_tol_abs: float = 1e-3


class EnergyTap:
    """The monitor's energy function that also keeps the last value (``value``, nan before)."""

    def __init__(self, ctrl):
        self.ctrl = ctrl
        self.value = float("nan")

    def __call__(self, state, topo) -> float:
        self.value = float(self.ctrl.energy(state, topo, self.ctrl.leader(state.t)))
        return self.value


def theorem_monitor(ctrl, mission, params: MonitorParams = MonitorParams()):
    """(Monitor, EnergyTap) for ``ctrl`` flying ``mission``. Separation is checked on the
    physical positions by :class:`SeparationWatch` (``min_separation=0`` here: the monitor
    then only flags coincident agents)."""
    from fleetctl.theory import Monitor

    tap = EnergyTap(ctrl)
    mon = Monitor.from_controller(ctrl, mission, energy=tap, energy_tol_rel=params.energy_tol_rel,
                                  energy_tol_abs=params.energy_tol_abs, min_separation=0.0)
    return mon, tap


@dataclass
class SepBreach:
    """A breach of the physical minimum separation (3-D distance between vehicles)."""

    t: float
    value: float
    bound: float
    kind: str = "separation"

    @property
    def detail(self) -> str:
        return f"two vehicles are {self.value:.3g} m apart (< {self.bound:g} m)"


class SeparationWatch:
    """Smallest 3-D distance between vehicles against ``bound`` [m]; a breach is reported
    when it starts (not again while it lasts)."""

    def __init__(self, bound: float):
        self.bound = float(bound)
        self.active = False

    def update(self, t: float, p3: np.ndarray):
        """``p3`` (n, 3) [m], n ≥ 2. Returns (distance [m], SepBreach or None)."""
        d = metrics.min_pair_distance(p3)
        breach = SepBreach(t, d, self.bound) if d < self.bound and not self.active else None
        self.active = d < self.bound
        return d, breach


def breach_decision(breaches: list, act_on, geofence_hit: bool, on_breach: str):
    """What this tick's breaches lead to.

    Args:
        breaches: the tick's new breaches (``.kind``); act_on: the kinds that act
            (``flight.act_on``, may include ``"geofence"``); geofence_hit: a vehicle is outside;
        on_breach: ``continue | hold-all | land-all``.
    Returns:
        (acting breaches (those listed in act_on, then "geofence" if it acts), the policy hit
        ``(policy, reason)`` or None).
    """
    trig = [b for b in breaches if b.kind in act_on]
    if geofence_hit and "geofence" in act_on:
        trig.append("geofence")
    if trig and on_breach != "continue":
        what = trig[0] if isinstance(trig[0], str) else trig[0].kind
        return trig, (on_breach, f"safety breach: {what}")
    return trig, None
