"""Flocking on directed proximity graphs (Section 4.2): weights (4.39), measure (4.38), APF with
properties (i)-(v) of Section 4.2.2, controller (4.53), disagreement vector (4.54), energy (4.57).

Agents sense at their own radius r_i, so j is an in-neighbour of i when ‖p_i - p_j‖ < r_i
(4.37) and the proximity graph D(p) is a digraph. All arrays are in the mission frame (ENU,
metres, seconds): positions ``p`` (N, n), velocities ``v`` (N, n); edges follow
:class:`fleetctl.graph.Neighbours` (edge k: ``dst[k]`` = i receives from ``src[k]`` = j).

Design choices (the thesis leaves these open; see docs/directed.md):

* Weight (4.39): ``a_ij(s) = 1`` for ``s < ρ_i``, ``α(s) = (1 + cos(π x))/2`` with
  ``x = (s - ρ_i)/(r_i - ρ_i)`` on ``[ρ_i, r_i]``, 0 beyond; ``ρ_i = rho_ratio · r_i``. α is
  C¹ (zero slope at both ends), strictly decreasing, so edges appear and vanish continuously and
  u is continuous. ``b_ij = a'_ij / a_ij = -(π/(r_i - ρ_i)) tan(π x / 2)`` is bounded on every
  ``[ρ_i, r_i - ε]`` but not up to r_i: a weight that vanishes continuously at r_i cannot have a
  bounded b (the thesis's b̄ in (4.59) implicitly assumes one). The code never divides by a:
  it uses a' directly.
* APF: ``ψ_ij(s, μ) = ψ̂ (e^{-s/d} - e^{-r_i/d}) + κ ln μ`` on ``[0, r_i] × (1, ∞)``.
  (i) ψ ≥ 0 because e^{-s/d} ≥ e^{-r_i/d} for s ≤ r_i and ln μ > 0 for μ > 1.
  (ii) φ = ∂ψ/∂s = -(ψ̂/d) e^{-s/d} < 0.  (iii) ϕ = ∂ψ/∂μ = κ/μ > 0.
  (iv) |φ| ≤ φ̄ = ψ̂/d.  (v) ϕ = χ/μ with χ ≡ κ, so χ̄ = κ.
  ψ → ∞ as μ → ∞ (some γ_k → 0, i.e. D(p) about to lose strong connectivity): that barrier is
  what Theorem 4.5 relies on. Note that (iv) makes ψ bounded in s, so no APF satisfying
  (i)-(v) tends to infinity at s → 0; the proof's collision argument ("ψ_ij → ∞ as ‖p_ij‖ → 0")
  does not follow from (i)-(v). Collision avoidance is therefore measured, not guaranteed.
* Controller (4.53): ``u_i = -(1/γ_i) Σ_j ∇_{p_i} ψ_ij - c Σ_j a_ij (v_i - v_j)``, with
  ``∇_{p_i} ψ_ij = φ_ij u_ij + ϕ_ij ∇_{p_i} μ_ij`` (4.51) and ∇_{p_i} μ_ij from (4.49) using the
  exact gradients of :mod:`fleetctl.graph.eigvec`. (4.36) is a unit-mass double integrator; for
  missions with masses m_i the force returned is m_i times (4.53), so the acceleration is
  exactly the thesis's closed loop.
* γ is normalised (1ᵀγ = 1, as Lemma 4.6 needs). It is computed centrally from all positions
  (Assumptions 4.2 and 4.3 say each agent knows it; nobody knows how to do that distributedly).
* If D(p) is not strongly connected the law is undefined (μ = ∞). The controller then keeps
  flying a *degraded* law, flagged by :attr:`DirectedFlockingController.last_degraded`: the
  repulsion and velocity-consensus terms with γ_i := 1/N and no μ terms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fleetctl.errors import MissionError
from fleetctl.graph.eigvec import (
    NotRootedError,
    WeightedDigraph,
    gamma_gradient_pairs,
    gamma_jacobian,
    generalized_algebraic_connectivity,
    group_inverse,
    left_eigvec,
)
from fleetctl.graph.neighbours import Neighbours, is_strongly_connected, proximity_neighbours
from fleetctl.laws.contract import warm_up
from fleetctl.laws.flocking import collision_indicator
from fleetctl.laws.obstacles import Obstacles
from fleetctl.metrics import velocity_spread
from fleetctl.state import FleetState, LeaderState

LAW = "flocking-directed"


def _strong(L: np.ndarray) -> bool:
    """Strong connectivity of the digraph with off-diagonal pattern L[i, j] < 0 (j -> i)."""
    n = L.shape[0]
    C = ((L < 0).T | np.eye(n, dtype=bool)).astype(float)
    steps = 1
    while steps < n:
        C = np.minimum(C @ C, 1.0)
        steps *= 2
    return bool((C > 0).all())
_TINY = 1e-12


# ----------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class DirectedParams:
    """Parameters of the directed flocking law.

    Attributes:
        radius: (N,) sensing radii r_i [m] (4.37).
        rho: (N,) onset radii ρ_i < r_i [m] where weights start to decay (4.39).
        c: velocity-consensus gain of (4.53) [1/s].
        psi_hat: repulsion scale ψ̂ of the APF [m²/s², i.e. J/kg].
        d: repulsion length d of the APF [m].
        kappa: connectivity-barrier gain κ of the APF [m²/s²].
    """

    radius: np.ndarray
    rho: np.ndarray
    c: float = 1.0
    psi_hat: float = 1.0
    d: float = 0.5
    kappa: float = 1.0

    @property
    def phi_bar(self) -> float:
        """φ̄ = sup |φ_ij| = ψ̂/d, property (iv)."""
        return self.psi_hat / self.d

    @property
    def chi_bar(self) -> float:
        """χ̄ = sup |χ_ij| = κ, property (v)."""
        return self.kappa


def params_from_mission(mission) -> DirectedParams:
    """Resolve :class:`DirectedParams` from a mission (gains c, connectivity_gain, rho_ratio;
    potential.psi_max → ψ̂ (default 1), potential.desired_distance → d (default min r_i / 4))."""
    r = np.asarray(mission.radius, dtype=float)
    ratio = float(mission.gain("rho_ratio"))
    if not 0.0 <= ratio < 1.0:
        raise MissionError(f"must be in [0, 1) (ρ_i = rho_ratio · r_i < r_i), got {ratio:g}",
                           file=mission.source, field="gains.rho_ratio")
    pot = mission.potential
    if pot.kind not in (None, "directed"):
        raise MissionError(f"law {LAW} uses the 'directed' APF, not {pot.kind!r}",
                           file=mission.source, field="potential.kind")
    d = float(pot.desired_distance) if pot.desired_distance is not None else float(r.min()) / 4.0
    psi_hat = float(pot.psi_max) if pot.psi_max is not None else 1.0
    return DirectedParams(radius=r, rho=ratio * r, c=float(mission.gain("c")), psi_hat=psi_hat,
                          d=d, kappa=float(mission.gain("connectivity_gain")))


# ----------------------------------------------------------------------------- weights (4.39)


def edge_weight(s, rho, r):
    """Edge weight a_ij(s) (4.39) and its slope ∂a_ij/∂s [1/m]; arrays broadcast.

    ``s`` = ‖p_ij‖ [m], ``rho`` = ρ_i, ``r`` = r_i (of the *receiving* agent i).
    """
    s = np.asarray(s, dtype=float)
    width = np.maximum(np.asarray(r, dtype=float) - rho, _TINY)
    x = np.clip((s - rho) / width, 0.0, 1.0)  # 0 below ρ_i, 1 beyond r_i
    a = 0.5 * (1.0 + np.cos(np.pi * x))
    da = (-0.5 * np.pi) * np.sin(np.pi * x) / width
    return a, da


def weight_log_slope(s, rho, r):
    """b_ij(s) = a'_ij(s)/a_ij(s) [1/m] of (4.39)-(4.40) on [0, r_i); -inf at s ≥ r_i."""
    s = np.asarray(s, dtype=float)
    width = np.maximum(np.asarray(r, float) - np.asarray(rho, float), _TINY)
    x = np.clip((s - rho) / width, 0.0, 1.0)
    with np.errstate(over="ignore", divide="ignore"):
        b = np.where(s <= rho, 0.0, -np.pi / width * np.tan(0.5 * np.pi * x))
    return np.where(s >= r, -np.inf, b)


# ----------------------------------------------------------------------------- measure, APF


def connectivity_measure(gi, gj):
    """μ_ij = γ_i/γ_j + γ_j/γ_i (4.38) and its partials (∂μ/∂γ_i, ∂μ/∂γ_j)."""
    gi = np.asarray(gi, dtype=float)
    gj = np.asarray(gj, dtype=float)
    mu = gi / gj + gj / gi
    return mu, 1.0 / gj - gj / gi**2, 1.0 / gi - gi / gj**2


def apf(s, mu, r, params: DirectedParams):
    """APF ψ_ij(s, μ) and partials φ = ∂ψ/∂s, ϕ = ∂ψ/∂μ (properties (i)-(v), Section 4.2.2).

    ``s`` = ‖p_ij‖ ∈ [0, r_i] [m], ``mu`` = μ_ij ∈ (1, ∞), ``r`` = r_i [m]; arrays broadcast.
    """
    s = np.asarray(s, dtype=float)
    mu = np.asarray(mu, dtype=float)
    e = np.exp(-s / params.d)
    psi = params.psi_hat * (e - np.exp(-np.asarray(r, float) / params.d)) + params.kappa * np.log(mu)
    phi = -(params.psi_hat / params.d) * e
    varphi = params.kappa / mu
    return psi, phi, varphi


# ----------------------------------------------------------------------------- the digraph


def weighted_digraph(p: np.ndarray, nb: Neighbours, params: DirectedParams) -> WeightedDigraph:
    """Distance-weighted digraph over the edges of ``nb`` at positions p (N, n) (4.39)."""
    p = np.asarray(p, dtype=float)
    i, j = nb.dst, nb.src
    diff = p[i] - p[j]
    dist = np.linalg.norm(diff, axis=1)
    unit = diff / np.maximum(dist, _TINY)[:, None]
    a, da = edge_weight(dist, params.rho[i], params.radius[i])
    return WeightedDigraph(nb.n_agents, j, i, a, da, dist, unit)


def _positive(g: WeightedDigraph) -> WeightedDigraph:
    keep = g.a > 0
    if keep.all():
        return g
    return WeightedDigraph(g.n_agents, g.src[keep], g.dst[keep], g.a[keep], g.da[keep],
                           g.dist[keep], g.unit[keep])


@dataclass(frozen=True)
class DirectedTopology:
    """Proximity digraph D(p) (4.37) at the last update; no hysteresis memory (Section 4.2.2 drops
    the hysteresis process: weights (4.39) make edge changes continuous).

    Attributes:
        neighbours: edges with ‖p_ij‖ < r_i, ``weight`` = a_ij at update time.
        strongly_connected: whether D(p) (edges with a_ij > 0) is strongly connected.
    """

    neighbours: Neighbours
    strongly_connected: bool


@dataclass(frozen=True)
class DirectedEval:
    """Everything (4.53) needs at one state. Shapes: γ (N,), J (N, N, n) with J[q, m] = ∇_{p_q}γ_m,
    per-edge arrays (E,) aligned with ``graph`` (edges with a_ij > 0 only)."""

    graph: WeightedDigraph
    gamma: np.ndarray
    J: np.ndarray | None  # only with evaluate(..., full_jacobian=True)
    mu: np.ndarray | None
    psi: np.ndarray
    phi: np.ndarray
    varphi: np.ndarray | None
    grad_mu: np.ndarray | None  # (E, n) ∇_{p_i} μ_ij
    degraded: bool


def evaluate(p: np.ndarray, nb: Neighbours, params: DirectedParams, jacobian: bool = True,
             full_jacobian: bool = False) -> DirectedEval:
    """γ, μ_ij, ψ_ij, φ_ij, ϕ_ij and ∇_{p_i}μ_ij (4.49) on every edge with a_ij > 0.

    ``jacobian=False`` skips ∇γ (grad_mu is None): enough for the energy (4.57).
    ``full_jacobian=True`` also fills ``J`` (N, N, n) (otherwise None)."""
    g = _positive(weighted_digraph(p, nb, params))
    n = g.n_agents
    i, j = g.dst, g.src
    gamma = None
    if n > 1 and g.src.shape[0] > 0:
        try:
            gamma = left_eigvec(g.laplacian())
        except NotRootedError:
            gamma = None
    if n == 1:
        gamma = np.ones(1)
    if gamma is None or gamma.min() <= _TINY:
        # not strongly connected: (4.53) is undefined (μ = ∞); degraded law
        gam = np.full(n, 1.0 / max(n, 1))
        psi, phi, _ = apf(g.dist, 2.0, params.radius[i], params)
        psi = psi - params.kappa * np.log(2.0)
        return DirectedEval(g, gam, None, None, psi, phi, None, None, True)
    mu, dmu_i, dmu_j = connectivity_measure(gamma[i], gamma[j])
    psi, phi, varphi = apf(g.dist, mu, params.radius[i], params)
    if not jacobian:
        return DirectedEval(g, gamma, None, mu, psi, phi, varphi, None, False)
    L = g.laplacian()
    G = group_inverse(L, gamma)
    E = i.shape[0]
    # only ∇_{p_i}γ_i and ∇_{p_i}γ_j for the edges (j -> i) are needed (4.49); the dense full
    # Jacobian (BLAS) is faster until its E·N·n entries get large, then only the pairs
    if full_jacobian or E * n * p.shape[1] <= 2_000_000:
        J = gamma_jacobian(g, gamma, G)[1]
        grad_mu = dmu_i[:, None] * J[i, i] + dmu_j[:, None] * J[i, j]
        J = J if full_jacobian else None
    else:
        pairs = gamma_gradient_pairs(g, np.concatenate([i, i]), np.concatenate([i, j]), gamma, G)
        grad_mu = dmu_i[:, None] * pairs[:E] + dmu_j[:, None] * pairs[E:]
        J = None
    return DirectedEval(g, gamma, J, mu, psi, phi, varphi, grad_mu, False)


# ----------------------------------------------------------------------------- the law


def directed_inputs(p: np.ndarray, v: np.ndarray, nb: Neighbours, params: DirectedParams,
                    ev: DirectedEval | None = None) -> np.ndarray:
    """Controller (4.53) as accelerations (N, n) [m/s²] for unit-mass agents (4.36)."""
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    if ev is None:
        ev = evaluate(p, nb, params)
    g = ev.graph
    i, j = g.dst, g.src
    grad_psi = ev.phi[:, None] * g.unit  # (4.51) first term
    if not ev.degraded:
        grad_psi = grad_psi + ev.varphi[:, None] * ev.grad_mu
    term = -grad_psi / ev.gamma[i][:, None] - params.c * g.a[:, None] * (v[i] - v[j])
    u = np.zeros_like(p)
    np.add.at(u, i, term)
    return u


def disagreement(v: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """Velocity disagreement δ (N, n) [m/s] (4.54)-(4.55): δ_i = v_i - Σ_k γ_k v_k."""
    v = np.asarray(v, dtype=float)
    return v - (np.asarray(gamma)[:, None] * v).sum(axis=0)[None, :]


def directed_energy(p: np.ndarray, v: np.ndarray, nb: Neighbours, params: DirectedParams,
                    ev: DirectedEval | None = None) -> float:
    """Collective energy V(p, v) (4.57) [m²/s²]: ½ ΣΣ ψ_ij + ½ Σ γ_i ‖δ_i‖². ``inf`` when D(p) is
    not strongly connected (μ = ∞)."""
    if ev is None:
        ev = evaluate(p, nb, params, jacobian=False)
    if ev.degraded and nb.n_agents > 1:
        return float("inf")
    delta = disagreement(v, ev.gamma)
    return float(0.5 * ev.psi.sum() + 0.5 * (ev.gamma * (delta**2).sum(axis=1)).sum())


def gain_bound(p: np.ndarray, v: np.ndarray, nb: Neighbours, params: DirectedParams) -> dict:
    """Right-hand side of (4.59) at one state: c ≥ b̄/(γ̃ α) (4N(N-1)²(φ̄ + χ̄) + v̄).

    b̄ = max |b_ij| over the current edges, γ̃ = min γ_i, α = α(L(p)) (Lemma 2.9), φ̄ and χ̄ the
    APF's bounds (iv), (v), v̄ = max_{i,k} ‖v_i - v_k‖ (the bound Lemma 4.6 iv uses). Returns a dict
    with all ingredients and ``threshold`` (inf when D(p) is not strongly connected).
    """
    p = np.asarray(p, dtype=float)
    v = np.asarray(v, dtype=float)
    n = p.shape[0]
    g = _positive(weighted_digraph(p, nb, params))
    out = {"N": n, "phi_bar": params.phi_bar, "chi_bar": params.chi_bar}
    vbar = velocity_spread(v)
    b = weight_log_slope(g.dist, params.rho[g.dst], params.radius[g.dst])
    bbar = float(np.abs(b).max()) if b.size else 0.0
    try:
        gamma = left_eigvec(g.laplacian()) if n > 1 else np.ones(1)
    except NotRootedError:
        gamma = np.zeros(n)
    gmin = float(gamma.min())
    alpha = generalized_algebraic_connectivity(g.laplacian(), gamma) if gmin > 0 else 0.0
    out.update(b_bar=bbar, gamma_min=gmin, alpha=alpha, v_bar=vbar)
    if gmin <= 0 or alpha <= 0:
        out["threshold"] = float("inf")
    else:
        out["threshold"] = float(bbar / (gmin * alpha) * (4 * n * (n - 1) ** 2 * (params.phi_bar + params.chi_bar) + vbar))
    return out


class DirectedFlockingController:
    """The ``flocking-directed`` law behind :class:`fleetctl.laws.contract.ControllerProtocol`.

    ``init_topology``/``update_topology`` find D(p) with a KD-tree; ``inputs`` returns forces
    (N, n) [N] = m_i × (4.53); ``energy`` is (4.57); ``leader`` is None (leaderless law), so
    ``h`` is 0 and nobody is ``informed``; no hysteresis (``epsilon`` None), no obstacle terms.
    ``dim`` is None only when built from parameters alone (no mission).
    """

    law = LAW

    variant = "(4.53)"
    needs_accelerations = False
    epsilon = None

    def __init__(self, params: DirectedParams, mass: np.ndarray | None = None, mission=None):
        self.params = params
        n = params.radius.shape[0]
        self.n_agents = n
        self.radius = params.radius
        self.mission = mission
        self.dim = int(mission.model.dim) if mission is not None else None
        self.mass = np.ones(n) if mass is None else np.asarray(mass, dtype=float)
        self.input_bounds = None if mission is None or mission.input_bound is None else np.asarray(mission.input_bound, float)
        self.h = np.zeros(n)
        self.informed = np.zeros(n, dtype=bool)
        self.obstacles = Obstacles()
        self.last_degraded = False

    @classmethod
    def from_mission(cls, mission) -> "DirectedFlockingController":
        if mission.leader is not None:
            raise MissionError(f"law {LAW} is leaderless (Section 4.2); remove the leader section",
                               file=mission.source, field="leader")
        if mission.obstacles:
            raise MissionError(f"law {LAW} has no obstacle terms", file=mission.source, field="obstacles")
        if mission.model.offsets is not None:
            raise MissionError(f"offsets δ_i are used by law consensus-digraph only, not {LAW}",
                               file=mission.source, field="offsets")
        return cls(params_from_mission(mission), np.asarray(mission.mass, dtype=float), mission)

    def _topology(self, p: np.ndarray) -> DirectedTopology:
        nb = proximity_neighbours(p, self.params.radius)
        g = weighted_digraph(p, nb, self.params)
        nb = Neighbours(nb.n_agents, nb.src, nb.dst, g.a)
        keep = g.a > 0
        n = nb.n_agents
        if n <= 96:  # transitive closure: cheaper than scipy's csgraph for small fleets
            L = np.zeros((n, n))
            L[nb.dst[keep], nb.src[keep]] = -1.0
            sc = n == 1 or _strong(L)
        else:
            sc = is_strongly_connected(Neighbours(n, nb.src[keep], nb.dst[keep], g.a[keep]))
        return DirectedTopology(nb, sc)

    def init_topology(self, state: FleetState) -> DirectedTopology:
        return self._topology(state.p)

    def update_topology(self, topo: DirectedTopology, state: FleetState) -> DirectedTopology:
        """D(p) at the new positions (weights move with p every step; no hysteresis memory)."""
        return self._topology(state.p)

    def evaluate(self, state: FleetState, topo: DirectedTopology) -> DirectedEval:
        return evaluate(state.p, topo.neighbours, self.params)

    def inputs(self, state: FleetState, topo: DirectedTopology, leader: LeaderState | None = None) -> np.ndarray:
        ev = self.evaluate(state, topo)
        self.last_degraded = ev.degraded
        acc = directed_inputs(state.p, state.v, topo.neighbours, self.params, ev)
        return self.mass[:, None] * acc

    def energy(self, state: FleetState, topo: DirectedTopology, leader: LeaderState | None = None) -> float:
        return directed_energy(state.p, state.v, topo.neighbours, self.params)

    def leader(self, t: float) -> None:
        return None

    def sigma(self, state: FleetState, topo: DirectedTopology) -> np.ndarray:
        """Collision indicators σ_i = ln(1 + Π_{j ∈ N_i} ‖p_ij‖) (4.19), (N,), over the
        in-neighbours of D(p): :func:`fleetctl.laws.flocking.collision_indicator`."""
        nb = topo.neighbours
        return collision_indicator(state.p, nb.src, nb.dst)

    def warm_up(self, state: FleetState | None = None) -> "DirectedFlockingController":
        """Every per-tick member once (:func:`fleetctl.laws.contract.warm_up`); returns self."""
        return warm_up(self, state)


def build_directed_controller(mission, *, accel_mode: str = "exact") -> DirectedFlockingController:
    """The law's builder in :data:`fleetctl.laws.registry.LAWS` (``accel_mode`` is irrelevant:
    (4.53) does not use neighbours' accelerations)."""
    return DirectedFlockingController.from_mission(mission)
