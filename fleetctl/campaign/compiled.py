"""Compiled whole-run simulator for the bidirectional flocking laws (4.4)/(4.22): the campaign's
fast path.

``fleetctl sim`` (:func:`fleetctl.sim.simulate`) is the reference: it calls the law through the
Controller at every Runge-Kutta stage and records trajectories, which costs milliseconds of Python
per step at any fleet size. A campaign needs only each trial's summary, so this module runs the
*same* closed loop (same κ_i, ω_i, APF (4.18), tanh consensus, leader terms, hysteresis process of
Definition 3.2, RK4 with the topology held per step, the last-guard clamp, the energy (4.9)/(4.25)
and the summary definitions of :mod:`fleetctl.sim.core`) inside one numba-compiled loop, taking
its parameters from the mission's Controller (no second design of gains). Tests assert it agrees
with ``simulate`` on random missions to round-off (summation order differs, so not bit for bit).

Covered: law ``flocking`` with a common sensing radius, with or without a virtual leader (the
leader's position and velocity are tabulated from ``ctrl.leader(t)`` at the RK4 stage times), in
1-3 dimensions, without obstacles. :func:`supports` says whether a mission is covered; other
missions run through ``simulate``.

Neighbour search: a Verlet list of the pairs closer than r + skin, built with a cell grid
(sorted cell keys + binary search, O(N log N)), rebuilt when an agent has moved more than skin/2,
so every pair closer than r is always in the list and the hysteresis update is exact.

``min_pair_distance`` is exact whenever it is below r + skin/2 (the list holds every such pair); a
fleet whose agents never come that close reports the smallest candidate distance, or the exact
initial/final value, whichever is smaller (documented in the README).
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from fleetctl.laws._kernels import _flocking_phi as _phi  # APF (4.18) derivative, s saturated into [0, r]

_TINY = 1e-12
_CLAMP_TOL = 1e-9


def supports(mission) -> bool:
    """True when :func:`simulate_summary` covers the mission (law flocking, common radius, no
    obstacles)."""
    m = mission.model
    return m.law == "flocking" and not mission.directed_sensing and not m.obstacles


# ----------------------------------------------------------------------------------- kernels
@njit(cache=True, inline="always")
def _tanh(x):
    """tanh(x) to within 4e-16 relative of numpy's (Cephes rational for |x| < 0.625, else
    1 − 2/(e^{2|x|} + 1)); about twice as fast as the libm call numba makes for math.tanh."""
    z = abs(x)
    if z < 0.625:
        s = x * x
        P = (-9.64399179425052238628e-1 * s - 9.92877231001918586564e1) * s - 1.61468768441708447952e3
        Q = ((s + 1.12811678491632931402e2) * s + 2.23548839060100448583e3) * s + 4.84406305325125486048e3
        return x + x * s * P / Q
    if z > 22.0:
        return 1.0 if x > 0 else -1.0
    y = 1.0 - 2.0 / (math.exp(2.0 * z) + 1.0)
    return y if x > 0 else -y


@njit(cache=True)
def _psi(s, r, d, psi_max):
    if s < 0.0:
        s = 0.0
    elif s > r:
        s = r
    f = (d - s) * (d - s)
    return psi_max * f / (r * (r - s) * s + f)


@njit(cache=True)
def _cell_key(p, i, cs, lo):
    key = 0
    for c in range(p.shape[1]):
        key = key * 2097152 + int(math.floor((p[i, c] - lo[c]) / cs)) + 1
    return key


@njit(cache=True)
def _candidates(p, cs):
    """Unordered pairs (a < b) closer than cs, sorted by a*N + b, via a cell grid of size cs."""
    N, n = p.shape
    lo = np.empty(n)
    for c in range(n):
        lo[c] = p[:, c].min()
    keys = np.empty(N, dtype=np.int64)
    for i in range(N):
        keys[i] = _cell_key(p, i, cs, lo)
    order = np.argsort(keys)
    sk = keys[order]
    cap = 16 * N + 16
    A = np.empty(cap, dtype=np.int64)
    B = np.empty(cap, dtype=np.int64)
    m = 0
    cs2 = cs * cs
    noff = 3 ** n
    cell = np.empty(n, dtype=np.int64)
    for i in range(N):
        for c in range(n):
            cell[c] = int(math.floor((p[i, c] - lo[c]) / cs)) + 1
        for o in range(noff):
            q = o
            key = 0
            for c in range(n):
                key = key * 2097152 + cell[c] + (q % 3) - 1
                q //= 3
            k = np.searchsorted(sk, key)
            while k < N and sk[k] == key:
                j = order[k]
                if j > i:
                    s2 = 0.0
                    for c in range(n):
                        dx = p[i, c] - p[j, c]
                        s2 += dx * dx
                    if s2 < cs2:
                        if m == cap:
                            cap *= 2
                            A2 = np.empty(cap, dtype=np.int64)
                            B2 = np.empty(cap, dtype=np.int64)
                            A2[:m] = A[:m]
                            B2[:m] = B[:m]
                            A, B = A2, B2
                        A[m] = i
                        B[m] = j
                        m += 1
                k += 1
    A = A[:m]
    B = B[:m]
    o = np.argsort(A * N + B)
    return A[o].copy(), B[o].copy()


@njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def _connected(N, ea, eb, ne):
    parent = np.arange(N)
    comps = N
    for k in range(ne):
        x = _find(parent, ea[k])
        y = _find(parent, eb[k])
        if x != y:
            parent[x] = y
            comps -= 1
    return comps <= 1


@njit(cache=True)
def _accel(p, v, ea, eb, ne, kappa, mass, ub, has_ub, r, d, psi_max, vg, inv_vs, h, has_leader,
           lp, lv, xg, inv_xs, ng, u, acc):
    """u (N, n) of (4.4)/(4.22) over the ne on-pairs, then the clamped acceleration; returns
    whether the clamp engaged."""
    N, n = p.shape
    for i in range(N):
        for c in range(n):
            u[i, c] = 0.0
    for k in range(ne):
        a = ea[k]
        b = eb[k]
        s2 = 0.0
        for c in range(n):
            dx = p[a, c] - p[b, c]
            s2 += dx * dx
        s = math.sqrt(s2)
        f = _phi(s, r, d, psi_max) / max(s, 1e-12)
        for c in range(n):
            g = f * (p[a, c] - p[b, c]) + vg * _tanh((v[a, c] - v[b, c]) * inv_vs)
            u[a, c] -= kappa[a] * g
            u[b, c] += kappa[b] * g
    if has_leader:
        for i in range(N):
            if h[i] != 0.0:
                for c in range(n):
                    u[i, c] -= h[i] * (xg * _tanh((p[i, c] - lp[c]) * inv_xs)
                                       + ng * _tanh((v[i, c] - lv[c]) * inv_vs))
    clamped = False
    for i in range(N):
        scale = 1.0
        if has_ub:
            nrm2 = 0.0
            for c in range(n):
                nrm2 += u[i, c] * u[i, c]
            nrm = math.sqrt(nrm2)
            if nrm > ub[i] * (1.0 + 1e-9):
                clamped = True
                scale = ub[i] / nrm
        for c in range(n):
            acc[i, c] = u[i, c] * scale / mass[i]
    return clamped


@njit(cache=True)
def _energy(p, v, ea, eb, ne, kappa, omega, mass, r, d, psi_max, h, has_leader, lp, lv, xg, xs):
    """(4.9) (leaderless: velocities about the ω_i m_i-weighted mean) or (4.25) as in
    :func:`fleetctl.laws.flocking.flocking_energy`."""
    N, n = p.shape
    E = 0.0
    for k in range(ne):
        a = ea[k]
        b = eb[k]
        s2 = 0.0
        for c in range(n):
            dx = p[a, c] - p[b, c]
            s2 += dx * dx
        E += 0.5 * (omega[a] * kappa[a] + omega[b] * kappa[b]) * _psi(math.sqrt(s2), r, d, psi_max)
    vbar = np.zeros(n)
    if not has_leader:
        W = 0.0
        for i in range(N):
            W += omega[i] * mass[i]
            for c in range(n):
                vbar[c] += omega[i] * mass[i] * v[i, c]
        for c in range(n):
            vbar[c] /= W
    else:
        for c in range(n):
            vbar[c] = lv[c]
        for i in range(N):
            if h[i] != 0.0:
                lc = 0.0
                for c in range(n):
                    x = abs((p[i, c] - lp[c]) / xs)
                    lc += x + math.log1p(math.exp(-2.0 * x)) - math.log(2.0)
                E += omega[i] * h[i] * xg * xs * lc
    for i in range(N):
        k2 = 0.0
        for c in range(n):
            dv = v[i, c] - vbar[c]
            k2 += dv * dv
        E += 0.5 * omega[i] * mass[i] * k2
    return E


@njit(cache=True)
def _stage(p, v, dp, dv, scale, out_p, out_v):
    """One Runge-Kutta stage state: out_p = p + scale·dp, out_v = v + scale·dv (N, n)."""
    for i in range(p.shape[0]):
        for c in range(p.shape[1]):
            out_p[i, c] = p[i, c] + scale * dp[i, c]
            out_v[i, c] = v[i, c] + scale * dv[i, c]


@njit(cache=True)
def _max_ratio(u, ub):
    m = 0.0
    for i in range(u.shape[0]):
        s = 0.0
        for c in range(u.shape[1]):
            s += u[i, c] * u[i, c]
        q = math.sqrt(s) / ub[i]
        if q > m:
            m = q
    return m


@njit(cache=True)
def _spread(v):
    """2 · max_i ‖v_i − mean v‖ (the alignment proxy of the campaign's convergence time)."""
    N, n = v.shape
    mean = np.zeros(n)
    for i in range(N):
        for c in range(n):
            mean[c] += v[i, c]
    for c in range(n):
        mean[c] /= N
    m = 0.0
    for i in range(N):
        s = 0.0
        for c in range(n):
            dv = v[i, c] - mean[c]
            s += dv * dv
        if s > m:
            m = s
    return 2.0 * math.sqrt(m)


@njit(cache=True)
def _compact(ca, cb, on, ea, eb):
    ne = 0
    for k in range(ca.shape[0]):
        if on[k]:
            ea[ne] = ca[k]
            eb[ne] = cb[k]
            ne += 1
    return ne


@njit(cache=True)
def _run(p, v, mass, kappa, omega, ub, has_ub, r, eps, d, psi_max, vg, vs, h, has_leader, LP, LV,
         xg, xs, ng, dt, T_end, steps, skin, spread_out):
    """The whole closed loop; returns (min_pair, lost, added, switches, connected_all,
    max_ratio, clamp_steps, E0, E_end, inc_max, p, v)."""
    N, n = p.shape
    inv_vs = 1.0 / vs
    inv_xs = 1.0 / xs
    ca, cb = _candidates(p, r + skin)
    C = ca.shape[0]
    on = np.empty(C, dtype=np.bool_)
    min_pair = np.inf
    for k in range(C):
        s2 = 0.0
        for c in range(n):
            dx = p[ca[k], c] - p[cb[k], c]
            s2 += dx * dx
        s = math.sqrt(s2)
        on[k] = s < r
        if s < min_pair:
            min_pair = s
    p_ref = p.copy()
    ea = np.empty(C, dtype=np.int64)
    eb = np.empty(C, dtype=np.int64)
    ne = _compact(ca, cb, on, ea, eb)
    connected_all = _connected(N, ea, eb, ne)
    u = np.empty((N, n))
    a1 = np.empty((N, n))
    a2 = np.empty((N, n))
    a3 = np.empty((N, n))
    a4 = np.empty((N, n))
    p2 = np.empty((N, n))
    v2 = np.empty((N, n))
    p3 = np.empty((N, n))
    v3 = np.empty((N, n))
    p4 = np.empty((N, n))
    v4 = np.empty((N, n))
    c1 = _accel(p, v, ea, eb, ne, kappa, mass, ub, has_ub, r, d, psi_max, vg, inv_vs, h, has_leader,
                LP[0], LV[0], xg, inv_xs, ng, u, a1)
    max_ratio = _max_ratio(u, ub) if has_ub else 0.0
    E = _energy(p, v, ea, eb, ne, kappa, omega, mass, r, d, psi_max, h, has_leader, LP[0], LV[0], xg, xs)
    E0 = E
    interval_min = E
    inc_max = 0.0
    lost = 0
    added = 0
    switches = 0
    clamp_steps = 0
    spread_out[0] = _spread(v)
    half = 0.5 * skin
    for k in range(steps):
        t = k * dt
        hh = min(dt, T_end - t) if k == steps - 1 else dt
        _stage(p, v, v, a1, 0.5 * hh, p2, v2)
        c2 = _accel(p2, v2, ea, eb, ne, kappa, mass, ub, has_ub, r, d, psi_max, vg, inv_vs, h, has_leader,
                    LP[2 * k + 1], LV[2 * k + 1], xg, inv_xs, ng, u, a2)
        _stage(p, v, v2, a2, 0.5 * hh, p3, v3)
        c3 = _accel(p3, v3, ea, eb, ne, kappa, mass, ub, has_ub, r, d, psi_max, vg, inv_vs, h, has_leader,
                    LP[2 * k + 1], LV[2 * k + 1], xg, inv_xs, ng, u, a3)
        _stage(p, v, v3, a3, hh, p4, v4)
        c4 = _accel(p4, v4, ea, eb, ne, kappa, mass, ub, has_ub, r, d, psi_max, vg, inv_vs, h, has_leader,
                    LP[2 * k + 2], LV[2 * k + 2], xg, inv_xs, ng, u, a4)
        for i in range(N):
            for c in range(n):
                p[i, c] = p[i, c] + (hh / 6.0) * (v[i, c] + 2 * v2[i, c] + 2 * v3[i, c] + v4[i, c])
                v[i, c] = v[i, c] + (hh / 6.0) * (a1[i, c] + 2 * a2[i, c] + 2 * a3[i, c] + a4[i, c])
        if c1 or c2 or c3 or c4:
            clamp_steps += 1
        L1p = LP[2 * k + 2]
        L1v = LV[2 * k + 2]
        E_end = _energy(p, v, ea, eb, ne, kappa, omega, mass, r, d, psi_max, h, has_leader, L1p, L1v, xg, xs)
        inc_max = max(inc_max, E_end - interval_min)
        interval_min = min(interval_min, E_end)
        # neighbour list: rebuild when an agent moved more than skin/2 since p_ref
        md = 0.0
        for i in range(N):
            s2 = 0.0
            for c in range(n):
                dx = p[i, c] - p_ref[i, c]
                s2 += dx * dx
            if s2 > md:
                md = s2
        if math.sqrt(md) > half:
            na, nb_ = _candidates(p, r + skin)
            non = np.zeros(na.shape[0], dtype=np.bool_)
            # carry membership: both lists sorted by a*N + b
            q = 0
            for j in range(na.shape[0]):
                key = na[j] * N + nb_[j]
                while q < C and ca[q] * N + cb[q] < key:
                    q += 1
                if q < C and ca[q] * N + cb[q] == key:
                    non[j] = on[q]
            ca, cb, on = na, nb_, non
            C = ca.shape[0]
            ea = np.empty(C, dtype=np.int64)
            eb = np.empty(C, dtype=np.int64)
            p_ref[:, :] = p
        # hysteresis (Definition 3.2) and the step's minimum pair distance
        rem = 0
        add = 0
        for j in range(C):
            s2 = 0.0
            for c in range(n):
                dx = p[ca[j], c] - p[cb[j], c]
                s2 += dx * dx
            s = math.sqrt(s2)
            if s < min_pair:
                min_pair = s
            if on[j]:
                if s >= r:
                    on[j] = False
                    rem += 1
            elif s < r - eps:
                on[j] = True
                add += 1
        ne = _compact(ca, cb, on, ea, eb)
        if rem or add:
            lost += rem
            added += add
            switches += 1
            if rem and connected_all:
                connected_all = _connected(N, ea, eb, ne)
            E_end = _energy(p, v, ea, eb, ne, kappa, omega, mass, r, d, psi_max, h, has_leader, L1p, L1v, xg, xs)
            interval_min = E_end
        c1 = _accel(p, v, ea, eb, ne, kappa, mass, ub, has_ub, r, d, psi_max, vg, inv_vs, h, has_leader,
                    L1p, L1v, xg, inv_xs, ng, u, a1)
        if has_ub:
            mr = _max_ratio(u, ub)
            if mr > max_ratio:
                max_ratio = mr
        spread_out[k + 1] = _spread(v)
        E = E_end
    return min_pair, lost, added, switches, connected_all, max_ratio, clamp_steps, E0, E, inc_max, p, v


# ----------------------------------------------------------------------------------- driver
def simulate_summary(mission, *, seed: int | None = None, duration: float | None = None,
                     controller=None, state=None, check=None, skin: float | None = None) -> dict:
    """Run ``mission`` through the compiled loop and return ``simulate``'s summary keys (those a
    campaign row uses) plus ``velocity_spread`` (steps + 1,) for the convergence time.

    Raises ValueError for a mission :func:`supports` rejects.
    """
    if not supports(mission):
        raise ValueError(f"mission {mission.model.name}: not covered by the compiled path")
    wall0 = time.perf_counter()
    from fleetctl import metrics
    from fleetctl.laws import build_controller
    from fleetctl.state import FleetState

    ctrl = controller or build_controller(mission)
    seed = int(mission.model.seed if seed is None else seed)
    T_end = float(mission.model.duration if duration is None else duration)
    dt = float(mission.model.dt)
    n_draws = 1
    if state is None:
        from fleetctl.mission.sampling import initial_state

        state, n_draws = initial_state(mission, np.random.default_rng(seed), check=check)
    p0 = np.array(state.p, dtype=np.float64, order="C")
    v0 = np.array(state.v, dtype=np.float64, order="C")
    N, n = p0.shape
    steps = max(1, int(math.ceil(T_end / dt - 1e-9)))
    fp = ctrl.fparams
    apf = fp.apf
    r = float(apf.r)
    eps = float(ctrl.epsilon)
    has_leader = ctrl.leader(0.0) is not None and fp.h is not None
    LP = np.zeros((2 * steps + 1, n))
    LV = np.zeros((2 * steps + 1, n))
    if has_leader:
        for k in range(steps):
            t = k * dt
            hh = min(dt, T_end - t) if k == steps - 1 else dt
            for j, tt in ((2 * k, t), (2 * k + 1, t + 0.5 * hh)):
                L = ctrl.leader(tt)
                LP[j], LV[j] = L.p, L.v
        L = ctrl.leader(T_end)
        LP[-1], LV[-1] = L.p, L.v
    ub = ctrl.input_bounds
    has_ub = ub is not None
    ubv = np.asarray(ub if has_ub else np.ones(N), float).reshape(N).copy()
    h = np.zeros(N) if fp.h is None else np.asarray(fp.h, float).copy()
    spread = np.empty(steps + 1)
    out = _run(p0.copy(), v0.copy(), np.asarray(fp.mass, float).copy(), np.asarray(fp.kappa, float).copy(),
               np.asarray(fp.omega, float).copy(), ubv, has_ub, r, eps, float(apf.d), float(apf.psi_max),
               float(fp.vel_gain), float(fp.vel_scale), h, has_leader, LP, LV, float(fp.xi_gain),
               float(fp.xi_scale), float(fp.nu_gain), dt, T_end, steps,
               0.1 * r if skin is None else float(skin), spread)
    (min_pair, lost, added, switches, conn, max_ratio, clamp_steps, E0, E, inc_max, p, v) = out
    min_pair = min(float(min_pair), metrics.min_pair_distance(p0), metrics.min_pair_distance(p))
    track = vel_err = None
    if has_leader:
        L = ctrl.leader(T_end)
        offs = np.zeros((N, n)) if mission.model.offsets is None else np.asarray(mission.model.offsets, float)
        informed = np.asarray(mission.model.leader.informed, int) - 1
        track = float(np.linalg.norm(p - offs - L.p, axis=1)[informed].max())
        vel_err = float(np.linalg.norm(v - L.v, axis=1).max())
    theorem = None
    if check is None:
        from fleetctl.theory import check_mission as check
    theorem = check(mission, FleetState(t=0.0, p=p0, v=v0)).to_dict()
    return {
        "mission": mission.model.name, "law": mission.model.law, "n_agents": int(N), "dim": int(n),
        "duration_s": T_end, "dt": dt, "steps": int(steps), "seed": seed, "n_draws": int(n_draws),
        "min_pair_distance": float(min_pair) if math.isfinite(min_pair) else None,
        "min_obstacle_clearance": None,
        "edges_lost": int(lost), "edges_added": int(added), "n_switches": int(switches),
        "connected_throughout": bool(conn), "strongly_connected_throughout": None,
        "max_input_ratio": float(max_ratio) if has_ub else None,
        "clamp_engaged_steps": int(clamp_steps),
        "final_velocity_spread": metrics.velocity_spread(v), "final_position_spread": metrics.position_spread(p),
        "energy_initial": float(E0), "energy_final": float(E), "energy_increase_max": float(inc_max),
        "leader_tracking_error_final": track, "leader_velocity_error_final": vel_err,
        "theorem_conditions": theorem, "wall_s": time.perf_counter() - wall0,
        "velocity_spread": spread, "final_p": p, "final_v": v,
    }
