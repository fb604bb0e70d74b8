"""Spectra of Ξ = M⁻¹L and of the leader-extended Ξ̂ = M⁻¹(L + H), the normalised left
eigenvector γ, and the gain threshold of Theorems 3.1/3.2 (Section 3.1).

Conventions as :mod:`fleetctl.graph.neighbours`: L = D − A (2.8) with A[i, j] = a_ij > 0 when
agent i receives from j; M = diag(m_1..m_N) [kg]; H = diag(h_1..h_N) with h_i > 0 iff agent i
is informed of the leader.
"""

from __future__ import annotations

import numpy as np

from fleetctl.graph.neighbours import Neighbours, laplacian


def xi_matrix(nb: Neighbours, mass, h=None) -> np.ndarray:
    """Ξ = M⁻¹ L (N, N) (Section 3.1.1), or Ξ̂ = M⁻¹ (L + H) (3.22) when ``h`` (N,) is given."""
    L = laplacian(nb)
    if h is not None:
        L = L + np.diag(np.asarray(h, dtype=float))
    return L / np.asarray(mass, dtype=float)[:, None]


def xi_eigenvalues(nb: Neighbours, mass, h=None) -> np.ndarray:
    """Eigenvalues λ_i (N,) complex of Ξ (or Ξ̂), sorted by modulus then real part.

    For Ξ the first is the zero eigenvalue (up to round-off) when the digraph has a spanning tree.
    """
    w = np.linalg.eigvals(xi_matrix(nb, mass, h))
    order = np.lexsort((w.imag, w.real, np.round(np.abs(w), 12)))
    return w[order]


def left_eigenvector(nb: Neighbours, mass) -> np.ndarray:
    """Normalised left eigenvector γ (N,) of Ξ = M⁻¹L for the zero eigenvalue: γᵀΞ = 0, 1ᵀγ = 1.

    It weighs the initial conditions in the consensus value of Lemma 3.1 / Theorem 3.1:
    v_i → Σ γ_j v_j(t0). Solved from the bordered system [[Ξᵀ, 1], [1ᵀ, 0]] [γ; λ] = [0; 1],
    nonsingular exactly when zero is a simple eigenvalue (digraph in D_ST). Raises ValueError
    otherwise. Entries are ≥ 0 (> 0 for strongly connected digraphs, Lemmas 2.6-2.7).
    """
    X = xi_matrix(nb, mass)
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
    g = np.where(np.abs(g) < 1e-12, 0.0, g)
    return g


def gain_threshold(eigenvalues, tol: float = 1e-9) -> float:
    """max Im(λ)² / (Re(λ)(Re(λ)² + Im(λ)²)) over the non-zero eigenvalues λ (3.14)/(3.23).

    Consensus (Theorem 3.1) or leader-following (Theorem 3.2) holds iff κ2²/κ1 exceeds this value
    (and Re λ > 0). Eigenvalues with |λ| ≤ tol are the zero eigenvalue and are skipped. Returns
    +inf if a non-zero eigenvalue has Re(λ) ≤ 0 (no gains work), 0.0 for a real spectrum.
    """
    w = np.asarray(eigenvalues, dtype=complex)
    w = w[np.abs(w) > tol]
    if w.size == 0:
        return 0.0
    if np.any(w.real <= tol):
        return float("inf")
    val = w.imag**2 / (w.real * (w.real**2 + w.imag**2))
    return float(val.max())
