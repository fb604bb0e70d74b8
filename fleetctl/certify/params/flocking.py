"""Parameters of the flocking laws only (Theorems 4.1-4.4): the desired distance d of the APF
(4.18), the input bounds û_i, and the gains c_v, c_ξ, ℓ_ξ, c_ν."""

from __future__ import annotations

from fleetctl.certify.params.base import (
    Param,
    desired_distance,
    field_of,
    gain_param,
    has_leader,
    list_show,
    radius,
    scalar_or_list,
)

_LAW = ("flocking",)
_UB_CUR, _UB_OV, _UB_VAL = scalar_or_list("agents.input_bound")


def _ub_current(m):
    if field_of(m, "agents.input_bound") is None:
        return 1.0  # the flocking laws' documented default û_i = 1 N
    return _UB_CUR(m)


def _ub_overrides(m, x):
    if field_of(m, "agents.input_bound") is None:
        return {"agents.input_bound": float(x)}
    return _UB_OV(m, x)


def _ub_value(m, x):
    if field_of(m, "agents.input_bound") is None:
        return float(x)
    return _UB_VAL(m, x)


PARAMS = [
    Param(
        "potential.desired_distance", _LAW, current=desired_distance,
        domain=lambda m: (radius(m) * 1e-2, radius(m) * (1 - 1e-6), "lin"),
        overrides=lambda m, x: {"potential.desired_distance": float(x)},
        show=lambda m, x: f"desired distance d = {x:.4g} m", value=lambda m, x: float(x),
        monotone=False, unit="m",
        moves="(4.14)/Q̄: ψ of every initial edge and of r − ε, φ̂ (so κ_i, ω_i and the kinetic/leader "
              "terms); with no explicit hysteresis ε = r − d moves with it."),
    Param(
        "agents.input_bound", _LAW, current=_ub_current, domain=lambda m: (1e-2, 1e3, "log"),
        overrides=_ub_overrides, value=_ub_value, show=list_show("input bound û", "agents.input_bound", " N"),
        monotone=True, unit="N",
        moves="the budgets b_i = û_i − h_i(ξ̂+ν̂), hence κ_i and ω_i = 1/κ_i: larger û_i shrink the kinetic "
              "and leader terms of V̄ (4.14) and make h_i < û_i/(ξ̂+ν̂) easier."),
    gain_param("velocity_gain", _LAW, "ϑ̂ = c_v√n in κ_i = b_i/((K+M)(φ̂+ϑ̂)): smaller c_v, smaller ω_i "
               "and kinetic/leader terms of V̄ (4.14)."),
    gain_param("leader_position_gain", _LAW, "ξ̂ = c_ξ√n in b_i, and the leader potential "
               "Σ ω_i h_i c_ξ ℓ_ξ Σ ln cosh(p̃/ℓ_ξ) of V(t0) (4.25)", applies=has_leader),
    gain_param("leader_position_scale", _LAW, "the leader potential c_ξ ℓ_ξ ln cosh(p̃/ℓ_ξ) falls "
               "as ℓ_ξ grows (d/dℓ = ln cosh u − u tanh u ≤ 0)", applies=has_leader, unit="m"),
    gain_param("leader_velocity_gain", _LAW, "ν̂ = c_ν√n in b_i (so ω_i)", applies=has_leader),
]
