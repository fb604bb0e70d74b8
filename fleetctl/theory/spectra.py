"""Spectral conditions of Theorems 3.1-3.3 (consensus on a fixed digraph).

Shapes: N agents; ``A`` (N, N) adjacency with ``A[i, j] = a_ij > 0`` iff agent i receives from
agent j (0-based); ``L = diag(A 1) - A`` (2.8); ``M = diag(m_i)``; ``Ξ = M⁻¹ L``; with a
virtual leader ``Ξ̂ = M⁻¹ (L + H)``, ``H = diag(h_i)`` (h_i > 0 iff agent i is informed).

The eigenvalues of Θ = [[0, I], [-κ1 Ξ, -κ2 Ξ]] are μ = (-κ2 λ ± sqrt(κ2² λ² - 4 κ1 λ))/2 for
each eigenvalue λ of Ξ (3.13). Theorem 3.1: Re μ < 0 for every non-zero λ iff
κ2²/κ1 > max Im(λ)² / (Re(λ) (Re(λ)² + Im(λ)²)) (3.14) (and Re λ > 0, which a Laplacian with a
spanning tree gives). Theorem 3.2 is the same with Ξ̂ and all N eigenvalues (3.23).
"""

from __future__ import annotations

import numpy as np

# eigenvalues below this (relative to the spectral radius) count as zero
ZERO_TOL = 1e-9


def digraph_adjacency(n: int, edges, weights=None) -> np.ndarray:
    """(N, N) adjacency from mission ``graph.edges`` = 1-based ``[j, i]`` pairs (i receives from j)."""
    A = np.zeros((n, n))
    w = np.ones(len(edges)) if weights is None else np.asarray(weights, dtype=float)
    for (j, i), a in zip(edges, w):
        A[i - 1, j - 1] += a
    return A


def laplacian_from_adjacency(A: np.ndarray) -> np.ndarray:
    """L = D - A (2.8), rows summing to zero."""
    return np.diag(A.sum(axis=1)) - A


def xi_matrix(A: np.ndarray, mass: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
    """Ξ = M⁻¹ L (3.9), or Ξ̂ = M⁻¹ (L + H) (3.22) when leader gains ``h`` (N,) are given."""
    L = laplacian_from_adjacency(A)
    if h is not None:
        L = L + np.diag(np.asarray(h, dtype=float))
    return L / np.asarray(mass, dtype=float)[:, None]


def xi_eigenvalues(A: np.ndarray, mass: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
    """Eigenvalues λ_i (N,) complex of Ξ (or Ξ̂ with ``h``), sorted by modulus then real part.

    For Ξ the first is the zero eigenvalue (up to round-off) when the digraph has a spanning tree.
    """
    w = np.linalg.eigvals(xi_matrix(A, mass, h))
    order = np.lexsort((w.imag, w.real, np.round(np.abs(w), 12)))
    return w[order]


def left_eigenvector(A: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Normalised left eigenvector γ (N,) of Ξ = M⁻¹L for the zero eigenvalue: γᵀΞ = 0, 1ᵀγ = 1.

    It weighs the initial conditions in the consensus value of Lemma 3.1 / Theorem 3.1:
    v_i → Σ γ_j v_j(t0). Solved from the bordered system [[Ξᵀ, 1], [1ᵀ, 0]] [γ; λ] = [0; 1],
    nonsingular exactly when zero is a simple eigenvalue (digraph in D_ST). Raises ValueError
    otherwise. Entries are ≥ 0 (> 0 for strongly connected digraphs, Lemmas 2.6-2.7).
    """
    X = xi_matrix(A, mass)
    n = X.shape[0]
    B = np.zeros((n + 1, n + 1))
    B[:n, :n] = X.T
    B[:n, n] = 1.0
    B[n, :n] = 1.0
    rhs = np.zeros(n + 1)
    rhs[n] = 1.0
    if np.linalg.matrix_rank(B) < n + 1:
        raise ValueError("the digraph has no directed spanning tree: γ is not unique")
    g = np.linalg.solve(B, rhs)[:n]
    return np.where(np.abs(g) < 1e-12, 0.0, g)


def gain_threshold(eigs: np.ndarray, include_zero: bool = False) -> float:
    """max over the non-zero eigenvalues λ of Im(λ)² / (Re(λ) (Re(λ)² + Im(λ)²)) ((3.14)/(3.23)).

    Returns +inf when a non-zero eigenvalue has Re(λ) <= 0 (then no gains work), 0.0 when all
    non-zero eigenvalues are real. With ``include_zero`` a zero eigenvalue (Ξ̂ singular: no
    leader-rooted spanning tree) also gives +inf.
    """
    eigs = np.asarray(eigs, dtype=complex)
    scale = max(1.0, float(np.abs(eigs).max(initial=0.0)))
    nz = np.abs(eigs) > ZERO_TOL * scale
    if include_zero and not nz.all():
        return float("inf")
    lam = eigs[nz]
    if lam.size == 0:
        return 0.0
    re = lam.real
    im = np.where(np.abs(lam.imag) > ZERO_TOL * scale, lam.imag, 0.0)
    if np.any(re <= ZERO_TOL * scale):
        return float("inf")
    return float(np.max(im**2 / (re * (re**2 + im**2))))


def theta_eigenvalues(eigs: np.ndarray, kappa1: float, kappa2: float) -> np.ndarray:
    """The 2N eigenvalues μ of Θ from the N eigenvalues λ of Ξ (3.13), shape (2N,) complex."""
    lam = np.asarray(eigs, dtype=complex)
    disc = np.sqrt(kappa2**2 * lam**2 - 4.0 * kappa1 * lam)
    return np.concatenate([(-kappa2 * lam + disc) / 2.0, (-kappa2 * lam - disc) / 2.0])


def spectrum_list(eigs: np.ndarray, digits: int = 6) -> list[list[float]]:
    """Eigenvalues as ``[[re, im], ...]`` sorted by real part then imaginary part (for JSON)."""
    e = np.asarray(eigs, dtype=complex)
    order = np.lexsort((e.imag, e.real))
    return [[round(float(z.real), digits) + 0.0, round(float(z.imag), digits) + 0.0] for z in e[order]]


def leader_rooted_spanning_tree(A: np.ndarray, h: np.ndarray) -> bool:
    """True when the extended digraph D_{N+1} (leader = node N, edges leader -> i for h_i > 0)
    has a directed spanning tree rooted at the leader (Definition 3.1, Lemma 3.2)."""
    n = A.shape[0]
    reached = np.asarray(h, dtype=float) > 0
    frontier = reached.copy()
    # information flows j -> i when A[i, j] > 0
    out = A.T > 0  # out[j, i]: j sends to i
    while frontier.any():
        new = out[frontier].any(axis=0) & ~reached
        reached |= new
        frontier = new
    return bool(reached.all()) if n else True


def has_directed_spanning_tree(A: np.ndarray) -> bool:
    """D ∈ D_ST: some node reaches every other along edges j -> i (A[i, j] > 0) (Prop. 2.1)."""
    n = A.shape[0]
    if n <= 1:
        return True
    out = A.T > 0
    for root in range(n):
        reached = np.zeros(n, bool)
        reached[root] = True
        frontier = reached.copy()
        while frontier.any():
            new = out[frontier].any(axis=0) & ~reached
            reached |= new
            frontier = new
        if reached.all():
            return True
    return False
