"""The law parameters the theorem checks need, resolved from a mission.

The checks evaluate the thesis's formulas with the *same* functions and parameter choices as
the control laws: the APFs come from :mod:`fleetctl.laws.potentials`, and the flocking gains
κ_ij, influences ω_i and the bounds ϑ̂, ξ̂, ν̂ from the flocking law's own parameter resolution
when it exposes one (see :func:`flocking_model`). Units: metres, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from fleetctl.mission.lawspec import LAW_GAINS


def _gain(mission, name: str, default: float) -> float:
    if name in mission.model.gains:
        return float(np.asarray(mission.model.gains[name], dtype=float).max())
    spec = LAW_GAINS.get(mission.model.law, {})
    if spec.get(name) is not None:
        return float(spec[name])
    return float(default)


def default_epsilon(mission) -> float:
    """Hysteresis ε [m]: ``mission.hysteresis``, else the laws' default."""
    if mission.model.hysteresis is not None:
        return float(mission.model.hysteresis)
    try:
        from fleetctl.laws import default_epsilon as law_eps  # type: ignore

        return float(law_eps(mission))
    except ImportError:
        return 0.1 * float(np.min(mission.radius))


@dataclass(frozen=True)
class ProximityModel:
    """Parameters of the proximity-graph consensus laws (3.32), (3.43), (3.49).

    Attributes:
        r: common sensing radius [m] (smallest radius when they differ; ``directed`` is True).
        eps: hysteresis ε [m] (Definition 3.2).
        psi_hat: ψ̂ of the APF (3.31).
        velocity_weight: constant edge weight a_ij of the velocity term.
        psi: ψ(s) (3.31), vectorised.
    """

    r: float
    eps: float
    psi_hat: float
    velocity_weight: float
    directed: bool
    psi: Callable = field(repr=False)


def proximity_model(mission) -> ProximityModel:
    from fleetctl.laws.potentials import BoundedAPF

    r = float(np.min(mission.radius))
    psi_hat = mission.model.potential.psi_max
    psi_hat = 100.0 if psi_hat is None else float(psi_hat)
    apf = BoundedAPF(r=r, psi_max=psi_hat)
    return ProximityModel(r=r, eps=default_epsilon(mission), psi_hat=psi_hat,
                          velocity_weight=_gain(mission, "velocity_gain", 1.0),
                          directed=bool(mission.directed_sensing), psi=apf.psi)


@dataclass(frozen=True)
class FlockingModel:
    """Parameters of the flocking laws (4.4), (4.22), (4.28) as the checks need them.

    Shapes: N agents, M obstacles.

    Attributes:
        r, d, eps, psi_hat: sensing radius, desired distance, hysteresis ε, ψ̂ of APF (4.18).
        psi: ψ(s) of (4.18) (unscaled; ψ_ij = κ_ij ψ by (4.10)).
        phi_hat: φ̂ = max |φ| over [0, r] (the obstacle APF's slope included when larger).
        theta_hat: ϑ̂ with ‖ϑ(x)‖ ≤ ϑ̂ (tanh velocity consensus: ϑ̂ = gain·√n).
        kappa: (N, N) constant κ_ij (diagonal unused).
        omega: (N,) influences ω_i (4.6).
        u_hat: (N,) input bounds û_i, or None.
        h: (N,) leader gains h_i (0 for uninformed agents / no leader).
        xi_hat, nu_hat: (N,) bounds of ξ_i0, ν_i0 (4.20)-(4.21) (0 without leader).
        xi_integral: p̃ (N, n) -> (N,) ∫_0^{p̃_i} ξ_i0(y)·dy (energy (4.25)).
        leader_p0, leader_v0: (n,) leader state at t0, or None.
        obstacles: list of ``("sphere", center (n,), radius)`` / ``("wall", point (n,), unit normal (n,))``.
        kappa_ob: (N,) κ_ik^ob (4.31)/(4.34).
        obstacle_range: detection range of the obstacle APF [m].
        psi_ob: obstacle APF (4.33) (unscaled), psi_ob_hat its maximum ψ̂_ob.
        kappa_rule: human description of how κ_ij, ω_i were chosen.
    """

    r: float
    d: float
    eps: float
    psi_hat: float
    psi: Callable
    phi_hat: float
    theta_hat: float
    kappa: np.ndarray
    omega: np.ndarray
    u_hat: np.ndarray | None
    h: np.ndarray
    xi_hat: np.ndarray
    nu_hat: np.ndarray
    xi_integral: Callable
    leader_p0: np.ndarray | None
    leader_v0: np.ndarray | None
    obstacles: list
    kappa_ob: np.ndarray
    obstacle_range: float
    psi_ob: Callable
    psi_ob_hat: float
    directed: bool
    kappa_rule: str


def _obstacles(mission) -> list:
    out = []
    for ob in mission.model.obstacles:
        if ob.sphere is not None:
            out.append(("sphere", np.asarray(ob.sphere.center, float), float(ob.sphere.radius)))
        else:
            a = np.asarray(ob.wall.normal, float)
            out.append(("wall", np.asarray(ob.wall.point, float), a / np.linalg.norm(a)))
    return out


def flocking_model(mission) -> FlockingModel:
    """Resolve the flocking parameters of ``mission`` (see :class:`FlockingModel`)."""
    from fleetctl.laws.potentials import FlockingAPF, ObstacleAPF

    n, dim = mission.n_agents, mission.model.dim
    r = float(np.min(mission.radius))
    pot = mission.model.potential
    d = float(pot.desired_distance) if pot.desired_distance is not None else r / 2
    psi_hat = float(pot.psi_max) if pot.psi_max is not None else 1.0
    apf = FlockingAPF(r=r, d=d, psi_max=psi_hat)
    R_o = float(pot.obstacle_distance) if pot.obstacle_distance is not None else r
    psi_o = float(pot.obstacle_psi_max) if pot.obstacle_psi_max is not None else psi_hat
    oapf = ObstacleAPF(r=R_o, psi_max=psi_o)
    obstacles = _obstacles(mission)
    m_ob = len(obstacles)
    phi_hat = max(apf.phi_hat, oapf.phi_hat) if m_ob else apf.phi_hat
    theta_hat = _gain(mission, "velocity_gain", 1.0) * np.sqrt(dim)
    h = np.zeros(n)
    xi_hat = np.zeros(n)
    nu_hat = np.zeros(n)
    p0 = v0 = None
    lpg = _gain(mission, "leader_position_gain", 1.0)
    lvg = _gain(mission, "leader_velocity_gain", 1.0)
    L = mission.model.leader
    if L is not None:
        g = np.broadcast_to(np.asarray(L.gain, dtype=float), (len(L.informed),))
        for k, a in enumerate(L.informed):
            h[a - 1] = g[k]
        inf = h > 0
        xi_hat[inf] = lpg * np.sqrt(dim)
        nu_hat[inf] = lvg * np.sqrt(dim)
        p0 = np.asarray(L.position, float)
        v0 = np.zeros(dim) if L.velocity is None else np.asarray(L.velocity, float)
    u_hat = None if mission.input_bound is None else np.asarray(mission.input_bound, float)
    K = max(n - 1 + m_ob, 1)
    if u_hat is not None:
        budget = u_hat - h * (xi_hat + nu_hat)
        budget = np.where(budget > 0, budget, np.nan)
        kap = budget / (K * (phi_hat + theta_hat))
        rule = "κ_ij = (û_i − h_i(ξ̂+ν̂)) / ((N − 1 + M)(φ̂ + ϑ̂)), ω_i = 1/(û_i − h_i(ξ̂+ν̂))"
    else:
        kap = np.ones(n)
        rule = "κ_ij = 1, ω_i = 1 (no input bounds)"
    kap = np.nan_to_num(kap, nan=0.0)
    kappa = np.repeat(kap[:, None], n, axis=1)
    with np.errstate(divide="ignore"):
        omega = np.where(kap > 0, 1.0 / np.where(kap > 0, kap, 1.0), np.inf) / (K * (phi_hat + theta_hat)) \
            if u_hat is not None else np.ones(n)

    def xi_integral(pt):
        # ξ_i0(y) = lpg·tanh(y) elementwise -> ∫ = lpg Σ_k log cosh(y_k)
        return lpg * np.logaddexp(pt, -pt).sum(axis=1) - lpg * np.log(2.0) * pt.shape[1]

    return FlockingModel(
        r=r, d=d, eps=default_epsilon(mission), psi_hat=psi_hat, psi=apf.psi, phi_hat=phi_hat,
        theta_hat=float(theta_hat), kappa=kappa, omega=omega, u_hat=u_hat, h=h, xi_hat=xi_hat,
        nu_hat=nu_hat, xi_integral=xi_integral, leader_p0=p0, leader_v0=v0, obstacles=obstacles,
        kappa_ob=kap.copy(), obstacle_range=R_o, psi_ob=oapf.psi, psi_ob_hat=psi_o,
        directed=bool(mission.directed_sensing), kappa_rule=rule)
