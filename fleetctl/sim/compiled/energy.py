"""The collective energy (4.9)/(4.25) and the velocity spread, as the compiled simulator
evaluates them after every step.

V = Σ_pairs EW_ab ψ(‖p_ab‖) + ½ Σ_i ω_i m_i ‖ṽ_i‖² [+ Σ_i ω_i h_i c_ξ ℓ_ξ Σ_c ln cosh((p_i − p_0)_c/ℓ_ξ)]
with ṽ_i = v_i − v̄ about the ω_i m_i-weighted mean velocity (4.9) or ṽ_i = v_i − v_0 about the
leader's (4.25), the definitions of fleetctl.laws.flocking.flocking_energy. The pair part
comes out of the force evaluation (:func:`fleetctl.sim.compiled.forces.accel`); this module
adds the agent part (:func:`agent_terms`) and, at a topology switch, the difference between
the energies over the old and the new edge set (:func:`switched_energy`).

Shapes: Y (N, 2n) float64 [m | m/s]; omega, mass (N,); hidx (H,) int64 the informed agents,
hval (H,) their gains h_i; lp, lv (n,) the leader's position [m] and velocity [m/s].
n = len(dims).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fleetctl.sim.compiled.cells import dist2
from fleetctl.sim.compiled.jit import FM
from fleetctl.sim.compiled.law_kernels import log_cosh, psi
from fleetctl.sim.compiled.vector import ordered_sum


@njit(**FM)
def agent_terms(Y, omega, mass, hidx, hval, has_leader, lp, lv, xg, xs, T, dims):
    """(E_agents, spread): the agent part of the energy, (4.9) (leaderless: kinetic energy about
    the ω_i m_i-weighted mean velocity) or (4.25) (about the leader's velocity, plus the leader
    potential), and 2·max_i ‖v_i − mean v‖ (the alignment proxy of the convergence time).
    T (N) scratch."""
    n = len(dims)
    N = Y.shape[0]
    E = 0.0
    vbar = np.zeros(n)
    mean = np.zeros(n)
    for c in range(n):
        for i in range(N):
            T[i] = Y[i, n + c]
        mean[c] = ordered_sum(T, N) / N
    if not has_leader:
        for i in range(N):
            T[i] = omega[i] * mass[i]
        W = ordered_sum(T, N)
        for c in range(n):
            for i in range(N):
                T[i] = omega[i] * mass[i] * Y[i, n + c]
            vbar[c] = ordered_sum(T, N) / W
    else:
        for c in range(n):
            vbar[c] = lv[c]
        for q in range(hidx.shape[0]):
            i = hidx[q]
            lc = 0.0
            for c in range(n):
                lc += log_cosh((Y[i, c] - lp[c]) / xs)
            E += omega[i] * hval[q] * xg * xs * lc
    m = 0.0
    for i in range(N):
        k2 = 0.0
        s = 0.0
        for c in range(n):
            dv = Y[i, n + c] - vbar[c]
            k2 += dv * dv
            dm = Y[i, n + c] - mean[c]
            s += dm * dm
        T[i] = 0.5 * omega[i] * mass[i] * k2
        m = max(m, s)
    return E + ordered_sum(T, N), 2.0 * math.sqrt(m)


@njit(**FM)
def switched_energy(Y, ca, cb, on, W, chg, nchg, r, d, psi_max, dims):
    """Σ over the switched pairs chg[:nchg] of ±W·ψ(s): + for a pair now off, − for one now on
    (the energy over the old edge set minus that over the new one, at the same positions)."""
    E = 0.0
    for q in range(nchg):
        k = chg[q]
        e = W[k] * psi(math.sqrt(dist2(Y, ca[k], cb[k], dims)), r, d, psi_max)
        E += -e if on[k] else e
    return E
