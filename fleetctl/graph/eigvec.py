"""The Laplacian's first left eigenvector γ, its exact gradients, rooted spanning trees, and
the generalised algebraic connectivity (Section 2.1, Proposition 2.1, Lemma 2.9, (4.43)-(4.47)).

Conventions (as :mod:`fleetctl.graph.neighbours`): ``A[i, j] = a_ij > 0`` when agent i receives
from agent j (j is an in-neighbour of i), ``L = D - A`` (2.8) with ``D = diag(A 1)``, so
``L 1 = 0``. γ is the *normalised* left null vector: ``γᵀ L = 0``, ``1ᵀ γ = 1``. It is unique
when the digraph has a directed spanning tree, and entrywise positive iff the digraph is strongly
connected (Lemmas 2.6, 2.7).

Exact gradients (what Remark 4.12 said was missing). Differentiating ``γᵀ L = 0``,
``1ᵀ γ = 1`` with respect to any scalar θ gives ``(dγ)ᵀ L = -γᵀ (dL)`` and ``1ᵀ dγ = 0``; with
the group inverse ``L#`` (``L L# = L# L = I - 1γᵀ``, ``L# 1 = 0``, ``γᵀ L# = 0``) the unique
solution is

    (dγ)ᵀ = -γᵀ (dL) L# .                                                     (G1)

For an edge weight a_kl (agent k receives from l), ``∂L/∂a_kl = e_k (e_k - e_l)ᵀ``, hence
``∂γ_m/∂a_kl = -γ_k (L#[k, m] - L#[l, m])``. A distance-dependent weight a_kl(‖p_k - p_l‖)
(4.39) has ``∇_{p_k} a_kl = a'_kl u_kl = -∇_{p_l} a_kl`` with ``u_kl = (p_k - p_l)/‖p_k - p_l‖``.
The chain rule then gives the full Jacobian ``∇_{p_q} γ_m`` for all q, m in O(N³ + E N n),
without enumerating spanning trees. :func:`spanning_tree_gamma` evaluates the thesis's own
formulas (2.9)/(4.43) and (4.46)/(4.47) by enumeration (small digraphs only) so the tests can
check that both agree. ``L#`` is computed as ``(L + 1γᵀ)⁻¹ - 1γᵀ`` (Meyer's formula for a
Laplacian with simple zero eigenvalue).

This is a centralised computation: it needs every edge weight (Assumptions 4.2 and 4.3 assume each
agent somehow knows γ and these gradients; no distributed algorithm is used here).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
import scipy.linalg as sla
from scipy.sparse import csr_matrix


class NotRootedError(ValueError):
    """The digraph has no directed spanning tree, so γ is not unique (L has a multiple zero)."""


def _rooted(L: np.ndarray) -> bool:
    """True when the digraph of L (edge j -> i where L[i, j] < 0) has a directed spanning tree:
    some agent reaches every agent. Transitive closure by repeated squaring for small N, else
    the condensation (exactly one strongly connected component receives nothing from outside)."""
    n = L.shape[0]
    A = (L < 0) & ~np.eye(n, dtype=bool)  # A[i, j]: i receives from j
    if n <= 96:
        C = (A.T | np.eye(n, dtype=bool)).astype(float)  # C[j, i]: j reaches i
        steps = 1
        while steps < n:
            C = np.minimum(C @ C, 1.0)
            steps *= 2
        return bool((C > 0).all(axis=1).any())
    from scipy.sparse.csgraph import connected_components

    k, lab = connected_components(csr_matrix(A.T.astype(np.int8)), directed=True, connection="strong")
    if k == 1:
        return True
    i, j = np.nonzero(A)
    fed = np.zeros(k, dtype=bool)
    cross = lab[i] != lab[j]
    fed[lab[i][cross]] = True
    return int((~fed).sum()) == 1


def left_eigvec(L: np.ndarray) -> np.ndarray:
    """Normalised first left eigenvector γ (N,) of a Laplacian L (N, N): γᵀL = 0, 1ᵀγ = 1.

    Solves the bordered system ``[[Lᵀ, 1], [1ᵀ, 0]] [γ; λ] = [0; 1]``, which is nonsingular
    exactly when zero is a simple eigenvalue of L (the digraph has a directed spanning tree).
    Entries of agents that cannot reach everyone are 0 (Lemma 2.7), up to round-off (clipped).

    Raises:
        NotRootedError: when the digraph has no directed spanning tree.
    """
    L = np.asarray(L, dtype=float)
    n = L.shape[0]
    if n == 1:
        return np.ones(1)
    if not _rooted(L):
        raise NotRootedError("the digraph has no directed spanning tree (zero is a multiple eigenvalue of L)")
    B = np.zeros((n + 1, n + 1))
    B[:n, :n] = L.T
    B[:n, n] = 1.0
    B[n, :n] = 1.0
    rhs = np.zeros(n + 1)
    rhs[n] = 1.0
    try:
        x = np.linalg.solve(B, rhs)
    except np.linalg.LinAlgError:
        x = np.full(n + 1, np.nan)
    scale = max(1.0, float(np.abs(L).max()))
    # a (nearly) singular bordered matrix shows as a non-finite, non-stochastic or inexact γ
    if (not np.all(np.isfinite(x)) or x[:n].min() < -1e-8 or x[:n].max() > 1 + 1e-8
            or np.abs(L.T @ x[:n]).max() > 1e-9 * scale or abs(x[:n].sum() - 1) > 1e-9):
        raise NotRootedError("Laplacian has a multiple zero eigenvalue (no directed spanning tree)")
    g = x[:n]
    g = np.where(np.abs(g) < 1e-14, 0.0, g)
    return g


def group_inverse(L: np.ndarray, gamma: np.ndarray | None = None) -> np.ndarray:
    """Group (Drazin index-1) inverse L# (N, N) of a Laplacian with simple zero eigenvalue.

    ``L# = (L + 1γᵀ)⁻¹ - 1γᵀ``; satisfies ``L L# L = L``, ``L# L L# = L#``, ``L L# = L# L =
    I - 1γᵀ``.
    """
    L = np.asarray(L, dtype=float)
    n = L.shape[0]
    g = left_eigvec(L) if gamma is None else np.asarray(gamma, dtype=float)
    P = np.outer(np.ones(n), g)
    return np.linalg.inv(L + P) - P


@dataclass(frozen=True)
class WeightedDigraph:
    """A proximity digraph with distance-dependent weights, as edge arrays (E,).

    Edge k: agent ``dst[k]`` receives from ``src[k]``, weight ``a[k]`` = a_ij(‖p_ij‖) (4.39) with
    i = dst, j = src, ``da[k]`` = ∂a_ij/∂‖p_ij‖ [1/m], ``dist[k]`` = ‖p_ij‖ [m], ``unit[k]`` =
    (p_i - p_j)/‖p_ij‖ (E, n).
    """

    n_agents: int
    src: np.ndarray
    dst: np.ndarray
    a: np.ndarray
    da: np.ndarray
    dist: np.ndarray
    unit: np.ndarray

    def laplacian(self) -> np.ndarray:
        """(N, N) L = D - A (2.8) of the weighted digraph (edges are distinct pairs)."""
        n = self.n_agents
        L = np.zeros((n, n))
        L[self.dst, self.src] = -self.a
        L[np.arange(n), np.arange(n)] = np.bincount(self.dst, weights=self.a, minlength=n)
        return L


def gamma_jacobian(g: WeightedDigraph, gamma: np.ndarray | None = None,
                   G: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """γ (N,) and its exact Jacobian ``J`` (N, N, n) with ``J[q, m] = ∇_{p_q} γ_m`` [1/m].

    Uses (G1) (group inverse) and the chain rule through the weights (4.39)-(4.40); equals the
    spanning-tree formulas (4.46) (m = q) and (4.47) (m ≠ q) after normalisation (tested).
    The time derivative (4.45) is ``γ̇_m = Σ_q J[q, m] · v_q``.
    """
    n = g.n_agents
    L = g.laplacian()
    if gamma is None:
        gamma = left_eigvec(L)
    if G is None:
        G = group_inverse(L, gamma)
    dim = g.unit.shape[1] if g.unit.ndim == 2 else 1
    if g.src.shape[0] == 0:
        return gamma, np.zeros((n, n, dim))
    k, l = g.dst, g.src
    # ∂γ_m/∂a_kl = -γ_k (G[k, m] - G[l, m]); times a'_kl -> (E, N)
    H = (-(gamma[k] * g.da))[:, None] * (G[k, :] - G[l, :])
    Hu = H[:, :, None] * g.unit[:, None, :]  # (E, N, n)
    E = k.shape[0]
    ar = np.arange(E)
    if n * E <= 4_000_000:  # dense signed incidence (N, E): +1 at the receiver, -1 at the sender
        S = np.zeros((n, E))
        S[k, ar] = 1.0
        S[l, ar] -= 1.0
    else:
        S = csr_matrix((np.concatenate([np.ones(E), -np.ones(E)]),
                        (np.concatenate([k, l]), np.concatenate([ar, ar]))), shape=(n, E))
    J = (S @ Hu.reshape(E, n * dim)).reshape(n, n, dim)
    return gamma, J


def generalized_algebraic_connectivity(L: np.ndarray, gamma: np.ndarray | None = None) -> float:
    """α(L) of Lemma 2.9: min over γᵀx = 0, x ≠ 0 of xᵀ(ΓL + LᵀΓ)x / (2 xᵀΓx), Γ = diag(γ).

    Positive for strongly connected digraphs; equals λ2((L + Lᵀ)/2) for balanced ones. Computed
    as the smallest eigenvalue of the pencil restricted to an orthonormal basis of γ⊥.
    Returns 0.0 when some γ_i = 0 (not strongly connected) or N < 2.
    """
    L = np.asarray(L, dtype=float)
    n = L.shape[0]
    if n < 2:
        return 0.0
    try:
        gam = left_eigvec(L) if gamma is None else np.asarray(gamma, dtype=float)
    except NotRootedError:
        return 0.0
    if np.min(gam) <= 0:
        return 0.0
    Gm = np.diag(gam)
    M = 0.5 * (Gm @ L + L.T @ Gm)
    Q = sla.null_space(gam[None, :])  # (N, N-1) orthonormal basis of γ⊥
    A = Q.T @ M @ Q
    B = Q.T @ Gm @ Q
    w = sla.eigh(0.5 * (A + A.T), 0.5 * (B + B.T), eigvals_only=True)
    return float(w[0])


# ---------------------------------------------------------------- spanning trees (small digraphs)


def rooted_spanning_trees(A: np.ndarray, root: int, limit: int = 200_000) -> list[list[tuple[int, int]]]:
    """All directed spanning trees rooted at ``root`` of the digraph with adjacency A (N, N).

    A tree rooted at r lets r's information reach every agent: every other agent i picks exactly
    one in-neighbour ``parent(i)`` (``A[i, parent] > 0``) and following parents from any agent
    ends at r. Each tree is returned as a list of edges ``(parent, child)``, i.e. (src, dst).
    Enumeration is exponential; for small digraphs (tests, Proposition 2.1) only.

    Raises:
        ValueError: when more than ``limit`` candidate parent choices would be enumerated.
    """
    A = np.asarray(A)
    n = A.shape[0]
    others = [i for i in range(n) if i != root]
    choices = [np.flatnonzero(A[i] > 0).tolist() for i in others]
    total = 1
    for c in choices:
        total *= max(len(c), 1)
        if total > limit:
            raise ValueError(f"too many candidate trees (> {limit}) to enumerate")
    if any(len(c) == 0 for c in choices):
        return []
    trees = []
    for pick in product(*choices):
        parent = dict(zip(others, pick))
        ok = True
        for i in others:
            seen = set()
            x = i
            while x != root:
                if x in seen:
                    ok = False
                    break
                seen.add(x)
                x = parent[x]
            if not ok:
                break
        if ok:
            trees.append([(parent[i], i) for i in others])
    return trees


def spanning_tree_gamma(g: WeightedDigraph) -> tuple[np.ndarray, np.ndarray]:
    """γ and ∇γ by Proposition 2.1 / (4.43) and (4.46)-(4.47), enumerating rooted trees.

    Returns (γ (N,), J (N, N, n)) normalised so that 1ᵀγ = 1, with ``J[q, m] = ∇_{p_q} γ_m``.
    (4.43) gives the unnormalised z_m = Σ_{T ∈ T_m} P(E(T)); its gradient is, per tree, the sum
    over the tree's edges touching q of ∇_{p_q} a_e times the product of the other weights
    ((4.46) for q = m: only in-edges of the root... here written with a'_e to avoid b = a'/a).
    Normalising: ∇γ_m = (∇z_m - γ_m Σ_k ∇z_k) / Σ_k z_k. Small digraphs only.
    """
    n = g.n_agents
    dim = g.unit.shape[1]
    A = np.zeros((n, n))
    idx = {}
    for e, (j, i) in enumerate(zip(g.src.tolist(), g.dst.tolist())):
        A[i, j] += g.a[e]
        idx[(j, i)] = e
    z = np.zeros(n)
    dz = np.zeros((n, n, dim))  # dz[q, m]
    for m in range(n):
        for tree in rooted_spanning_trees(A, m):
            es = [idx[t] for t in tree]
            w = g.a[es]
            z[m] += float(np.prod(w))
            for t, e in enumerate(es):
                rest = float(np.prod(np.delete(w, t)))
                grad = g.da[e] * rest * g.unit[e]  # ∇_{p_dst} a_e; ∇_{p_src} a_e = -grad
                dz[g.dst[e], m] += grad
                dz[g.src[e], m] -= grad
    Z = z.sum()
    gamma = z / Z
    J = (dz - gamma[None, :, None] * dz.sum(axis=1, keepdims=True)) / Z
    return gamma, J


def gamma_gradient_pairs(g: WeightedDigraph, q: np.ndarray, m: np.ndarray,
                         gamma: np.ndarray | None = None, G: np.ndarray | None = None) -> np.ndarray:
    """Selected entries ``∇_{p_q[k]} γ_{m[k]}`` (K, n) of the Jacobian of :func:`gamma_jacobian`.

    Same formula (G1), but only the edges incident to each q[k] contribute, so the cost is
    O(N³ + K · degree) instead of O(E · N · n): this is what (4.53) needs (K = E + N pairs
    (i, i) and (i, j)) for large fleets.
    """
    n = g.n_agents
    if gamma is None or G is None:
        L = g.laplacian()
        gamma = left_eigvec(L) if gamma is None else gamma
        G = group_inverse(L, gamma) if G is None else G
    q = np.asarray(q, dtype=np.int64)
    m = np.asarray(m, dtype=np.int64)
    dim = g.unit.shape[1]
    E = g.src.shape[0]
    out = np.zeros((q.shape[0], dim))
    if E == 0 or q.shape[0] == 0:
        return out
    k, l = g.dst, g.src
    w = -(gamma[k] * g.da)  # (E,)
    # incidence lists: node -> (edge, sign) with +1 where the node receives, -1 where it sends
    nodes = np.concatenate([k, l])
    edges = np.concatenate([np.arange(E), np.arange(E)])
    signs = np.concatenate([np.ones(E), -np.ones(E)])
    order = np.argsort(nodes, kind="stable")
    edges, signs = edges[order], signs[order]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(nodes, minlength=n), out=indptr[1:])
    counts = indptr[q + 1] - indptr[q]
    rep = np.repeat(np.arange(q.shape[0]), counts)
    start = np.repeat(indptr[q], counts)
    offs = np.arange(rep.shape[0]) - np.repeat(np.cumsum(counts) - counts, counts)
    pos = start + offs
    e = edges[pos]
    mm = m[rep]
    coef = signs[pos] * w[e] * (G[k[e], mm] - G[l[e], mm])  # (M,)
    contrib = coef[:, None] * g.unit[e]
    for d in range(dim):
        out[:, d] = np.bincount(rep, weights=contrib[:, d], minlength=q.shape[0])
    return out
