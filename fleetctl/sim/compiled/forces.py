"""The closed-loop right-hand side of the compiled simulator: the inputs u_i of (4.4)/(4.22),
the last-guard clamp and the Runge-Kutta stage derivative.

Layout. The fleet is one array Y (N, 2n) = [p | v] per agent ([m] | [m/s]); a Runge-Kutta stage
derivative is K (N, 2n) = [v | a] ([m/s] | [m/s²]). The pair term of (4.4) is antisymmetric
(p_ba = −p_ab, v_ba = −v_ab, φ even, tanh odd), so each on-pair (a < b, from
:mod:`fleetctl.sim.compiled.hysteresis`) is evaluated once. One evaluation is three loops:
gather the pair differences into structure-of-arrays rows D (2n, ne)
(:func:`fleetctl.sim.compiled.vector.gather4`), the per-pair arithmetic over those rows
(:func:`pair_terms`: branch-free, one division per pair, which LLVM turns into SIMD code), and a
scatter of ±g back to the agents (:func:`fleetctl.sim.compiled.vector.scatter4`). Then one
per-agent pass applies κ_i and the leader term h_i (ξ_i0 + ν_i0) of (4.22), clamps ‖u_i‖ to
û_i where the design's bound would be exceeded, and writes K and the next stage's state.

Pair term, with s = ‖p_ab‖ [m]: g_ab = φ(s)/s · p_ab + c_v tanh(v_ab/σ_v) (component-wise tanh),
φ = ψ' the APF (4.18) (:mod:`fleetctl.sim.compiled.law_kernels`), so that
u_i = κ_i Σ_{pairs} ∓g − h_i (ξ_i0 + ν_i0)  [N]; a_i = u_i/m_i (clamped: û_i u_i/(‖u_i‖ m_i)).
"""

from __future__ import annotations

import math

from numba import njit

from fleetctl.sim.compiled.jit import FM
from fleetctl.sim.compiled.law_kernels import apf_nd, leader_term, tanh_nd, tanh_nd_small
from fleetctl.sim.compiled.vector import gather4, ordered_sum, scatter4


@njit(**FM)
def _pair_loop(D, ne, r, d, psi_max, vg, inv_vs, EW, G, small, dims):
    """The pairs k < ne of :func:`pair_terms`; ``small``: every |v_ab,c|/σ_v < 0.625 (the short
    tanh applies). One vectorised loop per dimension, one division per pair."""
    n = len(dims)
    x0 = D[0]
    g0 = G[0]
    ge = G[n]
    if n == 1:
        v0 = D[1]
        for k in range(ne):
            nf, np_, dn = apf_nd(abs(x0[k]), r, d, psi_max)
            n0, d0 = tanh_nd_small(v0[k] * inv_vs) if small else tanh_nd(v0[k] * inv_vs)
            R = 1.0 / (dn * d0)
            g0[k] = nf * d0 * R * x0[k] + vg * n0 * dn * R
            ge[k] = EW[k] * np_ * d0 * R
    elif n == 2:
        x1 = D[1]
        v0 = D[2]
        v1 = D[3]
        g1 = G[1]
        for k in range(ne):
            nf, np_, dn = apf_nd(math.sqrt(x0[k] * x0[k] + x1[k] * x1[k]), r, d, psi_max)
            n0, d0 = tanh_nd_small(v0[k] * inv_vs) if small else tanh_nd(v0[k] * inv_vs)
            n1, d1 = tanh_nd_small(v1[k] * inv_vs) if small else tanh_nd(v1[k] * inv_vs)
            R = 1.0 / (dn * (d0 * d1))
            dd = (d0 * d1) * R
            q = vg * dn * R
            f = nf * dd
            g0[k] = f * x0[k] + q * (d1 * n0)
            g1[k] = f * x1[k] + q * (d0 * n1)
            ge[k] = EW[k] * np_ * dd
    else:
        x1 = D[1]
        x2 = D[2]
        v0 = D[3]
        v1 = D[4]
        v2 = D[5]
        g1 = G[1]
        g2 = G[2]
        for k in range(ne):
            nf, np_, dn = apf_nd(math.sqrt(x0[k] * x0[k] + x1[k] * x1[k] + x2[k] * x2[k]), r, d, psi_max)
            n0, d0 = tanh_nd_small(v0[k] * inv_vs) if small else tanh_nd(v0[k] * inv_vs)
            n1, d1 = tanh_nd_small(v1[k] * inv_vs) if small else tanh_nd(v1[k] * inv_vs)
            n2, d2 = tanh_nd_small(v2[k] * inv_vs) if small else tanh_nd(v2[k] * inv_vs)
            R = 1.0 / (dn * (d0 * d1 * d2))
            dd = (d0 * d1 * d2) * R
            q = vg * dn * R
            f = nf * dd
            g0[k] = f * x0[k] + q * (d1 * d2 * n0)
            g1[k] = f * x1[k] + q * (d0 * d2 * n1)
            g2[k] = f * x2[k] + q * (d0 * d1 * n2)
            ge[k] = EW[k] * np_ * dd


@njit(**FM)
def pair_terms(D, ne, r, d, psi_max, vg, inv_vs, EW, G, dims):
    """Per pair k < ne, from D (2n, ne) = [p_a − p_b | v_a − v_b]: G[c, k] = φ(s)/s·(p_a − p_b)_c
    + c_v tanh((v_a − v_b)_c/σ_v) (the pair term of (4.4)) and G[n, k] = EW[k]·ψ(s) (its energy
    share in (4.9)). When every tanh argument is below 0.625 (a flock near alignment) the short
    tanh serves all pairs."""
    n = len(dims)
    big = 0
    for c in range(n):
        vc = D[n + c]
        for k in range(ne):
            big += abs(vc[k] * inv_vs) >= 0.625
    if big == 0:
        _pair_loop(D, ne, r, d, psi_max, vg, inv_vs, EW, G, True, dims)
    else:
        _pair_loop(D, ne, r, d, psi_max, vg, inv_vs, EW, G, False, dims)


@njit(**FM)
def accel(Y, K, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
          hidx, hval, lp, lv, xg, inv_xs, ng, D, G, U, L, first, Y0, alpha, Yn, dims):
    """One evaluation of the closed loop at the stage state Y (N, 2n): K[:, :n] = v and
    K[:, n:] = the clamped acceleration u·scale/m, u of (4.4)/(4.22) over the ne on-pairs
    (ea, eb) and the informed agents hidx (gains hval); the clamp engages where
    ‖u_i‖ > ū_i(1 + 1e-9), i.e. ‖u_i‖² > thr2_i.

    Returns (clamp engaged, max_i ‖u_i‖/ū_i, Σ_pairs EW ψ); the last two only when ``first``
    (the step's first stage; else 0). D (2n, ≥ne), G (n+1, ≥ne), U (N, n) are scratch; L (N, n)
    holds the leader terms (rows hidx written here, the others stay 0). With alpha ≠ 0 it also
    writes the next Runge-Kutta stage state Yn = Y0 + alpha·K (Yn must not be Y)."""
    n = len(dims)
    N = Y.shape[0]
    k0 = 0
    while k0 + 4 <= ne:  # four pairs at a time, agent rows as vectors
        gather4(Y, ea, eb, k0, D, dims)
        k0 += 4
    for k in range(k0, ne):  # gather the pair differences
        a = ea[k]
        b = eb[k]
        for c in range(2 * n):
            D[c, k] = Y[a, c] - Y[b, c]
    pair_terms(D, ne, r, d, psi_max, vg, inv_vs, EW, G, dims)
    u = U.reshape(-1)
    for i in range(u.shape[0]):
        u[i] = 0.0
    k0 = 0
    while k0 + 4 <= ne:
        scatter4(G, ea, eb, k0, U, dims)
        k0 += 4
    for k in range(k0, ne):  # scatter: u_a −= κ_a g_ab, u_b += κ_b g_ab (κ applied per agent below)
        a = ea[k]
        b = eb[k]
        for c in range(n):
            g = G[c, k]
            U[a, c] -= g
            U[b, c] += g
    for q in range(hidx.shape[0]):  # leader terms of (4.22), informed agents only
        i = hidx[q]
        for c in range(n):
            L[i, c] = -hval[q] * leader_term(Y[i, c] - lp[c], Y[i, n + c] - lv[c], xg, inv_xs, ng, inv_vs)
    nclamp = 0
    smax = 0.0
    for i in range(N):  # u_i = κ_i Σ ± g + leader term; clamp; K_i = [v_i | u_i·scale/m_i]
        ki = kappa[i]
        s = 0.0
        for c in range(n):
            x = U[i, c] * ki + L[i, c]
            U[i, c] = x
            s += x * x
        scale = invm[i]
        if has_ub:
            if first:
                smax = max(smax, s * inv_ub2[i])
            if s > thr2[i]:  # rare: the clamp engages
                nclamp += 1
                scale = ub[i] / math.sqrt(s) * invm[i]
        for c in range(n):
            kv = Y[i, n + c]
            ka = U[i, c] * scale
            K[i, c] = kv
            K[i, n + c] = ka
            if alpha != 0.0:
                Yn[i, c] = Y0[i, c] + alpha * kv
                Yn[i, n + c] = Y0[i, n + c] + alpha * ka
    return nclamp > 0, math.sqrt(smax), ordered_sum(G[n], ne) if first else 0.0
