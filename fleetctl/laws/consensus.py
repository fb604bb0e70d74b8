"""Consensus laws of Chapter 3, vectorised over edge arrays.

Shapes and conventions (all functions):
    p, v: (N, n) positions [m] and velocities [m/s], mission frame (ENU).
    src, dst: (E,) int64 edges, agent ``dst[k]`` receives from ``src[k]`` (j = src is in N_i for
        i = dst). For agent i the per-edge differences are p_ij = p_i − p_j = p[dst] − p[src].
    weight: (E,) edge weights a_ij > 0.
    mass: (N,) m_i > 0 [kg]; agents follow (3.1) ṗ_i = v_i, m_i v̇_i = u_i.
    h: (N,) leader gains h_i (> 0 for informed agents, 0 otherwise), or None (leaderless).
    leader: :class:`fleetctl.state.LeaderState` (p_0, v_0, a_0 = v̇_0 = f(t, p_0, v_0)) or None.
    offsets: (N, n) desired positions δ_i [m] (δ_ij = δ_i − δ_j, δ_i0 = δ_i, i.e. δ_0 = 0).
    returns u: (N, n) inputs [N] (forces: acceleration = u_i / m_i).
    pj, vj, aj: optional (E, n) per-edge neighbour states: edge k's sender's position, velocity,
        acceleration as its receiver ``dst[k]`` knows them (e.g. last received over a radio,
        :mod:`fleetctl.sim.network`), used instead of p[src], v[src], a[src]; None (default):
        the true current states, as in the thesis.

Every per-agent input is a sum of per-edge terms over the agent's in-neighbours plus, for
informed agents, a leader term, so agent i's input depends only on its own state, its
in-neighbours' states (and, for (3.24)-(3.26) / (3.47)-(3.49), their shared accelerations,
Assumption 3.1) and the leader's.

Accelerating-leader laws (3.24)-(3.26) and (3.49) are *implicit* in the inputs: agent i uses
its neighbours' accelerations v̇_j = u_j/m_j, which are themselves being computed. Written out,
u_i = (R_i + Σ_j a_ij v̇_j) / η_i with η_i = (h_i + Σ_j a_ij)/m_i, i.e. the accelerations solve
the linear system L̂ v̇ = R with L̂ = L + H (3.28). Two evaluations are provided:

* :func:`accel_law_shared`: the distributed form, with the accelerations the neighbours shared
  (e.g. the ones applied at the previous control tick, as over MAVLink);
* :func:`accel_law_exact`: the exact simultaneous solution v̇ = L̂⁻¹ R (sparse solve), which is
  the closed loop (3.28)/(3.51) that Theorems 3.3 and 3.6 analyse. The Jacobi iteration of the
  shared form converges to it when the leader roots a spanning tree.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fleetctl.laws._edges import edge_sum, row_norm


def _leader_diff(p, v, leader, offsets=None):
    po = p if offsets is None else p - offsets
    return po - np.asarray(leader.p, float)[None, :], v - np.asarray(leader.v, float)[None, :]


# ---------------------------------------------------------------- Section 3.1: fixed digraphs


def consensus_digraph(p, v, src, dst, weight, kappa1: float, kappa2: float, offsets=None, h=None, leader=None,
                      pj=None, vj=None):
    """Consensus on a fixed digraph: leaderless (3.3) or leader at constant velocity (3.16)-(3.17).

    u_i = −κ1 Σ_j a_ij (p_ij − δ_ij) − κ2 Σ_j a_ij v_ij − h_i (κ1 (p_i0 − δ_i0) + κ2 v_i0).

    The masses do not enter the force: the closed loop is m_i v̇_i = u_i (3.4), (3.18). Returns
    (N, n) [N].
    """
    p = np.asarray(p, float)
    v = np.asarray(v, float)
    N = p.shape[0]
    po = p if offsets is None else p - np.asarray(offsets, float)
    w = np.asarray(weight, float)[:, None]
    if pj is None:
        dp = po[dst] - po[src]
        dv = v[dst] - v[src]
    else:
        dp = po[dst] - (pj if offsets is None else pj - np.asarray(offsets, float)[src])
        dv = v[dst] - vj
    u = -kappa1 * edge_sum(dst, w * dp, N) - kappa2 * edge_sum(dst, w * dv, N)
    if leader is not None and h is not None:
        ep, ev = _leader_diff(po, v, leader)
        u -= np.asarray(h, float)[:, None] * (kappa1 * ep + kappa2 * ev)
    return u


def consensus_digraph_accel_terms(p, v, src, dst, weight, mass, kappa1, kappa2, offsets, h, leader, pj=None, vj=None):
    """Explicit part of (3.24)-(3.26): R (N, n) and η (N,) with u_i = (R_i + Σ a_ij v̇_j)/η_i.

    R_i = −κ1 Σ a_ij (p_ij − δ_ij) − κ2 Σ a_ij v_ij − h_i (κ1 (p_i0 − δ_i0) + κ2 v_i0 − v̇_0),
    η_i = (h_i + Σ_j a_ij) / m_i (3.25).
    """
    N = np.asarray(p).shape[0]
    h = np.zeros(N) if h is None else np.asarray(h, float)
    R = consensus_digraph(p, v, src, dst, weight, kappa1, kappa2, offsets, h, leader, pj, vj)
    if leader is not None:
        R = R + h[:, None] * np.asarray(leader.a, float)[None, :]
    eta = (h + np.bincount(dst, weights=np.asarray(weight, float), minlength=N)) / np.asarray(mass, float)
    return R, eta


# ---------------------------------------------------------------- Section 3.2: proximity graphs


def consensus_proximity(p, v, src, dst, weight, apf, h=None, leader=None, kappa1: float = 1.0, kappa2: float = 1.0,
                        pj=None, vj=None):
    """Consensus on a proximity graph with the bounded APF (3.31): leaderless (3.32), or a leader
    at constant velocity (3.42)-(3.43):

    u_i = −Σ_{j∈N_i} ∇_{p_i} ψ(‖p_ij‖) − Σ_{j∈N_i} a_ij v_ij − h_i (κ1 p_i0 + κ2 v_i0),
    ∇_{p_i} ψ(‖p_ij‖) = φ(‖p_ij‖)/‖p_ij‖ · p_ij.

    κ1 = κ2 = 1 is the thesis's (3.42); other values scale the two leader terms (the energy
    (3.45) then carries κ1 h_i ‖p̃_i‖²). ``apf`` is a :class:`~fleetctl.laws.potentials.BoundedAPF`.
    """
    p = np.asarray(p, float)
    v = np.asarray(v, float)
    N = p.shape[0]
    dp = p[dst] - (p[src] if pj is None else pj)
    grad = apf.phi_over_s(row_norm(dp))[:, None] * dp
    dv = v[dst] - (v[src] if vj is None else vj)
    u = -edge_sum(dst, grad, N) - edge_sum(dst, np.asarray(weight, float)[:, None] * dv, N)
    if leader is not None and h is not None:
        ep, ev = _leader_diff(p, v, leader)
        u -= np.asarray(h, float)[:, None] * (kappa1 * ep + kappa2 * ev)
    return u


def consensus_proximity_accel_terms(p, v, src, dst, weight, mass, apf, h, leader, kappa1=1.0, kappa2=1.0,
                                    pj=None, vj=None):
    """Explicit part of (3.47)-(3.49): R (N, n), η (N,) with u_i = (R_i + Σ a_ij v̇_j)/η_i.

    R_i = −Σ ∇_{p_i} ψ(‖p_ij‖) − Σ a_ij v_ij − h_i (κ1 p_i0 + κ2 v_i0 − v̇_0),
    η_i = (h_i + Σ_{j∈N_i} a_ij)/m_i.
    """
    N = np.asarray(p).shape[0]
    h = np.zeros(N) if h is None else np.asarray(h, float)
    R = consensus_proximity(p, v, src, dst, weight, apf, h, leader, kappa1, kappa2, pj, vj)
    if leader is not None:
        R = R + h[:, None] * np.asarray(leader.a, float)[None, :]
    eta = (h + np.bincount(dst, weights=np.asarray(weight, float), minlength=N)) / np.asarray(mass, float)
    return R, eta


# ---------------------------------------------------------------- the implicit laws


def accel_law_shared(R, eta, src, dst, weight, a_shared, aj=None):
    """u_i = (R_i + Σ_j a_ij a_j) / η_i with the accelerations a_j (N, n) [m/s²] shared by the
    neighbours (Assumption 3.1), or per edge ``aj`` (E, n) as each receiver last received them.
    An agent with η_i = 0 (no neighbour, not informed) gets u_i = 0."""
    R = np.asarray(R, float)
    N = R.shape[0]
    if aj is None:
        a_shared = np.zeros_like(R) if a_shared is None else np.asarray(a_shared, float)
        aj = a_shared[src]
    S = edge_sum(dst, np.asarray(weight, float)[:, None] * np.asarray(aj, float), N)
    safe = np.where(eta > 0, eta, 1.0)
    return np.where((eta > 0)[:, None], (R + S) / safe[:, None], 0.0)


def accel_law_exact(R, eta, src, dst, weight, mass):
    """Exact simultaneous solution of the implicit laws (3.24)-(3.26) / (3.49).

    Solves L̂ v̇ = R with L̂ = diag(m ⊙ η) − A = L + H (sparse, (N, N)) and returns u = M v̇ (N, n).
    L̂ is nonsingular iff the leader roots a directed spanning tree of the extended digraph
    (Lemma 3.2); otherwise the least-squares (minimum-norm) solution is used.
    """
    R = np.asarray(R, float)
    mass = np.asarray(mass, float)
    N = R.shape[0]
    diag = mass * eta
    w = np.asarray(weight, float)
    ok = bool(np.all(diag > 0))
    acc = None
    if N <= 300:  # dense is faster for small fleets
        Lh = np.diag(diag)
        np.add.at(Lh, (dst, src), -w)
        if ok:
            try:
                acc = np.linalg.solve(Lh, R)
            except np.linalg.LinAlgError:
                acc = None
            if acc is not None and not np.all(np.isfinite(acc)):
                acc = None
        if acc is None:
            acc = np.linalg.lstsq(Lh, R, rcond=None)[0]
        return mass[:, None] * acc
    Lh = sp.csr_matrix((-w, (dst, src)), shape=(N, N)) + sp.diags(diag)
    if ok:
        try:
            acc = spla.splu(Lh.tocsc()).solve(R)
        except RuntimeError:  # exactly singular
            acc = None
        if acc is not None and not np.all(np.isfinite(acc)):
            acc = None
    if acc is None:
        acc = np.linalg.lstsq(Lh.toarray(), R, rcond=None)[0]
    return mass[:, None] * acc


# ---------------------------------------------------------------- how stiff the closed loop is


def proximity_rate(p, src, dst, weight, mass, apf, h=None, kappa1: float = 1.0, kappa2: float = 1.0,
                   lhat_min: float | None = None, pj=None) -> float:
    """Upper bound [1/s] on |λ| over the eigenvalues λ of the Jacobian of the closed loop
    (3.32)/(3.43) (or (3.49) with ``lhat_min``) at positions p (N, n) over the edges (src, dst).

    Linearised, m_i v̇_i = −Σ_j K_ij p_j − Σ_j D_ij v_j with the position stiffness K (the
    Hessian of Σ ψ(‖p_ij‖): per edge ψ''(s) along p_ij and φ(s)/s across it, plus κ1 H) and the
    damping D (the a_ij-weighted Laplacian plus κ2 H). For an eigenvector x of λ, λ² + βλ + α = 0
    with α = x*M⁻¹ᐟ²KM⁻¹ᐟ²x, β the same for D, so |λ| ≤ max(√ρ(M⁻¹K), ρ(M⁻¹D)); ρ is bounded by
    Gershgorin's row sums (1/m_i)(2 Σ_j max(|ψ''|, |φ/s|) + κ1 h_i), (1/m_i)(2 Σ_j a_ij + κ2 h_i).
    For (3.49) the "mass" is L̂ = L + H instead of M (v̇ = L̂⁻¹ R), so ``lhat_min`` = λ_min(L̂)
    replaces every m_i. ``pj``: per-edge neighbour positions (module docstring). ``sim`` divides a step h into sub-steps with h·rate ≤ 1 (RK4 is stable
    for |hλ| < 2.6 in the left half-plane, and accurate well inside it).
    """
    p = np.asarray(p, float)
    N = p.shape[0]
    s = row_norm(p[dst] - (p[src] if pj is None else pj))
    k = np.maximum(np.abs(apf.dphi(s)), np.abs(apf.phi_over_s(s)))
    h = np.zeros(N) if h is None else np.asarray(h, float)
    ksum = np.bincount(dst, weights=2.0 * k, minlength=N) + kappa1 * h
    dsum = np.bincount(dst, weights=2.0 * np.asarray(weight, float), minlength=N) + kappa2 * h
    if lhat_min is not None:
        if not lhat_min > 0:
            return float("inf")
        return float(max(np.sqrt(ksum.max() / lhat_min), dsum.max() / lhat_min)) if N else 0.0
    mass = np.asarray(mass, float)
    return float(max(np.sqrt(ksum / mass).max(), (dsum / mass).max())) if N else 0.0


def lhat_min_eigenvalue(src, dst, weight, h, n_agents: int) -> float:
    """λ_min of L̂ = L + H (symmetric for an undirected graph with symmetric weights), the
    smallest "mass" of the implicit law (3.49); > 0 iff the leader roots every component."""
    w = np.asarray(weight, float)
    diag = np.bincount(dst, weights=w, minlength=n_agents) + np.asarray(h, float)
    if n_agents <= 500:
        Lh = np.diag(diag)
        np.add.at(Lh, (dst, src), -w)
        Lh = 0.5 * (Lh + Lh.T)
        return float(np.linalg.eigvalsh(Lh)[0])
    Lh = sp.csr_matrix((-w, (dst, src)), shape=(n_agents, n_agents)) + sp.diags(diag)
    Lh = 0.5 * (Lh + Lh.T)
    try:
        return float(spla.eigsh(Lh.tocsc(), k=1, sigma=0, which="LM", return_eigenvectors=False)[0])
    except (RuntimeError, spla.ArpackError):
        return 0.0


# ---------------------------------------------------------------- energies


def energy_consensus_proximity(p, v, src, dst, mass, apf, h=None, leader=None, kappa1: float = 1.0) -> float:
    """Collective energy of (3.32) (3.36) or of (3.43) (3.45).

    Leaderless (3.36): V = ½ Σ_i (Σ_{j∈N_i} ψ(‖p_ij‖) + m_i ‖ṽ_i‖²), ṽ_i = v_i − v̄ with the
    centre of mass v̄ = Σ m_i v_i / Σ m_i (3.33).
    Leader (3.45): V = ½ Σ_i (Σ_{j∈N_i} ψ(‖p_ij‖) + κ1 h_i ‖p̃_i‖² + m_i ‖ṽ_i‖²),
    p̃_i = p_i − p_0, ṽ_i = v_i − v_0 (3.44).
    """
    p = np.asarray(p, float)
    v = np.asarray(v, float)
    mass = np.asarray(mass, float)
    pot = 0.5 * float(apf.psi(row_norm(p[dst] - p[src])).sum())
    if leader is None or h is None:
        vbar = (mass[:, None] * v).sum(0) / mass.sum()
        dv = v - vbar
        return pot + 0.5 * float((mass * np.einsum("ij,ij->i", dv, dv)).sum())
    ep, ev = _leader_diff(p, v, leader)
    h = np.asarray(h, float)
    return pot + 0.5 * float((kappa1 * h * np.einsum("ij,ij->i", ep, ep)).sum()) + 0.5 * float(
        (mass * np.einsum("ij,ij->i", ev, ev)).sum()
    )


def energy_consensus_proximity_accel(p, v, src, dst, weight, apf, h, leader, kappa1: float = 1.0) -> float:
    """Collective energy of (3.49), (3.50) with its typo fixed (the ṽᵀL̂ṽ term counted once):

    V = ½ Σ_i Σ_{j∈N_i} ψ(‖p_ij‖) + ½ κ1 Σ_i h_i ‖p̃_i‖² + ½ ṽᵀ (L̂ ⊗ I_n) ṽ,  L̂ = L(G) + H,

    with p̃_i = p_i − p_0, ṽ_i = v_i − v_0. Along the closed loop (3.51)-(3.52) with a fixed graph,
    V̇ = −ṽᵀ((L + κ2 H) ⊗ I_n) ṽ ≤ 0 (3.53). ṽᵀ(L⊗I)ṽ = Σ_edges a_ij ṽ_i·(ṽ_i − ṽ_j).
    """
    p = np.asarray(p, float)
    v = np.asarray(v, float)
    h = np.asarray(h, float)
    pot = 0.5 * float(apf.psi(row_norm(p[dst] - p[src])).sum())
    ep, ev = _leader_diff(p, v, leader)
    w = np.asarray(weight, float)
    quad = float((w * np.einsum("ij,ij->i", ev[dst], ev[dst] - ev[src])).sum())
    quad += float((h * np.einsum("ij,ij->i", ev, ev)).sum())
    return pot + 0.5 * kappa1 * float((h * np.einsum("ij,ij->i", ep, ep)).sum()) + 0.5 * quad
