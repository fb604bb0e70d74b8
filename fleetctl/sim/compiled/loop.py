"""The compiled simulator's whole closed loop (:func:`run`): fixed-step RK4 of
m_i v̇_i = u_i, ṗ_i = v_i with u_i of (4.4)/(4.22), the topology of Definition 3.2 held over each
step, the summary's running quantities kept on the way.

One step k (length h = dt, the last one cut at T_end): the four stage evaluations of
:func:`fleetctl.sim.compiled.forces.accel` over the step's on-pairs (the first stage's is the
previous step's last evaluation), the RK4 update, the agent energy and velocity spread at the new
state (:mod:`fleetctl.sim.compiled.energy`), a neighbour-list rebuild when an agent moved more
than skin/2 (:mod:`fleetctl.sim.compiled.cells`), the hysteresis update
(:mod:`fleetctl.sim.compiled.hysteresis`), and the evaluation at the new state over the new
on-pairs, which opens the next step; its pair energy, corrected by the switched pairs
(:func:`fleetctl.sim.compiled.energy.switched_energy`), is the energy at the end of the step over
the old edge set, for the energy-increase bookkeeping. The closed loop is the reference
integrator's (fleetctl.sim.core).

Kept per run: the minimum pair distance [m], the edges lost/added and the number of switches,
whether G(p) stayed connected, max_i ‖u_i‖/û_i, the number of steps in which the clamp engaged,
the initial and final energy, the largest energy increase within an interval of fixed topology,
the velocity spread (steps + 1,) [m/s].

The leader's position and velocity arrive tabulated at the RK4 stage times: LP, LV
(2·steps + 1, n), row 2k at t_k, row 2k + 1 at t_k + h/2, the last at T_end.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fleetctl.sim.compiled.cells import candidates, carry, max_disp2
from fleetctl.sim.compiled.energy import agent_terms, switched_energy
from fleetctl.sim.compiled.forces import accel
from fleetctl.sim.compiled.hysteresis import compact, connected, edit_pairs, hysteresis_full, hysteresis_watched
from fleetctl.sim.compiled.jit import FM, INL


@njit(**FM)
def _rk4_update(Y, k1, k2, k3, k4, w):
    """Y += w (k1 + 2 k2 + 2 k3 + k4), w = h/6."""
    y = Y.reshape(-1)
    a = k1.reshape(-1)
    b = k2.reshape(-1)
    e = k3.reshape(-1)
    f = k4.reshape(-1)
    for i in range(y.shape[0]):
        y[i] = y[i] + w * (a[i] + 2 * b[i] + 2 * e[i] + f[i])


@njit(**FM)
def _alloc(C, n):
    """Storage for up to C candidate pairs: the on-pair lists ea, eb, EW and their spares (a
    switch copies into those), the pair scratch D (2n, C) and G (n + 1, C), and the hysteresis's
    chg, S2 and watch."""
    return (np.empty(C, dtype=np.int64), np.empty(C, dtype=np.int64), np.empty(C),
            np.empty(C, dtype=np.int64), np.empty(C, dtype=np.int64), np.empty(C),
            np.empty((2 * n, C)), np.empty((n + 1, C)),
            np.empty(C, dtype=np.int64), np.empty(C), np.empty(C, dtype=np.int64))


@njit(**INL)
def step_length(k, steps, dt, T_end):
    """Length of step k: dt, the last one cut at T_end."""
    return min(dt, T_end - k * dt) if k == steps - 1 else dt


@njit(**FM)
def run(p, v, mass, kappa, omega, ub, has_ub, r, eps, d, psi_max, vg, vs, h, has_leader, LP, LV,
        xg, xs, ng, dt, T_end, steps, skin, spread_out, dims):
    """The whole closed loop; returns (min_pair, lost, added, switches, connected_all, max_ratio,
    clamp_steps, E0, E_end, inc_max, Y) with Y (N, 2n) = [p | v] at T_end.

    p, v (N, n) the initial state [m], [m/s]; mass, kappa, omega, ub (N,) m_i [kg], κ_i, ω_i,
    û_i [N] (has_ub: bounds in play); r, eps [m] the sensing radius and hysteresis ε; d [m],
    psi_max the APF (4.18); vg, vs c_v [N], σ_v [m/s]; h (N,) the leader gains h_i, has_leader,
    LP, LV the leader table (module docstring), xg, xs, ng c_ξ [N], ℓ_ξ [m], c_ν [N]; dt, T_end
    [s], steps; skin [m] the Verlet margin; spread_out (steps + 1,) filled with the velocity
    spread; dims (0,) * n."""
    n = len(dims)
    N = p.shape[0]
    Y = np.empty((N, 2 * n))
    for i in range(N):
        for c in range(n):
            Y[i, c] = p[i, c]
            Y[i, n + c] = v[i, c]
    inv_vs = 1.0 / vs
    inv_xs = 1.0 / xs
    invm = 1.0 / mass
    if has_leader:
        hidx = np.nonzero(h)[0]
    else:
        hidx = np.zeros(0, dtype=np.int64)
    hval = h[hidx].copy()
    wk = omega * kappa
    T = np.empty(N)
    U = np.empty((N, n))
    L = np.zeros((N, n))
    inv_ub2 = 1.0 / (ub * ub)
    thr2 = (ub * (1.0 + 1e-9)) ** 2

    ca, cb = candidates(Y, r + skin, dims)
    C = ca.shape[0]
    W = 0.5 * (wk[ca] + wk[cb])
    ea, eb, EW, ea2, eb2, EW2, D, G, chg, S2, watch = _alloc(C, n)
    on = np.zeros(C, dtype=np.int8)
    margin = 0.5 * skin
    # from all-off with ε = 0: on ⇔ s < r
    _, _, mn, nw = hysteresis_full(Y, ca, cb, on, C, r, 0.0, chg, S2, watch, margin, np.inf, dims)
    min_pair = math.sqrt(mn)
    Pref = Y.copy()  # positions at the last neighbour-list build
    Pw = Y.copy()  # positions at the last full hysteresis check
    full = True
    cpos = np.zeros(C + 1, dtype=np.int64)
    ne = compact(ca, cb, on, C, W, ea, eb, EW, cpos)
    connected_all = connected(N, ea, eb, ne)
    k1 = np.empty((N, 2 * n))
    k2 = np.empty((N, 2 * n))
    k3 = np.empty((N, 2 * n))
    k4 = np.empty((N, 2 * n))
    Ysa = np.empty((N, 2 * n))  # Runge-Kutta stage states
    Ysb = np.empty((N, 2 * n))
    c1, max_ratio, Ep = accel(Y, k1, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                               hidx, hval, LP[0], LV[0], xg, inv_xs, ng, D, G, U, L, True, Y,
                               0.5 * step_length(0, steps, dt, T_end), Ysa, dims)
    E_rest, spread0 = agent_terms(Y, omega, mass, hidx, hval, has_leader, LP[0], LV[0], xg, xs, T, dims)
    E = Ep + E_rest
    E0 = E
    interval_min = E
    inc_max = 0.0
    lost = 0
    added = 0
    switches = 0
    clamp_steps = 0
    spread_out[0] = spread0
    half2 = (0.5 * skin) ** 2
    for k in range(steps):
        hh = step_length(k, steps, dt, T_end)
        c2, _, _ = accel(Ysa, k2, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                          hidx, hval, LP[2 * k + 1], LV[2 * k + 1], xg, inv_xs, ng, D, G, U, L, False, Y, 0.5 * hh, Ysb, dims)
        c3, _, _ = accel(Ysb, k3, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                          hidx, hval, LP[2 * k + 1], LV[2 * k + 1], xg, inv_xs, ng, D, G, U, L, False, Y, hh, Ysa, dims)
        c4, _, _ = accel(Ysa, k4, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                          hidx, hval, LP[2 * k + 2], LV[2 * k + 2], xg, inv_xs, ng, D, G, U, L, False, Y, 0.0, Ysb, dims)
        _rk4_update(Y, k1, k2, k3, k4, hh / 6.0)
        if c1 or c2 or c3 or c4:
            clamp_steps += 1
        L1p = LP[2 * k + 2]
        L1v = LV[2 * k + 2]
        E_rest, sp = agent_terms(Y, omega, mass, hidx, hval, has_leader, L1p, L1v, xg, xs, T, dims)
        spread_out[k + 1] = sp
        # neighbour list: rebuild when an agent moved more than skin/2 since Pref
        dref, dw = max_disp2(Y, Pref, Pw, dims)
        rebuilt = dref > half2
        full = full or rebuilt or dw >= (0.5 * margin) ** 2
        if rebuilt:
            na, nb_ = candidates(Y, r + skin, dims)
            on = carry(ca, cb, on, na, nb_, N)
            ca, cb = na, nb_
            C = ca.shape[0]
            W = 0.5 * (wk[ca] + wk[cb])
            if C > ea.shape[0]:
                ea, eb, EW, ea2, eb2, EW2, D, G, chg, S2, watch = _alloc(C, n)
            Pref[:, :] = Y
        # hysteresis (Definition 3.2) and the step's minimum pair distance
        if full:
            rem, add, mn, nw = hysteresis_full(Y, ca, cb, on, C, r, eps, chg, S2, watch, margin, min_pair, dims)
            Pw[:, :] = Y
            full = False
        else:
            rem, add, mn = hysteresis_watched(Y, ca, cb, on, watch, nw, r, eps, chg, dims)
        min_pair = min(min_pair, math.sqrt(mn))
        switched = rem > 0 or add > 0
        if rebuilt:
            cpos = np.zeros(C + 1, dtype=np.int64)
            ne = compact(ca, cb, on, C, W, ea, eb, EW, cpos)
        elif switched:
            ne = edit_pairs(ca, cb, on, W, chg, rem + add, C, ea, eb, EW, ne, ea2, eb2, EW2, cpos)
            ea, ea2 = ea2, ea
            eb, eb2 = eb2, eb
            EW, EW2 = EW2, EW
        h_next = 0.0 if k == steps - 1 else 0.5 * step_length(k + 1, steps, dt, T_end)
        c1, mr, Ep = accel(Y, k1, ea, eb, ne, EW, kappa, invm, ub, thr2, inv_ub2, has_ub, r, d, psi_max, vg, inv_vs,
                            hidx, hval, L1p, L1v, xg, inv_xs, ng, D, G, U, L, True, Y, h_next, Ysa, dims)
        max_ratio = max(max_ratio, mr)
        E_new = Ep + E_rest
        E_end = E_new  # the energy at the new state over the old edge set (before the switch)
        if switched:
            E_end += switched_energy(Y, ca, cb, on, W, chg, rem + add, r, d, psi_max, dims)
        inc_max = max(inc_max, E_end - interval_min)
        interval_min = min(interval_min, E_end)
        if switched:
            lost += rem
            added += add
            switches += 1
            if rem and connected_all:
                connected_all = connected(N, ea, eb, ne)
            interval_min = E_new
        E = E_new
    return min_pair, lost, added, switches, connected_all, max_ratio, clamp_steps, E0, E, inc_max, Y
