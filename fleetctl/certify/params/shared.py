"""Parameters of both proximity laws, consensus-proximity (Theorems 3.4-3.6) and flocking
(Theorems 4.1-4.4): the hysteresis band, the sensing radius, ψ̂, the leader's gain and speed,
and the initial velocities / positions (as one scale factor each)."""

from __future__ import annotations

import numpy as np

from fleetctl.certify.params.base import Param, epsilon, explicit, g6, has_leader, list_show, radius, scalar_or_list
from fleetctl.state import FleetState

_LAWS = ("consensus-proximity", "flocking")


# --- initial velocities: v_i -> c + s (v_i - c), c = the leader's velocity (or the fleet's mean)


def velocity_centre(m) -> np.ndarray:
    """c: the leader's velocity, or the fleet's mean initial velocity (the box centre)."""
    L = m.model.leader
    if L is not None:
        return np.zeros(m.model.dim) if L.velocity is None else np.asarray(L.velocity, float)
    ini = m.model.agents.initial
    if explicit(ini.velocity):
        return np.asarray(ini.velocity, float).mean(axis=0)
    return np.asarray(ini.velocity.box, float).mean(axis=1)


def _vel_dev(m) -> float:
    """B0: the largest ‖v_i − c‖ now (explicit lists), or over the box (its farthest corner)."""
    ini = m.model.agents.initial
    c = velocity_centre(m)
    if explicit(ini.velocity):
        return float(np.max(np.linalg.norm(np.asarray(ini.velocity, float) - c, axis=1)))
    box = np.asarray(ini.velocity.box, float)
    far = np.where(np.abs(box[:, 0] - c) > np.abs(box[:, 1] - c), box[:, 0], box[:, 1])
    return float(np.linalg.norm(far - c))


def _vel_current(m):
    ini = m.model.agents.initial
    if ini.velocity is None and (m.model.leader is None or m.model.leader.velocity is None):
        return None  # zero velocities and no leader: nothing to shrink
    return 1.0


def _vel_overrides(m, s):
    ini = m.model.agents.initial
    c = velocity_centre(m)
    if ini.velocity is None or explicit(ini.velocity):
        v = np.zeros((m.n_agents, m.model.dim)) if ini.velocity is None else np.asarray(ini.velocity, float)
        return {"agents.initial.velocity": [[g6(e) for e in row] for row in (c + s * (v - c))]}
    box = np.asarray(ini.velocity.box, float)
    nb = c[:, None] + s * (box - c[:, None])
    return {"agents.initial.velocity": {"box": [[g6(lo), g6(hi)] for lo, hi in nb]}}


def _vel_show(m, s):
    ref = "the leader's velocity" if m.model.leader is not None else "the fleet's mean velocity"
    v = m.model.agents.initial.velocity
    box = "" if explicit(v) or v is None else " (box)"
    return f"every agent starts within {s * _vel_dev(m):.4g} m/s of {ref}{box}"


def _vel_state(m, s, state):
    c = velocity_centre(m)
    return FleetState(t=state.t, p=state.p, v=c + s * (np.asarray(state.v) - c), a=state.a)


# --- initial positions: p_i -> c + f (p_i - c) about their centroid (or the box centre)


def _pos_centre(m) -> np.ndarray:
    ini = m.model.agents.initial
    if explicit(ini.position):
        return np.asarray(ini.position, float).mean(axis=0)
    return np.asarray(ini.position.box, float).mean(axis=1)


def _pos_overrides(m, f):
    ini = m.model.agents.initial
    c = _pos_centre(m)
    if explicit(ini.position):
        p = np.asarray(ini.position, float)
        return {"agents.initial.position": [[g6(e) for e in row] for row in (c + f * (p - c))]}
    box = np.asarray(ini.position.box, float)
    nb = c[:, None] + f * (box - c[:, None])
    return {"agents.initial.position": {"box": [[g6(lo), g6(hi)] for lo, hi in nb]}}


def _pos_spacing(m, f) -> float:
    """Closest initial pair after scaling by f (explicit positions), else the box width."""
    ini = m.model.agents.initial
    if explicit(ini.position):
        p = np.asarray(ini.position, float)
        dd = np.linalg.norm(p[:, None] - p[None], axis=2)[np.triu_indices(len(p), 1)]
        return float(f * dd.min()) if dd.size else 0.0
    return float(f * np.ptp(np.asarray(ini.position.box, float), axis=1).max())


def _pos_show(m, f):
    what = "closest pair" if explicit(m.model.agents.initial.position) else "widest box side"
    return f"initial positions scaled ×{f:.4g} about their centre ({what} {_pos_spacing(m, f):.4g} m)"


def _pos_state(m, f, state):
    c = _pos_centre(m)
    return FleetState(t=state.t, p=c + f * (np.asarray(state.p) - c), v=state.v, a=state.a)


# --- radius, ψ̂, leader


def _r_current(m):
    return float(np.min(m.radius)) if np.ptp(m.radius) == 0 else None


def _r_lo(m) -> float:
    lo = 0.0
    if m.model.potential.desired_distance is not None:
        lo = max(lo, float(m.model.potential.desired_distance))
    if m.model.hysteresis is not None:
        lo = max(lo, float(m.model.hysteresis))
    return max(lo * (1 + 1e-6), radius(m) / 10)


def _psi_current(m):
    if m.model.potential.psi_max is not None:
        return float(m.model.potential.psi_max)
    return 100.0 if m.model.law == "consensus-proximity" else 1.0  # the laws' defaults


def _speed(m) -> float | None:
    L = m.model.leader
    if L is None or L.velocity is None:
        return None
    s = float(np.linalg.norm(L.velocity))
    return s if s > 0 else None


def _lv_overrides(m, x):
    v = np.asarray(m.model.leader.velocity, float)
    return {"leader.velocity": [g6(e) for e in v / np.linalg.norm(v) * x]}


_H_CUR, _H_OV, _H_VAL = scalar_or_list("leader.gain")


PARAMS = [
    Param(
        "hysteresis", _LAWS, current=epsilon,
        domain=lambda m: (radius(m) * 1e-3, radius(m) * (1 - 1e-6), "lin"),
        overrides=lambda m, x: {"hysteresis": float(x)},
        show=lambda m, x: f"hysteresis ε = {x:.4g} m", value=lambda m, x: float(x),
        monotone=False, unit="m",
        moves="energy bounds (3.37)/(3.38), (4.14), Q̄: ψ(r − ε) per possible new edge. ψ(r − ε) falls "
              "as ε grows up to r − d for (4.18) (and for every ε with (3.31)), so the bounds are monotone "
              "there; beyond r − d (flocking) ψ(r − ε) rises again."),
    Param(
        "agents.sensing_radius", _LAWS, current=_r_current,
        domain=lambda m: (_r_lo(m), 10 * radius(m), "log"),
        overrides=lambda m, x: {"agents.sensing_radius": float(x)},
        show=lambda m, x: f"sensing radius r = {x:.4g} m", value=lambda m, x: float(x),
        monotone=False, unit="m",
        moves="initial connectivity, the initial edges and their ψ, ψ(r − ε), φ̂ (so ω_i); defaults "
              "d = r/2 and ε follow r."),
    Param(
        "potential.psi_max", _LAWS, current=_psi_current,
        domain=lambda m: (_psi_current(m) / 1e3, _psi_current(m) * 1e4, "log"),
        overrides=lambda m, x: {"potential.psi_max": float(x)},
        show=lambda m, x: f"ψ̂ (potential.psi_max) = {x:.4g}", value=lambda m, x: float(x),
        monotone=True,
        moves="the bound ψ̂ / V̂ = ψ̂ itself; (3.31): ψ ≤ s²/(r − s) whatever ψ̂, so V(t0) + q·ψ(r − ε) "
              "against ψ̂ falls as ψ̂ grows; (4.18): ψ/ψ̂ is fixed while ω_i/ψ̂ = (K+M)(φ̂/ψ̂ + ϑ̂/ψ̂)/b_i falls, "
              "so the kinetic and leader terms shrink relative to V̂."),
    Param(
        "leader.gain", _LAWS, current=lambda m: _H_CUR(m) if has_leader(m) else None,
        domain=lambda m: (_H_CUR(m) / 1e3, _H_CUR(m) * 1e2, "log"),
        overrides=_H_OV, value=_H_VAL, show=list_show("leader gain h", "leader.gain"),
        monotone=True,
        moves="h_i < û_i/(ξ̂+ν̂); b_i (ω_i) and the leader potential Σ ω_i h_i ∫ξ of V(t0) (4.25); "
              "(3.45): the leader terms of V."),
    Param(
        "leader.velocity", _LAWS, current=_speed,
        domain=lambda m: (0.0, 3 * _speed(m), "lin"),
        overrides=_lv_overrides, value=lambda m, x: float(x),
        show=lambda m, x: f"leader speed ‖v_0‖ = {x:.4g} m/s (same direction)",
        monotone=False, unit="m/s",
        moves="the kinetic term ½Σω_i m_i‖v_i − v_0‖² of V(t0) (4.25)/(3.45); monotone in the speed when the "
              "fleet starts at rest (the term is then ∝ ‖v_0‖²)."),
    Param(
        "agents.initial.velocity", _LAWS, current=_vel_current, domain=lambda m: (0.0, 1.0, "lin"),
        overrides=_vel_overrides, value=lambda m, s: g6(s * _vel_dev(m)), show=_vel_show,
        monotone=True, unit="m/s", state_map=_vel_state,
        moves="the kinetic term of V(t0): with v_i → c + s(v_i − c) (c = v_0, or the fleet's mean) every "
              "relative velocity ṽ_i scales by s, the kinetic energy by s² (also relative to the WCOM)."),
    Param(
        "agents.initial.position", _LAWS,
        current=lambda m: None if m.model.agents.initial.position is None else 1.0,
        domain=lambda m: (0.2, 3.0, "log"),
        overrides=_pos_overrides, value=lambda m, f: g6(f), show=_pos_show,
        monotone=False, state_map=_pos_state,
        moves="the initial graph (connectivity, which pairs are edges), ψ of the initial edges, (3.37); "
              "the leader potential of V(t0)."),
]
