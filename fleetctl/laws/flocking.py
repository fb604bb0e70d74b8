"""Flocking on bidirectional proximity graphs with heterogeneous input bounds (Section 4.1).

Laws (forces u_i [N]; the thesis's agents (4.1) have unit mass, here m_i v̇_i = u_i):

* leaderless (4.4) with (4.10):  u_i = −Σ_{j∈N_i} κ_ij (∇_{p_i} ψ(‖p_ij‖) + ϑ(v_ij));
* leader-followers (4.22):       ... − h_i (ξ_i0(p_i0) + ν_i0(v_i0));
* obstacle avoidance (4.28):     ... − Σ_{k∈N_i^ob} κ^ob_i (∇_{p_i} ψ_o(‖p_ik‖) + ϑ_o(v_ik)),

with ψ the APF (4.18) (:class:`~fleetctl.laws.potentials.FlockingAPF`), ψ_o the obstacle APF
(4.33), p_ik = p_i − p̌_ik, v_ik = v_i − v̌_ik from the virtual agents of Lemma 4.3.

Functions chosen where the thesis leaves a choice:

* velocity consensus ϑ(x) = c_v tanh(x / σ_v) element-wise (Example 4.1 has c_v = σ_v = 1),
  odd and bounded, ‖ϑ(x)‖ ≤ ϑ̂ = c_v √n;
* leader position term ξ_i0(x) = c_ξ tanh(x / ℓ_ξ) element-wise: ξ(0) = 0, xᵀξ(x) > 0 (4.20),
  ‖ξ‖ ≤ ξ̂ = c_ξ √n, potential ∫ξ·dy = c_ξ ℓ_ξ Σ_k ln cosh(x_k/ℓ_ξ);
* leader velocity term ν_i0(x) = c_ν tanh(x / σ_v) element-wise (4.21), ν̂ = c_ν √n;
* obstacle alignment ϑ_o(x) = c_o tanh(‖x‖/σ_v) x/‖x‖ (radial, ϑ̂_o = c_o). Radial, not
  element-wise, because Lemma 4.4 needs v_iᵀ ϑ_o((I − μP) v_i) ≥ 0, which holds for a radial
  saturation (I − μP is positive semi-definite) but fails for element-wise tanh in general.

Gains κ_ij, κ^ob_i and influences ω_i (:func:`design_gains`): with the input budget
b_i = û_i − h_i (ξ̂ + ν̂) left after the leader terms (b_i = û_i for uninformed agents),
K the largest possible neighbourhood (N − 1 unless ``degree_bound`` is given) and M the number of
obstacles,

    κ_ij(s) = κ_i = b_i / ((K + M)(φ̂* + ϑ̂*))  for every s ∈ [0, r],   ω_i = 1/κ_i,
    κ^ob_i  = κ_i,   φ̂* = max(φ̂, φ̂_o), ϑ̂* = max(ϑ̂, ϑ̂_o)  (φ̂* = φ̂, ϑ̂* = ϑ̂ without obstacles),

(the thesis's (4.32)/(4.35) take φ̂^ob = φ̂; the common maxima make them hold as written).

Then ω_i κ_ij = 1 = ω_j κ_ji: the detail-balance condition (4.11) holds identically, and in
every state with at most K neighbours Σ_j κ_ij + Σ_k κ^ob_i ≤ b_i/(φ̂* + ϑ̂*), i.e. (4.15), (4.26),
(4.32), (4.35) hold and ‖u_i‖ ≤ (K + M) κ_i (φ̂*+ϑ̂*) + h_i(ξ̂+ν̂) ≤ û_i. Example
4.1's formula is garbled in the text; its readable part (ω_i = (N − 1)/û_i, κ proportional to
û_i/((N − 1)(φ̂ + ϑ̂))) is this choice with K = N − 1 up to a common factor.

Because ω_i κ_ij = 1, the pair potential in the energy is the unscaled ψ and V̂ of (4.14) is ψ̂.

Collective energies (:func:`flocking_energy`), with W = Σ_i ω_i m_i:

    V = ½ Σ_i Σ_{j∈N_i} ω_i κ_ij ψ(‖p_ij‖) + ½ Σ_i ω_i m_i ‖ṽ_i‖²
        + Σ_i ω_i h_i ∫_0^{p̃_i} ξ_i0(y)·dy + Σ_i Σ_{k∈N_i^ob} ω_i κ^ob_i ψ_o(‖p_ik‖).

* (4.9) leaderless: ṽ_i = v_i − v̄, v̄ the WCOM (4.6) weighted by ω_i m_i (ω_i for unit masses);
* (4.25) leader: p̃_i = p_i − p_0, ṽ_i = v_i − v_0 (4.24). The thesis writes ½ ω_i h_i ∫ξ; with
  that factor V̇ is not sign-definite (the kinetic term contributes −ω_i h_i ṽ_iᵀξ), so the leader
  term is counted once, without the ½, which makes Lemma 4.2's V̇ ≤ 0 exact;
* (4.29) with obstacles: the obstacle term added. Without a leader the velocities are taken in
  the obstacles' frame (ṽ_i = v_i): the WCOM is not inertial once obstacle forces act, and in the
  obstacles' frame Lemma 4.4 holds exactly. With a leader moving at v_0 ≠ 0 next to obstacles,
  V̇ = (dissipation) + Σ ω_i κ^ob_i φ_o a_ik·v_0, which can be positive: Lemma 4.4 does not hold
  exactly there (the energy is reported as defined; see docs/laws.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fleetctl.laws._edges import edge_sum, row_norm
from fleetctl.laws.obstacles import VirtualAgents, virtual_agents
from fleetctl.laws.potentials import FlockingAPF, ObstacleAPF

_TINY = 1e-12


def tanh_consensus(x, gain: float = 1.0, scale: float = 1.0):
    """ϑ(x) = gain · tanh(x/scale) element-wise; ‖ϑ(x)‖ < gain·√n. Shape as x."""
    return gain * np.tanh(np.asarray(x, float) / scale)


def radial_saturation(x, gain: float = 1.0, scale: float = 1.0):
    """gain · tanh(‖x‖/scale) · x/‖x‖ row-wise (0 at x = 0); norm < gain. x (K, n)."""
    x = np.asarray(x, float)
    nrm = row_norm(x)
    f = gain * np.tanh(nrm / scale) / np.maximum(nrm, _TINY)
    return f[:, None] * x


def log_cosh(x):
    """ln cosh(x), overflow-free."""
    a = np.abs(np.asarray(x, float))
    return a + np.log1p(np.exp(-2.0 * a)) - np.log(2.0)


@dataclass(frozen=True)
class FlockingParams:
    """Everything the flocking laws (4.4), (4.22), (4.28) need besides the state.

    Attributes:
        apf: the APF ψ (4.18).
        kappa: (N,) κ_i = κ_ij for all j (distance gains, (4.10)).
        omega: (N,) ω_i (WCOM influences, (4.6)); ω_i κ_i = 1 (4.11).
        mass: (N,) m_i [kg].
        vel_gain, vel_scale: c_v, σ_v [m/s] of ϑ.
        h: (N,) leader gains h_i (0 for uninformed) or None.
        xi_gain, xi_scale: c_ξ [N], ℓ_ξ [m] of ξ_i0.
        nu_gain: c_ν [N] of ν_i0 (scale σ_v).
        obstacle_apf: ψ_o (4.33) or None.
        kappa_ob: (N,) κ^ob_i or None.
        ob_gain: c_o [N] of ϑ_o.
        spheres: tuple of (centre (n,), radius); walls: tuple of (point (n,), unit normal (n,)).
    """

    apf: FlockingAPF
    kappa: np.ndarray
    omega: np.ndarray
    mass: np.ndarray
    vel_gain: float = 1.0
    vel_scale: float = 1.0
    h: np.ndarray | None = None
    xi_gain: float = 0.25
    xi_scale: float = 1.0
    nu_gain: float = 0.25
    obstacle_apf: ObstacleAPF | None = None
    kappa_ob: np.ndarray | None = None
    ob_gain: float = 1.0
    spheres: tuple = field(default_factory=tuple)
    walls: tuple = field(default_factory=tuple)

    @property
    def has_obstacles(self) -> bool:
        return bool(self.obstacle_apf is not None and (self.spheres or self.walls))


def design_gains(u_hat, dim: int, apf: FlockingAPF, vel_gain: float, *, h=None, xi_gain: float = 0.0,
                 nu_gain: float = 0.0, degree_bound: int, n_obstacles: int = 0,
                 obstacle_apf: ObstacleAPF | None = None, ob_gain: float = 0.0):
    """κ_i, κ^ob_i, ω_i and budgets b_i of the module docstring (detail balance (4.11) and the
    input conditions (4.15)/(4.26)/(4.32)/(4.35) by construction).

    Returns dict with ``kappa`` (N,), ``kappa_ob`` (N,), ``omega`` (N,), ``budget`` (N,) b_i [N],
    ``phi_hat``, ``theta_hat``, ``phi_hat_ob``, ``theta_hat_ob``, ``leader_bound`` (N,)
    h_i (ξ̂ + ν̂) [N], ``degree_bound`` K. Raises ValueError naming the first agent whose leader
    terms alone use up its bound (h_i ≥ û_i/(ξ̂ + ν̂), outside the range of Theorem 4.2).
    """
    u_hat = np.asarray(u_hat, float)
    N = u_hat.shape[0]
    rn = np.sqrt(dim)
    phi_hat = apf.phi_hat
    theta_hat = vel_gain * rn
    hh = np.zeros(N) if h is None else np.asarray(h, float)
    lead = hh * (xi_gain + nu_gain) * rn
    budget = u_hat - lead
    if np.any(budget <= 0):
        i = int(np.argmax(budget <= 0))
        raise ValueError(
            f"agent {i + 1}: leader terms h_i(ξ̂+ν̂) = {lead[i]:g} use up its input bound û_i = {u_hat[i]:g}; "
            f"Theorem 4.2 needs h_i < {u_hat[i] / ((xi_gain + nu_gain) * rn):g}")
    K = int(degree_bound)
    M = int(n_obstacles)
    denom = max(K + M, 1)
    phi_hat_ob = obstacle_apf.phi_hat if (obstacle_apf is not None and M) else 0.0
    theta_hat_ob = ob_gain if M else 0.0
    # with obstacles one common bound φ̂* = max(φ̂, φ̂_o), ϑ̂* = max(ϑ̂, ϑ̂_o): (4.32)/(4.35) as written
    phi_s, th_s = max(phi_hat, phi_hat_ob), max(theta_hat, theta_hat_ob)
    # (1 − 1e-12): keep Σ κ_ij (φ̂*+ϑ̂*) ≤ b_i true in floating point, not just on paper
    kappa = budget / (denom * (phi_s + th_s)) * (1.0 - 1e-12)
    kappa_ob = kappa.copy() if M else np.zeros(N)
    return {
        "kappa": kappa, "kappa_ob": kappa_ob, "omega": 1.0 / kappa, "budget": budget,
        "phi_hat": phi_hat, "theta_hat": theta_hat, "phi_hat_ob": phi_hat_ob,
        "theta_hat_ob": theta_hat_ob, "phi_hat_star": phi_s, "theta_hat_star": th_s,
        "leader_bound": lead, "degree_bound": K, "n_obstacles": M,
    }


def flocking_pair_sum(p, v, src, dst, apf: FlockingAPF, vel_gain: float, vel_scale: float, n_pairs: int | None = None,
                      pj=None, vj=None):
    """Σ_{j∈N_i} (∇_{p_i} ψ(‖p_ij‖) + ϑ(v_ij)) (N, n): the per-edge part of (4.4) before κ_i.

    With ``n_pairs`` = P (an undirected edge list whose edges k and k + P are reverses, as
    :attr:`fleetctl.graph.hysteresis.Topology.n_pairs` guarantees) each pair is evaluated once:
    the term is antisymmetric (p_ji = −p_ij, v_ji = −v_ij, φ even in p_ij, tanh odd).

    ``pj``, ``vj`` (E, n): per-edge neighbour states (edge k's sender as its receiver knows it,
    e.g. last received over a radio) used instead of ``p[src]``, ``v[src]``; the pair shortcut
    does not apply then (``n_pairs`` must be None)."""
    N = p.shape[0]
    if pj is not None:
        if n_pairs is not None:
            raise ValueError("per-edge neighbour states need the full edge list (n_pairs None)")
        dp = p[dst] - pj
        dv = v[dst] - vj
    else:
        if n_pairs is not None:
            src, dst = src[:n_pairs], dst[:n_pairs]
        dp = p[dst] - p[src]
        dv = v[dst] - v[src]
    s = row_norm(dp)
    g = (apf.phi(s) / np.maximum(s, _TINY))[:, None] * dp
    g += vel_gain * np.tanh(dv / vel_scale)
    if n_pairs is None:
        return edge_sum(dst, g, N)
    return edge_sum(dst, g, N) - edge_sum(src, g, N)


def obstacle_sum(p, v, prm: FlockingParams, va: VirtualAgents | None = None):
    """Σ_{k∈N_i^ob} (∇_{p_i} ψ_o(‖p_ik‖) + ϑ_o(v_ik)) (N, n) of (4.28), before κ^ob_i."""
    N, n = p.shape
    if va is None:
        va = virtual_agents(p, v, prm.spheres, prm.walls, prm.obstacle_apf.r)
    if va.size == 0:
        return np.zeros((N, n))
    g = prm.obstacle_apf.phi(va.s)[:, None] * va.normal
    g += radial_saturation(v[va.agent] - va.v, prm.ob_gain, prm.vel_scale)
    return edge_sum(va.agent, g, N)


def flocking_inputs(p, v, src, dst, prm: FlockingParams, leader=None, pair_sum=None):
    """Inputs u (N, n) [N] of (4.4), (4.22) (with ``leader`` and ``prm.h``) and (4.28) (with
    obstacles in ``prm``). ``pair_sum`` optionally supplies :func:`flocking_pair_sum` computed by
    a compiled kernel."""
    p = np.asarray(p, float)
    v = np.asarray(v, float)
    S = flocking_pair_sum(p, v, src, dst, prm.apf, prm.vel_gain, prm.vel_scale) if pair_sum is None else pair_sum
    u = -prm.kappa[:, None] * S
    if prm.has_obstacles:
        u -= prm.kappa_ob[:, None] * obstacle_sum(p, v, prm)
    if leader is not None and prm.h is not None:
        ep = p - np.asarray(leader.p, float)[None, :]
        ev = v - np.asarray(leader.v, float)[None, :]
        u -= prm.h[:, None] * (prm.xi_gain * np.tanh(ep / prm.xi_scale) + prm.nu_gain * np.tanh(ev / prm.vel_scale))
    return u


def flocking_energy(p, v, src, dst, prm: FlockingParams, leader=None) -> float:
    """Collective energy (4.9) / (4.25) / (4.29) as defined in the module docstring."""
    p = np.asarray(p, float)
    v = np.asarray(v, float)
    om = prm.omega
    s = row_norm(p[dst] - p[src])
    E = 0.5 * float((om[dst] * prm.kappa[dst] * prm.apf.psi(s)).sum())
    wm = om * prm.mass
    if leader is not None and prm.h is not None:
        ev = v - np.asarray(leader.v, float)[None, :]
        ep = p - np.asarray(leader.p, float)[None, :]
        E += float((om * prm.h * prm.xi_gain * prm.xi_scale * log_cosh(ep / prm.xi_scale).sum(1)).sum())
    elif prm.has_obstacles:
        ev = v
    else:
        ev = v - (wm[:, None] * v).sum(0) / wm.sum()
    E += 0.5 * float((wm * np.einsum("ij,ij->i", ev, ev)).sum())
    if prm.has_obstacles:
        va = virtual_agents(p, v, prm.spheres, prm.walls, prm.obstacle_apf.r)
        if va.size:
            i = va.agent
            E += float((om[i] * prm.kappa_ob[i] * prm.obstacle_apf.psi(va.s)).sum())
    return E


def collision_indicator(p, src, dst) -> np.ndarray:
    """σ_i = ln(1 + Π_{j∈N_i} ‖p_ij‖) (4.19), (N,); 0 iff agent i collides with a neighbour.

    Computed as logaddexp(0, Σ ln ‖p_ij‖) (no overflow); an empty neighbourhood gives ln 2."""
    p = np.asarray(p, float)
    N = p.shape[0]
    s = row_norm(p[dst] - p[src])
    with np.errstate(divide="ignore"):
        logs = np.log(s)
    tot = np.bincount(dst, weights=logs, minlength=N)
    return np.logaddexp(0.0, tot)
